"""OTB reader on every shared OTB sequence (shared_data), and on generated OTB folders and broken copies of them."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.frames import GTState
from sessions.readers import OTBSequence, open_sequence
from tests.conftest import OTB_DIR, OTB_NAMES
from tests.fixtures_readers import jpg_bytes, otb_copy, replace_with_bytes, truncate_file

# name: (images, GT lines, (width, height), first GT row as written in the file, 1-based) — SOURCES.md's table.
EXPECTED = {
    "Coke": (291, 291, (640, 480), (298, 160, 48, 80)),
    "Couple": (140, 140, (320, 240), (51, 47, 25, 62)),
    "Suv": (945, 945, (320, 240), (142, 125, 91, 40)),
    "Deer": (71, 71, (704, 400), (306, 5, 95, 65)),
    "Crossing": (120, 120, (360, 240), (205, 151, 17, 50)),
    "Football1": (81, 74, (352, 288), (153, 105, 26, 43)),
}


@pytest.mark.shared_data
def test_table_covers_every_shared_sequence() -> None:
    assert set(EXPECTED) == set(OTB_NAMES)


@pytest.mark.shared_data
@pytest.mark.parametrize("name", OTB_NAMES)
def test_real_sequence(name: str) -> None:
    n_img, n_gt, size, first = EXPECTED[name]
    seq = open_sequence(OTB_DIR / name)
    assert isinstance(seq, OTBSequence) and seq.format == "otb" and seq.gt_origin == 1
    assert len(seq) == n_img and seq.n_gt_lines == n_gt
    gt = seq.ground_truth
    assert [g.state for g in gt] == [GTState.BOX] * n_gt + [GTState.UNLABELLED] * (n_img - n_gt)
    x, y, w, h = first
    assert seq.first_box() == (0, (x - 1.0, y - 1.0, float(w), float(h)))
    last = seq.frame(n_img - 1)
    assert last.colour_bgr.shape == (size[1], size[0], 3) and last.colour_bgr.dtype == np.uint8
    assert last.depth_m is None and not seq.has_depth
    assert seq.image_size == size
    assert last.timestamp_s == pytest.approx((n_img - 1) / 30.0)


@pytest.mark.shared_data
def test_suv_greyscale_is_expanded_to_three_equal_channels() -> None:
    first = OTB_DIR / "Suv" / "img" / "0001.jpg"
    assert cv2.imread(str(first), cv2.IMREAD_UNCHANGED).ndim == 2  # the file really is 1-channel
    img = open_sequence(OTB_DIR / "Suv").load_colour(0)
    assert img.shape == (240, 320, 3)
    assert np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 1], img[..., 2])


@pytest.mark.shared_data
def test_football1_extra_frames_are_unlabelled() -> None:
    seq = open_sequence(OTB_DIR / "Football1")
    assert seq.ground_truth[73].state is GTState.BOX
    assert all(g.state is GTState.UNLABELLED and g.box_xywh is None for g in seq.ground_truth[74:])
    assert seq.frame(80).gt.state is GTState.UNLABELLED


@pytest.mark.parametrize("sep", [",", "\t", " ", ", ", " \t"])
def test_separators(tmp_path: Path, sep: str) -> None:
    text = "".join(sep.join(["10", "20", "30", "40"]) + "\n" for _ in range(3))
    seq = open_sequence(otb_copy(tmp_path, "Deer", n_images=3, gt_text=text))
    assert [g.box_xywh for g in seq.ground_truth] == [(9.0, 19.0, 30.0, 40.0)] * 3


def test_crlf_trailing_separator_and_no_trailing_newline(tmp_path: Path) -> None:
    seq = open_sequence(otb_copy(tmp_path, "Deer", n_images=3, gt_text="1,2,3,4\r\n5,6,7,8,\r\n9.5\t1\t2\t3"))
    assert [g.box_xywh for g in seq.ground_truth] == [(0.0, 1.0, 3.0, 4.0), (4.0, 5.0, 7.0, 8.0), (8.5, 0.0, 2.0, 3.0)]


@pytest.mark.parametrize(
    "gt_text, line, match",
    [
        ("1,2,3,4\n1,2,3\n", 2, "3 fields"),
        ("1,2,3,4\n1,2,-3,4\n", 2, "width -3"),
        ("1,2,3,4\n1,2,3,0\n", 2, "height 0"),
        ("1,2,3,4\n1,2,abc,4\n", 2, "non-numeric field 'abc'"),
        ("1,2,3,4\nNaN,NaN,NaN,NaN\n", 2, "NaN"),
        ("1,2,3,4\n\n1,2,3,4\n", 2, "empty line"),
        ("1,2,3,4\n" * 4, 4, "4 GT lines but only 3 frames"),
    ],
)
def test_malformed_gt(tmp_path: Path, gt_text: str, line: int, match: str) -> None:
    folder = otb_copy(tmp_path, "Deer", n_images=3, gt_text=gt_text)
    with pytest.raises(DatasetError, match=match) as err:
        open_sequence(folder)
    assert err.value.path == folder / "groundtruth_rect.txt" and err.value.line == line
    assert f"groundtruth_rect.txt:line {line}:" in str(err.value)


def _without_gt(tmp: Path) -> Path:
    folder = otb_copy(tmp, "Deer", n_images=3)
    (folder / "groundtruth_rect.txt").unlink()
    return folder


@pytest.mark.parametrize(
    "make, format, match",
    [
        pytest.param(lambda tmp: tmp / "nope", None, "does not exist", id="no-folder-detected"),
        pytest.param(lambda tmp: tmp / "nope", "otb", "does not exist", id="no-folder-as-otb"),
        pytest.param(_without_gt, "otb", r"groundtruth_rect\.txt: missing", id="no-gt"),
        pytest.param(lambda tmp: tmp, "otb", "img/ folder does not exist", id="no-img"),
    ],
)
def test_missing_folder_gt_and_img(tmp_path: Path, make: Callable[[Path], Path], format: str | None,
                                   match: str) -> None:
    with pytest.raises(DatasetError, match=match):
        open_sequence(make(tmp_path), format=format)


def test_start_frame_and_second_target_options(tmp_path: Path) -> None:
    folder = otb_copy(tmp_path, "Deer", n_images=6, gt_text="1,2,3,4\n5,6,7,8\n")
    (folder / "groundtruth_rect.txt").rename(folder / "groundtruth_rect.2.txt")
    with pytest.raises(DatasetError, match=r"this folder has groundtruth_rect\.2\.txt \(choose one with gt_file=\)"):
        open_sequence(folder)
    seq = OTBSequence(folder, gt_file="groundtruth_rect.2.txt", start_frame=3)
    assert len(seq) == 4
    assert [g.state for g in seq.ground_truth] == [GTState.BOX] * 2 + [GTState.UNLABELLED] * 2
    np.testing.assert_array_equal(seq.load_colour(0), cv2.imread(str(folder / "img" / "0003.jpg")))
    with pytest.raises(ValueError, match="start_frame"):
        OTBSequence(folder, gt_file="groundtruth_rect.2.txt", start_frame=7)


def test_gap_in_image_numbering(tmp_path: Path) -> None:
    folder = otb_copy(tmp_path, "Deer", n_images=4)
    (folder / "img" / "0003.jpg").unlink()
    with pytest.raises(DatasetError, match="jumps from 2 to 4") as err:
        open_sequence(folder)
    assert err.value.frame == 2


@pytest.mark.parametrize(
    "damage, frame, match",
    [
        pytest.param(lambda p: truncate_file(p, 5000), 1, r"img/0002\.jpg \(frame 1\): truncated JPEG", id="truncated"),
        pytest.param(lambda p: replace_with_bytes(p, b"this is not an image"), 2,
                     r"img/0003\.jpg \(frame 2\): not a JPEG or PNG", id="not-an-image"),
        pytest.param(lambda p: replace_with_bytes(p, jpg_bytes(np.zeros((10, 10, 3), np.uint8))), 3,
                     r"img/0004\.jpg \(frame 3\): colour is 10x10 but earlier frames are 704x400", id="size"),
    ],
)
def test_broken_images_raise_when_loaded(tmp_path: Path, damage: Callable[[Path], None], frame: int,
                                         match: str) -> None:
    folder = otb_copy(tmp_path, "Deer", n_images=4)
    damage(folder / "img" / f"{frame + 1:04d}.jpg")
    seq = open_sequence(folder)  # the folder's structure is fine: the damage shows when the frame decodes
    assert seq.frame(0).colour_bgr.shape == (400, 704, 3)
    with pytest.raises(DatasetError, match=match) as err:
        seq.frame(frame)
    assert err.value.frame == frame
