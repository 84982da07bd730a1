"""``np.unique`` of integers by one sort: the same result, without numpy's hash-based path.

numpy 2.4's ``np.unique`` hashes: on this project's machine it took 2.9 s for 900,000 int64
keys and 52 s for 4.6 million index pairs (``axis=0``), where a sort took 0.09 s and 0.5 s —
the hash table's random accesses miss the caches of a busy machine. These two helpers give the
same arrays (ascending, as ``np.unique``) from ``np.sort``.
"""

from __future__ import annotations

import numpy as np


def unique_ints(values: np.ndarray) -> np.ndarray:
    """``np.unique(values)`` for integers (flattened), ascending."""
    ordered = np.sort(np.asarray(values).ravel())
    if len(ordered) == 0:
        return ordered
    keep = np.empty(len(ordered), dtype=bool)
    keep[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=keep[1:])
    return ordered[keep]


def unique_pairs(pairs: np.ndarray) -> np.ndarray:
    """``np.unique(pairs, axis=0)`` for (r, 2) non-negative integers: rows ascending
    lexicographically, as int64. Each row (a, b) is the key a·B + b, B = max b + 1, whose order
    is the rows' order."""
    pairs = np.asarray(pairs).reshape(-1, 2)
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = pairs.astype(np.int64, copy=False)
    base = int(pairs[:, 1].max()) + 1
    keys = unique_ints(pairs[:, 0] * base + pairs[:, 1])
    return np.column_stack([keys // base, keys % base])
