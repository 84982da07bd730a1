"""The indexed 4-ary min-heap of the greedy loop (``core.collapse.greedy``).

One row (cost, u, v) per vertex u that has a valid collapse, ordered by
(cost, u) (u is unique), and vtab[u, POS] its row (-1 when absent). Ids are exact in float64.
The heap holds exactly the current best edge of every vertex, so it pops the same edge as a heap
of stamped entries with lazy deletion would, without the stale entries.
"""

from __future__ import annotations

import numba as nb
from edgedeform.core.collapse.fast import POS


@nb.njit(cache=True, inline="always")
def _key_less(c1, u1, c2, u2):
    """(c1, u1) < (c2, u2), with the heap's tie-break on u."""
    if c1 != c2:
        return c1 < c2
    return u1 < u2


@nb.njit(cache=True, inline="always")
def _put(heap, vtab, i, c, u, v):
    """Row i := (c, u, v), and u's position i."""
    heap[i, 0] = c
    heap[i, 1] = u
    heap[i, 2] = v
    vtab[int(u), POS] = i


@nb.njit(cache=True)
def sift_down(heap, vtab, i, size):
    """Move row i down to its place (4-ary heap: children of i are 4i + 1 … 4i + 4)."""
    c = heap[i, 0]
    u = heap[i, 1]
    v = heap[i, 2]
    while True:
        first = 4 * i + 1
        if first >= size:
            break
        best = first
        for j in range(first + 1, min(first + 4, size)):
            if _key_less(heap[j, 0], heap[j, 1], heap[best, 0], heap[best, 1]):
                best = j
        if not _key_less(heap[best, 0], heap[best, 1], c, u):
            break
        _put(heap, vtab, i, heap[best, 0], heap[best, 1], heap[best, 2])
        i = best
    _put(heap, vtab, i, c, u, v)


@nb.njit(cache=True)
def _sift_up(heap, vtab, i):
    c = heap[i, 0]
    u = heap[i, 1]
    v = heap[i, 2]
    while i > 0:
        parent = (i - 1) // 4
        if not _key_less(c, u, heap[parent, 0], heap[parent, 1]):
            break
        _put(heap, vtab, i, heap[parent, 0], heap[parent, 1], heap[parent, 2])
        i = parent
    _put(heap, vtab, i, c, u, v)


@nb.njit(cache=True)
def heap_set(heap, vtab, size, u, c, v):
    """Give u the entry (c, u, v), or none when v < 0; returns the new size."""
    i = vtab[u, POS]
    if v < 0:
        if i < 0:
            return size
        last = size - 1
        vtab[u, POS] = -1
        if i != last:
            for k in range(3):
                heap[i, k] = heap[last, k]
            vtab[int(heap[i, 1]), POS] = i
            sift_down(heap, vtab, i, last)
            _sift_up(heap, vtab, i)
        return last
    if i < 0:
        i = size
        size += 1
        vtab[u, POS] = i
        heap[i, 0] = c
        heap[i, 1] = u
        heap[i, 2] = v
        _sift_up(heap, vtab, i)
        return size
    heap[i, 0] = c
    heap[i, 2] = v
    sift_down(heap, vtab, i, size)
    _sift_up(heap, vtab, i)
    return size
