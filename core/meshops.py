"""Small mesh helpers every stage shares: edges of faces, adjacency, components, triangle area
vectors, farthest points and fan triangulation.

A leaf module (numpy, numba and scipy only), so that intake, the collapse, the graph, sampling,
connectivity, the distortion measure, the studies and the GUI use one implementation each
instead of private copies, and no import circle runs through them.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import scipy.sparse as sp
from edgedeform.core.unique import unique_pairs
from scipy.sparse.csgraph import connected_components


def face_edges(faces: np.ndarray) -> np.ndarray:
    """(3f, 2) the directed edges of triangles (f, 3): all (a, b), then all (b, c), all (c, a).

    >>> face_edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[0, 1], [2, 1], [1, 2], [1, 3], [2, 0], [3, 2]]
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(e, 2) unique undirected edges of triangles (f, 3), smaller index first, sorted.

    >>> unique_edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    """
    return unique_pairs(np.sort(face_edges(faces), axis=1))  # np.unique(axis=0) is slow here


def adjacency_matrix(
    n: int, edges: np.ndarray, weights: np.ndarray | None = None, symmetric: bool = True
) -> sp.csr_matrix:
    """(n, n) CSR adjacency of index pairs ``edges`` (e, 2).

    Entries are ``weights`` (e,) or 1; with ``symmetric`` each pair enters in both directions.
    Duplicate pairs are summed (as scipy does), so pass each pair once where that matters.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    values = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=np.float64)
    rows, cols = edges[:, 0], edges[:, 1]
    if symmetric:
        rows, cols, values = np.r_[rows, cols], np.r_[cols, rows], np.r_[values, values]
    return sp.coo_matrix((values, (rows, cols)), shape=(n, n)).tocsr()


def graph_components(n: int, edges: np.ndarray) -> tuple[int, np.ndarray]:
    """(number of connected components, (n,) component label of every node).

    >>> count, labels = graph_components(5, np.array([[0, 1], [1, 2], [3, 4]]))
    >>> count, labels.tolist()
    (2, [0, 0, 0, 1, 1])
    """
    count, labels = connected_components(adjacency_matrix(n, edges), directed=False)
    return int(count), labels


@nb.njit(cache=True, inline="always")
def area_vector(positions, i0, i1, i2):
    """Twice the area vector (p1 − p0) × (p2 − p0) of the triangle (i0, i1, i2) of
    ``positions``, as three numbers (compiled; nothing is allocated)."""
    a0 = positions[i1, 0] - positions[i0, 0]
    a1 = positions[i1, 1] - positions[i0, 1]
    a2 = positions[i1, 2] - positions[i0, 2]
    b0 = positions[i2, 0] - positions[i0, 0]
    b1 = positions[i2, 1] - positions[i0, 1]
    b2 = positions[i2, 2] - positions[i0, 2]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def face_area_vectors(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(f, 3) (b − a) × (c − a) of every face (a, b, c): normal direction, twice the area."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(f,) areas ½ ‖(b − a) × (c − a)‖ of the faces.

    >>> triangle_areas(np.eye(3), np.array([[0, 1, 2]])).round(4).tolist()
    [0.866]
    """
    return 0.5 * np.linalg.norm(face_area_vectors(vertices, faces), axis=1)


@nb.njit(cache=True)
def _farthest_kernel(points, count, start):
    n = len(points)
    chosen = np.empty(count, np.int64)
    nearest = np.full(n, np.inf)
    current = start
    for s in range(count):
        chosen[s] = current
        best = -1.0
        best_index = 0
        for j in range(n):
            d = 0.0
            for a in range(3):
                diff = points[j, a] - points[current, a]
                d += diff * diff
            if d < nearest[j]:
                nearest[j] = d
            if nearest[j] > best:
                best = nearest[j]
                best_index = j
        if best <= 0.0:  # every point is at a chosen one: no new sample exists
            return chosen[: s + 1]
        current = best_index
    return chosen


def farthest_points(points: np.ndarray, count: int, start: int) -> np.ndarray:
    """Indices of a farthest-point sample of ``points`` (n, 3), in the order chosen.

    The first is ``start``; each next one maximises the distance to those already chosen (ties
    go to the lowest index). Fewer than ``count`` come back when the points run out of distinct
    positions. O(count · n), compiled.

    >>> farthest_points(np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [3, 0, 0]]), 4, 1).tolist()
    [1, 2, 0]
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    return _farthest_kernel(points, min(int(count), len(points)), int(start))


def fan_triangles(flat: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons given as their concatenated indices and lengths.

    Polygon p (indices ``flat[o_p : o_p + L_p]``) gives the triangles (o, o+j, o+j+1) for
    j = 1 … L_p - 2; polygons of fewer than three indices give none. Returns (t, 3) int64.

    >>> fan_triangles(np.array([0, 1, 2, 3, 4, 5, 6]), np.array([4, 3])).tolist()
    [[0, 1, 2], [0, 2, 3], [4, 5, 6]]
    """
    flat = np.asarray(flat, dtype=np.int64).reshape(-1)
    lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(lengths) else lengths
    n_tri = np.maximum(lengths - 2, 0)
    total = int(n_tri.sum())
    if total == 0:
        return np.empty((0, 3), dtype=np.int64)
    owner = np.repeat(np.arange(len(lengths)), n_tri)
    first_tri = np.concatenate([[0], np.cumsum(n_tri)[:-1]])
    j = np.arange(total) - first_tri[owner] + 1
    base = starts[owner]
    return np.column_stack([flat[base], flat[base + j], flat[base + j + 1]])
