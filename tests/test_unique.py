"""``core.unique``: np.unique of integers by a sort, the same arrays."""

from __future__ import annotations

import numpy as np
import pytest
from edgedeform.core.unique import unique_ints, unique_pairs


@pytest.mark.parametrize("n, high", [(0, 5), (1, 5), (1000, 7), (5000, 2**40)])
def test_unique_ints_is_numpys_unique(n, high):
    values = np.random.default_rng(n).integers(0, high, n)
    expected = np.unique(values)
    got = unique_ints(values)
    assert got.dtype == expected.dtype and np.array_equal(got, expected)
    assert np.array_equal(unique_ints(values.reshape(-1, 1)), expected)  # flattened


@pytest.mark.parametrize("n, high", [(0, 5), (1, 3), (2000, 4), (3000, 100_000)])
def test_unique_pairs_is_numpys_unique_rows(n, high):
    pairs = np.random.default_rng(n).integers(0, high, (n, 2))
    expected = np.unique(pairs, axis=0).reshape(-1, 2)
    got = unique_pairs(pairs)
    assert got.dtype == np.int64 and got.shape == expected.shape
    assert np.array_equal(got, expected)
    # Lexicographic, not by the second column: (0, 9) before (1, 0).
    assert np.array_equal(unique_pairs(np.array([[1, 0], [0, 9], [1, 0]])), [[0, 9], [1, 0]])
