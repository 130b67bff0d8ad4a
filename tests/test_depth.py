"""Depth enhancement: invalid pixels preserved and never voting, flat equalised histogram, monotone."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.depth import (
    DepthEnhanceParams,
    auto_range,
    box_slices,
    enhance_depth,
    equalise_valid,
    quantise_depth,
)
from tracker.types import BoxXYWH


def _kinect_like(seed: int = 0, shape: tuple[int, int] = (120, 160), hole_fraction: float = 0.2) -> np.ndarray:
    """Depths bunched near the far end of a 1.0–1.5 m range (the paper's 'mostly dark' case) plus holes."""
    rng = np.random.default_rng(seed)
    depth = (1.5 - rng.gamma(2.0, 0.04, size=shape)).clip(1.0, 1.5).astype(np.float32)
    depth[rng.random(shape) < hole_fraction] = 0.0
    return depth


def test_invalid_pixels_stay_invalid_and_zero():
    depth = _kinect_like()
    grey, valid = enhance_depth(depth, 1.0, 1.5)
    assert grey.dtype == np.uint8 and valid.dtype == np.bool_ and grey.shape == depth.shape
    np.testing.assert_array_equal(valid, depth > 0)
    assert np.all(grey[~valid] == 0)
    # Valid pixels never take the "no reading" value, even the farthest ones.
    assert grey[valid].min() >= 1


def test_invalid_pixels_do_not_vote():
    """Adding holes must not change the grey of the pixels that keep their reading."""
    rng = np.random.default_rng(1)
    depth = _kinect_like(seed=1, hole_fraction=0.0)
    holes = depth.copy()
    holes[rng.random(depth.shape) < 0.6] = 0.0
    full, _ = enhance_depth(depth, 1.0, 1.5)
    holed, valid = enhance_depth(holes, 1.0, 1.5)
    # Equalisation is a rank transform: subsampling valid pixels uniformly changes ranks only by
    # sampling noise, whereas holes voting would push every valid grey up by ~0.6·254.
    diff = holed[valid].astype(int) - full[valid].astype(int)
    assert np.abs(diff).mean() < 3.0
    # And the exact statement: the LUT depends only on the valid pixels' histogram.
    only_valid = np.where(valid, depth, 0.0).astype(np.float32)
    again, _ = enhance_depth(only_valid, 1.0, 1.5)
    np.testing.assert_array_equal(again, holed)


def test_equalised_histogram_is_flat():
    depth = _kinect_like(seed=3, shape=(240, 320))
    raw, valid = quantise_depth(depth, 1.0, 1.5)
    grey, _ = enhance_depth(depth, 1.0, 1.5)
    coarse = np.histogram(grey[valid], bins=8, range=(1, 256))[0] / valid.sum()
    raw_coarse = np.histogram(raw[valid], bins=8, range=(0, 256))[0] / valid.sum()
    assert raw_coarse[:2].sum() > 0.7  # the input is far from flat (most pixels in two eighths)...
    np.testing.assert_allclose(coarse, 1 / 8, atol=0.03)  # ...the output is flat


def test_monotone_nearer_is_brighter():
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.3, 5.0, size=(100, 100)).astype(np.float32)  # includes out-of-range readings
    depth[rng.random(depth.shape) < 0.1] = 0.0
    grey, valid = enhance_depth(depth, 1.0, 4.0)
    d, g = depth[valid], grey[valid].astype(int)
    order = np.argsort(d, kind="stable")
    assert np.all(np.diff(g[order]) <= 0)  # non-increasing in depth
    assert g[d < 1.0].min() == g.max() and g[d > 4.0].max() == g.min()  # saturated ends
    assert g.max() == 255 and g.min() == 1


def test_quantise_maps_range_ends_and_inverts():
    depth = np.array([[1.0, 1.25, 1.5, 0.0, 0.8, 2.0]], np.float32)
    grey, valid = quantise_depth(depth, 1.0, 1.5)
    assert grey.tolist() == [[255, 128, 0, 0, 255, 0]]
    assert valid.tolist() == [[True, True, True, False, True, True]]


def test_all_invalid_and_constant_inputs_are_defined():
    grey, valid = enhance_depth(np.zeros((10, 12), np.float32), 0.5, 4.5)
    assert not valid.any() and not grey.any()
    const = np.full((10, 12), 2.0, np.float32)
    grey, valid = enhance_depth(const, 1.0, 3.0)
    assert valid.all() and np.unique(grey).size == 1 and grey[0, 0] == 128


def test_input_is_not_modified():
    depth = _kinect_like(seed=5)
    before = depth.copy()
    depth.flags.writeable = False
    enhance_depth(depth, 1.0, 1.5)
    np.testing.assert_array_equal(depth, before)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((4, 4), np.uint16), "float32 depth"),
        (np.zeros((4, 4, 3), np.float32), "float32 depth"),
    ],
)
def test_bad_depth_raises(bad, match):
    with pytest.raises(ValueError, match=match):
        enhance_depth(bad, 0.5, 4.5)


def test_bad_range_raises():
    with pytest.raises(ValueError, match="near_m < far_m"):
        enhance_depth(np.ones((4, 4), np.float32), 2.0, 1.0)
    with pytest.raises(ValueError, match="far_m"):
        DepthEnhanceParams(near_m=2.0, far_m=1.0)


def test_auto_range_from_box_median_and_fallback():
    depth = np.full((50, 60), 3.0, np.float32)
    depth[10:30, 20:40] = 1.2
    depth[10:12, 20:40] = 0.0  # holes inside the box do not pull the median
    params = DepthEnhanceParams(margin_m=0.4)
    near, far = auto_range(depth, BoxXYWH(20, 10, 20, 20), params)
    assert near == pytest.approx(0.8) and far == pytest.approx(1.6)
    assert auto_range(np.zeros_like(depth), BoxXYWH(20, 10, 20, 20), params) == (params.near_m, params.far_m)
    fixed = DepthEnhanceParams(auto_range=False, near_m=0.7, far_m=2.0)
    assert fixed.working_range(depth, BoxXYWH(20, 10, 20, 20)) == (0.7, 2.0)
    # near is floored at 0 m
    assert auto_range(np.full((5, 5), 0.3, np.float32), BoxXYWH(0, 0, 5, 5), params)[0] == 0.0


def test_box_slices_cover_exact_pixels_and_clip():
    rows, cols = box_slices(BoxXYWH(2, 3, 4, 5), 10, 10)
    assert (rows, cols) == (slice(3, 8), slice(2, 6))
    rows, cols = box_slices(BoxXYWH(-5, 8, 20, 20), 10, 10)
    assert (rows, cols) == (slice(8, 10), slice(0, 10))
    rows, cols = box_slices(BoxXYWH(50, 50, 4, 4), 10, 10)
    assert rows.stop - rows.start == 0 and cols.stop - cols.start == 0


def test_finer_levels_undo_posterisation_of_a_shallow_target():
    """A 3 cm deep target over a 2 m range covers ~4 of 256 levels; at 4096 levels it keeps its gradient."""
    depth = np.full((60, 80), 3.5, np.float32)
    depth[10:50, 20:60] = np.linspace(1.50, 1.53, 40, dtype=np.float32)[None, :]  # a slightly tilted board
    coarse, _ = enhance_depth(depth, 0.5, 2.5, levels=256)
    fine, valid = enhance_depth(depth, 0.5, 2.5, levels=4096)
    board = (slice(10, 50), slice(20, 60))
    assert np.unique(coarse[board]).size <= 5
    assert np.unique(fine[board]).size >= 30
    # Still the same enhancement: monotone (nearer never darker), invalid-free here, valid in 1..255.
    order = np.argsort(depth[valid], kind="stable")
    assert np.all(np.diff(fine[valid][order].astype(int)) <= 0) and fine[valid].min() >= 1
    with pytest.raises(ValueError, match="levels"):
        enhance_depth(depth, 0.5, 2.5, levels=1)


def test_grid_step_reads_at_most_the_bound():
    from tracker.depth import grid_step

    assert grid_step(0, 100) == grid_step(100, 100) == grid_step(10**6, 0) == 1
    for n_px, max_px in [(101, 100), (40001, 10000), (104720, 40000), (307200, 40000)]:
        k = grid_step(n_px, max_px)
        assert k > 1 and n_px / k**2 <= max_px < n_px / (k - 1) ** 2


def test_within_gate_is_the_float32_gate_test_pixel_for_pixel_at_its_edges():
    from tracker.depth import gate_bounds, within_gate

    rng = np.random.default_rng(3)
    for z, gate in ((1.0, 0.3), (1.2345678, 0.3), (0.87654321, 0.25), (2.5, 0.05), (0.1, 0.3)):
        lo, hi = gate_bounds(z, gate)
        edges = np.concatenate([np.float32(b) + np.arange(-6, 7) * np.spacing(np.float32(b)) for b in (lo, hi)])
        depth = np.concatenate([edges, rng.uniform(0.0, 4.0, 500), [0.0]]).astype(np.float32).reshape(1, -1)
        want = (np.abs(depth - np.float32(z)) < gate).astype(np.uint8)
        np.testing.assert_array_equal(within_gate(depth, z, gate), want)
        assert want[0, :13].any() and not want[0, :13].all()  # the lower edge is inside the tested values


def test_within_gate_with_a_nearer_bound_is_the_asymmetric_float32_test_pixel_for_pixel():
    from tracker.depth import gate_bounds, within_gate

    rng = np.random.default_rng(4)
    for z, gate, near in ((1.0, 0.3, 0.1), (1.2345678, 0.3, 0.07), (2.5, 0.25, 0.2), (0.1, 0.3, 0.3)):
        lo, hi = gate_bounds(z, near)[0], gate_bounds(z, gate)[1]
        edges = np.concatenate([np.float32(b) + np.arange(-6, 7) * np.spacing(np.float32(b)) for b in (lo, hi)])
        depth = np.concatenate([edges, rng.uniform(0.0, 4.0, 500), [0.0]]).astype(np.float32).reshape(1, -1)
        behind = depth - np.float32(z)
        want = ((behind < gate) & (-behind < near)).astype(np.uint8)
        np.testing.assert_array_equal(within_gate(depth, z, gate, near), want)
        assert want[0, :13].any() and not want[0, :13].all()  # the nearer edge is inside the tested values
