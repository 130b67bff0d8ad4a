"""The live stream of ``ctrack serve --live`` without a browser: app.live.service over a real replay source
and a real store (start, draw a box, record into a new session, stop; a source that is missing or ends)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.commands.record import open_source_arg
from app.live.run import WAITING
from app.live.service import LiveFrame, LiveService, recording_name
from app.running import load_params
from sessions.readers import open_sequence
from sessions.store import Store
from sessions.synthetic import write_scenario
from tests.e2e.ui import wait_for

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

FRAMES = 60


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scenario("note", tmp_path_factory.mktemp("live-tab") / "note", seed=2, frames=FRAMES)


@pytest.fixture()
def store(tmp_path: Path):
    s = Store(tmp_path / "home")
    yield s
    s.close()


# The replays run 15-30 s (4 or 3 fps over 60 frames) where a test needs the stream running for several
# steps: on this 2-core machine at load 30 a 4-s stream ended before 5 frames were recorded.
def service(uri: str, store: Store, frames: list[LiveFrame] | None = None) -> LiveService:
    return LiveService(uri, open_source_arg, "ct-kalman", load_params("ct-kalman"), store=store,
                       recordings=store.home / "recordings", on_frame=None if frames is None else frames.append)


def test_draw_a_box_record_a_few_frames_stop_and_the_recording_is_a_session(scene: Path, store: Store) -> None:
    frames: list[LiveFrame] = []
    live = service(f"replay:{scene}@4", store, frames)
    try:
        live.start()
        wait_for(lambda: live.status().phase == "streaming" and frames, "the stream", 60)
        assert live.status().live is not None and live.status().live.state == WAITING
        assert all(f.box is None and f.state == WAITING for f in frames)
        box = open_sequence(scene).ground_truth[frames[-1].frame.frame_id].box_xywh
        live.init_box(box)
        wait_for(lambda: frames[-1].box is not None, "the tracker's first box", 30)
        assert frames[-1].state in ("tracking", "lost", "recovering")
        out = live.start_recording()
        assert out.parent == store.home / "recordings" and out.name.startswith("live-")
        with pytest.raises(ValueError, match="already recording"):
            live.start_recording()
        wait_for(lambda: (p := live.status().recording) is not None and p.written >= 3, "3 recorded frames", 60)
        saved = live.stop_recording()
        assert saved is not None and saved.session == out.name and saved.path == out and saved.frames >= 3
        assert live.status().recording is None and live.status().saved == saved
        # A new session in the store, on the recording, with exactly the frames recorded.
        info = store.get_session(saved.session)
        assert Path(info.sequence_path) == out.resolve() and info.frame_count == saved.frames == len(open_sequence(out))
    finally:
        live.stop()
    assert not live.running


def test_stop_ends_the_stream_and_the_recording_under_way_is_saved(scene: Path, store: Store) -> None:
    live = service(f"replay:{scene}@2", store)  # 30 s of stream: it is still running when stopped
    live.start()
    wait_for(lambda: live.status().phase == "streaming", "the stream", 60)
    live.start_recording("cut-short")
    wait_for(lambda: (p := live.status().recording) is not None and p.written >= 1, "a recorded frame", 60)
    live.stop()
    st = live.status()
    assert not live.running and st.phase == "stopped" and st.error is None
    assert st.saved is not None and st.saved.session == "cut-short"
    assert store.get_session("cut-short").frame_count == st.saved.frames >= 1


def test_the_source_ending_while_recording_keeps_the_recording_as_a_session(scene: Path, store: Store) -> None:
    live = service(f"replay:{scene}@30", store)
    try:
        live.start()
        wait_for(lambda: live.status().phase == "streaming", "the stream", 60)
        out = live.start_recording("my-take")
        wait_for(lambda: not live.running, "the replay's end", 60)
    finally:
        live.stop()
    st = live.status()
    assert st.phase == "ended" and st.error is None and st.saved is not None
    assert st.saved.session == "my-take" and st.saved.path == out
    assert store.get_session("my-take").frame_count == st.saved.frames > 0
    # Start plays the replay again (a new capture); names must be new.
    with pytest.raises(ValueError, match="stream is not running"):
        live.start_recording()


def test_a_missing_source_is_one_line_in_the_status_and_nothing_is_recorded(tmp_path: Path, store: Store) -> None:
    live = service(f"replay:{tmp_path / 'nothing-here'}", store)
    live.start()
    wait_for(lambda: not live.running, "the failed start", 60)
    st = live.status()
    assert st.phase == "failed" and st.error is not None and "nothing-here" in st.error and "\n" not in st.error
    assert st.saved is None and not (store.home / "recordings").exists()
    with pytest.raises(ValueError, match="Start"):
        live.init_box((1, 2, 3, 4))


def test_recording_names_are_new_and_checked(scene: Path, store: Store) -> None:
    name = recording_name(store, 0.0)
    store.create_session(name, scene)
    assert recording_name(store, 0.0) == name + "-2"
    live = service(f"replay:{scene}@3", store)
    try:
        live.start()
        wait_for(lambda: live.status().phase == "streaming", "the stream", 60)
        for bad, problem in ((name, "a session of that name exists"), ("a/b", "letters, digits")):
            with pytest.raises(ValueError, match=problem):
                live.start_recording(bad)
    finally:
        live.stop()


def test_serve_has_a_live_tab_only_with_live(scene: Path, tmp_path: Path) -> None:
    import argparse

    from app.server import Server
    from app.web.context import PANELS, ServeConfig

    def names() -> set[str]:
        return {p.name for p in PANELS}

    config = ServeConfig(home=tmp_path / "home", port=0, sequence=scene)
    args = argparse.Namespace(live=f"replay:{scene}@15", live_tracker="ct-kalman", live_preset=None)
    srv = Server(config, args)
    try:
        assert "live" in names()
        wait_for(lambda: srv.ctx is not None and _display(srv).service.status().phase in ("streaming", "ended"),
                 "the stream", 60)
    finally:
        srv.stop()
    assert "live" not in names() and not _display(srv).service.running
    plain = Server(config, argparse.Namespace(live=None))
    try:
        assert "live" not in names()
    finally:
        plain.stop()


def test_serve_refuses_live_options_without_live_and_an_unknown_scheme(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    assert main(["serve", "--home", str(tmp_path), "--live-tracker", "ct"]) != 0
    assert main(["serve", "--home", str(tmp_path), "--live", "webcam:0"]) != 0
    err = capsys.readouterr().err
    assert "--live-tracker without --live" in err and "--live 'webcam:0': expected one of" in err


def _display(srv):
    from app.web.live_panel import _DISPLAYS

    return _DISPLAYS[srv.ctx]


def test_a_device_unplugged_while_recording_says_so_and_keeps_the_recording(scene: Path, store: Store) -> None:
    from sessions.sources.base import unplugged
    from sessions.sources.replay import ReplaySource

    class Unplugged(ReplaySource):
        """A camera that stops delivering after 25 frames (what an adapter reports for a pulled cable)."""

        def read(self, timeout_s: float = 5.0):
            if self._delivered >= 25:
                raise unplugged("freenect", timeout_s, self._delivered)
            return super().read(timeout_s)

    live = LiveService("freenect:0", lambda _uri: Unplugged(open_sequence(scene), 15, "freenect:0"), "ct-kalman",
                       load_params("ct-kalman"), store=store, recordings=store.home / "recordings")
    live.start()
    wait_for(lambda: live.status().phase == "streaming", "the stream", 60)
    live.start_recording("pulled")
    wait_for(lambda: not live.running, "the device's end", 60)
    st = live.status()
    assert st.phase == "failed" and st.error is not None and "unplugged" in st.error and "\n" not in st.error
    assert st.saved is not None and st.saved.session == "pulled"
    assert store.get_session("pulled").frame_count == st.saved.frames == len(open_sequence(st.saved.path)) > 0


def test_guide_messages_go_out_from_the_live_tab_stream_once_a_box_is_drawn(scene: Path, store: Store) -> None:
    from app.live.guide import UdpGuideReceiver, open_guide

    rx = UdpGuideReceiver("udp://127.0.0.1:0")
    guide = open_guide(rx.url)
    frames: list[LiveFrame] = []
    live = LiveService(f"replay:{scene}@4", open_source_arg, "ct-kalman", load_params("ct-kalman"), store=store,
                       recordings=store.home / "recordings", on_frame=frames.append, guides=[guide])
    try:
        live.start()
        wait_for(lambda: live.status().phase == "streaming" and frames, "the stream", 60)
        drawn_at = frames[-1].frame.frame_id
        live.init_box(open_sequence(scene).ground_truth[drawn_at].box_xywh)
        msg = rx.receive(timeout_s=60)
    finally:
        live.stop()
        guide.close()
        rx.close()
    assert msg is not None and msg.frame > drawn_at and msg.state in ("tracking", "lost", "recovering")
    assert rx.rejected == []


def test_a_floor_calibration_set_while_streaming_gives_floor_positions_and_goes_with_the_recording(
        scene: Path, store: Store, tmp_path: Path) -> None:
    # Issue #18 §3: the Live tab's homography applies to the running loop at once, is saved, and a recording
    # saved afterwards gets it as its session's calibration.
    from sessions.floor import FloorHomography, load_calibration, session_calibration_path

    frames: list[LiveFrame] = []
    floor_file = tmp_path / "floor" / "live.json"
    live = LiveService(f"replay:{scene}@4", open_source_arg, "ct-kalman", load_params("ct-kalman"), store=store,
                       recordings=store.home / "recordings", on_frame=frames.append, floor_file=floor_file)
    try:
        live.start()
        wait_for(lambda: live.status().phase == "streaming" and frames, "the stream", 60)
        h, w = frames[-1].frame.colour_bgr.shape[:2]
        live.init_box(open_sequence(scene).ground_truth[frames[-1].frame.frame_id].box_xywh)
        wait_for(lambda: frames[-1].box is not None, "the tracker's first box", 30)
        assert frames[-1].floor_m is None and live.status().floor is None  # no calibration yet
        assert live.intrinsics() is not None and live.intrinsics().width == w  # for the floor plane's fit
        calib = FloorHomography.from_points([(0, 0), (w, 0), (w, h), (0, h)], [(0, 0), (1.6, 0), (1.6, 1.2), (0, 1.2)])
        assert live.set_floor(calib) == floor_file
        assert load_calibration(floor_file).to_floor(w / 2, h / 2) == pytest.approx((0.8, 0.6))
        assert live.status().floor is calib
        n = len(frames)
        got = wait_for(lambda: next((f for f in frames[n:] if f.box is not None and f.floor_m is not None), None),
                       "a tracked frame with its floor position", 30)
        assert got.floor_m == pytest.approx(calib.to_floor(*got.box.centre))
        live.start_recording("floored")
        wait_for(lambda: (p := live.status().recording) is not None and p.written >= 2, "2 recorded frames", 60)
        saved = live.stop_recording()
        assert saved is not None and saved.session == "floored"
        kept = load_calibration(session_calibration_path(store.home, "floored"))
        assert kept.to_floor(w, h) == pytest.approx((1.6, 1.2))
    finally:
        live.stop()
