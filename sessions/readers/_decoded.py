"""Decoded images kept on disk, found by the bytes of the file they came from.

Decoding a 640×480 RGB-D frame (a JPEG and a 16-bit depth PNG) costs more CPU than the ``rgbd``
tracker spends on it, so whole runs were bound by decoding. A sequence is usually tracked many
times (``table``'s seeds and trackers, ``tune``, the web tool), so each image is decoded once and its
pixels are kept as an ``.npy`` file; reading one back is a copy from the page cache (about 20×
cheaper than the PNG decode, docs/experiments.md).

The key is a SHA-256 of the file's bytes (and the decode flags), not its path or time stamps: a file
changed in place, even within the file system's time-stamp granularity, is a different key, so a
damaged file is always decoded (and reported) afresh, and only images that decoded cleanly are kept.
Hashing the ~100 KB a frame's files hold is ~0.1 ms.

Where and how much: ``$CTRACK_DECODE_CACHE`` (default ``$XDG_CACHE_HOME/ctrack/decoded``, else
``~/.cache/ctrack/decoded``), at most ``$CTRACK_DECODE_CACHE_MB`` megabytes (default 4096; 0 turns
the cache off). Past the budget nothing more is written (what is there is still read); delete the
folder to free it. :func:`disabled` turns it off for a block (``ctrack bench`` measures both ways).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import queue
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

_DEFAULT_MB = 4096.0
STALE_PART_S = 600.0  # a half-written file this old is a killed writer's (writing one takes milliseconds)
_lock = threading.Lock()
_used: dict[Path, int] = {}  # bytes in each cache folder: counted once per process, then added to
_off_everywhere = 0  # disabled() blocks open: the decoder threads a block starts see it too


def folder() -> Path:
    """The cache folder (``$CTRACK_DECODE_CACHE``, else the user's cache directory)."""
    explicit = os.environ.get("CTRACK_DECODE_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ctrack" / "decoded"


def budget_bytes() -> int:
    """``$CTRACK_DECODE_CACHE_MB`` in bytes (default 4096 MB); 0: no cache."""
    return env_bytes("CTRACK_DECODE_CACHE_MB", _DEFAULT_MB)


def env_bytes(name: str, default_mb: float) -> int:
    """An environment variable holding megabytes (``default_mb`` if unset), in bytes; a one-line error if bad."""
    raw = os.environ.get(name, str(default_mb))
    try:
        mb = float(raw)
    except ValueError:
        raise ValueError(f"{name}: expected a number of megabytes, got {raw!r}") from None
    if not mb >= 0:
        raise ValueError(f"{name}: expected >= 0 megabytes, got {raw!r}")
    return int(mb * 2**20)


@contextlib.contextmanager
def disabled() -> Iterator[None]:
    """Neither read nor write the cache inside this block (in every thread while it is open)."""
    global _off_everywhere
    with _lock:
        _off_everywhere += 1
    try:
        yield
    finally:
        with _lock:
            _off_everywhere -= 1


def enabled() -> bool:
    """Whether the cache is read and written here now (not inside :func:`disabled`, budget above 0)."""
    return not _off_everywhere and budget_bytes() > 0


def key(data: np.ndarray, flags: int) -> str:
    """The cache key of a file's bytes decoded with ``cv2.imdecode`` flags ``flags``."""
    return f"{hashlib.sha256(np.ascontiguousarray(data).data).hexdigest()[:40]}-{flags}"


def _path(root: Path, k: str) -> Path:
    return root / k[:2] / f"{k}.npy"


def get(k: str) -> np.ndarray | None:
    """The image stored under ``k``, or None (not stored, unreadable, or the cache is off)."""
    if not enabled():
        return None
    try:
        img = np.load(_path(folder(), k), allow_pickle=False)
    except (OSError, ValueError, EOFError):  # absent, or a file cut short by a full disk
        return None
    return img if isinstance(img, np.ndarray) else None


def put(k: str, img: np.ndarray) -> None:
    """Store a cleanly decoded image under ``k`` if the budget allows, on a writer thread: writing 1.5 MB
    of a frame's pixels costs ~1.7 ms of CPU and, on a busy disk, several ms of waiting that a decoder
    ahead of a tracker should not spend. When the writer is behind, the image is not stored."""
    if _off_everywhere:
        return
    limit = budget_bytes()
    if limit == 0:
        return
    root = folder()
    with _lock:
        if root not in _used:
            _used[root] = _size_of(root)
        if _used[root] + img.nbytes > limit:
            return
        _used[root] += img.nbytes + 128
        writer = _writer()
    try:
        writer.put_nowait((_path(root, k), img))
    except queue.Full:
        with _lock:
            _used[root] -= img.nbytes + 128


_queue: queue.Queue[tuple[Path, np.ndarray] | None] | None = None
_thread: threading.Thread | None = None


def _writer() -> queue.Queue[tuple[Path, np.ndarray] | None]:
    """The writer's queue, starting the thread on first use (call with ``_lock`` held)."""
    global _queue, _thread
    if _queue is None:
        _queue = queue.Queue(maxsize=32)
        _thread = threading.Thread(target=_write_all, args=(_queue,), name="decoded-image writer", daemon=True)
        _thread.start()
    return _queue


def _write_all(q: queue.Queue[tuple[Path, np.ndarray] | None]) -> None:
    while (item := q.get()) is not None:
        _write(*item)


def _write(target: Path, img: np.ndarray) -> None:
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".part-", suffix=".npy")
        try:
            with os.fdopen(fd, "wb") as f:
                np.save(f, np.ascontiguousarray(img), allow_pickle=False)
            os.replace(tmp, target)  # readers see a whole file or none
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError:  # read-only home, full disk: decoding still works, only slower
        return


def flush() -> None:
    """Wait until every image handed to :func:`put` so far is written (at exit, and for tests)."""
    global _queue, _thread
    with _lock:
        q, t = _queue, _thread
        _queue = _thread = None
    if q is not None and t is not None:
        q.put(None)
        t.join()


atexit.register(flush)  # a writer stopped mid-file by the interpreter's exit would leave a .part file


def _size_of(root: Path) -> int:
    """Bytes of the images stored under ``root``; half-written files left by a killed writer are deleted
    (nothing reads them, and they would count against the budget for ever)."""
    total = 0
    now = time.time()
    try:
        for sub in os.scandir(root):
            if sub.is_dir():
                for entry in os.scandir(sub.path):
                    with contextlib.suppress(OSError):
                        st = entry.stat()
                        if not entry.name.startswith(".part-"):
                            total += st.st_size
                        elif now - st.st_mtime > STALE_PART_S:
                            os.unlink(entry.path)
    except OSError:
        return 0
    return total
