"""A simulated follower robot: a unicycle that steers towards the guide stream's target on the floor.

Model (floor coordinates, metres; heading θ from the floor's x axis)::

    ẋ = v cos θ,  ẏ = v sin θ,  θ̇ = ω,   |v| ≤ v_max, |ω| ≤ ω_max

Controller, re-evaluated every ``control_dt_s``: e = target − position, α = heading error towards it.
Inside the **dead band** (|e| < ``dead_band_m``) the robot does nothing — the paper's controller "was
set to omit small deviations or noise", so tracking jitter around a resting target does not make it
hunt. Otherwise ω = clip(k_ω α), v = clip(k_v |e|)·max(cos α, 0) (it slows to turn, and turns on the
spot when the target is behind it).

The robot steers only on messages whose state is ``tracking``; on others (target lost, recovering,
absent) it keeps its last target — it goes to where the object was last seen and waits there. Time
is the messages' camera time ``t``, not the host clock: the simulation advances from one message's
``t`` to the next, so a run is the same however loaded the machine is.
"""

from __future__ import annotations

import csv
import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.live.guide import GuideMessage, UdpGuideReceiver
from tracker.params import param, validate


@dataclass(frozen=True)
class RobotParams:
    max_speed_m_s: float = param(0.25, unit="m/s", lo=0.01, hi=2.0, step=0.01, symbol="v_max", group="robot",
                                 doc="Speed limit. Larger: catches up sooner after a stop, overshoots bends more.")
    max_turn_rate_rad_s: float = param(2.0, unit="rad/s", lo=0.1, hi=10.0, step=0.1, symbol="ω_max", group="robot",
                                       doc="Turn-rate limit. Smaller: wider arcs at the path's bends.")
    speed_gain_per_s: float = param(1.5, unit="1/s", lo=0.1, hi=10.0, step=0.1, symbol="k_v", group="controller",
                                    doc="Speed per metre of distance to the target. Larger: follows closer, jerkier.")
    turn_gain_per_s: float = param(4.0, unit="1/s", lo=0.1, hi=20.0, step=0.1, symbol="k_ω", group="controller",
                                   doc="Turn rate per radian of heading error. Larger: points at the target faster.")
    dead_band_m: float = param(0.03, unit="m", lo=0.0, hi=0.5, step=0.005, symbol="d_0", group="controller",
                               doc="Distances to the target below this are ignored (the paper's controller "
                                   "omitted small deviations; it gives no value). Larger: calmer, but stops further "
                                   "from the target.")
    control_dt_s: float = param(0.01, unit="s", lo=0.001, hi=0.2, step=0.001, group="controller",
                                doc="Control and integration step between guide messages.")

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class RobotPose:
    t: float
    x_m: float
    y_m: float
    heading_rad: float
    target_m: tuple[float, float] | None


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass
class UnicycleRobot:
    params: RobotParams
    x_m: float
    y_m: float
    heading_rad: float
    t: float | None = None
    target_m: tuple[float, float] | None = None
    path: list[RobotPose] = field(default_factory=list)

    def command(self) -> tuple[float, float]:
        """(v, ω) the controller gives now."""
        if self.target_m is None:
            return 0.0, 0.0
        p = self.params
        ex, ey = self.target_m[0] - self.x_m, self.target_m[1] - self.y_m
        dist = math.hypot(ex, ey)
        if dist < p.dead_band_m:
            return 0.0, 0.0
        alpha = wrap(math.atan2(ey, ex) - self.heading_rad)
        w = float(np.clip(p.turn_gain_per_s * alpha, -p.max_turn_rate_rad_s, p.max_turn_rate_rad_s))
        v = min(p.speed_gain_per_s * dist, p.max_speed_m_s) * max(math.cos(alpha), 0.0)
        return v, w

    def advance_to(self, t: float) -> None:
        """Integrate from the last time to ``t`` in control steps (exact arcs for constant v, ω)."""
        if self.t is None:
            self.t = t
            return
        dt_total = t - self.t
        if dt_total <= 0:
            return
        steps = max(int(math.ceil(dt_total / self.params.control_dt_s)), 1)
        dt = dt_total / steps
        for _ in range(steps):
            v, w = self.command()
            if abs(w) < 1e-9:
                self.x_m += v * math.cos(self.heading_rad) * dt
                self.y_m += v * math.sin(self.heading_rad) * dt
            else:
                h1 = self.heading_rad + w * dt
                self.x_m += v / w * (math.sin(h1) - math.sin(self.heading_rad))
                self.y_m -= v / w * (math.cos(h1) - math.cos(self.heading_rad))
                self.heading_rad = wrap(h1)
        self.t = t

    def on_message(self, msg: GuideMessage) -> None:
        """Advance to the message's time, then take its target if the tracker is tracking."""
        self.advance_to(msg.t)
        if msg.state == "tracking" and msg.floor_m is not None:
            self.target_m = (float(msg.floor_m[0]), float(msg.floor_m[1]))
        self.path.append(RobotPose(float(self.t or 0.0), self.x_m, self.y_m, self.heading_rad, self.target_m))


class RobotSimServer:
    """The robot listening on a UDP guide stream, on its own thread (``ctrack robot-sim``, ``robot-demo``).

    ``stop_after_frame``: stop once a message for this frame id (or a later one) has arrived.
    ``idle_exit_s``: stop after this long without a message (None: run until ``stop()``).
    """

    def __init__(self, listen: str, robot: UnicycleRobot, *, stop_after_frame: int | None = None,
                 idle_exit_s: float | None = None) -> None:
        self.receiver = UdpGuideReceiver(listen)
        self.url = self.receiver.url
        self.robot = robot
        self.stop_after_frame = stop_after_frame
        self.idle_exit_s = idle_exit_s
        self.received: list[GuideMessage] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"robot-sim {self.url}", daemon=True)

    def start(self) -> RobotSimServer:
        self._thread.start()
        return self

    def _run(self) -> None:
        idle = 0.0
        try:
            while not self._stop.is_set():
                msg = self.receiver.receive(0.2)
                if msg is None:
                    idle += 0.2
                    if self.idle_exit_s is not None and idle >= self.idle_exit_s and self.received:
                        break
                    continue
                idle = 0.0
                with self._lock:
                    self.received.append(msg)
                    self.robot.on_message(msg)
                if self.stop_after_frame is not None and msg.frame >= self.stop_after_frame:
                    break
        finally:
            self.receiver.close()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout_s: float | None = None) -> bool:
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def snapshot(self) -> tuple[RobotPose | None, int]:
        with self._lock:
            return (self.robot.path[-1] if self.robot.path else None), len(self.received)


def write_path_csv(path: Path, poses: Iterable[RobotPose]) -> None:
    """The robot's path, one row per guide message: t, x, y, heading and the target it was steering to."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["t_s", "x_m", "y_m", "heading_rad", "target_x_m", "target_y_m"])
        for p in poses:
            tx, ty = p.target_m if p.target_m is not None else ("", "")
            wr.writerow([f"{p.t:.4f}", f"{p.x_m:.5f}", f"{p.y_m:.5f}", f"{p.heading_rad:.5f}", tx, ty])
