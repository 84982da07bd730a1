"""Gauss–Newton for the node transforms (paper section 3, Eq. 5–6).

Unknowns: the 12 numbers of every node, x[12i : 12i + 9] = R_i row by row, x[12i + 9 : 12i + 12]
= T_i. Energy F(x) = w_reg E_reg + w_rot E_rot with, over directed graph edges i → l and
g_il = P_l − P_i::

    E_reg = Σ_i Σ_{l ∈ N(i)} ‖R_i g_il + P_i + T_i − (P_l + T_l)‖²
    E_rot = Σ_i (c1·c2)² + (c1·c3)² + (c2·c3)² + (c1·c1 − 1)² + (c2·c2 − 1)² + (c3·c3 − 1)²

Structure used for speed:

- E_reg is *linear* in x: its part of JᵀJ (``A_reg``) and of Jᵀf's constant are computed once
  per graph. Only E_rot's 9×9 block per node changes between iterations.
- The sparsity pattern of JᵀJ is fixed for a graph, whatever the constraints: constrained
  unknowns are eliminated by replacing their rows and columns with the identity (d = 0 there),
  so the fill-reducing ordering and symbolic factorisation (qdldl, AMD) are computed once and
  only the numeric factorisation is redone, every iteration and every drag.

Constraints: a fixed node has T_i = 0, a moved node P_i + T_i = target; R_i stays free for both.
The nodes of a graph component that holds no constraint keep R = I, T = 0 (they stay put).

Each iteration solves (JᵀJ + μ I) d = −Jᵀf. μ starts tiny (it only guards against the
singular directions of an under-constrained graph). A step that does not lower F is halved a few
times (backtracking); when that fails too, or the factorisation fails, μ grows tenfold
(Levenberg–Marquardt fallback). So F never increases and nothing becomes NaN. Stopping tests
(ε the tolerance)::

    |F_k − F_{k−1}| < ε (1 + F_k)
    ‖∇F‖_∞          < ε^{1/3} (1 + F_k)
    ‖d_k‖_∞          < ε^{1/2} (1 + ‖d_k‖_∞)

The paper stops when *any* test holds; by default we stop when *all* hold (the rule of Gill,
Murray and Wright that these tests come from): with "any", the loose gradient test
(ε^{1/3} = 0.01 at ε = 1e-6) ends solves with rotations still 1e-3 off. A gradient below
ε (1 + F) ends the solve at once (a warm start that already is the solution).
``stop_when="any"`` gives the paper's.

All geometry is expressed in units of a length scale (the mesh's bounding-box diagonal), so
the weights and tolerances mean the same for a femur in millimetres and a horse in metres.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba as nb
import numpy as np
import qdldl
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from core.handles import SoftHandles

# Row-major index of R[a, k] for the column-major order (c1, c2, c3) used by E_rot's Jacobian.
_COLUMN_TO_ROW_MAJOR = np.array([3 * a + k for k in range(3) for a in range(3)])
_MU_MIN = 1e-9
_MU_MAX = 1e12
_BACKTRACKS = 6
# Try a step with the last factorisation before refactorising (see ``GraphSolver.solve``).
_CHORD_STEPS = True
# Damping per unknown (R entries, then T): among equally good steps — the rotations about a
# single handle that cost no energy — prefer the one that leaves R alone, so a mesh dragged by
# one node with nothing fixed translates instead of also turning.
_DAMPING_WEIGHT = np.r_[np.full(9, 1e4), np.ones(3)]


@dataclass(frozen=True)
class SolveStats:
    """What one ``solve`` did."""

    iterations: int
    energy: float
    initial_energy: float
    stop_reason: str
    damped_steps: int
    solve_ms: float
    energies: tuple[float, ...]
    factorisations: int = 0  # numeric LDLᵀ factorisations of JᵀJ + μD
    chord_steps: int = 0  # accepted steps that reused the last factorisation
    assembly_ms: float = 0.0  # gradient and JᵀJ
    factor_ms: float = 0.0  # factorisations (with their triangular solve)
    chord_ms: float = 0.0  # triangular solves of chord steps
    energy_ms: float = 0.0  # energy evaluations (line search)


def identity_transforms(m: int) -> np.ndarray:
    """Unknown vector (12m,) of identity transforms: R_i = I, T_i = 0."""
    x = np.zeros((m, 12))
    x[:, [0, 4, 8]] = 1.0
    return x.ravel()


def split_transforms(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (m, 3, 3), T (m, 3)) from the unknown vector (12m,)."""
    blocks = x.reshape(-1, 12)
    return blocks[:, :9].reshape(-1, 3, 3).copy(), blocks[:, 9:].copy()


@nb.njit(cache=True)
def _sum_of_squares(v):
    total = 0.0
    for value in v:
        total += value * value
    return total


@nb.njit(cache=True)
def _rotation_energy(x):
    """E_rot(x) (unweighted), node by node: what ``_rotation_terms`` gives, summed."""
    total = 0.0
    for i in range(len(x) // 12):
        b = 12 * i
        # Column k of R_i is (x[b + k], x[b + 3 + k], x[b + 6 + k]) (x holds R row by row).
        r12 = x[b] * x[b + 1] + x[b + 3] * x[b + 4] + x[b + 6] * x[b + 7]
        r13 = x[b] * x[b + 2] + x[b + 3] * x[b + 5] + x[b + 6] * x[b + 8]
        r23 = x[b + 1] * x[b + 2] + x[b + 4] * x[b + 5] + x[b + 7] * x[b + 8]
        r11 = x[b] * x[b] + x[b + 3] * x[b + 3] + x[b + 6] * x[b + 6] - 1.0
        r22 = x[b + 1] * x[b + 1] + x[b + 4] * x[b + 4] + x[b + 7] * x[b + 7] - 1.0
        r33 = x[b + 2] * x[b + 2] + x[b + 5] * x[b + 5] + x[b + 8] * x[b + 8] - 1.0
        total += r12 * r12 + r13 * r13 + r23 * r23 + r11 * r11 + r22 * r22 + r33 * r33
    return total


@nb.njit(cache=True)
def _add_rotation_terms(x, w_rot, gradient, data, rot_positions, with_matrix):
    """Add E_rot's part of Jᵀf to ``gradient`` and, with ``with_matrix``, of JᵀJ (upper 9×9
    block per node, in the order of ``rot_positions``) to ``data``; the numbers of
    ``_gradient_and_blocks``."""
    jac = np.zeros((6, 9))
    res = np.empty(6)
    for i in range(len(x) // 12):
        b = 12 * i
        # jac[row, 3a + k] = d residual / d R[a, k]; column k of R is c_k[a] = x[b + 3a + k].
        for a in range(3):
            c1 = x[b + 3 * a]
            c2 = x[b + 3 * a + 1]
            c3 = x[b + 3 * a + 2]
            jac[0, 3 * a] = c2
            jac[0, 3 * a + 1] = c1
            jac[1, 3 * a] = c3
            jac[1, 3 * a + 2] = c1
            jac[2, 3 * a + 1] = c3
            jac[2, 3 * a + 2] = c2
            jac[3, 3 * a] = 2.0 * c1
            jac[4, 3 * a + 1] = 2.0 * c2
            jac[5, 3 * a + 2] = 2.0 * c3
        res[0] = x[b] * x[b + 1] + x[b + 3] * x[b + 4] + x[b + 6] * x[b + 7]
        res[1] = x[b] * x[b + 2] + x[b + 3] * x[b + 5] + x[b + 6] * x[b + 8]
        res[2] = x[b + 1] * x[b + 2] + x[b + 4] * x[b + 5] + x[b + 7] * x[b + 8]
        res[3] = x[b] * x[b] + x[b + 3] * x[b + 3] + x[b + 6] * x[b + 6] - 1.0
        res[4] = x[b + 1] * x[b + 1] + x[b + 4] * x[b + 4] + x[b + 7] * x[b + 7] - 1.0
        res[5] = x[b + 2] * x[b + 2] + x[b + 5] * x[b + 5] + x[b + 8] * x[b + 8] - 1.0
        for p in range(9):
            s = 0.0
            for r in range(6):
                s += jac[r, p] * res[r]
            gradient[b + p] += w_rot * s
        if not with_matrix:
            continue
        k = 0
        for p in range(9):
            for q in range(p, 9):
                s = 0.0
                for r in range(6):
                    s += jac[r, p] * jac[r, q]
                data[rot_positions[i, k]] += w_rot * s
                k += 1


class GraphSolver:
    """Precomputed Gauss–Newton state for one deformation graph.

    Parameters
    ----------
    rest_positions : (m, 3) float
        Node positions P_i.
    edges : (e, 2) int
        Undirected graph edges (node index pairs); both directions enter E_reg.
    scale : float
        Length unit of the problem (positions are divided by it internally).
    w_reg, w_rot : float
        Energy weights.
    """

    def __init__(
        self,
        rest_positions: np.ndarray,
        edges: np.ndarray,
        scale: float = 1.0,
        w_reg: float = 10.0,
        w_rot: float = 1.0,
    ) -> None:
        if not scale > 0:
            raise ValueError("scale must be positive")
        self.m = m = len(rest_positions)
        self.scale = float(scale)
        self.w_reg = float(w_reg)
        self.w_rot = float(w_rot)
        self.positions = np.asarray(rest_positions, dtype=np.float64) / self.scale
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        self.edges = edges
        self.n_components, self.component = connected_components(
            sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(m, m)),
            directed=False,
        )
        self._build_regularisation(edges)
        self._build_pattern()

    # -- one-off set-up -------------------------------------------------------------------------

    def _build_regularisation(self, edges: np.ndarray) -> None:
        """J_reg (3 rows per directed edge) and its constant part g, so f_reg = J_reg x − g."""
        source = np.concatenate([edges[:, 0], edges[:, 1]])
        target = np.concatenate([edges[:, 1], edges[:, 0]])
        g = self.positions[target] - self.positions[source]  # (d, 3)
        d = len(source)
        rows = np.arange(3 * d).reshape(d, 3)
        # Row 3e + a: R_i[a, b] · g_b (b = 0..2), + T_i[a], − T_l[a].
        r_cols = 12 * source[:, None, None] + 3 * np.arange(3)[None, :, None] + np.arange(3)
        cols = np.concatenate(
            [r_cols.reshape(d, 9), 12 * source[:, None] + 9 + np.arange(3),
             12 * target[:, None] + 9 + np.arange(3)], axis=1,
        )  # fmt: skip
        vals = np.concatenate(
            [np.repeat(g[:, None, :], 3, axis=1).reshape(d, 9), np.ones((d, 3)), -np.ones((d, 3))],
            axis=1,
        )
        row_ids = np.concatenate([np.repeat(rows, 3, axis=1), rows, rows], axis=1)
        n = 12 * self.m
        self.j_reg = sp.csr_matrix(
            (vals.ravel(), (row_ids.ravel(), cols.ravel())), shape=(3 * d, n)
        )
        self.g_reg = g.ravel()
        self.a_reg = (self.j_reg.T @ self.j_reg).tocsc() * self.w_reg
        self.b_reg = (self.j_reg.T @ self.g_reg) * self.w_reg
        # The linear part of F: E_reg, plus E_con once soft handles are set.
        self.handles: SoftHandles | None = None
        self.w_con = 0.0
        self.handle_targets = np.empty(0)
        self.a_lin = self.a_reg
        self.b_lin = self.b_reg

    def _build_pattern(self) -> None:
        """Upper-triangular CSC pattern of JᵀJ + μI and the index maps into its data array."""
        n = 12 * self.m
        block = np.arange(9)
        node_base = 12 * np.arange(self.m)
        rot_rows = (node_base[:, None, None] + block[None, :, None]) + 0 * block[None, None, :]
        rot_cols = (node_base[:, None, None] + block[None, None, :]) + 0 * block[None, :, None]
        a_reg = sp.triu(self.a_lin).tocsc().tocoo()
        rows = np.concatenate([a_reg.row, rot_rows.ravel(), np.arange(n)])
        cols = np.concatenate([a_reg.col, rot_cols.ravel(), np.arange(n)])
        keep = rows <= cols
        pattern = sp.csc_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(n, n))
        pattern.sum_duplicates()
        pattern.sort_indices()
        self.indptr = pattern.indptr.copy()
        self.indices = pattern.indices.copy()
        self.entry_col = np.repeat(np.arange(n), np.diff(self.indptr))
        self.entry_row = self.indices.copy()
        keys = self.entry_col.astype(np.int64) * n + self.entry_row

        def positions_of(r: np.ndarray, c: np.ndarray) -> np.ndarray:
            return np.searchsorted(keys, c.astype(np.int64) * n + r)

        self.base_data = np.zeros(len(keys))
        self.base_data[positions_of(a_reg.row, a_reg.col)] += a_reg.data
        upper = (rot_rows <= rot_cols)[0]
        self.rot_upper = upper
        self.rot_positions = positions_of(rot_rows[:, upper], rot_cols[:, upper])  # (m, 45)
        self.diag_positions = positions_of(np.arange(n), np.arange(n))
        self.factor: qdldl.Solver | None = None
        self._mask_key: bytes | None = None
        self._mask_cache: tuple[np.ndarray, ...] = ()

    # -- per-iteration terms -------------------------------------------------------------------

    def _rotation_terms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """E_rot residuals (m, 6), Jacobian (m, 6, 9) in row-major R order, all unweighted."""
        r = x.reshape(-1, 12)[:, :9].reshape(-1, 3, 3)
        c1, c2, c3 = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        residual = np.stack(
            [
                np.einsum("ij,ij->i", c1, c2), np.einsum("ij,ij->i", c1, c3),
                np.einsum("ij,ij->i", c2, c3), np.einsum("ij,ij->i", c1, c1) - 1.0,
                np.einsum("ij,ij->i", c2, c2) - 1.0, np.einsum("ij,ij->i", c3, c3) - 1.0,
            ],
            axis=1,
        )  # fmt: skip
        zero = np.zeros_like(c1)
        jac = np.stack(
            [
                np.concatenate([c2, c1, zero], axis=1),
                np.concatenate([c3, zero, c1], axis=1),
                np.concatenate([zero, c3, c2], axis=1),
                np.concatenate([2 * c1, zero, zero], axis=1),
                np.concatenate([zero, 2 * c2, zero], axis=1),
                np.concatenate([zero, zero, 2 * c3], axis=1),
            ],
            axis=1,
        )
        out = np.empty_like(jac)
        out[:, :, _COLUMN_TO_ROW_MAJOR] = jac
        return residual, out, r

    def energy(self, x: np.ndarray) -> float:
        """F(x) = w_reg E_reg + w_rot E_rot, in the solver's normalised units."""
        f_reg = self.j_reg @ x - self.g_reg
        # Not f_reg @ f_reg: BLAS's threaded dot waits for a second thread, which on a busy
        # two-core machine cost milliseconds per call (the line search calls this often).
        energy = self.w_reg * _sum_of_squares(f_reg) + self.w_rot * _rotation_energy(x)
        if self.handles is not None:
            f_con = self.handles.jacobian @ x + self.handles.offset - self.handle_targets
            energy += self.w_con * _sum_of_squares(f_con)
        return float(energy)

    def _gradient(self, x: np.ndarray) -> np.ndarray:
        """Jᵀf (12m,), as ``_gradient_and_blocks`` gives it."""
        gradient = self.a_lin @ x - self.b_lin
        _add_rotation_terms(x, self.w_rot, gradient, self.base_data, self.rot_positions, False)
        return gradient

    def _matrix(self, x: np.ndarray) -> np.ndarray:
        """The data array of JᵀJ's upper triangle at x (the blocks of ``_gradient_and_blocks``
        added to E_reg's constant part in place)."""
        data = self.base_data.copy()
        scratch = np.zeros(len(x))
        _add_rotation_terms(x, self.w_rot, scratch, data, self.rot_positions, True)
        return data

    def _gradient_and_blocks(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jᵀf (12m,) and the E_rot JᵀJ blocks (m, 9, 9)."""
        residual, jac, _ = self._rotation_terms(x)
        gradient = self.a_lin @ x - self.b_lin
        rot_gradient = self.w_rot * np.einsum("mrk,mr->mk", jac, residual)
        gradient.reshape(-1, 12)[:, :9] += rot_gradient
        blocks = self.w_rot * np.einsum("mrk,mrl->mkl", jac, jac)
        return gradient, blocks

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
            blocks[moved, 9:] = targets / self.scale - self.positions[moved]
        return x, mask

    # -- soft handles (core.handles) ----------------------------------------------------------

    def set_soft_handles(self, handles: SoftHandles | None, w_con: float = 100.0) -> None:
        """Add (or, with None, remove) E_con for handle vertices; rebuilds the pattern.

        Only a change of the handle *set* comes here; moving handles is ``set_handle_targets``.
        """
        self.handles = handles
        self.w_con = float(w_con) if handles is not None else 0.0
        if handles is None:
            self.a_lin = self.a_reg
            self.handle_targets = np.empty(0)
        else:
            self.a_lin = (self.a_reg + self.w_con * (handles.jacobian.T @ handles.jacobian)).tocsc()
            self.handle_targets = handles.offset.copy()
        self.b_lin = self.b_reg
        self._build_pattern()
        if handles is not None:
            self.set_handle_targets(self.handle_targets * self.scale)

    def set_handle_targets(self, targets: np.ndarray) -> None:
        """World targets (3h,) or (h, 3) of the soft handles, in their order."""
        if self.handles is None:
            return
        self.handle_targets = np.asarray(targets, dtype=np.float64).ravel() / self.scale
        pull = self.handles.jacobian.T @ (self.handle_targets - self.handles.offset)
        self.b_lin = self.b_reg + self.w_con * pull

    def handle_nodes(self) -> np.ndarray:
        """(m,) True for nodes that blend into a soft handle."""
        nodes = np.zeros(self.m, dtype=bool)
        if self.handles is not None:
            nodes[self.handles.nodes.ravel()] = True
        return nodes

    def _rotation_smoothing(self, smoothness: float, pull: float) -> tuple[sp.csc_matrix, float]:
        """The initial guess's s Σ‖R_i − R_l‖² + p Σ‖R_i‖² matrix and p (fixed per graph)."""
        key = (smoothness, pull)
        if getattr(self, "_smoothing_key", None) != key:
            n = 12 * self.m
            r_index = (12 * np.arange(self.m)[:, None] + np.arange(9)).ravel()
            unit = float(np.mean(self.a_reg.diagonal()[r_index]))
            i = (12 * self.edges[:, 0][:, None] + np.arange(9)).ravel()
            j = (12 * self.edges[:, 1][:, None] + np.arange(9)).ravel()
            s, p = smoothness * unit, pull * unit
            laplacian = sp.coo_matrix(
                (np.r_[np.full(2 * len(i), s), np.full(2 * len(i), -s), np.full(len(r_index), p)],
                 (np.r_[i, j, i, j, r_index], np.r_[i, j, j, i, r_index])), shape=(n, n),
            ).tocsc()  # fmt: skip
            self._smoothing_key, self._smoothing = key, (laplacian, p)
        return self._smoothing

    def initial_guess(
        self, x: np.ndarray, eliminated: np.ndarray, smoothness: float = 1e-2, pull: float = 1e-8
    ) -> np.ndarray:
        """A start for Gauss–Newton that copes with large rotations.

        Gauss–Newton from the identity stalls in a false minimum when the constraints turn
        parts by more than about 140°. Instead, solve the linear part of F (E_reg and E_con)
        plus a smoothness term that asks neighbouring nodes for equal matrices and a faint pull
        towards the identity (which only keeps the system regular)::

            w_reg E_reg + w_con E_con + s Σ_(i,l) ‖R_i − R_l‖² + p Σ_i ‖R_i − I‖²

        and snap its R_i to the nearest rotations (SVD). A rigid motion is then found exactly,
        also for nodes whose neighbours lie on a line (E_reg leaves their rotation about that
        line open; the smoothness term copies it from their neighbours). Whichever of this start
        and ``x`` has the lower F is returned, so it never starts worse than ``x``.
        ``smoothness`` and ``pull`` are relative to the mean R-diagonal of E_reg's matrix.
        """
        x = np.array(x, dtype=np.float64)
        free = np.flatnonzero(~eliminated)
        if len(free) == 0:
            return x
        laplacian, p = self._rotation_smoothing(smoothness, pull)
        matrix = (self.a_lin + laplacian).tocsc()
        gradient = self.a_lin @ x - self.b_lin + laplacian @ x - p * identity_transforms(self.m)
        reduced = sp.triu(matrix[free][:, free]).tocsc()
        try:
            step = qdldl.Solver(reduced, upper=True).solve(-gradient[free])
        except (ValueError, RuntimeError):
            return x
        if not np.all(np.isfinite(step)):
            return x
        linear = x.copy()
        linear[free] += step
        blocks = linear.reshape(-1, 12)
        u, _, vt = np.linalg.svd(blocks[:, :9].reshape(-1, 3, 3))
        flip = np.linalg.det(u @ vt) < 0
        u[flip, :, 2] *= -1.0
        blocks[:, :9] = (u @ vt).reshape(-1, 9)
        linear[eliminated] = x[eliminated]
        return linear if self.energy(linear) < self.energy(x) else x

    # -- the solve ---------------------------------------------------------------------------------

    def _factor_and_solve(self, data: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        n = 12 * self.m
        matrix = sp.csc_matrix((data, self.indices, self.indptr), shape=(n, n))
        try:
            if self.factor is None:
                self.factor = qdldl.Solver(matrix, upper=True)
            else:
                self.factor.update(matrix, upper=True)
            step = self.factor.solve(rhs)
        except (ValueError, RuntimeError):
            self.factor = None
            return None
        return step if np.all(np.isfinite(step)) else None

    def _mask_data(self, eliminated: np.ndarray) -> tuple[np.ndarray, ...]:
        """Index arrays that depend on the eliminated set only (cached for the last one)."""
        key = eliminated.tobytes()
        if self._mask_key != key:
            free = ~eliminated
            self._mask_key = key
            self._mask_cache = (
                eliminated[self.entry_row] | eliminated[self.entry_col],  # held entries
                self.diag_positions[eliminated],  # their diagonal
                self.diag_positions[free],  # free diagonal
                np.tile(_DAMPING_WEIGHT, self.m)[free],
            )
        return self._mask_cache

    def solve(
        self,
        x0: np.ndarray,
        eliminated: np.ndarray,
        epsilon: float = 1e-6,
        max_iterations: int = 20,
        stop_when: str = "all",
    ) -> tuple[np.ndarray, SolveStats]:
        """Minimise F from x0 (already carrying the constraint values) over the free unknowns.

        ``stop_when="all"`` stops when the three tests hold together (Gill, Murray and Wright's
        rule, where these tests come from); ``"any"`` is the paper's reading, which at
        ε = 1e-6 stops with rotations still off by about 1e-3.

        The first iteration factorises JᵀJ + μD at x0. Later iterations first try the step
        with the last factor kept (a chord step: a triangular solve instead of a
        factorisation, the costly part on large graphs) and keep it when it lowers F;
        otherwise JᵀJ is refactorised at the current x. When the stopping tests hold after a
        chord step, one more exact step is taken before stopping, so the end point is as
        accurate as with exact steps only. Factors are never carried over from an earlier
        solve: the result depends on x0 and the constraints only.

        Returns the new unknown vector (12m,) and the statistics.
        """
        start = time.perf_counter()
        clock = time.perf_counter
        timers = {"assembly": 0.0, "factor": 0.0, "chord": 0.0, "energy": 0.0}
        x = np.array(x0, dtype=np.float64)
        free = ~eliminated
        entry_held, held_diagonal, free_diagonal, damping_weight = self._mask_data(eliminated)
        energy = self.energy(x)
        energies = [energy]
        initial = energy
        mu = _MU_MIN
        damped = factorisations = chord_steps = 0
        reason = "max-iterations"
        iterations = 0
        energy_small = step_small = False
        chord_ready = False  # self.factor holds a factorisation made in this solve
        if stop_when not in ("all", "any"):
            raise ValueError("stop_when must be 'all' or 'any'")
        if not free.any():
            reason = "no-free-unknowns"
            max_iterations = 0
        for _ in range(max_iterations):
            t = clock()
            gradient = self._gradient(x)
            gradient[eliminated] = 0.0
            timers["assembly"] += clock() - t
            gradient_norm = float(np.max(np.abs(2.0 * gradient)))
            gradient_small = gradient_norm < epsilon ** (1.0 / 3.0) * (1.0 + energy)
            if gradient_small and (stop_when == "any" or (energy_small and step_small)):
                reason = "converged" if stop_when == "all" else "gradient"
                break
            if gradient_norm < epsilon * (1.0 + energy):
                reason = "stationary"  # e.g. a warm start that already is the solution
                break
            accepted = chord = False
            if chord_ready:
                # A chord step: the last factor kept (a triangular solve instead of a
                # factorisation), taken when it lowers F.
                t = clock()
                step = self.factor.solve(-gradient)
                step[eliminated] = 0.0
                timers["chord"] += clock() - t
                t = clock()
                candidate = x + step
                candidate_energy = self.energy(candidate)
                timers["energy"] += clock() - t
                chord = bool(np.isfinite(candidate_energy) and candidate_energy <= energy)
                accepted = chord
            if not accepted:
                t = clock()
                base = self._matrix(x)
                base[entry_held] = 0.0
                base[held_diagonal] = 1.0
                diagonal_scale = float(np.mean(base[self.diag_positions]))
                timers["assembly"] += clock() - t
                while mu <= _MU_MAX:
                    t = clock()
                    data = base.copy()
                    data[free_diagonal] += mu * diagonal_scale * damping_weight
                    step = self._factor_and_solve(data, -gradient)
                    factorisations += 1
                    timers["factor"] += clock() - t
                    chord_ready = step is not None and _CHORD_STEPS
                    if step is not None:
                        step[eliminated] = 0.0
                        # Backtrack along the Gauss–Newton direction (cheap: no refactorisation)
                        # before falling back to a more damped system.
                        t = clock()
                        for _ in range(_BACKTRACKS):
                            candidate = x + step
                            candidate_energy = self.energy(candidate)
                            if np.isfinite(candidate_energy) and candidate_energy <= energy:
                                accepted = True
                                break
                            step *= 0.5
                        timers["energy"] += clock() - t
                        if accepted:
                            break
                    mu *= 10.0
                    damped += 1
            if not accepted:
                reason = "no-descent"
                break
            iterations += 1
            chord_steps += chord
            previous = energy
            x, energy = candidate, candidate_energy
            energies.append(energy)
            mu = max(mu / 10.0, _MU_MIN)
            step_size = float(np.max(np.abs(step)))
            energy_small = abs(previous - energy) < epsilon * (1.0 + energy)
            step_small = step_size < np.sqrt(epsilon) * (1.0 + step_size)
            if stop_when == "any":
                done = energy_small or step_small
            else:
                done = energy_small and step_small
            if chord and done:
                # Converged on chord steps: take one exact step before stopping, so that the
                # end point is as accurate as with exact steps only (their last steps converge
                # much faster).
                chord_ready = energy_small = step_small = False
                continue
            if stop_when == "any" and done:
                reason = "energy" if energy_small else "step"
                break
        stats = SolveStats(
            iterations=iterations,
            energy=energy,
            initial_energy=initial,
            stop_reason=reason,
            damped_steps=damped,
            solve_ms=(time.perf_counter() - start) * 1e3,
            energies=tuple(energies),
            factorisations=factorisations,
            chord_steps=chord_steps,
            assembly_ms=timers["assembly"] * 1e3,
            factor_ms=timers["factor"] * 1e3,
            chord_ms=timers["chord"] * 1e3,
            energy_ms=timers["energy"] * 1e3,
        )
        return x, stats

    def world_transforms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (m, 3, 3), T (m, 3)) in world units from the unknown vector."""
        rotations, translations = split_transforms(x)
        return rotations, translations * self.scale
