"""A session's ground truth: reading the labels, and editing them (each edit one history entry, see
:mod:`sessions.store.history`).

Two kinds of edit, both one undo step:

* :meth:`Annotations.annotate` — an annotator's edit: the frames it sets plus the keyframe
  interpolation they imply (:func:`sessions.keyframes.complete`), computed from the labels as they
  are inside the edit's transaction. :class:`sessions.annotator.Annotator` (the web tool, ``ctrack
  session edit``) makes every edit this way.
* :meth:`~Annotations.set_box`, :meth:`~Annotations.set_absent`, :meth:`~Annotations.set_flags`,
  :meth:`~Annotations.clear` and :meth:`~Annotations.apply_batch` — exact writes: these labels on
  these frames and nothing else (importers, restoring a file, scripts that compute every frame).

Every edit is a read-modify-write inside one IMMEDIATE transaction, so concurrent editors (tabs,
processes) never overwrite a change they did not see, and it returns only after it committed.
"""

from __future__ import annotations

import dataclasses
import sqlite3
import time
from collections.abc import Callable, Iterable, Mapping

from sessions import keyframes
from sessions.errors import StoreError
from sessions.frames import GroundTruth
from sessions.store.common import (
    ANN_COLS,
    ann_from_row,
    frame_index,
    session_annotations,
    session_id,
    session_id_and_count,
    stamp,
)
from sessions.store.history import History, annotations_at, current_labels, drop_redo_stack, record_changes
from sessions.store.types import Annotation, Edit, EditKind, Label, Origin, gt_of
from tracker.types import BoxXYWH

# What an edit does to one frame: its current annotation (None: unlabelled) -> the new label, an
# annotation kept as it is (author and time included), or None to clear it.
FrameMaker = Callable[[Annotation | None], Label | Annotation | None]


class Annotations(History):
    """The labels of every session in one :class:`Database`, with their history (undo/redo, from
    :class:`~sessions.store.history.History`)."""

    # ---- reading --------------------------------------------------------------------------------

    def revision(self, name: str) -> int:
        """The session's GT revision: +1 for every history entry. Poll it to notice others' edits."""
        return int(self._db.read(lambda c: c.execute(
            "SELECT revision FROM sessions WHERE id = ?", (session_id(c, name),)).fetchone()[0]))

    def snapshot(self, name: str) -> tuple[int, list[Annotation]]:
        """(revision, annotations) read in ONE transaction, so the pair is consistent: polling
        ``revision`` and then re-reading could pair new annotations with an old revision or vice versa."""

        def body(c: sqlite3.Connection) -> tuple[int, list[Annotation]]:
            sid = session_id(c, name)
            rev = int(c.execute("SELECT revision FROM sessions WHERE id = ?", (sid,)).fetchone()[0])
            return rev, session_annotations(c, sid)

        return self._db.read(body)

    def get_annotation(self, name: str, frame: int) -> Annotation | None:
        frame = frame_index(name, frame)

        def body(c: sqlite3.Connection) -> Annotation | None:
            r = c.execute(f"SELECT {ANN_COLS} FROM annotations WHERE session_id = ? AND frame = ?",
                          (session_id(c, name), frame)).fetchone()
            return None if r is None else ann_from_row(r)

        return self._db.read(body)

    def annotations(self, name: str, *, at_revision: int | None = None) -> list[Annotation]:
        """Every labelled frame, in frame order. ``at_revision`` rebuilds the GT as it was then from
        the history (e.g. the GT a run was scored against)."""

        def body(c: sqlite3.Connection) -> list[Annotation]:
            sid = session_id(c, name)
            return session_annotations(c, sid) if at_revision is None else annotations_at(c, sid, at_revision)

        return self._db.read(body)

    def ground_truth(self, name: str, *, at_revision: int | None = None) -> list[GroundTruth]:
        """One GroundTruth per frame of the sequence (UNLABELLED where nothing is annotated)."""
        n = self._db.read(lambda c: session_id_and_count(c, name)[1])
        by_frame = {a.frame: a for a in self.annotations(name, at_revision=at_revision)}
        return [gt_of(by_frame.get(i)) for i in range(n)]

    # ---- editing --------------------------------------------------------------------------------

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
        makers = {frame_index(name, f): _constant(lab) for f, lab in changes.items()}
        return self._modify(name, makers, author, description, clear_others=clear_others)

    def annotate(
        self,
        name: str,
        changes: Mapping[int, FrameMaker],
        *,
        author: str = "",
        description: str = "annotate",
        known: tuple[int, Mapping[int, Annotation]] | None = None,
    ) -> Edit | None:
        """An annotator's edit: each frame of ``changes`` set to what its maker returns for the frame's
        current annotation (a :class:`Label`, or None to clear it), plus the interpolation this implies
        around the keyframes, as ONE edit. A maker may refuse with ValueError (e.g. "no box to flag
        occluded"): it sees the committed state, and then nothing is written.

        ``known``: the caller's copy of every label, as of a revision (what :meth:`snapshot` returned);
        used instead of reading them all again when the session is still at that revision.
        """
        return self._modify(name, changes, author, description, interpolate=known or True)

    def _modify(
        self,
        name: str,
        makers: Mapping[int, FrameMaker],
        author: str,
        description: str,
        *,
        clear_others: bool = False,
        interpolate: bool | tuple[int, Mapping[int, Annotation]] = False,
    ) -> Edit | None:
        """Read-modify-write inside one IMMEDIATE transaction, so concurrent editors never overwrite a
        change they did not see (``interpolate``: see :meth:`annotate`)."""
        if not isinstance(author, str):
            raise ValueError(f"author: expected a string, got {type(author).__name__}")
        makers = {frame_index(name, f): m for f, m in makers.items()}

        def body(c: sqlite3.Connection) -> Edit | None:
            sid, n = session_id_and_count(c, name)
            todo = dict(makers)
            if clear_others:
                for (f,) in c.execute("SELECT frame FROM annotations WHERE session_id = ?", (sid,)).fetchall():
                    todo.setdefault(int(f), _constant(None))
            frames = sorted(todo)
            for f in frames:
                if not 0 <= f < n:
                    raise ValueError(f"session {name!r}: frame {f!r} out of range 0..{n - 1}")
            wanted: Mapping[int, Label | Annotation | None]
            if interpolate:
                rev = int(c.execute("SELECT revision FROM sessions WHERE id = ?", (sid,)).fetchone()[0])
                if isinstance(interpolate, tuple) and interpolate[0] == rev:
                    labelled = dict(interpolate[1])
                else:
                    labelled = {a.frame: a for a in session_annotations(c, sid)}
                made = {f: todo[f](labelled.get(f)) for f in frames}
                wanted = keyframes.complete(labelled, {f: _as_label(m) for f, m in made.items()}, n)
                current = {f: labelled[f] for f in wanted if f in labelled}
            else:
                current = current_labels(c, sid, frames)
                wanted = {f: todo[f](current.get(f)) for f in frames}
            now = time.time()
            targets: dict[int, Annotation | None] = {}
            for f in sorted(wanted):
                cur = current.get(f)
                label = wanted[f]
                if isinstance(label, Annotation):
                    if cur != label:
                        targets[f] = label
                    continue
                if (None if cur is None else cur.label) == label:
                    continue
                targets[f] = None if label is None else stamp(f, label, author, now)
            if not targets:
                return None
            drop_redo_stack(c, sid)
            return record_changes(c, sid, name, targets, EditKind.EDIT, description, author, None, now, current)

        return self._db.write(body, f"editing session {name!r}")


def _as_label(made: Label | Annotation | None) -> Label | None:
    return made.label if isinstance(made, Annotation) else made


def _constant(label: Label | Annotation | None) -> FrameMaker:
    return lambda _cur: label


def _keep(value: bool | None, cur: Annotation | None, field: str) -> bool:
    if value is not None:
        return value
    return bool(getattr(cur, field)) if cur is not None else False
