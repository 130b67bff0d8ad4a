"""CT core: features are the rectangle sums they claim to be, the classifier is CT's closed form, runs are seeded."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from tracker import registry
from tracker.ct import (
    CompressiveTracker,
    CTParams,
    GreyConversion,
    GreyFrame,
    HaarFeatures,
    disk_offsets,
    to_grey,
    update_gaussian,
)
from tracker.types import BoxXYWH, run_sequence


def _random_grey(seed: int, h: int = 120, w: int = 160) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)


def _direct_features(grey: np.ndarray, feat: HaarFeatures, xy: np.ndarray) -> np.ndarray:
    """Σ weight × pixel sum over each rectangle, straight from the pixels (no integral image)."""
    out = np.zeros((feat.n_features, len(xy)))
    g = grey.astype(np.float64)
    for k, (x0, y0) in enumerate(xy):
        for (x, y, w, h), wt, m in zip(feat.rects, feat.weights, feat.feature_of):
            out[m, k] += wt * g[y0 + y : y0 + y + h, x0 + x : x0 + x + w].sum()
    return out


Trained = tuple[CompressiveTracker, np.ndarray, BoxXYWH]


@pytest.fixture
def trained() -> Trained:
    grey = _random_grey(1)
    box = BoxXYWH(50, 30, 40, 36)
    ct = CompressiveTracker(CTParams(n_features=20), seed=3)
    ct.init(grey, box)
    return ct, grey, box


def test_rectangle_sums_from_region_integral_equal_direct_sums(trained: Trained) -> None:
    ct, grey, _ = trained
    # Positions spread over the frame, including both edges, so the region integral's origin moves.
    xy = np.array([[0, 0], [50, 30], [51, 30], [120, 84], [7, 60], [119, 83]])
    got = ct.features_at(grey, xy)
    assert got.shape == (20, len(xy))
    assert ct._feat is not None
    np.testing.assert_allclose(got, _direct_features(grey, ct._feat, xy), rtol=0, atol=1e-6)


def test_haar_draw_follows_the_cpp_geometry() -> None:
    rng = np.random.default_rng(0)
    feat = HaarFeatures.draw(rng, 40, 30, CTParams(n_features=300))
    counts = np.bincount(feat.feature_of, minlength=300)
    assert set(np.unique(counts)) == {2, 3}  # floor(U(2,4)): never 4
    x, y, w, h = feat.rects.T
    assert (x >= 0).all() and (y >= 0).all() and (w >= 1).all() and (h >= 1).all()
    assert (x + w <= 40 - 2).all() and (y + h <= 30 - 2).all()
    np.testing.assert_allclose(np.abs(feat.weights), 1 / np.sqrt(counts[feat.feature_of]))
    assert 0.4 < (feat.weights > 0).mean() < 0.6


def test_disk_and_ring_offsets_match_the_cpp_sample_counts() -> None:
    assert len(disk_offsets(4.0)) == 45  # dist² < 16: the C++ positive set
    assert len(disk_offsets(25.0)) == 1941  # detection disk of radius 25
    ring = disk_offsets(37.5, 8.0)
    d2 = (ring**2).sum(axis=1)
    assert d2.min() >= 64 and d2.max() < 37.5**2
    assert len(ring) == len(disk_offsets(37.5)) - len(disk_offsets(8.0))


def test_gaussian_update_is_the_closed_form() -> None:
    rng = np.random.default_rng(5)
    mu, sigma = rng.normal(size=4), rng.uniform(0.5, 2.0, size=4)
    samples = rng.normal(3.0, 2.0, size=(4, 30))
    lam = 0.85
    m_new = samples.mean(axis=1)
    s_new = np.sqrt(((samples - m_new[:, None]) ** 2).mean(axis=1))
    mu2, sigma2 = update_gaussian(mu, sigma, samples, lam)
    np.testing.assert_allclose(mu2, lam * mu + (1 - lam) * m_new)
    np.testing.assert_allclose(sigma2, np.sqrt(lam * sigma**2 + (1 - lam) * s_new**2 + lam * (1 - lam) * (mu - m_new) ** 2))


def test_gaussian_update_gives_the_bits_of_numpys_mean_and_std() -> None:
    rng = np.random.default_rng(8)
    lam = 0.85
    for n in (1, 2, 37, 150, 1001):
        wide = rng.normal(900.0, 400.0, size=(50, n + 40)) * rng.uniform(0.1, 3.0, size=(50, 1))
        for samples in (wide[:, :n], wide[:, 40:], np.ascontiguousarray(wide[:, :n])):  # _train's slices too
            mu, sigma = rng.normal(size=50), rng.uniform(0.5, 2.0, size=50)
            m_new, s_new = samples.mean(axis=1), samples.std(axis=1)
            mu2, sigma2 = update_gaussian(mu, sigma, samples, lam)
            np.testing.assert_array_equal(mu2, lam * mu + (1.0 - lam) * m_new)
            np.testing.assert_array_equal(
                sigma2, np.sqrt(lam * sigma**2 + (1.0 - lam) * s_new**2 + lam * (1.0 - lam) * (mu - m_new) ** 2))


def test_init_blends_the_unit_prior_with_the_positive_disk(trained: Trained) -> None:
    ct, grey, box = trained
    pos = np.array([box.x, box.y], dtype=np.int64) + disk_offsets(4.0)
    f = ct.features_at(grey, pos)
    lam = 0.85
    np.testing.assert_allclose(ct.mu_pos, (1 - lam) * f.mean(axis=1))
    np.testing.assert_allclose(ct.sigma_pos, np.sqrt(lam + (1 - lam) * f.var(axis=1) + lam * (1 - lam) * f.mean(axis=1) ** 2))


def test_scores_are_the_naive_bayes_log_ratio_with_cpp_epsilon(trained: Trained) -> None:
    ct, grey, _ = trained
    f = ct.features_at(grey, np.array([[50, 30], [10, 10], [100, 70]]))

    def log_p(v: np.ndarray, mu: np.ndarray, s: np.ndarray) -> np.ndarray:
        density = np.exp(-((v - mu[:, None]) ** 2) / (2 * s[:, None] ** 2 + 1e-30)) / (s[:, None] + 1e-30)
        out: np.ndarray = np.log(density + 1e-30)
        return out

    want = (log_p(f, ct.mu_pos, ct.sigma_pos) - log_p(f, ct.mu_neg, ct.sigma_neg)).sum(axis=0)
    np.testing.assert_allclose(ct.scores_of(f), want, rtol=1e-9, atol=1e-9)
    # Far from both models each feature's vote saturates at log(ε) − log(ε) = 0 rather than ±∞.
    far = np.full((20, 1), 1e12)
    assert ct.scores_of(far)[0] == pytest.approx(0.0, abs=1e-9)


def test_scores_are_exact_where_epsilon_and_the_likelihood_are_of_one_size(trained: Trained) -> None:
    # Feature values from the class mean out to 20 σ: l − log ε runs from about +69 down past −40,
    # through the band where both terms of log(exp(l) + ε) matter and _scores takes its second path.
    ct, _, _ = trained
    z = np.linspace(0.0, 20.0, 801)
    f = ct.mu_pos[:, None] + z[None, :] * ct.sigma_pos[:, None]

    def log_p(v: np.ndarray, mu: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        l = -((v - mu[:, None]) ** 2) / (2 * s[:, None] ** 2 + 1e-30) - np.log(s[:, None] + 1e-30)
        return l, np.logaddexp(l, np.log(1e-30))

    l_pos, want_pos = log_p(f, ct.mu_pos, ct.sigma_pos)
    _, want_neg = log_p(f, ct.mu_neg, ct.sigma_neg)
    band = np.abs(l_pos - np.log(1e-30)) <= 40.0
    assert band.sum() > 100 and (~band).sum() > 100  # both paths are exercised
    np.testing.assert_allclose(ct.scores_of(f), (want_pos - want_neg).sum(axis=0), rtol=1e-12, atol=1e-10)


def test_update_moves_the_model_by_lambda_and_relearn_restarts_it(trained: Trained) -> None:
    ct, grey, box = trained
    before = ct.mu_pos.copy()
    ct.update(grey, box)
    pos = np.array([box.x, box.y], dtype=np.int64) + disk_offsets(4.0)
    f = ct.features_at(grey, pos)
    np.testing.assert_allclose(ct.mu_pos, 0.85 * before + 0.15 * f.mean(axis=1))
    ct.relearn(grey, box)
    np.testing.assert_allclose(ct.mu_pos, 0.15 * f.mean(axis=1))


def test_detect_finds_the_trained_patch_and_clips_candidates_into_the_frame(trained: Trained) -> None:
    ct, grey, box = trained
    cand = np.array([box.x, box.y], dtype=np.int64) + disk_offsets(10.0)
    found, best, scores = ct.detect(grey, cand)
    # Every position within 4 px was a positive sample, so the winner is one of them.
    assert (found.x - box.x) ** 2 + (found.y - box.y) ** 2 < 16
    assert best == scores.max() and len(scores) == len(cand)
    found, _, _ = ct.detect(grey, np.array([[-50, -50], [1000, 1000]]))
    assert (found.x, found.y) in {(0.0, 0.0), (160.0 - 40, 120.0 - 36)}


def test_detect_with_a_log_prior_picks_the_map_candidate_and_returns_cts_own_scores(trained: Trained) -> None:
    ct, grey, box = trained
    cand = np.array([box.x, box.y], dtype=np.int64) + disk_offsets(10.0)
    _, best, scores = ct.detect(grey, cand)
    far = int(np.argmax(((cand - [box.x, box.y]) ** 2).sum(axis=1)))  # a rim candidate, not the best
    seen = []

    def log_prior(xy: np.ndarray) -> np.ndarray:
        seen.append(xy.copy())
        bonus = np.zeros(len(xy))
        bonus[far] = best - scores[far] + 1.0  # just enough to outweigh the likelihood ratio
        return bonus

    found, score, again = ct.detect(grey, cand, log_prior)
    assert (found.x, found.y) == tuple(float(v) for v in cand[far])
    assert score == scores[far] and np.array_equal(again, scores)  # CT's score, not the posterior
    np.testing.assert_array_equal(seen[0], cand)  # called on the clipped top-lefts


def test_resize_keeps_feature_values_of_a_uniformly_scaled_patch() -> None:
    grey = np.full((200, 200), 90, dtype=np.uint8)
    ct = CompressiveTracker(CTParams(n_features=10), seed=0)
    ct.init(grey, BoxXYWH(10, 10, 30, 20))
    before = ct.features_at(grey, np.array([[10, 10]]))
    ct.resize(60, 40)
    assert ct.box_size == (60, 40)
    after = ct.features_at(grey, np.array([[10, 10]]))
    # Doubling is exact for integer rectangles: each sum grows 4× and each weight shrinks 4×.
    np.testing.assert_allclose(after, before)
    ct.resize(30, 20)
    np.testing.assert_allclose(ct.features_at(grey, np.array([[10, 10]])), before)


def test_grey_conversions() -> None:
    bgr = np.zeros((2, 2, 3), dtype=np.uint8)
    bgr[..., 0] = 255  # pure blue in BGR
    assert to_grey(bgr, GreyConversion.BGR2GRAY)[0, 0] == cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[0, 0] == 29
    # The original driver's mix-up weighs the blue channel as if it were red (0.299).
    assert to_grey(bgr, GreyConversion.RGB2GRAY_ON_BGR)[0, 0] == 76
    with pytest.raises(ValueError, match="H×W×3 uint8"):
        to_grey(np.zeros((4, 4), dtype=np.uint8), GreyConversion.BGR2GRAY)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"learning_rate": 1.5}, "learning_rate"),
        ({"rects_min": 4, "rects_max": 3}, "rects_min"),
        ({"neg_inner_px": 40.0}, "neg_inner_px"),
        ({"n_features": 0}, "n_features"),
    ],
)
def test_bad_params_name_the_field(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CTParams(**kwargs)


def test_box_too_small_or_too_large_is_a_clear_error() -> None:
    grey = _random_grey(0, 50, 50)
    with pytest.raises(ValueError, match="at least 5×5"):
        CompressiveTracker(CTParams(), 0).init(grey, BoxXYWH(0, 0, 3, 30))
    with pytest.raises(ValueError, match="does not fit"):
        CompressiveTracker(CTParams(), 0).init(grey, BoxXYWH(0, 0, 60, 30))


def _shifting_frames(n: int = 12) -> tuple[list[np.ndarray], BoxXYWH]:
    rng = np.random.default_rng(7)
    small = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    base = cv2.resize(small, (320, 240), interpolation=cv2.INTER_NEAREST)
    return [np.roll(base, (i, 2 * i), axis=(0, 1)) for i in range(n)], BoxXYWH(120, 90, 48, 40)


def _boxes(name: str, seed: int, params: object = None) -> list[BoxXYWH | None]:
    frames, box = _shifting_frames()
    return [r.box_xywh for r in run_sequence(registry.create(name, params, seed=seed), ((f, None) for f in frames), box)]


def test_ct_is_deterministic_per_seed_and_seeds_differ() -> None:
    assert _boxes("ct", 4) == _boxes("ct", 4)
    runs = {tuple(_boxes("ct", s)) for s in range(4)}
    assert len(runs) > 1
    core_a, core_b = CompressiveTracker(CTParams(), 1), CompressiveTracker(CTParams(), 2)
    grey = _random_grey(0)
    core_a.init(grey, BoxXYWH(10, 10, 40, 40))
    core_b.init(grey, BoxXYWH(10, 10, 40, 40))
    assert core_a._feat is not None and core_b._feat is not None
    assert not np.array_equal(core_a._feat.rects, core_b._feat.rects)


def test_ct_follows_a_slowly_shifting_scene() -> None:
    frames, box = _shifting_frames()
    errors = []
    for seed in range(6):
        recs = list(run_sequence(registry.create("ct", seed=seed), ((f, None) for f in frames), box))
        last = recs[-1].box_xywh
        assert last is not None
        # The whole image moves by (2, 1) px per frame, so the target ends 22, 11 px from where it began.
        errors.append(np.hypot(last.x - (box.x + 22), last.y - (box.y + 11)))
        assert recs[-1].detail.n_candidates == len(disk_offsets(25.0))
    # CT's first model is 85 % unit prior, so single seeds wobble by a few px; the typical seed does not.
    assert np.median(errors) <= 4.0, errors


def test_training_positions_are_the_in_frame_part_of_the_disk_wherever_the_box_is() -> None:
    from tracker.ct import _inside, disk_offsets

    offsets = disk_offsets(37.5, 8.0)
    lim = (560, 400)  # a 640×480 frame, 80×80 box: top-lefts 0..560 × 0..400
    for xy0 in ([300, 200], [0, 0], [20, 390], [559, 5], [37, 37], [523, 363]):
        every = np.array(xy0) + offsets
        expected = every[((every >= 0) & (every <= np.array(lim))).all(axis=1)]
        kept = _inside((xy0[0], xy0[1]), offsets, 37, lim)
        np.testing.assert_array_equal(np.array(xy0) + (offsets if kept is None else kept), expected)
    assert _inside((300, 200), offsets, 37, lim) is None  # the whole ring fits: nothing to filter
    assert _inside((37, 37), offsets, 37, lim) is None
    corner = _inside((10, 10), offsets, 37, lim)
    assert corner is not None and len(corner) < len(offsets)


@pytest.mark.slow
def test_the_grid_kernel_and_the_gather_kernel_give_identical_features() -> None:
    from tracker.ct import _features, _features_grid, _region_integral, disk_offsets

    rng = np.random.default_rng(5)
    grey = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    core = CompressiveTracker(CTParams(), seed=1)
    core.init(grey, BoxXYWH(50, 40, 30, 24))
    cy, cx, wts, ptr = core._corners
    for xy in (np.array([62, 50]) + disk_offsets(12.0), np.array([[55, 41], [70, 60], [70, 41], [61, 52]])):
        ii, stride, x0, y0 = _region_integral(grey, xy, 30, 24)
        px, py = xy[:, 0] - x0, xy[:, 1] - y0
        gw, gh = int(px.max()) + 1, int(py.max()) + 1
        grid = _features_grid(ii, stride, 0, 0, gw, gh, py * gw + px, cy * stride + cx, wts, ptr)
        np.testing.assert_array_equal(grid, _features(ii, stride, px, py, cy * stride + cx, wts, ptr))
        np.testing.assert_array_equal(core.features_at(grey, xy), grid)  # whichever kernel it picks
        assert core._feat is not None
        np.testing.assert_allclose(grid, _direct_features(grey, core._feat, xy), rtol=1e-9, atol=1e-6)


def test_features_at_reuses_a_frames_results_only_for_that_frame_and_layout() -> None:
    rng = np.random.default_rng(3)
    colour = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    core = CompressiveTracker(CTParams(), seed=1)
    core.init(GreyFrame(colour, GreyConversion.BGR2GRAY), BoxXYWH(40, 30, 30, 24))
    xy = np.array([[40, 30], [42, 31], [10, 5]], dtype=np.int64)
    frame = GreyFrame(colour, GreyConversion.BGR2GRAY)
    first = core.features_at(frame, xy)
    assert core.features_at(frame, xy.copy()) is first and not first.flags.writeable  # same frame, same candidates
    fresh = core._compute_features(frame, xy)
    assert np.array_equal(first, fresh)
    brighter = GreyFrame(np.clip(colour.astype(int) + 9, 0, 255).astype(np.uint8), GreyConversion.BGR2GRAY)
    assert not np.array_equal(core.features_at(brighter, xy), first)  # another frame is computed afresh
    grey = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)
    assert core.features_at(grey, xy) is not core.features_at(grey, xy)  # a plain array may be refilled in place
    core.resize(36, 28)
    assert core.features_at(frame, xy).shape == first.shape and not np.array_equal(core.features_at(frame, xy), first)


def test_coarse_to_fine_scores_one_candidate_per_cell_then_the_disk_around_the_coarse_best() -> None:
    # Structure at the box's scale (CT's raw rectangle sums cannot tell pixel noise apart).
    grey = cv2.resize(_random_grey(1, 25, 30), (240, 200), interpolation=cv2.INTER_LINEAR)
    box = BoxXYWH(100, 80, 40, 36)
    exhaustive, c2f = (CompressiveTracker(CTParams(n_features=20, coarse_step_px=s), seed=3) for s in (1, 4))
    exhaustive.init(grey, box)
    c2f.init(grey, box)
    cand = np.array([box.x - 5, box.y + 3], dtype=np.int64) + disk_offsets(25.0)
    seen: list[np.ndarray] = []

    def log_prior(xy: np.ndarray) -> np.ndarray:
        seen.append(xy.copy())
        return np.zeros(len(xy))

    found, best, scores = c2f.detect(grey, cand, log_prior)
    coarse, fine = seen
    # The coarse pass: the first candidate of every occupied 4×4 cell of a grid from the set's corner, each once.
    x0, y0 = cand.min(axis=0)
    cells = {((int(x) - x0) // 4, (int(y) - y0) // 4) for x, y in cand}
    assert sorted(((int(x) - x0) // 4, (int(y) - y0) // 4) for x, y in coarse) == sorted(cells)
    # The fine pass: every other candidate within γf = 10 px of the coarse best (near the trained box).
    bx, by = coarse[int(np.argmax(scores[: len(coarse)]))]
    assert (bx - box.x) ** 2 + (by - box.y) ** 2 < 4 * 4 * 2
    want = {(int(x), int(y)) for x, y in cand if (x - bx) ** 2 + (y - by) ** 2 < 100} - {tuple(c) for c in coarse.tolist()}
    assert {tuple(c) for c in fine.tolist()} == want
    assert len(scores) == len(coarse) + len(fine) < len(cand) / 3
    # Where the maximum is, the search agrees with the exhaustive one, and each score is CT's own.
    e_found, e_best, e_scores = exhaustive.detect(grey, cand)
    assert (found, best) == (e_found, e_best)
    scored = np.concatenate([coarse, fine])
    index = {tuple(c): i for i, c in enumerate(cand.tolist())}
    # Bit for bit: both passes read the whole search region's integral image, as the exhaustive search does.
    np.testing.assert_array_equal(scores, e_scores[[index[tuple(c)] for c in scored.tolist()]])
    # The same set moved (the next frame's search) is searched the same way.
    seen.clear()
    c2f.detect(grey, cand + [3, -2], log_prior)
    np.testing.assert_array_equal(seen[0], coarse + [3, -2])
    # A single box (a reference score) is scored as it is.
    assert len(c2f.detect(grey, np.array([[int(box.x), int(box.y)]]))[2]) == 1
