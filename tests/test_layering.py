"""The package layering of CONTRIBUTING.md, checked on the source: what each layer may import."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# tracker/ is the algorithm: numpy, OpenCV, filterpy, numba (CT's kernels only) and the stdlib.
TRACKER_THIRD_PARTY = {"numpy", "cv2", "filterpy", "numba"}
NUMBA_USERS = {"tracker/ct.py"}


def _imports(path: Path) -> set[str]:
    """Top-level module names a file imports (relative imports excluded)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _files(package: str) -> list[Path]:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"no sources under {package}/"
    return files


@pytest.mark.parametrize("path", _files("tracker"), ids=lambda p: p.name)
def test_tracker_imports_only_numpy_opencv_filterpy_numba_and_the_stdlib(path: Path) -> None:
    rel = path.relative_to(ROOT).as_posix()
    foreign = _imports(path) - TRACKER_THIRD_PARTY - set(sys.stdlib_module_names) - {"tracker", "__future__"}
    assert not foreign, f"{rel} imports {sorted(foreign)}"
    if "numba" in _imports(path):
        assert rel in NUMBA_USERS, f"{rel} imports numba; only {sorted(NUMBA_USERS)} may"


@pytest.mark.parametrize("path", _files("tracker"), ids=lambda p: p.name)
def test_tracker_reads_no_files(path: Path) -> None:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    calls = {
        node.func.id if isinstance(node.func, ast.Name) else node.func.attr
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, (ast.Name, ast.Attribute))
    }
    io = calls & {"open", "imread", "imwrite", "read_text", "read_bytes", "load", "loadtxt", "fromfile"}
    assert not io, f"{path.relative_to(ROOT)} calls {sorted(io)}"


@pytest.mark.slow
def test_only_the_session_store_speaks_sql() -> None:
    users = sorted(
        p.relative_to(ROOT).as_posix()
        for package in ("tracker", "sessions", "app")
        for p in _files(package)
        if "sqlite3" in _imports(p)
    )
    assert users, "the session store no longer imports sqlite3: update this test"
    assert all(u.startswith("sessions/store/") for u in users), users


def test_checker_sees_a_forbidden_import(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import viser\nfrom sessions.frames import Frame\nimport numpy as np\n", encoding="utf-8")
    assert _imports(bad) - TRACKER_THIRD_PARTY - set(sys.stdlib_module_names) == {"viser", "sessions"}
