"""Session store: sessions, GT edits with undo/redo and history, revisions, parameter sets, runs."""

from __future__ import annotations

import dataclasses
import enum
import json
import random
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from sessions.errors import DatasetError, StoreError
from sessions.frames import ABSENT, UNLABELLED, GTState
from sessions.store import (
    EditKind,
    Label,
    Origin,
    RunStatus,
    SequenceStatus,
    Store,
    default_home,
    record_to_json,
    software_version,
)
from tests.fixtures_readers import otb_copy
from tracker.types import BoxXYWH, FrameRecord


@pytest.fixture()
def seq_dir(tmp_path: Path) -> Path:
    return otb_copy(tmp_path / "data", "Couple", n_images=20)


@pytest.fixture()
def store(tmp_path: Path, seq_dir: Path):
    with Store(tmp_path / "home") as s:
        s.create_session("s1", seq_dir)
        yield s


def test_default_home_follows_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("CTRACK_HOME", str(tmp_path / "h"))
    assert default_home() == tmp_path / "h"
    monkeypatch.delenv("CTRACK_HOME")
    assert default_home() == Path("ctrack-data")


@pytest.mark.slow
def test_create_and_get_session(store: Store, seq_dir: Path) -> None:
    info = store.get_session("s1")
    assert info.sequence_path == str(seq_dir.resolve())
    assert info.sequence_format == "otb"
    assert info.frame_count == 20
    assert (info.fingerprint.width, info.fingerprint.height) == (320, 240)
    assert [i for i, _ in info.fingerprint.frame_hashes] == [0, 10, 19]
    assert store.annotations("s1") == []  # no GT unless asked for
    assert store.revision("s1") == 0


def test_create_with_dataset_gt_is_one_undoable_edit(tmp_path: Path, seq_dir: Path) -> None:
    with Store(tmp_path / "h") as s:
        s.create_session("g", seq_dir, import_gt=True, author="me")
        first = (seq_dir / "groundtruth_rect.txt").read_text().splitlines()[0].split()
        a = s.get_annotation("g", 0)
        assert a is not None and a.origin is Origin.IMPORTED and a.author == "me"
        assert tuple(a.box) == (float(first[0]) - 1, float(first[1]) - 1, float(first[2]), float(first[3]))
        assert len(s.annotations("g")) == 20 and s.revision("g") == 1
        s.undo("g")
        assert s.annotations("g") == []


@pytest.mark.parametrize("bad", ["", "has space", "../up", "-lead", "x" * 65, "a/b"])
def test_bad_session_names_are_refused(store: Store, seq_dir: Path, bad: str) -> None:
    with pytest.raises(ValueError, match="session name"):
        store.create_session(bad, seq_dir)


def test_duplicate_and_unknown_sessions(store: Store, seq_dir: Path) -> None:
    with pytest.raises(StoreError, match="already exists"):
        store.create_session("s1", seq_dir)
    with pytest.raises(StoreError, match=r"no session named 'nope' \(known: s1\)"):
        store.get_annotation("nope", 0)


def test_unreadable_sequence_creates_nothing(store: Store, tmp_path: Path) -> None:
    with pytest.raises(DatasetError):
        store.create_session("bad", tmp_path / "does-not-exist")
    assert [s.name for s in store.list_sessions()] == ["s1"]


def test_set_box_absent_clear_and_flags(store: Store) -> None:
    t0 = time.time()
    e = store.set_box("s1", 3, (1, 2, 30, 40), author="ann")
    assert e is not None and e.kind is EditKind.EDIT and e.revision == 1 and e.frames == (3,)
    a = store.get_annotation("s1", 3)
    assert a is not None and a.box == BoxXYWH(1.0, 2.0, 30.0, 40.0) and a.author == "ann"
    # When: the commit's own time, stored with the label and with its history entry.
    assert t0 <= a.updated_at <= time.time() and a.updated_at == e.created_at
    assert a.origin is Origin.DRAWN and a.keyframe and not a.occluded
    store.set_flags("s1", 3, occluded=True)
    # A new box keeps the frame's flags unless told otherwise.
    store.set_box("s1", 3, (2, 2, 30, 40), origin=Origin.INTERPOLATED)
    a = store.get_annotation("s1", 3)
    assert a is not None and a.occluded and not a.keyframe and a.origin is Origin.INTERPOLATED
    store.set_absent("s1", 3, out_of_view=True)
    a = store.get_annotation("s1", 3)
    assert a is not None and a.absent and a.out_of_view and a.occluded and a.gt == ABSENT
    store.clear("s1", 3)
    assert store.get_annotation("s1", 3) is None
    assert store.revision("s1") == 5


def test_unchanged_edit_is_not_recorded(store: Store) -> None:
    store.set_box("s1", 0, (1, 1, 5, 5))
    assert store.set_box("s1", 0, (1, 1, 5, 5)) is None
    assert store.revision("s1") == 1 and len(store.history("s1")) == 1


@pytest.mark.parametrize(
    "edit, error, match",
    [
        pytest.param(lambda s: s.set_box("s1", 20, (1, 1, 5, 5)), ValueError, "frame 20 out of range 0..19",
                     id="frame-out-of-range"),
        pytest.param(lambda s: s.set_box("s1", 1, (1, 1, 0, 5)), ValueError, "positive width", id="zero-width"),
        pytest.param(lambda s: s.set_flags("s1", 5, occluded=True), StoreError, "frame 5: not annotated",
                     id="flags-on-unlabelled"),
        # A batch with one bad frame is refused as a whole.
        pytest.param(lambda s: s.apply_batch("s1", {1: Label(BoxXYWH(1, 1, 2, 2)), -1: None}), ValueError,
                     "frame -1", id="batch-with-a-bad-frame"),
    ],
)
def test_bad_edits_change_nothing(store: Store, edit: Callable[[Store], object], error: type[Exception],
                                  match: str) -> None:
    store.set_box("s1", 0, (1, 1, 5, 5))
    with pytest.raises(error, match=match):
        edit(store)
    assert store.revision("s1") == 1
    assert [a.frame for a in store.annotations("s1")] == [0]


def test_batch_is_one_undo_step(store: Store) -> None:
    store.set_box("s1", 9, (5, 5, 5, 5))
    proposals = {f: Label(BoxXYWH(f, 0, 10, 10), origin=Origin.PROPOSED_ACCEPTED) for f in range(10, 20)}
    e = store.apply_batch("s1", proposals, author="tab2", description="accept proposals 10..19")
    assert e is not None and e.n_frames == 10 and e.description == "accept proposals 10..19"
    assert len(store.annotations("s1")) == 11
    u = store.undo("s1")
    assert u is not None and u.kind is EditKind.UNDO and u.target == e.id and u.n_frames == 10
    assert [a.frame for a in store.annotations("s1")] == [9]
    r = store.redo("s1")
    assert r is not None and r.target == e.id
    assert {a.frame: a.box for a in store.annotations("s1")} == {9: BoxXYWH(5, 5, 5, 5)} | {
        f: lab.box for f, lab in proposals.items()}


def test_undo_redo_semantics_and_restart(tmp_path: Path, seq_dir: Path) -> None:
    home = tmp_path / "h"
    with Store(home) as s:
        s.create_session("u", seq_dir)
        e1 = s.set_box("u", 1, (1, 1, 4, 4), author="a")
        e2 = s.set_box("u", 1, (2, 2, 4, 4), author="b")
        e3 = s.set_box("u", 2, (3, 3, 4, 4), author="c")
        assert e1 and e2 and e3
        assert s.undo("u").target == e3.id
    # Undo/redo state survives closing the store (a restart).
    with Store(home) as s:
        assert s.undo_state("u").undo.id == e2.id and s.undo_state("u").redo.id == e3.id
        assert s.undo("u").target == e2.id
        a = s.get_annotation("u", 1)
        # Undo restores the before-state exactly, provenance included.
        assert a is not None and a.box == BoxXYWH(1, 1, 4, 4) and a.author == "a"
        assert s.redo("u").target == e2.id  # redo order: most recently undone first
        assert s.redo("u").target == e3.id
        assert s.redo("u") is None
        s.undo("u")
        s.undo("u")
        e4 = s.set_box("u", 5, (1, 1, 1, 1))  # a new edit empties the redo stack
        assert s.redo("u") is None and not s.undo_state("u").can_redo
        assert s.undo("u").target == e4.id
        assert s.undo("u").target == e1.id
        assert s.undo("u") is None
        assert s.annotations("u") == []
        hist = s.history("u", limit=None)
        # Append-only: 4 edits, 3+1+2 undos and 2 redos are all still there, newest first.
        assert [h.kind for h in hist].count(EditKind.EDIT) == 4
        assert [h.revision for h in hist] == list(range(len(hist), 0, -1))


def test_changes_since_and_revision_seen_by_a_second_store(store: Store, tmp_path: Path) -> None:
    with Store(tmp_path / "home") as other:
        rev0 = other.revision("s1")
        store.set_box("s1", 4, (1, 2, 3, 4), author="tab1")
        store.apply_batch("s1", {5: Label(None), 6: Label(BoxXYWH(1, 1, 1, 1))})
        assert other.revision("s1") == rev0 + 2
        changes = other.changes_since("s1", rev0)
        assert [c.revision for c in changes] == [rev0 + 1, rev0 + 2]
        assert changes[0].changes[0].after.box == BoxXYWH(1, 2, 3, 4)
        assert changes[1].frames == (5, 6)
        assert other.changes_since("s1", rev0 + 2) == []


@pytest.mark.slow
def test_history_replay_and_at_revision(store: Store) -> None:
    """Random edits, undos and redos: replaying the history reproduces the current GT, and the GT at
    every past revision equals the snapshot taken then."""
    rng = random.Random(7)
    snapshots = {0: []}
    for _ in range(120):
        op = rng.random()
        f = rng.randrange(20)
        if op < 0.4:
            store.set_box("s1", f, (rng.uniform(0, 100), rng.uniform(0, 100), rng.uniform(1, 50), rng.uniform(1, 50)))
        elif op < 0.5:
            store.set_absent("s1", f, occluded=rng.random() < 0.5)
        elif op < 0.6:
            store.clear("s1", f)
        elif op < 0.7:
            lo = rng.randrange(15)
            store.apply_batch("s1", {g: Label(BoxXYWH(g, g, 5, 5), origin=Origin.INTERPOLATED) for g in range(lo, lo + 5)})
        elif op < 0.85:
            store.undo("s1")
        else:
            store.redo("s1")
        snapshots[store.revision("s1")] = store.annotations("s1")
    replay: dict[int, object] = {}
    for edit in store.changes_since("s1", 0):
        for ch in edit.changes:
            if ch.after is None:
                replay.pop(ch.frame, None)
            else:
                replay[ch.frame] = ch.after
    assert [replay[f] for f in sorted(replay)] == store.annotations("s1")
    for rev, snap in snapshots.items():
        assert store.annotations("s1", at_revision=rev) == snap


@pytest.mark.slow
def test_threads_editing_one_store(store: Store) -> None:
    errors: list[BaseException] = []
    acked: list[int] = []

    def work(t: int) -> None:
        try:
            for k in range(25):
                e = store.set_box("s1", (t * 25 + k) % 20, (t, k, 5 + k, 5 + t))
                acked.append(e.id)
                store.get_annotation("s1", k % 20)
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(6)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert errors == []
    hist = store.history("s1", limit=None, with_changes=False)
    # Every (thread, k) box is distinct, so no edit is skipped as unchanged and none may be lost.
    assert sorted(acked) == sorted(e.id for e in hist) and len(acked) == 6 * 25
    assert store.revision("s1") == 6 * 25 and [e.revision for e in hist] == list(range(150, 0, -1))


def test_ground_truth_list_for_evaluation(store: Store) -> None:
    store.set_box("s1", 0, (1, 1, 5, 5))
    store.set_absent("s1", 1)
    gt = store.ground_truth("s1")
    assert len(gt) == 20 and gt[0].state is GTState.BOX and gt[1] == ABSENT and gt[2] == UNLABELLED


# ---- parameter sets and runs ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _P:
    rate: float = 0.85
    n: int = 3


def test_param_sets_are_versioned(store: Store) -> None:
    v1 = store.save_params("s1", "fast", "ct", _P())
    v2 = store.save_params("s1", "fast", "ct", {"rate": 0.5, "n": 4}, note="tuned")
    store.save_params("s1", "slow", "ct-kalman", {"rate": 0.9})
    assert (v1.version, v2.version) == (1, 2)
    assert v1.params == {"rate": 0.85, "n": 3}
    assert store.get_params("s1", "fast") == v2
    assert store.get_params("s1", "fast", version=1) == v1
    assert [(p.name, p.version) for p in store.list_params("s1")] == [("fast", 1), ("fast", 2), ("slow", 1)]
    assert [(p.name, p.version) for p in store.list_params("s1", latest_only=True)] == [("fast", 2), ("slow", 1)]
    with pytest.raises(StoreError, match="no parameter set 'fast' version 9"):
        store.get_params("s1", "fast", version=9)
    with pytest.raises(ValueError, match="not JSON-serialisable"):
        store.save_params("s1", "bad", "ct", {"x": float("nan")})


class _Mode(enum.Enum):
    TRACK = "track"


@dataclasses.dataclass(frozen=True)
class _Detail:
    mode: _Mode
    x_prior: np.ndarray
    score: np.float32
    window: tuple[int, int]


def test_software_version_names_the_commit_of_a_checkout() -> None:
    import importlib.metadata
    import re
    import subprocess

    from tests.conftest import REPO

    v = software_version()
    m = re.fullmatch(re.escape(importlib.metadata.version("ctrack")) + r"\+g([0-9a-f]{12})(\.dirty)?", v)
    assert m is not None, v
    # A real commit of this checkout (HEAD may have moved on since this process pinned it).
    assert subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", f"{m.group(1)}^{{commit}}"]).returncode == 0


def test_record_to_json_handles_numpy_enums_tuples() -> None:
    d = _Detail(_Mode.TRACK, np.array([1.5, 2.0], np.float32), np.float32(0.25), (3, 4))
    assert json.loads(record_to_json(d)) == {"mode": "track", "x_prior": [1.5, 2.0], "score": 0.25, "window": [3, 4]}
    assert record_to_json(None) is None
    with pytest.raises(TypeError, match="object"):
        record_to_json(object())


def test_run_lifecycle_and_metrics_against_gt_as_it_was(store: Store) -> None:
    for f in range(20):
        store.set_box("s1", f, (10 + f, 10, 20, 20))
    ps = store.save_params("s1", "p", "ct", {"rate": 0.8})
    run = store.start_run("s1", "ct", ps.params, start_frame=0, init_box=(10, 10, 20, 20), seed=3, param_set=ps)
    assert run.status is RunStatus.RUNNING and run.param_set_id == ps.id
    # What the run is reproducible from, as stored (read back, not the object start_run built).
    stored = store.get_run(run.id)
    assert (stored.tracker, stored.params, stored.seed, stored.start_frame, stored.init_box) == (
        "ct", {"rate": 0.8}, 3, 0, BoxXYWH(10, 10, 20, 20))
    assert stored.software_version == software_version() and stored.gt_revision is None and stored.metrics is None
    # Frames 0..9 on the GT, 10..19 far away: SR 50 %.
    recs = [FrameRecord(f, BoxXYWH(10 + f, 10, 20, 20) if f < 10 else BoxXYWH(200, 200, 20, 20), 0.9, 1.5,
                        _Detail(_Mode.TRACK, np.zeros(2), np.float32(f), (f, f))) for f in range(20)]
    assert store.append_frames(run.id, recs[:10]) == 10
    assert store.append_frames(run.id, recs[10:]) == 10
    with pytest.raises(StoreError, match=r"frame\(s\) \[3\] already stored"):
        store.append_frames(run.id, recs[3:4])
    done = store.finish_run(run.id)
    assert done.status is RunStatus.FINISHED and done.n_frames == 20
    assert done.metrics["sr"] == pytest.approx(50.0) and done.metrics["n_scored"] == 20
    gt_rev = done.gt_revision
    assert gt_rev == store.revision("s1")
    # Editing the GT afterwards changes neither the stored metrics nor the GT they refer to.
    store.set_box("s1", 15, (200, 200, 20, 20))
    again = store.get_run(run.id)
    assert again.metrics == done.metrics
    assert store.annotations("s1", at_revision=gt_rev)[15].box == BoxXYWH(25, 10, 20, 20)
    frames = store.run_frames(run.id, start=5, stop=7)
    assert [f.frame for f in frames] == [5, 6] and frames[0].detail["score"] == 5.0 and frames[0].time_ms == 1.5
    with pytest.raises(StoreError, match="is finished"):
        store.append_frames(run.id, recs[:1])
    with pytest.raises(StoreError, match="already finished"):
        store.finish_run(run.id, RunStatus.CANCELLED)
    assert [r.id for r in store.list_runs("s1")] == [run.id]


def test_run_refers_to_the_parameter_set_it_ran_with(store: Store) -> None:
    v1 = store.save_params("s1", "p", "ct", _P())
    v2 = store.save_params("s1", "p", "ct", {"rate": 0.5, "n": 3})
    other = store.save_params("s1", "q", "ct-kalman", {"rate": 0.5, "n": 3})

    def run(tracker: str, params: object, **kw: object) -> int | None:
        return store.start_run("s1", tracker, params, start_frame=0, init_box=(1, 1, 5, 5), **kw).param_set_id

    # Without param_set: the saved set with the same tracker and the same full parameters.
    assert run("ct", _P()) == v1.id
    assert run("ct", {"n": 3, "rate": 0.5}) == v2.id
    assert run("ct-kalman", {"rate": 0.5, "n": 3}) == other.id
    # A newer version with the same parameters is the one referred to.
    v3 = store.save_params("s1", "p", "ct", _P())
    assert run("ct", _P()) == v3.id
    # Unsaved parameters: no set (the full parameters are still stored with the run).
    assert run("ct", {"rate": 0.7, "n": 3}) is None
    assert run("ct", {"rate": 0.5}) is None
    # An explicit set must be the parameters that ran.
    with pytest.raises(ValueError, match="parameter set 'p' version 1 holds other parameters than the run's"):
        run("ct", {"rate": 0.5, "n": 3}, param_set=v1)
    with pytest.raises(ValueError, match="parameter set 'q' version 1 is for tracker 'ct-kalman'"):
        run("ct", {"rate": 0.5, "n": 3}, param_set=other.id)
    with pytest.raises(StoreError, match="no parameter set with id 999"):
        run("ct", _P(), param_set=999)
    assert len(store.list_runs("s1")) == 6


def test_run_with_absent_frames_and_cancel(store: Store) -> None:
    store.set_absent("s1", 1)
    run = store.start_run("s1", "ct", {}, start_frame=0, init_box=(1, 1, 5, 5))
    store.append_frames(run.id, [FrameRecord(0, None, None, 1.0), FrameRecord(1, None, float("nan"), 1.0)])
    out = store.finish_run(run.id, RunStatus.CANCELLED, error="user stopped")
    assert out.status is RunStatus.CANCELLED and out.error == "user stopped"
    # Frame 0 unlabelled (not scored), frame 1 absent and reported absent: one success.
    assert out.metrics["n_scored"] == 1 and out.metrics["sr"] == 100.0
    assert [f.box for f in store.run_frames(run.id)] == [None, None]
    assert store.run_frames(run.id)[1].score is None
    with pytest.raises(ValueError, match="start frame 20 out of range"):
        store.start_run("s1", "ct", {}, start_frame=20, init_box=(1, 1, 5, 5))


# ---- sequences: vanished, changed, damaged session rows ---------------------------------------


def test_vanished_and_changed_sequences_are_reported_per_session(tmp_path: Path) -> None:
    a = otb_copy(tmp_path / "a", "Couple", n_images=12)
    b = otb_copy(tmp_path / "b", "Crossing", n_images=12)
    with Store(tmp_path / "h") as s:
        s.create_session("a", a)
        s.create_session("b", b)
        s.set_box("a", 0, (1, 1, 5, 5))
        assert s.verify_sequence("a").ok
        for p in (a / "img").iterdir():
            p.unlink()
        (a / "img").rmdir()
        (a / "groundtruth_rect.txt").unlink()
        a.rmdir()
        # Frame 6 (the middle hashed frame) of b replaced by another picture.
        img6 = sorted((b / "img").iterdir())[6]
        img6.unlink()
        img6.symlink_to(sorted((b / "img").iterdir())[0].resolve())
        rows = {r.name: r for r in s.list_sessions()}
        assert rows["a"].status is SequenceStatus.MISSING and "missing" in rows["a"].problem
        assert rows["b"].status is SequenceStatus.UNCHECKED
        rep_a = s.verify_sequence("a")
        assert rep_a.status is SequenceStatus.MISSING and str(a) in rep_a.problems[0]
        rep_b = s.verify_sequence("b")
        assert rep_b.status is SequenceStatus.CHANGED and rep_b.problems == ("frame 6 pixels differ",)
        # The GT of the session whose folder vanished is intact and still editable.
        assert s.get_annotation("a", 0).box == BoxXYWH(1, 1, 5, 5)
        s.set_box("a", 1, (2, 2, 5, 5))
        with pytest.raises(DatasetError):
            s.open_sequence("a")


@pytest.mark.slow
def test_shortened_sequence_is_refused_when_opened(tmp_path: Path) -> None:
    d = otb_copy(tmp_path / "a", "Couple", n_images=12)
    with Store(tmp_path / "h") as s:
        s.create_session("a", d)
        sorted((d / "img").iterdir())[-1].unlink()
        lines = (d / "groundtruth_rect.txt").read_text().splitlines()[:11]
        (d / "groundtruth_rect.txt").write_text("".join(x + "\n" for x in lines))
        assert "frame count was 12, now 11" in s.verify_sequence("a").problems
        with pytest.raises(StoreError, match="now has 11 frames, the session was made with 12"):
            s.open_sequence("a")


def test_resized_sequence_is_refused_when_opened(tmp_path: Path) -> None:
    d = otb_copy(tmp_path / "a", "Couple", n_images=12)  # 320x240
    with Store(tmp_path / "h") as s:
        s.create_session("a", d)
        wider = sorted((otb_copy(tmp_path / "b", "Crossing", n_images=12) / "img").iterdir())  # 360x240
        for mine, other in zip(sorted((d / "img").iterdir()), wider, strict=True):
            mine.unlink()
            mine.symlink_to(other.resolve())
        assert "image size was 320x240, now 360x240" in s.verify_sequence("a").problems
        with pytest.raises(StoreError, match="frames are now 360x240, the session was made on 320x240"):
            s.open_sequence("a")


def test_damaged_session_row_does_not_hide_the_others(tmp_path: Path, seq_dir: Path) -> None:
    import sqlite3

    home = tmp_path / "h"
    with Store(home) as s:
        s.create_session("good", seq_dir)
        s.create_session("bad", seq_dir)
    conn = sqlite3.connect(home / "ctrack.db")
    conn.execute("UPDATE sessions SET fingerprint_json = '{broken' WHERE name = 'bad'")
    conn.commit()
    conn.close()
    with Store(home) as s:
        rows = {r.name: r for r in s.list_sessions()}
        assert rows["bad"].status is SequenceStatus.UNREADABLE and "'bad'" in rows["bad"].problem
        assert rows["good"].status is SequenceStatus.UNCHECKED
        with pytest.raises(StoreError, match="session 'bad': stored sequence record is damaged"):
            s.get_session("bad")
        s.set_box("good", 0, (1, 1, 2, 2))


def test_imported_copy_lives_under_home(tmp_path: Path, seq_dir: Path) -> None:
    import shutil

    archive = shutil.make_archive(str(tmp_path / "upload"), "zip", root_dir=seq_dir.parent, base_dir=seq_dir.name)
    with Store(tmp_path / "h") as s:
        info = s.import_sequence("up", archive, import_gt=True)
        assert info.sequence_kind.value == "imported"
        assert Path(info.sequence_path).is_relative_to((tmp_path / "h" / "imports").resolve()) or \
            Path(info.sequence_path).is_relative_to(tmp_path / "h" / "imports")
        assert info.frame_count == 20 and len(s.annotations("up")) == 20
        shutil.rmtree(seq_dir)  # the copy does not depend on the original
        assert s.verify_sequence("up").ok
        s.delete_session("up")
        assert not any((tmp_path / "h" / "imports").iterdir())
        with pytest.raises(DatasetError, match="not a readable archive"):
            (tmp_path / "junk.zip").write_bytes(b"no zip")
            s.import_sequence("junk", tmp_path / "junk.zip")
        assert [x.name for x in s.list_sessions()] == []


@pytest.mark.slow
def test_runs_orphaned_by_a_dead_process_are_failed(store: Store, tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from tests.conftest import REPO

    store.set_box("s1", 0, (1, 1, 5, 5))
    code = (
        "import sys\n"
        "from sessions.store import Store\n"
        "from tracker.types import FrameRecord, BoxXYWH\n"
        "s = Store(sys.argv[1])\n"
        "r = s.start_run('s1', 'ct', {}, start_frame=0, init_box=(1, 1, 5, 5))\n"
        "s.append_frames(r.id, [FrameRecord(0, BoxXYWH(1, 1, 5, 5), 1.0, 1.0)])\n"
        "print(r.id, flush=True)\n"
        "import os; os._exit(0)\n"  # gone without finish_run, like a killed server
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "home")], capture_output=True, env=env,
                         check=True, timeout=60)
    dead_id = int(out.stdout)
    mine = store.start_run("s1", "ct", {}, start_frame=0, init_box=(1, 1, 5, 5))
    assert mine.owner.endswith(f":{os.getpid()}")
    (failed,) = store.fail_orphaned_runs()
    assert failed.id == dead_id and failed.status is RunStatus.FAILED and "ended without finishing" in failed.error
    assert failed.metrics["sr"] == 100.0 and failed.n_frames == 1
    assert store.get_run(mine.id).status is RunStatus.RUNNING
    assert store.fail_orphaned_runs() == []


def test_connections_of_finished_threads_are_closed(store: Store) -> None:
    for _ in range(10):
        t = threading.Thread(target=store.revision, args=("s1",))
        t.start()
        t.join()
    store.revision("s1")
    # The main thread's connection plus at most the last worker's (closed lazily on the next open).
    assert store._db.open_connections() <= 2


def test_numpy_frame_numbers_are_accepted_and_junk_is_not(store: Store) -> None:
    store.set_box("s1", np.int64(4), (1, 1, 5, 5))
    assert store.get_annotation("s1", np.int32(4)).frame == 4
    store.apply_batch("s1", {np.int64(5): Label(None)})
    assert store.get_annotation("s1", 5).absent
    for junk in (True, 1.5, "3"):
        with pytest.raises(ValueError, match="is not a frame number"):
            store.set_box("s1", junk, (1, 1, 5, 5))  # type: ignore[arg-type]


def test_snapshot_pairs_revision_and_annotations(store: Store) -> None:
    store.set_box("s1", 2, (1, 1, 5, 5))
    rev, anns = store.snapshot("s1")
    assert rev == store.revision("s1") == 1 and anns == store.annotations("s1")
    # The pair equals the GT rebuilt at that revision, even after later edits.
    store.set_box("s1", 3, (1, 1, 5, 5))
    assert store.annotations("s1", at_revision=rev) == anns


def test_backup_is_a_complete_openable_copy(store: Store, tmp_path: Path) -> None:
    store.set_box("s1", 1, (1, 2, 3, 4))
    store.save_params("s1", "p", "ct", {"a": 1})
    dest = store.backup(tmp_path / "bk" / "ctrack.db")
    store.set_box("s1", 2, (1, 2, 3, 4))  # after the backup: not in it
    with Store(dest.parent) as copy:
        assert copy.integrity_check() == ["ok"]
        assert [a.frame for a in copy.annotations("s1")] == [1]
        assert copy.get_params("s1", "p").params == {"a": 1}
    assert [p.name for p in dest.parent.iterdir() if p.name.endswith(".tmp")] == []
