"""Keyframes and linear interpolation between them: what an annotator's edit implies for the frames around it.

Pure (no store, no UI): :class:`sessions.store.annotations.Annotations.annotate` applies
:func:`complete` inside the edit's own transaction, so the box and the interpolation it causes are
one undo step, computed from the labels as they are at that commit.

Boxes drawn, accepted from a tracker or imported are *keyframes*. Every frame strictly between two
keyframes that both hold a box gets a linearly interpolated box (x, y, w, h each linear in the frame
index); an absent keyframe ends a span, so nothing is interpolated across an absence. Interpolated
boxes are stored (the exporters then see them) but flagged, drawn dashed, and become keyframes the
moment the annotator touches them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sessions.store.types import Annotation, Label, Origin
from tracker.types import BoxXYWH


@dataclass(frozen=True)
class LabelState:
    """What interpolation needs to know about one frame's current label."""

    box: BoxXYWH | None
    keyframe: bool
    interpolated: bool
    absent: bool = False


@dataclass(frozen=True)
class InterpolationPlan:
    """Writes that bring the interpolated frames in line with the keyframes."""

    set_boxes: dict[int, BoxXYWH]
    clear: tuple[int, ...]

    @property
    def empty(self) -> bool:
        return not self.set_boxes and not self.clear


def interpolate_span(a: BoxXYWH, b: BoxXYWH, i0: int, i1: int) -> dict[int, BoxXYWH]:
    """Boxes for frames i0 < i < i1, linear between box ``a`` at i0 and ``b`` at i1."""
    if i1 - i0 < 2:
        return {}
    idx = np.arange(i0 + 1, i1)
    t = ((idx - i0) / (i1 - i0))[:, None]
    vals = (1.0 - t) * np.asarray(a, float)[None, :] + t * np.asarray(b, float)[None, :]
    return {int(i): BoxXYWH(*map(float, v)) for i, v in zip(idx, vals)}


def plan(labels: Sequence[LabelState], *, tol_px: float = 1e-3) -> InterpolationPlan:
    """What to write so every gap between two box keyframes holds interpolated boxes.

    Only frames that are not keyframes and are either unlabelled or already interpolated are
    written; a frame labelled by other means (e.g. absent, non-key imported) is left alone. Frames
    that are interpolated but no longer lie between two box keyframes are cleared.
    """
    keys = [i for i, lab in enumerate(labels) if lab.keyframe]
    wanted: dict[int, BoxXYWH] = {}
    for i0, i1 in zip(keys, keys[1:]):
        a, b = labels[i0].box, labels[i1].box
        if a is None or b is None:
            continue
        for i, box in interpolate_span(a, b, i0, i1).items():
            lab = labels[i]
            if lab.interpolated or (lab.box is None and not lab.absent):
                wanted[i] = box
    set_boxes = {}
    for i, box in wanted.items():
        cur = labels[i].box
        if not labels[i].interpolated or cur is None or max(abs(p - q) for p, q in zip(cur, box)) > tol_px:
            set_boxes[i] = box
    clear = tuple(i for i, lab in enumerate(labels) if lab.interpolated and i not in wanted)
    return InterpolationPlan(set_boxes, clear)


def states(annotations: Mapping[int, Annotation | Label], n_frames: int) -> list[LabelState]:
    """What :func:`plan` needs of each frame ``0..n_frames-1`` (unlabelled where ``annotations`` has none)."""
    out = []
    for i in range(n_frames):
        a = annotations.get(i)
        if a is None:
            out.append(LabelState(None, False, False))
        else:
            out.append(LabelState(a.box, a.keyframe, a.origin is Origin.INTERPOLATED, absent=a.box is None))
    return out


def complete(
    current: Mapping[int, Annotation], changes: Mapping[int, Label | None], n_frames: int
) -> dict[int, Label | None]:
    """``changes`` (None: clear the frame) plus the interpolation they imply, as one set of writes.

    ``current`` is every labelled frame before the edit. Frames in ``changes`` are written as given,
    except that a frame cleared inside a span is refilled (no keyframe there means "interpolate");
    interpolated frames that no longer lie between two box keyframes are cleared; an interpolated
    box keeps the occluded / out-of-view flags the frame had.
    """
    after: dict[int, Annotation | Label] = dict(current)
    for i, lab in changes.items():
        if lab is None:
            after.pop(i, None)
        else:
            after[i] = lab
    todo = plan(states(after, n_frames))
    full: dict[int, Label | None] = dict(changes)
    for i, box in todo.set_boxes.items():
        if full.get(i) is None:
            prev = after.get(i)
            occ = prev.occluded if prev else False
            oov = prev.out_of_view if prev else False
            full[i] = Label(box, occ, oov, Origin.INTERPOLATED, False)
    for i in todo.clear:
        if i not in full:
            full[i] = None
    return full
