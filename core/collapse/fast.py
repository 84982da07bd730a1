"""The fast twin of ``core.collapse.rules``: the same rules on flat tables (what ``simplify`` runs).

Kept as a twin on purpose: ``rules`` states the paper's rules plainly and ``simplify_reference``
drives them; this module computes exactly the same thing — the same floating-point operations in
the same order — much faster. The tests (``tests/test_collapse.py``, ``tests/test_fast_paths.py``)
compare the two implementations, so neither may be folded into the other. Its table layout
(the column names below) and kernels are public to the rest of ``core.collapse``: ``greedy``
and ``heap`` run them.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from edgedeform.core.collapse.rules import INVALID, MIN_NORMAL_COS2
from edgedeform.core.meshops import area_vector  # rules._area_vector's arithmetic, unallocated

# ----------------------------------------------------------------------------------------------
# The same rules, fast (what ``simplify`` runs). ``rules.best_edge`` states the rules plainly and
# ``simplify_reference`` drives it; the code below computes exactly the same thing — the same
# floating-point operations in the same order, so the same costs bit for bit and the same
# validity answers — but
#
# - every face's unit normal is kept in ``normals`` (recomputed only when a face is
#   re-attached) and every vertex's face count in ``vtab[:, N_FACES]``;
# - nothing is allocated per call, and few arrays are passed: each array argument of a numba
#   function costs two atomic reference-count updates per call, which dominated the first
#   version. So the state lives in a handful of tables — ``corners`` (a face's three vertices and
#   the next corner of each of its corners' vertex lists), ``vtab`` (per-vertex rows), ``work``
#   (scratch rows) and one heap array — and the hot loops are written out in place;
# - small rings are searched linearly in scratch, large ones (a star vertex on a flat region can
#   gather hundreds of faces) with per-vertex marker rows, so a ring costs O(valence);
# - all candidate costs are computed first and validity is tested cheapest first, stopping at the
#   first valid one (the plain loop's result is the cheapest valid (cost, v) with a finite cost
#   too; when a cost is NaN, where the plain loop's order matters, the plain order is used);
# - the cheap validity rules (face counts, orientation) go before the link condition (the rules
#   are a conjunction without side effects, so their order does not change the answer).
#
# Every vertex's corner list only ever holds corners of alive faces (a collapse deletes the faces
# of the edge and unlinks their corners from all three of their vertices' lists), so the fast
# path does not test ``face_alive`` while walking a list.
# ----------------------------------------------------------------------------------------------

# Rings gathered from at most this many face corners are searched linearly, larger ones marked.
SMALL_RING = 24
# Columns of ``vtab`` (one row per vertex) and rows of ``work`` (scratch).
HEAD, N_FACES, MARK, SLOT, MARK_V, POS, CHANGED, COMPUTED = range(8)
FU, OTHER, RING, EDGE_FACES, FV, RING_V, SHARED, AFFECTED, OPPOSITE, TAGS = range(10)


@nb.njit(cache=True, inline="always")
def _find(work, row, count, w):
    """The slot of w in work[row, :count] (a small ring), or count when it is not there."""
    s = 0
    while s < count and work[row, s] != w:
        s += 1
    return s


@nb.njit(cache=True, inline="always")
def _on_edge(work, i, j):
    """Whether face i of u (``work[FU, i]``) holds the edge from u to ring slot j."""
    return work[OTHER, 2 * i] == j or work[OTHER, 2 * i + 1] == j


@nb.njit(cache=True, error_model="numpy")
def _store_unit_normal(positions, corners, f, normals):
    """normals[f] = _unit_normal(positions, faces, f), with the same operations (and, like
    that array division, NaN or inf rather than an exception for a degenerate face)."""
    n0, n1, n2 = area_vector(positions, corners[f, 0], corners[f, 1], corners[f, 2])
    length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    normals[f, 0] = n0 / length
    normals[f, 1] = n1 / length
    normals[f, 2] = n2 / length


@nb.njit(cache=True)
def fast_tables(positions, faces):
    """(corners, normals, vtab) for the fast path, straight from the faces: every vertex's
    corner list in ascending corner order (the lists of ``rules.CollapseState``, linked as
    ``rules._link_corners`` does, from the last corner to the first)."""
    n = len(positions)
    n_faces = len(faces)
    # int32: half the memory of the table the collapses walk most (ids < 2^31: 3·f corners).
    corners = np.empty((n_faces, 6), np.int32)
    normals = np.empty((n_faces, 3))
    vtab = np.zeros((n, 8), np.int32)  # ids, counts and stamps < 2^31, as in corners
    for v in range(n):
        vtab[v, HEAD] = -1
    for f in range(n_faces - 1, -1, -1):
        for k in range(2, -1, -1):
            v = faces[f, k]
            corners[f, k] = v
            corners[f, 3 + k] = vtab[v, HEAD]
            vtab[v, HEAD] = 3 * f + k
            vtab[v, N_FACES] += 1
        _store_unit_normal(positions, corners, f, normals)
    return corners, normals, vtab


def work_table(n_vertices: int, n_faces: int) -> np.ndarray:
    """Scratch rows; only their first few entries are touched (except for star vertices)."""
    work = np.empty((10, 2 * max(n_vertices, n_faces) + 2), np.int64)
    work[TAGS, :2] = 0
    return work


@nb.njit(cache=True)
def corner_after(corners, c):
    return corners[c // 3, 3 + c % 3]


@nb.njit(cache=True, inline="always")
def _gather_faces(u, corners, vtab, work, row):
    """The faces of u, in list order, into work[row, :count]; returns the count."""
    count = 0
    c = vtab[u, HEAD]
    while c >= 0:
        work[row, count] = c // 3
        count += 1
        c = corner_after(corners, c)
    return count


@nb.njit(cache=True)
def _is_valid_fast(u, j, positions, corners, vtab, work, nu, m):
    """``rules.is_valid(u, v, ...)`` for v = ring slot j of the ring that ``best_edge_fast``
    gathered."""
    v = work[RING, j]
    n_shared = 0
    for i in range(nu):
        if _on_edge(work, i, j):
            n_shared += 1
            # The vertex opposite the edge must keep a face once this one is gone.
            f = work[FU, i]
            w = corners[f, 0] + corners[f, 1] + corners[f, 2] - u - v
            if vtab[w, N_FACES] <= 1:
                return False
    if n_shared == nu and vtab[v, N_FACES] == n_shared:
        return False
    # Orientation of every re-attached face (the arithmetic of ``_area_vector``).
    for i in range(nu):
        if _on_edge(work, i, j):
            continue
        f = work[FU, i]
        f0, f1, f2 = corners[f, 0], corners[f, 1], corners[f, 2]
        g0 = v if f0 == u else f0
        g1 = v if f1 == u else f1
        g2 = v if f2 == u else f2
        o0, o1, o2 = area_vector(positions, f0, f1, f2)
        n0, n1, n2 = area_vector(positions, g0, g1, g2)
        dot = o0 * n0 + o1 * n1 + o2 * n2
        old_len2 = o0 * o0 + o1 * o1 + o2 * o2
        new_len2 = n0 * n0 + n1 * n1 + n2 * n2
        if dot <= 0.0 or dot * dot < MIN_NORMAL_COS2 * old_len2 * new_len2:
            return False
    # Faces and ring of v (marked when large).
    nv = _gather_faces(v, corners, vtab, work, FV)
    large = 2 * nv > SMALL_RING
    if large:
        work[TAGS, 1] += 1
    tag = work[TAGS, 1]
    m_v = 0
    for i in range(nv):
        g = work[FV, i]
        for k in range(3):
            w = corners[g, k]
            if w == v:
                continue
            if large:
                if vtab[w, MARK_V] != tag:
                    vtab[w, MARK_V] = tag
                    work[RING_V, m_v] = w
                    m_v += 1
            else:
                if _find(work, RING_V, m_v, w) == m_v:
                    work[RING_V, m_v] = w
                    m_v += 1
    # Link condition: common neighbours == opposite vertices (one per shared face).
    common = 0
    for k in range(m):
        if k != j and _in_ring_v(work[RING, k], vtab, work, m_v, large, tag):
            common += 1
    if common != n_shared:
        return False
    # The re-attached face (v, a, b) must not exist already.
    for i in range(nu):
        a = work[OTHER, 2 * i]
        b = work[OTHER, 2 * i + 1]
        if a == j or b == j or b < 0:
            continue
        a = work[RING, a]
        b = work[RING, b]
        if _in_ring_v(a, vtab, work, m_v, large, tag) and _in_ring_v(
            b, vtab, work, m_v, large, tag
        ):
            for k in range(nv):
                g = work[FV, k]
                has_a = corners[g, 0] == a or corners[g, 1] == a or corners[g, 2] == a
                has_b = corners[g, 0] == b or corners[g, 1] == b or corners[g, 2] == b
                if has_a and has_b:
                    return False
    return True


@nb.njit(cache=True, inline="always")
def _in_ring_v(w, vtab, work, m_v, large, tag):
    if large:
        return vtab[w, MARK_V] == tag
    for s in range(m_v):
        if work[RING_V, s] == w:
            return True
    return False


@nb.njit(cache=True, inline="always")
def _gather_ring(u, corners, vtab, work):
    """Faces of u in list order (work[FU]), its ring in first-seen order (as ``_ring``) with
    edge-face counts (work[RING], work[EDGE_FACES]), and for face i the ring slots of its two
    other corners in work[OTHER, 2i], work[OTHER, 2i + 1]; returns (faces, ring size,
    whether u is on the boundary)."""
    nu = _gather_faces(u, corners, vtab, work, FU)
    m = 0
    large = 2 * nu > SMALL_RING
    if large:
        work[TAGS, 0] += 1
    tag = work[TAGS, 0]
    for i in range(nu):
        f = work[FU, i]
        work[OTHER, 2 * i + 1] = -1
        o = 0
        for k in range(3):
            w = corners[f, k]
            if w == u:
                continue
            if large:
                if vtab[w, MARK] == tag:
                    s = vtab[w, SLOT]
                else:
                    vtab[w, MARK] = tag
                    vtab[w, SLOT] = m
                    s = m
            else:
                s = _find(work, RING, m, w)
            if s == m:
                work[RING, m] = w
                work[EDGE_FACES, m] = 1
                m += 1
            else:
                work[EDGE_FACES, s] += 1
            if o < 2:
                work[OTHER, 2 * i + o] = s
            o += 1
    on_boundary = False
    for j in range(m):
        if work[EDGE_FACES, j] == 1:
            on_boundary = True
    return nu, m, on_boundary


@nb.njit(cache=True, inline="always")
def _candidate_costs(u, nu, m, on_boundary, positions, normals, work, costs, length_weight):
    """costs[j] = C(u → ring slot j) (``edge_cost``'s operations, normals from the cache),
    INVALID for the candidates ``best_edge`` skips; returns whether a cost is NaN."""
    has_nan = False
    for j in range(m):
        if on_boundary and work[EDGE_FACES, j] != 1:
            costs[j] = INVALID  # skipped, as in ``best_edge``
            continue
        v = work[RING, j]
        n_shared = 0
        for i in range(nu):
            if _on_edge(work, i, j):
                work[SHARED, n_shared] = work[FU, i]
                n_shared += 1
        importance = 0.0
        for i in range(nu):
            if _on_edge(work, i, j):
                continue
            t = work[FU, i]
            t0 = normals[t, 0]
            t1 = normals[t, 1]
            t2 = normals[t, 2]
            smallest = np.inf
            for k in range(n_shared):
                s = work[SHARED, k]
                d = 1.0 - (t0 * normals[s, 0] + t1 * normals[s, 1] + t2 * normals[s, 2])
                if d < smallest:
                    smallest = d
            importance += smallest
        d0 = positions[v, 0] - positions[u, 0]
        d1 = positions[v, 1] - positions[u, 1]
        d2 = positions[v, 2] - positions[u, 2]
        costs[j] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * (importance + length_weight)
        if np.isnan(costs[j]):
            has_nan = True
    return has_nan


@nb.njit(cache=True, inline="always")
def _cheapest_slot(m, work, costs):
    """The ring slot of the cheapest finite cost (ties: the smaller vertex id), or -1."""
    best_j = -1
    for j in range(m):
        if costs[j] < INVALID and (
            best_j < 0
            or costs[j] < costs[best_j]
            or (costs[j] == costs[best_j] and work[RING, j] < work[RING, best_j])
        ):
            best_j = j
    return best_j


@nb.njit(cache=True, inline="always")
def cheapest_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight):
    """The cheapest collapse leaving u by cost alone, valid or not: (cost, v), (inf, -1) when
    u has no candidate (``best_edge_fast`` without the validity rules; for the rounds of
    ``greedy.simplify``, which test validity when they collapse)."""
    nu, m, on_boundary = _gather_ring(u, corners, vtab, work)
    if nu == 0:
        return INVALID, -1
    _candidate_costs(u, nu, m, on_boundary, positions, normals, work, costs, length_weight)
    best_j = _cheapest_slot(m, work, costs)
    if best_j < 0:
        return INVALID, -1
    return costs[best_j], work[RING, best_j]


@nb.njit(cache=True, inline="always")
def cheapest_edge_checked_fast(u, positions, normals, corners, vtab, work, costs, length_weight,
                               threshold):  # fmt: skip
    """``cheapest_edge_fast``'s (cost, v) and, when that cost is at most ``threshold``, whether
    u → v is valid now (``edge_is_valid_fast``), tested on the ring gathered for the costs
    instead of gathering it again (for the rounds of ``greedy.simplify``); (inf, -1, False)
    when u has no candidate, False when the cost is above the threshold."""
    nu, m, on_boundary = _gather_ring(u, corners, vtab, work)
    if nu == 0:
        return INVALID, -1, False
    _candidate_costs(u, nu, m, on_boundary, positions, normals, work, costs, length_weight)
    best_j = _cheapest_slot(m, work, costs)
    if best_j < 0:
        return INVALID, -1, False
    cost = costs[best_j]
    v = work[RING, best_j]
    # (A boundary-rule candidate has cost INVALID, so best_j is never one: the rule holds.)
    if not cost <= threshold:
        return cost, v, False
    return cost, v, _is_valid_fast(u, best_j, positions, corners, vtab, work, nu, m)


@nb.njit(cache=True, inline="always")
def edge_is_valid_fast(u, v, positions, corners, vtab, work):
    """Whether collapsing u → v is valid now (``rules.is_valid`` and ``best_edge``'s boundary
    rule)."""
    nu, m, on_boundary = _gather_ring(u, corners, vtab, work)
    j = _find(work, RING, m, v)
    if j == m or (on_boundary and work[EDGE_FACES, j] != 1):
        return False
    return _is_valid_fast(u, j, positions, corners, vtab, work, nu, m)


@nb.njit(cache=True)
def best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight):
    """``best_edge(u, ...)``: the same (cost, v), from the tables."""
    nu, m, on_boundary = _gather_ring(u, corners, vtab, work)
    if nu == 0:
        return INVALID, -1
    has_nan = _candidate_costs(u, nu, m, on_boundary, positions, normals, work, costs,
                               length_weight)  # fmt: skip
    if not has_nan:
        # Cheapest (cost, v) first; the first valid one is ``best_edge``'s answer.
        while True:
            best_j = _cheapest_slot(m, work, costs)
            if best_j < 0:
                return INVALID, -1
            if _is_valid_fast(u, best_j, positions, corners, vtab, work, nu, m):
                return costs[best_j], work[RING, best_j]
            costs[best_j] = INVALID
    # A NaN cost: ``best_edge``'s own loop, in ring order (a twin of ``rules.best_edge``'s loop on
    # purpose: this module is the fast twin of ``rules``, see the module docstring).
    best_cost = INVALID
    best_v = -1
    for j in range(m):
        v = work[RING, j]
        if on_boundary and work[EDGE_FACES, j] != 1:
            continue
        cost = costs[j]
        if cost > best_cost or (cost == best_cost and v > best_v):
            continue
        if _is_valid_fast(u, j, positions, corners, vtab, work, nu, m):
            best_cost = cost
            best_v = v
    return best_cost, best_v


@nb.njit(cache=True, inline="always")
def _set_next(corners, c, following):
    corners[c // 3, 3 + c % 3] = following


@nb.njit(cache=True, inline="always")
def _unlink_dead(w, corners, vtab, face_alive, n_dead, stamp):
    """Drop the corners of dead faces from w's list, keeping the others' order (what
    ``rules._relink`` leaves of that list); returns its last kept corner (-1: none).

    With ``n_dead`` > 0 the walk stops once that many are dropped (and returns -2): only the
    faces a collapse just killed are dead in a list. With ``stamp`` ≥ 0 every corner of a kept
    face gets CHANGED = stamp (so the walk must go to the end: n_dead < 0)."""
    prev = np.int64(-1)
    c = np.int64(vtab[w, HEAD])
    while c >= 0:
        following = np.int64(corner_after(corners, c))
        f = c // 3
        if face_alive[f]:
            prev = c
            if stamp >= 0:
                for k in range(3):
                    vtab[corners[f, k], CHANGED] = stamp
        else:
            if prev < 0:
                vtab[w, HEAD] = following
            else:
                _set_next(corners, prev, following)
            n_dead -= 1
            if n_dead == 0:
                return np.int64(-2)
        c = following
    return prev


@nb.njit(cache=True, inline="always")
def collapse_fast(u, v, positions, normals, corners, vtab, work, face_alive, stamp):
    """``collapse_edge(u, v, ...)`` on the fast tables, keeping normals and face counts.

    The lists come out as ``rules._relink`` leaves them — v's alive corners in their order,
    then u's — but only the dead corners are unlinked (v's list walked once, the opposite
    vertices' up to their dead corner) and u's kept corners, known from its gathered faces,
    are chained without walking its list again (replaying the 776k horse's rounds: 1.19 →
    0.88 s, docs/BENCHMARKS.md, issue 20). With ``stamp`` ≥ 0, v and every corner of its
    faces afterwards get CHANGED = stamp (the vertices ``greedy._mark_affected`` stamps), in
    the same walk."""
    nu = _gather_faces(u, corners, vtab, work, FU)
    for i in range(nu):
        f = work[FU, i]
        if corners[f, 0] == v or corners[f, 1] == v or corners[f, 2] == v:
            face_alive[f] = False
            for k in range(3):
                vtab[corners[f, k], N_FACES] -= 1
    n_opposite = 0
    n_kept = 0
    for i in range(nu):
        f = work[FU, i]
        if face_alive[f]:
            for k in range(3):
                if corners[f, k] == u:
                    corners[f, k] = v
                    work[SHARED, n_kept] = 3 * f + k  # u's kept corners, in its list order
                    n_kept += 1
            _store_unit_normal(positions, corners, f, normals)
            vtab[v, N_FACES] += 1
        else:
            work[OPPOSITE, n_opposite] = corners[f, 0] + corners[f, 1] + corners[f, 2] - u - v
            n_opposite += 1
    vtab[u, N_FACES] = 0
    if stamp >= 0:
        vtab[v, CHANGED] = stamp
    tail = _unlink_dead(v, corners, vtab, face_alive, -1, stamp)
    for i in range(n_kept):
        c = work[SHARED, i]
        if tail < 0:
            vtab[v, HEAD] = c
        else:
            _set_next(corners, tail, c)
        tail = c
        if stamp >= 0:
            f = c // 3
            for k in range(3):
                vtab[corners[f, k], CHANGED] = stamp
    if tail >= 0:
        _set_next(corners, tail, -1)
    vtab[u, HEAD] = -1
    for i in range(n_opposite):
        w = work[OPPOSITE, i]
        n_dead = 0  # w's dead corners: one per killed face it is opposite in
        for j in range(n_opposite):
            if work[OPPOSITE, j] == w:
                n_dead += 1
        _unlink_dead(w, corners, vtab, face_alive, n_dead, -1)
