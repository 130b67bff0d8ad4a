"""What ``ctrack report`` draws from: per (sequence, tracker) the GT and one run trace per seed.

A :class:`ResultsRecord` holds the GT of the frames it covers and, per seed, the boxes (None = the
tracker reported the target absent), the confidences (``StepResult.score``) and — for trackers whose
per-frame detail carries them (``rgbd``) — the fired Table 1 row and the feedback mode; plus where it
came from (parameters, command, software version). Scores are always computed from these through
``sessions.evaluate``, so a report can apply any protocol.

Records are built from stored runs of the session store (:func:`records_from_runs`: runs of one
session with the same tracker and parameters become the seeds of one record), from run records
(:mod:`sessions.records`: what ``ctrack table/sweep/tune --json`` print and studies store;
:func:`records_from_run_records`) and from live runs (:func:`run_trace`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from app.running import TrackOutcome
from sessions.evaluate import Protocol, SequenceScore, evaluate
from sessions.frames import ABSENT, UNLABELLED, GroundTruth
from sessions.records import RunRecord
from tracker.types import BoxXYWH


@dataclass(frozen=True)
class RunTrace:
    """One seed's run over a record's frames: boxes, confidences and (rgbd) the feedback per frame."""

    seed: int | None
    fps: float
    boxes: tuple[BoxXYWH | None, ...]
    confidence: tuple[float | None, ...]
    feedback_row: tuple[int | None, ...] | None = None
    feedback_mode: tuple[str | None, ...] | None = None


def run_trace(outcome: TrackOutcome, seed: int | None) -> RunTrace:
    """The trace of a ``app.running.track`` run over the whole sequence (None before its start)."""
    return _trace_of(seed, float(outcome.stats.fps), len(outcome.boxes), 0,
                     ((r.index, r.box_xywh, r.score, r.detail) for r in outcome.records))


def _trace_of(seed: int | None, fps: float, n: int, offset: int,
              frames: Iterable[tuple[int, BoxXYWH | None, float | None, Any]]) -> RunTrace:
    """A trace over ``n`` frames from (sequence index, box, score, detail); frame ``offset`` is its first."""
    boxes: list[BoxXYWH | None] = [None] * n
    confidence: list[float | None] = [None] * n
    rows: list[int | None] = [None] * n
    modes: list[str | None] = [None] * n
    has_feedback = False
    for index, box, score, detail in frames:
        i = index - offset
        boxes[i], confidence[i] = box, _finite_or_none(score)
        row, mode = _feedback_of(detail)
        if row is not None:
            has_feedback = True
            rows[i], modes[i] = row, mode
    return RunTrace(seed, fps, tuple(boxes), tuple(confidence), tuple(rows) if has_feedback else None,
                    tuple(modes) if has_feedback else None)


def _feedback_of(detail: Any) -> tuple[int | None, str | None]:
    """(Table 1 row, feedback mode) of a frame's detail: a typed record or its stored JSON form."""
    if detail is None:
        return None, None
    get = detail.get if isinstance(detail, dict) else lambda k: getattr(detail, k, None)
    row, mode = get("row_id"), get("mode")
    if row is None:
        return None, None
    return int(row), None if mode is None else str(getattr(mode, "value", mode))


def _finite_or_none(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


@dataclass(frozen=True)
class ResultsRecord:
    """One (sequence, tracker): the GT of the frames it covers and one :class:`RunTrace` per seed."""

    sequence: str
    tracker: str
    gt: tuple[GroundTruth, ...]
    runs: tuple[RunTrace, ...]
    label: str = ""
    source: str = ""
    first_frame: int = 0
    """The sequence index of ``gt[0]``."""
    params: dict[str, Any] | None = None
    command: str = ""
    software_version: str = ""
    where: str = field(default="", compare=False)
    """Where the record was read from (file:line, run id), for messages; not written."""

    @property
    def name(self) -> str:
        """What plots and tables call it: the label, else the tracker."""
        return self.label or self.tracker

    @property
    def seeds(self) -> list[int | None]:
        return [r.seed for r in self.runs]

    def scores(self, protocol: Protocol | str = Protocol.PRINCETON) -> list[SequenceScore]:
        """One score per run, through ``sessions.evaluate``."""
        return [evaluate(self.gt, r.boxes, protocol) for r in self.runs]

def records_from_runs(store: Any, run_ids: Iterable[int]) -> list[ResultsRecord]:
    """Finished runs of the session store as records: runs of one session with the same tracker, the
    same parameters and the same first frame are the seeds of one record (labelled with the tracker, or
    ``tracker #id`` where a tracker has several such groups in a session). Each run is scored against
    the GT revision it was scored against when it finished."""
    from sessions.store import RunStatus

    groups: dict[tuple[str, str, str, int, int | None], list[Any]] = {}
    for run_id in run_ids:
        info = store.get_run(run_id)
        if info.status is not RunStatus.FINISHED:
            raise ValueError(f"run {run_id} ({info.tracker} on session {info.session}) is {info.status.value}, "
                             "not finished")
        frames = store.run_frames(run_id)
        if not frames:
            raise ValueError(f"run {run_id} has no stored frames")
        key = (info.session, info.tracker, json.dumps(info.params, sort_keys=True), frames[0].frame, info.gt_revision)
        groups.setdefault(key, []).append((info, frames))
    per_tracker: dict[tuple[str, str], int] = {}
    for session, tracker, *_ in groups:
        per_tracker[(session, tracker)] = per_tracker.get((session, tracker), 0) + 1
    records = []
    for (session, tracker, _, start, revision), runs in groups.items():
        stop = max(f[-1].frame for _, f in runs) + 1
        gt = store.ground_truth(session, at_revision=revision)[start:stop]
        traces = []
        for info, frames in runs:
            tracker_s = sum(f.time_ms for f in frames) / 1e3
            traces.append(_trace_of(info.seed, len(frames) / tracker_s if tracker_s > 0 else math.inf, stop - start,
                                    start, ((f.frame, f.box, f.score, f.detail) for f in frames)))
        ids = [info.id for info, _ in runs]
        first = runs[0][0]
        records.append(ResultsRecord(
            sequence=session,
            tracker=tracker,
            gt=tuple(gt),
            runs=tuple(traces),
            label=tracker if per_tracker[(session, tracker)] == 1 else f"{tracker} #{ids[0]}",
            source=store.get_session(session).sequence_path,
            first_frame=start,
            params=first.params,
            command=f"stored run{'s' * (len(ids) > 1)} {', '.join(map(str, ids))} of session {session} "
                    f"(GT revision {revision})",
            software_version=first.software_version,
            where=f"run{'s' * (len(ids) > 1)} {', '.join(map(str, ids))}",
        ))
    return records


def records_from_run_records(runs: Iterable[RunRecord], where: str = "records") -> list[ResultsRecord]:
    """Run records (``table/sweep/tune --json``, a study's runs) as report records: runs on one sequence
    with the same tracker, parameters and first frame are the seeds of one record.

    A tracker run with one parameter set is labelled with its name; with several (a sweep), each set
    is labelled with its point (``rgbd lambda1_px=15``), so the overall curves compare the points.
    Summary-only records (a tune's trials keep no per-frame data) are left out; ValueError when
    nothing is left."""
    from app.jobs.space import format_point

    kept = [r for r in runs if r.frames is not None]
    if not kept:
        raise ValueError(f"{where}: no run has per-frame data (a tune keeps only summaries of its trials; its "
                         "--test runs, sweep --json and table --json keep them)")
    configs: dict[str, list[str]] = {}  # tracker -> its distinct parameter sets, in order of appearance
    for r in kept:
        text = json.dumps(dict(r.params), sort_keys=True)
        if text not in configs.setdefault(r.tracker, []):
            configs[r.tracker].append(text)
    groups: dict[tuple[str, str, str, int], list[RunRecord]] = {}
    for r in kept:
        groups.setdefault((r.source, r.tracker, json.dumps(dict(r.params), sort_keys=True), r.start_frame),
                          []).append(r)
    out = []
    for (source, tracker, params_text, start), members in groups.items():
        members.sort(key=lambda r: r.seed)
        first = members[0]
        if len(configs[tracker]) == 1:
            label = tracker
        elif first.point:
            label = f"{tracker} {format_point(first.point)}"
        else:
            label = f"{tracker} #{configs[tracker].index(params_text) + 1}"
        traces = []
        for r in members:
            frames = r.frames
            assert frames is not None
            boxes = tuple(None if b is None else BoxXYWH(*b) for b in frames.box[start:])
            traces.append(RunTrace(r.seed, r.fps, boxes, tuple(frames.score[start:]),
                                   None if frames.feedback_row is None else tuple(frames.feedback_row[start:]),
                                   None if frames.feedback_mode is None else tuple(frames.feedback_mode[start:])))
        gt = tuple(GroundTruth.box(*g) if isinstance(g, tuple) else ABSENT if g == "absent" else UNLABELLED
                   for g in first.frames.gt[start:])  # type: ignore[union-attr]
        point = f", point {format_point(first.point)}" if first.point else ""
        out.append(ResultsRecord(
            sequence=first.sequence, tracker=tracker, gt=gt, runs=tuple(traces), label=label, source=source,
            first_frame=start, params=dict(first.params),
            command=next((r.command for r in members if r.command), "")
            or f"{tracker} seeds {', '.join(str(r.seed) for r in members)}{point} from {where}",
            software_version=first.software_version, where=where))
    return out
