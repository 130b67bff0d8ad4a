"""ctrack's own sequence layout: the writer (used by the synthetic generator and the session store) and its reader.

Layout::

    DIR/sequence.json   {"format": "ctrack", "version": 1, "name", "fps", "width", "height", "frames",
                         "has_depth", "colour_ext": ".jpg"|".png", "source": {...free-form provenance...}}
    DIR/colour/000000.jpg …   6-digit 0-based frame index
    DIR/depth/000000.png …    16-bit PNG, millimetres, 0 = no reading (only if has_depth)
    DIR/frames.csv            frame,timestamp_s,state,x,y,w,h,occluded,out_of_view

``state`` is box|absent|unlabelled; x,y,w,h are 0-based float pixels (empty unless box); ``occluded`` is
the fraction 0..1 of the target hidden (empty if unknown); ``out_of_view`` is 0/1.

Every file is written to a temporary name and renamed into place, and ``sequence.json`` is written
last: a folder without it is a half-written sequence, which the reader reports as such instead of
reading a prefix of it. Writing is deterministic (same frames → same bytes): fixed encoder settings,
floats written with ``repr`` (shortest exact round-trip), JSON with a fixed key order.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sessions.errors import DatasetError
from sessions.frames import ABSENT, UNLABELLED, Frame, GroundTruth, GTState
from sessions.readers._common import (
    CheckedSequence,
    decode_depth_u16,
    depth_units_to_m,
    list_names,
    read_json_object,
    read_text_lines,
    require_dir,
    shown_value,
)

FORMAT_VERSION = 1
CSV_HEADER = ("frame", "timestamp_s", "state", "x", "y", "w", "h", "occluded", "out_of_view")
COLOUR_EXTS = (".jpg", ".png")
DEFAULT_JPEG_QUALITY = 95
# zlib level for PNGs (depth, and colour when PNG is chosen): lossless either way, 3 is a size/speed middle.
PNG_COMPRESSION = 3
# uint16 millimetres hold at most 65.535 m; Kinect-type sensors read < 10 m, so more is a caller bug.
MAX_DEPTH_M = 65.535
_FRAME_FILE = re.compile(r"^\d{6}\.(jpg|png)$")
# Bounds that keep a damaged sequence.json from passing as a size: JPEG and PNG sides are at most 65535 px
# here (JPEG's own limit); the 6-digit frame names allow a million frames.
_MAX_SIDE, _MAX_FRAMES, _MAX_FPS = 65535, 1_000_000, 10_000
_META_KEYS: dict[str, type | tuple[type, ...]] = {
    "format": str, "version": int, "name": str, "fps": (int, float), "width": int, "height": int,
    "frames": int, "has_depth": bool, "colour_ext": str, "source": dict,
}


@dataclass(frozen=True)
class FrameFlags:
    """Per-frame annotation flags beyond the box.

    ``occluded``: fraction 0..1 of the target hidden by something in front of it, ``None`` if unknown.
    ``out_of_view``: the target is outside the image (partly or wholly, as the writer decided).
    """

    occluded: float | None = None
    out_of_view: bool = False

    def __post_init__(self) -> None:
        if self.occluded is not None and not (math.isfinite(self.occluded) and 0.0 <= self.occluded <= 1.0):
            raise ValueError(f"FrameFlags.occluded: expected a fraction in [0, 1] or None, got {self.occluded}")


UNKNOWN_FLAGS = FrameFlags()


def frame_file(index: int, ext: str) -> str:
    return f"{index:06d}{ext}"


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _encode(img: np.ndarray, ext: str, jpeg_quality: int) -> bytes:
    if ext == ".jpg":
        # Baseline, non-optimised, no progressive: the fixed settings make the bytes reproducible.
        params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality, cv2.IMWRITE_JPEG_OPTIMIZE, 0, cv2.IMWRITE_JPEG_PROGRESSIVE, 0]
    else:
        params = [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise ValueError(f"cv2.imencode failed for a {img.shape} {img.dtype} image as {ext}")
    return buf.tobytes()


def depth_m_to_mm_u16(depth_m: np.ndarray, frame: int) -> np.ndarray:
    """float32 metres (0 = no reading) → uint16 millimetres, rounded to nearest."""
    if not np.all(np.isfinite(depth_m)):
        raise ValueError(f"frame {frame}: depth has NaN/inf (the convention is 0.0 = no reading)")
    lo, hi = float(depth_m.min()), float(depth_m.max())
    if lo < 0.0 or hi > MAX_DEPTH_M:
        raise ValueError(f"frame {frame}: depth range {lo:g}..{hi:g} m outside 0..{MAX_DEPTH_M} m")
    return np.rint(depth_m.astype(np.float64) * 1000.0).astype(np.uint16)


def _fmt(v: float) -> str:
    return repr(float(v))


def _csv_row(pos: int, frame: Frame, flags: FrameFlags) -> list[str]:
    gt = frame.gt
    box = ["", "", "", ""] if gt.box_xywh is None else [_fmt(v) for v in gt.box_xywh]
    occ = "" if flags.occluded is None else _fmt(flags.occluded)
    return [str(pos), _fmt(frame.timestamp_s), gt.state.value, *box, occ, "1" if flags.out_of_view else "0"]


def write_sequence(
    out_dir: Path | str,
    name: str,
    fps: float,
    frames: Iterable[Frame],
    flags: Iterable[FrameFlags] | None = None,
    source: dict[str, Any] | None = None,
    *,
    colour_ext: str = ".jpg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    overwrite: bool = False,
) -> Path:
    """Write frames (streamed: one frame in memory at a time) as a ctrack sequence folder; returns ``out_dir``.

    Frames are renumbered 0.. in iteration order; their timestamps and GT are written as given. ``flags``
    (one per frame, same order) default to unknown occlusion / in view. The folder's size and whether it
    has depth are taken from the first frame; every later frame must match.

    Args:
        out_dir: the sequence folder itself (created if missing).
        fps: nominal frame rate, frames/s (> 0).
        source: free-form JSON-serialisable provenance (generator name, seed, original dataset path, ...).
        colour_ext: ".jpg" (quality ``jpeg_quality``) or ".png" (lossless).
        overwrite: replace an existing complete sequence in ``out_dir``; without it that is an error.
    """
    out = Path(out_dir)
    if colour_ext not in COLOUR_EXTS:
        raise ValueError(f"colour_ext: expected one of {COLOUR_EXTS}, got {colour_ext!r}")
    if not (1 <= jpeg_quality <= 100):
        raise ValueError(f"jpeg_quality: expected 1..100, got {jpeg_quality}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive number, got {fps}")
    source = {} if source is None else source
    source_json = json.dumps(source)  # fail before writing anything if it is not serialisable
    meta_path = out / "sequence.json"
    if meta_path.exists():
        if not overwrite:
            raise FileExistsError(f"{meta_path}: a sequence already exists here (pass overwrite=True to replace it)")
        # Remove the marker first: while we rewrite, the folder reads as incomplete, never as the old sequence.
        meta_path.unlink()
    files = _FrameFiles(out, colour_ext, jpeg_quality)
    flag_iter: Iterator[FrameFlags] = iter(flags) if flags is not None else iter(())
    n = 0
    csv_tmp = out / ".frames.csv.tmp"
    try:
        with open(csv_tmp, "w", newline="", encoding="utf-8") as fcsv:
            writer = csv.writer(fcsv, lineterminator="\n")
            writer.writerow(CSV_HEADER)
            for pos, frame in enumerate(frames):
                fl = next(flag_iter, None) if flags is not None else UNKNOWN_FLAGS
                if fl is None:
                    raise ValueError(f"flags: ran out at frame {pos} (expected one FrameFlags per frame)")
                files.write(pos, frame)
                writer.writerow(_csv_row(pos, frame, fl))
                n = pos + 1
        if flags is not None and next(flag_iter, None) is not None:
            raise ValueError(f"flags: more entries than the {n} frames")
        if files.size_wh is None:
            raise ValueError("frames: expected at least one frame")
    except BaseException:
        # A failed write leaves no half-written frames.csv behind (the frame files are harmless without it).
        csv_tmp.unlink(missing_ok=True)
        raise
    os.replace(csv_tmp, out / "frames.csv")
    files.remove_stale(n)
    meta = {
        "format": "ctrack", "version": FORMAT_VERSION, "name": name, "fps": float(fps),
        "width": files.size_wh[0], "height": files.size_wh[1], "frames": n, "has_depth": files.has_depth,
        "colour_ext": colour_ext, "source": json.loads(source_json),
    }
    _atomic_write_bytes(meta_path, (json.dumps(meta, indent=2) + "\n").encode("utf-8"))
    return out


class _FrameFiles:
    """The colour/ and depth/ side of one write: checks each frame against frame 0 and writes its files."""

    def __init__(self, out: Path, colour_ext: str, jpeg_quality: int) -> None:
        self.colour_dir, self.depth_dir = out / "colour", out / "depth"
        self.colour_dir.mkdir(parents=True, exist_ok=True)
        self.colour_ext, self.jpeg_quality = colour_ext, jpeg_quality
        self.size_wh: tuple[int, int] | None = None
        self.has_depth = False

    def write(self, pos: int, frame: Frame) -> None:
        img = frame.colour_bgr
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"frame {pos}: colour must be H×W×3 uint8 BGR, got {img.shape} {img.dtype}")
        h, w = img.shape[:2]
        if self.size_wh is None:
            self.size_wh, self.has_depth = (w, h), frame.depth_m is not None
            if self.has_depth:
                self.depth_dir.mkdir(exist_ok=True)
        elif (w, h) != self.size_wh:
            raise ValueError(f"frame {pos}: colour is {w}x{h}, frame 0 is {self.size_wh[0]}x{self.size_wh[1]}")
        if (frame.depth_m is not None) != self.has_depth:
            raise ValueError(f"frame {pos}: depth {'missing' if self.has_depth else 'present'} but frame 0 differs")
        if frame.depth_m is not None and frame.depth_m.shape != (h, w):
            raise ValueError(f"frame {pos}: depth is {frame.depth_m.shape[::-1]}, colour is {w}x{h}")
        _atomic_write_bytes(self.colour_dir / frame_file(pos, self.colour_ext),
                            _encode(img, self.colour_ext, self.jpeg_quality))
        if frame.depth_m is not None:
            mm = depth_m_to_mm_u16(frame.depth_m, pos)
            _atomic_write_bytes(self.depth_dir / frame_file(pos, ".png"), _encode(mm, ".png", self.jpeg_quality))

    def remove_stale(self, n: int) -> None:
        """Delete frame files left from an earlier, longer (or other-extension, or with-depth) write into
        the same folder. Only 6-digit frame names are touched, so unrelated files a user put there survive."""
        _remove_stale(self.colour_dir, {frame_file(i, self.colour_ext) for i in range(n)})
        if self.depth_dir.is_dir():
            _remove_stale(self.depth_dir, {frame_file(i, ".png") for i in range(n)} if self.has_depth else set())
            if not self.has_depth and not any(self.depth_dir.iterdir()):
                self.depth_dir.rmdir()


def _remove_stale(folder: Path, keep: set[str]) -> None:
    for entry in os.listdir(folder):
        if _FRAME_FILE.match(entry) and entry not in keep:
            (folder / entry).unlink()


def read_meta(path: Path) -> dict[str, Any]:
    """Parse and check ``sequence.json``."""
    meta_path = path / "sequence.json"
    if not meta_path.is_file():
        if (path / "colour").is_dir() or (path / "frames.csv").exists() or (path / ".frames.csv.tmp").exists():
            raise DatasetError(meta_path, "missing: the ctrack sequence is incomplete (written last, so the write "
                                          "was interrupted or is still running)")
        raise DatasetError(meta_path, "missing (expected a ctrack sequence folder)")
    meta = read_json_object(meta_path, "missing (expected a ctrack sequence folder)")
    for key, typ in _META_KEYS.items():
        if key not in meta:
            raise DatasetError(meta_path, f"missing key {key!r}")
        val = meta[key]
        # bool is an int subclass; keep "frames": true from passing as 1.
        if not isinstance(val, typ) or (typ is int and isinstance(val, bool)):
            raise DatasetError(meta_path, f"key {key!r} = {val!r} (expected {_type_name(typ)})")
    if meta["format"] != "ctrack":
        raise DatasetError(meta_path, f"format {meta['format']!r} (expected 'ctrack')")
    if meta["version"] != FORMAT_VERSION:
        raise DatasetError(meta_path, f"version {meta['version']} (this reader reads version {FORMAT_VERSION})")
    if meta["colour_ext"] not in COLOUR_EXTS:
        raise DatasetError(meta_path, f"colour_ext {meta['colour_ext']!r} (expected one of {COLOUR_EXTS})")
    for key, most in (("width", _MAX_SIDE), ("height", _MAX_SIDE), ("frames", _MAX_FRAMES)):
        if not 0 < meta[key] <= most:
            raise DatasetError(meta_path, f"{key} = {shown_value(meta[key])} (expected 1..{most})")
    # fps may be a JSON integer too big for a float: compare before converting.
    if not (0 < meta["fps"] <= _MAX_FPS and math.isfinite(meta["fps"])):
        raise DatasetError(meta_path, f"fps = {shown_value(meta['fps'])} (expected > 0, at most {_MAX_FPS})")
    return meta


def _type_name(typ: type | tuple[type, ...]) -> str:
    return "number" if isinstance(typ, tuple) else typ.__name__


def _parse_float(csv_path: Path, lineno: int, field: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DatasetError(csv_path, f"{field} = {text!r} (expected a number)", line=lineno) from None
    if not math.isfinite(v):
        raise DatasetError(csv_path, f"{field} = {text!r} (expected a finite number)", line=lineno)
    return v


def read_frames_csv(csv_path: Path, n_frames: int) -> tuple[list[float], list[GroundTruth], list[FrameFlags]]:
    lines = read_text_lines(csv_path)
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    if not rows or tuple(rows[0]) != CSV_HEADER:
        raise DatasetError(csv_path, f"header {rows[0] if rows else ''} (expected {','.join(CSV_HEADER)})", line=1)
    body = rows[1:]
    if len(body) != n_frames:
        raise DatasetError(
            csv_path, f"{len(body)} frame rows but sequence.json says {n_frames} frames",
            line=min(len(body), n_frames) + 2,
        )
    stamps: list[float] = []
    gts: list[GroundTruth] = []
    flags: list[FrameFlags] = []
    for i, row in enumerate(body):
        lineno = i + 2
        if len(row) != len(CSV_HEADER):
            raise DatasetError(csv_path, f"{len(row)} fields (expected {len(CSV_HEADER)})", line=lineno)
        frame_s, ts_s, state_s, x, y, w, h, occ_s, oov_s = row
        if frame_s != str(i):
            raise DatasetError(csv_path, f"frame = {frame_s!r} (expected {i}: rows in frame order)", line=lineno)
        stamps.append(_parse_float(csv_path, lineno, "timestamp_s", ts_s))
        try:
            state = GTState(state_s)
        except ValueError:
            raise DatasetError(csv_path, f"state = {state_s!r} (expected box|absent|unlabelled)", line=lineno) from None
        if state is GTState.BOX:
            bx, by, bw, bh = (_parse_float(csv_path, lineno, n, t) for n, t in zip("xywh", (x, y, w, h), strict=True))
            if bw <= 0 or bh <= 0:
                raise DatasetError(csv_path, f"width {bw:g}, height {bh:g} (expected both > 0)", line=lineno)
            gts.append(GroundTruth.box(bx, by, bw, bh))
        else:
            if any((x, y, w, h)):
                raise DatasetError(csv_path, f"state {state_s} with box fields (expected them empty)", line=lineno)
            gts.append(ABSENT if state is GTState.ABSENT else UNLABELLED)
        occ = None if occ_s == "" else _parse_float(csv_path, lineno, "occluded", occ_s)
        if occ is not None and not 0.0 <= occ <= 1.0:
            raise DatasetError(csv_path, f"occluded = {occ_s} (expected a fraction 0..1 or empty)", line=lineno)
        if oov_s not in ("0", "1"):
            raise DatasetError(csv_path, f"out_of_view = {oov_s!r} (expected 0 or 1)", line=lineno)
        flags.append(FrameFlags(occluded=occ, out_of_view=oov_s == "1"))
    return stamps, gts, flags


class CtrackSequence(CheckedSequence):
    """Reader for ctrack's own layout (see the module docstring). ``flags[i]`` is frame i's FrameFlags."""

    format = "ctrack"
    gt_origin = 0

    def __init__(self, path: Path | str, name: str | None = None) -> None:
        path = Path(path)
        require_dir(path, "sequence")
        self.meta = read_meta(path)
        super().__init__(path, name or self.meta["name"])
        n = self.meta["frames"]
        self._size_wh = (self.meta["width"], self.meta["height"])
        self._ext = self.meta["colour_ext"]
        self._stamps, self._gt, self.flags = read_frames_csv(path / "frames.csv", n)
        self.source: dict[str, Any] = self.meta["source"]
        self._fps = float(self.meta["fps"])
        self._has_depth = bool(self.meta["has_depth"])
        self._check_files(path / "colour", self._ext)
        if self.meta["has_depth"]:
            self._check_files(path / "depth", ".png")

    def _check_files(self, folder: Path, ext: str) -> None:
        names = list_names(folder)
        for i in range(self.meta["frames"]):
            if frame_file(i, ext) not in names:
                raise DatasetError(folder / frame_file(i, ext), "missing (sequence.json lists this frame)", frame=i)

    def timestamp(self, index: int) -> float:
        return self._stamps[index]

    def _colour_file(self, index: int) -> Path:
        return self.path / "colour" / frame_file(index, self._ext)

    def load_depth(self, index: int) -> np.ndarray | None:
        if not self.has_depth:
            return None
        raw = decode_depth_u16(self.path / "depth" / frame_file(index, ".png"), index, self.image_size)
        return depth_units_to_m(raw, 1000.0)
