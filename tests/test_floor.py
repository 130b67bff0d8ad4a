"""Floor calibration: clicked-point homography, the depth-fitted floor plane, and box → XYZ / floor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.floor import (
    FloorHomography,
    FloorPlane,
    box_xyz_m,
    load_calibration,
    locate,
    save_calibration,
    session_calibration_path,
)
from sessions.sources.base import CameraIntrinsics
from tracker.types import BoxXYWH

K = CameraIntrinsics(525.0, 525.0, 320.0, 240.0, 640, 480, "test")


def camera_looking_at_floor(tilt_deg: float = 25.0, height_m: float = 1.2) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with X_cam = R @ X_floor + t: a camera ``height_m`` above the floor z = 0, pitched ``tilt_deg``
    from looking straight down, floor x along the image's x."""
    a = np.radians(tilt_deg)
    # Straight down: floor x → camera x, floor y → camera -y... (y down in the image is floor -y).
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    pitch = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    r = pitch @ down
    t = -r @ np.array([0.4, 0.3 - height_m * np.tan(a), height_m])
    return r, t


def project(r: np.ndarray, t: np.ndarray, floor_xyz: np.ndarray) -> np.ndarray:
    cam = (r @ np.atleast_2d(floor_xyz).T).T + t
    return np.stack([K.fx * cam[:, 0] / cam[:, 2] + K.cx, K.fy * cam[:, 1] / cam[:, 2] + K.cy], axis=1)


def floor_depth(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Depth image (m) of the floor plane z = 0 seen by the camera."""
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u + 0.5 - K.cx) / K.fx, (v + 0.5 - K.cy) / K.fy, np.ones_like(u, float)], axis=-1)
    n_cam = r @ np.array([0.0, 0.0, 1.0])  # floor normal in the camera frame
    d = n_cam @ t  # n·X_cam = n·t on the plane (X_floor·e_z = 0)
    z = d / (rays @ n_cam)
    return z.astype(np.float32)


CORNERS = np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.0], [0.8, 0.6, 0.0], [0.0, 0.6, 0.0]])


def test_homography_through_four_clicked_points() -> None:
    r, t = camera_looking_at_floor()
    clicks = project(r, t, CORNERS)
    h = FloorHomography.from_points(clicks, CORNERS[:, :2])
    assert h.rms_error_m() < 1e-6
    for p in ([0.6, 0.4, 0.0], [0.1, 0.5, 0.0], [0.75, 0.05, 0.0]):
        u, v = project(r, t, np.array(p))[0]
        assert h.to_floor(u, v) == pytest.approx(p[:2], abs=1e-6)
        assert h.to_image(*p[:2]) == pytest.approx((u, v), abs=1e-4)


@pytest.mark.parametrize("image, floor, problem", [
    ([[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 0], [1, 1]], "at least 4 points"),
    ([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 0], [1, 0], [1, 1]], "4 image points but 3 floor points"),
    ([[0, 0], [1, 1], [2, 2], [3, 3]], [[0, 0], [1, 0], [1, 1], [0, 1]], "degenerate"),
    ([[0, 0], [1, 0], [1, np.nan], [0, 1]], [[0, 0], [1, 0], [1, 1], [0, 1]], "finite"),
])
def test_bad_clicks(image: list, floor: list, problem: str) -> None:
    with pytest.raises(ValueError, match=problem):
        FloorHomography.from_points(image, floor)


def test_floor_plane_fit_and_anchor() -> None:
    r, t = camera_looking_at_floor(tilt_deg=20.0)
    depth = floor_depth(r, t)
    rng = np.random.default_rng(0)
    depth[rng.random(depth.shape) < 0.2] = 0.0  # holes
    depth[100:140, 300:340] -= 0.3  # an object standing on the floor: not part of the plane
    plane = FloorPlane.fit(depth, K, seed=1)
    n_true = r @ np.array([0.0, 0.0, 1.0])
    assert abs(plane.normal @ n_true) == pytest.approx(1.0, abs=1e-4) and plane.inlier_rms_m < 1e-3
    clicks = project(r, t, CORNERS)
    anchored = plane.anchored(clicks[:3], CORNERS[:3, :2], K)
    # A point 4 cm above the floor at (0.6, 0.4) drops onto (0.6, 0.4): no parallax, unlike the homography.
    above = r @ np.array([0.6, 0.4, 0.04]) + t
    assert anchored.to_floor_xyz(above) == pytest.approx((0.6, 0.4), abs=2e-3)
    assert anchored.height_m(above) == pytest.approx(0.04, abs=2e-3)
    h = FloorHomography.from_points(clicks, CORNERS[:, :2])
    u, v = project(r, t, np.array([0.6, 0.4, 0.04]))[0]
    assert np.hypot(*(np.array(h.to_floor(u, v)) - (0.6, 0.4))) > 0.01  # the ray meets the floor further on


def test_box_xyz_from_depth() -> None:
    depth = np.zeros((480, 640), np.float32)
    depth[200:260, 300:360] = 1.5
    box = BoxXYWH(300, 200, 60, 60)
    x, y, z = box_xyz_m(box, depth, K)
    assert z == pytest.approx(1.5) and x == pytest.approx(10 * 1.5 / 525) and y == pytest.approx(-10 * 1.5 / 525)
    assert box_xyz_m(BoxXYWH(0, 0, 20, 20), depth, K) is None  # no reading there
    assert box_xyz_m(box, None, K) is None and box_xyz_m(box, depth, None) is None
    assert locate(None, depth, K, None) == (None, None)
    xyz, floor = locate(box, depth, K, None)
    assert xyz is not None and floor is None


def test_calibrations_round_trip_through_files(tmp_path: Path) -> None:
    r, t = camera_looking_at_floor()
    h = FloorHomography.from_points(project(r, t, CORNERS), CORNERS[:, :2])
    path = save_calibration(h, session_calibration_path(tmp_path, "desk"))
    assert path == tmp_path / "floor" / "desk.json"
    back = load_calibration(path)
    assert isinstance(back, FloorHomography) and np.allclose(back.h_image_to_floor, h.h_image_to_floor)
    plane = FloorPlane.fit(floor_depth(r, t), K).anchored(project(r, t, CORNERS), CORNERS[:, :2], K)
    back_plane = load_calibration(save_calibration(plane, tmp_path / "p.json"))
    p = r @ np.array([0.3, 0.2, 0.0]) + t
    assert back_plane.to_floor_xyz(p) == pytest.approx(plane.to_floor_xyz(p))
    assert plane.to_floor_xyz(p) == pytest.approx((0.3, 0.2), abs=1e-3)


@pytest.mark.parametrize("content, problem", [
    (None, "not found"),
    ("{", "invalid JSON"),
    ('{"version": 9}', "version 1"),
    ('{"version": 1, "kind": "magic"}', "kind = 'magic'"),
    ('{"version": 1, "kind": "homography", "image_px": [[0, 0]], "floor_m": [[0, 0]]}', "at least 4"),
])
def test_bad_calibration_files(tmp_path: Path, content: str | None, problem: str) -> None:
    path = tmp_path / "floor.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(DatasetError, match=problem) as info:
        load_calibration(path)
    assert str(path) in str(info.value)


@pytest.mark.slow
def test_cli_floor_homography_and_plane(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main
    from sessions.synthetic.robot_scene import RobotScene
    from sessions.readers import write_sequence
    from sessions.frames import Frame, UNLABELLED

    scene = RobotScene(0)
    seq = write_sequence(tmp_path / "scene", "scene", 30.0,
                         [Frame(0, scene.load_colour(0), scene.load_depth(0), 0.0, UNLABELLED)],
                         source={"kinect": {"fx_px": 525.0, "fy_px": 525.0, "cx_px": 320.0, "cy_px": 240.0}})
    points = ";".join(f"{u:.2f},{v:.2f}={x},{y}" for (u, v), (x, y) in zip(scene.box_corners_px, scene.box_corners_m))
    assert main(["floor", "--sequence", str(seq), "--points", points, "--session", "desk",
                 "--home", str(tmp_path / "home")]) == 0
    h = load_calibration(tmp_path / "home" / "floor" / "desk.json")
    u, v = scene.cam.project(scene.to_camera(np.array([[0.6, 0.4, 0.0]])))[0]
    assert h.to_floor(u, v) == pytest.approx((0.6, 0.4), abs=2e-3)
    assert main(["floor", "--sequence", str(seq), "--points", points, "--plane",
                 "--out", str(tmp_path / "p.json")]) == 0
    plane = load_calibration(tmp_path / "p.json")
    # The plane fitted to the whole frame is the box top or the floor 6 cm below: either way parallel.
    top = scene.to_camera(np.array([[0.3, 0.2, 0.0]]))[0]
    assert plane.to_floor_xyz(top) == pytest.approx((0.3, 0.2), abs=0.03)
    assert main(["floor", "--sequence", str(seq), "--points", "1,2=3", "--out", str(tmp_path / "x.json")]) == 2
    assert "--points: item 1 '1,2=3' is not u,v=x,y" in capsys.readouterr().err
