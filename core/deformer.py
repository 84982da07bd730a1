"""The ``Deformer`` facade: one mesh, its key points, skin and solver; constraints in, meshes out.

Data flow (everything before ``solve`` is computed once per mesh and node count)::

    PolyData ─prepare_mesh─▶ TriMesh ─simplify─▶ KeyPoints ─compute_skin─▶ Skin
             ─GraphSolver.solve(constraints, warm start)─▶ (R_i, T_i) ─blend─▶ deformed PolyData

Constraints name key points by the user's vertex ids (the point order of the input mesh). A
user point welded onto a key point (an STL corner, an OBJ seam copy) names that key point too.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np
import pyvista as pv

from core.collapse import KeyPoints, simplify
from core.connectivity import compute_graph_skin
from core.errors import ConstraintError, MeshValidationError
from core.intake import TriMesh, prepare_mesh
from core.sampling import farthest_point_nodes, geodesic_owners, sumner_graph_edges
from core.skin import WEIGHT_MODES, Skin, blend_normals, blend_points, compute_skin
from core.solver import GraphSolver, SolveStats, identity_transforms

SAMPLING_MODES = ("collapse", "farthest")
# α of ``core.collapse.simplify``: breaks the exact cost ties of flat regions by edge length.
DEFAULT_LENGTH_WEIGHT = 1e-3
BLENDING_MODES = ("euclidean", "graph")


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
    """Embedded deformation of a triangle mesh on edge-collapse key points.

    Parameters
    ----------
    mesh : pyvista.PolyData
        The user's surface; never modified.
    nodes : int
        Number of key points (graph nodes), default 200.
    k : int
        Nearest nodes blended per vertex, default 4.
    weights : {"sumner", "uniform"}
        Sumner's (1 − d/d_max)² weights (default) or the paper's equal 1/K.
    w_reg, w_rot : float
        Energy weights (Sumner's 10 and 1).
    epsilon : float
        Gauss–Newton tolerance (the paper's ε).
    max_iterations : int
        Gauss–Newton iterations per ``solve`` at most.
    sampling : {"collapse", "farthest"}
        Nodes from the paper's edge collapse (default) or Sumner's even sampling
        (farthest-point nodes, graph edges from shared neighbourhoods); see ``core.sampling``.
    length_weight : float
        α in the collapse cost ‖v − u‖ (λ_u + α); 0 is the paper's Eq. 2 exactly. The default
        1e-3 only matters where the paper's costs tie (flat regions, where λ_u = 0): there the
        shorter edge goes first, so key points spread instead of heaping by vertex id.
    blending : {"euclidean", "graph"}
        K nearest nodes in space (the paper) or among the graph neighbourhood of each vertex's
        owner node, so parts close in space but not along the surface do not drag each other
        (``core.connectivity``).
    progress : callable, optional
        ``progress(fraction)`` during simplification; returning True cancels.
    """

    def __init__(
        self,
        mesh: pv.PolyData,
        nodes: int = 200,
        k: int = 4,
        weights: str = "sumner",
        *,
        w_reg: float = 10.0,
        w_rot: float = 1.0,
        epsilon: float = 1e-6,
        max_iterations: int = 50,
        sampling: str = "collapse",
        blending: str = "euclidean",
        length_weight: float = DEFAULT_LENGTH_WEIGHT,
        progress: Callable[[float], bool | None] | None = None,
    ) -> None:
        if weights not in WEIGHT_MODES:
            raise ValueError(f"weights must be one of {WEIGHT_MODES}, not {weights!r}")
        if sampling not in SAMPLING_MODES:
            raise ValueError(f"sampling must be one of {SAMPLING_MODES}, not {sampling!r}")
        if blending not in BLENDING_MODES:
            raise ValueError(f"blending must be one of {BLENDING_MODES}, not {blending!r}")
        if int(nodes) < 4:
            raise ValueError("nodes must be at least 4")
        if int(k) < 1:
            raise ValueError("k must be at least 1")
        self.mesh = mesh
        self.tri: TriMesh = prepare_mesh(mesh)
        n_vertices = len(self.tri.vertices)
        if n_vertices < nodes:
            raise MeshValidationError(
                f"the mesh has {n_vertices} usable vertices, fewer than the {nodes} key points "
                "requested; ask for fewer nodes."
            )
        self.n_nodes_requested = int(nodes)
        self.k = int(k)
        self.weights = weights
        self.epsilon = float(epsilon)
        self.max_iterations = int(max_iterations)
        self.sampling = sampling
        self.length_weight = float(length_weight)
        self.blending = blending
        self.keypoints: KeyPoints | None = None
        if sampling == "collapse":
            self.keypoints = simplify(
                self.tri.vertices, self.tri.faces, nodes, progress, length_weight
            )
            node_vertices = self.keypoints.node_vertices
            self.graph_edges: np.ndarray = self.keypoints.graph_edges
            owner = self.keypoints.owner
        else:
            node_vertices = farthest_point_nodes(self.tri.vertices, nodes)
            self.graph_edges = sumner_graph_edges(
                self.tri.vertices, self.tri.vertices[node_vertices], self.k
            )
            owner = geodesic_owners(self.tri.vertices, self.tri.faces, node_vertices)
        self.node_vertices = node_vertices  # clean-mesh vertex ids of the nodes
        self.rest_positions = self.tri.vertices[node_vertices]
        self.node_vertex_ids: np.ndarray = self.tri.vertex_to_user[node_vertices]
        # Owner node of every user point (-1 for points no face uses).
        self.point_owner = np.where(
            self.tri.user_to_vertex >= 0, owner[np.maximum(self.tri.user_to_vertex, 0)], -1
        )
        if blending == "graph":
            self.skin: Skin = compute_graph_skin(
                self.tri.points, self.point_owner, self.rest_positions, self.graph_edges,
                self.k, weights,
            )  # fmt: skip
        else:
            self.skin = compute_skin(self.tri.points, self.rest_positions, self.k, weights)
        self.solver = GraphSolver(
            self.rest_positions, self.graph_edges, scale=self.tri.bbox_diagonal,
            w_reg=w_reg, w_rot=w_rot,
        )  # fmt: skip
        # Node index of every user point that is (welded onto) a key point, else -1.
        vertex_node = np.full(n_vertices, -1, dtype=np.int64)
        vertex_node[node_vertices] = np.arange(len(self.rest_positions))
        self._user_node = np.where(
            self.tri.user_to_vertex >= 0, vertex_node[np.maximum(self.tri.user_to_vertex, 0)], -1
        )
        self._fixed: dict[int, int] = {}  # node index -> the user vertex id it was named by
        self._moved: dict[int, tuple[int, np.ndarray]] = {}
        self._x = identity_transforms(len(self.rest_positions))
        self._solved = True
        self.stats = DeformStats(0, 0.0, "not-solved", 0, 0.0, 0.0)

    # -- look-ups -------------------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        return len(self.rest_positions)

    def node_of(self, vertex_id: int) -> int:
        """Node index of a user vertex id that is a key point (ConstraintError otherwise)."""
        try:
            vid = int(vertex_id)
        except (TypeError, ValueError):
            raise ConstraintError(f"vertex id {vertex_id!r} is not an integer.") from None
        if not 0 <= vid < len(self._user_node):
            raise ConstraintError(
                f"vertex {vid} does not exist (the mesh has {len(self._user_node)} points)."
            )
        node = int(self._user_node[vid])
        if node < 0:
            raise ConstraintError(f"vertex {vid} is not a key point; pick one of the graph nodes.")
        return node

    @property
    def fixed_vertex_ids(self) -> list[int]:
        """User vertex ids of the fixed key points, in node order."""
        return [self._fixed[i] for i in sorted(self._fixed)]

    @property
    def moved_targets(self) -> dict[int, np.ndarray]:
        """{user vertex id: target (3,)} of the moved key points, in node order."""
        return {self._moved[i][0]: self._moved[i][1].copy() for i in sorted(self._moved)}

    def node_state(self) -> np.ndarray:
        """(m,) int8: 0 free, 1 fixed, 2 moved."""
        state = np.zeros(self.n_nodes, dtype=np.int8)
        state[list(self._fixed)] = 1
        state[list(self._moved)] = 2
        return state

    # -- constraints ----------------------------------------------------------------------------

    def fix(self, vertex_ids: int | Iterable[int]) -> None:
        """Hold key points where they are (T = 0); a moved one stops moving."""
        ids = [vertex_ids] if np.isscalar(vertex_ids) else list(vertex_ids)
        nodes = [self.node_of(v) for v in ids]
        for node, vid in zip(nodes, ids, strict=True):
            self._moved.pop(node, None)
            self._fixed[node] = int(vid)
        self._solved = False

    def move(self, targets: Mapping[int, Iterable[float]]) -> None:
        """Send key points to world positions: {user vertex id: (x, y, z)}."""
        checked = []
        for vid, target in targets.items():
            node = self.node_of(vid)
            point = np.asarray(target, dtype=np.float64).reshape(-1)
            if point.shape != (3,) or not np.isfinite(point).all():
                raise ConstraintError(f"the target of vertex {vid} must be three finite numbers.")
            checked.append((node, int(vid), point))
        for node, vid, point in checked:
            self._fixed.pop(node, None)
            self._moved[node] = (vid, point)
        self._solved = False

    def release(self, vertex_id: int) -> None:
        """Free a key point (neither fixed nor moved)."""
        node = self.node_of(vertex_id)
        self._fixed.pop(node, None)
        self._moved.pop(node, None)
        self._solved = False

    def clear(self) -> None:
        """Free every key point; the next ``deform`` gives the input back."""
        self._fixed.clear()
        self._moved.clear()
        self._x = identity_transforms(self.n_nodes)
        self._solved = False

    # -- solving --------------------------------------------------------------------------------

    def solve(self, max_iterations: int | None = None, *, cold: bool = False) -> DeformStats:
        """Gauss–Newton under the current constraints.

        Starts from the previous solution (warm start, for interaction) or, with ``cold``, from
        the identity, so that the result depends on the constraints alone.
        """
        if cold:
            self._x = identity_transforms(self.n_nodes)
        fixed = np.array(sorted(self._fixed), dtype=np.int64)
        moved = np.array(sorted(self._moved), dtype=np.int64)
        targets = np.array([self._moved[i][1] for i in moved]).reshape(-1, 3)
        x0, eliminated = self.solver.apply_constraints(self._x, fixed, moved, targets)
        self._x, solve_stats = self.solver.solve(
            x0, eliminated, epsilon=self.epsilon,
            max_iterations=self.max_iterations if max_iterations is None else max_iterations,
        )  # fmt: skip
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

        Solves from the identity (``solve(cold=True)``), so the result is a function of the mesh,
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
