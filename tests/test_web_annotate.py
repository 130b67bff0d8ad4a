"""Annotation logic of the web tool without a browser: interpolation, store batches, propagation, review."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.web import propagation, review
from sessions import keyframes
from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store
from sessions.store.types import Origin
from tracker.types import BoxXYWH

N = 24
W, H = 96, 72


def _frames():
    rng = np.random.default_rng(3)
    bg = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    for i in range(N):
        img = bg.copy()
        x = 10 + 2 * i
        img[20:40, x : x + 16] = (40, 200, 240)
        depth = np.full((H, W), 3.0, np.float32)
        depth[20:40, x : x + 16] = 1.5
        if 14 <= i <= 16:  # an occluder at 0.8 m covers most of the target
            depth[18:42, x - 2 : x + 14] = 0.8
        yield Frame(i, img, depth, i / 30.0, GroundTruth.box(x, 20, 16, 20))


@pytest.fixture()
def seq_dir(tmp_path):
    return write_sequence(tmp_path / "tiny", "tiny", 30.0, _frames(), colour_ext=".png")


@pytest.fixture()
def store(tmp_path, seq_dir):
    s = Store(tmp_path / "home")
    s.create_session("t", seq_dir)  # no GT imported: starts unlabelled
    yield s
    s.close()


@pytest.fixture()
def gt(store):
    return store.annotator("t")  # what the web tool edits through (ctx.gt)


def test_interpolate_span_is_linear():
    got = keyframes.interpolate_span(BoxXYWH(0, 0, 10, 10), BoxXYWH(40, 20, 30, 10), 0, 4)
    assert sorted(got) == [1, 2, 3]
    assert got[2] == pytest.approx(BoxXYWH(20, 10, 20, 10))
    assert got[1] == pytest.approx(BoxXYWH(10, 5, 15, 10))


def test_plan_never_interpolates_across_absent_and_clears_stale():
    L = keyframes.LabelState
    labels = [L(BoxXYWH(0, 0, 10, 10), True, False), L(None, False, False), L(None, True, False, absent=True),
              L(BoxXYWH(9, 9, 9, 9), False, True), L(BoxXYWH(30, 0, 10, 10), True, False)]
    plan = keyframes.plan(labels)
    # 0..2 ends in an absent keyframe and 2..4 starts in one: nothing to interpolate on either side;
    # frame 3's old interpolation is stale, so it is cleared
    assert plan.set_boxes == {}
    assert plan.clear == (3,)


def test_plan_fills_gaps_rewrites_only_what_changed_and_leaves_other_labels():
    L = keyframes.LabelState
    a, b = BoxXYWH(0, 0, 10, 10), BoxXYWH(40, 20, 30, 10)
    labels = [L(a, True, False), L(None, False, False), L(BoxXYWH(20, 10, 20, 10), False, True),
              L(None, False, False, absent=True), L(b, True, False)]
    plan = keyframes.plan(labels)
    # 1 is unlabelled: filled; 2 already holds the right interpolation: not rewritten; 3 is labelled
    # absent by other means (not a keyframe): left alone
    assert plan.set_boxes == {1: pytest.approx(BoxXYWH(10, 5, 15, 10))}
    assert plan.clear == ()
    moved = [*labels[:4], L(BoxXYWH(80, 20, 30, 10), True, False)]  # keyframe 4 moved: 2 follows
    assert set(keyframes.plan(moved).set_boxes) == {1, 2}


def test_drawn_boxes_interpolate_in_the_same_undo_step(gt, store):
    gt.set_box(2, BoxXYWH(10, 10, 20, 20), "a")
    gt.set_box(6, BoxXYWH(50, 30, 20, 40), "a")
    ann = gt.all()
    assert ann[2].keyframe and ann[6].keyframe and ann[2].origin is Origin.DRAWN
    assert [ann[i].origin for i in (3, 4, 5)] == [Origin.INTERPOLATED] * 3
    assert not any(ann[i].keyframe for i in (3, 4, 5))
    assert ann[4].box == pytest.approx(BoxXYWH(30, 20, 20, 30))
    assert 7 not in ann and 1 not in ann
    # One undo removes keyframe 6 AND the interpolation it caused.
    assert gt.undo("a")
    ann = gt.all()
    assert set(ann) == {2}
    assert gt.redo("a")
    assert set(gt.all()) == {2, 3, 4, 5, 6}
    assert store.revision("t") == gt.revision


def test_touching_interpolated_frame_makes_it_a_keyframe_and_reinterpolates(gt):
    gt.set_box(0, BoxXYWH(0, 0, 10, 10), "a")
    gt.set_box(4, BoxXYWH(40, 0, 10, 10), "a")
    gt.set_occluded(2, True, "a")
    a2 = gt.get(2)
    assert a2.keyframe and a2.occluded and a2.origin is Origin.DRAWN
    gt.set_box(2, BoxXYWH(20, 20, 10, 10), "a")  # move the new keyframe: both neighbouring spans follow
    assert gt.get(1).box == pytest.approx(BoxXYWH(10, 10, 10, 10))
    assert gt.get(3).box == pytest.approx(BoxXYWH(30, 10, 10, 10))
    assert gt.get(2).occluded  # the flag survives redrawing the box


def test_absent_splits_spans_and_delete_restores(gt):
    gt.set_box(0, BoxXYWH(0, 0, 10, 10), "a")
    gt.set_box(6, BoxXYWH(60, 0, 10, 10), "a")
    assert gt.get(3).origin is Origin.INTERPOLATED
    gt.set_absent(3, "a")
    ann = gt.all()
    assert ann[3].box is None and ann[3].keyframe
    assert all(i not in ann for i in (1, 2, 4, 5))  # no span has box keyframes at both ends
    gt.delete(3, "a")
    assert gt.get(3).box == pytest.approx(BoxXYWH(30, 0, 10, 10))
    with pytest.raises(ValueError, match="frame 9 has no annotation"):
        gt.delete(9, "a")


def test_second_annotator_sees_edits_after_refresh(gt, store):
    other = store.annotator("t")  # another tab / process on the same store
    assert other.get(5) is None
    gt.set_box(5, BoxXYWH(1, 2, 3, 4), "tab-1")
    assert other.refresh() is True
    assert other.get(5).box == BoxXYWH(1, 2, 3, 4)
    assert other.refresh() is False


def _loader(seq_dir):
    from sessions.readers import open_sequence

    seq = open_sequence(seq_dir)
    return lambda i: (seq.load_colour(i), seq.load_depth(i))


def test_frame_indices_forward_backward_and_clipped():
    assert list(propagation.frame_indices(5, 1, 3, 20)) == [5, 6, 7, 8]
    assert list(propagation.frame_indices(5, -1, 10, 20)) == [5, 4, 3, 2, 1, 0]
    assert list(propagation.frame_indices(18, 1, 10, 20)) == [18, 19]
    with pytest.raises(ValueError, match="direction"):
        propagation.frame_indices(5, 0, 3, 20)


def test_propagate_backward_with_static_and_accept_up_to_k(gt, seq_dir):
    res = propagation.propagate("static", _loader(seq_dir), N, 10, BoxXYWH(30, 20, 16, 20), direction=-1, n=5)
    assert [p.index for p in res.proposals] == [9, 8, 7, 6, 5]
    assert all(p.box == BoxXYWH(30, 20, 16, 20) for p in res.proposals)
    assert res.at(7).index == 7 and res.at(10) is None and res.at(11) is None
    chosen = propagation.accepted(res, 7)
    assert [p.index for p in chosen] == [9, 8, 7]
    assert propagation.accepted(res, 12) == ()  # wrong side of the start
    assert len(propagation.accepted(res, 0)) == 5  # beyond the end: all
    gt.set_box(10, BoxXYWH(30, 20, 16, 20), "a")
    rev = gt.revision
    gt.accept(chosen, "static", "a")
    assert gt.revision == rev + 1  # one batch
    ann = gt.all()
    assert {i for i in ann} == {7, 8, 9, 10}
    assert all(ann[i].origin is Origin.PROPOSED_ACCEPTED and ann[i].keyframe for i in (7, 8, 9))
    gt.undo("a")
    assert set(gt.all()) == {10}


def test_accepting_an_absent_proposal_stores_the_frame_as_absent(gt):
    # rgbd proposes "absent" (box None) while the target is hidden; accepting keeps that, not a stale box.
    res = propagation.Propagation("rgbd", 4, 1, (
        propagation.Proposal(5, BoxXYWH(30, 20, 16, 20), 1.0),
        propagation.Proposal(6, None, None),
    ), False)
    gt.accept(propagation.accepted(res, 6), "rgbd", "a")
    ann = gt.all()
    assert ann[5].box == BoxXYWH(30, 20, 16, 20)
    assert ann[6].box is None and ann[6].origin is Origin.PROPOSED_ACCEPTED


def test_propagate_ct_follows_moving_target_and_cancel_stops(seq_dir):
    load = _loader(seq_dir)
    res = propagation.propagate("ct", load, N, 0, BoxXYWH(10, 20, 16, 20), n=8, seed=1)
    last = res.proposals[-1]
    assert last.index == 8
    assert abs(last.box.x - (10 + 2 * 8)) < 6  # the square moved 16 px; a static box would be 16 px off
    cancel = threading.Event()
    seen = []

    def on(p):
        seen.append(p.index)
        if len(seen) == 2:
            cancel.set()

    res = propagation.propagate("static", load, N, 0, BoxXYWH(10, 20, 16, 20), n=10, cancel=cancel, on_proposal=on)
    assert res.cancelled and len(res.proposals) == 2


def test_occlusion_and_jump_review(gt, seq_dir):
    from sessions.readers import open_sequence

    seq = open_sequence(seq_dir)
    for i in range(0, N, 4):
        gt.set_box(i, BoxXYWH(10 + 2 * i, 20, 16, 20), "a")
    gt.set_box(N - 1, BoxXYWH(10 + 2 * (N - 1), 20, 16, 20), "a")
    ann = gt.all()
    flags = review.occlusion_flags(ann, seq.load_depth)
    assert sorted(f.frame for f in flags) == [14, 15, 16]
    assert all(f.fraction > 0.5 and f.target_m == pytest.approx(1.5) for f in flags)
    assert review.jump_flags(ann) == []
    # Confirming an occlusion removes the flag.
    gt.set_occluded(15, True, "a")
    assert sorted(f.frame for f in review.occlusion_flags(gt.all(), seq.load_depth)) == [14, 16]
    gt.set_box(21, BoxXYWH(2, 40, 16, 20), "a")  # a bad box: jumps far left, then back via frame 22 (interpolated)
    jumps = review.jump_flags(gt.all())
    assert {(j.frame, j.what) for j in jumps} == {(21, "centre"), (22, "centre"), (23, "centre")}
    assert max(j.value for j in jumps if j.frame == 21) > 1.5  # 48 px on a 25.6 px diagonal
