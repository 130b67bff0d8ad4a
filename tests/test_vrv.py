"""VR-V depth tracker: candidate set, variance-ratio ranking, tracking, reset, no-measurement frames."""

from __future__ import annotations

import itertools
import statistics
from dataclasses import dataclass, replace

import cv2
import numpy as np
import pytest

import tracker.vrv as vrv_module
from tracker import registry
from tracker.depth import DepthEnhanceParams, EqualiseRegion, box_slices, quantise_depth
from tracker.types import BoxXYWH, run_sequence
from tracker.vrv import (
    FeatureBank,
    FeatureSet,
    VRVDetail,
    VRVParams,
    VRVTracker,
    candidate_features,
    histograms,
    log_likelihood,
    rank_features,
    smoothing_matrix,
    variance_ratio,
)


# ---------------------------------------------------------------------------------------- scenes
@dataclass
class Scene:
    frames: list[tuple[np.ndarray, np.ndarray]]
    gt: list[BoxXYWH]


def make_scene(
    n: int = 30,
    shape: tuple[int, int] = (160, 200),
    box0: tuple[float, float, float, float] = (30.0, 30.0, 30.0, 36.0),
    velocity: tuple[float, float] = (2.5, 1.5),
    object_depth_m: float = 1.5,
    background_depth_m: float = 2.6,
    hole_fraction: float = 0.05,
    seed: int = 0,
    second: tuple[float, float, float, float, float, float] | None = None,
) -> Scene:
    """A textured background plane (depth slanting 2.6→3.0 m) and a box-shaped target nearer the
    camera moving at constant velocity, with Kinect-like noise (1 cm) and holes. ``second`` adds
    another target (x, y, w, h, vx, vy) at the same depth."""
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    bg_depth = (background_depth_m + 0.4 * xx / w).astype(np.float32)
    bg_colour = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    obj_colour = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    targets = [(*box0, *velocity)] + ([second] if second else [])
    frames, gt = [], []
    for i in range(n):
        depth = bg_depth + rng.normal(0.0, 0.01, (h, w)).astype(np.float32)
        colour = bg_colour.copy()
        for x0, y0, bw, bh, vx, vy in targets:
            x, y = x0 + vx * i, y0 + vy * i
            inside = (xx >= x) & (xx < x + bw) & (yy >= y) & (yy < y + bh)
            depth[inside] = object_depth_m + rng.normal(0.0, 0.01, int(inside.sum()))
            colour[inside] = obj_colour[inside]
        depth[rng.random((h, w)) < hole_fraction] = 0.0
        frames.append((colour, depth.astype(np.float32)))
        gt.append(BoxXYWH(box0[0] + velocity[0] * i, box0[1] + velocity[1] * i, box0[2], box0[3]))
    return Scene(frames, gt)


def centre_errors(records, gt) -> np.ndarray:
    return np.array([np.hypot(r.box_xywh.centre[0] - g.centre[0], r.box_xywh.centre[1] - g.centre[1]) for r, g in zip(records, gt)])


def track(scene: Scene, params: VRVParams | None = None) -> list:
    trk = VRVTracker(params or VRVParams())
    return list(run_sequence(trk, scene.frames, scene.gt[0]))


# ------------------------------------------------------------------------------------ candidates
def _functionally_dependent(a: np.ndarray, b: np.ndarray) -> bool:
    """True when one bin image determines the other (same partition up to merging bins)."""
    a, b = np.unique(a, return_inverse=True)[1], np.unique(b, return_inverse=True)[1]
    joint = np.unique(a.astype(np.int64) * (b.max() + 1) + b).size
    return joint == a.max() + 1 or joint == b.max() + 1


def _random_pixels(n: int = 5000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, 3), dtype=np.uint8), rng.integers(1, 256, n, dtype=np.uint8)


@pytest.mark.slow
@pytest.mark.parametrize("kind, count", [(FeatureSet.DEPTH, 8), (FeatureSet.RGBD, 60)])
def test_candidates_are_distinct_functions(kind, count):
    features = candidate_features(kind)
    assert len(features) == count and len({f.name for f in features}) == count
    assert all(f.weights[0] > 0 for f in features)  # every candidate contains depth
    colour, grey = _random_pixels()
    bins = FeatureBank(features, 32).all_bins(colour, grey)
    assert bins.min() == 0 and bins.max() == 31  # fixed ranges fill the bins
    for i, j in itertools.combinations(range(count), 2):
        assert not _functionally_dependent(bins[i], bins[j]), (features[i].name, features[j].name)


@pytest.mark.slow
def test_dependence_check_catches_collins_set_on_replicated_depth():
    """Why the RGB-D set exists: Collins' 49 on a grey image copied into B, G, R collapse to ±k·D."""
    _, grey = _random_pixels()
    g = grey.astype(np.int64)
    # One per ± pair, no all-even vector (a multiple of a {−1, 0, 1} one): 49 (notes section 4).
    collins = [
        w for w in itertools.product(range(-2, 3), repeat=3)
        if any(x % 2 for x in w) and w > tuple(-x for x in w)
    ]
    values = [sum(w) * g for w in collins]  # w·(D, D, D)
    nonzero = [v for v in values if v.any()]
    dependent = sum(_functionally_dependent(a, b) for a, b in itertools.combinations(nonzero, 2))
    assert len(collins) == 49
    assert dependent == len(nonzero) * (len(nonzero) - 1) // 2  # every pair is the same function


def test_bins_match_their_definition():
    """The fast paths (256-LUT on D, int16 sums + 65536-LUT for mixed) equal floor((w·x − lo)·bins/width)."""
    features = candidate_features(FeatureSet.RGBD)
    colour, grey = _random_pixels(5000, seed=3)
    bins = FeatureBank(features, 32).all_bins(colour, grey)
    x = np.column_stack([grey, colour]).astype(np.float64)  # (D, B, G, R)
    for k, f in enumerate(features):
        expected = np.clip(np.floor((x @ np.array(f.weights, np.float64) - f.lo) * 32 / f.width), 0, 31)
        np.testing.assert_array_equal(bins[k], expected, err_msg=f.name)
    # The per-frame path (one feature at a time) agrees with the all-at-once ranking path.
    bank = FeatureBank(features, 32)
    planes = bank.planes(colour, grey)
    for j, row in enumerate(bank.mixed_rows):
        one = bank.mixed_luts[j][bank.mixed_value(planes, j).ravel().view(np.uint16)]
        np.testing.assert_array_equal(one, bins[row], err_msg=features[row].name)
    # An image region gives the same bins as its pixels listed.
    image = FeatureBank(features, 32).all_bins(colour.reshape(50, 100, 3), grey.reshape(50, 100))
    np.testing.assert_array_equal(image, bins)


# --------------------------------------------------------------------------------------- ranking
def test_variance_ratio_hand_cases():
    p = np.array([[1.0, 0.0], [0.5, 0.5]])
    q = np.array([[0.0, 1.0], [0.5, 0.5]])
    vr = variance_ratio(p, q, delta=0.001, variance_floor=1e-6)
    # Separated: L = ±log(1000), var(L;p) = var(L;q) = 0, var(L;(p+q)/2) = log(1000)².
    assert vr[0] == pytest.approx(np.log(1000.0) ** 2 / 1e-6)
    assert vr[1] == pytest.approx(0.0)  # identical histograms: L = 0
    # Half-overlap: p = [.5,.5,0], q = [0,.5,.5] — computed by hand from the definition.
    p2, q2 = np.array([[0.5, 0.5, 0.0]]), np.array([[0.0, 0.5, 0.5]])
    ll = np.array([np.log(0.5 / 0.001), 0.0, np.log(0.001 / 0.5)])

    def var(a):
        return float((a * ll**2).sum() - ((a * ll).sum()) ** 2)

    expected = var(np.array([0.25, 0.5, 0.25])) / (var(p2[0]) + var(q2[0]) + 1e-6)
    assert variance_ratio(p2, q2, 0.001, 1e-6)[0] == pytest.approx(expected)


def test_log_likelihood_floors_at_the_default_delta():
    """L = log(max(p, δ) / max(q, δ)) with δ = 0.001 by default: an empty bin counts as probability δ."""
    delta = VRVParams().delta
    assert delta == 0.001  # the δ: a change of default must be deliberate
    p = np.array([[0.5, 0.0, 0.0005, 0.25]])
    q = np.array([[0.0, 0.5, 0.0, 0.25]])
    expected = [np.log(0.5 / 0.001), np.log(0.001 / 0.5), 0.0, 0.0]  # 0.0005 and 0 both floor to δ
    np.testing.assert_allclose(log_likelihood(p, q, delta)[0], expected)
    assert np.abs(log_likelihood(p, q, delta)).max() <= np.log(1.0 / delta) + 1e-12


def test_only_separating_feature_ranks_first():
    """Object pixels satisfy D − G + R = 300 exactly; the background is the same pixels with each
    channel shuffled independently, so every single-channel marginal is identical and only the
    joint combination D − G + R separates them."""
    rng = np.random.default_rng(7)
    n = 4000
    d = rng.integers(60, 256, n)
    g = rng.integers(0, 256, n)
    r = 300 - d + g
    keep = (r >= 0) & (r <= 255)
    d, g, r = d[keep], g[keep], r[keep]
    b = rng.integers(0, 256, d.size)
    obj = np.column_stack([b, g, r]).astype(np.uint8), d.astype(np.uint8)
    bg = np.column_stack([rng.permutation(b), rng.permutation(g), rng.permutation(r)]).astype(np.uint8), rng.permutation(d).astype(np.uint8)
    features = candidate_features(FeatureSet.RGBD)
    bank = FeatureBank(features, 32)
    bins = bank.all_bins(np.concatenate([obj[0], bg[0]]), np.concatenate([obj[1], bg[1]]))
    is_obj = np.arange(bins.shape[1]) < d.size
    p, q = histograms(bins, is_obj, 32), histograms(bins, ~is_obj, 32)
    params = VRVParams()
    order, vr = rank_features(p, q, params)
    names = [features[i].name for i in order]
    assert names[0] == "D-G+R"
    assert vr[order[0]] > 2 * vr[order[1]]
    depth_only = [i for i, f in enumerate(features) if f.weights == (1, 0, 0, 0)]
    assert vr[depth_only].max() < 0.1 * vr[order[0]]  # identical marginals: depth alone cannot tell


def test_selection_on_a_scene_is_not_degenerate():
    scene = make_scene(n=2)
    trk = VRVTracker(VRVParams())
    res = trk.init(*scene.frames[0], scene.gt[0])
    det = res.detail
    assert len(det.features) == 5 == len(set(det.features)) == len(det.variance_ratios)
    assert list(det.variance_ratios) == sorted(det.variance_ratios, reverse=True)
    colour, grey = _random_pixels()
    chosen = [f for f in trk.candidates if f.name in det.features]
    bins = FeatureBank(tuple(chosen), 32).all_bins(colour, grey)
    for i, j in itertools.combinations(range(len(chosen)), 2):
        assert not _functionally_dependent(bins[i], bins[j])


def _spy(monkeypatch, name: str, calls: list):
    """Record the arguments and result of ``tracker.vrv.<name>`` (called as a module global there)."""
    original = getattr(vrv_module, name)

    def spy(*args):
        out = original(*args)
        calls.append((args, out))
        return out

    monkeypatch.setattr(vrv_module, name, spy)


def test_ring_has_about_the_box_area(monkeypatch):
    """The ranking's background is a ring of ring_area_factor × the box's area around it (Collins)."""
    scene = make_scene(n=1, box0=(80.0, 60.0, 30.0, 36.0))  # box and ring well inside the image
    calls: list = []
    _spy(monkeypatch, "class_histograms", calls)
    for factor in (1.0, 2.0):
        calls.clear()
        VRVTracker(VRVParams(ring_area_factor=factor)).init(*scene.frames[0], scene.gt[0])
        ((args, _),) = calls
        labels = args[1]  # 1 = object pixel, 2 = ring pixel (valid pixels only), 0 = neither
        n_obj, n_ring = int((labels == 1).sum()), int((labels == 2).sum())
        assert n_obj > 200
        assert n_ring / n_obj == pytest.approx(factor, rel=0.12), (factor, n_obj, n_ring)


def test_reranks_every_k_frames_with_the_model_anchored_to_the_first_frame(monkeypatch):
    """Re-ranking at frames 0, k, 2k, …; each ranks p = a·p_first + (1 − a)·p_now against the ring."""
    scene = make_scene(n=30)
    hists: list = []
    ranked: list = []
    _spy(monkeypatch, "class_histograms", hists)
    _spy(monkeypatch, "rank_features", ranked)
    params = VRVParams(rerank_every=4, anchor_weight=0.5)
    records = list(run_sequence(VRVTracker(params), scene.frames, scene.gt[0]))
    assert [i for i, r in enumerate(records) if r.detail.reranked] == list(range(0, 30, 4))
    assert len(hists) == len(ranked) == 8
    smooth = smoothing_matrix(params.bins, params.hist_smoothing_bins)
    p_first = hists[0][1][:, 0] @ smooth
    for (_, both), (args, _) in zip(hists, ranked, strict=True):
        p_now, q_now = both[:, 0] @ smooth, both[:, 1] @ smooth
        model, background = args[0], args[1]
        np.testing.assert_allclose(model, 0.5 * p_first + 0.5 * p_now, atol=1e-12)
        np.testing.assert_allclose(background, q_now, atol=1e-12)
    # The anchor matters: the current object histogram does move away from the first one.
    assert np.abs(hists[-1][1][:, 0] @ smooth - p_first).max() > 0.02


def test_mean_shift_per_feature_from_the_prediction_fused_by_median(monkeypatch):
    """Each frame runs one mean shift per selected feature, all started at the Kalman prediction;
    the measurement is the per-axis median of their window centres (not the mean)."""
    scene = make_scene(n=30)
    trk = VRVTracker(VRVParams())
    trk.init(*scene.frames[0], scene.gt[0])
    calls: list = []
    original = cv2.meanShift

    def spy(image, window, criteria):
        out = original(image, window, criteria)
        calls.append((window, out[1]))
        return out

    monkeypatch.setattr(cv2, "meanShift", spy)
    median_not_mean = 0
    for i in range(1, 30):
        calls.clear()
        det = trk.step(*scene.frames[i]).detail
        assert len(calls) == 5  # N = 5 features, one mean shift each
        rows, cols = trk._search_slices(det.predicted_xy)  # the region's offset in the frame (stride 1 here)
        ((sx, sy, ww, wh),) = {start for start, _ in calls}  # one common start window...
        # ...centred on the prediction (to the half pixel a whole-pixel window allows).
        assert abs(cols.start + sx + ww / 2 - det.predicted_xy[0]) <= 0.5
        assert abs(rows.start + sy + wh / 2 - det.predicted_xy[1]) <= 0.5
        xs = [cols.start + x + w / 2 for _, (x, _, w, _) in calls]
        ys = [rows.start + y + h / 2 for _, (_, y, _, h) in calls]
        assert det.position_xy == (statistics.median(xs), statistics.median(ys)), f"frame {i}"
        median_not_mean += (statistics.fmean(xs), statistics.fmean(ys)) != det.position_xy
    assert median_not_mean >= 5  # the features disagree often enough that median ≠ mean is exercised


def test_invalid_pixels_never_vote(monkeypatch):
    """Pixels with no depth reading count in no histogram and weigh 0 in every weight image: changing
    their colour changes nothing."""
    scene = make_scene(n=20, hole_fraction=0.2)
    rng = np.random.default_rng(11)
    repainted = []
    for colour, depth in scene.frames:
        c = colour.copy()
        holes = depth == 0.0
        c[holes] = rng.integers(0, 256, (int(holes.sum()), 3), dtype=np.uint8)
        repainted.append((c, depth))
    a = list(run_sequence(VRVTracker(VRVParams()), scene.frames, scene.gt[0]))
    b = list(run_sequence(VRVTracker(VRVParams()), repainted, scene.gt[0]))
    for ra, rb in zip(a, b, strict=True):
        assert ra.box_xywh == rb.box_xywh and ra.score == rb.score
        assert ra.detail.features == rb.detail.features and ra.detail.variance_ratios == rb.detail.variance_ratios
    # The reported depth histogram counts the box's readings only (20 % holes would fill its far bin).
    near, far = DepthEnhanceParams().working_range(scene.frames[0][1], scene.gt[0])
    for r, (_, depth) in zip(a, scene.frames, strict=True):
        rows, cols = box_slices(r.box_xywh, depth.shape[1], depth.shape[0])
        grey, valid = quantise_depth(depth[rows, cols], near, far)
        expected = np.histogram(grey[valid], bins=32, range=(0, 256))[0] / valid.sum()
        np.testing.assert_allclose(r.detail.depth_hist, expected, atol=1e-6)
    # Directly: every candidate's weight image is 0 wherever the region has no reading. A target behind
    # its background takes the darkest grey, the bin where "no reading" (grey 0) would fall if it voted.
    for object_depth_m in (1.5, 3.5):
        scene = make_scene(n=2, hole_fraction=0.2, object_depth_m=object_depth_m)
        trk = VRVTracker(VRVParams(n_selected=60))  # all 60: the depth-only and the mixed features
        trk.init(*scene.frames[0], scene.gt[0])
        region = trk._region(*scene.frames[1], scene.gt[1].centre, None)
        assert (region.mask == 0).sum() > 100
        images = trk._weights.images(region)
        assert all(not image[region.mask == 0].any() for image in images), object_depth_m
        assert all(image[region.mask > 0].any() for image in images)  # each one does weigh valid pixels


@pytest.mark.parametrize("saturation", [1.0, 20.0])
def test_weight_images_are_the_back_projected_log_likelihood(monkeypatch, saturation):
    """Weight of a pixel = 255·min(max(L(bin), 0), L_sat)/L_sat of its bin; L_sat ≥ log(1/δ) (here 20
    nat, capped at log(1/δ)) is Collins' weight ∝ L. No reading weighs 0."""
    scene = make_scene(n=2)
    ranked: list = []
    _spy(monkeypatch, "rank_features", ranked)
    params = VRVParams(features=FeatureSet.DEPTH, weight_saturation=saturation)
    trk = VRVTracker(params)
    trk.init(*scene.frames[0], scene.gt[0])
    ((args, _),) = ranked
    model, background = args[0], args[1]
    sat = min(saturation, np.log(1.0 / params.delta))
    region = trk._region(*scene.frames[1], scene.gt[1].centre, None)
    for feature, image in zip(trk._weights.selected, trk._weights.images(region), strict=True):
        ll = log_likelihood(model[feature], background[feature], params.delta)
        per_grey = np.rint(255.0 * np.clip(ll, 0.0, sat) / sat)[trk.bank.depth_luts[feature]]
        per_grey[0] = 0
        np.testing.assert_array_equal(image, per_grey[region.grey], err_msg=trk.candidates[feature].name)
        assert image.max() > 0


def test_working_range_is_fixed_or_taken_from_the_first_frame():
    """auto_range: the first box's median depth ± margin_m, kept for the sequence; otherwise near_m..far_m."""
    scene = make_scene(n=4, object_depth_m=1.5)
    trk = VRVTracker(VRVParams(enhance=DepthEnhanceParams(auto_range=True, margin_m=0.6)))
    trk.init(*scene.frames[0], scene.gt[0])
    near, far = trk.working_range_m
    assert near == pytest.approx(0.9, abs=0.01) and far == pytest.approx(2.1, abs=0.01)
    trk.step(*scene.frames[1])
    assert trk.working_range_m == (near, far)  # fixed at init
    fixed = VRVTracker(VRVParams(enhance=DepthEnhanceParams(auto_range=False, near_m=1.0, far_m=3.5)))
    fixed.init(*scene.frames[0], scene.gt[0])
    assert fixed.working_range_m == (1.0, 3.5)
    # No reading in the first box: the fixed range is the fallback.
    colour, depth = scene.frames[0]
    blind = VRVTracker(VRVParams(enhance=DepthEnhanceParams(auto_range=True, near_m=0.5, far_m=4.5)))
    blind.init(colour, np.zeros_like(depth), scene.gt[0])
    assert blind.working_range_m == (0.5, 4.5)


# -------------------------------------------------------------------------------------- tracking
@pytest.mark.parametrize(
    "velocity, preset",
    [((2.5, 1.5), "default"), ((-1.0, 3.0), "default"), ((4.0, 0.0), "depth-only")],
)
def test_follows_constant_velocity_target(velocity, preset):
    box0 = (140.0, 20.0, 30.0, 36.0) if velocity[0] < 0 else (20.0, 30.0, 30.0, 36.0)
    scene = make_scene(n=30, velocity=velocity, box0=box0)
    records = track(scene, registry.get("vrv").preset(preset))
    err = centre_errors(records, scene.gt)
    assert err.max() < 4.0, err.round(1)
    assert not any(r.detail.no_measurement for r in records)
    assert records[-1].detail.target_depth_m == pytest.approx(1.5, abs=0.05)
    assert records[-1].detail.valid_fraction == pytest.approx(0.95, abs=0.05)


@pytest.mark.parametrize(
    "enhance",
    [
        DepthEnhanceParams(equalise_region=EqualiseRegion.FRAME),
        DepthEnhanceParams(freeze_lut=True),
        DepthEnhanceParams(levels=4096),
    ],
    ids=["frame", "frozen", "4096-levels"],
)
def test_follows_with_other_enhancement_settings(enhance):
    scene = make_scene(n=25)
    assert centre_errors(track(scene, VRVParams(enhance=enhance)), scene.gt).max() < 4.0


def test_large_region_is_sampled_sparsely_and_still_tracks():
    """A region above max_region_px is processed every s-th pixel; positions map back to the frame."""
    scene = make_scene(n=25, box0=(30.0, 30.0, 40.0, 48.0), velocity=(2.0, 1.5))
    params = VRVParams(max_region_px=3000)  # 100×120 region → stride 2
    trk = VRVTracker(params)
    trk.init(*scene.frames[0], scene.gt[0])
    assert trk._region(*scene.frames[0], scene.gt[0].centre, None).stride == 2
    err = centre_errors(list(run_sequence(VRVTracker(params), scene.frames, scene.gt[0])), scene.gt)
    assert err.max() < 7.0, err.round(1)  # mean shift moves whole region pixels: 2 px here


def test_paper_kinect_preset_in_its_working_range():
    """The paper's setting: fixed 1.0–1.5 m range, whole-frame equalisation, depth-only features."""
    scene = make_scene(n=25, object_depth_m=1.1, background_depth_m=1.3)  # background slants to 1.7 m
    records = track(scene, registry.get("vrv").preset("paper-kinect"))
    assert centre_errors(records, scene.gt).max() < 4.0
    assert all(f.startswith("D") and "+" not in f and "-" not in f for f in records[-1].detail.features)


def test_static_camera_static_target_stays_put():
    scene = make_scene(n=15, velocity=(0.0, 0.0))
    err = centre_errors(track(scene), scene.gt)
    assert err.max() < 3.0  # mean shift moves whole pixels; holes make the weights slightly asymmetric


def test_all_invalid_depth_is_no_measurement_then_recovers():
    scene = make_scene(n=30, velocity=(2.0, 1.0))
    frames = list(scene.frames)
    for i in range(12, 15):
        frames[i] = (frames[i][0], np.zeros_like(frames[i][1]))
    records = list(run_sequence(VRVTracker(VRVParams()), frames, scene.gt[0]))
    for r in records[12:15]:
        det: VRVDetail = r.detail
        assert det.no_measurement and det.position_xy is None
        assert r.box_xywh.centre == pytest.approx(det.predicted_xy)
        assert det.target_depth_m is None and det.valid_fraction == 0.0
        assert not det.depth_hist.any()
    # The constant-velocity prediction carried the box through the gap, so tracking resumes.
    err = centre_errors(records, scene.gt)
    assert err[12:15].max() < 6.0 and err[16:].max() < 4.0


def test_first_frame_without_depth_defers_the_model():
    scene = make_scene(n=20, velocity=(0.0, 0.0))
    frames = list(scene.frames)
    frames[0] = (frames[0][0], np.zeros_like(frames[0][1]))
    records = list(run_sequence(VRVTracker(VRVParams()), frames, scene.gt[0]))
    assert records[0].detail.features == () and records[0].detail.target_depth_m is None
    assert records[1].detail.reranked and len(records[1].detail.features) == 5  # learned on the next frame
    assert not any(r.detail.no_measurement for r in records[2:])
    assert centre_errors(records, scene.gt).max() < 3.0


@pytest.mark.parametrize("features", [FeatureSet.DEPTH, FeatureSet.RGBD])
def test_frozen_equalisation_is_learned_on_the_first_frame_with_depth(features):
    # A frozen LUT learned from a depthless first frame would map every later reading to grey 0.
    scene = make_scene(n=20, velocity=(0.0, 0.0))
    frames = list(scene.frames)
    frames[0] = (frames[0][0], np.zeros_like(frames[0][1]))
    p = VRVParams(features=features, enhance=DepthEnhanceParams(freeze_lut=True))
    records = list(run_sequence(VRVTracker(p), frames, scene.gt[0]))
    assert records[1].detail.reranked  # the model (and the LUT) from frame 1, measured from frame 2 on
    assert not any(r.detail.no_measurement for r in records[2:])
    assert centre_errors(records, scene.gt).max() < 3.0


def test_reset_recentres_and_follows_the_new_target():
    second = (150.0, 110.0, 30.0, 36.0, -2.0, -1.0)
    scene = make_scene(n=30, second=second, velocity=(2.0, 1.0), box0=(15.0, 20.0, 30.0, 36.0))
    trk = VRVTracker(VRVParams(rerank_every=1000))  # no periodic re-ranking: only the reset's
    trk.init(*scene.frames[0], scene.gt[0])
    for c, d in scene.frames[1:10]:
        assert not trk.step(c, d).detail.reranked
    b_centre = (second[0] + second[4] * 9 + 15.0, second[1] + second[5] * 9 + 18.0)
    trk.reset(b_centre)
    res = trk.step(*scene.frames[10])
    assert res.detail.predicted_xy == pytest.approx(b_centre)  # zero velocity after reset
    assert res.detail.reranked and not res.detail.no_measurement  # the new target's model, at once
    for i in range(11, 30):
        res = trk.step(*scene.frames[i])
    b_now = (second[0] + second[4] * 29 + 15.0, second[1] + second[5] * 29 + 18.0)
    assert np.hypot(res.box_xywh.centre[0] - b_now[0], res.box_xywh.centre[1] - b_now[1]) < 4.0


def test_resize_changes_box_keeps_centre():
    scene = make_scene(n=6)
    trk = VRVTracker(VRVParams())
    trk.init(*scene.frames[0], scene.gt[0])
    trk.step(*scene.frames[1])
    trk.resize(20.0, 24.0)
    res = trk.step(*scene.frames[2])
    assert (res.box_xywh.w, res.box_xywh.h) == (20.0, 24.0)
    # A window smaller than a uniform target has no preferred spot inside it: it must stay on it.
    b, g = res.box_xywh, scene.gt[2]
    assert g.x - 2 <= b.x and b.x + b.w <= g.x + g.w + 2 and g.y - 2 <= b.y and b.y + b.h <= g.y + g.h + 2
    with pytest.raises(ValueError, match="vrv resize"):
        trk.resize(0.0, 10.0)


def test_depth_histogram_is_stable_then_jumps_under_occlusion():
    scene = make_scene(n=12, velocity=(1.0, 0.0))
    frames = list(scene.frames)
    colour, depth = frames[11]
    occluded = depth.copy()
    g = scene.gt[11]
    occluded[int(g.y) : int(g.y + g.h), int(g.x) : int(g.x + g.w)] = 0.8  # a hand in front
    frames[11] = (colour, occluded)
    records = list(run_sequence(VRVTracker(VRVParams()), frames, scene.gt[0]))
    hists = [r.detail.depth_hist for r in records]
    assert all(h.dtype == np.float32 and h.sum() == pytest.approx(1.0) for h in hists)
    steady = [cv2.compareHist(a, b, cv2.HISTCMP_BHATTACHARYYA) for a, b in zip(hists[1:10], hists[2:11])]
    jump = cv2.compareHist(hists[10], hists[11], cv2.HISTCMP_BHATTACHARYYA)
    # depth_hist is taken before equalisation, so a steady target keeps its histogram; the occluder's jumps.
    assert max(steady) < 0.15 and jump > 0.5
    assert records[11].detail.target_depth_m == pytest.approx(0.8, abs=0.05)


def test_inputs_untouched_and_deterministic():
    scene = make_scene(n=8)
    for c, d in scene.frames:
        c.flags.writeable = False
        d.flags.writeable = False
    a = [r.box_xywh for r in track(scene)]
    b = [r.box_xywh for r in track(scene)]
    assert a == b


# ----------------------------------------------------------------------------- params and errors
def test_registered_with_presets():
    spec = registry.get("vrv")
    assert spec.uses_depth and not spec.randomised
    for name in ["default", *spec.presets]:
        assert isinstance(registry.create("vrv", spec.preset(name)), VRVTracker)
    params = spec.params_from_dict({"n_selected": 3, "enhance": {"margin_m": 0.5}})
    assert params.n_selected == 3 and params.enhance.margin_m == 0.5


@pytest.mark.parametrize(
    "change, match",
    [
        ({"features": FeatureSet.DEPTH, "n_selected": 9}, "n_selected"),
        ({"search_factor": 1.2}, "search_factor"),
        ({"delta": 0.0}, "delta"),
        ({"bins": 2}, "bins"),
    ],
)
def test_bad_params_raise(change, match):
    with pytest.raises(ValueError, match=match):
        replace(VRVParams(), **change)


def test_bad_frames_raise():
    scene = make_scene(n=2)
    colour, depth = scene.frames[0]
    trk = VRVTracker(VRVParams())
    with pytest.raises(RuntimeError, match="before init"):
        trk.step(colour, depth)
    with pytest.raises(ValueError, match="needs a depth image"):
        trk.init(colour, None, scene.gt[0])
    with pytest.raises(ValueError, match="colour_bgr"):
        trk.init(colour[:, :-1], depth, scene.gt[0])
    with pytest.raises(ValueError, match="overlap"):
        trk.init(colour, depth, BoxXYWH(500.0, 10.0, 20.0, 20.0))
    trk.init(colour, depth, scene.gt[0])
    with pytest.raises(ValueError, match="changed size"):
        trk.step(colour[:-1], depth[:-1])
    with pytest.raises(ValueError, match="finite"):
        trk.reset((float("nan"), 3.0))


def test_long_gap_keeps_the_box_centre_in_the_image():
    """With no depth for many frames the constant-velocity prediction would leave the image; it is held at the border."""
    scene = make_scene(n=12, velocity=(4.0, 0.0), box0=(130.0, 60.0, 30.0, 36.0))
    trk = VRVTracker(VRVParams())
    trk.init(*scene.frames[0], scene.gt[0])
    for c, d in scene.frames[1:12]:
        trk.step(c, d)
    colour, depth = scene.frames[-1]
    empty = np.zeros_like(depth)
    for _ in range(40):
        res = trk.step(colour, empty)
        cx, cy = res.box_xywh.centre
        assert res.detail.no_measurement
        assert 0.0 <= cx <= depth.shape[1] - 1 and 0.0 <= cy <= depth.shape[0] - 1
    assert cx == depth.shape[1] - 1  # it ran into the right border and stopped there


def test_a_bounded_re_ranking_reads_a_sparse_grid_and_still_follows_the_target():
    # max_rank_px far below this box's ring area forces a coarser ranking grid than rank_stride_px.
    scene = make_scene(n=30, velocity=(2.5, 1.5), box0=(20.0, 30.0, 30.0, 36.0))
    sparse = track(scene, VRVParams(max_rank_px=300))
    err = centre_errors(sparse, scene.gt)
    assert err.max() < 4.0, err.round(1)
    dense = VRVTracker(VRVParams(max_rank_px=0)).init(*scene.frames[0], scene.gt[0]).detail
    assert sparse[0].detail.features[0] == dense.features[0]  # the same best feature from a 16× sparser grid


@pytest.mark.slow
def test_a_caller_that_skips_the_depth_histogram_gets_every_other_detail_unchanged():
    from sessions.synthetic import make_scenario

    seq = make_scenario("glove1", seed=0, frames=40)
    _, box = seq.first_box()
    full, lean = registry.create("vrv"), registry.create("vrv")
    lean.report_depth_hist = False
    frames = list(seq)
    a = list(run_sequence(full, ((f.colour_bgr, f.depth_m) for f in frames), box))
    b = list(run_sequence(lean, ((f.colour_bgr, f.depth_m) for f in frames), box))
    for ra, rb in zip(a, b, strict=True):
        assert rb.detail.depth_hist.size == 0 and ra.detail.depth_hist.size == 32
        assert replace(rb.detail, depth_hist=ra.detail.depth_hist) == ra.detail
