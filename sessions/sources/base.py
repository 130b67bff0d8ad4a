"""What every frame source gives: frames with camera timestamps, the colour camera's intrinsics, one-line errors.

Conventions (as for :mod:`sessions.frames`): colour is H×W×3 uint8 BGR; depth is H×W float32 metres,
registered to the colour camera (pixel (r, c) of the depth image sees what colour pixel (r, c) sees),
0.0 = no reading. Intrinsics are in ctrack's continuous pixel coordinates (pixel c spans [c, c+1),
the coordinates boxes use), so a centred principal point is (W/2, H/2), as in PTB's frames.json.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt


class SourceError(RuntimeError):
    """A source that cannot start or stopped delivering: one line naming the source and what to do."""


def missing_package(scheme: str, module: str, extra: str) -> SourceError:
    return SourceError(f"{scheme}: the Python package {module!r} is not installed "
                       f"(pip install 'ctrack[{extra}]')")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the colour camera (which depth is registered to), continuous pixel coordinates.

    ``origin`` says where the numbers came from ("device calibration", "field of view", "nominal
    Kinect v1", "sequence"): a nominal value is good to a few percent, not a calibration.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    origin: str = "unknown"

    @property
    def k(self) -> npt.NDArray[np.float64]:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_k(cls, k: Any, width: int, height: int, origin: str) -> CameraIntrinsics:
        m = np.asarray(k, dtype=np.float64)
        return cls(float(m[0, 0]), float(m[1, 1]), float(m[0, 2]), float(m[1, 2]), int(width), int(height), origin)

    @classmethod
    def from_fov(cls, hfov_rad: float, vfov_rad: float, width: int, height: int, origin: str) -> CameraIntrinsics:
        """f = (W/2) / tan(hfov/2), principal point at the image centre (what OpenNI reports and PTB used)."""
        fx = (width / 2.0) / np.tan(hfov_rad / 2.0)
        fy = (height / 2.0) / np.tan(vfov_rad / 2.0)
        return cls(float(fx), float(fy), width / 2.0, height / 2.0, int(width), int(height), origin)


@dataclass(frozen=True)
class CapturedFrame:
    """One frame as a source delivered it.

    ``frame_id``: the device's own frame number (a gap means the device or driver dropped frames).
    ``timestamp_s``: camera time in seconds (device clock where the SDK gives one, else host time),
    relative to the source's first frame. ``received_s``: ``time.perf_counter()`` when the host got
    the frame, the reference for latencies.
    """

    index: int
    frame_id: int
    timestamp_s: float
    colour_bgr: npt.NDArray[np.uint8]
    depth_m: npt.NDArray[np.float32] | None
    received_s: float


class Source(abc.ABC):
    """A camera, or a recording played as one. ``open`` starts streaming; ``read`` blocks for the next frame.

    ``read`` returns None at the end of a finite stream (a replay) and raises :class:`SourceError`
    when a device stops delivering (unplugged: no frame within ``timeout_s``).
    """

    #: URI scheme ("realsense", "openni", "freenect", "replay").
    scheme: str = ""

    def __init__(self, uri: str) -> None:
        self.uri = uri
        self.intrinsics: CameraIntrinsics | None = None
        self.fps: float = 30.0
        #: Free-form facts for the recording's frames.json (device name, serial, depth units, ...).
        self.info: dict[str, Any] = {}

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def read(self, timeout_s: float = 5.0) -> CapturedFrame | None: ...

    def close(self) -> None:  # noqa: B027 - a source without resources needs nothing here
        """Stop streaming and release the device (idempotent)."""

    def __enter__(self) -> Source:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def unplugged(scheme: str, timeout_s: float, frames: int) -> SourceError:
    return SourceError(f"{scheme}: no frame for {timeout_s:g} s after {frames} frame(s) (device unplugged or "
                       f"stalled)")
