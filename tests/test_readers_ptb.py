"""Princeton RGB-D reader: the five real annotation sets, and PTB-layout fixtures with generated PNGs around them."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.frames import GTState
from sessions.readers import PTBSequence, detect_format, open_sequence, read_ptb_annotations
from sessions.readers.ptb import looks_rotated, unrotate_kinect
from tests.conftest import PTB_ANNOTATIONS
from tests.fixtures_readers import (
    PTB_H,
    PTB_W,
    make_ptb,
    png_bytes,
    ptb_depth_mm,
    replace_with_bytes,
    rotate_kinect,
    truncate_file,
)

# name: (frames.json length, GT lines, NaN rows, init.txt, GT row 1 without k) — SOURCES.md's table.
EXPECTED = {
    "bear_front": (295, 281, 46, (186, 176, 104, 144), (178, 162, 121, 156)),
    "child_no1": (164, 164, 0, (243, 186, 52, 158), (238, 186, 58, 156)),
    "face_occ5": (330, 330, 14, (247, 189, 73, 95), (242, 186, 79, 101)),
    "new_ex_occ4": (51, 51, 3, (116, 215, 78, 250), (109, 214, 84, 267)),
    "zcup_move_1": (370, 370, 0, (236, 295, 73, 139), (236, 295, 73, 139)),
}


@pytest.mark.shared_data
def test_table_covers_every_annotation_set() -> None:
    assert set(EXPECTED) == {p.name for p in PTB_ANNOTATIONS.iterdir() if p.is_dir()}


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_real_annotations(name: str) -> None:
    length, n_gt, n_nan, init, row1 = EXPECTED[name]
    ann = read_ptb_annotations(PTB_ANNOTATIONS / name)
    assert len(ann.rgb_files) == len(ann.depth_files) == len(ann.ground_truth) == length
    assert ann.n_gt_lines == n_gt
    states = [g.state for g in ann.ground_truth]
    assert states.count(GTState.ABSENT) == n_nan
    assert states.count(GTState.UNLABELLED) == length - n_gt
    assert states[n_gt:] == [GTState.UNLABELLED] * (length - n_gt)
    # ABSENT exactly where the file has a NaN row (line number = frame index + 1; column 5 is not used).
    lines = (PTB_ANNOTATIONS / name / f"{name}.txt").read_text().splitlines()
    assert [i for i, s in enumerate(states) if s is GTState.ABSENT] == [i for i, l in enumerate(lines) if "NaN" in l]
    assert ann.init_box == tuple(float(v) for v in init)
    assert ann.ground_truth[0].box_xywh == tuple(float(v) for v in row1)
    assert ann.K is not None and ann.K[0, 0] == pytest.approx(575.8157496) and ann.K[1, 2] == 240


@pytest.mark.shared_data
def test_bear_front_nan_block_uses_line_numbers() -> None:
    # SOURCES.md: rows 41-45 are NaN,NaN,NaN,NaN,40 — column 5 repeats 40, the frames are 40..44 (0-based).
    ann = read_ptb_annotations(PTB_ANNOTATIONS / "bear_front")
    assert [ann.ground_truth[i].state for i in range(39, 46)] == (
        [GTState.BOX] + [GTState.ABSENT] * 5 + [GTState.BOX]
    )


@pytest.mark.shared_data
def test_annotations_only_folder_is_not_a_sequence() -> None:
    assert detect_format(PTB_ANNOTATIONS / "child_no1") == "ptb"
    with pytest.raises(DatasetError, match="rgb/ folder does not exist"):
        open_sequence(PTB_ANNOTATIONS / "child_no1")


@pytest.fixture(scope="module")
def occ4(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """All 51 frames of new_ex_occ4 in PTB layout, depth stored rotated as the Kinect files are."""
    return make_ptb(tmp_path_factory.mktemp("ptb"), "new_ex_occ4")


@pytest.mark.slow
@pytest.mark.shared_data
def test_full_fixture_sequence(occ4: Path) -> None:
    seq = open_sequence(occ4)
    assert isinstance(seq, PTBSequence) and seq.format == "ptb" and seq.has_depth
    assert len(seq) == 51
    meta = json.loads((occ4 / "frames.json").read_text())
    assert seq.timestamp(0) == 0.0
    assert seq.timestamp(10) == pytest.approx((meta["imageTimestamp"][10] - meta["imageTimestamp"][0]) / 1e6)
    assert seq.fps == pytest.approx(50 / (meta["imageTimestamp"][-1] / 1e6))
    # first_box is GT row 1, init.txt is kept beside it.
    assert seq.first_box() == (0, (109.0, 214.0, 84.0, 267.0))
    assert seq.init_box == (116.0, 215.0, 78.0, 250.0)
    absent = [i for i, g in enumerate(seq.ground_truth) if g.state is GTState.ABSENT]
    assert len(absent) == 3
    f = seq.frame(absent[0])
    assert f.gt.state is GTState.ABSENT
    assert f.colour_bgr.shape == (PTB_H, PTB_W, 3)


@pytest.mark.slow
@pytest.mark.shared_data
def test_rotated_depth_is_decoded_to_metres(occ4: Path) -> None:
    seq = PTBSequence(occ4)
    assert seq.depth_rotated
    meta = json.loads((occ4 / "frames.json").read_text())
    for i in (0, 7, 50):
        depth = seq.load_depth(i)
        box = seq.ground_truth[i].box_xywh
        expected = ptb_depth_mm(meta["depthFrameID"][i], box).astype(np.float32) / 1000.0
        assert depth.dtype == np.float32 and depth.shape == (PTB_H, PTB_W)
        np.testing.assert_allclose(depth, expected, rtol=0, atol=1e-6)
        assert depth[0, 0] == 0.0  # no reading stays 0


@pytest.mark.slow
@pytest.mark.shared_data
def test_unrotated_copy_is_detected(tmp_path: Path, occ4: Path) -> None:
    plain = make_ptb(tmp_path, "new_ex_occ4", n_frames=4, rotated=False)
    seq = PTBSequence(plain)
    assert not seq.depth_rotated
    np.testing.assert_allclose(seq.load_depth(3), open_sequence(occ4).load_depth(3), atol=1e-6)
    # The automatic decision can be overridden (here: wrongly, to show the override is honoured).
    forced = PTBSequence(plain, depth_rotated=True)
    assert forced.load_depth(3).max() != seq.load_depth(3).max()


@pytest.mark.shared_data
def test_rotation_is_decided_from_the_first_frame_with_readings(tmp_path: Path) -> None:
    # Frame 0 has no reading at all; frame 1 (stored as-is, not rotated) decides, whichever frame loads first.
    folder = make_ptb(tmp_path, "new_ex_occ4", n_frames=3, rotated=False)
    meta = json.loads((folder / "frames.json").read_text())
    d0 = folder / "depth" / f"d-{meta['depthTimestamp'][0]}-{meta['depthFrameID'][0]}.png"
    replace_with_bytes(d0, png_bytes(np.zeros((PTB_H, PTB_W), np.uint16)))
    seq = PTBSequence(folder)
    depth2 = seq.load_depth(2)
    assert not seq.depth_rotated
    assert depth2.max() == pytest.approx((2500 + 10 * meta["depthFrameID"][2]) / 1000.0)
    assert not seq.load_depth(0).any()


def test_rotation_decision_on_synthetic_ranges() -> None:
    rng = np.random.default_rng(1)
    mm = rng.integers(500, 8000, (48, 64)).astype(np.uint16)
    mm[:5] = 0
    assert looks_rotated(rotate_kinect(mm))
    assert not looks_rotated(mm)
    np.testing.assert_array_equal(unrotate_kinect(rotate_kinect(mm)), mm)


@pytest.mark.shared_data
def test_repeated_ids_reuse_one_file(tmp_path: Path) -> None:
    # zcup_move_1 starts with imageFrameID 1,3,3,5,5: frames 1 and 2 are the same file.
    seq = PTBSequence(make_ptb(tmp_path, "zcup_move_1", n_frames=6))
    assert len(seq) == 6
    files = seq.annotations.rgb_files
    assert files[1] == files[2] and files[3] == files[4] and files[0] != files[1]
    ids = [int(seq.load_colour(i)[0, 0, 0]) for i in range(6)]
    meta = json.loads((PTB_ANNOTATIONS / "zcup_move_1" / "frames.json").read_text())
    assert ids == meta["imageFrameID"][:6]
    assert seq.timestamp(1) == seq.timestamp(2)


@pytest.mark.shared_data
def test_frames_beyond_gt_are_unlabelled_in_the_sequence(tmp_path: Path) -> None:
    seq = open_sequence(make_ptb(tmp_path, "bear_front", distinct_images=False))
    assert len(seq) == 295
    assert seq.frame(294).gt.state is GTState.UNLABELLED
    assert seq.ground_truth[280].state is GTState.BOX


def _set_json(path: Path, **changes: object) -> None:
    meta = json.loads((path / "frames.json").read_text())
    meta.update(changes)
    (path / "frames.json").write_text(json.dumps(meta))


def _depth_ids(folder: Path, ids: list[object]) -> Path:
    _set_json(folder, depthFrameID=ids)
    return folder / "frames.json"


def _gt(folder: Path, text: str) -> Path:
    gt = folder / "new_ex_occ4.txt"
    gt.write_text(text)
    return gt


def _raw_frames_json(folder: Path, data: bytes) -> Path:
    (folder / "frames.json").write_bytes(data)
    return folder / "frames.json"


def _drop_colour_frame_3(folder: Path) -> Path:
    meta = json.loads((folder / "frames.json").read_text())
    missing = folder / "rgb" / f"r-{meta['imageTimestamp'][3]}-{meta['imageFrameID'][3]}.png"
    missing.unlink()
    return missing


def _meta(folder: Path) -> dict[str, list[object]]:
    return json.loads((folder / "frames.json").read_text())


def _gt_text(folder: Path) -> str:
    return (folder / "new_ex_occ4.txt").read_text()


# Each row breaks one thing in a good 5-frame folder; damage returns the file the error must name.
@pytest.mark.shared_data
@pytest.mark.parametrize(
    "damage, match, line, frame",
    [
        pytest.param(lambda f: _depth_ids(f, _meta(f)["depthFrameID"][:4]),
                     "depthFrameID has 4 entries but length = 5", None, None, id="depth-ids-short"),
        pytest.param(lambda f: _depth_ids(f, _meta(f)["depthFrameID"][:4] + ["x"]),
                     r"depthFrameID\[4\] = 'x'", None, 4, id="depth-id-not-a-number"),
        pytest.param(lambda f: _gt(f, _gt_text(f) + "1,2,3,4,6\n"), "6 GT lines but only 5 frames", 6, None,
                     id="gt-too-long"),
        pytest.param(lambda f: _gt(f, _gt_text(f).replace("131,214,84,267,3", "131,214,84")), "3 fields", 3, None,
                     id="gt-3-fields"),
        pytest.param(lambda f: _gt(f, _gt_text(f).replace("131,214,84,267,3", "131,214,NaN,267,3")), "partly NaN",
                     None, None, id="gt-partly-nan"),
        pytest.param(lambda f: _raw_frames_json(f, b"{not json"), r"frames\.json:line 1: invalid JSON", 1, None,
                     id="invalid-json"),
        pytest.param(lambda f: _raw_frames_json(f, b'{"length": 5, "path": "\xff"}'), r"frames\.json: not UTF-8 text",
                     None, None, id="not-utf8"),
        pytest.param(lambda f: _raw_frames_json(f, b"[1, 2]"), r"frames\.json: expected a JSON object", None, None,
                     id="not-an-object"),
        pytest.param(_drop_colour_frame_3, r"missing \(frames\.json lists it\)", None, 3, id="missing-colour-frame"),
    ],
)
def test_malformed_structure(tmp_path: Path, damage: Callable[[Path], Path], match: str, line: int | None,
                             frame: int | None) -> None:
    folder = make_ptb(tmp_path, "new_ex_occ4", n_frames=5)
    damaged = damage(folder)
    with pytest.raises(DatasetError, match=match) as err:
        open_sequence(folder)
    assert err.value.path == damaged
    if line is not None:
        assert err.value.line == line
    if frame is not None:
        assert err.value.frame == frame


@pytest.mark.shared_data
@pytest.mark.parametrize(
    "damage, frame, match",
    [
        pytest.param(lambda p: replace_with_bytes(p, png_bytes(np.zeros((240, 320), np.uint16))), 2,
                     r"\(frame 2\): depth is 320x240 but colour is 640x480", id="size"),
        pytest.param(lambda p: truncate_file(p, 1000), 3, r"\(frame 3\): truncated PNG", id="truncated"),
        pytest.param(lambda p: replace_with_bytes(p, png_bytes(np.zeros((PTB_H, PTB_W), np.uint8))), 4,
                     r"\(frame 4\): expected a 16-bit single-channel depth PNG, got uint8", id="8-bit"),
    ],
)
def test_broken_depth_frames(tmp_path: Path, damage: Callable[[Path], None], frame: int, match: str) -> None:
    folder = make_ptb(tmp_path, "new_ex_occ4", n_frames=5)
    meta = _meta(folder)
    depth = folder / "depth" / f"d-{meta['depthTimestamp'][frame]}-{meta['depthFrameID'][frame]}.png"
    damage(depth)
    seq = open_sequence(folder)  # the folder's structure is fine: the damage shows when the frame decodes
    seq.frame(frame - 1)
    with pytest.raises(DatasetError, match=match) as err:
        seq.frame(frame)
    assert err.value.path == depth and err.value.frame == frame


@pytest.mark.shared_data
def test_missing_gt_file_falls_back_to_init(tmp_path: Path) -> None:
    folder = make_ptb(tmp_path, "new_ex_occ4", n_frames=3)
    (folder / "new_ex_occ4.txt").unlink()
    seq = open_sequence(folder)
    assert all(g.state is GTState.UNLABELLED for g in seq.ground_truth)
    assert seq.first_box() == (0, (116.0, 215.0, 78.0, 250.0))
