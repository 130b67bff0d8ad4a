"""Speed of the live path on the robot scene (pytest-benchmark; disabled by default, when each benchmark runs
once and checks its result).

    pytest tests/test_live_bench.py --benchmark-enable --benchmark-columns=mean,median,min,ops

Both benchmarks go over the same 60 pre-rendered 640×480 frames of the robot demo's scene: ``tracker_only``
is rgbd's init + steps (the reference), ``live_path`` the same tracker inside :class:`LiveTracker` in lockstep
with the floor mapping, the JSON message and a UDP send per frame. Their ratio is the live path's overhead;
``extra_info`` holds the frame-to-message latency p50/p99 of the last round (the issue's target: p99 ≤ 10 ms
at 30 fps on one core).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.live.guide import UdpGuide, UdpGuideReceiver
from app.live.run import LiveTracker, percentile
from app.robot.demo import calibrate
from sessions.frames import Sequence
from sessions.sources.replay import ReplaySource
from sessions.synthetic.robot_scene import RobotScene
from tracker import registry

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

N_FRAMES = 60


class Frames(Sequence):
    """Frames held in memory (so the benchmark times tracking, not rendering)."""

    def __init__(self, scene: RobotScene, n: int) -> None:
        super().__init__(scene.path, scene.name)
        self.kinect = scene.kinect
        self._frames = [(scene.load_colour(i), scene.load_depth(i)) for i in range(n)]
        self._gt = scene.ground_truth[:n]

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def ground_truth(self):  # noqa: ANN201
        return self._gt

    def load_colour(self, index: int) -> np.ndarray:
        return self._frames[index][0]

    def load_depth(self, index: int) -> np.ndarray:
        return self._frames[index][1]


@pytest.fixture(scope="module")
def scene_frames() -> tuple[RobotScene, Frames]:
    scene = RobotScene(0)
    return scene, Frames(scene, N_FRAMES)


def test_benchmark_tracker_only(benchmark, scene_frames) -> None:
    _, frames = scene_frames
    box = frames.ground_truth[0].box_xywh

    def run() -> list:
        tracker = registry.create("rgbd")
        out = [tracker.init(frames.load_colour(0), frames.load_depth(0), box)]
        out += [tracker.step(frames.load_colour(i), frames.load_depth(i)) for i in range(1, N_FRAMES)]
        return out

    results = benchmark(run)
    assert all(r.box_xywh is not None for r in results)


def test_benchmark_live_path(benchmark, scene_frames) -> None:
    scene, frames = scene_frames
    floor = calibrate(scene, "plane")
    rx = UdpGuideReceiver("udp://127.0.0.1:0")
    guide = UdpGuide("127.0.0.1", int(rx.url.rsplit(":", 1)[1]))

    def run():  # noqa: ANN202
        live = LiveTracker(ReplaySource(frames, paced=False), "rgbd", registry.get("rgbd").default_params(),
                           frames.ground_truth[0].box_xywh, guides=[guide], floor=floor, lockstep=True, warm=False)
        return live.run()

    try:
        summary = benchmark(run)
    finally:
        guide.close()
        rx.close()
    benchmark.extra_info["latency_p50_ms"] = percentile(summary.latencies_ms, 50)
    benchmark.extra_info["latency_p99_ms"] = percentile(summary.latencies_ms, 99)
    assert len(summary.records) == N_FRAMES and summary.skipped == 0
    assert all(m.floor_m is not None for m in summary.messages)
