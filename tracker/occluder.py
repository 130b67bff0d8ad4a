"""The occluder test: a surface nearer than the target's own, inside the target's box, is an occluder.

``depth_gate_m`` (0.3 m) says what is "at the target's depth" for finding it again; it is far wider than a
target's own depth spread, so a board 0.1–0.3 m in front of the target, or a book lying on it, passes for the
target. The target's surface at frame 0 has a spread of its own (its tilt, the sensor's noise and quantisation
at that depth); a reading more than ``occluder_gap_sigmas`` of that spread (at least ``occluder_gap_min_m``) in
front of the box's target surface is another surface between the camera and the target. Where such readings
cover ``occluder_fill`` of the box, the frame is not the target's: its classifier update and depth models would
learn the occluder (``tracker.rgbd``, ``occluder_veto``).
"""

from __future__ import annotations

import numpy as np

from tracker.feedback import FeedbackParams
from tracker.stats import median
from tracker.target_depth import at_target_depth, box_readings
from tracker.types import BoxXYWH

_MAD_TO_SIGMA = 1.4826  # σ of a normal distribution / its median absolute deviation


def surface_spread(depth_m: np.ndarray, box: BoxXYWH, z: float | None, params: FeedbackParams) -> float | None:
    """Robust σ (1.4826 × MAD, m) of the box's readings within ``depth_gate_m`` of ``z``: the target surface's own
    depth spread. None without a target depth or such a reading."""
    if z is None:
        return None
    readings = box_readings(depth_m, box, params.max_box_readings)
    near = readings[at_target_depth(readings, z, params)]
    if near.size == 0:
        return None
    return _MAD_TO_SIGMA * median(np.abs(near - np.float32(median(near))))


def occluder_gap_m(spread_m: float | None, params: FeedbackParams) -> float:
    """How far in front of the target's surface a reading must be to be another surface, m."""
    return max(params.occluder_gap_sigmas * (spread_m or 0.0), params.occluder_gap_min_m)


def nearer_fraction(depth_m: np.ndarray, box: BoxXYWH, z: float | None, gap_m: float, params: FeedbackParams) -> float:
    """The fraction of the box's readings more than ``gap_m`` in front of its target surface; 0 without one.

    The surface is the median of the box's readings from ``depth_gate_m`` in front of ``z`` to ``gap_m`` behind
    it: it follows a target moving nearer than the smoothed depth ``z`` lags, and the background behind a small
    or misplaced box (inside the gate, but behind the target) does not pull it back and make the target itself
    look like an occluder."""
    if z is None:
        return 0.0
    readings = box_readings(depth_m, box, params.max_box_readings)
    near = readings[(readings > np.float32(z - params.depth_gate_m)) & (readings < np.float32(z + gap_m))]
    if near.size == 0:
        return 0.0
    surface = median(near)
    return float(np.count_nonzero(readings < np.float32(surface - gap_m))) / readings.size
