"""Key points by directed edge collapse (paper section 1, Eq. 1–2).

A directed edge u → v is collapsed by moving u onto v: u and the triangles T(uv) that hold the
edge disappear, the other triangles of u are re-attached to v. No vertex moves, so the
survivors — the key points, the nodes of the deformation graph — are a subset of the original
vertices, and the edges of the simplified mesh are the graph edges.

Importance of u with respect to the edge (Eq. 1), N unit face normals::

    λ_u = Σ_{t ∈ T(u) − T(uv)}  min_{f ∈ T(uv)} (1 − N_t · N_f)

Cost (Eq. 2)::

    C(u → v) = ‖v − u‖ · λ_u

Greedy loop (the paper's "collapse the cheapest edge, recompute, repeat")::

    for every vertex u: push (min over valid v of (C(u→v), u, v)) with stamp[u]
    while more than `target` vertices remain:
        pop the smallest (cost, u, v, stamp)        # ties: smaller u, then smaller v
        skip it if u is gone or its stamp is stale
        collapse u → v; owner[u] = v
        for a in {v} ∪ ring(v): stamp[a] += 1; push a's new best edge

Only the costs of edges leaving v and its ring change after a collapse, so this gives the same
sequence as recomputing every cost each step (``simplify_reference`` does that, for tests), in
O(n log n). A collapse is *valid* when (decisions the paper leaves open):

- boundary: a boundary vertex u only moves along a boundary edge, so holes keep their outline;
- link condition: the common neighbours of u and v are exactly the vertices opposite the edge,
  so the collapse does not pinch the surface (non-manifold edges are allowed and stay as they
  are: T(uv) may hold more than two faces);
- no face flips, folds or becomes degenerate: every re-attached face keeps its orientation
  and turns by at most 60°;
- no face is duplicated, and no vertex loses its last face (so every component keeps at least
  one triangle and three vertices, and every survivor has graph edges).

When no valid collapse is left before `target` vertices remain, simplification stops there
(``KeyPoints.stopped_early``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np

INVALID = np.inf
# A re-attached face may turn by at most 60° (cos² 60° = 0.25): no flips, fewer fold-overs.
MIN_NORMAL_COS2 = 0.25


# ----------------------------------------------------------------------------------------------
# Mesh connectivity under collapses: faces (f, 3), alive flags, one linked list of corners per
# vertex (corner c = 3 * face + slot; head[v] is v's first corner, next_corner[c] the next).
# ----------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _faces_of(v, head, next_corner, face_alive):
    count = 0
    c = head[v]
    while c >= 0:
        if face_alive[c // 3]:
            count += 1
        c = next_corner[c]
    out = np.empty(count, np.int64)
    i = 0
    c = head[v]
    while c >= 0:
        if face_alive[c // 3]:
            out[i] = c // 3
            i += 1
        c = next_corner[c]
    return out


@nb.njit(cache=True)
def _ring(u, faces_u, faces):
    """Neighbours of u and, for each, how many of u's faces hold the edge."""
    neighbours = np.empty(2 * len(faces_u), np.int64)
    edge_faces = np.zeros(2 * len(faces_u), np.int64)
    m = 0
    for f in faces_u:
        for k in range(3):
            w = faces[f, k]
            if w == u:
                continue
            found = -1
            for j in range(m):
                if neighbours[j] == w:
                    found = j
                    break
            if found < 0:
                neighbours[m] = w
                edge_faces[m] = 1
                m += 1
            else:
                edge_faces[found] += 1
    return neighbours[:m], edge_faces[:m]


@nb.njit(cache=True)
def _area_vector(p0, p1, p2):
    a = p1 - p0
    b = p2 - p0
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@nb.njit(cache=True)
def _unit_normal(positions, faces, f):
    n = _area_vector(positions[faces[f, 0]], positions[faces[f, 1]], positions[faces[f, 2]])
    return n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])


@nb.njit(cache=True)
def _has(face, w):
    return face[0] == w or face[1] == w or face[2] == w


@nb.njit(cache=True)
def _contains(values, w):
    for x in values:
        if x == w:
            return True
    return False


@nb.njit(cache=True)
def edge_cost(u, v, positions, faces, faces_u, length_weight=0.0):
    """C(u → v) = ‖v − u‖ · (λ_u + α) with u's current faces ``faces_u``.

    α = ``length_weight`` = 0 is the paper's cost (Eq. 1–2); see ``simplify``.
    """
    n_shared = 0
    for f in faces_u:
        if _has(faces[f], v):
            n_shared += 1
    shared_normals = np.empty((n_shared, 3))
    i = 0
    for f in faces_u:
        if _has(faces[f], v):
            shared_normals[i] = _unit_normal(positions, faces, f)
            i += 1
    importance = 0.0
    for t in faces_u:
        if _has(faces[t], v):
            continue
        n_t = _unit_normal(positions, faces, t)
        smallest = np.inf
        for j in range(n_shared):
            d = 1.0 - (
                n_t[0] * shared_normals[j, 0]
                + n_t[1] * shared_normals[j, 1]
                + n_t[2] * shared_normals[j, 2]
            )
            if d < smallest:
                smallest = d
        importance += smallest
    delta = positions[v] - positions[u]
    length = np.sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2])
    return length * (importance + length_weight)


@nb.njit(cache=True)
def _is_valid(u, v, positions, faces, faces_u, ring_u, head, next_corner, face_alive):
    """The validity rules of the module docstring for u → v (v a neighbour of u)."""
    faces_v = _faces_of(v, head, next_corner, face_alive)
    ring_v, _ = _ring(v, faces_v, faces)
    n_shared = 0
    n_rest = 0
    for f in faces_u:
        if _has(faces[f], v):
            n_shared += 1
            # The vertex opposite the edge must keep a face once this one is gone.
            w = faces[f, 0] + faces[f, 1] + faces[f, 2] - u - v
            if len(_faces_of(w, head, next_corner, face_alive)) <= 1:
                return False
        else:
            n_rest += 1
    if n_rest == 0 and len(faces_v) == n_shared:
        return False
    # Link condition: common neighbours == opposite vertices (one per shared face).
    common = 0
    for w in ring_u:
        if w != v and _contains(ring_v, w):
            common += 1
    if common != n_shared:
        return False
    for t in faces_u:
        face = faces[t]
        if _has(face, v):
            continue
        old = _area_vector(positions[face[0]], positions[face[1]], positions[face[2]])
        corners = np.empty(3, np.int64)
        for k in range(3):
            corners[k] = v if face[k] == u else face[k]
        new = _area_vector(positions[corners[0]], positions[corners[1]], positions[corners[2]])
        dot = old[0] * new[0] + old[1] * new[1] + old[2] * new[2]
        old_len2 = old[0] * old[0] + old[1] * old[1] + old[2] * old[2]
        new_len2 = new[0] * new[0] + new[1] * new[1] + new[2] * new[2]
        if dot <= 0.0 or dot * dot < MIN_NORMAL_COS2 * old_len2 * new_len2:
            return False
        # The re-attached face (v, a, b) must not exist already.
        a = -1
        b = -1
        for k in range(3):
            if face[k] != u:
                if a < 0:
                    a = face[k]
                else:
                    b = face[k]
        if _contains(ring_v, a) and _contains(ring_v, b):
            for g in faces_v:
                if _has(faces[g], a) and _has(faces[g], b):
                    return False
    return True


@nb.njit(cache=True)
def best_edge(u, positions, faces, head, next_corner, face_alive, length_weight=0.0):
    """Cheapest valid collapse leaving u: (cost, v); (inf, -1) when there is none.

    Ties go to the smaller v, so with the heap's (cost, u, v) order the whole sequence is
    deterministic.
    """
    faces_u = _faces_of(u, head, next_corner, face_alive)
    if len(faces_u) == 0:
        return INVALID, -1
    ring_u, edge_faces = _ring(u, faces_u, faces)
    on_boundary = False
    for j in range(len(ring_u)):
        if edge_faces[j] == 1:
            on_boundary = True
    best_cost = INVALID
    best_v = -1
    for j in range(len(ring_u)):
        v = ring_u[j]
        if on_boundary and edge_faces[j] != 1:
            continue
        cost = edge_cost(u, v, positions, faces, faces_u, length_weight)
        if cost > best_cost or (cost == best_cost and v > best_v):
            continue
        if _is_valid(u, v, positions, faces, faces_u, ring_u, head, next_corner, face_alive):
            best_cost = cost
            best_v = v
    return best_cost, best_v


@nb.njit(cache=True)
def _relink(v, extra_head, head, next_corner, face_alive):
    """Rebuild v's corner list from its alive corners plus those of the list ``extra_head``."""
    new_head = -1
    tail = -1
    for start in (head[v], extra_head):
        c = start
        while c >= 0:
            following = next_corner[c]
            if face_alive[c // 3]:
                if tail < 0:
                    new_head = c
                else:
                    next_corner[tail] = c
                tail = c
            c = following
    if tail >= 0:
        next_corner[tail] = -1
    head[v] = new_head


@nb.njit(cache=True)
def collapse_edge(u, v, faces, head, next_corner, face_alive):
    """Collapse u → v in place: drop T(uv), re-attach u's other faces to v."""
    faces_u = _faces_of(u, head, next_corner, face_alive)
    for f in faces_u:
        if _has(faces[f], v):
            face_alive[f] = False
    opposite = np.empty(len(faces_u), np.int64)
    n_opposite = 0
    for f in faces_u:
        if face_alive[f]:
            for k in range(3):
                if faces[f, k] == u:
                    faces[f, k] = v
        else:
            opposite[n_opposite] = faces[f, 0] + faces[f, 1] + faces[f, 2] - u - v
            n_opposite += 1
    _relink(v, head[u], head, next_corner, face_alive)
    head[u] = -1
    for i in range(n_opposite):
        _relink(opposite[i], -1, head, next_corner, face_alive)


# ----------------------------------------------------------------------------------------------
# The same rules, fast (what ``simplify`` runs). ``best_edge`` above states the rules plainly and
# ``simplify_reference`` drives it; the code below computes exactly the same thing — the same
# floating-point operations in the same order, so the same costs bit for bit and the same
# validity answers — but
#
# - every face's unit normal is kept in ``normals`` (recomputed only when a face is
#   re-attached) and every vertex's face count in ``vtab[:, _N_FACES]``;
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
# of the edge and relinks all three of their vertices' lists), so the fast path does not test
# ``face_alive`` while walking a list.
# ----------------------------------------------------------------------------------------------

# Rings gathered from at most this many face corners are searched linearly, larger ones marked.
_SMALL_RING = 24
# Columns of ``vtab`` (one row per vertex) and rows of ``work`` (scratch).
_HEAD, _N_FACES, _MARK, _SLOT, _MARK_V, _POS, _CHANGED, _COMPUTED = range(8)
_FU, _OTHER, _RING, _EDGE_FACES, _FV, _RING_V, _SHARED, _AFFECTED, _OPPOSITE, _TAGS = range(10)


@nb.njit(cache=True, error_model="numpy")
def _store_unit_normal(positions, corners, f, normals):
    """normals[f] = _unit_normal(positions, faces, f), with the same operations (and, like
    that array division, NaN or inf rather than an exception for a degenerate face)."""
    i0 = corners[f, 0]
    i1 = corners[f, 1]
    i2 = corners[f, 2]
    a0 = positions[i1, 0] - positions[i0, 0]
    a1 = positions[i1, 1] - positions[i0, 1]
    a2 = positions[i1, 2] - positions[i0, 2]
    b0 = positions[i2, 0] - positions[i0, 0]
    b1 = positions[i2, 1] - positions[i0, 1]
    b2 = positions[i2, 2] - positions[i0, 2]
    n0 = a1 * b2 - a2 * b1
    n1 = a2 * b0 - a0 * b2
    n2 = a0 * b1 - a1 * b0
    length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    normals[f, 0] = n0 / length
    normals[f, 1] = n1 / length
    normals[f, 2] = n2 / length


@nb.njit(cache=True)
def _fast_tables(positions, faces, head, next_corner):
    """(corners, normals, vtab) for the fast path from the plain state."""
    n = len(positions)
    n_faces = len(faces)
    corners = np.empty((n_faces, 6), np.int64)
    normals = np.empty((n_faces, 3))
    vtab = np.zeros((n, 8), np.int64)
    for f in range(n_faces):
        for k in range(3):
            corners[f, k] = faces[f, k]
            corners[f, 3 + k] = next_corner[3 * f + k]
            vtab[faces[f, k], _N_FACES] += 1
        _store_unit_normal(positions, corners, f, normals)
    for v in range(n):
        vtab[v, _HEAD] = head[v]
    return corners, normals, vtab


def _work_table(n_vertices: int, n_faces: int) -> np.ndarray:
    """Scratch rows; only their first few entries are touched (except for star vertices)."""
    work = np.empty((10, 2 * max(n_vertices, n_faces) + 2), np.int64)
    work[_TAGS, :2] = 0
    return work


@nb.njit(cache=True)
def _next(corners, c):
    return corners[c // 3, 3 + c % 3]


@nb.njit(cache=True)
def _is_valid_fast(u, j, positions, corners, vtab, work, nu, m):
    """``_is_valid(u, v, ...)`` for v = ring slot j of the ring ``_best_edge_fast`` gathered."""
    v = work[_RING, j]
    n_shared = 0
    for i in range(nu):
        if work[_OTHER, 2 * i] == j or work[_OTHER, 2 * i + 1] == j:
            n_shared += 1
            # The vertex opposite the edge must keep a face once this one is gone.
            f = work[_FU, i]
            w = corners[f, 0] + corners[f, 1] + corners[f, 2] - u - v
            if vtab[w, _N_FACES] <= 1:
                return False
    if n_shared == nu and vtab[v, _N_FACES] == n_shared:
        return False
    # Orientation of every re-attached face (the arithmetic of ``_area_vector``).
    for i in range(nu):
        if work[_OTHER, 2 * i] == j or work[_OTHER, 2 * i + 1] == j:
            continue
        f = work[_FU, i]
        f0 = corners[f, 0]
        f1 = corners[f, 1]
        f2 = corners[f, 2]
        g0 = v if f0 == u else f0
        g1 = v if f1 == u else f1
        g2 = v if f2 == u else f2
        a0 = positions[f1, 0] - positions[f0, 0]
        a1 = positions[f1, 1] - positions[f0, 1]
        a2 = positions[f1, 2] - positions[f0, 2]
        b0 = positions[f2, 0] - positions[f0, 0]
        b1 = positions[f2, 1] - positions[f0, 1]
        b2 = positions[f2, 2] - positions[f0, 2]
        o0 = a1 * b2 - a2 * b1
        o1 = a2 * b0 - a0 * b2
        o2 = a0 * b1 - a1 * b0
        a0 = positions[g1, 0] - positions[g0, 0]
        a1 = positions[g1, 1] - positions[g0, 1]
        a2 = positions[g1, 2] - positions[g0, 2]
        b0 = positions[g2, 0] - positions[g0, 0]
        b1 = positions[g2, 1] - positions[g0, 1]
        b2 = positions[g2, 2] - positions[g0, 2]
        n0 = a1 * b2 - a2 * b1
        n1 = a2 * b0 - a0 * b2
        n2 = a0 * b1 - a1 * b0
        dot = o0 * n0 + o1 * n1 + o2 * n2
        old_len2 = o0 * o0 + o1 * o1 + o2 * o2
        new_len2 = n0 * n0 + n1 * n1 + n2 * n2
        if dot <= 0.0 or dot * dot < MIN_NORMAL_COS2 * old_len2 * new_len2:
            return False
    # Faces and ring of v (marked when large).
    nv = 0
    c = vtab[v, _HEAD]
    while c >= 0:
        work[_FV, nv] = c // 3
        nv += 1
        c = _next(corners, c)
    large = 2 * nv > _SMALL_RING
    if large:
        work[_TAGS, 1] += 1
    tag = work[_TAGS, 1]
    m_v = 0
    for i in range(nv):
        g = work[_FV, i]
        for k in range(3):
            w = corners[g, k]
            if w == v:
                continue
            if large:
                if vtab[w, _MARK_V] != tag:
                    vtab[w, _MARK_V] = tag
                    work[_RING_V, m_v] = w
                    m_v += 1
            else:
                s = 0
                while s < m_v and work[_RING_V, s] != w:
                    s += 1
                if s == m_v:
                    work[_RING_V, m_v] = w
                    m_v += 1
    # Link condition: common neighbours == opposite vertices (one per shared face).
    common = 0
    for k in range(m):
        if k != j and _in_ring_v(work[_RING, k], vtab, work, m_v, large, tag):
            common += 1
    if common != n_shared:
        return False
    # The re-attached face (v, a, b) must not exist already.
    for i in range(nu):
        a = work[_OTHER, 2 * i]
        b = work[_OTHER, 2 * i + 1]
        if a == j or b == j or b < 0:
            continue
        a = work[_RING, a]
        b = work[_RING, b]
        if _in_ring_v(a, vtab, work, m_v, large, tag) and _in_ring_v(
            b, vtab, work, m_v, large, tag
        ):
            for k in range(nv):
                g = work[_FV, k]
                has_a = corners[g, 0] == a or corners[g, 1] == a or corners[g, 2] == a
                has_b = corners[g, 0] == b or corners[g, 1] == b or corners[g, 2] == b
                if has_a and has_b:
                    return False
    return True


@nb.njit(cache=True, inline="always")
def _in_ring_v(w, vtab, work, m_v, large, tag):
    if large:
        return vtab[w, _MARK_V] == tag
    for s in range(m_v):
        if work[_RING_V, s] == w:
            return True
    return False


@nb.njit(cache=True)
def _best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight):
    """``best_edge(u, ...)``: the same (cost, v), from the tables."""
    # Faces of u, in list order.
    nu = 0
    c = vtab[u, _HEAD]
    while c >= 0:
        work[_FU, nu] = c // 3
        nu += 1
        c = _next(corners, c)
    if nu == 0:
        return INVALID, -1
    # Ring of u in first-seen order (as ``_ring``), edge-face counts, and for face i the ring
    # slots of its two other corners in work[_OTHER, 2i], work[_OTHER, 2i + 1].
    m = 0
    large = 2 * nu > _SMALL_RING
    if large:
        work[_TAGS, 0] += 1
    tag = work[_TAGS, 0]
    for i in range(nu):
        f = work[_FU, i]
        work[_OTHER, 2 * i + 1] = -1
        o = 0
        for k in range(3):
            w = corners[f, k]
            if w == u:
                continue
            if large:
                if vtab[w, _MARK] == tag:
                    s = vtab[w, _SLOT]
                else:
                    vtab[w, _MARK] = tag
                    vtab[w, _SLOT] = m
                    s = m
            else:
                s = 0
                while s < m and work[_RING, s] != w:
                    s += 1
            if s == m:
                work[_RING, m] = w
                work[_EDGE_FACES, m] = 1
                m += 1
            else:
                work[_EDGE_FACES, s] += 1
            if o < 2:
                work[_OTHER, 2 * i + o] = s
            o += 1
    on_boundary = False
    for j in range(m):
        if work[_EDGE_FACES, j] == 1:
            on_boundary = True
    # Every candidate's cost (``edge_cost``'s operations, normals from the cache).
    has_nan = False
    for j in range(m):
        if on_boundary and work[_EDGE_FACES, j] != 1:
            costs[j] = INVALID  # skipped, as in ``best_edge``
            continue
        v = work[_RING, j]
        n_shared = 0
        for i in range(nu):
            if work[_OTHER, 2 * i] == j or work[_OTHER, 2 * i + 1] == j:
                work[_SHARED, n_shared] = work[_FU, i]
                n_shared += 1
        importance = 0.0
        for i in range(nu):
            if work[_OTHER, 2 * i] == j or work[_OTHER, 2 * i + 1] == j:
                continue
            t = work[_FU, i]
            t0 = normals[t, 0]
            t1 = normals[t, 1]
            t2 = normals[t, 2]
            smallest = np.inf
            for k in range(n_shared):
                s = work[_SHARED, k]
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
    if not has_nan:
        # Cheapest (cost, v) first; the first valid one is ``best_edge``'s answer.
        while True:
            best_j = -1
            for j in range(m):
                if costs[j] < INVALID and (
                    best_j < 0
                    or costs[j] < costs[best_j]
                    or (costs[j] == costs[best_j] and work[_RING, j] < work[_RING, best_j])
                ):
                    best_j = j
            if best_j < 0:
                return INVALID, -1
            if _is_valid_fast(u, best_j, positions, corners, vtab, work, nu, m):
                return costs[best_j], work[_RING, best_j]
            costs[best_j] = INVALID
    # A NaN cost: ``best_edge``'s own loop, in ring order.
    best_cost = INVALID
    best_v = -1
    for j in range(m):
        v = work[_RING, j]
        if on_boundary and work[_EDGE_FACES, j] != 1:
            continue
        cost = costs[j]
        if cost > best_cost or (cost == best_cost and v > best_v):
            continue
        if _is_valid_fast(u, j, positions, corners, vtab, work, nu, m):
            best_cost = cost
            best_v = v
    return best_cost, best_v


@nb.njit(cache=True)
def _relink_fast(v, extra_head, corners, vtab, face_alive):
    """``_relink`` on the fast tables."""
    new_head = -1
    tail = -1
    for start in (vtab[v, _HEAD], extra_head):
        c = start
        while c >= 0:
            following = _next(corners, c)
            if face_alive[c // 3]:
                if tail < 0:
                    new_head = c
                else:
                    corners[tail // 3, 3 + tail % 3] = c
                tail = c
            c = following
    if tail >= 0:
        corners[tail // 3, 3 + tail % 3] = -1
    vtab[v, _HEAD] = new_head


@nb.njit(cache=True)
def _collapse_fast(u, v, positions, normals, corners, vtab, work, face_alive):
    """``collapse_edge(u, v, ...)`` on the fast tables, keeping normals and face counts."""
    nu = 0
    c = vtab[u, _HEAD]
    while c >= 0:
        work[_FU, nu] = c // 3
        nu += 1
        c = _next(corners, c)
    for i in range(nu):
        f = work[_FU, i]
        if corners[f, 0] == v or corners[f, 1] == v or corners[f, 2] == v:
            face_alive[f] = False
            for k in range(3):
                vtab[corners[f, k], _N_FACES] -= 1
    n_opposite = 0
    for i in range(nu):
        f = work[_FU, i]
        if face_alive[f]:
            for k in range(3):
                if corners[f, k] == u:
                    corners[f, k] = v
            _store_unit_normal(positions, corners, f, normals)
            vtab[v, _N_FACES] += 1
        else:
            work[_OPPOSITE, n_opposite] = corners[f, 0] + corners[f, 1] + corners[f, 2] - u - v
            n_opposite += 1
    vtab[u, _N_FACES] = 0
    _relink_fast(v, vtab[u, _HEAD], corners, vtab, face_alive)
    vtab[u, _HEAD] = -1
    for i in range(n_opposite):
        _relink_fast(work[_OPPOSITE, i], -1, corners, vtab, face_alive)


# ----------------------------------------------------------------------------------------------
# Indexed 4-ary min-heap: one row (cost, u, v) per vertex u that has a valid collapse, ordered by
# (cost, u) (u is unique), and vtab[u, _POS] its row (-1 when absent). Ids are exact in float64.
# The heap holds exactly the current best edge of every vertex, so it pops the same edge as a heap
# of stamped entries with lazy deletion would, without the stale entries.
# ----------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _key_less(c1, u1, c2, u2):
    """(c1, u1) < (c2, u2), with the heap's tie-break on u."""
    if c1 != c2:
        return c1 < c2
    return u1 < u2


@nb.njit(cache=True)
def _sift_down(heap, vtab, i, size):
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
        for k in range(3):
            heap[i, k] = heap[best, k]
        vtab[int(heap[i, 1]), _POS] = i
        i = best
    heap[i, 0] = c
    heap[i, 1] = u
    heap[i, 2] = v
    vtab[int(u), _POS] = i


@nb.njit(cache=True)
def _sift_up(heap, vtab, i):
    c = heap[i, 0]
    u = heap[i, 1]
    v = heap[i, 2]
    while i > 0:
        parent = (i - 1) // 4
        if not _key_less(c, u, heap[parent, 0], heap[parent, 1]):
            break
        for k in range(3):
            heap[i, k] = heap[parent, k]
        vtab[int(heap[i, 1]), _POS] = i
        i = parent
    heap[i, 0] = c
    heap[i, 1] = u
    heap[i, 2] = v
    vtab[int(u), _POS] = i


@nb.njit(cache=True)
def _heap_set(heap, vtab, size, u, c, v):
    """Give u the entry (c, u, v), or none when v < 0; returns the new size."""
    i = vtab[u, _POS]
    if v < 0:
        if i < 0:
            return size
        last = size - 1
        vtab[u, _POS] = -1
        if i != last:
            for k in range(3):
                heap[i, k] = heap[last, k]
            vtab[int(heap[i, 1]), _POS] = i
            _sift_down(heap, vtab, i, last)
            _sift_up(heap, vtab, i)
        return last
    if i < 0:
        i = size
        size += 1
        vtab[u, _POS] = i
        heap[i, 0] = c
        heap[i, 1] = u
        heap[i, 2] = v
        _sift_up(heap, vtab, i)
        return size
    heap[i, 0] = c
    heap[i, 2] = v
    _sift_down(heap, vtab, i, size)
    _sift_up(heap, vtab, i)
    return size


@nb.njit(cache=True)
def _initial_heap(positions, normals, corners, vtab, work, costs, length_weight):
    n = len(positions)
    heap = np.empty((max(n, 1), 3))
    size = 0
    for u in range(n):
        c, v = _best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
        vtab[u, _POS] = -1
        if v >= 0:
            heap[size, 0] = c
            heap[size, 1] = u
            heap[size, 2] = v
            vtab[u, _POS] = size
            size += 1
    for i in range((size - 2) // 4, -1, -1):
        _sift_down(heap, vtab, i, size)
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
        computed = vtab[u, _COMPUTED]
        stale = vtab[u, _CHANGED] > computed
        c = vtab[u, _HEAD]
        while c >= 0 and not stale:
            f = c // 3
            for k in range(3):
                if vtab[corners[f, k], _CHANGED] > computed:
                    stale = True
            c = _next(corners, c)
        if stale:
            c, b = _best_edge_fast(u, positions, normals, corners, vtab, work, costs, length_weight)
            vtab[u, _COMPUTED] = n_done
            if b != v or c != heap[0, 0]:
                heap_size = _heap_set(heap, vtab, heap_size, u, c, b)
                continue
        heap_size = _heap_set(heap, vtab, heap_size, u, INVALID, -1)
        _collapse_fast(u, v, positions, normals, corners, vtab, work, face_alive)
        vertex_alive[u] = False
        sequence[n_done, 0] = u
        sequence[n_done, 1] = v
        n_done += 1
        n_alive -= 1
        steps += 1
        # v and its ring, in the order of ``_ring``: every vertex whose best edge may change.
        n_affected = 1
        work[_AFFECTED, 0] = v
        large = 2 * vtab[v, _N_FACES] > _SMALL_RING
        if large:
            work[_TAGS, 0] += 1
        tag = work[_TAGS, 0]
        c = vtab[v, _HEAD]
        while c >= 0:
            f = c // 3
            for k in range(3):
                w = corners[f, k]
                if w == v:
                    continue
                if large:
                    seen = vtab[w, _MARK] == tag
                    vtab[w, _MARK] = tag
                else:
                    seen = False
                    for i in range(1, n_affected):
                        if work[_AFFECTED, i] == w:
                            seen = True
                            break
                if not seen:
                    work[_AFFECTED, n_affected] = w
                    n_affected += 1
            c = _next(corners, c)
        # Their faces changed (v, u's old neighbours, the opposite vertices are all here).
        for i in range(n_affected):
            vtab[work[_AFFECTED, i], _CHANGED] = n_done
        for i in range(n_affected):
            a = work[_AFFECTED, i]
            c, b = _best_edge_fast(a, positions, normals, corners, vtab, work, costs, length_weight)
            vtab[a, _COMPUTED] = n_done
            heap_size = _heap_set(heap, vtab, heap_size, a, c, b)
    return heap_size, n_alive, n_done


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KeyPoints:
    """Result of the simplification.

    Attributes
    ----------
    node_vertices : (m,) int64
        Vertex ids (into the input ``vertices``) of the key points, ascending.
    graph_edges : (e, 2) int64
        Edges of the simplified mesh as pairs of node indices (into ``node_vertices``),
        each pair ascending, rows sorted.
    simplified_faces : (g, 3) int64
        Triangles of the simplified mesh as node indices.
    owner : (n,) int64
        Node index each input vertex was collapsed into (itself for key points).
    sequence : (n - m, 2) int64
        The collapses in order, as (u, v) input vertex ids.
    stopped_early : bool
        True when no valid collapse was left before reaching the requested count.
    """

    node_vertices: np.ndarray
    graph_edges: np.ndarray
    simplified_faces: np.ndarray
    owner: np.ndarray
    sequence: np.ndarray
    stopped_early: bool


class _CollapseState:
    """Mutable mesh connectivity that collapses act on (shared by both drivers)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.positions = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.array(faces, dtype=np.int64, order="C")
        n = len(self.positions)
        corners = self.faces.ravel()
        # Corner lists in ascending corner order: deterministic traversal everywhere.
        order = np.argsort(corners, kind="stable")  # ties keep corner order (= lexsort's)
        self.head = np.full(n, -1, dtype=np.int64)
        self.next_corner = np.full(len(corners), -1, dtype=np.int64)
        sorted_vertices = corners[order]
        starts = np.r_[True, sorted_vertices[1:] != sorted_vertices[:-1]]
        self.head[sorted_vertices[starts]] = order[starts]
        same = ~starts[1:]
        self.next_corner[order[:-1][same]] = order[1:][same]
        self.face_alive = np.ones(len(self.faces), dtype=bool)
        self.vertex_alive = np.zeros(n, dtype=bool)
        self.vertex_alive[corners] = True
        self.sequence = np.empty((max(int(self.vertex_alive.sum()) - 1, 0), 2), dtype=np.int64)
        self.n_done = 0

    def best_edge(self, u: int, length_weight: float = 0.0) -> tuple[float, int]:
        return best_edge(u, self.positions, self.faces, self.head, self.next_corner,
                         self.face_alive, length_weight)  # fmt: skip

    def collapse(self, u: int, v: int) -> None:
        collapse_edge(u, v, self.faces, self.head, self.next_corner, self.face_alive)
        self.vertex_alive[u] = False
        self.sequence[self.n_done] = (u, v)
        self.n_done += 1

    def result(self, target: int) -> KeyPoints:
        n = len(self.positions)
        sequence = self.sequence[: self.n_done].copy()
        node_vertices = np.flatnonzero(self.vertex_alive).astype(np.int64)
        node_index = np.full(n, -1, dtype=np.int64)
        node_index[node_vertices] = np.arange(len(node_vertices))
        # Follow every collapse chain to its survivor: walking the sequence backwards, v's
        # final owner is already known when u → v is reached.
        owner_vertex = np.arange(n, dtype=np.int64)
        owner_vertex = _resolve_owners(owner_vertex, sequence)
        owner = node_index[owner_vertex]
        live = self.faces[self.face_alive]
        simplified_faces = node_index[live]
        edges = np.sort(
            np.concatenate([live[:, [0, 1]], live[:, [1, 2]], live[:, [2, 0]]]), axis=1
        )
        graph_edges = np.unique(node_index[edges], axis=0)
        return KeyPoints(
            node_vertices=node_vertices,
            graph_edges=graph_edges.reshape(-1, 2),
            simplified_faces=simplified_faces.reshape(-1, 3),
            owner=owner,
            sequence=sequence,
            stopped_early=bool(len(node_vertices) > target),
        )


@nb.njit(cache=True)
def _resolve_owners(owner, sequence):
    for i in range(len(sequence) - 1, -1, -1):
        owner[sequence[i, 0]] = owner[sequence[i, 1]]
    return owner


def _check_target(vertices: np.ndarray, faces: np.ndarray, target: int) -> None:
    if target < 1:
        raise ValueError("the number of key points must be at least 1")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError("faces must be an (f, 3) array of triangles")


def simplify(
    vertices: np.ndarray,
    faces: np.ndarray,
    target: int = 200,
    progress: Callable[[float], bool | None] | None = None,
    length_weight: float = 0.0,
) -> KeyPoints:
    """Collapse directed edges, cheapest first (Eq. 1–2), until ``target`` vertices remain.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions of a clean triangle mesh (``core.intake.TriMesh.vertices``).
    faces : (f, 3) int
        Triangles; every vertex should be used by one.
    target : int
        Number of key points to keep (the paper uses 200).
    progress : callable, optional
        Called with the fraction done (0..1) every few thousand collapses; returning True
        cancels (``InterruptedError`` is raised).
    length_weight : float
        α in C(u → v) = ‖v − u‖ (λ_u + α). 0 (default) is the paper's cost exactly. On flat,
        CAD-like parts λ_u is exactly 0 for most edges, every cost ties, and the paper's order
        degenerates to vertex-id order, which heaps the key points in one corner; a small α
        (``core.deformer.DEFAULT_LENGTH_WEIGHT``) makes such ties go to the shortest edge, so
        collapses spread evenly, while barely changing the order elsewhere.

    Returns
    -------
    KeyPoints
    """
    _check_target(vertices, faces, target)
    length_weight = float(length_weight)
    if not length_weight >= 0.0:
        raise ValueError("length_weight must be a non-negative number")
    state = _CollapseState(vertices, faces)
    n_alive = int(state.vertex_alive.sum())
    corners, normals, vtab = _fast_tables(state.positions, state.faces, state.head,
                                          state.next_corner)  # fmt: skip
    work = _work_table(len(state.positions), len(state.faces))
    costs = np.empty(work.shape[1])
    tables = (state.positions, normals, corners, vtab, work, costs)
    heap, heap_size = _initial_heap(*tables, length_weight)
    total = max(n_alive - target, 1)
    chunk = 20000 if progress is not None else np.iinfo(np.int64).max
    while n_alive > target and heap_size > 0:
        heap_size, n_alive, state.n_done = _run_collapses(
            *tables, state.face_alive, state.vertex_alive, heap, heap_size, n_alive, target,
            chunk, state.sequence, state.n_done, length_weight,
        )  # fmt: skip
        if progress is not None and progress(min(state.n_done / total, 1.0)):
            raise InterruptedError("simplification cancelled")
    state.faces[:] = corners[:, :3]
    return state.result(target)


def simplify_reference(
    vertices: np.ndarray, faces: np.ndarray, target: int = 200, length_weight: float = 0.0
) -> KeyPoints:
    """Brute force: recompute every vertex's cheapest valid collapse each step, take the minimum.

    O(n²); for tests on small meshes only. Must give the same sequence as ``simplify``.
    """
    _check_target(vertices, faces, target)
    state = _CollapseState(vertices, faces)
    while state.vertex_alive.sum() > target:
        best = (np.inf, -1, -1)
        for u in np.flatnonzero(state.vertex_alive):
            cost, v = state.best_edge(int(u), length_weight)
            if v >= 0 and (cost, int(u), v) < best:
                best = (cost, int(u), v)
        if best[1] < 0:
            break
        state.collapse(best[1], best[2])
    return state.result(target)
