"""The real VOT toolkit (``.venv-vot``, from scripts/setup-vot.sh) runs ctrack's rgbd through ``ctrack trax``
on a generated 10-frame VOT-layout RGB-D clip: ``vot test``, then ``vot evaluate`` and ``vot analysis`` on
the multistart stack vot2022/rgbd (absent: empty) and the long-term stack vot2021/rgbd (absent: lastbox)."""

from __future__ import annotations

import json
import os
import subprocess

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


def _workspace(tmp_path, stack: str, absent: str):
    ws = tmp_path / stack.replace("/", "_")
    clip = write_vot_clip(ws / "sequences" / "clip", n_frames=10)
    (ws / "sequences" / "list.txt").write_text("clip\n")  # present: the toolkit downloads nothing
    (ws / "config.yaml").write_text(f"registry:\n- ./trackers.ini\nstack: {stack}\n")
    assert main(["trax", "--tracker", "rgbd", "--seed", "1", "--absent", absent, "--write-config", str(ws)]) == 0
    return ws, clip


def _analysis(ws) -> dict:
    (report,) = sorted((ws / "analysis").glob("*.json"))
    return json.loads(report.read_text())


def test_vot_test_evaluate_and_analysis_multistart(tmp_path, capsys):
    ws, clip = _workspace(tmp_path, "vot2022/rgbd", "empty")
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


def test_vot_evaluate_long_term_stack_with_last_box(tmp_path):
    ws, _ = _workspace(tmp_path, "vot2021/rgbd", "lastbox")
    _vot(ws, "evaluate", "--workspace", str(ws), "ctrack_rgbd")
    _vot(ws, "analysis", "--workspace", str(ws), "ctrack_rgbd", "--format", "json")
    experiment = _analysis(ws)["results"]["rgbd-unsupervised"]["results"]
    precision, recall, f_score = experiment[0][0]  # average_tpr: Pr, Re, F
    assert 0.5 < precision <= 1.0 and 0.5 < recall <= 1.0 and 0.5 < f_score <= 1.0
