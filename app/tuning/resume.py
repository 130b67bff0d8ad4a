"""Incremental re-runs: when only Table 1's band thresholds moved, re-track from the first frame they change.

The feedback thresholds (``tracker.feedback.DECISION_PARAMS``: the bands' boundaries) enter the rgbd
tracker only through decisions (``tracker.feedback.decision_inputs``: the frame's cell, and while
lost the recovery test's agreement). The
measures of a frame depend only on the state before it. So up to the first frame where a moved
threshold changes a decision, the new run is *identical* to the old one (same seed, same inputs).
The re-run can therefore restart from a tracker checkpoint just before that frame instead of
from the start frame.

:func:`first_affected_frame` finds that frame from the old run's own ``FeedbackRecord`` s. It
errs on the early side: a LOST frame whose agreement differs counts as affected even if the depth
part of the recovery test would have failed anyway.

Correctness rests on one property of the tracker: a checkpoint (``copy.deepcopy`` of the tracker,
RNG included) given the new parameters continues exactly as a fresh tracker with those parameters
would at that point. ``tests/test_tuning_resume.py`` checks this end to end (resumed run == full
run, frame by frame); :func:`resumable_change` only allows the band thresholds, nothing that a
tracker might have baked into its state at ``init``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence as Seq
from typing import Any

from tracker.feedback import (
    DECISION_PARAMS, MEASURES, Cell, Evidence, FeedbackParams, FeedbackRecord, Mode, decision_inputs,
)
from tracker.types import FrameRecord


def _feedback(params: Any) -> FeedbackParams | None:
    fb = getattr(params, "feedback", None)
    return fb if isinstance(fb, FeedbackParams) else None


def resumable_change(old: Any, new: Any) -> bool:
    """True if ``new`` differs from ``old`` only in the decision thresholds of ``feedback``."""
    if type(old) is not type(new) or not dataclasses.is_dataclass(old):
        return False
    fo, fn = _feedback(old), _feedback(new)
    if fo is None or fn is None:
        return False
    blank = {f: getattr(fo, f) for f in DECISION_PARAMS}
    # Put the old thresholds into the new params: if that gives the old params, nothing else moved.
    return dataclasses.replace(new, feedback=dataclasses.replace(fn, **blank)) == old


def first_affected_frame(records: Seq[FrameRecord], old: FeedbackParams, new: FeedbackParams) -> int | None:
    """The first frame whose decision differs under ``new``; None if no decision changes.

    Raises:
        ValueError: a record after the first has no feedback record (not an rgbd run).
    """
    for r in records[1:]:  # records[0] is the initialisation frame: no decision there
        fb = r.detail
        if not isinstance(fb, FeedbackRecord):
            raise ValueError(f"frame {r.index}: no feedback record, cannot resume this run")
        ev = Evidence(**{m.field: m.value(fb) for m in MEASURES})
        lost = fb.prev_mode is not Mode.TRACKING
        before = decision_inputs(ev, lost, old)
        if before[0] != Cell(*fb.cell):
            # The tracker decided this cell some other way: the record does not explain the decision.
            raise ValueError(f"frame {r.index}: recorded cell {fb.cell} is not cell_of its measures")
        if decision_inputs(ev, lost, new) != before:
            return r.index
    return None
