"""``replay:DIR[@FPS]``: any readable sequence played as if it were a camera.

Frame i becomes available at its recorded time (``Sequence.timestamp``) after the first read, or at
i/FPS with ``@FPS``. Like a camera, a replay does not wait for a slow reader: when a read comes late,
the frames whose time has passed are gone and the newest one due is delivered. The skipped ones show
as a gap in ``frame_id`` (the sequence's frame index), which :class:`~sessions.sources.capture.Capture`
counts as frames the source dropped.
"""

from __future__ import annotations

import bisect
import time
from typing import Any

from sessions.frames import Sequence
from sessions.sources.base import CameraIntrinsics, CapturedFrame, Source, SourceError


def sequence_intrinsics(seq: Sequence) -> CameraIntrinsics | None:
    """The colour intrinsics a sequence carries, if any: PTB's frames.json ``K``, or the sensor model of a
    synthetic scenario (rendered in memory, or written with its provenance in sequence.json)."""
    w, h = seq.image_size
    k = getattr(seq, "K", None)
    if k is not None:
        return CameraIntrinsics.from_k(k, w, h, "sequence")
    kinect: Any = getattr(seq, "kinect", None)
    if kinect is not None:
        return CameraIntrinsics(kinect.fx_px, kinect.fy_px, kinect.cx_px, kinect.cy_px, w, h, "synthetic sensor model")
    source = getattr(seq, "source", None)
    model = source.get("kinect") if isinstance(source, dict) else None
    keys = ("fx_px", "fy_px", "cx_px", "cy_px")
    if isinstance(model, dict) and all(isinstance(model.get(f), (int, float)) for f in keys):
        fx, fy, cx, cy = (float(model[f]) for f in keys)
        return CameraIntrinsics(fx, fy, cx, cy, w, h, "synthetic sensor model")
    return None


class ReplaySource(Source):
    scheme = "replay"

    def __init__(self, seq: Sequence, fps: float | None = None, uri: str | None = None, *, paced: bool = True) -> None:
        """``paced=False``: every frame at once, as fast as it is read (for offline runs of the live
        pipeline, e.g. the robot demo; a camera is always paced)."""
        super().__init__(uri or f"replay:{seq.path}")
        if fps is not None and not fps > 0:
            raise SourceError(f"{self.uri}: frame rate must be > 0, got {fps}")
        self.seq = seq
        self._times_s = [i / fps for i in range(len(seq))] if fps else [seq.timestamp(i) - seq.timestamp(0)
                                                                           for i in range(len(seq))]
        self.fps = float(fps) if fps else seq.fps
        self.intrinsics = sequence_intrinsics(seq)
        self.info = {"replayed": str(seq.path), "format": seq.format}
        self.paced = paced
        self._t0: float | None = None
        self._next = 0
        self._delivered = 0

    def open(self) -> None:
        self._t0 = None
        self._next = 0
        self._delivered = 0

    def read(self, timeout_s: float = 5.0) -> CapturedFrame | None:
        if self._next >= len(self.seq):
            return None
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now - self._times_s[self._next]
        due = self._t0 + self._times_s[self._next]
        if not self.paced:
            index = self._next
        elif now < due:
            time.sleep(due - now)
            index = self._next
        else:
            # Late: the newest frame whose time has come (earlier ones are gone, as on a camera).
            index = max(self._next, bisect.bisect_right(self._times_s, now - self._t0) - 1)
        self._next = index + 1
        colour = self.seq.load_colour(index)
        depth = self.seq.load_depth(index)
        self._delivered += 1
        return CapturedFrame(index=self._delivered - 1, frame_id=index, timestamp_s=self._times_s[index],
                             colour_bgr=colour,
                             depth_m=depth, received_s=time.perf_counter())
