"""The run-record format (sessions.records): what table --json carries, read back exactly, curves' inputs intact."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main
from sessions.errors import DatasetError
from sessions.evaluate import evaluate
from sessions.frames import ABSENT, UNLABELLED, GroundTruth
from sessions.records import VERSION, RunFrames, RunRecord, read_records
from tests.jobs_helpers import moving_target_sequence
from tracker.feedback import Mode
from tracker.types import BoxXYWH


def test_frames_give_back_exactly_the_evaluation_arrays():
    gt = [GroundTruth.box(0, 0, 10, 10), ABSENT, UNLABELLED, GroundTruth.box(5, 5, 10, 10), ABSENT]
    boxes = [BoxXYWH(1, 0, 10, 10), None, BoxXYWH(0, 0, 1, 1), None, BoxXYWH(3, 3, 3, 3)]
    score = evaluate(gt, boxes)
    frames = RunFrames.of(gt, boxes, score.frames)
    back = RunFrames.from_json(json.loads(json.dumps(frames.to_json())), len(gt), "t").frame_scores()
    np.testing.assert_allclose(back.iou, score.frames.iou, rtol=1e-6)
    np.testing.assert_array_equal(np.isinf(back.centre_error_px), np.isinf(score.frames.centre_error_px))
    assert math.isinf(back.centre_error_px[3]) and math.isnan(back.centre_error_px[1])
    assert frames.gt[1] == "absent" and frames.gt[2] is None and frames.box[1] is None
    assert frames.feedback_row is None  # no records with a Table 1 row


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_rgbd_records_carry_confidence_and_the_table1_row_and_mode(tmp_path, capsys):
    seq = moving_target_sequence(tmp_path, "s", 12, seed=2)
    assert main(["table", "--trackers", "rgbd", str(seq), "--json", "--workers", "1"]) == 0
    rec = RunRecord.from_json(json.loads(capsys.readouterr().out)["records"][0])
    assert rec.frames is not None and rec.frames.feedback_row is not None
    assert all(isinstance(r, int) for r in rec.frames.feedback_row[1:])  # frame 0 is the init
    assert set(rec.frames.feedback_mode[1:]) <= {m.value for m in Mode} and None not in rec.frames.feedback_mode[1:]
    assert any(s is not None for s in rec.frames.score)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_table_json_keeps_its_keys_and_its_records_read_back(tmp_path, capsys):
    seq = moving_target_sequence(tmp_path, "s", 12, seed=1)
    assert main(["table", "--trackers", "static,ct", str(seq), "--seeds", "2", "--json", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    rows = [json.loads(line) for line in out.splitlines()]
    for row in rows:
        assert set(row) >= {"sequence", "tracker", "seeds", "frames_scored", "sr", "cle", "auc", "p20", "fps_median"}
        assert [r["seed"] for r in row["records"]] == row["seeds"]
        assert [r["metrics"]["sr"] for r in row["records"]] == row["sr"]["runs"]
    assert [len(r["records"]) for r in rows] == [1, 2]  # static is deterministic: one seed
    path = tmp_path / "table.jsonl"
    path.write_text(out)
    records = read_records(path)
    assert [(r.tracker, r.seed) for r in records] == [("static", 0), ("ct", 0), ("ct", 1)]
    assert records[1].frames is not None and len(records[1].frames.iou) == 12
    recomputed = 100 * np.mean(records[1].frames.frame_scores().iou > 0.5)
    assert recomputed == pytest.approx(records[1].metrics["sr"])


def test_a_newer_or_broken_record_is_refused_naming_the_line(tmp_path):
    rec = RunRecord("a", "a", "ct", 0, {}, 0, 1, {m: 0 for m in ("sr", "cle", "auc", "p20", "n_scored",
                                                                   "n_absent_gt", "n_lost")}, 1.0, 1.0, 1.0, "h:1", "v")
    newer = {**rec.to_json(), "version": VERSION + 1}
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(rec.to_json()) + "\n" + json.dumps(newer) + "\n")
    with pytest.raises(DatasetError, match=rf"r.jsonl:line 2: .*version {VERSION + 1} is newer"):
        read_records(path)
    path.write_text(json.dumps({**rec.to_json(), "seed": "x"}) + "\n")
    with pytest.raises(DatasetError, match="r.jsonl: record: field 'seed' has the wrong type"):
        read_records(path)
