"""GT import/export: OTB, PTB, VOT (+tags), JSON; round trips, real files, garbage lines."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sessions import gtio
from sessions.errors import DatasetError
from sessions.readers import open_sequence
from sessions.store import Label, Origin, Store
from tests.conftest import OTB_DIR, PTB_ANNOTATIONS
from tests.fixtures_readers import make_ptb, make_vot, otb_copy
from tracker.types import BoxXYWH

PTB_NAMES = ("bear_front", "child_no1", "face_occ5", "new_ex_occ4", "zcup_move_1")


@pytest.fixture()
def store(tmp_path: Path):
    seq = otb_copy(tmp_path / "data", "Couple", n_images=12)
    with Store(tmp_path / "home") as s:
        s.create_session("a", seq)
        s.create_session("b", seq)
        yield s


def _fill(store: Store, name: str = "a") -> None:
    """Float and integer boxes, an absent frame, flags, several origins; frames 10, 11 unlabelled."""
    store.set_box(name, 0, (0, 0, 10, 10), author="ann")
    store.set_box(name, 1, (0.1, 2.675, 10.333333333333334, 7.5), author="bob")
    store.apply_batch(name, {f: Label(BoxXYWH(f * 1.5, 3, 12, 9), origin=Origin.INTERPOLATED) for f in range(2, 7)})
    store.set_absent(name, 7, occluded=True, out_of_view=True)
    store.set_box(name, 8, (5, 5, 20, 20), origin=Origin.PROPOSED_ACCEPTED, occluded=True)
    store.set_box(name, 9, (1e-7, 123456.789, 1e5, 0.5))


def _boxes(store: Store, name: str) -> dict[int, BoxXYWH | None]:
    return {a.frame: a.box for a in store.annotations(name)}


@pytest.mark.slow
def test_json_round_trip_keeps_every_field(store: Store, tmp_path: Path) -> None:
    _fill(store)
    rep = gtio.export_gt(store, "a", tmp_path / "gt.json", "json")
    assert rep.n_lines == 10 and rep.notes == ()
    assert (rep.n_frames, rep.unlabelled) == (12, 2) and rep.summary() == "10 of 12 frames labelled"
    edit = gtio.import_gt(store, "b", tmp_path / "gt.json")
    assert edit is not None and edit.n_frames == 10
    assert store.annotations("b") == store.annotations("a")  # author, time, origin, flags, keyframe
    # Importing the same file again changes nothing.
    assert gtio.import_gt(store, "b", tmp_path / "gt.json") is None


def test_vot_round_trip_keeps_boxes_absent_and_flags(store: Store, tmp_path: Path) -> None:
    _fill(store)
    out = tmp_path / "vot" / "groundtruth.txt"
    rep = gtio.export_gt(store, "a", out, "vot")
    assert {p.name for p in rep.files} == {"groundtruth.txt", "occlusion.tag", "out-of-frame.tag"}
    lines = out.read_text().splitlines()
    # One line per frame of the 12-frame sequence: the unlabelled frames 10 and 11 too, as NaN rows, said.
    assert lines[0] == "0,0,10,10" and lines[7] == "nan,nan,nan,nan" and len(lines) == 12
    assert lines[1] == "0.1,2.67,10.33,7.5" and lines[9] == "0,123456.79,100000,0.5"  # 2 decimals
    assert lines[10:] == ["nan,nan,nan,nan"] * 2
    assert (rep.n_lines, rep.n_frames, rep.unlabelled) == (12, 12, 2)
    assert any(n.startswith("2 of 12 frames unlabelled (first: frame 10), written as NaN rows") for n in rep.notes)
    assert "2 of 12 frames unlabelled" in rep.summary()
    assert (out.parent / "occlusion.tag").read_text().split() == ["0"] * 7 + ["1", "1", "0", "0", "0"]
    gtio.import_gt(store, "b", out)
    a, b = store.annotations("a"), {x.frame: x for x in store.annotations("b")}
    # Boxes to 1/100 px (0-based) and both flags; origin becomes "imported"; the NaN rows read back as absent.
    for x in a:
        y = b[x.frame]
        assert (x.occluded, x.out_of_view) == (y.occluded, y.out_of_view)
        assert (x.box is None) == (y.box is None)
        if x.box is not None:
            assert y.box == pytest.approx(tuple(round(v, 2) for v in x.box), abs=1e-9)
    assert b[10].box is None and b[11].box is None
    assert {x.origin for x in b.values()} == {Origin.IMPORTED}


def test_vot_export_names_leftover_tag_files(store: Store, tmp_path: Path) -> None:
    _fill(store)
    out = tmp_path / "vot" / "groundtruth.txt"
    out.parent.mkdir()
    (out.parent / "full-occlusion.tag").write_text("1\n" * 10)
    (out.parent / "camera_motion.tag").write_text("1\n" * 10)  # not a flag ctrack reads: no note
    rep = gtio.export_gt(store, "a", out, "vot")
    assert [n for n in rep.notes if ".tag" in n] == [
        "full-occlusion.tag already beside groundtruth.txt: importing it back would also read that file; "
        "export to an empty folder for a clean round trip"]
    assert (out.parent / "full-occlusion.tag").read_text() == "1\n" * 10  # left alone
    clean = gtio.export_gt(store, "a", tmp_path / "clean" / "groundtruth.txt", "vot")
    assert not [n for n in clean.notes if ".tag" in n]


def test_otb_round_trip_is_one_based(store: Store, tmp_path: Path) -> None:
    store.set_box("a", 0, (0, 0, 10, 10))
    store.set_box("a", 1, (0.1, 2.675, 10.5, 7.25))
    store.set_box("a", 2, (99, 7, 3, 4))
    out = tmp_path / "groundtruth_rect.txt"
    for f in range(3, 12):
        store.set_box("a", f, (1, 2, 3, 4))  # OTB holds only a sequence labelled to its end
    gtio.export_gt(store, "a", out, "otb")
    assert out.read_text() == "1,1,10,10\n1.1,3.67,10.5,7.25\n100,8,3,4\n" + "2,3,3,4\n" * 9  # 2 decimals
    gtio.import_gt(store, "b", out)
    for x, y in zip(store.annotations("a"), store.annotations("b"), strict=True):
        assert y.box == pytest.approx(tuple(round(v, 2) for v in x.box), abs=1e-9)
    assert store.annotations("b")[2].box == BoxXYWH(99, 7, 3, 4)


def test_otb_cannot_hold_absent_frames(store: Store, tmp_path: Path) -> None:
    store.set_box("a", 0, (0, 0, 10, 10))
    store.set_absent("a", 1)
    store.set_box("a", 2, (0, 0, 10, 10))
    with pytest.raises(ValueError, match=r"OTB cannot hold frame 1 \(absent; 10 of 12 frames have no box: "
                       r"1 absent, 9 unlabelled\)"):
        gtio.export_gt(store, "a", tmp_path / "gt.txt", "otb")
    assert not (tmp_path / "gt.txt").exists()
    for f in range(1, 12):
        store.set_box("a", f, (0, 0, 10, 10))
    store.clear("a", 11)  # only the last frame unlabelled: still refused (the file would end early)
    with pytest.raises(ValueError, match=r"OTB cannot hold frame 11 \(unlabelled; 1 of 12 frames"):
        gtio.export_gt(store, "a", tmp_path / "gt.txt", "otb")


@pytest.mark.shared_data
def test_real_otb_file_matches_the_reader(store: Store, tmp_path: Path) -> None:
    seq = open_sequence(OTB_DIR / "Couple")  # TAB-separated GT
    labels = gtio.read_gt(OTB_DIR / "Couple" / "groundtruth_rect.txt", "otb", len(seq))
    assert [labels[i].box for i in range(len(seq))] == [g.box_xywh for g in seq.ground_truth]


@pytest.mark.shared_data
@pytest.mark.parametrize("name", PTB_NAMES)
def test_real_ptb_files_round_trip_byte_for_byte(tmp_path: Path, name: str) -> None:
    folder = make_ptb(tmp_path / "data", name, distinct_images=False)
    src = PTB_ANNOTATIONS / name / f"{name}.txt"
    with Store(tmp_path / "home") as s:
        s.create_session("p", folder)
        gtio.import_gt(s, "p", src)
        gt = s.ground_truth("p")
        seq = open_sequence(folder)
        assert gt == seq.ground_truth  # same boxes, same absent frames, same unlabelled tail
        out = tmp_path / f"{name}.txt"
        gtio.export_gt(s, "p", out, "ptb")
    # Same text as the benchmark's own file, including PTB's 5th column on NaN rows; frames after the
    # file's last line (PTB leaves a tail unlabelled) get NaN rows, so the file covers the sequence.
    ours, theirs = out.read_text().splitlines(), src.read_text().rstrip("\n").splitlines()
    assert len(ours) == len(seq) and ours[:len(theirs)] == theirs
    last = max([int(ln.rsplit(",", 1)[1]) for ln in theirs if not ln.startswith("NaN")], default=0)
    assert ours[len(theirs):] == [f"NaN,NaN,NaN,NaN,{last}"] * (len(seq) - len(theirs))


def test_ptb_holes_become_absent_with_a_note(store: Store, tmp_path: Path) -> None:
    store.set_box("a", 0, (0, 0, 10, 10))
    store.set_box("a", 3, (1, 1, 10, 10), occluded=True)
    rep = gtio.export_gt(store, "a", tmp_path / "x.txt", "ptb")
    assert (tmp_path / "x.txt").read_text() == ("0,0,10,10,1\nNaN,NaN,NaN,NaN,1\nNaN,NaN,NaN,NaN,1\n1,1,10,10,4\n"
                                               + "NaN,NaN,NaN,NaN,4\n" * 8)
    assert any("10 of 12 frames unlabelled" in n for n in rep.notes)
    assert any("flags of 1 frame(s) not written" in n for n in rep.notes)


def test_vot_tags_on_import(tmp_path: Path) -> None:
    folder = make_vot(tmp_path, n=6, tags={"full-occlusion": "0\n0\n1\n0\n", "out-of-frame": "0\n0\n1\n1\n",
                                            "camera_motion": "1\n1\n1\n1\n"})
    with Store(tmp_path / "home") as s:
        s.create_session("v", folder, import_gt=True)  # from the dataset itself
        a = {x.frame: x for x in s.annotations("v")}
        assert a[2].absent and a[2].occluded and a[2].out_of_view
        assert a[3].box == BoxXYWH(13, 10, 10.25, 10) and not a[3].occluded and a[3].out_of_view
        assert not a[0].occluded and not a[0].out_of_view and 4 not in a
        s.create_session("w", folder)
        gtio.import_gt(s, "w", folder / "groundtruth.txt")  # from the file + tags beside it
        assert [(x.frame, x.box, x.occluded, x.out_of_view) for x in s.annotations("w")] == [
            (x.frame, x.box, x.occluded, x.out_of_view) for x in s.annotations("v")]


GARBAGE = {
    "otb": ("groundtruth_rect.txt", "1,1,10,10\n2,2,10,10\n3,x,10,10\n", r"groundtruth_rect\.txt:line 3: non-numeric field 'x'"),
    "ptb": ("seq.txt", "1,1,10,10,1\n2,2,-3,10,2\n", r"seq\.txt:line 2: width -3, height 10 \(expected both > 0\)"),
    "vot": ("groundtruth.txt", "1,1,10,10\nnan,1,10,10\n", r"groundtruth\.txt:line 2: partly NaN box"),
}


@pytest.mark.parametrize("fmt", ["otb", "ptb", "vot"])
def test_garbage_line_names_file_and_line_and_changes_nothing(store: Store, tmp_path: Path, fmt: str) -> None:
    _fill(store)
    before, rev = store.annotations("a"), store.revision("a")
    fname, text, pattern = GARBAGE[fmt]
    bad = tmp_path / fname
    bad.write_text(text)
    with pytest.raises(DatasetError, match=pattern):
        gtio.import_gt(store, "a", bad, fmt)
    assert store.annotations("a") == before and store.revision("a") == rev


def test_too_many_lines_and_bad_json(store: Store, tmp_path: Path) -> None:
    long = tmp_path / "groundtruth.txt"
    long.write_text("1,1,5,5\n" * 13)
    with pytest.raises(DatasetError, match="13 GT lines but only 12 frames"):
        gtio.import_gt(store, "a", long)
    j = tmp_path / "gt.json"
    j.write_text('{"format": "ctrack-gt",\n "version": 1,\n "frames": [\n  {"frame": 0,,}]}')
    with pytest.raises(DatasetError, match=r"gt\.json:line 4: invalid JSON"):
        gtio.import_gt(store, "a", j)
    gtio.export_gt(store, "a", j, "json")
    doc = json.loads(j.read_text())
    store.set_box("a", 0, (1, 1, 5, 5))
    doc["frames"] = [{"frame": 0, "box": [1, 1, 0, 5], "occluded": False, "out_of_view": False, "origin": "drawn",
                      "keyframe": True, "author": "", "updated_at": 0}]
    j.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"frames\[0\]: label box: expected positive width"):
        gtio.import_gt(store, "a", j)
    doc["frames"][0]["box"], doc["frames"][0]["origin"] = [1, 1, 2, 5], "guessed"
    j.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"frames\[0\]: origin: expected one of"):
        gtio.import_gt(store, "a", j)
    assert store.get_annotation("a", 0).box == BoxXYWH(1, 1, 5, 5)


def test_import_is_one_undo_step_and_replace_clears_the_rest(store: Store, tmp_path: Path) -> None:
    store.set_box("a", 11, (1, 1, 5, 5))
    f = tmp_path / "groundtruth.txt"
    f.write_text("1,1,5,5\nnan,nan,nan,nan\n")
    e = gtio.import_gt(store, "a", f)
    assert e is not None and e.n_frames == 2 and {a.frame for a in store.annotations("a")} == {0, 1, 11}
    store.undo("a")
    assert {a.frame for a in store.annotations("a")} == {11}
    gtio.import_gt(store, "a", f, replace=True)
    assert {a.frame for a in store.annotations("a")} == {0, 1}


@pytest.mark.parametrize(("fname", "first", "fmt"), [
    ("groundtruth_rect.txt", "1,1,1,1", "otb"), ("groundtruth.txt", "1,1,1,1", "vot"),
    ("x.json", "{}", "json"), ("bear.txt", "1,1,1,1,1", "ptb")])
def test_detect_gt_format(tmp_path: Path, fname: str, first: str, fmt: str) -> None:
    (tmp_path / fname).write_text(first + "\n")
    assert gtio.detect_gt_format(tmp_path / fname) == fmt


def test_detect_gt_format_asks_when_unsure(tmp_path: Path) -> None:
    (tmp_path / "boxes.txt").write_text("1,1,1,1\n")
    with pytest.raises(DatasetError, match="pass --format"):
        gtio.detect_gt_format(tmp_path / "boxes.txt")
