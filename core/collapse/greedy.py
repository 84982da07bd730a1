"""The greedy loop of the paper, in O(n log n): ``simplify``.

Every vertex's best edge sits in an indexed heap (``heap``); after a collapse only v and its ring
are re-evaluated (``fast``), which gives the same sequence as the brute force
``rules.simplify_reference``. Meshes over ``EXACT_VERTICES`` vertices are first collapsed in
threshold rounds without the heap (``_simplify_in_rounds``; see ``simplify``).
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
    cheapest_edge_checked_fast,
    cheapest_edge_fast,
    collapse_fast,
    corner_after,
    edge_is_valid_fast,
    fast_tables,
    work_table,
)
from edgedeform.core.collapse.heap import heap_set, sift_down
from edgedeform.core.collapse.locality import in_input_ids, locality_order
from edgedeform.core.collapse.rules import INVALID, CollapseState, KeyPoints, check_arguments
from edgedeform.core.options import SETTINGS


@nb.njit(cache=True)
def _initial_heap(positions, normals, corners, vtab, work, costs, length_weight):
    n = len(positions)
    heap = np.empty((max(n, 1), 3))
    size = 0
    for u in range(n):
        vtab[u, POS] = -1
        if vtab[u, HEAD] < 0:
            continue  # gone (after the rounds, most are): no candidate, as best_edge_fast says
        c, v = best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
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
        collapse_fast(u, v, positions, normals, corners, vtab, work, face_alive, -1)
        vertex_alive[u] = False
        sequence[n_done, 0] = u
        sequence[n_done, 1] = v
        n_done += 1
        n_alive -= 1
        steps += 1
        # v and its ring, in the order of ``_ring``: every vertex whose best edge may change.
        n_affected = _mark_affected(v, corners, vtab, work, n_done)
        for i in range(n_affected):
            a = work[AFFECTED, i]
            c, b = best_edge_fast(a, positions, normals, corners, vtab, work, costs, length_weight)
            vtab[a, COMPUTED] = n_done
            heap_size = heap_set(heap, vtab, heap_size, a, c, b)
    return heap_size, n_alive, n_done


@nb.njit(cache=True)
def _mark_affected(v, corners, vtab, work, n_done):
    """Stamp v and its ring CHANGED = n_done (every vertex whose star a collapse into v
    changed: v, u's old neighbours, the opposite vertices); returns how many, listed in
    work[AFFECTED] in the order of ``_run_collapses``."""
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
    for i in range(n_affected):
        vtab[work[AFFECTED, i], CHANGED] = n_done
    return n_affected


@nb.njit(cache=True)
def _evaluate(positions, normals, corners, vtab, work, costs, length_weight, cost, best, start,
              stop, n_done):  # fmt: skip
    """cost[u], best[u] := u's cheapest collapse by cost (``cheapest_edge_fast``), for the
    alive vertices start ≤ u < stop."""
    for u in range(start, stop):
        if vtab[u, HEAD] < 0:
            continue
        c, b = cheapest_edge_fast(u, positions, normals, corners, vtab, work, costs,
                                  length_weight)  # fmt: skip
        cost[u] = c
        best[u] = b
        vtab[u, COMPUTED] = n_done


@nb.njit(cache=True, inline="always")
def _stale(u, corners, vtab, since):
    """Whether the star of u or of one of its neighbours changed after the stamp ``since``."""
    if vtab[u, CHANGED] > since:
        return True
    c = vtab[u, HEAD]
    while c >= 0:
        f = c // 3
        for k in range(3):
            if vtab[corners[f, k], CHANGED] > since:
                return True
        c = corner_after(corners, c)
    return False


THRESHOLD_STRIDE = 4


@nb.njit(cache=True)
def _run_round(
    positions, normals, corners, vtab, work, costs, face_alive, vertex_alive, cost, best,
    alive, n_listed, n_alive, stop_at, sequence, n_done, length_weight, quantile,
):  # fmt: skip
    """One round of the large-mesh phase (see ``simplify``) over the vertices listed in
    ``alive[:n_listed]`` (ascending; compacted here); returns (n_listed, n_alive, n_done,
    whether anything changed)."""
    m = 0
    for i in range(n_listed):
        if vertex_alive[alive[i]]:
            alive[m] = alive[i]
            m += 1
    n_listed = m
    changed = False
    # The threshold from every THRESHOLD_STRIDE-th listed vertex's cost (a quarter of the
    # memory of all of them; the same for the same input).
    sample = np.empty(n_listed // THRESHOLD_STRIDE + 1)
    m = 0
    for i in range(n_listed):
        u = alive[i]
        # A vertex without a valid collapse gets another look when its neighbourhood changed.
        if best[u] < 0 and _stale(u, corners, vtab, vtab[u, COMPUTED]):
            c, b = best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
            cost[u] = c
            best[u] = b
            vtab[u, COMPUTED] = n_done
            changed = True
        if best[u] >= 0 and i % THRESHOLD_STRIDE == 0:
            sample[m] = cost[u]
            m += 1
    if m == 0:
        return n_listed, n_alive, n_done, changed
    k = min(int(quantile * m), m - 1)
    threshold = np.partition(sample[:m], k)[k]
    round_start = n_done
    for i in range(n_listed):
        if n_alive <= stop_at:
            break
        u = alive[i]
        if best[u] < 0 or cost[u] > threshold:
            continue
        # Not twice in one round where a collapse just changed u's star: in vertex order, a
        # survivor v collapsing on into its next neighbour, and that one into the next, would
        # zip a whole grid line away in one round.
        if vtab[u, CHANGED] > round_start:
            continue
        # C(u → v) depends on u's star only: recomputed when that changed. Validity also
        # depends on the neighbours' stars: tested now, and when the cheapest collapse is not
        # valid, u's cheapest valid one is taken instead.
        if vtab[u, CHANGED] > vtab[u, COMPUTED]:
            c, b, valid = cheapest_edge_checked_fast(u, positions, normals, corners, vtab, work,
                                                     costs, length_weight, threshold)  # fmt: skip
            cost[u] = c
            best[u] = b
            vtab[u, COMPUTED] = n_done
            changed = True
            if b < 0 or c > threshold:
                continue
        else:
            valid = edge_is_valid_fast(u, best[u], positions, corners, vtab, work)
        if not valid:
            c, b = best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
            cost[u] = c
            best[u] = b
            vtab[u, COMPUTED] = n_done
            changed = True
            if b < 0 or c > threshold:
                continue
        v = best[u]
        # Stamps v and its ring CHANGED = n_done + 1, the number of collapses once it is made.
        collapse_fast(u, v, positions, normals, corners, vtab, work, face_alive, n_done + 1)
        vertex_alive[u] = False
        best[u] = -1
        sequence[n_done, 0] = u
        sequence[n_done, 1] = v
        n_done += 1
        n_alive -= 1
        changed = True
    return n_listed, n_alive, n_done, changed


@nb.njit(cache=True, inline="always")
def _alive_numbers(alive):
    """(new id of each row, -1 for a dead one: the alive rows numbered in their order; count)."""
    new = np.empty(len(alive), np.int32)  # ids < 2^31, as in ``fast_tables``
    m = 0
    for i in range(len(alive)):
        new[i] = m if alive[i] else -1
        m += alive[i]
    return new, m


@nb.njit(cache=True, inline="always")
def _renumbered_corner(c, new_f):
    """Corner c (3 × face + k, -1 for none) under the faces' new numbering ``new_f``."""
    return -1 if c < 0 else 3 * new_f[c // 3] + c % 3


@nb.njit(cache=True)
def _compact(positions, normals, corners, vtab, face_alive, vertex_alive, cost, best):
    """Move the alive vertices' and faces' rows of the working tables to their front, in
    place, renumbered in their order (a monotone map: ids compare, and vertices are visited,
    as before), every corner list in the same order and every row's data kept: the rounds go
    on bit for bit as on the full tables, on the first rows only. Returns the alive counts
    and the new vertices' and faces' ids in the old numbering. A best target that is gone
    (its vertex is re-evaluated before it is used, see ``_run_round``) becomes an id no
    vertex has. Row w ≤ v is written from row v in ascending order, after every row below v
    was read: in place is safe."""
    n = len(positions)
    n_faces = len(corners)
    new_v, m = _alive_numbers(vertex_alive)
    new_f, m_faces = _alive_numbers(face_alive)
    ids = np.empty(m, np.int64)
    for v in range(n):
        w = new_v[v]
        if w < 0:
            continue
        ids[w] = v
        for k in range(3):
            positions[w, k] = positions[v, k]
        for k in range(vtab.shape[1]):
            vtab[w, k] = vtab[v, k]
        vtab[w, HEAD] = _renumbered_corner(vtab[w, HEAD], new_f)
        cost[w] = cost[v]
        b = best[v]
        best[w] = -1 if b < 0 else (new_v[b] if b < n and vertex_alive[b] else m)
    fids = np.empty(m_faces, np.int64)
    for f in range(n_faces):
        g = new_f[f]
        if g < 0:
            continue
        fids[g] = f
        for k in range(3):
            corners[g, k] = new_v[corners[f, k]]
            # lists hold alive faces' corners only
            corners[g, 3 + k] = _renumbered_corner(corners[f, 3 + k], new_f)
            normals[g, k] = normals[f, k]
    return m, m_faces, ids, fids


PROGRESS_CHUNK = 5_000
# Meshes of up to this many vertices collapse in the exact greedy order all the way (bit for bit
# the sequence of ``simplify_reference``); larger ones first in rounds (``_simplify_in_rounds``).
EXACT_VERTICES = 50_000
# The rounds stop at this many vertices (or 20 × target, whichever is more); the exact greedy
# order takes the rest (its collapses cost about 30 µs each on the decimated mesh, the rounds'
# a few; 10,000 and 4,000 measured on the 776k horse, nodes alike; docs/BENCHMARKS.md, issue 20).
ROUNDS_DOWN_TO = 4_000
# A round's threshold: this quantile of the current costs (0.03, 0.1, 0.3, 0.5 and 0.7 measured
# on the 776k horse and the 1M torus: 0.5 the fastest with the graph's edges as short; same
# section).
ROUND_QUANTILE = 0.5
# Vertices evaluated per progress report before the rounds (about 0.1 s on the 2-core machine).
EVALUATION_CHUNK = 50_000
# The rounds' tables are compacted to the alive part (``_compact``) once at most this fraction
# of their vertices is left: late rounds touch few vertices spread over tables far larger
# than the caches (docs/BENCHMARKS.md, issue 20).
COMPACT_BELOW = 0.25


def simplify(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    target: int,
    length_weight: float,
    progress: Callable[[float], bool | None] | None = None,
    order: str = SETTINGS["collapse_order"].default,
    exact_vertices: int = EXACT_VERTICES,
    rounds_down_to: int = ROUNDS_DOWN_TO,
) -> KeyPoints:
    """Collapse directed edges, cheapest first (Eq. 1–2), until ``target`` vertices remain.

    Up to ``exact_vertices`` vertices (``EXACT_VERTICES``, 50,000), every collapse is the
    cheapest valid one of the whole mesh (the paper's greedy order, the sequence of
    ``simplify_reference``). A larger mesh is first collapsed in rounds, down to
    ``max(ROUNDS_DOWN_TO, 20 * target)`` vertices, and the exact greedy order takes the rest,
    both on a copy of the mesh in Morton order (``locality``: a ring's data near in memory;
    exact cost ties are broken by the copy's ids), the result mapped back to the input's ids.
    Each round takes the threshold τ = the ``ROUND_QUANTILE`` quantile of the current costs
    and, in vertex order, collapses every vertex u whose cheapest collapse costs at most τ::

        for u in alive vertices, ascending, with cost[u] ≤ τ:
            if a collapse of this round changed u's star: skip u (no chains in vertex order)
            if u's star changed since cost[u]:  cost[u], best[u] = cheapest C(u → v)
            if u → best[u] is not valid now:    cost[u], best[u] = cheapest valid C(u → v)
            if cost[u] ≤ τ: collapse u → best[u]

    The cost and validity rules are the same, every collapse is valid when it is made and
    costs what the rules say at that moment, the survivors are original vertices and the graph
    is the simplified mesh's edges; what is relaxed is the order among collapses below τ (as
    in threshold-based simplifiers), so the heap and the re-evaluation of v's whole ring after
    every collapse (about nine best-edge evaluations a collapse) are not needed: a vertex is
    looked at when it is a candidate, its costs recomputed only when its own star changed
    (C(u → v) depends on nothing else), its validity tested once (on the ring gathered for
    the cost when that was recomputed). Measured on the 776k horse (docs/BENCHMARKS.md, issue
    20): 1.75 cost evaluations and 1.03 validity tests a collapse, 5–6× faster than the exact
    order on the 776k horse and the 1M torus, the nodes spread alike. Once at most
    ``COMPACT_BELOW`` of the tables' vertices are left, the rounds go on with the alive rows
    moved to the front (``_compact``: the same result bit for bit, on memory the caches hold).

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
        degenerates to vertex-id order, which heaps the key points in one corner; α > 0 makes
        such ties go to the shortest edge, so collapses spread evenly.
    order : {"rounds", "exact"}
        ``GraphOptions.collapse_order``: "exact" keeps the exact greedy order at any size (no
        rounds, no Morton copy: the key points sessions of versions 1 and 2 were built with).
    exact_vertices, rounds_down_to : int
        Meshes with at most ``exact_vertices`` vertices are collapsed in the exact order
        throughout, larger ones in rounds down to ``max(rounds_down_to, 20 * target)``
        (for tests and measurements; ``EXACT_VERTICES`` and ``ROUNDS_DOWN_TO`` otherwise).

    Returns
    -------
    KeyPoints
    """
    check_arguments(vertices, faces, target)
    length_weight = SETTINGS["length_weight"].check(length_weight)
    order = SETTINGS["collapse_order"].check(order)
    if progress is not None and progress(0.0):
        raise InterruptedError("simplification cancelled")
    used = np.zeros(len(vertices), dtype=bool)
    used[np.asarray(faces).ravel()] = True
    n_used = int(used.sum())
    stop_at = max(rounds_down_to, 20 * target)
    if order == "exact" or n_used <= exact_vertices or n_used <= stop_at:
        state = CollapseState(vertices, faces, lists=False)
        return _simplify(state, target, length_weight, progress, None)
    # The rounds and the tail on a copy whose neighbours are near in memory (``locality``).
    order, near_faces = locality_order(vertices, faces)
    state = CollapseState(np.asarray(vertices, dtype=np.float64)[order], near_faces,
                          lists=False, copy=False)  # fmt: skip
    del near_faces  # the state's faces now
    keypoints = _simplify(state, target, length_weight, progress, stop_at)
    del state  # before the mapping's arrays (the stage's peak memory)
    return in_input_ids(keypoints, order)


def _simplify(state, target, length_weight, progress, stop_at) -> KeyPoints:
    """``simplify`` on a fresh ``CollapseState``: rounds down to ``stop_at`` vertices first
    unless it is None, then the exact order."""
    n_alive = int(state.vertex_alive.sum())
    # The fast tables link their own corner lists (the state has none: ``result`` does not
    # read them).
    corners, normals, vtab = fast_tables(state.positions, state.faces)
    work = work_table(len(state.positions), len(state.faces))
    costs = np.empty(work.shape[1])
    working = _Working(state.positions, normals, corners, vtab, state.face_alive,
                       state.vertex_alive)  # fmt: skip
    del normals, corners, vtab
    report = _Progress(progress, n_alive, target, stop_at)
    if stop_at is not None:
        n_alive = _simplify_in_rounds(state, working, work, costs, n_alive, stop_at,
                                      length_weight, report)  # fmt: skip
        # The exact order from here: every vertex evaluated afresh.
        working.vtab[:, COMPUTED] = state.n_done
    tables = (working.positions, working.normals, working.corners, working.vtab, work, costs)
    tail_start = state.n_done
    heap, heap_size = _initial_heap(*tables, length_weight)
    # Collapses between progress reports (Cancel checks): about 0.1 s at 1M vertices on the
    # 2-core machine. The kernel resumes where it stopped, so the sequence does not depend
    # on it.
    chunk = PROGRESS_CHUNK if progress is not None else np.iinfo(np.int64).max
    while n_alive > target and heap_size > 0:
        heap_size, n_alive, state.n_done = _run_collapses(
            *tables, working.face_alive, working.vertex_alive, heap, heap_size, n_alive, target,
            chunk, state.sequence, state.n_done, length_weight,
        )  # fmt: skip
        report.collapsed(state.n_done)
    working.in_state_ids(state.sequence, tail_start, state.n_done)
    working.write_back(state)
    # The tables go before the result's arrays are made: the stage's peak memory was there.
    del tables, working, work, costs, heap
    return state.result(target)


class _Working:
    """The tables the kernels run on: the state's own (``fast_tables``) until the rounds
    compact them (``_compact``); ``ids``/``fids`` then give their vertices' and faces' ids
    in the state's."""

    def __init__(self, positions, normals, corners, vtab, face_alive, vertex_alive) -> None:
        self.positions, self.normals, self.corners, self.vtab = positions, normals, corners, vtab
        self.face_alive, self.vertex_alive = face_alive, vertex_alive
        self.ids = self.fids = None

    def compact(self, cost: np.ndarray, best: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Compact the tables in place (``_compact``: the positions are the rounds' own copy,
        ``simplify``'s); returns cost and best renumbered (views of their first rows, as the
        tables become; no new table, so the memory stays that of the first ones)."""
        m, m_faces, ids, fids = _compact(
            self.positions, self.normals, self.corners, self.vtab, self.face_alive,
            self.vertex_alive, cost, best,
        )  # fmt: skip
        self.positions, self.vtab = self.positions[:m], self.vtab[:m]
        self.normals, self.corners = self.normals[:m_faces], self.corners[:m_faces]
        cost, best = cost[:m], best[:m]
        self.ids = ids if self.ids is None else self.ids[ids]
        self.fids = fids if self.fids is None else self.fids[fids]
        self.vertex_alive = np.ones(len(ids), dtype=bool)
        self.face_alive = np.ones(len(fids), dtype=bool)
        return cost, best

    def in_state_ids(self, sequence: np.ndarray, start: int, stop: int) -> None:
        """The collapses sequence[start:stop], written in the working ids, in the state's."""
        if self.ids is not None:
            sequence[start:stop] = self.ids[sequence[start:stop]]

    def write_back(self, state: CollapseState) -> None:
        """The state's faces, alive faces and alive vertices from the working tables (faces
        dropped by the rounds come back zero but for the alive ones: all ``result`` reads)."""
        if state.faces is None:
            state.faces = np.zeros((len(state.face_alive), 3), np.int64)  # untouched pages
            if self.ids is None:
                live = np.flatnonzero(self.face_alive)
                state.faces[live] = self.corners[live, :3]
                return
        if self.ids is None:
            state.faces[:] = self.corners[:, :3]
            return
        state.vertex_alive[:] = False
        state.vertex_alive[self.ids[self.vertex_alive]] = True
        live = self.fids[self.face_alive]
        state.face_alive[:] = False
        state.face_alive[live] = True
        state.faces[live] = self.ids[self.corners[self.face_alive, :3]]


class _Progress:
    """Fractions for ``simplify``'s progress callback, in proportion to the work: with rounds,
    the first evaluation of every vertex counts as ``EVALUATION_SHARE`` of the whole."""

    EVALUATION_SHARE = 0.15

    def __init__(self, callback, n_alive: int, target: int, stop_at: int | None) -> None:
        self.callback = callback
        self.total = max(n_alive - target, 1)
        self.n_vertices = max(n_alive, 1)
        self.share = self.EVALUATION_SHARE if stop_at is not None and n_alive > stop_at else 0.0

    def _send(self, fraction: float) -> None:
        if self.callback is not None and self.callback(min(max(fraction, 0.0), 1.0)):
            raise InterruptedError("simplification cancelled")

    def evaluated(self, count: int) -> None:
        self._send(self.share * count / self.n_vertices)

    def collapsed(self, n_done: int) -> None:
        done = n_done >= self.total
        self._send(1.0 if done else self.share + (1.0 - self.share) * n_done / self.total)


def _simplify_in_rounds(state, working, work, costs, n_alive, stop_at, length_weight,
                        report) -> int:  # fmt: skip
    """The rounds of ``simplify`` on a large mesh, down to ``stop_at`` vertices; returns the
    number of vertices left."""
    n = len(state.positions)
    # The faces are in the tables from here (``_Working.write_back`` gives the state back its
    # alive ones): their memory goes before that of the compacted tables.
    state.faces = None
    cost = np.full(n, INVALID)
    best = np.full(n, -1, dtype=np.int64)
    tables = (working.positions, working.normals, working.corners, working.vtab, work, costs)
    for start in range(0, n, EVALUATION_CHUNK):
        _evaluate(*tables, length_weight, cost, best, start, min(start + EVALUATION_CHUNK, n),
                  state.n_done)  # fmt: skip
        report.evaluated(min(start + EVALUATION_CHUNK, n))
    alive = np.flatnonzero(state.vertex_alive).astype(np.int32)
    n_listed = len(alive)
    while n_alive > stop_at:
        if n_alive <= COMPACT_BELOW * len(working.positions):
            cost, best = working.compact(cost, best)
            tables = (working.positions, working.normals, working.corners, working.vtab, work,
                      costs)  # fmt: skip
            alive = np.arange(n_alive, dtype=np.int32)
            n_listed = n_alive
        round_start = state.n_done
        n_listed, n_alive, state.n_done, changed = _run_round(
            *tables, working.face_alive, working.vertex_alive, cost, best, alive, n_listed,
            n_alive, stop_at, state.sequence, state.n_done, length_weight, ROUND_QUANTILE,
        )  # fmt: skip
        working.in_state_ids(state.sequence, round_start, state.n_done)
        report.collapsed(state.n_done)
        if not changed:
            break
    return n_alive
