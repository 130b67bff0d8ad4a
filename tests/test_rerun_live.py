"""``ctrack serve --rerun``: rerun's web viewer beside viser, completed runs streamed to its gRPC proxy.

The receiving end is rerun's own: the CLI's ``rerun <proxy url> --save out.rrd`` (a late-joining
client of the proxy, as a browser opening the viewer would be) and ``rerun.chunk.RrdReader``.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import pytest

from app.auth import AuthError
from app.rerun_live import (
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    Endpoints,
    LiveViewer,
    RerunViewerError,
    ViewerProcess,
    cli_binary,
    rerun_host,
)
# The e2e fixtures: the demo data directory, rendered once per run, copied per test; the URL-line parser.
from tests.e2e.conftest import demo_home, demo_home_template, start_server  # noqa: F401 - fixtures
from tracker.feedback import FeedbackRecord

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

REPO = Path(__file__).resolve().parents[1]
_VIEWER_LINE = re.compile(r"^ctrack serve: rerun viewer at (http://\S+)")


def _wait(pred, what: str, timeout_s: float = 30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _listen_addresses(port: int) -> set[str]:
    """Local IPv4 addresses with a socket LISTENing on ``port`` (from /proc/net/tcp)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if state == "0A" and int(p, 16) == port:
            out.add(socket.inet_ntoa(bytes.fromhex(addr)[::-1]))
    return out


def _get(url: str, limit: int | None = None) -> tuple[int, str, bytes]:
    with urllib.request.urlopen(url, timeout=10) as resp:
        return resp.status, resp.headers.get("Content-Type", ""), resp.read(limit) if limit else resp.read()


def _imported_modules(stderr_lines: list[str]) -> set[str]:
    """Top-level module names from ``PYTHONPROFILEIMPORTTIME`` output ("import time: a | b | pkg.mod")."""
    return {ln.rsplit("|", 1)[1].strip().split(".")[0] for ln in stderr_lines if ln.startswith("import time:")
            and "|" in ln}


# ---------------------------------------------------------------------------------------------------
# The real command, as a subprocess


def test_serve_rerun_prints_a_second_line_and_serves_the_viewer(demo_home, monkeypatch):
    monkeypatch.setenv("PYTHONPROFILEIMPORTTIME", "1")
    server = start_server(demo_home, "--rerun", "--rerun-port", "0", "--rerun-grpc-port", "0")
    try:
        line = _wait(lambda: next((ln for ln in server.output if _VIEWER_LINE.match(ln)), None), "rerun viewer line")
        url_lines = [ln for ln in server.output if "http://" in ln]
        # The viser line stays first and unchanged: the URL fixtures and scripts pick it, not rerun's.
        assert len(url_lines) == 2 and url_lines[0].startswith("ctrack serve: session 'demo' at http://127.0.0.1:")
        assert url_lines[1] == line and "?url=" not in server.url
        assert _get(server.url)[0] == 200

        viewer = _VIEWER_LINE.match(line).group(1)
        parts = urlsplit(viewer)
        assert parts.hostname == "127.0.0.1" and parts.port not in (None, urlsplit(server.url).port)
        (grpc,) = parse_qs(parts.query)["url"]
        g = urlsplit(grpc)
        assert g.scheme == "rerun+http" and g.hostname == "127.0.0.1" and g.path == "/proxy"
        assert g.port not in (parts.port, urlsplit(server.url).port)

        status, ctype, html = _get(viewer)
        assert status == 200 and "text/html" in ctype and b"re_viewer_bg.wasm" in html
        status, ctype, head = _get(f"http://127.0.0.1:{parts.port}/re_viewer_bg.wasm", limit=4)
        assert status == 200 and ctype == "application/wasm" and head == b"\0asm"
        # Both of rerun's servers listen on loopback only, like viser without --host.
        assert _listen_addresses(parts.port) == {"127.0.0.1"}
        assert _listen_addresses(g.port) == {"127.0.0.1"}
        assert "rerun" in _imported_modules(server.errors)
    finally:
        # SIGKILL: no clean-up code of the server runs, yet the viewer must not outlive it and keep
        # the ports (the kernel's parent-death signal; a clean stop is tested in-process below).
        server.proc.kill()
        server.proc.wait()
    _wait(lambda: not _listen_addresses(parts.port) and not _listen_addresses(g.port), "rerun's ports to close", 10)


def test_default_serve_prints_one_url_line_and_never_imports_rerun(demo_home, monkeypatch):
    monkeypatch.setenv("PYTHONPROFILEIMPORTTIME", "1")
    server = start_server(demo_home)
    try:
        # The server prints nothing more once up; give a rerun line time to appear if it ever would.
        _wait(lambda: any(ln.rstrip().endswith("app.server") for ln in server.errors), "import log")
        time.sleep(1.0)
        assert [ln for ln in server.output if "http://" in ln] == [server.output[0]]
        assert server.output[0].rstrip().endswith(f"(data: {demo_home})")  # where the sessions live
        modules = _imported_modules(server.errors)
        assert "viser" in modules and "app" in modules  # the log is complete enough to say
        assert not {"rerun", "rerun_bindings", "rerun_cli"} & modules
    finally:
        server.stop()


def test_non_loopback_host_refuses_rerun_without_override(demo_home):
    cmd = [sys.executable, "-m", "app.cli", "serve", "--host", "0.0.0.0", "--token", "a-long-test-token", "--port", "0",
           "--home", str(demo_home), "--rerun"]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "http://" not in done.stdout  # never got as far as serving
    err = done.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ctrack serve: error: --rerun with --host 0.0.0.0")
    assert "no access control" in err[0] and "--rerun-host 127.0.0.1" in err[0] and "SSH tunnel" in err[0]


# ---------------------------------------------------------------------------------------------------
# Host rule, ports, the viewer process


def test_rerun_host_rule():
    assert rerun_host("127.0.0.1", None) == "127.0.0.1"
    assert rerun_host("localhost", None) == "127.0.0.1"
    assert rerun_host("::1", None) == "::1"
    assert rerun_host("0.0.0.0", "127.0.0.1") == "127.0.0.1"
    assert rerun_host("192.168.1.7", "127.0.0.2") == "127.0.0.2"
    with pytest.raises(AuthError, match="--host 0.0.0.0"):
        rerun_host("0.0.0.0", None)
    with pytest.raises(AuthError, match="--rerun-host 0.0.0.0"):
        rerun_host("127.0.0.1", "0.0.0.0")
    with pytest.raises(AuthError, match="--rerun-host 10.0.0.5"):
        rerun_host("0.0.0.0", "10.0.0.5")


def test_endpoint_urls():
    e = Endpoints("127.0.0.1", 9090, 9876)
    assert e.grpc_url == "rerun+http://127.0.0.1:9876/proxy"
    assert e.viewer_url == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    assert Endpoints("::1", 1, 2).grpc_url == "rerun+http://[::1]:2/proxy"


def test_override_binds_rerun_on_loopback_beside_a_public_host():
    args = argparse.Namespace(rerun_host="127.0.0.1", rerun_port=0, rerun_grpc_port=0)
    live = LiveViewer.from_args("0.0.0.0", args)
    try:
        ends = live.process.wait_ready()
        assert ends.host == "127.0.0.1"
        assert _listen_addresses(ends.web_port) == {"127.0.0.1"} == _listen_addresses(ends.grpc_port)
    finally:
        live.stop()
    assert not live.process.running


def test_defaults_are_rerun_s_own_ports():
    # The proxy on 9876 is what `rerun --connect` and the SDKs try first.
    assert (DEFAULT_WEB_PORT, DEFAULT_GRPC_PORT) == (9090, 9876)


def test_port_in_use_is_a_clear_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = ViewerProcess("127.0.0.1", 0, port)
        with pytest.raises(RerunViewerError, match=rf"rerun viewer on 127\.0\.0\.1 \(--rerun-port 0, --rerun-grpc-port {port}\) exited with code 1: .*in use"):
            proc.wait_ready()
    assert not proc.running
    with pytest.raises(RerunViewerError, match="two ports"):
        ViewerProcess("127.0.0.1", 9100, 9100)


def test_rerun_port_flags_need_rerun(demo_home, capsys):
    from app.cli import main

    assert main(["serve", "--home", str(demo_home), "--rerun-port", "9191"]) == 2
    assert "--rerun-port without --rerun" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------------
# Completed runs arrive at the proxy


def _receive(grpc_url: str, out: Path, expect_bytes: int) -> None:
    """Save what the proxy holds with rerun's own CLI (a late-joining client), until it stops growing."""
    cmd = [str(cli_binary()), grpc_url, "--save", str(out), "--bind", "127.0.0.1", "--port", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # not the shell's
    try:
        _wait(lambda: out.exists() and out.stat().st_size >= expect_bytes, f"{expect_bytes} bytes in {out}", 60)
        last = -1
        while (size := out.stat().st_size) != last:
            last = size
            time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def _entities(path: Path, recording_id: str) -> dict[str, list]:
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    (store,) = [s for s in reader.recordings() if s.recording_id == recording_id]
    by_entity: dict[str, list] = {}
    for chunk in reader.stream(store=store):
        by_entity.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return by_entity


def _column(batches, name) -> list:
    return [v for rb in batches if name in rb.schema.names for v in rb.column(name).to_pylist()]


# A stream saved from a live proxy has no footer (it never "ends"); the reader says so and scans it.
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_completed_runs_are_streamed_to_the_viewer(demo_home, tmp_path, capsys):
    from app.cli import build_parser
    from app.server import serve
    from app.web.context import ServeConfig

    args = build_parser().parse_args(["serve", "--port", "0", "--home", str(demo_home), "--rerun",
                                      "--rerun-port", "0", "--rerun-grpc-port", "0"])
    server = serve(ServeConfig(home=demo_home, port=0), args, block=False)
    try:
        streamer = server.rerun.streamer
        state = server.ctx.tuning
        runs = []
        for lam0 in (None, 2.0):
            if lam0 is not None:
                fb = dataclasses.replace(state.params.feedback, lambda0_px=lam0)
                state.set_params(dataclasses.replace(state.params, feedback=fb), rerun=False)
            runs.append(state.run())
            assert state.manager.wait_idle(120)
            _wait(lambda: len(streamer.streamed) == len(runs), f"run {len(runs)} streamed", 60)
        assert streamer.wait_idle(60) and not streamer.errors
        ids = [s.recording_id for s in streamer.streamed]
        assert ids == [f"demo-run{r.store_id}" for r in runs] and len(set(ids)) == 2

        out = tmp_path / "received.rrd"
        _receive(server.rerun.endpoints.grpc_url, out, expect_bytes=2 * 300 * 10_000)
        second = runs[1]
        data = _entities(out, ids[1])
        frames = [r.index for r in second.records]
        assert sorted(_column(data["/frame/colour"], "frame")) == frames
        fb = [r for r in second.records if isinstance(r.detail, FeedbackRecord)]
        assert len(fb) > 0.9 * len(frames)
        d_cd = sorted((f, v[0]) for f, v in zip(_column(data["/feedback/d_cd"], "frame"),
                                                _column(data["/feedback/d_cd"], "Scalars:scalars")))
        assert d_cd == [(r.index, pytest.approx(r.detail.d_cd_px)) for r in fb if r.detail.d_cd_px is not None]
        rows = sorted(zip(_column(data["/feedback/row"], "frame"), _column(data["/feedback/row"], "Scalars:scalars")))
        assert [int(v[0]) for _, v in rows] == [r.detail.row_id for r in fb]
        assert _column(data["/threshold/lambda0"], "Scalars:scalars")[0][0] == pytest.approx(2.0)
        boxes = _column(data["/frame/colour/tracker"], "Boxes2D:half_sizes")
        assert len([b for b in boxes if b]) == sum(r.box_xywh is not None for r in second.records)
        # The first run is there too, with the parameters it ran with.
        first = _entities(out, ids[0])
        assert _column(first["/threshold/lambda0"], "Scalars:scalars")[0][0] == pytest.approx(
            runs[0].request.params.feedback.lambda0_px)
        assert runs[0].request.params.feedback.lambda0_px != pytest.approx(2.0)
    finally:
        server.stop()
    assert not server.rerun.process.running
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "http://" in ln]
    assert len(lines) == 2 and _VIEWER_LINE.match(lines[1]) and lines[1].endswith("(each completed run streams to it)")


def test_jpeg_frames_are_compressed_once_per_frame():
    import cv2
    import numpy as np

    from app.rerun_export import JpegFrames

    loads = []

    def load(i):
        loads.append(i)
        return np.full((48, 64, 3), i * 20, np.uint8), None

    images = JpegFrames(load, 80)
    a = images.get(3, depth=False)
    b = images.get(3, depth=False)
    images.get(4, depth=False)
    assert a is b and loads == [3, 4]
    decoded = cv2.imdecode(np.frombuffer(a[0], np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (48, 64, 3) and abs(int(decoded.mean()) - 60) <= 2 and a[1] is None


# ---------------------------------------------------------------------------------------------------
# The sender's queue: newest wins, each run once, the tracker first


class _Manager:
    """What the streamer reads of a RunManager: its sequence, its frames, whether it has work."""

    def __init__(self, seq) -> None:
        from app.running import FrameCache

        self.seq = seq
        self.cache = FrameCache(seq)
        self.busy = False


class _State:
    def __init__(self, manager) -> None:
        self.manager = manager
        self.current = None


def _view(run_no: int, records):
    from app.tuning.runs import Run, RunRequest
    from app.tuning.state import RunView

    req = RunRequest("rgbd", None, 0, records[0].box_xywh or (1.0, 1.0, 4.0, 4.0), label=f"run {run_no}")
    run = Run(run_no, req, len(records), 0.0, records=list(records), done=True, store_id=run_no)
    return RunView(run, tuple(records), None, None, (), True)


def test_streamer_sends_each_run_once_newest_first_and_waits_for_the_tracker():
    from app.rerun_live import RunStreamer
    from app.running import track
    from app.web.context import Event, EventBus, Topic
    from sessions.synthetic import make_scenario

    seq = make_scenario("note", seed=0, frames=30)
    records = track(seq, "rgbd", seed=0).records
    manager = _Manager(seq)
    state = _State(manager)
    ctx = argparse.Namespace(bus=EventBus(), tuning=state, session_name="s")
    viewer = ViewerProcess("127.0.0.1", 0, 0)
    try:
        streamer = RunStreamer(ctx, viewer.wait_ready().grpc_url)

        def complete(view) -> None:
            state.current = view
            ctx.bus.publish(Event(Topic.RUN_UPDATED))

        manager.busy = True  # the tracker has work: run 1 is taken but waits at its first frame
        complete(_view(1, records))
        assert not streamer.wait_idle(0.5) and streamer.streamed == []
        complete(_view(2, records))  # overtaken by run 3 before it could be sent
        third = _view(3, records)
        complete(third)
        complete(third)  # a finished run is reported again (progress and finished): sent once
        state.current = None
        ctx.bus.publish(Event(Topic.RUN_UPDATED))  # no run (a session switch): nothing to send
        manager.busy = False
        assert streamer.wait_idle(30) and not streamer.errors
        assert [s.recording_id for s in streamer.streamed] == ["s-run1", "s-run3"]
        assert all(s.frames == len(records) for s in streamer.streamed)
        streamer.close()
    finally:
        viewer.stop()


def test_a_run_on_a_session_other_than_the_servers_current_is_streamed_under_its_own_name():
    """Each open session has its own tuning state (tabs open different sessions): the event names the
    state whose run finished, and the streamer sends that run, named after that session."""
    from app.rerun_live import RunStreamer
    from app.running import track
    from app.web.context import Event, EventBus, Topic
    from sessions.synthetic import make_scenario

    seq = make_scenario("note", seed=0, frames=30)
    records = track(seq, "rgbd", seed=0).records
    current, other = _State(_Manager(seq)), _State(_Manager(seq))
    other.ctx = argparse.Namespace(session_name="other")
    ctx = argparse.Namespace(bus=EventBus(), tuning=current, session_name="current")
    viewer = ViewerProcess("127.0.0.1", 0, 0)
    try:
        streamer = RunStreamer(ctx, viewer.wait_ready().grpc_url)
        other.current = _view(5, records)
        ctx.bus.publish(Event(Topic.RUN_UPDATED, data=other))
        assert streamer.wait_idle(60) and not streamer.errors
        assert [s.recording_id for s in streamer.streamed] == ["other-run5"]
        streamer.close()
    finally:
        viewer.stop()


# ---------------------------------------------------------------------------------------------------
# What the audience's viewer is given: a layout, and thresholds it can draw


def test_recording_has_the_layout_and_threshold_lines(tmp_path):
    from rerun.chunk import RrdReader

    from app.rerun_export import export_run
    from app.running import track
    from sessions.synthetic import make_scenario
    from tracker import registry

    seq = make_scenario("note", seed=0, frames=30)
    out = track(seq, "rgbd", seed=0, start=5)
    params = registry.get("rgbd").default_params()
    path = tmp_path / "r.rrd"
    export_run(path, seq, out.records, tracker="rgbd", params=params)
    reader = RrdReader(str(path))
    (bp,) = reader.blueprints()
    assert bp.application_id == "ctrack"
    data = {}
    for chunk in reader.stream():
        data.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    # A flat line from the run's first to its last frame (a static value would not be plotted).
    first, last = out.records[0].index, out.records[-1].index
    for entity, value in (("/threshold/lambda0", params.feedback.lambda0_px), ("/threshold/eps0", params.feedback.eps0_px),
                          ("/threshold/delta1", params.feedback.delta1)):
        assert sorted(_column(data[entity], "frame")) == [first, last] and first > 0
        assert [v[0] for v in _column(data[entity], "Scalars:scalars")] == [pytest.approx(value)] * 2
