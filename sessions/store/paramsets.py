"""Named, versioned parameter sets of a session: saving a name again makes a new version, and old
versions stay (runs refer to the exact version they ran with)."""

from __future__ import annotations

import json
import sqlite3
import time
from typing import Any

from sessions.errors import StoreError
from sessions.store.common import params_json, session_id, validate_name, versioned_row
from sessions.store.db import Database
from sessions.store.types import ParamSet

_PARAM_COLS = "p.id, p.name, p.version, p.tracker, p.params_json, p.note, p.created_at"


class ParamSets:
    """The parameter sets of every session in one :class:`Database`."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def save_params(self, name: str, set_name: str, tracker: str, params: Any, *, note: str = "") -> ParamSet:
        """Save ``params`` (a params dataclass or its ``to_dict``) under ``set_name``; saving an existing
        name makes version n+1 (old versions stay, runs refer to exact versions)."""
        validate_name(set_name, "parameter set name")
        text = params_json(params, f"parameter set {set_name!r}")
        now = time.time()

        def body(c: sqlite3.Connection) -> int:
            sid = session_id(c, name)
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
            sid = session_id(c, name)
            q = f"SELECT {_PARAM_COLS} FROM param_sets p WHERE session_id = ?"
            if latest_only:
                q += " AND version = (SELECT max(version) FROM param_sets q WHERE q.session_id = p.session_id AND q.name = p.name)"
            return [_param(name, r) for r in c.execute(q + " ORDER BY name, version", (sid,))]

        return self._db.read(body)

    def get_params(self, name: str, set_name: str, version: int | None = None) -> ParamSet:
        """A parameter set by name (latest version unless ``version`` is given)."""

        def body(c: sqlite3.Connection) -> ParamSet:
            q = f"SELECT {_PARAM_COLS} FROM param_sets p WHERE session_id = ? AND name = ?"
            return _param(name, versioned_row(c, q, [session_id(c, name), set_name], version, column="version",
                                              name=set_name, missing=f"session {name!r}: no parameter set"))

        return self._db.read(body)

    def get_param_set(self, param_set_id: int) -> ParamSet:
        def body(c: sqlite3.Connection) -> ParamSet:
            r = c.execute(f"SELECT {_PARAM_COLS}, s.name FROM param_sets p JOIN sessions s ON s.id = p.session_id "
                          "WHERE p.id = ?", (param_set_id,)).fetchone()
            if r is None:
                raise StoreError(f"no parameter set with id {param_set_id}")
            return _param(r[-1], r[:-1])

        return self._db.read(body)


def _param(session: str, r: tuple[Any, ...]) -> ParamSet:
    pid, name, version, tracker, text, note, t = r
    return ParamSet(int(pid), session, name, int(version), tracker, json.loads(text), note, float(t))
