"""The composed `rgbd` tracker on short synthetic Kinect scenarios, asserted from its per-frame records."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sessions.evaluate import iou
from sessions.frames import GTState
from sessions.synthetic import make_scenario
from tests.conftest import OTB_DIR
from tracker import registry
from tracker.feedback import Event, FeedbackParams, FeedbackRecord, Mode, Report
from tracker import target_depth as td
from tracker.rgbd import RGBDParams, RGBDTracker, target_depth_hist
from tracker.types import BoxXYWH, run_sequence


def _run(name: str, frames: int, seed: int = 0, params: RGBDParams | None = None, texture_dir=None):
    seq = make_scenario(name, seed=0, frames=frames, texture_dir=texture_dir)
    gt = seq.ground_truth
    data = [(seq.load_colour(i), seq.load_depth(i)) for i in range(len(seq))]
    records = list(run_sequence(registry.create("rgbd", params, seed=seed), data, gt[0].box_xywh))
    return gt, records


def _absent_stretches(gt) -> list[tuple[int, int]]:
    out, start = [], None
    for i, g in enumerate(gt):
        if g.state is GTState.ABSENT and start is None:
            start = i
        elif g.state is not GTState.ABSENT and start is not None:
            out.append((start, i - 1))
            start = None
    return out


def _reacquired_within(gt, records, after: int, frames: int) -> bool:
    for r in records[after : after + frames]:
        g = gt[r.index]
        if r.box_xywh is not None and g.box_xywh is not None and iou(r.box_xywh, g.box_xywh) > 0.5:
            return True
    return False


@pytest.fixture(scope="module")
def note_run():
    return _run("note", 160)


def test_registered_with_default_and_paper_presets():
    spec = registry.get("rgbd")
    assert spec.uses_depth and spec.randomised
    assert isinstance(spec.preset("paper"), RGBDParams) and spec.preset("paper") != spec.default_params()


@pytest.fixture(scope="module")
def note_paper_run():
    return _run("note", 160, params=registry.get("rgbd").preset("paper"))


@pytest.mark.slow
def test_the_paper_preset_behaves_as_the_paper(note_paper_run):
    """What the paper's tracker does, from its records: a fixed box, γ0 = 50 px on agreeing frames, the
    target absent from the failure until the trackers agree again, and no recovery attempt for 10 frames."""
    _, records = note_paper_run
    details = [r.detail for r in records[1:]]
    assert {d.box_wh for d in details} == {details[0].box_wh} and {d.scale for d in details} == {1.0}
    steady = [d for d in details if d.prev_row_id == 1 and d.prev_mode is Mode.TRACKING]
    assert steady and {d.radius_px for d in steady} == {50.0}
    lost = [(r, r.detail) for r in records[1:] if r.detail.mode is not Mode.TRACKING]
    assert lost, "the note's occlusion fails the paper's tracker too"
    assert all(r.box_xywh is None and d.report is Report.ABSENT and not d.classifier_updated for r, d in lost)
    # The failure frame, then the 10-frame hold (the paper: "terminate for 10 frames") with no recovery test.
    assert all(d.event is (Event.FAILURE if d.frames_since_failure == 0 else Event.HOLDING)
               for _, d in lost if d.frames_since_failure <= 9)


def test_needs_depth_and_init():
    t = RGBDTracker(RGBDParams(), 0)
    colour = np.zeros((120, 160, 3), np.uint8)
    with pytest.raises(RuntimeError, match="before init"):
        t.step(colour, np.ones((120, 160), np.float32))
    with pytest.raises(ValueError, match="depth"):
        t.init(colour, None, BoxXYWH(10, 10, 30, 30))


def test_target_depth_hist_is_metric_and_sees_an_occluder():
    rng = np.random.default_rng(0)
    depth = (1.5 + 0.005 * rng.standard_normal((100, 100))).astype(np.float32)
    box = BoxXYWH(20, 20, 40, 40)
    h0 = target_depth_hist(depth, box, 0.0, 30, 0.1)
    noisy = (depth + 0.005 * rng.standard_normal(depth.shape)).astype(np.float32)
    h1 = target_depth_hist(noisy, box, 0.0, 30, 0.1)
    occluded = depth.copy()
    occluded[20:60, 20:45] = 0.9  # an occluder 0.6 m nearer over 62 % of the box
    h2 = target_depth_hist(occluded, box, 0.0, 30, 0.1)
    import cv2

    assert h0 is not None and abs(float(h0.sum()) - 1.0) < 1e-6
    assert cv2.compareHist(h0, h1, cv2.HISTCMP_BHATTACHARYYA) < 0.05
    assert cv2.compareHist(h0, h2, cv2.HISTCMP_BHATTACHARYYA) > 0.5
    empty = np.zeros_like(depth)
    assert target_depth_hist(empty, box, 0.0, 30, 0.1) is None
    far = np.full_like(depth, 9.0)  # off the grid: lands in the last bin, not dropped
    assert target_depth_hist(far, box, 0.0, 30, 0.1)[-1] == pytest.approx(1.0)


@pytest.mark.slow
def test_records_are_typed_and_serialisable(note_run):
    _, records = note_run
    recs = [r.detail for r in records[1:]]
    assert all(isinstance(d, FeedbackRecord) for d in recs)
    row = dataclasses.asdict(recs[5])
    json.dumps(row, default=lambda v: v.value)  # enums are the only non-JSON values
    assert {d.row_id for d in recs} <= set(range(1, 19))
    for prev, cur in zip(recs, recs[1:]):
        assert cur.prev_mode is prev.mode and cur.prev_row_id == prev.row_id
    # A box is reported while tracking; while lost only what the record's ``report`` says.
    for r in records[1:]:
        d = r.detail
        assert (r.box_xywh is None) == (d.report is Report.ABSENT)
        assert (d.report is Report.TARGET) == (d.mode is Mode.TRACKING)
        if d.report is Report.LAST_SEEN:
            assert d.mode is Mode.LOST and d.frames_since_failure < FeedbackParams().coast_frames
        if d.report is Report.TENTATIVE:
            assert d.mode is Mode.RECOVERING


@pytest.mark.slow
def test_note_classifier_frozen_during_occlusion_and_reacquired(note_run):
    gt, records = note_run
    stretches = _absent_stretches(gt)
    assert stretches, "the note scenario has a full occlusion"
    first, last = stretches[0]
    hidden = [records[i].detail for i in range(first, last + 1)]
    assert not any(d.classifier_updated for d in hidden)
    assert any(d.mode is Mode.LOST for d in hidden)
    # Reported absent on most of the hidden frames (the loss is detected within a frame or two).
    assert sum(records[i].box_xywh is None for i in range(first, last + 1)) >= 0.7 * (last - first + 1)
    assert _reacquired_within(gt, records, last + 1, 15)
    assert any(r.detail.reinitialised for r in records[last + 1 : last + 16])


@pytest.mark.slow
@pytest.mark.shared_data
def test_glove2_reports_absent_while_out_of_view():
    # On the photo-textured scene it was written on. With the built-in textures (and on photo seeds 2 and 3)
    # CT stays by VR-V's box on the holder when the glove leaves, depth jumps 2.4x and rgbd keeps TRACKING
    # (filled row 18): a fusion weakness that scene exposes, reported in docs/experiments.md.
    gt, records = _run("glove2", 140, texture_dir=OTB_DIR)
    stretches = _absent_stretches(gt)
    assert stretches
    first, last = max(stretches, key=lambda s: s[1] - s[0])
    n = last - first + 1
    assert sum(records[i].box_xywh is None for i in range(first, last + 1)) >= 0.8 * n
    assert _reacquired_within(gt, records, last + 1, 15)


@pytest.mark.slow
def test_box_follows_depth_on_approach_and_stays_fixed_in_paper_preset():
    gt, records = _run("approach", 120)
    final = records[-1].detail
    g = gt[-1].box_xywh
    assert g is not None and g.w > 1.5 * gt[0].box_xywh.w  # the scenario really approaches
    assert final.scale > 1.4
    paper = registry.get("rgbd").preset("paper")
    _, paper_records = _run("approach", 60, params=paper)
    assert {r.detail.scale for r in paper_records[1:]} == {1.0}
    assert {r.detail.box_wh for r in paper_records[1:]} == {(gt[0].box_xywh.w, gt[0].box_xywh.h)}


def _with_feedback(**changes) -> RGBDParams:
    p = RGBDParams()
    return dataclasses.replace(p, feedback=dataclasses.replace(p.feedback, **changes))


def _glove1_full(texture_dir=None):
    seq = make_scenario("glove1", seed=0, texture_dir=texture_dir)
    data = [(seq.load_colour(i), seq.load_depth(i)) for i in range(len(seq))]

    def run(params: RGBDParams | None = None, seed: int = 0):
        return list(run_sequence(registry.create("rgbd", params, seed=seed), data, seq.ground_truth[0].box_xywh))

    return seq, seq.ground_truth, run


@pytest.fixture(scope="module")
def glove1_full():
    """Full-length glove1 (seed 0), decoded once: (sequence, its ground truth, the frames, a runner)."""
    return _glove1_full()


@pytest.fixture(scope="module")
def glove1_full_photo(shared_data):
    """The same scene textured with OTB photographs, on which the two tests using it were written: the events
    they check (VR-V jumping onto the second board while the glove is visible; VR-V riding a board while
    rgbd is lost) happen there at the frames they expect. On the built-in-textured glove1 both failed (the
    run differs once CT sees other texture), so they keep their scene rather than a loosened check."""
    return _glove1_full(texture_dir=OTB_DIR)


@pytest.mark.slow
def test_glove1_reacquired_by_the_depth_histogram_after_the_occluder_leaves(glove1_full):
    # Full length: on this occlusion VR-V follows the occluder away and the frozen classifier scores the
    # reappeared glove below its reference, so neither the agreement nor the score test passes for ~30
    # frames; the depth histogram at CT's detection matches the pre-loss one within a few frames.
    _, gt, run = glove1_full
    records = run()
    (first, last), = _absent_stretches(gt)
    assert _reacquired_within(gt, records, last + 1, 15)
    assert any(r.detail.reinitialised for r in records[last + 1 : last + 16])
    without = run(_with_feedback(recover_by_depth=False))
    assert not _reacquired_within(gt, without, last + 1, 15)


@pytest.mark.slow
@pytest.mark.shared_data
def test_vrv_on_an_occluder_is_reset_while_cts_box_still_holds_the_target(glove1_full_photo):
    # The second glove1 board slides in from the side: VR-V jumps onto it (0.5 m nearer) while the glove
    # is still fully visible and CT is on it. Without the surface check that jump is row 6: lost.
    seq, gt, run = glove1_full_photo
    records = run()
    rejected = [r for r in records[1:] if r.detail.vrv_rejected_xy is not None]
    assert rejected, "VR-V jumps onto an occluder at least once on glove1"
    for r in rejected:
        d = r.detail
        assert d.mode is Mode.TRACKING and d.vrv_reset and not d.classifier_updated
        assert d.vrv_xy == d.ct_measured_xy != d.vrv_rejected_xy
        assert d.d_cd_px == 0.0
    visible = [i for i in range(1, len(gt)) if seq.visibility[i].visible_px >= 0.95 * seq.visibility[i].outline_px]

    def absent_while_visible(recs) -> int:
        return sum(recs[i].box_xywh is None for i in visible)

    # Without the check rgbd fails here; the first frame's classifier (recover_first_model) then re-acquires the
    # glove within the coast, which hides the loss from this count (0 frames either way), so it is off for both.
    without = _with_feedback(vrv_surface_check=False, recover_first_model=False)
    assert absent_while_visible(records) < absent_while_visible(run(without))


def _decisions(records) -> list[tuple]:
    return [(r.detail.mode, r.detail.event, r.detail.row_id, r.detail.classifier_updated) for r in records[1:]]


@pytest.mark.slow
def test_a_target_going_behind_an_occluder_is_reported_at_its_last_box_while_its_depth_is_there(glove1_full):
    # The boards on glove1 take VR-V while most of the glove is still visible and CT is still on it:
    # row 14 fires (lost), and for a few frames the glove is still where it was last tracked.
    _, gt, run = glove1_full
    records = run()
    coasting = [r for r in records[1:] if r.detail.report is Report.LAST_SEEN]
    assert len(coasting) >= 2, "both boards arrive over a still visible glove"
    last_good = None
    for r in records[1:]:
        d = r.detail
        if d.report is Report.LAST_SEEN:
            assert d.mode is Mode.LOST and d.frames_since_failure < FeedbackParams().coast_frames
            assert r.box_xywh.centre == last_good
            assert gt[r.index].state is GTState.BOX and iou(r.box_xywh, gt[r.index].box_xywh) > 0.5
        if d.classifier_updated or d.reinitialised:
            last_good = r.box_xywh.centre
    without = run(_with_feedback(coast_frames=0))
    # Only the report changes: every decision is the same, those frames are absent without it.
    assert _decisions(without) == _decisions(records)
    assert all(without[r.index].box_xywh is None for r in coasting)
    assert not any(r.detail.report is Report.LAST_SEEN for r in without[1:])
    assert _sr(gt, records) > _sr(gt, without)


@pytest.mark.slow
def test_a_target_that_is_back_but_not_yet_confirmed_is_reported_where_the_evidence_is(glove1_full):
    _, gt, run = glove1_full
    records = run()
    tentative = [r for r in records[1:] if r.detail.report is Report.TENTATIVE]
    assert tentative
    assert all(r.detail.mode is Mode.RECOVERING and r.box_xywh is not None for r in tentative)
    assert any(iou(r.box_xywh, gt[r.index].box_xywh) > 0.5 for r in tentative)
    without = run(_with_feedback(report_recovering=False))
    assert _decisions(without) == _decisions(records)
    assert all(without[r.index].box_xywh is None and without[r.index].detail.report is Report.ABSENT for r in tentative)


@pytest.mark.slow
@pytest.mark.shared_data
def test_no_probe_around_vrv_while_lost_and_vrv_is_on_a_nearer_surface(glove1_full_photo):
    # While the board covers the glove VR-V rides the board; CT's frozen classifier would only score it.
    seq, gt, _ = glove1_full_photo
    gate = FeedbackParams().depth_gate_m

    def lost_on_nearer(params: RGBDParams | None) -> tuple[int, int]:
        """(lost frames with VR-V on a nearer surface, how many of them CT probed around VR-V)."""
        tracker = registry.create("rgbd", params, seed=0)
        probed: list[tuple[float, float]] = []
        search = tracker._search_around
        tracker._search_around = lambda grey, xy: (probed.append(xy), search(grey, xy))[1]
        tracker.init(seq.load_colour(0), seq.load_depth(0), gt[0].box_xywh)
        frames = at_vrv = 0
        for i in range(1, len(seq)):
            probed.clear()
            z = tracker.state.depth_smooth
            d = tracker.step(seq.load_colour(i), seq.load_depth(i)).detail
            if d.prev_mode is not Mode.TRACKING and d.target_depth_m is not None and d.target_depth_m <= z - gate:
                frames += 1
                at_vrv += d.vrv_xy in probed
        return frames, at_vrv

    frames, at_vrv = lost_on_nearer(None)
    assert frames >= 20 and at_vrv == 0
    assert lost_on_nearer(_with_feedback(vrv_surface_check=False))[1] >= 20


@pytest.mark.slow
def test_nothing_is_reported_where_the_target_left_the_view():
    # glove2 leaves the view: its last box fills with background, so the coast ends at once (coast_fill_min).
    seq = make_scenario("glove2", seed=0)
    gt = seq.ground_truth
    data = [(seq.load_colour(i), seq.load_depth(i)) for i in range(len(seq))]
    records = list(run_sequence(registry.create("rgbd", None, seed=0), data, gt[0].box_xywh))
    assert not any(r.box_xywh is not None for r in records if gt[r.index].state is GTState.ABSENT)
    always = _with_feedback(coast_fill_min=0.0)
    coasted = list(run_sequence(registry.create("rgbd", always, seed=0), data, gt[0].box_xywh))
    assert any(r.box_xywh is not None for r in coasted if gt[r.index].state is GTState.ABSENT)


@pytest.mark.slow
def test_glove2_reacquired_within_15_frames_of_coming_back_into_view_on_every_seed():
    # Full length: the glove leaves the view on the left and comes back there; absent meanwhile.
    seq = make_scenario("glove2", seed=0)
    gt = seq.ground_truth
    data = [(seq.load_colour(i), seq.load_depth(i)) for i in range(len(seq))]
    first, last = max(_absent_stretches(gt), key=lambda s: s[1] - s[0])
    for seed in (0, 1, 2):
        records = list(run_sequence(registry.create("rgbd", None, seed=seed), data, gt[0].box_xywh))
        assert sum(records[i].box_xywh is None for i in range(first, last + 1)) >= 0.8 * (last - first + 1)
        assert _reacquired_within(gt, records, last + 1, 15), f"seed {seed}"


def _sr(gt, records) -> float:
    from sessions.evaluate import evaluate

    boxes = [None] * len(gt)
    for r in records:
        boxes[r.index] = r.box_xywh
    return evaluate(gt, boxes).sr


@pytest.mark.slow
def test_note_reacquired_on_every_seed_by_the_classifier_searching_at_the_target_depth():
    # Full length. VR-V and CT's wide lost search follow the occluder off to the right; the uncovered
    # note sits at the densest box of target-depth readings, where the frozen classifier scores it
    # ~0.9 × its reference. Without that search seeds 0, 1 and 4 never re-acquire (SR 51 %).
    seq = make_scenario("note", seed=0)
    gt = seq.ground_truth
    data = [(seq.load_colour(i), seq.load_depth(i)) for i in range(len(seq))]
    (first, last), = _absent_stretches(gt)

    def run(seed: int, params: RGBDParams | None = None):
        return list(run_sequence(registry.create("rgbd", params, seed=seed), data, gt[0].box_xywh))

    for seed in (0, 1, 4):
        assert _reacquired_within(gt, run(seed), last + 1, 15), f"seed {seed}"
    assert not _reacquired_within(gt, run(1, _with_feedback(recover_depth_search=False)), last + 1, 15)


@pytest.mark.slow
@pytest.mark.shared_data
def test_vrv_fused_into_cts_kalman_keeps_the_box_on_the_target_on_approach():
    # Seed 2: CT's box creeps 10–18 px above the approaching target while VR-V stays within 2 px;
    # with VR-V as a second Kalman measurement on steady frames the output stays on the target. That drift
    # happens on the photo-textured scene the test was written on; on the built-in one CT alone stays on
    # the target (SR 100 with and without fusion), so there is nothing for the fusion to correct there.
    gt, fused = _run("approach", 300, seed=2, texture_dir=OTB_DIR)
    _, ct_only = _run("approach", 300, seed=2, params=_with_feedback(fuse_vrv=False), texture_dir=OTB_DIR)
    assert _sr(gt, fused) >= 95.0
    assert _sr(gt, ct_only) < _sr(gt, fused) - 10.0


def _scene_tracker(**feedback) -> tuple[RGBDTracker, np.ndarray, np.ndarray]:
    """An rgbd tracker initialised on a flat 1.5 m target (box 40×40 at (60, 40)) before a 3 m wall."""
    colour = np.random.default_rng(1).integers(0, 255, (160, 240, 3), dtype=np.uint8)
    depth = np.full((160, 240), 3.0, np.float32)
    depth[40:80, 60:100] = 1.5
    tracker = RGBDTracker(_with_feedback(**feedback), 0)
    tracker.init(colour, depth, BoxXYWH(60, 40, 40, 40))
    return tracker, colour, depth


def _profile(tracker: RGBDTracker, depth: np.ndarray, box: BoxXYWH) -> np.ndarray | None:
    return td.profile(depth, box, tracker.state.depth_smooth, tracker.params.feedback)


def _densest(tracker: RGBDTracker, depth: np.ndarray) -> list[tuple[float, float]]:
    return td.densest_boxes(depth, tracker.state.depth_smooth, tracker.ct.core.box_size, tracker.params.feedback)


def test_depth_profile_needs_enough_target():
    tracker, _, depth = _scene_tracker()
    box = BoxXYWH(55, 35, 50, 50)  # the target plus a rim of wall
    assert _profile(tracker, depth, box) is not None
    sliver = depth.copy()
    sliver[35:85, 70:105] = 0.9  # 30 of 40 target columns covered: 16 % of the readings left at 1.5 m
    assert _profile(tracker, sliver, box) is None
    assert _profile(_scene_tracker(recover_fill_min=0.1)[0], sliver, box) is not None


def test_densest_target_depth_boxes_are_separate_surfaces_densest_first():
    tracker, _, depth = _scene_tracker(recover_depth_peaks=3)
    scene = depth.copy()
    scene[40:80, 60:100] = 3.0
    scene[100:160, 150:180] = 1.5  # a hand at the target's depth: 30×60, the densest 40×40 box holds 1200
    scene[20:50, 20:50] = 1.5  # the target half hidden: 30×30 readings
    peaks = _densest(tracker, scene)
    assert len(peaks) == 2  # a third box would only hold readings of the first two again
    (hx, hy), (tx, ty) = peaks
    assert 150 <= hx <= 180 and 100 <= hy <= 160
    assert 20 <= tx <= 50 and 20 <= ty <= 50
    one, _, _ = _scene_tracker(recover_depth_peaks=1)
    assert len(_densest(one, scene)) == 1


@pytest.mark.slow
def test_box_readings_of_a_large_box_are_a_bounded_regular_sample():
    from tracker.rgbd import box_readings

    rng = np.random.default_rng(0)
    depth = rng.uniform(1.0, 2.0, (480, 640)).astype(np.float32)
    depth[:, :100] = 0.0  # no reading: never counted, sampled or not
    box = BoxXYWH(50, 40, 400, 300)
    full = box_readings(depth, box)
    capped = box_readings(depth, box, max_readings=10000)
    assert full.size == 350 * 300 and 0 < capped.size <= 10000 and (capped > 0).all()
    np.testing.assert_allclose(target_depth_hist(depth, box, 1.0, 10, 0.1, 10000),
                               target_depth_hist(depth, box, 1.0, 10, 0.1), atol=0.01)
    small = BoxXYWH(50, 40, 80, 100)  # under the bound: every reading, exactly
    np.testing.assert_array_equal(box_readings(depth, small, max_readings=10000), box_readings(depth, small))


def test_a_surface_at_the_targets_depth_that_does_not_look_like_it_is_no_recovery():
    """recover_depth_min_score: a distractor a few cm behind the target's depth has its depth profile;
    the frozen classifier, not the depth, tells the two apart."""
    from tracker.ct import GreyFrame

    def back_at(tracker, colour, depth, places):
        grey = GreyFrame(colour, tracker.params.ct_kalman.ct.grey)
        return tracker._depth_back_at(tracker.state, grey, depth, places)

    for floor, expect_distractor in ((-100.0, True), (0.0, False)):
        tracker, colour, depth = _scene_tracker(recover_depth_min_score=floor)
        scene, look = depth.copy(), colour.copy()
        scene[40:80, 60:100] = 3.0  # the target gone ...
        scene[100:140, 160:200] = 1.55  # ... and another flat surface 5 cm behind where it was
        look[100:140, 160:200] = 255 - colour[40:80, 60:100]  # with another look
        found = back_at(tracker, look, scene, [(180.0, 120.0)])
        assert (found == (180.0, 120.0)) is expect_distractor
        # The target itself, moved there, is found with the gate on too.
        look[100:140, 160:200] = colour[40:80, 60:100]
        assert back_at(tracker, look, scene, [(180.0, 120.0)]) == (180.0, 120.0)

