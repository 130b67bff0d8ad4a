"""``ct``: compressive tracking (Zhang, Zhang, Yang, ECCV 2012), faithful to the authors' C++ code.

The target is described by M random Haar-like features, each a weighted sum of 2–3 rectangles of
the grey frame (a very sparse random projection of the patch, the paper's "compressed" features).
A naive-Bayes classifier with one Gaussian per feature and class scores a candidate patch ``v`` as

    H(v) = Σ_i [log(p(v_i | y=1) + ε) − log(p(v_i | y=0) + ε)],
    p(v_i | y) = exp(−(v_i − μ_i^y)² / (2 σ_i^y² + ε)) / (σ_i^y + ε),   ε = 1e−30,

(the √2π cancels and the prior is uniform), and the argmax over the candidates is the new box.
After each frame the model is updated with learning rate λ, the weight of the *old* model:

    μ ← λ μ + (1−λ) μ_new
    σ ← sqrt(λ σ² + (1−λ) σ_new² + λ(1−λ)(μ − μ_new)²)

(μ_new, σ_new: sample mean and population std of the new samples). The update also runs at
initialisation, from μ = 0, σ = 1. Defaults are the C++ ones (``tracedev/CT@e5a66f9``, see
``shared/notes/reference-algorithms.md`` §3).

Speed: feature values are read from an integral image of the search region only (plus the box
size), and every candidate's every feature is one compiled gather over precomputed rectangle
corner offsets (``_features``), so there is no Python loop per candidate or per feature.
"""

from __future__ import annotations

import enum
import hashlib
import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from types import CodeType, ModuleType
from typing import Any

import cv2
import numpy as np

from tracker import ct_kernels
from tracker.params import param, validate
from tracker.registry import TrackerSpec, register
from tracker.stats import median
from tracker.types import BoxXYWH, StepResult, Tracker

# ε of the C++ classifier: keeps log() finite and bounds each feature's vote at about ±69.
_EPS = 1e-30
_LOG_EPS = math.log(_EPS)


class GreyConversion(enum.Enum):
    """How the BGR frame becomes the grey image CT works on."""

    BGR2GRAY = "bgr2gray"
    # The original RunTracker.cpp applied CV_RGB2GRAY to OpenCV's BGR frames (R and B weights
    # swapped); this is what reproduces the paper's "original CT" column (shared/notes/baselines.md).
    RGB2GRAY_ON_BGR = "rgb2gray-on-bgr"


@dataclass(frozen=True)
class CTParams:
    """Compressive tracking parameters; defaults are the authors' C++ values."""

    n_features: int = param(50, lo=1, hi=1000, step=1, symbol="M", unit="count", group="features",
                            doc="Number of compressed features. Larger: more discriminative, slower (linear).")
    rects_min: int = param(2, lo=1, hi=8, step=1, unit="count", group="features",
                           doc="Fewest rectangles per feature (C++: floor(U(2,4)) gives 2 or 3).")
    rects_max: int = param(3, lo=1, hi=8, step=1, unit="count", group="features",
                           doc="Most rectangles per feature. Each rectangle weighs ±1/√count.")
    pos_radius_px: float = param(4.0, lo=1.0, hi=20.0, step=0.5, unit="px", group="sampling",
                                 doc="Positive samples: every top-left within this distance (exclusive) of the box.")
    neg_inner_px: float = param(8.0, lo=0.0, hi=100.0, step=0.5, unit="px", group="sampling",
                                doc="Negative samples: inner radius (inclusive) of the ring around the box.")
    neg_outer_px: float = param(37.5, lo=1.0, hi=200.0, step=0.5, unit="px", group="sampling",
                                doc="Negative samples: outer radius (exclusive); C++ uses 1.5 × search radius.")
    neg_max: int = param(100, lo=1, hi=100000, step=1, unit="count", group="sampling",
                         doc="Negatives: each ring position is kept with probability neg_max / (area of the "
                             "ring's bounding square), the C++ rule; about 75 kept with the defaults.")
    search_radius_px: float = param(25.0, lo=1.0, hi=300.0, step=1.0, unit="px", symbol="γ", group="detection",
                                    doc="Detection: every integer top-left within this distance (exclusive) of "
                                        "the last box. Larger: survives faster motion, slower (quadratic).")
    coarse_step_px: int = param(1, lo=1, hi=16, step=1, unit="px", symbol="Δc", group="detection",
                                doc="Coarse-to-fine detection (K. Zhang's Fast Compressive Tracking, PAMI 2014: "
                                    "Δc = 4): first one candidate per Δc×Δc cell of the frame, then every "
                                    "candidate within fine_radius_px of the best of those. 1: every candidate "
                                    "is scored (CT, the paper). Larger: fewer candidates scored, a sharp "
                                    "maximum between the coarse ones may be missed.")
    # FCT calls it γf; no symbol here, since the web tool groups the γ-prefixed fields as "CT's sampling radius".
    fine_radius_px: float = param(10.0, lo=1.0, hi=100.0, step=0.5, unit="px", group="detection",
                                  doc="Coarse-to-fine detection's second pass: the candidates within this "
                                      "distance (exclusive) of the coarse best (FCT's γf = 10). Used only when "
                                      "coarse_step_px > 1.")
    learning_rate: float = param(0.85, lo=0.0, hi=1.0, step=0.01, symbol="λ", group="classifier",
                                 doc="Weight of the old classifier model. Larger: adapts slower, drifts less.")
    grey: GreyConversion = param(GreyConversion.BGR2GRAY, group="input",
                                 doc="Grey conversion; rgb2gray-on-bgr reproduces the original driver's mix-up.")

    def __post_init__(self) -> None:
        validate(self)
        if self.rects_min > self.rects_max:
            raise ValueError(f"CTParams.rects_min: expected <= rects_max ({self.rects_max}), got {self.rects_min}")
        if self.neg_inner_px >= self.neg_outer_px:
            raise ValueError(
                f"CTParams.neg_inner_px: expected < neg_outer_px ({self.neg_outer_px}), got {self.neg_inner_px}"
            )


def _grey_code(colour_bgr: np.ndarray, conversion: GreyConversion) -> int:
    if colour_bgr.ndim != 3 or colour_bgr.shape[2] != 3 or colour_bgr.dtype != np.uint8:
        raise ValueError(f"colour frame: expected H×W×3 uint8 BGR, got shape {colour_bgr.shape} {colour_bgr.dtype}")
    return cv2.COLOR_BGR2GRAY if conversion is GreyConversion.BGR2GRAY else cv2.COLOR_RGB2GRAY


def to_grey(colour_bgr: np.ndarray, conversion: GreyConversion) -> np.ndarray:
    """H×W uint8 grey image of an H×W×3 uint8 BGR frame."""
    return cv2.cvtColor(colour_bgr, _grey_code(colour_bgr, conversion))


class GreyFrame:
    """The grey image of a BGR frame, converted only where it is read: ``frame[rows, cols]`` is
    ``to_grey(colour)[rows, cols]`` (the conversion is per pixel, so the pixels are the same).

    CT reads the search region and the sampling ring around the box, a tenth of a 640×480 frame;
    converting the whole frame first cost more than the integral images of both regions."""

    def __init__(self, colour_bgr: np.ndarray, conversion: GreyConversion) -> None:
        self._code = _grey_code(colour_bgr, conversion)
        self.colour = colour_bgr
        self.shape = colour_bgr.shape[:2]

    def __getitem__(self, key: tuple[slice, slice]) -> np.ndarray:
        return cv2.cvtColor(self.colour[key], self._code)


#: What CT's core reads a frame from: a grey image or a :class:`GreyFrame` of the colour one.
Grey = np.ndarray | GreyFrame


@lru_cache(maxsize=64)
def disk_offsets(outer: float, inner: float = 0.0) -> np.ndarray:
    """All integer (dx, dy) with inner² ≤ dx²+dy² < outer², as a read-only K×2 int64 array (row-major order).

    The C++ loops over ±int(outer), so that is the square scanned here too.
    """
    r = int(outer)
    d = np.arange(-r, r + 1)
    dy, dx = np.meshgrid(d, d, indexing="ij")
    dist2 = dx * dx + dy * dy
    keep = (dist2 < outer * outer) & (dist2 >= inner * inner)
    out = np.stack([dx[keep], dy[keep]], axis=1).astype(np.int64)
    out.flags.writeable = False
    return out


def _kernel_digest() -> str:
    """16 hex digits naming the ahead-of-time module: a digest of what the compiled kernels depend on —
    each one's signature, bytecode, constants and names, and the module constants it reads."""
    h = hashlib.sha256()
    for name, signature in ct_kernels.SIGNATURES.items():
        h.update(f"{name}:{signature};".encode())
        _digest_code(h, getattr(ct_kernels, name).__code__)
    return h.hexdigest()[:16]


def _digest_code(h: Any, code: CodeType) -> None:
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames)).encode())
    for const in code.co_consts:
        if isinstance(const, CodeType):
            _digest_code(h, const)
        else:
            h.update(repr(const).encode())
    for name in code.co_names:
        value = vars(ct_kernels).get(name)
        if isinstance(value, (int, float, str)):
            h.update(f"{name}={value!r};".encode())


def _load_kernels() -> tuple[ModuleType | None, tuple[Callable[..., np.ndarray], ...]]:
    """CT's kernels: the ahead-of-time module built from these very functions if there is one (no
    numba import at all, :mod:`tracker.ct_kernels`), else numba's JIT of them (cached on disk)."""
    names = tuple(ct_kernels.SIGNATURES)
    try:
        aot = importlib.import_module(f"tracker._ct_aot_{_kernel_digest()}")
    except ImportError:
        import numba  # only here: the import alone is ~0.5 s, its first call set-up more

        jit = numba.njit(cache=True, nogil=True)
        return None, tuple(jit(getattr(ct_kernels, n)) for n in names)
    return aot, tuple(getattr(aot, n) for n in names)


KERNELS_AOT, (_features, _features_grid, _log_likelihoods, _neg_gaps, _add_soft, _sum_ratios) = _load_kernels()


# Candidates filling at least this share of their bounding grid use _features_grid: CT's disk search
# (78 % of its square) runs 2× faster there, ct-kalman's Gaussian sets (≈40 %) gather.
_GRID_FILL = 0.6

# Smallest candidate set the coarse-to-fine search splits; a single-box score (rgbd's reference scores) is scored as is.
_COARSE_MIN = 16


def _scores(
    F: np.ndarray, mu1: np.ndarray, a1: np.ndarray, b1: np.ndarray,
    mu0: np.ndarray, a0: np.ndarray, b0: np.ndarray, log_eps: float,
) -> np.ndarray:
    """H(v) per candidate of an M×K feature matrix (the module docstring's sum).

    The transcendental log1p(exp(·)) is needed on about 7 % of the pairs only; numpy's SIMD exp and
    log1p over just those are ~8× cheaper than one scalar libm call per pair inside the loop, which
    was 80 % of this function's time.
    """
    L = np.empty((2,) + F.shape)
    near = np.empty((2,) + F.shape, dtype=np.bool_)
    _log_likelihoods(F, mu1, a1, b1, mu0, a0, b0, log_eps, L, near)
    flat = L.reshape(-1)
    idx = np.flatnonzero(near)
    soft = _neg_gaps(flat, idx, log_eps)
    np.log1p(np.exp(soft, out=soft), out=soft)
    _add_soft(flat, idx, soft, log_eps)
    return _sum_ratios(L, log_eps)


def update_gaussian(mu: np.ndarray, sigma: np.ndarray, samples: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """CT's running Gaussian update (the module docstring's formula); ``samples`` is M×N (feature × sample)."""
    # samples.mean(axis=1) and samples.std(axis=1) (population std, as cv::meanStdDev) in numpy's own
    # operations and order, so the same bits, with the sum that both take computed once.
    n = samples.shape[1]
    mean = np.true_divide(np.add.reduce(samples, axis=1, keepdims=True), n)
    dev = samples - mean
    np.multiply(dev, dev, out=dev)
    sigma_new = np.sqrt(np.true_divide(np.add.reduce(dev, axis=1), n))
    mu_new = mean[:, 0]
    sigma_out = np.sqrt(lam * sigma**2 + (1.0 - lam) * sigma_new**2 + lam * (1.0 - lam) * (mu - mu_new) ** 2)
    return lam * mu + (1.0 - lam) * mu_new, sigma_out


@dataclass(frozen=True)
class HaarFeatures:
    """M features as rectangles relative to the box top-left: row j = (x, y, w, h), weight, feature index."""

    rects: np.ndarray  # R×4 int64 (x, y, w, h)
    weights: np.ndarray  # R float64
    feature_of: np.ndarray  # R int64, sorted ascending
    n_features: int

    @classmethod
    def draw(cls, rng: np.random.Generator, box_w: int, box_h: int, params: CTParams) -> HaarFeatures:
        """The C++ HaarFeature draw: x~floor U[0,w−3), w~ceil U[0,w−x−2) (ditto y/h), weight ±1/√count."""
        if box_w < 5 or box_h < 5:
            raise ValueError(f"CT: target box must be at least 5×5 px to hold features, got {box_w}×{box_h}")
        counts = rng.integers(params.rects_min, params.rects_max + 1, size=params.n_features)
        n = int(counts.sum())
        x = np.floor(rng.uniform(0.0, box_w - 3, size=n))
        y = np.floor(rng.uniform(0.0, box_h - 3, size=n))
        w = np.ceil(rng.uniform(0.0, box_w - x - 2))
        h = np.ceil(rng.uniform(0.0, box_h - y - 2))
        # ceil(U[0, ·)) is 0 only when the draw is exactly 0; a 0-px rectangle would sum nothing.
        w = np.maximum(w, 1.0)
        h = np.maximum(h, 1.0)
        feature_of = np.repeat(np.arange(params.n_features), counts)
        sign = np.where(rng.random(n) < 0.5, 1.0, -1.0)
        weights = sign / np.sqrt(counts[feature_of].astype(np.float64))
        rects = np.stack([x, y, w, h], axis=1).astype(np.int64)
        return cls(rects, weights, feature_of.astype(np.int64), params.n_features)

    def corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """CSR (row offsets, column offsets, weights, row pointer) of the 4 integral-image corners of each rectangle.

        Rectangle sum = I[y+h, x+w] − I[y, x+w] − I[y+h, x] + I[y, x] with I the (H+1)×(W+1) integral;
        the flat offset of a corner in an integral image of row length ``stride`` is ``cy·stride + cx``.
        """
        x, y, w, h = self.rects.T
        cy = np.stack([y + h, y, y + h, y], axis=1).ravel()
        cx = np.stack([x + w, x + w, x, x], axis=1).ravel()
        wts = (self.weights[:, None] * np.array([1.0, -1.0, -1.0, 1.0])).ravel()
        ptr = np.searchsorted(np.repeat(self.feature_of, 4), np.arange(self.n_features + 1)).astype(np.int64)
        return cy.astype(np.int64), cx.astype(np.int64), wts, ptr

    def scaled(self, sx: float, sy: float, box_w: int, box_h: int) -> HaarFeatures:
        """These rectangles stretched by (sx, sy), kept inside a box_w×box_h box.

        Feature values are raw pixel sums, so each weight is divided by the rectangle's area ratio:
        a feature of the rescaled target then has about the value it had at the learnt size, and the
        classifier's μ, σ stay valid.
        """
        x, y, w, h = self.rects.T.astype(np.float64)
        nx = np.clip(np.round(x * sx), 0, box_w - 1)
        ny = np.clip(np.round(y * sy), 0, box_h - 1)
        nw = np.clip(np.round(w * sx), 1, box_w - nx)
        nh = np.clip(np.round(h * sy), 1, box_h - ny)
        weights = self.weights * (w * h) / (nw * nh)
        rects = np.stack([nx, ny, nw, nh], axis=1).astype(np.int64)
        return HaarFeatures(rects, weights, self.feature_of, self.n_features)


def _inside(xy0: tuple[int, int], offsets: np.ndarray, reach: int, lim: tuple[int, int]) -> np.ndarray | None:
    """The offsets (|offset| ≤ ``reach`` per axis) whose positions ``xy0 + offset`` have 0 ≤ xy ≤ ``lim``,
    in order; None when they all do (the whole square fits: most frames, and the per-row test was
    most of _train's own time), so the caller adds ``xy0`` only to the offsets it keeps."""
    if reach <= xy0[0] <= lim[0] - reach and reach <= xy0[1] <= lim[1] - reach:
        return None
    xy = np.asarray(xy0) + offsets
    kept: np.ndarray = offsets[((xy >= 0) & (xy <= np.asarray(lim))).all(axis=1)]
    return kept


Bounds = tuple[int, int, int, int]
"""(x0, y0, x1, y1): the smallest top-left range holding a set of top-lefts, both ends inclusive."""


def bounds_of(xy: np.ndarray) -> Bounds:
    """:data:`Bounds` of the K×2 top-lefts ``xy``."""
    x, y = xy[:, 0], xy[:, 1]  # 1-D reductions: numpy's axis-0 reduction over two columns is ~10× slower
    return int(x.min()), int(y.min()), int(x.max()), int(y.max())


def _region_integral(
    grey: Grey, xy: np.ndarray, box_w: int, box_h: int, bounds: Bounds | None = None,
) -> tuple[np.ndarray, int, int, int]:
    """Integral image of the smallest region holding every box at top-lefts ``xy`` (or at ``bounds``, which
    must hold them) as (flat, stride, x0, y0)."""
    x0, y0, x1, y1 = bounds_of(xy) if bounds is None else bounds
    x1, y1 = x1 + box_w, y1 + box_h
    # int32 is exact for any region under 8.4 Mpx (255 · area < 2³¹), unlike CV_32F, and half of CV_64F's traffic.
    ii = cv2.integral(grey[y0:y1, x0:x1], sdepth=cv2.CV_32S)
    return ii.ravel(), ii.shape[1], x0, y0


class _SearchPlan:
    """Which candidates of a set (K×2 top-lefts, relative to its corner) the coarse-to-fine search scores:
    ``coarse``, the first of each step×step cell, and :meth:`fine`, the rest within the fine radius of
    one of them (computed once per coarse candidate that wins)."""

    def __init__(self, rel: np.ndarray, step: int, radius: float) -> None:
        self._rel, self._r2 = rel, radius * radius
        cells = (rel[:, 1] // step) * (int(rel[:, 0].max()) // step + 1) + rel[:, 0] // step
        self.coarse: np.ndarray = np.unique(cells, return_index=True)[1]
        self._is_coarse = np.zeros(len(rel), bool)
        self._is_coarse[self.coarse] = True
        self._fine: dict[int, np.ndarray] = {}

    def fine(self, i: int) -> np.ndarray:
        """Indices of the non-coarse candidates within the radius (exclusive) of coarse candidate ``i``."""
        hit = self._fine.get(i)
        if hit is None:
            d = self._rel - self._rel[self.coarse[i]]
            hit = self._fine[i] = np.flatnonzero(((d * d).sum(axis=1) < self._r2) & ~self._is_coarse)
        return hit


class CompressiveTracker:
    """The CT core on grey frames: measurement matrix, naive-Bayes model, detect and update.

    Reused by ``ct``, ``ct-kalman`` and ``rgbd``; it does not choose candidates itself (callers pass
    candidate top-left corners), so the search strategy stays with the caller.
    """

    def __init__(self, params: CTParams, seed: int) -> None:
        self.params = params
        self.rng = np.random.default_rng(seed)
        self._base: HaarFeatures | None = None
        self._feat: HaarFeatures | None = None
        self._base_size = (0, 0)
        self._size = (0, 0)
        self._corners: tuple[np.ndarray, ...] = ()  # HaarFeatures.corners() of the current layout
        self._offsets: dict[int, np.ndarray] = {}  # flat corner offsets per integral-image row length
        # scores_of's per-feature terms and the model arrays they were computed from (checked by identity:
        # every update makes new arrays, so a model set from outside is seen too).
        self._coefficients: tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]] | None = None
        # features_at's results on the current GreyFrame and layout, by the candidates' bytes.
        self._memo_frame: GreyFrame | None = None
        self._memo_layout: HaarFeatures | None = None
        self._memo: dict[bytes, np.ndarray] = {}
        self._memo_integral: tuple[Bounds, tuple[np.ndarray, int, int, int]] | None = None
        self._plans: dict[bytes, _SearchPlan] = {}  # coarse-to-fine plans by candidate layout
        m = params.n_features
        self.mu_pos, self.sigma_pos = np.zeros(m), np.ones(m)
        self.mu_neg, self.sigma_neg = np.zeros(m), np.ones(m)

    # --- geometry -------------------------------------------------------------------------------
    @property
    def box_size(self) -> tuple[int, int]:
        """(w, h) in px of the box the features are laid out in."""
        return self._size

    def _require_init(self) -> HaarFeatures:
        if self._feat is None:
            raise RuntimeError("CompressiveTracker: detect/update before init")
        return self._feat

    def _set_layout(self, feat: HaarFeatures) -> None:
        self._feat = feat
        self._corners = feat.corners()
        self._offsets = {}

    def valid_xy(self, grey: Grey, xy: np.ndarray) -> np.ndarray:
        """Top-lefts clipped so the whole box lies inside the frame."""
        w, h = self._size
        hi = np.array([grey.shape[1] - w, grey.shape[0] - h])
        if (hi < 0).any():
            raise ValueError(f"CT: box {w}×{h} does not fit in a {grey.shape[1]}×{grey.shape[0]} frame")
        out = np.maximum(xy, 0)  # np.clip's Python wrapper costs more than the work on ~1000 rows
        clipped: np.ndarray = np.minimum(out, hi, out=out)
        return clipped

    def features_at(self, grey: Grey, xy: np.ndarray, bounds: Bounds | None = None) -> np.ndarray:
        """M×K feature values of the boxes whose top-left corners are the K×2 int rows of ``xy`` (inside the frame).

        ``bounds`` (holding every row of ``xy``; default: their own) is the top-left range whose region's
        integral image the values are read from. The values are rectangle sums of that integral, so
        their last bits depend on where it starts: the coarse-to-fine search reads both its passes
        from the whole search's region, as the exhaustive search does, and so gets its bits.

        On a :class:`GreyFrame` the last few results are kept for that frame (read-only): a lost frame
        scores the same candidates with two models (the running and the first frame's classifier,
        ``tracker.recovery.using``), and the values depend only on the frame, the layout, ``xy`` and
        ``bounds``; so is the last integral image."""
        feat = self._require_init()
        if not isinstance(grey, GreyFrame):  # a plain array may be a buffer its owner refills in place
            return self._compute_features(grey, xy, bounds)
        if self._memo_frame is not grey or self._memo_layout is not feat:
            self._memo_frame, self._memo_layout, self._memo = grey, feat, {}
            self._memo_integral = None
        key = np.ascontiguousarray(xy, dtype=np.int64).tobytes() + repr(bounds).encode()
        hit = self._memo.get(key)
        if hit is None:
            if len(self._memo) >= 8:
                self._memo.clear()
            hit = self._memo[key] = self._compute_features(grey, xy, bounds)
            hit.flags.writeable = False
        return hit

    def _integral(self, grey: Grey, xy: np.ndarray, bounds: Bounds | None) -> tuple[np.ndarray, int, int, int]:
        w, h = self._size
        if bounds is None or not isinstance(grey, GreyFrame):
            return _region_integral(grey, xy, w, h, bounds)
        memo = self._memo_integral  # reset with the feature memo: same frame and layout (so box size)
        if memo is None or memo[0] != bounds:
            memo = self._memo_integral = (bounds, _region_integral(grey, xy, w, h, bounds))
        return memo[1]

    def _compute_features(self, grey: Grey, xy: np.ndarray, bounds: Bounds | None = None) -> np.ndarray:
        ii, stride, x0, y0 = self._integral(grey, xy, bounds)
        cy, cx, wts, ptr = self._corners
        off = self._offsets.get(stride)
        if off is None:  # the region's row length is the same frame after frame: computed once per layout
            off = self._offsets[stride] = cy * stride + cx
        # int64, as the kernels' fixed signatures take them (ct_kernels.SIGNATURES); no copy when xy is int64.
        px, py = (xy[:, 0] - x0).astype(np.int64, copy=False), (xy[:, 1] - y0).astype(np.int64, copy=False)
        if len(xy) >= 64:
            gx0, gy0 = int(px.min()), int(py.min())
            gw, gh = int(px.max()) - gx0 + 1, int(py.max()) - gy0 + 1
            if len(xy) >= _GRID_FILL * gw * gh:
                return _features_grid(ii, stride, gx0, gy0, gw, gh, (py - gy0) * gw + (px - gx0), off, wts, ptr)
        return _features(ii, stride, px, py, off, wts, ptr)

    # --- classifier -----------------------------------------------------------------------------
    def _train(self, grey: Grey, box: BoxXYWH) -> None:
        """Sample positives (disk) and negatives (ring, random subset) around ``box`` and update both models."""
        p = self.params
        w, h = self._size
        x0, y0 = int(round(box.x)), int(round(box.y))
        lx, ly = grey.shape[1] - w, grey.shape[0] - h
        disk = disk_offsets(p.pos_radius_px)
        pos = _inside((x0, y0), disk, int(p.pos_radius_px), (lx, ly))
        pos = disk if pos is None else pos
        ring = disk_offsets(p.neg_outer_px, p.neg_inner_px)
        inside = _inside((x0, y0), ring, int(p.neg_outer_px), (lx, ly))
        ring = ring if inside is None else inside
        # C++: keep probability = neg_max / area of the ring's bounding square clipped to the frame.
        r = int(p.neg_outer_px)
        area = float(max(min(x0 + r, lx) - max(x0 - r, 0) + 1, 1) * max(min(y0 + r, ly) - max(y0 - r, 0) + 1, 1))
        neg = ring[self.rng.random(len(ring)) < p.neg_max / area]
        lam = p.learning_rate
        both = np.concatenate([pos, neg])
        both += np.array([x0, y0])
        if len(both) == 0:
            return
        f = self.features_at(grey, both)  # one integral image and one gather for both classes
        if len(pos):
            self.mu_pos, self.sigma_pos = update_gaussian(self.mu_pos, self.sigma_pos, f[:, : len(pos)], lam)
        if len(neg):
            self.mu_neg, self.sigma_neg = update_gaussian(self.mu_neg, self.sigma_neg, f[:, len(pos) :], lam)

    def scores_of(self, features: np.ndarray) -> np.ndarray:
        """Naive-Bayes log-ratio H(v) of each column of an M×K feature matrix."""
        model = (self.mu_pos, self.sigma_pos, self.mu_neg, self.sigma_neg)
        cached = self._coefficients
        if cached is None or any(a is not b for a, b in zip(cached[0], model, strict=True)):
            # Once per model: a frame scores several candidate sets (search, probes) with the same μ, σ.
            terms = (self.mu_pos, 1.0 / (2.0 * self.sigma_pos**2 + _EPS), np.log(self.sigma_pos + _EPS),
                     self.mu_neg, 1.0 / (2.0 * self.sigma_neg**2 + _EPS), np.log(self.sigma_neg + _EPS))
            cached = self._coefficients = (model, tuple(np.ascontiguousarray(t, dtype=np.float64) for t in terms))
        mu1, a1, b1, mu0, a0, b0 = cached[1]
        return _scores(np.ascontiguousarray(features, dtype=np.float64), mu1, a1, b1, mu0, a0, b0, _LOG_EPS)

    # --- public API -----------------------------------------------------------------------------
    def init(self, grey: Grey, box: BoxXYWH) -> None:
        """Draw the measurement matrix for this box size and train on the first frame."""
        box = BoxXYWH(*box).validate("CT initial box")
        w, h = int(round(box.w)), int(round(box.h))
        self._base = HaarFeatures.draw(self.rng, w, h, self.params)
        self._set_layout(self._base)
        self._base_size = self._size = (w, h)
        self.valid_xy(grey, np.zeros((1, 2), dtype=np.int64))  # raises if the box cannot fit
        self.relearn(grey, box)

    def detect(
        self, grey: Grey, candidates_xy: np.ndarray,
        log_prior: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> tuple[BoxXYWH, float, np.ndarray]:
        """Score candidate top-left corners (K×2 int, clipped into the frame); returns best box, its score, all scores.

        ``log_prior``, if given, maps the clipped K×2 top-lefts to a log prior per candidate that is
        added to the scores for the argmax only (a MAP pick; H(v) is a log-likelihood ratio); the
        score and scores returned are CT's own.
        """
        cand = np.asarray(candidates_xy, dtype=np.int64).reshape(-1, 2)
        if len(cand) == 0:
            raise ValueError("CT detect: expected at least one candidate, got none")
        cand = self.valid_xy(grey, cand)
        step = self.params.coarse_step_px
        if step > 1 and len(cand) >= _COARSE_MIN:
            cand, scores, ranked = self._coarse_to_fine(grey, cand, step, log_prior)
        else:
            scores = self.scores_of(self.features_at(grey, cand))
            ranked = scores if log_prior is None else scores + log_prior(cand)
        best = int(np.argmax(ranked))
        w, h = self._size
        return BoxXYWH(float(cand[best, 0]), float(cand[best, 1]), float(w), float(h)), float(scores[best]), scores

    def _coarse_to_fine(
        self, grey: Grey, cand: np.ndarray, step: int, log_prior: Callable[[np.ndarray], np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """FCT's two-pass search over the candidate set ``cand``: the first candidate (row-major) of each
        step×step cell of a grid from the set's top-left corner, then the others within ``fine_radius_px``
        of the best of those. Returns the candidates scored (coarse, then fine), their scores and their
        scores plus log prior."""
        region = bounds_of(cand)
        plan = self._plan(cand - np.array(region[:2]), step)
        coarse = cand[plan.coarse]
        s0 = self.scores_of(self.features_at(grey, coarse, region))
        r0 = s0 if log_prior is None else s0 + log_prior(coarse)
        fine = cand[plan.fine(int(np.argmax(r0)))]
        if len(fine) == 0:
            return coarse, s0, r0
        s1 = self.scores_of(self.features_at(grey, fine, region))
        r1 = s1 if log_prior is None else s1 + log_prior(fine)
        return np.concatenate([coarse, fine]), np.concatenate([s0, s1]), np.concatenate([r0, r1])

    def _plan(self, rel: np.ndarray, step: int) -> _SearchPlan:
        """The coarse-to-fine plan of a candidate set given relative to its top-left corner: the same set
        frame after frame (ct-kalman's cached offsets around a moving prediction) is planned once."""
        key = rel.tobytes()
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) >= 8:
                self._plans.clear()
            plan = self._plans[key] = _SearchPlan(rel, step, self.params.fine_radius_px)
        return plan

    def update(self, grey: Grey, box: BoxXYWH) -> None:
        """Resample positives/negatives around ``box`` and blend them into the model with λ."""
        self._require_init()
        self._train(grey, box)

    def relearn(self, grey: Grey, box: BoxXYWH) -> None:
        """Forget the model (μ=0, σ=1) and train at ``box``, keeping the measurement matrix."""
        self._require_init()
        m = self.params.n_features
        self.mu_pos, self.sigma_pos = np.zeros(m), np.ones(m)
        self.mu_neg, self.sigma_neg = np.zeros(m), np.ones(m)
        self._train(grey, box)

    def resize(self, w: float, h: float) -> None:
        """Lay the features out in a w×h box: the init-time rectangles scaled by (w/w0, h/h0).

        Always scaled from the init-time layout so repeated resizes do not accumulate rounding; the
        weights are divided by each rectangle's area ratio (see :meth:`HaarFeatures.scaled`) so the
        learnt μ, σ remain comparable.
        """
        if self._base is None:
            raise RuntimeError("CompressiveTracker: resize before init")
        nw, nh = int(round(w)), int(round(h))
        if nw < 5 or nh < 5:
            raise ValueError(f"CT resize: expected a box of at least 5×5 px, got {w}×{h}")
        bw, bh = self._base_size
        self._set_layout(self._base if (nw, nh) == (bw, bh) else self._base.scaled(nw / bw, nh / bh, nw, nh))
        self._size = (nw, nh)


@dataclass(frozen=True)
class CTFrameDetail:
    """Per-frame record of ``ct``: how many candidates were scored and how peaked the scores were."""

    n_candidates: int
    best_score: float
    score_margin: float  # best − median over all candidates, see score_margin()


def score_margin(scores: np.ndarray, best: float) -> float:
    """Best score minus the median candidate score: how far the winner stands out from the search region."""
    return float(best - median(scores))


class CTTracker(Tracker):
    """The original CT: exhaustive search within γ of the last box, update at the new box."""

    name = "ct"

    def __init__(self, params: CTParams, seed: int = 0) -> None:
        self.params = params
        self.core = CompressiveTracker(params, seed)
        self._box: BoxXYWH | None = None

    def init(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, box_xywh: BoxXYWH) -> StepResult:
        self.core.init(GreyFrame(colour_bgr, self.params.grey), BoxXYWH(*box_xywh))
        w, h = self.core.box_size
        self._box = BoxXYWH(float(round(box_xywh[0])), float(round(box_xywh[1])), float(w), float(h))
        return StepResult(BoxXYWH(*box_xywh))

    def step(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None) -> StepResult:
        if self._box is None:
            raise RuntimeError("ct: step() before init()")
        grey = GreyFrame(colour_bgr, self.params.grey)
        xy0 = np.array([int(self._box.x), int(self._box.y)])
        box, best, scores = self.core.detect(grey, xy0 + disk_offsets(self.params.search_radius_px))
        self.core.update(grey, box)
        self._box = box
        return StepResult(box, best, CTFrameDetail(len(scores), best, score_margin(scores, best)))


register(
    TrackerSpec(
        name="ct",
        summary="Compressive tracking (Zhang et al. 2012), the authors' C++ defaults",
        params_type=CTParams,
        factory=lambda p, seed: CTTracker(p, seed),
        randomised=True,
        presets={
            "default": CTParams(),
            "paper": CTParams(grey=GreyConversion.RGB2GRAY_ON_BGR),
        },
    )
)
