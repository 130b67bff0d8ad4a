"""Speed harness for VR-V on 640×480 Kinect-like frames (pytest-benchmark; disabled by default, when it only
checks that the stepped tracker stays on the target).

    pytest tests/test_vrv_bench.py --benchmark-enable --benchmark-columns=mean,median,min,ops

``ops`` is steps (frames) per second. The full-frame enhancement benchmark is the reference the
ROI-limited design is measured against in the same run.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sessions.synthetic import make_scenario
from tracker import registry
from tracker.depth import enhance_depth

N_FRAMES = 30


@pytest.fixture(scope="module")
def book():
    seq = make_scenario("book", seed=0, frames=N_FRAMES)
    frames = [(f.colour_bgr, f.depth_m) for f in seq.frames()]
    return frames, seq.ground_truth


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["default", "depth-only"])
def test_benchmark_vrv_step_640x480(benchmark, book, preset):
    frames, gt = book
    assert frames[0][1].shape == (480, 640)
    tracker = registry.create("vrv", registry.get("vrv").preset(preset))
    tracker.init(*frames[0], gt[0].box_xywh)
    # Cycle through frames 1..N−1 and back: consecutive frames stay consecutive except at the wrap, where
    # the target jumps back, so the tracker is re-pointed at the first frame's box then.
    order = itertools.cycle(range(1, N_FRAMES))

    def step():
        i = next(order)
        if i == 1:
            tracker.reset(gt[0].box_xywh.centre)
        return i, tracker.step(*frames[i])

    i, result = benchmark(step)
    g = gt[i].box_xywh
    cx, cy = result.box_xywh.centre
    assert not result.detail.no_measurement
    assert g.x <= cx <= g.x + g.w and g.y <= cy <= g.y + g.h


@pytest.mark.slow
def test_benchmark_full_frame_enhancement_reference(benchmark, book):
    frames, _ = book
    depth = frames[0][1]
    grey, valid = benchmark(lambda: enhance_depth(depth, 0.5, 4.5))
    assert grey.shape == (480, 640) and (grey[valid] > 0).all() and not grey[~valid].any()
