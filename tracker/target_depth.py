"""The target's depth in a box: the measures ``tracker.rgbd`` takes on the raw depth image.

* :func:`target_depth_hist` — s_hist's histogram: the box's readings on a metric grid centred on the
  smoothed target depth. Raw metres, not VR-V's equalised grey: equalisation is recomputed over a
  moving search region, so the same surface lands in different grey bins from frame to frame.
  Centred on the smoothed depth, so a target moving in depth keeps its histogram.
* :func:`profile` — the recovery test's measure: the histogram on a grid centred on the box's own
  target-depth surface, so a target back a few centimetres nearer keeps its profile.
* :func:`fill` — the fraction of a box's readings at the target's depth.
* :func:`densest_boxes` — where in the frame the most readings at the target's depth are: neither
  tracker looks where an occluder uncovers the target, the target's depth does.

Large boxes are read on a regular grid (``max_box_readings``), so the cost is bounded.
Measurements behind these choices: docs/experiments.md.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tracker.depth import box_slices, grid_step, within_gate
from tracker.feedback import FeedbackParams
from tracker.stats import median
from tracker.types import BoxXYWH


def n_bins(params: FeedbackParams) -> int:
    """Bins of the target depth histogram: ``hist_margin_m`` either side at ``hist_bin_m``."""
    return max(2, int(math.ceil(2.0 * params.hist_margin_m / params.hist_bin_m)))


def box_readings(depth_m: np.ndarray, box: BoxXYWH, max_readings: int = 0) -> np.ndarray:
    """The valid depth readings (m, > 0) inside ``box``, flattened; with ``max_readings`` > 0 a box
    of more pixels is read on the grid of every k-th row and column that keeps it under that."""
    rows, cols = box_slices(box, depth_m.shape[1], depth_m.shape[0])
    sub = depth_m[rows, cols]
    k = grid_step(sub.size, max_readings)
    if k > 1:
        sub = sub[k // 2 :: k, k // 2 :: k]  # grid centred in its cells, not pinned to the box's top-left edge
    return sub[sub > 0.0]


def hist_of(readings: np.ndarray, lo_m: float, bins: int, bin_m: float) -> np.ndarray | None:
    """Normalised float32 histogram of ``readings`` on the grid lo_m + k·bin_m (off-grid readings go
    to its end bins); None without readings."""
    if readings.size == 0:
        return None
    # Clamped before truncation (the same bins as truncating, then clipping the index): float32 ufuncs
    # with out= skip np.clip's wrapper and the int64 temporaries, 1.7 % of a tracked frame.
    q = (readings - lo_m) / bin_m
    np.maximum(q, 0.0, out=q)
    np.minimum(q, bins - 1, out=q)
    hist = np.bincount(q.astype(np.intp), minlength=bins).astype(np.float32)
    return hist / np.float32(readings.size)


def target_depth_hist(
    depth_m: np.ndarray, box: BoxXYWH, lo_m: float, bins: int, bin_m: float, max_readings: int = 0,
) -> np.ndarray | None:
    """Normalised float32 histogram of the depth readings in ``box`` on the grid lo_m + k·bin_m.
    Readings off the grid go to its end bins. None when the box has no reading."""
    return hist_of(box_readings(depth_m, box, max_readings), lo_m, bins, bin_m)


def s_hist_hist(depth_m: np.ndarray, box: BoxXYWH, z: float | None, params: FeedbackParams) -> np.ndarray | None:
    """s_hist's histogram of ``box``: the grid centred on the smoothed target depth ``z`` (0 without one)."""
    lo = (z if z is not None else 0.0) - params.hist_margin_m
    return target_depth_hist(depth_m, box, lo, n_bins(params), params.hist_bin_m, params.max_box_readings)


def at_target_depth(values: np.ndarray, z: float, params: FeedbackParams) -> np.ndarray:
    """Mask of the readings at the target depth ``z``: less than ``near_gate_m`` in front of it and less than
    ``depth_gate_m`` behind it."""
    if params.near_gate_m >= params.depth_gate_m:
        return np.abs(values - np.float32(z)) < params.depth_gate_m
    behind = values - np.float32(z)
    return (behind < params.depth_gate_m) & (-behind < params.near_gate_m)


def near_target(depth: float, z: float, params: FeedbackParams) -> bool:
    """One depth at the target depth ``z`` (as :func:`at_target_depth`)."""
    return -params.near_gate_m < depth - z < params.depth_gate_m


def nearer_than_target(depth: float | None, z: float | None, params: FeedbackParams) -> bool:
    """``depth`` is ``near_gate_m`` or more in front of the target depth ``z`` (an occluder's)."""
    return depth is not None and z is not None and depth <= z - params.near_gate_m


def farther_than_target(depth: float | None, z: float | None, params: FeedbackParams) -> bool:
    """``depth`` is ``depth_gate_m`` or more behind the target depth ``z`` (the background's)."""
    return depth is not None and z is not None and z <= depth - params.depth_gate_m


def profile(depth_m: np.ndarray, box: BoxXYWH, z: float | None, params: FeedbackParams) -> np.ndarray | None:
    """The box's depth histogram on a grid centred on its own target-depth surface (the median of its
    readings at the target depth ``z``). None without a target depth, or when
    fewer than ``recover_fill_min`` of the box's readings are near it: a box that is mostly occluder
    or background is no evidence of the target."""
    if z is None:
        return None
    readings = box_readings(depth_m, box, params.max_box_readings)
    near = readings[at_target_depth(readings, z, params)]
    if near.size == 0 or near.size < params.recover_fill_min * readings.size:
        return None
    surface = median(near)
    bins = n_bins(params)
    # The surface's depth at the middle of a bin, not on an edge, where noise would split it in two.
    lo = surface - params.hist_bin_m * (bins // 2 + 0.5)
    return hist_of(readings, lo, bins, params.hist_bin_m)


def _strip_median(depth_m: np.ndarray, x0: int, y0: int, x1: int, y1: int, max_readings: int) -> float | None:
    """Median of the readings in the pixel rectangle [x0, x1) × [y0, y1), clipped to the image; None when the
    clipped rectangle holds fewer readings than half its unclipped area (mostly outside the image or holes)."""
    h, w = depth_m.shape
    area = max(x1 - x0, 0) * max(y1 - y0, 0)
    sub = depth_m[max(y0, 0) : min(max(y1, 0), h), max(x0, 0) : min(max(x1, 0), w)]
    k = grid_step(sub.size, max_readings)
    if k > 1:
        sub = sub[k // 2 :: k, k // 2 :: k]
        area //= k * k
    readings = sub[sub > 0.0]
    if area == 0 or 2 * readings.size < area:
        return None
    return median(readings)


def surround_contrast(
    depth_m: np.ndarray, box: BoxXYWH, z: float | None, params: FeedbackParams,
) -> float | None:
    """How far the box's target-depth surface stands in front of its surround, m: for each image axis, the mean
    of the median depths of the two strips beside the box (``surround_width`` × its side wide) minus the surface's
    depth (the median of the box's readings at the target depth ``z``); the larger of the two axes.

    A plane seen at any slant is linear in depth across a box, so the two strips' mean is its depth at the box
    and the contrast is about 0 (a sloped floor, a table top); an object standing out of its surround — a dome on
    a table, a board in front of a wall — gives its height above it. The larger axis: an occluder or a neighbour
    on one side of the box lowers one axis, not both. None without a surface at ``z`` or without a pair of
    strips inside the image."""
    if z is None:
        return None
    readings = box_readings(depth_m, box, params.max_box_readings)
    near = readings[at_target_depth(readings, z, params)]
    if near.size == 0:
        return None
    surface = median(near)
    rows, cols = box_slices(box, depth_m.shape[1], depth_m.shape[0])
    bx0, bx1, by0, by1 = cols.start, cols.stop, rows.start, rows.stop
    mx = max(1, int(round(params.surround_width * (bx1 - bx0))))
    my = max(1, int(round(params.surround_width * (by1 - by0))))
    m = params.max_box_readings
    pairs = (
        (_strip_median(depth_m, bx0 - mx, by0, bx0, by1, m), _strip_median(depth_m, bx1, by0, bx1 + mx, by1, m)),
        (_strip_median(depth_m, bx0, by0 - my, bx1, by0, m), _strip_median(depth_m, bx0, by1, bx1, by1 + my, m)),
    )
    axes = [(a + b) / 2.0 - surface for a, b in pairs if a is not None and b is not None]
    return max(axes) if axes else None


def fill(depth_m: np.ndarray, box: BoxXYWH, z: float | None, params: FeedbackParams) -> float:
    """The fraction of the box's readings within ``depth_gate_m`` of ``z`` (0 without one)."""
    if z is None:
        return 0.0
    readings = box_readings(depth_m, box, params.max_box_readings)
    return float(np.count_nonzero(at_target_depth(readings, z, params))) / readings.size if readings.size else 0.0


def densest_boxes(
    depth_m: np.ndarray, z: float | None, box_wh: tuple[float, float], params: FeedbackParams,
) -> list[tuple[float, float]]:
    """Centres of the ``recover_depth_peaks`` boxes of size ``box_wh`` (not overlapping each other's
    centres) holding the most readings within ``depth_gate_m`` of ``z`` over the whole frame,
    densest first; empty without a target depth or any such reading. More than one: the hand holding
    the target sits at its depth too, and is the densest box while the target is half hidden."""
    if z is None:
        return []
    if depth_m.dtype == np.float32:  # the same pixels as at_target_depth, in one pass (tracker.depth.within_gate)
        mask = within_gate(depth_m, z, params.depth_gate_m, params.near_gate_m)
    else:
        mask = at_target_depth(depth_m, z, params).astype(np.uint8)
    w, h = (max(1, int(round(v))) for v in box_wh)
    # Counts of a 0/1 mask are exact integers whichever type holds it, so the peaks are the same; uint16
    # holds any box of up to 65535 px and halves the filter's time on a frame (0.44 vs 0.83 ms).
    depth_type = cv2.CV_16U if w * h <= np.iinfo(np.uint16).max else cv2.CV_32F
    counts = cv2.boxFilter(mask, depth_type, (w, h), normalize=False, borderType=cv2.BORDER_CONSTANT)
    peaks: list[tuple[float, float]] = []
    for _ in range(params.recover_depth_peaks):
        _, top, _, (cx, cy) = cv2.minMaxLoc(counts)
        if top <= 0.0:
            break
        peaks.append((float(cx), float(cy)))
        # Suppress centres within one box of this peak: the next peak is another surface.
        counts[max(cy - h, 0) : cy + h + 1, max(cx - w, 0) : cx + w + 1] = 0.0
    return peaks


def bhattacharyya(a: np.ndarray, b: np.ndarray) -> float:
    """The Bhattacharyya distance of two histograms (0 = identical, 1 = disjoint), as s_hist uses it."""
    return float(cv2.compareHist(a, b, cv2.HISTCMP_BHATTACHARYYA))
