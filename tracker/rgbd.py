"""``rgbd``: the paper's RGB-D tracker — improved CT on colour and VR-V on depth, fused by Table 1.

Pan, Shi, Guo, Sensors 2015, Section 3 (Figure 4). Per frame n+1:

1. CT (``ct-kalman``) runs with the controls the previous frame's feedback chose — sampling radius γ,
   Kalman noise multipliers α, β, candidate count — and *without* updating its classifier;
   VR-V runs on the depth image.
2. The measures d_CD = |I_C(n+1) − I_D(n+1)| (CT's detection vs. VR-V's mean-shift position),
   d_D = |I_D(n+1) − I_D(n)| and s_hist (Bhattacharyya distance of VR-V's consecutive target depth
   histograms) land in one of the 18 cells of :data:`tracker.feedback.POLICY`.
3. The row that fires and the state machine (:mod:`tracker.feedback`) decide this frame's actions:
   update CT's classifier at the new box *now* (so an occlusion detected on frame n+1 is never learnt
   on frame n+1), reset VR-V to I_C(n+1), and the next frame's γ, α, β; or — rows 6, 9 — lose the
   target: report it absent, freeze the classifier, widen the search around where it was last seen,
   and re-initialise both trackers when the recovery test passes.

Beyond the paper (each switchable; the ``paper`` preset turns all of them off):

* **Scale from depth.** A pinhole camera images an object of fixed size at a size ∝ 1/depth, so the
  box is ``w0·z0/z`` × ``h0·z0/z`` with z the VR-V target depth, smoothed (EMA over frames whose row
  updates the classifier, i.e. frames where the depth is the target's and not an occluder's) and
  clamped. CT and VR-V are resized together when the scale moved by ``scale_step``.
* **s_hist on metric depth.** The target depth histogram is taken on raw metres around the smoothed
  target depth (:func:`target_depth_hist`), not on VR-V's equalised grey, whose bins move with the
  search region. Compared with frame n as printed (``HistReference.PREVIOUS``, default) or with a
  running model (``MODEL``).
* **Failure on CT's score** (``score_failure``, off by default): a full occlusion VR-V follows
  smoothly never reaches rows 6/9, but CT's best score drops below zero (its best candidate looks
  like background). It also fires on a real target that turns (UvA turntable: SR 86 % → 100 % without).
* **VR-V as CT's reference** (``search_at_vrv``): while lost, or when d_CD ≥ ``search_at_vrv_px``,
  CT's classifier also scores candidates around VR-V's position and keeps the better match — this
  is how a target that left the view is found where it comes back. And the mirror of rows 4/5
  (``ct_reset_frames``): after that many row-3 frames in a row (VR-V and the histogram steady, CT far
  away) CT is re-learnt at VR-V's position.
* **VR-V fused into CT's Kalman filter** (``fuse_vrv``): on frames whose row updates the classifier
  with VR-V and the depth histogram steady, VR-V's position is a second measurement of CT's filter,
  so the output sits between the two trackers (the paper outputs CT's). On ``approach`` CT's box
  crept 10–18 px off the target while VR-V stayed within 2 px (SR 95.3 → 100 over 5 seeds).
* **VR-V on an occluder** (``vrv_surface_check``): while tracking, VR-V's target depth
  ``depth_gate_m`` or more in front of the target's means VR-V has jumped onto something nearer. If
  CT's box still holds the target's surface (``vrv_surface_fill`` of its readings) VR-V is reset to
  I_C(n+1) before the measures are taken and the classifier skips the frame (on ``glove1`` a board
  sliding in made row 6 fire while the glove was fully visible); if not, an occluder has taken both
  boxes and the frame is a failure whatever its row (on ``note`` the board otherwise pulls both
  trackers along and the classifier learns it).
* **Recovery by depth** (``recover_by_depth``, ``recover_depth_search``): while lost, the depth
  profile (histogram centred on the box's own target-depth surface, :meth:`RGBDTracker._profile`,
  without readings in front of it: ``profile_ignore_nearer``) at CT's detection, at VR-V's position
  and at the frame's ``recover_depth_peaks`` densest boxes of target-depth readings is compared with
  a running model of the profiles of steady pre-loss frames; a match re-initialises both trackers
  there. The frozen classifier also searches around those boxes, so the CT-score test can pass
  where the target's depth is. On ``glove1`` VR-V follows the occluder away and the
  frozen classifier scores the reappeared glove as background, so agreement alone took 30–97 frames;
  by depth it takes 8. On ``note`` VR-V and CT's wide search follow the occluder off to the right;
  without the search at the densest box 3 of 5 seeds never re-acquire (SR 51 %), with it all do in
  6–7 frames. On ``glove2`` (out of view) CT's lost search drifts away from where the glove comes
  back (60 frames); the densest target-depth box finds it in 4–5.
* **What a lost frame reports** (``coast_frames``, ``report_recovering``; :class:`tracker.feedback.Report`
  in the record): the paper reports nothing from the failure on. An occluder that takes VR-V
  usually arrives while most of the target is still visible, and CT is still on it: for up to
  ``coast_frames`` frames the last well-tracked box is reported while ``coast_fill_min`` of its
  readings are at the target's depth, then absent. While RECOVERING (evidence, not yet confirmed)
  the box where the evidence is is reported; only confirmation re-initialises the trackers. On
  ``glove1`` (5 seeds) SR 89.8 → 90.7 %, re-acquisition 5–6 → 4–5 frames; on ``note`` 98.2 → 98.7 %;
  ``glove2`` and the UvA sequence unchanged.
* **Recovery by CT score**, **failure confirmation**, a 4-frame hold and the wider/denser lost search are
  parameters of :class:`tracker.feedback.FeedbackParams` with the paper's behaviour as one setting.

Defaults of λ0, λ1, ε0, δ0, δ1 (the paper gives none) come from a one-at-a-time sweep on the five
synthetic scenarios (200 frames, 2 seeds; mean SR): λ1 was the only boundary that mattered
(20 px: 87 %, 30: 84 %, 45: 76 %, 60: 71 %); λ0 ∈ {6, 10, 15}, ε0 ∈ {25, 40}, δ0 ∈ {0.15, 0.25,
0.35} and δ1 ∈ {0.35, 0.5} moved the mean by < 1 point; ε0 = 10 cost 7 points (VR-V's ordinary
frame-to-frame steps then count as jumps and reset it). A second round with ``ct_reset_frames``:
λ1 = 20 → 88.8 %, 30 → 77.3 %, (λ0, λ1) = (8, 15) → 85.9 %; λ1 = 20 without the CT reset → 69.6 %.
A third round on the tracker as it is now (full length, 5 seeds, synthetic mean; real UvA sequence
in brackets): λ1 = 15 / 20 / 25 / 30 → 96.9 / 96.9 / 96.9 / 97.2 % (100 % each), so λ1 = 30: at
20 px seed 4 of ``glove2`` loses the glove again as it comes back (90 against 98 %). In that
round, at λ1 = 20, ``depth_gate_m`` = 0.2 / 0.3 / 0.4 → 96.9 / 96.9 / 91.5 % (glove1's boards are
0.3–0.55 m in front of the glove: a wider gate lets the board pass for the target).

The result's ``detail`` is a :class:`tracker.feedback.FeedbackRecord`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TypeVar

import cv2
import numpy as np

from tracker.ct import CTParams, GreyConversion, to_grey
from tracker.depth import box_slices, grid_step
from tracker.ct_kalman import CTControls, CTKalmanParams, CTKalmanTracker
from tracker.feedback import (
    Actions,
    Event,
    Evidence,
    FeedbackParams,
    HistReference,
    FeedbackRecord,
    MachineState,
    Mode,
    Report,
    actions_for,
    cell_of,
    holding,
    next_state,
    row_for,
)
from tracker.params import param, validate
from tracker.registry import TrackerSpec, register
from tracker.stats import median
from tracker.types import BoxXYWH, StepResult, Tracker
from tracker.vrv import FeatureSet, VRVDetail, VRVParams, VRVTracker

T = TypeVar("T")

# Before the first decision: Table 1's row 1 (base radius and noise, update, report).
_START = Actions(1.0, 1.0, 1.0, 1.0, True, False, False, True)


@dataclass(frozen=True)
class RGBDParams:
    """The composed tracker: improved CT, VR-V and the feedback between them.

    γ0 (Table 1's base sampling radius) is ``ct_kalman.ct.search_radius_px`` and the base candidate
    count ``ct_kalman.n_candidates``; the base α, β are ``ct_kalman.kalman.alpha/beta``.
    """

    ct_kalman: CTKalmanParams = param(
        CTKalmanParams(ct=CTParams(search_radius_px=25.0)), group="ct",
        # γ0 = 25 px (CT's own default), not the paper's 50: Table 1 widens it to 1.5γ0 or more
        # whenever the trackers disagree, and at 50 px CT jumps to distractors on `book` (see the sweep).
        doc="Improved CT (CT + Kalman) on the colour image; its search_radius_px is Table 1's γ0.",
    )
    vrv: VRVParams = param(VRVParams(), group="vrv", doc="VR-V mean-shift tracker on the enhanced depth image.")
    feedback: FeedbackParams = param(FeedbackParams(), group="feedback",
                                     doc="Table 1's boundaries, actions, lost handling and depth scale.")

    def __post_init__(self) -> None:
        validate(self)


def _dist(a: tuple[float, float] | None, b: tuple[float, float] | None) -> float | None:
    if a is None or b is None:
        return None
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _ema(old: T | None, new: T, rate: float) -> T:
    """Exponential moving average (floats or histograms); the first value starts it."""
    return new if old is None else (1.0 - rate) * old + rate * new


def target_depth_hist(
    depth_m: np.ndarray, box: BoxXYWH, lo_m: float, n_bins: int, bin_m: float, max_readings: int = 0,
) -> np.ndarray | None:
    """Normalised float32 histogram of the depth readings in ``box`` on the grid lo_m + k·bin_m.

    Raw metres rather than VR-V's ``depth_hist``: when this was written that histogram was on the
    equalised grey, recomputed over a moving search region, so the same surface landed in different
    bins from frame to frame and consecutive Bhattacharyya distances of a static target reached
    0.4–0.9; on a metric grid they stay below 0.05 while an occluder's arrival gives 0.3–0.7
    (measured on ``note``). Readings off the grid go to its end bins. None when the box has no reading.
    """
    return _hist_of(box_readings(depth_m, box, max_readings), lo_m, n_bins, bin_m)


def box_readings(depth_m: np.ndarray, box: BoxXYWH, max_readings: int = 0) -> np.ndarray:
    """The valid depth readings (m, > 0) inside ``box``, flattened; with ``max_readings`` > 0 a box
    of more pixels is read on the grid of every k-th row and column that keeps it under that."""
    rows, cols = box_slices(box, depth_m.shape[1], depth_m.shape[0])
    sub = depth_m[rows, cols]
    k = grid_step(sub.size, max_readings)
    if k > 1:
        sub = sub[k // 2 :: k, k // 2 :: k]  # grid centred in its cells, not pinned to the box's top-left edge
    return sub[sub > 0.0]


def _hist_of(readings: np.ndarray, lo_m: float, n_bins: int, bin_m: float) -> np.ndarray | None:
    if readings.size == 0:
        return None
    # Clamped before truncation (the same bins as truncating, then clipping the index): float32 ufuncs
    # with out= skip np.clip's wrapper and the int64 temporaries, 1.7 % of a tracked frame.
    q = (readings - lo_m) / bin_m
    np.maximum(q, 0.0, out=q)
    np.minimum(q, n_bins - 1, out=q)
    hist = np.bincount(q.astype(np.intp), minlength=n_bins).astype(np.float32)
    return hist / np.float32(readings.size)


class RGBDTracker(Tracker):
    """CT + VR-V + Table 1 feedback. Create through ``registry.create("rgbd", ...)``."""

    name = "rgbd"

    def __init__(self, params: RGBDParams, seed: int = 0) -> None:
        self.params = params
        self.ct = CTKalmanTracker(params.ct_kalman, seed)
        self.vrv = VRVTracker(params.vrv, seed)
        self._initialised = False

    # --- helpers ----------------------------------------------------------------------------------
    def _controls(self, actions: Actions) -> CTControls:
        kp = self.params.ct_kalman
        return CTControls(
            radius_px=kp.ct.search_radius_px * actions.radius_factor,
            alpha=kp.kalman.alpha * actions.alpha_factor,
            beta=kp.kalman.beta * actions.beta_factor,
            n_candidates=min(kp.table_size, max(1, int(round(kp.n_candidates * actions.candidates_factor)))),
            # The classifier update is decided by *this* frame's row, after both trackers ran.
            update_classifier=False,
        )

    def _box_at(self, xy: tuple[float, float]) -> BoxXYWH:
        w, h = self.ct.core.box_size
        return BoxXYWH.from_centre(xy[0], xy[1], float(w), float(h)).clipped_to(self._frame_w, self._frame_h)

    def _apply_scale(self) -> None:
        """Box ∝ 1/depth (module docstring); resizes CT and VR-V when the scale moved by scale_step."""
        fb = self.params.feedback
        if not fb.scale_from_depth or self._depth_smooth is None or self._depth0 is None:
            return
        scale = min(max(self._depth0 / self._depth_smooth, fb.scale_min), fb.scale_max)
        if abs(scale / self._scale - 1.0) < fb.scale_step:
            return
        w0, h0 = self._size0
        w = min(max(w0 * scale, _MIN_SIDE_PX), self._frame_w - 1.0)
        h = min(max(h0 * scale, _MIN_SIDE_PX), self._frame_h - 1.0)
        self.ct.core.resize(w, h)
        self.vrv.resize(*self.ct.core.box_size)
        self._scale = scale

    # --- Tracker API ------------------------------------------------------------------------------
    def init(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, box_xywh: BoxXYWH) -> StepResult:
        if depth_m is None:
            raise ValueError("rgbd: needs a depth image (depth_m is None); use ct-kalman for colour-only data")
        box = BoxXYWH(*box_xywh).validate("rgbd initial box")
        self._frame_h, self._frame_w = colour_bgr.shape[:2]
        self.ct.init(colour_bgr, depth_m, box)
        vdet = self.vrv.init(colour_bgr, depth_m, box).detail
        self._size0 = (box.w, box.h)
        self._scale = 1.0
        self._depth0: float | None = vdet.target_depth_m
        self._depth_smooth: float | None = self._depth0
        self._depth_at_loss: float | None = self._depth0
        self._prev_vrv_xy: tuple[float, float] | None = box.centre
        fb = self.params.feedback
        self._n_bins = max(2, int(math.ceil(2.0 * fb.hist_margin_m / fb.hist_bin_m)))
        self._ref_hist: np.ndarray | None = self._hist(depth_m, box)
        # The last histogram a trusted (classifier-updating) frame saw: the depth recovery's reference.
        self._good_hist: np.ndarray | None = self._profile(depth_m, box)
        self._state = MachineState()
        self._actions = _START
        self._prev_row: int | None = None
        # Reference CT score: the classifier's response at the initial box, refined over row-1 frames.
        self._ref_score: float | None = self._score_at(to_grey(colour_bgr, self.params.ct_kalman.ct.grey), box)
        self._last_good_xy = box.centre
        self._ct_far_streak = 0
        self._initialised = True
        return StepResult(box)

    def _score_at(self, grey: np.ndarray, box: BoxXYWH) -> float:
        """CT's classifier response at ``box`` (its top-left, rounded)."""
        return self.ct.core.detect(grey, np.array([[int(round(box.x)), int(round(box.y))]]))[1]

    def _hist(self, depth_m: np.ndarray, box: BoxXYWH) -> np.ndarray | None:
        # The grid is centred on the smoothed target depth, so a target moving in depth keeps its
        # histogram (a fixed grid would see every approach as an occlusion and freeze the model).
        centre = self._depth_smooth if self._depth_smooth is not None else 0.0
        fb = self.params.feedback
        lo = centre - fb.hist_margin_m
        return target_depth_hist(depth_m, box, lo, self._n_bins, fb.hist_bin_m, fb.max_box_readings)

    def _at_target_depth(self, depth_m: np.ndarray) -> np.ndarray:
        """Mask of the readings within ``depth_gate_m`` of the smoothed target depth (set)."""
        assert self._depth_smooth is not None
        return np.abs(depth_m - np.float32(self._depth_smooth)) < self.params.feedback.depth_gate_m

    def _profile(self, depth_m: np.ndarray, box: BoxXYWH) -> np.ndarray | None:
        """The box's depth histogram on a grid centred on its own target-depth surface (the median of
        its readings within ``depth_gate_m`` of the smoothed target depth): the recovery test's
        measure. Centred on the target's depth, not on a fixed grid, a target back 3 cm nearer keeps
        its profile; on the fixed grid of :meth:`_hist` that shift moved mass between the 10 cm bins
        and the Bhattacharyya distance of the reappeared target reached 0.25–0.35 (`note`, `glove1`).

        With ``profile_ignore_nearer`` readings more than ``depth_gate_m`` in front of that surface
        (an occluder still covering part of the box) are left out, so a target coming out from behind
        an occluder matches its model before the occluder has left the box. None when the box has no
        reading near the target depth or fewer than ``recover_fill_min`` of its readings are: a box
        that is mostly occluder or background is no evidence of the target."""
        if self._depth_smooth is None:
            return None
        fb = self.params.feedback
        readings = box_readings(depth_m, box, self.params.feedback.max_box_readings)
        near = readings[self._at_target_depth(readings)]
        if near.size == 0 or near.size < fb.recover_fill_min * readings.size:
            return None
        surface = median(near)
        if fb.profile_ignore_nearer:
            readings = readings[readings > np.float32(surface - fb.depth_gate_m)]
        # The surface's depth at the middle of a bin, not on an edge, where noise would split it in two.
        lo = surface - fb.hist_bin_m * (self._n_bins // 2 + 0.5)
        return _hist_of(readings, lo, self._n_bins, fb.hist_bin_m)

    def _depth_back_at(
        self, depth_m: np.ndarray, ct_meas: tuple[float, float],
        vrv_xy: tuple[float, float] | None, dense_xys: list[tuple[float, float]],
    ) -> tuple[float, float] | None:
        """While lost (``recover_by_depth``): CT's detection, VR-V's position or one of the densest
        target-depth boxes, whichever has the depth profile (:meth:`_profile`) nearest the pre-loss
        model, if within ``recover_hist_max``; else None."""
        if self._good_hist is None:
            return None
        places = [xy for xy in (ct_meas, vrv_xy) if xy is not None] + dense_xys
        best, best_d = None, self.params.feedback.recover_hist_max
        for xy in places:
            h = self._profile(depth_m, self._box_at(xy))
            if h is None:
                continue
            d = float(cv2.compareHist(self._good_hist, h, cv2.HISTCMP_BHATTACHARYYA))
            if d < best_d:
                best, best_d = xy, d
        return best

    def _densest_at_target_depth(self, depth_m: np.ndarray) -> list[tuple[float, float]]:
        """Centres of the ``recover_depth_peaks`` boxes (current size, not overlapping each other's
        centres) holding the most readings within ``depth_gate_m`` of the target depth, over the whole
        frame, densest first; empty without a target depth or any such reading.

        VR-V follows the occluder and CT's frozen classifier may prefer background, so neither looks
        where the occluder uncovers the target; the target's depth does (its profile then decides).
        More than one peak: the hand holding the target sits at its depth too, and while the target
        is half hidden the hand's box is the densest (`glove1`)."""
        z = self._depth_smooth
        if z is None:
            return []
        mask = self._at_target_depth(depth_m).astype(np.float32)
        w, h = (max(1, int(round(v))) for v in self.ct.core.box_size)
        counts = cv2.boxFilter(mask, -1, (w, h), normalize=False, borderType=cv2.BORDER_CONSTANT)
        peaks: list[tuple[float, float]] = []
        for _ in range(self.params.feedback.recover_depth_peaks):
            _, top, _, (cx, cy) = cv2.minMaxLoc(counts)
            if top <= 0.0:
                break
            peaks.append((float(cx), float(cy)))
            # Suppress centres within one box of this peak: the next peak is another surface.
            counts[max(cy - h, 0) : cy + h + 1, max(cx - w, 0) : cx + w + 1] = 0.0
        return peaks

    def _fill(self, depth_m: np.ndarray, box: BoxXYWH) -> float:
        """The fraction of the box's readings within ``depth_gate_m`` of the target depth (0 without one)."""
        if self._depth_smooth is None:
            return 0.0
        readings = box_readings(depth_m, box, self.params.feedback.max_box_readings)
        return float(np.count_nonzero(self._at_target_depth(readings))) / readings.size if readings.size else 0.0

    def _nearer_than_target(self, depth: float | None) -> bool:
        """``depth`` is ``depth_gate_m`` or more in front of the smoothed target depth (an occluder's)."""
        z = self._depth_smooth
        return depth is not None and z is not None and depth <= z - self.params.feedback.depth_gate_m

    def _surface_check(self, depth_m: np.ndarray, ct_meas: tuple[float, float], vdet: VRVDetail) -> bool | None:
        """``vrv_surface_check``: None unless VR-V's target depth is ``depth_gate_m`` or more *in front
        of* the smoothed target depth — VR-V is on an occluder. Then: does CT's box still hold the
        target's surface (at least ``vrv_surface_fill`` of its readings within the gate)?

        Only nearer surfaces: VR-V's depth is the median of its box, and on a large box with much
        background behind the target (the UvA turntable person, 272×385 px) it flips to the
        background's depth while VR-V is on the target; a test both ways lost the target there on
        frames it held (SR 100 → 78 %)."""
        if vdet.position_xy is None or not self._nearer_than_target(vdet.target_depth_m):
            return None
        return self._fill(depth_m, self._box_at(ct_meas)) >= self.params.feedback.vrv_surface_fill

    def _measure(
        self, ct_meas: tuple[float, float], score: float, vdet: VRVDetail, hist: np.ndarray | None,
        depth_match: bool | None = None, surface_lost: bool = False,
    ) -> tuple[Evidence, float | None]:
        vrv_xy = vdet.position_xy
        s_hist = None
        if hist is not None and self._ref_hist is not None:
            s_hist = float(cv2.compareHist(self._ref_hist, hist, cv2.HISTCMP_BHATTACHARYYA))
        # CT scores are log-likelihood ratios; a ratio to a non-positive reference means nothing.
        ratio = score / self._ref_score if self._ref_score is not None and self._ref_score > 0 else None
        depth_now = vdet.target_depth_m
        depth_ratio = depth_now / self._depth_at_loss if depth_now is not None and self._depth_at_loss else None
        evidence = Evidence(
            d_cd_px=_dist(ct_meas, vrv_xy),
            d_d_px=_dist(vrv_xy, self._prev_vrv_xy),
            s_hist=s_hist,
            depth_ratio=depth_ratio,
            ct_score_ratio=ratio,
            depth_match=depth_match,
            surface_lost=surface_lost,
        )
        return evidence, ratio

    def _search_around(self, grey: np.ndarray, xy: tuple[float, float]) -> tuple[tuple[float, float], float]:
        """CT's classifier over γ0 around ``xy`` (VR-V's position, a depth candidate): best centre and score."""
        kp = self.params.ct_kalman
        gamma0 = kp.ct.search_radius_px
        offsets = self.ct.table.offsets(kp.n_candidates, gamma0 * kp.spread_ratio, gamma0)
        top_left = self._box_at(xy)
        xy0 = np.array([int(round(top_left.x)), int(round(top_left.y))])
        found, score, _ = self.ct.core.detect(grey, xy0 + offsets)
        return found.centre, score

    def step(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None) -> StepResult:
        if not self._initialised:
            raise RuntimeError("rgbd: step() before init()")
        if depth_m is None:
            raise ValueError("rgbd: needs a depth image on every frame (depth_m is None)")
        fb = self.params.feedback
        grey = to_grey(colour_bgr, self.params.ct_kalman.ct.grey)  # once: CT's search, update and probes share it
        cdet = self.ct.step(colour_bgr, depth_m, self._controls(self._actions), grey=grey).detail
        vdet: VRVDetail = self.vrv.step(colour_bgr, depth_m).detail
        ct_meas, ct_xy, score = cdet.measured_xy, cdet.corrected_xy, float(cdet.best_score)
        prev_state = self._state
        vrv_xy = vdet.position_xy
        lost = prev_state.mode is not Mode.TRACKING
        disagree = (d := _dist(ct_meas, vrv_xy)) is not None and d >= fb.search_at_vrv_px
        # Lost with VR-V on a nearer surface (vrv_surface_check): it follows the occluder, and CT's
        # classifier around it would score the occluder. Skipping that search changes no result on
        # any scenario or the UvA sequence and saves a third of the lost-frame probes on glove1.
        on_occluder = lost and fb.vrv_surface_check and self._nearer_than_target(vdet.target_depth_m)
        if fb.search_at_vrv and vrv_xy is not None and (lost or disagree) and not on_occluder:
            # The depth tracker as CT's reference (Section 3.2): let CT's own classifier look where
            # VR-V is, and take that position if it scores higher than CT's own search.
            at_vrv, at_vrv_score = self._search_around(grey, vrv_xy)
            if at_vrv_score > score:
                ct_meas, score = at_vrv, at_vrv_score
                if not lost:
                    ct_xy = at_vrv
                    self.ct.reset_kalman(at_vrv)
        # During the reinit hold no recovery test is taken: the searches for one would be wasted.
        testing = lost and fb.recover_by_depth and not holding(prev_state, fb)
        dense_xys: list[tuple[float, float]] = []
        if testing and fb.recover_depth_search:
            dense_xys = self._densest_at_target_depth(depth_m)
            for dense_xy in dense_xys:
                # The frozen classifier also looks where the target's depth is: on `note` VR-V and CT's
                # wide search follow the occluder while the uncovered target, at the densest
                # target-depth box, scores 0.9 × its reference there (recovery by score).
                at_dense, at_dense_score = self._search_around(grey, dense_xy)
                if at_dense_score > score:
                    ct_meas, score = at_dense, at_dense_score
        vrv_rejected = None
        surface = self._surface_check(depth_m, ct_meas, vdet) if not lost and fb.vrv_surface_check else None
        if surface:
            # VR-V moved onto another surface while CT's box still holds the target's: reset VR-V to
            # I_C(n+1) (Table 1's action for a jumping depth tracker) instead of letting row 6 fire.
            vrv_rejected = vdet.position_xy
            self.vrv.reset(ct_meas)
            vdet = dataclasses.replace(vdet, position_xy=ct_meas, target_depth_m=self._depth_smooth)
            vrv_xy = ct_meas
        # The target's depth histogram where CT found it (before the correction moves the box).
        hist = self._hist(depth_m, self._box_at(ct_meas))
        depth_back = self._depth_back_at(depth_m, ct_meas, vrv_xy, dense_xys) if testing else None
        # Where a recovery re-initialises, and where a tentative box is reported: the target's depth, or CT's detection.
        evidence_xy = depth_back if depth_back is not None else ct_meas
        # surface False: neither tracker is on the target's surface any more, an occluder has taken both boxes.
        evidence, ratio = self._measure(ct_meas, score, vdet, hist, None if not lost else depth_back is not None,
                                        surface_lost=surface is False)
        cell = cell_of(evidence, fb)
        row = row_for(cell)
        state, event = next_state(prev_state, row, evidence, fb)
        actions = actions_for(row, state.mode, event, fb)

        box = self._box_at(ct_xy)
        vrv_reset, vrv_next = vrv_rejected is not None, vdet.position_xy
        updated = ct_reset = False
        if event is Event.FAILURE:
            # Park the search where the target was last seen well, with zero velocity, so the wide
            # search does not follow the occluder while CT's measurements are distrusted.
            self._depth_at_loss = self._depth_smooth
            self.ct.reset_kalman(self._last_good_xy)
        elif actions.reinitialise:
            # Recovery confirmed: re-initialise both trackers at CT's detection (the frozen classifier
            # found the target, or both trackers agree on it), or where the target's depth is back.
            box = self._box_at(evidence_xy)
            self.ct.reset_kalman(box.centre)
            self.ct.core.relearn(grey, box)
            # A relearnt classifier scores on its first-frame scale again: restart the reference as init does.
            self._ref_score = self._score_at(grey, box)
            self.vrv.reset(box.centre)
            vrv_reset, vrv_next = True, box.centre
            self._last_good_xy = box.centre
        elif state.mode is not Mode.TRACKING and vdet.position_xy is None and fb.search_at_vrv:
            # Lost, and VR-V sees nothing: restart it where CT looks ("Reset VR-V to I_C(n+1)"), so
            # the two can agree again when the target is back there.
            self.vrv.reset(ct_meas)
            vrv_reset, vrv_next = True, ct_meas
        elif state.mode is Mode.TRACKING:
            if fb.fuse_vrv and actions.update_classifier and vdet.position_xy is not None and cell.dd == 0 and cell.sh == 0:
                ct_xy = self.ct.fuse_measurement(vdet.position_xy, self.params.ct_kalman.kalman.alpha * fb.fuse_vrv_alpha)
                box = self._box_at(ct_xy)
            if actions.update_classifier and vrv_rejected is None:
                self.ct.core.update(grey, box)
                updated = True
                self._last_good_xy = box.centre
                # The recovery reference is a running model of steady frames (s_hist < δ0) only: an
                # update row can fire as an occluder starts to cover the target (row 10 on `note`),
                # and the frames just before an occlusion already hold its edge (26 % of the box).
                if hist is not None and cell.sh == 0 and (profile := self._profile(depth_m, box)) is not None:
                    self._good_hist = _ema(self._good_hist, profile, fb.hist_model_rate)
                # Only frames the table trusts feed the depth, and only a plausible step of it: an
                # occluder's (or, as the target leaves, the background's) depth would resize the box.
                depth_now = vdet.target_depth_m
                if depth_now is not None and (
                    self._depth_smooth is None or abs(depth_now - self._depth_smooth) < fb.depth_gate_m
                ):
                    self._depth_smooth = _ema(self._depth_smooth, depth_now, fb.scale_smoothing)
                if row.row_id == 1:
                    self._ref_score = _ema(self._ref_score, score, fb.score_reference_rate)
            if actions.reset_vrv:
                self.vrv.reset(ct_xy)
                vrv_reset, vrv_next = True, ct_xy
            # The mirror of rows 4/5 (beyond the paper): VR-V steady (d_D < ε0) on a steady depth
            # histogram (s_hist < δ0) while CT stays far away (d_CD ≥ λ1, row 3) frame after frame
            # means CT has drifted; re-learn it where VR-V is.
            self._ct_far_streak = self._ct_far_streak + 1 if (cell.cd, cell.dd, cell.sh) == (2, 0, 0) else 0
            if fb.ct_reset_frames and self._ct_far_streak >= fb.ct_reset_frames and vdet.position_xy is not None:
                box = self._box_at(vdet.position_xy)
                self.ct.reset_kalman(box.centre)
                self.ct.core.relearn(grey, box)
                self._ref_score = self._score_at(grey, box)
                self._ct_far_streak = 0
                ct_reset = True
        if state.mode is Mode.TRACKING:
            self._apply_scale()
        if hist is not None:
            if fb.hist_reference is HistReference.PREVIOUS or self._ref_hist is None or actions.reinitialise:
                self._ref_hist = hist
            elif updated:
                self._ref_hist = _ema(self._ref_hist, hist, fb.hist_model_rate)

        report, out = self._report(actions, state, depth_m, box, evidence_xy)
        record = FeedbackRecord(
            ct_measured_xy=ct_meas,
            ct_xy=ct_xy,
            vrv_xy=vdet.position_xy,
            vrv_prev_xy=self._prev_vrv_xy,
            d_cd_px=evidence.d_cd_px,
            d_d_px=evidence.d_d_px,
            s_hist=evidence.s_hist,
            target_depth_m=vdet.target_depth_m,
            depth_ratio=evidence.depth_ratio,
            ct_best_score=score,
            ct_score_ratio=ratio,
            cell=(cell.cd, cell.dd, cell.sh),
            row_id=row.row_id,
            row_source=row.source,
            prev_row_id=self._prev_row,
            mode=state.mode,
            prev_mode=prev_state.mode,
            event=event,
            radius_px=float(cdet.radius_px),
            alpha=float(cdet.alpha),
            beta=float(cdet.beta),
            n_candidates=int(cdet.n_candidates),
            classifier_updated=updated,
            vrv_reset=vrv_reset,
            ct_reset=ct_reset,
            reinitialised=actions.reinitialise,
            next_radius_px=self.params.ct_kalman.ct.search_radius_px * actions.radius_factor,
            box_wh=(float(box.w), float(box.h)),
            scale=self._scale,
            frames_since_failure=state.frames_since_failure,
            report=report,
            vrv_rejected_xy=vrv_rejected,
        )
        self._state = state
        self._actions = actions
        self._prev_row = row.row_id
        self._prev_vrv_xy = vrv_next
        return StepResult(out, score, record)

    def _report(
        self, actions: Actions, state: MachineState, depth_m: np.ndarray, box: BoxXYWH, evidence_xy: tuple[float, float],
    ) -> tuple[Report, BoxXYWH | None]:
        """The frame's result: the tracker's box while tracking; beyond the paper, the last box just
        after a failure while the target's depth is still in it, and the tentative box while recovering."""
        fb = self.params.feedback
        if actions.report_target:
            return Report.TARGET, self._box_at(box.centre)
        if state.mode is Mode.LOST and state.frames_since_failure < fb.coast_frames:
            last = self._box_at(self._last_good_xy)
            if self._fill(depth_m, last) >= fb.coast_fill_min:
                return Report.LAST_SEEN, last
        if state.mode is Mode.RECOVERING and fb.report_recovering:
            return Report.TENTATIVE, self._box_at(evidence_xy)
        return Report.ABSENT, None


_MIN_SIDE_PX = 5.0  # CT's smallest feature layout (CompressiveTracker.resize)

_PAPER = RGBDParams(
    ct_kalman=CTKalmanParams(
        ct=CTParams(search_radius_px=50.0, n_features=50, learning_rate=0.85, grey=GreyConversion.RGB2GRAY_ON_BGR),
    ),
    # VR-V on the depth image alone, as in the paper (the RGB-D candidate set is an addition).
    vrv=VRVParams(features=FeatureSet.DEPTH, max_rank_px=0),
    feedback=FeedbackParams(
        scale_from_depth=False,
        failure_confirm_frames=1,
        recover_score_ratio=10.0,  # at the top of its range the CT-score path never fires: agreement only
        recover_depth_tol=1.0,  # the paper's recovery is "the trackers agree", with no depth check
        recover_by_depth=False,
        recover_depth_search=False,
        score_failure=False,
        search_at_vrv=False,
        ct_reset_frames=0,
        fuse_vrv=False,
        vrv_surface_check=False,
        report_recovering=False,
        coast_frames=0,
        max_box_readings=0,  # every pixel of the box, as the paper's histogram
        hist_reference=HistReference.PREVIOUS,
        reinit_hold_frames=10,
    ),
)

register(
    TrackerSpec(
        name="rgbd",
        summary="Pan et al. 2015: improved CT + VR-V on depth, fused by Table 1's feedback strategy",
        params_type=RGBDParams,
        factory=lambda p, seed: RGBDTracker(p, seed),
        uses_depth=True,
        randomised=True,
        presets={"default": RGBDParams(), "paper": _PAPER},
    )
)
