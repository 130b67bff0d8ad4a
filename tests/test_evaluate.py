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
        ("1,2,3\n", "line 1.*3 fields"),
        ("1,2,3,4\n1,2,x,4\n", "line 2: non-numeric field 'x'"),
        ("1,2,-3,4\n", "line 1.*expected both > 0"),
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


# --- protocols, curves and the VOT long-term measures ------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from sessions.evaluate import (  # noqa: E402
    PRECISION_THRESHOLDS_PX,
    SUCCESS_THRESHOLDS,
    Protocol,
    confidence_thresholds,
    long_term_curves,
    protocol_of,
    score_frames,
    tracking_precision_recall,
)

_coord = st.floats(-20, 60, allow_nan=False)
_size = st.floats(0.5, 40, allow_nan=False)
_box = st.tuples(_coord, _coord, _size, _size).map(lambda t: BoxXYWH(*t))
_gt = st.one_of(_box.map(lambda b: GroundTruth.box(*b)), st.just(ABSENT), st.just(UNLABELLED))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_gt, st.one_of(st.none(), _box)), min_size=1, max_size=30))
def test_vectorised_frame_scores_equal_the_per_frame_definition(pairs):
    gt, boxes = [g for g, _ in pairs], [b for _, b in pairs]
    f = score_frames(gt, boxes)
    for i, (g, b) in enumerate(pairs):
        if g.box_xywh is not None and b is not None:
            assert f.iou[i] == iou(g.box_xywh, b) and f.centre_error_px[i] == centre_error(g.box_xywh, b)
        elif g.box_xywh is not None:
            assert f.iou[i] == 0.0 and f.centre_error_px[i] == math.inf
        elif g is ABSENT:
            assert f.iou[i] == (1.0 if b is None else 0.0) and math.isnan(f.centre_error_px[i])
        else:
            assert math.isnan(f.iou[i]) and math.isnan(f.centre_error_px[i])


def test_otb_protocol_does_not_score_gt_absent_frames():
    gt = [B(0, 0, 10, 10), ABSENT, ABSENT, B(0, 0, 10, 10)]
    boxes = [BoxXYWH(0, 0, 10, 10), None, BoxXYWH(0, 0, 10, 10), None]
    princeton = evaluate(gt, boxes, "princeton")
    otb = evaluate(gt, boxes, Protocol.OTB)
    assert princeton.n_scored == 4 and princeton.sr == pytest.approx(50.0)  # frames 0 and 1
    assert otb.n_scored == 2 and otb.sr == pytest.approx(50.0)  # frames 0 (hit) and 3 (lost)
    assert math.isnan(otb.frames.iou[1]) and math.isnan(otb.frames.iou[2])
    assert otb.p20 == princeton.p20 == pytest.approx(50.0)
    assert otb.n_absent_gt == 2 and otb.n_lost == 1
    with pytest.raises(ValueError, match="expected one of princeton, otb, vot-lt"):
        protocol_of("lasot")


def test_a_correct_absent_is_worth_a_perfect_box_in_the_auc():
    # The documented convention: a perfect tracker scores 20/21 with or without absent frames.
    gt = [B(i, 0, 10, 10) for i in range(6)] + [ABSENT] * 4
    perfect = [g.box_xywh for g in gt]
    s = evaluate(gt, perfect)
    assert s.auc == pytest.approx(20 / 21) and s.sr == 100.0
    assert list(s.frames.success_curve()) == [1.0] * 20 + [0.0]


def test_success_and_precision_curves_hand_computed():
    gt = [B(0, 0, 10, 10)] * 4
    boxes = [BoxXYWH(0, 0, 10, 10), BoxXYWH(5, 0, 10, 10), BoxXYWH(30, 0, 10, 10), None]  # IoU 1, 1/3, 0, lost
    f = evaluate(gt, boxes).frames
    succ = f.success_curve()
    assert len(succ) == len(SUCCESS_THRESHOLDS) == 21
    assert succ[0] == 0.5  # IoU > 0: frames 0, 1
    assert succ[7] == 0.25  # t = 0.35 > 1/3
    assert succ[6] == 0.5  # t = 0.30 < 1/3
    prec = f.precision_curve()
    assert len(prec) == len(PRECISION_THRESHOLDS_PX) == 51
    assert prec[0] == 0.25 and prec[4] == 0.25 and prec[5] == 0.5 and prec[29] == 0.5 and prec[30] == 0.75
    assert prec[50] == 0.75  # the lost frame never counts


def test_confidence_thresholds_follow_the_vot_toolkit():
    assert list(confidence_thresholds([0.2, None, 0.9, math.nan, 0.5])) == [math.inf, 0.9, 0.5, 0.2, -math.inf]
    many = confidence_thresholds(np.arange(1000.0), resolution=10)
    assert len(many) == 10 and many[0] == math.inf and many[-1] == -math.inf
    assert np.all(np.diff(many[1:-1]) < 0)


def test_tracking_precision_recall_hand_computed():
    gt = [B(0, 0, 10, 10), B(0, 0, 10, 10), ABSENT, B(0, 0, 10, 10), UNLABELLED]
    boxes = [BoxXYWH(0, 0, 10, 10), BoxXYWH(5, 0, 10, 10), BoxXYWH(0, 0, 10, 10), None, BoxXYWH(0, 0, 1, 1)]
    conf = [None, 0.4, 0.8, 0.9, 0.99]
    pr, re = tracking_precision_recall(gt, boxes, conf, np.array([math.inf, 0.8, 0.4, -math.inf]))
    # τ=inf: only frame 0 (no confidence: reported at every threshold): Pr 1, Re 1/3.
    # τ=0.8: frames 0 and 2 (a box on an absent frame: IoU 0): Pr 1/2, Re 1/3.
    # τ=0.4 and below: frames 0, 1, 2: Pr (1 + 1/3 + 0)/3, Re (1 + 1/3)/3. Frame 3 is absent, 4 unlabelled.
    assert pr == pytest.approx([1, 0.5, 4 / 9, 4 / 9])
    assert re == pytest.approx([1 / 3, 1 / 3, 4 / 9, 4 / 9])
    none_shown, _ = tracking_precision_recall(gt, [None] * 5, None, np.array([0.5]))
    assert none_shown[0] == 1.0


def test_long_term_f_score_is_the_best_point_of_the_mean_curve():
    gt = [B(0, 0, 10, 10)] * 4 + [ABSENT] * 2
    good = [BoxXYWH(0, 0, 10, 10)] * 4 + [BoxXYWH(0, 0, 10, 10)] * 2  # boxes on absent frames...
    conf = [None, 0.9, 0.9, 0.9, 0.1, 0.1]  # ...with a low confidence: a threshold above 0.1 drops them
    lt = long_term_curves([[(gt, good, conf)]])
    assert lt.f_score == pytest.approx(1.0)
    assert lt.precision_at_best == pytest.approx(1.0) and lt.recall_at_best == pytest.approx(1.0)
    # Two seeds of one sequence are averaged point-wise before F is taken.
    bad = [BoxXYWH(0, 0, 10, 10)] + [None] * 5
    two = long_term_curves([[(gt, good, conf), (gt, bad, [None] * 6)]])
    assert two.recall_at_best == pytest.approx((1 + 0.25) / 2)
