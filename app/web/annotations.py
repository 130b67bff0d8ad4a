"""The annotation model of one session as the web tool edits it: every user action is one store batch.

:class:`SessionGT` turns UI actions (draw a box, mark absent, toggle a flag, delete, accept tracker
proposals) into a single batch of frame labels written through a :class:`GTSource`, with the
interpolated frames around the edited keyframe recomputed *in the same batch* — so one undo takes
back the box and the interpolation it caused. It keeps a copy of the session's annotations keyed by
the store revision, so drawing a frame never queries the database unless something changed
(in this tab, another tab, or another process).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import replace
from typing import Protocol

from app.web import interpolation
from app.web.propagation import Proposal
from sessions.store.types import Annotation, Label, Origin, UndoState
from tracker.types import BoxXYWH


class GTSource(Protocol):
    """The store operations the web tool needs, for one session (see ``app/web/storegt.py``)."""

    def revision(self) -> int: ...

    def annotations(self) -> dict[int, Annotation]: ...

    def snapshot(self) -> tuple[int, dict[int, Annotation]]:
        """(revision, annotations) read together, so neither can be newer than the other."""
        ...

    def write(self, changes: Mapping[int, Label | None], description: str, author: str) -> int:
        """Apply all ``changes`` (None = clear to unlabelled) as one undoable edit; returns the new revision."""
        ...

    def undo(self, author: str) -> bool: ...

    def redo(self, author: str) -> bool: ...

    def undo_state(self) -> UndoState: ...


class SessionGT:
    """Annotation edits of one session, thread-safe (viser callbacks run on a thread pool)."""

    def __init__(self, source: GTSource, n_frames: int) -> None:
        self.source = source
        self.n_frames = n_frames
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
            if self.source.revision() == self._rev:
                return False
            self._rev, self._ann = self.source.snapshot()
            return True

    @property
    def revision(self) -> int:
        with self._lock:
            if self._rev < 0:
                self.refresh()
            return self._rev

    def get(self, frame: int) -> Annotation | None:
        with self._lock:
            if self._rev < 0:
                self.refresh()
            return self._ann.get(frame)

    def all(self) -> dict[int, Annotation]:
        with self._lock:
            if self._rev < 0:
                self.refresh()
            return dict(self._ann)

    def first_box_frame(self) -> int | None:
        """Where a tracker run over the whole session starts: the first frame with a box.

        Asked on every drawn frame (the initial box is marked), so it is kept per revision.
        """
        with self._lock:
            if self._rev < 0:
                self.refresh()
            if self._first_box[0] != self._rev:
                frames = [i for i, a in self._ann.items() if a.box is not None]
                self._first_box = (self._rev, min(frames) if frames else None)
            return self._first_box[1]

    def nearest_box(self, frame: int) -> BoxXYWH | None:
        """The box of the labelled frame nearest to ``frame`` (the earlier one on a tie), or None."""
        with self._lock:
            if self._rev < 0:
                self.refresh()
            best = min(((abs(i - frame), i) for i, a in self._ann.items() if a.box is not None), default=None)
            return self._ann[best[1]].box if best is not None else None

    def boxes(self) -> list[BoxXYWH | None]:
        """Per frame: the labelled box, or None (absent or unlabelled)."""
        ann = self.all()
        return [ann[i].box if i in ann else None for i in range(self.n_frames)]

    def _states(self, ann: Mapping[int, Annotation]) -> list[interpolation.LabelState]:
        out = []
        for i in range(self.n_frames):
            a = ann.get(i)
            if a is None:
                out.append(interpolation.LabelState(None, False, False))
            else:
                out.append(
                    interpolation.LabelState(a.box, a.keyframe, a.origin is Origin.INTERPOLATED, absent=a.box is None)
                )
        return out

    # -- writing ------------------------------------------------------------------------------
    def _commit(self, changes: dict[int, Label | None], description: str, author: str) -> int:
        """Write ``changes`` plus the interpolation they imply, as one edit."""
        with self._lock:
            self.refresh()
            after = dict(self._ann)
            for i, lab in changes.items():
                if lab is None:
                    after.pop(i, None)
                else:
                    after[i] = Annotation(i, lab.box, lab.occluded, lab.out_of_view, lab.origin, lab.keyframe, author, 0.0)
            plan = interpolation.plan(self._states(after))
            full: dict[int, Label | None] = dict(changes)
            for i, box in plan.set_boxes.items():
                # A cleared frame inside a span is refilled: "no keyframe here" means "interpolate".
                if full.get(i) is None:
                    prev = after.get(i)
                    occ = prev.occluded if prev else False
                    oov = prev.out_of_view if prev else False
                    full[i] = Label(box, occ, oov, Origin.INTERPOLATED, False)
            for i in plan.clear:
                if i not in full:
                    full[i] = None
            rev = self.source.write(full, description, author)
            self.refresh()
            return rev

    def _check(self, frame: int) -> None:
        if not 0 <= frame < self.n_frames:
            raise ValueError(f"frame {frame} outside 0..{self.n_frames - 1}")

    def set_box(self, frame: int, box: BoxXYWH, author: str, *, origin: Origin = Origin.DRAWN) -> int:
        """A drawn (or edited) box: becomes a keyframe, keeps the frame's flags."""
        self._check(frame)
        box = BoxXYWH(*map(float, box)).validate(f"box on frame {frame}")
        cur = self.get(frame)
        occ = cur.occluded if cur and cur.box is not None else False
        lab = Label(box, occ, False, origin, True)
        return self._commit({frame: lab}, f"box on frame {frame}", author)

    def set_absent(self, frame: int, author: str, *, out_of_view: bool = False) -> int:
        self._check(frame)
        lab = Label(None, False, out_of_view, Origin.DRAWN, True)
        what = "out of view" if out_of_view else "absent"
        return self._commit({frame: lab}, f"frame {frame} {what}", author)

    def set_occluded(self, frame: int, occluded: bool, author: str) -> int:
        """Flag a boxed frame occluded (or not); touching an interpolated box makes it a keyframe."""
        self._check(frame)
        cur = self.get(frame)
        if cur is None or cur.box is None:
            raise ValueError(f"frame {frame} has no box to flag occluded; draw one first")
        lab = replace(cur.label, occluded=occluded, keyframe=True, origin=_touched(cur.origin))
        return self._commit({frame: lab}, f"frame {frame} {'occluded' if occluded else 'not occluded'}", author)

    def make_keyframe(self, frame: int, author: str) -> int:
        cur = self.get(frame)
        if cur is None:
            raise ValueError(f"frame {frame} is unlabelled; nothing to keep")
        lab = replace(cur.label, keyframe=True, origin=_touched(cur.origin))
        return self._commit({frame: lab}, f"keyframe {frame}", author)

    def delete(self, frame: int, author: str) -> int:
        self._check(frame)
        if self.get(frame) is None:
            raise ValueError(f"frame {frame} has no annotation to delete")
        return self._commit({frame: None}, f"delete frame {frame}", author)

    def accept(self, proposals: tuple[Proposal, ...], tracker: str, author: str) -> int:
        """Accepted tracker proposals, as keyframes with origin ``proposed-accepted``; one edit."""
        if not proposals:
            raise ValueError("no proposals to accept")
        changes: dict[int, Label | None] = {}
        for p in proposals:
            self._check(p.index)
            changes[p.index] = Label(p.box, False, False, Origin.PROPOSED_ACCEPTED, True)
        lo, hi = min(changes), max(changes)
        return self._commit(changes, f"accept {tracker} frames {lo}-{hi}", author)

    def undo(self, author: str) -> bool:
        with self._lock:
            ok = self.source.undo(author)
            self.refresh()
            return ok

    def redo(self, author: str) -> bool:
        with self._lock:
            ok = self.source.redo(author)
            self.refresh()
            return ok

    def undo_state(self) -> UndoState:
        return self.source.undo_state()


def _touched(origin: Origin) -> Origin:
    """An interpolated box the annotator touches becomes their own (drawn) keyframe."""
    return Origin.DRAWN if origin is Origin.INTERPOLATED else origin
