"""``vrv``: the depth tracker of Pan, Shi, Guo (Sensors 2015, Section 3.2) — Collins, Liu and
Leordeanu's variance-ratio feature selection with mean shift ("VR-V", PAMI 2005) on the enhanced
Kinect depth image, started each frame from a constant-velocity Kalman prediction.

Per frame:

1. **Predict** the box centre with :class:`tracker.kalman.CentreKalman` (eqs. 9–10 of the paper;
   α, β at the KalmanParams defaults — the feedback strategy adjusts CT's filter, not this one).
2. **Enhance** the depth of the search region (the box scaled by ``search_factor`` around the
   prediction; :mod:`tracker.depth`): quantise + invert over the working range, equalise over the
   valid pixels. By default the search region is re-equalised every frame (``EqualiseRegion``,
   ``freeze_lut``), which keeps the target bright while its depth drifts.
3. **Weight images.** Each of the N selected features ``f`` maps a pixel to a bin ``b``; its weight is
   the object/background log-likelihood ratio, clipped below at 0 (mean shift needs non-negative
   weights, and background-looking pixels are no evidence of where the object is) and saturated at
   ``L_sat`` (``weight_saturation``)::

       L_f(b) = log(max(p_f(b), δ) / max(q_f(b), δ)),   weight = min(max(L_f(b), 0), L_sat) / L_sat

   With ``L_sat ≥ log(1/δ)`` this is Collins' weight ∝ L. A smaller ``L_sat`` (default 1 nat: a bin
   at least e× more likely on the object counts fully) weighs all clearly-object pixels alike, so
   the window settles on the whole object instead of its most frequent bins — on the synthetic
   scenarios this halved the centre error of the fixed-size tracker (mean 6–7 → 2–3 px on note
   and book, 150 frames, seed 0). Pixels with no depth reading get weight 0: they never vote.
4. **Mean shift** (``cv2.meanShift``, window = box size) on each weight image from the prediction;
   the N window centres are **fused by their median** (per axis) — the measurement.
5. **Correct** the Kalman filter with the measurement (eqs. 11–13). With no measurement (too few
   depth readings in the search region, or every window empty of weight) the box is the prediction.
6. Every ``rerank_every`` frames with a measurement (and at the first one after
   :meth:`VRVTracker.reset`), **re-rank** the candidates at the corrected box: object histogram
   ``p`` = the box, background ``q`` = a surrounding ring of ``ring_area_factor`` × the box area, both
   over valid pixels, normalised and smoothed across bins by a Gaussian of ``hist_smoothing_bins``
   (Kinect depth comes in discrete steps, so a flat target fills a few isolated bins that shift from
   frame to frame; smoothing lets a pixel one bin off still count). The object model is anchored
   to the first frame to limit drift (Collins): ``p = a·p_first + (1 − a)·p_now``. Features are
   ranked by the variance ratio (Collins eq. 5)::

       VR = var(L; (p + q)/2) / (var(L; p) + var(L; q) + ε),   var(L; a) = Σ a L² − (Σ a L)²

   and the top N kept. ε (``variance_floor``) only keeps a perfectly separating feature (both
   variances 0) finite.
**Candidate features** — depth bands and depth±colour combinations of ``x = (D, B, G, R)``, binned over a
fixed range each — are :mod:`tracker.vrv_features`; the ranking (histograms, variance ratio) is
:mod:`tracker.vrv_ranking`; the per-frame search (weight images, mean shift) :mod:`tracker.vrv_search`.
the same thing. (The equalised D itself adapts per frame; that is the paper's enhancement.)

**Scale.** VR-V keeps the box size it is given (``init``, :meth:`VRVTracker.resize`); ``rgbd`` sets
it from the reported target depth (size ∝ 1/depth).

**No depth at the start.** If the initial box has no depth reading the features cannot be ranked:
``init`` reports the given box with no features, the following steps report ``no_measurement``
(the box is the prediction) until a frame has depth at the predicted box, where the model is
learned (that frame is still ``no_measurement``; the next ones measure).

The box always exists after ``init`` (this tracker cannot tell that the target left; ``rgbd``
decides that): when there is no measurement it is the Kalman prediction and the detail says
``no_measurement``. A prediction that leaves the image is pulled back to the border and its
velocity dropped, so a long gap cannot carry the search region away for good.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.depth import (
    DepthEnhanceParams,
    EqualiseRegion,
    apply_lut,
    box_slices,
    check_depth,
    enhance_masked,
    equalise_masked,
    fine_levels_masked,
    grid_step,
    lut_masked,
    median_valid_depth,
    quantise_masked,
)
from tracker.kalman import CentreKalman, KalmanParams
from tracker.params import param, validate
from tracker.registry import TrackerSpec, register
from tracker.types import BoxXYWH, StepResult, Tracker
from tracker.vrv_features import Feature, FeatureBank, FeatureSet, candidate_features
from tracker.vrv_ranking import (
    class_histograms,
    histograms,
    log_likelihood,
    rank_features,
    smoothing_matrix,
    variance_ratio,
)
from tracker.vrv_search import SearchRegion, WeightLUTs, mean_shift

__all__ = [
    "Feature", "FeatureBank", "FeatureSet", "VRVDetail", "VRVParams", "VRVTracker", "candidate_features",
    "class_histograms", "histograms", "log_likelihood", "rank_features", "smoothing_matrix", "variance_ratio",
]


@dataclass(frozen=True)
class VRVParams:
    """VR-V on enhanced depth (Collins et al. 2005 as used by Pan et al. 2015, Section 3.2)."""

    enhance: DepthEnhanceParams = param(DepthEnhanceParams(), doc="Depth enhancement (range, equalisation region).")
    features: FeatureSet = param(
        FeatureSet.RGBD, group="vrv",
        doc="Candidate features: depth only (D and depth bands), or depth bands plus depth±colour combinations.",
    )
    bins: int = param(
        32, lo=4, hi=128, step=1, unit="bins", symbol="2^b", group="vrv",
        doc="Histogram bins per feature. More: finer models, noisier with small boxes.",
    )
    n_selected: int = param(
        5, lo=1, hi=60, step=1, unit="features", symbol="N", group="vrv",
        doc="Features kept after ranking; each runs one mean shift, fused by the median. Must not exceed "
        "the number of candidates (8 for depth, 60 for rgbd).",
    )
    delta: float = param(
        0.001, lo=1e-8, hi=0.1, step=0.0005, symbol="δ", group="vrv",
        doc="Floor on histogram probabilities in L = log(max(p,δ)/max(q,δ)). Larger: weaker, bounded "
        "log-likelihoods (|L| <= log(1/δ)).",
    )
    variance_floor: float = param(
        1e-6, lo=1e-12, hi=1.0, unit="nat²", symbol="ε", group="vrv",
        doc="Added to var(L;p)+var(L;q) in the variance ratio so a perfectly separating feature stays finite.",
    )
    hist_smoothing_bins: float = param(
        1.0, lo=0.0, hi=8.0, step=0.25, unit="bins", symbol="σ_h", group="vrv",
        doc="Standard deviation of the Gaussian that smooths every object and background histogram across "
        "neighbouring bins (0 = none). Kinect depth comes in discrete steps, so a flat target fills a few "
        "isolated bins that move between frames; smoothing lets a pixel one bin off still count as object.",
    )
    weight_saturation: float = param(
        1.0, lo=0.05, hi=20.0, step=0.05, unit="nat", symbol="L_sat", group="vrv",
        doc="Log-likelihood at which a pixel's mean-shift weight saturates: weight = min(max(L, 0), L_sat) / "
        "L_sat. At log(1/δ) ≈ 6.9 or above, the weight is proportional to L (Collins); smaller values weigh "
        "every clearly-object pixel alike, so the window centres on the whole object rather than on its "
        "most typical bins.",
    )
    rerank_every: int = param(
        10, lo=1, hi=10000, step=1, unit="frames", symbol="k", group="vrv",
        doc="Re-rank the candidates every k frames (only on frames with a measurement). Smaller: adapts "
        "faster to appearance change, drifts sooner.",
    )
    anchor_weight: float = param(
        0.5, lo=0.0, hi=1.0, step=0.05, symbol="a", group="vrv",
        doc="Weight of the first frame's object histogram in the object model p = a·p_first + (1−a)·p_now "
        "(Collins: 0.5). 1: never adapt; 0: no anchor, drifts.",
    )
    ring_area_factor: float = param(
        1.0, lo=0.25, hi=4.0, step=0.05, unit="× box area", group="vrv",
        doc="Area of the background ring around the box (the box scaled by sqrt(1 + factor)), as a multiple "
        "of the box area. 1 = equal areas.",
    )
    search_factor: float = param(
        2.5, lo=1.0, hi=8.0, step=0.1, unit="× box side", group="vrv",
        doc="Side of the search region (enhanced, back-projected and searched) as a multiple of the box side, "
        "centred on the prediction. Larger: survives larger prediction errors, costs more. Must be at least "
        "sqrt(1 + ring_area_factor) so the ring fits.",
    )
    meanshift_max_iter: int = param(
        10, lo=1, hi=100, step=1, unit="iterations", group="vrv",
        doc="Mean-shift iteration limit per feature.",
    )
    meanshift_eps_px: float = param(
        1.0, lo=0.01, hi=10.0, step=0.1, unit="px", symbol="ε_ms", group="vrv",
        doc="Mean shift stops when the window moves less than this.",
    )
    rank_stride_px: int = param(
        2, lo=1, hi=8, step=1, unit="px", group="vrv",
        doc="Pixel stride of the ranking histograms and the target-depth median (2 = every other row and "
        "column, a quarter of the pixels). Larger: cheaper re-ranking, noisier histograms on small boxes.",
    )
    max_rank_px: int = param(
        10000, lo=0, hi=1_000_000, step=1000, unit="px", group="vrv",
        doc="Most pixels (object box and ring) a re-ranking reads: a larger box is sampled more sparsely "
        "than rank_stride_px so its cost stays bounded. 0: no bound. The synthetic targets stay under it.",
    )
    max_region_px: int = param(
        40000, lo=1000, hi=400000, step=1000, unit="px", group="vrv",
        doc="Largest number of pixels the search region is processed at: a bigger region (a big box) is "
        "sampled every s-th row and column, s = ceil(sqrt(area / max_region_px)), so the cost per frame "
        "stays bounded. Larger: finer mean shift on big targets, slower.",
    )
    min_valid_fraction: float = param(
        0.02, lo=0.0, hi=1.0, step=0.01, group="vrv",
        doc="Minimum fraction of the search region with a depth reading for a measurement; below it the "
        "box is the Kalman prediction.",
    )
    depth_hist_bins: int = param(
        32, lo=2, hi=255, step=1, unit="bins", group="vrv",
        doc="Bins of the reported target depth histogram (VRVDetail.depth_hist: the inverted 8-bit depth over "
        "the working range, before equalisation, valid pixels only).",
    )
    kalman: KalmanParams = param(KalmanParams(), doc="Constant-velocity filter of the box centre (α, β fixed at its defaults).")

    def __post_init__(self) -> None:
        validate(self)
        available = len(candidate_features(self.features))
        if self.n_selected > available:
            raise ValueError(
                f"VRVParams.n_selected: expected <= {available} (candidates in feature set "
                f"{self.features.value!r}), got {self.n_selected}"
            )
        ring_scale = float(np.sqrt(1.0 + self.ring_area_factor))
        if self.search_factor < ring_scale:
            raise ValueError(
                f"VRVParams.search_factor: expected >= sqrt(1 + ring_area_factor) = {ring_scale:.3f} so the "
                f"background ring fits in the search region, got {self.search_factor}"
            )


@dataclass(frozen=True)
class VRVDetail:
    """What VR-V reports each frame (the ``detail`` of its StepResult)."""

    position_xy: tuple[float, float] | None
    """Median of the mean-shift window centres, px; None = no measurement this frame."""
    predicted_xy: tuple[float, float]
    """Kalman prior of the box centre, px."""
    box_xywh: BoxXYWH
    """The box reported: corrected centre (or the prediction), current size."""
    features: tuple[str, ...]
    """Names of the selected features, best first."""
    variance_ratios: tuple[float, ...]
    """Their variance ratios at the last ranking."""
    depth_hist: np.ndarray
    """float32 histogram (sum 1; all zeros when the box has no reading) of the box's depth, valid pixels
    only, on the enhancement's inverted 8-bit grey over the working range — *before* equalisation.
    Compare frames with cv2.compareHist(..., cv2.HISTCMP_BHATTACHARYYA) (0 = identical). Not the
    equalised grey: per-frame equalisation moves a fixed depth's grey with the region's content, and
    on the synthetic scenarios (150 frames, seed 0) consecutive equalised histograms of a steadily
    tracked target differ by a median 0.56–0.68, against 0.01–0.02 here (occlusions: up to 0.83–1.0)."""
    target_depth_m: float | None
    """Median valid depth in the box, m; None when the box has no reading."""
    valid_fraction: float
    """Fraction of the box's pixels with a depth reading (pixels off the image count as none)."""
    no_measurement: bool
    """True when the box is the prediction only (``position_xy`` is None)."""
    reranked: bool
    """True when the features were re-ranked on this frame."""




class VRVTracker(Tracker):
    """VR-V mean-shift tracker on enhanced depth with Kalman prediction. Deterministic (seed unused)."""

    name = "vrv"

    def __init__(self, params: VRVParams, seed: int = 0) -> None:
        self.params = params
        self.candidates = candidate_features(params.features)
        self.bank = FeatureBank(self.candidates, params.bins)
        self._smooth = smoothing_matrix(params.bins, params.hist_smoothing_bins)
        self._criteria = (
            cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT,
            params.meanshift_max_iter,
            params.meanshift_eps_px,
        )
        # uint8 weight = round(255 · min(max(L, 0), L_sat) / L_sat); L can never exceed log(1/δ).
        self._saturation = min(params.weight_saturation, float(np.log(1.0 / params.delta)))
        self._kf: CentreKalman | None = None
        #: Whether VRVDetail.depth_hist is computed (else it is empty): a caller that never reads it
        #: (``rgbd`` keeps its own metric histogram) saves a quantisation and a histogram per frame.
        self.report_depth_hist = True

    # ----------------------------------------------------------------------------------- public API
    def init(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, box_xywh: BoxXYWH) -> StepResult:
        depth = self._check_frame(colour_bgr, depth_m)
        box = BoxXYWH(*box_xywh).validate("vrv initial box")
        rows, cols = box_slices(box, depth.shape[1], depth.shape[0])
        if rows.start == rows.stop or cols.start == cols.stop:
            raise ValueError(f"vrv initial box: expected it to overlap the {depth.shape[1]}×{depth.shape[0]} image, got {tuple(box)}")
        self._shape = depth.shape
        self._size = (box.w, box.h)
        self._range = self.params.enhance.working_range(depth, box)
        self._kf = CentreKalman(self.params.kalman, box.centre)
        self._since_rank = 0
        self._p_first: np.ndarray | None = None
        self._weights: WeightLUTs | None = None  # the selected features' weight LUTs (set by a ranking)
        self._vr: tuple[float, ...] = ()
        self._rank_due = True
        self._lut: np.ndarray | None = None
        if self.params.enhance.freeze_lut:
            self._learn_lut(depth, box.centre)
        full = self._full_enhanced(depth)
        region = self._region(colour_bgr, depth, box.centre, full)
        reranked = self._rerank(region, box)
        detail = self._detail(depth, box, box.centre, box.centre, reranked)
        return StepResult(box, score=None, detail=detail)

    def step(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None) -> StepResult:
        if self._kf is None:
            raise RuntimeError("vrv: step() before init()")
        depth = self._check_frame(colour_bgr, depth_m)
        if depth.shape != self._shape:
            raise ValueError(f"vrv: depth image changed size from {self._shape} to {depth.shape}")
        self._since_rank += 1
        predicted = self._keep_in_image(self._kf.predict())
        if self.params.enhance.freeze_lut and self._lut is None:
            self._learn_lut(depth, predicted)
        full = self._full_enhanced(depth)
        region = self._region(colour_bgr, depth, predicted, full)
        measured, score = self._measure(region, predicted)
        centre = self._kf.correct(measured) if measured is not None else predicted
        box = BoxXYWH.from_centre(centre[0], centre[1], *self._size)
        reranked = False
        if measured is not None and (self._rank_due or self._since_rank >= self.params.rerank_every):
            # Rank where the target now is: a fresh region centred on the corrected box, so the ring
            # geometry and the equalised context match the first frame's.
            reranked = self._rerank(self._region(colour_bgr, depth, centre, full), box)
        elif self._p_first is None:
            # No model yet (the initial box had no depth reading): learn it where the target is expected.
            reranked = self._rerank(region, box)
        detail = self._detail(depth, box, measured, predicted, reranked)
        return StepResult(box, score=score, detail=detail)

    def reset(self, position_xy: tuple[float, float]) -> None:
        """Re-centre on ``position_xy`` (the feedback strategy's "Reset VR-V"): Kalman restarts there with
        zero velocity, and the features are re-ranked at the next frame with a measurement."""
        if self._kf is None:
            raise RuntimeError("vrv: reset() before init()")
        x, y = float(position_xy[0]), float(position_xy[1])
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ValueError(f"vrv reset: expected a finite centre, got {position_xy}")
        self._kf.reset((x, y))
        self._rank_due = True

    def resize(self, w: float, h: float) -> None:
        """Change the box size (px), keeping its centre; the models are normalised histograms, so they carry over."""
        BoxXYWH(0.0, 0.0, float(w), float(h)).validate("vrv resize")
        self._size = (float(w), float(h))

    @property
    def working_range_m(self) -> tuple[float, float]:
        """(near, far) depth range used for enhancement, m (fixed at init)."""
        return self._range

    # ------------------------------------------------------------------------------------ internals
    @staticmethod
    def _check_frame(colour_bgr: np.ndarray, depth_m: np.ndarray | None) -> np.ndarray:
        if depth_m is None:
            raise ValueError("vrv: needs a depth image (depth_m is None); it tracks depth, not colour alone")
        depth = check_depth(depth_m, "vrv depth_m")
        if (
            not isinstance(colour_bgr, np.ndarray)
            or colour_bgr.dtype != np.uint8
            or colour_bgr.shape != depth.shape + (3,)
        ):
            raise ValueError(
                f"vrv colour_bgr: expected H×W×3 uint8 matching depth {depth.shape}, got "
                f"{getattr(colour_bgr, 'dtype', type(colour_bgr).__name__)}{getattr(colour_bgr, 'shape', '')}"
            )
        return depth

    def _keep_in_image(self, xy: tuple[float, float]) -> tuple[float, float]:
        assert self._kf is not None
        h, w = self._shape
        cx, cy = min(max(float(xy[0]), 0.0), w - 1.0), min(max(float(xy[1]), 0.0), h - 1.0)
        if (cx, cy) != xy:
            self._kf.reset((cx, cy))
        return (cx, cy)

    def _learn_lut(self, depth: np.ndarray, centre: tuple[float, float]) -> None:
        """The frozen equalisation LUT, from the search region (or whole frame) of the first frame with a
        reading there: a LUT learned from no readings would map every later reading to grey 0."""
        levels = self.params.enhance.levels
        where = depth if self.params.enhance.equalise_region is EqualiseRegion.FRAME else depth[self._search_slices(centre)]
        fine, mask = fine_levels_masked(where, *self._range, levels)
        self._lut = lut_masked(fine, mask, levels) if mask.any() else None

    def _full_enhanced(self, depth: np.ndarray) -> np.ndarray | None:
        """The whole frame's enhanced grey, when it is re-equalised every frame (FRAME and not frozen)."""
        e = self.params.enhance
        if e.equalise_region is EqualiseRegion.FRAME and not e.freeze_lut:
            return enhance_masked(depth, *self._range, self.params.enhance.levels)[0]
        return None

    def _search_slices(self, centre: tuple[float, float]) -> tuple[slice, slice]:
        s = self.params.search_factor
        area = BoxXYWH.from_centre(centre[0], centre[1], self._size[0] * s, self._size[1] * s)
        return box_slices(area, self._shape[1], self._shape[0])

    def _region(
        self,
        colour_bgr: np.ndarray,
        depth: np.ndarray,
        centre: tuple[float, float],
        full: np.ndarray | None,
    ) -> SearchRegion:
        """The search region (box × search_factor) around ``centre``, enhanced."""
        rows, cols = self._search_slices(centre)
        # Sample a large region sparsely so its cost stays bounded (max_region_px).
        stride = grid_step((rows.stop - rows.start) * (cols.stop - cols.start), self.params.max_region_px)
        sub = (slice(rows.start, rows.stop, stride), slice(cols.start, cols.stop, stride))
        levels = self.params.enhance.levels
        fine, mask = fine_levels_masked(depth[sub], *self._range, levels)
        if full is not None:
            grey = np.ascontiguousarray(full[sub])
        elif self.params.enhance.freeze_lut and self._lut is not None:
            grey = apply_lut(fine, mask, self._lut)
        else:
            grey = equalise_masked(fine, mask, levels)
        return SearchRegion(cols.start, rows.start, stride, grey, mask, colour_bgr[sub])

    def _rerank(self, region: SearchRegion, box: BoxXYWH) -> bool:
        """Rank all candidates at ``box``; keep the top N and their weight LUTs. False if the box or ring has no depth."""
        p = self.params
        ring_scale = float(np.sqrt(1.0 + p.ring_area_factor))
        outer_box = BoxXYWH.from_centre(*box.centre, box.w * ring_scale, box.h * ring_scale)
        o_rows, o_cols = region.slices(outer_box)
        i_rows, i_cols = region.slices(box)
        inner = np.zeros((o_rows.stop - o_rows.start, o_cols.stop - o_cols.start), bool)
        inner[i_rows.start - o_rows.start : i_rows.stop - o_rows.start, i_cols.start - o_cols.start : i_cols.stop - o_cols.start] = True
        step = max(1, round(p.rank_stride_px / region.stride))  # rank_stride_px is in frame pixels
        step = max(step, grid_step((o_rows.stop - o_rows.start) * (o_cols.stop - o_cols.start), p.max_rank_px))
        sub = (slice(o_rows.start, o_rows.stop, step), slice(o_cols.start, o_cols.stop, step))
        grey = np.ascontiguousarray(region.grey[sub])
        valid = region.mask[sub].ravel() > 0
        inner = inner[::step, ::step].ravel()
        obj, ring = valid & inner, valid & ~inner
        if not obj.any() or not ring.any():
            return False
        bins_kp = self.bank.all_bins(region.colour[sub], grey)
        both = class_histograms(bins_kp, obj.astype(np.intp) + 2 * ring, 2, p.bins)
        # Smooth as one 2-D product: a stacked (K, 2, bins) @ S loops in Python-level slices, ~100× slower.
        both = (both.reshape(-1, p.bins) @ self._smooth).reshape(both.shape)
        p_now, q_now = both[:, 0], both[:, 1]
        if self._p_first is None:
            self._p_first = p_now
        model = p.anchor_weight * self._p_first + (1.0 - p.anchor_weight) * p_now
        order, vr = rank_features(model, q_now, p)
        ll = np.clip(log_likelihood(model[order], q_now[order], p.delta), 0.0, self._saturation)
        self._weights = WeightLUTs(self.bank, order, np.rint(ll * (255.0 / self._saturation)).astype(np.uint8))
        self._vr = tuple(float(vr[i]) for i in order)
        self._since_rank = 0
        self._rank_due = False
        return True

    def _measure(
        self, region: SearchRegion, predicted: tuple[float, float]
    ) -> tuple[tuple[float, float] | None, float | None]:
        """Median of the N mean-shift estimates from ``predicted``, and the mean window weight in [0, 1]."""
        h, w = region.grey.shape
        if self._weights is None or h == 0 or w == 0:
            return None, None
        if cv2.countNonZero(region.mask) < self.params.min_valid_fraction * h * w:
            return None, None
        return mean_shift(region, self._weights.images(region), predicted, self._size, self._criteria)

    def _detail(
        self,
        depth: np.ndarray,
        box: BoxXYWH,
        measured: tuple[float, float] | None,
        predicted: tuple[float, float],
        reranked: bool,
    ) -> VRVDetail:
        f_rows, f_cols = box_slices(box, depth.shape[1], depth.shape[0])
        box_depth = depth[f_rows, f_cols]
        nb = self.params.depth_hist_bins
        hist = np.zeros(nb if self.report_depth_hist else 0, np.float32)
        n_valid = 0
        if box_depth.size and not self.report_depth_hist:
            d32 = box_depth if box_depth.dtype == np.float32 else box_depth.astype(np.float32)
            valid = cv2.compare(d32, 0.0, cv2.CMP_GT)  # type: ignore[call-overload]  # quantise_masked's mask, alone
            n_valid = cv2.countNonZero(valid)
        elif box_depth.size:  # the centre is kept in the image, but a 1-px sliver can round away
            inverted, mask = quantise_masked(box_depth, *self._range)
            n_valid = cv2.countNonZero(mask)
            if n_valid:
                hist = cv2.calcHist([inverted], [0], mask, [nb], [0, 256]).ravel() / np.float32(n_valid)
        stride = self.params.rank_stride_px
        box_px = max(round(box.w) * round(box.h), 1)
        return VRVDetail(
            position_xy=measured,
            predicted_xy=predicted,
            box_xywh=box,
            features=tuple(self.candidates[i].name for i in self._weights.selected) if self._weights else (),
            variance_ratios=self._vr,
            depth_hist=hist,
            target_depth_m=median_valid_depth(box_depth[::stride, ::stride]) if n_valid else None,
            valid_fraction=min(n_valid / box_px, 1.0),
            no_measurement=measured is None,
            reranked=reranked,
        )


register(
    TrackerSpec(
        name="vrv",
        summary="VR-V: variance-ratio feature selection + mean shift on enhanced Kinect depth, Kalman-predicted",
        params_type=VRVParams,
        factory=VRVTracker,
        uses_depth=True,
        randomised=False,
        presets={
            "default": VRVParams(),
            "depth-only": VRVParams(features=FeatureSet.DEPTH),
            "paper-kinect": VRVParams(
                features=FeatureSet.DEPTH,
                enhance=DepthEnhanceParams(auto_range=False, near_m=1.0, far_m=1.5, equalise_region=EqualiseRegion.FRAME),
            ),
        },
    )
)
