"""A Kinect v1 sensor model: pinhole intrinsics, disparity-domain depth noise and quantisation, range
limits, IR-projector shadows, edge holes, and a mildly noisy colour camera.

Depth (structured light, triangulation against the projector):

* Kinect v1 measures a disparity ``d`` against the projector, in 1/8-px units, and
  ``1/Z = (m/f)·d + const`` (Khoshelham & Elberink, "Accuracy and Resolution of Kinect Depth Data for
  Indoor Mapping Applications", Sensors 12(2):1437–1454, 2012: their calibrated m/f = 2.85e-3 m⁻¹
  per disparity unit).
  So we work in inverse depth ``w = 1/Z``:
  ``w_meas = round((w + σ_d′·(m/f)·n) / (m/f)) · (m/f)``, ``Z_meas = 1 / w_meas``,
  with ``n`` a unit-variance noise field. One disparity step is ΔZ ≈ (m/f)·Z² (2.9 mm at 1 m, 46 mm at
  4 m), and error propagation gives the random error σ_Z = (m/f)·σ_d′·Z² = 1.42e-3·Z² m for their
  σ_d′ = 0.5 disparity units (≈ 4 cm at 5 m, as they measured).
  Kinect matches a 9×9 correlation window, so neighbouring disparities are correlated: ``n`` is white
  noise smoothed with a Gaussian of ``noise_correlation_px`` and rescaled to unit variance.
* Valid range ``min_depth_m``..``max_depth_m`` (0.5–4.5 m); outside it the reading is 0.
* IR shadow: the projector sits ``projector_offset_m`` along +x of the camera (depth is taken as
  registered to the colour camera; the 2.5 cm IR–colour offset is not modelled). A surface point at
  column u and depth Z is lit iff no nearer surface lies on the projector's ray to it. Along a row,
  the projector sees column u at ``u_p = u − f_x·b/Z``; the point is in shadow iff some pixel to its
  right (for b > 0) has a smaller ``u_p`` — a running minimum from the right. That gives a band of
  width ``f_x·b·(1/Z_near − 1/Z_far)`` px on the **left** of nearer objects, the side away from the
  projector (≈ 16 px for a target at 1.5 m over a wall at 3.5 m). Which side a given device or
  driver shows depends on where its projector sits and whether images are mirrored: flip the sign
  of ``projector_offset_m`` to put the shadows on the right.
* Edge holes: block matching fails across depth discontinuities, so pixels within
  ``edge_hole_width_px`` of a jump larger than ``edge_jump_m`` read 0 with ``edge_hole_probability``.

Colour: motion blur of each moving surface along its image velocity (length ``exposure_fraction`` ×
speed; the surface's colour and coverage are smeared together, so its edges blend into what lies
behind), optics blur (Gaussian, ``blur_sigma_px``), a global gain (lighting change, given per frame by
the scenario), then sensor noise: Gaussian noise of standard deviation ``colour_noise_sd``, rounded to
integer grey levels, independent per pixel and channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from sessions.frames import GroundTruth, Sequence
from sessions.synthetic.geometry import Intrinsics
from tracker.params import param, validate

#: Kinect v1 VGA stream size and frame rate.
WIDTH, HEIGHT = 640, 480
FPS = 30.0


class KinectSequence(Sequence):
    """A rendered Kinect v1 recording: WIDTH×HEIGHT colour with registered depth at FPS. What the scenario
    and robot scenes share; a subclass sets ``_n`` (frames) and ``_gt`` and renders the frames."""

    format = "synthetic"
    gt_origin = 0
    _n: int
    _gt: list[GroundTruth]

    def __len__(self) -> int:
        return self._n

    @property
    def ground_truth(self) -> list[GroundTruth]:
        return self._gt

    @property
    def fps(self) -> float:
        return FPS

    @property
    def has_depth(self) -> bool:
        return True

    @property
    def image_size(self) -> tuple[int, int]:
        return WIDTH, HEIGHT


@dataclass(frozen=True)
class KinectParams:
    """The simulated sensor. Defaults: Kinect v1 at VGA, registered depth, Khoshelham & Elberink's model."""

    fx_px: float = param(525.0, unit="px", lo=300.0, hi=1000.0, step=1.0, symbol="f_x", group="camera",
                         doc="Horizontal focal length (OpenNI's registered Kinect v1 value). Larger: narrower view.")
    fy_px: float = param(525.0, unit="px", lo=300.0, hi=1000.0, step=1.0, symbol="f_y", group="camera",
                         doc="Vertical focal length.")
    cx_px: float = param(320.0, unit="px", lo=0.0, hi=640.0, step=0.5, symbol="c_x", group="camera",
                         doc="Principal point x in continuous coordinates (pixel c spans [c, c+1)); "
                             "OpenCV's index convention is this minus 0.5.")
    cy_px: float = param(240.0, unit="px", lo=0.0, hi=480.0, step=0.5, symbol="c_y", group="camera",
                         doc="Principal point y in continuous coordinates.")
    projector_offset_m: float = param(0.075, unit="m", lo=-0.2, hi=0.2, step=0.005, symbol="b", group="depth",
                                      doc="IR projector position along the camera's x axis. Positive: shadows "
                                          "fall left of nearer objects; larger |b|: wider shadow bands; 0: none.")
    min_depth_m: float = param(0.5, unit="m", lo=0.0, hi=2.0, step=0.05, symbol="Z_min", group="depth",
                               doc="Nearest valid reading; nearer surfaces read 0.")
    max_depth_m: float = param(4.5, unit="m", lo=1.0, hi=10.0, step=0.1, symbol="Z_max", group="depth",
                               doc="Farthest valid reading; farther surfaces read 0.")
    inv_depth_step_per_m: float = param(2.85e-3, unit="1/m", lo=0.0, hi=0.02, step=1e-4, symbol="m/f",
                                        group="depth",
                                        doc="Change of 1/Z per disparity unit (1/8 px), Khoshelham & Elberink "
                                            "2012. Larger: coarser depth steps (ΔZ ≈ (m/f)·Z²); 0: no quantisation.")
    disparity_noise_units: float = param(0.5, unit="disparity units", lo=0.0, hi=3.0, step=0.05, symbol="σ_d′",
                                         group="depth",
                                         doc="Disparity noise sd; σ_Z = (m/f)·σ_d′·Z² (1.42e-3·Z² m at 0.5). "
                                             "Larger: noisier depth.")
    noise_correlation_px: float = param(1.0, unit="px", lo=0.0, hi=5.0, step=0.1, symbol="σ_c", group="depth",
                                        doc="Gaussian smoothing of the disparity-noise field (the matcher's window "
                                            "correlates neighbours). 0: independent pixels.")
    edge_jump_m: float = param(0.05, unit="m", lo=0.0, hi=1.0, step=0.01, group="depth",
                               doc="Depth jump between neighbouring surfaces that counts as an edge for holes.")
    edge_hole_width_px: int = param(2, unit="px", lo=0, hi=10, step=1, group="depth",
                                    doc="Half-width of the band around depth edges where readings may drop out.")
    edge_hole_probability: float = param(0.5, unit="", lo=0.0, hi=1.0, step=0.05, group="depth",
                                         doc="Probability that a pixel in the edge band reads 0.")
    colour_noise_sd: float = param(2.0, unit="grey levels", lo=0.0, hi=20.0, step=0.5, symbol="σ_n", group="colour",
                                   doc="Colour sensor noise sd (Gaussian, rounded to integers). Larger: noisier.")
    blur_sigma_px: float = param(0.6, unit="px", lo=0.0, hi=3.0, step=0.1, group="colour",
                                 doc="Optics blur of the colour image (Gaussian σ). 0: sharp, aliased edges.")
    exposure_fraction: float = param(0.5, unit="", lo=0.0, hi=1.0, step=0.05, symbol="τ/Δt", group="colour",
                                     doc="Fraction of the frame interval the colour shutter is open: a surface "
                                         "moving v px/frame smears over τ/Δt·v px (Kinect v1's auto-exposure runs "
                                         "long indoors). 0: no motion blur.")

    def __post_init__(self) -> None:
        validate(self)
        if self.min_depth_m >= self.max_depth_m:
            raise ValueError(f"KinectParams: min_depth_m {self.min_depth_m} must be < max_depth_m {self.max_depth_m}")

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(self.fx_px, self.fy_px, self.cx_px, self.cy_px, WIDTH, HEIGHT)

    @property
    def depth_sd_coefficient(self) -> float:
        """σ_Z / Z² in 1/m from noise alone (before quantisation)."""
        return self.inv_depth_step_per_m * self.disparity_noise_units

    @property
    def k_opencv(self) -> npt.NDArray[np.float64]:
        """Camera matrix in OpenCV's index convention (pixel 0's centre at 0), for back-projecting depth."""
        return np.array([[self.fx_px, 0.0, self.cx_px - 0.5], [0.0, self.fy_px, self.cy_px - 0.5], [0.0, 0.0, 1.0]])


# Margin of the noise bank around the image: each frame reads the bank at a random offset in [0, margin).
NOISE_BANK_MARGIN = 64
NOISE_BANK_FIELDS = 4


def noise_bank(rng: np.random.Generator, params: KinectParams) -> npt.NDArray[np.float32]:
    """(fields, H+margin, W+margin) unit-variance, spatially correlated noise fields.

    Smoothing a full-frame field per frame would cost more than the rest of the depth model, so a few
    fields are made once per sequence and each frame reads one at a random offset and sign (offsets a
    few pixels apart are nearly uncorrelated for σ_c ≈ 1 px).
    """
    shape = (NOISE_BANK_FIELDS, HEIGHT + NOISE_BANK_MARGIN, WIDTH + NOISE_BANK_MARGIN)
    bank = rng.standard_normal(shape, dtype=np.float32)
    sigma = params.noise_correlation_px
    if sigma > 0:
        ksize = 2 * int(math.ceil(3 * sigma)) + 1
        k1 = cv2.getGaussianKernel(ksize, sigma).ravel()
        # A separable kernel k⊗k turns unit white noise into noise of sd ‖k‖₂² (exact, not estimated).
        gain = float(np.sum(k1**2))
        for i in range(NOISE_BANK_FIELDS):
            bank[i] = cv2.GaussianBlur(bank[i], (ksize, ksize), sigma, borderType=cv2.BORDER_REFLECT) / gain
    return bank


def bank_slice(bank: npt.NDArray[np.float32], rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """One H×W noise field for a frame: a random field, offset and sign from the bank."""
    k = int(rng.integers(bank.shape[0]))
    dy, dx = (int(v) for v in rng.integers(0, NOISE_BANK_MARGIN, size=2))
    field = bank[k, dy : dy + HEIGHT, dx : dx + WIDTH]
    return field if rng.random() < 0.5 else -field


def projector_shadow(invz: npt.NDArray[np.float32], params: KinectParams) -> npt.NDArray[np.bool_]:
    """Pixels that the camera sees but the IR projector does not (see the module docstring).

    Args:
        invz: H×W noise-free inverse depth of the visible surface, 1/m (> 0 everywhere).
    """
    b = params.projector_offset_m
    if b == 0:
        return np.zeros(invz.shape, dtype=bool)
    flip = b < 0
    iz = invz[:, ::-1] if flip else invz
    cols = np.arange(iz.shape[1], dtype=np.float32) + 0.5
    # u_p = u − f·|b|·w: the projector column of each surface point (row-wise epipolar lines).
    up = cols[None, :] - np.float32(params.fx_px * abs(b)) * iz
    # Minimum of u_p over the pixels strictly to the right.
    suffix_min = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
    right_min = np.empty_like(up)
    right_min[:, :-1] = suffix_min[:, 1:]
    right_min[:, -1] = np.inf
    # Half a pixel of tolerance: a band narrower than that falls between pixel centres.
    shadow = up > right_min + 0.5
    return shadow[:, ::-1] if flip else shadow


def edge_band(labels: npt.NDArray[np.uint8], z_m: npt.NDArray[np.float32], params: KinectParams) -> npt.NDArray[np.bool_]:
    """Pixels within ``edge_hole_width_px`` of a boundary between surfaces whose depths differ by more
    than ``edge_jump_m``."""
    edge: npt.NDArray[np.uint8] = np.zeros(labels.shape, dtype=np.uint8)
    if params.edge_hole_width_px == 0:
        return edge.astype(bool)
    jump_h = (labels[:, 1:] != labels[:, :-1]) & (np.abs(z_m[:, 1:] - z_m[:, :-1]) > params.edge_jump_m)
    jump_v = (labels[1:, :] != labels[:-1, :]) & (np.abs(z_m[1:, :] - z_m[:-1, :]) > params.edge_jump_m)
    edge[:, 1:][jump_h] = 1
    edge[:, :-1][jump_h] = 1
    edge[1:, :][jump_v] = 1
    edge[:-1, :][jump_v] = 1
    r = params.edge_hole_width_px - 1
    if r > 0:
        edge = np.asarray(cv2.dilate(edge, np.ones((2 * r + 1, 2 * r + 1), np.uint8)), dtype=np.uint8)
    return edge.astype(bool)


def measure_depth(
    invz: npt.NDArray[np.float32],
    labels: npt.NDArray[np.uint8],
    noise: npt.NDArray[np.float32],
    rng: np.random.Generator,
    params: KinectParams,
    rows: tuple[int, int] | None,
) -> npt.NDArray[np.float32]:
    """Measured depth, H×W float32 metres, 0 = no reading.

    Args:
        invz: noise-free inverse depth of the visible surfaces, 1/m.
        rows: the row band [r0, r1) holding every non-background pixel, or None if there is none. Shadows
            and edges exist only there (shadows run along rows; a background slanted by less than the
            projector's angle cannot shadow itself), so the row scans are limited to it.
    """
    q = np.float32(params.inv_depth_step_per_m)
    w = noise * np.float32(params.disparity_noise_units * params.inv_depth_step_per_m)
    w += invz
    if q > 0:
        w *= np.float32(1.0 / q)
        np.rint(w, out=w)
        w *= q
    # Range test in inverse depth (no division): Z > Z_max ⇔ w < 1/Z_max.
    bad = (w < np.float32(1.0 / params.max_depth_m)) | (w > np.float32(1.0 / params.min_depth_m))
    with np.errstate(divide="ignore"):
        z: npt.NDArray[np.float32] = np.reciprocal(w, out=w)
    if rows is not None:
        r0 = max(rows[0] - params.edge_hole_width_px, 0)
        r1 = min(rows[1] + params.edge_hole_width_px, invz.shape[0])
        bad[r0:r1] |= projector_shadow(invz[r0:r1], params)
        band = edge_band(labels[r0:r1], np.reciprocal(invz[r0:r1]), params)
        if params.edge_hole_probability > 0 and band.any():
            idx = np.flatnonzero(band)
            drop = idx[rng.random(idx.size) < params.edge_hole_probability]
            bad[r0:r1].ravel()[drop] = True
    z[bad] = 0.0
    return z


def colour_noise_bank(rng: np.random.Generator, params: KinectParams) -> npt.NDArray[np.uint8]:
    """(fields, 2, H+margin, W+margin, 3) colour noise: Gaussian of sd ``colour_noise_sd`` rounded to
    integers, split into positive and negative parts (index 0 and 1) so it is applied with two saturating
    uint8 ops. Independent per pixel and channel, so two different offsets give independent noise."""
    shape = (NOISE_BANK_FIELDS, HEIGHT + NOISE_BANK_MARGIN, WIDTH + NOISE_BANK_MARGIN, 3)
    n = np.rint(rng.standard_normal(shape, dtype=np.float32) * np.float32(params.colour_noise_sd))
    return np.stack([np.clip(n, 0, 255), np.clip(-n, 0, 255)], axis=1).astype(np.uint8)


def expose_colour(
    img: npt.NDArray[np.uint8], gain: float, rng: np.random.Generator, params: KinectParams,
    bank: npt.NDArray[np.uint8],
) -> npt.NDArray[np.uint8]:
    """Optics blur, lighting gain and sensor noise applied to a composited BGR image.

    Args:
        bank: :func:`colour_noise_bank` (made once per sequence); each frame reads it at a random offset.
    """
    if params.blur_sigma_px > 0:
        ksize = 2 * int(math.ceil(2 * params.blur_sigma_px)) + 1
        img = np.asarray(cv2.GaussianBlur(img, (ksize, ksize), params.blur_sigma_px), dtype=np.uint8)
    if gain != 1.0:
        img = np.asarray(cv2.convertScaleAbs(img, alpha=gain), dtype=np.uint8)  # its output is always uint8
    if params.colour_noise_sd > 0:
        k = int(rng.integers(bank.shape[0]))
        dy, dx = (int(v) for v in rng.integers(0, NOISE_BANK_MARGIN, size=2))
        cv2.add(img, bank[k, 0, dy : dy + HEIGHT, dx : dx + WIDTH], dst=img)
        cv2.subtract(img, bank[k, 1, dy : dy + HEIGHT, dx : dx + WIDTH], dst=img)
    return img


#: Below this smear length (px) motion blur is not drawn: it would be invisible under the optics blur.
MIN_MOTION_BLUR_PX = 0.75


def motion_kernel(dx: float, dy: float) -> npt.NDArray[np.float32]:
    """Normalised line kernel for a smear of (dx, dy) px: samples every 0.25 px along the segment,
    each splatted bilinearly, so sub-pixel lengths and directions are represented."""
    length = math.hypot(dx, dy)
    half = int(math.ceil(length / 2)) + 1
    k = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    steps = max(int(math.ceil(length / 0.25)), 1)
    t = np.linspace(-0.5, 0.5, steps + 1)
    xs, ys = half + t * dx, half + t * dy
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = (xs - x0).astype(np.float32), (ys - y0).astype(np.float32)
    np.add.at(k, (y0, x0), (1 - fx) * (1 - fy))
    np.add.at(k, (y0, x0 + 1), fx * (1 - fy))
    np.add.at(k, (y0 + 1, x0), (1 - fx) * fy)
    np.add.at(k, (y0 + 1, x0 + 1), fx * fy)
    normalised: npt.NDArray[np.float32] = k / k.sum()
    return normalised
