"""Tracker runs of a session: each with its full parameters, software version and per-frame records,
scored against the session's ground truth as it was when the run finished."""

from __future__ import annotations

import functools
import importlib.metadata
import json
import math
import os
import re
import socket
import sqlite3
import subprocess
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sessions.errors import StoreError
from sessions.evaluate import evaluate
from sessions.jsonable import to_jsonable
from sessions.store.common import (
    box_or_none,
    frame_index,
    params_json,
    session_annotations,
    session_id,
    session_id_and_count,
)
from sessions.store.db import Database
from sessions.store.types import ParamSet, RunFrame, RunInfo, RunStatus, gt_of
from tracker.types import BoxXYWH, FrameRecord


@functools.cache
def software_version() -> str:
    """What ran, recorded with every run: the ctrack package version, plus ``+g<commit>`` (and
    ``.dirty`` with uncommitted changes to tracked files) when ctrack runs from a git checkout.

    The package version alone is the same for every commit of a development tree, so two runs with
    different code would look alike. Computed once per process, when its first :class:`Store` opens
    (about 20 ms), so a long-running server records the checkout it started from, not whatever the
    tree has moved on to by the time a run starts.
    """
    try:
        version = importlib.metadata.version("ctrack")
    except importlib.metadata.PackageNotFoundError:
        version = "not-installed"
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():  # an installed copy, not a checkout: no commit to name
        return version

    def git(*argv: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(root), *argv], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "--short=12", "HEAD")
    if not commit or not re.fullmatch(r"[0-9a-f]{4,40}", commit):
        return version
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"{version}+g{commit}" + (".dirty" if dirty else "")


def record_to_json(detail: Any) -> str | None:
    """JSON text for a tracker's ``StepResult.detail`` (dataclasses, numpy arrays/scalars, enums,
    tuples; non-finite floats become null). ``None`` stays ``None`` (SQL NULL)."""
    if detail is None:
        return None
    return json.dumps(to_jsonable(detail), separators=(",", ":"), allow_nan=False)


class Runs:
    """The tracker runs of every session in one :class:`Database`."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def start_run(
        self,
        name: str,
        tracker: str,
        params: Any,
        *,
        start_frame: int,
        init_box: BoxXYWH | Iterable[float],
        seed: int | None = None,
        param_set: ParamSet | int | None = None,
    ) -> RunInfo:
        """Record the start of a run (status RUNNING) with its full parameters and software version.

        The run refers to the parameter set it ran with: ``param_set`` when given (it must hold exactly
        these parameters for this tracker, else ValueError), otherwise the session's most recently
        saved set whose tracker and full parameters equal the run's, if any. A run of unsaved
        parameters keeps ``param_set_id`` None; its full parameters are stored either way.
        """
        text = params_json(params, f"run of {tracker!r}")
        start_frame = frame_index(name, start_frame)
        box = BoxXYWH(*(float(v) for v in init_box)).validate("initial box")
        ps_id = param_set.id if isinstance(param_set, ParamSet) else param_set
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: expected an integer or None, got {seed!r}")
        now = time.time()
        version = software_version()

        def body(c: sqlite3.Connection) -> int:
            sid, n = session_id_and_count(c, name)
            if not 0 <= start_frame < n:
                raise ValueError(f"session {name!r}: start frame {start_frame} out of range 0..{n - 1}")
            ps = ps_id
            if ps is not None:
                row = c.execute("SELECT name, version, tracker, params_json FROM param_sets "
                                "WHERE id = ? AND session_id = ?", (ps, sid)).fetchone()
                if row is None:
                    raise StoreError(f"session {name!r}: no parameter set with id {ps}")
                # Both texts come from _params_json (sorted keys), so equal parameters give equal text.
                if row[2] != tracker or row[3] != text:
                    what = (f"is for tracker {row[2]!r}" if row[2] != tracker
                            else "holds other parameters than the run's")
                    raise ValueError(f"session {name!r}: parameter set {row[0]!r} version {row[1]} {what}; "
                                     "pass the set's own parameters or no parameter set")
            else:
                row = c.execute("SELECT id FROM param_sets WHERE session_id = ? AND tracker = ? AND params_json = ? "
                                "ORDER BY id DESC LIMIT 1", (sid, tracker, text)).fetchone()
                ps = None if row is None else int(row[0])
            return int(c.execute(
                "INSERT INTO runs (session_id, tracker, params_json, param_set_id, seed, start_frame, init_x, init_y, "
                "init_w, init_h, software_version, status, started_at, owner) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, "
                "'running', ?, ?) RETURNING id",
                (sid, tracker, text, ps, seed, start_frame, *box, version, now, _owner()),
            ).fetchone()[0])

        return self.get_run(self._db.write(body, f"starting a run in session {name!r}"))

    def append_frames(self, run_id: int, records: Iterable[FrameRecord]) -> int:
        """Append per-frame records to a RUNNING run in one transaction; returns how many were stored."""
        rows = []
        for r in records:
            box = None if r.box_xywh is None else BoxXYWH(*(float(v) for v in r.box_xywh))
            score = None if r.score is None or not math.isfinite(float(r.score)) else float(r.score)
            rows.append((run_id, int(r.index), *(box if box is not None else (None, None, None, None)), score,
                         float(r.time_ms), record_to_json(r.detail)))

        def body(c: sqlite3.Connection) -> int:
            status, n = _run_status_and_count(c, run_id)
            if status is not RunStatus.RUNNING:
                raise StoreError(f"run {run_id} is {status.value}; frames can only be added to a running run")
            for row in rows:
                if not 0 <= row[1] < n:
                    raise ValueError(f"run {run_id}: frame {row[1]} out of range 0..{n - 1}")
            try:
                c.executemany("INSERT INTO run_frames (run_id, frame, x, y, w, h, score, time_ms, detail_json) "
                              "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
            except sqlite3.IntegrityError:
                dup = sorted({row[1] for row in rows if c.execute(
                    "SELECT 1 FROM run_frames WHERE run_id = ? AND frame = ?", (run_id, row[1])).fetchone()})
                raise StoreError(f"run {run_id}: frame(s) {dup[:10]} already stored (or repeated in this batch)") from None
            return len(rows)

        return self._db.write(body, f"appending frames to run {run_id}")

    def finish_run(self, run_id: int, status: RunStatus = RunStatus.FINISHED, *, error: str = "") -> RunInfo:
        """End a run and score it against the session's GT as it is at this moment (its revision is
        stored with the metrics, so later GT edits never change what the run was scored against)."""
        if status is RunStatus.RUNNING:
            raise ValueError("finish_run: status must be finished, cancelled or failed")

        def body(c: sqlite3.Connection) -> None:
            cur, _ = _run_status_and_count(c, run_id)
            if cur is not RunStatus.RUNNING:
                raise StoreError(f"run {run_id} is already {cur.value}")
            sid, rev = c.execute("SELECT s.id, s.revision FROM runs r JOIN sessions s ON s.id = r.session_id "
                                 "WHERE r.id = ?", (run_id,)).fetchone()
            gt = {a.frame: a.gt for a in session_annotations(c, sid)}
            frames = c.execute("SELECT frame, x, y, w, h FROM run_frames WHERE run_id = ? ORDER BY frame",
                               (run_id,)).fetchall()
            metrics = None
            if frames:
                score = evaluate([gt.get(int(f), gt_of(None)) for f, *_ in frames],
                                 [box_or_none(*b) for _, *b in frames])
                metrics = json.dumps(to_jsonable(score.summary()), allow_nan=False)
            c.execute("UPDATE runs SET status = ?, finished_at = ?, error = ?, gt_revision = ?, metrics_json = ? "
                      "WHERE id = ?", (status.value, time.time(), error, int(rev), metrics, run_id))

        self._db.write(body, f"finishing run {run_id}")
        return self.get_run(run_id)

    def fail_orphaned_runs(self) -> list[RunInfo]:
        """Finish as FAILED every RUNNING run started on this host by a process that no longer exists
        (killed server, crashed CLI), scoring the frames it stored. Runs of live processes, and runs
        from other hosts (whose processes cannot be checked from here), are left alone.
        """

        def body(c: sqlite3.Connection) -> list[tuple[int, str]]:
            return c.execute("SELECT id, owner FROM runs WHERE status = 'running'").fetchall()

        out = []
        for run_id, owner in self._db.read(body):
            if not owner_is_gone(owner):
                continue
            h, _, pid = str(owner).rpartition(":")
            try:
                out.append(self.finish_run(int(run_id), RunStatus.FAILED,
                                           error=f"process {pid} on {h} ended without finishing the run"))
            except StoreError:
                continue  # finished by someone else meanwhile
        return out

    def get_run(self, run_id: int) -> RunInfo:
        def body(c: sqlite3.Connection) -> RunInfo:
            r = c.execute(f"{_RUN_SELECT} WHERE r.id = ?", (run_id,)).fetchone()
            if r is None:
                raise StoreError(f"no run with id {run_id}")
            return _run(r)

        return self._db.read(body)

    def list_runs(self, name: str) -> list[RunInfo]:
        """The session's runs, oldest first."""
        return self._db.read(lambda c: [_run(r) for r in c.execute(
            f"{_RUN_SELECT} WHERE r.session_id = ? ORDER BY r.id", (session_id(c, name),))])

    def run_frames(self, run_id: int, *, start: int | None = None, stop: int | None = None) -> list[RunFrame]:
        """Stored frames of a run in frame order (``start <= frame < stop`` when given)."""

        def body(c: sqlite3.Connection) -> list[RunFrame]:
            _run_status_and_count(c, run_id)
            rows = c.execute(
                "SELECT frame, x, y, w, h, score, time_ms, detail_json FROM run_frames WHERE run_id = ? "
                "AND frame >= ? AND frame < ? ORDER BY frame",
                (run_id, -1 if start is None else start, 1 << 62 if stop is None else stop),
            )
            return [RunFrame(run_id, int(f), box_or_none(x, y, w, h), s, float(t), None if d is None else json.loads(d))
                    for f, x, y, w, h, s, t, d in rows]

        return self._db.read(body)


def _run_status_and_count(c: sqlite3.Connection, run_id: int) -> tuple[RunStatus, int]:
    r = c.execute("SELECT r.status, s.fingerprint_json FROM runs r JOIN sessions s ON s.id = r.session_id "
                  "WHERE r.id = ?", (run_id,)).fetchone()
    if r is None:
        raise StoreError(f"no run with id {run_id}")
    return RunStatus(r[0]), int(json.loads(r[1])["frame_count"])


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def owner_is_gone(owner: str) -> bool:
    """True if ``owner`` ("host:pid" of a run) is a process on this host that no longer exists.

    False when it cannot be told: another host, or an unknown owner (runs from schema version 1).
    """
    host, _, pid = str(owner).rpartition(":")
    return host == socket.gethostname() and pid.isdigit() and not _pid_alive(int(pid))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by another user
    return True


_RUN_SELECT = (
    "SELECT r.id, s.name, r.tracker, r.params_json, r.param_set_id, r.seed, r.start_frame, r.init_x, r.init_y, "
    "r.init_w, r.init_h, r.software_version, r.status, r.started_at, r.finished_at, r.error, "
    "(SELECT count(*) FROM run_frames f WHERE f.run_id = r.id), r.gt_revision, r.metrics_json, r.owner "
    "FROM runs r JOIN sessions s ON s.id = r.session_id"
)


def _run(r: tuple[Any, ...]) -> RunInfo:
    (rid, session, tracker, params, ps, seed, start, x, y, w, h, version, status, started, finished, error,
     n, gt_rev, metrics, owner) = r
    return RunInfo(
        id=int(rid), session=session, tracker=tracker, params=json.loads(params),
        param_set_id=None if ps is None else int(ps), seed=None if seed is None else int(seed),
        start_frame=int(start), init_box=BoxXYWH(x, y, w, h), software_version=version, status=RunStatus(status),
        started_at=float(started), finished_at=None if finished is None else float(finished), error=error,
        n_frames=int(n), gt_revision=None if gt_rev is None else int(gt_rev),
        metrics=None if metrics is None else json.loads(metrics), owner=owner,
    )
