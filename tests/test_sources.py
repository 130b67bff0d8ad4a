"""Sources, capture and recording, driven by ``replay:`` (what CI has instead of a camera)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from sessions.frames import Frame, GroundTruth
from sessions.readers import PTBSequence, open_sequence, write_sequence
from sessions.sources import Capture, SourceError, open_source, parse_replay, record
from sessions.sources.base import CapturedFrame, Source
from sessions.sources.record import PTBWriter
from sessions.sources.replay import ReplaySource

W, H = 64, 48
KINECT = {"fx_px": 60.0, "fy_px": 61.0, "cx_px": 32.0, "cy_px": 24.5}


def tiny_sequence(tmp_path: Path, n: int = 24, fps: float = 30.0) -> Path:
    """n frames of random colour and millimetre-exact depth (so a round trip through mm PNGs is exact)."""
    rng = np.random.default_rng(7)
    frames = []
    for i in range(n):
        colour = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        mm = rng.integers(400, 4000, (H, W)).astype(np.float64)
        mm[rng.random((H, W)) < 0.1] = 0  # holes
        frames.append(Frame(i, colour, (mm / 1000.0).astype(np.float32), i / fps, GroundTruth.box(10, 10, 8, 8)))
    return write_sequence(tmp_path / "tiny", "tiny", fps, frames, colour_ext=".png", source={"kinect": KINECT})


class ListSource(Source):
    """Frames from a list, as fast as they are read (a camera faster than any consumer)."""

    scheme = "list"

    def __init__(self, frames: list[CapturedFrame], fail_after: int | None = None) -> None:
        super().__init__("list:")
        self.frames, self.fail_after, self.pos = frames, fail_after, 0
        self.closed = False

    def open(self) -> None:
        self.pos = 0

    def read(self, timeout_s: float = 5.0) -> CapturedFrame | None:
        if self.fail_after is not None and self.pos == self.fail_after:
            raise SourceError("list: device unplugged")
        if self.pos >= len(self.frames):
            return None
        self.pos += 1
        return self.frames[self.pos - 1]

    def close(self) -> None:
        self.closed = True


def captured(n: int, ids: list[int] | None = None) -> list[CapturedFrame]:
    ids = list(range(n)) if ids is None else ids
    return [CapturedFrame(i, fid, fid / 30.0, np.full((H, W, 3), fid % 256, np.uint8), np.full((H, W), 1.0, np.float32),
                          time.perf_counter()) for i, fid in enumerate(ids)]


# ------------------------------------------------------------------ URIs


@pytest.mark.parametrize("rest, expected", [
    ("/data/seq", ("/data/seq", None)),
    ("/data/seq@15", ("/data/seq", 15.0)),
    ("/data/a@b/seq", ("/data/a@b/seq", None)),
    ("synth:note:3@7.5", ("synth:note:3", 7.5)),
])
def test_parse_replay(rest: str, expected: tuple[str, float | None]) -> None:
    assert parse_replay(rest) == expected


@pytest.mark.parametrize("uri, message", [
    ("webcam:0", "expected one of openni:, realsense:, freenect:, replay:"),
    ("/dev/video0", "expected one of"),
    ("replay:", "expected replay:DIR"),
    ("replay:/x@0", "frame rate must be a positive number"),
    ("replay:/x@-3", "frame rate must be a positive number"),
    ("freenect:one", "integer index"),
])
def test_bad_uris_are_one_line(uri: str, message: str) -> None:
    with pytest.raises(SourceError, match=message) as info:
        open_source(uri)
    assert "\n" not in str(info.value)


def test_device_uris_name_their_adapters() -> None:
    assert type(open_source("realsense:123")).__name__ == "RealSenseSource"
    assert open_source("realsense:123").serial == "123"
    assert type(open_source("openni:")).__name__ == "OpenNISource"
    assert open_source("freenect:").index == 0 and open_source("freenect:2").index == 2


# ------------------------------------------------------------------ replay


def test_replay_delivers_every_frame_with_its_timestamp_and_the_sequence_intrinsics(tmp_path: Path) -> None:
    seq = open_sequence(tiny_sequence(tmp_path, n=6))
    src = open_source(f"replay:{seq.path}@20")
    assert src.intrinsics is not None and (src.intrinsics.fx, src.intrinsics.cy) == (60.0, 24.5)
    src.open()
    t0 = time.perf_counter()
    got = [src.read() for _ in range(6)]
    elapsed = time.perf_counter() - t0
    assert src.read() is None
    assert [f.frame_id for f in got] == list(range(6))
    assert [f.timestamp_s for f in got] == pytest.approx([i / 20 for i in range(6)])
    assert np.array_equal(got[3].colour_bgr, seq.load_colour(3)) and np.array_equal(got[3].depth_m, seq.load_depth(3))
    assert elapsed >= 5 / 20 - 0.01  # paced like a camera, not as fast as decoding goes


def test_replay_read_late_skips_to_the_newest_frame_due(tmp_path: Path) -> None:
    seq = open_sequence(tiny_sequence(tmp_path, n=24))
    src = ReplaySource(seq, fps=50.0)
    src.open()
    assert src.read().frame_id == 0
    time.sleep(0.2)  # ten frame intervals pass while the reader is busy
    late = src.read()
    assert late.frame_id >= 9 and late.index == 1  # the frames in between are gone: an id gap, not a stall


# ------------------------------------------------------------------ capture


def test_mailbox_keeps_the_newest_and_counts_what_it_replaced() -> None:
    cap = Capture(ListSource(captured(50)))
    box = cap.subscribe(latest_only=True)
    fifo = cap.subscribe(100)
    cap.start()
    assert cap.join(10)
    assert fifo.pending == 50 and fifo.dropped == 0
    last = box.get(1)
    assert last.frame_id == 49 and box.dropped == 49 and box.get(1) is None


@pytest.mark.slow
def test_a_slow_consumer_drops_frames_and_the_count_is_exact(tmp_path: Path) -> None:
    seq = open_sequence(tiny_sequence(tmp_path, n=24))
    cap = Capture(ReplaySource(seq, fps=60.0))
    sub = cap.subscribe(3)
    cap.start()
    got = []
    while (f := sub.get(10)) is not None:
        got.append(f.frame_id)
        time.sleep(0.06)  # a consumer 4x slower than the camera
    assert cap.join(10) and cap.stats.error is None
    assert sub.dropped > 0
    assert len(got) + sub.dropped == cap.stats.frames
    assert cap.stats.frames + cap.stats.source_gaps == 24  # nothing lost without being counted
    assert got == sorted(got)


def test_capture_counts_device_frame_id_gaps() -> None:
    cap = Capture(ListSource(captured(5, ids=[10, 11, 14, 15, 20])))
    cap.start()
    assert cap.join(5)
    assert cap.stats.frames == 5 and cap.stats.source_gaps == 2 + 4


def test_capture_limits_and_errors() -> None:
    cap = Capture(ListSource(captured(20)), max_frames=7)
    sub = cap.subscribe(100)
    cap.start()
    assert cap.join(5) and cap.stats.frames == 7 and sub.pending == 7
    src = ListSource(captured(20), fail_after=4)
    cap = Capture(src)
    sub = cap.subscribe(100)
    cap.start()
    assert cap.join(5)
    assert cap.stats.error == "list: device unplugged" and sub.pending == 4 and src.closed
    with pytest.raises(ValueError, match="--frames"):
        Capture(src, max_frames=0)


def test_capture_stops_after_max_seconds_of_camera_time(tmp_path: Path) -> None:
    seq = open_sequence(tiny_sequence(tmp_path, n=48))
    cap = Capture(ReplaySource(seq, fps=20.0), max_seconds=0.3)
    sub = cap.subscribe(maxsize=64)
    cap.start()
    assert cap.join(60)
    stamps = []
    while (frame := sub.get(timeout_s=0)) is not None:
        stamps.append(frame.timestamp_s)
    # Frame k is at k/20 s of camera time: the capture ends at the first frame 0.3 s or more after the first
    # (frame 6, or a later one if a loaded host came late and the replay skipped frames, as a camera does).
    assert len(stamps) == cap.stats.frames >= 2 and stamps[0] == 0.0
    assert all(t < 0.3 for t in stamps[:-1]) and stamps[-1] >= 0.3
    assert cap.stats.frames + cap.stats.source_gaps < 48  # stopped by the limit, not by the end of the replay


# ------------------------------------------------------------------ recording


@pytest.mark.slow
def test_record_then_read_back_frames_timestamps_and_intrinsics(tmp_path: Path) -> None:
    seq = open_sequence(tiny_sequence(tmp_path, n=24))
    out = tmp_path / "rec"
    summary = record(open_source(f"replay:{seq.path}"), out)  # at its recorded 30 fps: its own timestamps
    assert summary.error is None
    rec = open_sequence(out)
    assert isinstance(rec, PTBSequence)
    meta = json.loads((out / "frames.json").read_text())
    ids = meta["imageFrameID"]
    # Every source frame is either in the recording or counted as dropped.
    assert len(rec) == summary.written == len(ids)
    assert summary.written + summary.dropped_by_writer + summary.capture.source_gaps == 24
    assert meta["ctrack"]["capture"] == {"frames_from_source": summary.capture.frames,
                                         "dropped_by_source": summary.capture.source_gaps,
                                         "dropped_by_writer": summary.dropped_by_writer, "error": None}
    assert rec.K is not None and np.allclose(rec.K, [[60, 0, 32], [0, 61, 24.5], [0, 0, 1]])
    t_first = seq.timestamp(ids[0])
    for pos, fid in enumerate(ids):
        assert np.array_equal(rec.load_colour(pos), seq.load_colour(fid))
        assert np.array_equal(rec.load_depth(pos), seq.load_depth(fid))
        assert rec.timestamp(pos) == pytest.approx(seq.timestamp(fid) - t_first, abs=1e-6)
    assert rec.depth_rotated  # PTB's own depth encoding


class SlowWriter(PTBWriter):
    def write(self, frame: CapturedFrame) -> None:
        time.sleep(0.05)
        super().write(frame)


def test_a_slow_disk_drops_frames_never_capture_and_says_how_many(tmp_path: Path) -> None:
    src = ListSource(captured(40))
    out = tmp_path / "rec"
    summary = record(src, out, queue_size=5, writer=SlowWriter(out, None, source_uri="list:"))
    assert summary.capture.frames == 40 and summary.capture.error is None
    assert summary.dropped_by_writer == 40 - summary.written and summary.dropped_by_writer >= 30
    meta = json.loads((out / "frames.json").read_text())
    assert meta["length"] == summary.written and meta["ctrack"]["capture"]["dropped_by_writer"] == 40 - summary.written
    assert meta["imageFrameID"] == list(range(summary.written))  # the first frames, queued before it filled
    assert f"{summary.dropped_by_writer} dropped: the disk writer fell behind" in summary.line()


def test_an_unplugged_device_keeps_what_was_recorded(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    summary = record(ListSource(captured(30), fail_after=12), out)
    assert summary.error == "list: device unplugged" and summary.written == 12
    rec = open_sequence(out)
    assert len(rec) == 12 and np.all(rec.load_colour(11) == 11)


def test_recording_refuses_a_non_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        record(ListSource(captured(3)), tmp_path / "rec")


def test_frames_json_is_flushed_while_recording(tmp_path: Path) -> None:
    """A recording killed mid-way is readable: frames.json lists the frames written up to the last flush."""
    gate = threading.Event()

    class Stalling(ListSource):
        def read(self, timeout_s: float = 5.0) -> CapturedFrame | None:
            if self.pos == 5:
                gate.wait(10)
            return super().read(timeout_s)

    out = tmp_path / "rec"
    t = threading.Thread(target=record, args=(Stalling(captured(8)), out), daemon=True)
    t.start()
    deadline = time.monotonic() + 20
    while not (out / "frames.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(open_sequence(out)) >= 1  # readable while the capture is stalled
    gate.set()
    t.join(20)
    assert len(open_sequence(out)) == 8


# ------------------------------------------------------------------ the CLI


@pytest.mark.slow
def test_cli_record_round_trip_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    seq = tiny_sequence(tmp_path, n=10)
    out = tmp_path / "rec"
    assert main(["record", f"replay:{seq}@10", "--out", str(out), "--frames", "6"]) == 0
    err = capsys.readouterr().err
    assert f"to {out}" in err and "recorded" in err
    assert len(open_sequence(out)) + json.loads((out / "frames.json").read_text())["ctrack"]["capture"][
        "dropped_by_writer"] == 6
    # The recording is a sequence the session store takes as it is (then annotated in the web tool).
    assert main(["session", "--home", str(tmp_path / "home"), "new", "rec", "--sequence", str(out)]) == 0
    assert main(["record", f"replay:{seq}", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["record", "replay:/no/such/folder", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "/no/such/folder" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_recording_started_mid_stream_reads_back(tmp_path: Path) -> None:
    # Its first frame's timestamp is not 0: the files must be named as frames.json lists them (relative times).
    rng = np.random.default_rng(3)
    frames = [CapturedFrame(i, 100 + i, 5.0 + i / 30, rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
                            np.full((H, W), 1.25, np.float32), 0.0) for i in range(4)]
    writer = PTBWriter(tmp_path / "rec", None)
    for f in frames:
        writer.write(f)
    writer.flush()
    rec = open_sequence(tmp_path / "rec")
    assert len(rec) == 4
    for i, f in enumerate(frames):
        assert np.array_equal(rec.load_colour(i), f.colour_bgr)
        assert rec.timestamp(i) == pytest.approx(i / 30, abs=1e-6)
