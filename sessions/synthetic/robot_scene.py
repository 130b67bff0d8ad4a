"""The paper's robotic test (Section 4, Figure 11) as a rendered overhead RGB-D scene with exact ground truth.

Scene, in floor coordinates (metres; x along the box's 0.8 m side, y along its 0.6 m side, z up,
origin at a corner of the box's top, where the guiding object moves):

* a grey textured **floor** ``box_height_m`` below, covering the view;
* the **black box**, 0.8 m × 0.6 m: its top (near-black, faintly textured) and four sides;
* the **guiding object**, a small orange hemisphere (radius ``object_radius_m``) sitting on the box top,
  moved by hand along the **designated path**: a route with three right-angle bends (rounded with
  ``corner_radius_m``, as a hand moves), which passes (0.6, 0.4) on a straight run. The object rests
  at the start, then moves at ``speed_m_s`` (trapezoidal speed ramps of ``ramp_s``); it stops at
  (0.6, 0.4), where a **book** held ``book_height_m`` above the box slides in over it, hides it fully
  for ``hold_s`` seconds and slides away; the object moves on half a second later and stops at the end.
* the **camera**: a Kinect v1 (the shared sensor model of :mod:`sessions.synthetic.kinect`) on a
  frame ``camera_height_m`` above the box top, looking at the box's centre, pitched ``tilt_deg``
  from vertical (Figure 11b's perspective).

Rendering reuses the generator's pieces: :mod:`~sessions.synthetic.geometry` projects and rasterises
the planes (floor, box faces, book; exact pixel-centre coverage and inverse depth), the hemisphere
is ray-cast here (the near intersection of each pixel's ray with the sphere, kept where it is above
the box top; Lambert shading under a light from above), the planes and the dome share one z-buffer,
and :func:`~sessions.synthetic.kinect.measure_depth` / :func:`~sessions.synthetic.kinect.expose_colour`
apply the Kinect's depth and colour models. Motion blur is not drawn: the object moves ≤ 2 px a frame.

Ground truth per frame, with the generator's rules: the object's outline (its pixels, visible or
hidden) and its bounding box, the hidden fraction (``occluded``), the object's floor position
(``target_floor_m``, the hemisphere's base centre). ``box_corners_px`` are the four box-top corners
in the image — what a user clicks to calibrate the floor. Seeds vary the path's corners (± 2 cm; the
run through (0.6, 0.4) is kept), the speed, the hold time, the textures and the sensor noise.
"""

from __future__ import annotations

import math
import threading
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from sessions.frames import ABSENT, GroundTruth
from sessions.synthetic.geometry import (
    Intrinsics,
    PlaneView,
    index_homography,
    rasterise,
    texture_homography,
    view_plane,
)
from sessions.synthetic.kinect import (
    FPS,
    HEIGHT,
    WIDTH,
    KinectParams,
    KinectSequence,
    bank_slice,
    colour_noise_bank,
    expose_colour,
    measure_depth,
    noise_bank,
)
from sessions.synthetic.motion import smoothstep
from sessions.synthetic.textures import Texture, texture_source

FloatArray = npt.NDArray[np.float64]
#: (colour BGR, depth m, labels) of one rendered frame.
Rendered = tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.uint8]]

BOX_SIZE_M = (0.8, 0.6)
#: The floor point where the paper's book hid the guiding object.
OCCLUSION_POINT_M = (0.6, 0.4)
LABEL_FLOOR, LABEL_BOX, LABEL_OBJECT, LABEL_BOOK = 0, 1, 2, 3
ORANGE_BGR = np.array([20.0, 120.0, 245.0], np.float32)
BOX_TOP_BGR = (22, 22, 24)
BOX_SIDE_BGR = (34, 34, 36)
_STREAM_LAYOUT, _STREAM_TEXTURE, _STREAM_BANK, _STREAM_FRAME = 1, 2, 3, 4


@dataclass(frozen=True)
class RobotSceneSpec:
    """The scene's fixed dimensions (metres, seconds); seeds draw the rest."""

    object_radius_m: float = 0.04
    box_height_m: float = 0.06
    camera_height_m: float = 1.3
    tilt_deg: float = 20.0
    speed_m_s: tuple[float, float] = (0.13, 0.17)
    ramp_s: float = 0.4
    corner_radius_m: float = 0.04
    rest_s: float = 1.0
    book_size_m: tuple[float, float] = (0.24, 0.17)
    book_height_m: float = 0.25
    hold_s: tuple[float, float] = (2.5, 3.5)
    book_slide_s: float = 0.8
    resume_after_s: float = 0.5
    end_rest_s: float = 1.0


def look_at(eye: FloatArray, target: FloatArray) -> FloatArray:
    """World → camera rotation (rows: camera x right, y down, z forward) for a camera at ``eye`` facing ``target``
    with the world's +z up."""
    f = target - eye
    f /= np.linalg.norm(f)
    x = np.cross(f, np.array([0.0, 0.0, 1.0]))
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    return np.stack([x, y, f])


def rounded_path(corners: FloatArray, radius: float, step_m: float = 0.002) -> FloatArray:
    """A polyline through ``corners`` with each inner corner replaced by a circular arc of ``radius``,
    sampled every ``step_m`` (the designated path the object follows)."""
    pts = [corners[0]]
    for a, b, c in zip(corners[:-2], corners[1:-1], corners[2:], strict=True):
        d1, d2 = (b - a) / np.linalg.norm(b - a), (c - b) / np.linalg.norm(c - b)
        turn = math.acos(float(np.clip(d1 @ d2, -1.0, 1.0)))
        cut = radius * math.tan(turn / 2)
        p, q = b - d1 * cut, b + d2 * cut
        pts.append(p)
        # Arc from p to q: centre on the inner side, at radius from both tangent points.
        normal = np.array([-d1[1], d1[0]]) * np.sign(d1[0] * d2[1] - d1[1] * d2[0])
        centre = p + normal * radius
        a0, a1 = math.atan2(*(p - centre)[::-1]), math.atan2(*(q - centre)[::-1])
        sweep = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
        for t in np.linspace(0, 1, max(int(abs(sweep) * radius / step_m), 2))[1:]:
            ang = a0 + sweep * t
            pts.append(centre + radius * np.array([math.cos(ang), math.sin(ang)]))
    pts.append(corners[-1])
    # Resample at even arc length.
    pts_a = np.asarray(pts)
    seg = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts_a, axis=0), axis=1))]
    s = np.arange(0.0, seg[-1], step_m)
    s = np.r_[s, seg[-1]]
    return np.stack([np.interp(s, seg, pts_a[:, 0]), np.interp(s, seg, pts_a[:, 1])], axis=1)


def arc_lengths(path: FloatArray) -> FloatArray:
    s: FloatArray = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    return s


def distance_to_path(points: FloatArray, path: FloatArray) -> FloatArray:
    """(n,) distance of each point to the polyline ``path`` (segment-exact)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    out = np.empty(len(points))
    for i, p in enumerate(np.atleast_2d(points)):
        t = np.clip(np.sum((p - a) * ab, axis=1) / ab2, 0.0, 1.0)
        out[i] = float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
    return out


def trapezoid(distance: float, speed: float, ramp_s: float) -> tuple[float, Any]:
    """Duration and s(τ) of a move over ``distance`` with a trapezoidal speed profile (linear ramps of
    ``ramp_s``, cruise ``speed``; a move too short to cruise is a triangle)."""
    ramp_d = speed * ramp_s / 2
    if 2 * ramp_d >= distance:
        t_r = math.sqrt(distance * ramp_s / speed)
        peak = distance / t_r

        def s_tri(tau: FloatArray) -> FloatArray:
            tau = np.clip(tau, 0, 2 * t_r)
            acc = peak / t_r
            up = 0.5 * acc * np.minimum(tau, t_r) ** 2
            down_t = np.clip(tau - t_r, 0, t_r)
            return up + peak * down_t - 0.5 * acc * down_t**2

        return 2 * t_r, s_tri
    cruise = (distance - 2 * ramp_d) / speed

    def s_trap(tau: FloatArray) -> FloatArray:
        tau = np.asarray(tau, dtype=np.float64)
        acc = speed / ramp_s
        s1 = 0.5 * acc * np.clip(tau, 0, ramp_s) ** 2
        s2 = speed * np.clip(tau - ramp_s, 0, cruise)
        t3 = np.clip(tau - ramp_s - cruise, 0, ramp_s)
        return s1 + s2 + speed * t3 - 0.5 * acc * t3**2

    return 2 * ramp_s + cruise, s_trap


@dataclass(frozen=True)
class _Plane:
    label: int
    centre_w: FloatArray
    axes_w: FloatArray  # (3, 3) columns: texture x axis, texture y axis, normal (world)
    size_m: tuple[float, float]
    flat_bgr: tuple[int, int, int] | None = None
    texture: Texture | None = None

    def __post_init__(self) -> None:
        if (self.flat_bgr is None) == (self.texture is None):
            raise ValueError(f"robot scene plane {self.label}: give a flat colour or a texture, exactly one")


class RobotScene(KinectSequence):
    """The overhead robotic-test scene as a lazily rendered :class:`~sessions.frames.Sequence` (see the module)."""

    def __init__(self, seed: int = 0, *, spec: RobotSceneSpec | None = None, kinect: KinectParams | None = None,
                 texture_dir: Path | None = None) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        super().__init__(Path("synthetic") / "robot" / f"seed{seed}", f"robot_s{seed}")
        self.seed = seed
        self.spec = spec = spec if spec is not None else RobotSceneSpec()
        self.kinect = kinect if kinect is not None else KinectParams()
        self.cam: Intrinsics = self.kinect.intrinsics
        self._seed_words = (seed, zlib.crc32(b"robot"))
        rng = self._rng(_STREAM_LAYOUT)
        tex_rng = self._rng(_STREAM_TEXTURE)
        textures = texture_source(texture_dir)

        # Camera: above the box centre, pitched back by tilt so it looks at the centre.
        bw, bh = BOX_SIZE_M
        centre = np.array([bw / 2, bh / 2, 0.0], dtype=np.float64)
        tilt = math.radians(spec.tilt_deg)
        self.eye_w = centre + np.array([0.0, -spec.camera_height_m * math.tan(tilt), spec.camera_height_m],
                                       dtype=np.float64)
        self.r_cw = look_at(self.eye_w, centre)

        # Designated path: three right-angle bends, the third run along y = 0.4 through (0.6, 0.4).
        def j() -> float:  # one-line jitter of a corner coordinate
            return rng.uniform(-0.02, 0.02)

        oy = OCCLUSION_POINT_M[1]
        corners = np.array([[0.14 + j(), 0.12 + j()], [0.68 + j(), 0.12 + j()], [0.68 + j(), oy], [0.20 + j(), oy],
                            [0.20 + j(), 0.24 + j()]])
        self.path_corners_m = corners
        self.path_m = rounded_path(corners, spec.corner_radius_m)
        s_path = arc_lengths(self.path_m)
        s_occ = float(s_path[np.argmin(np.linalg.norm(self.path_m - np.array(OCCLUSION_POINT_M), axis=1))])
        speed = rng.uniform(*spec.speed_m_s)
        hold = rng.uniform(*spec.hold_s)

        # Timeline (s): rest, move to the occlusion point, book slides in / holds / slides out, move on, rest.
        d1, s1 = trapezoid(s_occ, speed, spec.ramp_s)
        d2, s2 = trapezoid(float(s_path[-1]) - s_occ, speed, spec.ramp_s)
        t_arrive = spec.rest_s + d1
        t_book_in = t_arrive  # the book starts sliding in as the object stops
        t_covered = t_book_in + spec.book_slide_s
        t_book_out = t_covered + hold
        t_clear = t_book_out + spec.book_slide_s
        t_resume = t_clear + spec.resume_after_s
        t_end = t_resume + d2 + spec.end_rest_s
        n = int(math.ceil(t_end * FPS))
        t = np.arange(n) / FPS
        s = np.where(t < t_arrive, s1(t - spec.rest_s), s_occ + s2(t - t_resume))
        self._n = n
        self.target_floor_m = np.stack([np.interp(s, s_path, self.path_m[:, k]) for k in (0, 1)], axis=1)
        self.events = {"moving to the book": (int(spec.rest_s * FPS), int(t_arrive * FPS)),
                       "book over the object": (int(t_book_in * FPS), int(t_clear * FPS)),
                       "moving on": (int(t_resume * FPS), int((t_resume + d2) * FPS))}

        # The book: on the camera's ray to the resting object, book_height_m above the box; slides in and
        # out along +x (from beyond the box's right side, out of view).
        obj_top = np.array([*OCCLUSION_POINT_M, spec.object_radius_m / 2])
        ray = obj_top - self.eye_w
        over = self.eye_w + ray * ((spec.book_height_m - self.eye_w[2]) / ray[2])
        away = over + np.array([1.0, 0.0, 0.0])
        ramp_in = smoothstep((t - t_book_in) / spec.book_slide_s)
        ramp_out = smoothstep((t - t_book_out) / spec.book_slide_s)
        off = (1.0 - ramp_in) + ramp_out
        self.book_centre_w = over[None, :] + off[:, None] * (away - over)[None, :]

        # Static planes (world frame): floor, box top, box sides; the book's texture.
        ex, ey, ez = np.eye(3)
        photo, _ = textures.crop(tex_rng, 1.0, (0.6, 0.9), min_grey_sd=20.0)
        # A lab floor: the photograph's structure in grey, at lower contrast (its colours could be orange).
        grey = cv2.cvtColor(photo.levels[0], cv2.COLOR_BGR2GRAY).astype(np.float32)
        grey = np.clip(0.45 * grey + 70.0, 0, 255).astype(np.uint8)
        floor_tex = Texture.from_image(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), f"{photo.source} (grey)")
        book_tex, _ = textures.crop(tex_rng, spec.book_size_m[0] / spec.book_size_m[1], (0.3, 0.6), min_grey_sd=30.0)
        self._book_texture = book_tex
        hb = spec.box_height_m
        self._static = [
            _Plane(LABEL_FLOOR, np.array([bw / 2, bh / 2 + 0.3, -hb]), np.stack([ex, ey, ez], axis=1), (4.0, 4.0),
                   texture=floor_tex),
            _Plane(LABEL_BOX, np.array([bw / 2, bh / 2, 0.0]), np.stack([ex, ey, ez], axis=1), (bw, bh), BOX_TOP_BGR),
            # The four sides: centre, (along, up, outward normal), size.
            _Plane(LABEL_BOX, np.array([bw / 2, 0.0, -hb / 2]), np.stack([ex, ez, -ey], 1), (bw, hb), BOX_SIDE_BGR),
            _Plane(LABEL_BOX, np.array([bw / 2, bh, -hb / 2]), np.stack([ex, ez, ey], 1), (bw, hb), BOX_SIDE_BGR),
            _Plane(LABEL_BOX, np.array([0.0, bh / 2, -hb / 2]), np.stack([ey, ez, -ex], 1), (bh, hb), BOX_SIDE_BGR),
            _Plane(LABEL_BOX, np.array([bw, bh / 2, -hb / 2]), np.stack([ey, ez, ex], 1), (bh, hb), BOX_SIDE_BGR),
        ]
        corners_w = np.array([[0, 0, 0], [bw, 0, 0], [bw, bh, 0], [0, bh, 0]], dtype=np.float64)
        self.box_corners_px = self.cam.project(self.to_camera(corners_w))
        self.box_corners_m = corners_w[:, :2].copy()

        gts, occluded = [], []
        for i in range(n):
            gt, occ = self._ground_truth_of(i)
            gts.append(gt)
            occluded.append(occ)
        self._gt = gts
        #: Fraction of the object's outline hidden (by the book), per frame.
        self.occluded = np.asarray(occluded)
        self._lock = threading.Lock()
        self._background: Rendered | None = None
        self._banks: tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]] | None = None
        self._cache: tuple[int, Rendered] | None = None

    # ------------------------------------------------------------ geometry

    def _rng(self, *words: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([*self._seed_words, *words]))

    def to_camera(self, points_w: FloatArray) -> FloatArray:
        return (np.atleast_2d(points_w) - self.eye_w) @ self.r_cw.T

    def _view(self, plane: _Plane, centre_w: FloatArray | None = None) -> PlaneView:
        c = self.to_camera(plane.centre_w if centre_w is None else centre_w)[0]
        return view_plane(self.cam, c, self.r_cw @ plane.axes_w, plane.size_m)

    def _book_plane(self) -> _Plane:
        ex, ey, ez = np.eye(3)
        return _Plane(LABEL_BOOK, np.zeros(3), np.stack([ex, ey, ez], axis=1), self.spec.book_size_m,
                      texture=self._book_texture)

    def object_centre_w(self, i: int) -> FloatArray:
        return np.array([*self.target_floor_m[i], 0.0])

    def _dome(self, i: int) -> tuple[tuple[int, int, int, int], npt.NDArray[np.bool_], npt.NDArray[np.float32],
                                     npt.NDArray[np.float32]] | None:
        """ROI, coverage, inverse depth and Lambert shade of the hemisphere in frame i (ray-cast)."""
        r = self.spec.object_radius_m
        c = self.to_camera(self.object_centre_w(i))[0]
        u0, v0 = self.cam.project(c[None, :])[0]
        rad_px = self.cam.fx * r / max(c[2] - r, 1e-3) + 2.0
        c0, r0 = max(int(u0 - rad_px), 0), max(int(v0 - rad_px), 0)
        c1, r1 = min(int(u0 + rad_px) + 2, WIDTH), min(int(v0 + rad_px) + 2, HEIGHT)
        if c0 >= c1 or r0 >= r1:
            return None
        u = np.arange(c0, c1, dtype=np.float64) + 0.5
        v = np.arange(r0, r1, dtype=np.float64) + 0.5
        dx = ((u - self.cam.cx) / self.cam.fx)[None, :]
        dy = ((v - self.cam.cy) / self.cam.fy)[:, None]
        # |τ·d − c|² = r² with d = (dx, dy, 1): a τ² + b τ + cc = 0, near root.
        a = dx * dx + dy * dy + 1.0
        b = -2.0 * (dx * c[0] + dy * c[1] + c[2])
        cc = float(c @ c) - r * r
        disc = b * b - 4 * a * cc
        hit = disc >= 0
        tau = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a), np.inf)
        pts = np.stack([tau * dx, tau * dy, tau * np.ones_like(dx)], axis=-1)
        up_c = self.r_cw @ np.array([0.0, 0.0, 1.0])
        with np.errstate(invalid="ignore"):  # rays that miss: τ = inf, masked out by ``hit``
            normal = (pts - c) / r
            inside = hit & (np.einsum("hwk,k->hw", np.where(hit[..., None], normal, 0.0), up_c) >= 0.0)
        light = self.r_cw @ np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
        lambert = np.einsum("hwk,k->hw", np.where(inside[..., None], normal, 0.0), light)
        shade = np.where(inside, np.clip(lambert, 0.0, 1.0), 0.0).astype(np.float32)
        invz = np.where(inside, 1.0 / np.where(inside, tau, 1.0), 0.0).astype(np.float32)
        return (c0, r0, c1, r1), inside, invz, shade

    def _ground_truth_of(self, i: int) -> tuple[GroundTruth, float]:
        dome = self._dome(i)
        if dome is None or not dome[1].any():
            return ABSENT, 0.0
        (c0, r0, c1, r1), inside, invz, _ = dome
        book = self._view(self._book_plane(), self.book_centre_w[i])
        hidden = np.zeros_like(inside)
        if book.pixel_roi(WIDTH, HEIGHT) is not None:
            b_in, b_iz = rasterise(book, (c0, r0, c1, r1))
            hidden = inside & b_in & (b_iz > invz)
        n_in = int(inside.sum())
        occ = float(hidden.sum()) / n_in
        if hidden.sum() == n_in:
            return ABSENT, 1.0
        cols, rows = np.flatnonzero(inside.any(axis=0)), np.flatnonzero(inside.any(axis=1))
        x0, y0 = c0 + int(cols[0]), r0 + int(rows[0])
        return GroundTruth.box(x0, y0, c0 + int(cols[-1]) + 1 - x0, r0 + int(rows[-1]) + 1 - y0), occ

    # ------------------------------------------------------------ Sequence API

    def load_colour(self, index: int) -> np.ndarray:
        return self.render(index)[0].copy()

    def load_depth(self, index: int) -> np.ndarray:
        return self.render(index)[1].copy()

    # ------------------------------------------------------------ rendering

    def _paint(self, colour: npt.NDArray[np.uint8], invz: npt.NDArray[np.float32], labels: npt.NDArray[np.uint8],
               plane: _Plane, view: PlaneView) -> tuple[int, int] | None:
        roi = view.pixel_roi(WIDTH, HEIGHT)
        if roi is None:
            return None
        c0, r0, c1, r1 = roi
        inside, iz = rasterise(view, roi)
        win = inside & (iz > invz[r0:r1, c0:c1])
        if not win.any():
            return None
        if plane.texture is not None:
            x0, y0, x1, y1 = view.bbox()
            tex = plane.texture.level_for(max(x1 - x0, y1 - y0))
            h = index_homography(texture_homography(view, (tex.shape[1], tex.shape[0])), (c0, r0))
            patch = cv2.warpPerspective(tex, h, (c1 - c0, r1 - r0), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REPLICATE)
            colour[r0:r1, c0:c1][win] = patch[win]
        else:
            assert plane.flat_bgr is not None  # _Plane.__post_init__: a texture or a flat colour
            colour[r0:r1, c0:c1][win] = plane.flat_bgr
        invz[r0:r1, c0:c1][win] = iz[win]
        labels[r0:r1, c0:c1][win] = plane.label
        return r0, r1

    def _render_background(self) -> Rendered:
        colour = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
        invz = np.zeros((HEIGHT, WIDTH), np.float32)
        labels = np.zeros((HEIGHT, WIDTH), np.uint8)
        for plane in self._static:
            self._paint(colour, invz, labels, plane, self._view(plane))
        if not np.all(invz > 0):
            raise ValueError("robot scene: the floor does not cover the camera's view")
        return colour, invz, labels

    def render(self, index: int) -> Rendered:
        """(colour BGR, depth m with the Kinect model, labels) of frame ``index``; the last one is cached."""
        if not 0 <= index < self._n:
            raise IndexError(f"{self.path}: frame {index} out of range 0..{self._n - 1}")
        with self._lock:
            if self._cache is not None and self._cache[0] == index:
                return self._cache[1]
            if self._background is None or self._banks is None:
                bank_rng = self._rng(_STREAM_BANK)
                self._banks = (noise_bank(bank_rng, self.kinect), colour_noise_bank(bank_rng, self.kinect))
                self._background = self._render_background()
            background, banks = self._background, self._banks
        colour, invz, labels = background[0].copy(), background[1].copy(), background[2].copy()
        rows = [int(np.min(np.nonzero(labels == LABEL_BOX)[0])), int(np.max(np.nonzero(labels == LABEL_BOX)[0])) + 1]
        dome = self._dome(index)
        if dome is not None:
            (c0, r0, c1, r1), inside, iz, shade = dome
            win = inside & (iz > invz[r0:r1, c0:c1])
            lit = (ORANGE_BGR[None, None, :] * (0.35 + 0.65 * shade[:, :, None])).clip(0, 255).astype(np.uint8)
            colour[r0:r1, c0:c1][win] = lit[win]
            invz[r0:r1, c0:c1][win] = iz[win]
            labels[r0:r1, c0:c1][win] = LABEL_OBJECT
        book_rows = self._paint(colour, invz, labels, self._book_plane(), self._view(self._book_plane(),
                                                                                      self.book_centre_w[index]))
        if book_rows is not None:
            rows = [min(rows[0], book_rows[0]), max(rows[1], book_rows[1])]
        rng = self._rng(_STREAM_FRAME, index)
        depth = measure_depth(invz, labels, bank_slice(banks[0], rng), rng, self.kinect, (rows[0], rows[1]))
        colour = expose_colour(colour, 1.0, rng, self.kinect, banks[1])
        out = (colour, depth, labels)
        with self._lock:
            self._cache = (index, out)
        return out

    def reacquisition_start(self) -> int | None:
        """The first frame after the object was fully hidden at which at least half of it is visible again
        ("the book lifts"), or None if it never was fully hidden."""
        full = np.flatnonzero(self.occluded >= 1.0)
        if full.size == 0:
            return None
        after = np.flatnonzero((np.arange(self._n) > full[-1]) & (self.occluded <= 0.5))
        return int(after[0]) if after.size else None


def make_robot_scene(seed: int = 0, **kwargs: Any) -> RobotScene:
    return RobotScene(seed, **kwargs)
