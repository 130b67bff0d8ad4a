"""Undo and redo per tab (issue #19 bug 3): a tab's Ctrl+Z takes back its own edit, never another open tab's."""

from __future__ import annotations

import numpy as np
import pytest

from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store
from tracker.types import BoxXYWH

A, B = "tab-1", "tab-2"


@pytest.fixture()
def gt(tmp_path):
    img = np.full((24, 32, 3), 90, np.uint8)
    frames = (Frame(i, img, None, i / 30.0, GroundTruth.box(1, 1, 5, 5)) for i in range(20))
    seq = write_sequence(tmp_path / "seq", "seq", 30.0, frames, colour_ext=".png")
    with Store(tmp_path / "home") as store:
        store.create_session("s", seq)
        yield store.annotator("s")


def box(gt, f):
    a = gt.get(f)
    return None if a is None else a.box


def test_a_tab_undoes_its_own_edit_not_the_other_tabs_newer_one(gt):
    gt.set_box(3, BoxXYWH(1, 1, 4, 4), A)
    gt.set_absent(15, A)
    gt.set_box(7, BoxXYWH(2, 2, 4, 4), B)  # the session's newest edit is B's
    assert gt.next_undo(A, others={B}).description == "frame 15 absent"
    entry = gt.undo(A, others={B})
    assert entry is not None and entry.frames == (15,) and "frame 15 absent" in entry.description
    assert gt.get(15) is None and box(gt, 7) == BoxXYWH(2, 2, 4, 4)  # B's edit untouched
    entry = gt.undo(A, others={B})  # the next one of A's: the box on 3
    assert 3 in entry.frames and gt.get(3) is None and box(gt, 7) == BoxXYWH(2, 2, 4, 4)
    assert gt.undo(A, others={B}) is None  # nothing of A's left; B's is B's
    # Redo brings A's edits back, newest undo first.
    assert 3 in gt.redo(A, others={B}).frames and box(gt, 3) == BoxXYWH(1, 1, 4, 4)
    assert gt.redo(A, others={B}).frames == (15,) and gt.get(15).box is None
    assert gt.redo(A, others={B}) is None
    # B's undo takes back B's edit (A's undo/redo only moved the interpolation next to it).
    entry = gt.undo(B, others={A})
    assert 7 in entry.frames and gt.get(7) is None and gt.get(5) is None  # and the span it interpolated


def test_undo_refuses_when_another_tab_changed_the_frame_since(gt):
    gt.set_box(10, BoxXYWH(1, 1, 4, 4), A)
    gt.set_box(10, BoxXYWH(3, 3, 4, 4), B)
    with pytest.raises(ValueError, match=r"cannot undo 'box on frame 10': frame 10 was changed since by tab-2"):
        gt.undo(A, others={B})
    assert box(gt, 10) == BoxXYWH(3, 3, 4, 4)


def test_edits_of_no_open_tab_are_anyones_and_the_cli_stays_linear(gt):
    gt.set_box(4, BoxXYWH(1, 1, 4, 4), "script")  # a script, a closed tab, another process
    gt.set_box(5, BoxXYWH(1, 1, 4, 4), B)
    assert gt.undo(A, others={B}).frames == (4,)  # not B's newer one
    assert box(gt, 5) == BoxXYWH(1, 1, 4, 4)
    # No others given (the CLI): the session's newest entry, whoever made it: here A's undo.
    assert gt.undo("cli").frames == (4,) and box(gt, 4) == BoxXYWH(1, 1, 4, 4)
    assert gt.undo("cli").frames == (5,) and gt.get(5) is None


def test_hold_last_box_and_mark_a_range_are_one_edit_each(gt):
    """Issue #19, missing: hold the last box forward to frame k; mark a range absent/occluded in one action."""
    gt.set_box(2, BoxXYWH(1, 1, 4, 4), A)
    rev = gt.revision
    gt.hold_box(6, 9, A)  # frame 6 has no box: the last one before it (frame 2) is held
    assert [box(gt, f) for f in range(6, 10)] == [BoxXYWH(1, 1, 4, 4)] * 4 and gt.revision == rev + 1
    assert all(gt.get(f).keyframe for f in range(6, 10))
    gt.mark_range(12, 10, "absent", A)  # either order
    assert all(gt.get(f).box is None for f in (10, 11, 12)) and gt.revision == rev + 2
    gt.mark_range(6, 8, "occluded", A)
    assert all(gt.get(f).occluded for f in (6, 7, 8)) and not gt.get(9).occluded
    with pytest.raises(ValueError, match=r"frame 10 has no box to flag occluded \(range 9-10\)"):
        gt.mark_range(9, 10, "occluded", A)
    assert not gt.get(9).occluded  # refused as a whole
    entry = gt.undo(A, others={B})
    assert entry.frames == (6, 7, 8) and not gt.get(7).occluded  # one undo step
    with pytest.raises(ValueError, match="no box to hold"):
        gt.hold_box(0, 3, A)
