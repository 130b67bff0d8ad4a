"""The web tool's use of the store: revisions of its own edits, orphaned runs at start-up, the undo label."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from app.web.panels import undo_text
from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import RunStatus, Store
from tests.conftest import REPO
from tracker.types import BoxXYWH

N = 8


@pytest.fixture()
def seq_dir(tmp_path):
    img = np.zeros((48, 64, 3), np.uint8)
    depth = np.full((48, 64), 2.0, np.float32)
    frames = (Frame(i, img, depth, i / 30.0, GroundTruth.box(10 + i, 10, 12, 12)) for i in range(N))
    return write_sequence(tmp_path / "tiny", "tiny", 30.0, frames, colour_ext=".png")


@pytest.fixture()
def store(tmp_path, seq_dir):
    s = Store(tmp_path / "home")
    s.create_session("t", seq_dir)
    yield s
    s.close()


def test_edit_returns_the_revision_of_its_own_edit_when_another_writer_follows(store, tmp_path, monkeypatch):
    other = Store(tmp_path / "home")  # another process on the same data directory
    real = store.annotate

    def annotate_then_someone_else_writes(*args, **kwargs):
        edit = real(*args, **kwargs)
        other.set_box("t", 5, (1, 1, 4, 4), author="other")  # lands between our edit and any re-read
        return edit

    monkeypatch.setattr(store, "annotate", annotate_then_someone_else_writes)
    rev = store.annotator("t").set_box(2, BoxXYWH(3, 5, 10, 10), "tab-1")
    (mine,) = [e for e in store.history("t") if e.description == "box on frame 2"]
    assert rev == mine.revision
    assert store.revision("t") == rev + 1  # the other writer's edit came after ours
    other.close()


def test_edit_without_change_reports_the_current_revision(store):
    gt = store.annotator("t")
    rev = gt.set_box(1, BoxXYWH(2, 5, 10, 10), "tab-1")
    assert gt.set_box(1, BoxXYWH(2, 5, 10, 10), "tab-1") == rev  # no edit, no new revision
    assert store.revision("t") == rev


def test_refresh_pairs_revision_and_annotations(store):
    store.set_box("t", 0, (1, 5, 10, 10), author="tab-1")
    rev, ann = store.snapshot("t")
    assert rev == store.revision("t") and [a.frame for a in ann] == [0] and ann[0].box.x == 1.0
    gt = store.annotator("t")
    assert gt.revision == rev and gt.get(0).box.x == 1.0


def test_undo_label_names_the_edit_and_its_author(store):
    gt = store.annotator("t")
    assert undo_text(gt.undo_state()) == "Nothing to undo"
    gt.set_box(3, BoxXYWH(4, 4, 10, 10), "tab-7")
    assert undo_text(gt.undo_state()) == "Undo: box on frame 3 by tab-7"
    gt.undo("tab-2")
    text = undo_text(gt.undo_state())
    assert text.startswith("Nothing to undo") and "Redo: box on frame 3 by tab-7" in text


def test_undo_label_names_another_browsers_edit_as_a_browsers_and_a_cookieless_tabs_as_a_tabs(store):
    from app.web.annotate_panel import OtherAuthors

    gt = store.annotator("t")
    me = "browser-mine"
    gt.set_box(2, BoxXYWH(4, 4, 10, 10), me)
    gt.set_box(3, BoxXYWH(4, 4, 10, 10), "browser-theirs")  # another browser's, open or closed
    others = OtherAuthors(me, set())
    text = undo_text(gt.undo_state(), gt.next_undo(me, others=others), me, others)
    assert "Undo: box on frame 2 by browser-mine" in text
    assert "Last edit: box on frame 3 by browser-theirs (another browser's)" in text
    gt.set_box(4, BoxXYWH(4, 4, 10, 10), "tab-9")  # an open tab without a browser id
    others = OtherAuthors(me, {"tab-9"})
    text = undo_text(gt.undo_state(), gt.next_undo(me, others=others), me, others)
    assert "Last edit: box on frame 4 by tab-9 (another tab's)" in text


def test_first_box_frame_follows_edits(store):
    gt = store.annotator("t")
    assert gt.first_box_frame() is None
    gt.set_box(4, BoxXYWH(4, 4, 10, 10), "tab-1")
    assert gt.first_box_frame() == 4
    gt.set_box(1, BoxXYWH(4, 4, 10, 10), "tab-1")
    assert gt.first_box_frame() == 1
    gt.delete(1, "tab-1")
    assert gt.first_box_frame() == 4


@pytest.mark.slow
def test_server_start_marks_runs_of_a_dead_process_failed(store, tmp_path):
    from app.server import Server
    from app.web.context import ServeConfig

    home = tmp_path / "home"
    # A process that starts a run and exits without finishing it, like a killed server.
    code = ("import os, sys; from sessions.store import Store; "
            "print(Store(sys.argv[1]).start_run('t', 'ct', {}, start_frame=0, init_box=(1, 1, 5, 5)).id, flush=True); "
            "os._exit(0)")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", code, str(home)], capture_output=True, env=env, check=True, timeout=60)
    run_id = int(out.stdout)
    assert store.get_run(run_id).status is RunStatus.RUNNING
    server = Server(ServeConfig(home=home, port=0, session="t"))
    try:
        assert [r.id for r in server.orphaned_runs] == [run_id]
        info = store.get_run(run_id)
        assert info.status is RunStatus.FAILED and "ended without finishing" in info.error
    finally:
        server.stop()


def test_propagate_defaults_to_the_rgbd_tracker_on_depth_and_never_to_one_needing_missing_depth():
    from app.web.panels import default_propagator

    names = ["ct", "ct-kalman", "mil", "vrv", "rgbd"]
    assert default_propagator(names, has_depth=True) == "rgbd"
    assert default_propagator(names, has_depth=False) == "ct"
    assert default_propagator(["vrv", "mil"], has_depth=False) == "mil"  # vrv needs depth


def test_the_propagate_summary_counts_absent_proposals_and_names_the_current_one():
    from app.web import propagation as prop
    from app.web.panels import proposals_text
    from tracker.types import BoxXYWH

    box = BoxXYWH(1, 2, 10, 10)
    res = prop.Propagation("rgbd", 10, 1, (prop.Proposal(11, box, 1.0), prop.Proposal(12, None, None),
                                           prop.Proposal(13, None, None), prop.Proposal(14, box, 1.0)), False)
    assert proposals_text(None, 0) == "No proposals."
    text = proposals_text(res, 11)
    assert "**4** proposals by `rgbd`, frames 10–14" in text and "2 of them **absent** (frames 12–13)" in text
    assert "proposed absent" not in text
    assert "Frame 12: proposed absent." in proposals_text(res, 12)
    only_boxes = prop.Propagation("ct", 10, 1, (prop.Proposal(11, box, 1.0),), False)
    assert "absent" not in proposals_text(only_boxes, 11)
