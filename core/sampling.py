"""Nodes sampled evenly over the surface (Sumner et al.): the default (``sampling="farthest"``).

The paper's edge-collapse key points (``sampling="collapse"``, ``core.collapse``) stay available
as the seed paper's method; ``edgedeform compare`` measures both (``docs/QUALITY.md``):

- nodes: farthest-point sampling over the mesh vertices (deterministic: it starts at the
  vertex nearest the centroid), which spreads nodes evenly like Sumner's Poisson-disk sampling;
- graph edges: Sumner's rule — two nodes are connected when both are among the K + 1 nearest
  nodes of some vertex (with Euclidean blending); with graph blending (the default), two nodes
  are connected when their geodesic cells touch along a mesh edge (``cell_adjacency_edges``),
  so that, like the collapse's edges, the graph follows the surface and never bridges a gap
  between parts that touch in space only;
- owners: each vertex belongs to its nearest node along mesh edges (a geodesic Voronoi
  partition by multi-source Dijkstra), which connectivity-aware blending needs.
"""

from __future__ import annotations

import numpy as np
from edgedeform.core.meshops import adjacency_matrix, face_edges, farthest_points
from edgedeform.core.skin import nearest_nodes
from edgedeform.core.unique import unique_pairs
from scipy.sparse.csgraph import dijkstra


def farthest_point_nodes(vertices: np.ndarray, count: int) -> np.ndarray:
    """Vertex ids (count,) of a farthest-point sample, ascending."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    start = int(np.argmin(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1)))
    return np.sort(farthest_points(vertices, count, start))


def sumner_graph_edges(vertices: np.ndarray, node_positions: np.ndarray, *, k: int) -> np.ndarray:
    """(e, 2) node pairs that share the (K + 1)-nearest-node set of at least one vertex.

    ``k`` is ``GraphOptions.k`` (the caller's; no default here: ``core.options`` holds it)."""
    ids, _ = nearest_nodes(vertices, node_positions, min(k + 1, len(node_positions)))
    a, b = np.triu_indices(ids.shape[1], 1)
    pairs = np.sort(np.stack([ids[:, a].ravel(), ids[:, b].ravel()], axis=1), axis=1)
    return unique_pairs(pairs)


def geodesic_owners(
    vertices: np.ndarray, faces: np.ndarray, node_vertices: np.ndarray
) -> np.ndarray:
    """(n,) node index nearest to each vertex along mesh edges (-1 where none is reachable)."""
    edges = face_edges(faces)
    lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    n = len(vertices)
    graph = adjacency_matrix(n, edges, lengths, symmetric=False)
    _, _, sources = dijkstra(
        graph, directed=False, indices=node_vertices, min_only=True, return_predecessors=True
    )
    node_index = np.full(n, -1, dtype=np.int64)
    node_index[node_vertices] = np.arange(len(node_vertices))
    return np.where(sources >= 0, node_index[np.maximum(sources, 0)], -1)


def cell_adjacency_edges(faces: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """(e, 2) node pairs (ascending, unique) whose cells share a mesh edge.

    ``faces`` (f, 3) the clean mesh's triangles, ``owner`` (n,) each vertex's node
    (``geodesic_owners``; -1 for none). An edge (a, b) of a face joins owner[a] and owner[b]
    when they differ: the cells are neighbours along the surface.
    """
    pairs = owner[face_edges(faces)]
    keep = (pairs[:, 0] != pairs[:, 1]) & (pairs >= 0).all(axis=1)
    if not keep.any():
        return np.zeros((0, 2), dtype=np.int64)
    return unique_pairs(np.sort(pairs[keep], axis=1))
