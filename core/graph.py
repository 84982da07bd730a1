"""The deformation graph: nodes, edges, owners and skin of a mesh, built in one place.

``build_graph`` is the one pipeline every caller uses (``Deformer``, ``edgedeform graph``, the
benchmark, the batch cache)::

    TriMesh ─simplify (Eq. 1–2) or farthest points─▶ nodes, edges, owners
            ─compute_skin / compute_graph_skin (Eq. 3–4 weights)─▶ Skin

so the key points that ``edgedeform graph`` lists are exactly the ones a ``Deformer`` with the same
``GraphOptions`` uses. The helpers below (adjacency, components) are the graph's only home.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pyvista as pv
from edgedeform.core.collapse import simplify
from edgedeform.core.connectivity import compute_graph_skin
from edgedeform.core.errors import MeshValidationError
from edgedeform.core.options import GraphOptions
from edgedeform.core.sampling import (
    cell_adjacency_edges,
    farthest_point_nodes,
    geodesic_owners,
    sumner_graph_edges,
)
from edgedeform.core.skin import Skin, compute_skin


@dataclass(frozen=True)
class DeformationGraph:
    """Everything about a mesh that depends on ``GraphOptions`` and not on the constraints.

    Attributes
    ----------
    options : GraphOptions
    node_vertices : (m,) int64
        Clean-mesh vertex ids (``TriMesh.vertices``) of the nodes, ascending.
    node_vertex_ids : (m,) int64
        The same nodes as the user's vertex ids (the point order of the input file).
    rest_positions : (m, 3) float64
        Node positions P_i.
    edges : (e, 2) int64
        Graph edges as node index pairs.
    point_owner : (n_user,) int64
        Owner node of every user point (the node its collapse chain or geodesic cell ended
        in), -1 for points no face uses.
    skin : core.skin.Skin
        K node ids and weights of every user point.
    stopped_early : bool
        The collapse ran out of valid collapses before reaching ``options.nodes``.
    seconds : dict
        Wall and CPU time of the stages: ``nodes_s``, ``nodes_cpu_s`` (simplification or
        sampling, edges, owners) and ``skin_s`` (K nearest and weights).
    """

    options: GraphOptions
    node_vertices: np.ndarray
    node_vertex_ids: np.ndarray
    rest_positions: np.ndarray
    edges: np.ndarray
    point_owner: np.ndarray
    skin: Skin
    stopped_early: bool
    seconds: dict[str, float] = field(default_factory=dict, compare=False)

    @property
    def n_nodes(self) -> int:
        return len(self.rest_positions)


def _report(progress: Callable[[float], bool | None] | None, fraction: float) -> None:
    """One progress report at a stage boundary; Cancel (a True answer) stops the build."""
    if progress is not None and progress(fraction):
        raise InterruptedError("graph build cancelled")


def build_graph(
    tri,
    options: GraphOptions,
    progress: Callable[[float], bool | None] | None = None,
) -> DeformationGraph:
    """Nodes, edges, owners and skin of a clean mesh (``core.intake.TriMesh``).

    ``progress(fraction)`` reports the key points' stage, 0..1: the collapse's own reports, or
    for farthest points one after the sampling (½) and one after the owners and edges (1);
    returning True cancels (``InterruptedError``). A mesh with fewer usable vertices than
    ``options.nodes`` is refused.
    """
    n_vertices = len(tri.vertices)
    if n_vertices < options.nodes:
        raise MeshValidationError(
            f"the mesh has {n_vertices} usable vertices, fewer than the {options.nodes} key "
            "points requested; ask for fewer nodes."
        )
    stopped_early = False
    start, cpu = time.perf_counter(), time.process_time()
    if options.sampling == "collapse":
        keypoints = simplify(
            tri.vertices, tri.faces, target=options.nodes, length_weight=options.length_weight,
            order=options.collapse_order, progress=progress,
        )  # fmt: skip
        node_vertices, edges, owner = (
            keypoints.node_vertices, keypoints.graph_edges, keypoints.owner
        )  # fmt: skip
        stopped_early = keypoints.stopped_early
    else:
        node_vertices = farthest_point_nodes(tri.vertices, options.nodes)
        _report(progress, 0.5)  # the sampling and the owners take about the same time
        owner = geodesic_owners(tri.vertices, tri.faces, node_vertices)
        if options.blending == "graph":
            # Along the surface, like the collapse's edges (Sumner's Euclidean rule bridges
            # parts that touch in space only).
            edges = cell_adjacency_edges(tri.faces, owner)
        else:
            edges = sumner_graph_edges(tri.vertices, tri.vertices[node_vertices], k=options.k)
        _report(progress, 1.0)
    seconds = {"nodes_s": time.perf_counter() - start, "nodes_cpu_s": time.process_time() - cpu}
    start = time.perf_counter()
    rest_positions = tri.vertices[node_vertices]
    used = tri.user_to_vertex >= 0
    point_owner = np.where(used, owner[np.maximum(tri.user_to_vertex, 0)], -1)
    if options.blending == "graph":
        skin = compute_graph_skin(
            tri.points, point_owner, rest_positions, edges, k=options.k, mode=options.weights
        )
    else:
        skin = compute_skin(tri.points, rest_positions, k=options.k, mode=options.weights)
    seconds["skin_s"] = time.perf_counter() - start
    return DeformationGraph(
        options=options,
        node_vertices=node_vertices,
        node_vertex_ids=tri.vertex_to_user[node_vertices],
        rest_positions=rest_positions,
        edges=edges,
        point_owner=point_owner,
        skin=skin,
        stopped_early=stopped_early,
        seconds=seconds,
    )


def edges_polydata(points: np.ndarray, edges: np.ndarray) -> pv.PolyData:
    """Points (m, 3) and one line cell per index pair of ``edges`` (e, 2)."""
    polydata = pv.PolyData(np.asarray(points, dtype=np.float64))
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges):
        polydata.lines = np.column_stack([np.full(len(edges), 2), edges]).ravel()
    return polydata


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
    graph = edges_polydata(node_positions, edges)
    graph.point_data["vertex_id"] = np.asarray(vertex_ids, dtype=np.int64)
    return graph
