"""TUM, VOT-RGBD/DepthTrack/CDTB and UvA readers (fixtures for the first two, the real UvA recording)."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.frames import GTState
from sessions.readers import TUMSequence, UVASequence, VOTSequence, open_sequence
from sessions.readers.tum import associate_nearest
from sessions.readers.uva import mask_box
from tests.conftest import UVA_RGBD
from tests.fixtures_readers import (
    SMALL_H,
    SMALL_W,
    TUM_RGB_T,
    jpg_bytes,
    make_tum,
    make_vot,
    png_bytes,
    replace_with_bytes,
    small_colour,
    small_depth_mm,
)

# ---------------------------------------------------------------- TUM


def test_tum_association_and_zero_padding(tmp_path: Path) -> None:
    seq = open_sequence(make_tum(tmp_path))
    assert isinstance(seq, TUMSequence) and seq.has_depth and len(seq) == 6
    # Colour 3 (t=0.1153) has no depth within 0.02 s; the others pair with depth 0,1,2,3,4 in order.
    assert seq.unmatched_depth == [3]
    for colour_i, depth_j in ((0, 0), (1, 1), (2, 2), (4, 3), (5, 4)):
        np.testing.assert_allclose(seq.load_depth(colour_i), small_depth_mm(depth_j) / 1000.0, atol=1e-6)
    hole = seq.frame(3).depth_m
    assert hole is not None and hole.shape == (SMALL_H, SMALL_W) and not hole.any()
    assert seq.timestamp(0) == 0.0
    assert seq.timestamp(5) == pytest.approx(float(TUM_RGB_T[5]) - float(TUM_RGB_T[0]))
    assert seq.fps == pytest.approx(30.0, rel=0.02)
    assert all(g.state is GTState.UNLABELLED for g in seq.ground_truth)
    with pytest.raises(ValueError, match="no frame has a ground-truth box"):
        seq.first_box()
    np.testing.assert_array_equal(seq.load_colour(2), small_colour(2))


def test_tum_tolerance_is_a_parameter(tmp_path: Path) -> None:
    folder = make_tum(tmp_path)
    assert TUMSequence(folder, tolerance_s=0.05).unmatched_depth == []
    assert TUMSequence(folder, tolerance_s=0.0008).unmatched_depth == [1, 2, 3, 5]
    with pytest.raises(ValueError, match="tolerance_s"):
        TUMSequence(folder, tolerance_s=-1.0)


def test_tum_depth_scale(tmp_path: Path) -> None:
    seq = open_sequence(make_tum(tmp_path, depth_units_per_m=1000.0), depth_units_per_m=1000.0)
    np.testing.assert_allclose(seq.load_depth(0), small_depth_mm(0) / 1000.0, atol=1e-6)


def test_associate_nearest_picks_the_closer_neighbour() -> None:
    t_depth = np.array([0.0, 1.0, 2.0])
    got = associate_nearest(np.array([-0.05, 0.4, 0.6, 1.5, 2.3, 2.6]), t_depth, 0.45)
    assert got.tolist() == [0, 0, 1, -1, 2, -1]
    assert associate_nearest(np.array([1.5]), t_depth, 0.5).tolist() == [1]  # a tie goes to the earlier frame


@pytest.mark.parametrize(
    "file, bad_line, line, match",
    [
        ("rgb.txt", "00.2 rgb/x.png extra", 10, "3 fields"),
        ("rgb.txt", "abc rgb/x.png", 10, "timestamp 'abc'"),
        ("rgb.txt", "00.001 rgb/00.082.png", 10, "earlier than the previous"),
        ("depth.txt", "00.3 depth/none.png", 8, "missing"),
        ("rgb.txt", "00.3 rgb/none.png", 10, "missing"),
    ],
)
def test_tum_malformed_lists(tmp_path: Path, file: str, bad_line: str, line: int, match: str) -> None:
    folder = make_tum(tmp_path)
    with open(folder / file, "a") as f:
        f.write(bad_line + "\n")
    with pytest.raises(DatasetError, match=match) as err:
        open_sequence(folder)
    if match == "missing":
        sub = file.removesuffix(".txt")
        assert err.value.path == folder / sub / "none.png" and f"listed at {file} line {line}" in str(err.value)
        assert err.value.frame == (6 if sub == "rgb" else None)
    else:
        assert err.value.path == folder / file and err.value.line == line


def test_tum_depth_of_wrong_size(tmp_path: Path) -> None:
    folder = make_tum(tmp_path)
    replace_with_bytes(folder / "depth" / "00.0500.png", png_bytes(np.zeros((10, 12), np.uint16)))
    seq = open_sequence(folder)
    with pytest.raises(DatasetError, match=r"00\.0500\.png \(frame 1\): depth is 12x10 but colour is 64x48"):
        seq.frame(1)


# ---------------------------------------------------------------- VOT-RGBD / DepthTrack / CDTB


def test_vot_sequence(tmp_path: Path) -> None:
    folder = make_vot(tmp_path, tags={"occlusion": "0\n0\n1\n1\n", "camera_motion": "0\n0\n0\n0\n0\n1\n"})
    seq = open_sequence(folder)
    assert isinstance(seq, VOTSequence) and seq.gt_origin == 0 and len(seq) == 6 and seq.has_depth
    assert [g.state for g in seq.ground_truth] == [GTState.BOX] * 2 + [GTState.ABSENT, GTState.BOX] + [
        GTState.UNLABELLED] * 2
    assert seq.ground_truth[1].box_xywh == (11.5, 10.0, 10.0, 10.0)
    assert seq.ground_truth[3].box_xywh == (13.0, 10.0, 10.25, 10.0)
    assert seq.tags == {
        "camera_motion": [False] * 5 + [True],
        "occlusion": [False, False, True, True, False, False],
    }
    f = seq.frame(4)
    np.testing.assert_allclose(f.depth_m, small_depth_mm(4) / 1000.0, atol=1e-6)
    assert f.colour_bgr.shape == (SMALL_H, SMALL_W, 3)
    assert seq.fps == 30.0


def test_vot_polygon_and_sequence_metadata(tmp_path: Path) -> None:
    folder = make_vot(tmp_path, gt_lines=["10,10,20,12,18,30,8,28"])
    (folder / "sequence").write_text("channels.color=color/%08d.jpg\nfps=40\n")
    seq = open_sequence(folder)
    assert seq.ground_truth[0].box_xywh == (8.0, 10.0, 12.0, 20.0)
    assert seq.fps == 40.0


@pytest.mark.parametrize(
    "gt_lines, tags, path, line, match",
    [
        (["1,2,3,4", "1,2,3"], None, "groundtruth.txt", 2, "3 fields"),
        (["1,2,-3,4"], None, "groundtruth.txt", 1, "width -3"),
        (["1,2,3,4"] * 7, None, "groundtruth.txt", 7, "7 GT lines but only 6 frames"),
        (["1,2,3,x"], None, "groundtruth.txt", 1, "non-numeric field 'x'"),
        (["1,2,3,4"], {"occlusion": "0\n2\n"}, "occlusion.tag", 2, "value '2'"),
        (["1,2,3,4"], {"occlusion": "0\n" * 7}, "occlusion.tag", 7, "7 lines but only 6 frames"),
    ],
)
def test_vot_malformed_text(tmp_path: Path, gt_lines: list[str], tags: dict[str, str] | None, path: str, line: int,
                            match: str) -> None:
    folder = make_vot(tmp_path, gt_lines=gt_lines, tags=tags)
    with pytest.raises(DatasetError, match=match) as err:
        open_sequence(folder)
    assert err.value.path == folder / path and err.value.line == line


def test_vot_missing_frame(tmp_path: Path) -> None:
    folder = make_vot(tmp_path)
    (folder / "depth" / "00000003.png").unlink()
    with pytest.raises(DatasetError, match=r"depth/00000003\.png \(frame 2\): missing") as err:
        open_sequence(folder)
    assert err.value.path == folder / "depth" / "00000003.png"


@pytest.mark.parametrize(
    "file, data, frame, match",
    [
        pytest.param("color/00000002.jpg", lambda: jpg_bytes(small_colour(1))[:-300], 1,
                     r"color/00000002\.jpg \(frame 1\): truncated JPEG", id="truncated-jpeg"),
        pytest.param("depth/00000004.png", lambda: png_bytes(np.zeros((SMALL_H, SMALL_W + 1), np.uint16)), 3,
                     r"00000004\.png \(frame 3\): depth is 65x48 but colour is 64x48", id="depth-size"),
    ],
)
def test_vot_broken_frame_fails_when_loaded(tmp_path: Path, file: str, data: Callable[[], bytes], frame: int,
                                            match: str) -> None:
    folder = make_vot(tmp_path)
    replace_with_bytes(folder / file, data())
    seq = open_sequence(folder)  # the folder's structure is fine: the damage shows when the frame decodes
    seq.frame(frame - 1)
    with pytest.raises(DatasetError, match=match):
        seq.frame(frame)


# ---------------------------------------------------------------- UvA turntable (real, mask-derived GT)


@pytest.mark.shared_data
def test_uva_real_sequence() -> None:
    seq = open_sequence(UVA_RGBD)
    assert isinstance(seq, UVASequence) and seq.has_depth and len(seq) == 100
    boxes = [g.box_xywh for g in seq.ground_truth]
    assert all(b is not None for b in boxes)
    xs = [b.x for b in boxes if b is not None]
    ws = [b.w for b in boxes if b is not None]
    # SOURCES.md: x from 161-270, width 144-276; the bottom edge is always the image cut at row 463.
    assert (min(xs), max(xs), min(ws), max(ws)) == (161.0, 270.0, 144.0, 276.0)
    assert {b.y + b.h for b in boxes if b is not None} == {464.0}
    f = seq.frame(50)
    assert f.colour_bgr.shape == (480, 640, 3) and f.depth_m is not None and f.depth_m.dtype == np.float32
    # The person stands at about 0.87 m: the median valid depth inside the mask is close to it.
    person = (seq.load_mask(50) > 128) & (f.depth_m > 0)
    assert 0.75 < float(np.median(f.depth_m[person])) < 1.0
    assert 0.15 < float(np.mean(f.depth_m == 0)) < 0.4


def test_mask_box_inclusive_pixels() -> None:
    mask = np.zeros((10, 12), np.uint8)
    assert mask_box(mask).state is GTState.ABSENT
    mask[2:5, 3:9] = 200
    mask[6, 0] = 128  # exactly the threshold: not part of the mask
    assert mask_box(mask).box_xywh == (3.0, 2.0, 6.0, 3.0)


def _uva_copy(tmp: Path, n: int) -> Path:
    out = tmp / "uva"
    (out / "data").mkdir(parents=True)
    for i in range(n):
        for suffix in (".jpg", "_depth.png", "_mask.jpg"):
            name = f"{i:010d}{suffix}"
            (out / "data" / name).symlink_to(UVA_RGBD / "data" / name)
    return out


@pytest.mark.shared_data
def test_uva_broken_copies(tmp_path: Path) -> None:
    folder = _uva_copy(tmp_path, 3)
    assert len(open_sequence(folder)) == 3
    (folder / "data" / "0000000001_mask.jpg").unlink()
    with pytest.raises(DatasetError, match=r"0000000001_mask\.jpg \(frame 1\): missing"):
        open_sequence(folder)
    shutil.rmtree(folder)
    folder = _uva_copy(tmp_path, 3)
    replace_with_bytes(folder / "data" / "0000000002_depth.png", png_bytes(np.zeros((480, 320), np.uint16)))
    seq = open_sequence(folder)
    with pytest.raises(DatasetError, match=r"\(frame 2\): depth is 320x480 but colour is 640x480"):
        seq.frame(2)
