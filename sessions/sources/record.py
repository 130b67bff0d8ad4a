"""Recording a source to disk in the Princeton RGB-D layout, which :class:`sessions.readers.PTBSequence` opens.

Layout written (as PTB's own sequences)::

    DIR/frames.json   {"length", "imageTimestamp", "imageFrameID", "depthTimestamp", "depthFrameID" (µs, ids),
                       "K" (3×3 colour intrinsics, continuous pixel coordinates), "format", "ctrack": {...}}
    DIR/rgb/r-<imageTimestamp>-<imageFrameID>.png     colour, lossless
    DIR/depth/d-<depthTimestamp>-<depthFrameID>.png   16-bit millimetres rotated left by 3 bits (PTB's encoding)

Depth is registered to colour, so the depth timestamp and id are the colour frame's. ``ctrack`` in
frames.json keeps the source URI, the device facts, where the intrinsics came from, and the capture's
counts (frames from the source, dropped by the source, dropped because the writer fell behind) and
the error that ended it, if any.

The writer runs on its own thread behind a bounded queue, so disk writes never hold up capture: when
the disk falls behind, frames are dropped and counted, never waited for. frames.json is rewritten
atomically about once a second and at the end, listing only frames whose files are complete, so what
was recorded before a crash or an unplugged device stays a readable sequence.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sessions.readers.ctrack import depth_m_to_mm_u16
from sessions.sources.base import CameraIntrinsics, CapturedFrame, Source
from sessions.sources.capture import Capture, CaptureStats, Subscription

#: zlib level of the PNGs: lossless either way; 1 keeps a 640×480 frame pair near 10 ms to encode.
PNG_COMPRESSION = 1
#: frames.json is rewritten at most this often while recording (and always at the end).
FLUSH_INTERVAL_S = 1.0


def rotate_kinect(mm: np.ndarray) -> np.ndarray:
    """PTB's storage of Kinect millimetres: a 16-bit left-rotate by 3 (the inverse of ``ptb.unrotate_kinect``)."""
    r = mm.astype(np.uint16)
    return (r << np.uint16(3)) | (r >> np.uint16(13))


def _png(img: np.ndarray, what: str) -> bytes:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise ValueError(f"cannot encode {what} ({img.shape} {img.dtype}) as PNG")
    return buf.tobytes()


class PTBWriter:
    """Writes frames to ``out`` in PTB layout. Refuses a non-empty folder unless ``overwrite``."""

    def __init__(self, out: Path | str, intrinsics: CameraIntrinsics | None, *, source_uri: str = "",
                 source_info: dict[str, Any] | None = None, fmt: str = "", overwrite: bool = False) -> None:
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise ValueError(f"{self.out}: exists and is not a folder")
        if self.out.is_dir() and any(self.out.iterdir()):
            if not overwrite:
                raise ValueError(f"{self.out}: folder is not empty (use --overwrite to replace a recording)")
            for sub in ("rgb", "depth"):
                shutil.rmtree(self.out / sub, ignore_errors=True)
            (self.out / "frames.json").unlink(missing_ok=True)
        (self.out / "rgb").mkdir(parents=True, exist_ok=True)
        (self.out / "depth").mkdir(parents=True, exist_ok=True)
        self.intrinsics = intrinsics
        self.source_uri = source_uri
        self.source_info = dict(source_info or {})
        self.fmt = fmt
        self.timestamps_us: list[int] = []
        self.frame_ids: list[int] = []
        self.capture: dict[str, Any] = {}
        self._last_flush = 0.0

    def __len__(self) -> int:
        return len(self.frame_ids)

    def write(self, frame: CapturedFrame) -> None:
        ts_us = int(round(frame.timestamp_s * 1e6))
        if self.timestamps_us and ts_us < self.timestamps_us[-1]:
            raise ValueError(f"{self.source_uri}: frame {frame.frame_id} is timestamped before the previous one")
        h, w = frame.colour_bgr.shape[:2]
        depth = frame.depth_m if frame.depth_m is not None else np.zeros((h, w), np.float32)
        if depth.shape != (h, w):
            raise ValueError(f"{self.source_uri}: frame {frame.frame_id}: depth {depth.shape[1]}x{depth.shape[0]} "
                             f"is not registered to colour {w}x{h}")
        # Named by the time since the recording's first frame, as frames.json lists it (meta): a recording
        # started mid-stream (the Live tab's Record) has a first timestamp that is not 0.
        t0 = self.timestamps_us[0] if self.timestamps_us else ts_us
        name = f"{ts_us - t0}-{frame.frame_id}.png"
        depth_png = _png(rotate_kinect(depth_m_to_mm_u16(depth, frame.frame_id)), "depth")
        (self.out / "depth" / f"d-{name}").write_bytes(depth_png)
        (self.out / "rgb" / f"r-{name}").write_bytes(_png(frame.colour_bgr, "colour"))
        # Listed only once both files are complete: a crash leaves, at worst, unlisted files.
        self.timestamps_us.append(ts_us)
        self.frame_ids.append(frame.frame_id)
        now = time.perf_counter()
        if now - self._last_flush >= FLUSH_INTERVAL_S:
            self.flush()

    def meta(self) -> dict[str, Any]:
        n = len(self.frame_ids)
        t0 = self.timestamps_us[0] if n else 0
        # PTB's first frame is at time 0; keep the ids (file names) and shift the times.
        rel = [t - t0 for t in self.timestamps_us]
        k = self.intrinsics
        meta: dict[str, Any] = {
            "length": n, "imageTimestamp": rel, "imageFrameID": list(self.frame_ids),
            "depthTimestamp": rel, "depthFrameID": list(self.frame_ids),
        }
        if k is not None:
            meta["K"] = k.k.tolist()
        meta["format"] = self.fmt
        meta["ctrack"] = {
            "source": self.source_uri, "device": self.source_info,
            "intrinsics": None if k is None else {
                "origin": k.origin, "width": k.width, "height": k.height,
                "convention": "continuous pixel coordinates (pixel c spans [c, c+1))"},
            "first_timestamp_us": t0, "capture": self.capture,
        }
        return meta

    def flush(self) -> None:
        """Rewrite frames.json atomically (temporary file + rename); a no-op before the first frame, since a
        PTB frames.json needs length >= 1."""
        self._last_flush = time.perf_counter()
        if not self.frame_ids:
            return
        tmp = self.out / ".frames.json.tmp"
        tmp.write_text(json.dumps(self.meta()))
        os.replace(tmp, self.out / "frames.json")

    # Recorded files whose frame never got listed (a crash between the files and frames.json) are left:
    # the reader lists frames from frames.json, not from the folder.


@dataclass
class RecordingSummary:
    path: Path
    written: int
    dropped_by_writer: int
    """Frames the writer's queue had no room for (the disk fell behind)."""
    capture: CaptureStats
    write_error: str | None = None

    @property
    def error(self) -> str | None:
        return self.capture.error or self.write_error

    def line(self) -> str:
        c = self.capture
        drops = []
        if self.dropped_by_writer:
            drops.append(f"{self.dropped_by_writer} dropped: the disk writer fell behind")
        if c.source_gaps:
            drops.append(f"{c.source_gaps} dropped by the source")
        tail = f" ({'; '.join(drops)})" if drops else " (none dropped)"
        return f"recorded {self.written} of {c.frames} frame(s) at {c.fps:.1f} fps to {self.path}{tail}"


def run_writer(sub: Subscription, writer: PTBWriter, stop_on_error: Callable[[], None]) -> tuple[threading.Thread,
                                                                                               list[str]]:
    """Start the thread that drains ``sub`` into ``writer``; the returned list receives a write error, if any."""
    errors: list[str] = []

    def body() -> None:
        while True:
            frame = sub.get()
            if frame is None:
                break
            try:
                writer.write(frame)
            except (OSError, ValueError) as err:
                errors.append(f"{writer.out}: writing frame {frame.frame_id} failed ({err})")
                stop_on_error()
                break

    thread = threading.Thread(target=body, name=f"writer {writer.out}", daemon=True)
    thread.start()
    return thread, errors


def finish_recording(writer: PTBWriter, sub: Subscription, capture: Capture, write_error: str | None
                     ) -> RecordingSummary:
    """Close the recording: the counts go into frames.json with the last frames."""
    stats = capture.stats
    writer.capture = {"frames_from_source": stats.frames, "dropped_by_source": stats.source_gaps,
                      "dropped_by_writer": sub.dropped, "error": stats.error or write_error}
    writer.flush()
    return RecordingSummary(writer.out, len(writer), sub.dropped, stats, write_error)


def record(source: Source, out: Path | str, *, frames: int | None = None, seconds: float | None = None,
           queue_size: int = 90, overwrite: bool = False, writer: PTBWriter | None = None,
           on_tick: Callable[[CaptureStats, int, int], None] | None = None) -> RecordingSummary:
    """Record ``source`` into ``out`` until it ends, fails, ``frames``/``seconds`` is reached or Ctrl+C.

    Args:
        queue_size: frames the writer may fall behind before frames are dropped (90 = 3 s at 30 fps).
        writer: a writer to use instead of a new :class:`PTBWriter` (must write to ``out``).
        on_tick: called about once a second with (capture stats, frames written, frames dropped by the writer).
    Raises:
        SourceError: the source could not start (no package, no device); nothing is written then.
    """
    capture = Capture(source, max_frames=frames, max_seconds=seconds)
    sub = capture.subscribe(queue_size)
    capture.start()  # source errors raise here, before any folder is made
    try:
        if writer is None:
            writer = PTBWriter(out, source.intrinsics, source_uri=source.uri, source_info=source.info,
                               fmt=source.scheme, overwrite=overwrite)
    except BaseException:
        capture.stop()
        capture.join()
        raise
    thread, errors = run_writer(sub, writer, capture.stop)
    try:
        while not capture.join(1.0):
            if on_tick is not None:
                on_tick(capture.stats, len(writer), sub.dropped)
    except KeyboardInterrupt:
        capture.stop()
        capture.join()
    thread.join()
    return finish_recording(writer, sub, capture, errors[0] if errors else None)
