"""``ct-kalman``: the paper's improved CT (Pan, Shi, Guo 2015, Section 3.1).

Each frame: a constant-velocity Kalman filter (``tracker.kalman``) predicts the box centre;
candidates are drawn around the prediction from a 2-D Gaussian whose spread follows the search
radius γ (σ = spread_ratio · γ, truncated at γ); CT scores them; its best candidate is the
measurement, and the corrected centre is the output box. The classifier is then updated at the
output box (when the per-frame controls allow it).

"A matrix defining the Gaussian location of samples was calculated in advance": here a table of
unit-normal 2-D offsets is drawn once per tracker (seeded). A frame uses its first
``n_candidates`` rows scaled by σ, rounded to integer pixels, truncated to the disk of radius γ,
with the prediction itself added, and deduplicated. The resulting offset set is cached per
(n, σ, γ), so a frame with unchanged controls costs no sampling at all.

The search radius, α, β, the candidate count and whether to update are per-frame inputs
(:class:`CTControls`), because the paper's feedback strategy changes them every frame.

What the parts do on the shared OTB sequences (5–10 seeds each; diagnosis, so these sequences
are no longer held out for ``kalman.q`` and ``output``):

* γ = 50 itself costs accuracy where a look-alike passes nearby (Crossing: exhaustive CT falls
  from 84 % SR at γ = 25 to 52 % at γ = 50) and gains it under fast motion (Deer: 13 → 75 %).
* The Gaussian density is not the limit: 8000 draws instead of 2000 changed nothing.
* With q = 1 the filter lagged erratic motion (Deer 19 %); q = 16 (σ_acc = 4 px/frame²) gave 50–66 %.
* Reporting CT's measurement instead of the corrected state (``output = measured``) is a few
  points better again on Couple and Deer; the default stays the corrected state (Section 3.1).

The pick (not in the paper; the ``paper`` preset keeps the plain argmax): the best candidate
maximises CT's score plus ``motion_prior_weight`` times the filter's predictive log-density of its
centre, −½ dᵀS⁻¹d with S = HP⁻Hᵀ + αR widened to the running innovation power (covariance matching,
``innovation_memory_frames``). Where the paper's search lost to plain CT (OTB Crossing, 54.5 % against
83.2 % SR), a look-alike at the rim of γ = 50 won the plain argmax by 0.2–7 score units; at the
default weight a candidate 48 px from the prediction needs about 8 more. Chosen on Coke, Couple and
Suv (docs/experiments.md, "ct-kalman: the motion prior in the pick"); a narrower search instead
(σ following the innovations) lost Suv, where the reach of γ = 50 is what re-acquires the target.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tracker.ct import CompressiveTracker, CTParams, Grey, GreyConversion, GreyFrame, score_margin
from tracker.kalman import CentreKalman, KalmanParams
from tracker.params import param, validate
from tracker.registry import TrackerSpec, register
from tracker.types import BoxXYWH, StepResult, Tracker


class OutputBox(enum.Enum):
    """Which centre a frame reports (and trains the classifier at)."""

    # The filtered state of eq. (12): the contract's reading of Section 3.1.
    CORRECTED = "corrected"
    # CT's best candidate; the filter then only steers where the next frame searches. Also a
    # defensible reading of "CT ... output the tracking result, the correction process ...".
    MEASURED = "measured"


@dataclass(frozen=True)
class CTKalmanParams:
    """Improved-CT parameters: the CT core, the centre filter and the Gaussian candidate sampler."""

    ct: CTParams = param(CTParams(search_radius_px=50.0), group="ct",
                         doc="CT core; its search_radius_px is γ, the default radius of the Gaussian search.")
    kalman: KalmanParams = param(KalmanParams(), group="kalman", doc="Centre filter noise model and α, β defaults.")
    n_candidates: int = param(2000, lo=1, hi=100000, step=50, unit="count", symbol="N", group="sampling",
                              doc="Gaussian draws per frame before deduplication (about 1400 distinct "
                                  "positions at γ = 50). Larger: denser search, slower (linear).")
    spread_ratio: float = param(0.5, lo=0.05, hi=2.0, step=0.05, unit="σ/γ", group="sampling",
                                doc="Gaussian σ as a fraction of γ; 0.5 puts 86 % of draws inside γ. "
                                    "Larger: flatter, reaches further for the same count.")
    output: OutputBox = param(OutputBox.CORRECTED, group="kalman",
                              doc="Report (and train at) the Kalman-corrected centre or CT's measured one.")
    # Not in the paper (0 switches it off). On OTB Crossing the γ = 50 search lost the pedestrian to a
    # look-alike 47–49 px away, at the rim of the search, whose score beat the best one within 8 px of
    # the prediction by only 0.2–7 (scores spread by ~600 over the candidates): the prediction said
    # where the target should be, and the plain argmax ignored it.
    motion_prior_weight: float = param(
        0.2, lo=0.0, hi=100.0, step=0.05, unit="×", symbol="w", group="kalman",
        doc="Weight of the filter's predictive log-density in the pick: the best candidate maximises "
            "H(v) − w·½ dᵀS⁻¹d (d: candidate centre − predicted centre, S = HP⁻Hᵀ + αR), a MAP "
            "estimate at w = 1. 0: CT's best score wins anywhere in the search (the paper). Larger: a "
            "far candidate needs a higher score to win; jumps to look-alikes fewer, re-acquisition "
            "after a fast move harder.")
    innovation_memory_frames: float = param(
        10.0, lo=0.0, hi=1000.0, step=1.0, unit="frame", group="kalman",
        doc="Time constant τ of the running mean square innovation that inflates S in the motion prior "
            "when CT's measurements land further from the predictions than S expects (covariance "
            "matching). 0: S as the filter computes it. Larger: a slower, steadier estimate.")
    table_size: int = param(20000, lo=1, hi=1000000, step=1000, unit="count", group="sampling",
                            doc="Rows of the precomputed unit-normal offset table (upper bound of n_candidates).")

    def __post_init__(self) -> None:
        validate(self)
        if self.n_candidates > self.table_size:
            raise ValueError(
                f"CTKalmanParams.n_candidates: expected <= table_size ({self.table_size}), got {self.n_candidates}"
            )


@dataclass(frozen=True)
class CTControls:
    """Per-frame inputs of the improved CT; the feedback strategy sets them every frame."""

    radius_px: float  # γ: truncation radius, and σ = spread_ratio · γ
    alpha: float  # measurement-noise scale, R used = α·R
    beta: float  # process-noise scale, Q used = β·Q
    n_candidates: int  # Gaussian draws before deduplication
    update_classifier: bool  # False freezes μ, σ (e.g. during occlusion)

    @classmethod
    def from_params(cls, p: CTKalmanParams) -> CTControls:
        return cls(p.ct.search_radius_px, p.kalman.alpha, p.kalman.beta, p.n_candidates, True)


@dataclass(frozen=True)
class CTDetail:
    """One frame of ``ct-kalman``: filter prior/measurement/posterior centres and the controls used."""

    predicted_xy: tuple[float, float]  # Kalman prior centre, px
    measured_xy: tuple[float, float]  # CT's best candidate centre, px
    corrected_xy: tuple[float, float]  # Kalman posterior centre (the output box centre unless output=measured), px
    radius_px: float
    alpha: float
    beta: float
    n_candidates: int  # distinct candidate positions actually scored
    best_score: float
    # best − median over all candidates (tracker.ct.score_margin): near 0 when nothing stands out.
    score_margin: float
    updated: bool


class GaussianOffsetTable:
    """A precomputed table of unit-normal 2-D offsets, turned into integer candidate offsets per (n, σ, γ)."""

    def __init__(self, size: int, rng: np.random.Generator) -> None:
        self.unit = rng.standard_normal((size, 2))
        self.unit.flags.writeable = False
        self._cache: dict[tuple[int, float, float], np.ndarray] = {}

    def offsets(self, n: int, sigma: float, radius: float) -> np.ndarray:
        """Distinct integer (dx, dy) of the first n rows scaled by σ, inside radius (exclusive), plus (0, 0).

        Rows come out in row-major (dy, dx) order, which keeps the feature gather cache-friendly.
        """
        if not 1 <= n <= len(self.unit):
            raise ValueError(f"Gaussian candidates: expected 1..{len(self.unit)} draws, got {n}")
        if not (sigma > 0 and radius > 0):
            raise ValueError(f"Gaussian candidates: expected sigma > 0 and radius > 0, got {sigma}, {radius}")
        key = (n, float(sigma), float(radius))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        d = np.rint(self.unit[:n] * sigma).astype(np.int64)
        d = np.vstack([d, np.zeros((1, 2), dtype=np.int64)])
        d = d[(d * d).sum(axis=1) < radius * radius]
        r = int(math.ceil(radius))
        code = np.unique((d[:, 1] + r) * (2 * r + 1) + (d[:, 0] + r))
        out = np.stack([code % (2 * r + 1) - r, code // (2 * r + 1) - r], axis=1)
        out.flags.writeable = False
        if len(self._cache) > 32:  # controls that change every frame would otherwise grow this without bound
            self._cache.clear()
        self._cache[key] = out
        return out


class CTKalmanTracker(Tracker):
    """Improved CT: Kalman-predicted, Gaussian-sampled candidate search around the prediction."""

    name = "ct-kalman"

    def __init__(self, params: CTKalmanParams, seed: int = 0) -> None:
        self.params = params
        seq = np.random.SeedSequence(seed)
        ct_seed, table_seed = seq.spawn(2)
        self.core = CompressiveTracker(params.ct, int(ct_seed.generate_state(1)[0]))
        self.table = GaussianOffsetTable(params.table_size, np.random.default_rng(table_seed))
        self.kalman: CentreKalman | None = None
        self._frame_wh = (0, 0)
        self._innovation_ms = 0.0  # running mean of |z − Hx⁻|²/2, px² per axis

    def _box_at(self, cx: float, cy: float) -> BoxXYWH:
        w, h = self.core.box_size
        return BoxXYWH.from_centre(cx, cy, float(w), float(h)).clipped_to(*self._frame_wh)

    def init(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, box_xywh: BoxXYWH) -> StepResult:
        grey = GreyFrame(colour_bgr, self.params.ct.grey)
        box = BoxXYWH(*box_xywh)
        self._frame_wh = (grey.shape[1], grey.shape[0])
        self.core.init(grey, box)
        self.kalman = CentreKalman(self.params.kalman, box.centre)
        self._innovation_ms = 0.0
        return StepResult(box)

    def step(
        self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, controls: CTControls | None = None,
        grey: Grey | None = None,
    ) -> StepResult:
        """One frame. ``grey``: the frame's :func:`~tracker.ct.to_grey` conversion (or its
        :class:`~tracker.ct.GreyFrame`), if the caller already made it."""
        if self.kalman is None:
            raise RuntimeError("ct-kalman: step() before init()")
        c = controls if controls is not None else CTControls.from_params(self.params)
        if grey is None:
            grey = GreyFrame(colour_bgr, self.params.ct.grey)
        self._frame_wh = (grey.shape[1], grey.shape[0])
        predicted = self.kalman.predict(c.beta)
        prior_box = self._box_at(*predicted)
        offsets = self.table.offsets(int(c.n_candidates), c.radius_px * self.params.spread_ratio, c.radius_px)
        prior_xy = np.array([int(round(prior_box.x)), int(round(prior_box.y))])
        log_prior = self._motion_log_prior(predicted, c.alpha) if self.params.motion_prior_weight > 0 else None
        measured_box, best, scores = self.core.detect(grey, prior_xy + offsets, log_prior)
        measured = measured_box.centre
        tau = self.params.innovation_memory_frames
        if tau > 0:  # ms ← ms + (|e|²/2 − ms)/τ, e = z − Hx⁻
            e2 = (measured[0] - predicted[0]) ** 2 + (measured[1] - predicted[1]) ** 2
            self._innovation_ms += (0.5 * e2 - self._innovation_ms) / max(tau, 1.0)
        corrected = self.kalman.correct(measured, c.alpha)
        out = self._box_at(*corrected) if self.params.output is OutputBox.CORRECTED else measured_box
        if c.update_classifier:
            self.core.update(grey, out)
        detail = CTDetail(
            predicted_xy=predicted,
            measured_xy=measured,
            corrected_xy=corrected,
            radius_px=float(c.radius_px),
            alpha=float(c.alpha),
            beta=float(c.beta),
            n_candidates=len(scores),
            best_score=best,
            score_margin=score_margin(scores, best),
            updated=bool(c.update_classifier),
        )
        return StepResult(out, best, detail)

    def _motion_log_prior(
        self, predicted: tuple[float, float], alpha: float,
    ) -> Callable[[np.ndarray], np.ndarray]:
        """−w·½ dᵀS⁻¹d per candidate top-left: the filter's predictive log-density of its centre (up to a constant)."""
        assert self.kalman is not None
        S = self.kalman.P_prior[:2, :2] + alpha * self.kalman.R  # S = HP⁻Hᵀ + αR
        # Covariance matching: where the innovations have been larger than S says, widen S to them.
        S = S * max(1.0, 2.0 * self._innovation_ms / float(np.trace(S)))
        s00, s01, s11 = float(S[0, 0]), float(S[0, 1]), float(S[1, 1])
        det = s00 * s11 - s01 * s01  # > 0: P⁻ is positive definite and αR ⪰ 0
        w, h = self.core.box_size
        # Candidate centre − predicted centre = top-left − (predicted − half the box).
        x0, y0 = predicted[0] - 0.5 * w, predicted[1] - 0.5 * h
        # −k·dᵀS⁻¹d with S⁻¹ = [[s11, −s01], [−s01, s00]] / det, written out (a frame's only 2×2 inverse).
        k = 0.5 * self.params.motion_prior_weight / det
        a, b, c = -k * s11, 2.0 * k * s01, -k * s00

        def log_prior(xy: np.ndarray) -> np.ndarray:
            dx, dy = xy[:, 0] - x0, xy[:, 1] - y0
            out: np.ndarray = (a * dx + b * dy) * dx + c * dy * dy
            return out

        return log_prior

    def relearn(self, colour_bgr: np.ndarray, box: BoxXYWH) -> None:
        """Re-initialise the classifier at ``box`` (its position; the feature layout's size is kept)."""
        grey = GreyFrame(colour_bgr, self.params.ct.grey)
        w, h = self.core.box_size
        cx, cy = BoxXYWH(*box).centre
        self.core.relearn(grey, BoxXYWH.from_centre(cx, cy, w, h).clipped_to(grey.shape[1], grey.shape[0]))

    def fuse_measurement(self, xy: tuple[float, float], alpha: float) -> tuple[float, float]:
        """Correct the filter with a second measurement of the centre (another tracker's) of noise
        ``alpha``·r; returns the new posterior centre."""
        if self.kalman is None:
            raise RuntimeError("ct-kalman: fuse_measurement() before init()")
        return self.kalman.correct(xy, alpha)

    def reset_kalman(self, xy: tuple[float, float]) -> None:
        """Restart the filter at centre ``xy`` with zero velocity."""
        if self.kalman is None:
            raise RuntimeError("ct-kalman: reset_kalman() before init()")
        self.kalman.reset(xy)


_PAPER = CTKalmanParams(
    # Section 4: γ = 50, n = 50, λ = 0.85, on the same C++ driver as its "original CT" (grey mix-up).
    ct=CTParams(search_radius_px=50.0, n_features=50, learning_rate=0.85, grey=GreyConversion.RGB2GRAY_ON_BGR),
    motion_prior_weight=0.0,  # the paper picks CT's best score wherever it is in the search
    innovation_memory_frames=0.0,
)

register(
    TrackerSpec(
        name="ct-kalman",
        summary="Improved CT (Pan et al. 2015 §3.1): Kalman-predicted Gaussian candidate search",
        params_type=CTKalmanParams,
        factory=lambda p, seed: CTKalmanTracker(p, seed),
        randomised=True,
        presets={"default": CTKalmanParams(), "paper": _PAPER},
    )
)
