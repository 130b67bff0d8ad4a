"""The paper's robotic test end to end: overhead RGB-D scene → rgbd → floor position → UDP → simulated robot.

What runs (each piece the one ``ctrack live`` and ``ctrack robot-sim`` use):

1. :class:`~sessions.synthetic.robot_scene.RobotScene` renders the scene of Figure 11 (an orange
   hemisphere guided along a path over a 0.8 m × 0.6 m black box, hidden by a book at (0.6, 0.4)).
2. Floor calibration as a user would make it: the four box-top corners "clicked" (their projections,
   rounded to the pixel) with their floor coordinates → :class:`~sessions.floor.FloorHomography`; and
   the floor plane fitted to frame 0's depth on the box top, anchored by the same clicks →
   :class:`~sessions.floor.FloorPlane`, which drops the object's measured top onto the floor (no
   parallax). ``floor_method`` picks which one gives ``floor_m`` (default: the plane).
3. :class:`~app.live.run.LiveTracker` runs ``rgbd`` over a ``replay`` of the scene, initialised on the
   ground-truth box of frame 0, and sends every frame's guide message over a real UDP socket on
   loopback to :class:`~app.robot.sim.RobotSimServer`, a unicycle robot that starts at the path's start.
   By default the replay is in lockstep (every frame tracked, none skipped: the result does not depend
   on the machine's load); ``realtime`` paces it at 30 fps through the capture thread instead, skipping
   frames when the tracker is late, as with a camera.

Figures (the JSON keys of ``ctrack robot-demo --json``):

* ``tracking_deviation_cm``: |guidance position − the object's true floor position| per frame, over the
  frames where the object is fully visible (occluded frames excluded); the guidance position is the
  last floor position sent with state "tracking" (what the robot steers to).
* ``robot_deviation_cm``: the robot's distance to the designated path, at every message.
* ``reacquired_frames``: frames from the book lifting (the first frame after the full occlusion with at
  least half the object visible) to the first "tracking" message within 5 cm of the object (null:
  never).
* ``latency_ms``: frame received → its guide message ready (``p50``, ``p99``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.live.guide import UdpGuide
from app.live.run import LiveSummary, LiveTracker, percentile
from app.robot.sim import RobotParams, RobotSimServer, UnicycleRobot, write_path_csv
from sessions.floor import FloorCalibration, FloorHomography, FloorPlane
from sessions.sources.base import CameraIntrinsics
from sessions.sources.replay import ReplaySource
from sessions.synthetic.robot_scene import BOX_SIZE_M, LABEL_BOX, OCCLUSION_POINT_M, RobotScene, distance_to_path
from tracker import registry

#: A re-acquired target is within this distance of the object (the paper's 5 cm).
REACQUIRED_WITHIN_M = 0.05
TARGETS = {"tracking_deviation_cm.p95": 5.0, "robot_deviation_cm.p50": 5.0, "reacquired_frames": 15,
           "latency_ms.p99": 10.0}


@dataclass
class DemoResult:
    seed: int
    figures: dict[str, Any]
    summary: LiveSummary
    robot_path: list[Any]
    scene: RobotScene
    floor_method: str
    received: int = 0
    """Guide messages the robot received (over UDP; equal to the frames tracked unless datagrams were lost)."""
    files: dict[str, Path] = field(default_factory=dict)

    def target_lines(self) -> list[str]:
        f = self.figures
        checks = [
            ("tracking deviation p95", f["tracking_deviation_cm"]["p95"], "cm", "<",
             TARGETS["tracking_deviation_cm.p95"]),
            ("robot deviation p50", f["robot_deviation_cm"]["p50"], "cm", "<", TARGETS["robot_deviation_cm.p50"]),
            ("re-acquired after the book lifts", f["reacquired_frames"], "frames", "<=", TARGETS["reacquired_frames"]),
            ("frame-to-message latency p99", f["latency_ms"]["p99"], "ms", "<=", TARGETS["latency_ms.p99"]),
        ]
        out = []
        for name, value, unit, op, bound in checks:
            ok = value is not None and (value < bound if op == "<" else value <= bound)
            if value is None:
                shown = "never"
            else:
                shown = f"{value:.1f} {unit}" if isinstance(value, float) else f"{value} {unit}"
            out.append(f"  {'met   ' if ok else 'MISSED'} {name}: {shown} (target {op} {bound:g} {unit})")
        return out


def _stats(values: list[float], qs: dict[str, float]) -> dict[str, float | None]:
    if not values:
        return {k: None for k in qs}
    return {k: round(float(np.max(values) if q == 100 else np.percentile(values, q)), 2) for k, q in qs.items()}


def calibrate(scene: RobotScene, method: str) -> FloorCalibration:
    """The floor calibration a user would make on this scene (see the module docstring)."""
    clicks = np.round(scene.box_corners_px * 2) / 2  # clicked to the half pixel
    if method == "homography":
        return FloorHomography.from_points(clicks, scene.box_corners_m)
    if method != "plane":
        raise ValueError(f"--floor: expected homography or plane, got {method!r}")
    k = scene.kinect
    intr = CameraIntrinsics(k.fx_px, k.fy_px, k.cx_px, k.cy_px, *scene.image_size, "synthetic sensor model")
    box_top = scene.render(0)[2] == LABEL_BOX
    box_top &= scene.occluded[0] == 0.0  # (the object is small; RANSAC takes the box top as the dominant plane)
    plane = FloorPlane.fit(scene.load_depth(0), intr, mask=box_top, tolerance_m=0.008)
    return plane.anchored(clicks, scene.box_corners_m, intr)


def figures(scene: RobotScene, summary: LiveSummary, robot_xy: np.ndarray) -> dict[str, Any]:
    by_frame = {m.frame: m for m in summary.messages}
    truth = scene.target_floor_m
    held: tuple[float, float] | None = None
    track_dev: list[float] = []
    for i in range(len(scene)):
        m = by_frame.get(i)
        if m is not None and m.state == "tracking" and m.floor_m is not None:
            held = m.floor_m
        if scene.occluded[i] > 0 or held is None:
            continue
        track_dev.append(100 * math.dist(held, truth[i]))
    robot_dev = (100 * distance_to_path(robot_xy, scene.path_m)).tolist() if len(robot_xy) else []
    lift = scene.reacquisition_start()
    reacq = None
    if lift is not None:
        for m in summary.messages:
            if (m.frame >= lift and m.state == "tracking" and m.floor_m is not None
                    and math.dist(m.floor_m, truth[m.frame]) < REACQUIRED_WITHIN_M):
                reacq = m.frame - lift
                break
    return {
        "tracking_deviation_cm": _stats(track_dev, {"p50": 50, "p95": 95, "max": 100}),
        "robot_deviation_cm": _stats(robot_dev, {"p50": 50, "p95": 95, "max": 100}),
        "reacquired_frames": reacq,
        "latency_ms": {"p50": round(percentile(summary.latencies_ms, 50), 3),
                       "p99": round(percentile(summary.latencies_ms, 99), 3)},
    }


def run_demo(seed: int = 0, *, floor_method: str = "plane", realtime: bool = False, params: Any = None,
             robot: RobotParams | None = None, out_dir: Path | None = None, texture_dir: Path | None = None,
             on_status: Any = None) -> DemoResult:
    scene = RobotScene(seed, texture_dir=texture_dir)
    floor = calibrate(scene, floor_method)
    path = scene.path_m
    heading = math.atan2(path[5, 1] - path[0, 1], path[5, 0] - path[0, 0])
    bot = UnicycleRobot(robot if robot is not None else RobotParams(), float(path[0, 0]), float(path[0, 1]), heading)
    server = RobotSimServer("udp://127.0.0.1:0", bot, stop_after_frame=len(scene) - 1).start()
    guide = UdpGuide("127.0.0.1", int(server.url.rsplit(":", 1)[1]))
    source = ReplaySource(scene, uri=f"replay:synthetic robot scene seed {seed}", paced=realtime)
    spec = registry.get("rgbd")
    live = LiveTracker(source, "rgbd", params if params is not None else spec.default_params(),
                       scene.ground_truth[0].box_xywh, guides=[guide], floor=floor, lockstep=not realtime,
                       on_status=on_status)
    try:
        summary = live.run()
    finally:
        guide.close()
    last = summary.messages[-1].frame if summary.messages else -1
    server.stop_after_frame = last
    deadline = time.monotonic() + 30
    while server.snapshot()[1] < len(summary.messages) and time.monotonic() < deadline:
        time.sleep(0.05)
    server.stop()
    server.join(10)
    robot_xy = np.array([(p.x_m, p.y_m) for p in bot.path]) if bot.path else np.zeros((0, 2))
    result = DemoResult(seed, figures(scene, summary, robot_xy), summary, list(bot.path), scene, floor_method,
                        received=server.snapshot()[1])
    if out_dir is not None:
        result.files = write_outputs(result, Path(out_dir))
    return result


# ---------------------------------------------------------------- outputs

_SCALE_PX_PER_M = 1000
_MARGIN_PX = 70


def _to_px(xy: Any) -> tuple[int, int]:
    x, y = xy
    h = int(BOX_SIZE_M[1] * _SCALE_PX_PER_M) + 2 * _MARGIN_PX
    return int(round(_MARGIN_PX + x * _SCALE_PX_PER_M)), int(round(h - _MARGIN_PX - y * _SCALE_PX_PER_M))


def plot(result: DemoResult) -> np.ndarray:
    """Figure 11c's layout: the designated path, the tracked path (red) and the robot's path (green) on the box."""
    w = int(BOX_SIZE_M[0] * _SCALE_PX_PER_M) + 2 * _MARGIN_PX
    h = int(BOX_SIZE_M[1] * _SCALE_PX_PER_M) + 2 * _MARGIN_PX + 60
    img = np.full((h, w, 3), 255, np.uint8)
    cv2.rectangle(img, _to_px((0, 0)), _to_px(BOX_SIZE_M), (60, 60, 60), 1, cv2.LINE_AA)
    for v in np.arange(0.0, BOX_SIZE_M[0] + 1e-9, 0.1):
        x, y = _to_px((v, 0))
        cv2.line(img, (x, y), (x, y + 6), (0, 0, 0), 1)
        cv2.putText(img, f"{v:.1f}", (x - 12, y + 22), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for v in np.arange(0.0, BOX_SIZE_M[1] + 1e-9, 0.1):
        x, y = _to_px((0, v))
        cv2.line(img, (x - 6, y), (x, y), (0, 0, 0), 1)
        cv2.putText(img, f"{v:.1f}", (x - 42, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    bx, by = _to_px(OCCLUSION_POINT_M)
    cv2.rectangle(img, (bx - 40, by - 30), (bx + 40, by + 30), (170, 170, 170), 1, cv2.LINE_AA)
    cv2.putText(img, "book", (bx - 18, by - 36), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (120, 120, 120), 1, cv2.LINE_AA)
    cv2.polylines(img, [np.array([_to_px(p) for p in result.scene.path_m], np.int32)], False, (0, 0, 0), 3, cv2.LINE_AA)
    run: list[tuple[int, int]] = []
    for m in result.summary.messages + [None]:  # type: ignore[list-item]
        if m is not None and m.state == "tracking" and m.floor_m is not None:
            run.append(_to_px(m.floor_m))
        elif run:
            cv2.polylines(img, [np.array(run, np.int32)], False, (0, 0, 230), 1, cv2.LINE_AA)
            run = []
    robot = np.array([_to_px((p.x_m, p.y_m)) for p in result.robot_path], np.int32)
    if len(robot):
        cv2.polylines(img, [robot], False, (0, 170, 0), 2, cv2.LINE_AA)
    f = result.figures
    tdev, rdev = f["tracking_deviation_cm"], f["robot_deviation_cm"]
    lines = [f"robot demo, seed {result.seed} (floor by {result.floor_method}): black designated path, red tracked, "
             f"green robot",
             f"tracking deviation p50 {tdev['p50']} / p95 {tdev['p95']} cm; robot deviation p50 {rdev['p50']} cm; "
             "re-acquired " + ("never" if f["reacquired_frames"] is None else f"{f['reacquired_frames']} frames")
             + " after the book lifts"]
    for k, text in enumerate(lines):
        cv2.putText(img, text, (10, h - 38 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_outputs(result: DemoResult, out: Path) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = {"plot": out / "figure11c.png", "figures": out / "figures.json", "guide": out / "guide.jsonl",
             "robot": out / "robot.csv"}
    ok, png = cv2.imencode(".png", plot(result))
    if not ok:
        raise ValueError("cannot encode the plot")
    files["plot"].write_bytes(png.tobytes())
    files["figures"].write_text(json.dumps({"seed": result.seed, "floor": result.floor_method, **result.figures},
                                           indent=1))
    files["guide"].write_text("".join(m.to_json() + "\n" for m in result.summary.messages))
    write_path_csv(files["robot"], result.robot_path)
    return files


__all__ = ["DemoResult", "TARGETS", "calibrate", "figures", "plot", "run_demo", "write_outputs"]
