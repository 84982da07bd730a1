"""Skinning: K nearest nodes and weights per vertex, and blending of points and normals (Eq. 3–4).

Node i maps a point v to ``R_i (v − P_i) + P_i + T_i`` (Eq. 3). A vertex is the weighted sum
of the maps of its K nearest nodes (Eq. 4)::

    v' = Σ_i w_i [R_i (v − P_i) + P_i + T_i] = (Σ_i w_i R_i) v + Σ_i w_i (P_i + T_i − R_i P_i)

so blending first sums the K affine maps (a 3×3 matrix and a 3-vector per vertex) and then
applies that map once. Weights:

- ``uniform``: the paper's w_i = 1/K;
- ``sumner``: Sumner 2007's w_i ∝ (1 − ‖v − P_i‖ / d_max)², d_max the distance to the (K+1)-th
  nearest node, normalised to sum 1. They reach zero where a node leaves the neighbourhood, so
  the deformed surface stays continuous.

Normals map by Σ_i w_i cof(R_i) n, then normalise (cof(R) = det(R) R^{-T}, the cofactor matrix,
needs no inverse and equals R^{-T} up to a positive scale for the near-rotations the solver
produces).

The K-nearest look-up uses open3d's KD-tree (batch ``open3d.core.nns`` search), once per mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numba as nb
import numpy as np
from edgedeform.core.meshops import face_area_vectors
from edgedeform.core.options import SETTINGS, WEIGHT_MODES

WeightMode = Literal["uniform", "sumner"]


@dataclass(frozen=True)
class Skin:
    """Per-vertex blending data.

    Attributes
    ----------
    node_ids : (n, K) int64
        Indices of each vertex's K nearest nodes, nearest first.
    weights : (n, K) float64
        Blending weights; each row sums to 1.
    """

    node_ids: np.ndarray
    weights: np.ndarray


def nearest_nodes(
    points: np.ndarray, node_positions: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """K nearest nodes of every point by open3d's KD-tree.

    Returns
    -------
    ids : (n, k) int64, nearest first
    distances : (n, k) float64, Euclidean (not squared)
    """
    import open3d.core as o3c  # imported here: open3d's import is slow and needs libusb

    k = min(k, len(node_positions))
    index = o3c.nns.NearestNeighborSearch(o3c.Tensor(np.ascontiguousarray(node_positions)))
    index.knn_index()
    ids, squared = index.knn_search(o3c.Tensor(np.ascontiguousarray(points, dtype=np.float64)), k)
    ids = ids.numpy().astype(np.int64).reshape(len(points), k)
    distances = np.sqrt(squared.numpy().astype(np.float64)).reshape(len(points), k)
    return ids, distances


def weights_from_distances(distances: np.ndarray, k: int, mode: WeightMode) -> np.ndarray:
    """Blending weights (n, k) from sorted distances (n, k) or (n, k + 1) (Sumner's d_max).

    ``distances[:, k]``, when present, is d_max; otherwise the farthest of the k is used,
    slightly enlarged, so that every node keeps a positive weight.
    """
    n = len(distances)
    if mode == "uniform":
        return np.full((n, k), 1.0 / k)
    if mode != "sumner":
        raise ValueError(f"unknown weight mode {mode!r}; use one of {WEIGHT_MODES}")
    if distances.shape[1] > k:
        d_max = distances[:, k]
    else:
        d_max = distances[:, k - 1] * (1.0 + 1e-6) + 1e-300
    with np.errstate(invalid="ignore", divide="ignore"):
        raw = (1.0 - distances[:, :k] / d_max[:, None]) ** 2
    raw[~np.isfinite(raw)] = 0.0
    total = raw.sum(axis=1)
    # A vertex equidistant from its K+1 nearest nodes gets all-zero weights: use 1/K there.
    flat = total <= 0.0
    raw[flat] = 1.0
    total[flat] = k
    return raw / total[:, None]


def compute_skin(
    points: np.ndarray, node_positions: np.ndarray, *, k: int, mode: WeightMode
) -> Skin:
    """K nearest nodes and weights for every point (Eq. 4 or Sumner's weights).

    ``k`` and ``mode`` are ``GraphOptions.k`` and ``GraphOptions.weights``, checked against
    their settings (``core.options``: the one place that holds their ranges and defaults).
    """
    k = SETTINGS["k"].check(k)
    mode = SETTINGS["weights"].check(mode)
    k = min(k, len(node_positions))
    extra = 1 if mode == "sumner" and len(node_positions) > k else 0
    ids, distances = nearest_nodes(points, node_positions, k + extra)
    return Skin(node_ids=ids[:, :k].copy(), weights=weights_from_distances(distances, k, mode))


def node_affine_maps(
    node_positions: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each node's map as v ↦ A_i v + b_i: A_i = R_i, b_i = P_i + T_i − R_i P_i (Eq. 3)."""
    offsets = node_positions + translations - np.einsum("mij,mj->mi", rotations, node_positions)
    return np.ascontiguousarray(rotations), np.ascontiguousarray(offsets)


def _blend_points_kernel(points, node_ids, weights, matrices, offsets):
    # Scalar accumulators (no per-vertex arrays): the same sums, in the same order, as
    # Σ_s w_s A_i and Σ_s w_s b_i followed by one matrix-vector product.
    n, k = node_ids.shape
    out = np.empty((n, 3))
    for j in nb.prange(n):
        m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
        c0 = c1 = c2 = 0.0
        for s in range(k):
            i = node_ids[j, s]
            w = weights[j, s]
            m00 += w * matrices[i, 0, 0]
            m01 += w * matrices[i, 0, 1]
            m02 += w * matrices[i, 0, 2]
            m10 += w * matrices[i, 1, 0]
            m11 += w * matrices[i, 1, 1]
            m12 += w * matrices[i, 1, 2]
            m20 += w * matrices[i, 2, 0]
            m21 += w * matrices[i, 2, 1]
            m22 += w * matrices[i, 2, 2]
            c0 += w * offsets[i, 0]
            c1 += w * offsets[i, 1]
            c2 += w * offsets[i, 2]
        p0 = points[j, 0]
        p1 = points[j, 1]
        p2 = points[j, 2]
        out[j, 0] = m00 * p0 + m01 * p1 + m02 * p2 + c0
        out[j, 1] = m10 * p0 + m11 * p1 + m12 * p2 + c1
        out[j, 2] = m20 * p0 + m21 * p1 + m22 * p2 + c2
    return out


def _blend_normals_kernel(normals, node_ids, weights, cofactors):
    n, k = node_ids.shape
    out = np.empty((n, 3))
    for j in nb.prange(n):
        m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
        for s in range(k):
            i = node_ids[j, s]
            w = weights[j, s]
            m00 += w * cofactors[i, 0, 0]
            m01 += w * cofactors[i, 0, 1]
            m02 += w * cofactors[i, 0, 2]
            m10 += w * cofactors[i, 1, 0]
            m11 += w * cofactors[i, 1, 1]
            m12 += w * cofactors[i, 1, 2]
            m20 += w * cofactors[i, 2, 0]
            m21 += w * cofactors[i, 2, 1]
            m22 += w * cofactors[i, 2, 2]
        q0 = normals[j, 0]
        q1 = normals[j, 1]
        q2 = normals[j, 2]
        o0 = m00 * q0 + m01 * q1 + m02 * q2
        o1 = m10 * q0 + m11 * q1 + m12 * q2
        o2 = m20 * q0 + m21 * q1 + m22 * q2
        norm = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        if norm > 0.0:
            o0 /= norm
            o1 /= norm
            o2 /= norm
        out[j, 0] = o0
        out[j, 1] = o1
        out[j, 2] = o2
    return out


# Compiled twice: threads pay off for large meshes only. On two cores a parallel region also
# waits for a second thread that may not be scheduled (a GUI, another process), which cost a
# median 8 ms on 48k points against 0.7 ms serial; the results are the same either way.
PARALLEL_BLEND_POINTS = 200_000
_blend_points_serial = nb.njit(cache=True)(_blend_points_kernel)
_blend_points_parallel = nb.njit(parallel=True, cache=True)(_blend_points_kernel)
_blend_normals_serial = nb.njit(cache=True)(_blend_normals_kernel)
_blend_normals_parallel = nb.njit(parallel=True, cache=True)(_blend_normals_kernel)


def _blend_points(points, node_ids, weights, matrices, offsets):
    parallel = len(points) >= PARALLEL_BLEND_POINTS
    kernel = _blend_points_parallel if parallel else _blend_points_serial
    return kernel(points, node_ids, weights, matrices, offsets)


def _blend_normals(normals, node_ids, weights, cofactors):
    parallel = len(normals) >= PARALLEL_BLEND_POINTS
    kernel = _blend_normals_parallel if parallel else _blend_normals_serial
    return kernel(normals, node_ids, weights, cofactors)


def blend_points(
    points: np.ndarray,
    skin: Skin,
    node_positions: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
) -> np.ndarray:
    """Deformed points (n, 3) by Eq. 4 with the skin's weights."""
    matrices, offsets = node_affine_maps(node_positions, rotations, translations)
    return _blend_points(
        np.ascontiguousarray(points, dtype=np.float64), skin.node_ids, skin.weights,
        matrices, offsets,
    )  # fmt: skip


def cofactor_matrices(rotations: np.ndarray) -> np.ndarray:
    """cof(R) = det(R) R^{-T} for a stack (m, 3, 3), without inverting."""
    c0, c1, c2 = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
    return np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=2)


def blend_normals(normals: np.ndarray, skin: Skin, rotations: np.ndarray) -> np.ndarray:
    """Deformed unit normals (n, 3): Σ w_i cof(R_i) n, normalised."""
    return _blend_normals(
        np.ascontiguousarray(normals, dtype=np.float64), skin.node_ids, skin.weights,
        np.ascontiguousarray(cofactor_matrices(rotations)),
    )  # fmt: skip


def vertex_normals(tri) -> np.ndarray:
    """(n_user, 3) unit area-weighted vertex normals of a ``core.intake.TriMesh``, user order.

    n_v = Σ_{f ∋ v} (b − a) × (c − a) over the faces f = (a, b, c) of the welded mesh, normalised;
    points that no face uses get a zero normal. These are the rest normals that
    ``blend_normals`` maps along with a deformation.
    """
    v, f = tri.vertices, tri.faces
    face_normals = face_area_vectors(v, f)
    corners = f.ravel()
    weights = np.repeat(face_normals, 3, axis=0)
    acc = np.column_stack(
        [np.bincount(corners, weights=weights[:, a], minlength=len(v)) for a in range(3)]
    )
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    acc = np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)
    out = np.zeros((len(tri.points), 3))
    used = tri.user_to_vertex >= 0
    out[used] = acc[tri.user_to_vertex[used]]
    return out
