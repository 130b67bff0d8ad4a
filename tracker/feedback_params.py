"""The feedback strategy's parameters: Table 1's band boundaries, its action factors, the lost mode,
the recovery test, the histogram and the depth scale. Declared once here (:func:`tracker.params.param`);
the decision is :mod:`tracker.feedback`, which re-exports these names.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from tracker.params import param, validate


class HistReference(enum.Enum):
    """What the target depth histogram of frame n+1 is compared with to give s_hist."""

    PREVIOUS = "previous"  # frame n (Table 1 as printed)
    MODEL = "model"  # running mean of the histograms of frames the table trusted


@dataclass(frozen=True)
class FeedbackParams:
    """Boundary constants, action factors, the reinit hold, the recovery test and the depth-scale rule."""

    lambda0_px: float = param(
        10.0, unit="px", lo=0.0, hi=500.0, step=0.5, symbol="λ0", group="bands",
        doc="d_CD below this: CT and VR-V agree (rows 1, 4, 7, 8), and the recovery test's agreement bound. "
        "Larger: more disagreement tolerated.",
    )
    lambda1_px: float = param(
        30.0, unit="px", lo=0.0, hi=1000.0, step=0.5, symbol="λ1", group="bands",
        doc="d_CD at or above this: the trackers disagree badly (rows 3, 6, 9). Larger: later failure "
        "detection, fewer false losses.",
    )
    eps0_px: float = param(
        25.0, unit="px", lo=0.0, hi=500.0, step=0.5, symbol="ε0", group="bands",
        doc="d_D (VR-V's jump between frames) at or above this: VR-V is unstable (rows 4-6, 9). Larger: more "
        "jumps accepted as motion.",
    )
    delta0: float = param(
        0.25, unit="", lo=0.0, hi=1.0, step=0.01, symbol="δ0", group="bands",
        doc="s_hist below this: the target's depth is stable. Larger: fewer occlusion alarms.",
    )
    delta1: float = param(
        0.5, unit="", lo=0.0, hi=1.0, step=0.01, symbol="δ1", group="bands",
        doc="s_hist at or above this: the depth histogram changed significantly (occlusion, rows 8, 9). "
        "Larger: occlusions detected later.",
    )
    alpha_factor: float = param(
        0.5, unit="×", lo=0.01, hi=100.0, step=0.05, symbol="α_CT", group="actions",
        doc="Multiplier of the Kalman measurement noise in rows 2 and 5. Below 1: the filter follows CT's "
        "measurement more closely (fast motion).",
    )
    beta_factor: float = param(
        4.0, unit="×", lo=0.01, hi=100.0, step=0.1, symbol="β_CT", group="actions",
        doc="Multiplier of the Kalman process noise in rows 2 and 5. Above 1: a change of speed is followed "
        "sooner.",
    )
    lost_radius_factor: float = param(
        4.0, unit="×γ0", lo=1.0, hi=10.0, step=0.1, symbol="γ_lost/γ0", group="lost",
        doc="Sampling radius while lost, in units of γ0. Larger: finds a target that reappears further away, "
        "more false matches.",
    )
    lost_candidates_factor: float = param(
        2.0, unit="×n", lo=1.0, hi=10.0, step=0.5, symbol="", group="lost",
        doc="Candidate count while lost, in units of the normal count, so the wider region is sampled about "
        "as densely.",
    )
    lost_alpha_factor: float = param(
        100.0, unit="×", lo=1.0, hi=1e6, step=10.0, symbol="", group="lost",
        doc="Kalman measurement-noise multiplier while lost: the search centre stays near where the target "
        "was lost.",
    )
    reinit_hold_frames: int = param(
        4, unit="frames", lo=0, hi=300, step=1, symbol="", group="lost",
        doc="Frames after a failure (rows 6, 9) before recovery is attempted; the paper: 10. Larger: slower "
        "re-acquisition, fewer false ones.",
    )
    recover_confirm_frames: int = param(
        2, unit="frames", lo=1, hi=30, step=1, symbol="", group="lost",
        doc="Consecutive frames passing the recovery test before the trackers are re-initialised.",
    )
    recover_same_place: bool = param(
        True, group="lost",
        doc="Beyond the paper: the recover_confirm_frames passing frames must find the target at one place (each "
        "within λ1 of the previous one's); a pass elsewhere starts the count again.",
    )
    report_recovering: bool = param(
        True, group="lost",
        doc="Beyond the paper: while recovering (not yet confirmed) report the box where the evidence is, "
        "instead of absent.",
    )
    recover_depth_tol: float = param(
        0.2, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="lost",
        doc="Agreement recovery also needs |depth/depth_at_loss − 1| below this (an occluder is nearer than "
        "the target).",
    )
    recover_score_ratio: float = param(
        0.8, unit="", lo=0.0, hi=10.0, step=0.05, symbol="", group="lost",
        doc="CT-score recovery: best score ≥ this × the target's reference score. Smaller: recovers sooner, "
        "more often wrongly.",
    )
    recover_score_at_depth: bool = param(
        True, group="lost",
        doc="Beyond the paper: the CT-score recovery passes only if that box holds the target's depth "
        "(recover_fill_min of it within depth_gate_m): a well-scoring occluder is not the target.",
    )
    recover_by_depth: bool = param(
        True, group="lost",
        doc="Beyond the paper: recovery also passes where a box's depth profile matches the model of steady "
        "pre-loss frames (recover_hist_max).",
    )
    recover_depth_search: bool = param(
        True, group="lost",
        doc="With recover_by_depth: also test, and search with CT, the boxes holding the most readings at the "
        "target's depth anywhere in the frame.",
    )
    recover_depth_peaks: int = param(
        2, unit="boxes", lo=1, hi=10, step=1, symbol="", group="lost",
        doc="With recover_depth_search: how many of the densest target-depth boxes are tested (each costs a "
        "CT search and a profile).",
    )
    recover_at_loss: bool = param(
        True, group="lost",
        doc="Beyond the paper: while lost, CT's frozen classifier also searches around where the target was last "
        "tracked well, and the recovery test also looks there: an occluder that passes or is lifted leaves a "
        "target that stopped where it was.",
    )
    coast_frames: int = param(
        5, unit="frames", lo=0, hi=30, step=1, symbol="", group="lost",
        doc="Beyond the paper: for up to this many frames after a failure report the last box while "
        "coast_fill_min of it is at the target's depth.",
    )
    coast_fill_min: float = param(
        0.15, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="lost",
        doc="With coast_frames: the fraction of the last box's readings at the target's depth below which the "
        "target counts as gone.",
    )
    recover_fill_min: float = param(
        0.3, unit="", lo=0.0, hi=1.0, step=0.05, symbol="", group="lost",
        doc="Fraction of a box's readings at the target's depth below which its profile is no evidence of the "
        "target (recover_by_depth).",
    )
    recover_hist_max: float = param(
        0.2, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="lost",
        doc="Largest Bhattacharyya distance to the pre-loss profile model that counts as the target's depth "
        "being back.",
    )
    recover_contrast: bool = param(
        True, group="lost",
        doc="Beyond the paper, with recover_by_depth: a depth-profile match counts only where the box's surface "
        "stands out of its surround (target_depth.surround_contrast) by recover_contrast_frac of what the target's "
        "did on steady frames: a slanted floor or table at the target's depth has its profile, not its relief.",
    )
    recover_contrast_frac: float = param(
        0.5, unit="", lo=0.0, hi=1.0, step=0.05, symbol="", group="lost",
        doc="With recover_contrast: the fraction of the target's learnt surround contrast (capped at depth_gate_m) "
        "a candidate must show. Larger: fewer flat surfaces, a target seen against a nearer background refused.",
    )
    surround_width: float = param(
        0.5, unit="× side", lo=0.05, hi=3.0, step=0.05, symbol="", group="lost",
        doc="Width of the strips beside a box that surround_contrast compares its surface with, in units of the "
        "box's side.",
    )
    recover_first_model: bool = param(
        True, group="lost",
        doc="Beyond the paper, with recover_depth_min_score: the classifier learnt on the first frame also votes; a "
        "depth-profile match counts where either model scores the floor × its reference (an occluder learnt by "
        "the running classifier before the loss cannot veto the target).",
    )
    recover_depth_min_score: float = param(
        0.5, unit="", lo=-100.0, hi=1.0, step=0.05, symbol="", group="lost",
        doc="With recover_by_depth: a depth-profile match counts only where CT's frozen classifier scores at "
        "least this × its reference score. -100: depth alone (off). Larger: fewer similar-depth distractors.",
    )
    score_reference_rate: float = param(
        0.1, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="lost",
        doc="Weight of each new row-1 frame in the running reference CT score. Larger: the reference follows "
        "the latest frames.",
    )
    score_failure: bool = param(
        False, group="lost",
        doc="Beyond the paper: a no-update row with CT's score below lost_score_ratio × its reference is a "
        "failure too.",
    )
    lost_score_ratio: float = param(
        0.0, unit="", lo=-100.0, hi=1.0, step=0.05, symbol="", group="lost",
        doc="CT score / reference below which a no-update row becomes a failure (with score_failure). Larger: "
        "quicker to give up.",
    )
    search_at_vrv: bool = param(
        True, group="fusion",
        doc="Beyond the paper: while lost, or when d_CD ≥ search_at_vrv_px, CT's classifier also searches "
        "around VR-V's position.",
    )
    search_at_vrv_px: float = param(
        15.0, unit="px", lo=0.0, hi=1000.0, step=1.0, symbol="", group="fusion",
        doc="d_CD from which the VR-V-centred search runs while tracking. Smaller: more frames pay for a "
        "second CT search.",
    )
    fuse_vrv: bool = param(
        True, group="fusion",
        doc="Beyond the paper: on steady update frames VR-V's position is a second measurement of CT's Kalman "
        "filter.",
    )
    fuse_vrv_alpha: float = param(
        1.0, unit="×", lo=0.01, hi=1000.0, step=0.1, symbol="", group="fusion",
        doc="Measurement noise of VR-V's position in CT's Kalman filter, × CT's own. Smaller: the output "
        "follows VR-V more.",
    )
    vrv_surface_check: bool = param(
        True, group="fusion",
        doc="Beyond the paper: VR-V depth_gate_m in front of the target's depth is on an occluder: reset it "
        "to CT, or fail if CT's box lost the target too.",
    )
    vrv_surface_farther: bool = param(
        True, group="fusion",
        doc="Beyond the paper, with vrv_surface_check: VR-V depth_gate_m behind the target's depth (on the background, "
        "as when the target leaves the view) fails too unless coast_fill_min of CT's box is at the target's depth.",
    )
    vrv_surface_fill: float = param(
        0.5, unit="", lo=0.0, hi=1.0, step=0.05, symbol="", group="fusion",
        doc="Fraction of CT's box at the target's depth needed to keep it as the target when VR-V jumps "
        "surfaces.",
    )
    ct_reset_frames: int = param(
        5, unit="frames", lo=0, hi=1000, step=1, symbol="", group="fusion",
        doc="Beyond the paper, the mirror of rows 4/5: after this many consecutive row-3 frames CT is "
        "re-learnt at VR-V's position. 0: never.",
    )
    hist_reference: HistReference = param(
        HistReference.PREVIOUS, group="hist",
        doc="What s_hist compares the histogram with: the previous frame (the paper) or a running model of "
        "trusted frames.",
    )
    hist_model_rate: float = param(
        0.2, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="hist",
        doc="Weight of each trusted frame in the histogram and profile models. Larger: follows the target "
        "faster, forgets it sooner.",
    )
    hist_bin_m: float = param(
        0.1, unit="m", lo=0.005, hi=2.0, step=0.005, symbol="", group="hist",
        doc="Bin width of the target depth histogram: wider than the sensor noise, narrower than the "
        "target-occluder gap.",
    )
    max_box_readings: int = param(
        40000, unit="px", lo=0, hi=10_000_000, step=1000, symbol="", group="hist",
        doc="Most depth pixels a box's histogram, profile and fill read; a larger box is read on a regular "
        "grid. 0: every pixel.",
    )
    hist_margin_m: float = param(
        1.5, unit="m", lo=0.1, hi=10.0, step=0.05, symbol="", group="hist",
        doc="Half-width of the histogram range around the smoothed target depth; readings outside go to the "
        "end bins.",
    )
    failure_confirm_frames: int = param(
        1, unit="frames", lo=1, hi=30, step=1, symbol="", group="lost",
        doc="Consecutive reinit cells (rows 6, 9) needed to declare the target lost; the paper: 1.",
    )
    scale_from_depth: bool = param(
        True, group="scale",
        doc="Beyond the paper: the box size follows 1/depth of the VR-V target depth (the paper keeps it "
        "fixed).",
    )
    scale_smoothing: float = param(
        0.2, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="scale",
        doc="Weight of each new depth in the smoothed target depth. Larger: faster scale response, more "
        "jitter.",
    )
    depth_gate_m: float = param(
        0.3, unit="m", lo=0.01, hi=10.0, step=0.01, symbol="", group="scale",
        doc="A trusted frame's target depth feeds the smoothed depth only if within this of it; also 'at the "
        "target's depth' elsewhere.",
    )
    near_gate_m: float = param(
        0.2, unit="m", lo=0.01, hi=10.0, step=0.01, symbol="", group="scale",
        doc="Beyond the paper: how far *in front of* the target's depth a reading may be and still be 'at the "
        "target's depth' (depth_gate_m is the bound behind it). A target cannot come nearer by more between trusted "
        "frames; a board or a book held over it can. Equal to depth_gate_m: the symmetric gate (docs/experiments.md, "
        "rounds 3 and 4).",
    )
    scale_min: float = param(
        0.3, unit="×", lo=0.05, hi=1.0, step=0.05, symbol="", group="scale",
        doc="Smallest box scale relative to the initial box.",
    )
    scale_max: float = param(
        3.0, unit="×", lo=1.0, hi=20.0, step=0.1, symbol="", group="scale",
        doc="Largest box scale relative to the initial box.",
    )
    scale_step: float = param(
        0.05, unit="", lo=0.0, hi=1.0, step=0.01, symbol="", group="scale",
        doc="Resize only when the scale changed by this relative amount since the last resize (a resize "
        "redraws CT's features).",
    )

    def __post_init__(self) -> None:
        validate(self)
        if not self.lambda0_px < self.lambda1_px:
            raise ValueError(
                f"FeedbackParams.lambda0_px/lambda1_px: expected λ0 < λ1, got λ0={self.lambda0_px}, "
                f"λ1={self.lambda1_px}"
            )
        if not self.delta0 < self.delta1:
            raise ValueError(
                f"FeedbackParams.delta0/delta1: expected δ0 < δ1, got δ0={self.delta0}, δ1={self.delta1}"
            )
        if not self.near_gate_m <= self.depth_gate_m:
            raise ValueError(
                f"FeedbackParams.near_gate_m/depth_gate_m: expected near_gate_m <= depth_gate_m, got "
                f"{self.near_gate_m} > {self.depth_gate_m}"
            )
        if not self.scale_min <= self.scale_max:
            raise ValueError(
                f"FeedbackParams.scale_min/scale_max: expected scale_min <= scale_max, got "
                f"{self.scale_min} > {self.scale_max}"
            )
