"""The session store's typed API: sessions, ground truth with history, parameter sets and runs.

Every write is one SQLite transaction, and every method that changes something returns only after
that transaction committed, so a returned :class:`Edit` (or run id) survives a crash of the process
the next instant. Nothing outside ``sessions/store`` writes SQL.

Undo/redo is linear and shared by everyone editing a session (tabs, processes), and it survives
restarts because it lives in the database:

* every user change (a single box, a batch such as "accept proposals 10..40", an import) is ONE
  ``EDIT`` entry and one undo step;
* ``undo`` takes the most recent applied EDIT and writes a new ``UNDO`` entry restoring each of its
  frames' *before* state exactly (including the original author and time);
* ``redo`` re-applies the most recently undone EDIT (a new ``REDO`` entry restoring *after*);
* a new EDIT clears the redo stack (its undone entries become ``dropped``);
* the history itself is append-only: undo never deletes anything, so every change stays auditable.

Each entry bumps the session's ``revision``; another tab or process polls :meth:`Store.revision`
and fetches :meth:`Store.changes_since` to see edits without reloading.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import json
import math
import operator
import os
import re
import shutil
import socket
import sqlite3
import subprocess
import tarfile
import tempfile
import time
import uuid
import zipfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from sessions.errors import DatasetError, StoreError
from sessions.evaluate import evaluate
from sessions.frames import GroundTruth, Sequence
from sessions.jsonable import to_jsonable
from sessions.store import fingerprint as fp
from sessions.store.db import Database
from sessions.store.types import (
    Annotation,
    Edit,
    EditKind,
    Fingerprint,
    FingerprintReport,
    FrameChange,
    Label,
    Origin,
    ParamSet,
    RunFrame,
    RunInfo,
    RunStatus,
    SequenceKind,
    SequenceStatus,
    SessionInfo,
    SessionSummary,
    UndoState,
    gt_of,
)
from tracker.types import BoxXYWH, FrameRecord

DB_NAME = "ctrack.db"
IMPORTS_DIR = "imports"
DEFAULT_HOME = "ctrack-data"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
# SQLite's bound-parameter limit is 32766; stay far below it for IN (...) lists.
_CHUNK = 500

SequenceOpener = Callable[[Path, "str | None"], Sequence]


def default_home() -> Path:
    """The data directory when no ``--home`` is given: ``$CTRACK_HOME``, else ``./ctrack-data``."""
    env = os.environ.get("CTRACK_HOME", "").strip()
    return Path(env) if env else Path(DEFAULT_HOME)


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


def validate_name(name: str, what: str = "session name") -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(
            f"{what} {name!r}: expected 1-64 characters of letters, digits, '.', '_' or '-', starting with a letter or digit"
        )
    return name


def _open_with_readers(path: Path, format: str | None) -> Sequence:
    from sessions.readers import open_sequence

    return open_sequence(path, format)


# ---- (de)serialising labels -------------------------------------------------------------------


def _ann_to_json(a: Annotation | None) -> str | None:
    if a is None:
        return None
    return json.dumps(
        {
            "box": None if a.box is None else list(a.box),
            "occluded": a.occluded,
            "out_of_view": a.out_of_view,
            "origin": a.origin.value,
            "keyframe": a.keyframe,
            "author": a.author,
            "updated_at": a.updated_at,
        },
        separators=(",", ":"),
    )


def _ann_from_json(frame: int, text: str | None) -> Annotation | None:
    if text is None:
        return None
    d = json.loads(text)
    box = d["box"]
    return Annotation(
        frame=frame,
        box=None if box is None else BoxXYWH(*box),
        occluded=bool(d["occluded"]),
        out_of_view=bool(d["out_of_view"]),
        origin=Origin(d["origin"]),
        keyframe=bool(d["keyframe"]),
        author=str(d["author"]),
        updated_at=float(d["updated_at"]),
    )


_ANN_COLS = "frame, x, y, w, h, occluded, out_of_view, origin, keyframe, author, updated_at"


def _ann_from_row(r: tuple[Any, ...]) -> Annotation:
    frame, x, y, w, h, occ, oov, origin, key, author, t = r
    return Annotation(
        frame=int(frame),
        box=None if x is None else BoxXYWH(float(x), float(y), float(w), float(h)),
        occluded=bool(occ),
        out_of_view=bool(oov),
        origin=Origin(origin),
        keyframe=bool(key),
        author=author,
        updated_at=float(t),
    )


def _stamp(frame: int, label: Label, author: str, now: float) -> Annotation:
    return Annotation(frame, label.box, label.occluded, label.out_of_view, label.origin, label.keyframe, author, now)


def _box_or_none(x: Any, y: Any, w: Any, h: Any) -> BoxXYWH | None:
    return None if x is None else BoxXYWH(float(x), float(y), float(w), float(h))


def _params_json(params: Any, what: str) -> str:
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        from tracker.params import to_dict

        params = to_dict(params)
    if not isinstance(params, dict):
        raise ValueError(f"{what}: expected a dict or a params dataclass, got {type(params).__name__}")
    try:
        return json.dumps(params, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what}: parameters are not JSON-serialisable ({err})") from None


class Store:
    """The session store under ``home`` (database ``home/ctrack.db``, imports under ``home/imports``).

    Thread-safe and multi-process safe; use as a context manager or call :meth:`close`.

    Args:
        home: data directory; default :func:`default_home`. Created if missing.
        open_sequence: how a sequence folder is read (default ``sessions.readers.open_sequence``);
            only session creation, :meth:`verify_sequence` and :meth:`open_sequence` call it.
        busy_deadline_s: how long a write waits for another process's lock before failing.
        check: run SQLite's ``quick_check`` over the whole file at open (reports a damaged file
            up front, naming it; costs a read of the file).
    """

    def __init__(
        self,
        home: Path | str | None = None,
        *,
        open_sequence: SequenceOpener | None = None,
        busy_deadline_s: float = 60.0,
        check: bool = True,
    ) -> None:
        # Absolute, so imported sequences (stored relative to HOME) resolve the same after a chdir.
        self.home = (Path(home) if home is not None else default_home()).absolute()
        try:
            self.home.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise StoreError(f"{self.home}: cannot create the data directory ({err.strerror})") from None
        self.db_path = self.home / DB_NAME
        self._opener: SequenceOpener = open_sequence or _open_with_readers
        self._db = Database(self.db_path, busy_deadline_s=busy_deadline_s, check=check)
        software_version()  # cached: pins the version runs of this process record (see there)

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def integrity_check(self) -> list[str]:
        """``PRAGMA integrity_check`` of the database file: ``["ok"]`` when healthy."""
        return self._db.integrity_check()

    def backup(self, dest: Path | str) -> Path:
        """A consistent copy of the whole database at ``dest`` (SQLite's online backup: other threads and
        processes may keep writing meanwhile). Written to a temporary file and renamed, so ``dest`` is
        never a half copy. Imported sequence folders are not included."""
        dest = Path(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp")
        os.close(fd)
        try:
            target = sqlite3.connect(tmp)
            try:
                self._db.backup_into(target)
            finally:
                target.close()
            os.replace(tmp, dest)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return dest

    # ---- sessions ------------------------------------------------------------------------------

    def create_session(
        self,
        name: str,
        sequence: Path | str,
        format: str | None = None,
        *,
        import_gt: bool = False,
        author: str = "",
    ) -> SessionInfo:
        """A new session on the dataset folder ``sequence``, read in place.

        ``import_gt`` copies the dataset's own ground truth in as the first (undoable) edit.
        Raises DatasetError if the folder cannot be read, StoreError if the name is taken.
        """
        validate_name(name)
        self._refuse_taken(name)
        path = Path(sequence).resolve()
        seq = self._open(path, format)
        return self._insert_session(name, SequenceKind.FOLDER, str(path), seq, import_gt, author)

    def _open(self, path: Path, format: str | None) -> Sequence:
        """The opener, with OS-level failures (permissions, I/O) turned into a DatasetError naming the path."""
        try:
            return self._opener(path, format)
        except OSError as err:
            raise DatasetError(getattr(err, "filename", None) or path,
                               f"cannot read the sequence ({err.strerror or err})") from None

    def import_sequence(
        self,
        name: str,
        source: Path | str,
        format: str | None = None,
        *,
        import_gt: bool = False,
        author: str = "",
    ) -> SessionInfo:
        """A new session on a copy of ``source`` kept under ``HOME/imports/<id>/``.

        ``source`` is a sequence folder (copied) or an archive (.zip, .tar, .tar.gz, … extracted;
        members that would land outside the target folder are refused). An archive holding a
        single top-level folder is unwrapped, so ``seq.zip`` containing ``seq/img/...`` works.
        """
        validate_name(name)
        self._refuse_taken(name)
        src = Path(source)
        if not src.exists():
            raise DatasetError(src, "file or folder does not exist")
        token = uuid.uuid4().hex
        imports = self.home / IMPORTS_DIR
        imports.mkdir(exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{token}.", dir=imports))
        final = imports / token
        try:
            if src.is_dir():
                shutil.copytree(src, staging / "seq")
            else:
                _extract_archive(src, staging / "seq")
            root = staging / "seq"
            entries = [p for p in root.iterdir() if not p.name.startswith(".")]
            if len(entries) == 1 and entries[0].is_dir():
                root = entries[0]
            rel_root = root.relative_to(staging)
            os.replace(staging, final)
            seq = self._open(final / rel_root, format)
            rel = Path(IMPORTS_DIR) / token / rel_root
            return self._insert_session(name, SequenceKind.IMPORTED, rel.as_posix(), seq, import_gt, author)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            shutil.rmtree(final, ignore_errors=True)
            raise

    def _refuse_taken(self, name: str) -> None:
        """Fail before reading or copying a sequence (the insert checks again, inside its transaction)."""
        if self._db.read(lambda c: c.execute("SELECT 1 FROM sessions WHERE name = ?", (name,)).fetchone()):
            raise StoreError(f"session {name!r} already exists")

    def _insert_session(
        self, name: str, kind: SequenceKind, stored_path: str, seq: Sequence, import_gt: bool, author: str
    ) -> SessionInfo:
        print_fp = fp.compute(seq)
        from sessions.gtio import labels_from_sequence

        labels = labels_from_sequence(seq) if import_gt else {}
        now = time.time()

        def body(c: sqlite3.Connection) -> int:
            if c.execute("SELECT 1 FROM sessions WHERE name = ?", (name,)).fetchone():
                raise StoreError(f"session {name!r} already exists")
            sid = c.execute(
                "INSERT INTO sessions (name, created_at, sequence_kind, sequence_path, sequence_format, "
                "fingerprint_json) VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
                (name, now, kind.value, stored_path, seq.format, json.dumps(print_fp.to_json())),
            ).fetchone()[0]
            if labels:
                self._write_changes(c, sid, name, _stamped(labels, author, now), EditKind.EDIT,
                                    f"import dataset ground truth ({len(labels)} frames)", author, None, now)
            return int(sid)

        self._db.write(body, f"creating session {name!r}")
        return self.get_session(name)

    def _session_row(self, c: sqlite3.Connection, name: str) -> tuple[Any, ...]:
        row = c.execute(
            "SELECT id, name, created_at, sequence_kind, sequence_path, sequence_format, fingerprint_json, revision "
            "FROM sessions WHERE name = ?",
            (name,),
        ).fetchone()
        if row is None:
            known = [r[0] for r in c.execute("SELECT name FROM sessions ORDER BY name LIMIT 20")]
            raise StoreError(f"no session named {name!r}" + (f" (known: {', '.join(known)})" if known else " (none yet)"))
        return row

    def _sid(self, c: sqlite3.Connection, name: str) -> int:
        row = c.execute("SELECT id FROM sessions WHERE name = ?", (name,)).fetchone()
        if row is None:
            self._session_row(c, name)  # raises with the list of known names
        return int(row[0])

    def _info(self, row: tuple[Any, ...]) -> SessionInfo:
        sid, name, created, kind, path, fmt, fp_json, rev = row
        try:
            k = SequenceKind(kind)
            fingerprint = Fingerprint.from_json(json.loads(fp_json))
        except (ValueError, KeyError, TypeError) as err:
            raise StoreError(f"session {name!r}: stored sequence record is damaged ({err})") from None
        abs_path = str(self.home / path) if k is SequenceKind.IMPORTED else path
        return SessionInfo(int(sid), name, float(created), k, abs_path, fmt, fingerprint, int(rev))

    def get_session(self, name: str) -> SessionInfo:
        return self._info(self._db.read(lambda c: self._session_row(c, name)))

    def list_sessions(self) -> list[SessionSummary]:
        """Every session with a cheap health check (folder present); one bad session never hides the others.

        Status is UNCHECKED when the folder exists (run :meth:`verify_sequence` for the full check),
        MISSING when it vanished, UNREADABLE when the session's own record is damaged.
        """

        def body(c: sqlite3.Connection) -> list[tuple[Any, ...]]:
            return c.execute(
                "SELECT s.id, s.name, s.created_at, s.sequence_kind, s.sequence_path, s.sequence_format, "
                "s.fingerprint_json, s.revision, "
                "(SELECT count(*) FROM annotations a WHERE a.session_id = s.id), "
                "(SELECT count(*) FROM runs r WHERE r.session_id = s.id) FROM sessions s ORDER BY s.name"
            ).fetchall()

        out = []
        for row in self._db.read(body):
            name, n_lab, n_runs = row[1], int(row[8]), int(row[9])
            try:
                info = self._info(row[:8])
            except StoreError as err:
                out.append(SessionSummary(name, SequenceStatus.UNREADABLE, None, n_lab, n_runs, str(err)))
                continue
            if Path(info.sequence_path).is_dir():
                out.append(SessionSummary(name, SequenceStatus.UNCHECKED, info, n_lab, n_runs, ""))
            else:
                out.append(SessionSummary(name, SequenceStatus.MISSING, info, n_lab, n_runs,
                                          f"{info.sequence_path}: sequence folder is missing"))
        return out

    def delete_session(self, name: str) -> None:
        """Delete a session and everything it holds (its imported copy too). Irreversible."""
        info = self.get_session(name)
        self._db.write(lambda c: c.execute("DELETE FROM sessions WHERE id = ?", (self._sid(c, name),)),
                       f"deleting session {name!r}")
        if info.sequence_kind is SequenceKind.IMPORTED:
            token_dir = self.home / IMPORTS_DIR / Path(info.sequence_path).relative_to(self.home / IMPORTS_DIR).parts[0]
            shutil.rmtree(token_dir, ignore_errors=True)

    def verify_sequence(self, name: str) -> FingerprintReport:
        """Re-read the session's sequence and compare it with the stored fingerprint (never raises for
        a missing or broken folder: that is what the report is for)."""
        info = self.get_session(name)
        exp = info.fingerprint
        path = Path(info.sequence_path)
        if not path.is_dir():
            return FingerprintReport(name, str(path), SequenceStatus.MISSING, exp, None,
                                     (f"{path}: sequence folder is missing",))
        try:
            seq = self._open(path, info.sequence_format)
            actual = fp.compute(seq, tuple(i for i, _ in exp.frame_hashes))
        except (DatasetError, ValueError, OSError) as err:
            return FingerprintReport(name, str(path), SequenceStatus.UNREADABLE, exp, None, (str(err),))
        problems = tuple(fp.differences(exp, actual))
        status = SequenceStatus.CHANGED if problems else SequenceStatus.OK
        return FingerprintReport(name, str(path), status, exp, actual, problems)

    def open_sequence(self, name: str) -> Sequence:
        """The session's sequence, opened with the readers; refuses a sequence whose frame count or frame
        size changed (annotations are per frame index in pixels: they would silently shift or no longer
        fit). Changed pixels at the same size are :meth:`verify_sequence`'s to report, not a refusal."""
        info = self.get_session(name)
        seq = self._open(Path(info.sequence_path), info.sequence_format)
        if len(seq) != info.frame_count:
            raise StoreError(
                f"session {name!r}: {info.sequence_path} now has {len(seq)} frames, the session was made "
                f"with {info.frame_count}; annotations would no longer line up"
            )
        w, h = seq.image_size
        if (w, h) != (info.fingerprint.width, info.fingerprint.height):
            raise StoreError(
                f"session {name!r}: {info.sequence_path} frames are now {w}x{h}, the session was made on "
                f"{info.fingerprint.width}x{info.fingerprint.height}; its boxes would no longer fit"
            )
        return seq

    # ---- ground truth --------------------------------------------------------------------------

    def revision(self, name: str) -> int:
        """The session's GT revision: +1 for every history entry. Poll it to notice others' edits."""
        return int(self._db.read(lambda c: c.execute(
            "SELECT revision FROM sessions WHERE id = ?", (self._sid(c, name),)).fetchone()[0]))

    def snapshot(self, name: str) -> tuple[int, list[Annotation]]:
        """(revision, annotations) read in ONE transaction, so the pair is consistent: polling
        ``revision`` and then re-reading could pair new annotations with an old revision or vice versa."""

        def body(c: sqlite3.Connection) -> tuple[int, list[Annotation]]:
            sid = self._sid(c, name)
            rev = int(c.execute("SELECT revision FROM sessions WHERE id = ?", (sid,)).fetchone()[0])
            rows = c.execute(f"SELECT {_ANN_COLS} FROM annotations WHERE session_id = ? ORDER BY frame", (sid,))
            return rev, [_ann_from_row(r) for r in rows]

        return self._db.read(body)

    def get_annotation(self, name: str, frame: int) -> Annotation | None:
        frame = _frame_index(name, frame)

        def body(c: sqlite3.Connection) -> Annotation | None:
            r = c.execute(f"SELECT {_ANN_COLS} FROM annotations WHERE session_id = ? AND frame = ?",
                          (self._sid(c, name), frame)).fetchone()
            return None if r is None else _ann_from_row(r)

        return self._db.read(body)

    def annotations(self, name: str, *, at_revision: int | None = None) -> list[Annotation]:
        """Every labelled frame, in frame order. ``at_revision`` rebuilds the GT as it was then from
        the history (e.g. the GT a run was scored against)."""

        def body(c: sqlite3.Connection) -> list[Annotation]:
            sid = self._sid(c, name)
            if at_revision is None:
                rows = c.execute(f"SELECT {_ANN_COLS} FROM annotations WHERE session_id = ? ORDER BY frame", (sid,))
                return [_ann_from_row(r) for r in rows]
            rows = c.execute(
                "SELECT frame, after_json FROM (SELECT ef.frame, ef.after_json, row_number() OVER "
                "(PARTITION BY ef.frame ORDER BY e.revision DESC) AS rn FROM edit_frames ef JOIN edits e "
                "ON e.id = ef.edit_id WHERE e.session_id = ? AND e.revision <= ?) WHERE rn = 1 ORDER BY frame",
                (sid, at_revision),
            )
            return [a for f, j in rows if (a := _ann_from_json(int(f), j)) is not None]

        return self._db.read(body)

    def ground_truth(self, name: str, *, at_revision: int | None = None) -> list[GroundTruth]:
        """One GroundTruth per frame of the sequence (UNLABELLED where nothing is annotated)."""
        n = self.get_session(name).frame_count
        by_frame = {a.frame: a for a in self.annotations(name, at_revision=at_revision)}
        return [gt_of(by_frame.get(i)) for i in range(n)]

    def set_box(
        self,
        name: str,
        frame: int,
        box: BoxXYWH | Iterable[float],
        *,
        author: str = "",
        origin: Origin = Origin.DRAWN,
        occluded: bool | None = None,
        out_of_view: bool | None = None,
        keyframe: bool | None = None,
        description: str = "",
    ) -> Edit | None:
        """Set frame ``frame``'s box. Flags left as None keep their current value; ``keyframe`` defaults
        to True for a drawn box, False otherwise. Returns the committed edit (None if nothing changed)."""
        b = BoxXYWH(*(float(v) for v in box)).validate(f"session {name!r} frame {frame} box")

        def make(cur: Annotation | None) -> Label:
            return Label(
                b,
                occluded=_keep(occluded, cur, "occluded"),
                out_of_view=_keep(out_of_view, cur, "out_of_view"),
                origin=origin,
                keyframe=(origin is Origin.DRAWN) if keyframe is None else keyframe,
            )

        return self._modify(name, {frame: make}, author, description or f"set box on frame {frame}")

    def set_absent(
        self,
        name: str,
        frame: int,
        *,
        author: str = "",
        origin: Origin = Origin.DRAWN,
        occluded: bool | None = None,
        out_of_view: bool | None = None,
        keyframe: bool | None = None,
        description: str = "",
    ) -> Edit | None:
        """Annotate frame ``frame`` as "target absent" (flags as in :meth:`set_box`)."""

        def make(cur: Annotation | None) -> Label:
            return Label(
                None,
                occluded=_keep(occluded, cur, "occluded"),
                out_of_view=_keep(out_of_view, cur, "out_of_view"),
                origin=origin,
                keyframe=(origin is Origin.DRAWN) if keyframe is None else keyframe,
            )

        return self._modify(name, {frame: make}, author, description or f"mark frame {frame} absent")

    def clear(self, name: str, frame: int, *, author: str = "", description: str = "") -> Edit | None:
        """Remove frame ``frame``'s annotation (back to unlabelled)."""
        return self._modify(name, {frame: lambda cur: None}, author, description or f"clear frame {frame}")

    def set_flags(
        self,
        name: str,
        frame: int,
        *,
        occluded: bool | None = None,
        out_of_view: bool | None = None,
        keyframe: bool | None = None,
        author: str = "",
        description: str = "",
    ) -> Edit | None:
        """Change flags of an annotated frame (None = keep); the box and origin stay as they are."""

        def make(cur: Annotation | None) -> Label:
            if cur is None:
                raise StoreError(f"session {name!r} frame {frame}: not annotated, so it has no flags to set "
                                 "(set a box or mark it absent first)")
            return dataclasses.replace(
                cur.label,
                occluded=_keep(occluded, cur, "occluded"),
                out_of_view=_keep(out_of_view, cur, "out_of_view"),
                keyframe=_keep(keyframe, cur, "keyframe"),
            )

        return self._modify(name, {frame: make}, author, description or f"set flags on frame {frame}")

    def apply_batch(
        self,
        name: str,
        changes: Mapping[int, Label | Annotation | None],
        *,
        author: str = "",
        description: str = "batch edit",
        clear_others: bool = False,
    ) -> Edit | None:
        """Set many frames in ONE edit (one undo step, one transaction); ``None`` clears a frame.

        A :class:`Label` is stamped with ``author`` and the current time; an :class:`Annotation` keeps
        its own author and time (a lossless JSON import). ``clear_others`` also clears every labelled
        frame not in ``changes`` (decided inside the transaction, so a concurrent edit is not missed).
        Frames that would not change are left out; returns None if no frame changes.
        """
        for frame, label in changes.items():
            if label is not None and not isinstance(label, (Label, Annotation)):
                raise ValueError(f"session {name!r} frame {frame}: expected a Label, an Annotation or None, "
                                 f"got {type(label).__name__}")
            if isinstance(label, Annotation) and label.frame != frame:
                raise ValueError(f"session {name!r}: annotation of frame {label.frame} given for frame {frame}")
        makers = {_frame_index(name, f): (lambda cur, lab=lab: lab) for f, lab in changes.items()}
        return self._modify(name, makers, author, description, clear_others=clear_others)

    def _modify(
        self,
        name: str,
        makers: Mapping[int, Callable[[Annotation | None], Label | Annotation | None]],
        author: str,
        description: str,
        *,
        clear_others: bool = False,
    ) -> Edit | None:
        """Read-modify-write inside one IMMEDIATE transaction, so concurrent editors never overwrite a
        change they did not see."""
        if not isinstance(author, str):
            raise ValueError(f"author: expected a string, got {type(author).__name__}")
        makers = {_frame_index(name, f): m for f, m in makers.items()}

        def body(c: sqlite3.Connection) -> Edit | None:
            sid, n = self._sid_and_count(c, name)
            todo = dict(makers)
            if clear_others:
                for (f,) in c.execute("SELECT frame FROM annotations WHERE session_id = ?", (sid,)).fetchall():
                    todo.setdefault(int(f), lambda cur: None)
            frames = sorted(todo)
            for f in frames:
                if not 0 <= f < n:
                    raise ValueError(f"session {name!r}: frame {f!r} out of range 0..{n - 1}")
            current = self._current(c, sid, frames)
            now = time.time()
            targets: dict[int, Annotation | None] = {}
            for f in frames:
                cur = current.get(f)
                label = todo[f](cur)
                if isinstance(label, Annotation):
                    if cur != label:
                        targets[f] = label
                    continue
                if (None if cur is None else cur.label) == label:
                    continue
                targets[f] = None if label is None else _stamp(f, label, author, now)
            if not targets:
                return None
            c.execute("UPDATE edits SET undo_state = 'dropped' WHERE session_id = ? AND undo_state = 'undone'", (sid,))
            return self._write_changes(c, sid, name, targets, EditKind.EDIT, description, author, None, now, current)

        return self._db.write(body, f"editing session {name!r}")

    def _sid_and_count(self, c: sqlite3.Connection, name: str) -> tuple[int, int]:
        row = self._session_row(c, name)
        return int(row[0]), self._info(row).frame_count

    @staticmethod
    def _current(c: sqlite3.Connection, sid: int, frames: list[int]) -> dict[int, Annotation]:
        out: dict[int, Annotation] = {}
        for i in range(0, len(frames), _CHUNK):
            chunk = frames[i : i + _CHUNK]
            q = f"SELECT {_ANN_COLS} FROM annotations WHERE session_id = ? AND frame IN ({','.join('?' * len(chunk))})"
            for r in c.execute(q, (sid, *chunk)):
                a = _ann_from_row(r)
                out[a.frame] = a
        return out

    def _write_changes(
        self,
        c: sqlite3.Connection,
        sid: int,
        name: str,
        targets: Mapping[int, Annotation | None],
        kind: EditKind,
        description: str,
        author: str,
        target: int | None,
        now: float,
        current: Mapping[int, Annotation] | None = None,
    ) -> Edit:
        frames = sorted(targets)
        if current is None:
            current = self._current(c, sid, frames)
        rev = int(c.execute("UPDATE sessions SET revision = revision + 1 WHERE id = ? RETURNING revision",
                            (sid,)).fetchone()[0])
        edit_id = int(c.execute(
            "INSERT INTO edits (session_id, revision, kind, description, author, created_at, target, undo_state, "
            "n_frames) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
            (sid, rev, kind.value, description, author, now, target,
             "applied" if kind is EditKind.EDIT else None, len(frames)),
        ).fetchone()[0])
        c.executemany(
            "INSERT INTO edit_frames (edit_id, frame, before_json, after_json) VALUES (?, ?, ?, ?)",
            [(edit_id, f, _ann_to_json(current.get(f)), _ann_to_json(targets[f])) for f in frames],
        )
        gone = [f for f in frames if targets[f] is None]
        for i in range(0, len(gone), _CHUNK):
            chunk = gone[i : i + _CHUNK]
            c.execute(f"DELETE FROM annotations WHERE session_id = ? AND frame IN ({','.join('?' * len(chunk))})",
                      (sid, *chunk))
        c.executemany(
            f"INSERT OR REPLACE INTO annotations (session_id, {_ANN_COLS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [
                (sid, a.frame, *(a.box if a.box is not None else (None, None, None, None)), int(a.occluded),
                 int(a.out_of_view), a.origin.value, int(a.keyframe), a.author, a.updated_at)
                for f in frames
                if (a := targets[f]) is not None
            ],
        )
        changes = tuple(FrameChange(f, current.get(f), targets[f]) for f in frames)
        return Edit(edit_id, name, rev, kind, description, author, now, target, len(frames), changes)

    def undo(self, name: str, *, author: str = "") -> Edit | None:
        """Undo the most recent applied edit of the session (whoever made it); None if nothing to undo."""
        return self._undo_redo(name, author, EditKind.UNDO)

    def redo(self, name: str, *, author: str = "") -> Edit | None:
        """Redo the most recently undone edit; None if the redo stack is empty (a new edit empties it)."""
        return self._undo_redo(name, author, EditKind.REDO)

    def _undo_redo(self, name: str, author: str, kind: EditKind) -> Edit | None:
        # Linear history invariant: every 'applied' EDIT id is below every 'undone' one, so the undo
        # top is the highest applied id and the redo top (most recently undone) the lowest undone id.
        if kind is EditKind.UNDO:
            pick = "undo_state = 'applied' ORDER BY id DESC"
            column, new_state, verb = "before_json", "undone", "undo"
        else:
            pick = "undo_state = 'undone' ORDER BY id ASC"
            column, new_state, verb = "after_json", "applied", "redo"

        def body(c: sqlite3.Connection) -> Edit | None:
            sid = self._sid(c, name)
            row = c.execute(f"SELECT id, description FROM edits WHERE session_id = ? AND {pick} LIMIT 1",
                            (sid,)).fetchone()
            if row is None:
                return None
            target_id, desc = int(row[0]), row[1]
            targets = {int(f): _ann_from_json(int(f), j) for f, j in
                       c.execute(f"SELECT frame, {column} FROM edit_frames WHERE edit_id = ?", (target_id,))}
            c.execute("UPDATE edits SET undo_state = ? WHERE id = ?", (new_state, target_id))
            return self._write_changes(c, sid, name, targets, kind, f"{verb}: {desc}", author, target_id, time.time())

        return self._db.write(body, f"{verb} in session {name!r}")

    def undo_state(self, name: str) -> UndoState:
        """The edits :meth:`undo` and :meth:`redo` would act on next (without their frame changes)."""

        def body(c: sqlite3.Connection) -> UndoState:
            sid = self._sid(c, name)
            u = c.execute(f"SELECT {_EDIT_COLS} FROM edits WHERE session_id = ? AND undo_state = 'applied' "
                          "ORDER BY id DESC LIMIT 1", (sid,)).fetchone()
            r = c.execute(f"SELECT {_EDIT_COLS} FROM edits WHERE session_id = ? AND undo_state = 'undone' "
                          "ORDER BY id ASC LIMIT 1", (sid,)).fetchone()
            return UndoState(None if u is None else _edit(name, u, ()), None if r is None else _edit(name, r, ()))

        return self._db.read(body)

    def history(
        self, name: str, *, limit: int | None = 100, before_id: int | None = None, with_changes: bool = True
    ) -> list[Edit]:
        """History entries, newest first (``before_id`` pages further back)."""

        def body(c: sqlite3.Connection) -> list[Edit]:
            sid = self._sid(c, name)
            q = f"SELECT {_EDIT_COLS} FROM edits WHERE session_id = ?"
            args: list[Any] = [sid]
            if before_id is not None:
                q += " AND id < ?"
                args.append(before_id)
            q += " ORDER BY id DESC"
            if limit is not None:
                q += " LIMIT ?"
                args.append(int(limit))
            return self._edits_with_changes(c, name, c.execute(q, args).fetchall(), with_changes)

        return self._db.read(body)

    def changes_since(self, name: str, revision: int) -> list[Edit]:
        """History entries after ``revision``, oldest first, with their frame changes: replaying their
        ``after`` states onto a copy taken at ``revision`` gives the current GT."""

        def body(c: sqlite3.Connection) -> list[Edit]:
            sid = self._sid(c, name)
            rows = c.execute(f"SELECT {_EDIT_COLS} FROM edits WHERE session_id = ? AND revision > ? ORDER BY revision",
                             (sid, revision)).fetchall()
            return self._edits_with_changes(c, name, rows, True)

        return self._db.read(body)

    @staticmethod
    def _edits_with_changes(c: sqlite3.Connection, name: str, rows: list[tuple[Any, ...]], with_changes: bool) -> list[Edit]:
        if not with_changes:
            return [_edit(name, r, ()) for r in rows]
        out = []
        for r in rows:
            changes = tuple(
                FrameChange(int(f), _ann_from_json(int(f), b), _ann_from_json(int(f), a))
                for f, b, a in c.execute(
                    "SELECT frame, before_json, after_json FROM edit_frames WHERE edit_id = ? ORDER BY frame", (r[0],))
            )
            out.append(_edit(name, r, changes))
        return out

    # ---- parameter sets ------------------------------------------------------------------------

    def save_params(self, name: str, set_name: str, tracker: str, params: Any, *, note: str = "") -> ParamSet:
        """Save ``params`` (a params dataclass or its ``to_dict``) under ``set_name``; saving an existing
        name makes version n+1 (old versions stay, runs refer to exact versions)."""
        validate_name(set_name, "parameter set name")
        text = _params_json(params, f"parameter set {set_name!r}")
        now = time.time()

        def body(c: sqlite3.Connection) -> int:
            sid = self._sid(c, name)
            version = int(c.execute("SELECT coalesce(max(version), 0) + 1 FROM param_sets WHERE session_id = ? "
                                    "AND name = ?", (sid, set_name)).fetchone()[0])
            return int(c.execute(
                "INSERT INTO param_sets (session_id, name, version, tracker, params_json, note, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id", (sid, set_name, version, tracker, text, note, now),
            ).fetchone()[0])

        pid = self._db.write(body, f"saving parameter set {set_name!r} of session {name!r}")
        return self.get_param_set(pid)

    def list_params(self, name: str, *, latest_only: bool = False) -> list[ParamSet]:
        """Parameter sets of the session by name then version (``latest_only``: newest version of each)."""

        def body(c: sqlite3.Connection) -> list[ParamSet]:
            sid = self._sid(c, name)
            q = f"SELECT {_PARAM_COLS} FROM param_sets p WHERE session_id = ?"
            if latest_only:
                q += " AND version = (SELECT max(version) FROM param_sets q WHERE q.session_id = p.session_id AND q.name = p.name)"
            return [_param(name, r) for r in c.execute(q + " ORDER BY name, version", (sid,))]

        return self._db.read(body)

    def get_params(self, name: str, set_name: str, version: int | None = None) -> ParamSet:
        """A parameter set by name (latest version unless ``version`` is given)."""

        def body(c: sqlite3.Connection) -> ParamSet:
            sid = self._sid(c, name)
            q = f"SELECT {_PARAM_COLS} FROM param_sets p WHERE session_id = ? AND name = ?"
            args: list[Any] = [sid, set_name]
            if version is not None:
                q += " AND version = ?"
                args.append(version)
            r = c.execute(q + " ORDER BY version DESC LIMIT 1", args).fetchone()
            if r is None:
                which = f"{set_name!r}" + (f" version {version}" if version is not None else "")
                raise StoreError(f"session {name!r}: no parameter set {which}")
            return _param(name, r)

        return self._db.read(body)

    def get_param_set(self, param_set_id: int) -> ParamSet:
        def body(c: sqlite3.Connection) -> ParamSet:
            r = c.execute(f"SELECT {_PARAM_COLS}, s.name FROM param_sets p JOIN sessions s ON s.id = p.session_id "
                          "WHERE p.id = ?", (param_set_id,)).fetchone()
            if r is None:
                raise StoreError(f"no parameter set with id {param_set_id}")
            return _param(r[-1], r[:-1])

        return self._db.read(body)

    # ---- runs ----------------------------------------------------------------------------------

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
        text = _params_json(params, f"run of {tracker!r}")
        start_frame = _frame_index(name, start_frame)
        box = BoxXYWH(*(float(v) for v in init_box)).validate("initial box")
        ps_id = param_set.id if isinstance(param_set, ParamSet) else param_set
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: expected an integer or None, got {seed!r}")
        now = time.time()
        version = software_version()

        def body(c: sqlite3.Connection) -> int:
            sid, n = self._sid_and_count(c, name)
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
            status, n = self._run_status_and_count(c, run_id)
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

    @staticmethod
    def _run_status_and_count(c: sqlite3.Connection, run_id: int) -> tuple[RunStatus, int]:
        r = c.execute("SELECT r.status, s.fingerprint_json FROM runs r JOIN sessions s ON s.id = r.session_id "
                      "WHERE r.id = ?", (run_id,)).fetchone()
        if r is None:
            raise StoreError(f"no run with id {run_id}")
        return RunStatus(r[0]), int(json.loads(r[1])["frame_count"])

    def finish_run(self, run_id: int, status: RunStatus = RunStatus.FINISHED, *, error: str = "") -> RunInfo:
        """End a run and score it against the session's GT as it is at this moment (its revision is
        stored with the metrics, so later GT edits never change what the run was scored against)."""
        if status is RunStatus.RUNNING:
            raise ValueError("finish_run: status must be finished, cancelled or failed")

        def body(c: sqlite3.Connection) -> None:
            cur, _ = self._run_status_and_count(c, run_id)
            if cur is not RunStatus.RUNNING:
                raise StoreError(f"run {run_id} is already {cur.value}")
            sid, rev = c.execute("SELECT s.id, s.revision FROM runs r JOIN sessions s ON s.id = r.session_id "
                                 "WHERE r.id = ?", (run_id,)).fetchone()
            gt = {int(r[0]): _ann_from_row(r).gt for r in
                  c.execute(f"SELECT {_ANN_COLS} FROM annotations WHERE session_id = ?", (sid,))}
            frames = c.execute("SELECT frame, x, y, w, h FROM run_frames WHERE run_id = ? ORDER BY frame",
                               (run_id,)).fetchall()
            metrics = None
            if frames:
                score = evaluate([gt.get(int(f), gt_of(None)) for f, *_ in frames],
                                 [_box_or_none(*b) for _, *b in frames])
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
            f"{_RUN_SELECT} WHERE r.session_id = ? ORDER BY r.id", (self._sid(c, name),))])

    def run_frames(self, run_id: int, *, start: int | None = None, stop: int | None = None) -> list[RunFrame]:
        """Stored frames of a run in frame order (``start <= frame < stop`` when given)."""

        def body(c: sqlite3.Connection) -> list[RunFrame]:
            self._run_status_and_count(c, run_id)
            rows = c.execute(
                "SELECT frame, x, y, w, h, score, time_ms, detail_json FROM run_frames WHERE run_id = ? "
                "AND frame >= ? AND frame < ? ORDER BY frame",
                (run_id, -1 if start is None else start, 1 << 62 if stop is None else stop),
            )
            return [RunFrame(run_id, int(f), _box_or_none(x, y, w, h), s, float(t), None if d is None else json.loads(d))
                    for f, x, y, w, h, s, t, d in rows]

        return self._db.read(body)


def _extract_archive(src: Path, dest: Path) -> None:
    """Unpack a zip or tar archive into ``dest``; members that would land outside ``dest`` (absolute
    paths, ``..``, links out of the tree, devices) are refused rather than written."""
    try:
        if zipfile.is_zipfile(src):
            with zipfile.ZipFile(src) as z:
                root = dest.resolve()
                for info in z.infolist():
                    target = (dest / info.filename).resolve()
                    if not target.is_relative_to(root):
                        raise DatasetError(src, f"archive member {info.filename!r} points outside the archive folder")
                z.extractall(dest)
        elif tarfile.is_tarfile(src):
            with tarfile.open(src) as t:
                t.extractall(dest, filter="data")
        else:
            raise DatasetError(src, "not a readable archive (expected .zip, .tar, .tar.gz, .tar.bz2 or .tar.xz)")
    except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError) as err:
        # tarfile's "data" filter raises TarError subclasses for members pointing out of the tree.
        raise DatasetError(src, f"cannot extract archive ({err})") from None


def _frame_index(name: str, frame: Any) -> int:
    """A frame number as int (numpy integers accepted); bools, floats and strings are refused."""
    if isinstance(frame, bool):
        raise ValueError(f"session {name!r}: frame {frame!r} is not a frame number")
    try:
        return operator.index(frame)
    except TypeError:
        raise ValueError(f"session {name!r}: frame {frame!r} is not a frame number") from None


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


def _keep(value: bool | None, cur: Annotation | None, field: str) -> bool:
    if value is not None:
        return value
    return bool(getattr(cur, field)) if cur is not None else False


def _stamped(labels: Mapping[int, Label], author: str, now: float) -> dict[int, Annotation | None]:
    return {f: _stamp(f, lab, author, now) for f, lab in labels.items()}


_EDIT_COLS = "id, revision, kind, description, author, created_at, target, n_frames"


def _edit(name: str, r: tuple[Any, ...], changes: tuple[FrameChange, ...]) -> Edit:
    eid, rev, kind, desc, author, t, target, n = r
    return Edit(int(eid), name, int(rev), EditKind(kind), desc, author, float(t),
                None if target is None else int(target), int(n), changes)


_PARAM_COLS = "p.id, p.name, p.version, p.tracker, p.params_json, p.note, p.created_at"


def _param(session: str, r: tuple[Any, ...]) -> ParamSet:
    pid, name, version, tracker, text, note, t = r
    return ParamSet(int(pid), session, name, int(version), tracker, json.loads(text), note, float(t))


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
