"""The deformation graph as data: node positions and edges, as arrays or as a PolyData."""

from __future__ import annotations

import numpy as np
import pyvista as pv


def graph_polydata(
    node_positions: np.ndarray, edges: np.ndarray, vertex_ids: np.ndarray
) -> pv.PolyData:
    """Key points as points (point data ``vertex_id``) and graph edges as line cells.

    Parameters
    ----------
    node_positions : (m, 3) float
    edges : (e, 2) int, node index pairs
    vertex_ids : (m,) int, each node's vertex id in the user's mesh
    """
    graph = pv.PolyData(np.asarray(node_positions, dtype=np.float64))
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges):
        graph.lines = np.column_stack([np.full(len(edges), 2), edges]).ravel()
    graph.point_data["vertex_id"] = np.asarray(vertex_ids, dtype=np.int64)
    return graph
