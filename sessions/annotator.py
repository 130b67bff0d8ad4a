"""The annotator's edits of one session: the one editing API of the web tool, ``ctrack session edit`` and tests.

Each verb (draw a box, mark absent or out of view, flag occluded, make a keyframe, delete, accept
tracker proposals) is one :meth:`Store.annotate <sessions.store.annotations.Annotations.annotate>`
call: the frames it sets plus the keyframe interpolation around them (:mod:`sessions.keyframes`),
decided from the committed labels inside one transaction, so one undo takes back the box and the
interpolation it caused, and two editors never interpolate from a state the other already changed.

An :class:`Annotator` also keeps a copy of the session's labels keyed by the store revision, so a
reader asking for a frame's label on every redraw never queries the database unless something
changed (in this process, another tab, or another process).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterable
from typing import TYPE_CHECKING, Protocol

from sessions.store.types import Annotation, Label, Origin, UndoState
from tracker.types import BoxXYWH

if TYPE_CHECKING:
    from sessions.store.annotations import FrameMaker
    from sessions.store.api import Store


class ProposedBox(Protocol):
    """A tracker's proposal for one frame (a box, or None: the target is absent there)."""

    @property
    def index(self) -> int: ...

    @property
    def box(self) -> BoxXYWH | None: ...


class Annotator:
    """Annotation edits of session ``session`` in ``store``; thread-safe (viser callbacks run on a
    thread pool). Each verb returns the revision its edit produced (the current one if nothing changed)."""

    def __init__(self, store: Store, session: str) -> None:
        self.store = store
        self.session = session
        self.n_frames = store.get_session(session).frame_count
        self._lock = threading.RLock()
        self._rev = -1
        self._ann: dict[int, Annotation] = {}
        self._first_box: tuple[int, int | None] = (-2, None)  # (revision, frame)

    # -- reading ------------------------------------------------------------------------------
    def refresh(self) -> bool:
        """Reload if the store revision moved; True if it did."""
        with self._lock:
            # The cheap poll decides whether to reload; the reload itself reads revision and
            # annotations in one transaction, so another writer's edit cannot slip in between.
            if self.store.revision(self.session) == self._rev:
                return False
            rev, anns = self.store.snapshot(self.session)
            self._rev, self._ann = rev, {a.frame: a for a in anns}
            return True

    def _loaded(self) -> dict[int, Annotation]:
        if self._rev < 0:
            self.refresh()
        return self._ann

    @property
    def revision(self) -> int:
        with self._lock:
            self._loaded()
            return self._rev

    def get(self, frame: int) -> Annotation | None:
        with self._lock:
            return self._loaded().get(frame)

    def all(self) -> dict[int, Annotation]:
        with self._lock:
            return dict(self._loaded())

    def first_box_frame(self) -> int | None:
        """Where a tracker run over the whole session starts: the first frame with a box.

        Asked on every drawn frame (the initial box is marked), so it is kept per revision.
        """
        with self._lock:
            ann = self._loaded()
            if self._first_box[0] != self._rev:
                frames = [i for i, a in ann.items() if a.box is not None]
                self._first_box = (self._rev, min(frames) if frames else None)
            return self._first_box[1]

    def nearest_box(self, frame: int) -> BoxXYWH | None:
        """The box of the labelled frame nearest to ``frame`` (the earlier one on a tie), or None."""
        with self._lock:
            ann = self._loaded()
            best = min(((abs(i - frame), i) for i, a in ann.items() if a.box is not None), default=None)
            return ann[best[1]].box if best is not None else None

    def boxes(self) -> list[BoxXYWH | None]:
        """Per frame: the labelled box, or None (absent or unlabelled)."""
        ann = self.all()
        return [ann[i].box if i in ann else None for i in range(self.n_frames)]

    # -- writing ------------------------------------------------------------------------------
    def _check(self, frame: int) -> None:
        if not 0 <= frame < self.n_frames:
            raise ValueError(f"frame {frame} outside 0..{self.n_frames - 1}")

    def _commit(self, makers: dict[int, FrameMaker], description: str, author: str) -> int:
        for frame in makers:
            self._check(frame)
        with self._lock:
            known = (self._rev, self._ann) if self._rev >= 0 else None  # checked against the store's revision
            edit = self.store.annotate(self.session, makers, author=author, description=description, known=known)
            self.refresh()
            # The revision this edit produced, from its own transaction: the refresh may already include
            # another writer's later edit. Nothing changed: no revision is "ours", so the current one.
            return edit.revision if edit is not None else self._rev

    def set_box(self, frame: int, box: BoxXYWH, author: str, *, origin: Origin = Origin.DRAWN) -> int:
        """A drawn (or edited) box: a keyframe; keeps the frame's occluded flag if it had a box."""
        self._check(frame)
        box = BoxXYWH(*map(float, box)).validate(f"box on frame {frame}")

        def make(cur: Annotation | None) -> Label:
            occluded = cur.occluded if cur is not None and cur.box is not None else False
            return Label(box, occluded, False, origin, True)

        return self._commit({frame: make}, f"box on frame {frame}", author)

    def set_absent(self, frame: int, author: str, *, out_of_view: bool = False) -> int:
        """The target is not visible on ``frame`` (``out_of_view``: it left the picture); a keyframe."""
        label = Label(None, False, out_of_view, Origin.DRAWN, True)
        what = "out of view" if out_of_view else "absent"
        return self._commit({frame: lambda _cur: label}, f"frame {frame} {what}", author)

    def set_occluded(self, frame: int, occluded: bool, author: str) -> int:
        """Flag a boxed frame occluded (or not); touching an interpolated box makes it a keyframe."""

        def make(cur: Annotation | None) -> Label:
            if cur is None or cur.box is None:
                raise ValueError(f"frame {frame} has no box to flag occluded; draw one first")
            return dataclasses.replace(cur.label, occluded=occluded, keyframe=True, origin=_touched(cur.origin))

        return self._commit({frame: make}, f"frame {frame} {'occluded' if occluded else 'not occluded'}", author)

    def make_keyframe(self, frame: int, author: str) -> int:
        """Keep the frame's label as it is, as a keyframe (an interpolated box stops following its neighbours)."""

        def make(cur: Annotation | None) -> Label:
            if cur is None:
                raise ValueError(f"frame {frame} is unlabelled; nothing to keep")
            return dataclasses.replace(cur.label, keyframe=True, origin=_touched(cur.origin))

        return self._commit({frame: make}, f"keyframe {frame}", author)

    def delete(self, frame: int, author: str) -> int:
        """Remove the frame's label; inside a span of two box keyframes it is interpolated again."""

        def make(cur: Annotation | None) -> None:
            if cur is None:
                raise ValueError(f"frame {frame} has no annotation to delete")

        return self._commit({frame: make}, f"delete frame {frame}", author)

    def accept(self, proposals: Iterable[ProposedBox], tracker: str, author: str) -> int:
        """Accepted tracker proposals, as keyframes with origin ``proposed-accepted``; one edit."""
        labels = {p.index: Label(p.box, False, False, Origin.PROPOSED_ACCEPTED, True) for p in proposals}
        if not labels:
            raise ValueError("no proposals to accept")
        lo, hi = min(labels), max(labels)
        return self._commit({f: _constant(lab) for f, lab in labels.items()}, f"accept {tracker} frames {lo}-{hi}",
                            author)

    def undo(self, author: str) -> bool:
        """Undo the session's most recent edit (whoever made it); False if there is none."""
        with self._lock:
            edit = self.store.undo(self.session, author=author)
            self.refresh()
            return edit is not None

    def redo(self, author: str) -> bool:
        with self._lock:
            edit = self.store.redo(self.session, author=author)
            self.refresh()
            return edit is not None

    def undo_state(self) -> UndoState:
        return self.store.undo_state(self.session)


def _constant(label: Label) -> FrameMaker:
    return lambda _cur: label


def _touched(origin: Origin) -> Origin:
    """An interpolated box the annotator touches becomes their own (drawn) keyframe."""
    return Origin.DRAWN if origin is Origin.INTERPOLATED else origin
