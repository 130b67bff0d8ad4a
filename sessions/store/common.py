"""What the store's aggregates share: argument checks, session lookups and the annotation row codec.

Every function that takes a ``sqlite3.Connection`` runs inside a transaction its caller opened with
:meth:`Database.read` or :meth:`Database.write`; none of them opens one itself.
"""

from __future__ import annotations

import dataclasses
import json
import operator
import re
import sqlite3
from pathlib import Path
from typing import Any

from sessions.errors import StoreError
from sessions.store.types import Annotation, Fingerprint, Label, Origin, SequenceKind, SessionInfo
from tracker.types import BoxXYWH

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
# SQLite's bound-parameter limit is 32766; stay far below it for IN (...) lists.
CHUNK = 500


def validate_name(name: str, what: str = "session name") -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(
            f"{what} {name!r}: expected 1-64 characters of letters, digits, '.', '_' or '-', starting with a letter or digit"
        )
    return name


def frame_index(name: str, frame: Any) -> int:
    """A frame number as int (numpy integers accepted); bools, floats and strings are refused."""
    if isinstance(frame, bool):
        raise ValueError(f"session {name!r}: frame {frame!r} is not a frame number")
    try:
        return operator.index(frame)
    except TypeError:
        raise ValueError(f"session {name!r}: frame {frame!r} is not a frame number") from None


def params_json(params: Any, what: str) -> str:
    """Parameters (a params dataclass or its ``to_dict``) as JSON text with sorted keys, so equal
    parameters always give equal text (runs find their parameter set by comparing it)."""
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        from tracker.params import to_dict

        params = to_dict(params)
    if not isinstance(params, dict):
        raise ValueError(f"{what}: expected a dict or a params dataclass, got {type(params).__name__}")
    try:
        return json.dumps(params, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what}: parameters are not JSON-serialisable ({err})") from None


def versioned_row(c: sqlite3.Connection, select: str, args: list[Any], version: int | None, *, column: str,
                  name: str, missing: str) -> tuple[Any, ...]:
    """The row of ``select`` (a query ending in a WHERE clause over ``args``) at ``version`` of its
    ``column``, or at the highest version; none is ``StoreError("{missing} 'name' [version v]")``."""
    if version is not None:
        select, args = f"{select} AND {column} = ?", [*args, version]
    row: tuple[Any, ...] | None = c.execute(f"{select} ORDER BY {column} DESC LIMIT 1", args).fetchone()
    if row is None:
        raise StoreError(f"{missing} {name!r}" + (f" version {version}" if version is not None else ""))
    return row


def box_or_none(x: Any, y: Any, w: Any, h: Any) -> BoxXYWH | None:
    return None if x is None else BoxXYWH(float(x), float(y), float(w), float(h))


# ---- sessions by name ---------------------------------------------------------------------------

SESSION_COLS = "id, name, created_at, sequence_kind, sequence_path, sequence_format, fingerprint_json, revision"


def session_row(c: sqlite3.Connection, name: str) -> tuple[Any, ...]:
    row = c.execute(f"SELECT {SESSION_COLS} FROM sessions WHERE name = ?", (name,)).fetchone()
    if row is None:
        known = [r[0] for r in c.execute("SELECT name FROM sessions ORDER BY name LIMIT 20")]
        raise StoreError(f"no session named {name!r}" + (f" (known: {', '.join(known)})" if known else " (none yet)"))
    return tuple(row)


def session_id(c: sqlite3.Connection, name: str) -> int:
    row = c.execute("SELECT id FROM sessions WHERE name = ?", (name,)).fetchone()
    if row is None:
        session_row(c, name)  # raises with the list of known names
    return int(row[0])


def session_info(row: tuple[Any, ...], home: Path) -> SessionInfo:
    """A :data:`SESSION_COLS` row as a SessionInfo (an imported sequence's path made absolute under ``home``)."""
    sid, name, created, kind, path, fmt, fp_json, rev = row
    try:
        k = SequenceKind(kind)
        fingerprint = Fingerprint.from_json(json.loads(fp_json))
    except (ValueError, KeyError, TypeError) as err:
        raise StoreError(f"session {name!r}: stored sequence record is damaged ({err})") from None
    abs_path = str(home / path) if k is SequenceKind.IMPORTED else path
    return SessionInfo(int(sid), name, float(created), k, abs_path, fmt, fingerprint, int(rev))


def session_id_and_count(c: sqlite3.Connection, name: str) -> tuple[int, int]:
    """The session's id and its sequence's frame count (what frame numbers are checked against)."""
    row = session_row(c, name)
    return int(row[0]), session_info(row, Path()).frame_count


# ---- annotation rows ----------------------------------------------------------------------------

ANN_COLS = "frame, x, y, w, h, occluded, out_of_view, origin, keyframe, author, updated_at"


def ann_from_row(r: tuple[Any, ...]) -> Annotation:
    frame, x, y, w, h, occ, oov, origin, key, author, t = r
    return Annotation(
        frame=int(frame),
        box=box_or_none(x, y, w, h),
        occluded=bool(occ),
        out_of_view=bool(oov),
        origin=Origin(origin),
        keyframe=bool(key),
        author=author,
        updated_at=float(t),
    )


def ann_to_json(a: Annotation | None) -> str | None:
    """An annotation as the history stores it (``None``: the frame was unlabelled)."""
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


def ann_from_json(frame: int, text: str | None) -> Annotation | None:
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


def stamp(frame: int, label: Label, author: str, now: float) -> Annotation:
    """A label as a frame's annotation, made by ``author`` at ``now``."""
    return Annotation(frame, label.box, label.occluded, label.out_of_view, label.origin, label.keyframe, author, now)


def session_annotations(c: sqlite3.Connection, sid: int) -> list[Annotation]:
    """Every labelled frame of session ``sid``, in frame order."""
    rows = c.execute(f"SELECT {ANN_COLS} FROM annotations WHERE session_id = ? ORDER BY frame", (sid,))
    return [ann_from_row(r) for r in rows]
