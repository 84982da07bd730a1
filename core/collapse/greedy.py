"""The greedy loop of the paper, in O(n log n): ``simplify``.

Every vertex's best edge sits in an indexed heap (``heap``); after a collapse only v and its ring
are re-evaluated (``fast``), which gives the same sequence as the brute force
``rules.simplify_reference``.
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np
from edgedeform.core.collapse.fast import (
    AFFECTED,
    CHANGED,
    COMPUTED,
    HEAD,
    MARK,
    N_FACES,
    POS,
    SMALL_RING,
    TAGS,
    best_edge_fast,
    collapse_fast,
    corner_after,
    fast_tables,
    work_table,
)
from edgedeform.core.collapse.heap import heap_set, sift_down
from edgedeform.core.collapse.rules import INVALID, CollapseState, KeyPoints, check_arguments
from edgedeform.core.options import SETTINGS


@nb.njit(cache=True)
def _initial_heap(positions, normals, corners, vtab, work, costs, length_weight):
    n = len(positions)
    heap = np.empty((max(n, 1), 3))
    size = 0
    for u in range(n):
        c, v = best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
        vtab[u, POS] = -1
        if v >= 0:
            heap[size, 0] = c
            heap[size, 1] = u
            heap[size, 2] = v
            vtab[u, POS] = size
            size += 1
    for i in range((size - 2) // 4, -1, -1):
        sift_down(heap, vtab, i, size)
    return heap, size


@nb.njit(cache=True)
def _run_collapses(
    positions, normals, corners, vtab, work, costs, face_alive, vertex_alive,
    heap, heap_size, n_alive, target, max_steps, sequence, n_done, length_weight,
):  # fmt: skip
    """Up to ``max_steps`` greedy collapses; returns the heap size and counters."""
    steps = 0
    while n_alive > target and heap_size > 0 and steps < max_steps:
        u = int(heap[0, 1])
        v = int(heap[0, 2])
        # A collapse next door (an opposite vertex losing a face, a neighbour's new link) can
        # make an entry invalid without touching u; re-check, and re-queue u's true best edge
        # when it changed. best_edge(u) reads only the faces of u and of its neighbours, so
        # when none of them changed since u's entry was computed, the re-check would give the
        # entry back and is skipped.
        computed = vtab[u, COMPUTED]
        stale = vtab[u, CHANGED] > computed
        c = vtab[u, HEAD]
        while c >= 0 and not stale:
            f = c // 3
            for k in range(3):
                if vtab[corners[f, k], CHANGED] > computed:
                    stale = True
            c = corner_after(corners, c)
        if stale:
            c, b = best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
            vtab[u, COMPUTED] = n_done
            if b != v or c != heap[0, 0]:
                heap_size = heap_set(heap, vtab, heap_size, u, c, b)
                continue
        heap_size = heap_set(heap, vtab, heap_size, u, INVALID, -1)
        collapse_fast(u, v, positions, normals, corners, vtab, work, face_alive)
        vertex_alive[u] = False
        sequence[n_done, 0] = u
        sequence[n_done, 1] = v
        n_done += 1
        n_alive -= 1
        steps += 1
        # v and its ring, in the order of ``_ring``: every vertex whose best edge may change.
        n_affected = 1
        work[AFFECTED, 0] = v
        large = 2 * vtab[v, N_FACES] > SMALL_RING
        if large:
            work[TAGS, 0] += 1
        tag = work[TAGS, 0]
        c = vtab[v, HEAD]
        while c >= 0:
            f = c // 3
            for k in range(3):
                w = corners[f, k]
                if w == v:
                    continue
                if large:
                    seen = vtab[w, MARK] == tag
                    vtab[w, MARK] = tag
                else:
                    seen = False
                    for i in range(1, n_affected):
                        if work[AFFECTED, i] == w:
                            seen = True
                            break
                if not seen:
                    work[AFFECTED, n_affected] = w
                    n_affected += 1
            c = corner_after(corners, c)
        # Their faces changed (v, u's old neighbours, the opposite vertices are all here).
        for i in range(n_affected):
            vtab[work[AFFECTED, i], CHANGED] = n_done
        for i in range(n_affected):
            a = work[AFFECTED, i]
            c, b = best_edge_fast(a, positions, normals, corners, vtab, work, costs, length_weight)
            vtab[a, COMPUTED] = n_done
            heap_size = heap_set(heap, vtab, heap_size, a, c, b)
    return heap_size, n_alive, n_done


PROGRESS_CHUNK = 5_000


def simplify(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    target: int,
    length_weight: float,
    progress: Callable[[float], bool | None] | None = None,
) -> KeyPoints:
    """Collapse directed edges, cheapest first (Eq. 1–2), until ``target`` vertices remain.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions of a clean triangle mesh (``core.intake.TriMesh.vertices``).
    faces : (f, 3) int
        Triangles; every vertex should be used by one.
    target : int
        Number of key points to keep (``GraphOptions.nodes``; the paper uses 200).
    progress : callable, optional
        Called with the fraction done (0..1) every few thousand collapses; returning True
        cancels (``InterruptedError`` is raised).
    length_weight : float
        α in C(u → v) = ‖v − u‖ (λ_u + α) (``GraphOptions.length_weight``, whose range is
        checked here by ``core.options``). 0 is the paper's cost exactly. On flat, CAD-like
        parts λ_u is exactly 0 for most edges, every cost ties, and the paper's order
        degenerates to vertex-id order, which heaps the key points in one corner; a small α
        (the setting's default) makes such ties go to the shortest edge, so collapses spread
        evenly, while barely changing the order elsewhere.

    Returns
    -------
    KeyPoints
    """
    check_arguments(vertices, faces, target)
    length_weight = SETTINGS["length_weight"].check(length_weight)
    state = CollapseState(vertices, faces)
    if progress is not None and progress(0.0):
        raise InterruptedError("simplification cancelled")
    n_alive = int(state.vertex_alive.sum())
    corners, normals, vtab = fast_tables(state.positions, state.faces, state.head,
                                          state.next_corner)  # fmt: skip
    work = work_table(len(state.positions), len(state.faces))
    costs = np.empty(work.shape[1])
    tables = (state.positions, normals, corners, vtab, work, costs)
    heap, heap_size = _initial_heap(*tables, length_weight)
    total = max(n_alive - target, 1)
    # Collapses between progress reports (Cancel checks): about 0.1 s at 1M vertices on the
    # 2-core machine. The kernel resumes where it stopped, so the sequence does not depend
    # on it.
    chunk = PROGRESS_CHUNK if progress is not None else np.iinfo(np.int64).max
    while n_alive > target and heap_size > 0:
        heap_size, n_alive, state.n_done = _run_collapses(
            *tables, state.face_alive, state.vertex_alive, heap, heap_size, n_alive, target,
            chunk, state.sequence, state.n_done, length_weight,
        )  # fmt: skip
        if progress is not None and progress(min(state.n_done / total, 1.0)):
            raise InterruptedError("simplification cancelled")
    state.faces[:] = corners[:, :3]
    return state.result(target)
