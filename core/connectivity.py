"""Connectivity-aware skinning: a vertex blends only nodes that are near it *along the surface*.

Euclidean K-nearest lets parts that are close in space but far along the surface (two legs,
lips, fingers, a bar bent onto itself) drag each other. The collapse already gives every vertex
its owner — the key point its chain of collapses ended in, reached along mesh edges — so the
candidates of a vertex are the nodes within a few graph hops of its owner, and its K nearest
(K + 1 for Sumner's d_max) are taken among those only::

    candidates(v) = { i : hops(owner(v), i) ≤ h },  h grown per node until ≥ 2 (K + 1) nodes
    skin(v)       = K nearest of candidates(v), weights as in ``core.skin``

Points that no face uses have no owner and fall back to plain Euclidean K-nearest.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import scipy.sparse as sp
from edgedeform.core.meshops import adjacency_matrix
from edgedeform.core.skin import Skin, WeightMode, compute_skin, weights_from_distances


def node_candidates(n_nodes: int, edges: np.ndarray, minimum: int, max_hops: int = 3) -> np.ndarray:
    """(m, c) node indices within ``max_hops`` hops of each node (itself first), -1 padded.

    Each node's hop count grows from 1 until it has at least ``minimum`` candidates (or
    ``max_hops`` is reached), so sparse parts of the graph still offer enough nodes.
    """
    adjacency = adjacency_matrix(n_nodes, edges)
    adjacency.data[:] = 1.0
    reach = sp.identity(n_nodes, format="csr")
    chosen = sp.identity(n_nodes, format="csr")
    settled = np.zeros(n_nodes, dtype=bool)
    step = sp.identity(n_nodes, format="csr") + adjacency
    for _ in range(max_hops):
        reach = (reach @ step).tocsr()
        reach.data[:] = 1.0
        counts = np.diff(reach.indptr)
        # Rows that were not yet settled take this hop's reach.
        take = ~settled
        rows = sp.diags(take.astype(float)) @ reach + sp.diags((~take).astype(float)) @ chosen
        chosen = rows.tocsr()
        chosen.data[:] = 1.0
        settled |= counts >= minimum
        if settled.all():
            break
    chosen.sort_indices()
    counts = np.diff(chosen.indptr)
    out = np.full((n_nodes, int(counts.max())), -1, dtype=np.int64)
    rows = np.repeat(np.arange(n_nodes), counts)
    cols = np.arange(len(chosen.indices)) - np.repeat(chosen.indptr[:-1], counts)
    out[rows, cols] = chosen.indices
    return out


@nb.njit(parallel=True, cache=True)
def _nearest_among(points, owners, candidates, node_positions, k):
    n = len(points)
    ids = np.full((n, k), -1, np.int64)
    distances = np.full((n, k), np.inf)
    for j in nb.prange(n):
        row = candidates[owners[j]]
        # Insertion into a sorted list of k: candidates are few (tens).
        for c in row:
            if c < 0:
                break
            d = 0.0
            for a in range(3):
                diff = points[j, a] - node_positions[c, a]
                d += diff * diff
            d = np.sqrt(d)
            if d < distances[j, k - 1] or (d == distances[j, k - 1] and c < ids[j, k - 1]):
                s = k - 1
                while s > 0 and (
                    distances[j, s - 1] > d or (distances[j, s - 1] == d and ids[j, s - 1] > c)
                ):
                    distances[j, s] = distances[j, s - 1]
                    ids[j, s] = ids[j, s - 1]
                    s -= 1
                distances[j, s] = d
                ids[j, s] = c
    return ids, distances


def compute_graph_skin(
    points: np.ndarray,
    point_owner: np.ndarray,
    node_positions: np.ndarray,
    edges: np.ndarray,
    *,
    k: int,
    mode: WeightMode,
) -> Skin:
    """Skin whose K nodes are the nearest among the graph neighbourhood of each point's owner.

    Parameters
    ----------
    points : (n, 3) float
    point_owner : (n,) int
        Owner node of each point, -1 for points with none (they use Euclidean K-nearest).
    node_positions : (m, 3) float
    edges : (e, 2) int
        Graph edges.
    k, mode : int, {"sumner", "uniform"}
        ``GraphOptions.k`` and ``GraphOptions.weights`` (no defaults here: ``core.options``).
    """
    m = len(node_positions)
    k = min(k, m)
    extra = 1 if mode == "sumner" and m > k else 0
    candidates = node_candidates(m, edges, minimum=2 * (k + extra))
    owned = point_owner >= 0
    ids = np.empty((len(points), k + extra), dtype=np.int64)
    distances = np.empty((len(points), k + extra))
    ids[owned], distances[owned] = _nearest_among(
        np.ascontiguousarray(points[owned], dtype=np.float64),
        point_owner[owned].astype(np.int64),
        candidates,
        np.ascontiguousarray(node_positions, dtype=np.float64),
        k + extra,
    )
    if (~owned).any():
        fallback = compute_skin(points[~owned], node_positions, k=k, mode=mode)
        ids[~owned, :k] = fallback.node_ids
        ids[~owned, k:] = -1
        distances[~owned] = np.nan  # weights are copied from the fallback below
    # A neighbourhood smaller than k + extra (a tiny component) repeats its farthest node.
    missing = ids < 0
    if missing[owned].any():
        last = np.maximum.accumulate(np.where(missing, -1, np.arange(ids.shape[1])), axis=1)
        rows = np.arange(len(ids))[:, None]
        ids = np.where(missing & owned[:, None], ids[rows, last], ids)
        distances = np.where(missing & owned[:, None], distances[rows, last], distances)
    weights = np.empty((len(points), k))
    weights[owned] = weights_from_distances(distances[owned], k, mode)
    if (~owned).any():
        weights[~owned] = fallback.weights
    return Skin(node_ids=ids[:, :k].copy(), weights=weights)
