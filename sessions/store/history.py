"""The edit history of a session's ground truth: the one write path for labels, undo/redo and reading it back.

Undo/redo is linear and shared by everyone editing a session (tabs, processes), and it survives
restarts because it lives in the database:

* every user change (a single box, a batch such as "accept proposals 10..40", an import) is ONE
  ``EDIT`` entry and one undo step;
* ``undo`` takes the most recent applied EDIT and writes a new ``UNDO`` entry restoring each of its
  frames' *before* state exactly (including the original author and time);
* ``redo`` re-applies the most recently undone EDIT (a new ``REDO`` entry restoring *after*);
* a new EDIT clears the redo stack (its undone entries become ``dropped``);
* the history itself is append-only: undo never deletes anything, so every change stays auditable.

Each entry bumps the session's ``revision``; another tab or process polls the revision and fetches
:meth:`History.changes_since` to see edits without reloading.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Mapping
from typing import Any

from sessions.store.common import ANN_COLS, CHUNK, ann_from_json, ann_from_row, ann_to_json, session_id
from sessions.store.db import Database
from sessions.store.types import Annotation, Edit, EditKind, FrameChange, UndoState

_EDIT_COLS = "id, revision, kind, description, author, created_at, target, n_frames"


def current_labels(c: sqlite3.Connection, sid: int, frames: list[int]) -> dict[int, Annotation]:
    """The stored annotations of ``frames`` (unlabelled frames are left out)."""
    out: dict[int, Annotation] = {}
    for i in range(0, len(frames), CHUNK):
        chunk = frames[i : i + CHUNK]
        q = f"SELECT {ANN_COLS} FROM annotations WHERE session_id = ? AND frame IN ({','.join('?' * len(chunk))})"
        for r in c.execute(q, (sid, *chunk)):
            a = ann_from_row(r)
            out[a.frame] = a
    return out


def record_changes(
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
    """Set each frame of ``targets`` to its annotation (None: unlabelled) as ONE history entry.

    The only code that writes the ``annotations`` table: every label change is in the history.
    ``current`` is the frames' state before, when the caller already read it in this transaction.
    """
    frames = sorted(targets)
    if current is None:
        current = current_labels(c, sid, frames)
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
        [(edit_id, f, ann_to_json(current.get(f)), ann_to_json(targets[f])) for f in frames],
    )
    gone = [f for f in frames if targets[f] is None]
    for i in range(0, len(gone), CHUNK):
        chunk = gone[i : i + CHUNK]
        c.execute(f"DELETE FROM annotations WHERE session_id = ? AND frame IN ({','.join('?' * len(chunk))})",
                  (sid, *chunk))
    c.executemany(
        f"INSERT OR REPLACE INTO annotations (session_id, {ANN_COLS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [
            (sid, a.frame, *(a.box if a.box is not None else (None, None, None, None)), int(a.occluded),
             int(a.out_of_view), a.origin.value, int(a.keyframe), a.author, a.updated_at)
            for f in frames
            if (a := targets[f]) is not None
        ],
    )
    changes = tuple(FrameChange(f, current.get(f), targets[f]) for f in frames)
    return Edit(edit_id, name, rev, kind, description, author, now, target, len(frames), changes)


def drop_redo_stack(c: sqlite3.Connection, sid: int) -> None:
    """A new EDIT empties the redo stack: its undone entries can no longer be redone."""
    c.execute("UPDATE edits SET undo_state = 'dropped' WHERE session_id = ? AND undo_state = 'undone'", (sid,))


def annotations_at(c: sqlite3.Connection, sid: int, revision: int) -> list[Annotation]:
    """The session's annotations as they were at ``revision``, rebuilt from the history."""
    rows = c.execute(
        "SELECT frame, after_json FROM (SELECT ef.frame, ef.after_json, row_number() OVER "
        "(PARTITION BY ef.frame ORDER BY e.revision DESC) AS rn FROM edit_frames ef JOIN edits e "
        "ON e.id = ef.edit_id WHERE e.session_id = ? AND e.revision <= ?) WHERE rn = 1 ORDER BY frame",
        (sid, revision),
    )
    return [a for f, j in rows if (a := ann_from_json(int(f), j)) is not None]


class History:
    """Undo, redo and the history entries of every session in one :class:`Database` (the history half
    of the annotations aggregate: :class:`sessions.store.annotations.Annotations` extends it)."""

    def __init__(self, db: Database) -> None:
        self._db = db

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
            sid = session_id(c, name)
            row = c.execute(f"SELECT id, description FROM edits WHERE session_id = ? AND {pick} LIMIT 1",
                            (sid,)).fetchone()
            if row is None:
                return None
            target_id, desc = int(row[0]), row[1]
            targets = {int(f): ann_from_json(int(f), j) for f, j in
                       c.execute(f"SELECT frame, {column} FROM edit_frames WHERE edit_id = ?", (target_id,))}
            c.execute("UPDATE edits SET undo_state = ? WHERE id = ?", (new_state, target_id))
            return record_changes(c, sid, name, targets, kind, f"{verb}: {desc}", author, target_id, time.time())

        return self._db.write(body, f"{verb} in session {name!r}")

    def undo_state(self, name: str) -> UndoState:
        """The edits :meth:`undo` and :meth:`redo` would act on next (without their frame changes)."""

        def body(c: sqlite3.Connection) -> UndoState:
            sid = session_id(c, name)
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
            sid = session_id(c, name)
            q = f"SELECT {_EDIT_COLS} FROM edits WHERE session_id = ?"
            args: list[Any] = [sid]
            if before_id is not None:
                q += " AND id < ?"
                args.append(before_id)
            q += " ORDER BY id DESC"
            if limit is not None:
                q += " LIMIT ?"
                args.append(int(limit))
            return _edits_with_changes(c, name, c.execute(q, args).fetchall(), with_changes)

        return self._db.read(body)

    def changes_since(self, name: str, revision: int) -> list[Edit]:
        """History entries after ``revision``, oldest first, with their frame changes: replaying their
        ``after`` states onto a copy taken at ``revision`` gives the current GT."""

        def body(c: sqlite3.Connection) -> list[Edit]:
            sid = session_id(c, name)
            rows = c.execute(f"SELECT {_EDIT_COLS} FROM edits WHERE session_id = ? AND revision > ? ORDER BY revision",
                             (sid, revision)).fetchall()
            return _edits_with_changes(c, name, rows, True)

        return self._db.read(body)


def _edit(name: str, r: tuple[Any, ...], changes: tuple[FrameChange, ...]) -> Edit:
    eid, rev, kind, desc, author, t, target, n = r
    return Edit(int(eid), name, int(rev), EditKind(kind), desc, author, float(t),
                None if target is None else int(target), int(n), changes)


def _edits_with_changes(c: sqlite3.Connection, name: str, rows: list[tuple[Any, ...]], with_changes: bool) -> list[Edit]:
    if not with_changes:
        return [_edit(name, r, ()) for r in rows]
    out = []
    for r in rows:
        changes = tuple(
            FrameChange(int(f), ann_from_json(int(f), b), ann_from_json(int(f), a))
            for f, b, a in c.execute(
                "SELECT frame, before_json, after_json FROM edit_frames WHERE edit_id = ? ORDER BY frame", (r[0],))
        )
        out.append(_edit(name, r, changes))
    return out
