"""The readers' disk cache of decoded images (sessions.readers._decoded): same pixels, damage still reported."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sessions.errors import CorruptImageError, DatasetError
from sessions.readers import _common, _decoded, open_sequence, write_sequence
from tests.test_readers_ctrack import make_flags, make_frames


@pytest.fixture
def cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "decoded"
    monkeypatch.setenv("CTRACK_DECODE_CACHE", str(folder))
    monkeypatch.delenv("CTRACK_DECODE_CACHE_MB", raising=False)
    return folder


def _entries(folder: Path) -> list[Path]:
    _decoded.flush()
    return sorted(folder.rglob("*.npy")) if folder.is_dir() else []


def _no_decoder(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise AssertionError("decoded although the cache holds the image")

    monkeypatch.setattr(_common.cv2, "imdecode", refuse)


def test_second_read_comes_from_the_cache_with_the_same_pixels(tmp_path: Path, cache_dir: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {}, colour_ext=".png")
    seq = open_sequence(out)
    first = [(seq.load_colour(i), seq.load_depth(i)) for i in range(len(seq))]
    assert len(_entries(cache_dir)) == 2 * len(seq)  # a colour and a depth image per frame
    _no_decoder(monkeypatch)
    again = open_sequence(out)
    for i, (colour, depth) in enumerate(first):
        c2, d2 = again.load_colour(i), again.load_depth(i)
        assert c2.dtype == colour.dtype and np.array_equal(c2, colour)
        assert d2 is not None and depth is not None and d2.dtype == np.float32 and np.array_equal(d2, depth)
        c2 += 1  # a fresh, writable array each time, as a decode gives
        assert np.array_equal(again.load_colour(i), colour)


def test_a_file_damaged_in_place_is_reported_not_served_from_the_cache(tmp_path: Path, cache_dir: Path) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {}, colour_ext=".jpg")
    seq = open_sequence(out)
    seq.load_colour(2)
    _decoded.flush()
    path = out / "colour" / "000002.jpg"
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(range(64, 128))  # same size, markers intact: only the decoder sees it
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptImageError, match=r"000002\.jpg \(frame 2\): damaged JPEG"):
        open_sequence(out).load_colour(2)
    depth = out / "depth" / "000003.png"
    depth.write_bytes(depth.read_bytes()[:100])
    with pytest.raises(DatasetError, match=r"000003\.png \(frame 3\): truncated PNG"):
        open_sequence(out).load_depth(3)


def test_budget_zero_writes_nothing_and_disabled_reads_nothing(tmp_path: Path, cache_dir: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {})
    monkeypatch.setenv("CTRACK_DECODE_CACHE_MB", "0")
    open_sequence(out).load_depth(0)
    assert _entries(cache_dir) == []
    monkeypatch.setenv("CTRACK_DECODE_CACHE_MB", "1")
    seq = open_sequence(out)
    seq.load_depth(0)
    assert len(_entries(cache_dir)) == 1
    calls = []
    real = cv2.imdecode
    monkeypatch.setattr(_common.cv2, "imdecode", lambda *a: calls.append(1) or real(*a))
    with _decoded.disabled():
        seq.load_depth(0)
    assert calls == [1]
    seq.load_depth(0)
    assert calls == [1]


def test_budget_is_kept(tmp_path: Path, cache_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    image = np.zeros((100, 100), np.uint16)  # 20 000 bytes
    monkeypatch.setenv("CTRACK_DECODE_CACHE_MB", str(50_000 / 2**20))
    _decoded._used.pop(cache_dir, None)
    for i in range(5):
        _decoded.put(_decoded.key(np.array([i], np.uint8), 0), image)
    assert len(_entries(cache_dir)) == 2


def test_a_killed_writers_half_written_files_are_removed_not_counted(tmp_path: Path, cache_dir: Path) -> None:
    import os
    import time

    sub = cache_dir / "ab"
    sub.mkdir(parents=True)
    stale, fresh, image = sub / ".part-stale.npy", sub / ".part-fresh.npy", sub / "ab00-1.npy"
    for f, size in ((stale, 5000), (fresh, 7000), (image, 300)):
        f.write_bytes(b"x" * size)
    old = time.time() - _decoded.STALE_PART_S - 60
    os.utime(stale, (old, old))
    assert _decoded._size_of(cache_dir) == 300  # only the stored image counts against the budget
    assert not stale.exists() and fresh.exists()  # a writer may still be busy with the fresh one


def test_bad_budget_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CTRACK_DECODE_CACHE_MB", "lots")
    with pytest.raises(ValueError, match="CTRACK_DECODE_CACHE_MB: expected a number of megabytes, got 'lots'"):
        _decoded.budget_bytes()


def test_a_test_run_keeps_its_decoded_images_out_of_the_users_cache():
    """tests/conftest.py gives each run a folder of its own (the default is under ~/.cache)."""
    here = _decoded.folder().resolve()
    assert Path.home().resolve() / ".cache" not in [here, *here.parents]
