"""Handles anywhere: soft positional constraints on any surface vertex or point (Sumner's E_con).

A key point can be held exactly (its T is eliminated from the unknowns). Any other vertex c is
held softly: its *blended* position must be near the target q_c::

    E_con = Σ_c ‖ṽ_c − q_c‖²,   ṽ_c = Σ_k w_ck [R_k (v_c − P_k) + P_k + T_k]      (Eq. 4)

A *surface point* (a landmark: a triangle (a, b, c) and barycentric coordinates β) is a handle
too: its deformed position is the same combination of the deformed corners,
ṽ = Σ_t β_t ṽ_t = Σ_t Σ_k β_t w_tk [R_k (v_t − P_k) + P_k + T_k], a blend over the corners'
nodes with weights β_t w_tk and each entry's own rest point v_t (``surface_skin``).

ṽ_c is linear in the unknowns, ṽ_c = J_c x + Σ_k w_ck P_k, so E_con adds a constant block
w_con J_conᵀ J_con to JᵀJ (for a given set of handle vertices) and a target-dependent part to
Jᵀf: dragging a vertex handle changes numbers only, never the sparsity pattern.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class SoftHandles:
    """Linear model of the blended positions of the handle vertices, in solver units.

    Attributes
    ----------
    jacobian : (3h, 12m) sparse CSR
        Rows 3c + a: d ṽ_c[a] / d x.
    offset : (3h,) float
        Σ_k w_ck P_k, so ṽ = jacobian @ x + offset.
    nodes : (h, K) int
        The skin nodes of each handle (the pairs among them enter JᵀJ's pattern).
    """

    jacobian: sp.csr_matrix
    offset: np.ndarray
    nodes: np.ndarray

    @property
    def count(self) -> int:
        """h, the number of handles (three rows each)."""
        return self.jacobian.shape[0] // 3


def stack_handles(first: SoftHandles, second: SoftHandles) -> SoftHandles:
    """The handles of ``first`` then those of ``second``, as one set (rows in that order)."""
    return SoftHandles(
        jacobian=sp.vstack([first.jacobian, second.jacobian], format="csr"),
        offset=np.concatenate([first.offset, second.offset]),
        nodes=np.concatenate([first.nodes.ravel(), second.nodes.ravel()]),
    )


def surface_skin(
    corners: np.ndarray,
    bary: np.ndarray,
    points: np.ndarray,
    node_ids: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The blend of surface points as entries for ``soft_handles``.

    Parameters
    ----------
    corners : (h, 3) int
        The user vertex ids of each point's triangle.
    bary : (h, 3) float
        Its barycentric coordinates β (summing to 1).
    points : (n, 3) float
        Rest positions of the user points (``points[corners]`` are the v_t).
    node_ids, weights : (n, K)
        The skin of the user points.

    Returns
    -------
    entry_points (h, 3K, 3), entry_nodes (h, 3K), entry_weights (h, 3K): entry t·K + k (corner
    major) is node ``node_ids[c_t, k]`` with weight β_t w_tk and rest point v_t.
    """
    h = len(corners)
    k = node_ids.shape[1]
    entry_nodes = node_ids[corners].reshape(h, 3 * k)
    entry_weights = (bary[:, :, None] * weights[corners]).reshape(h, 3 * k)
    entry_points = np.repeat(points[corners], k, axis=1)  # (h, 3K, 3): v_t for each of its K
    return entry_points, entry_nodes, entry_weights


def soft_handles(
    points: np.ndarray,
    node_ids: np.ndarray,
    weights: np.ndarray,
    node_positions: np.ndarray,
    n_nodes: int,
) -> SoftHandles:
    """Build the linear blend model for handle vertices.

    Parameters
    ----------
    points : (h, 3) or (h, K, 3) float
        Rest positions of the handle vertices (solver units), or one rest point per skin entry
        (a surface point's corners, ``surface_skin``).
    node_ids, weights : (h, K)
        Their skin (``core.skin.Skin`` rows, or ``surface_skin``'s entries).
    node_positions : (m, 3) float
        Rest node positions P (solver units).
    n_nodes : int
        m.
    """
    node_ids = np.asarray(node_ids)
    h, k = node_ids.shape
    points = points[:, None, :] if points.ndim == 2 else points
    node_points = node_positions[node_ids]  # (h, K, 3): P_k of the nodes each handle blends
    local = points - node_points  # v_c − P_k
    ids = np.ascontiguousarray(node_ids, dtype=np.int64)  # the kernels' copy, made once
    if h and _distinct_rows(ids):
        # Every skin row names each node once (a vertex's skin): the canonical CSR directly,
        # the same arrays as the triplet build below (no duplicate to sum), without its
        # conversion and sort (0.4 ms of a 32-handle set on the horse, issue 20).
        indptr, indices, data = _jacobian_rows(
            ids,
            np.ascontiguousarray(weights, dtype=np.float64),
            np.ascontiguousarray(local, dtype=np.float64),
        )
        index = np.int32 if max(len(data), 12 * n_nodes) < 2**31 - 1 else np.int64  # scipy's
        jacobian = sp.csr_matrix((data, indices.astype(index), indptr.astype(index)),
                                 shape=(3 * h, 12 * n_nodes))  # fmt: skip
    else:  # a row may name a node twice (a surface point's corners): triplets, summed
        rows = np.arange(3 * h).reshape(h, 1, 3)  # row 3c + a
        # R_k[a, b] entries: weight · (v_c − P_k)_b, for a, b in 0..2.
        r_rows = np.broadcast_to(rows[:, :, :, None], (h, k, 3, 3))
        r_cols = 12 * node_ids[:, :, None, None] + 3 * np.arange(3)[None, None, :, None]
        r_cols = r_cols + np.arange(3)[None, None, None, :]
        r_vals = np.broadcast_to((weights[:, :, None] * local)[:, :, None, :], (h, k, 3, 3))
        # T_k[a] entries: weight.
        t_rows = np.broadcast_to(rows, (h, k, 3))
        t_cols = 12 * node_ids[:, :, None] + 9 + np.arange(3)
        t_vals = np.broadcast_to(weights[:, :, None], (h, k, 3))
        jacobian = sp.csr_matrix(
            (
                np.concatenate([r_vals.ravel(), t_vals.ravel()]),
                (np.concatenate([r_rows.ravel(), t_rows.ravel()]),
                 np.concatenate([r_cols.ravel(), t_cols.ravel()])),
            ),
            shape=(3 * h, 12 * n_nodes),
        )  # fmt: skip
        jacobian.sum_duplicates()
    offset = np.einsum("hk,hka->ha", weights, node_points).ravel()
    return SoftHandles(jacobian=jacobian, offset=offset, nodes=node_ids.copy())


@nb.njit(cache=True)
def _distinct_rows(node_ids):
    """Whether no row of ``node_ids`` (h, K) names a node twice."""
    for c in range(node_ids.shape[0]):
        for a in range(node_ids.shape[1]):
            for b in range(a):
                if node_ids[c, a] == node_ids[c, b]:
                    return False
    return True


@nb.njit(cache=True)
def _jacobian_rows(node_ids, weights, local):
    """E_con's Jacobian as canonical CSR (``soft_handles``), rows with distinct nodes: row
    3c + a holds, node by node in ascending order, R_k[a, 0..2] (column 12k + 3a + b, value
    w_ck (v_c − P_k)_b) and T_k[a] (column 12k + 9 + a, value w_ck); 3a + 2 < 9 + a keeps
    each node's four columns ascending."""
    h, k = node_ids.shape
    indptr = np.zeros(3 * h + 1, dtype=np.int64)
    indices = np.empty(3 * h * 4 * k, dtype=np.int64)
    data = np.empty(3 * h * 4 * k)
    order = np.empty(k, dtype=np.int64)
    t = 0
    for c in range(h):
        for e in range(k):  # insertion sort of the row's nodes
            order[e] = e
            f = e
            while f > 0 and node_ids[c, order[f - 1]] > node_ids[c, order[f]]:
                order[f - 1], order[f] = order[f], order[f - 1]
                f -= 1
        for a in range(3):
            for e in range(k):
                j = order[e]
                node = node_ids[c, j]
                w = weights[c, j]
                for b in range(3):
                    indices[t] = 12 * node + 3 * a + b
                    data[t] = w * local[c, j, b]
                    t += 1
                indices[t] = 12 * node + 9 + a
                data[t] = w
                t += 1
            indptr[3 * c + a + 1] = t
    return indptr, indices, data
