"""Evaluator against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.evaluate import SeedSummary, centre_error, evaluate, iou
from sessions.frames import ABSENT, UNLABELLED, GroundTruth
from sessions.results import format_line, read_results, write_results
from tracker.types import BoxXYWH

B = GroundTruth.box


def test_iou_hand_computed():
    # 10x10 boxes overlapping in a 5x10 strip: inter 50, union 150.
    assert iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(1 / 3)
    assert iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert iou((0, 0, 10, 10), (10, 0, 10, 10)) == 0.0  # touching edges: no overlap
    # 4x4 inside 8x8: 16 / 64
    assert iou((0, 0, 8, 8), (2, 2, 4, 4)) == pytest.approx(0.25)


def test_centre_error_hand_computed():
    assert centre_error((0, 0, 10, 10), (3, 4, 10, 10)) == pytest.approx(5.0)
    # centres (5,5) and (5+3, 5+4) with different sizes: (0,0,10,10) vs (4,5,8,8) -> (8,9)
    assert centre_error((0, 0, 10, 10), (4, 5, 8, 8)) == pytest.approx(5.0)


def test_sequence_scores_hand_computed():
    gt = [B(0, 0, 10, 10), B(0, 0, 10, 10), B(0, 0, 10, 10), ABSENT, ABSENT, UNLABELLED]
    boxes = [
        BoxXYWH(0, 0, 10, 10),  # IoU 1, err 0
        BoxXYWH(5, 0, 10, 10),  # IoU 1/3, err 5
        None,  # lost: IoU 0, err inf
        None,  # absent & absent: success
        BoxXYWH(0, 0, 10, 10),  # box on absent: failure
        BoxXYWH(50, 50, 5, 5),  # unlabelled: ignored
    ]
    s = evaluate(gt, boxes)
    assert s.n_scored == 5
    assert s.n_absent_gt == 2
    assert s.n_lost == 1
    assert s.sr == pytest.approx(100 * 2 / 5)  # frames 0 and 3
    assert s.cle == pytest.approx((0 + 5) / 2)
    assert s.p20 == pytest.approx(100 * 2 / 3)  # frames 0,1 within 20 px; frame 2 lost
    # AUC: ious scored = [1, 1/3, 0, 1, 0]; fraction > t for t in 0..1 step .05
    scored = np.array([1, 1 / 3, 0, 1, 0])
    expected = np.mean([(scored > t).mean() for t in np.linspace(0, 1, 21)])
    assert s.auc == pytest.approx(expected)
    # by hand: t=0..0.3 (7 thresholds): 3/5; t=0.35..0.95 (13): 2/5; t=1: 0
    assert s.auc == pytest.approx((7 * 3 / 5 + 13 * 2 / 5) / 21)
    assert math.isnan(s.frames.iou[5])


def test_perfect_tracker_auc_is_20_of_21():
    gt = [B(i, i, 20, 20) for i in range(10)]
    s = evaluate(gt, [g.box_xywh for g in gt])
    assert s.sr == 100.0 and s.cle == 0.0 and s.p20 == 100.0
    assert s.auc == pytest.approx(20 / 21)


def test_length_mismatch_is_an_error():
    with pytest.raises(ValueError, match="2 tracker results for 3"):
        evaluate([B(0, 0, 1, 1)] * 3, [None, None])


def test_seed_summary():
    s = SeedSummary.of([60.0, 70.0, float("nan"), 80.0])
    assert s.n == 3 and s.mean == 70.0 and s.sd == pytest.approx(10.0)
    assert s.format() == "70.0 ± 10.0"
    assert SeedSummary.of([]).format() == "-"


def test_results_round_trip_one_based(tmp_path):
    boxes = [BoxXYWH(0, 0, 10, 10), None, BoxXYWH(1.5, 2.25, 3, 4)]
    p = tmp_path / "r.txt"
    write_results(p, boxes, origin=1)
    lines = p.read_text().splitlines()
    assert lines == ["1,1,10,10", "nan,nan,nan,nan", "2.5,3.25,3,4"]
    assert read_results(p, origin=1, n_frames=3) == boxes
    assert format_line(BoxXYWH(0, 0, 1, 1), 0) == "0,0,1,1"


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("1,2,3\n", "line 1.*expected 4 values"),
        ("1,2,3,4\n1,2,x,4\n", "line 2.*expected numbers"),
        ("1,2,-3,4\n", "line 1.*positive width"),
    ],
)
def test_bad_results_name_the_line(tmp_path, content, match):
    p = tmp_path / "bad.txt"
    p.write_text(content)
    with pytest.raises(DatasetError, match=match):
        read_results(p, origin=0)


def test_results_line_count_checked(tmp_path):
    p = tmp_path / "short.txt"
    p.write_text("1,1,2,2\n")
    with pytest.raises(DatasetError, match="expected 3 result lines"):
        read_results(p, origin=0, n_frames=3)


def test_results_file_that_is_not_text_names_the_file(tmp_path):
    p = tmp_path / "binary.txt"
    p.write_bytes(b"1,2,3,4\n\xff\xfe\x00garbage\n")
    with pytest.raises(DatasetError, match=r"binary\.txt.*not UTF-8"):
        read_results(p, origin=0)
