"""rgbd on a small fixed subset of the randomised family's *test* scenes (issue 22): it stays above a band.

The band was measured after the design was frozen (docs/experiments.md, "issue 22 §3") and set with a margin:
these scenes are for reporting, nothing is tuned on them, and this test only guards against a change that breaks
the fusion on scenes nobody tuned it on (scene 1000 is one rgbd still fails on: a band, not a target). CT is randomised, so the mean over a few CT seeds is asserted, not each run.
"""

from __future__ import annotations

import numpy as np
import pytest

from sessions.evaluate import evaluate
from sessions.synthetic import make_scenario
from sessions.synthetic.random_scene import TEST_SEEDS
from tracker import registry
from tracker.types import run_sequence

SCENES = (1000, 1001)
"""The first two test scenes: a fixed subset, not picked by their content."""
CT_SEEDS = (0, 1, 2)
BAND_SR = {1000: 35.0, 1001: 68.0}
"""Lowest mean SR (%, Princeton rule) over ``CT_SEEDS`` accepted per scene: measured at commit a859ebf, 45.5
(50.0 / 43.25 / 43.25) and 77.9 (77.75 / 78.0 / 78.0), less 10 points for changes to CT's randomised search."""


@pytest.mark.slow
@pytest.mark.parametrize("scene", SCENES)
def test_rgbd_stays_above_its_band_on_unseen_test_scenes(scene: int) -> None:
    assert scene in TEST_SEEDS
    seq = make_scenario("random", seed=scene)
    gt = seq.ground_truth
    frames = [(f.colour_bgr, f.depth_m) for f in seq]
    srs = []
    for seed in CT_SEEDS:
        records = run_sequence(registry.create("rgbd", seed=seed), iter(frames), gt[0].box_xywh)
        srs.append(evaluate(gt, [r.box_xywh for r in records]).sr)
    assert float(np.mean(srs)) >= BAND_SR[scene], f"random:{scene} SR per CT seed {srs}"
