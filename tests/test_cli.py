"""The CLI contract: track → results file in the dataset's convention → eval; table; errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from sessions.frames import ABSENT, Frame, GroundTruth
from sessions.readers import write_sequence
from tests.conftest import OTB_DIR
from tests.fixtures_readers import otb_copy


def _tiny_sequence(tmp_path, n=6):
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        colour = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        depth = np.full((48, 64), 1.5, np.float32)
        gt = ABSENT if i == n - 1 else GroundTruth.box(10 + i, 8, 12, 10)
        frames.append(Frame(i, colour, depth, i / 30.0, gt))
    return write_sequence(tmp_path / "seq", "tiny", 30.0, frames, colour_ext=".png")


def test_track_then_eval_static(tmp_path, capsys):
    seq = _tiny_sequence(tmp_path)
    out, trace = tmp_path / "r.txt", tmp_path / "t.jsonl"
    assert main(["track", str(seq), "--tracker", "static", "--out", str(out), "--trace", str(trace)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "10,8,12,10" and lines[-1] == "10,8,12,10" and len(lines) == 6
    records = [json.loads(line) for line in trace.read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(6))
    assert records[1]["box"] == [10.0, 8.0, 12.0, 10.0] and records[1]["time_ms"] >= 0
    capsys.readouterr()
    assert main(["eval", str(seq), str(out), "--json"]) == 0
    score = json.loads(capsys.readouterr().out)
    # static box vs GT moving 1 px/frame: IoU 1, 11/13, 10/14, 9/15 > 0.5; 8/16 is not (strict);
    # the last frame is absent in GT while the tracker reports a box: a failure.
    assert score["n_scored"] == 6 and score["sr"] == pytest.approx(100 * 4 / 6)
    assert score["cle"] == pytest.approx(np.mean([0, 1, 2, 3, 4]))


def test_track_with_init_box_and_absent_output(tmp_path):
    seq = _tiny_sequence(tmp_path)
    out = tmp_path / "r.txt"
    assert main(["track", str(seq), "--tracker", "static", "--out", str(out), "--init", "1,2,3,4", "--start", "2"]) == 0
    assert out.read_text().splitlines() == ["nan,nan,nan,nan"] * 2 + ["1,2,3,4"] * 4


def test_otb_results_are_one_based(tmp_path):
    out = tmp_path / "r.txt"
    # Football1's layout: 81 images, a TAB-separated GT covering 74 of them.
    seq = otb_copy(tmp_path, "Football1", n_images=81,
                   gt_text="".join(f"{153 + i}\t{105 + i}\t26\t43\n" for i in range(74)))
    assert main(["track", str(seq), "--tracker", "static", "--out", str(out)]) == 0
    gt_first = (seq / "groundtruth_rect.txt").read_text().splitlines()[0]
    lines = out.read_text().splitlines()
    assert len(lines) == 81  # one line per image, GT covers 74
    assert [float(v) for v in lines[0].split(",")] == [float(v) for v in gt_first.replace("\t", ",").split(",")]


@pytest.mark.slow
def test_table_static_json(tmp_path, capsys):
    seq = _tiny_sequence(tmp_path)
    assert main(["table", "--trackers", "static", str(seq), "--json"]) == 0
    row = json.loads(capsys.readouterr().out.splitlines()[0])
    assert row["tracker"] == "static" and row["sr"]["mean"] == pytest.approx(100 * 4 / 6)
    assert main(["table", "--trackers", "static", str(seq), "--markdown"]) == 0
    md = capsys.readouterr().out
    assert md.startswith("| sequence | static SR % | static CLE px | frames |") and "| tiny | 66.7 | 2.0 | 6 |" in md


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["track", "/nonexistent/seq", "--tracker", "static", "--out", "x.txt"], "does not exist"),
        (["track", "SEQ", "--tracker", "nope", "--out", "x.txt"], "unknown tracker 'nope'"),
        (["track", "SEQ", "--tracker", "static", "--out", "x.txt", "--init", "1,2,3"], "expected 4 values"),
        (["track", "SEQ", "--tracker", "static", "--out", "x.txt", "--params", "missing.json"], "parameter file not found"),
        (["eval", "SEQ", "missing.txt"], "results file not found"),
    ],
)
def test_errors_are_one_line_without_traceback(tmp_path, capsys, argv, message):
    seq = _tiny_sequence(tmp_path)
    argv = [str(seq) if a == "SEQ" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_synth_same_seed_same_bytes_and_every_command_reads_it(tmp_path, capsys, monkeypatch):
    import app.running
    from sessions.readers import CtrackSequence
    from tests.test_readers_ctrack import folder_digest

    bars = []
    real_progress = app.running._progress

    def recording_progress(iterable, **kwargs):
        bars.append(kwargs)
        return real_progress(iterable, **kwargs)

    monkeypatch.setattr(app.running, "_progress", recording_progress)
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert main(["synth", "glove2", "--out", str(out), "--seed", "1", "--frames", "30"]) == 0
    assert bars == [{"total": 30, "desc": "synth glove2"}] * 2  # the frame stream goes through the progress bar
    assert folder_digest(a) == folder_digest(b)
    seq = CtrackSequence(a)
    assert (len(seq), seq.source["scenario"], seq.source["seed"]) == (30, "glove2", 1)

    # An existing sequence is not replaced silently; --overwrite replaces it, and another seed differs.
    capsys.readouterr()
    assert main(["synth", "glove2", "--out", str(a), "--seed", "2", "--frames", "30"]) == 2
    err = capsys.readouterr().err
    assert "use --overwrite" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert folder_digest(a) == folder_digest(b)
    assert main(["synth", "glove2", "--out", str(a), "--seed", "2", "--frames", "30", "--overwrite"]) == 0
    assert folder_digest(a) != folder_digest(b) and CtrackSequence(a).source["seed"] == 2

    # Readable by every command that takes a sequence.
    out = tmp_path / "r.txt"
    assert main(["track", str(b), "--tracker", "static", "--out", str(out)]) == 0
    assert len(out.read_text().splitlines()) == 30
    capsys.readouterr()
    assert main(["eval", str(b), str(out), "--json"]) == 0
    scored = sum(g.state.value != "unlabelled" for g in CtrackSequence(b).ground_truth)
    assert json.loads(capsys.readouterr().out)["n_scored"] == scored == 30
    assert main(["table", "--trackers", "static", str(b), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames_scored"] == 30


@pytest.mark.slow
@pytest.mark.shared_data
def test_table_static_on_every_shared_otb_sequence(capsys):
    """The issue's "done when": the static baseline over all shared OTB sequences, checked against SR and
    CLE computed here straight from the GT files (static box = GT row 1 in every frame)."""
    import re

    from tests.conftest import OTB_NAMES

    assert main(["table", "--trackers", "static", *(str(OTB_DIR / n) for n in OTB_NAMES), "--json"]) == 0
    rows = {r["sequence"]: r for r in map(json.loads, capsys.readouterr().out.splitlines())}
    assert set(rows) == set(OTB_NAMES)
    for name in OTB_NAMES:
        text = (OTB_DIR / name / "groundtruth_rect.txt").read_text().split("\n")
        g = np.array([[float(v) for v in re.split(r"[,\t ]+", line.strip())] for line in text if line.strip()])
        b = g[0]
        iw = np.clip(np.minimum(g[:, 0] + g[:, 2], b[0] + b[2]) - np.maximum(g[:, 0], b[0]), 0, None)
        ih = np.clip(np.minimum(g[:, 1] + g[:, 3], b[1] + b[3]) - np.maximum(g[:, 1], b[1]), 0, None)
        overlap = iw * ih / (g[:, 2] * g[:, 3] + b[2] * b[3] - iw * ih)
        cle = np.hypot(g[:, 0] + g[:, 2] / 2 - b[0] - b[2] / 2, g[:, 1] + g[:, 3] / 2 - b[1] - b[3] / 2)
        row = rows[name]
        assert row["frames_scored"] == len(g)  # Football1: its 74 GT lines, not its 81 images
        assert row["sr"]["mean"] == pytest.approx(100 * np.mean(overlap > 0.5))
        assert row["cle"]["mean"] == pytest.approx(cle.mean())


def test_eval_human_table_names_every_metric(tmp_path, capsys):
    seq = _tiny_sequence(tmp_path)
    out = tmp_path / "r.txt"
    assert main(["track", str(seq), "--tracker", "static", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["eval", str(seq), str(out)]) == 0
    # Per-frame IoU of the static box against GT moving 1 px/frame, then the absent frame with a box (0).
    ious = np.array([1, 11 / 13, 10 / 14, 9 / 15, 8 / 16, 0])
    auc = np.mean([np.mean(ious > t) for t in np.linspace(0, 1, 21)])
    assert capsys.readouterr().out.splitlines() == [
        "sequence  tiny",
        "frames    6 scored (1 absent in GT, 0 lost)",
        "SR        66.7 %   (IoU > 0.5)",
        "CLE       2.0 px",
        f"AUC       {auc:.3f}",
        "P@20      100.0 %",
    ]


@pytest.mark.slow
@pytest.mark.shared_data  # the real Couple, on which the default search moves the box > 4 px
def test_track_params_file_is_applied(tmp_path, capsys):
    couple = str(OTB_DIR / "Couple")
    default, narrow = tmp_path / "default.txt", tmp_path / "narrow.txt"
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"search_radius_px": 4.0}))
    assert main(["track", couple, "--tracker", "ct", "--out", str(default)]) == 0
    assert main(["track", couple, "--tracker", "ct", "--out", str(narrow), "--params", str(params)]) == 0
    boxes = [np.array([[float(v) for v in line.split(",")] for line in p.read_text().splitlines()])
             for p in (default, narrow)]
    # CT searches candidates closer than the radius: with 4 px the box moves < 4 px a frame; the default
    # (25 px) run moves further on Couple.
    steps = [np.hypot(*np.diff(b[:, :2], axis=0).T).max() for b in boxes]
    assert steps[1] < 4.0 < steps[0]
    params.write_text(json.dumps({"n_features": 0}))
    capsys.readouterr()
    assert main(["track", couple, "--tracker", "ct", "--out", str(narrow), "--params", str(params)]) == 2
    assert "n_features" in capsys.readouterr().err


@pytest.mark.slow
def test_track_imports_only_what_tracking_needs(tmp_path):
    # Start-up time (issue #21): `ctrack track` must not pay for the web tool's, Dask's or optuna's imports.
    import subprocess
    import sys

    seq = _tiny_sequence(tmp_path)
    probe = ("import sys; from app.cli import main; "
             f"code = main(['track', {str(seq)!r}, '--tracker', 'static', '--out', {str(tmp_path / 'r.txt')!r}]); "
             "print(code, sorted(m for m in ('viser', 'distributed', 'optuna', 'rerun', 'matplotlib') "
             "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.split("\n")[-2] == "0 []", out.stdout + out.stderr
