"""Live tracking from ``replay:`` sources: same boxes as offline when nothing drops, never behind the camera,
and every frame's guide message over real loopback sockets."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.live.guide import KEYS, GuideMessage, UdpGuideReceiver, WsGuide, open_guide
from app.live.run import LiveTracker, state_of
from app.running import load_params
from sessions.readers import open_sequence
from sessions.sources import open_source
from sessions.synthetic import make_scenario, write_scenario
from tracker.types import BoxXYWH, StepResult

FRAMES = 40


@pytest.fixture(scope="module")
def note(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scenario("note", tmp_path_factory.mktemp("live") / "note", seed=1, frames=FRAMES)


def init_box(path: Path) -> str:
    box = open_sequence(path).ground_truth[0].box_xywh
    return ",".join(f"{v:g}" for v in box)


@pytest.mark.slow
def test_live_gives_the_boxes_ctrack_track_gives_on_the_recording(note: Path, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    box, n = init_box(note), 20
    track_out = tmp_path / "track.txt"
    # rgbd takes 30-130 ms a frame on a loaded machine; the camera must be slow enough that nothing drops.
    # Under heavy load a lower rate is tried (the comparison needs a run in which nothing dropped).
    for fps in (8, 3, 1):
        rec, live_out = tmp_path / f"rec{fps}", tmp_path / f"live{fps}.txt"
        assert main(["live", f"replay:{note}@{fps}", "--tracker", "rgbd", "--init", box, "--record", str(rec),
                     "--out", str(live_out), "--frames", str(n)]) == 0
        err = capsys.readouterr().err
        if "(0 skipped while the tracker was busy, 0 dropped by the source)" in err:
            break
    else:
        pytest.fail(f"frames dropped even at 1 fps: {err}")
    assert f"recorded {n} of {n} frame(s)" in err and "(none dropped)" in err
    assert err.count("live: frame ") >= 2  # one status line a second
    assert main(["track", str(rec), "--tracker", "rgbd", "--init", box, "--out", str(track_out)]) == 0
    live_lines = live_out.read_text().splitlines()
    assert len(live_lines) == n and live_lines == track_out.read_text().splitlines()


@pytest.mark.slow
def test_a_slow_step_takes_the_newest_frame_and_counts_the_skips(note: Path) -> None:
    seq = open_sequence(note)
    src = open_source(f"replay:{note}@60")

    def slow(*_: object) -> None:
        time.sleep(0.08)  # a step 5x longer than the camera's frame interval

    live = LiveTracker(src, "ct-kalman", load_params("ct-kalman"), seq.ground_truth[0].box_xywh, on_result=slow)
    s = live.run()
    ids = [r.index for r in s.records]
    assert s.skipped > 0 and len(ids) + s.skipped == s.frames_from_source
    assert s.frames_from_source + s.source_dropped == FRAMES
    assert ids == sorted(set(ids)) and ids[0] == 0
    # Never behind: each step took the frame that was newest when it started, so consecutive tracked
    # frames are several camera frames apart, and the last frame of the stream is tracked.
    assert max(np.diff(ids)) >= 3 and ids[-1] == FRAMES - 1


@pytest.mark.slow
def test_guide_stream_over_loopback_udp_carries_every_frame(note: Path) -> None:
    seq = open_sequence(note)
    rx = UdpGuideReceiver("udp://127.0.0.1:0")
    guide = open_guide(rx.url)
    live = LiveTracker(open_source(f"replay:{note}@30"), "rgbd", load_params("rgbd"), seq.ground_truth[0].box_xywh,
                       guides=[guide])
    s = live.run()
    guide.close()
    got = []
    while (m := rx.receive(timeout_s=2.0)) is not None:
        got.append(m)
    rx.close()
    assert rx.rejected == []
    assert len(got) == len(s.records) == len(s.messages) > 0
    assert got == [GuideMessage.from_json(m.to_json()) for m in s.messages]
    assert [m.frame for m in got] == [r.index for r in s.records]
    for m, r in zip(got, s.records, strict=True):
        assert m.t == pytest.approx(r.index / 30.0, abs=1e-6)
        assert (m.box is None) == (r.box_xywh is None)
        assert m.state in ("tracking", "lost", "recovering") and m.latency_ms > 0 and m.floor_m is None
    # Camera XYZ from depth: z is the target's depth where the target is tracked.
    tracked = [m for m in got if m.state == "tracking" and m.xyz_m is not None]
    assert len(tracked) > len(got) // 2
    truth = make_scenario("note", seed=1, frames=FRAMES).target_depth_m
    for m in tracked:
        assert m.xyz_m[2] == pytest.approx(truth[m.frame], abs=0.1)


def test_guide_message_schema_on_the_wire() -> None:
    msg = GuideMessage(1.5, 45, "tracking", BoxXYWH(10, 20, 30, 40), (0.1, -0.2, 1.3), (0.6, 0.4), 3.25)
    data = json.loads(msg.to_json())
    assert tuple(data) == KEYS and data["version"] == 1
    assert data == {"version": 1, "t": 1.5, "frame": 45, "state": "tracking", "box": [10, 20, 30, 40],
                    "xyz_m": [0.1, -0.2, 1.3], "floor_m": [0.6, 0.4], "latency_ms": 3.25}
    absent = json.loads(GuideMessage(2.0, 46, "lost", None, None, None, 1.0).to_json())
    assert absent["box"] is None and absent["xyz_m"] is None and absent["floor_m"] is None


@pytest.mark.parametrize("text, problem", [
    ('{"version": 2}', "version 2"),
    ("[1]", "expected a JSON object"),
    ("not json", "not JSON"),
    ('{"version": 1, "t": 0}', "missing frame, state, box, xyz_m, floor_m, latency_ms"),
    ('{"version":1,"t":0,"frame":1,"state":"flying","box":null,"xyz_m":null,"floor_m":null,"latency_ms":1}', "state"),
    ('{"version":1,"t":0,"frame":1,"state":"lost","box":[1,2],"xyz_m":null,"floor_m":null,"latency_ms":1}', "box"),
    ('{"version":1,"t":0,"frame":1.5,"state":"lost","box":null,"xyz_m":null,"floor_m":null,"latency_ms":1}', "frame"),
    ('{"version":1,"t":"x","frame":1,"state":"lost","box":null,"xyz_m":null,"floor_m":null,"latency_ms":1}', "t ="),
])
def test_guide_messages_that_are_refused(text: str, problem: str) -> None:
    with pytest.raises(ValueError, match=problem):
        GuideMessage.from_json(text)


def test_ws_guide_broadcasts_to_a_browser_client() -> None:
    from websockets.sync.client import connect

    guide = WsGuide("127.0.0.1", 0)
    try:
        with connect(guide.url, open_timeout=10) as ws:
            deadline = time.monotonic() + 10
            while guide.clients == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            msgs = [GuideMessage(i / 30, i, "tracking", BoxXYWH(i, 2, 3, 4), None, None, 1.0) for i in range(5)]
            for m in msgs:
                guide.send(m)
            got = [GuideMessage.from_json(ws.recv(timeout=10)) for _ in msgs]
        assert got == [GuideMessage.from_json(m.to_json()) for m in msgs]  # t is sent to the microsecond
    finally:
        guide.close()


def test_state_of_results() -> None:
    assert state_of(StepResult(BoxXYWH(1, 2, 3, 4))) == "tracking"
    assert state_of(StepResult(None)) == "absent"


def test_cli_live_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["live", "replay:/no/such", "--tracker", "rgbd", "--init", "1,2,3,4"]) == 2
    assert main(["live", "realsense:", "--tracker", "rgbd", "--init", "1,2,3,4"]) == 2
    assert main(["live", "replay:/x", "--tracker", "rgbd", "--init", "1,2,3,4", "--guide", "tcp://h:1"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(line.startswith("ctrack live: error: ") for line in err), err
    assert "realsense" in err[1] and "tcp://h:1" in err[2]


@pytest.mark.slow
def test_without_a_box_frames_pass_untracked_until_a_box_is_given_and_reinit_starts_afresh(note: Path) -> None:
    # The web tool's use of the loop: no --init box; a box drawn at frame 5 and another at frame 20.
    from sessions.sources.replay import ReplaySource

    seq = open_sequence(note)
    gt = seq.ground_truth
    seen: list[tuple[int, BoxXYWH | None]] = []
    second = BoxXYWH(5.0, 6.0, 30.0, 40.0)

    def on_result(frame, result, msg) -> None:
        seen.append((frame.frame_id, None if result is None else result.box_xywh))
        assert (result is None) == (msg is None)
        if frame.frame_id == 5:
            live.reinit(gt[6].box_xywh)
        if frame.frame_id == 20:
            live.reinit(second)

    live = LiveTracker(ReplaySource(seq, paced=False), "ct-kalman", load_params("ct-kalman"), None,
                       on_result=on_result, lockstep=True, warm=False)
    assert live.status().state == "waiting for a box"
    s = live.run()
    assert [i for i, _ in seen] == list(range(FRAMES))
    assert all(box is None for i, box in seen if i <= 5)
    assert seen[6][1] == pytest.approx(gt[6].box_xywh) and seen[21][1] == pytest.approx(second)
    assert all(box is not None for i, box in seen if i > 6)
    assert s.tracked == len(s.records) == FRAMES - 6 and [r.index for r in s.records] == list(range(6, FRAMES))
    assert live.status().state in ("tracking", "lost", "recovering")
    # A fresh tracker after the second box: frames 21.. are what a run started there with that box gives.
    fresh = LiveTracker(ReplaySource(seq, paced=False), "ct-kalman", load_params("ct-kalman"), None,
                        on_result=lambda f, r, m: fresh.reinit(second) if f.frame_id == 20 else None,
                        lockstep=True, warm=False)
    again = fresh.run()
    assert [r.box_xywh for r in again.records] == [r.box_xywh for r in s.records if r.index >= 21]


@pytest.mark.slow
def test_recording_started_and_stopped_while_running_holds_the_frames_that_arrived_in_between(
        note: Path, tmp_path: Path) -> None:
    out = tmp_path / "rec"
    summaries = []

    def on_result(frame, _result, _msg) -> None:
        if frame.frame_id == 5:
            live.start_recording(out)
        if frame.frame_id >= 15 and not summaries:
            summaries.append(live.stop_recording())

    live = LiveTracker(open_source(f"replay:{note}@30"), "ct-kalman", load_params("ct-kalman"), None,
                       recordable=True, on_result=on_result, keep_history=False)
    s = live.run()
    assert s.error is None and s.records == [] and s.tracked == 0
    rec = summaries[0]
    assert rec is not None and rec.path == out and rec.error is None
    got = open_sequence(out)
    ids = json.loads((out / "frames.json").read_text())["imageFrameID"]
    # Every frame that arrived while recording, in order (a FIFO: none skipped; a gap is a frame the
    # replay itself dropped, read late on a loaded machine, and counted), from after the start to at
    # least the frame the stop was asked on.
    assert ids == sorted(set(ids)) and ids[0] > 5 and ids[-1] >= 15
    assert len(ids) + rec.capture.source_gaps == ids[-1] - ids[0] + 1
    assert len(got) == len(ids) == rec.written and rec.dropped_by_writer == 0
    src = open_sequence(note)
    assert np.array_equal(got.load_colour(0), src.load_colour(ids[0]))
    assert live.stop_recording() is None  # nothing under way any more


@pytest.mark.slow
def test_a_box_drawn_on_an_older_frame_starts_the_tracker_there_and_steps_on(note: Path) -> None:
    # The Live tab: the frame on screen is older than the newest; the box fits the frame it was drawn on.
    from sessions.sources.replay import ReplaySource
    from tracker import registry

    seq = open_sequence(note)
    box = seq.ground_truth[8].box_xywh
    shown: dict[int, object] = {}

    def on_result(frame, _result, _msg) -> None:
        shown[frame.frame_id] = frame
        if frame.frame_id == 10:
            live.reinit(box, shown[8])

    params = load_params("ct-kalman")
    live = LiveTracker(ReplaySource(seq, paced=False), "ct-kalman", params, None, on_result=on_result,
                       lockstep=True, warm=False)
    s = live.run()
    ref = registry.create("ct-kalman", params, seed=0)
    ref.init(seq.load_colour(8), seq.load_depth(8), box)
    expected = [ref.step(seq.load_colour(i), seq.load_depth(i)).box_xywh for i in range(11, FRAMES)]
    assert [r.index for r in s.records] == list(range(11, FRAMES))
    assert [r.box_xywh for r in s.records] == expected
