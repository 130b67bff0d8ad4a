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
import functools
import threading
from collections.abc import Collection, Iterable
from typing import TYPE_CHECKING, Protocol

from sessions.store.types import Annotation, Edit, EditKind, Label, Origin, UndoState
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

    def hold_box(self, frame: int, to_frame: int, author: str) -> int:
        """Copy the box of ``frame`` (a keyframe's, or the nearest labelled box before it) onto every
        frame up to ``to_frame`` (either direction), as keyframes; one edit. Frames on the way that
        hold a box of their own are overwritten: it is what "hold the last box" means."""
        self._check(to_frame)
        ann = self.get(frame)
        box = ann.box if ann is not None and ann.box is not None else None
        if box is None:
            before = {i: a.box for i, a in self.all().items() if i < frame and a.box is not None}
            if not before:
                raise ValueError(f"frame {frame} has no box to hold, and no frame before it has one")
            box = before[max(before)]
        lo, hi = sorted((frame, to_frame))
        label = Label(box, False, False, Origin.DRAWN, True)
        return self._commit({f: _constant(label) for f in range(lo, hi + 1)},
                            f"hold box over frames {lo}-{hi}", author)

    def mark_range(self, lo: int, hi: int, what: str, author: str) -> int:
        """Mark frames ``lo..hi`` (inclusive, either order) ``absent``, ``out of view`` or ``occluded``
        (the last keeps each frame's box, and needs one on every frame); one edit."""
        lo, hi = sorted((lo, hi))
        self._check(lo)
        self._check(hi)
        if what in ("absent", "out of view"):
            label = Label(None, False, what == "out of view", Origin.DRAWN, True)
            makers: dict[int, FrameMaker] = {f: _constant(label) for f in range(lo, hi + 1)}
        elif what == "occluded":
            def make(cur: Annotation | None, f: int) -> Label:
                if cur is None or cur.box is None:
                    raise ValueError(f"frame {f} has no box to flag occluded (range {lo}-{hi}); draw one first")
                return dataclasses.replace(cur.label, occluded=True, keyframe=True, origin=_touched(cur.origin))

            makers = {f: functools.partial(make, f=f) for f in range(lo, hi + 1)}
        else:
            raise ValueError(f"range mark {what!r}: expected absent, out of view or occluded")
        return self._commit(makers, f"frames {lo}-{hi} {what}", author)

    def accept(self, proposals: Iterable[ProposedBox], tracker: str, author: str) -> int:
        """Accepted tracker proposals, as keyframes with origin ``proposed-accepted``; one edit."""
        labels = {p.index: Label(p.box, False, False, Origin.PROPOSED_ACCEPTED, True) for p in proposals}
        if not labels:
            raise ValueError("no proposals to accept")
        lo, hi = min(labels), max(labels)
        return self._commit({f: _constant(lab) for f, lab in labels.items()}, f"accept {tracker} frames {lo}-{hi}",
                            author)

    def undo(self, author: str, *, others: Collection[str] = ()) -> Edit | None:
        """Undo an edit; the history entry written (its ``frames`` are what changed), or None if none.

        Without ``others`` (the CLI): the session's most recent edit, whoever made it. With ``others``
        (the authors of the other tabs open on the session): ``author``'s own most recent edit, or
        one by an author not in ``others`` (a script, a closed tab); never another open tab's. When
        such an edit is not the session's newest, it is taken back by a new edit that restores its
        frames, refused (ValueError naming the frame and who) if a later edit changed one of them.
        """
        with self._lock:
            try:
                if not others:
                    return self.store.undo(self.session, author=author)
                top = self.store.undo_state(self.session).undo
                if top is None:
                    return None
                if _mine(top, author, others) and not _compensating(top):
                    return self.store.undo(self.session, author=author)
                target, later = self._own_latest(author, others)
                if target is None:
                    return None
                return self._revert(target, later, author, f"{UNDO_PREFIX}{target.id}: {target.description}", "undo")
            finally:
                self.refresh()

    def redo(self, author: str, *, others: Collection[str] = ()) -> Edit | None:
        """Redo what :meth:`undo` took back: the store's redo (if that edit is ``author``'s, or ``others``
        is empty), else ``author``'s latest undo-by-restoring, reverted; None if there is nothing."""
        with self._lock:
            try:
                state = self.store.undo_state(self.session)
                if state.redo is not None and (not others or _mine(state.redo, author, others)):
                    return self.store.redo(self.session, author=author)
                if not others:
                    return None
                entries = self.store.history(self.session, limit=_SCAN, with_changes=True)
                undone = _undone_ids(entries)
                for i, e in enumerate(entries):
                    target = _target_of(e, UNDO_PREFIX)
                    if target is not None and e.author == author and target in undone:
                        desc = e.description.split(": ", 1)[-1]
                        return self._revert(e, entries[:i], author, f"{REDO_PREFIX}{target}: {desc}", "redo")
                return None
            finally:
                self.refresh()

    def next_undo(self, author: str, *, others: Collection[str] = ()) -> Edit | None:
        """The edit :meth:`undo` would take back (without its frame changes), or None."""
        top = self.store.undo_state(self.session).undo
        if top is None or not others or (_mine(top, author, others) and not _compensating(top)):
            return top
        return self._own_latest(author, others, with_changes=False)[0]

    def _own_latest(self, author: str, others: Collection[str], *,
                    with_changes: bool = True) -> tuple[Edit | None, list[Edit]]:
        """``author``'s most recent edit still in effect (or an unowned one), and the entries after it."""
        entries = self.store.history(self.session, limit=_SCAN, with_changes=with_changes)
        undone = _undone_ids(entries)
        for i, e in enumerate(entries):
            if e.kind is not EditKind.EDIT or e.id in undone:
                continue
            if _compensating(e):
                continue  # an undo is taken back by redo; a redo's edit is undone through its original
            if _mine(e, author, others):
                return e, entries[:i]
        return None, []

    def _revert(self, edit: Edit, later: list[Edit], author: str, description: str, verb: str) -> Edit | None:
        """A new edit putting ``edit``'s frames back as they were before it; refused (ValueError naming
        the frame and who) if an entry in ``later`` by someone else changed one of them since."""
        frames = _set_frames(edit)
        for e in reversed(later):
            hit = sorted(frames & _set_frames(e))
            if hit and e.author != author:
                raise ValueError(f"cannot {verb} {edit.description!r}: frame {hit[0]} was changed since by "
                                 f"{e.author or 'someone else'} ({e.description})")
        # Through annotate: the interpolation around the restored keyframes is worked out again (a
        # span another tab's later keyframe made from this edit's box is cleared with it).
        makers = {c.frame: _constant(c.before.label) if c.before is not None else _cleared for c in edit.changes}
        return self.store.annotate(self.session, makers, author=author, description=description)

    def undo_state(self) -> UndoState:
        return self.store.undo_state(self.session)


# Descriptions of the edits that take back (or redo) an edit that was not the session's newest.
UNDO_PREFIX = "undo of #"
REDO_PREFIX = "redo of #"
_SCAN = 500  # history entries looked through for a tab's own latest edit


def _mine(edit: Edit, author: str, others: Collection[str]) -> bool:
    """Whether ``author`` may undo ``edit``: theirs, or by nobody who has a tab open (``others``)."""
    return edit.author == author or edit.author not in others


def _target_of(edit: Edit, prefix: str) -> int | None:
    """The edit id an "undo of #N: ..." / "redo of #N: ..." edit names, else None."""
    if edit.kind is not EditKind.EDIT or not edit.description.startswith(prefix):
        return None
    head = edit.description[len(prefix):].split(":", 1)[0]
    return int(head) if head.isdigit() else None


def _set_frames(edit: Edit) -> set[int]:
    """The frames an edit set itself (not the interpolated boxes that follow its keyframes, which the
    revert's own interpolation works out again)."""
    return {c.frame for c in edit.changes
            if not (c.after is not None and c.after.origin is Origin.INTERPOLATED)
            and not (c.after is None and c.before is not None and c.before.origin is Origin.INTERPOLATED)}


def _compensating(edit: Edit) -> bool:
    """An "undo of #N" / "redo of #N" edit (see :meth:`Annotator.undo`)."""
    return _target_of(edit, UNDO_PREFIX) is not None or _target_of(edit, REDO_PREFIX) is not None


def _undone_ids(entries: list[Edit]) -> set[int]:
    """Edits no longer in effect: undone by the store (latest UNDO/REDO entry of each decides) or by
    an "undo of #N" edit that no "redo of #N" followed (``entries`` newest first)."""
    out: set[int] = set()
    seen: set[int] = set()
    for e in entries:
        if e.kind in (EditKind.UNDO, EditKind.REDO) and e.target is not None and e.target not in seen:
            seen.add(e.target)
            if e.kind is EditKind.UNDO:
                out.add(e.target)
        for prefix, undone in ((UNDO_PREFIX, True), (REDO_PREFIX, False)):
            t = _target_of(e, prefix)
            if t is not None and t not in seen:
                seen.add(t)
                if undone:
                    out.add(t)
    return out


def _cleared(_cur: Annotation | None) -> None:
    return None


def _constant(label: Label) -> FrameMaker:
    return lambda _cur: label


def _touched(origin: Origin) -> Origin:
    """An interpolated box the annotator touches becomes their own (drawn) keyframe."""
    return Origin.DRAWN if origin is Origin.INTERPOLATED else origin
