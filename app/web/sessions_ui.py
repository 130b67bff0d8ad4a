"""Session creation and export for the web tool: what the Session tab and ``ctrack serve`` start-up do.

Dataset folders offered in the browser come only from the server's configured data roots (listed
on the server; the browser picks from that list, it never sends a path), uploads are received to disk
by :mod:`app.web.zipimport` and unpacked by the store into its import area, and the bundled demo is a
synthetic Kinect scenario written into the data directory the first time it is needed.
"""

from __future__ import annotations

import io
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

from app.web.context import AppContext
from app.web.zipimport import client_facing
from sessions.errors import DatasetError
from sessions.gtio import FORMATS as EXPORT_FORMATS_ALL
from sessions.gtio import export_gt as _export
from sessions.readers import detect_format, open_sequence
from sessions.store import Store, validate_name

DEMO_SESSION = "demo"
DEMO_SCENARIO = "note"
DEMO_FRAMES = 300
# JSON first: the lossless default (OTB, for one, cannot say "absent").
EXPORT_FORMATS = ("json", *(f for f in EXPORT_FORMATS_ALL if f != "json"))
# How deep below a data root dataset folders are looked for (root/benchmark/sequence).
_SCAN_DEPTH = 3


def session_names(ctx: AppContext) -> tuple[str, ...]:
    return tuple(s.name for s in ctx.store.list_sessions())


def _is_sequence(path: Path) -> bool:
    """Whether ``path`` is a sequence that opens: recognised *and* readable (a PTB annotations-only
    folder is recognised, but has no rgb/ to open; it was offered and then refused)."""
    try:
        detect_format(path)
        open_sequence(path)  # ~10 ms: reads the listing and the GT, no image
        return True
    except (DatasetError, OSError, ValueError):
        return False


def dataset_folders(ctx: AppContext) -> tuple[str, ...]:
    """Sequence folders under the configured data roots (relative labels ``root-name/sub/seq``)."""
    out: list[str] = []
    for root in ctx.config.data_roots:
        if not root.is_dir():
            continue
        frontier = [root]
        real_root = root.resolve()
        for _ in range(_SCAN_DEPTH):
            nxt = []
            for d in frontier:
                try:
                    # A symlink leading outside the root is not offered: resolve_dataset refuses it, and
                    # its name would tell the browser about folders it may not open.
                    children = sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")
                                      and p.resolve().is_relative_to(real_root))
                except OSError:
                    continue
                for c in children:
                    if _is_sequence(c):
                        out.append(f"{root.name}/{c.relative_to(root).as_posix()}")
                    else:
                        nxt.append(c)
            frontier = nxt
    return tuple(out)


def resolve_dataset(ctx: AppContext, label: str) -> Path:
    """A label from :func:`dataset_folders` back to its folder; anything else is refused."""
    for root in ctx.config.data_roots:
        prefix = root.name + "/"
        if label.startswith(prefix):
            path = (root / label[len(prefix):]).resolve()
            if root.resolve() in path.parents and path.is_dir():
                return path
    raise ValueError(f"{label!r} is not a dataset folder under the server's data roots")


def _name_for(ctx: AppContext, requested: str, fallback: str) -> str:
    name = requested.strip() or re.sub(r"[^A-Za-z0-9._-]+", "-", fallback).strip("-.")[:48] or "session"
    base, k, taken = name, 2, set(session_names(ctx))
    if requested.strip():
        validate_name(name)
        return name
    while name in taken:
        name, k = f"{base}-{k}", k + 1
    return validate_name(name)


def create_from_folder(ctx: AppContext, name: str, label: str, author: str, *, import_gt: bool = True) -> str:
    """A session on a dataset folder under the data roots; ``import_gt`` starts from the dataset's own GT."""
    path = resolve_dataset(ctx, label)
    name = _name_for(ctx, name, path.name)
    ctx.store.create_session(name, path, import_gt=import_gt, author=author)
    return name


def create_from_zip(
    ctx: AppContext, name: str, filename: str, archive: Path, author: str, *, import_gt: bool = True
) -> str:
    """A session on the uploaded archive ``archive`` (received as ``filename``): the store unpacks it
    into its own import area; errors name files inside the upload, never the server's folders."""
    name = _name_for(ctx, name, Path(filename).stem)
    try:
        ctx.store.import_sequence(name, archive, import_gt=import_gt, author=author)
    except DatasetError as err:
        raise client_facing(err, ctx.store.home, archive, filename) from None
    return name


def scenario_names() -> tuple[str, ...]:
    """Synthetic scenarios the generator offers (empty if the generator cannot be imported)."""
    try:
        from sessions.synthetic import SCENARIOS
    except ImportError:
        return ()
    return tuple(SCENARIOS)


def create_synthetic(ctx: AppContext, name: str, scenario: str, seed: int, frames: int, author: str, *, import_gt: bool = True) -> str:
    """Render a synthetic scenario into ``HOME/synthetic/<scenario>-s<seed>-f<frames>`` and open it."""
    from sessions.synthetic import write_scenario

    name = _name_for(ctx, name, f"{scenario}-{seed}")
    out = ctx.store.home / "synthetic" / f"{scenario}-s{seed}-f{frames}"
    if not out.is_dir():
        write_scenario(scenario, out, seed=seed, frames=frames)
    ctx.store.create_session(name, out, import_gt=import_gt, author=author)
    return name


def ensure_demo(store: Store) -> str:
    """The bundled demo session (a synthetic ``note`` scenario), created on first use."""
    from sessions.synthetic import write_scenario

    if DEMO_SESSION in {s.name for s in store.list_sessions()}:
        return DEMO_SESSION
    out = store.home / "synthetic" / f"{DEMO_SCENARIO}-s0-f{DEMO_FRAMES}"
    if not out.is_dir():
        write_scenario(DEMO_SCENARIO, out, seed=0, frames=DEMO_FRAMES)
    store.create_session(DEMO_SESSION, out, import_gt=True, author="ctrack serve")
    return DEMO_SESSION


def ensure_sequence_session(store: Store, sequence: Path, name: str | None) -> str:
    """``--sequence DIR``: the session on that folder (named after it unless ``--session`` is given)."""
    path = sequence.resolve()
    for s in store.list_sessions():
        if s.info is not None and Path(s.info.sequence_path) == path and (name is None or s.name == name):
            return s.name
    name = name or re.sub(r"[^A-Za-z0-9._-]+", "-", path.name).strip("-.")[:48] or "sequence"
    store.create_session(name, path, import_gt=True, author="ctrack serve")
    return name


@dataclass(frozen=True)
class Export:
    """One export from the UI: what the browser downloads, where the server wrote it, and what the
    format could not hold (the store exporter's notes, e.g. flags OTB/PTB have no field for)."""

    filename: str
    data: bytes
    path: Path
    notes: tuple[str, ...]
    summary: str = ""  # how many frames it covers, how many unlabelled (ExportReport.summary)


def export_gt(ctx: AppContext, fmt: str) -> Export:
    """Write the session's GT under ``HOME/exports/`` and return it for download.

    VOT is a folder (``groundtruth.txt`` plus the ``occlusion.tag`` / ``out-of-frame.tag`` files that
    hold the flags), written to ``HOME/exports/<session>-vot/`` so sessions never share tag files,
    and downloaded as one zip; the other formats are one file each.
    """
    if ctx.session_name is None:
        raise ValueError("no session is open")
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {', '.join(EXPORT_FORMATS)}")
    out = ctx.store.home / "exports"
    stem = f"{ctx.session_name}-{fmt}"
    path = out / stem / "groundtruth.txt" if fmt == "vot" else out / f"{stem}.{'json' if fmt == 'json' else 'txt'}"
    path.parent.mkdir(parents=True, exist_ok=True)
    report = _export(ctx.store, ctx.session_name, path, fmt)
    if len(report.files) == 1:
        return Export(path.name, path.read_bytes(), path, report.notes, report.summary())
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in report.files:
            zf.write(f, f"{stem}/{f.name}")
    return Export(f"{stem}.zip", buf.getvalue(), path.parent, report.notes, report.summary())
