"""rgbd's nearer-surface, exit and appearance checks (issue 22 §3) on tiny hand-made depth scenes.

A flat 1.5 m target (box 40×40 at (60, 40)) before a 3 m wall; each test changes the scene and asks the check
itself, so a failure names the check, not a tracking run that happened to drift.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tracker.ct import GreyFrame
from tracker.feedback import FeedbackParams
from tracker.recovery import looks_like_target, score_at
from tracker.rgbd import RGBDParams, RGBDTracker
from tracker.types import BoxXYWH
from tracker.vrv import VRVDetail

BOX = BoxXYWH(60, 40, 40, 40)


def _texture(seed: int, shape: tuple[int, int]) -> np.ndarray:
    """Blocks of 8 px in random colours: structure at the scale of CT's Haar rectangles (pixel noise has none)."""
    blocks = np.random.default_rng(seed).integers(0, 255, (shape[0] // 8, shape[1] // 8, 3), dtype=np.uint8)
    return np.ascontiguousarray(np.repeat(np.repeat(blocks, 8, axis=0), 8, axis=1))


def _tracker(**feedback) -> tuple[RGBDTracker, np.ndarray, np.ndarray]:
    p = RGBDParams()
    params = dataclasses.replace(p, feedback=dataclasses.replace(p.feedback, **feedback))
    colour = _texture(1, (160, 240))
    depth = np.full((160, 240), 3.0, np.float32)
    depth[40:80, 60:100] = 1.5 + np.random.default_rng(2).normal(0.0, 0.003, (40, 40)).astype(np.float32)
    tracker = RGBDTracker(params, 0)
    tracker.init(colour, depth, BOX)
    return tracker, colour, depth


def _vrv_at(xy: tuple[float, float], depth_m: float) -> VRVDetail:
    return VRVDetail(position_xy=xy, predicted_xy=xy, box_xywh=BoxXYWH.from_centre(*xy, 40, 40), features=(),
                     variance_ratios=(), depth_hist=np.zeros(4, np.float32), target_depth_m=depth_m,
                     valid_fraction=1.0, no_measurement=False, reranked=False)


def test_vrv_on_the_background_fails_only_when_cts_box_lost_the_target_too():
    tracker, _, depth = _tracker()
    gone = np.full_like(depth, 3.0)  # the target left the view
    on_wall = _vrv_at((200.0, 120.0), 3.0)
    assert tracker._surface_check(gone, (80.0, 60.0), on_wall, 1.5) is False
    # A large box's median on the background while CT's box still holds the target: VR-V is reset, no failure.
    assert tracker._surface_check(depth, (80.0, 60.0), on_wall, 1.5) is True
    paper_like, _, _ = _tracker(vrv_surface_farther=False)
    assert paper_like._surface_check(gone, (80.0, 60.0), on_wall, 1.5) is None


def test_the_first_frames_classifier_vouches_for_the_target_when_the_running_one_learnt_an_occluder():
    tracker, colour, depth = _tracker()
    grey = GreyFrame(colour, tracker.params.ct_kalman.ct.grey)
    # The running classifier re-learnt on a board's texture in the target's box (what a creeping occluder does).
    board = _texture(7, colour.shape[:2])
    tracker.ct.core.relearn(GreyFrame(board, tracker.params.ct_kalman.ct.grey), BOX)
    s = tracker.state
    assert score_at(tracker.ct.core, grey, BOX) < tracker.params.feedback.recover_depth_min_score * s.ref_score
    assert looks_like_target(tracker.ct.core, s, grey, BOX, tracker.params.feedback)
    no_vote, _, _ = _tracker(recover_first_model=False)
    no_vote.ct.core.relearn(GreyFrame(board, no_vote.params.ct_kalman.ct.grey), BOX)
    assert not looks_like_target(no_vote.ct.core, no_vote.state, grey, BOX, no_vote.params.feedback)
    # Something else entirely is vouched for by neither model.
    other = GreyFrame(_texture(9, colour.shape[:2]),
                      tracker.params.ct_kalman.ct.grey)
    assert not looks_like_target(tracker.ct.core, s, other, BOX, tracker.params.feedback)


def test_the_first_frames_classifier_searches_around_a_target_depth_box_for_the_target():
    tracker, colour, depth = _tracker()
    conv = tracker.params.ct_kalman.ct.grey
    board = _texture(7, colour.shape[:2])
    tracker.ct.core.relearn(GreyFrame(board, conv), BOX)  # the running classifier learnt a board
    look = (_texture(5, colour.shape[:2]) // 4 + 96).astype(np.uint8)  # a dim, low-contrast background
    look[90:130, 150:190] = colour[40:80, 60:100]  # the target, back 110 px right and 50 px down
    grey = GreyFrame(look, conv)
    dense = [(165.0, 120.0)]  # a target-depth box 15 px off it (a stand below the target shifts the densest box)
    (found,) = tracker._first_model_finds(tracker.state, grey, dense)
    assert abs(found[0] - 170.0) <= 4 and abs(found[1] - 110.0) <= 4
    off, _, _ = _tracker(recover_first_model=False)
    assert off._first_model_finds(off.state, grey, dense) == []


def test_a_surface_nearer_than_near_gate_is_not_the_targets_depth_a_farther_one_within_depth_gate_is():
    """near_gate_m: a book 0.25 m in front of the target (inside the 0.3 m depth gate) is an occluder, not the target;
    0.2 m behind it still counts as the target's depth, and with near_gate_m = depth_gate_m the gate is symmetric."""
    from tracker import target_depth as td

    fb = FeedbackParams(near_gate_m=0.2)
    assert fb.near_gate_m < 0.25 < fb.depth_gate_m
    values = np.array([1.25, 1.4, 1.5, 1.7], np.float32)
    assert td.at_target_depth(values, 1.5, fb).tolist() == [False, True, True, True]
    assert td.nearer_than_target(1.25, 1.5, fb) and not td.farther_than_target(1.7, 1.5, fb)
    symmetric = dataclasses.replace(fb, near_gate_m=fb.depth_gate_m)
    assert td.at_target_depth(values, 1.5, symmetric).tolist() == [True, True, True, True]
    tracker, _, depth = _tracker(near_gate_m=0.2)
    book = depth.copy()
    book[30:90, 50:110] = 1.25  # lying over the whole target
    on_book = _vrv_at((80.0, 60.0), 1.25)
    assert tracker._surface_check(book, (80.0, 60.0), on_book, 1.5) is False  # both boxes on the book: a failure
    assert tracker._surface_check(depth, (80.0, 60.0), on_book, 1.5) is True  # CT's box still on the target
    paper_like, _, _ = _tracker(near_gate_m=0.3)
    assert paper_like._surface_check(book, (80.0, 60.0), on_book, 1.5) is None
