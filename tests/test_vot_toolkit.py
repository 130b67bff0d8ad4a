"""The real VOT toolkit (``.venv-vot``, from scripts/setup-vot.sh) runs ctrack's rgbd through ``ctrack trax``
on a generated 10-frame VOT-layout RGB-D clip: ``vot test``, then ``vot evaluate`` and ``vot analysis`` on
the multistart stack vot2022/rgbd (absent: empty) and the long-term stack vot2021/rgbd (absent: lastbox).

The two stacks are independent workspaces: the long-term one's toolkit runs in the background from the
start of the module (a chain of process start-ups on the core pytest leaves idle), its test checks it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
from pathlib import Path

import pytest

from app.cli import main
from tests.conftest import REPO
from tests.vot_clip import write_vot_clip

VOT = REPO / ".venv-vot" / "bin" / "vot"
pytestmark = pytest.mark.slow


def _vot(workspace, *argv: str, timeout: float = 900) -> str:
    assert VOT.is_file(), f"{VOT} is missing: run bash scripts/setup-vot.sh (setup.sh --test does)"
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    done = subprocess.run([str(VOT), *argv], cwd=workspace, capture_output=True, text=True, timeout=timeout, env=env)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-3000:]
    return out


@pytest.fixture(scope="module")
def clip_source(tmp_path_factory) -> Path:
    return write_vot_clip(tmp_path_factory.mktemp("vot") / "clip", n_frames=10)


def _workspace(root: Path, clip_source: Path, stack: str, absent: str):
    ws = root / stack.replace("/", "_")
    clip = ws / "sequences" / "clip"
    shutil.copytree(clip_source, clip)
    (ws / "sequences" / "list.txt").write_text("clip\n")  # present: the toolkit downloads nothing
    (ws / "config.yaml").write_text(f"registry:\n- ./trackers.ini\nstack: {stack}\n")
    assert main(["trax", "--tracker", "rgbd", "--seed", "1", "--absent", absent, "--write-config", str(ws)]) == 0
    return ws, clip


def _analysis(ws) -> dict:
    (report,) = sorted((ws / "analysis").glob("*.json"))
    return json.loads(report.read_text())


class _Background(threading.Thread):
    """Runs ``steps`` (toolkit calls) on a thread; :meth:`result` waits and re-raises what failed."""

    def __init__(self, *steps) -> None:
        super().__init__(daemon=True)
        self.steps, self.error = steps, None

    def run(self) -> None:
        try:
            for step in self.steps:
                step()
        except BaseException as err:  # noqa: BLE001 - re-raised on the test's thread
            self.error = err

    def result(self, timeout_s: float) -> None:
        self.join(timeout_s)
        assert not self.is_alive(), f"the toolkit did not finish in {timeout_s:g} s"
        if self.error is not None:
            raise self.error


@pytest.fixture(scope="module")
def long_term(tmp_path_factory, clip_source):
    """The long-term workspace, its ``vot evaluate`` and ``vot analysis`` started in the background."""
    ws, _ = _workspace(tmp_path_factory.mktemp("lt"), clip_source, "vot2021/rgbd", "lastbox")
    run = _Background(lambda: _vot(ws, "evaluate", "--workspace", str(ws), "ctrack_rgbd"),
                      lambda: _vot(ws, "analysis", "--workspace", str(ws), "ctrack_rgbd", "--format", "json"))
    run.start()
    yield ws, run
    run.join(1800)


def test_vot_test_evaluate_and_analysis_multistart(tmp_path, clip_source, long_term):
    # long_term: requested here only to start it, so that it runs alongside this test.
    ws, clip = _workspace(tmp_path, clip_source, "vot2022/rgbd", "empty")
    _vot(ws, "test", "ctrack_rgbd", "--sequence", str(clip))
    _vot(ws, "evaluate", "--workspace", str(ws), "ctrack_rgbd")
    conf = (ws / "results" / "ctrack_rgbd" / "baseline" / "clip" / "clip_00000000_confidence.value").read_text()
    # Frame 0 is the initialisation (no confidence); the others are rgbd's scores, as ctrack track gives them.
    trace = tmp_path / "t.jsonl"
    assert main(["track", str(clip), "--tracker", "rgbd", "--seed", "1", "--out", str(tmp_path / "r.txt"),
                 "--trace", str(trace)]) == 0
    scores = [json.loads(line)["score"] for line in trace.read_text().splitlines()]
    values = conf.split("\n")[:10]
    assert values[0] == "" and [float(v) for v in values[1:]] == pytest.approx(scores[1:], rel=1e-12)
    _vot(ws, "analysis", "--workspace", str(ws), "ctrack_rgbd", "--format", "json")
    result = _analysis(ws)
    assert result["toolkit"] == "0.7.4"
    accuracy, robustness = result["results"]["baseline"]["results"][2][0][:2]  # multistart average AR
    assert 0.5 < accuracy <= 1.0 and robustness == 1.0  # tracked the whole clip without failure


def test_vot_evaluate_long_term_stack_with_last_box(long_term):
    ws, run = long_term
    run.result(1800)
    experiment = _analysis(ws)["results"]["rgbd-unsupervised"]["results"]
    precision, recall, f_score = experiment[0][0]  # average_tpr: Pr, Re, F
    assert 0.5 < precision <= 1.0 and 0.5 < recall <= 1.0 and 0.5 < f_score <= 1.0
