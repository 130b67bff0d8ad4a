"""Format detection from a folder's content (file and folder names only; nothing is decoded).

Rules are checked from most to least specific, so a folder that carries files of two layouts (e.g. a
ctrack export that kept a copy of the source's ``groundtruth.txt``) resolves to the one that owns a
marker file: ``sequence.json`` (ctrack) and ``frames.json`` (Princeton) are unique to their formats.
"""

from __future__ import annotations

from pathlib import Path

from sessions.errors import DatasetError

# What each format's folder looks like, for the error message when nothing matches.
LAYOUTS = {
    "ctrack": "sequence.json, colour/, frames.csv",
    "ptb": "frames.json, rgb/, depth/, <name>.txt",
    "tum": "rgb.txt, depth.txt, rgb/, depth/",
    "vot": "color/, depth/, groundtruth.txt",
    "otb": "img/, groundtruth_rect.txt",
    "uva": "data/NNNNNNNNNN.jpg with _depth.png and _mask.jpg",
}


def detect_format(path: Path | str) -> str:
    """Name of the format of the sequence folder ``path`` (a key of ``sessions.readers.FORMATS``)."""
    p = Path(path)
    if not p.exists():
        raise DatasetError(p, "sequence folder does not exist")
    if not p.is_dir():
        raise DatasetError(p, "not a folder (expected a sequence folder)")

    def has(name: str) -> bool:  # a local shorthand keeps the rules one line each
        return (p / name).exists()

    if has("sequence.json") or (has("colour") and has("frames.csv")):
        # A colour/ + frames.csv folder without sequence.json is a half-written ctrack sequence; the ctrack
        # reader says so, which is more useful than "unrecognised layout".
        return "ctrack"
    if has("frames.json"):
        return "ptb"
    if has("rgb.txt") and has("depth.txt"):
        return "tum"
    if has("color") and (has("groundtruth.txt") or has("depth")):
        return "vot"
    if has("img") and any(p.glob("groundtruth_rect*.txt")):
        return "otb"
    data = p / "data"
    if data.is_dir() and any(data.glob("*_mask.jpg")) and any(data.glob("*_depth.png")):
        return "uva"
    expected = "; ".join(f"{k}: {v}" for k, v in LAYOUTS.items())
    raise DatasetError(p, f"unrecognised sequence layout (expected one of — {expected})")
