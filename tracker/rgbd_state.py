"""What ``rgbd`` carries between frames and measures on one (:mod:`tracker.rgbd` does the work).

:class:`FusionState` is replaced every frame, never mutated; :class:`Measured` is one frame's measurements (the
decision's input); :class:`Applied` what applying the decision did; :func:`feedback_record` the frame's typed
record from the three.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np

from tracker.ct import Grey
from tracker.ct_kalman import CTDetail
from tracker.feedback import Actions, Decision, Evidence, FeedbackRecord, MachineState, Report
from tracker.types import BoxXYWH
from tracker.vrv import VRVDetail

__all__ = ["START", "XY", "Applied", "Model", "FusionState", "Measured", "dist", "ema", "feedback_record"]

XY = tuple[float, float]
Model = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""CT's naive-Bayes model: μ and σ of the target class, then of the background class."""

# Before the first decision: Table 1's row 1 (base radius and noise, update, report).
START = Actions(radius_factor=1.0, candidates_factor=1.0, alpha_factor=1.0, beta_factor=1.0,
                update_classifier=True, reset_vrv=False, reinitialise=False, report_target=True)


@dataclass(frozen=True, eq=False)
class FusionState:
    """What the composed tracker carries from one frame to the next; each frame replaces it."""

    machine: MachineState
    actions: Actions
    """The previous frame's decision: this frame's CT controls."""
    prev_row: int | None
    prev_vrv_xy: XY | None
    """I_D(n): where VR-V was (or was reset to) on the previous frame."""
    last_good_xy: XY
    """Where the target was last tracked well: the lost search's centre, the coasting box."""
    ct_far_streak: int
    """Consecutive row-3 frames (``ct_reset_frames``)."""
    ref_score: float | None
    """CT's reference score: its response at the initial box, refined over row-1 frames."""
    ref_hist: np.ndarray | None
    """What s_hist compares the frame's histogram with (frame n, or a model: ``hist_reference``)."""
    good_hist: np.ndarray | None
    """Running model of the depth profiles of steady frames: the depth recovery's reference."""
    depth0: float | None
    """Target depth at init: the scale's reference."""
    depth_smooth: float | None
    """Smoothed target depth (trusted frames only)."""
    depth_at_loss: float | None
    scale: float
    """Box size / the initial box size, as last applied."""
    first_model: Model | None = None
    """CT's classifier (μ+, σ+, μ−, σ−) as learnt on the first frame: never updated, so nothing that covered the
    target later is in it (``recover_first_model``)."""
    first_ref_score: float | None = None
    """The first-frame classifier's response at the initial box: ``first_model``'s reference."""
    contrast_ref: float | None = None
    """How far the target's surface stood out of its surround (:func:`tracker.target_depth.surround_contrast`) at
    init, then a running mean over steady frames: ``recover_contrast``'s reference."""
    prev_evidence_xy: XY | None = None
    """Where the previous frame's recovery test looked (its result), while lost: ``recover_same_place``."""


@dataclass(frozen=True, eq=False)
class Measured:
    """One frame's measurements, after both trackers and the probes ran: the decision's input."""

    grey: Grey
    cdet: CTDetail
    vdet: VRVDetail
    """VR-V's result; after a surface-check reset, its position and depth are I_C(n+1) and the target's."""
    ct_meas: XY
    """I_C(n+1): CT's best candidate, including the probes' better ones."""
    ct_xy: XY
    """CT's Kalman-corrected centre."""
    score: float
    vrv_rejected_xy: XY | None
    """VR-V's own centre when the surface check rejected it."""
    hist: np.ndarray | None
    """The target's depth histogram at I_C(n+1)."""
    evidence_xy: XY
    """Where a recovery re-initialises and a tentative box is reported."""
    evidence: Evidence


@dataclass(frozen=True)
class Applied:
    """What applying the decision did, for the record."""

    box: BoxXYWH
    ct_xy: XY
    vrv_reset: bool
    vrv_next: XY | None
    updated: bool = False
    ct_reset: bool = False


def dist(a: XY | None, b: XY | None) -> float | None:
    if a is None or b is None:
        return None
    return math.hypot(a[0] - b[0], a[1] - b[1])


@overload
def ema(old: float | None, new: float, rate: float) -> float: ...
@overload
def ema(old: np.ndarray | None, new: np.ndarray, rate: float) -> np.ndarray: ...
def ema(old: float | np.ndarray | None, new: float | np.ndarray, rate: float) -> float | np.ndarray:
    """Exponential moving average (floats or histograms); the first value starts it."""
    return new if old is None else (1.0 - rate) * old + rate * new


def feedback_record(
    s: FusionState, m: Measured, d: Decision, a: Applied, report: Report, next_radius_px: float,
) -> FeedbackRecord:
    """The frame's :class:`FeedbackRecord` (``s``: the state before the frame, with this frame's scale)."""
    ev, cdet = m.evidence, m.cdet
    return FeedbackRecord(
        ct_measured_xy=m.ct_meas,
        ct_xy=a.ct_xy,
        vrv_xy=m.vdet.position_xy,
        vrv_prev_xy=s.prev_vrv_xy,
        d_cd_px=ev.d_cd_px,
        d_d_px=ev.d_d_px,
        s_hist=ev.s_hist,
        target_depth_m=m.vdet.target_depth_m,
        depth_ratio=ev.depth_ratio,
        ct_best_score=m.score,
        ct_score_ratio=ev.ct_score_ratio,
        cell=(d.cell.cd, d.cell.dd, d.cell.sh),
        row_id=d.row.row_id,
        row_source=d.row.source,
        prev_row_id=s.prev_row,
        mode=d.state.mode,
        prev_mode=s.machine.mode,
        event=d.event,
        radius_px=float(cdet.radius_px),
        alpha=float(cdet.alpha),
        beta=float(cdet.beta),
        n_candidates=int(cdet.n_candidates),
        classifier_updated=a.updated,
        vrv_reset=a.vrv_reset,
        ct_reset=a.ct_reset,
        reinitialised=d.actions.reinitialise,
        next_radius_px=next_radius_px,
        box_wh=(float(a.box.w), float(a.box.h)),
        scale=s.scale,
        frames_since_failure=d.state.frames_since_failure,
        report=report,
        vrv_rejected_xy=m.vrv_rejected_xy,
    )
