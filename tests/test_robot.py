"""Robot guidance: the unicycle follower, ctrack robot-sim over a real socket, and the paper's robotic test."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.live.guide import GuideMessage, UdpGuide
from app.robot.sim import RobotParams, UnicycleRobot
from sessions.synthetic.robot_scene import OCCLUSION_POINT_M, RobotScene, distance_to_path, rounded_path
from tracker.types import BoxXYWH

REPO = Path(__file__).resolve().parents[1]


def msg(t: float, frame: int, floor: tuple[float, float] | None, state: str = "tracking") -> GuideMessage:
    return GuideMessage(t, frame, state, BoxXYWH(1, 1, 2, 2) if floor else None, None, floor, 1.0)


def test_dead_band_ignores_small_deviations() -> None:
    p = RobotParams(dead_band_m=0.03)
    bot = UnicycleRobot(p, 0.0, 0.0, 0.0)
    for i in range(60):
        bot.on_message(msg(i / 30, i, (0.02 * math.cos(i), 0.02 * math.sin(i))))  # 2 cm jitter around the robot
    assert (bot.x_m, bot.y_m, bot.heading_rad) == (0.0, 0.0, 0.0)
    bot.on_message(msg(2.0, 60, (0.5, 0.0)))
    bot.on_message(msg(10.0, 61, (0.5, 0.0)))
    assert 0.5 - bot.x_m < 0.03 + 1e-6 and bot.x_m < 0.5  # stops at the edge of the dead band, short of the target


def test_speed_and_turn_rate_limits() -> None:
    p = RobotParams(max_speed_m_s=0.2, max_turn_rate_rad_s=1.0, dead_band_m=0.0)
    bot = UnicycleRobot(p, 0.0, 0.0, 0.0)
    bot.on_message(msg(0.0, 0, (0.0, 5.0)))  # 90° to the left, far away
    prev = (bot.x_m, bot.y_m, bot.heading_rad)
    for k in range(1, 200):
        bot.advance_to(k * 0.05)
        step = math.hypot(bot.x_m - prev[0], bot.y_m - prev[1])
        turn = abs((bot.heading_rad - prev[2] + math.pi) % (2 * math.pi) - math.pi)
        assert step <= 0.2 * 0.05 + 1e-6 and turn <= 1.0 * 0.05 + 1e-6
        prev = (bot.x_m, bot.y_m, bot.heading_rad)
    assert bot.heading_rad == pytest.approx(math.pi / 2, abs=0.05) and bot.y_m > 1.0


def test_follows_a_moving_target_and_holds_the_last_one_when_lost() -> None:
    p = RobotParams()
    bot = UnicycleRobot(p, 0.0, 0.0, 0.0)
    v = 0.12
    for i in range(150):  # 5 s along +x at 12 cm/s
        bot.on_message(msg(i / 30, i, (v * i / 30, 0.0)))
    lag = v * 149 / 30 - bot.x_m
    assert abs(bot.y_m) < 1e-9 and lag == pytest.approx(v / p.speed_gain_per_s, abs=0.02)
    for i in range(150, 240):  # lost: the target is where it was last seen
        bot.on_message(msg(i / 30, i, (2.0, 2.0), state="lost"))
    assert bot.target_m == pytest.approx((v * 149 / 30, 0.0))
    assert v * 149 / 30 - bot.x_m < p.dead_band_m + 1e-6


@pytest.mark.slow
def test_robot_sim_cli_over_a_real_udp_socket(tmp_path: Path) -> None:
    out = tmp_path / "path.csv"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "robot-sim", "--listen", "udp://127.0.0.1:0",
                             "--idle-exit", "1.5", "--out", str(out), "--start", "0,0,0"],
                            cwd=REPO, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, env=env)
    try:
        line = proc.stderr.readline()
        assert line.startswith("robot-sim: listening on udp://127.0.0.1:"), line
        guide = UdpGuide("127.0.0.1", int(line.strip().rsplit(":", 1)[1]))
        for i in range(90):  # target moving along +y at 15 cm/s, 3 s
            guide.send(msg(i / 30, i, (0.0, 0.15 * i / 30)))
            time.sleep(0.002)
        guide.close()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0, err
    assert "robot-sim: 90 message(s)" in err
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 90
    last = rows[-1]
    assert float(last["t_s"]) == pytest.approx(89 / 30, abs=1e-4)
    # It turned to +y and follows the target, v / k_v behind it.
    assert abs(float(last["x_m"])) < 0.02
    assert float(last["y_m"]) == pytest.approx(0.15 * 89 / 30 - 0.15 / RobotParams().speed_gain_per_s, abs=0.03)


def test_designated_path_geometry() -> None:
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    path = rounded_path(corners, 0.1)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= 0.0021
    assert distance_to_path(np.array([[0.5, 0.0], [1.0, 0.5]]), path) == pytest.approx([0, 0], abs=1e-4)
    # The corner is cut by r(√2 − 1) at the bisector.
    assert distance_to_path(np.array([[1.0, 0.0]]), path)[0] == pytest.approx(0.1 * (math.sqrt(2) - 1), abs=2e-3)


@pytest.mark.slow
def test_robot_scene_ground_truth() -> None:
    scene = RobotScene(3)
    assert scene.ground_truth[0].box_xywh is not None and scene.occluded[0] == 0.0
    # The object stops at (0.6, 0.4) and the book hides it there completely, for seconds.
    full = np.flatnonzero(scene.occluded >= 1.0)
    assert len(full) >= 2.5 * scene.fps
    assert np.allclose(scene.target_floor_m[full], OCCLUSION_POINT_M, atol=0.005)
    lift = scene.reacquisition_start()
    assert lift is not None and lift > full[-1] and scene.occluded[lift] <= 0.5
    # GT box = the bounding box of the rendered object where it is fully visible.
    labels = scene.render(0)[2]
    rows, cols = np.nonzero(labels == 2)
    gt = scene.ground_truth[0].box_xywh
    assert (cols.min(), rows.min(), cols.max() + 1 - cols.min(), rows.max() + 1 - rows.min()) == tuple(gt)
    depth = scene.load_depth(0)
    assert np.median(depth[rows, cols]) < np.median(depth[labels == 1])  # the dome is nearer than the box top


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[dict, Path]]:
    """``ctrack robot-demo --seed N --json --out DIR`` on two seeds (each about a minute on a loaded machine), both
    at once: pytest runs one test at a time, so the second process has a core of its own."""
    runs = {}
    for seed in (0, 1):
        folder = tmp_path_factory.mktemp(f"demo{seed}")
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "robot-demo", "--seed", str(seed), "--json", "--out",
                                 str(folder)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                stdin=subprocess.DEVNULL)
        runs[seed] = (proc, folder)
    out: dict[int, tuple[dict, Path]] = {}
    try:
        for seed, (proc, folder) in runs.items():
            stdout, stderr = proc.communicate(timeout=1200)
            assert proc.returncode == 0, stderr
            out[seed] = (json.loads(stdout), folder)
    finally:
        for proc, _ in runs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return out


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_robot_demo_runs_end_to_end(demos: dict[int, tuple[dict, Path]], seed: int) -> None:
    figures, folder = demos[seed]
    assert set(figures) == {"tracking_deviation_cm", "robot_deviation_cm", "reacquired_frames", "latency_ms"}
    assert set(figures["tracking_deviation_cm"]) == set(figures["robot_deviation_cm"]) == {"p50", "p95", "max"}
    assert set(figures["latency_ms"]) == {"p50", "p99"}
    assert (folder / "figure11c.png").stat().st_size > 10_000
    scene = RobotScene(seed)
    guide = [GuideMessage.from_json(line) for line in (folder / "guide.jsonl").read_text().splitlines()]
    robot = list(csv.DictReader((folder / "robot.csv").open()))
    # Every frame tracked and its message delivered to the robot over UDP.
    assert [m.frame for m in guide] == list(range(len(scene))) and len(robot) == len(scene)
    # Up to the book, the tracked floor position is within the paper's 5 cm of the object, nearly always.
    before = [m for m in guide if m.frame < scene.events["book over the object"][0]]
    dev = [100 * math.dist(m.floor_m, scene.target_floor_m[m.frame]) for m in before if m.floor_m is not None]
    assert len(dev) == len(before) and np.percentile(dev, 95) < 5.0
    assert figures["robot_deviation_cm"]["p50"] < 5.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_robot_demo_meets_the_papers_targets(demos: dict[int, tuple[dict, Path]], seed: int) -> None:
    figures, _ = demos[seed]
    assert figures["tracking_deviation_cm"]["p95"] < 5.0
    assert figures["robot_deviation_cm"]["p50"] < 5.0
    assert figures["reacquired_frames"] is not None and figures["reacquired_frames"] <= 15
