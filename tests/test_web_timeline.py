"""The labelling timeline (issue #19, missing): per-frame states, the strip, the labelled count."""

from __future__ import annotations

import numpy as np

from app.web import timeline_panel as tl
from sessions.store.types import Annotation, Origin
from tracker.types import BoxXYWH


def _ann(frame: int, box=(1, 1, 5, 5), origin=Origin.DRAWN, occluded=False, out_of_view=False) -> Annotation:
    return Annotation(frame, None if box is None else BoxXYWH(*box), occluded, out_of_view, origin,
                      origin is not Origin.INTERPOLATED, "t", 0.0)


def test_states_strip_and_progress():
    anns = {0: _ann(0), 1: _ann(1, origin=Origin.INTERPOLATED), 2: _ann(2, occluded=True),
            3: _ann(3, box=None), 4: _ann(4, box=None, out_of_view=True)}
    codes = tl.states(anns, 10, proposals=frozenset({4, 5, 6}))
    assert codes.tolist() == [tl.KEYFRAME, tl.INTERPOLATED, tl.OCCLUDED, tl.ABSENT, tl.OUT_OF_VIEW,
                              tl.PROPOSAL, tl.PROPOSAL, tl.UNLABELLED, tl.UNLABELLED, tl.UNLABELLED]
    assert tl.gaps(codes) == [(7, 9)]
    text = tl.progress_text(codes)
    assert text.startswith("**5 / 10 labelled**") and "2 proposal" in text and "unlabelled: 7–9" in text
    img = tl.strip(codes, 20, 6)  # two columns per frame
    assert img.shape == (6, 20, 3)
    assert (img[:, 0] == tl.COLOURS[tl.KEYFRAME]).all() and (img[:, 7] == tl.COLOURS[tl.ABSENT]).all()
    assert (img[:, 19] == tl.COLOURS[tl.UNLABELLED]).all()
    assert tl.cursor_span(3, 10, 20) == (6, 7) and tl.cursor_span(10, 10, 20) is None


def test_two_bands_share_the_band_height():
    a = np.full((48, 30, 3), 10, np.uint8)
    b = np.full((48, 30, 3), 200, np.uint8)
    both = tl.stack_bands(a, b)
    assert both.shape == (48, 30, 3)
    assert (both[:19] == 10).all() and (both[19:] == 200).all()


def test_depth_readout_and_colour_bar():
    d = np.zeros((4, 6), np.float32)
    d[2, 3] = 1.25
    assert tl.depth_at(d, 3.7, 2.2) == 1.25
    assert tl.depth_at(d, 0, 0) is None and tl.depth_at(d, 6, 0) is None and tl.depth_at(None, 1, 1) is None
    assert tl.depth_text(d, 3, 2) == "Depth at (3, 2): **1.250 m**"
    assert "no reading" in tl.depth_text(d, 0, 0) and "no depth" in tl.depth_text(None, 0, 0)
    bar = tl.depth_colour_bar(100, 4)
    assert bar.shape == (4, 100, 3) and not (bar[:, 0] == bar[:, -1]).all()  # near and far differ
