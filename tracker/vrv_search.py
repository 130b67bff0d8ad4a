"""VR-V's per-frame search: the enhanced search region, the selected features' weight images over it, and
mean shift on each from the prediction, fused by the median (:mod:`tracker.vrv` steps 3–4).

**Speed.** Per frame the work is on the search region only: its enhancement, a LUT per depth
feature or an int16 sum plus a 16-bit LUT per depth+colour feature, N mean shifts. A region above
``max_region_px`` pixels (a big box) is sampled every s-th row and column, so the cost is bounded
whatever the box size. Ranking all candidates runs over a ``rank_stride_px`` subsample of the box
and ring once every ``rerank_every`` frames. No BLAS call sits on the per-frame path (a threaded
matrix product stalled badly on a shared machine). Measure with
``ctrack bench --scenario book --trackers vrv`` or ``pytest tests/test_vrv_bench.py --benchmark-enable``.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.depth import box_slices
from tracker.types import BoxXYWH
from tracker.vrv_features import FeatureBank

XY = tuple[float, float]


@dataclass(frozen=True)
class SearchRegion:
    """A rectangle of the frame sampled every ``stride`` px, enhanced: (x0, y0) its top-left in the frame, px.

    Region pixel (r, c) is frame pixel (y0 + stride·r, x0 + stride·c).
    """

    x0: int
    y0: int
    stride: int
    grey: np.ndarray  # h×w uint8 enhanced depth, 0 = no reading
    mask: np.ndarray  # h×w uint8, 255 = has a reading
    colour: np.ndarray  # h×w×3 uint8 BGR (a view of the frame)

    def to_region(self, x: float, y: float) -> tuple[float, float]:
        """Region coordinates of frame point (x, y); continuous, pixel corners at integers. Region pixel
        c's centre c + 0.5 is frame pixel x0 + s·c's centre x0 + s·c + 0.5."""
        half = (self.stride - 1) / 2.0
        return ((x - self.x0 + half) / self.stride, (y - self.y0 + half) / self.stride)

    def to_frame(self, x: float, y: float) -> tuple[float, float]:
        """Frame coordinates of region point (x, y): the inverse of :meth:`to_region`."""
        half = (self.stride - 1) / 2.0
        return (self.x0 + x * self.stride - half, self.y0 + y * self.stride - half)

    def slices(self, box_xywh: BoxXYWH) -> tuple[slice, slice]:
        """Region pixels of ``box_xywh`` (frame coordinates)."""
        x, y = self.to_region(box_xywh.x, box_xywh.y)
        local = BoxXYWH(x, y, box_xywh.w / self.stride, box_xywh.h / self.stride)
        return box_slices(local, self.grey.shape[1], self.grey.shape[0])


class WeightLUTs:
    """The selected features (``order``, best first) with their per-bin uint8 weights (N×bins), as the LUTs
    the frames apply: a depth feature's 256-entry LUT maps a grey level to its weight, a mixed feature's
    65536-entry LUT its int16 value (:class:`FeatureBank`)."""

    def __init__(self, bank: FeatureBank, order: np.ndarray, weights: np.ndarray) -> None:
        self.bank = bank
        self.selected = tuple(int(i) for i in order)
        depth_pos = {int(r): j for j, r in enumerate(bank.depth_rows)}
        mixed_pos = {int(r): j for j, r in enumerate(bank.mixed_rows)}
        self.depth_luts: list[tuple[int, np.ndarray]] = []  # (slot, 256-LUT: grey level → weight)
        self.mixed_luts: list[tuple[int, int, np.ndarray]] = []  # (slot, mixed row, 65536-LUT: value → weight)
        for slot, (feature, w) in enumerate(zip(self.selected, weights, strict=True)):
            if feature in depth_pos:
                lut = w[bank.depth_luts[depth_pos[feature]]]
                lut[0] = 0  # grey 0 = no reading: never votes
                self.depth_luts.append((slot, lut))
            else:
                row = mixed_pos[feature]
                # Compose value → bin → weight over the feature's own span only (≈2000 of 65536 entries).
                index = bank.mixed_value_index[row]
                lut = np.zeros(65536, np.uint8)
                lut[index] = w[bank.mixed_luts[row][index]]
                self.mixed_luts.append((slot, row, lut))

    def images(self, region: SearchRegion) -> list[np.ndarray]:
        """One uint8 weight image per selected feature, over the region (no reading → 0)."""
        images: list[np.ndarray] = [region.grey] * len(self.selected)
        for slot, lut in self.depth_luts:
            images[slot] = cv2.LUT(region.grey, lut)
        if self.mixed_luts:
            planes = self.bank.planes(region.colour, region.grey)
            for slot, row, lut in self.mixed_luts:
                images[slot] = cv2.bitwise_and(cv2.LUT(self.bank.mixed_value(planes, row), lut), region.mask)
        return images


def mean_shift(
    region: SearchRegion,
    images: list[np.ndarray],
    predicted: XY,
    size: tuple[float, float],
    criteria: tuple[int, int, float],
) -> tuple[XY | None, float | None]:
    """Median of the mean-shift estimates (window ``size``, frame px) on each weight image from ``predicted``,
    and the mean window weight in [0, 1]; (None, None) when no window holds any weight."""
    h, w = region.grey.shape
    s = region.stride
    ww = int(min(max(round(size[0] / s), 1), w))
    wh = int(min(max(round(size[1] / s), 1), h))
    # Start window at the prediction, shifted (not shrunk) into the region as cv2.meanShift requires.
    px, py = region.to_region(*predicted)
    sx = min(max(round(px - ww / 2.0), 0), w - ww)
    sy = min(max(round(py - wh / 2.0), 0), h - wh)
    xs, ys, scores = [], [], []
    for weight in images:
        _, (x, y, _, _) = cv2.meanShift(weight, (sx, sy, ww, wh), criteria)
        mass = float(cv2.sumElems(weight[y : y + wh, x : x + ww])[0])
        if mass <= 0.0:
            continue  # this feature sees no object evidence near the prediction: no vote
        cx, cy = region.to_frame(x + ww / 2.0, y + wh / 2.0)
        xs.append(cx)
        ys.append(cy)
        scores.append(mass / (ww * wh * 255.0))
    if not xs:
        return None, None
    # statistics on ≤ N floats: Python's are ~20× cheaper than numpy's per-call overhead here.
    return (statistics.median(xs), statistics.median(ys)), statistics.fmean(scores)
