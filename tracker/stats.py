"""Small statistics used on every frame, where numpy's generic reductions cost more than the work."""

from __future__ import annotations

import numpy as np


def median(values: np.ndarray) -> float:
    """Median of a non-empty 1-D float array, equal to ``np.median`` (no NaN handling).

    A selection with np.partition directly: np.median's generic path costs ~15 µs on 1000 values
    against ~3 µs for the selection, and CT takes one per search on every frame.
    """
    n = values.size
    if n == 0:
        raise ValueError("median of an empty array")
    half = n // 2
    if n % 2:
        return float(np.partition(values, half)[half])
    part = np.partition(values, (half - 1, half))
    return float(part[half - 1] + part[half]) / 2.0
