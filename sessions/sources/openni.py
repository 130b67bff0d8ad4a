"""``openni:[URI]``: an OpenNI2 device (Kinect v1, Asus Xtion, Orbbec) through the ``openni`` package
(``pip install 'ctrack[openni]'``; the OpenNI2 runtime, libOpenNI2.so, must be installed too).

Streams colour RGB888 and depth DEPTH_1_MM at 640×480, 30 fps, with the device's own depth-to-colour
registration (``IMAGE_REGISTRATION_DEPTH_TO_COLOR``) and depth/colour frame sync on. A device that
cannot register depth to colour is refused (its depth pixels would not be the colour pixels).
Intrinsics come from the colour stream's field of view with the principal point at the centre — what
OpenNI reports, and how PTB's frames.json ``K`` was made. An empty URI opens any device. The colour
frame's ``frameIndex`` and ``timestamp`` (µs) are kept. Not run on hardware here: tested against a fake
with the ``openni.openni2`` API shapes (tests/test_sources_devices.py).
"""

from __future__ import annotations

import importlib
import time
from typing import Any

import cv2
import numpy as np

from sessions.readers._common import depth_units_to_m
from sessions.sources.base import CameraIntrinsics, CapturedFrame, Source, SourceError, missing_package, unplugged

WIDTH, HEIGHT, FPS = 640, 480, 30


class OpenNISource(Source):
    scheme = "openni"

    def __init__(self, device_uri: str = "", uri: str | None = None) -> None:
        super().__init__(uri or f"openni:{device_uri}")
        self.device_uri = device_uri
        self.fps = float(FPS)
        self._ni: Any = None
        self._device: Any = None
        self._colour: Any = None
        self._depth: Any = None
        self._count = 0
        self._t0_us: int | None = None

    def open(self) -> None:
        try:
            openni2 = importlib.import_module("openni.openni2")
        except ImportError:
            raise missing_package(self.scheme, "openni", "openni") from None
        self._ni = openni2
        try:
            openni2.initialize()
        except Exception as err:  # openni.utils.InitializationError: the runtime library was not found
            first = str(err).splitlines()[0].rstrip(" :") if str(err) else type(err).__name__
            raise SourceError(f"openni: the OpenNI2 runtime could not be loaded ({first}; set OPENNI2_REDIST to the "
                              f"folder holding libOpenNI2.so)") from None
        try:
            device = openni2.Device(self.device_uri.encode()) if self.device_uri else openni2.Device.open_any()
        except Exception as err:  # openni.utils.OpenNIError
            what = f"device {self.device_uri!r}" if self.device_uri else "any device"
            raise SourceError(f"openni: cannot open {what} ({err}); is it plugged in?") from None
        self._device = device
        if not device.is_image_registration_mode_supported(openni2.IMAGE_REGISTRATION_DEPTH_TO_COLOR):
            raise SourceError("openni: this device cannot register depth to colour")
        colour, depth = device.create_color_stream(), device.create_depth_stream()
        if colour is None or depth is None:
            raise SourceError("openni: the device has no " + ("colour" if colour is None else "depth") + " sensor")
        colour.configure_mode(WIDTH, HEIGHT, FPS, openni2.PIXEL_FORMAT_RGB888)
        depth.configure_mode(WIDTH, HEIGHT, FPS, openni2.PIXEL_FORMAT_DEPTH_1_MM)
        device.set_image_registration_mode(openni2.IMAGE_REGISTRATION_DEPTH_TO_COLOR)
        device.set_depth_color_sync_enabled(True)
        colour.start()
        depth.start()
        self._colour, self._depth = colour, depth
        self.intrinsics = CameraIntrinsics.from_fov(colour.get_horizontal_fov(), colour.get_vertical_fov(), WIDTH, HEIGHT,
                                                    "field of view")
        info = device.get_device_info()
        self.info = {"device": _text(info.name), "vendor": _text(info.vendor), "device_uri": _text(info.uri),
                     "registration": "OpenNI2 depth to colour"}
        self._count = 0
        self._t0_us = None

    def _next(self, stream: Any, timeout_s: float) -> Any:
        if self._ni.wait_for_any_stream([stream], timeout_s) is None:
            raise unplugged(self.scheme, timeout_s, self._count)
        return stream.read_frame()

    def read(self, timeout_s: float = 5.0) -> CapturedFrame | None:
        if self._colour is None:
            raise SourceError(f"{self.uri}: read before open")
        try:
            cf = self._next(self._colour, timeout_s)
            df = self._next(self._depth, timeout_s)
        except SourceError:
            raise
        except Exception as err:  # OpenNIError from a device that went away
            raise SourceError(f"openni: reading a frame failed after {self._count} frame(s) ({err})") from None
        received = time.perf_counter()
        rgb = np.frombuffer(cf.get_buffer_as_uint8(), dtype=np.uint8)
        rgb = rgb.reshape(cf.height, cf.stride // 3 if cf.stride else cf.width, 3)[:, : cf.width]
        mm = np.frombuffer(df.get_buffer_as_uint16(), dtype=np.uint16)
        mm = mm.reshape(df.height, df.stride // 2 if df.stride else df.width)[:, : df.width]
        # A new array (the SDK's buffer is released below); OpenCV keeps the dtype.
        colour_bgr = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), dtype=np.uint8)
        depth_m = depth_units_to_m(mm, 1000.0)
        if self._t0_us is None:
            self._t0_us = int(cf.timestamp)
        frame = CapturedFrame(index=self._count, frame_id=int(cf.frameIndex),
                              timestamp_s=(int(cf.timestamp) - self._t0_us) / 1e6, colour_bgr=colour_bgr,
                              depth_m=depth_m, received_s=received)
        self._count += 1
        return frame

    def close(self) -> None:
        for stream in (self._colour, self._depth):
            if stream is not None:
                try:
                    stream.stop()
                except Exception:  # noqa: BLE001 - a device that went away cannot be stopped; nothing to keep
                    pass
        self._colour = self._depth = None
        if self._ni is not None:
            self._ni.unload()
            self._ni = None


def _text(value: Any) -> str:
    return value.decode(errors="replace") if isinstance(value, bytes) else str(value)
