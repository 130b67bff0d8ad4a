"""target_depth.densest_boxes: the same peaks whichever type holds the box counts (uint16 for boxes up to 65535 px)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from tracker import target_depth as td
from tracker.feedback_params import FeedbackParams


def _float_counts_peaks(depth: np.ndarray, z: float, box_wh: tuple[int, int], params: FeedbackParams) -> list:
    """The peaks as densest_boxes found them with float32 counts (before the uint16 path)."""
    mask = td.at_target_depth(depth, z, params).astype(np.uint8)
    w, h = box_wh
    counts = cv2.boxFilter(mask, cv2.CV_32F, (w, h), normalize=False, borderType=cv2.BORDER_CONSTANT)
    peaks = []
    for _ in range(params.recover_depth_peaks):
        _, top, _, (cx, cy) = cv2.minMaxLoc(counts)
        if top <= 0.0:
            break
        peaks.append((float(cx), float(cy)))
        counts[max(cy - h, 0) : cy + h + 1, max(cx - w, 0) : cx + w + 1] = 0.0
    return peaks


def test_densest_boxes_finds_the_float_counts_peaks_with_ties_and_large_boxes():
    rng = np.random.default_rng(4)
    params = replace(FeedbackParams(), recover_depth_peaks=3)
    z = 1.5
    seen_small = seen_large = 0
    for trial in range(60):
        depth = rng.uniform(0.5, 4.0, (480, 640)).astype(np.float32)
        for _ in range(int(rng.integers(1, 4))):  # surfaces at the target's depth
            x, y = rng.integers(0, 620), rng.integers(0, 460)
            bw, bh = rng.integers(5, 90, 2)
            patch = depth[y : y + bh, x : x + bw]
            patch[:] = np.float32(z) + rng.uniform(-0.02, 0.02, patch.shape)
        if trial % 6 == 0:  # two identical surfaces: equal counts, the first in row-major order wins
            depth[:] = 3.0
            depth[30:60, 40:70] = z
            depth[150:180, 200:230] = z
        box = (int(rng.integers(5, 400)), int(rng.integers(5, 400)))
        seen_small += box[0] * box[1] <= 65535
        seen_large += box[0] * box[1] > 65535
        got = td.densest_boxes(depth, z, box, params)
        assert got == _float_counts_peaks(depth, z, box, params), (trial, box)
        assert got  # every frame has readings at the target's depth
    assert seen_small > 10 and seen_large > 10  # both count types were compared
