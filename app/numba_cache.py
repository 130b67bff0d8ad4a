"""Where numba keeps CT's compiled kernels, decided before anything imports numba.

``tracker/ct.py`` compiles its two kernels with ``cache=True``. numba caches next to the source
(``tracker/__pycache__``) or in ``~/.cache/numba``; a user who can write neither — any user but the
one who installed ctrack, when their home is not writable (a service account, ``nobody``, a
read-only home) — got ``cannot cache function '_features': no locator available`` from every command,
even ``ctrack track --help``. The tracker knows nothing of files, so the choice is made here, in the
CLI's entry point: if the source tree's cache folder is not writable, ``NUMBA_CACHE_DIR`` is set to a
private per-user folder (``$XDG_CACHE_HOME/ctrack/numba``, else ``~/.cache/ctrack/numba``, else
``<tmp>/ctrack-numba-<uid>``), and failing all of those, to a fresh temporary folder for this run,
with a one-line notice. A ``NUMBA_CACHE_DIR`` the user set is left alone.
"""

from __future__ import annotations

import importlib.util
import os
import stat
import tempfile
from collections.abc import MutableMapping
from pathlib import Path

ENV = "NUMBA_CACHE_DIR"


def configure(environ: MutableMapping[str, str] = os.environ) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` in ``environ`` where numba's own choice would fail; returns the notice
    to print when only a throw-away folder could be had, else None."""
    if environ.get(ENV):
        return None
    spec = importlib.util.find_spec("tracker")  # finds the package without importing it (or numba)
    if spec is None or spec.origin is None or _writable(Path(spec.origin).parent / "__pycache__"):
        return None
    for folder in _candidates(environ):
        if _private_folder(folder):
            environ[ENV] = str(folder)
            return None
    folder = tempfile.mkdtemp(prefix="ctrack-numba-")
    environ[ENV] = folder
    return (f"ctrack: note: no writable cache folder for compiled tracker code; using {folder} for this run "
            f"(set {ENV} to keep it between runs)")


def _candidates(environ: MutableMapping[str, str]) -> list[Path]:
    out = []
    base = environ.get("XDG_CACHE_HOME") or (str(Path(environ["HOME"]) / ".cache") if environ.get("HOME") else "")
    if base:
        out.append(Path(base) / "ctrack" / "numba")
    uid = os.getuid() if hasattr(os, "getuid") else 0
    out.append(Path(tempfile.gettempdir()) / f"ctrack-numba-{uid}")
    return out


def _writable(folder: Path) -> bool:
    """Whether numba could create (or write into) ``folder``."""
    target = folder if folder.exists() else folder.parent
    return target.is_dir() and os.access(target, os.W_OK | os.X_OK)


def _private_folder(folder: Path) -> bool:
    """Create ``folder`` (0700) if needed; True if it is a real folder owned by this user that nobody else
    can write. numba loads pickles from its cache: a folder another user controls must not be used."""
    try:
        folder.mkdir(parents=True, mode=0o700, exist_ok=True)
        st = folder.lstat()
    except OSError:
        return False
    owner_ok = not hasattr(os, "getuid") or st.st_uid == os.getuid()
    return (stat.S_ISDIR(st.st_mode) and owner_ok and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
            and os.access(folder, os.W_OK | os.X_OK))
