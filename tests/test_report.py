"""ctrack report: got10k-equal curves, the HTML/PDF report of stored runs, eval --protocol."""

from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pytest

from app.cli import main
from app.report.curves import evaluate_records
from app.report.plots import precision_figure, success_figure
from app.report.records import ResultsRecord, RunTrace, run_trace
from app.running import open_sequence_arg, track
from sessions.frames import ABSENT, Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store
from tracker import registry
from tracker.params import to_dict
from tracker.types import BoxXYWH

# --------------------------------------------------------------------------------------------------
# got10k's OTB evaluation, written here from its documented definitions (got10k.utils.metrics and
# ExperimentOTB._calc_curves / report), independently of sessions.evaluate.


def _got10k_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x1 = np.maximum(a[:, 0], b[:, 0])
    y1 = np.maximum(a[:, 1], b[:, 1])
    x2 = np.minimum(a[:, 0] + a[:, 2], b[:, 0] + b[:, 2])
    y2 = np.minimum(a[:, 1] + a[:, 3], b[:, 1] + b[:, 3])
    inter = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    return inter / (union + np.finfo(float).eps)


def _got10k_centre_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ca = a[:, :2] + (a[:, 2:] - 1) / 2.0
    cb = b[:, :2] + (b[:, 2:] - 1) / 2.0
    return np.sqrt(np.sum((ca - cb) ** 2, axis=1))


def _got10k_curves(boxes: np.ndarray, anno: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ious = _got10k_iou(boxes, anno)[:, None]
    errs = _got10k_centre_error(boxes, anno)[:, None]
    succ = np.mean(np.greater(ious, np.linspace(0, 1, 21)[None, :]), axis=0)  # NaN (lost) is never greater
    prec = np.mean(np.less_equal(errs, np.arange(0, 51)[None, :]), axis=0)
    return succ, prec


def _trace(boxes: list[BoxXYWH | None], seed: int = 0) -> RunTrace:
    return RunTrace(seed, 100.0, tuple(boxes), (None,) * len(boxes))


def _small_case() -> tuple[list[ResultsRecord], dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    """Two sequences × two trackers of hand-made boxes (some lost), as records and as got10k arrays."""
    rng = np.random.default_rng(3)
    records, arrays = [], {"good": [], "drifty": []}
    for s, n in (("seqA", 40), ("seqB", 25)):
        anno = np.column_stack([np.arange(n) * 2.0 + 10, np.full(n, 30.0), np.full(n, 24.0), np.full(n, 18.0)])
        gt = tuple(GroundTruth.box(*row) for row in anno)
        for name, noise in (("good", 2.0), ("drifty", 9.0)):
            boxes = anno + rng.normal(0, noise, anno.shape) * np.array([1, 1, 0.3, 0.3])
            boxes[0] = anno[0]  # got10k overwrites the first frame with the GT; ctrack's init frame is it
            lost = rng.random(n) < (0.05 if name == "good" else 0.2)
            lost[0] = False
            boxes[lost] = np.nan
            tboxes = [None if np.isnan(b[0]) else BoxXYWH(*b) for b in boxes]
            records.append(ResultsRecord(s, name, gt, (_trace(tboxes),), where=f"{s}/{name}"))
            arrays[name].append((boxes, anno))
    return records, arrays


def test_curves_equal_got10k_on_a_small_case():
    records, arrays = _small_case()
    ev = evaluate_records(records, "otb")
    for name, seqs in arrays.items():
        per_seq = [_got10k_curves(b, a) for b, a in seqs]
        for (succ, prec), s in zip(per_seq, ("seqA", "seqB")):
            cell = ev.cell(s, name)
            np.testing.assert_allclose(cell.curves.success, succ, atol=1e-12)
            np.testing.assert_allclose(cell.curves.precision, prec, atol=1e-12)
        succ = np.mean([c[0] for c in per_seq], axis=0)  # got10k: the mean of the sequences' curves
        prec = np.mean([c[1] for c in per_seq], axis=0)
        np.testing.assert_allclose(ev.overall[name].success, succ, atol=1e-12)
        np.testing.assert_allclose(ev.overall[name].precision, prec, atol=1e-12)
        assert ev.overall[name].auc == pytest.approx(np.mean(succ))  # success_score
        assert ev.overall[name].p20 == pytest.approx(100 * prec[20])  # precision_score
        assert ev.overall[name].sr == pytest.approx(100 * succ[10])  # success_rate
    # The figures draw exactly those curves, with the score in the legend, best first.
    fig = success_figure(ev.overall, ev.names, "t")
    (ax,) = fig.axes
    drawn = {line.get_label(): line.get_ydata() for line in ax.get_lines()}
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == sorted(legend, key=lambda t: -float(re.search(r"\[(.*)\]", t).group(1)))
    for name in arrays:
        label = f"{name} [{ev.overall[name].auc:.3f}]"
        np.testing.assert_allclose(drawn[label], ev.overall[name].success)
    fig = precision_figure(ev.overall, ev.names, "t")
    drawn = {line.get_label(): line.get_ydata() for line in fig.axes[0].get_lines() if not line.get_label().startswith("_")}
    for name in arrays:
        np.testing.assert_allclose(drawn[f"{name} [{ev.overall[name].p20 / 100:.3f}]"], ev.overall[name].precision)


def test_sequence_curve_is_the_mean_over_seeds():
    gt = tuple(GroundTruth.box(0, 0, 10, 10) for _ in range(4))
    a = [BoxXYWH(0, 0, 10, 10)] * 4
    b = [BoxXYWH(0, 0, 10, 10), None, None, None]
    rec = ResultsRecord("s", "t", gt, (_trace(a, 0), _trace(b, 1)))
    cell = evaluate_records([rec]).cell("s", "t")
    assert cell.curves.success[5] == pytest.approx((1.0 + 0.25) / 2)
    assert [s.sr for s in cell.scores] == [100.0, 25.0]


def test_a_duplicate_sequence_and_tracker_is_refused_by_name():
    rec = ResultsRecord("s", "t", (GroundTruth.box(0, 0, 5, 5),), (_trace([BoxXYWH(0, 0, 5, 5)]),), where="a.jsonl:1")
    with pytest.raises(ValueError, match=r"s / t appears twice \(a.jsonl:1 and b.jsonl:3\)"):
        evaluate_records([rec, ResultsRecord(**{**rec.__dict__, "where": "b.jsonl:3"})])


# --------------------------------------------------------------------------------------------------
# The record format through the CLI


def _tiny_sequence(tmp_path, n=12):
    """A box moving 1 px/frame, GT-absent on the last two frames."""
    rng = np.random.default_rng(0)
    gts = [GroundTruth.box(10 + i, 8, 12, 10) for i in range(n - 2)] + [ABSENT, ABSENT]
    frames = [Frame(i, rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), np.full((48, 64), 1.5, np.float32), i / 30.0, g)
              for i, g in enumerate(gts)]
    return write_sequence(tmp_path / "seq", "tiny", 30.0, frames, colour_ext=".png")


def _stored_runs(tmp_path, runs: list[tuple[str, int, int]]):
    """A store with the tiny sequence as session 'tiny' and finished runs (tracker, seed, start frame)."""
    seq_dir = _tiny_sequence(tmp_path)
    home = tmp_path / "home"
    ids = []
    with Store(home) as store:
        store.create_session("tiny", seq_dir, import_gt=True)
        seq = store.open_sequence("tiny")
        for tracker, seed, start in runs:
            outcome = track(seq, tracker, seed=seed, start=start, init_box=seq.ground_truth[start].box_xywh)
            info = store.start_run("tiny", tracker, to_dict(outcome_params(tracker)), start_frame=start,
                                   init_box=outcome.init_box, seed=seed)
            store.append_frames(info.id, outcome.records)
            store.finish_run(info.id)
            ids.append(info.id)
    return home, ids


def outcome_params(tracker: str):
    return registry.get(tracker).default_params()


@pytest.mark.slow
def test_rgbd_trace_carries_the_fired_row_and_mode():
    seq = open_sequence_arg("synth:note", frames=30)
    outcome = track(seq, "rgbd", seed=1)
    trace = run_trace(outcome, 1)
    assert trace.feedback_row is not None and trace.feedback_mode is not None
    assert trace.feedback_row[0] is None  # the init frame: no feedback yet
    for r in outcome.records[1:]:
        assert trace.feedback_row[r.index] == r.detail.row_id
        assert trace.feedback_mode[r.index] == r.detail.mode.value
        assert trace.confidence[r.index] == r.score
    assert run_trace(track(seq, "static"), 0).feedback_row is None


def _images(html: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', html)]


@pytest.mark.slow
def test_report_is_one_self_contained_file_with_table_plots_and_provenance(tmp_path, capsys):
    home, ids = _stored_runs(tmp_path, [("static", 0, 0), ("ct", 0, 0), ("ct", 1, 0)])
    out, pdf = tmp_path / "report.html", tmp_path / "report.pdf"
    argv = ["report", *(f"run:{i}" for i in ids), "--home", str(home), "--out", str(out), "--pdf", str(pdf),
            "--title", "tiny check"]
    assert main(argv) == 0
    html = out.read_text()
    # Self-contained: no script, stylesheet or image fetched from anywhere.
    assert "<script" not in html and not re.search(r'(src|href)="(?!data:)', html)
    images = _images(html)
    assert len(images) == 2 + 2 and all(i.startswith(b"\x89PNG") for i in images)  # 2 overall + 2 for the sequence
    for text in ("tiny check", f"stored runs {ids[1]}, {ids[2]} of session tiny", "search_radius_px", "static SR %",
                 "ct fps", "mean ± sd over 1/2 seeds"):
        assert text in html, text
    from app.commands.report import load_inputs

    recs = load_inputs([f"run:{i}" for i in ids], home)
    ct = next(r for r in recs if r.tracker == "ct")
    assert ct.seeds == [0, 1] and ct.name == "ct"
    sr = [s.sr for s in ct.scores()]
    assert f"{np.mean(sr):.1f} ± {np.std(sr, ddof=1):.1f}" in html  # the table shows mean ± sd over seeds
    assert recs[0].software_version in html
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF") and len(re.findall(rb"/Type\s*/Page\b", data)) == 1 + 4  # the table, 4 figures


@pytest.mark.slow
def test_report_under_vot_lt_adds_tracking_precision_recall(tmp_path):
    home, ids = _stored_runs(tmp_path, [("ct", 0, 0)])
    out = tmp_path / "lt.html"
    assert main(["report", f"run:{ids[0]}", "--home", str(home), "--out", str(out), "--protocol", "vot-lt"]) == 0
    html = out.read_text()
    assert "Tracking precision/recall" in html and "ct F" in html and "protocol <b>vot-lt</b>" in html
    assert len(_images(html)) == 3 + 3


@pytest.mark.slow
def test_report_of_stored_runs_scores_as_the_store_did(tmp_path, capsys):
    home, ids = _stored_runs(tmp_path, [("rgbd", 4, 2), ("rgbd", 5, 0)])  # different first frames: two records
    out = tmp_path / "runs.html"
    assert main(["report", *(f"run:{i}" for i in ids), "--home", str(home), "--out", str(out)]) == 0
    html = out.read_text()
    assert f"rgbd #{ids[0]}" in html and f"rgbd #{ids[1]}" in html
    assert "Table 1 row and feedback mode" in html  # the rgbd strip
    from app.commands.report import load_inputs

    late, whole = load_inputs([f"run:{i}" for i in ids], home)
    assert late.first_frame == 2 and len(late.gt) == 10 and whole.first_frame == 0
    with Store(home) as store:
        for rec, run_id in ((late, ids[0]), (whole, ids[1])):
            (score,) = rec.scores()
            stored = store.get_run(run_id).metrics
            assert score.sr == pytest.approx(stored["sr"]) and score.auc == pytest.approx(stored["auc"])
            assert math.isfinite(rec.runs[0].fps)
        running = store.start_run("tiny", "static", {}, start_frame=0, init_box=(1, 1, 4, 4))
    assert main(["report", f"run:{running.id}", "--home", str(home), "--out", str(out)]) == 2
    assert "is running, not finished" in capsys.readouterr().err
    assert main(["report", "run:x", "--home", str(home), "--out", str(out)]) == 2
    assert "expected run:ID with a numeric id" in capsys.readouterr().err
    assert main(["report", "results.jsonl", "--home", str(home), "--out", str(out)]) == 2


def test_eval_protocols_and_vot_lt_confidences(tmp_path, capsys):
    seq = _tiny_sequence(tmp_path)  # frames 10, 11 GT-absent; the static tracker keeps its box there
    out, trace = tmp_path / "r.txt", tmp_path / "t.jsonl"
    assert main(["track", str(seq), "--tracker", "static", "--out", str(out), "--trace", str(trace)]) == 0
    capsys.readouterr()
    scores = {}
    for protocol in ("princeton", "otb"):
        assert main(["eval", str(seq), str(out), "--json", "--protocol", protocol]) == 0
        scores[protocol] = json.loads(capsys.readouterr().out)
    assert scores["princeton"]["n_scored"] == 12 and scores["otb"]["n_scored"] == 10
    assert scores["princeton"]["sr"] == pytest.approx(100 * 4 / 12) and scores["otb"]["sr"] == pytest.approx(100 * 4 / 10)
    # vot-lt: confidences from the trace; a low one on the absent frames lets a threshold drop them.
    lines = [json.loads(x) for x in trace.read_text().splitlines()]
    for rec in lines:
        rec["score"] = 0.1 if rec["frame"] >= 10 else 0.9
    trace.write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert main(["eval", str(seq), str(out), "--json", "--protocol", "vot-lt", "--confidence", str(trace)]) == 0
    lt = json.loads(capsys.readouterr().out)
    ious = np.array([(12 - i) / (12 + i) for i in range(10)])
    assert lt["precision"] == pytest.approx(ious.mean()) and lt["recall"] == pytest.approx(ious.mean())
    assert lt["f_threshold"] == 0.9
    assert main(["eval", str(seq), str(out), "--protocol", "vot-lt"]) == 0  # no confidences: one operating point
    text = capsys.readouterr().out
    assert "(protocol vot-lt)" in text and f"Pr / Re   {ious.sum() / 12:.3f} / {ious.mean():.3f}" in text
    trace.write_text('{"frame": 99, "score": 1}\n')
    assert main(["eval", str(seq), str(out), "--protocol", "vot-lt", "--confidence", str(trace)]) == 2
    assert "t.jsonl:line 1: frame 99 outside" in capsys.readouterr().err


# ---- reports of table / sweep results and of stored studies -----------------------------------------


@pytest.fixture(scope="module")
def table_run(tmp_path_factory) -> tuple[list[dict], str, object]:
    """One small table (2 trackers, 2 sequences, ct on 2 seeds) with --json and --plots: its cells, its
    stderr and the plots folder."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("table")
    plots = tmp / "plots"
    argv = ["table", "--trackers", "ct,static", "--seeds", "2", "synth:note:0", "synth:book:1",
            "--frames", "30", "--workers", "1", "--json", "--home", str(tmp / "home"), "--plots", str(plots)]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert main(argv) == 0, err.getvalue()
    return [json.loads(line) for line in out.getvalue().splitlines()], err.getvalue(), plots


@pytest.mark.slow
def test_report_of_a_table_json_file_scores_as_the_table_did(table_run, tmp_path, capsys):
    cells, _, _ = table_run
    results = tmp_path / "table.jsonl"
    results.write_text("".join(json.dumps(c) + "\n" for c in cells))
    out = tmp_path / "table.html"
    assert main(["report", str(results), "--out", str(out)]) == 0
    assert "report: 2 tracker(s) × 2 sequence(s)" in capsys.readouterr().err
    from app.commands.report import load_inputs

    records = load_inputs([str(results)], None)
    assert sorted((r.sequence, r.name, tuple(r.seeds)) for r in records) == sorted(
        (c["sequence"], c["tracker"], (0, 1) if c["tracker"] == "ct" else (0,)) for c in cells)
    by_key = {(r.sequence, r.name): r for r in records}
    for c in cells:
        scores = by_key[(c["sequence"], c["tracker"])].scores()
        assert [s.sr for s in scores] == pytest.approx([r["metrics"]["sr"] for r in c["records"]])
        assert [s.auc for s in scores] == pytest.approx([r["metrics"]["auc"] for r in c["records"]])
    html = out.read_text()
    assert len(_images(html)) == 2 + 2 * 2  # overall success/precision + the two per sequence
    # The command that made the runs, as typed: in every record and in the report's provenance.
    commands = {r["command"] for c in cells for r in c["records"]}
    assert len(commands) == 1 and commands.pop().startswith("ctrack table --trackers ct,static --seeds 2 synth:note:0")
    assert "ctrack table --trackers ct,static --seeds 2 synth:note:0" in html


@pytest.mark.slow
def test_table_plots_writes_the_report_figures_as_png_and_svg(table_run):
    _, err, plots = table_run
    files = sorted(p.name for p in plots.iterdir())
    assert f"ctrack table: {len(files)} plot files in {plots}" in err
    stems = {f.rsplit(".", 1)[0] for f in files}
    assert len(files) == 2 * len(stems) and len(stems) == 2 + 2 * 2  # png + svg of every figure
    assert all((plots / f).read_bytes().startswith(b"\x89PNG") for f in files if f.endswith(".png"))
    assert all(b"<svg" in (plots / f).read_bytes()[:2000] for f in files if f.endswith(".svg"))


@pytest.mark.slow
def test_report_of_a_sweep_draws_one_curve_per_point_from_its_file_or_its_study(tmp_path, capsys):
    home = tmp_path / "home"
    argv = ["sweep", "synth:note:0", "--tracker", "ct", "--grid", "search_radius_px=15,30", "--seeds", "2",
            "--frames", "30", "--workers", "1", "--json", "--home", str(home), "--study", "radius"]
    assert main(argv) == 0
    result = capsys.readouterr().out
    (tmp_path / "sweep.json").write_text(result)
    from app.commands.report import load_inputs

    for source in (str(tmp_path / "sweep.json"), "study:radius"):
        records = load_inputs([source], home)
        assert sorted(r.name for r in records) == ["ct search_radius_px=15", "ct search_radius_px=30"]
        assert all(r.seeds == [0, 1] for r in records)
        point_sr = {tuple(p["point"].values())[0]: p["mean"]["sr"] for p in json.loads(result)["points"]}
        for r in records:
            radius = float(r.name.rsplit("=", 1)[1])
            assert np.mean([s.sr for s in r.scores()]) == pytest.approx(point_sr[radius])
    out = tmp_path / "sweep.html"
    assert main(["report", "study:radius", "--home", str(home), "--out", str(out)]) == 0
    assert "ct search_radius_px=15" in out.read_text()


@pytest.mark.slow
def test_a_report_of_summary_only_runs_or_a_missing_input_is_one_line(table_run, tmp_path, capsys):
    from sessions.records import RunRecord

    cells, _, _ = table_run
    bare = [RunRecord.from_json(r).without_frames().to_json() for r in cells[0]["records"]]
    summary_only = tmp_path / "trials.jsonl"
    summary_only.write_text("".join(json.dumps(r) + "\n" for r in bare))
    out = tmp_path / "r.html"
    for argv, message in (([str(summary_only)], "no run has per-frame data"),
                          ([str(tmp_path / "missing.json")], "no such results file"),
                          (["study:nothing", "--home", str(tmp_path / "home")], "no study 'nothing'")):
        assert main(["report", *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not out.exists()
