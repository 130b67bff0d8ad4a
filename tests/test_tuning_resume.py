"""app.tuning.resume + RunManager: a threshold-only change re-tracks from the first changed decision,
and the result is frame-for-frame the run a full re-run gives."""

from __future__ import annotations

import dataclasses

import pytest

from app.tuning.resume import first_affected_frame, resumable_change
from app.tuning.runs import RunManager, RunRequest
from sessions.synthetic import make_scenario
from tests.test_tuning_feedback import GOOD, MID_CD, OCCLUDED, P, scripted
from tracker import registry
from tracker.feedback import Evidence

N = 60


def with_fb(params, **kw):
    return dataclasses.replace(params, feedback=dataclasses.replace(params.feedback, **kw))


def test_only_band_thresholds_are_resumable():
    p = registry.get("rgbd").default_params()
    assert resumable_change(p, with_fb(p, lambda0_px=p.feedback.lambda0_px + 1, delta1=0.9))
    assert resumable_change(p, p)
    assert not resumable_change(p, with_fb(p, reinit_hold_frames=3))  # acts on state, not a decision
    ct = dataclasses.replace(p.ct_kalman, ct=dataclasses.replace(p.ct_kalman.ct, learning_rate=0.5))
    assert not resumable_change(p, dataclasses.replace(p, ct_kalman=ct))
    assert not resumable_change(registry.get("ct").default_params(), registry.get("ct").default_params())


def test_first_affected_frame_is_the_first_changed_cell():
    recs = scripted([GOOD, GOOD, MID_CD, GOOD, MID_CD])
    assert first_affected_frame(recs, P, P) is None
    # λ0 above 15: frame 2's d_CD = 15 moves from band 1 to band 0.
    assert first_affected_frame(recs, P, dataclasses.replace(P, lambda0_px=16.0)) == 2
    # λ0 below 2: frame 1's d_CD = 2 now lies in band 1.
    assert first_affected_frame(recs, P, dataclasses.replace(P, lambda0_px=1.5)) == 1


def test_recovery_test_counts_as_a_decision():
    # Lost (row 9), then a frame in the lost mode whose d_CD = 8 decides the recovery test's
    # agreement under λ0 = 10 but not under λ0 = 5 — with the same cell under both.
    lost_agree = Evidence(8.0, 30.0, 0.7)
    recs = scripted([GOOD, OCCLUDED, lost_agree])
    assert recs[2].detail.prev_mode.value != "tracking"
    new = dataclasses.replace(P, lambda0_px=5.0)
    assert first_affected_frame(recs, P, new) == 2


@pytest.fixture(scope="module")
def seq():
    return make_scenario("note", seed=0, frames=N)


def _full(seq, params):
    m = RunManager(seq, debounce_s=0.0, checkpoint_every=0)
    try:
        run = m.submit(RunRequest("rgbd", params, 0, seq.ground_truth[0].box_xywh))
        assert m.wait_idle(300)
        return run
    finally:
        m.close()


def _summary(run):
    return [(r.index, r.box_xywh, r.detail.row_id if r.detail else None, r.detail.mode if r.detail else None)
            for r in run.records]


def _latest_change(base, params):
    """The threshold move (one band field, kept valid) whose first changed decision comes latest."""
    fb = params.feedback
    best = None
    for field, values in (("lambda0_px", [r.detail.d_cd_px for r in base.records[1:]]),
                          ("lambda1_px", [r.detail.d_cd_px for r in base.records[1:]]),
                          ("eps0_px", [r.detail.d_d_px for r in base.records[1:]]),
                          ("delta0", [r.detail.s_hist for r in base.records[1:]]),
                          ("delta1", [r.detail.s_hist for r in base.records[1:]])):
        for v in sorted({x for x in values if x is not None}):
            for cand in (v - 1e-6, v + 1e-6):
                try:
                    moved = with_fb(params, **{field: cand})
                except ValueError:
                    continue  # would break λ0 < λ1 or δ0 < δ1
                first = first_affected_frame(base.records, fb, moved.feedback)
                if first is not None and (best is None or first > best[0]):
                    best = (first, moved)
    return best


@pytest.mark.slow
def test_resumed_run_equals_full_rerun(seq):
    base_params = registry.get("rgbd").default_params()
    m = RunManager(seq, debounce_s=0.0, checkpoint_every=10)
    try:
        base = m.submit(RunRequest("rgbd", base_params, 0, seq.ground_truth[0].box_xywh))
        assert m.wait_idle(300) and not base.error
        first, moved = _latest_change(base, base_params)
        resumed = m.submit(RunRequest("rgbd", moved, 0, seq.ground_truth[0].box_xywh, base=base))
        assert m.wait_idle(300) and not resumed.error
    finally:
        m.close()
    assert first > 11, f"no threshold move changes a decision after frame 11 (latest: {first})"
    assert resumed.resumed_at is not None and first - 10 <= resumed.resumed_at <= first
    assert resumed.stats.frames == N - resumed.resumed_at  # only the tail was tracked
    full = _full(seq, moved)
    assert _summary(resumed) == _summary(full)


@pytest.mark.slow
def test_threshold_move_that_changes_nothing_reuses_the_whole_run(seq):
    p = registry.get("rgbd").default_params()
    m = RunManager(seq, debounce_s=0.0, checkpoint_every=10)
    try:
        base = m.submit(RunRequest("rgbd", p, 0, seq.ground_truth[0].box_xywh))
        assert m.wait_idle(300)
        # A move of ε0 that no d_D value straddles changes no decision.
        eps = p.feedback.eps0_px
        moved = next(with_fb(p, eps0_px=eps + d) for d in (0.01, -0.01, 0.1, -0.1, 1.0)
                     if first_affected_frame(base.records, p.feedback, with_fb(p, eps0_px=eps + d).feedback) is None)
        again = m.submit(RunRequest("rgbd", moved, 0, seq.ground_truth[0].box_xywh, base=base))
        assert m.wait_idle(300)
    finally:
        m.close()
    assert again.stats.frames <= 10  # at most the frames after the last checkpoint
    assert _summary(again) == _summary(base)
