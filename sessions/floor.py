"""Where a tracked box is in the world: camera XYZ from depth, and floor coordinates from a floor calibration.

Two calibrations, as the paper's overhead-camera robot test needs (the robot drives on the floor the
camera looks down on):

* :class:`FloorHomography` — four (or more) floor points clicked in the image with their floor
  coordinates typed in metres: the image→floor homography (exact through 4 points, least squares
  through more). Needs no depth. A point above the floor (the top of the guiding object) maps to
  where its viewing ray meets the floor: off by height·tan(view angle) — 2 cm for a 4 cm high
  object seen 25° off vertical.
* :class:`FloorPlane` — the floor plane fitted to a depth frame (RANSAC, then least squares on the
  inliers); a target's camera XYZ is dropped perpendicularly onto it, which removes that parallax.
  The plane alone has no origin or axes on the floor: give it two or more points with floor
  coordinates (``anchor``) for the user's frame, else its frame is the camera's x axis projected on
  the plane, origin under the principal ray.

Calibrations are JSON files (``save``/``load_calibration``); a session's lives at
``<home>/floor/<session>.json`` (:func:`session_calibration_path`). Pixel coordinates are ctrack's
continuous ones (pixel c spans [c, c+1)).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import cv2
import numpy as np
import numpy.typing as npt

from sessions.errors import DatasetError
from sessions.sources.base import CameraIntrinsics
from tracker.types import BoxXYWH

FloatArray = npt.NDArray[np.float64]
CALIBRATION_VERSION = 1


def box_xyz_m(box: BoxXYWH, depth_m: npt.NDArray[np.float32] | None, k: CameraIntrinsics | None,
              inner: float = 0.5) -> tuple[float, float, float] | None:
    """Camera-frame XYZ (m) of a box's centre: Z = median of the readings in the box's central
    ``inner``×``inner`` part (the target's own surface, not the background at its corners), X and Y by
    back-projecting the centre pixel at Z. None without depth, intrinsics or a reading there."""
    if depth_m is None or k is None:
        return None
    cx, cy = box.centre
    hw, hh = box.w * inner / 2, box.h * inner / 2
    h, w = depth_m.shape
    c0, c1 = max(int(math.floor(cx - hw)), 0), min(int(math.ceil(cx + hw)), w)
    r0, r1 = max(int(math.floor(cy - hh)), 0), min(int(math.ceil(cy + hh)), h)
    if c0 >= c1 or r0 >= r1:
        return None
    patch = depth_m[r0:r1, c0:c1]
    readings = patch[patch > 0]
    if readings.size == 0:
        return None
    z = float(np.median(readings))
    return ((cx - k.cx) * z / k.fx, (cy - k.cy) * z / k.fy, z)


def back_project(u: FloatArray, v: FloatArray, z: FloatArray, k: CameraIntrinsics) -> FloatArray:
    """(n,) continuous pixel coordinates and depths → (n, 3) camera-frame points."""
    return np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=1)


def _points(values: Any, what: str, dims: int) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dims or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: expected a list of finite ({', '.join('xyz'[:dims])}) points, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class FloorHomography:
    """Image (continuous px) → floor (m) homography from clicked points."""

    h_image_to_floor: FloatArray
    image_px: FloatArray
    floor_m: FloatArray
    kind: str = "homography"

    @classmethod
    def from_points(cls, image_px: Any, floor_m: Any) -> FloorHomography:
        img, flr = _points(image_px, "image points", 2), _points(floor_m, "floor points", 2)
        if len(img) != len(flr):
            raise ValueError(f"floor calibration: {len(img)} image points but {len(flr)} floor points")
        if len(img) < 4:
            raise ValueError(f"floor calibration: expected at least 4 points, got {len(img)}")
        h, _ = cv2.findHomography(img, flr, 0)
        if h is None or not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-12:
            raise ValueError("floor calibration: the points are degenerate (three on a line?)")
        return cls(h / h[2, 2], img, flr)

    def to_floor(self, u: float, v: float) -> tuple[float, float]:
        p = self.h_image_to_floor @ np.array([u, v, 1.0])
        return float(p[0] / p[2]), float(p[1] / p[2])

    def to_image(self, x: float, y: float) -> tuple[float, float]:
        p = np.linalg.solve(self.h_image_to_floor, np.array([x, y, 1.0]))
        return float(p[0] / p[2]), float(p[1] / p[2])

    def rms_error_m(self) -> float:
        """RMS distance between the floor points and where their clicks map (0 for exactly 4 points)."""
        mapped = np.array([self.to_floor(u, v) for u, v in self.image_px])
        return float(np.sqrt(np.mean(np.sum((mapped - self.floor_m) ** 2, axis=1))))

    def to_json(self) -> dict[str, Any]:
        return {"version": CALIBRATION_VERSION, "kind": self.kind, "image_px": self.image_px.tolist(),
                "floor_m": self.floor_m.tolist(), "h_image_to_floor": self.h_image_to_floor.tolist()}


@dataclass(frozen=True)
class FloorPlane:
    """The floor as a plane in the camera frame, ``normal · X = offset_m`` (normal towards the camera), with
    an in-plane frame: floor (x, y) = ``axes @ (X − origin)``, plus a 2-D rigid map onto user coordinates."""

    normal: FloatArray
    offset_m: float
    origin_m: FloatArray
    axes: FloatArray  # (2, 3): unit in-plane x and y axes
    rotation_2d: FloatArray  # (2, 2) plane frame → user floor frame
    translation_m: FloatArray  # (2,)
    inlier_rms_m: float
    kind: str = "plane"

    @classmethod
    def fit(cls, depth_m: npt.NDArray[np.float32], k: CameraIntrinsics, *, mask: npt.NDArray[np.bool_] | None = None,
            tolerance_m: float = 0.01, iterations: int = 200, seed: int = 0, max_points: int = 20000) -> FloorPlane:
        """The dominant plane of the readings (inside ``mask`` if given). RANSAC with ``tolerance_m``
        inlier distance, then a least-squares refit (smallest singular vector) on the inliers."""
        rows, cols = np.nonzero((depth_m > 0) & (mask if mask is not None else True))
        if rows.size < 3:
            raise ValueError("floor plane: fewer than 3 depth readings to fit")
        rng = np.random.default_rng(seed)
        if rows.size > max_points:
            pick = rng.choice(rows.size, max_points, replace=False)
            rows, cols = rows[pick], cols[pick]
        pts = back_project(cols.astype(np.float64) + 0.5, rows.astype(np.float64) + 0.5,
                           depth_m[rows, cols].astype(np.float64), k)
        best: npt.NDArray[np.bool_] | None = None
        for _ in range(iterations):
            a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
            n = np.cross(b - a, c - a)
            norm = np.linalg.norm(n)
            if norm < 1e-9:
                continue
            n /= norm
            inliers = np.abs((pts - a) @ n) < tolerance_m
            if best is None or inliers.sum() > best.sum():
                best = inliers
        if best is None or best.sum() < 3:
            raise ValueError("floor plane: no plane found in the depth readings")
        inl = pts[best]
        centre = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
        normal = vt[2]
        if normal @ centre > 0:  # towards the camera (the camera is at the origin, in front of the floor)
            normal = -normal
        offset = float(normal @ centre)
        rms = float(np.sqrt(np.mean(((inl - centre) @ normal) ** 2)))
        # Plane frame: the camera's x axis projected on the plane, y completing a right-handed frame with
        # the normal pointing away from the floor; origin where the principal ray meets the plane.
        ex = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
        ex /= np.linalg.norm(ex)
        ey = np.cross(ex, -normal)
        origin = np.array([0.0, 0.0, 1.0]) * (offset / normal[2])
        return cls(normal, offset, origin, np.stack([ex, ey]), np.eye(2), np.zeros(2), rms)

    def height_m(self, xyz: Any) -> float:
        """Distance of a point above the floor (towards the camera)."""
        return float(self.normal @ np.asarray(xyz, dtype=np.float64) - self.offset_m)

    def plane_coords(self, xyz: Any) -> FloatArray:
        return self.axes @ (np.asarray(xyz, dtype=np.float64) - self.origin_m)

    def to_floor_xyz(self, xyz: Any) -> tuple[float, float]:
        """The point dropped perpendicularly onto the floor, in floor coordinates (m)."""
        p = self.rotation_2d @ self.plane_coords(xyz) + self.translation_m
        return float(p[0]), float(p[1])

    def intersect_ray(self, u: float, v: float, k: CameraIntrinsics) -> FloatArray:
        """Camera-frame point where pixel (u, v)'s ray meets the plane."""
        ray = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        return ray * (self.offset_m / float(self.normal @ ray))

    def anchored(self, image_px: Any, floor_m: Any, k: CameraIntrinsics) -> FloorPlane:
        """This plane with its floor frame fixed by ≥ 2 image points of known floor coordinates: their rays
        meet the plane, and the rotation + translation mapping those plane coordinates onto the given ones
        is solved in the least-squares sense (Kabsch in 2-D)."""
        img, flr = _points(image_px, "image points", 2), _points(floor_m, "floor points", 2)
        if len(img) != len(flr) or len(img) < 2:
            raise ValueError(f"floor plane anchor: expected >= 2 matching image/floor points, got {len(img)}/{len(flr)}")
        src = np.array([self.plane_coords(self.intersect_ray(u, v, k)) for u, v in img])
        sc, dc = src.mean(axis=0), flr.mean(axis=0)
        u_, _, vt = np.linalg.svd((src - sc).T @ (flr - dc))
        d = np.sign(np.linalg.det(vt.T @ u_.T))
        rot = vt.T @ np.diag([1.0, d]) @ u_.T
        return FloorPlane(self.normal, self.offset_m, self.origin_m, self.axes, rot, dc - rot @ sc, self.inlier_rms_m)

    def to_json(self) -> dict[str, Any]:
        return {"version": CALIBRATION_VERSION, "kind": self.kind, "normal": self.normal.tolist(),
                "offset_m": self.offset_m, "origin_m": self.origin_m.tolist(), "axes": self.axes.tolist(),
                "rotation_2d": self.rotation_2d.tolist(), "translation_m": self.translation_m.tolist(),
                "inlier_rms_m": self.inlier_rms_m}


FloorCalibration = Union[FloorHomography, FloorPlane]


def locate(box: BoxXYWH | None, depth_m: npt.NDArray[np.float32] | None, k: CameraIntrinsics | None,
           floor: FloorCalibration | None) -> tuple[tuple[float, float, float] | None, tuple[float, float] | None]:
    """(camera XYZ, floor xy) of a tracked box; each None when it cannot be had (no box, depth, calibration)."""
    if box is None:
        return None, None
    xyz = box_xyz_m(box, depth_m, k)
    if isinstance(floor, FloorHomography):
        return xyz, floor.to_floor(*box.centre)
    if isinstance(floor, FloorPlane) and xyz is not None:
        return xyz, floor.to_floor_xyz(xyz)
    return xyz, None


def save_calibration(calibration: FloorCalibration, path: Path | str) -> Path:
    """Write atomically (temporary file + rename)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp")
    tmp.write_text(json.dumps(calibration.to_json(), indent=1))
    os.replace(tmp, p)
    return p


def load_calibration(path: Path | str) -> FloorCalibration:
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(p, "floor calibration file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(p, f"not a floor calibration (invalid JSON: {err})") from None
    if not isinstance(data, dict) or data.get("version") != CALIBRATION_VERSION:
        raise DatasetError(p, f"expected a version {CALIBRATION_VERSION} floor calibration object")
    try:
        if data.get("kind") == "homography":
            return FloorHomography.from_points(data["image_px"], data["floor_m"])
        if data.get("kind") == "plane":
            return FloorPlane(np.asarray(data["normal"], float), float(data["offset_m"]), np.asarray(data["origin_m"], float),
                              np.asarray(data["axes"], float), np.asarray(data["rotation_2d"], float),
                              np.asarray(data["translation_m"], float), float(data["inlier_rms_m"]))
    except (KeyError, TypeError, ValueError) as err:
        raise DatasetError(p, f"bad floor calibration: {err}") from None
    raise DatasetError(p, f"kind = {data.get('kind')!r} (expected 'homography' or 'plane')")


def session_calibration_path(home: Path | str, session: str) -> Path:
    """Where a session's floor calibration is kept: beside the store's database, one file per session."""
    return Path(home) / "floor" / f"{session}.json"
