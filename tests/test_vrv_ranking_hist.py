"""vrv_ranking.class_histograms: per-class normalised histograms, the same from its calcHist path and its bincount path."""

from __future__ import annotations

import numpy as np

from tracker.vrv_ranking import class_histograms


def _reference(bins_kp: np.ndarray, labels: np.ndarray, n_classes: int, bins: int) -> np.ndarray:
    out = np.zeros((bins_kp.shape[0], n_classes, bins))
    for c in range(n_classes):
        cols = bins_kp[:, labels == c + 1]
        for k in range(bins_kp.shape[0]):
            counts = np.bincount(cols[k], minlength=bins).astype(np.float64)
            out[k, c] = counts / cols.shape[1] if cols.shape[1] else 0.0
    return out


def test_class_histograms_equal_a_per_class_count_on_both_paths():
    rng = np.random.default_rng(2)
    # (features, pixels, classes, bins): k·(classes+1)·bins under 65536 takes calcHist, the last one bincount.
    for k, p, n_classes, bins in ((49, 3000, 2, 16), (5, 40, 1, 8), (12, 500, 2, 32), (700, 300, 2, 32)):
        bins_kp = rng.integers(0, bins, (k, p)).astype(np.uint8)
        labels = rng.integers(0, n_classes + 1, p).astype(np.intp)
        got = class_histograms(bins_kp, labels, n_classes, bins)
        np.testing.assert_array_equal(got, _reference(bins_kp, labels, n_classes, bins))
    empty = class_histograms(bins_kp[:, :10], np.zeros(10, np.intp), 2, 32)  # no pixel in either class
    assert empty.shape == (700, 2, 32) and not empty.any()
