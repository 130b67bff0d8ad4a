"""VR-V on the five synthetic Kinect scenarios: it follows the target until the first occlusion.

Every frame up to the first disturbance is tracked (on book and approach, 150 frames, that is the
whole sequence, so approach's full 3.4 → 1.0 m run is covered), on two seeds: a single seed could
hide a failure the scene randomisation exposes.

VR-V has no scale estimate of its own; like ``rgbd`` (box size ∝ 1/depth) the driver here resizes
it from its own reported target depth, through the public ``resize``.
"""

from __future__ import annotations

import numpy as np
import pytest

from sessions.synthetic import SCENARIOS, make_scenario
from tracker.vrv import VRVParams, VRVTracker

FRAMES = 150  # events sit at fractions of the length; shorter makes glove2 leave at >100 px/frame
SEEDS = (0, 1)


def _first_disturbed(seq) -> int:
    """Index of the first frame where the target is partly hidden, out of view or absent."""
    for i, (gt, flags) in enumerate(zip(seq.ground_truth, seq.flags, strict=True)):
        if gt.box_xywh is None or flags.out_of_view or (flags.occluded or 0.0) > 0.0:
            return i
    return len(seq)


def _run_until(seq, stop: int, params: VRVParams) -> tuple[np.ndarray, np.ndarray]:
    frames = seq.frames()
    first = next(frames)
    box0 = seq.ground_truth[0].box_xywh
    trk = VRVTracker(params)
    z0 = trk.init(first.colour_bgr, first.depth_m, box0).detail.target_depth_m
    assert z0 is not None
    errors, inside = [], []
    for i, frame in zip(range(1, stop), frames):
        res = trk.step(frame.colour_bgr, frame.depth_m)
        assert not res.detail.no_measurement, f"frame {i}"
        z = res.detail.target_depth_m
        if z:
            trk.resize(box0.w * z0 / z, box0.h * z0 / z)
        g = seq.ground_truth[i].box_xywh
        cx, cy = res.box_xywh.centre
        errors.append(np.hypot(cx - g.centre[0], cy - g.centre[1]))
        inside.append(g.x <= cx <= g.x + g.w and g.y <= cy <= g.y + g.h)
    return np.array(errors), np.array(inside)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_follows_each_scenario_until_occluded(name, seed):
    seq = make_scenario(name, seed=seed, frames=FRAMES)
    stop = _first_disturbed(seq)
    assert stop >= 30, f"{name} seed {seed}: only {stop} undisturbed frames to test on"
    errors, inside = _run_until(seq, stop, VRVParams())
    where = f"{name} seed {seed}"
    assert inside.all(), f"{where}: centre left the GT box at frames {np.flatnonzero(~inside) + 1}"
    assert errors.mean() < 4.0, f"{where}: mean centre error {errors.mean():.1f} px"


def test_five_scenarios_are_covered():
    assert sorted(SCENARIOS) == sorted(["note", "book", "glove1", "glove2", "approach"])
