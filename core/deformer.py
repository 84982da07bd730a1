"""The ``Deformer`` facade: one mesh, its key points, skin and solver; constraints in, meshes out.

Data flow (everything before ``solve`` is computed once per mesh and node count)::

    PolyData ─prepare_mesh─▶ TriMesh ─build_graph(GraphOptions)─▶ DeformationGraph (nodes, skin)
             ─GraphSolver.solve(constraints, warm start)─▶ (R_i, T_i) ─blend─▶ deformed PolyData

Constraints name key points by the user's vertex ids (the point order of the input mesh). A
user point welded onto a key point (an STL corner, an OBJ seam copy) names that key point too.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pyvista as pv
from edgedeform.core.errors import ConstraintError, SettingError
from edgedeform.core.graph import DeformationGraph, build_graph
from edgedeform.core.intake import MeshLike, TriMesh, as_polydata, prepare_mesh
from edgedeform.core.options import GraphOptions, SolverOptions, resolve_options
from edgedeform.core.skin import Skin, blend_normals, blend_points
from edgedeform.core.solver import GraphSolver, SolveStats, identity_transforms


@dataclass(frozen=True)
class DeformStats:
    """Statistics of the last ``solve`` + blend."""

    iterations: int
    energy: float
    stop_reason: str
    damped_steps: int
    solve_ms: float
    blend_ms: float

    @classmethod
    def from_solve(cls, solve: SolveStats, blend_ms: float = 0.0) -> DeformStats:
        return cls(
            iterations=solve.iterations,
            energy=solve.energy,
            stop_reason=solve.stop_reason,
            damped_steps=solve.damped_steps,
            solve_ms=solve.solve_ms,
            blend_ms=blend_ms,
        )


class Deformer:
    """Embedded deformation of a triangle mesh on a deformation graph.

    Parameters
    ----------
    mesh : pyvista.PolyData, (vertices, faces), path or pyvista.UnstructuredGrid
        The user's surface (``core.intake.as_polydata``); never modified. ``Deformer(V, F)``
        with two arrays is ``Deformer((V, F))`` (and ``Deformer(V, F, graph)`` takes the graph
        options third).
    graph : GraphOptions, optional
        How the graph is built (nodes, K, weights, sampling, blending, length_weight);
        ``core.options`` defines every default and range.
    solver : SolverOptions, optional
        Energy weights and stopping rule (w_reg, w_rot, w_con, epsilon, max_iterations).
    progress : callable, optional
        ``progress(fraction)`` during simplification; returning True cancels.
    **settings
        Any setting of either object by name, overriding it: ``Deformer(mesh, nodes=100)``.

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> from edgedeform import Deformer
    >>> sphere = pv.Icosphere(nsub=3)
    >>> d = Deformer(sphere.points, sphere.regular_faces, nodes=60)
    >>> d.n_nodes, len(d.node_vertex_ids)
    (60, 60)
    >>> d.fix(d.node_vertex_ids[:5])                      # key points: held exactly
    >>> d.move({7: sphere.points[7] * 1.2})               # any other vertex: a soft handle
    >>> out = d.deform()
    >>> bool(np.linalg.norm(out.points[7] - sphere.points[7] * 1.2) < 1e-3 * sphere.length)
    True
    >>> d.stats.stop_reason
    'converged'
    """

    def __init__(
        self,
        mesh: MeshLike,
        graph: GraphOptions | None = None,
        solver: SolverOptions | None = None,
        *,
        progress: Callable[[float], bool | None] | None = None,
        **settings: Any,
    ) -> None:
        if graph is not None and not isinstance(graph, GraphOptions):
            if not isinstance(mesh, (np.ndarray, list, tuple)):
                raise SettingError(
                    f"graph must be a GraphOptions, not {type(graph).__name__} (settings by "
                    "name go as keywords: Deformer(mesh, nodes=100))."
                )
            # Deformer(V, F) or Deformer(V, F, GraphOptions(...)): the options move up one.
            mesh, graph = (mesh, graph), None
            if isinstance(solver, GraphOptions):
                graph, solver = solver, None
        if solver is not None and not isinstance(solver, SolverOptions):
            raise SettingError(f"solver must be a SolverOptions, not {type(solver).__name__}.")
        graph_options, solver_options = resolve_options(graph, solver, **settings)
        mesh = as_polydata(mesh)
        tri = prepare_mesh(mesh)
        self._setup(mesh, tri, build_graph(tri, graph_options, progress), solver_options)

    @classmethod
    def from_graph(
        cls, mesh: pv.PolyData, tri: TriMesh, graph: DeformationGraph, solver: SolverOptions
    ) -> Deformer:
        """A Deformer on a graph built before (``core.graph.build_graph`` of ``tri``).

        The graph, mesh and clean mesh are only read, so one built graph may serve many
        Deformers (the batch workers' cache); the result equals ``Deformer(mesh, graph.options,
        solver)`` bit for bit.
        """
        deformer = cls.__new__(cls)
        deformer._setup(mesh, tri, graph, solver)
        return deformer

    def _setup(
        self, mesh: pv.PolyData, tri: TriMesh, graph: DeformationGraph, solver: SolverOptions
    ) -> None:
        self.mesh = mesh
        self.tri = tri
        self.graph = graph
        self.graph_options = graph.options
        self.solver_options = solver
        self.solver = GraphSolver(
            self.rest_positions, self.graph_edges, self.tri.bbox_diagonal, self.solver_options,
        )  # fmt: skip
        # Node index of every user point that is (welded onto) a key point, else -1.
        vertex_node = np.full(len(self.tri.vertices), -1, dtype=np.int64)
        vertex_node[self.graph.node_vertices] = np.arange(self.n_nodes)
        self._user_node = np.where(
            self.tri.user_to_vertex >= 0, vertex_node[np.maximum(self.tri.user_to_vertex, 0)], -1
        )
        self._fixed: dict[int, int] = {}  # node index -> the user vertex id it was named by
        self._moved: dict[int, tuple[int, np.ndarray]] = {}
        self._soft: dict[int, tuple[np.ndarray, bool]] = {}  # vid -> (target, held at rest)
        self._soft_key: tuple[int, ...] = ()
        self._x = identity_transforms(self.n_nodes)
        self._solved = True
        self.stats = DeformStats(0, 0.0, "not-solved", 0, 0.0, 0.0)

    # -- the graph ------------------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        return self.graph.n_nodes

    @property
    def rest_positions(self) -> np.ndarray:
        """(m, 3) node positions P_i."""
        return self.graph.rest_positions

    @property
    def graph_edges(self) -> np.ndarray:
        """(e, 2) graph edges as node index pairs."""
        return self.graph.edges

    @property
    def node_vertex_ids(self) -> np.ndarray:
        """(m,) the nodes as the user's vertex ids."""
        return self.graph.node_vertex_ids

    @property
    def node_vertices(self) -> np.ndarray:
        """(m,) the nodes as clean-mesh vertex ids."""
        return self.graph.node_vertices

    @property
    def point_owner(self) -> np.ndarray:
        """(n_user,) owner node of every user point, -1 for points no face uses."""
        return self.graph.point_owner

    @property
    def skin(self) -> Skin:
        return self.graph.skin

    # -- look-ups -------------------------------------------------------------------------------

    def _vertex(self, vertex_id: int) -> int:
        # numpy integers are ids; booleans and 3.7 are not (no silent cast to vertex 3).
        if isinstance(vertex_id, (bool, np.bool_)) or not isinstance(
            vertex_id, (int, np.integer)
        ):
            raise ConstraintError(f"vertex id {vertex_id!r} is not an integer.")
        vid = int(vertex_id)
        if not 0 <= vid < len(self._user_node):
            raise ConstraintError(
                f"vertex {vid} does not exist (the mesh has {len(self._user_node)} points)."
            )
        return vid

    def node_of(self, vertex_id: int) -> int:
        """Node index of a user vertex id that is a key point (ConstraintError otherwise)."""
        vid = self._vertex(vertex_id)
        node = int(self._user_node[vid])
        if node < 0:
            raise ConstraintError(
                f"vertex {vid} is not a key point; pick one of the graph nodes, or hold it as a "
                "soft handle (any vertex may be one: soft_fixed / soft_moved in a session)."
            )
        return node

    def is_key_point(self, vertex_id: int) -> bool:
        """True when the user vertex is (welded onto) a key point."""
        return int(self._user_node[self._vertex(vertex_id)]) >= 0

    def _target(self, vid: int, target: Iterable[float]) -> np.ndarray:
        point = np.asarray(target, dtype=np.float64).reshape(-1)
        if point.shape != (3,) or not np.isfinite(point).all():
            raise ConstraintError(f"the target of vertex {vid} must be three finite numbers.")
        return point

    @property
    def fixed_vertex_ids(self) -> list[int]:
        """User vertex ids of the fixed key points, in node order."""
        return [self._fixed[i] for i in sorted(self._fixed)]

    @property
    def moved_targets(self) -> dict[int, np.ndarray]:
        """{user vertex id: target (3,)} of the moved key points, in node order."""
        return {self._moved[i][0]: self._moved[i][1].copy() for i in sorted(self._moved)}

    @property
    def soft_fixed_vertex_ids(self) -> list[int]:
        """User vertex ids held softly at rest (handles that are not key points), ascending."""
        return sorted(v for v, (_, fixed) in self._soft.items() if fixed)

    @property
    def soft_moved_targets(self) -> dict[int, np.ndarray]:
        """{user vertex id: target} of the soft handles that were moved, ascending ids."""
        return {v: t.copy() for v, (t, fixed) in sorted(self._soft.items()) if not fixed}

    def node_state(self) -> np.ndarray:
        """(m,) int8: 0 free, 1 fixed, 2 moved."""
        state = np.zeros(self.n_nodes, dtype=np.int8)
        state[list(self._fixed)] = 1
        state[list(self._moved)] = 2
        return state

    # -- constraints ----------------------------------------------------------------------------

    def _is_soft(self, vid: int, soft: bool | None) -> bool:
        if soft is None:
            return not self.is_key_point(vid)
        if not soft:
            self.node_of(vid)  # raises for a vertex that is not a key point
        return bool(soft)

    def fix(self, vertex_ids: int | Iterable[int], *, soft: bool | None = None) -> None:
        """Hold vertices where they are; a moved one stops moving.

        A key point is held exactly (T = 0); any other vertex softly (E_con, ``core.handles``).
        ``soft=False`` insists on key points (ConstraintError otherwise), ``soft=True`` holds
        even key points softly.
        """
        many = isinstance(vertex_ids, Iterable) and not isinstance(vertex_ids, (str, bytes))
        ids = list(vertex_ids) if many else [vertex_ids]
        plan = [(self._vertex(v), self._is_soft(self._vertex(v), soft)) for v in ids]
        for vid, is_soft in plan:
            self._drop(vid)
            if is_soft:
                self._soft[vid] = (self.tri.points[vid].copy(), True)
            else:
                self._fixed[self.node_of(vid)] = vid
        self._solved = False

    def move(self, targets: Mapping[int, Iterable[float]], *, soft: bool | None = None) -> None:
        """Send vertices to world positions {user vertex id: (x, y, z)} (see ``fix``)."""
        plan = []
        for vertex_id, target in targets.items():
            vid = self._vertex(vertex_id)
            plan.append((vid, self._target(vid, target), self._is_soft(vid, soft)))
        for vid, point, is_soft in plan:
            self._drop(vid)
            if is_soft:
                self._soft[vid] = (point, False)
            else:
                self._moved[self.node_of(vid)] = (vid, point)
        self._solved = False

    def _drop(self, vid: int) -> None:
        self._soft.pop(vid, None)
        node = int(self._user_node[vid])
        if node >= 0:
            self._fixed.pop(node, None)
            self._moved.pop(node, None)

    def release(self, vertex_id: int) -> None:
        """Free a vertex (neither fixed nor moved)."""
        self._drop(self._vertex(vertex_id))
        self._solved = False

    def clear(self) -> None:
        """Free every vertex; the next ``deform`` gives the input back."""
        self._fixed.clear()
        self._moved.clear()
        self._soft.clear()
        self._x = identity_transforms(self.n_nodes)
        self._solved = False

    # -- solving --------------------------------------------------------------------------------

    def _update_soft_handles(self) -> None:
        ids = np.array(sorted(self._soft), dtype=np.int64)
        if tuple(ids) != self._soft_key:
            self._soft_key = tuple(ids)
            self.solver.set_soft_handles(
                self.tri.points[ids], self.skin.node_ids[ids], self.skin.weights[ids]
            )
        if len(ids):
            self.solver.set_handle_targets(np.array([self._soft[v][0] for v in ids]))

    def solve(self, max_iterations: int | None = None, *, cold: bool = False) -> DeformStats:
        """Gauss–Newton under the current constraints.

        Starts from the previous solution (warm start, for interaction) or, with ``cold``, from
        a start that depends on the constraints alone (``GraphSolver.initial_guess``: the
        linear part of the problem snapped to rotations, or the identity if that is better).
        """
        self._update_soft_handles()
        if cold:
            self._x = identity_transforms(self.n_nodes)
        fixed = np.array(sorted(self._fixed), dtype=np.int64)
        moved = np.array(sorted(self._moved), dtype=np.int64)
        targets = np.array([self._moved[i][1] for i in moved]).reshape(-1, 3)
        x0, eliminated = self.solver.apply_constraints(self._x, fixed, moved, targets)
        if cold and not eliminated.all():
            x0 = self.solver.initial_guess(x0, eliminated)
        self._x, solve_stats = self.solver.solve(x0, eliminated, max_iterations)
        self._solved = True
        self.stats = DeformStats.from_solve(solve_stats)
        return self.stats

    def transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """(R (m, 3, 3), T (m, 3)) of the last solve, world units."""
        return self.solver.world_transforms(self._x)

    def node_positions(self) -> np.ndarray:
        """(m, 3) deformed node positions P_i + T_i after the last solve."""
        return self.rest_positions + self.transforms()[1]

    def deformed_points(self) -> np.ndarray:
        """(n_user, 3) deformed user points, solving first if constraints changed."""
        if not self._solved:
            self.solve()
        start = time.perf_counter()
        rotations, translations = self.transforms()
        points = blend_points(
            self.tri.points, self.skin, self.rest_positions, rotations, translations
        )
        blend_ms = (time.perf_counter() - start) * 1e3
        self.stats = replace(self.stats, blend_ms=blend_ms)
        return points

    def deform(self) -> pv.PolyData:
        """A new PolyData: the input's faces, point order and point data; deformed points.

        Solves cold (``solve(cold=True)``: from the linear initial guess, not the last drag's
        solution), so the result is a function of the mesh,
        the settings and the constraints alone — the same in the GUI, the CLI and every run.
        A point-data array named ``Normals`` (3 components) is mapped as well.
        """
        self.solve(cold=True)
        points = self.deformed_points()
        out = self.mesh.copy(deep=True)
        out.points = points.astype(np.asarray(self.mesh.points).dtype, copy=False)
        normals = out.point_data.get("Normals")
        if normals is not None and np.asarray(normals).shape == (len(points), 3):
            rotations, _ = self.transforms()
            out.point_data["Normals"] = blend_normals(np.asarray(normals), self.skin, rotations)
        return out
