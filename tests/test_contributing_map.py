"""CONTRIBUTING's "Where to find" map names files and definitions that exist, and the package docstring
names the tracker modules that exist: a module moved or a method renamed fails here, not a newcomer."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from tests.conftest import REPO

_TOKEN = re.compile(r"`([^`]+)`")
_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


def _bullets() -> list[str]:
    text = (REPO / "CONTRIBUTING.md").read_text()
    section = text.split("## Where to find", 1)[1].split("\n## ", 1)[0]
    return [b.strip() for b in re.split(r"\n- ", "\n" + section.strip()) if b.strip()]


def _expand(token: str) -> list[str]:
    """``app/web/{a,b}_panel.py`` → both paths."""
    m = re.search(r"\{([^}]+)\}", token)
    if m is None:
        return [token]
    return [out for alt in m.group(1).split(",") for out in _expand(token[: m.start()] + alt + token[m.end():])]


def _paths(bullet: str) -> list[Path]:
    """The files a bullet names; a bare ``x.py`` is in the folder of the last path named before it."""
    out: list[Path] = []
    folder = REPO
    for token in _TOKEN.findall(bullet):
        for t in _expand(token):
            if "/" in t:
                out.append(REPO / t)
                folder = (REPO / t).parent
            elif t.endswith(".py"):
                out.append(folder / t)
    return out


def _defined(path: Path) -> set[str]:
    """Classes, functions, methods and assigned names of a module."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Attribute):
            names.add(node.target.attr)
    return names


BULLETS = _bullets()


def test_the_map_has_the_landmarks_a_newcomer_looks_for() -> None:
    heads = [b.split("**")[1].lower() for b in BULLETS if b.startswith("**")]
    for landmark in ("per-frame step", "table 1", "panel", "store", "dask engine", "param"):
        assert any(landmark in h for h in heads), f"CONTRIBUTING's map has no entry for {landmark!r}: {heads}"


@pytest.mark.parametrize("bullet", BULLETS, ids=[b.split("**")[1] if "**" in b else b[:20] for b in BULLETS])
def test_every_file_and_name_in_the_map_exists(bullet: str) -> None:
    paths = _paths(bullet)
    assert paths, f"a map entry names no file: {bullet[:80]}"
    missing = [str(p.relative_to(REPO)) for p in paths if not p.exists()]
    assert not missing, f"CONTRIBUTING names files that do not exist: {missing}"
    defined = set().union(*(_defined(p) for p in paths if p.suffix == ".py"))
    # A dotted module path (sessions.annotator.Annotator) names its own file.
    for token in _TOKEN.findall(bullet):
        if _NAME.match(token) and not token.endswith(".py") and token.split(".")[0] in ("tracker", "sessions", "app"):
            parts = token.split(".")
            module = next((REPO.joinpath(*parts[:i]).with_suffix(".py") for i in range(len(parts), 0, -1)
                           if REPO.joinpath(*parts[:i]).with_suffix(".py").exists()), None)
            assert module is not None, f"CONTRIBUTING names a module that does not exist: {token}"
            defined |= _defined(module)
    unknown = [t for t in _TOKEN.findall(bullet) if _NAME.match(t) and not t.endswith(".py")
               and t.split(".")[0] not in ("tracker", "sessions", "app", "ctx")
               and t.split(".")[-1] not in defined]
    assert not unknown, f"CONTRIBUTING names definitions found in none of the entry's files: {unknown}"


def test_the_package_docstring_names_tracker_modules_that_exist() -> None:
    import tracker

    doc = tracker.__doc__ or ""
    named = {t for t in _TOKEN.findall(doc.replace("``", "`")) if re.fullmatch(r"[a-z_]+", t)}
    modules = {p.stem for p in (REPO / "tracker").glob("*.py") if p.stem != "__init__"}
    assert named - modules == set(), f"tracker's docstring names modules that do not exist: {named - modules}"
    assert modules - named == set(), f"tracker's docstring leaves out: {modules - named}"
    assert "numba" in doc
