"""``realsense:[SERIAL]``: an Intel RealSense camera through ``pyrealsense2`` (``pip install 'ctrack[realsense]'``).

Depth (z16) and colour (bgr8) are streamed at 640×480, 30 fps; ``rs.align(rs.stream.color)`` maps each
depth frame onto the colour camera, and the depth units (``first_depth_sensor().get_depth_scale()``
metres per unit) become float metres. Intrinsics are the device's colour calibration; librealsense puts
pixel (0, 0)'s centre at 0 (its projection document), so 0.5 is added to reach ctrack's coordinates.
The device's frame number and timestamp (ms) are kept. Not run on hardware here: tested against a fake
with pyrealsense2's API shapes (tests/test_sources_devices.py).
"""

from __future__ import annotations

import importlib
import time
from typing import Any

import numpy as np

from sessions.readers._common import depth_units_to_m
from sessions.sources.base import CameraIntrinsics, CapturedFrame, Source, SourceError, missing_package, unplugged

WIDTH, HEIGHT, FPS = 640, 480, 30


class RealSenseSource(Source):
    scheme = "realsense"

    def __init__(self, serial: str = "", uri: str | None = None) -> None:
        super().__init__(uri or f"realsense:{serial}")
        self.serial = serial
        self.fps = float(FPS)
        self._rs: Any = None
        self._pipeline: Any = None
        self._align: Any = None
        self._units_per_m = 1000.0
        self._count = 0
        self._t0_ms: float | None = None

    def open(self) -> None:
        try:
            rs = importlib.import_module("pyrealsense2")
        except ImportError:
            raise missing_package(self.scheme, "pyrealsense2", "realsense") from None
        self._rs = rs
        serials = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
        if not serials:
            raise SourceError("realsense: no RealSense device connected")
        if self.serial and self.serial not in serials:
            raise SourceError(f"realsense: no device with serial {self.serial} (connected: {', '.join(serials)})")
        config = rs.config()
        if self.serial:
            config.enable_device(self.serial)
        config.enable_stream(rs.stream.depth, WIDTH, HEIGHT, rs.format.z16, FPS)
        config.enable_stream(rs.stream.color, WIDTH, HEIGHT, rs.format.bgr8, FPS)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(config)
        except RuntimeError as err:
            raise SourceError(f"realsense: cannot start streaming ({err})") from None
        self._pipeline = pipeline
        device = profile.get_device()
        scale = float(device.first_depth_sensor().get_depth_scale())
        self._units_per_m = 1.0 / scale
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = CameraIntrinsics(float(intr.fx), float(intr.fy), float(intr.ppx) + 0.5, float(intr.ppy) + 0.5,
                                           int(intr.width), int(intr.height), "device calibration")
        self.info = {"device": str(device.get_info(rs.camera_info.name)),
                     "serial": str(device.get_info(rs.camera_info.serial_number)),
                     "depth_scale_m": scale, "registration": "rs.align to colour"}
        self._align = rs.align(rs.stream.color)
        self._count = 0
        self._t0_ms = None

    def read(self, timeout_s: float = 5.0) -> CapturedFrame | None:
        if self._pipeline is None:
            raise SourceError(f"{self.uri}: read before open")
        deadline = time.perf_counter() + timeout_s
        while True:
            left_ms = max(int((deadline - time.perf_counter()) * 1000), 1)
            try:
                frames = self._pipeline.wait_for_frames(left_ms)
            except RuntimeError:
                raise unplugged(self.scheme, timeout_s, self._count) from None
            aligned = self._align.process(frames)
            depth, colour = aligned.get_depth_frame(), aligned.get_color_frame()
            if depth and colour:
                break
            if time.perf_counter() >= deadline:  # framesets without both streams (start-up) for too long
                raise unplugged(self.scheme, timeout_s, self._count)
        received = time.perf_counter()
        ts_ms = float(colour.get_timestamp())
        if self._t0_ms is None:
            self._t0_ms = ts_ms
        # get_data() views the SDK's buffer, which it reuses: copy before the frame is released.
        colour_bgr = np.array(np.asanyarray(colour.get_data()), dtype=np.uint8, copy=True)
        depth_m = depth_units_to_m(np.asanyarray(depth.get_data()), self._units_per_m)
        self._count += 1
        return CapturedFrame(index=self._count - 1, frame_id=int(colour.get_frame_number()),
                             timestamp_s=(ts_ms - self._t0_ms) / 1000.0, colour_bgr=colour_bgr, depth_m=depth_m,
                             received_s=received)

    def close(self) -> None:
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            except RuntimeError:
                pass  # already stopped (the device went away)
            self._pipeline = None
