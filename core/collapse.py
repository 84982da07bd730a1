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
def edge_cost(u, v, positions, faces, faces_u):
    """C(u → v) = ‖v − u‖ · λ_u (Eq. 1–2) with u's current faces ``faces_u``."""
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
    return np.sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]) * importance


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
def best_edge(u, positions, faces, head, next_corner, face_alive):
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
        cost = edge_cost(u, v, positions, faces, faces_u)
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
# ``simplify_reference`` drives it; the functions below compute exactly the same thing — the same
# floating-point operations in the same order, so the same costs bit for bit and the same
# validity answers — but
#
# - keep every face's unit normal in ``normals`` (recomputed only for re-attached faces) and
#   every vertex's face count in ``n_faces``, instead of recomputing them per candidate;
# - use preallocated scratch arrays and per-vertex marker arrays (a fresh tag per use) instead
#   of allocating lists and searching them: a ring is O(valence), not O(valence²);
# - test the cheap validity rules (face counts, orientation) before the link condition.
#
# The scratch arrays travel as one tuple ``work`` (see ``_workspace``).
# ----------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _store_unit_normal(positions, faces, f, normals):
    """normals[f] = _unit_normal(positions, faces, f), with the same operations."""
    i0 = faces[f, 0]
    i1 = faces[f, 1]
    i2 = faces[f, 2]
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
def _face_normals(positions, faces):
    normals = np.empty((len(faces), 3))
    for f in range(len(faces)):
        _store_unit_normal(positions, faces, f, normals)
    return normals


@nb.njit(cache=True)
def _face_counts(faces, n):
    counts = np.zeros(n, np.int64)
    for f in range(len(faces)):
        for k in range(3):
            counts[faces[f, k]] += 1
    return counts


def _workspace(n_vertices: int, n_faces: int) -> tuple[np.ndarray, ...]:
    """Scratch for the fast path: (faces of u, ring of u, edge-face counts, faces of v, ring of
    v, opposite vertices, marker, slot, marker of v's ring, tags, shared faces)."""
    size = max(n_vertices, n_faces) + 1
    return (
        np.empty(n_faces + 1, np.int64), np.empty(size, np.int64), np.empty(size, np.int64),
        np.empty(n_faces + 1, np.int64), np.empty(size, np.int64), np.empty(n_faces + 1, np.int64),
        np.zeros(n_vertices, np.int64), np.zeros(n_vertices, np.int64),
        np.zeros(n_vertices, np.int64), np.zeros(2, np.int64), np.empty(n_faces + 1, np.int64),
    )  # fmt: skip


@nb.njit(cache=True)
def _gather_faces(v, head, next_corner, face_alive, out):
    """Alive faces of v into ``out`` in corner-list order (as ``_faces_of``); returns the count."""
    count = 0
    c = head[v]
    while c >= 0:
        if face_alive[c // 3]:
            out[count] = c // 3
            count += 1
        c = next_corner[c]
    return count


@nb.njit(cache=True)
def _gather_ring(u, fu, nu, faces, ring, edge_faces, mark, slot, tags):
    """Neighbours of u in first-seen order (as ``_ring``) and their edge-face counts."""
    tags[0] += 1
    tag = tags[0]
    m = 0
    for i in range(nu):
        f = fu[i]
        for k in range(3):
            w = faces[f, k]
            if w == u:
                continue
            if mark[w] != tag:
                mark[w] = tag
                slot[w] = m
                ring[m] = w
                edge_faces[m] = 1
                m += 1
            else:
                edge_faces[slot[w]] += 1
    return m


@nb.njit(cache=True)
def _edge_cost_fast(u, v, positions, faces, fu, nu, normals, shared):
    """``edge_cost(u, v, positions, faces, fu[:nu])`` with cached normals, O(valence)."""
    n_shared = 0
    for i in range(nu):
        if _has(faces[fu[i]], v):
            shared[n_shared] = fu[i]
            n_shared += 1
    importance = 0.0
    for i in range(nu):
        t = fu[i]
        if _has(faces[t], v):
            continue
        t0 = normals[t, 0]
        t1 = normals[t, 1]
        t2 = normals[t, 2]
        smallest = np.inf
        for j in range(n_shared):
            s = shared[j]
            d = 1.0 - (t0 * normals[s, 0] + t1 * normals[s, 1] + t2 * normals[s, 2])
            if d < smallest:
                smallest = d
        importance += smallest
    d0 = positions[v, 0] - positions[u, 0]
    d1 = positions[v, 1] - positions[u, 1]
    d2 = positions[v, 2] - positions[u, 2]
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * importance


@nb.njit(cache=True)
def _keeps_orientation(positions, f0, f1, f2, g0, g1, g2):
    """The orientation rule of ``_is_valid`` for face (f0, f1, f2) re-attached as (g0, g1, g2)."""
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
    return not (dot <= 0.0 or dot * dot < MIN_NORMAL_COS2 * old_len2 * new_len2)


@nb.njit(cache=True)
def _is_valid_fast(u, v, positions, faces, head, next_corner, face_alive, n_faces, fu, nu,
                   ring, m, work):  # fmt: skip
    """``_is_valid`` (a conjunction of side-effect-free rules, so their order is free)."""
    fv = work[3]
    mark_v = work[8]
    tags = work[9]
    n_shared = 0
    n_rest = 0
    for i in range(nu):
        f = fu[i]
        if _has(faces[f], v):
            n_shared += 1
            w = faces[f, 0] + faces[f, 1] + faces[f, 2] - u - v
            if n_faces[w] <= 1:
                return False
        else:
            n_rest += 1
    if n_rest == 0 and n_faces[v] == n_shared:
        return False
    for i in range(nu):
        f = fu[i]
        if _has(faces[f], v):
            continue
        c0 = faces[f, 0]
        c1 = faces[f, 1]
        c2 = faces[f, 2]
        if not _keeps_orientation(
            positions, c0, c1, c2, v if c0 == u else c0, v if c1 == u else c1, v if c2 == u else c2
        ):
            return False
    # Ring of v, as marks.
    nv = _gather_faces(v, head, next_corner, face_alive, fv)
    tags[1] += 1
    tag = tags[1]
    for i in range(nv):
        g = fv[i]
        for k in range(3):
            w = faces[g, k]
            if w != v:
                mark_v[w] = tag
    common = 0
    for j in range(m):
        w = ring[j]
        if w != v and mark_v[w] == tag:
            common += 1
    if common != n_shared:
        return False
    for i in range(nu):
        f = fu[i]
        if _has(faces[f], v):
            continue
        a = -1
        b = -1
        for k in range(3):
            if faces[f, k] != u:
                if a < 0:
                    a = faces[f, k]
                else:
                    b = faces[f, k]
        if mark_v[a] == tag and mark_v[b] == tag:
            for j in range(nv):
                g = fv[j]
                if _has(faces[g], a) and _has(faces[g], b):
                    return False
    return True


@nb.njit(cache=True)
def _best_edge_fast(u, positions, faces, head, next_corner, face_alive, normals, n_faces, work):
    """``best_edge(u, ...)``: the same (cost, v), from the caches and scratch."""
    fu = work[0]
    ring = work[1]
    edge_faces = work[2]
    nu = _gather_faces(u, head, next_corner, face_alive, fu)
    if nu == 0:
        return INVALID, -1
    m = _gather_ring(u, fu, nu, faces, ring, edge_faces, work[6], work[7], work[9])
    on_boundary = False
    for j in range(m):
        if edge_faces[j] == 1:
            on_boundary = True
    best_cost = INVALID
    best_v = -1
    for j in range(m):
        v = ring[j]
        if on_boundary and edge_faces[j] != 1:
            continue
        cost = _edge_cost_fast(u, v, positions, faces, fu, nu, normals, work[10])
        if cost > best_cost or (cost == best_cost and v > best_v):
            continue
        if _is_valid_fast(u, v, positions, faces, head, next_corner, face_alive, n_faces, fu, nu,
                          ring, m, work):  # fmt: skip
            best_cost = cost
            best_v = v
    return best_cost, best_v


@nb.njit(cache=True)
def _collapse_fast(u, v, positions, faces, head, next_corner, face_alive, normals, n_faces, work):
    """``collapse_edge(u, v, ...)``, keeping ``normals`` and ``n_faces`` up to date."""
    fu = work[0]
    opposite = work[5]
    nu = _gather_faces(u, head, next_corner, face_alive, fu)
    for i in range(nu):
        f = fu[i]
        if _has(faces[f], v):
            face_alive[f] = False
            for k in range(3):
                n_faces[faces[f, k]] -= 1
    n_opposite = 0
    for i in range(nu):
        f = fu[i]
        if face_alive[f]:
            for k in range(3):
                if faces[f, k] == u:
                    faces[f, k] = v
            _store_unit_normal(positions, faces, f, normals)
            n_faces[v] += 1
        else:
            opposite[n_opposite] = faces[f, 0] + faces[f, 1] + faces[f, 2] - u - v
            n_opposite += 1
    n_faces[u] = 0
    _relink(v, head[u], head, next_corner, face_alive)
    head[u] = -1
    for i in range(n_opposite):
        _relink(opposite[i], -1, head, next_corner, face_alive)


# ----------------------------------------------------------------------------------------------
# Array-based binary min-heap on (cost, u, v) with a stamp per entry for lazy invalidation.
# ----------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _less(cost, hu, hv, i, j):
    if cost[i] != cost[j]:
        return cost[i] < cost[j]
    if hu[i] != hu[j]:
        return hu[i] < hu[j]
    return hv[i] < hv[j]


@nb.njit(cache=True)
def _swap(cost, hu, hv, hs, i, j):
    cost[i], cost[j] = cost[j], cost[i]
    hu[i], hu[j] = hu[j], hu[i]
    hv[i], hv[j] = hv[j], hv[i]
    hs[i], hs[j] = hs[j], hs[i]


@nb.njit(cache=True)
def _heap_push(cost, hu, hv, hs, size, c, u, v, s):
    i = size
    cost[i] = c
    hu[i] = u
    hv[i] = v
    hs[i] = s
    while i > 0:
        parent = (i - 1) // 2
        if _less(cost, hu, hv, i, parent):
            _swap(cost, hu, hv, hs, i, parent)
            i = parent
        else:
            break
    return size + 1


@nb.njit(cache=True)
def _heap_pop(cost, hu, hv, hs, size):
    """Move the smallest entry to index ``size - 1`` and restore the heap on the rest."""
    last = size - 1
    _swap(cost, hu, hv, hs, 0, last)
    i = 0
    while True:
        left = 2 * i + 1
        if left >= last:
            break
        smallest = left
        right = left + 1
        if right < last and _less(cost, hu, hv, right, left):
            smallest = right
        if _less(cost, hu, hv, smallest, i):
            _swap(cost, hu, hv, hs, i, smallest)
            i = smallest
        else:
            break
    return last


@nb.njit(cache=True)
def _grow(a, n):
    out = np.empty(n, a.dtype)
    out[: len(a)] = a
    return out


@nb.njit(cache=True)
def _sift_down(cost, hu, hv, hs, i, size):
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        smallest = left
        right = left + 1
        if right < size and _less(cost, hu, hv, right, left):
            smallest = right
        if _less(cost, hu, hv, smallest, i):
            _swap(cost, hu, hv, hs, i, smallest)
            i = smallest
        else:
            break


@nb.njit(cache=True)
def _compact(cost, hu, hv, hs, size, vertex_alive, stamp):
    """Drop the stale entries and re-heapify; returns the new size.

    Only current entries (alive u, stamp == stamp[u]) are ever acted on, at most one per u, and
    their keys (cost, u, v) are distinct, so the order in which they leave the heap does not
    depend on its layout: compacting cannot change the collapse sequence.
    """
    kept = 0
    for i in range(size):
        u = hu[i]
        if vertex_alive[u] and hs[i] == stamp[u]:
            cost[kept] = cost[i]
            hu[kept] = u
            hv[kept] = hv[i]
            hs[kept] = hs[i]
            kept += 1
    for i in range(kept // 2 - 1, -1, -1):
        _sift_down(cost, hu, hv, hs, i, kept)
    return kept


@nb.njit(cache=True)
def _run_collapses(
    positions, faces, head, next_corner, face_alive, normals, n_faces, work, vertex_alive, stamp,
    heap_cost, heap_u, heap_v, heap_stamp, heap_size, n_alive, target, max_steps,
    sequence, n_done,
):  # fmt: skip
    """Up to ``max_steps`` greedy collapses; returns the (possibly grown) heap and counters."""
    affected = work[4]
    steps = 0
    while n_alive > target and heap_size > 0 and steps < max_steps:
        heap_size = _heap_pop(heap_cost, heap_u, heap_v, heap_stamp, heap_size)
        u = heap_u[heap_size]
        v = heap_v[heap_size]
        if not vertex_alive[u] or heap_stamp[heap_size] != stamp[u]:
            continue
        # An opposite vertex losing faces elsewhere can make a stamped entry invalid without
        # touching u; re-check, and re-queue u's true best edge when it changed.
        c, b = _best_edge_fast(u, positions, faces, head, next_corner, face_alive, normals,
                               n_faces, work)  # fmt: skip
        if b != v or c != heap_cost[heap_size]:
            stamp[u] += 1
            if b >= 0:
                heap_size = _heap_push(
                    heap_cost, heap_u, heap_v, heap_stamp, heap_size, c, u, b, stamp[u]
                )
            continue
        _collapse_fast(u, v, positions, faces, head, next_corner, face_alive, normals, n_faces,
                       work)  # fmt: skip
        vertex_alive[u] = False
        sequence[n_done, 0] = u
        sequence[n_done, 1] = v
        n_done += 1
        n_alive -= 1
        steps += 1
        # v and its ring, in the order of ``_ring``.
        nv = _gather_faces(v, head, next_corner, face_alive, work[3])
        n_affected = 1 + _gather_ring(v, work[3], nv, faces, affected[1:], work[2], work[6],
                                      work[7], work[9])  # fmt: skip
        affected[0] = v
        if heap_size + n_affected > len(heap_cost):
            heap_size = _compact(heap_cost, heap_u, heap_v, heap_stamp, heap_size, vertex_alive,
                                 stamp)  # fmt: skip
            if 2 * (heap_size + n_affected) > len(heap_cost):
                capacity = 2 * len(heap_cost) + n_affected
                heap_cost = _grow(heap_cost, capacity)
                heap_u = _grow(heap_u, capacity)
                heap_v = _grow(heap_v, capacity)
                heap_stamp = _grow(heap_stamp, capacity)
        for i in range(n_affected):
            a = affected[i]
            stamp[a] += 1
            c, b = _best_edge_fast(a, positions, faces, head, next_corner, face_alive, normals,
                                   n_faces, work)  # fmt: skip
            if b >= 0:
                heap_size = _heap_push(
                    heap_cost, heap_u, heap_v, heap_stamp, heap_size, c, a, b, stamp[a]
                )
    return heap_cost, heap_u, heap_v, heap_stamp, heap_size, n_alive, n_done


@nb.njit(cache=True)
def _initial_heap(positions, faces, head, next_corner, face_alive, normals, n_faces, work, n):
    heap_cost = np.empty(n, np.float64)
    heap_u = np.empty(n, np.int64)
    heap_v = np.empty(n, np.int64)
    heap_stamp = np.zeros(n, np.int64)
    size = 0
    for u in range(n):
        c, v = _best_edge_fast(u, positions, faces, head, next_corner, face_alive, normals,
                               n_faces, work)  # fmt: skip
        if v >= 0:
            heap_cost[size] = c
            heap_u[size] = u
            heap_v[size] = v
            size += 1
    for i in range(size // 2 - 1, -1, -1):
        _sift_down(heap_cost, heap_u, heap_v, heap_stamp, i, size)
    return heap_cost, heap_u, heap_v, heap_stamp, size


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
        order = np.lexsort((np.arange(len(corners)), corners))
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

    def best_edge(self, u: int) -> tuple[float, int]:
        return best_edge(u, self.positions, self.faces, self.head, self.next_corner,
                         self.face_alive)  # fmt: skip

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

    Returns
    -------
    KeyPoints
    """
    _check_target(vertices, faces, target)
    state = _CollapseState(vertices, faces)
    n_alive = int(state.vertex_alive.sum())
    normals = _face_normals(state.positions, state.faces)
    n_faces = _face_counts(state.faces, len(state.positions))
    work = _workspace(len(state.positions), len(state.faces))
    heap = _initial_heap(
        state.positions, state.faces, state.head, state.next_corner, state.face_alive, normals,
        n_faces, work, len(state.positions),
    )  # fmt: skip
    heap_cost, heap_u, heap_v, heap_stamp, heap_size = heap
    stamp = np.zeros(len(state.positions), dtype=np.int64)
    total = max(n_alive - target, 1)
    chunk = 20000 if progress is not None else np.iinfo(np.int64).max
    while n_alive > target and heap_size > 0:
        (heap_cost, heap_u, heap_v, heap_stamp, heap_size, n_alive, state.n_done) = _run_collapses(
            state.positions, state.faces, state.head, state.next_corner, state.face_alive,
            normals, n_faces, work, state.vertex_alive, stamp, heap_cost, heap_u, heap_v,
            heap_stamp, heap_size, n_alive, target, chunk, state.sequence, state.n_done,
        )  # fmt: skip
        if progress is not None and progress(min(state.n_done / total, 1.0)):
            raise InterruptedError("simplification cancelled")
    return state.result(target)


def simplify_reference(vertices: np.ndarray, faces: np.ndarray, target: int = 200) -> KeyPoints:
    """Brute force: recompute every vertex's cheapest valid collapse each step, take the minimum.

    O(n²); for tests on small meshes only. Must give the same sequence as ``simplify``.
    """
    _check_target(vertices, faces, target)
    state = _CollapseState(vertices, faces)
    while state.vertex_alive.sum() > target:
        best = (np.inf, -1, -1)
        for u in np.flatnonzero(state.vertex_alive):
            cost, v = state.best_edge(int(u))
            if v >= 0 and (cost, int(u), v) < best:
                best = (cost, int(u), v)
        if best[1] < 0:
            break
        state.collapse(best[1], best[2])
    return state.result(target)
