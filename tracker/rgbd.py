"""``rgbd``: the paper's RGB-D tracker — improved CT on colour and VR-V on depth, fused by Table 1.

Pan, Shi, Guo, Sensors 2015, Section 3 (Figure 4). :meth:`RGBDTracker.step` is one frame as three
stages over a :class:`FusionState` (:mod:`tracker.rgbd_state`: the state, measurement and record types) that is
replaced, never mutated:

1. **measure** (:meth:`RGBDTracker._measure`): CT (``ct-kalman``) runs with the controls the previous
   frame's decision chose — sampling radius γ, Kalman noise multipliers α, β, candidate count — and
   *without* updating its classifier; VR-V runs on the depth image; the probes (CT's classifier
   around VR-V and around the densest target-depth boxes, the VR-V surface check, the depth profile
   of the recovery test) run; the result is the frame's :class:`tracker.feedback.Evidence` — d_CD,
   d_D, s_hist and the recovery test's inputs.
2. **decide** (:func:`tracker.feedback.decide`, pure): the cell of :data:`tracker.feedback.POLICY`
   the measures land in, the Table 1 row there, the state machine's event and the actions.
3. **apply** (:meth:`RGBDTracker._apply`): update CT's classifier at the new box *now* (so an
   occlusion detected on frame n+1 is never learnt on frame n+1), reset VR-V, re-initialise both
   trackers on a confirmed recovery, follow the scale; the actions' γ, α, β are the next frame's
   controls. Rows 6 and 9 lose the target: it is reported absent, the classifier frozen, the search
   widened around where it was last seen, until the recovery test passes.

Beyond the paper (each switchable; the ``paper`` preset turns all of them off; the parameters'
docs in :class:`tracker.feedback.FeedbackParams` say what each does):

* **Scale from depth.** A pinhole camera images an object of fixed size at a size ∝ 1/depth, so the
  box is ``w0·z0/z`` × ``h0·z0/z`` with z the VR-V target depth, smoothed over the frames whose row
  updates the classifier (where the depth is the target's, not an occluder's) and clamped.
* **s_hist on metric depth** (:mod:`tracker.target_depth`), compared with frame n as printed
  (``HistReference.PREVIOUS``) or with a running model (``MODEL``).
* **Failure on CT's score** (``score_failure``): a full occlusion VR-V follows smoothly never
  reaches rows 6/9, but CT's best candidate then looks like background.
* **VR-V as CT's reference** (``search_at_vrv``, ``ct_reset_frames``): CT's classifier also scores
  candidates around VR-V's position while lost or when the two disagree; after a run of row-3
  frames (VR-V and the histogram steady, CT far away) CT is re-learnt where VR-V is — the mirror
  of rows 4/5.
* **VR-V fused into CT's Kalman filter** (``fuse_vrv``): on steady update frames VR-V's position is
  a second measurement, so the output sits between the two trackers (the paper outputs CT's).
* **VR-V on an occluder** (``vrv_surface_check``): VR-V's depth well in front of the target's means
  it jumped onto a nearer surface; if CT's box still holds the target's surface VR-V is reset to
  I_C(n+1) before the decision, otherwise an occluder has taken both boxes: a failure.
* **Recovery by depth** (``recover_by_depth``, ``recover_depth_search``): while lost, the depth
  profile at CT's detection, at VR-V's position and at the densest target-depth boxes is compared
  with a model of steady pre-loss frames, and the frozen classifier also searches those boxes: the
  classifier alone may score the reappeared target as background while VR-V follows the occluder.
* **Recovery needs depth and appearance together** (``recover_score_at_depth``, ``recover_depth_min_score``):
  the CT-score recovery passes only where CT's box holds the target's depth (an occluder the frozen
  classifier happens to score well is not the target), and a depth-profile match only where the
  classifier does not contradict it (a surface a few cm from the target's depth — a distractor, a holder —
  has its profile; only appearance tells them apart).
* **The target left the view** (``vrv_surface_farther``): VR-V on the background behind the target, and CT's box
  nearly empty of the target's depth, is a failure (an exit through an edge otherwise keeps reporting the edge).
* **Two appearance models vote** (``recover_first_model``, :mod:`tracker.recovery`): the first frame's classifier
  can vouch for a depth-profile match the running one, contaminated before the loss, would veto.
* **A nearer surface is not the target's depth** (``near_gate_m``, :func:`tracker.target_depth.at_target_depth`): a
  reading counts as the target's depth up to ``depth_gate_m`` behind it but only ``near_gate_m`` in front, so a board
  0.2–0.3 m in front, or a book held over the object, is an occluder to every depth check (VR-V's surface, the
  smoothed depth, the recovery), not the target.
* **The target stands out of its surround** (``recover_contrast``, :func:`tracker.target_depth.surround_contrast`):
  a depth-profile match counts only where the box's surface is nearer than the strips beside it by a fraction of
  what the target's was on steady frames. A floor or table seen at a slant has the target's depth in a band and,
  in coarse bins, its profile; a plane has no relief.
* **Look where the target was lost** (``recover_at_loss``): while lost the frozen classifier also searches around
  the last well-tracked place, and the recovery test looks there: a target that stopped under an occluder is back
  there when it lifts, wherever CT's wide search and VR-V (on the occluder) went.
* **A recovery is confirmed at one place** (``recover_same_place``): the passing frames must find the target within
  λ1 of each other; a pass elsewhere is a new candidate and starts the count again.
* **What a lost frame reports** (``coast_frames``, ``report_recovering``,
  :class:`tracker.feedback.Report`): the last well-tracked box while the target's depth is still in
  it, and the tentative box while recovering; only confirmation re-initialises the trackers.

The paper gives no values for λ0, λ1, ε0, δ0, δ1; the defaults and every measured effect above
come from the sweeps in docs/experiments.md. The result's ``detail`` is a
:class:`tracker.feedback.FeedbackRecord`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace

import numpy as np

from tracker import target_depth as td
from tracker.ct import CTParams, Grey, GreyConversion, GreyFrame
from tracker.ct_kalman import CTControls, CTDetail, CTKalmanParams, CTKalmanTracker
from tracker.feedback import (
    ROW_CT_AWAY,
    ROW_STEADY,
    Actions,
    Decision,
    Event,
    Evidence,
    FeedbackParams,
    HistReference,
    MachineState,
    Mode,
    Report,
    decide,
    holding,
)
from tracker.params import param, validate
from tracker.registry import TrackerSpec, register
from tracker.recovery import looks_like_target, model_of, score_at, using
from tracker.rgbd_state import START, XY, Applied, FusionState, Measured, dist, ema, feedback_record
from tracker.target_depth import box_readings, target_depth_hist
from tracker.types import BoxXYWH, StepResult, Tracker
from tracker.vrv import FeatureSet, VRVDetail, VRVParams, VRVTracker

__all__ = ["FusionState", "Measured", "RGBDParams", "RGBDTracker", "box_readings", "target_depth_hist"]

@dataclass(frozen=True)
class RGBDParams:
    """The composed tracker: improved CT, VR-V and the feedback between them.

    γ0 (Table 1's base sampling radius) is ``ct_kalman.ct.search_radius_px`` and the base candidate
    count ``ct_kalman.n_candidates``; the base α, β are ``ct_kalman.kalman.alpha/beta``.
    """

    ct_kalman: CTKalmanParams = param(
        CTKalmanParams(ct=CTParams(search_radius_px=25.0), motion_prior_weight=0.0), group="ct",
        # γ0 = 25 px (CT's own default), not the paper's 50: Table 1 widens it to 1.5γ0 or more
        # whenever the trackers disagree, and at 50 px CT jumps to distractors on `book`.
        # Plain argmax pick (no motion prior): with the depth half correcting CT, the prior did not help
        # on the randomised train scenes (docs/experiments.md, issue 22 §4).
        doc="Improved CT (CT + Kalman) on the colour image; its search_radius_px is Table 1's γ0.",
    )
    vrv: VRVParams = param(VRVParams(), group="vrv", doc="VR-V mean-shift tracker on the enhanced depth image.")
    feedback: FeedbackParams = param(FeedbackParams(), group="feedback",
                                     doc="Table 1's boundaries, actions, lost handling and depth scale.")

    def __post_init__(self) -> None:
        validate(self)


class RGBDTracker(Tracker):
    """CT + VR-V + Table 1 feedback. Create through ``registry.create("rgbd", ...)``."""

    name = "rgbd"

    def __init__(self, params: RGBDParams, seed: int = 0) -> None:
        self.params = params
        self.ct = CTKalmanTracker(params.ct_kalman, seed)
        self.vrv = VRVTracker(params.vrv, seed)
        self.vrv.report_depth_hist = False  # s_hist is on metric depth (target_depth), not VR-V's histogram
        self._state: FusionState | None = None

    @property
    def state(self) -> FusionState:
        if self._state is None:
            raise RuntimeError("rgbd: step() before init()")
        return self._state

    # --- Tracker API ------------------------------------------------------------------------------
    def init(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, box_xywh: BoxXYWH) -> StepResult:
        if depth_m is None:
            raise ValueError("rgbd: needs a depth image (depth_m is None); use ct-kalman for colour-only data")
        box = BoxXYWH(*box_xywh).validate("rgbd initial box")
        self._frame_h, self._frame_w = colour_bgr.shape[:2]
        self._size0 = (box.w, box.h)
        self.ct.init(colour_bgr, depth_m, box)
        z = self.vrv.init(colour_bgr, depth_m, box).detail.target_depth_m
        fb = self.params.feedback
        ref_hist, good_hist = td.s_hist_hist(depth_m, box, z, fb), td.profile(depth_m, box, z, fb)
        self._state = FusionState(
            machine=MachineState(), actions=START, prev_row=None, prev_vrv_xy=box.centre,
            last_good_xy=box.centre, ct_far_streak=0,
            ref_score=score_at(self.ct.core, GreyFrame(colour_bgr, self.params.ct_kalman.ct.grey), box),
            ref_hist=ref_hist, good_hist=good_hist, depth0=z, depth_smooth=z, depth_at_loss=z, scale=1.0,
        )
        self._state = replace(self._state, first_model=model_of(self.ct.core), first_ref_score=self._state.ref_score,
                              contrast_ref=td.surround_contrast(depth_m, box, z, fb) if fb.recover_contrast else None)
        return StepResult(box)

    def step(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None) -> StepResult:
        state = self.state
        if depth_m is None:
            raise ValueError("rgbd: needs a depth image on every frame (depth_m is None)")
        measured = self._measure(state, colour_bgr, depth_m)
        decision = decide(state.machine, measured.evidence, self.params.feedback)
        self._state, result = self._apply(state, measured, decision, depth_m)
        return result

    # --- measure ----------------------------------------------------------------------------------
    def _measure(self, s: FusionState, colour_bgr: np.ndarray, depth_m: np.ndarray) -> Measured:
        """Both trackers, then the probes; the frame's evidence for Table 1 and the recovery test."""
        fb = self.params.feedback
        # Once: CT's search, update and probes share it, each converting only the pixels it reads.
        grey = GreyFrame(colour_bgr, self.params.ct_kalman.ct.grey)
        cdet = self.ct.step(colour_bgr, depth_m, self._controls(s.actions), grey=grey).detail
        vdet: VRVDetail = self.vrv.step(colour_bgr, depth_m).detail
        lost = s.machine.mode is not Mode.TRACKING
        ct_meas, ct_xy, score = self._probe_at_vrv(s, grey, cdet, vdet, lost)
        # During the reinit hold no recovery test is taken: the searches for one would be wasted.
        testing = lost and fb.recover_by_depth and not holding(s.machine, fb)
        dense_xys: list[XY] = []
        if testing and fb.recover_depth_search:
            dense_xys = td.densest_boxes(depth_m, s.depth_smooth, self.ct.core.box_size, fb)
            ct_meas, score = self._probe_at_depth(grey, dense_xys, ct_meas, score)
        loss_xys: list[XY] = []
        if testing and fb.recover_at_loss:
            # Where the target was lost: an occluder that passes, or is lifted, leaves a target that stopped there.
            at_loss, at_loss_score = self._search_around(grey, s.last_good_xy)
            loss_xys = [at_loss]
            if at_loss_score > score:
                ct_meas, score = at_loss, at_loss_score
        surface = None
        if not lost and fb.vrv_surface_check:
            surface = self._surface_check(depth_m, ct_meas, vdet, s.depth_smooth)
        vrv_rejected = None
        if surface:
            # VR-V moved onto another surface while CT's box still holds the target's: reset VR-V to
            # I_C(n+1) (Table 1's action for a jumping depth tracker) instead of letting row 6 fire.
            vrv_rejected = vdet.position_xy
            self.vrv.reset(ct_meas)
            vdet = dataclasses.replace(vdet, position_xy=ct_meas, target_depth_m=s.depth_smooth)
        # The target's depth histogram where CT found it (before the correction moves the box).
        hist = td.s_hist_hist(depth_m, self._box_at(ct_meas), s.depth_smooth, fb)
        first_xys = self._first_model_finds(s, grey, dense_xys + ([s.last_good_xy] if loss_xys else []))
        places = [ct_meas, vdet.position_xy, *dense_xys, *loss_xys, *first_xys]
        depth_back = self._depth_back_at(s, grey, depth_m, places) if testing else None
        evidence = self._evidence(
            s, ct_meas, score, vdet, hist,
            # surface False: neither tracker is on the target's surface, an occluder has taken both boxes.
            depth_match=None if not lost else depth_back is not None, surface_lost=surface is False,
        )
        if lost and fb.recover_score_at_depth and not holding(s.machine, fb):
            at_depth = td.fill(depth_m, self._box_at(ct_meas), s.depth_smooth, fb) >= fb.recover_fill_min
            evidence = dataclasses.replace(evidence, score_at_depth=at_depth)
        evidence_xy = depth_back if depth_back is not None else ct_meas
        if fb.recover_same_place and s.machine.mode is Mode.RECOVERING:
            moved = (d := dist(evidence_xy, s.prev_evidence_xy)) is None or d >= fb.lambda1_px
            evidence = dataclasses.replace(evidence, moved=moved)
        return Measured(
            grey=grey, cdet=cdet, vdet=vdet, ct_meas=ct_meas, ct_xy=ct_xy, score=score, vrv_rejected_xy=vrv_rejected,
            hist=hist, evidence_xy=evidence_xy, evidence=evidence,
        )

    def _probe_at_vrv(
        self, s: FusionState, grey: Grey, cdet: CTDetail, vdet: VRVDetail, lost: bool,
    ) -> tuple[XY, XY, float]:
        """``search_at_vrv``: while lost, or when d_CD ≥ ``search_at_vrv_px``, CT's classifier also looks
        where VR-V is (Section 3.2: VR-V is CT's reference) and takes that position if it scores
        higher. While tracking it also moves CT's filter there. Returns (I_C(n+1), CT's centre, score)."""
        fb = self.params.feedback
        ct_meas, ct_xy, score = cdet.measured_xy, cdet.corrected_xy, float(cdet.best_score)
        vrv_xy = vdet.position_xy
        disagree = (d := dist(ct_meas, vrv_xy)) is not None and d >= fb.search_at_vrv_px
        # Lost with VR-V on a nearer surface: it follows the occluder, and the classifier around it
        # would score the occluder.
        on_occluder = lost and fb.vrv_surface_check and td.nearer_than_target(vdet.target_depth_m, s.depth_smooth, fb)
        if fb.search_at_vrv and vrv_xy is not None and (lost or disagree) and not on_occluder:
            at_vrv, at_vrv_score = self._search_around(grey, vrv_xy)
            if at_vrv_score > score:
                ct_meas, score = at_vrv, at_vrv_score
                if not lost:
                    ct_xy = at_vrv
                    self.ct.reset_kalman(at_vrv)
        return ct_meas, ct_xy, score

    def _probe_at_depth(self, grey: Grey, dense_xys: list[XY], ct_meas: XY, score: float) -> tuple[XY, float]:
        """While testing for recovery: the frozen classifier also looks where the target's depth is
        (neither VR-V, on the occluder, nor CT's wide search may look there)."""
        for dense_xy in dense_xys:
            at_dense, at_dense_score = self._search_around(grey, dense_xy)
            if at_dense_score > score:
                ct_meas, score = at_dense, at_dense_score
        return ct_meas, score

    def _first_model_finds(self, s: FusionState, grey: Grey, dense_xys: list[XY]) -> list[XY]:
        """``recover_first_model``: where the first frame's classifier finds the target around each densest
        target-depth box — more places for the depth recovery test, where the running classifier, contaminated
        before the loss, would not look. CT's own detection and score are left as they are."""
        if not self.params.feedback.recover_first_model or s.first_model is None:
            return []
        with using(self.ct.core, s.first_model):
            return [self._search_around(grey, xy)[0] for xy in dense_xys]

    def _surface_check(self, depth_m: np.ndarray, ct_meas: XY, vdet: VRVDetail, z: float | None) -> bool | None:
        """``vrv_surface_check``: None unless VR-V's target depth is ``depth_gate_m`` or more *in front
        of* the smoothed target depth — VR-V is on an occluder. Then: does CT's box still hold the
        target's surface (at least ``vrv_surface_fill`` of its readings within the gate)?

        With ``vrv_surface_farther`` also ``depth_gate_m`` or more *behind* it — VR-V is on the background —
        with the lower bar ``coast_fill_min``: VR-V's depth is the median of its box, and on a large box with
        much background behind the target it flips to the background's depth while VR-V is on the target."""
        fb = self.params.feedback
        if vdet.position_xy is None:
            return None
        if td.nearer_than_target(vdet.target_depth_m, z, fb):
            return td.fill(depth_m, self._box_at(ct_meas), z, fb) >= fb.vrv_surface_fill
        # Behind the target: on a large box VR-V's median may be the background while it is on the target, so CT's
        # box fails only when the target's surface is nearly gone from it (the target left the view).
        if fb.vrv_surface_farther and td.farther_than_target(vdet.target_depth_m, z, fb):
            return td.fill(depth_m, self._box_at(ct_meas), z, fb) >= fb.coast_fill_min
        return None

    def _depth_back_at(self, s: FusionState, grey: Grey, depth_m: np.ndarray, places: list[XY | None]) -> XY | None:
        """While lost (``recover_by_depth``): of ``places`` (CT's detection, VR-V's position, the densest
        target-depth boxes), the one whose depth profile is nearest the pre-loss model, if within
        ``recover_hist_max`` and the appearance there does not contradict it (``recover_depth_min_score``);
        else None."""
        if s.good_hist is None:
            return None
        fb = self.params.feedback
        best, best_d = None, fb.recover_hist_max
        for xy in places:
            if xy is None:
                continue
            box = self._box_at(xy)
            h = td.profile(depth_m, box, s.depth_smooth, fb)
            if h is None:
                continue
            d = td.bhattacharyya(s.good_hist, h)
            if d < best_d and self._stands_out(s, depth_m, box) and looks_like_target(self.ct.core, s, grey, box, fb):
                best, best_d = xy, d
        return best

    def _stands_out(self, s: FusionState, depth_m: np.ndarray, box: BoxXYWH) -> bool:
        """``recover_contrast``: the box's surface stands out of its surround by ``recover_contrast_frac`` of the
        target's learnt contrast (capped at ``depth_gate_m``). A surround that cannot be measured (a box in an image
        corner) shows no relief: no evidence of the target."""
        fb = self.params.feedback
        if not fb.recover_contrast or s.contrast_ref is None or s.contrast_ref <= 0.0:
            return True
        c = td.surround_contrast(depth_m, box, s.depth_smooth, fb)
        return c is not None and c >= fb.recover_contrast_frac * min(s.contrast_ref, fb.depth_gate_m)

    def _evidence(
        self, s: FusionState, ct_meas: XY, score: float, vdet: VRVDetail, hist: np.ndarray | None,
        depth_match: bool | None, surface_lost: bool,
    ) -> Evidence:
        vrv_xy = vdet.position_xy
        s_hist = td.bhattacharyya(s.ref_hist, hist) if hist is not None and s.ref_hist is not None else None
        # CT scores are log-likelihood ratios; a ratio to a non-positive reference means nothing.
        ratio = score / s.ref_score if s.ref_score is not None and s.ref_score > 0 else None
        depth_now = vdet.target_depth_m
        depth_ratio = depth_now / s.depth_at_loss if depth_now is not None and s.depth_at_loss else None
        return Evidence(
            d_cd_px=dist(ct_meas, vrv_xy),
            d_d_px=dist(vrv_xy, s.prev_vrv_xy),
            s_hist=s_hist,
            depth_ratio=depth_ratio,
            ct_score_ratio=ratio,
            depth_match=depth_match,
            surface_lost=surface_lost,
        )

    # --- apply ------------------------------------------------------------------------------------
    def _apply(
        self, s: FusionState, m: Measured, d: Decision, depth_m: np.ndarray,
    ) -> tuple[FusionState, StepResult]:
        """Carry out the decision on CT and VR-V; the next state and the frame's result."""
        fb = self.params.feedback
        a = Applied(box=self._box_at(m.ct_xy), ct_xy=m.ct_xy, vrv_reset=m.vrv_rejected_xy is not None,
                     vrv_next=m.vdet.position_xy)
        tracking = d.state.mode is Mode.TRACKING
        if d.event is Event.FAILURE:
            s = self._on_failure(s)
        elif d.actions.reinitialise:
            s, a = self._reinitialise(s, m, a)
        elif not tracking and m.vdet.position_xy is None and fb.search_at_vrv:
            # Lost, and VR-V sees nothing: restart it where CT looks ("Reset VR-V to I_C(n+1)"), so
            # the two can agree again when the target is back there.
            self.vrv.reset(m.ct_meas)
            a = replace(a, vrv_reset=True, vrv_next=m.ct_meas)
        elif tracking:
            s, a = self._track(s, m, d, depth_m, a)
        if tracking:
            s = self._apply_scale(s)
        s = replace(s, ref_hist=self._next_ref_hist(s, m, d, a.updated))
        report, out = self._report(s, d, depth_m, a.box, m.evidence_xy)
        next_radius_px = self.params.ct_kalman.ct.search_radius_px * d.actions.radius_factor
        record = feedback_record(s, m, d, a, report, next_radius_px)
        s = replace(s, machine=d.state, actions=d.actions, prev_row=d.row.row_id, prev_vrv_xy=a.vrv_next,
                    prev_evidence_xy=None if tracking else m.evidence_xy)
        return s, StepResult(out, m.score, record)

    def _on_failure(self, s: FusionState) -> FusionState:
        """Park the search where the target was last seen well, with zero velocity, so the wide search
        does not follow the occluder while CT's measurements are distrusted."""
        self.ct.reset_kalman(s.last_good_xy)
        return replace(s, depth_at_loss=s.depth_smooth)

    def _reinitialise(self, s: FusionState, m: Measured, a: Applied) -> tuple[FusionState, Applied]:
        """Recovery confirmed: re-learn CT and reset VR-V at CT's detection (the frozen classifier found
        the target, or both trackers agree on it), or where the target's depth is back."""
        box = self._box_at(m.evidence_xy)
        self.ct.reset_kalman(box.centre)
        self.ct.core.relearn(m.grey, box)
        # A relearnt classifier scores on its first-frame scale again: restart the reference as init does.
        ref_score = score_at(self.ct.core, m.grey, box)
        self.vrv.reset(box.centre)
        return (replace(s, ref_score=ref_score, last_good_xy=box.centre),
                replace(a, box=box, vrv_reset=True, vrv_next=box.centre))

    def _track(
        self, s: FusionState, m: Measured, d: Decision, depth_m: np.ndarray, a: Applied,
    ) -> tuple[FusionState, Applied]:
        """Tracking: the row's actions — fuse VR-V, update the classifier, reset VR-V — and CT's drift check."""
        fb = self.params.feedback
        vrv_xy = m.vdet.position_xy
        steady_depth = d.cell.dd == 0 and d.cell.sh == 0  # VR-V steady (d_D < ε0) on a steady histogram
        if fb.fuse_vrv and d.actions.update_classifier and vrv_xy is not None and steady_depth:
            ct_xy = self.ct.fuse_measurement(vrv_xy, self.params.ct_kalman.kalman.alpha * fb.fuse_vrv_alpha)
            a = replace(a, ct_xy=ct_xy, box=self._box_at(ct_xy))
        if d.actions.update_classifier and m.vrv_rejected_xy is None:
            s, a = self._learn(s, m, d, depth_m, a)
        if d.actions.reset_vrv:
            self.vrv.reset(a.ct_xy)
            a = replace(a, vrv_reset=True, vrv_next=a.ct_xy)
        return self._correct_ct_drift(s, m, d, a)

    def _learn(
        self, s: FusionState, m: Measured, d: Decision, depth_m: np.ndarray, a: Applied,
    ) -> tuple[FusionState, Applied]:
        """An update row: CT's classifier learns the box, and the frame feeds the trusted-frame models."""
        fb = self.params.feedback
        self.ct.core.update(m.grey, a.box)
        s = replace(s, last_good_xy=a.box.centre)
        # The recovery reference is a running model of steady frames (s_hist < δ0) only: an update row
        # can fire as an occluder starts to cover the target, and the frames just before an occlusion
        # already hold its edge.
        if m.hist is not None and d.cell.sh == 0:
            profile = td.profile(depth_m, a.box, s.depth_smooth, fb)
            if profile is not None:
                s = replace(s, good_hist=ema(s.good_hist, profile, fb.hist_model_rate))
            if fb.recover_contrast and (c := td.surround_contrast(depth_m, a.box, s.depth_smooth, fb)) is not None:
                s = replace(s, contrast_ref=ema(s.contrast_ref, c, fb.hist_model_rate))
        # Only frames the table trusts feed the depth, and only a plausible step of it: an occluder's
        # (or, as the target leaves, the background's) depth would resize the box.
        depth_now = m.vdet.target_depth_m
        if depth_now is not None and (s.depth_smooth is None or td.near_target(depth_now, s.depth_smooth, fb)):
            s = replace(s, depth_smooth=ema(s.depth_smooth, depth_now, fb.scale_smoothing))
        if d.row.row_id == ROW_STEADY.row_id:
            s = replace(s, ref_score=ema(s.ref_score, m.score, fb.score_reference_rate))
        return s, replace(a, updated=True)

    def _correct_ct_drift(self, s: FusionState, m: Measured, d: Decision, a: Applied) -> tuple[FusionState, Applied]:
        """The mirror of rows 4/5 (``ct_reset_frames``): VR-V steady on a steady depth histogram while
        CT stays far away (row 3) frame after frame means CT has drifted; re-learn it where VR-V is."""
        fb = self.params.feedback
        streak = s.ct_far_streak + 1 if d.row.row_id == ROW_CT_AWAY.row_id else 0
        vrv_xy = m.vdet.position_xy
        if fb.ct_reset_frames and streak >= fb.ct_reset_frames and vrv_xy is not None:
            box = self._box_at(vrv_xy)
            self.ct.reset_kalman(box.centre)
            self.ct.core.relearn(m.grey, box)
            return (replace(s, ref_score=score_at(self.ct.core, m.grey, box), ct_far_streak=0),
                    replace(a, box=box, ct_reset=True))
        return replace(s, ct_far_streak=streak), a

    def _apply_scale(self, s: FusionState) -> FusionState:
        """Box ∝ 1/depth; resizes CT and VR-V when the scale moved by ``scale_step``."""
        fb = self.params.feedback
        if not fb.scale_from_depth or s.depth_smooth is None or s.depth0 is None:
            return s
        scale = min(max(s.depth0 / s.depth_smooth, fb.scale_min), fb.scale_max)
        if abs(scale / s.scale - 1.0) < fb.scale_step:
            return s
        w0, h0 = self._size0
        w = min(max(w0 * scale, _MIN_SIDE_PX), self._frame_w - 1.0)
        h = min(max(h0 * scale, _MIN_SIDE_PX), self._frame_h - 1.0)
        self.ct.core.resize(w, h)
        self.vrv.resize(*self.ct.core.box_size)
        return replace(s, scale=scale)

    def _next_ref_hist(self, s: FusionState, m: Measured, d: Decision, updated: bool) -> np.ndarray | None:
        """s_hist's reference for the next frame: this frame's histogram (``PREVIOUS``, and after a
        re-initialisation), or the model moved towards it on a frame that updated the classifier."""
        fb = self.params.feedback
        if m.hist is None:
            return s.ref_hist
        if fb.hist_reference is HistReference.PREVIOUS or s.ref_hist is None or d.actions.reinitialise:
            return m.hist
        if updated:
            return ema(s.ref_hist, m.hist, fb.hist_model_rate)
        return s.ref_hist

    def _report(
        self, s: FusionState, d: Decision, depth_m: np.ndarray, box: BoxXYWH, evidence_xy: XY,
    ) -> tuple[Report, BoxXYWH | None]:
        """The frame's result: the tracker's box while tracking; beyond the paper, the last box just
        after a failure while the target's depth is still in it, and the tentative box while recovering."""
        fb = self.params.feedback
        if d.actions.report_target:
            return Report.TARGET, self._box_at(box.centre)
        if d.state.mode is Mode.LOST and d.state.frames_since_failure < fb.coast_frames:
            last = self._box_at(s.last_good_xy)
            if td.fill(depth_m, last, s.depth_smooth, fb) >= fb.coast_fill_min:
                return Report.LAST_SEEN, last
        if d.state.mode is Mode.RECOVERING and fb.report_recovering:
            return Report.TENTATIVE, self._box_at(evidence_xy)
        return Report.ABSENT, None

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

    def _box_at(self, xy: XY) -> BoxXYWH:
        w, h = self.ct.core.box_size
        return BoxXYWH.from_centre(xy[0], xy[1], float(w), float(h)).clipped_to(self._frame_w, self._frame_h)

    def _search_around(self, grey: Grey, xy: XY) -> tuple[XY, float]:
        """CT's classifier over γ0 around ``xy`` (VR-V's position, a depth candidate): best centre and score."""
        kp = self.params.ct_kalman
        gamma0 = kp.ct.search_radius_px
        offsets = self.ct.table.offsets(kp.n_candidates, gamma0 * kp.spread_ratio, gamma0)
        top_left = self._box_at(xy)
        xy0 = np.array([int(round(top_left.x)), int(round(top_left.y))])
        found, score, _ = self.ct.core.detect(grey, xy0 + offsets)
        return found.centre, score


_MIN_SIDE_PX = 5.0  # CT's smallest feature layout (CompressiveTracker.resize)

_PAPER = RGBDParams(
    ct_kalman=CTKalmanParams(
        ct=CTParams(search_radius_px=50.0, n_features=50, learning_rate=0.85, grey=GreyConversion.RGB2GRAY_ON_BGR),
        motion_prior_weight=0.0,  # ct-kalman's paper pick (tracker/ct_kalman.py's _PAPER)
        innovation_memory_frames=0.0,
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
        recover_score_at_depth=False,
        recover_depth_min_score=-100.0,
        recover_first_model=False,
        recover_contrast=False,
        recover_at_loss=False,
        recover_same_place=False,
        vrv_surface_farther=False,
        score_failure=False,
        search_at_vrv=False,
        ct_reset_frames=0,
        fuse_vrv=False,
        vrv_surface_check=False,
        near_gate_m=0.3,  # = depth_gate_m: the symmetric gate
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
