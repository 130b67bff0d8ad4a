"""The device adapters against fakes of their SDKs (no camera here).

Each fake has the shape of the real Python API it stands for — pyrealsense2's pipeline/config/align/
frames, openni.openni2's Device/VideoStream/VideoFrame (ctypes buffers, ``stride`` in bytes),
libfreenect's ``sync_get_video``/``sync_get_depth`` returning ``(array, timestamp)`` or None — and
delivers registered depth **only** when the adapter asked for registration, in device units the
adapter must scale, and colour in the SDK's channel order; so a test passes only if the adapter
registers, scales and reorders. Then each adapter records through ``record()`` and the PTB reader
reads the result back.
"""

from __future__ import annotations

import ctypes
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sessions.readers import open_sequence
from sessions.sources import SourceError, open_source, record

W, H = 640, 480


def scene(i: int) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8, depth mm uint16) of frame i: a red square moving right over a blue background."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 2] = 200
    rgb[100:160, 50 + 10 * i : 110 + 10 * i] = (255, 0, 0)
    mm = np.full((H, W), 2000, np.uint16)
    mm[100:160, 50 + 10 * i : 110 + 10 * i] = 1200
    mm[:, :8] = 0  # no reading
    return rgb, mm


UNREGISTERED_SHIFT = 25  # px: depth seen from the IR camera, before registration


def unregistered(mm: np.ndarray) -> np.ndarray:
    return np.roll(mm, UNREGISTERED_SHIFT, axis=1)


def check_frame(frame: Any, i: int, metres_per_mm: float = 0.001) -> None:
    rgb, mm = scene(i)
    assert frame.colour_bgr.shape == (H, W, 3) and frame.colour_bgr.dtype == np.uint8
    assert np.array_equal(frame.colour_bgr, rgb[..., ::-1]), "colour must be BGR"
    assert frame.depth_m.dtype == np.float32
    assert np.allclose(frame.depth_m, mm * metres_per_mm), "depth must be registered to colour, in metres"
    assert np.all(frame.depth_m[:, :8] == 0.0)


# ------------------------------------------------------------------ pyrealsense2


def fake_pyrealsense2(*, serials: tuple[str, ...] = ("817612070123",), frames: int = 5,
                      depth_scale: float = 0.00025) -> types.ModuleType:
    rs = types.ModuleType("pyrealsense2")
    rs.stream = types.SimpleNamespace(depth="stream.depth", color="stream.color")
    rs.format = types.SimpleNamespace(z16="format.z16", bgr8="format.bgr8")
    rs.camera_info = types.SimpleNamespace(serial_number="camera_info.serial_number", name="camera_info.name")
    units_per_mm = 0.001 / depth_scale
    rs.started: list[Any] = []

    class device:
        def __init__(self, serial: str) -> None:
            self.serial = serial

        def get_info(self, key: str) -> str:
            return {rs.camera_info.serial_number: self.serial, rs.camera_info.name: "Intel RealSense D435"}[key]

        def first_depth_sensor(self) -> Any:
            return types.SimpleNamespace(get_depth_scale=lambda: depth_scale)

    class context:
        def query_devices(self) -> list[device]:
            return [device(s) for s in serials]

    class config:
        def __init__(self) -> None:
            self.streams: list[tuple[Any, ...]] = []
            self.serial: str | None = None

        def enable_device(self, serial: str) -> None:
            self.serial = serial

        def enable_stream(self, stream: str, width: int, height: int, fmt: str, fps: int) -> None:
            self.streams.append((stream, width, height, fmt, fps))

    class frame:
        def __init__(self, data: np.ndarray, number: int, ts_ms: float) -> None:
            self._data, self._number, self._ts = data, number, ts_ms

        def get_data(self) -> memoryview:
            return memoryview(self._data)  # a buffer, as pyrealsense2's BufData

        def get_frame_number(self) -> int:
            return self._number

        def get_timestamp(self) -> float:
            return self._ts

        def __bool__(self) -> bool:
            return True

    class frameset:
        def __init__(self, i: int, registered: bool) -> None:
            rgb, mm = scene(i)
            d = (mm * units_per_mm).astype(np.uint16)
            self.depth = frame(d if registered else unregistered(d), 1000 + i, 5000.0 + 33.3 * i)
            self.color = frame(np.ascontiguousarray(rgb[..., ::-1]), 1000 + i, 5000.0 + 33.3 * i)

        def get_depth_frame(self) -> frame:
            return self.depth

        def get_color_frame(self) -> frame:
            return self.color

    class align:
        def __init__(self, to: str) -> None:
            assert to == rs.stream.color
            self.to = to

        def process(self, frames: frameset) -> frameset:
            return frameset(frames.i, registered=True)

    class profile:
        def __init__(self, serial: str) -> None:
            self.serial = serial

        def get_device(self) -> device:
            return device(self.serial)

        def get_stream(self, stream: str) -> Any:
            intr = types.SimpleNamespace(fx=615.2, fy=615.9, ppx=321.4, ppy=238.7, width=W, height=H, model="none",
                                         coeffs=[0.0] * 5)
            vsp = types.SimpleNamespace(get_intrinsics=lambda: intr, intrinsics=intr)
            return types.SimpleNamespace(as_video_stream_profile=lambda: vsp)

    class pipeline:
        def __init__(self) -> None:
            self.i = 0
            self.stopped = False

        def start(self, cfg: config) -> profile:
            assert {s[0] for s in cfg.streams} == {rs.stream.depth, rs.stream.color}
            assert (rs.stream.depth, W, H, rs.format.z16, 30) in cfg.streams
            assert (rs.stream.color, W, H, rs.format.bgr8, 30) in cfg.streams
            serial = cfg.serial or serials[0]
            rs.started.append(serial)
            return profile(serial)

        def wait_for_frames(self, timeout_ms: int = 5000) -> frameset:
            if self.i >= frames:
                raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
            fs = frameset(self.i, registered=False)
            fs.i = self.i
            self.i += 1
            return fs

        def stop(self) -> None:
            self.stopped = True

    rs.context, rs.config, rs.pipeline, rs.align = context, config, pipeline, align
    return rs


def test_realsense_streams_aligned_depth_in_metres_and_device_intrinsics(monkeypatch: pytest.MonkeyPatch) -> None:
    rs = fake_pyrealsense2()
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    src = open_source("realsense:")
    src.open()
    k = src.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy, k.origin) == (615.2, 615.9, 321.9, 239.2, "device calibration")
    assert src.info["serial"] == "817612070123" and src.info["depth_scale_m"] == 0.00025
    for i in range(3):
        f = src.read()
        check_frame(f, i)
        assert f.frame_id == 1000 + i and f.timestamp_s == pytest.approx(0.0333 * i)
    src.close()


def test_realsense_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # what an import of a missing package does
    with pytest.raises(SourceError, match=r"realsense: the Python package 'pyrealsense2' is not installed "
                                          r"\(pip install 'ctrack\[realsense\]'\)"):
        open_source("realsense:").open()
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_pyrealsense2(serials=()))
    with pytest.raises(SourceError, match="^realsense: no RealSense device connected$"):
        open_source("realsense:").open()
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_pyrealsense2(serials=("111", "222")))
    with pytest.raises(SourceError, match=r"no device with serial 333 \(connected: 111, 222\)"):
        open_source("realsense:333").open()
    rs = fake_pyrealsense2(serials=("111", "222"))
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    open_source("realsense:222").open()
    assert rs.started == ["222"]


def test_realsense_unplugged_mid_recording_keeps_the_frames(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_pyrealsense2(frames=4))
    summary = record(open_source("realsense:"), tmp_path / "rec")
    assert summary.written == 4
    assert summary.error == "realsense: no frame for 5 s after 4 frame(s) (device unplugged or stalled)"
    seq = open_sequence(tmp_path / "rec")
    assert len(seq) == 4 and np.allclose(seq.K, [[615.2, 0, 321.9], [0, 615.9, 239.2], [0, 0, 1]])
    rgb, mm = scene(3)
    assert np.array_equal(seq.load_colour(3), rgb[..., ::-1])
    assert np.allclose(seq.load_depth(3), mm / 1000.0)


# ------------------------------------------------------------------ openni (openni.openni2)


def fake_openni(*, devices: int = 1, frames: int = 5, registration_supported: bool = True,
                runtime: bool = True) -> tuple[types.ModuleType, types.ModuleType]:
    pkg = types.ModuleType("openni")
    ni = types.ModuleType("openni.openni2")
    pkg.openni2 = ni
    ni.SENSOR_COLOR, ni.SENSOR_DEPTH = "ONI_SENSOR_COLOR", "ONI_SENSOR_DEPTH"
    ni.PIXEL_FORMAT_RGB888, ni.PIXEL_FORMAT_DEPTH_1_MM = "ONI_PIXEL_FORMAT_RGB888", "ONI_PIXEL_FORMAT_DEPTH_1_MM"
    ni.IMAGE_REGISTRATION_DEPTH_TO_COLOR = "ONI_IMAGE_REGISTRATION_DEPTH_TO_COLOR"
    ni.IMAGE_REGISTRATION_OFF = "ONI_IMAGE_REGISTRATION_OFF"
    ni.state = {"initialized": False, "unloaded": False}

    class InitializationError(Exception):
        pass

    class OpenNIError(Exception):
        pass

    def initialize(dll_directories: Any = None) -> None:
        if not runtime:
            raise InitializationError("OpenNI2 could not be loaded:\n    /usr/lib/libOpenNI2.so: file does not exist")
        ni.state["initialized"] = True

    def unload() -> None:
        ni.state["unloaded"] = True

    class VideoFrame:
        """OniFrame's fields as attributes; buffers are ctypes arrays over the frame's data."""

        def __init__(self, data: np.ndarray, index: int, ts_us: int) -> None:
            self.width, self.height = data.shape[1], data.shape[0]
            self.stride = data.strides[0]
            self.frameIndex, self.timestamp = index, ts_us
            self.dataSize = data.nbytes
            self._raw = data.tobytes()

        def get_buffer_as_uint8(self) -> Any:
            return (ctypes.c_uint8 * self.dataSize).from_buffer_copy(self._raw)

        def get_buffer_as_uint16(self) -> Any:
            return (ctypes.c_uint16 * (self.dataSize // 2)).from_buffer_copy(self._raw)

    class VideoStream:
        def __init__(self, device: Device, sensor_type: str) -> None:
            self.device, self.sensor_type = device, sensor_type
            self.mode: tuple[Any, ...] | None = None
            self.i, self.started = 0, False

        def configure_mode(self, width: int, height: int, fps: int, pixel_format: str) -> None:
            self.mode = (width, height, fps, pixel_format)

        def start(self) -> None:
            self.started = True

        def stop(self) -> None:
            self.started = False

        def get_horizontal_fov(self) -> float:
            return 1.0144686707575

        def get_vertical_fov(self) -> float:
            return 0.7898094353

        def available(self) -> bool:
            return self.started and self.i < frames

        def read_frame(self) -> VideoFrame:
            rgb, mm = scene(self.i)
            if self.sensor_type == ni.SENSOR_COLOR:
                assert self.mode == (W, H, 30, ni.PIXEL_FORMAT_RGB888)
                data = rgb
            else:
                assert self.mode == (W, H, 30, ni.PIXEL_FORMAT_DEPTH_1_MM)
                registered = self.device.registration == ni.IMAGE_REGISTRATION_DEPTH_TO_COLOR
                data = mm if registered else unregistered(mm)
            f = VideoFrame(data, 7 + self.i, 1_000_000 + 33_333 * self.i)
            self.i += 1
            return f

    class Device:
        def __init__(self, uri: bytes | None, mode: Any = None) -> None:
            if devices == 0 or (uri is not None and uri != b"usb://1d27/0601@2/3"):
                raise OpenNIError("DeviceOpen using default: no devices found")
            self.uri = uri or b"usb://1d27/0601@2/3"
            self.registration = ni.IMAGE_REGISTRATION_OFF

        @classmethod
        def open_any(cls) -> Device:
            return cls(None)

        def get_device_info(self) -> Any:
            return types.SimpleNamespace(uri=self.uri, vendor=b"PrimeSense", name=b"PS1080", usbVendorId=0x1D27,
                                         usbProductId=0x0601)

        def is_image_registration_mode_supported(self, mode: str) -> bool:
            return registration_supported

        def set_image_registration_mode(self, mode: str) -> None:
            self.registration = mode

        def set_depth_color_sync_enabled(self, enable: bool) -> None:
            self.sync = enable

        def create_color_stream(self) -> VideoStream:
            return VideoStream(self, ni.SENSOR_COLOR)

        def create_depth_stream(self) -> VideoStream:
            return VideoStream(self, ni.SENSOR_DEPTH)

    def wait_for_any_stream(streams: list[VideoStream], timeout: float | None = None) -> VideoStream | None:
        ready = [s for s in streams if s.available()]
        return ready[0] if ready else None

    ni.initialize, ni.unload, ni.Device, ni.wait_for_any_stream = initialize, unload, Device, wait_for_any_stream
    return pkg, ni


def install_openni(monkeypatch: pytest.MonkeyPatch, **kwargs: Any) -> types.ModuleType:
    pkg, ni = fake_openni(**kwargs)
    monkeypatch.setitem(sys.modules, "openni", pkg)
    monkeypatch.setitem(sys.modules, "openni.openni2", ni)
    return ni


def test_openni_registers_depth_to_colour_and_takes_intrinsics_from_the_fov(monkeypatch: pytest.MonkeyPatch) -> None:
    ni = install_openni(monkeypatch)
    src = open_source("openni:")
    src.open()
    k = src.intrinsics
    # PTB's frames.json K for the same field of view: f = 575.8157496, principal point (320, 240).
    assert k.fx == pytest.approx(575.8157, abs=1e-3) and (k.cx, k.cy, k.origin) == (320.0, 240.0, "field of view")
    assert src.info["device"] == "PS1080" and src.info["device_uri"] == "usb://1d27/0601@2/3"
    for i in range(3):
        f = src.read()
        check_frame(f, i)
        assert f.frame_id == 7 + i and f.timestamp_s == pytest.approx(0.033333 * i)
    src.close()
    assert ni.state["unloaded"]


def test_openni_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "openni", None)
    monkeypatch.setitem(sys.modules, "openni.openni2", None)
    with pytest.raises(SourceError, match=r"openni: the Python package 'openni' is not installed"):
        open_source("openni:").open()
    install_openni(monkeypatch, runtime=False)
    with pytest.raises(SourceError, match=r"the OpenNI2 runtime could not be loaded \(OpenNI2 could not be loaded; "
                                          r"set OPENNI2_REDIST") as info:
        open_source("openni:").open()
    assert "\n" not in str(info.value)
    install_openni(monkeypatch, devices=0)
    with pytest.raises(SourceError, match=r"openni: cannot open any device .*is it plugged in\?"):
        open_source("openni:").open()
    install_openni(monkeypatch)
    with pytest.raises(SourceError, match=r"cannot open device 'usb://other'"):
        open_source("openni:usb://other").open()
    open_source("openni:usb://1d27/0601@2/3").open()
    install_openni(monkeypatch, registration_supported=False)
    with pytest.raises(SourceError, match="cannot register depth to colour"):
        open_source("openni:").open()


def test_openni_unplugged_mid_recording_keeps_the_frames(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    install_openni(monkeypatch, frames=3)
    summary = record(open_source("openni:"), tmp_path / "rec")
    assert summary.written == 3 and summary.error.startswith("openni: no frame for 5 s after 3 frame(s)")
    seq = open_sequence(tmp_path / "rec")
    assert len(seq) == 3 and seq.K[0, 0] == pytest.approx(575.8157, abs=1e-3)
    assert np.allclose(seq.load_depth(2), scene(2)[1] / 1000.0)


# ------------------------------------------------------------------ freenect (libfreenect's sync wrapper)


def fake_freenect(*, frames: int = 5, present: bool = True) -> types.ModuleType:
    fn = types.ModuleType("freenect")
    fn.VIDEO_RGB, fn.VIDEO_IR_8BIT = 0, 2
    fn.DEPTH_11BIT, fn.DEPTH_10BIT, fn.DEPTH_REGISTERED, fn.DEPTH_MM = 0, 1, 4, 5
    fn.calls = {"video": 0, "depth": 0, "stopped": False}

    def sync_get_video(index: int = 0, format: int = fn.VIDEO_RGB) -> tuple[np.ndarray, int] | None:  # noqa: A002
        if not present or index != 0 or fn.calls["video"] >= frames:
            return None  # the wrapper prints "Error: Can't open device..." and returns None
        assert format == fn.VIDEO_RGB
        fn.calls["video"] += 1
        return scene(fn.calls["video"] - 1)[0], 123456 + fn.calls["video"]

    def sync_get_depth(index: int = 0, format: int = fn.DEPTH_11BIT) -> tuple[np.ndarray, int] | None:  # noqa: A002
        if not present or index != 0 or fn.calls["depth"] >= frames:
            return None
        fn.calls["depth"] += 1
        mm = scene(fn.calls["depth"] - 1)[1]
        # DEPTH_REGISTERED: millimetres in the RGB camera's frame; anything else is not what the adapter needs.
        return (mm if format == fn.DEPTH_REGISTERED else unregistered(mm)), 654321

    def sync_stop() -> None:
        fn.calls["stopped"] = True

    fn.sync_get_video, fn.sync_get_depth, fn.sync_stop = sync_get_video, sync_get_depth, sync_stop
    return fn


def test_freenect_registered_depth_and_nominal_intrinsics(monkeypatch: pytest.MonkeyPatch) -> None:
    fn = fake_freenect()
    monkeypatch.setitem(sys.modules, "freenect", fn)
    src = open_source("freenect:0")
    src.open()
    assert src.intrinsics.origin == "nominal Kinect v1" and (src.intrinsics.fx, src.intrinsics.cx) == (525.0, 320.0)
    frames = [src.read() for _ in range(3)]
    for i, f in enumerate(frames):
        check_frame(f, i)
    assert [f.frame_id for f in frames] == [0, 1, 2]
    assert frames[0].timestamp_s == 0.0 and frames[2].timestamp_s > frames[1].timestamp_s
    src.close()
    assert fn.calls["stopped"]


def test_freenect_errors(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "freenect", None)
    with pytest.raises(SourceError, match=r"freenect: the Python package 'freenect' is not installed "
                                          r"\(pip install 'ctrack\[freenect\]'\)"):
        open_source("freenect:").open()
    monkeypatch.setitem(sys.modules, "freenect", fake_freenect(present=False))
    with pytest.raises(SourceError, match=r"^freenect: no Kinect at index 0"):
        record(open_source("freenect:"), tmp_path / "none")
    monkeypatch.setitem(sys.modules, "freenect", fake_freenect(frames=4))
    summary = record(open_source("freenect:"), tmp_path / "rec")
    assert summary.written == 4 and summary.error == ("freenect: the Kinect at index 0 stopped delivering after 4 "
                                                      "frame(s) (unplugged?)")
    assert len(open_sequence(tmp_path / "rec")) == 4
