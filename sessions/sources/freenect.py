"""``freenect:[INDEX]``: a Kinect v1 through libfreenect's Python wrapper (``pip install 'ctrack[freenect]'``).

Uses the synchronous API: ``freenect.sync_get_video(index, VIDEO_RGB)`` (480×640×3 RGB) and
``freenect.sync_get_depth(index, DEPTH_REGISTERED)`` (480×640 uint16 millimetres, registered to the
RGB camera by libfreenect); each returns ``(array, timestamp)`` or None on error — at the first frame
that means no Kinect at that index, later that it went away. libfreenect gives no calibrated
intrinsics in Python and no frame number, so the intrinsics are the nominal Kinect v1 RGB values
(f = 525 px, centred principal point: a few percent off for a given unit), frames are numbered in
arrival order and timestamps are host time. Not run on hardware here: tested against a fake with the
wrapper's API shapes (tests/test_sources_devices.py).
"""

from __future__ import annotations

import importlib
import time
from typing import Any

import cv2

from sessions.readers._common import depth_units_to_m
from sessions.sources.base import CameraIntrinsics, CapturedFrame, Source, SourceError, missing_package

WIDTH, HEIGHT = 640, 480
NOMINAL_F_PX = 525.0


class FreenectSource(Source):
    scheme = "freenect"

    def __init__(self, index: int = 0, uri: str | None = None) -> None:
        super().__init__(uri or f"freenect:{index}")
        if index < 0:
            raise SourceError(f"{self.uri}: device index must be >= 0")
        self.index = index
        self.fps = 30.0
        self._fn: Any = None
        self._count = 0
        self._t0: float | None = None
        self._first: tuple[Any, Any, float] | None = None

    def open(self) -> None:
        try:
            self._fn = importlib.import_module("freenect")
        except ImportError:
            raise missing_package(self.scheme, "freenect", "freenect") from None
        self.intrinsics = CameraIntrinsics(NOMINAL_F_PX, NOMINAL_F_PX, WIDTH / 2, HEIGHT / 2, WIDTH, HEIGHT,
                                           "nominal Kinect v1")
        self.info = {"device": f"Kinect v1 (libfreenect index {self.index})",
                     "registration": "libfreenect DEPTH_REGISTERED"}
        self._count = 0
        self._t0 = None
        # The sync API starts the device on its first call: ask for a frame now, so that a missing Kinect
        # is reported here rather than by the capture thread; the frame is the stream's first.
        self._first = self._grab()
        if self._first is None:
            raise SourceError(f"freenect: no Kinect at index {self.index} (is it plugged in and powered?)")

    def _grab(self) -> tuple[Any, Any, float] | None:
        fn = self._fn
        video = fn.sync_get_video(self.index, fn.VIDEO_RGB)
        depth = fn.sync_get_depth(self.index, fn.DEPTH_REGISTERED) if video is not None else None
        if video is None or depth is None:
            return None
        return video, depth, time.perf_counter()

    def read(self, timeout_s: float = 5.0) -> CapturedFrame | None:
        if self._fn is None:
            raise SourceError(f"{self.uri}: read before open")
        grabbed, self._first = (self._first, None) if self._first is not None else (self._grab(), None)
        if grabbed is None:
            raise SourceError(f"freenect: the Kinect at index {self.index} stopped delivering after "
                              f"{self._count} frame(s) (unplugged?)")
        video, depth, received = grabbed
        if self._t0 is None:
            self._t0 = received
        rgb, mm = video[0], depth[0]
        # The sync wrapper's arrays view libfreenect's buffers: both conversions make new arrays.
        frame = CapturedFrame(index=self._count, frame_id=self._count, timestamp_s=received - self._t0,
                              colour_bgr=cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), depth_m=depth_units_to_m(mm, 1000.0),
                              received_s=received)
        self._count += 1
        return frame

    def close(self) -> None:
        if self._fn is not None:
            self._fn.sync_stop()
            self._fn = None
