"""``ctrack robot-sim --listen udp://HOST:PORT``: a simulated robot following the guide stream of ``ctrack live``."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    from app.robot.sim import RobotParams

    defaults = RobotParams()
    p = sub.add_parser(
        "robot-sim",
        help="a simulated unicycle robot that follows a guide stream (ctrack live --guide udp://...)",
        description="Listen for guide messages and drive a unicycle robot (speed and turn-rate limits) towards each "
        "'tracking' message's floor position, ignoring deviations inside the dead band as the paper's controller did. "
        "Simulated time is the messages' camera time. One status line a second; the path goes to --out.",
    )
    p.add_argument("--listen", required=True, metavar="udp://HOST:PORT", help="where to receive the guide stream")
    p.add_argument("--start", default="0,0,0", metavar="x,y,heading_deg", help="start pose on the floor (m, degrees)")
    p.add_argument("--max-speed", type=float, default=defaults.max_speed_m_s, metavar="M_S")
    p.add_argument("--max-turn-rate", type=float, default=defaults.max_turn_rate_rad_s, metavar="RAD_S")
    p.add_argument("--dead-band", type=float, default=defaults.dead_band_m, metavar="M",
                   help=f"ignore targets closer than this (default {defaults.dead_band_m} m)")
    p.add_argument("--idle-exit", type=float, default=None, metavar="S",
                   help="stop after S seconds without a message (default: run until Ctrl+C)")
    p.add_argument("--out", type=Path, metavar="PATH.csv", help="write the robot's path (t, x, y, heading, target)")
    p.set_defaults(run=run)


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, h = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--start: expected x,y,heading_deg, got {text!r}") from None
    return x, y, math.radians(h)


def run(args: argparse.Namespace) -> int:
    from app.robot.sim import RobotParams, RobotSimServer, UnicycleRobot, write_path_csv

    params = RobotParams(max_speed_m_s=args.max_speed, max_turn_rate_rad_s=args.max_turn_rate,
                         dead_band_m=args.dead_band)
    robot = UnicycleRobot(params, *_pose(args.start))
    server = RobotSimServer(args.listen, robot, idle_exit_s=args.idle_exit).start()
    print(f"robot-sim: listening on {server.url}", file=sys.stderr, flush=True)
    try:
        while not server.join(1.0):
            pose, n = server.snapshot()
            if pose is not None:
                tgt = "none" if pose.target_m is None else f"({pose.target_m[0]:.3f}, {pose.target_m[1]:.3f})"
                away_cm = 0.0 if pose.target_m is None else 100 * math.dist(pose.target_m, (pose.x_m, pose.y_m))
                dist = "" if pose.target_m is None else f", {away_cm:.1f} cm away"
                print(f"robot-sim: t {pose.t:.2f} s | {n} messages | at ({pose.x_m:.3f}, {pose.y_m:.3f}) heading "
                      f"{math.degrees(pose.heading_rad):.0f}° | target {tgt}{dist}", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        server.stop()
        server.join(5)
    _, n = server.snapshot()
    if server.receiver.rejected:
        print(f"robot-sim: {len(server.receiver.rejected)} invalid message(s) ignored, e.g. "
              f"{server.receiver.rejected[0]}", file=sys.stderr)
    if args.out is not None:
        write_path_csv(args.out, robot.path)
    print(f"robot-sim: {n} message(s); final pose ({robot.x_m:.3f}, {robot.y_m:.3f}) after {time.process_time():.1f} "
          f"s of CPU" + (f"; path -> {args.out}" if args.out else ""), file=sys.stderr)
    return 0
