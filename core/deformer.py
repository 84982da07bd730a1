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
from edgedeform.core.errors import ConstraintError, NotAKeyPointError, SettingError
from edgedeform.core.graph import DeformationGraph, build_graph
from edgedeform.core.handles import surface_skin
from edgedeform.core.intake import MeshLike, TriMesh, as_polydata, prepare_mesh
from edgedeform.core.options import GraphOptions, SolverOptions, resolve_options
from edgedeform.core.skin import Skin, blend_normals, blend_points
from edgedeform.core.solver import GraphSolver, SolveStats, identity_transforms
from edgedeform.core.surface import closest_surface_points

MAX_LANDMARK_DISTANCE = 0.02  # of the bounding-box diagonal: a landmark farther off is refused


@dataclass(frozen=True)
class SurfaceHandle:
    """A point of the surface held or moved (a landmark), bound to its closest surface point.

    ``at`` (3,) is the point as given and ``distance`` its distance to the surface;
    ``corners`` (3,) the user vertex ids of the closest point's triangle, ``bary`` (3,) its
    barycentric coordinates there and ``rest`` (3,) = Σ_t β_t v_t the point itself; ``target``
    (3,) where it goes (``rest`` for a held point); ``node`` the key point it lies exactly on
    (held exactly then) or -1 (held softly: E_con on the blend of its corners).
    """

    at: np.ndarray
    corners: np.ndarray
    bary: np.ndarray
    rest: np.ndarray
    target: np.ndarray
    node: int
    distance: float

# A handle's target may lie at most this many bounding-box diagonals from its rest position.
# Measured (docs/ROBUSTNESS.md): up to 1e6 the solve gives the same shape as at 1e2 (handle
# residual 0.138 of the drag on a sphere); at 1e8 it stops after 0 iterations ("stationary",
# residual 0.218), at 1e20 nothing moves and past ~1e150 the energy overflows.
MAX_TARGET_DIAGONALS = 1e6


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
        self._diagonal = float(tri.bbox_diagonal)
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
        # Surface points (landmarks), by label: where each is bound, its target, and the node it
        # is when it falls exactly on a key point (held exactly then), else -1.
        self._points: dict[str, SurfaceHandle] = {}
        self._soft_key: tuple = ((), ())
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
            raise NotAKeyPointError(
                f"vertex {vid} is not a key point; pick one of the graph nodes, or hold it as a "
                "soft handle (any vertex may be one: soft_fixed / soft_moved in a session).", vid
            )
        return node

    def is_key_point(self, vertex_id: int) -> bool:
        """True when the user vertex is (welded onto) a key point."""
        return int(self._user_node[self._vertex(vertex_id)]) >= 0

    def _target(self, vid: int, target: Iterable[float]) -> np.ndarray:
        point = np.asarray(target, dtype=np.float64).reshape(-1)
        if point.shape != (3,) or not np.isfinite(point).all():
            raise ConstraintError(f"the target of vertex {vid} must be three finite numbers.")
        with np.errstate(over="ignore", invalid="ignore"):
            reach = float(np.linalg.norm(point - np.asarray(self.tri.points[vid], np.float64)))
        diagonal = self._diagonal if self._diagonal > 0 else 1.0
        if not reach <= MAX_TARGET_DIAGONALS * diagonal:
            raise ConstraintError(
                f"the target of vertex {vid} is {reach / diagonal:.3g} times the mesh's size "
                f"away from it (at most {MAX_TARGET_DIAGONALS:g}): the solve cannot represent "
                "it; pick a target nearer the mesh."
            )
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

    # -- surface points (landmarks) ------------------------------------------------------------

    @property
    def points(self) -> dict[str, SurfaceHandle]:
        """{label: SurfaceHandle} of the held and moved surface points, in the order given."""
        return dict(self._points)

    def bind_points(self, labels: Iterable[str], at: np.ndarray) -> list[SurfaceHandle]:
        """Bind points (n, 3) to their closest surface points, held where they are.

        A point farther from the surface than ``MAX_LANDMARK_DISTANCE`` × the bounding-box
        diagonal is refused (ConstraintError naming its label and distance).
        """
        labels = [str(label) for label in labels]
        at = np.asarray(at, dtype=np.float64).reshape(-1, 3)
        if len(labels) != len(at):
            raise ConstraintError("give one label per point.")
        if not np.isfinite(at).all():
            raise ConstraintError("a point must be three finite numbers.")
        if not len(at):
            return []
        found = closest_surface_points(self.tri.vertices, self.tri.faces, at)
        limit = MAX_LANDMARK_DISTANCE * self.tri.bbox_diagonal
        handles = []
        for i, label in enumerate(labels):
            if not found.distance[i] <= limit:
                raise ConstraintError(
                    f"the landmark {label!r} is {found.distance[i]:.4g} from the surface, more "
                    f"than {MAX_LANDMARK_DISTANCE:.0%} of the mesh's diagonal ({limit:.4g})."
                )
            corners = self.tri.vertex_to_user[found.corners[i]]
            bary = found.bary[i].copy()
            rest = bary @ self.tri.points[corners]
            node = -1
            exact = np.flatnonzero(bary == 1.0)
            if len(exact):
                node = int(self._user_node[corners[exact[0]]])
            handles.append(SurfaceHandle(at[i].copy(), corners, bary, rest, rest.copy(), node,
                                         float(found.distance[i])))  # fmt: skip
        return handles

    def move_points(self, labels: Iterable[str], at: np.ndarray, to=None) -> None:
        """Hold surface points where they are (``to`` None) or send them to ``to`` (n, 3; a row
        None holds that point).

        Each point (n, 3) binds to the closest point of the surface (``bind_points``): a
        triangle and barycentric coordinates β, whose deformed position is Σ_t β_t ṽ_t, the same
        combination of the deformed corners. A point exactly on a key point is held exactly;
        any other softly (E_con, ``core.handles.surface_skin``). A label given before is
        replaced.
        """
        labels = [str(label) for label in labels]
        if len(set(labels)) != len(labels):
            raise ConstraintError("each landmark label may be given once.")
        handles = self.bind_points(labels, at)
        if to is not None:
            if len(to) != len(handles):
                raise ConstraintError("give each landmark a target (or None to hold it).")
            moved = []
            for handle, target in zip(handles, to, strict=True):
                if target is not None:
                    target = np.asarray(target, dtype=np.float64).reshape(-1)
                    if target.shape != (3,) or not np.isfinite(target).all():
                        raise ConstraintError("a landmark's target must be three finite numbers.")
                    handle = replace(handle, target=target.copy())
                moved.append(handle)
            handles = moved
        for label, handle in zip(labels, handles, strict=True):
            self._points[label] = handle
        self._solved = False

    def release_point(self, label: str) -> None:
        """Free a surface point (no error if it is not held)."""
        self._points.pop(str(label), None)
        self._solved = False

    def point_positions(self, points: np.ndarray | None = None) -> np.ndarray:
        """(s, 3) the surface points' positions Σ_t β_t p_t on ``points`` (the deformed user
        points; default: ``deformed_points()``), in the order of ``self.points``."""
        if points is None:
            points = self.deformed_points()
        points = np.asarray(points, dtype=np.float64)
        if not self._points:
            return np.zeros((0, 3))
        corners = np.array([h.corners for h in self._points.values()])
        bary = np.array([h.bary for h in self._points.values()])
        return np.einsum("sk,ska->sa", bary, points[corners])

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
        self._points.clear()
        self._x = identity_transforms(self.n_nodes)
        self._solved = False

    # -- solving --------------------------------------------------------------------------------

    def _update_soft_handles(self) -> None:
        ids = np.array(sorted(self._soft), dtype=np.int64)
        soft_points = [h for h in self._points.values() if h.node < 0]
        key = (tuple(ids), tuple((tuple(h.corners), tuple(h.bary)) for h in soft_points))
        if key != self._soft_key:
            self._soft_key = key
            surface = None
            if soft_points:
                surface = surface_skin(
                    np.array([h.corners for h in soft_points]),
                    np.array([h.bary for h in soft_points]),
                    self.tri.points, self.skin.node_ids, self.skin.weights,
                )  # fmt: skip
            self.solver.set_soft_handles(
                self.tri.points[ids], self.skin.node_ids[ids], self.skin.weights[ids],
                surface=surface,
            )  # fmt: skip
        targets = [self._soft[v][0] for v in ids] + [h.target for h in soft_points]
        if targets:
            self.solver.set_handle_targets(np.array(targets))

    def solve(self, max_iterations: int | None = None, *, cold: bool = False) -> DeformStats:
        """Gauss–Newton under the current constraints.

        Starts from the previous solution (warm start, for interaction) or, with ``cold``, from
        a start that depends on the constraints alone (``GraphSolver.initial_guess``: the
        linear part of the problem snapped to rotations, or the identity if that is better),
        refactorising until a step is small (``GraphSolver.solve``'s ``kept_factor``).
        """
        self._update_soft_handles()
        if cold:
            self._x = identity_transforms(self.n_nodes)
        moved_targets = {i: target for i, (_, target) in self._moved.items()}
        for handle in self._points.values():  # landmarks exactly on a key point
            if handle.node >= 0:
                moved_targets[handle.node] = handle.target
        fixed = np.array(sorted(set(self._fixed) - set(moved_targets)), dtype=np.int64)
        moved = np.array(sorted(moved_targets), dtype=np.int64)
        targets = np.array([moved_targets[i] for i in moved]).reshape(-1, 3)
        x0, eliminated = self.solver.apply_constraints(self._x, fixed, moved, targets)
        if cold and not eliminated.all():
            x0 = self.solver.initial_guess(x0, eliminated)
        self._x, solve_stats = self.solver.solve(
            x0, eliminated, max_iterations, kept_factor=not cold
        )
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
