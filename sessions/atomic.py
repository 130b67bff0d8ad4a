"""Writing a text file atomically: a temp file beside it, fsynced, then renamed over it.

A crash or a full disk never leaves a half-written file, and a reader sees the old file or the new
one. The file gets the permissions a plain ``open(path, "w")`` would (0666 less the umask): mkstemp
creates its temp file 0600, which made exported GT, results files and reports unreadable to anyone else.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: Path | str, text: str, *, newline: str | None = None) -> None:
    """Write ``text`` to ``path`` (parents created). OSError propagates; no temp file is left behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline=newline) as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
