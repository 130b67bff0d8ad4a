"""Scoring tracker output against ground truth, as the tracking literature does.

Per frame: IoU (eq. 14 of the paper) and centre location error (CLE, px). Per sequence:

* **SR** — success rate, % of scored frames with IoU > 0.5 (strict; the paper's Tables 3/4).
* **CLE** — mean centre location error over frames where both GT and tracker have a box.
* **AUC** — OTB success-plot area: the mean of the success curve, the fraction of scored frames with
  IoU > t at t = 0, 0.05, …, 1 (a perfect tracker scores 20/21 ≈ 0.952, as the OTB toolkit and
  got10k do: nothing is > 1).
* **P@20** — % of GT-box frames whose centre error is ≤ 20 px: the precision curve (0–50 px) at 20.

Which frames count depends on the protocol (``Protocol``):

* ``princeton`` (the default; Song & Xiao ICCV 2013, the RGB-D benchmark's rule for absent targets):
  GT ``ABSENT`` is scored for SR/AUC — success (IoU := 1) if the tracker reports absent, failure
  (IoU := 0) if it reports a box — and skipped by CLE and P@20.
* ``otb`` (the OTB toolkit as got10k runs it; LaSOT's ``valid`` mask): only frames with a GT box
  count; a GT-absent frame is scored by nothing, whatever the tracker reports.
* ``vot-lt`` (VOT long-term, Lukežič et al. 2018): tracking precision/recall over confidence
  thresholds (:func:`long_term_curves`); SR/AUC/P@20 under it use the ``otb`` frame rule.

In every protocol: GT ``UNLABELLED`` → not scored at all (e.g. OTB's Football1 frames 75–81); GT box
and tracker absent → IoU 0 and centre error +inf, so it fails P@20 and is left out of the mean CLE
(``n_lost`` counts these frames so a tracker cannot hide behind "absent").

**AUC of a correct "absent"** (princeton): IoU := 1, so it is a success at every threshold but the
last (t = 1, where nothing is > 1) and earns 20/21 of the curve — exactly what a box equal to the GT
earns. That is deliberate and not "fixed" to 21/21: a correct "absent" is worth a perfect box, no
more, so a perfect tracker's AUC is 20/21 on every sequence whatever its share of absent frames, and
AUCs stay comparable across sequences and with the OTB/got10k numbers. The Princeton benchmark's own
overlap (r = 1 for absent/absent, success iff r > t) gives the same.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from collections.abc import Sequence as Seq
from dataclasses import dataclass

import numpy as np

from sessions.frames import GroundTruth, GTState
from tracker.types import BoxXYWH

SUCCESS_IOU = 0.5
PRECISION_PX = 20.0
SUCCESS_THRESHOLDS = np.linspace(0.0, 1.0, 21)
"""IoU thresholds of the success plot (OTB, got10k: 21 bins); SR is the curve at 0.5 (index 10)."""
AUC_THRESHOLDS = SUCCESS_THRESHOLDS
PRECISION_THRESHOLDS_PX = np.arange(0.0, 51.0)
"""Centre-error thresholds of the precision plot, 0–50 px in 1 px steps (P@20 is index 20)."""
LONG_TERM_RESOLUTION = 100
"""Confidence thresholds of the VOT long-term precision/recall curve (the toolkit's default)."""


class Protocol(enum.Enum):
    """Which frames a score counts (see the module docstring)."""

    PRINCETON = "princeton"
    OTB = "otb"
    VOT_LT = "vot-lt"


PROTOCOLS = tuple(p.value for p in Protocol)


def protocol_of(name: str | Protocol) -> Protocol:
    if isinstance(name, Protocol):
        return name
    try:
        return Protocol(name)
    except ValueError:
        raise ValueError(f"protocol: expected one of {', '.join(PROTOCOLS)}, got {name!r}") from None


def iou(a: BoxXYWH | Seq[float], b: BoxXYWH | Seq[float]) -> float:
    """Intersection over union of two x,y,w,h boxes (continuous coordinates)."""
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = min(ax + aw, bx + bw) - max(ax, bx)
    ih = min(ay + ah, by + bh) - max(ay, by)
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return float(inter / union) if union > 0 else 0.0


def centre_error(a: BoxXYWH | Seq[float], b: BoxXYWH | Seq[float]) -> float:
    """Euclidean distance between box centres, px (numpy's hypot, as :func:`_centre_errors`: math.hypot rounds
    differently in the last bit)."""
    return float(np.hypot((a[0] + a[2] / 2) - (b[0] + b[2] / 2), (a[1] + a[3] / 2) - (b[1] + b[3] / 2)))


def _ious(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise :func:`iou` of two (N, 4) x,y,w,h arrays (same arithmetic, so the same floats)."""
    iw = np.minimum(a[:, 0] + a[:, 2], b[:, 0] + b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 1] + a[:, 3], b[:, 1] + b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    inter = iw * ih
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = inter / union
    return np.where((iw > 0) & (ih > 0) & (union > 0), out, 0.0)


def _centre_errors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.hypot((a[:, 0] + a[:, 2] / 2) - (b[:, 0] + b[:, 2] / 2), (a[:, 1] + a[:, 3] / 2) - (b[:, 1] + b[:, 3] / 2))


@dataclass(frozen=True)
class FrameScores:
    """Per-frame scores, aligned with the GT list. NaN where a frame is not scored by that measure."""

    iou: np.ndarray  # float, NaN = not scored (unlabelled; under otb also GT-absent)
    centre_error_px: np.ndarray  # float, NaN = not scored, +inf = tracker absent on a GT box

    def success_curve(self, thresholds: np.ndarray = SUCCESS_THRESHOLDS) -> np.ndarray:
        """Fraction of scored frames with IoU > t, per threshold t (NaN if no frame is scored)."""
        scored = self.iou[~np.isnan(self.iou)]
        if scored.size == 0:
            return np.full(len(thresholds), np.nan)
        curve: np.ndarray = (scored[:, None] > np.asarray(thresholds)[None, :]).mean(axis=0)
        return curve

    def precision_curve(self, thresholds_px: np.ndarray = PRECISION_THRESHOLDS_PX) -> np.ndarray:
        """Fraction of GT-box frames with centre error ≤ t px, per threshold (lost frames never are)."""
        errs = self.centre_error_px[~np.isnan(self.centre_error_px)]
        if errs.size == 0:
            return np.full(len(thresholds_px), np.nan)
        curve: np.ndarray = (errs[:, None] <= np.asarray(thresholds_px)[None, :]).mean(axis=0)
        return curve


@dataclass(frozen=True)
class SequenceScore:
    sr: float  # %
    cle: float  # px (NaN if no frame has both boxes)
    auc: float  # 0..1
    p20: float  # %
    n_scored: int  # frames counted by SR/AUC
    n_absent_gt: int  # of which the GT says "absent" (frames annotated absent, counted or not)
    n_lost: int  # GT box but tracker reported absent
    frames: FrameScores

    def summary(self) -> dict[str, float | int]:
        return {
            "sr": self.sr,
            "cle": self.cle,
            "auc": self.auc,
            "p20": self.p20,
            "n_scored": self.n_scored,
            "n_absent_gt": self.n_absent_gt,
            "n_lost": self.n_lost,
        }


def _as_array(boxes: Seq[BoxXYWH | None]) -> np.ndarray:
    out = np.full((len(boxes), 4), np.nan)
    for i, b in enumerate(boxes):
        if b is not None:
            out[i] = b
    return out


def gt_arrays(gt: Seq[GroundTruth]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(boxes (N, 4) NaN where no box, has-box mask, absent mask) of a GT list."""
    boxes = _as_array([g.box_xywh for g in gt])
    has_box = np.array([g.state is GTState.BOX for g in gt], dtype=bool)
    absent = np.array([g.state is GTState.ABSENT for g in gt], dtype=bool)
    return boxes, has_box, absent


def score_frames(gt: Seq[GroundTruth], boxes: Seq[BoxXYWH | None],
                 protocol: Protocol | str = Protocol.PRINCETON) -> FrameScores:
    """Per-frame IoU and centre error. ``boxes[i]`` is the tracker's box for frame i, None = absent."""
    if len(gt) != len(boxes):
        raise ValueError(f"evaluate: {len(boxes)} tracker results for {len(gt)} ground-truth frames")
    protocol = protocol_of(protocol)
    g, has_box, absent = gt_arrays(gt)
    t = _as_array(boxes)
    reported = ~np.isnan(t[:, 0])
    ious = np.full(len(gt), np.nan)
    errs = np.full(len(gt), np.nan)
    both = has_box & reported
    ious[both] = _ious(g[both], t[both])
    errs[both] = _centre_errors(g[both], t[both])
    lost = has_box & ~reported
    ious[lost] = 0.0
    errs[lost] = math.inf
    if protocol is Protocol.PRINCETON:
        ious[absent] = np.where(reported[absent], 0.0, 1.0)
    return FrameScores(ious, errs)


def evaluate(gt: Seq[GroundTruth], boxes: Seq[BoxXYWH | None],
             protocol: Protocol | str = Protocol.PRINCETON) -> SequenceScore:
    """Score one run of a tracker over a sequence (see the module docstring for the rules)."""
    frames = score_frames(gt, boxes, protocol)
    n = int(np.sum(~np.isnan(frames.iou)))
    errs = frames.centre_error_px[~np.isnan(frames.centre_error_px)]
    finite = errs[np.isfinite(errs)]
    n_absent = sum(1 for g in gt if g.state is GTState.ABSENT)
    if n == 0:
        return SequenceScore(math.nan, math.nan, math.nan, math.nan, 0, n_absent, 0, frames)
    success = frames.success_curve()
    precision = frames.precision_curve()
    return SequenceScore(
        sr=100.0 * float(success[_index_of(SUCCESS_THRESHOLDS, SUCCESS_IOU)]),
        cle=float(np.mean(finite)) if finite.size else math.nan,
        auc=float(np.mean(success)),
        p20=100.0 * float(precision[_index_of(PRECISION_THRESHOLDS_PX, PRECISION_PX)]),
        n_scored=n,
        n_absent_gt=n_absent,
        n_lost=int(np.sum(np.isinf(errs))),
        frames=frames,
    )


def _index_of(thresholds: np.ndarray, value: float) -> int:
    (hit,) = np.flatnonzero(np.isclose(thresholds, value, rtol=0, atol=1e-12))
    return int(hit)


# --------------------------------------------------------------------------------------------------
# VOT long-term: tracking precision / recall over confidence thresholds


@dataclass(frozen=True)
class PrecisionRecall:
    """A tracking precision/recall curve over confidence thresholds (descending, +inf first, -inf last).

    ``f_score`` is the best F over the thresholds; ``precision_at_best``/``recall_at_best`` are Pr and
    Re at that threshold (the VOT long-term challenge's Pr, Re and F).
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray

    @property
    def f_curve(self) -> np.ndarray:
        denom = self.precision + self.recall
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(denom > 0, 2 * self.precision * self.recall / denom, 0.0)

    @property
    def best(self) -> int:
        return int(np.argmax(self.f_curve))

    @property
    def f_score(self) -> float:
        return float(self.f_curve[self.best])

    @property
    def precision_at_best(self) -> float:
        return float(self.precision[self.best])

    @property
    def recall_at_best(self) -> float:
        return float(self.recall[self.best])


def confidence_thresholds(confidences: Iterable[float | None], resolution: int = LONG_TERM_RESOLUTION) -> np.ndarray:
    """The VOT toolkit's thresholds: the finite confidences sorted high to low, thinned to
    ``resolution - 2`` evenly spaced ones, between +inf and -inf."""
    scores = np.sort(np.array([c for c in confidences if c is not None and math.isfinite(c)], dtype=float))[::-1]
    if scores.size > resolution - 2:
        delta = scores.size // (resolution - 2)
        idx = np.round(np.linspace(delta, scores.size - delta, resolution - 2)).astype(int)
        scores = scores[idx]
    return np.concatenate([[math.inf], scores, [-math.inf]])


def confidence_array(boxes: Seq[BoxXYWH | None], confidence: Seq[float | None] | None) -> np.ndarray:
    """Per-frame confidence of a reported box: NaN where the tracker reports absent; +inf where it
    reports a box without a confidence (the initialisation frame; trackers that have none), so such a
    box counts at every threshold."""
    conf = np.full(len(boxes), math.inf)
    if confidence is not None:
        for i in range(len(boxes)):
            c = confidence[i]
            if c is not None:
                conf[i] = float(c)
    conf[np.array([b is None for b in boxes], dtype=bool)] = np.nan
    return conf


def tracking_precision_recall(gt: Seq[GroundTruth], boxes: Seq[BoxXYWH | None], confidence: Seq[float | None] | None,
                              thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pr(τ) and Re(τ) of one run (Lukežič et al. 2018): at threshold τ the tracker reports the frames
    whose box has confidence ≥ τ. Pr = mean IoU over reported frames (a box on a GT-absent frame has
    IoU 0); Re = summed IoU over reported frames / frames with a GT box. Unlabelled frames count in
    neither; with no frame reported, Pr = 1 and Re = 0 (the toolkit's convention)."""
    if len(gt) != len(boxes):
        raise ValueError(f"evaluate: {len(boxes)} tracker results for {len(gt)} ground-truth frames")
    g, has_box, absent = gt_arrays(gt)
    labelled = has_box | absent
    overlap = np.zeros(len(gt))
    t = _as_array(boxes)
    both = has_box & ~np.isnan(t[:, 0])
    overlap[both] = _ious(g[both], t[both])
    conf = confidence_array(boxes, confidence)
    n_visible = int(has_box.sum())
    precision = np.ones(len(thresholds))
    recall = np.zeros(len(thresholds))
    for k, tau in enumerate(thresholds):
        shown = labelled & (conf >= tau)  # NaN (absent) is never >= tau
        if shown.any():
            precision[k] = overlap[shown].mean()
            recall[k] = overlap[shown].sum() / n_visible if n_visible else 0.0
    return precision, recall


def long_term_curves(sequences: Seq[Seq[tuple[Seq[GroundTruth], Seq[BoxXYWH | None], Seq[float | None] | None]]],
                     resolution: int = LONG_TERM_RESOLUTION) -> PrecisionRecall:
    """The VOT long-term Pr/Re curve of one tracker: ``sequences[s]`` holds the runs (seeds) of
    sequence s as (GT, boxes, confidences). Thresholds come from all its confidences; each sequence's
    curve is the mean over its runs, the tracker's curve the mean over sequences."""
    thresholds = confidence_thresholds(
        (c for runs in sequences for _, boxes, conf in runs for c in confidence_array(boxes, conf)), resolution)
    per_sequence = []
    for runs in sequences:
        curves = [tracking_precision_recall(gt, boxes, conf, thresholds) for gt, boxes, conf in runs]
        per_sequence.append(np.mean(np.array(curves), axis=0))
    if not per_sequence:
        raise ValueError("long-term curves: no runs")
    pr, re = np.mean(np.array(per_sequence), axis=0)
    return PrecisionRecall(thresholds, pr, re)


@dataclass(frozen=True)
class SeedSummary:
    """A metric over several seeds of a randomised tracker: mean ± sample sd, min, max."""

    mean: float
    sd: float
    lo: float
    hi: float
    n: int

    @classmethod
    def of(cls, values: Seq[float]) -> SeedSummary:
        v = np.asarray([x for x in values if not math.isnan(x)], dtype=float)
        if v.size == 0:
            return cls(math.nan, math.nan, math.nan, math.nan, 0)
        sd = float(v.std(ddof=1)) if v.size > 1 else 0.0
        return cls(float(v.mean()), sd, float(v.min()), float(v.max()), int(v.size))

    def format(self, digits: int = 1) -> str:
        if self.n == 0:
            return "-"
        if self.n == 1:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.sd:.{digits}f}"
