"""The paper's collapse rules, stated plainly (section 1, Eq. 1–2), and the brute-force driver.

Importance of u with respect to the edge u → v (Eq. 1, ``importance``), N unit face normals::

    λ_u = Σ_{t ∈ T(u) − T(uv)}  min_{f ∈ T(uv)} (1 − N_t · N_f)

Cost (Eq. 2, ``edge_cost``; α = 0 is the paper's)::

    C(u → v) = ‖v − u‖ · (λ_u + α)

``is_valid`` holds the validity rules of ``core.collapse``'s docstring, ``best_edge`` the
cheapest valid collapse leaving u, ``collapse_edge`` the collapse itself, and
``simplify_reference`` the paper's loop taken literally (recompute every cost, collapse the
cheapest, repeat). ``core.collapse.fast`` is the fast twin of these rules that ``simplify`` runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from edgedeform.core.errors import MeshValidationError, SettingError
from edgedeform.core.meshops import face_edges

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
def importance(u, v, positions, faces, faces_u):
    """λ_u of the edge u → v (Eq. 1), u's current faces ``faces_u``, N unit face normals::

    λ_u = Σ_{t ∈ T(u) − T(uv)}  min_{f ∈ T(uv)} (1 − N_t · N_f)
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
    total = 0.0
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
        total += smallest
    return total


@nb.njit(cache=True)
def edge_cost(u, v, positions, faces, faces_u, length_weight):
    """C(u → v) = ‖v − u‖ · (λ_u + α) (Eq. 2), λ_u = ``importance`` with u's faces ``faces_u``.

    α = ``length_weight`` = 0 is the paper's cost exactly; see ``simplify``.
    """
    delta = positions[v] - positions[u]
    length = np.sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2])
    return length * (importance(u, v, positions, faces, faces_u) + length_weight)


@nb.njit(cache=True)
def is_valid(u, v, positions, faces, faces_u, ring_u, head, next_corner, face_alive):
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
def best_edge(u, positions, faces, head, next_corner, face_alive, length_weight):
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
        if is_valid(u, v, positions, faces, faces_u, ring_u, head, next_corner, face_alive):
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



@nb.njit(cache=True)
def _link_corners(corners, head, next_corner):
    """Every vertex's corner list in ascending corner order: corners (3f,) pushed on the front
    of their vertex's list from the last to the first (O(f), no sort)."""
    for c in range(len(corners) - 1, -1, -1):
        v = corners[c]
        next_corner[c] = head[v]
        head[v] = c


class CollapseState:
    """Mutable mesh connectivity that collapses act on (shared by both drivers: the plain rules
    act on it directly, the fast twin builds its tables from it)."""

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray, *, lists: bool = True, copy: bool = True
    ) -> None:
        """``lists=False`` leaves out the plain corner lists (``head`` and ``next_corner`` are
        None; the fast twin links its own, ``fast.fast_tables``); ``copy=False`` takes
        ``faces`` as they are when they are already a C-ordered int64 array (the collapses
        then change the caller's array: for a copy the caller made itself)."""
        self.positions = np.ascontiguousarray(vertices, dtype=np.float64)
        if copy:
            self.faces = np.array(faces, dtype=np.int64, order="C")
        else:
            self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        n = len(self.positions)
        corners = self.faces.ravel()
        self.head = self.next_corner = None
        if lists:
            # Corner lists in ascending corner order: deterministic traversal everywhere.
            self.head = np.full(n, -1, dtype=np.int64)
            self.next_corner = np.full(len(corners), -1, dtype=np.int64)
            _link_corners(corners, self.head, self.next_corner)
        self.face_alive = np.ones(len(self.faces), dtype=bool)
        self.vertex_alive = np.zeros(n, dtype=bool)
        self.vertex_alive[corners] = True
        self.sequence = np.empty((max(int(self.vertex_alive.sum()) - 1, 0), 2), dtype=np.int64)
        self.n_done = 0

    def best_edge(self, u: int, length_weight: float) -> tuple[float, int]:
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
        edges = np.sort(face_edges(live), axis=1)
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


def check_arguments(vertices: np.ndarray, faces: np.ndarray, target: int) -> None:
    """Refuse a key-point count below 1 (SettingError) and faces that are not triangles
    (MeshValidationError)."""
    if target < 1:
        raise SettingError(f"the number of key points must be at least 1, not {target}.")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshValidationError("the faces must be an (f, 3) array of triangles.")


def simplify_reference(
    vertices: np.ndarray, faces: np.ndarray, *, target: int, length_weight: float
) -> KeyPoints:
    """Brute force: recompute every vertex's cheapest valid collapse each step, take the minimum.

    O(n²); for tests on small meshes only. Must give the same sequence as ``simplify``.
    """
    check_arguments(vertices, faces, target)
    state = CollapseState(vertices, faces)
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
