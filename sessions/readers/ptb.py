"""Princeton RGB-D Tracking Benchmark (Song & Xiao, ICCV 2013) sequences.

Layout: ``rgb/r-<imageTimestamp>-<imageFrameID>.png``, ``depth/d-<depthTimestamp>-<depthFrameID>.png``,
``frames.json`` (per-frame timestamps and ids), ``<name>.txt`` (GT, ``x,y,w,h,k``) and ``init.txt``.

* The frame list comes from the frames.json arrays, not from a directory listing: the Kinect driver
  repeated ids (``imageFrameID`` 1,3,3,5,5 …), so several frames reuse one file and the folder holds
  fewer files than frames. Colour and depth of frame i are paired by index i in frames.json.
* GT: ``NaN,NaN,NaN,NaN,k`` = target ABSENT (absent or fully occluded). Column 5 is ignored: on NaN
  rows it repeats the last labelled frame's number, so the line number is the frame index. Frames
  after the last GT line (bear_front: 282–295) are UNLABELLED. The pixel origin is not stated by the
  benchmark; the boxes are used as 0-based (``gt_origin = 0``).
* Initial box: ``first_box()`` is GT row 1 (as for every other format), because the evaluation scores
  against the GT rows and a tracker started from a box that differs from the frame-0 GT (init.txt
  differs from row 1 in 4 of the 5 public validation sequences) is penalised for the annotator's
  disagreement, not its own error. ``init_box`` (init.txt) is kept for reproducing PTB's own protocol,
  where test-set trackers only get init.txt; when a sequence has no GT file, ``first_box()`` falls back
  to it.
* Depth: Kinect v1 millimetres stored rotated left by 3 bits; decoded with
  ``mm = ((raw >> 3) | (raw << 13)) & 0xFFFF``. Some redistributed copies are already un-rotated
  (DS-KCF's ``noBitShift``). See :func:`looks_rotated` for how that is decided.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sessions.errors import DatasetError
from sessions.frames import UNLABELLED, GroundTruth
from sessions.readers._common import (
    CheckedSequence,
    decode_depth_u16,
    depth_units_to_m,
    list_names,
    parse_box_lines,
    read_json_object,
    read_text_lines,
    require_dir,
    shown_value,
)
from tracker.types import BoxXYWH

# Plausible indoor Kinect v1 depth after decoding, mm (the sensor reads ~0.5–8 m).
PLAUSIBLE_MM = (500, 8000)
_ARRAYS = ("imageTimestamp", "imageFrameID", "depthTimestamp", "depthFrameID")
# Largest timestamp (µs) or frame id accepted: ~292,000 years of microseconds, and what int64 holds.
_MAX_ID = 2**63 - 1


def unrotate_kinect(raw: np.ndarray) -> np.ndarray:
    """16-bit circular right-rotate by 3 (PTB/SUN3D's ``bitor(bitshift(d,-3), bitshift(d,16-3))``)."""
    r = raw.astype(np.uint16)
    return (r >> np.uint16(3)) | (r << np.uint16(13))


def plausible_fraction(mm: np.ndarray) -> float:
    """Fraction of the non-zero pixels inside PLAUSIBLE_MM (0.0 when there is no reading at all)."""
    valid = mm[mm > 0]
    if valid.size == 0:
        return 0.0
    return float(np.count_nonzero((valid >= PLAUSIBLE_MM[0]) & (valid <= PLAUSIBLE_MM[1])) / valid.size)


def looks_rotated(raw: np.ndarray) -> bool:
    """Whether a raw depth frame is stored rotated: the reading (rotated or as-is) that puts more pixels
    in the plausible 500–8000 mm range wins; ties (e.g. an all-zero frame) go to rotated, PTB's own format.

    Why this separates the two cleanly: a rotated file stores mm·8 for mm < 8192, so read as-is its values
    are 4000–64000 (mostly implausible), while an un-rotated file decoded again moves its low 3 bits to the
    top, giving values ≥ 8192 whenever they are non-zero, or mm/8 < 1000 otherwise.
    """
    return plausible_fraction(unrotate_kinect(raw)) >= plausible_fraction(raw)


@dataclass(frozen=True)
class PTBAnnotations:
    """The text side of a PTB sequence (no image is touched): what the reader builds its frame list from."""

    rgb_files: list[str]
    depth_files: list[str]
    image_timestamps_us: list[int]
    ground_truth: list[GroundTruth]
    n_gt_lines: int
    init_box: BoxXYWH | None
    gt_file: Path | None
    K: np.ndarray | None
    """3×3 colour intrinsics from frames.json (fx, fy, cx, cy in px); None if the file has none."""


def _int_array(meta: dict[str, Any], key: str, n: int, path: Path) -> list[int]:
    arr = meta.get(key)
    if not isinstance(arr, list):
        raise DatasetError(path, f"key {key!r} missing or not an array")
    if len(arr) != n:
        raise DatasetError(path, f"{key} has {len(arr)} entries but length = {shown_value(n)} (expected equal)")
    out = []
    for i, v in enumerate(arr):
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        # The range check on the int itself: math.isfinite(10**400) raises OverflowError.
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= _MAX_ID:
            raise DatasetError(path, f"{key}[{i}] = {shown_value(v)} (expected an integer 0..{_MAX_ID})", frame=i)
        out.append(v)
    return out



def _gt_file(path: Path) -> Path | None:
    named = path / f"{path.name}.txt"
    if named.is_file():
        return named
    # A renamed folder keeps its GT file under the original sequence name: accept the single candidate.
    others = [p for p in path.glob("*.txt") if p.name != "init.txt"]
    return others[0] if len(others) == 1 else None


def read_ptb_annotations(path: Path | str) -> PTBAnnotations:
    """Parse frames.json, the GT file and init.txt of a PTB folder (images not needed)."""
    path = Path(path)
    meta_path = path / "frames.json"
    meta = read_json_object(meta_path, "missing (expected PTB's per-frame sync file)")
    n = meta.get("length")
    if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
        raise DatasetError(meta_path, f"length = {shown_value(n)} (expected a positive integer)")
    its, iid, dts, did = (_int_array(meta, k, n, meta_path) for k in _ARRAYS)
    rgb = [f"r-{t}-{i}.png" for t, i in zip(its, iid, strict=True)]
    depth = [f"d-{t}-{i}.png" for t, i in zip(dts, did, strict=True)]

    gt_path = _gt_file(path)
    if gt_path is not None:
        boxes = parse_box_lines(gt_path, read_text_lines(gt_path), n_frames=n, origin=0, field_counts=(4, 5),
                                allow_nan=True)
    else:
        boxes = []
    init_path = path / "init.txt"
    init_box = None
    if init_path.is_file():
        init_lines = read_text_lines(init_path)
        if len(init_lines) != 1:
            raise DatasetError(init_path, f"{len(init_lines)} lines (expected one x,y,w,h line)", line=2)
        (init_gt,) = parse_box_lines(init_path, init_lines, n_frames=1, origin=0, field_counts=(4,), allow_nan=False)
        init_box = init_gt.box_xywh
    return PTBAnnotations(
        rgb_files=rgb, depth_files=depth, image_timestamps_us=its,
        ground_truth=boxes + [UNLABELLED] * (n - len(boxes)), n_gt_lines=len(boxes),
        init_box=init_box, gt_file=gt_path, K=_intrinsics(meta.get("K"), meta_path),
    )


def _intrinsics(k: object, path: Path) -> np.ndarray | None:
    """frames.json's ``K``: None when absent; present but not 3×3 finite numbers is an error naming the file."""
    if k is None:
        return None
    try:
        arr = np.asarray(k, dtype=float)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an integer too big for a float
        arr = None
    if arr is None or arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise DatasetError(path, f"K = {shown_value(k)} (expected the 3x3 colour intrinsics, finite numbers)")
    return arr


class PTBSequence(CheckedSequence):
    """A PTB folder. ``depth_rotated``: None = decide from the data (see :func:`looks_rotated`), or force it."""

    format = "ptb"
    gt_origin = 0

    def __init__(self, path: Path | str, name: str | None = None, depth_rotated: bool | None = None) -> None:
        super().__init__(Path(path), name)
        self.annotations = read_ptb_annotations(self.path)
        self.init_box = self.annotations.init_box
        self._gt = self.annotations.ground_truth
        self._has_depth = True
        self.K = self.annotations.K
        for sub, files in (("rgb", self.annotations.rgb_files), ("depth", self.annotations.depth_files)):
            folder = require_dir(self.path / sub, f"{sub}/")
            present = list_names(folder)
            for i, f in enumerate(files):
                if f not in present:
                    raise DatasetError(folder / f, "missing (frames.json lists it)", frame=i)
        self._depth_rotated = depth_rotated
        ts = self.annotations.image_timestamps_us
        self._t0 = ts[0]
        span_s = (ts[-1] - ts[0]) / 1e6
        # Mean frame rate over the sequence, from the colour timestamps.
        self._fps = (len(ts) - 1) / span_s if len(ts) > 1 and span_s > 0 else 30.0

    def timestamp(self, index: int) -> float:
        return (self.annotations.image_timestamps_us[index] - self._t0) / 1e6

    def _colour_file(self, index: int) -> Path:
        return self.path / "rgb" / self.annotations.rgb_files[index]

    def _raw_depth(self, index: int) -> np.ndarray:
        return decode_depth_u16(self.path / "depth" / self.annotations.depth_files[index], index, self.image_size)

    @property
    def depth_rotated(self) -> bool:
        """Decided once per sequence, from the first depth frame (in frame order) that has any reading, so
        the answer does not depend on which frame is loaded first. An all-zero sequence counts as rotated
        (PTB's own format; zeros decode to zeros either way)."""
        if self._depth_rotated is None:
            self._depth_rotated = self._decide_rotation()
        return self._depth_rotated

    def _decide_rotation(self, decoded: tuple[int, np.ndarray] | None = None) -> bool:
        """``decoded``: a frame already decoded by the caller, reused instead of being read again."""
        for i in range(len(self)):
            raw = decoded[1] if decoded is not None and decoded[0] == i else self._raw_depth(i)
            if np.any(raw):
                return looks_rotated(raw)
        return True

    def load_depth(self, index: int) -> np.ndarray:
        raw = self._raw_depth(index)
        if self._depth_rotated is None:
            self._depth_rotated = self._decide_rotation((index, raw))
        mm = unrotate_kinect(raw) if self._depth_rotated else raw
        return depth_units_to_m(mm, 1000.0)

    def first_box(self) -> tuple[int, BoxXYWH]:
        if self.annotations.n_gt_lines == 0 and self.init_box is not None:
            return 0, self.init_box
        return super().first_box()
