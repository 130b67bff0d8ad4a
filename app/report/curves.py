"""Curves of results records, aggregated the way the OTB toolkit and got10k do.

Per (sequence, tracker): each seed's success curve (fraction of frames with IoU > t, t = 0…1 in 21
steps) and precision curve (fraction with centre error ≤ t px, t = 0…50) from
``sessions.evaluate``; the sequence's curve is their mean over seeds. Over all sequences: the mean of
the sequences' curves (got10k's ``np.mean(succ_curve, axis=0)``: every sequence weighs the same,
however long). AUC is the mean of a success curve, SR its value at 0.5, P@20 the precision curve at
20 px. Under ``vot-lt`` each tracker also gets the long-term precision/recall curve.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from dataclasses import dataclass

import numpy as np

from app.report.records import ResultsRecord
from sessions.evaluate import (
    PRECISION_PX,
    PRECISION_THRESHOLDS_PX,
    SUCCESS_IOU,
    SUCCESS_THRESHOLDS,
    PrecisionRecall,
    Protocol,
    SequenceScore,
    long_term_curves,
    protocol_of,
    tracking_precision_recall,
)

_SR_INDEX = int(np.flatnonzero(np.isclose(SUCCESS_THRESHOLDS, SUCCESS_IOU))[0])
_P20_INDEX = int(np.flatnonzero(np.isclose(PRECISION_THRESHOLDS_PX, PRECISION_PX))[0])


@dataclass(frozen=True)
class Curves:
    """A success curve over ``SUCCESS_THRESHOLDS`` and a precision curve over ``PRECISION_THRESHOLDS_PX``."""

    success: np.ndarray
    precision: np.ndarray

    @property
    def auc(self) -> float:
        return float(np.mean(self.success))

    @property
    def sr(self) -> float:
        """% of frames with IoU > 0.5."""
        return 100.0 * float(self.success[_SR_INDEX])

    @property
    def p20(self) -> float:
        """% of frames within 20 px."""
        return 100.0 * float(self.precision[_P20_INDEX])

    @classmethod
    def mean_of(cls, curves: Seq[Curves]) -> Curves:
        """Point-wise mean, ignoring curves that are NaN (nothing scored)."""
        s = np.array([c.success for c in curves])
        p = np.array([c.precision for c in curves])
        return cls(_nanmean(s), _nanmean(p))


def _nanmean(a: np.ndarray) -> np.ndarray:
    ok = ~np.isnan(a)
    n = ok.sum(axis=0)
    return np.where(n > 0, np.where(ok, a, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan)


@dataclass(frozen=True)
class SequenceResult:
    """One (sequence, tracker): its record, one score per seed and the seed-mean curves."""

    record: ResultsRecord
    scores: tuple[SequenceScore, ...]
    curves: Curves
    long_term: PrecisionRecall | None = None


@dataclass(frozen=True)
class Evaluation:
    """Every record scored under one protocol; ``names`` and ``sequences`` in first-seen order."""

    protocol: Protocol
    names: tuple[str, ...]
    sequences: tuple[str, ...]
    cells: dict[tuple[str, str], SequenceResult]
    overall: dict[str, Curves]
    long_term: dict[str, PrecisionRecall]

    def cell(self, sequence: str, name: str) -> SequenceResult | None:
        return self.cells.get((sequence, name))

    def sequences_of(self, name: str) -> list[str]:
        return [s for s in self.sequences if (s, name) in self.cells]


def run_curves(score: SequenceScore) -> Curves:
    return Curves(score.frames.success_curve(), score.frames.precision_curve())


def evaluate_records(records: Seq[ResultsRecord], protocol: Protocol | str = Protocol.PRINCETON) -> Evaluation:
    """Score every record's runs and aggregate the curves (see the module docstring)."""
    protocol = protocol_of(protocol)
    if not records:
        raise ValueError("no results records to evaluate")
    cells: dict[tuple[str, str], SequenceResult] = {}
    for rec in records:
        key = (rec.sequence, rec.name)
        if key in cells:
            raise ValueError(f"{rec.sequence} / {rec.name} appears twice ({cells[key].record.where} and {rec.where}); "
                             "give each run a distinct label")
        scores = tuple(rec.scores(protocol))
        cells[key] = SequenceResult(rec, scores, Curves.mean_of([run_curves(s) for s in scores]))
    names = tuple(dict.fromkeys(r.name for r in records))
    sequences = tuple(dict.fromkeys(r.sequence for r in records))
    overall = {n: Curves.mean_of([cells[(s, n)].curves for s in sequences if (s, n) in cells]) for n in names}
    long_term: dict[str, PrecisionRecall] = {}
    if protocol is Protocol.VOT_LT:
        for n in names:
            mine = [cells[(s, n)] for s in sequences if (s, n) in cells]
            runs = [[(c.record.gt, r.boxes, r.confidence) for r in c.record.runs] for c in mine]
            long_term[n] = long_term_curves(runs)
            thresholds = long_term[n].thresholds
            for c in mine:
                cells[(c.record.sequence, n)] = _with_long_term(c, thresholds)
    return Evaluation(protocol, names, sequences, cells, overall, long_term)


def _with_long_term(cell: SequenceResult, thresholds: np.ndarray) -> SequenceResult:
    """The sequence's own Pr/Re curve at the tracker-wide thresholds (as the VOT toolkit computes it)."""
    curves = [tracking_precision_recall(cell.record.gt, r.boxes, r.confidence, thresholds) for r in cell.record.runs]
    pr, re = np.mean(np.array(curves), axis=0)
    return SequenceResult(cell.record, cell.scores, cell.curves, PrecisionRecall(thresholds, pr, re))

