"""Improved CT: Gaussian candidate table, per-frame controls, and the behaviour the Kalman prediction buys."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from app.running import open_sequence_arg, track
from sessions.evaluate import evaluate, iou
from tests.conftest import OTB_DIR
from tracker import registry
from tracker.ct import CTParams
from tracker.ct_kalman import CTControls, CTDetail, CTKalmanParams, CTKalmanTracker, GaussianOffsetTable, OutputBox
from tracker.types import BoxXYWH, FrameRecord, run_sequence


def moving_target(
    seed: int = 0, n: int = 24, vmax: float = 30.0, accel: float = 3.0,
) -> tuple[list[np.ndarray], list[BoxXYWH]]:
    """A 40×40 black/white block texture on a smooth grey background, moving right.

    Speed ramps up by ``accel`` px/frame² to a constant ``vmax`` px/frame (the ramp lets a filter
    that starts at rest pick the velocity up). Returns frames and true boxes.
    """
    w, h, t = 640, 240, 40
    rng = np.random.default_rng(seed)
    background = cv2.resize(rng.integers(60, 140, (h // 4, w // 4, 3), dtype=np.uint8), (w, h))
    blocks = rng.choice(np.array([0, 255], dtype=np.uint8), (t // 5, t // 5, 3))
    texture = cv2.resize(blocks, (t, t), interpolation=cv2.INTER_NEAREST)
    x, y, v = 10.0, h / 2 - t / 2, 0.0
    frames, boxes = [], []
    for _ in range(n):
        f = background.copy()
        xi, yi = int(round(x)), int(round(y))
        f[yi : yi + t, xi : xi + t] = texture
        frames.append(f)
        boxes.append(BoxXYWH(float(xi), float(yi), float(t), float(t)))
        v = min(vmax, v + accel)
        x += v
    return frames, boxes


def _run(name: str, params: object, seed: int, frames: list[np.ndarray], boxes: list[BoxXYWH]) -> list[FrameRecord]:
    tracker = registry.create(name, params, seed=seed)
    return list(run_sequence(tracker, ((f, None) for f in frames), boxes[0]))


def _box(r: FrameRecord) -> BoxXYWH:
    assert r.box_xywh is not None
    return r.box_xywh


def test_offset_table_has_the_requested_spread_and_truncation() -> None:
    table = GaussianOffsetTable(20000, np.random.default_rng(0))
    sigma = 6.0
    wide = table.offsets(20000, sigma, 1000.0)  # truncation far away: a plain rounded Gaussian
    d = np.rint(table.unit * sigma)
    # Distinct offsets lose the density, so check the spread on the rounded draws behind them ...
    assert d.std(axis=0) == pytest.approx([sigma, sigma], rel=0.03)
    # ... and that the distinct set covers what those draws cover, with no duplicates.
    assert len(np.unique(wide, axis=0)) == len(wide)
    assert {tuple(r) for r in wide} == {tuple(r) for r in d.astype(int)} | {(0, 0)}
    cut = table.offsets(5000, 25.0, 50.0)
    assert ((cut**2).sum(axis=1) < 2500).all() and (cut == 0).all(axis=1).any()
    keys = cut[:, 1] * 1000 + cut[:, 0]
    assert (np.diff(keys) > 0).all()  # row-major order, distinct
    # Half-width of the candidate cloud follows σ: a wider spread reaches further for the same count.
    narrow = table.offsets(5000, 5.0, 50.0)
    assert np.abs(narrow).max() < np.abs(cut).max()
    assert table.offsets(5000, 25.0, 50.0) is cut  # cached
    with pytest.raises(ValueError, match="draws"):
        table.offsets(20001, 5.0, 10.0)


@pytest.mark.slow
def test_ct_kalman_keeps_a_fast_target_that_ct_with_the_same_radius_loses() -> None:
    radius = 25.0
    ct_last, ctk_mean, ctk_min = [], [], []
    for seed in range(4):
        frames, boxes = moving_target(seed)
        ct = _run("ct", CTParams(search_radius_px=radius), seed, frames, boxes)
        ctk = _run("ct-kalman", CTKalmanParams(ct=CTParams(search_radius_px=radius)), seed, frames, boxes)
        ct_last.append(np.mean([iou(_box(r), b) for r, b in zip(ct[-5:], boxes[-5:])]))
        ious = [iou(_box(r), b) for r, b in zip(ctk, boxes)]
        ctk_mean.append(np.mean(ious))
        ctk_min.append(min(ious))
    # 30 px/frame > γ = 25: plain CT cannot reach the target once it is at full speed.
    assert np.mean(ct_last) < 0.1, ct_last
    # The prediction carries the candidates along, so every frame still overlaps well.
    assert np.mean(ctk_mean) > 0.6 and np.mean(ctk_min) > 0.5, (ctk_mean, ctk_min)


def lookalike_pair(seed: int = 0, n: int = 30, gap: int = 40) -> tuple[list[np.ndarray], list[BoxXYWH]]:
    """A 30×30 block texture and, from frame 1 on, an exact copy of it ``gap`` px above, both moving
    right at 1 px/frame over a smooth background. Returns frames and the lower (true) target's boxes.

    The copy scores exactly what the target scores, and lies inside the paper's γ = 50 search around
    the prediction but outside CT's negative ring (37.5 px), so nothing in CT's scores tells them apart.
    """
    w, h, t = 320, 240, 30
    rng = np.random.default_rng(seed)
    background = cv2.resize(rng.integers(60, 140, (h // 4, w // 4, 3), dtype=np.uint8), (w, h))
    blocks = rng.choice(np.array([0, 255], dtype=np.uint8), (t // 5, t // 5, 3))
    texture = cv2.resize(blocks, (t, t), interpolation=cv2.INTER_NEAREST)
    frames, boxes = [], []
    for i in range(n):
        f = background.copy()
        x, y = 100 + i, 150
        f[y : y + t, x : x + t] = texture
        if i > 0:
            f[y - gap : y - gap + t, x : x + t] = texture
        frames.append(f)
        boxes.append(BoxXYWH(float(x), float(y), float(t), float(t)))
    return frames, boxes


def test_the_motion_prior_keeps_the_target_when_an_equal_look_alike_is_inside_the_search() -> None:
    default = CTKalmanParams()
    final_ious: dict[float, list[float]] = {0.0: [], default.motion_prior_weight: [], 1.0: []}
    for seed in range(6):
        frames, boxes = lookalike_pair(seed)
        for weight, ious in final_ious.items():
            params = dataclasses.replace(default, motion_prior_weight=weight)
            ious.append(iou(_box(_run("ct-kalman", params, seed, frames, boxes)[-1]), boxes[-1]))
    lost = {weight: sum(v < 0.1 for v in ious) for weight, ious in final_ious.items()}
    # The plain argmax (the paper) takes the copy whenever its exact position is drawn and scores
    # at least the target's best drawn position (ties go to the upper row).
    assert lost[0.0] >= 3, final_ious
    # The default weight outweighs ties and near-ties, not the gap to a target position left undrawn.
    assert lost[default.motion_prior_weight] < lost[0.0], final_ious
    # At w = 1 (MAP), the copy 40 px from the prediction never wins.
    assert min(final_ious[1.0]) > 0.5, final_ious


def test_the_motion_prior_is_the_filters_predictive_density() -> None:
    frames, boxes = moving_target(0, n=6)
    t = CTKalmanTracker(CTKalmanParams(motion_prior_weight=2.0, innovation_memory_frames=0.0), seed=0)
    t.init(frames[0], None, boxes[0])
    for f in frames[1:4]:
        t.step(f, None)
    assert t.kalman is not None
    predicted = t.kalman.predict(1.0)
    log_prior = t._motion_log_prior(predicted, 3.0)
    S = t.kalman.P_prior[:2, :2] + 3.0 * t.kalman.R
    w, h = t.core.box_size
    xy = np.array([[0, 0], [50, 20], [int(predicted[0] - w / 2), int(predicted[1] - h / 2)]])
    d = xy + np.array([w / 2, h / 2]) - np.array(predicted)
    expected = -0.5 * 2.0 * np.einsum("ki,ij,kj->k", d, np.linalg.inv(S), d)
    np.testing.assert_allclose(log_prior(xy), expected, rtol=1e-12)


def test_detail_records_the_filter_and_the_controls() -> None:
    frames, boxes = moving_target(1, n=8)
    recs = _run("ct-kalman", None, 2, frames, boxes)
    d = recs[-1].detail
    assert isinstance(d, CTDetail)
    assert _box(recs[-1]).centre == pytest.approx(d.corrected_xy)
    assert d.radius_px == 50.0 and d.updated and d.n_candidates > 500
    assert d.best_score == recs[-1].score and d.score_margin > 0
    # The target moves right, so by now the prediction leads the previous output.
    assert d.predicted_xy[0] > _box(recs[-2]).centre[0] + 10
    measured = _run("ct-kalman", CTKalmanParams(output=OutputBox.MEASURED), 2, frames, boxes)
    assert all(_box(r).centre == pytest.approx(r.detail.measured_xy) for r in measured[1:])
    assert any(r.detail.measured_xy != pytest.approx(r.detail.corrected_xy) for r in measured[1:])


def test_per_frame_controls_override_params() -> None:
    frames, boxes = moving_target(0, n=6)
    t = CTKalmanTracker(CTKalmanParams(), seed=0)
    t.init(frames[0], None, boxes[0])
    frozen = (t.core.mu_pos.copy(), t.core.sigma_neg.copy())
    c = CTControls(radius_px=10.0, alpha=2.0, beta=0.5, n_candidates=300, update_classifier=False)
    r = t.step(frames[1], None, c)
    assert (r.detail.radius_px, r.detail.alpha, r.detail.beta, r.detail.updated) == (10.0, 2.0, 0.5, False)
    np.testing.assert_array_equal(t.core.mu_pos, frozen[0])
    np.testing.assert_array_equal(t.core.sigma_neg, frozen[1])
    m = r.detail.measured_xy
    assert np.hypot(m[0] - r.detail.predicted_xy[0], m[1] - r.detail.predicted_xy[1]) < 10.0
    r2 = t.step(frames[2], None, dataclasses.replace(c, update_classifier=True))
    assert r2.detail.updated and not np.array_equal(t.core.mu_pos, frozen[0])


def test_relearn_and_reset_kalman() -> None:
    frames, boxes = moving_target(0, n=6)
    t = CTKalmanTracker(CTKalmanParams(), seed=0)
    t.init(frames[0], None, boxes[0])
    for f in frames[1:4]:
        t.step(f, None)
    t.reset_kalman(boxes[3].centre)
    assert t.kalman is not None
    np.testing.assert_array_equal(t.kalman.state, [*boxes[3].centre, 0.0, 0.0])
    t.relearn(frames[3], boxes[3])
    fresh = CTKalmanTracker(CTKalmanParams(), seed=0)
    fresh.init(frames[3], None, boxes[3])
    # Same measurement matrix (same seed) and the same restart from μ=0, σ=1 at the same box.
    np.testing.assert_allclose(t.core.mu_pos, fresh.core.mu_pos)


def test_ct_kalman_is_deterministic_per_seed_and_seeds_differ() -> None:
    frames, boxes = moving_target(3, n=12)
    a = [r.box_xywh for r in _run("ct-kalman", None, 5, frames, boxes)]
    assert a == [r.box_xywh for r in _run("ct-kalman", None, 5, frames, boxes)]
    runs = {tuple(r.box_xywh for r in _run("ct-kalman", None, s, frames, boxes)) for s in range(4)}
    assert len(runs) > 1


def test_a_grey_frame_passed_in_is_used_as_the_colour_frames_conversion() -> None:
    from tracker.ct import to_grey

    frames, boxes = moving_target(1, n=8)
    grey_of = CTParams().grey
    own, given = CTKalmanTracker(CTKalmanParams(), seed=2), CTKalmanTracker(CTKalmanParams(), seed=2)
    own.init(frames[0], None, boxes[0])
    given.init(frames[0], None, boxes[0])
    own_boxes = []
    for f in frames[1:]:
        own_boxes.append(own.step(f, None).box_xywh)
        assert own_boxes[-1] == given.step(f, None, grey=to_grey(f, grey_of)).box_xywh
    # The grey frame, not the colour one, is what is searched.
    blank = CTKalmanTracker(CTKalmanParams(), seed=2)
    blank.init(frames[0], None, boxes[0])
    assert [blank.step(f, None, grey=np.zeros(f.shape[:2], np.uint8)).box_xywh for f in frames[1:]] != own_boxes


def test_params_validation() -> None:
    with pytest.raises(ValueError, match="n_candidates"):
        CTKalmanParams(n_candidates=30000, table_size=20000)
    with pytest.raises(ValueError, match="spread_ratio"):
        CTKalmanParams(spread_ratio=0.0)
    paper = registry.get("ct-kalman").preset("paper")
    assert (paper.ct.search_radius_px, paper.ct.n_features, paper.ct.learning_rate) == (50.0, 50, 0.85)


@pytest.mark.slow
def test_the_centre_filter_computes_what_filterpy_does_bit_for_bit() -> None:
    from filterpy.kalman import predict, update

    from tracker.kalman import H_MATRIX, CentreKalman, KalmanParams

    rng = np.random.default_rng(11)
    kf = CentreKalman(KalmanParams(), (100.0, 50.0))
    x, P = kf.x.copy(), kf.P.copy()
    for _ in range(200):
        beta, alpha = rng.choice([0.0, 0.5, 1.0, 3.0]), rng.choice([0.01, 1.0, 2.5, 40.0])
        kf.predict(beta)
        x, P = predict(x, P, kf.F, beta * kf.Q)
        assert np.array_equal(kf.x, x) and np.array_equal(kf.P, P)
        z = rng.normal(x[:2], 5.0)
        kf.correct((float(z[0]), float(z[1])), alpha)
        x, P = update(x, P, z, alpha * kf.R, H_MATRIX)
        assert np.array_equal(kf.x, x) and np.array_equal(kf.P, P)
    # α = 0 after β = 0 leaves S singular: filterpy's fallback (1/S) is taken, whatever it gives.
    with np.errstate(all="ignore"):
        kf.reset((0.0, 0.0))
        x, P = kf.x.copy(), np.zeros((4, 4))
        kf.P = P.copy()
        kf.correct((1.0, 2.0), 0.0)
        x, P = update(x, P, np.array([1.0, 2.0]), 0.0 * kf.R, H_MATRIX)
    assert np.array_equal(kf.x, x, equal_nan=True) and np.array_equal(kf.P, P, equal_nan=True)


@pytest.mark.parametrize("dt, q", [(1.0, 16.0), (0.5, 1.0), (2.3, 0.37), (0.01, 1e4)])
def test_the_process_noise_is_filterpys_white_noise_matrix(dt: float, q: float) -> None:
    from filterpy.common import Q_discrete_white_noise

    from tracker.kalman import KalmanParams, process_noise

    want = Q_discrete_white_noise(dim=2, dt=dt, var=q, block_size=2, order_by_dim=False)
    assert np.array_equal(process_noise(KalmanParams(dt=dt, q=q)), want)


@pytest.mark.slow  # 8 s: 2 trackers × several seeds over a real OTB sequence
@pytest.mark.shared_data
def test_ct_kalman_at_least_matches_ct_on_real_crossing() -> None:
    """OTB Crossing, where the paper's search lost to plain CT (10-seed SR 54.5 % against 83.2 %):
    another pedestrian passes ~48 px away, inside γ = 50, and won the plain argmax by a few points."""

    seq = open_sequence_arg(str(OTB_DIR / "Crossing"))
    start, _ = seq.first_box()
    frames = [(seq.load_colour(i), None) for i in range(start, len(seq))]

    def mean_sr(name: str, params: object) -> float:
        runs = [track(seq, name, params, seed=s, frames=frames, start=start) for s in range(10)]
        return float(np.mean([evaluate(seq.ground_truth, r.boxes).sr for r in runs]))

    paper_pick = dataclasses.replace(CTKalmanParams(), motion_prior_weight=0.0)
    ctk, ct, plain = mean_sr("ct-kalman", CTKalmanParams()), mean_sr("ct", CTParams()), mean_sr("ct-kalman", paper_pick)
    # Measured (load 25): 81.6 against ct's 83.2 and the plain pick's 54.5.
    assert ctk > plain + 20.0 and ctk >= ct - 3.0, (ctk, ct, plain)
