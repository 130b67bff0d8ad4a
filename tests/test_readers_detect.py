"""Format detection, the format= override, and lazy streaming across readers."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.frames import Frame, GroundTruth
from sessions.readers import FORMATS, detect_format, open_sequence, write_sequence
from tests.conftest import OTB_DIR, UVA_RGBD
from tests.fixtures_readers import make_ptb, make_tum, make_vot


def _ctrack(tmp: Path) -> Path:
    frames = (Frame(i, np.full((8, 8, 3), i, np.uint8), None, i / 30.0, GroundTruth.box(1, 1, 2, 2)) for i in range(3))
    return write_sequence(tmp / "ct", "ct", 30.0, frames, None, {})


BUILDERS: dict[str, Callable[[Path], Path]] = {
    "otb": lambda tmp: OTB_DIR / "Couple",
    "ptb": lambda tmp: make_ptb(tmp, "new_ex_occ4", n_frames=3),
    "tum": make_tum,
    "vot": make_vot,
    "ctrack": _ctrack,
    "uva": lambda tmp: UVA_RGBD,
}


def test_formats_names() -> None:
    assert set(FORMATS) == {"otb", "ptb", "tum", "vot", "ctrack", "uva"}
    assert set(BUILDERS) == set(FORMATS)
    assert all(cls.format == name for name, cls in FORMATS.items())


# Builders that read the shared real data (an OTB and a UvA sequence, PTB's annotation files).
SHARED_BUILDERS = {"otb", "ptb", "uva"}


@pytest.mark.parametrize("fmt", [pytest.param(f, marks=pytest.mark.shared_data) if f in SHARED_BUILDERS else f
                                 for f in sorted(BUILDERS)])
def test_detection_by_content(tmp_path: Path, fmt: str) -> None:
    folder = BUILDERS[fmt](tmp_path)
    assert detect_format(folder) == fmt
    seq = open_sequence(folder)
    assert isinstance(seq, FORMATS[fmt]) and seq.format == fmt
    assert isinstance(open_sequence(folder, format=fmt), FORMATS[fmt])


def _empty_folder(tmp: Path) -> Path:
    (tmp / "empty").mkdir()
    return tmp / "empty"


def _a_file(tmp: Path) -> Path:
    (tmp / "file.txt").write_text("x")
    return tmp / "file.txt"


@pytest.mark.parametrize(
    "make, format, match",
    [
        pytest.param(make_vot, "otb", "img/ folder does not exist", id="vot-read-as-otb"),
        pytest.param(make_vot, "kitti", "unknown format 'kitti'", id="unknown-format"),
        pytest.param(_empty_folder, None, "unrecognised sequence layout.*otb: img/, groundtruth_rect.txt",
                     id="empty-folder"),
        pytest.param(_a_file, None, "not a folder", id="a-file"),
        pytest.param(lambda tmp: tmp / "missing", None, "does not exist", id="missing"),
    ],
)
def test_override_and_unknown_layouts(tmp_path: Path, make: Callable[[Path], Path], format: str | None,
                                      match: str) -> None:
    with pytest.raises(DatasetError, match=match):
        open_sequence(make(tmp_path), format=format)


def test_marker_files_win_over_other_layouts(tmp_path: Path) -> None:
    # A ctrack export that also carries a VOT-style groundtruth.txt and color/ is still ctrack.
    folder = _ctrack(tmp_path)
    (folder / "color").mkdir()
    (folder / "groundtruth.txt").write_text("1,1,2,2\n")
    assert detect_format(folder) == "ctrack"


class DecodeCounter:
    """Counts cv2.imdecode calls, with the readers' disk cache of decoded images off (it would answer instead)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        monkeypatch.setenv("CTRACK_DECODE_CACHE_MB", "0")
        self.calls = 0
        real = cv2.imdecode

        def counting(*args: Any, **kwargs: Any) -> Any:
            self.calls += 1
            return real(*args, **kwargs)

        monkeypatch.setattr(cv2, "imdecode", counting)


@pytest.mark.slow
@pytest.mark.shared_data
def test_opening_decodes_nothing_and_iteration_decodes_one_frame_at_a_time(monkeypatch: pytest.MonkeyPatch) -> None:
    counter = DecodeCounter(monkeypatch)
    seq = open_sequence(OTB_DIR / "Suv")  # 945 frames
    assert len(seq.ground_truth) == 945
    assert counter.calls == 0
    it = iter(seq)
    first = next(it)
    assert counter.calls == 1
    ref = weakref.ref(first.colour_bgr)
    next(it)
    assert counter.calls == 2
    del first
    gc.collect()
    assert ref() is None  # the reader keeps no reference to frames it has handed out


@pytest.mark.shared_data
def test_rgbd_frames_decode_colour_and_depth_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    vot = make_vot(tmp_path)
    ptb = make_ptb(tmp_path, "new_ex_occ4", n_frames=4)
    counter = DecodeCounter(monkeypatch)
    seqs = [open_sequence(vot), open_sequence(ptb)]
    assert counter.calls == 0
    for seq in seqs:
        start = counter.calls
        seq.frame(0)  # PTB decides the depth rotation from this same decoded frame, no extra decode
        assert counter.calls - start == 2
        before = counter.calls
        frames = seq.frames(1, 3)
        next(frames)
        assert counter.calls - before == 2
        next(frames)
        assert counter.calls - before == 4


@pytest.mark.shared_data
def test_every_shared_sequence_folder_is_covered() -> None:
    """Each folder under the shared data opens with the reader its per-format tests check (so a sequence added
    there without a test shows up here): OTB and the RGB-D recording open; PTB annotation sets detect as PTB."""
    from tests.conftest import OTB_NAMES, PTB_ANNOTATIONS, SHARED_DATA

    assert sorted(p.name for p in SHARED_DATA.iterdir() if p.is_dir()) == ["ptb_annotations_only", "rgbd", "sequences"]
    assert sorted(p.name for p in OTB_DIR.iterdir() if p.is_dir()) == sorted(OTB_NAMES)
    for name in OTB_NAMES:
        assert open_sequence(OTB_DIR / name).format == "otb"
    assert [p for p in (SHARED_DATA / "rgbd").iterdir() if p.is_dir()] == [UVA_RGBD]
    assert open_sequence(UVA_RGBD).format == "uva"
    for folder in PTB_ANNOTATIONS.iterdir():
        assert detect_format(folder) == "ptb"
