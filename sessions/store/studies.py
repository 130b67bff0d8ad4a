"""Studies: what ``ctrack sweep`` and ``ctrack tune`` computed, kept so a rerun resumes instead of restarting.

A study has a unique name, a kind (``sweep`` or ``tune``) and a JSON *definition* — everything that
decides its results (tracker, base parameters, sequences and their GT revisions, seeds, grid or search
space, folds, objective). Opening a study by name with a different definition is refused, so
resumed trials are never mixed with ones computed on other terms. It holds:

* trials — one per grid point or optimiser trial: the point (``{dotted path: value}``), a state
  (running → complete | failed), the objective value and a JSON summary;
* runs — each finished job's record (:mod:`sessions.records`), stored the moment it comes back,
  keyed by :func:`sessions.records.run_key`, so a killed command loses no finished job;
* tuned parameter sets — named, versioned parameter sets not tied to one session (a tune's best
  set), which ``--preset NAME`` of track/table/bench resolves.

Every write is one transaction (:class:`sessions.store.db.Database`).
"""

from __future__ import annotations

import builtins
import enum
import json
import sqlite3
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sessions.errors import StoreError
from sessions.records import RunRecord
from sessions.store.common import validate_name, versioned_row
from sessions.store.db import Database


class StudyKind(enum.Enum):
    SWEEP = "sweep"
    TUNE = "tune"


class TrialState(enum.Enum):
    RUNNING = "running"
    COMPLETE = "complete"
    FAILED = "failed"


@dataclass(frozen=True)
class StudyInfo:
    id: int
    name: str
    kind: StudyKind
    definition: dict[str, Any]
    created_at: float
    updated_at: float
    n_trials: int
    n_complete: int
    n_runs: int


@dataclass(frozen=True)
class TrialInfo:
    number: int
    point: dict[str, Any]
    state: TrialState
    value: float | None
    summary: dict[str, Any] | None
    created_at: float
    finished_at: float | None


@dataclass(frozen=True)
class TunedParams:
    """A named, versioned parameter set of a tracker (``params`` is the full ``to_dict``)."""

    id: int
    name: str
    version: int
    tracker: str
    params: dict[str, Any]
    study: str | None
    note: str
    created_at: float


def _json(value: Any, what: str) -> str:
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what}: not JSON-serialisable ({err})") from None


_STUDY_SELECT = (
    "SELECT s.id, s.name, s.kind, s.definition_json, s.created_at, s.updated_at, "
    "(SELECT count(*) FROM study_trials t WHERE t.study_id = s.id), "
    "(SELECT count(*) FROM study_trials t WHERE t.study_id = s.id AND t.state = 'complete'), "
    "(SELECT count(*) FROM study_runs r WHERE r.study_id = s.id) FROM studies s"
)
_TUNED_SELECT = ("SELECT p.id, p.name, p.version, p.tracker, p.params_json, s.name, p.note, p.created_at "
                 "FROM tuned_params p LEFT JOIN studies s ON s.id = p.study_id")


def _study(r: tuple[Any, ...]) -> StudyInfo:
    sid, name, kind, definition, created, updated, n_trials, n_complete, n_runs = r
    return StudyInfo(int(sid), name, StudyKind(kind), json.loads(definition), float(created), float(updated),
                     int(n_trials), int(n_complete), int(n_runs))


def _trial(r: tuple[Any, ...]) -> TrialInfo:
    number, point, state, value, summary, created, finished = r
    return TrialInfo(int(number), json.loads(point), TrialState(state), None if value is None else float(value),
                     None if summary is None else json.loads(summary), float(created),
                     None if finished is None else float(finished))


def _tuned(r: tuple[Any, ...]) -> TunedParams:
    pid, name, version, tracker, params, study, note, created = r
    return TunedParams(int(pid), name, int(version), tracker, json.loads(params), study, note, float(created))


class Studies:
    """The studies aggregate over the store's :class:`Database` (``Store.studies``)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    # ---- studies -------------------------------------------------------------------------------

    def open(self, name: str, kind: StudyKind, definition: Mapping[str, Any]) -> StudyInfo:
        """The study ``name``, created with ``definition`` if new. An existing study of another kind
        or definition is refused (StoreError naming what differs)."""
        validate_name(name, "study name")
        text = _json(dict(definition), f"study {name!r}")
        now = time.time()

        def body(c: sqlite3.Connection) -> int:
            row = c.execute("SELECT id, kind, definition_json FROM studies WHERE name = ?", (name,)).fetchone()
            if row is None:
                return int(c.execute("INSERT INTO studies (name, kind, definition_json, created_at, updated_at) "
                                     "VALUES (?, ?, ?, ?, ?) RETURNING id", (name, kind.value, text, now, now)
                                     ).fetchone()[0])
            if row[1] != kind.value:
                raise StoreError(f"study {name!r} is a {row[1]}, not a {kind.value}; choose another name")
            if row[2] != text:
                old = json.loads(row[2])
                differ = sorted(k for k in set(old) | set(definition) if old.get(k) != definition.get(k))
                raise StoreError(f"study {name!r} exists with a different {', '.join(differ)}; rerun its own "
                                 "command to resume it, or choose another --study name")
            return int(row[0])

        sid = self._db.write(body, f"opening study {name!r}")
        return self._db.read(lambda c: _study(c.execute(_STUDY_SELECT + " WHERE s.id = ?", (sid,)).fetchone()))

    def get(self, name: str) -> StudyInfo:
        def body(c: sqlite3.Connection) -> StudyInfo:
            row = c.execute(_STUDY_SELECT + " WHERE s.name = ?", (name,)).fetchone()
            if row is None:
                known = [r[0] for r in c.execute("SELECT name FROM studies ORDER BY name")]
                raise StoreError(f"no study {name!r}; known: {', '.join(known) or 'none'}")
            return _study(row)

        return self._db.read(body)

    def list(self) -> list[StudyInfo]:
        return self._db.read(lambda c: [_study(r) for r in c.execute(_STUDY_SELECT + " ORDER BY s.name")])

    def delete(self, name: str) -> None:
        sid = self.get(name).id
        self._db.write(lambda c: c.execute("DELETE FROM studies WHERE id = ?", (sid,)), f"deleting study {name!r}")

    # ---- trials --------------------------------------------------------------------------------

    def start_trial(self, study: str, number: int, point: Mapping[str, Any]) -> TrialInfo:
        """Record trial ``number`` at ``point`` as running (a trial of that number with the same point
        is left as it is; another point under the same number is refused)."""
        text = _json(dict(point), f"study {study!r} trial {number}")
        now = time.time()

        def body(c: sqlite3.Connection) -> tuple[Any, ...]:
            sid = self._sid(c, study)
            row = c.execute("SELECT point_json FROM study_trials WHERE study_id = ? AND number = ?",
                            (sid, number)).fetchone()
            if row is None:
                c.execute("INSERT INTO study_trials (study_id, number, point_json, state, created_at) "
                          "VALUES (?, ?, ?, 'running', ?)", (sid, number, text, now))
            elif row[0] != text:
                raise StoreError(f"study {study!r}: trial {number} was stored with another point")
            c.execute("UPDATE studies SET updated_at = ? WHERE id = ?", (now, sid))
            return self._trial_row(c, sid, number)

        return _trial(self._db.write(body, f"starting trial {number} of study {study!r}"))

    def finish_trial(self, study: str, number: int, state: TrialState, value: float | None = None,
                     summary: Mapping[str, Any] | None = None) -> TrialInfo:
        text = None if summary is None else _json(dict(summary), f"study {study!r} trial {number} summary")
        now = time.time()

        def body(c: sqlite3.Connection) -> tuple[Any, ...]:
            sid = self._sid(c, study)
            cur = c.execute("UPDATE study_trials SET state = ?, value = ?, summary_json = ?, finished_at = ? "
                            "WHERE study_id = ? AND number = ?", (state.value, value, text, now, sid, number))
            if cur.rowcount == 0:
                raise StoreError(f"study {study!r} has no trial {number}")
            c.execute("UPDATE studies SET updated_at = ? WHERE id = ?", (now, sid))
            return self._trial_row(c, sid, number)

        return _trial(self._db.write(body, f"finishing trial {number} of study {study!r}"))

    def trials(self, study: str) -> builtins.list[TrialInfo]:  # builtins: the class has its own list()
        def body(c: sqlite3.Connection) -> builtins.list[TrialInfo]:
            sid = self._sid(c, study)
            return [_trial(r) for r in c.execute(
                "SELECT number, point_json, state, value, summary_json, created_at, finished_at FROM study_trials "
                "WHERE study_id = ? ORDER BY number", (sid,))]

        return self._db.read(body)

    # ---- runs ----------------------------------------------------------------------------------

    def add_run(self, study: str, trial: int, record: RunRecord) -> bool:
        """Store a finished job's record under ``trial`` (committed on return). False when a record of
        the same run key was already there (it is kept: the first answer wins)."""
        text = _json(record.to_json(), f"study {study!r} run")
        now = time.time()

        def body(c: sqlite3.Connection) -> bool:
            sid = self._sid(c, study)
            cur = c.execute("INSERT OR IGNORE INTO study_runs (study_id, trial, run_key, record_json, created_at) "
                            "VALUES (?, ?, ?, ?, ?)", (sid, trial, record.key, text, now))
            return cur.rowcount == 1

        return self._db.write(body, f"storing a run of study {study!r}")

    def runs(self, study: str, trial: int | None = None) -> builtins.list[tuple[int, RunRecord]]:
        """(trial, record) pairs in the order they were stored (of one trial if given)."""

        def body(c: sqlite3.Connection) -> builtins.list[tuple[int, str]]:
            sid = self._sid(c, study)
            q = "SELECT trial, record_json FROM study_runs WHERE study_id = ?"
            args: builtins.list[int] = [sid]
            if trial is not None:
                q += " AND trial = ?"
                args.append(trial)
            return c.execute(q + " ORDER BY created_at, run_key", args).fetchall()

        out = []
        for t, text in self._db.read(body):
            try:
                out.append((int(t), RunRecord.from_json(json.loads(text), f"study {study!r} trial {t}")))
            except ValueError as err:
                raise StoreError(f"study {study!r}: a stored run record is damaged ({err})") from None
        return out

    # ---- tuned parameter sets ------------------------------------------------------------------

    def save_params(self, name: str, tracker: str, params: Mapping[str, Any], *, study: str | None = None,
                    note: str = "") -> TunedParams:
        """Save ``params`` (the full ``to_dict``) as ``name``; an existing name gets version n+1."""
        validate_name(name, "parameter set name")
        text = _json(dict(params), f"parameter set {name!r}")
        now = time.time()

        def body(c: sqlite3.Connection) -> int:
            sid = None if study is None else self._sid(c, study)
            version = int(c.execute("SELECT coalesce(max(version), 0) + 1 FROM tuned_params WHERE name = ?",
                                    (name,)).fetchone()[0])
            return int(c.execute(
                "INSERT INTO tuned_params (name, version, tracker, params_json, study_id, note, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id", (name, version, tracker, text, sid, note, now)
            ).fetchone()[0])

        pid = self._db.write(body, f"saving parameter set {name!r}")
        return self._db.read(lambda c: _tuned(c.execute(_TUNED_SELECT + " WHERE p.id = ?", (pid,)).fetchone()))

    def get_params(self, name: str, version: int | None = None) -> TunedParams:
        """A tuned parameter set by name (latest version unless ``version``)."""

        def body(c: sqlite3.Connection) -> TunedParams:
            return _tuned(versioned_row(c, _TUNED_SELECT + " WHERE p.name = ?", [name], version, column="p.version",
                                        name=name, missing="no tuned parameter set"))

        return self._db.read(body)

    def list_params(self) -> builtins.list[TunedParams]:
        """The newest version of every tuned parameter set, by name."""
        return self._db.read(lambda c: [_tuned(r) for r in c.execute(
            _TUNED_SELECT + " WHERE p.version = (SELECT max(version) FROM tuned_params q WHERE q.name = p.name) "
            "ORDER BY p.name")])

    # ---- helpers -------------------------------------------------------------------------------

    @staticmethod
    def _sid(c: sqlite3.Connection, study: str) -> int:
        row = c.execute("SELECT id FROM studies WHERE name = ?", (study,)).fetchone()
        if row is None:
            raise StoreError(f"no study {study!r}")
        return int(row[0])

    @staticmethod
    def _trial_row(c: sqlite3.Connection, sid: int, number: int) -> tuple[Any, ...]:
        row: tuple[Any, ...] = c.execute("SELECT number, point_json, state, value, summary_json, created_at, finished_at "
                         "FROM study_trials WHERE study_id = ? AND number = ?", (sid, number)).fetchone()
        return row
