"""A fresh clone with nothing beside it (no ../shared) starts: ``ctrack serve`` to its URL line, ``ctrack synth``.

The clone runs on this test run's interpreter and installed dependencies (no second pip install), with
its own code first on the path, from its own folder, with none of the variables that point at data.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.conftest import REPO

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("git") is None or not (REPO / ".git").exists(),
                                 reason="needs git and a git checkout of ctrack")]


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("fresh")
    dest = base / "ctrack"
    subprocess.run(["git", "clone", "-q", str(REPO), str(dest)], check=True, timeout=300)
    assert not (base / "shared").exists() and sorted(p.name for p in base.iterdir()) == ["ctrack"]
    return dest


def _env(clone: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("CTRACK_SHARED", "CTRACK_TEXTURES", "CTRACK_HOME", "PYTHONPATH")}
    env["PYTHONPATH"] = str(clone)  # the clone's code, not the checkout under test's (installed editable)
    return env


def _run(clone: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=clone, env=_env(clone), capture_output=True, text=True,
                          timeout=timeout)


def test_the_clone_runs_its_own_code(clone: Path) -> None:
    out = _run(clone, "-c", "import app, sessions, tracker; print(app.__file__, sessions.__file__, tracker.__file__)")
    assert out.returncode == 0, out.stderr
    assert all(Path(f).is_relative_to(clone) for f in out.stdout.split()), out.stdout


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_serve_reaches_its_url_line_in_a_fresh_clone(clone: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", "0"], cwd=clone, env=_env(clone),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    seen: list[str] = []
    try:
        while True:
            line = lines.get(timeout=600)  # the first start renders the demo: generous under load
            assert line is not None, f"serve exited ({proc.wait(30)}) before its URL line:\n{''.join(seen)}"
            seen.append(line)
            if line.startswith("ctrack serve: session") and "http://" in line:
                break
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0, "".join(seen)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    text = "".join(seen)
    assert "error" not in text.lower() and "Traceback" not in text, text
    assert (clone / "ctrack-data" / "ctrack.db").is_file()  # the data directory made on first start


@pytest.mark.slow
def test_synth_in_a_fresh_clone(clone: Path, tmp_path: Path) -> None:
    out = _run(clone, "-m", "app.cli", "synth", "glove2", "--out", str(tmp_path / "g"), "--frames", "30")
    assert out.returncode == 0, out.stderr
    textures = json.loads((tmp_path / "g" / "sequence.json").read_text())
    assert "builtin dead-leaves" in json.dumps(textures)
