"""Run records: one tracker run (sequence × seed × parameter set), as ``table``, ``sweep`` and ``tune``
emit them and ``ctrack report`` reads them. One format, versioned, documented here.

A record is a JSON object (format ``ctrack.run``, version 1)::

    format          "ctrack.run"
    version         1 (a reader refuses a newer version, naming it)
    sequence        display name
    source          how it was opened: a folder path, ``synth:NAME[:SEED]``, or ``session:NAME``
    session         store session name, or null; gt_revision: that session's GT revision, or null
    tracker, seed   registry name; seed of the run
    params          the complete parameter set (``tracker.params.to_dict``)
    point           the sweep/tune point: {dotted parameter path: value} over the base set ({} for table)
    start_frame     frame the tracker was initialised on (its first GT box); n_frames: sequence length
    metrics         sr (%), cle (px), auc (0..1), p20 (%), n_scored, n_absent_gt, n_lost — the rules of
                    :mod:`sessions.evaluate`; cle/p20 are null when no frame has both boxes
    fps             tracker-only frames per second (decoding excluded); tracker_s its seconds
    job_s           the job's wall time on its worker (decoding and scoring included); worker: host:pid
    software_version  what ran (:func:`sessions.store.software_version`)
    command         the ctrack command line that made the run ("" when not known; older records lack it)
    frames          null (summary-only: ``tune`` trials) or per-frame arrays of length n_frames:
        iou[i]              float; null = not scored (GT unlabelled)
        centre_error_px[i]  float; null = no GT box there, or the tracker reported absent on a GT box
                            (then gt[i] is a box and the frame fails every precision threshold)
        box[i]              tracker box [x, y, w, h] (0-based px); null = absent or before start_frame
        gt[i]               [x, y, w, h], "absent", or null (unlabelled)
        score[i]            the tracker's confidence (``StepResult.score``); null = none or before start_frame
        feedback_row[i], feedback_mode[i]
                            for trackers whose per-frame detail has a Table 1 ``row_id`` and a ``mode``
                            (``rgbd``): the fired row and the feedback mode; the two keys are null otherwise

Success curves are read from ``iou`` (scored frames), precision curves from ``centre_error_px`` over
the frames whose ``gt`` is a box; :meth:`RunFrames.frame_scores` gives exactly the arrays of
:func:`sessions.evaluate.score_frames` (``+inf`` for a miss), so every curve follows one rule set.

Files: :func:`read_records` accepts ``table --json`` output (one object per line, each holding its
runs under ``"records"``), ``sweep``/``tune --json`` output (one object with ``"records"``) and files of
bare records, one per line.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sessions.errors import DatasetError
from sessions.evaluate import FrameScores, SequenceScore
from sessions.frames import GroundTruth, GTState
from tracker.types import BoxXYWH, FrameRecord

FORMAT = "ctrack.run"
VERSION = 1
METRICS = ("sr", "cle", "auc", "p20", "n_scored", "n_absent_gt", "n_lost")


def run_key(source: str, tracker: str, point: Mapping[str, Any], seed: int) -> str:
    """The identity of a run within a study: sequence source, tracker, point and seed."""
    return json.dumps([source, tracker, dict(point), seed], sort_keys=True)


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _box_json(b: BoxXYWH) -> tuple[float, float, float, float]:
    x, y, w, h = (round(float(v), 3) for v in b)
    return x, y, w, h


@dataclass(frozen=True)
class RunFrames:
    """The per-frame part of a record (see the module docstring for what null means in each array)."""

    iou: tuple[float | None, ...]
    centre_error_px: tuple[float | None, ...]
    box: tuple[tuple[float, float, float, float] | None, ...]
    gt: tuple[tuple[float, float, float, float] | str | None, ...]
    score: tuple[float | None, ...]
    feedback_row: tuple[int | None, ...] | None = None
    feedback_mode: tuple[str | None, ...] | None = None

    @classmethod
    def of(cls, gt: Sequence[GroundTruth], boxes: Sequence[BoxXYWH | None], scores: FrameScores,
           records: Iterable[FrameRecord] = ()) -> RunFrames:
        """The arrays of one run: ``records`` (the tracker's per-frame output) give score and feedback."""
        n = len(gt)
        confidence: list[float | None] = [None] * n
        rows: list[int | None] = [None] * n
        modes: list[str | None] = [None] * n
        for r in records:
            confidence[r.index] = None if r.score is None else _num(float(r.score))
            row = getattr(r.detail, "row_id", None)
            if row is not None:
                mode = getattr(r.detail, "mode", None)
                rows[r.index], modes[r.index] = int(row), None if mode is None else str(getattr(mode, "value", mode))
        has_feedback = any(v is not None for v in rows)
        return cls(
            iou=tuple(None if math.isnan(v) else round(float(v), 6) for v in scores.iou),
            centre_error_px=tuple(_num(round(float(v), 4)) if math.isfinite(v) else None
                                  for v in scores.centre_error_px),
            box=tuple(None if b is None else _box_json(b) for b in boxes),
            # GroundTruth holds a box exactly when its state is BOX
            gt=tuple(_box_json(g.box_xywh) if g.box_xywh is not None else
                     ("absent" if g.state is GTState.ABSENT else None) for g in gt),
            score=tuple(confidence),
            feedback_row=tuple(rows) if has_feedback else None,
            feedback_mode=tuple(modes) if has_feedback else None,
        )

    def frame_scores(self) -> FrameScores:
        """The arrays :func:`sessions.evaluate.score_frames` gave: NaN = not scored, +inf = a miss."""
        iou = np.array([np.nan if v is None else v for v in self.iou], dtype=float)
        err = np.full(len(self.gt), np.nan)
        for i, (e, g) in enumerate(zip(self.centre_error_px, self.gt)):
            if isinstance(g, tuple):
                err[i] = math.inf if e is None else e
        return FrameScores(iou, err)

    def to_json(self) -> dict[str, Any]:
        return {"iou": list(self.iou), "centre_error_px": list(self.centre_error_px),
                "box": [None if b is None else list(b) for b in self.box],
                "gt": [list(g) if isinstance(g, tuple) else g for g in self.gt], "score": list(self.score),
                "feedback_row": None if self.feedback_row is None else list(self.feedback_row),
                "feedback_mode": None if self.feedback_mode is None else list(self.feedback_mode)}

    @classmethod
    def from_json(cls, data: Any, n_frames: int, where: str) -> RunFrames:
        if not isinstance(data, dict):
            raise ValueError(f"{where}: 'frames' must be an object or null")
        arrays: dict[str, list[Any] | None] = {}
        for key in ("iou", "centre_error_px", "box", "gt", "score", "feedback_row", "feedback_mode"):
            values = data.get(key)
            if values is None and key.startswith("feedback_"):
                arrays[key] = None
                continue
            if not isinstance(values, list) or len(values) != n_frames:
                raise ValueError(f"{where}: frames.{key} must be a list of n_frames = {n_frames} values")
            arrays[key] = values
        for key, kinds in (("iou", (int, float)), ("centre_error_px", (int, float)), ("score", (int, float)),
                           ("feedback_row", int), ("feedback_mode", str)):
            for i, v in enumerate(arrays[key] or ()):
                if v is not None and (isinstance(v, bool) or not isinstance(v, kinds)):
                    raise ValueError(f"{where}: frames.{key}[{i}] has the wrong type ({v!r})")

        def box(v: Any, i: int, key: str, absent_ok: bool = False) -> Any:
            if v is None or (absent_ok and v == "absent"):
                return v
            if isinstance(v, list) and len(v) == 4 and all(isinstance(x, (int, float)) for x in v):
                return tuple(float(x) for x in v)
            raise ValueError(f"{where}: frames.{key}[{i}] must be [x, y, w, h]" +
                             (", \"absent\"" if absent_ok else "") + f" or null, got {v!r}")

        def required(key: str) -> list[Any]:
            values = arrays[key]
            assert values is not None  # only the feedback_ arrays may be null, checked above
            return values

        return cls(tuple(required("iou")), tuple(required("centre_error_px")),
                   tuple(box(v, i, "box") for i, v in enumerate(required("box"))),
                   tuple(box(v, i, "gt", True) for i, v in enumerate(required("gt"))), tuple(required("score")),
                   None if arrays["feedback_row"] is None else tuple(arrays["feedback_row"]),
                   None if arrays["feedback_mode"] is None else tuple(arrays["feedback_mode"]))


@dataclass(frozen=True)
class RunRecord:
    """One run (see the module docstring for each field)."""

    sequence: str
    source: str
    tracker: str
    seed: int
    params: Mapping[str, Any]
    start_frame: int
    n_frames: int
    metrics: Mapping[str, float | int | None]
    fps: float
    tracker_s: float
    job_s: float
    worker: str
    software_version: str
    point: Mapping[str, Any] = field(default_factory=dict)
    session: str | None = None
    gt_revision: int | None = None
    frames: RunFrames | None = None
    command: str = ""

    @property
    def key(self) -> str:
        """What identifies the run within a study (:func:`run_key`)."""
        return run_key(self.source, self.tracker, self.point, self.seed)

    @classmethod
    def metrics_of(cls, score: SequenceScore) -> dict[str, float | int | None]:
        return {k: (_num(v) if isinstance(v, float) else v) for k, v in score.summary().items()}

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "version": VERSION,
            "sequence": self.sequence, "source": self.source, "session": self.session,
            "gt_revision": self.gt_revision, "tracker": self.tracker, "seed": self.seed,
            "params": dict(self.params), "point": dict(self.point),
            "start_frame": self.start_frame, "n_frames": self.n_frames,
            "metrics": dict(self.metrics), "fps": _num(self.fps), "tracker_s": round(self.tracker_s, 6),
            "job_s": round(self.job_s, 6), "worker": self.worker, "software_version": self.software_version,
            "command": self.command,
            "frames": None if self.frames is None else self.frames.to_json(),
        }

    def without_frames(self) -> RunRecord:
        from dataclasses import replace

        return replace(self, frames=None)

    @classmethod
    def from_json(cls, data: Any, where: str = "record") -> RunRecord:
        """A record from its JSON object; ValueError names the field (and ``where``)."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
        if data.get("format") != FORMAT:
            raise ValueError(f"{where}: not a ctrack run record (format {data.get('format')!r}, expected {FORMAT!r})")
        version = data.get("version")
        if not isinstance(version, int) or version < 1:
            raise ValueError(f"{where}: bad record version {version!r}")
        if version > VERSION:
            raise ValueError(f"{where}: record version {version} is newer than this ctrack reads ({VERSION}); "
                             "upgrade ctrack")

        def get(key: str, types: type | tuple[type, ...], optional: bool = False) -> Any:
            v = data.get(key)
            if v is None and optional:
                return None
            if not isinstance(v, types) or isinstance(v, bool) and bool not in (types if isinstance(types, tuple)
                                                                                 else (types,)):
                raise ValueError(f"{where}: field {key!r} has the wrong type ({type(v).__name__})")
            return v

        metrics = get("metrics", dict)
        missing = [m for m in METRICS if m not in metrics]
        if missing:
            raise ValueError(f"{where}: metrics lack {missing}")
        n_frames = get("n_frames", int)
        frames = data.get("frames")
        return cls(
            sequence=get("sequence", str), source=get("source", str), tracker=get("tracker", str),
            seed=get("seed", int), params=get("params", dict), start_frame=get("start_frame", int),
            n_frames=n_frames, metrics=metrics, fps=float(get("fps", (int, float), True) or math.nan),
            tracker_s=float(get("tracker_s", (int, float))), job_s=float(get("job_s", (int, float))),
            worker=get("worker", str), software_version=get("software_version", str),
            point=get("point", dict), session=get("session", str, True),
            gt_revision=get("gt_revision", int, True), command=get("command", str, True) or "",
            frames=None if frames is None else RunFrames.from_json(frames, n_frames, where),
        )


def records_in(obj: Any, where: str) -> Iterator[RunRecord]:
    """The records held by one JSON value: a record, or an object with a ``records`` list."""
    if isinstance(obj, dict) and obj.get("format") == FORMAT:
        yield RunRecord.from_json(obj, where)
    elif isinstance(obj, dict) and isinstance(obj.get("records"), list):
        for i, r in enumerate(obj["records"]):
            yield RunRecord.from_json(r, f"{where}, records[{i}]")
    else:
        raise ValueError(f"{where}: neither a run record nor an object with 'records'")


def read_records(path: Path | str) -> list[RunRecord]:
    """Every record in a file written by ``table/sweep/tune --json`` or holding bare records, one per line.

    Raises DatasetError naming the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DatasetError(path, "results file not found") from None
    except UnicodeDecodeError:
        raise DatasetError(path, "not UTF-8 text") from None
    try:
        whole = json.loads(text)
    except json.JSONDecodeError:
        whole = None
    if whole is not None:
        try:
            return list(records_in(whole, "record"))
        except ValueError as err:
            raise DatasetError(path, str(err)) from None
    out: list[RunRecord] = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            out.extend(records_in(json.loads(line), "record"))
        except json.JSONDecodeError as err:
            raise DatasetError(path, f"not JSON ({err.msg})", line=n) from None
        except ValueError as err:
            raise DatasetError(path, str(err), line=n) from None
    return out


def dump_lines(records: Iterable[RunRecord]) -> str:
    """Records as JSON lines (strict JSON: no NaN)."""
    return "".join(json.dumps(r.to_json(), allow_nan=False) + "\n" for r in records)
