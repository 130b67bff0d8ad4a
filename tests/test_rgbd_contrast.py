"""``rgbd``'s relief test (``recover_contrast``: :func:`tracker.target_depth.surround_contrast`)."""

from __future__ import annotations

import numpy as np
import pytest

from tracker import registry
from tracker import target_depth as td
from tracker.feedback import FeedbackParams, Mode
from tracker.types import BoxXYWH

H, W = 240, 320
BOX = BoxXYWH(140.0, 100.0, 30.0, 30.0)


def slanted_floor(z0: float = 1.3, per_row_m: float = 0.004, per_col_m: float = 0.001) -> np.ndarray:
    """A plane seen at a slant: depth linear in the pixel position (4 mm a row: a floor at ~50° to the view)."""
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float32)
    return (z0 + per_row_m * (rows - 115) + per_col_m * (cols - 155)).astype(np.float32)


def with_dome(depth: np.ndarray, box: BoxXYWH, height_m: float) -> np.ndarray:
    """``depth`` with a dome of ``height_m`` standing out of it over ``box`` (its inscribed disc)."""
    out = depth.copy()
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float32)
    cx, cy = box.centre
    r2 = ((cols + 0.5 - cx) ** 2 + (rows + 0.5 - cy) ** 2) / (box.w / 2) ** 2
    inside = r2 < 1.0
    out[inside] -= height_m * np.sqrt(1.0 - r2[inside])
    return out


def test_a_slanted_plane_has_no_relief_and_a_dome_on_it_has_its_height() -> None:
    fb = FeedbackParams()
    floor = slanted_floor()
    z = float(floor[115, 155])
    flat = td.surround_contrast(floor, BOX, z, fb)
    assert flat is not None and abs(flat) < 0.002  # across the box the floor changes by 12 cm
    dome = td.surround_contrast(with_dome(floor, BOX, 0.04), BOX, z, fb)
    assert dome is not None and 0.02 < dome < 0.04


def test_a_neighbour_on_one_side_lowers_one_axis_only() -> None:
    fb = FeedbackParams()
    depth = with_dome(slanted_floor(), BOX, 0.04)
    x0, x1 = int(BOX.x + BOX.w), int(BOX.x + BOX.w + 20)
    depth[90:140, x0:x1] = 0.9  # a nearer surface right of the box: the x axis says "in a hollow"
    c = td.surround_contrast(depth, BOX, 1.3, fb)
    assert c is not None and c > 0.02


def test_no_surface_or_no_strip_pair_gives_none() -> None:
    fb = FeedbackParams()
    floor = slanted_floor()
    assert td.surround_contrast(floor, BOX, None, fb) is None
    assert td.surround_contrast(floor, BOX, 3.0, fb) is None  # nothing in the box at 3 m
    corner = BoxXYWH(0.0, 0.0, 30.0, 30.0)  # left and top strips outside the image
    assert td.surround_contrast(floor, corner, 1.0, fb) is None
    holes = floor.copy()
    holes[:, :140] = 0.0  # no readings left of the box: only the vertical pair is left
    c = td.surround_contrast(holes, BOX, float(floor[115, 155]), fb)
    assert c is not None and abs(c) < 0.002


def scene(n: int, hidden: range) -> list[tuple[np.ndarray, np.ndarray]]:
    """A still orange dome on a slanted grey floor, covered for ``hidden`` by a grey board 0.25 m nearer. A band of
    the floor lies at the dome's depth: in 10 cm bins its profile is the dome's."""
    rng = np.random.default_rng(0)
    floor = slanted_floor(per_row_m=0.002)
    yy, xx = np.mgrid[0:H, 0:W]
    disc = (xx + 0.5 - BOX.centre[0]) ** 2 + (yy + 0.5 - BOX.centre[1]) ** 2 < (BOX.w / 2) ** 2
    frames = []
    for i in range(n):
        colour = np.clip(rng.normal(110, 25, (H, W, 3)), 0, 255).astype(np.uint8)
        depth = with_dome(floor, BOX, 0.04)
        colour[disc] = (20, 120, 245)
        if i in hidden:
            board = (slice(80, 150), slice(120, 190))
            colour[board] = 90
            depth[board] = floor[board] - 0.25
        frames.append((colour, depth))
    return frames


@pytest.mark.parametrize("contrast", [True, False])
def test_the_floor_band_at_the_targets_depth_is_not_a_recovery(contrast: bool) -> None:
    """While the board hides the still dome, the floor band at its depth matches the depth profile; with
    ``recover_contrast`` it has no relief and is refused, and the dome is recovered where it was once the board
    goes. Without it the recovery confirms on the floor."""
    params = registry.get("rgbd").params_from_dict({"feedback": {"recover_contrast": contrast}})
    tracker = registry.create("rgbd", params, 0)
    frames = scene(45, range(15, 35))
    tracker.init(frames[0][0], frames[0][1], BOX)
    modes = {i: tracker.step(c, d).detail.mode for i, (c, d) in enumerate(frames[1:], 1)}
    assert all(modes[i] is not Mode.TRACKING for i in range(16, 30)) is contrast
    if contrast:
        back = min(i for i in range(35, 45) if modes[i] is Mode.TRACKING)
        assert back - 35 <= 3


def test_a_box_whose_surround_cannot_be_measured_is_no_evidence() -> None:
    """A box in an image corner has no strip pair inside the image: no relief measured, so no depth recovery there
    (robot demo seed 2 confirmed a recovery on VR-V's box clipped in the bottom-left corner)."""
    tracker = registry.create("rgbd", registry.get("rgbd").default_params(), 0)
    colour, depth = scene(1, range(0))[0]
    tracker.init(colour, depth, BOX)
    s = tracker.state
    assert s.contrast_ref is not None and s.contrast_ref > 0.02
    assert tracker._stands_out(s, depth, BOX)
    assert not tracker._stands_out(s, depth, BoxXYWH(0.0, 0.0, 30.0, 30.0))
    assert not tracker._stands_out(s, depth, BoxXYWH(200.0, 20.0, 30.0, 30.0))  # the slanted floor
