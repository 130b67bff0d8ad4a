"""Depth-aware review: frames that are possibly occluded, and boxes that jump implausibly.

*Possibly occluded*: the target's depth on a frame is taken as the median valid depth inside its
boxes of the last few reference frames up to it — boxes that were drawn, accepted or imported (not
interpolated) and not flagged occluded (the target is the thing the box was put around); the
median over several frames keeps one sloppy box from shifting the reference (an occluder that
stays unconfirmed for more than half of them does become the reference: its first frames are
flagged, which is when the annotator needs to look). On each frame, the fraction of valid pixels in the box that are
nearer than ``target − margin`` is the "occluder fraction"; above ``min_fraction`` the frame is
listed for the annotator to confirm (Kinect depth makes an occluder obvious where colour is not).

*Implausible jumps* between consecutive boxed frames: the centre moving more than
``max_centre_jump`` box diagonals, the area changing by more than a factor ``max_area_ratio``, or
the median depth in the box changing by more than ``max_depth_jump_m``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from sessions.store.types import Annotation, Origin
from tracker.depth import box_slices, median_valid_depth
from tracker.params import param, validate
from tracker.types import BoxXYWH


@dataclass(frozen=True)
class ReviewParams:
    """Thresholds of the review lists."""

    margin_m: float = param(0.25, unit="m", lo=0.02, hi=2.0, step=0.01, doc="How much nearer than the target a pixel must be to count as an occluder. Larger: fewer, surer flags.")
    min_fraction: float = param(0.3, unit="", lo=0.01, hi=1.0, step=0.01, doc="Fraction of the box's valid pixels that must be occluder pixels to flag the frame.")
    max_centre_jump: float = param(0.5, unit="box diagonals", lo=0.05, hi=5.0, step=0.05, doc="Largest plausible centre motion between consecutive boxed frames.")
    max_area_ratio: float = param(1.5, unit="", lo=1.05, hi=10.0, step=0.05, doc="Largest plausible area change factor between consecutive boxed frames.")
    reference_frames: int = param(5, unit="frames", lo=1, hi=100, doc="Reference boxes whose median depth is the target depth. Larger: steadier, slower to follow a target moving in depth.")
    max_depth_jump_m: float = param(0.4, unit="m", lo=0.05, hi=5.0, step=0.05, doc="Largest plausible change of the median depth in the box between consecutive boxed frames.")

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class OcclusionFlag:
    frame: int
    fraction: float  # of valid pixels in the box that are nearer than target - margin
    target_m: float


@dataclass(frozen=True)
class JumpFlag:
    frame: int  # the later frame of the pair
    previous: int
    what: str  # "centre", "size" or "depth"
    value: float  # centre: diagonals; size: area ratio (>= 1); depth: metres

    @property
    def detail(self) -> str:
        """What jumped and by how much, without the frame (the status line of that frame shows it)."""
        unit = {"centre": " diag", "size": "x area", "depth": " m"}[self.what]
        return f"{self.what} jump {self.value:.2f}{unit} (from {self.previous})"

    @property
    def text(self) -> str:
        return f"frame {self.frame}: {self.detail}"


def occluder_fraction(depth_m: np.ndarray, box: BoxXYWH, target_m: float, margin_m: float) -> float:
    """Fraction of valid depth pixels in ``box`` nearer than ``target_m - margin_m`` (0 if none valid)."""
    rows, cols = box_slices(box, depth_m.shape[1], depth_m.shape[0])
    patch = depth_m[rows, cols]
    valid = patch > 0
    n = int(valid.sum())
    if n == 0:
        return 0.0
    return float(((patch < target_m - margin_m) & valid).sum()) / n


def box_depth(depth_m: np.ndarray, box: BoxXYWH) -> float | None:
    rows, cols = box_slices(box, depth_m.shape[1], depth_m.shape[0])
    return median_valid_depth(depth_m[rows, cols])


def occlusion_flags(
    annotations: Mapping[int, Annotation],
    load_depth: Callable[[int], np.ndarray | None],
    params: ReviewParams = ReviewParams(),
    *,
    progress: Callable[[int, int], None] | None = None,
) -> list[OcclusionFlag]:
    """Frames whose box holds much nearer depth than the target (see module docstring)."""
    frames = sorted(i for i, a in annotations.items() if a.box is not None)
    out: list[OcclusionFlag] = []
    refs: deque[float] = deque(maxlen=params.reference_frames)
    for k, i in enumerate(frames):
        a = annotations[i]
        assert a.box is not None
        depth = load_depth(i)
        if progress is not None:
            progress(k + 1, len(frames))
        if depth is None:
            continue
        # Compare against the reference of the frames *before* this one, then let it vote.
        target = float(np.median(refs)) if refs else None
        if a.origin is not Origin.INTERPOLATED and not a.occluded:
            d = box_depth(depth, a.box)
            if d is not None:
                refs.append(d)
        if target is None:
            continue
        frac = occluder_fraction(depth, a.box, target, params.margin_m)
        if frac >= params.min_fraction and not a.occluded:
            out.append(OcclusionFlag(i, frac, target))
    return out


def jump_flags(
    annotations: Mapping[int, Annotation],
    depths: Mapping[int, float | None] | None = None,
    params: ReviewParams = ReviewParams(),
) -> list[JumpFlag]:
    """Implausible centre/size/depth changes between consecutive boxed frames (vectorised)."""
    frames = np.array(sorted(i for i, a in annotations.items() if a.box is not None), dtype=int)
    if frames.size < 2:
        return []
    b = np.array([tuple(annotations[int(i)].box) for i in frames], dtype=float)  # type: ignore[arg-type]
    centre = b[:, :2] + b[:, 2:] / 2
    diag = np.hypot(b[:, 2], b[:, 3])
    area = b[:, 2] * b[:, 3]
    move = np.hypot(*(centre[1:] - centre[:-1]).T) / np.maximum(diag[:-1], 1e-6)
    ratio = np.maximum(area[1:] / area[:-1], area[:-1] / area[1:])
    out: list[JumpFlag] = []
    for k in np.flatnonzero(move > params.max_centre_jump):
        out.append(JumpFlag(int(frames[k + 1]), int(frames[k]), "centre", float(move[k])))
    for k in np.flatnonzero(ratio > params.max_area_ratio):
        out.append(JumpFlag(int(frames[k + 1]), int(frames[k]), "size", float(ratio[k])))
    if depths is not None:
        d = np.array([np.nan if depths.get(int(i)) is None else depths[int(i)] for i in frames], dtype=float)
        dd = np.abs(d[1:] - d[:-1])
        for k in np.flatnonzero(np.nan_to_num(dd, nan=0.0) > params.max_depth_jump_m):
            out.append(JumpFlag(int(frames[k + 1]), int(frames[k]), "depth", float(dd[k])))
    out.sort(key=lambda f: (f.frame, f.what))
    return out
