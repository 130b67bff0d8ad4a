"""Unpacking a sequence archive (zip or tar) safely: the one routine behind ``ctrack session new
--sequence seq.zip`` and the web tool's upload.

An archive is untrusted: member names may try to escape the target (``../x``, ``/etc/x``, drive
letters), members may be links or devices, headers may promise a small file that decompresses to
gigabytes (a zip bomb), or an archive may hold another archive (which would be unpacked by nobody
and then reported as an unrecognised layout). Every member is checked against :class:`ArchiveLimits`
*before anything is written*; bytes are counted again while writing, and a partial extraction is
removed on any failure, so a refused archive leaves nothing behind.

Errors are :class:`ArchiveError` (a :class:`~sessions.errors.DatasetError`) naming the archive as the
caller shows it (``shown_as``: the uploaded file's name, not the server's copy) and the member.
"""

from __future__ import annotations

import functools
import shutil
import stat
import tarfile
import zipfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO

from sessions.errors import DatasetError
from tracker.params import param, validate

# Members with these endings are archives themselves: refused rather than left packed.
NESTED_ARCHIVE_SUFFIXES = (".zip", ".tar", ".tgz", ".tbz2", ".txz", ".gz", ".bz2", ".xz", ".zst", ".7z", ".rar")
# What archivers add beside the content (macOS resource forks): skipped, never written.
_JUNK_TOP = "__MACOSX"
_CHUNK = 1 << 20
# Members smaller than this are not held to the compression-ratio limit (a blank text file compresses
# far better than 200x and is harmless).
_RATIO_EXEMPT_BYTES = _CHUNK


@dataclass(frozen=True)
class ArchiveLimits:
    """What one archive may unpack to."""

    max_total_mb: float = param(2048.0, unit="MiB", lo=1.0, hi=65536.0,
                                doc="Uncompressed bytes allowed in total. Larger: bigger sequences, more disk.")
    max_members: int = param(20000, unit="files", lo=1, hi=1_000_000,
                             doc="Members allowed (a 600-frame RGB-D sequence is ~1200 files).")
    max_ratio: float = param(200.0, unit="", lo=1.0, hi=10000.0,
                             doc="Largest uncompressed/compressed size ratio (per zip member, and for the whole "
                                 "archive); above it the archive is treated as a zip bomb.")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def max_total_bytes(self) -> int:
        return int(self.max_total_mb * 1024 * 1024)


class ArchiveError(DatasetError):
    """An archive that cannot be unpacked; the message names the archive (as shown) and the member."""


@dataclass(frozen=True)
class _Member:
    name: str
    rel: PurePosixPath
    is_dir: bool
    size: int
    open: Callable[[], AbstractContextManager[IO[bytes]]]


def extract_archive(src: Path | str, dest: Path | str, *, shown_as: str | None = None,
                    limits: ArchiveLimits | None = None) -> Path:
    """Unpack the zip or tar archive ``src`` into the new folder ``dest`` (it must not exist); returns ``dest``.

    Args:
        shown_as: how error messages name the archive (default: ``src``).

    Raises:
        ArchiveError: not an archive, corrupt, an unsafe member (absolute path, ``..``, link, device,
            nested archive) or a limit exceeded. ``dest`` does not exist afterwards in that case.
    """
    src, dest = Path(src), Path(dest)
    shown = Path(shown_as) if shown_as is not None else src
    limits = limits or ArchiveLimits()
    if dest.exists():
        raise ArchiveError(shown, f"target folder {dest.name} already exists")
    try:
        size = src.stat().st_size
        kind = _kind(src)
    except OSError as err:
        raise ArchiveError(shown, f"cannot read the archive ({err.strerror or err})") from None
    if kind is None:
        raise ArchiveError(shown, "not a readable archive (expected .zip, .tar, .tar.gz, .tar.bz2 or .tar.xz)")
    try:
        if kind == "zip":
            with zipfile.ZipFile(src) as zf:
                _write(_checked(_zip_members(zf, shown, limits), shown, size, limits), dest, shown, limits)
        else:
            with tarfile.open(src) as tf:
                members = list(_checked(_tar_members(tf, shown), shown, size, limits))
            # A compressed tar is read front to back: open it again to write what was checked.
            with tarfile.open(src) as tf:
                by_name = {m.name: m for m in members}
                _write(list(_tar_members(tf, shown, keep=by_name)), dest, shown, limits)
    except ArchiveError:
        shutil.rmtree(dest, ignore_errors=True)
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, tarfile.TarError, zlib.error, EOFError, NotImplementedError,
            RuntimeError) as err:
        # RuntimeError: zipfile's "encrypted, password required".
        shutil.rmtree(dest, ignore_errors=True)
        what = "zip" if kind == "zip" else "tar"
        raise ArchiveError(shown, f"not a readable {what} archive ({err})") from None
    except OSError as err:
        shutil.rmtree(dest, ignore_errors=True)
        raise ArchiveError(shown, f"cannot extract ({err.strerror or err})") from None
    except BaseException:
        shutil.rmtree(dest, ignore_errors=True)
        raise
    return dest


def _kind(src: Path) -> str | None:
    with open(src, "rb") as f:
        head = f.read(4)
    # The zip signatures (a local header, or an empty archive's end record) rather than is_zipfile,
    # so a damaged zip is reported as a damaged zip, not as "not an archive".
    if head[:2] == b"PK" and head[2:4] in (b"\x03\x04", b"\x05\x06", b"\x07\x08"):
        return "zip"
    return "tar" if tarfile.is_tarfile(src) else None


def _safe_rel(shown: Path, name: str) -> PurePosixPath:
    p = PurePosixPath(name.replace("\\", "/"))
    if p.is_absolute() or (p.parts and ":" in p.parts[0]):
        raise ArchiveError(shown, f"member {name!r} has an absolute path")
    if ".." in p.parts:
        raise ArchiveError(shown, f"member {name!r} escapes the archive folder ('..')")
    return p


def _zip_members(zf: zipfile.ZipFile, shown: Path, limits: ArchiveLimits) -> Iterator[_Member]:
    for info in zf.infolist():
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise ArchiveError(shown, f"member {info.filename!r} is a symbolic link (not allowed)")
        if (info.compress_size and info.file_size > _RATIO_EXEMPT_BYTES
                and info.file_size / info.compress_size > limits.max_ratio):
            raise ArchiveError(shown, f"member {info.filename!r} expands {info.file_size / info.compress_size:.0f}x "
                                      f"(limit {limits.max_ratio:g}x): treated as a zip bomb")
        yield _Member(info.filename, _safe_rel(shown, info.filename), info.is_dir(), info.file_size,
                      functools.partial(zf.open, info))


def _tar_members(tf: tarfile.TarFile, shown: Path, keep: dict[str, _Member] | None = None) -> Iterator[_Member]:
    for m in tf:  # lazily: a bomb is refused before the rest of the stream is decompressed
        if keep is not None and m.name not in keep:
            continue
        if m.issym() or m.islnk():
            raise ArchiveError(shown, f"member {m.name!r} is a link (not allowed: archive the files it points to, "
                                      "'tar --dereference')")
        if not (m.isfile() or m.isdir()):
            raise ArchiveError(shown, f"member {m.name!r} is a device or special file (not allowed)")
        yield _Member(m.name, _safe_rel(shown, m.name), m.isdir(), m.size,
                      functools.partial(_extract, tf, m))


def _extract(tf: tarfile.TarFile, m: tarfile.TarInfo) -> IO[bytes]:
    f = tf.extractfile(m)
    assert f is not None  # extractfile returns None only for non-files, refused above
    return f


def _checked(members: Iterator[_Member], shown: Path, archive_bytes: int, limits: ArchiveLimits) -> list[_Member]:
    """Every member checked against the limits before any is written."""
    out: list[_Member] = []
    total = 0
    for m in members:
        if m.rel.parts and m.rel.parts[0] == _JUNK_TOP:
            continue
        if len(out) >= limits.max_members:
            raise ArchiveError(shown, f"more than {limits.max_members} members (the limit)")
        if not m.is_dir and m.name.lower().endswith(NESTED_ARCHIVE_SUFFIXES):
            raise ArchiveError(shown, f"member {m.name!r} is itself an archive (nested archives are not unpacked: "
                                      "archive the sequence folder itself)")
        total += m.size
        if total > limits.max_total_bytes:
            raise ArchiveError(shown, f"uncompressed size exceeds {limits.max_total_mb:g} MiB (the limit)")
        if total > _RATIO_EXEMPT_BYTES and total > limits.max_ratio * max(archive_bytes, 1):
            raise ArchiveError(shown, f"expands more than {limits.max_ratio:g}x its {archive_bytes} bytes "
                                      f"(at member {m.name!r}): treated as a zip bomb")
        out.append(m)
    return out


def _write(members: list[_Member], dest: Path, shown: Path, limits: ArchiveLimits) -> None:
    dest.mkdir(parents=True)
    root = dest.resolve()
    written = 0
    for m in members:
        target = (dest / m.rel).resolve()
        if target != root and root not in target.parents:
            raise ArchiveError(shown, f"member {m.name!r} escapes the archive folder")
        if m.is_dir:
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        with m.open() as f, open(target, "wb") as out:
            # Counted again: a header is only a promise.
            while chunk := f.read(_CHUNK):
                written += len(chunk)
                if written > limits.max_total_bytes:
                    raise ArchiveError(shown, f"uncompressed size exceeds {limits.max_total_mb:g} MiB (the limit)")
                out.write(chunk)

