import numpy as np
import pytest

from tracker.stats import median


@pytest.mark.parametrize("n", [1, 2, 3, 10, 1057, 1058])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_median_equals_numpy_on_odd_and_even_lengths(n, dtype):
    values = np.random.default_rng(n).normal(size=n).astype(dtype)
    before = values.copy()
    assert median(values) == float(np.median(values))
    np.testing.assert_array_equal(values, before)  # the caller's array is not reordered


def test_median_of_nothing_is_an_error():
    with pytest.raises(ValueError, match="empty"):
        median(np.array([]))
