"""SQLite connections for the store: one per thread, WAL, and retry with back-off on a busy database.

Durability: WAL with ``synchronous=FULL``, so ``COMMIT`` returns only after the WAL is fsynced. A
process killed with SIGKILL loses nothing it saw committed even with NORMAL (the WAL pages are in the
OS page cache); FULL also covers power loss and OS crashes at the cost of one fsync per commit,
which is fine for human-rate edits (run frames are appended in batches, one commit per batch).

Concurrency: writes use ``BEGIN IMMEDIATE`` so the write lock is taken at the start of the
transaction; a deferred transaction that upgrades from read to write can fail with SQLITE_BUSY
without SQLite's busy handler ever waiting. Busy/locked errors (another process or thread holds the
lock, a WAL checkpoint or recovery is running) are retried with jittered exponential back-off up to
``busy_deadline_s``, and the whole transaction body is re-run, so callers never see "database is
locked" unless the lock is held for longer than that. Within one process, writers take turns on a
lock first, so only one connection per process polls SQLite's lock (see ``Database.__init__``).
"""

from __future__ import annotations

import functools
import os
import random
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from sessions.errors import StoreError
from sessions.store import schema

T = TypeVar("T")

_SQLITE_HEADER = b"SQLite format 3\x00"

# Database files this process holds open through SQLite (real path -> open Database count). Closing
# any other descriptor of such a file drops every POSIX lock SQLite holds on it in this process
# (fcntl locks are per process), after which another process's last close deletes the WAL and its
# index under our open connections ("disk I/O error", lost commits). So the header is read with
# open() only while no Database of this process has the file open.
_OPEN_IN_PROCESS: dict[str, int] = {}
_OPEN_LOCK = threading.Lock()
_BUSY_CODES = {sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED}


def is_busy(err: BaseException) -> bool:
    if not isinstance(err, sqlite3.OperationalError):
        return False
    code = getattr(err, "sqlite_errorcode", None)
    if code is not None:
        return (code & 0xFF) in _BUSY_CODES
    msg = str(err)
    return "locked" in msg or "busy" in msg


class Database:
    """The store's database file. Thread-safe: each thread gets its own connection.

    Connections inherited over ``fork`` are never reused (SQLite forbids it): a process id change
    makes every thread open fresh ones.
    """

    def __init__(self, path: Path, *, busy_deadline_s: float = 60.0, check: bool = True) -> None:
        self.path = Path(path)
        self._check = check
        self.busy_deadline_s = busy_deadline_s
        self._local = threading.local()
        # (owning thread, connection): lets close() reach every thread's connection and lets
        # connections of finished threads be closed instead of accumulating.
        self._all: list[tuple[threading.Thread, sqlite3.Connection]] = []
        self._all_lock = threading.Lock()
        self._closed = False
        self._pid = os.getpid()
        # One writer at a time per process: threads queue here (woken the moment the lock is free)
        # instead of each polling SQLite's write lock with sleeps, where a waiter can keep missing the
        # moment it is released while busy threads grab it (seconds of latency for one edit under load).
        # Reentrant, so a nested write still fails in SQLite with a clear error rather than deadlocking.
        self._write_lock = threading.RLock()
        self._key = os.path.realpath(self.path)
        with _OPEN_LOCK:
            if not _OPEN_IN_PROCESS.get(self._key):
                self._check_header()
            _OPEN_IN_PROCESS[self._key] = _OPEN_IN_PROCESS.get(self._key, 0) + 1
        self._registered = True
        try:
            self._open_and_migrate()
        except BaseException:
            self.close()
            raise

    # ---- opening -------------------------------------------------------------------------------

    def _check_header(self) -> None:
        """Refuse a file that is not SQLite before SQLite gets to write anything into it."""
        if not self.path.exists():
            return
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(_SQLITE_HEADER))
        except OSError as err:
            raise StoreError(f"{self.path}: cannot read the session database ({err.strerror})") from None
        if head and head != _SQLITE_HEADER:
            raise StoreError(
                f"{self.path}: not a ctrack session database (not an SQLite file); "
                "move it away or choose another --home"
            )

    def _open_and_migrate(self) -> None:
        # Retried like a transaction: a second process creating or migrating the same file at the
        # same moment makes these statements return SQLITE_BUSY.
        version = self._retry(self._probe, "opening")
        for migration in schema.MIGRATIONS[version:]:
            self.write(functools.partial(self._apply, migration=migration), f"migrating to version {migration.to_version}")

    def _probe(self) -> int:
        """Check the file (readable, undamaged, not from a newer ctrack) and switch it to WAL; its schema version."""
        conn = self._conn()
        version = int(conn.execute("PRAGMA user_version").fetchone()[0])
        # Reading the schema forces SQLite to parse page 1 and the schema table: a truncated or
        # overwritten file fails here, with nothing written.
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        latest = len(schema.MIGRATIONS)
        if self._check and version > 0:
            # quick_check reads every page (O(file size), a few ms per MB): a truncated or partly
            # overwritten file is reported at open, naming the file, instead of failing on some
            # later read in the middle of an annotator's work.
            problems = [r[0] for r in conn.execute("PRAGMA quick_check(5)")]
            if problems != ["ok"]:
                raise StoreError(
                    f"{self.path}: session database is damaged ({'; '.join(problems)}); nothing was changed; "
                    "restore a backup or run `sqlite3 ctrack.db .recover`"
                )
        if version > latest:
            raise StoreError(
                f"{self.path}: session database has schema version {version}, newer than this ctrack "
                f"understands ({latest}); upgrade ctrack (nothing was changed)"
            )
        # Only now may SQLite write (switching journal mode rewrites the header).
        mode = conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise StoreError(f"{self.path}: cannot use write-ahead logging (journal_mode={mode})")
        return version

    @staticmethod
    def _apply(conn: sqlite3.Connection, migration: schema.Migration) -> None:
        # Another process may have migrated while we waited for the write lock.
        current = int(conn.execute("PRAGMA user_version").fetchone()[0])
        if current >= migration.to_version:
            return
        migration.apply(conn)
        conn.execute(f"PRAGMA user_version = {int(migration.to_version)}")

    def _conn(self) -> sqlite3.Connection:
        if self._closed:
            raise StoreError(f"{self.path}: the store is closed")
        if os.getpid() != self._pid:
            # A forked child: drop the parent's connections without closing them (that would touch
            # the parent's locks) and start over.
            self._local = threading.local()
            self._all = []
            self._all_lock = threading.Lock()
            self._write_lock = threading.RLock()
            self._pid = os.getpid()
        conn = getattr(self._local, "conn", None)
        if conn is None:
            try:
                conn = sqlite3.connect(
                    self.path, isolation_level=None, check_same_thread=False, timeout=1.0
                )
                # SQLite's own busy handler waits up to 1 s per attempt; our loop retries beyond that
                # and also covers the cases where SQLite returns BUSY without calling the handler.
                conn.execute("PRAGMA busy_timeout = 1000")
                conn.execute("PRAGMA foreign_keys = ON")
                conn.execute("PRAGMA synchronous = FULL")
            except sqlite3.DatabaseError as err:
                raise self.wrap(err, "connecting") from None
            self._local.conn = conn
            with self._all_lock:
                dead = [c for t, c in self._all if not t.is_alive()]
                self._all = [(t, c) for t, c in self._all if t.is_alive()]
                self._all.append((threading.current_thread(), conn))
            for c in dead:
                # Its thread has ended, so nobody else can be using it.
                c.close()
        return conn

    # ---- transactions --------------------------------------------------------------------------

    def write(self, body: Callable[[sqlite3.Connection], T], what: str = "writing") -> T:
        """Run ``body`` in one ``BEGIN IMMEDIATE`` transaction; it returns only after COMMIT.

        ``body`` may be run more than once (on a busy database), so it must only touch the database.
        Exceptions from ``body`` roll the transaction back and propagate unchanged.
        """
        with self._write_lock:
            return self._transact(body, "BEGIN IMMEDIATE", what)

    def read(self, body: Callable[[sqlite3.Connection], T], what: str = "reading") -> T:
        """Run ``body`` in one read transaction, so several SELECTs see one consistent snapshot."""
        return self._transact(body, "BEGIN", what)

    def _transact(self, body: Callable[[sqlite3.Connection], T], begin: str, what: str) -> T:
        def attempt() -> T:
            conn = self._conn()
            conn.execute(begin)
            try:
                result = body(conn)
                conn.execute("COMMIT")
            except BaseException:
                self._rollback(conn)
                raise
            return result

        return self._retry(attempt, what)

    def _retry(self, attempt: Callable[[], T], what: str) -> T:
        """Run ``attempt`` until it does not fail with busy/locked, backing off (jittered, doubling to
        0.1 s) up to ``busy_deadline_s``; other SQLite errors become a StoreError naming the file."""
        deadline = time.monotonic() + self.busy_deadline_s
        delay = 0.002
        while True:
            try:
                return attempt()
            except sqlite3.OperationalError as err:
                if is_busy(err) and time.monotonic() < deadline:
                    time.sleep(delay * random.uniform(0.5, 1.5))
                    delay = min(delay * 2.0, 0.1)
                    continue
                raise self.wrap(err, what) from None
            except sqlite3.DatabaseError as err:
                raise self.wrap(err, what) from None
            except sqlite3.ProgrammingError:
                if self._closed:
                    raise StoreError(f"{self.path}: the store was closed while {what}") from None
                raise

    @staticmethod
    def _rollback(conn: sqlite3.Connection) -> None:
        if conn.in_transaction:
            try:
                conn.execute("ROLLBACK")
            except sqlite3.DatabaseError:
                # A failed COMMIT may already have rolled back; nothing is left to undo.
                pass

    def wrap(self, err: sqlite3.DatabaseError, what: str) -> StoreError:
        msg = str(err)
        if is_busy(err):
            return StoreError(
                f"{self.path}: database stayed locked by another process for {self.busy_deadline_s:g} s while {what}"
            )
        if "malformed" in msg or "not a database" in msg or isinstance(err, sqlite3.DatabaseError) and (
            getattr(err, "sqlite_errorcode", 0) & 0xFF
        ) in (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB):
            return StoreError(
                f"{self.path}: session database is damaged ({msg}) while {what}; nothing was changed; "
                "restore a backup or run `sqlite3 ctrack.db .recover`"
            )
        return StoreError(f"{self.path}: database error while {what}: {msg}")

    def integrity_check(self) -> list[str]:
        """``PRAGMA integrity_check`` lines; ``["ok"]`` for a healthy file."""
        return self.read(lambda c: [r[0] for r in c.execute("PRAGMA integrity_check")], "checking integrity")

    def backup_into(self, target: sqlite3.Connection) -> None:
        """Copy the database into ``target`` with SQLite's online backup (retried while busy)."""
        self._retry(lambda: self._conn().backup(target), "backing up")

    def open_connections(self) -> int:
        """How many per-thread connections are open (finished threads' ones are closed lazily)."""
        with self._all_lock:
            return len(self._all)

    def close(self) -> None:
        with self._all_lock:
            conns, self._all = self._all, []
            self._closed = True
        for _, conn in conns:
            try:
                conn.close()
            except sqlite3.Error:
                pass
        with _OPEN_LOCK:
            if getattr(self, "_registered", False):
                self._registered = False
                left = _OPEN_IN_PROCESS.get(self._key, 1) - 1
                if left > 0:
                    _OPEN_IN_PROCESS[self._key] = left
                else:
                    _OPEN_IN_PROCESS.pop(self._key, None)
