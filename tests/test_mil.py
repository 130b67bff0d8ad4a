"""The MIL baseline wraps cv2.TrackerMIL: OpenCV's parameters pass through, failures keep the last box."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker import registry
from tracker.mil import MILDetail, MILParams, MILTracker
from tracker.types import BoxXYWH, run_sequence


def _drifting(n: int = 10):
    rng = np.random.default_rng(0)
    background = cv2.resize(rng.integers(60, 140, (30, 40, 3), dtype=np.uint8), (320, 240))
    texture = cv2.resize(rng.choice(np.array([0, 255], dtype=np.uint8), (8, 8, 3)), (40, 40),
                         interpolation=cv2.INTER_NEAREST)
    frames, boxes = [], []
    for i in range(n):
        f = background.copy()
        x, y = 100 + 3 * i, 90 + i
        f[y : y + 40, x : x + 40] = texture
        frames.append(f)
        boxes.append(BoxXYWH(x, y, 40, 40))
    return frames, boxes


def test_params_reach_opencv():
    cv = MILParams(sampler_search_win_size=40.0, feature_set_num_features=120).to_cv()
    assert cv.samplerSearchWinSize == 40.0 and cv.featureSetNumFeatures == 120
    defaults = cv2.TrackerMIL_Params()
    ours = MILParams().to_cv()
    for name in ("samplerInitInRadius", "samplerInitMaxNegNum", "samplerSearchWinSize", "samplerTrackInRadius",
                 "samplerTrackMaxPosNum", "samplerTrackMaxNegNum", "featureSetNumFeatures"):
        assert getattr(ours, name) == getattr(defaults, name), name


def _last_box_and_details() -> tuple[BoxXYWH, list[bool]]:
    frames, boxes = _drifting()
    recs = list(run_sequence(registry.create("mil"), ((f, None) for f in frames), boxes[0]))
    return recs[-1].box_xywh, [isinstance(r.detail, MILDetail) for r in recs[1:]]


@pytest.mark.slow
def test_mil_follows_a_slow_target():
    # In a fresh process: cv2.TrackerMIL's result depends on what the process did before (not on
    # cv2.setRNGSeed: other tests' OpenCV and Dask activity moved its last box by up to 9 px).
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:
        last, details = pool.apply(_last_box_and_details)
    true = _drifting()[1][-1]
    assert abs(last.x - true.x) <= 4 and abs(last.y - true.y) <= 4
    assert all(details)


class _FailingCV:
    """Stands in for cv2.TrackerMIL after init: update reports failure with a junk rectangle."""

    def update(self, image):
        return False, (0, 0, 0, 0)


def test_failure_keeps_the_previous_box():
    frames, boxes = _drifting(3)
    t = MILTracker(MILParams())
    t.init(frames[0], None, boxes[0])
    ok = t.step(frames[1], None)
    t._cv = _FailingCV()
    failed = t.step(frames[2], None)
    assert failed.box_xywh == ok.box_xywh and failed.detail == MILDetail(False)


def test_step_before_init_and_bad_params():
    with pytest.raises(RuntimeError, match="before init"):
        MILTracker(MILParams()).step(np.zeros((10, 10, 3), np.uint8), None)
    with pytest.raises(ValueError, match="sampler_search_win_size"):
        MILParams(sampler_search_win_size=0.0)
