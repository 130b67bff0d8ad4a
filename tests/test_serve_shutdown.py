"""``ctrack serve`` stops cleanly on Ctrl-C, even while its threads are still decoding the sequence."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import threading

import pytest

from app.running import FrameCache, LoadCancelled
from sessions.synthetic import make_scenario

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)


def test_frame_cache_load_stops_when_asked_and_caches_nothing():
    cache = FrameCache(make_scenario("book", seed=0, frames=40))
    seen = []

    def stop() -> bool:
        seen.append(1)
        return len(seen) > 5

    with pytest.raises(LoadCancelled, match="frame 5"):
        cache.load(should_stop=stop)
    assert len(cache.load()) == 40  # a later load decodes everything


@pytest.fixture(scope="module")
def demo_template(tmp_path_factory):
    """A data directory with the bundled demo, rendered once for the module (each start copies it)."""
    from app.web.sessions_ui import ensure_demo
    from sessions.store import Store

    home = tmp_path_factory.mktemp("serve-demo") / "home"
    with Store(home) as store:
        ensure_demo(store)
    return home


def _home(template, tmp_path, name: str = "home"):
    shutil.copytree(template, tmp_path / name)
    return tmp_path / name


def _start_serve(home, *extra: str, sigint=signal.SIG_DFL) -> tuple[subprocess.Popen, list[str]]:
    """``ctrack serve`` up to its URL line. The child's SIGINT disposition is set here, not inherited: a
    test run started as a background job of a script inherits SIGINT ignored, and Python then installs
    no KeyboardInterrupt handler (Ctrl+C would do nothing)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--home", str(home), "--port", "0", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, sigint),
    )
    lines: list[str] = []
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("ctrack serve: session") and "http://" in line:
                break
        else:
            raise AssertionError(f"serve ended before its URL line:\n{''.join(lines)[-2000:]}")
    except BaseException:
        _kill(proc)
        raise
    return proc, lines


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


def _signal_and_wait(proc: subprocess.Popen, lines: list[str], *signals: int, gap_s: float = 0.0) -> tuple[int, str]:
    try:
        for k, sig in enumerate(signals):
            if k:
                threading.Event().wait(gap_s)
            proc.send_signal(sig)
        assert proc.stdout is not None
        rest = proc.stdout.read()
        return proc.wait(timeout=60), "".join(lines) + rest
    finally:
        _kill(proc)


def _serve_then_interrupt(home, delay_s: float) -> tuple[int, str]:
    proc, lines = _start_serve(home)
    # Interrupt while the tuning worker decodes the demo and the prefetchers fill the frame cache.
    threading.Event().wait(delay_s)
    return _signal_and_wait(proc, lines, signal.SIGINT)


@pytest.mark.slow
def test_ctrl_c_right_after_start_exits_cleanly(tmp_path, demo_template):
    # Before the server closed its threads, 2–5 of 6 such interrupts aborted the process (SIGABRT,
    # "terminate called without an active exception": a decoder still inside cv2 at exit).
    for k, delay in enumerate((0.2, 1.0, 1.0)):
        rc, out = _serve_then_interrupt(_home(demo_template, tmp_path, f"h{k}"), delay)
        assert rc == 0, f"exit {rc} after Ctrl-C at {delay} s:\n{out[-2000:]}"
        assert "terminate called" not in out
        # The exit line says what happened, not "no frames sent".
        assert "ctrack serve: stopped (no browser stepped or played a sequence" in out, out[-2000:]
        assert "no frames sent" not in out


@pytest.mark.slow
def test_sigterm_stops_cleanly_even_with_sigint_ignored(tmp_path, demo_template):
    # A server started by a script in the background (SIGINT ignored) still stops on SIGTERM, cleanly.
    proc, lines = _start_serve(_home(demo_template, tmp_path), sigint=signal.SIG_IGN)
    rc, out = _signal_and_wait(proc, lines, signal.SIGINT, signal.SIGTERM, gap_s=0.5)
    assert rc == 0, out[-2000:]
    assert "ctrack serve: stopped" in out and "terminate called" not in out


@pytest.mark.slow
def test_a_second_signal_exits_at_once(tmp_path, demo_template):
    proc, lines = _start_serve(_home(demo_template, tmp_path))
    rc, out = _signal_and_wait(proc, lines, signal.SIGINT, signal.SIGTERM)
    # Either the clean stop finished first (0) or the second signal ended it (128 + SIGTERM).
    assert rc in (0, 128 + signal.SIGTERM), out[-2000:]
    assert "Traceback" not in out


@pytest.mark.slow
def test_first_start_creates_the_data_directory_and_prints_the_url_once(tmp_path):
    home = tmp_path / "new" / "ctrack-data"
    proc, lines = _start_serve(home)
    rc, out = _signal_and_wait(proc, lines, signal.SIGINT)
    assert rc == 0, out[-2000:]
    assert home.is_dir() and (home / "ctrack.db").is_file()
    assert len([ln for ln in out.splitlines() if "http://" in ln]) == 1, out


@pytest.mark.slow
def test_a_taken_port_is_named_with_the_one_used(tmp_path, demo_template):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--home", str(_home(demo_template, tmp_path)),
             "--port", str(port)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        lines: list[str] = []
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.append(line)
                if line.startswith("ctrack serve: session") and "http://" in line:
                    break
        finally:
            rc, out = _signal_and_wait(proc, lines, signal.SIGINT)
    notice = [ln for ln in out.splitlines() if "is in use" in ln]
    assert len(notice) == 1 and f"port {port} is in use; serving on port " in notice[0], out
    used = int(notice[0].rsplit("port ", 1)[1].split()[0])
    assert used != port and f":{used}/" in lines[-1]
