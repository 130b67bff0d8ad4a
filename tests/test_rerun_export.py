"""app.rerun_export: a run → .rrd, read back with rerun's own reader."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rerun.chunk import RrdReader

from app.rerun_export import export_run, feedback_text
from app.running import track
from sessions.evaluate import evaluate
from sessions.frames import GTState
from sessions.synthetic import make_scenario
from tracker.feedback import FeedbackRecord, Report

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

N = 30


@pytest.fixture(scope="module")
def rgbd_run():
    seq = make_scenario("note", seed=0, frames=N)
    out = track(seq, "rgbd", seed=0)
    return seq, out


def _read(path):
    """entity path → list of (frame, record batch) over all chunks."""
    by_entity: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        by_entity.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return by_entity


def _column(batches, name):
    out = []
    for rb in batches:
        if name in rb.schema.names:
            out.extend(rb.column(name).to_pylist())
    return out


def test_export_and_read_back(tmp_path, rgbd_run):
    seq, out = rgbd_run
    from tracker import registry

    params = registry.get("rgbd").default_params()
    score = evaluate(seq.ground_truth, out.boxes)
    path = tmp_path / "run.rrd"
    summary = export_run(path, seq, out.records, tracker="rgbd", params=params, metrics=score.summary(),
                         iou=score.frames.iou)
    assert summary.frames == N and summary.bytes == path.stat().st_size > 0
    fb_records = [r for r in out.records if isinstance(r.detail, FeedbackRecord)]
    assert summary.feedback_frames == len(fb_records) > 0

    data = _read(path)
    for entity in ("/frame/colour", "/frame/colour/gt", "/frame/colour/tracker", "/frame/colour/ct",
                   "/frame/colour/vrv", "/feedback/d_cd", "/feedback/row", "/feedback/log", "/metrics/iou",
                   "/threshold/lambda0", "/run"):
        assert entity in data, f"{entity} missing; have {sorted(data)}"

    # Frames: one compressed JPEG per frame, on the dataset's frame timeline.
    assert sorted(_column(data["/frame/colour"], "frame")) == list(range(N))
    media = {m for row in _column(data["/frame/colour"], "EncodedImage:media_type") for m in row}
    assert media == {"image/jpeg"}
    # The fired row as a scalar, in frame order, equal to the records' row ids.
    rows = sorted(zip(_column(data["/feedback/row"], "frame"), _column(data["/feedback/row"], "Scalars:scalars")))
    assert [int(v[0]) for _, v in rows] == [r.detail.row_id for r in fb_records]
    assert [f for f, _ in rows] == [r.index for r in fb_records]
    # ... and as text.
    texts = [t for row in _column(data["/feedback/log"], "TextLog:text") for t in row]
    assert texts[0] == feedback_text(fb_records[0].detail) and texts[0].startswith(f"row {fb_records[0].detail.row_id} ")
    # The GT box of frame 0 is the one in the sequence (centre/half-size form in rerun).
    centers = _column(data["/frame/colour/gt"], "Boxes2D:centers")
    g0 = seq.ground_truth[0].box_xywh
    assert np.allclose(centers[0][0], [g0.x + g0.w / 2, g0.y + g0.h / 2], atol=1e-3)
    # Thresholds are the run's parameters.
    assert _column(data["/threshold/lambda0"], "Scalars:scalars")[0][0] == pytest.approx(params.feedback.lambda0_px)


def test_absent_frames_clear_the_box(tmp_path, rgbd_run):
    seq, out = rgbd_run
    from tracker.types import FrameRecord

    recs = [FrameRecord(r.index, None if r.index == 3 else r.box_xywh, r.score, r.time_ms, r.detail) for r in out.records]
    path = tmp_path / "absent.rrd"
    export_run(path, seq, recs[:5], tracker="rgbd", params=None)
    data = _read(path)
    tracker_frames = [f for rb in data["/frame/colour/tracker"] for f, c in
                      zip(rb.column("frame").to_pylist(),
                          rb.column("Boxes2D:half_sizes").to_pylist() if "Boxes2D:half_sizes" in rb.schema.names
                          else [None] * rb.num_rows) if c]
    assert 3 not in tracker_frames and {0, 1, 2, 4} <= set(tracker_frames)
    assert all(g.state is GTState.BOX for g in seq.ground_truth[:5])


def test_export_rejects_bad_input(tmp_path, rgbd_run):
    seq, out = rgbd_run
    with pytest.raises(ValueError, match="no frames"):
        export_run(tmp_path / "e.rrd", seq, [], tracker="rgbd", params=None)
    with pytest.raises(ValueError, match="jpeg_quality"):
        export_run(tmp_path / "e.rrd", seq, out.records, tracker="rgbd", params=None, jpeg_quality=0)
    from tracker.types import FrameRecord

    bad = [FrameRecord(N + 5, None, None, 1.0)]
    with pytest.raises(ValueError, match=f"frame {N + 5} outside"):
        export_run(tmp_path / "e.rrd", seq, bad, tracker="rgbd", params=None)


def test_cli_export_rrd(tmp_path, capsys):
    from app.cli import main

    out = tmp_path / "cli.rrd"
    assert main(["export-rrd", "synth:note", "--frames", "30", "--tracker", "ct", "--out", str(out)]) == 0
    data = _read(out)
    assert sorted(_column(data["/frame/colour"], "frame")) == list(range(30))
    assert "/feedback/row" not in data  # ct has no feedback record: nothing invented
    assert "SR" in capsys.readouterr().err
    assert main(["export-rrd", "synth:note", "--frames", "30", "--out", str(tmp_path / "x.txt")]) == 2
    assert "expected a .rrd" in capsys.readouterr().err


def test_feedback_text_says_when_the_box_is_not_the_trackers(rgbd_run):
    fb = next(r.detail for r in rgbd_run[1].records if isinstance(r.detail, FeedbackRecord))
    assert "box:" not in feedback_text(fb)
    assert feedback_text(dataclasses.replace(fb, report=Report.LAST_SEEN)).endswith("box: last_seen")
    assert feedback_text(dataclasses.replace(fb, report=Report.TENTATIVE)).endswith("box: tentative")
