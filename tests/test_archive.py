"""sessions.archive: the one safe unpacking routine behind ``session new --sequence x.zip`` and the web upload."""

from __future__ import annotations

import io
import random
import stat
import tarfile
import zipfile
from pathlib import Path

import pytest

from sessions.archive import ArchiveError, ArchiveLimits, extract_archive
from sessions.errors import DatasetError


def _zip(path: Path, members: dict[str, bytes], *, symlink: str | None = None,
         compression: int = zipfile.ZIP_DEFLATED) -> Path:
    with zipfile.ZipFile(path, "w", compression) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        if symlink is not None:
            info = zipfile.ZipInfo(symlink)
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zf.writestr(info, "/etc/passwd")
    return path


def _tar(path: Path, members: dict[str, bytes], *, mode: str = "w:gz", link: tuple[str, str] | None = None) -> Path:
    with tarfile.open(path, mode) as tf:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
        if link is not None:
            info = tarfile.TarInfo(link[0])
            info.type, info.linkname = tarfile.SYMTYPE, link[1]
            tf.addfile(info)
    return path


def _archive(kind: str, path: Path, members: dict[str, bytes]) -> Path:
    return _zip(path.with_suffix(".zip"), members) if kind == "zip" else _tar(path.with_suffix(".tgz"), members)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["zip", "tar"])
def test_extracts_members_and_skips_macos_forks(tmp_path: Path, kind: str) -> None:
    src = _archive(kind, tmp_path / "up", {"seq/img/0001.jpg": b"x" * 10, "seq/groundtruth_rect.txt": b"1,2,3,4\n",
                                           "__MACOSX/seq/._0001.jpg": b"fork"})
    out = extract_archive(src, tmp_path / "out")
    assert (out / "seq" / "img" / "0001.jpg").read_bytes() == b"x" * 10
    assert sorted(p.name for p in out.iterdir()) == ["seq"]


@pytest.mark.parametrize("kind", ["zip", "tar"])
@pytest.mark.parametrize(
    ("name", "problem"),
    [("../evil.txt", "escapes"), ("a/../../evil.txt", "escapes"), ("/etc/evil", "absolute"), ("C:/evil", "absolute"),
     ("..\\evil.txt", "escapes"), ("seq/inner.zip", "is itself an archive"), ("seq/x.tar.gz", "is itself an archive")],
)
def test_refuses_unsafe_members_before_writing(tmp_path: Path, kind: str, name: str, problem: str) -> None:
    src = _archive(kind, tmp_path / "up", {"ok.txt": b"1", name: b"2"})
    with pytest.raises(ArchiveError, match=f"^shown.zip: member .*{problem}"):
        extract_archive(src, tmp_path / "out", shown_as="shown.zip")
    assert not (tmp_path / "out").exists()  # checked before anything is written
    assert not (tmp_path / "evil.txt").exists()


def test_refuses_links(tmp_path: Path) -> None:
    with pytest.raises(ArchiveError, match="symbolic link"):
        extract_archive(_zip(tmp_path / "a.zip", {"a.txt": b"1"}, symlink="link"), tmp_path / "out")
    with pytest.raises(ArchiveError, match="is a link"):
        extract_archive(_tar(tmp_path / "a.tgz", {"a.txt": b"1"}, link=("link", "/etc/passwd")), tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["zip", "tar"])
def test_limits_on_count_and_size(tmp_path: Path, kind: str) -> None:
    many = _archive(kind, tmp_path / "many", {f"f{i}.txt": b"1" for i in range(12)})
    with pytest.raises(ArchiveError, match="more than 10 members"):
        extract_archive(many, tmp_path / "a", limits=ArchiveLimits(max_members=10))
    noise = random.Random(0).randbytes(2 << 20)  # 2 MiB that does not compress
    big = _archive(kind, tmp_path / "big", {"a.bin": noise})
    with pytest.raises(ArchiveError, match="uncompressed size exceeds 1 MiB"):
        extract_archive(big, tmp_path / "b", limits=ArchiveLimits(max_total_mb=1.0))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.parametrize("kind", ["zip", "tar"])
def test_a_bomb_is_refused_from_its_headers(tmp_path: Path, kind: str) -> None:
    """8 MiB of zeros in an ~8 KiB archive: refused on the ratio, before a byte is written."""
    bomb = _archive(kind, tmp_path / "bomb", {"seq/zeros.bin": bytes(8 << 20)})
    assert bomb.stat().st_size < 1 << 20
    with pytest.raises(ArchiveError, match="expands .*treated as a zip bomb"):
        extract_archive(bomb, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_not_an_archive_and_damaged_archives(tmp_path: Path) -> None:
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"this is not a zip")
    with pytest.raises(ArchiveError, match="^up.zip: not a readable archive"):
        extract_archive(junk, tmp_path / "a", shown_as="up.zip")
    src = _zip(tmp_path / "d.zip", {"a.txt": b"hello world " * 1000})
    data = bytearray(src.read_bytes())
    start = data.index(b"a.txt") + 5  # the compressed payload; the central directory is intact
    data[start:start + 40] = b"\xff" * 40
    src.write_bytes(bytes(data))
    with pytest.raises(ArchiveError, match="d.zip: not a readable zip archive"):
        extract_archive(src, tmp_path / "b")
    src.write_bytes(bytes(data[:60]))
    with pytest.raises(ArchiveError, match="not a readable zip archive"):
        extract_archive(src, tmp_path / "c")
    assert not any((tmp_path / n).exists() for n in "abc")
    assert issubclass(ArchiveError, DatasetError)  # the CLI and the web tool show it as one line
