"""``GraphSolver``: one deformation graph's Gauss–Newton state, in world units at its boundary.

Everything inside the solver is expressed in units of a length scale (the mesh's bounding-box
diagonal), so the weights and tolerances mean the same for a femur in millimetres and a horse in
metres. The conversion happens here and only here: rest positions (constructor), hard targets
(``apply_constraints``), soft handles and their targets (``set_soft_handles``,
``set_handle_targets``) come in world units; ``world_transforms`` gives world units back. The
unknown vector x itself is in solver units (T_i divided by the scale).

Constraints: a fixed node has T_i = 0, a moved node P_i + T_i = target; R_i stays free for both.
The nodes of a graph component that holds no constraint (and no soft handle) keep R = I, T = 0.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from edgedeform.core.errors import MeshValidationError
from edgedeform.core.handles import SoftHandles, soft_handles, stack_handles
from edgedeform.core.meshops import graph_components
from edgedeform.core.options import SolverOptions
from edgedeform.core.solver import energy as terms
from edgedeform.core.solver.energy import identity_transforms, split_transforms
from edgedeform.core.solver.gauss_newton import SolveStats, gauss_newton
from edgedeform.core.solver.initial_guess import (
    coordinate_system,
    linear_start,
    rotation_smoothing,
)
from edgedeform.core.solver.pattern import Factorisation, JtJPattern, UpperFactor
from edgedeform.core.solver.pcg import symmetric_product

# Handle sets whose pattern, factorisation (CHOLMOD's symbolic analysis) and linear-start
# system are kept: switching back to one of them (undo, alternating handle sets, a batch cycling
# them) skips the Gram merge, cvxopt's triplet build and both analyses (issue 20).
_HANDLE_SETS_KEPT = 4


@dataclass
class _HandleSet:
    """What a soft-handle set costs to set up, kept per set (``GraphSolver._handle_sets``)."""

    pattern: JtJPattern
    factorisation: Factorisation
    system: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # ``coordinate_system``
    system_key: tuple[float, float] | None = None  # the smoothing ``system`` was made with
    # ``system``'s factorisations by free mask (``linear_start``), emptied with a new system
    system_factors: dict[bytes, UpperFactor] = field(default_factory=dict)


def _handle_key(jacobian: sp.csr_matrix, weight: float) -> bytes:
    """The bytes that fix a handle set's pattern and systems: E_con's Jacobian (shape,
    structure, values) and its Gram weight; equal keys give the same arrays bit for bit."""
    jacobian = sp.csr_matrix(jacobian)
    shape = np.array(jacobian.shape, dtype=np.int64)
    return b"".join([shape.tobytes(), np.float64(weight).tobytes(),
                     np.asarray(jacobian.indptr, np.int64).tobytes(),
                     np.asarray(jacobian.indices, np.int64).tobytes(),
                     np.asarray(jacobian.data, np.float64).tobytes()])  # fmt: skip


class GraphSolver:
    """Precomputed Gauss–Newton state for one deformation graph.

    Parameters
    ----------
    rest_positions : (m, 3) float
        Node positions P_i, world units.
    edges : (e, 2) int
        Undirected graph edges (node index pairs); both directions enter E_reg.
    scale : float
        Length unit of the problem (world lengths are divided by it at this class's boundary).
    options : core.options.SolverOptions, optional
        Weights w_reg, w_rot, w_con, tolerance ε and iteration limit (default: the defaults).
    """

    def __init__(
        self,
        rest_positions: np.ndarray,
        edges: np.ndarray,
        scale: float,
        options: SolverOptions | None = None,
    ) -> None:
        if not scale > 0:
            raise MeshValidationError("the mesh has no extent (its bounding box is a point).")
        self.options = SolverOptions() if options is None else options
        self.m = m = len(rest_positions)
        self.scale = float(scale)
        self.positions = self.to_units(np.asarray(rest_positions, dtype=np.float64))
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        self.edges = edges
        self.n_components, self.component = graph_components(m, edges)
        self.j_reg, self.g_reg = terms.regularisation_jacobian(
            self.positions, edges, energy=self.options.energy
        )
        self.step_scale = terms.step_scale(self.positions, edges)
        self.a_reg = (self.j_reg.T @ self.j_reg).tocsc() * self.w_reg
        self.b_reg = (self.j_reg.T @ self.g_reg) * self.w_reg
        # The linear part of F: E_reg, plus E_con once soft handles are set.
        self.handles: SoftHandles | None = None
        self.handle_targets = np.empty(0)
        self._a_lin: sp.csc_matrix | None = self.a_reg
        self.b_lin = self.b_reg
        self._smoothing_key: tuple[float, float] | None = None
        # JᵀJ's pattern without soft handles, kept: a handle set adds its entries to it
        # (``JtJPattern.with_gram``).
        self._graph_pattern = JtJPattern(self.a_reg, m)
        self._handle_sets: OrderedDict[bytes, _HandleSet] = OrderedDict()  # newest last
        self._graph_set = _HandleSet(self._graph_pattern, Factorisation(self._graph_pattern))
        self._use(self._graph_set)

    @property
    def w_reg(self) -> float:
        return self.options.w_reg

    @property
    def w_rot(self) -> float:
        return self.options.w_rot

    @property
    def w_con(self) -> float:
        return self.options.w_con

    @property
    def con_weight(self) -> float:
        """The factor of E_con's plain sum over the handles (``options.econ``); 0 without any."""
        if self.handles is None:
            return 0.0
        return terms.constraint_weight(self.w_con, self.handles, energy=self.options.energy,
                                       econ=self.options.econ)

    # -- units: the one adapter -------------------------------------------------------------------

    def to_units(self, world: np.ndarray) -> np.ndarray:
        """World lengths (any shape) in the solver's units."""
        return world / self.scale

    def to_world(self, units: np.ndarray) -> np.ndarray:
        """Solver lengths (any shape) in world units."""
        return units * self.scale

    # -- the terms of F --------------------------------------------------------------------------

    @property
    def a_lin(self) -> sp.csc_matrix:
        """The linear part's matrix w_reg J_regᵀJ_reg (+ w_con J_conᵀJ_con), (12m, 12m) CSC;
        made on first use (the solver itself reads it from ``pattern.base_data``)."""
        if self._a_lin is None:
            con = terms.constraint_normal_equations(self.handles, self._gram_weight)
            self._a_lin = (self.a_reg + con).tocsc()
        return self._a_lin

    def _use(self, handle_set: _HandleSet) -> None:
        self._current = handle_set
        self.pattern = handle_set.pattern
        self.factorisation = handle_set.factorisation

    def energy(self, x: np.ndarray) -> float:
        """F(x) = w_reg E_reg + w_rot E_rot (+ w_con E_con), in the solver's units."""
        return terms.energy(
            x, self.j_reg, self.g_reg, self.w_reg, self.w_rot,
            self.handles, self.handle_targets, self.con_weight, energy=self.options.energy,
            scale=self.options.scale_rigidity,
        )  # fmt: skip

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """Jᵀf (12m,) at x (half the gradient of F)."""
        gradient = np.empty(len(x))
        pattern = self.pattern  # its base data is the linear part's matrix, upper triangle
        symmetric_product(pattern.indptr, pattern.indices, pattern.base_data, x, gradient)
        gradient -= self.b_lin
        w_rot = terms.rotation_weight(self.w_rot, self.m, energy=self.options.energy)
        terms.add_rotation_gradient(x, w_rot, self.options.scale_rigidity, gradient)
        return gradient

    def matrix(self, x: np.ndarray) -> np.ndarray:
        """The data array (in ``self.pattern``) of JᵀJ's upper triangle at x."""
        data = self.pattern.base_data.copy()
        w_rot = terms.rotation_weight(self.w_rot, self.m, energy=self.options.energy)
        terms.add_rotation_matrix(
            x, w_rot, self.options.scale_rigidity, data, self.pattern.rot_positions
        )
        return data

    # -- constraints -----------------------------------------------------------------------------

    def eliminated_mask(
        self, constrained: np.ndarray, anchored: np.ndarray | None = None
    ) -> np.ndarray:
        """(12m,) True for unknowns held constant: constrained nodes' T, and every unknown of
        the nodes of graph components without an anchor (a constrained node, or a node that
        blends into a soft handle; default: the constrained nodes)."""
        constrained = np.asarray(constrained, dtype=bool)
        anchored = constrained if anchored is None else np.asarray(anchored, dtype=bool)
        held_components = np.zeros(self.n_components, dtype=bool)
        held_components[self.component[anchored]] = True
        free_component = ~held_components[self.component]
        mask = np.zeros((self.m, 12), dtype=bool)
        mask[constrained, 9:] = True
        mask[free_component, :] = True
        return mask.ravel()

    def apply_constraints(
        self,
        x: np.ndarray,
        fixed: np.ndarray,
        moved: np.ndarray,
        targets: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Copy of x with constrained translations set, and the eliminated mask.

        ``fixed`` and ``moved`` are node indices; ``targets`` (len(moved), 3) world positions.
        """
        x = np.array(x, dtype=np.float64)
        constrained = np.zeros(self.m, dtype=bool)
        constrained[fixed] = True
        constrained[moved] = True
        mask = self.eliminated_mask(constrained, anchored=constrained | self.handle_nodes())
        blocks = x.reshape(-1, 12)
        free_component = mask.reshape(-1, 12)[:, 0]
        blocks[free_component] = identity_transforms(int(free_component.sum())).reshape(-1, 12)
        blocks[fixed, 9:] = 0.0
        if len(moved):
            targets = np.asarray(targets, dtype=np.float64)
            blocks[moved, 9:] = self.to_units(targets) - self.positions[moved]
        return x, mask

    # -- soft handles (core.handles) ----------------------------------------------------------

    def set_soft_handles(
        self,
        points: np.ndarray | None,
        node_ids: np.ndarray | None = None,
        weights: np.ndarray | None = None,
        surface: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Add E_con (weight ``options.w_con``) for handle vertices and surface points, or
        remove it (None or no points); rebuilds the pattern, or takes back the pattern and
        factorisation kept for one of the last ``_HANDLE_SETS_KEPT`` sets when E_con's Jacobian
        and weight are the same bytes (the same arrays as a rebuild). The handles are held at
        rest until ``set_handle_targets``.

        ``points`` (h, 3) the handle vertices' rest positions in world units; ``node_ids``,
        ``weights`` (h, K) their skin (``core.skin.Skin`` rows). ``surface``, optional: the
        entries (points (s, 3K, 3) in world units, nodes, weights (s, 3K)) of surface-point
        handles (``core.handles.surface_skin``), which come after the vertices. Only a change of
        the handle *set* comes here; moving handles is ``set_handle_targets``.
        """
        groups = []
        if points is not None and len(points):
            groups.append((points, node_ids, weights))
        if surface is not None and len(surface[0]):
            groups.append(surface)
        if not groups:
            self.handles = None
            self._a_lin = self.a_reg
            self.handle_targets = np.empty(0)
            handle_set = self._graph_set
        else:
            built = [soft_handles(self.to_units(np.asarray(p, dtype=np.float64)), n, w,
                                  self.positions, self.m) for p, n, w in groups]  # fmt: skip
            self.handles = built[0] if len(built) == 1 else stack_handles(*built)
            self._a_lin = None
            self._gram_weight = self.con_weight
            self.handle_targets = self.handles.offset.copy()
            key = _handle_key(self.handles.jacobian, self._gram_weight)
            handle_set = self._handle_sets.pop(key, None)
            if handle_set is None:
                # E_con's w_con J_conᵀ J_con (``terms.constraint_normal_equations``) added to
                # the graph's pattern.
                pattern = self._graph_pattern.with_gram(self.handles.jacobian, self._gram_weight)
                handle_set = _HandleSet(pattern, Factorisation(pattern))
            self._handle_sets[key] = handle_set
            while len(self._handle_sets) > _HANDLE_SETS_KEPT:
                self._handle_sets.popitem(last=False)
        self.b_lin = self.b_reg
        self._use(handle_set)

    def forget_handle_sets(self) -> None:
        """Drop the kept handle sets, so the next set is built as a new process builds it."""
        self._handle_sets.clear()

    def set_handle_targets(self, targets: np.ndarray) -> None:
        """World targets (3h,) or (h, 3) of the soft handles, in their order."""
        if self.handles is None:
            return
        self.handle_targets = self.to_units(np.asarray(targets, dtype=np.float64).ravel())
        self.b_lin = self.b_reg + terms.constraint_pull(
            self.handles, self.handle_targets, self.con_weight
        )

    def handle_nodes(self) -> np.ndarray:
        """(m,) True for nodes that blend into a soft handle."""
        nodes = np.zeros(self.m, dtype=bool)
        if self.handles is not None:
            nodes[self.handles.nodes.ravel()] = True
        return nodes

    # -- the solve ---------------------------------------------------------------------------------

    def initial_guess(
        self, x: np.ndarray, eliminated: np.ndarray, smoothness: float = 1e-2, pull: float = 1e-8
    ) -> np.ndarray:
        """A start for Gauss–Newton that copes with large rotations (``initial_guess``): the
        linear part of F plus rotation smoothness, snapped to rotations; whichever of it and
        ``x`` has the lower F, so it never starts worse than ``x``."""
        x = np.array(x, dtype=np.float64)
        if not np.any(~eliminated):
            return x
        key = (smoothness, pull)
        if self._smoothing_key != key:
            self._smoothing_key = key
            self._smoothing = rotation_smoothing(self.a_reg, self.edges, self.m, smoothness, pull)
        current = self._current
        if current.system_key != key:  # a new handle set, or new smoothing
            current.system_key = key
            jacobian = None if self.handles is None else self.handles.jacobian
            weight = 0.0 if self.handles is None else self._gram_weight
            current.system = coordinate_system(self._smoothing, jacobian, weight)
            current.system_factors = {}
        linear = linear_start(x, eliminated, self.pattern, self.b_lin, self._smoothing,
                              current.system, current.system_factors)  # fmt: skip
        if linear is None:
            return x
        return linear if self.energy(linear) < self.energy(x) else x

    def solve(
        self,
        x0: np.ndarray,
        eliminated: np.ndarray,
        max_iterations: int | None = None,
        stop_when: str = "all",
        kept_factor: bool = True,
    ) -> tuple[np.ndarray, SolveStats]:
        """Minimise F from x0 (already carrying the constraint values, ``apply_constraints``)
        over the free unknowns (``core.solver.gauss_newton``), with ε = ``options.epsilon`` and
        at most ``max_iterations`` (default ``options.max_iterations``) iterations.

        ``stop_when="all"`` stops when the three tests hold together; ``"any"`` is the paper's
        reading (``stopping_test``). ``kept_factor=False`` refactorises until a step is small (a
        cold solve: see ``gauss_newton``). Returns the new unknown vector (12m,) and the
        statistics.
        """
        if max_iterations is None:
            max_iterations = self.options.max_iterations
        return gauss_newton(
            self, x0, eliminated, self.options.epsilon, int(max_iterations), stop_when,
            kept_factor,
        )

    def world_transforms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (m, 3, 3), T (m, 3)) in world units from the unknown vector."""
        rotations, translations = split_transforms(x)
        return rotations, self.to_world(translations)
