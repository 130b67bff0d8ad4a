"""End-to-end fixtures: ``ctrack serve`` as a subprocess, headless Debian Chromium through playwright.

The server is started with ``--port 0`` and a temporary ``--home``; the fixture waits for the one
stdout line that carries the URL. Chromium is the system binary (``/usr/bin/chromium``); playwright's
own browser download is never used. Screenshots go to ``test-artifacts/`` (gitignored).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ARTIFACTS = REPO / "test-artifacts"
CHROMIUM = "/usr/bin/chromium"
_URL = re.compile(r"(http://\S+)")


@dataclass
class ServerProcess:
    proc: subprocess.Popen
    url: str
    home: Path
    output: list[str] = field(default_factory=list)  # stdout lines
    errors: list[str] = field(default_factory=list)  # stderr lines

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def start_server(home: Path, *args: str, timeout_s: float = 120.0) -> ServerProcess:
    """Start ``ctrack serve`` and return once it printed its URL line (it accepts connections then)."""
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--home", str(home), *args]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # SIGINT as in a terminal, whatever the launching shell did (a background job inherits it ignored): stop() uses it.
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: list[str] = []
    found: list[str] = []
    ready = threading.Event()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip("\n"))
            if not found and line.startswith("ctrack serve:"):
                m = _URL.search(line)
                if m:
                    found.append(m.group(1))
                    ready.set()
        ready.set()

    errors: list[str] = []

    def pump_err() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            errors.append(line.rstrip("\n"))

    threading.Thread(target=pump, daemon=True).start()
    threading.Thread(target=pump_err, daemon=True).start()
    if not ready.wait(timeout_s) or not found:
        proc.kill()
        raise RuntimeError("ctrack serve did not print its URL:\n" + "\n".join((lines + errors)[-40:]))
    return ServerProcess(proc, found[0], home, lines, errors)


def _chromium_missing() -> bool:
    return not Path(CHROMIUM).exists()


@pytest.fixture(scope="session")
def browser():
    if _chromium_missing():
        raise RuntimeError(f"{CHROMIUM} not found: install Debian's chromium to run the browser tests")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"],
        )
        yield b
        b.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(name="start_server", scope="session")
def start_server_fixture():
    return start_server


@pytest.fixture(scope="session")
def demo_home_template(tmp_path_factory) -> Path:
    """A data directory holding the bundled demo session, rendered once per test run."""
    from app.web.sessions_ui import ensure_demo
    from sessions.store import Store

    home = tmp_path_factory.mktemp("ctrack-demo-template") / "home"
    with Store(home) as store:
        ensure_demo(store)
    return home


@pytest.fixture()
def demo_home(demo_home_template, tmp_path) -> Path:
    """A fresh copy of the demo data directory (the demo's frames are rendered only once)."""
    home = tmp_path / "home"
    shutil.copytree(demo_home_template, home)
    return home


@pytest.fixture(scope="module")
def server_home(demo_home_template, tmp_path_factory) -> Path:
    home = tmp_path_factory.mktemp("ctrack-home") / "home"
    shutil.copytree(demo_home_template, home)
    return home


@pytest.fixture(scope="module")
def server(server_home, request) -> Iterator[ServerProcess]:
    srv = start_server(server_home)
    yield srv
    srv.stop()
    # The server's console, for a failure seen only in CI (a callback's error is a toast in the page).
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / f"server-{request.module.__name__.rsplit('.', 1)[-1]}.log").write_text(
        "\n".join(srv.output + ["--- stderr ---"] + srv.errors) + "\n")
