"""DepthTrack / CDTB / VOT-RGBD layout: ``color/00000001.jpg …``, ``depth/00000001.png …`` (16-bit mm),
``groundtruth.txt`` (comma separated ``x,y,w,h``, 0-based; ``nan,nan,nan,nan`` = target absent) and
optional per-frame ``*.tag`` files (``occlusion.tag``, ``out-of-frame.tag`` …, one 0/1 per line).

* Colour and depth are paired by file stem (VOT-RGBD registers depth to colour); a stem present in
  only one folder is an error at open.
* GT lines may be 4 numbers or an 8-number VOT polygon, reduced to its axis-aligned bounding box.
  Frames after the last GT line are UNLABELLED; more GT lines than frames is an error.
* Tags: ``tags[name][i]`` is frame i's flag (name = file stem, e.g. ``occlusion``). A tag file shorter
  than the sequence is read as False for the frames it does not reach (no flag written = not flagged);
  more lines than frames, or a value other than 0/1, is an error.
* An optional ``sequence`` file (VOT's ``key=value`` metadata) supplies ``fps``; otherwise 30.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sessions.errors import DatasetError
from sessions.frames import UNLABELLED, GroundTruth
from sessions.readers._common import (
    CheckedSequence,
    decode_depth_u16,
    depth_units_to_m,
    list_names,
    parse_box_lines,
    read_text_lines,
    require_dir,
)

GT_FILE = "groundtruth.txt"
DEPTH_UNITS_PER_M = 1000.0
"""VOT-RGBD, DepthTrack and CDTB depth PNGs hold millimetres."""
_COLOUR_EXTS = (".jpg", ".jpeg", ".png")


def _stems(folder: Path, exts: tuple[str, ...]) -> dict[str, str]:
    return {Path(n).stem: n for n in list_names(folder) if Path(n).suffix.lower() in exts and not n.startswith(".")}


def read_tag(path: Path, n_frames: int) -> list[bool]:
    lines = read_text_lines(path)
    if len(lines) > n_frames:
        raise DatasetError(path, f"{len(lines)} lines but only {n_frames} frames", line=n_frames + 1)
    flags: list[bool] = []
    for lineno, line in enumerate(lines, start=1):
        v = line.strip()
        if v not in ("0", "1"):
            raise DatasetError(path, f"value {v!r} (expected 0 or 1)", line=lineno)
        flags.append(v == "1")
    return flags + [False] * (n_frames - len(flags))


def read_vot_fps(path: Path) -> float | None:
    """fps from VOT's ``sequence`` metadata file (``fps=30``), if the file and key exist."""
    meta = path / "sequence"
    if not meta.is_file():
        return None
    for lineno, line in enumerate(read_text_lines(meta), start=1):
        key, sep, value = line.partition("=")
        if sep and key.strip() == "fps":
            try:
                fps = float(value)
            except ValueError:
                raise DatasetError(meta, f"fps = {value.strip()!r} (expected a number)", line=lineno) from None
            if not fps > 0:
                raise DatasetError(meta, f"fps = {fps:g} (expected > 0)", line=lineno)
            return fps
    return None


class VOTSequence(CheckedSequence):
    format = "vot"
    gt_origin = 0

    def __init__(self, path: Path | str, name: str | None = None) -> None:
        super().__init__(Path(path), name)
        colour = _stems(require_dir(self.path / "color", "color/"), _COLOUR_EXTS)
        if not colour:
            raise DatasetError(self.path / "color", "no colour images (expected e.g. 00000001.jpg)")
        self._stems = sorted(colour, key=lambda s: (len(s), s))  # numeric order for unpadded names too
        self._colour = [colour[s] for s in self._stems]
        depth_dir = self.path / "depth"
        self._has_depth = depth_dir.is_dir()
        if self._has_depth:
            depth = _stems(depth_dir, (".png",))
            for i, s in enumerate(self._stems):
                if s not in depth:
                    raise DatasetError(depth_dir / f"{s}.png", f"missing (colour frame {colour[s]} has no depth)",
                                       frame=i)
            extra = sorted(set(depth) - set(colour))
            if extra:
                raise DatasetError(depth_dir / depth[extra[0]], "depth frame without a colour frame")
        n = len(self._stems)
        gt_path = self.path / GT_FILE
        boxes = (parse_box_lines(gt_path, read_text_lines(gt_path), n_frames=n, origin=0, field_counts=(4, 8),
                                 allow_nan=True) if gt_path.is_file() else [])
        self._gt: list[GroundTruth] = boxes + [UNLABELLED] * (n - len(boxes))
        self.tags: dict[str, list[bool]] = {p.stem: read_tag(p, n) for p in sorted(self.path.glob("*.tag"))}
        self._fps = read_vot_fps(self.path) or 30.0

    def _colour_file(self, index: int) -> Path:
        return self.path / "color" / self._colour[index]

    def load_depth(self, index: int) -> np.ndarray | None:
        if not self._has_depth:
            return None
        return read_depth_png(self.path / "depth" / f"{self._stems[index]}.png", index, self.image_size)


def read_depth_png(path: Path, frame: int, size_wh: tuple[int, int]) -> np.ndarray:
    """A VOT-layout depth frame (16-bit PNG, mm) as float32 metres, 0.0 = no reading; the one conversion
    the reader and ``ctrack trax`` share, so both hand a tracker the same floats."""
    return depth_units_to_m(decode_depth_u16(path, frame, size_wh), DEPTH_UNITS_PER_M)
