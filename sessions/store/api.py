"""The session store's facade: :class:`Store`, one object over one :class:`Database`, composing the aggregates.

Each aggregate is one module holding one small class over the database, and owns its tables:

=========================================  ==========================================================
``store.sessions`` (:mod:`.sessions`)       sessions, their sequence folders, imports, fingerprints
``store.labels`` (:mod:`.annotations`,      a session's ground truth, its edits and their
:mod:`.history`)                            undoable history
``store.param_sets`` (:mod:`.paramsets`)    named, versioned parameter sets
``store.runs`` (:mod:`.runs`)               tracker runs, their frames and metrics
=========================================  ==========================================================

What they share (session lookups, the annotation row codec, argument checks) is in :mod:`.common`.
A new aggregate follows the same shape: a module with ``class X: def __init__(self, db: Database)``
whose methods each run one ``db.read``/``db.write`` transaction, made in :meth:`Store.__init__` as
an attribute. The annotator's edits of one session (keyframes, interpolation, one undo step per
action) are :class:`sessions.annotator.Annotator`, from :meth:`Store.annotator`. The flat methods
below (``store.set_box(...)``, ``store.start_run(...)``) are the aggregates' own bound methods, kept
so every caller has one object to hold.

Every write is one SQLite transaction, and every method that changes something returns only after
that transaction committed, so a returned :class:`Edit` (or run id) survives a crash of the process
the next instant. Nothing outside ``sessions/store`` writes SQL.
"""

from __future__ import annotations

import os
import sqlite3
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from sessions.errors import StoreError
from sessions.store.annotations import Annotations
from sessions.store.common import validate_name
from sessions.store.db import Database
from sessions.store.paramsets import ParamSets
from sessions.store.runs import Runs, owner_is_gone, record_to_json, software_version
from sessions.store.sessions import IMPORTS_DIR, SequenceOpener, Sessions, open_with_readers
from sessions.store.studies import Studies

if TYPE_CHECKING:
    from sessions.annotator import Annotator

__all__ = ["DB_NAME", "DEFAULT_HOME", "IMPORTS_DIR", "Store", "default_home", "owner_is_gone", "record_to_json",
           "software_version", "validate_name"]

DB_NAME = "ctrack.db"
DEFAULT_HOME = "ctrack-data"


def default_home() -> Path:
    """The data directory when no ``--home`` is given: ``$CTRACK_HOME``, else ``./ctrack-data``."""
    env = os.environ.get("CTRACK_HOME", "").strip()
    return Path(env) if env else Path(DEFAULT_HOME)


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
        self._db = Database(self.db_path, busy_deadline_s=busy_deadline_s, check=check)
        software_version()  # cached: pins the version runs of this process record (see there)

        self.sessions = Sessions(self._db, self.home, open_sequence or open_with_readers)
        self.labels = Annotations(self._db)
        self.param_sets = ParamSets(self._db)
        self.runs = Runs(self._db)
        self.studies = Studies(self._db)  # sweep/tune studies and tuned parameter sets

        # sessions
        self.create_session = self.sessions.create_session
        self.import_sequence = self.sessions.import_sequence
        self.get_session = self.sessions.get_session
        self.list_sessions = self.sessions.list_sessions
        self.delete_session = self.sessions.delete_session
        self.verify_sequence = self.sessions.verify_sequence
        self.open_sequence = self.sessions.open_sequence
        # ground truth and its history
        self.revision = self.labels.revision
        self.snapshot = self.labels.snapshot
        self.get_annotation = self.labels.get_annotation
        self.annotations = self.labels.annotations
        self.ground_truth = self.labels.ground_truth
        self.set_box = self.labels.set_box
        self.set_absent = self.labels.set_absent
        self.clear = self.labels.clear
        self.set_flags = self.labels.set_flags
        self.apply_batch = self.labels.apply_batch
        self.annotate = self.labels.annotate
        self.undo = self.labels.undo
        self.redo = self.labels.redo
        self.undo_state = self.labels.undo_state
        self.history = self.labels.history
        self.changes_since = self.labels.changes_since
        # parameter sets
        self.save_params = self.param_sets.save_params
        self.list_params = self.param_sets.list_params
        self.get_params = self.param_sets.get_params
        self.get_param_set = self.param_sets.get_param_set
        # runs
        self.start_run = self.runs.start_run
        self.append_frames = self.runs.append_frames
        self.finish_run = self.runs.finish_run
        self.fail_orphaned_runs = self.runs.fail_orphaned_runs
        self.get_run = self.runs.get_run
        self.list_runs = self.runs.list_runs
        self.run_frames = self.runs.run_frames

    def annotator(self, name: str) -> Annotator:
        """The annotator's edits of session ``name`` (what the web tool and ``ctrack session edit`` use)."""
        from sessions.annotator import Annotator  # it builds on this module's Store

        return Annotator(self, name)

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
