"""VR-V's candidate features and how a pixel is binned by each (:mod:`tracker.vrv` ranks and tracks with them).

**Candidate features (a deliberate RGB-D set).** Collins' 49 candidates are ``w₁R + w₂G + w₃B``,
w ∈ {−2..2}, one per ± pair. The paper feeds VR-V the enhanced depth image; replicated into three
channels, every one of the 49 collapses to ``±k·D`` and the selection degenerates (a test shows
it). Instead each pixel is the vector ``x = (D, B, G, R)`` (D = enhanced depth grey) and:

* ``FeatureSet.DEPTH`` (8): ``D`` over its full range, and **depth bands** — D zoomed into
  [0,128), [64,192), [128,256) (width 128) and [0,64), [64,128), [128,192), [192,256) (width 64);
  values outside a band saturate into its end bins. Because D is equalised, a band is a depth
  *quantile* band of the search region, so a target occupying one slice of the depth distribution
  is separated at a finer resolution than the plain D histogram gives.
* ``FeatureSet.RGBD`` (60, default): the 8 depth features plus ``k·D + w_B·B + w_G·G + w_R·R`` with
  k ∈ {1, 2}, w ∈ {−1, 0, 1}³ not all zero (52). Every candidate contains depth, so the tracker
  stays a depth tracker (the colour tracker in ``rgbd`` is CT), while colour breaks ties where the
  target touches a surface at its own depth, and texture keeps the window from sliding on a
  uniform-depth target. ``tests/test_vrv.py`` checks that no candidate's bins are a function of
  another's (so the 60 histograms are genuinely different), and the same for a selection.

**Binning uses a fixed range per feature**, not Collins' per-frame min–max: a linear feature
``w·x`` spans [255·Σmin(w,0), 255·Σmax(w,0)] and is cut into ``bins`` equal bins over that span;
a band [lo, lo+width) into ``bins`` bins over the band. Per-frame min–max would move the bin edges
whenever the search region's content changes, so the model learned on frame 1 would stop meaning
the same thing. (The equalised D itself adapts per frame; that is the paper's enhancement.)
"""

from __future__ import annotations

import enum
import itertools
from dataclasses import dataclass

import cv2
import numpy as np

_CHANNELS = ("D", "B", "G", "R")  # order of the per-pixel vector x; colour is OpenCV's BGR
_GREY_MAX = 255.0
_DEPTH_ONLY = (1, 0, 0, 0)  # weights of a feature that is a function of D alone
# (lo, width) of the depth bands on the enhanced grey: width 128 at half-overlapping offsets, width 64 tiling.
_DEPTH_BANDS = ((0, 128), (64, 128), (128, 128), (0, 64), (64, 64), (128, 64), (192, 64))


class FeatureSet(enum.Enum):
    """Which candidate features VR-V ranks (see the module docstring)."""

    DEPTH = "depth"  # depth only: D and depth bands (8)
    RGBD = "rgbd"  # depth bands + k·D ± colour channels (60)


@dataclass(frozen=True)
class Feature:
    """One candidate: ``bin = clip(floor((w·x − lo) · bins / width), 0, bins − 1)``, x = (D, B, G, R)."""

    name: str
    weights: tuple[int, int, int, int]
    lo: float
    width: float


def _linear_feature(weights: tuple[int, int, int, int]) -> Feature:
    terms = []
    for w, ch in zip(weights, _CHANNELS, strict=True):
        if w == 0:
            continue
        mag = "" if abs(w) == 1 else str(abs(w))
        terms.append(("-" if w < 0 else "+") + mag + ch)
    name = "".join(terms).lstrip("+")
    lo = _GREY_MAX * sum(min(w, 0) for w in weights)
    # +1: values are integers in [lo, hi], so hi itself must fall inside the last bin.
    width = _GREY_MAX * sum(abs(w) for w in weights) + 1.0
    return Feature(name, weights, lo, width)


def _band_feature(lo: int, width: int) -> Feature:
    return Feature(f"D[{lo}:{lo + width})", (1, 0, 0, 0), float(lo), float(width))


def candidate_features(kind: FeatureSet) -> tuple[Feature, ...]:
    """The candidate set ``kind`` (module docstring): DEPTH (8) or RGBD (60)."""
    depth = (_linear_feature((1, 0, 0, 0)),) + tuple(_band_feature(lo, width) for lo, width in _DEPTH_BANDS)
    if kind is FeatureSet.DEPTH:
        return depth
    mixed = tuple(
        _linear_feature((k, colour[0], colour[1], colour[2]))
        for k in (1, 2)
        for colour in itertools.product((-1, 0, 1), repeat=3)
        if any(colour)
    )
    return depth + mixed



class FeatureBank:
    """Bins of a tuple of features, exact (``floor``) and without floating point, for each kind.

    Depth-only features (weights (1, 0, 0, 0): D and the bands) are a function of the grey level
    alone: their bin is a 256-entry LUT on D. A mixed feature's value ``w·x`` is an integer in
    [−765, 1275], summed in int16 from the channel planes (OpenCV/numpy SIMD adds, no BLAS: a
    threaded matrix product stalled badly on the shared 2-core machine), and binned by a 65536-entry
    LUT indexed by the int16's bit pattern (``cv2.LUT`` takes 16-bit input). Composing that LUT with a
    per-bin weight table turns values straight into mean-shift weights.
    """

    def __init__(self, features: tuple[Feature, ...], bins: int) -> None:
        self.features = features
        self.bins = bins
        self.depth_rows = np.array([i for i, f in enumerate(features) if f.weights == _DEPTH_ONLY], np.intp)
        self.mixed_rows = np.array([i for i, f in enumerate(features) if f.weights != _DEPTH_ONLY], np.intp)
        levels = np.arange(256, dtype=np.float64)
        self.depth_luts = np.zeros((self.depth_rows.size, 256), np.uint8)
        for j, i in enumerate(self.depth_rows):
            f = features[i]
            self.depth_luts[j] = np.clip(np.floor((levels - f.lo) * bins / f.width), 0, bins - 1)
        # One 65536-entry bin LUT per distinct (lo, width): a value v sits at index v mod 2¹⁶ (int16 bits).
        values = np.arange(-32768, 32768, dtype=np.int64)
        self._value_luts: dict[tuple[float, float], np.ndarray] = {}
        self.mixed_luts: list[np.ndarray] = []
        # LUT indices of the values each mixed feature can take (its span [lo, lo + width − 1]).
        self.mixed_value_index: list[np.ndarray] = []
        for i in self.mixed_rows:
            f = features[i]
            self.mixed_value_index.append(np.arange(int(f.lo), int(f.lo + f.width)) & 0xFFFF)
            key = (f.lo, f.width)
            if key not in self._value_luts:
                lut = np.zeros(65536, np.uint8)
                lut[values & 0xFFFF] = np.clip(np.floor((values - f.lo) * bins / f.width), 0, bins - 1)
                self._value_luts[key] = lut
            self.mixed_luts.append(self._value_luts[key])
        # For ranking all of them at once: integer weights (D, B, G, R) and the rows sharing each LUT.
        self._mixed_weights = np.array([features[i].weights for i in self.mixed_rows], np.int16).reshape(-1, 4, 1)
        keys = [(features[i].lo, features[i].width) for i in self.mixed_rows]
        self._lut_groups = [
            (np.array([j for j, k in enumerate(keys) if k == key], np.intp), lut)
            for key, lut in self._value_luts.items()
        ]

    @staticmethod
    def planes(colour_bgr: np.ndarray, grey: np.ndarray) -> tuple[np.ndarray, ...]:
        """int16 planes (D, B, G, R, 2·D) of a region: colour H×W×3 (or P×3) uint8, grey H×W (or P) uint8."""
        colour = np.ascontiguousarray(colour_bgr)
        if colour.ndim == 2:  # a list of pixels: make it a P×1 image for cv2.split
            colour = colour.reshape(-1, 1, 3)
        b, g, r = cv2.split(colour)
        d = grey.reshape(b.shape).astype(np.int16)
        return (d, b.astype(np.int16), g.astype(np.int16), r.astype(np.int16), d + d)

    def mixed_value(self, planes: tuple[np.ndarray, ...], row: int) -> np.ndarray:
        """int16 ``w·x`` of mixed feature ``row`` (index into ``mixed_rows``)."""
        w = self.features[self.mixed_rows[row]].weights
        # Every mixed feature has k·D with k ∈ {1, 2} (candidate_features), so the sum starts non-empty.
        t = planes[4].copy() if w[0] == 2 else planes[0].copy()
        for c in (1, 2, 3):
            if w[c] > 0:
                np.add(t, planes[c], out=t)
            elif w[c] < 0:
                np.subtract(t, planes[c], out=t)
        return t

    def all_bins(self, colour_bgr: np.ndarray, grey: np.ndarray) -> np.ndarray:
        """K×P uint8 bins of every feature, in feature order, for the P pixels of a region."""
        out = np.empty((len(self.features), grey.size), np.uint8)
        out[self.depth_rows] = self.depth_luts[:, grey.ravel()]
        if self.mixed_rows.size:
            d, b, g, r, _ = self.planes(colour_bgr, grey)
            x = np.stack([d.ravel(), b.ravel(), g.ravel(), r.ravel()])  # 4×P int16
            values = (self._mixed_weights * x[None]).sum(axis=1, dtype=np.int16)  # K_mixed×P, exact
            for rows, lut in self._lut_groups:
                out[self.mixed_rows[rows]] = cv2.LUT(values[rows], lut)
        return out
