"""Local distortion of a deformation: the per-vertex ARAP energy after the best local rotation.

Rest positions p (n, 3), deformed positions p' (n, 3), the unique undirected edges E of the faces,
N(i) the 1-ring of vertex i, e_ij = p_j − p_i and e'_ij = p'_j − p'_i::

    R_i = argmin_{R ∈ SO(3)} Σ_{j ∈ N(i)} ‖e'_ij − R e_ij‖²   (Kabsch: SVD of S_i = Σ e_ij e'_ijᵀ)
    a_i = sqrt( Σ_j ‖e'_ij − R_i e_ij‖² / Σ_j ‖e_ij‖² )

a relative RMS edge error with the rotation taken out: 0 for a rigid motion, |s − 1| for a uniform
scale by s (the best rotation of s·e is I). The GUI colours the surface by a_i and
``app.studies.quality`` reports its mean and 95th percentile. Everything is numpy: one batched SVD
of n 3 × 3 matrices and ``np.bincount`` scatters over the edges.
"""

from __future__ import annotations

import numpy as np
from edgedeform.core.unique import unique_pairs


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(e, 2) unique undirected edges of triangles (f, 3), smaller index first, sorted."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return unique_pairs(np.sort(edges, axis=1))


def kabsch_rotations(covariances: np.ndarray) -> np.ndarray:
    """Batched best rotations (n, 3, 3) R maximising tr(R S) for S = Σ e e'ᵀ (n, 3, 3).

    With S = U Σ Vᵀ: R = V diag(1, 1, det(V Uᵀ)) Uᵀ, a proper rotation even for reflections.
    """
    u, _, vt = np.linalg.svd(covariances)
    v = np.swapaxes(vt, 1, 2)
    ut = np.swapaxes(u, 1, 2)
    sign = np.sign(np.linalg.det(v @ ut))
    sign[sign == 0] = 1.0
    v = v.copy()
    v[:, :, 2] *= sign[:, None]
    return v @ ut


def _scatter(values: np.ndarray, edges: np.ndarray, n: int) -> np.ndarray:
    """Σ over the edges at both ends: (e, k) per-edge values → (n, k) per-vertex sums."""
    flat = values.reshape(len(values), -1)
    out = np.empty((n, flat.shape[1]))
    for column in range(flat.shape[1]):  # k ≤ 9 columns, each one bincount over the edges
        out[:, column] = np.bincount(edges[:, 0], flat[:, column], minlength=n)
        out[:, column] += np.bincount(edges[:, 1], flat[:, column], minlength=n)
    return out.reshape((n, *values.shape[1:]))


def local_rotations(
    rest: np.ndarray, deformed: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Best 1-ring rotations R_i (n, 3, 3) and the covariances S_i = Σ_j e_ij e'_ijᵀ (n, 3, 3)."""
    rest = np.asarray(rest, dtype=np.float64)
    deformed = np.asarray(deformed, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    e = rest[edges[:, 1]] - rest[edges[:, 0]]
    e_new = deformed[edges[:, 1]] - deformed[edges[:, 0]]
    # Each undirected edge is in the 1-ring of both ends; e_ji e'_jiᵀ = e_ij e'_ijᵀ.
    covariances = _scatter(np.einsum("ea,eb->eab", e, e_new), edges, len(rest))
    return kabsch_rotations(covariances), covariances


def arap_energy(
    rest: np.ndarray, deformed: np.ndarray, edges: np.ndarray, rotations: np.ndarray | None = None
) -> np.ndarray:
    """Per-vertex normalised ARAP energy a_i (n,) after the best local rotation (see module).

    Parameters
    ----------
    rest, deformed : (n, 3) float
    edges : (e, 2) int, the unique undirected edges (``unique_edges``)
    rotations : (n, 3, 3), optional; the R_i of ``local_rotations`` when already known
    """
    rest = np.asarray(rest, dtype=np.float64)
    deformed = np.asarray(deformed, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if rotations is None:
        rotations, _ = local_rotations(rest, deformed, edges)
    n = len(rest)
    e = rest[edges[:, 1]] - rest[edges[:, 0]]
    e_new = deformed[edges[:, 1]] - deformed[edges[:, 0]]
    residual = np.zeros(n)
    for end in (0, 1):
        r = e_new - np.einsum("eab,eb->ea", rotations[edges[:, end]], e)
        residual += np.bincount(edges[:, end], np.einsum("ea,ea->e", r, r), minlength=n)
    squared = np.einsum("ea,ea->e", e, e)
    length2 = np.bincount(edges[:, 0], squared, minlength=n)
    length2 += np.bincount(edges[:, 1], squared, minlength=n)
    return np.sqrt(np.divide(residual, length2, out=np.zeros(n), where=length2 > 0))


class VertexDistortion:
    """a_i of a mesh's deformations, for the user's points (what the GUI colours by).

    Parameters
    ----------
    vertices : (n, 3) float
        Rest positions of the clean, welded mesh (``TriMesh.vertices``).
    faces : (f, 3) int
        Its triangles (``TriMesh.faces``).
    user_to_vertex : (n_user,) int
        Welded vertex of each user point, -1 for points no face uses (``TriMesh.user_to_vertex``).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, user_to_vertex: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.edges = unique_edges(faces)
        self.user_to_vertex = np.asarray(user_to_vertex, dtype=np.int64)
        used = self.user_to_vertex >= 0
        # The first user point of each welded vertex gives its deformed position.
        self.vertex_to_user = np.zeros(len(self.vertices), dtype=np.int64)
        self.vertex_to_user[self.user_to_vertex[used][::-1]] = np.flatnonzero(used)[::-1]

    def __call__(self, user_points: np.ndarray) -> np.ndarray:
        """(n_user,) a_i at each user point of the deformed user points (n_user, 3); 0 for
        points no face uses."""
        deformed = np.asarray(user_points, dtype=np.float64)[self.vertex_to_user]
        energy = arap_energy(self.vertices, deformed, self.edges)
        out = np.zeros(len(self.user_to_vertex))
        used = self.user_to_vertex >= 0
        out[used] = energy[self.user_to_vertex[used]]
        return out
