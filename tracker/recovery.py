"""CT's classifier as the appearance half of ``rgbd``'s recovery test (:mod:`tracker.rgbd`).

While the target is lost the classifier is frozen, but what it learnt *before* the loss may already hold the
occluder: a board creeping over the target for a dozen update frames teaches it the board, and it then scores the
reappeared target as background. The model learnt on the first frame alone never saw an occluder; with
``recover_first_model`` it also votes, so a depth-profile match needs either model to vouch for it
(``recover_depth_min_score`` × that model's reference score) — appearance and depth together, and no single
contaminated model with a veto.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from tracker.ct import CompressiveTracker, Grey
from tracker.feedback import FeedbackParams
from tracker.rgbd_state import FusionState, Model
from tracker.types import BoxXYWH

MIN_SCORE_OFF = -100.0
"""``recover_depth_min_score`` at the bottom of its range: depth alone."""


def model_of(core: CompressiveTracker) -> Model:
    """CT's naive-Bayes model as it is now (its arrays are replaced on each update, never written into)."""
    return core.mu_pos, core.sigma_pos, core.mu_neg, core.sigma_neg


def score_at(core: CompressiveTracker, grey: Grey, box: BoxXYWH) -> float:
    """CT's classifier response at ``box`` (its top-left, rounded)."""
    return core.detect(grey, np.array([[int(round(box.x)), int(round(box.y))]]))[1]


@contextmanager
def using(core: CompressiveTracker, model: Model) -> Iterator[CompressiveTracker]:
    """``core`` scoring with another model on its current feature layout (μ, σ stay comparable across resizes:
    :meth:`tracker.ct.CompressiveTracker.resize`); its own model is put back on exit."""
    own = model_of(core)
    core.mu_pos, core.sigma_pos, core.mu_neg, core.sigma_neg = model
    try:
        yield core
    finally:
        core.mu_pos, core.sigma_pos, core.mu_neg, core.sigma_neg = own


def score_with(core: CompressiveTracker, model: Model, grey: Grey, box: BoxXYWH) -> float:
    """:func:`score_at` with another model (:func:`using`)."""
    with using(core, model):
        return score_at(core, grey, box)


def looks_like_target(core: CompressiveTracker, s: FusionState, grey: Grey, box: BoxXYWH, fb: FeedbackParams) -> bool:
    """``recover_depth_min_score``: the frozen classifier's response at ``box`` is at least that × its reference,
    or (``recover_first_model``) the first frame's model's is at least that × its own. A surface a few centimetres
    from the target's depth (a distractor beside or behind it) has the target's depth profile; only appearance
    tells them apart."""
    floor = fb.recover_depth_min_score
    if floor <= MIN_SCORE_OFF or s.ref_score is None or s.ref_score <= 0:
        return True
    if score_at(core, grey, box) >= floor * s.ref_score:
        return True
    first, first_ref = s.first_model, s.first_ref_score
    if not fb.recover_first_model or first is None or first_ref is None or first_ref <= 0:
        return False
    return score_with(core, first, grey, box) >= floor * first_ref
