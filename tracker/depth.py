"""Kinect depth enhancement (Pan, Shi, Guo, Sensors 2015, Section 3.2 and Figure 7).

The Kinect's useful range (1.0–1.5 m in the paper) occupies a sliver of a naive 8-bit depth image,
so the paper inverts and histogram-equalises it before the VR-V tracker sees it. Here, for a depth
image ``depth_m`` (H×W float metres, 0.0 = no reading):

1. **Quantise and invert** (Figure 7a→b): ``g = 255·(far − d) / (far − near)``, rounded and
   saturated to [0, 255]. Near is bright; anything nearer than ``near_m`` saturates at 255 and
   anything farther than ``far_m`` at 0, but both stay *valid* (they have a reading).
2. **Equalise over valid pixels only** (Figure 7b→c). ``cv2.equalizeHist`` cannot take a mask, and
   letting the no-reading pixels vote would spend grey levels on them, so the LUT is built from the
   masked histogram ``h`` of ``g``: with ``c`` the cumulative histogram, ``n`` the valid count and
   ``v0`` the lowest occupied level, ``lut[v] = 1 + round(254·(c[v] − c[v0]) / (n − c[v0]))``.
   Valid pixels land in 1..255, so **grey 0 means "no reading"** (the returned ``valid`` mask says
   the same thing explicitly). If every valid pixel has the same level there is nothing to spread
   and that level is kept (as OpenCV does for a constant image).

**Precision.** The paper's Kinect delivered an 8-bit image, so it equalised 256 levels. Over a
2 m range one level is 7.8 mm, and a target a few centimetres deep occupies a handful of levels,
which equalisation spreads into a handful of isolated grey values far apart (on the synthetic
glove1 scenario the first frame's target filled 7 of 32 histogram bins). ``levels`` quantises
the range finer before equalising straight to 8 bits. It is 256 (the paper's pipeline, and
OpenCV's fast 8-bit paths: ≈70 µs vs ≈180 µs for a 165×195 region at 4096 levels) because the VR-V
tracker's histogram smoothing already absorbs the posterisation: 256, 1024 and 4096 levels gave
the same centre errors on the five synthetic scenarios (150 frames, seeds 0–1).

Both steps are monotone, so a nearer valid pixel is never darker than a farther one. Pixels with
``d <= 0`` or NaN count as no reading.

Which pixels form "the image" that is equalised is the caller's choice: :func:`enhance_depth`
equalises whatever array it is given. The VR-V tracker uses its search region by default
(:class:`EqualiseRegion`): equalising a 640×480 frame costs more than the tracker's whole
per-frame budget (≈0.4 ms measured vs. ≈0.05 ms for a 150×200 region), and a region centred on
the target spends the grey levels where the target and its immediate background are.

Equalisation is a rank transform, so re-doing it every frame moves the grey of a *fixed* depth
whenever the content of the equalised pixels changes: on a flat target a few depth levels are
spread over many grey levels. That is what keeps the target in the bright part of the range while
its depth drifts (the adaptivity VR-V relies on), but it makes histograms of the *equalised* grey
unstable from frame to frame (see :class:`tracker.vrv.VRVDetail`, ``depth_hist``). ``freeze_lut``
instead learns the LUT on the first frame and keeps it — one fixed monotone map of depth. Measured
on the synthetic scenarios (150 frames, seed 0; VR-V centre error before the first occlusion,
mean px): per-frame 7.7 / 7.3 / 1.8 / 2.9 on note / book / glove1 / glove2, frozen 31.7 / 12.6 /
1.5 / 6.1 — a target that changes depth falls off the frozen stretch. So per-frame is the default.

The working range is either fixed (``near_m``, ``far_m``) or, with ``auto_range``, taken from the
first frame: ``near = max(median − margin, 0)``, ``far = median + margin``, where ``median`` is the
median valid depth inside the initial box (:func:`auto_range`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.params import param, validate
from tracker.stats import median
from tracker.types import BoxXYWH

# 8-bit grey levels: 0 is reserved for "no reading", valid pixels use 1..255 after equalisation.
_LEVELS = 256
_FIRST_VALID_LEVEL = 1
_TOP_LEVEL = 255
#: Levels the working range is quantised to before equalisation (see the module docstring).
DEFAULT_LEVELS = 256


class EqualiseRegion(enum.Enum):
    """Which pixels the VR-V tracker equalises each frame."""

    ROI = "roi"  # the search region around the Kalman prediction (fast; default)
    FRAME = "frame"  # the whole frame, as the paper's Figure 7 does (≈0.4 ms at 640×480)


@dataclass(frozen=True)
class DepthEnhanceParams:
    """Depth enhancement: working range, automatic range, and the region that is equalised."""

    near_m: float = param(
        0.5, unit="m", lo=0.0, hi=10.0, step=0.05, symbol="d_near", group="depth",
        doc="Near end of the working range (maps to grey 255 before equalisation). Used when auto_range "
        "is off, and as the fallback when the first box has no depth reading.",
    )
    far_m: float = param(
        4.5, unit="m", lo=0.1, hi=20.0, step=0.05, symbol="d_far", group="depth",
        doc="Far end of the working range (maps to grey 0 before equalisation). Must exceed near_m.",
    )
    auto_range: bool = param(
        True, group="depth",
        doc="Take the range from the first frame: median valid depth in the initial box ± margin_m. "
        "Off: use near_m..far_m.",
    )
    margin_m: float = param(
        1.0, unit="m", lo=0.05, hi=10.0, step=0.05, group="depth",
        doc="Half-width of the automatic range around the target's first-frame depth. Smaller: more "
        "grey levels on the target, but a target that moves in depth saturates sooner.",
    )
    levels: int = param(
        DEFAULT_LEVELS, lo=256, hi=65536, step=256, unit="levels", group="depth",
        doc="Levels the working range is quantised to before equalisation; the output is 8-bit either way. "
        "256 = the paper's 8-bit image (fastest); more levels posterise a target a few centimetres deep less.",
    )
    equalise_region: EqualiseRegion = param(
        EqualiseRegion.ROI, group="depth",
        doc="Pixels whose histogram defines the equalisation: the tracker's search region or the whole "
        "frame (the paper's Figure 7; ≈0.4 ms per 640×480 frame when redone every frame).",
    )
    freeze_lut: bool = param(
        False, group="depth",
        doc="Learn the equalisation on the first frame and keep it (one fixed monotone map of depth). Off "
        "(default): re-equalise every frame, which keeps a target whose depth drifts in the bright range.",
    )

    def __post_init__(self) -> None:
        validate(self)
        if self.far_m <= self.near_m:
            raise ValueError(
                f"DepthEnhanceParams.far_m: expected > near_m ({self.near_m} m), got {self.far_m} m"
            )

    def working_range(self, depth_m: np.ndarray, box_xywh: BoxXYWH) -> tuple[float, float]:
        """(near_m, far_m) for a sequence whose first frame is ``depth_m`` with target ``box_xywh``."""
        if self.auto_range:
            return auto_range(depth_m, box_xywh, self)
        return (self.near_m, self.far_m)


def check_depth(depth_m: np.ndarray, what: str = "depth_m") -> np.ndarray:
    """Raise ValueError unless ``depth_m`` is a 2-D floating-point image (metres)."""
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2 or depth_m.dtype.kind != "f":
        shape = getattr(depth_m, "shape", None)
        dtype = getattr(depth_m, "dtype", type(depth_m).__name__)
        raise ValueError(f"{what}: expected an H×W float32 depth image in metres, got shape {shape} dtype {dtype}")
    return depth_m


def _check_range(near_m: float, far_m: float) -> None:
    if not (np.isfinite(near_m) and np.isfinite(far_m)) or near_m < 0 or far_m <= near_m:
        raise ValueError(f"depth range: expected 0 <= near_m < far_m, got near_m={near_m}, far_m={far_m}")


def quantise_masked(depth_m: np.ndarray, near_m: float, far_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`quantise_depth` with the validity as a uint8 0/255 mask — the form OpenCV's masks and
    bitwise ops take."""
    check_depth(depth_m)
    _check_range(near_m, far_m)
    depth32 = depth_m if depth_m.dtype == np.float32 else depth_m.astype(np.float32)
    mask = cv2.compare(depth32, 0.0, cv2.CMP_GT)  # type: ignore[call-overload]  # NaN compares False: "no reading" too
    scale = 255.0 / (far_m - near_m)
    # g = scale·(far − d). Clipping d at far first keeps the argument ≥ 0, so convertScaleAbs's |·| is a
    # no-op and its saturation does the clip at 255 for d < near.
    grey = cv2.convertScaleAbs(cv2.min(depth32, float(far_m)), alpha=-scale, beta=scale * far_m)
    return cv2.bitwise_and(grey, mask), mask


def fine_levels_masked(
    depth_m: np.ndarray, near_m: float, far_m: float, levels: int = DEFAULT_LEVELS
) -> tuple[np.ndarray, np.ndarray]:
    """Depth → inverted uint16 level over [near_m, far_m] (0 = far, levels − 1 = near) and the 0/255 mask.

    Step 1 at ``levels`` levels; the level of a pixel with no reading is meaningless (the mask says
    so). At 256 levels this is :func:`quantise_masked` (uint8, OpenCV's fast 8-bit paths).
    """
    if levels == _LEVELS:
        return quantise_masked(depth_m, near_m, far_m)
    check_depth(depth_m)
    _check_range(near_m, far_m)
    if not 2 <= levels <= 65536:
        raise ValueError(f"levels: expected 2..65536, got {levels}")
    depth32 = depth_m if depth_m.dtype == np.float32 else depth_m.astype(np.float32)
    mask = cv2.compare(depth32, 0.0, cv2.CMP_GT)  # type: ignore[call-overload]  # NaN compares False: "no reading" too
    lv = np.float32(far_m) - cv2.min(depth32, float(far_m))  # ≥ 0 m
    lv *= np.float32((levels - 1) / (far_m - near_m))
    np.clip(lv, 0.0, levels - 1.0, out=lv)
    lv += np.float32(0.5)  # round, as the 8-bit path does
    return lv.astype(np.uint16), mask


def _lut_from_hist(hist: np.ndarray) -> np.ndarray:
    """Equalisation LUT (len(hist) entries → 1..255) of a histogram of valid pixels (module docstring)."""
    n_levels = hist.size
    cdf = np.cumsum(hist, dtype=np.float64)
    n = cdf[-1]
    if n == 0:
        return np.zeros(n_levels, np.uint8)
    v0 = int(np.flatnonzero(hist)[0])
    spread = n - cdf[v0]
    if spread == 0:
        # One occupied level: nothing to equalise, keep its 8-bit value (off 0, which means "no reading").
        lut = np.rint(np.arange(n_levels, dtype=np.float64) * (_TOP_LEVEL / (n_levels - 1)))
    else:
        lut = _FIRST_VALID_LEVEL + np.rint((_TOP_LEVEL - _FIRST_VALID_LEVEL) * (cdf - cdf[v0]) / spread)
    return np.clip(lut, _FIRST_VALID_LEVEL, _TOP_LEVEL).astype(np.uint8)


def lut_masked(levels_img: np.ndarray, mask: np.ndarray, levels: int = _LEVELS) -> np.ndarray:
    """The equalisation LUT (``levels`` entries) of a uint8/uint16 level image over its 0/255 ``mask``."""
    return _lut_from_hist(cv2.calcHist([levels_img], [0], mask, [levels], [0, levels]).ravel())


def apply_lut(levels_img: np.ndarray, mask: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Map a level image through an equalisation ``lut``; pixels outside ``mask`` (no reading) become 0."""
    out = cv2.LUT(levels_img, lut) if levels_img.dtype == np.uint8 else np.take(lut, levels_img)
    return cv2.bitwise_and(out, mask)


def equalise_masked(levels_img: np.ndarray, mask: np.ndarray, levels: int = _LEVELS) -> np.ndarray:
    """:func:`equalise_valid` for a uint8/uint16 level image with a uint8 0/255 ``mask``."""
    return apply_lut(levels_img, mask, lut_masked(levels_img, mask, levels))


def enhance_masked(
    depth_m: np.ndarray, near_m: float, far_m: float, levels: int = DEFAULT_LEVELS
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`enhance_depth` with the validity as a uint8 0/255 mask (OpenCV's form; saves a conversion)."""
    lv, mask = fine_levels_masked(depth_m, near_m, far_m, levels)
    return equalise_masked(lv, mask, levels), mask


def quantise_depth(depth_m: np.ndarray, near_m: float, far_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Depth → inverted 8-bit grey over [near_m, far_m] (Figure 7b), and the valid mask.

    Returns ``(grey, valid)``: grey uint8 H×W (near = 255, far = 0, no reading = 0), valid bool H×W.
    """
    grey, mask = quantise_masked(depth_m, near_m, far_m)
    return grey, mask > 0


def equalisation_lut(grey: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The 256-entry uint8 LUT that equalises ``grey`` over its ``valid`` pixels into 1..255.

    Invalid pixels never enter the histogram. With no valid pixel the LUT is all zeros.
    """
    hist = cv2.calcHist([np.ascontiguousarray(grey)], [0], np.ascontiguousarray(valid).view(np.uint8), [_LEVELS], [0, _LEVELS])
    return _lut_from_hist(hist.ravel())


def equalise_valid(grey: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Histogram-equalise ``grey`` over its ``valid`` pixels (Figure 7c); invalid pixels become 0."""
    if grey.shape != valid.shape or grey.dtype != np.uint8 or valid.dtype != np.bool_:
        raise ValueError(
            f"equalise_valid: expected uint8 grey and bool valid of one shape, got {grey.dtype}{grey.shape} "
            f"and {valid.dtype}{valid.shape}"
        )
    return equalise_masked(np.ascontiguousarray(grey), valid.astype(np.uint8) * np.uint8(255))


def enhance_depth(
    depth_m: np.ndarray, near_m: float, far_m: float, *, levels: int = DEFAULT_LEVELS
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's depth enhancement: quantise over [near_m, far_m], invert, equalise valid pixels.

    Args:
        depth_m: H×W float depth in metres, 0.0 = no reading. Not modified.
        near_m: near end of the working range, m.
        far_m: far end of the working range, m (> near_m).
        levels: quantisation levels of the range before equalisation (256 = the paper's 8-bit image).

    Returns:
        ``(grey, valid)``: uint8 H×W enhanced grey (valid pixels 1..255, nearer never darker; no
        reading = 0) and the bool H×W mask of pixels with a reading.
    """
    grey, mask = enhance_masked(depth_m, near_m, far_m, levels)
    return grey, mask > 0


def grid_step(n_px: int, max_px: int) -> int:
    """The step k of the regular grid (every k-th row and column) that reads at most ``max_px`` of an
    ``n_px`` region; 1 when it fits or ``max_px`` is 0 (no bound)."""
    if not max_px or n_px <= max_px:
        return 1
    return math.ceil(math.sqrt(n_px / max_px))


def box_slices(box_xywh: BoxXYWH, width: int, height: int) -> tuple[slice, slice]:
    """Row and column slices of the pixels a box covers, clipped to a width×height image.

    A pixel (column c, row r) is covered when its centre (c + 0.5, r + 0.5) lies in the box, so a
    box with integer corners covers exactly its w×h pixels. An off-image box gives empty slices.
    """
    # Scalar min/max and math.floor: np.clip on Python scalars costs microseconds per call, and this
    # runs several times per tracked frame.
    x0 = min(max(math.floor(box_xywh.x + 0.5), 0), width)
    y0 = min(max(math.floor(box_xywh.y + 0.5), 0), height)
    x1 = min(max(math.floor(box_xywh.x + box_xywh.w + 0.5), x0), width)
    y1 = min(max(math.floor(box_xywh.y + box_xywh.h + 0.5), y0), height)
    return slice(y0, y1), slice(x0, x1)


def _near(v: np.float32, z32: np.float32, gate: float) -> bool:
    return bool(np.abs(np.full(1, v, np.float32) - z32)[0] < gate)


def _step(v: np.float32, up: bool) -> np.float32:
    return np.float32(np.nextafter(v, np.float32(np.inf if up else -np.inf)))


def gate_bounds(z_m: float, gate_m: float) -> tuple[float, float]:
    """The float32 interval [lo, hi] of depths d with ``|d − float32(z)| < gate`` as numpy evaluates it on a
    float32 image (float32 subtraction and comparison), found by stepping float32 values from z ± gate.

    That test is monotone in d, so it holds on exactly this interval, and ``cv2.inRange(depth, lo, hi)``
    (one pass, uint8) gives the mask ``np.abs(depth − np.float32(z)) < gate`` does in three passes."""
    if not gate_m > 0:
        raise ValueError(f"gate_bounds: expected gate_m > 0, got {gate_m}")
    z32 = np.float32(z_m)
    bounds = []
    for outward in (False, True):  # the lower bound moves outward downwards, the upper one upwards
        g32 = np.float32(gate_m)
        v = np.float32(z32 + g32) if outward else np.float32(z32 - g32)
        if _near(v, z32, gate_m):
            while _near(_step(v, outward), z32, gate_m):
                v = _step(v, outward)
        else:
            while not _near(v, z32, gate_m):
                v = _step(v, not outward)
        bounds.append(float(v))
    return bounds[0], bounds[1]


def within_gate(depth_m: np.ndarray, z_m: float, gate_m: float, near_m: float | None = None) -> np.ndarray:
    """uint8 0/1 mask of ``np.abs(depth_m − np.float32(z_m)) < gate_m`` for a float32 depth image,
    computed with one ``cv2.inRange`` over :func:`gate_bounds` (the same pixels; 3× cheaper on a frame).
    With ``near_m`` (< ``gate_m``) the bound in front of ``z_m`` is ``near_m`` instead."""
    lo, hi = gate_bounds(z_m, gate_m)
    if near_m is not None and near_m < gate_m:
        lo = gate_bounds(z_m, near_m)[0]
    in_range = cv2.inRange(depth_m, lo, hi)
    mask: np.ndarray = cv2.bitwise_and(in_range, 1)  # type: ignore[call-overload]
    return mask


def median_valid_depth(depth_m: np.ndarray) -> float | None:
    """Median of the readings (> 0) in ``depth_m``, metres; None when there is none."""
    readings = depth_m[depth_m > 0.0]
    return median(readings) if readings.size else None


def auto_range(
    depth_m: np.ndarray, box_xywh: BoxXYWH, params: DepthEnhanceParams = DepthEnhanceParams()
) -> tuple[float, float]:
    """Working range from the target's depth: median valid depth in the box ± ``params.margin_m``.

    ``near`` is floored at 0 m. When the box holds no reading the fixed range
    (``params.near_m``, ``params.far_m``) is returned, so the result is always usable.
    """
    check_depth(depth_m)
    rows, cols = box_slices(BoxXYWH(*box_xywh), depth_m.shape[1], depth_m.shape[0])
    centre = median_valid_depth(depth_m[rows, cols])
    if centre is None:
        return (params.near_m, params.far_m)
    return (max(centre - params.margin_m, 0.0), centre + params.margin_m)
