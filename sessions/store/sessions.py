"""Sessions: a sequence folder (read in place, or a copy imported under ``HOME/imports``) with its
fingerprint, and the checks that it is still the sequence the session's labels were made on."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from sessions.errors import DatasetError, StoreError
from sessions.frames import Sequence
from sessions.store import fingerprint as fp
from sessions.store.common import session_id, session_info, session_row, stamp, validate_name
from sessions.store.db import Database
from sessions.store.history import record_changes
from sessions.store.types import (
    Annotation,
    EditKind,
    FingerprintReport,
    Label,
    SequenceKind,
    SequenceStatus,
    SessionInfo,
    SessionSummary,
)

IMPORTS_DIR = "imports"

SequenceOpener = Callable[[Path, "str | None"], Sequence]


def open_with_readers(path: Path, format: str | None) -> Sequence:  # noqa: A002
    """The default :data:`SequenceOpener`: ``sessions.readers.open_sequence``."""
    from sessions.readers import open_sequence

    return open_sequence(path, format)


class Sessions:
    """The sessions of one data directory ``home`` (database in ``db``, imported copies under ``home``).

    ``open_sequence`` is how a sequence folder is read; only session creation, :meth:`verify_sequence`
    and :meth:`open_sequence` call it.
    """

    def __init__(self, db: Database, home: Path, open_sequence: SequenceOpener) -> None:
        self._db = db
        self.home = home
        self._opener = open_sequence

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
                record_changes(c, sid, name, _stamped(labels, author, now), EditKind.EDIT,
                                    f"import dataset ground truth ({len(labels)} frames)", author, None, now)
            return int(sid)

        self._db.write(body, f"creating session {name!r}")
        return self.get_session(name)

    def get_session(self, name: str) -> SessionInfo:
        return session_info(self._db.read(lambda c: session_row(c, name)), self.home)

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
                info = session_info(row[:8], self.home)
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
        self._db.write(lambda c: c.execute("DELETE FROM sessions WHERE id = ?", (session_id(c, name),)),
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


def _extract_archive(src: Path, dest: Path) -> None:
    """Unpack a zip or tar archive into ``dest`` with the limits and checks of :mod:`sessions.archive`."""
    from sessions.archive import extract_archive

    extract_archive(src, dest)


def _stamped(labels: Mapping[int, Label], author: str, now: float) -> dict[int, Annotation | None]:
    return {f: stamp(f, lab, author, now) for f, lab in labels.items()}
