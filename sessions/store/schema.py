"""The store's SQLite schema and its migrations.

The schema version lives in ``PRAGMA user_version`` (0 = empty file). ``MIGRATIONS[i]`` takes a
database from version ``i`` to ``i + 1``; each runs in its own ``BEGIN IMMEDIATE`` transaction
together with the ``user_version`` bump (the header field is covered by the transaction), so a
crash mid-migration leaves the old version intact. A database whose version is newer than
``SCHEMA_VERSION`` was written by a newer ctrack and is refused before anything is written.

Layout (version 1):

* ``sessions`` — one row per session; ``revision`` counts GT edits (polled by other tabs/processes).
* ``annotations`` — the current label of each labelled frame (no row = unlabelled).
* ``edits`` + ``edit_frames`` — the append-only history: each entry with the before/after JSON of
  every frame it touched. ``edits.undo_state`` is the only column ever updated: the linear
  undo/redo bookkeeping of EDIT entries ('applied' → 'undone' → 'applied' …, or 'dropped' when a
  new edit clears the redo stack).
* ``param_sets`` — versioned parameter sets, unique (session, name, version).
* ``runs`` + ``run_frames`` — tracker runs and their per-frame records.

Version 2 adds ``runs.owner`` (``host:pid``) for finding runs orphaned by a killed process.

Version 3 adds the studies of ``ctrack sweep``/``tune`` (:mod:`sessions.store.studies`): ``studies``
(name, kind, the JSON definition that makes a rerun of the same command resume it), ``study_trials``
(one per grid point or optimiser trial), ``study_runs`` (each finished job's run record, keyed by
``sessions.records.run_key``) and ``tuned_params`` (named, versioned parameter sets not tied to one
session, e.g. a tune's best set).
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Migration:
    to_version: int
    description: str
    apply: Callable[[sqlite3.Connection], None]


def _v1(conn: sqlite3.Connection) -> None:
    for stmt in _V1_SQL.split(";\n"):
        if stmt.strip():
            conn.execute(stmt)


_V1_SQL = """
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL,
    sequence_kind TEXT NOT NULL CHECK (sequence_kind IN ('folder', 'imported')),
    sequence_path TEXT NOT NULL,
    sequence_format TEXT NOT NULL,
    fingerprint_json TEXT NOT NULL,
    revision INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE annotations (
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    frame INTEGER NOT NULL,
    x REAL, y REAL, w REAL, h REAL,
    occluded INTEGER NOT NULL,
    out_of_view INTEGER NOT NULL,
    origin TEXT NOT NULL,
    keyframe INTEGER NOT NULL,
    author TEXT NOT NULL,
    updated_at REAL NOT NULL,
    PRIMARY KEY (session_id, frame),
    CHECK ((x IS NULL) = (w IS NULL) AND (y IS NULL) = (h IS NULL) AND (x IS NULL) = (y IS NULL))
) WITHOUT ROWID;
CREATE TABLE edits (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    revision INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('edit', 'undo', 'redo')),
    description TEXT NOT NULL,
    author TEXT NOT NULL,
    created_at REAL NOT NULL,
    target INTEGER REFERENCES edits(id),
    undo_state TEXT CHECK (undo_state IN ('applied', 'undone', 'dropped')),
    n_frames INTEGER NOT NULL,
    UNIQUE (session_id, revision)
);
CREATE INDEX edits_undo ON edits (session_id, undo_state, id);
CREATE TABLE edit_frames (
    edit_id INTEGER NOT NULL REFERENCES edits(id) ON DELETE CASCADE,
    frame INTEGER NOT NULL,
    before_json TEXT,
    after_json TEXT,
    PRIMARY KEY (edit_id, frame)
) WITHOUT ROWID;
CREATE INDEX edit_frames_frame ON edit_frames (frame, edit_id);
CREATE TABLE param_sets (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    version INTEGER NOT NULL,
    tracker TEXT NOT NULL,
    params_json TEXT NOT NULL,
    note TEXT NOT NULL,
    created_at REAL NOT NULL,
    UNIQUE (session_id, name, version)
);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    tracker TEXT NOT NULL,
    params_json TEXT NOT NULL,
    param_set_id INTEGER REFERENCES param_sets(id),
    seed INTEGER,
    start_frame INTEGER NOT NULL,
    init_x REAL NOT NULL, init_y REAL NOT NULL, init_w REAL NOT NULL, init_h REAL NOT NULL,
    software_version TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('running', 'finished', 'cancelled', 'failed')),
    started_at REAL NOT NULL,
    finished_at REAL,
    error TEXT NOT NULL DEFAULT '',
    gt_revision INTEGER,
    metrics_json TEXT
);
CREATE INDEX runs_session ON runs (session_id, id);
CREATE TABLE run_frames (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    frame INTEGER NOT NULL,
    x REAL, y REAL, w REAL, h REAL,
    score REAL,
    time_ms REAL NOT NULL,
    detail_json TEXT,
    PRIMARY KEY (run_id, frame)
) WITHOUT ROWID
"""

def _v2(conn: sqlite3.Connection) -> None:
    # Which process runs a RUNNING run ("host:pid"), so a run left behind by a killed process can be
    # told apart from one still in progress. Existing rows get '' (owner unknown).
    conn.execute("ALTER TABLE runs ADD COLUMN owner TEXT NOT NULL DEFAULT ''")


def _v3(conn: sqlite3.Connection) -> None:
    for stmt in _V3_SQL.split(";\n"):
        if stmt.strip():
            conn.execute(stmt)


_V3_SQL = """
CREATE TABLE studies (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL CHECK (kind IN ('sweep', 'tune')),
    definition_json TEXT NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);
CREATE TABLE study_trials (
    study_id INTEGER NOT NULL REFERENCES studies(id) ON DELETE CASCADE,
    number INTEGER NOT NULL,
    point_json TEXT NOT NULL,
    state TEXT NOT NULL CHECK (state IN ('running', 'complete', 'failed')),
    value REAL,
    summary_json TEXT,
    created_at REAL NOT NULL,
    finished_at REAL,
    PRIMARY KEY (study_id, number)
) WITHOUT ROWID;
CREATE TABLE study_runs (
    study_id INTEGER NOT NULL REFERENCES studies(id) ON DELETE CASCADE,
    trial INTEGER NOT NULL,
    run_key TEXT NOT NULL,
    record_json TEXT NOT NULL,
    created_at REAL NOT NULL,
    PRIMARY KEY (study_id, run_key)
) WITHOUT ROWID;
CREATE INDEX study_runs_trial ON study_runs (study_id, trial);
CREATE TABLE tuned_params (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    version INTEGER NOT NULL,
    tracker TEXT NOT NULL,
    params_json TEXT NOT NULL,
    study_id INTEGER REFERENCES studies(id) ON DELETE SET NULL,
    note TEXT NOT NULL,
    created_at REAL NOT NULL,
    UNIQUE (name, version)
)
"""

MIGRATIONS: list[Migration] = [
    Migration(1, "initial schema: sessions, annotations, edit history, parameter sets, runs", _v1),
    Migration(2, "runs.owner: host and process id of the process running it", _v2),
    Migration(3, "studies of sweep/tune: trials, their run records, tuned parameter sets", _v3),
]

SCHEMA_VERSION = len(MIGRATIONS)
