"""``mil``: OpenCV's ``cv2.TrackerMIL`` (Babenko et al. 2009 style) behind the Tracker interface.

A baseline for every table. It is *not* the MIL of the paper's Table 3 (see
``shared/notes/baselines.md``). When OpenCV's ``update`` reports failure the previous box is kept,
so the tracker never reports the target absent. Thread count is the caller's business (``ctrack
bench`` pins it to one).

Reproducibility: cv2.TrackerMIL draws from random state inside OpenCV that ``cv2.setRNGSeed`` does
not reach, so a run depends on how many MIL runs the process made before it (measured in
docs/experiments.md). Only the first run in a fresh process matches
``shared/notes/baselines.md``. The seed cannot control it, so the spec is marked randomised: tables
then report MIL as mean ± sd over runs like CT, instead of one arbitrary draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.params import param, validate
from tracker.registry import TrackerSpec, register
from tracker.types import BoxXYWH, StepResult, Tracker


@dataclass(frozen=True)
class MILParams:
    """``cv2.TrackerMIL.Params``; defaults are OpenCV's."""

    sampler_init_in_radius: float = param(3.0, lo=0.5, hi=50.0, step=0.5, unit="px", group="sampling",
                                          doc="Radius for positive samples at initialisation.")
    sampler_init_max_neg_num: int = param(65, lo=1, hi=10000, step=1, unit="count", group="sampling",
                                          doc="Negative samples at initialisation.")
    sampler_search_win_size: float = param(25.0, lo=1.0, hi=300.0, step=1.0, unit="px", group="sampling",
                                           doc="Search radius for the new position. Larger: faster motion, slower.")
    sampler_track_in_radius: float = param(4.0, lo=0.5, hi=50.0, step=0.5, unit="px", group="sampling",
                                           doc="Radius for positive samples during tracking.")
    sampler_track_max_pos_num: int = param(100000, lo=1, hi=1000000, step=1, unit="count", group="sampling",
                                           doc="Most positive samples per update.")
    sampler_track_max_neg_num: int = param(65, lo=1, hi=10000, step=1, unit="count", group="sampling",
                                           doc="Negative samples per update.")
    feature_set_num_features: int = param(250, lo=1, hi=5000, step=1, unit="count", group="features",
                                          doc="Haar features in the pool. Larger: more discriminative, slower.")

    def __post_init__(self) -> None:
        validate(self)

    def to_cv(self) -> cv2.TrackerMIL.Params:
        p = cv2.TrackerMIL.Params()
        p.samplerInitInRadius = self.sampler_init_in_radius
        p.samplerInitMaxNegNum = self.sampler_init_max_neg_num
        p.samplerSearchWinSize = self.sampler_search_win_size
        p.samplerTrackInRadius = self.sampler_track_in_radius
        p.samplerTrackMaxPosNum = self.sampler_track_max_pos_num
        p.samplerTrackMaxNegNum = self.sampler_track_max_neg_num
        p.featureSetNumFeatures = self.feature_set_num_features
        return p


@dataclass(frozen=True)
class MILDetail:
    """Whether OpenCV reported success this frame (on failure the previous box was kept)."""

    ok: bool


def _int_rect(box: BoxXYWH) -> tuple[int, int, int, int]:
    return (int(round(box.x)), int(round(box.y)), max(int(round(box.w)), 1), max(int(round(box.h)), 1))


class MILTracker(Tracker):
    name = "mil"

    def __init__(self, params: MILParams, seed: int = 0) -> None:
        self.params = params
        self._cv: cv2.TrackerMIL | None = None
        self._box: BoxXYWH | None = None

    def init(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None, box_xywh: BoxXYWH) -> StepResult:
        box = BoxXYWH(*box_xywh).validate("MIL initial box")
        self._cv = cv2.TrackerMIL.create(self.params.to_cv())
        self._cv.init(colour_bgr, _int_rect(box))
        self._box = box
        return StepResult(box)

    def step(self, colour_bgr: np.ndarray, depth_m: np.ndarray | None) -> StepResult:
        if self._cv is None or self._box is None:
            raise RuntimeError("mil: step() before init()")
        ok, rect = self._cv.update(colour_bgr)
        if ok:
            self._box = BoxXYWH(*(float(v) for v in rect))
        return StepResult(self._box, None, MILDetail(bool(ok)))


register(
    TrackerSpec(
        name="mil",
        summary="OpenCV TrackerMIL baseline (not the paper's MIL)",
        params_type=MILParams,
        factory=lambda p, seed: MILTracker(p, seed),
        randomised=True,  # not seedable, but not reproducible either: see the module docstring
        presets={"default": MILParams()},
    )
)
