"""Planar scene geometry: rectangle poses, their pinhole projection, exact rasterisation and polygon clipping.

Coordinates:

* Camera frame (OpenCV): x right, y down, z forward, metres.
* Image: **continuous** pixel coordinates in which pixel column ``c`` covers ``[c, c+1)`` (its centre is
  ``c + 0.5``). That is the coordinate system of the GT boxes (0-based, top-left origin), and the one in
  which the principal point of a centred camera is ``(W/2, H/2)``. OpenCV's index coordinates (centre of
  pixel 0 at 0) are these minus 0.5; the conversion happens once, in :func:`index_homography`.
* A rectangle (a "plane") has a centre ``t`` and a rotation ``R`` whose columns are its x axis (texture
  rows run along it), its y axis (texture columns run down it) and its normal. A point of the rectangle
  is ``t + s·R[:, 0] + q·R[:, 1]`` with ``|s| <= w/2``, ``|q| <= h/2``.

A pixel belongs to a rectangle when its **centre** lies inside the projected quad (edges included). Depth
along a pixel ray through a plane is exactly affine in inverse depth: ``1/z = a·u + b·v + c``, which is
what the z-buffer compares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def rotation(roll_rad: float, yaw_rad: float, pitch_rad: float) -> FloatArray:
    """R = Rz(roll) · Ry(yaw) · Rx(pitch): roll turns the rectangle in the image plane, yaw about the
    vertical axis, pitch about the horizontal one; all zero = facing the camera."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]], dtype=np.float64)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]], dtype=np.float64)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]], dtype=np.float64)
    return rz @ ry @ rx


def rotations(angles_rad: FloatArray) -> FloatArray:
    """(n, 3) roll, yaw, pitch → (n, 3, 3) rotations."""
    return np.stack([rotation(*a) for a in np.asarray(angles_rad, dtype=np.float64)])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera in continuous pixel coordinates (see the module docstring)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def k(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_m: FloatArray) -> FloatArray:
        """(n, 3) camera-frame points → (n, 2) continuous pixel coordinates."""
        p = np.asarray(points_m, dtype=np.float64)
        return np.stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1)


@dataclass(frozen=True)
class PlaneView:
    """One rectangle seen by the camera in one frame."""

    corners_px: FloatArray  # (4, 2) continuous px: texture top-left, top-right, bottom-right, bottom-left
    corners_z_m: FloatArray  # (4,) camera-frame z of the corners
    plane_to_image: FloatArray  # 3×3: (s, q, 1) on the rectangle (metres) → continuous px (homogeneous)
    invz_coef: tuple[float, float, float]  # 1/z = a·u + b·v + c at continuous pixel coordinates (u, v)
    size_m: tuple[float, float]

    def bbox(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the projected outline, not clipped."""
        xs, ys = self.corners_px[:, 0], self.corners_px[:, 1]
        return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())

    def pixel_roi(self, width: int, height: int) -> tuple[int, int, int, int] | None:
        """Integer (c0, r0, c1, r1), half-open, of the pixels whose centres can be inside; None if none."""
        x0, y0, x1, y1 = self.bbox()
        # Pixel c's centre c + 0.5 is inside [x0, x1] iff ceil(x0 - 0.5) <= c <= floor(x1 - 0.5).
        c0, r0 = max(int(np.ceil(x0 - 0.5)), 0), max(int(np.ceil(y0 - 0.5)), 0)
        c1, r1 = min(int(np.floor(x1 - 0.5)) + 1, width), min(int(np.floor(y1 - 0.5)) + 1, height)
        if c0 >= c1 or r0 >= r1:
            return None
        return c0, r0, c1, r1


def view_plane(cam: Intrinsics, centre_m: FloatArray, rot: FloatArray, size_m: tuple[float, float]) -> PlaneView:
    """Project a rectangle of size (w, h) metres with the given pose."""
    w, h = size_m
    t = np.asarray(centre_m, dtype=np.float64)
    r = np.asarray(rot, dtype=np.float64)
    local = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    pts = t[None, :] + local[:, :1] * r[:, 0][None, :] + local[:, 1:] * r[:, 1][None, :]
    if np.any(pts[:, 2] <= 0.05):
        raise ValueError(f"rectangle at {t} reaches behind the camera (corner z {pts[:, 2].min():.3f} m)")
    # x_img ~ K [r1 r2 t] (s, q, 1): the plane-to-image homography of a rectangle.
    plane_to_image = cam.k @ np.column_stack([r[:, 0], r[:, 1], t])
    n = r[:, 2]
    d = float(n @ t)  # plane n·X = d; d != 0 because the plane does not pass through the camera centre
    a = n[0] / (cam.fx * d)
    b = n[1] / (cam.fy * d)
    c = (n[2] - n[0] * cam.cx / cam.fx - n[1] * cam.cy / cam.fy) / d
    return PlaneView(cam.project(pts), pts[:, 2].copy(), plane_to_image, (a, b, c), (float(w), float(h)))


def texture_homography(view: PlaneView, tex_wh: tuple[int, int]) -> FloatArray:
    """Continuous texture coordinates (a, b) of a tex_w×tex_h texture → continuous image coordinates."""
    tw, th = tex_wh
    w, h = view.size_m
    # (a, b) → (s, q) = (a·w/tw − w/2, b·h/th − h/2)
    s = np.array([[w / tw, 0.0, -w / 2], [0.0, h / th, -h / 2], [0.0, 0.0, 1.0]], dtype=np.float64)
    return view.plane_to_image @ s


def index_homography(h_continuous: FloatArray, dst_origin: tuple[int, int] = (0, 0)) -> FloatArray:
    """Turn a continuous→continuous homography into the index→index one cv2.warpPerspective expects,
    for a destination whose pixel (0, 0) is image pixel ``dst_origin`` (an ROI's top-left)."""
    c0, r0 = dst_origin
    to_cont = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]], dtype=np.float64)
    to_roi_index = np.array([[1.0, 0.0, -0.5 - c0], [0.0, 1.0, -0.5 - r0], [0.0, 0.0, 1.0]], dtype=np.float64)
    return to_roi_index @ h_continuous @ to_cont


def _edges(corners: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Edge functions of a convex polygon as A·u + B·v + C, signed so that ≥ 0 is the inner side.

    cross(e_k, q − p_k) = e_x·(v − p_y) − e_y·(u − p_x) for edge e_k = p_{k+1} − p_k; the polygon's
    winding fixes the sign, whichever way the corners run.
    """
    e = np.roll(corners, -1, axis=0) - corners
    orient = 1.0 if _signed_area2(corners) >= 0 else -1.0
    a = -orient * e[:, 1]
    b = orient * e[:, 0]
    c = orient * (e[:, 1] * corners[:, 0] - e[:, 0] * corners[:, 1])
    return a, b, c


def rasterise(view: PlaneView, roi: tuple[int, int, int, int]) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float32]]:
    """Inside mask and inverse depth (1/m) of the rectangle over an ROI's pixel centres.

    Inside = the centre is on the inner side of all four edges (edges count as inside). The inverse
    depth is computed for every ROI pixel (the plane extended), so callers mask it.
    """
    c0, r0, c1, r1 = roi
    a, b, c = _edges(view.corners_px)
    # A quad containing the whole ROI rectangle contains every pixel centre in it: skip the per-pixel test.
    rect = np.array([[c0, c1, c1, c0], [r0, r0, r1, r1]], dtype=np.float64)
    if np.all(a[:, None] * rect[0] + b[:, None] * rect[1] + c[:, None] >= 0):
        return np.ones((r1 - r0, c1 - c0), dtype=bool), inverse_depth(view, roi)
    u = np.arange(c0, c1, dtype=np.float64) + 0.5
    v = np.arange(r0, r1, dtype=np.float64) + 0.5
    # (4, h, w) edge values in one broadcast; a centre is inside when all four are ≥ 0.
    val = (a[:, None, None] * u[None, None, :] + b[:, None, None] * v[None, :, None]) + c[:, None, None]
    inside = np.all(val >= -1e-9, axis=0)
    return inside, inverse_depth(view, roi)


def inverse_depth(view: PlaneView, roi: tuple[int, int, int, int]) -> npt.NDArray[np.float32]:
    """1/z (1/m) of the extended plane at the ROI's pixel centres (float32, affine in u and v)."""
    c0, r0, c1, r1 = roi
    a, b, c = view.invz_coef
    u = (a * (np.arange(c0, c1, dtype=np.float64) + 0.5)).astype(np.float32)
    v = (b * (np.arange(r0, r1, dtype=np.float64) + 0.5) + c).astype(np.float32)
    return v[:, None] + u[None, :]


def _signed_area2(poly: FloatArray) -> float:
    """Twice the signed shoelace area (positive for clockwise on screen, since y points down)."""
    x, y = poly[:, 0], poly[:, 1]
    return float(x[:-1] @ y[1:] - y[:-1] @ x[1:] + x[-1] * y[0] - y[-1] * x[0])


def polygon_area(poly: FloatArray) -> float:
    """Unsigned shoelace area of an (n, 2) polygon."""
    if len(poly) < 3:
        return 0.0
    return 0.5 * abs(_signed_area2(poly))


def clip_to_rect(poly: FloatArray, width: float, height: float) -> FloatArray:
    """Sutherland–Hodgman clip of a convex polygon to [0, width] × [0, height]."""
    out = np.asarray(poly, dtype=np.float64)
    # Each half-plane as (axis, bound, keep_greater).
    for axis, bound, keep_ge in ((0, 0.0, True), (0, float(width), False), (1, 0.0, True), (1, float(height), False)):
        if len(out) == 0:
            break
        pts = []
        n = len(out)
        for i in range(n):
            cur, nxt = out[i], out[(i + 1) % n]
            cin = cur[axis] >= bound if keep_ge else cur[axis] <= bound
            nin = nxt[axis] >= bound if keep_ge else nxt[axis] <= bound
            if cin:
                pts.append(cur)
            if cin != nin:
                t = (bound - cur[axis]) / (nxt[axis] - cur[axis])
                pts.append(cur + t * (nxt - cur))
        out = np.array(pts) if pts else np.zeros((0, 2))
    return out
