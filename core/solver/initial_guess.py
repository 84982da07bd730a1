"""The cold-start initial guess: the linear part of F plus smoothness, snapped to rotations.

Gauss–Newton from the identity stalls in a false minimum when the constraints turn parts by
more than about 140°. Instead, solve the linear part of F (E_reg and E_con) plus a smoothness
term that asks neighbouring nodes for equal matrices and a faint pull towards the identity
(which only keeps the system regular)::

    w_reg E_reg + w_con E_con + s Σ_(i,l) ‖R_i − R_l‖² + p Σ_i ‖R_i − I‖²

and snap its R_i to the nearest rotations (SVD). A rigid motion is then found exactly, also for
nodes whose neighbours lie on a line (E_reg leaves their rotation about that line open; the
smoothness term copies it from their neighbours).

Every term of that system acts on the three coordinates alone: row a of every R_i and
component a of every T_i meet only each other (E_reg's and E_con's residual component a is
R_i's row a times a rest vector plus T_i[a]; the smoothness and the pull compare R entries one
by one), with the same coefficients for a = 0, 1, 2. So the 12m unknowns fall into three
independent systems of 4m with one matrix, factorised once and solved for three right-hand
sides (``_coordinate_unknowns``): on the horse with 32 soft handles at 200 nodes a 800-unknown
factorisation instead of a 2,400-unknown one (issue 20).

A handle set changes that matrix only by w J₀ᵀJ₀, J₀ its handles' coordinate-0 rows (one per
handle). So the graph's own matrix G (E_reg and the smoothness) is factorised once per graph
(``graph_coordinate_factor``, every unknown free, with pins that make it regular), a handle
set's system is solved around it by the Woodbury identity (``LowRankFactor``), and the
unknowns its hard constraints hold enter as constraints (``HeldFactor``): a never-seen set of
32 handles with a new set of held key points then costs a 33-column solve and a 33 × 33 LU
instead of a merge, a symbolic analysis and a factorisation. Beyond ``LOW_RANK_ROWS`` rows the
set's own system is factorised (``coordinate_system``, ``coordinate_factor``); beyond
``LOW_RANK_HELD`` held unknowns the graph's system over the mask.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np
import qdldl
import scipy.sparse as sp
from edgedeform.core.solver.energy import identity_transforms
from edgedeform.core.solver.pattern import JtJPattern, UpperFactor, add_gram
from edgedeform.core.solver.pcg import symmetric_product


@dataclass(frozen=True)
class RotationSmoothing:
    """The smoothness and pull of the linear start (``rotation_smoothing``) for one graph.

    Attributes
    ----------
    laplacian : (12m, 12m) CSC
        s Σ_(i,l) ‖R_i − R_l‖² + p Σ_i ‖R_i‖²'s matrix (½ xᵀ laplacian x up to the linear part).
    pull : float
        p.
    indptr, rows, values : coordinate 0's upper-triangular CSC (4m × 4m, in its own numbering,
        ``_coordinate_index``) of w_reg E_reg's matrix plus the laplacian: the same for every
        coordinate, and the start of every handle set's coordinate system
        (``coordinate_system``).
    """

    laplacian: sp.csc_matrix
    pull: float
    indptr: np.ndarray
    rows: np.ndarray
    values: np.ndarray


def rotation_smoothing(
    a_reg: sp.spmatrix, edges: np.ndarray, m: int, smoothness: float, pull: float
) -> RotationSmoothing:
    """The s Σ_(i,l) ‖R_i − R_l‖² + p Σ_i ‖R_i‖² term of the linear start.

    ``smoothness`` and ``pull`` are relative to the mean R-diagonal of E_reg's matrix ``a_reg``
    (so s = smoothness · unit, p = pull · unit); ``edges`` (e, 2) the graph edges.
    """
    n = 12 * m
    r_index = (12 * np.arange(m)[:, None] + np.arange(9)).ravel()
    unit = float(np.mean(a_reg.diagonal()[r_index]))
    i = (12 * edges[:, 0][:, None] + np.arange(9)).ravel()
    j = (12 * edges[:, 1][:, None] + np.arange(9)).ravel()
    s, p = smoothness * unit, pull * unit
    laplacian = sp.coo_matrix(
        (np.r_[np.full(2 * len(i), s), np.full(2 * len(i), -s), np.full(len(r_index), p)],
         (np.r_[i, j, i, j, r_index], np.r_[i, j, j, i, r_index])), shape=(n, n),
    ).tocsc()  # fmt: skip
    upper = sp.triu(a_reg + laplacian).tocoo()
    coordinate, local = _coordinate_index(m)
    own = (coordinate[upper.row] == 0) & (coordinate[upper.col] == 0)
    system = sp.csc_matrix(
        (upper.data[own], (local[upper.row[own]], local[upper.col[own]])), shape=(4 * m, 4 * m)
    )
    system.sum_duplicates()
    return RotationSmoothing(laplacian, p, system.indptr.astype(np.int64),
                             system.indices.astype(np.int64), system.data)  # fmt: skip


def coordinate_system(
    smoothing: RotationSmoothing, jacobian: sp.spmatrix | None, weight: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coordinate 0's matrix of the linear start, (indptr, rows, values) of its upper-triangular
    CSC in its own numbering: the graph's (``smoothing``) plus ``weight`` · J₀ᵀJ₀, J₀ the rows
    of coordinate 0 of E_con's Jacobian ``jacobian`` (3h, 12m) (rows 3c; None: no soft
    handles). A handle's row for coordinate a touches only coordinate a's unknowns, with the
    same values for every a, so this is each coordinate's block of a_lin + laplacian."""
    if jacobian is None:
        return smoothing.indptr, smoothing.rows, smoothing.values
    m = jacobian.shape[1] // 12
    coordinate, local = _coordinate_index(m)
    own = sp.csr_matrix(jacobian)[0::3]
    if np.any(coordinate[own.indices] != 0):  # core.handles' layout: row 3c + a, coordinate a
        raise ValueError("a soft handle's coordinate-0 row touches another coordinate")
    own = sp.csr_matrix((own.data, local[own.indices], own.indptr), shape=(own.shape[0], 4 * m))
    rows, indptr, moved, gram = add_gram(smoothing.indptr, smoothing.rows, own)
    values = np.zeros(len(rows))
    values[moved] = smoothing.values
    values += weight * gram
    return indptr, rows, values


def linear_start(
    x: np.ndarray,
    eliminated: np.ndarray,
    pattern: JtJPattern,
    b_lin: np.ndarray,
    smoothing: RotationSmoothing,
    system: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    factors: dict[bytes, UpperFactor] | None = None,
    factor_for: Callable[[np.ndarray], CoordinateFactor] | None = None,
) -> np.ndarray | None:
    """The minimiser of the linear part plus ``smoothing`` over the free unknowns, with every
    R_i snapped to its nearest rotation (SVD, det = +1); None when that system cannot be solved.

    ``x`` (12m,) carries the constraint values; ``eliminated`` (12m,) bool the held unknowns;
    the linear part is ½ xᵀ A x − b_linᵀ x (up to a constant), A the matrix whose upper triangle
    ``pattern.base_data`` holds (``JtJPattern``: E_reg and E_con); ``system`` is coordinate 0's
    block of A + laplacian (``coordinate_system``). ``factors``, optional: the factorisations
    of ``system`` over the free unknowns, by mask (``free.tobytes()``), kept for the next call
    with the same ``system`` (its owner empties it when ``system`` changes); a mask found there
    costs no factorisation, and gives the same bytes as a new one. ``factor_for``, optional,
    instead of ``system`` and ``factors``: a function of the free mask (4m,) that gives the
    coordinate system's solver over it (``UpperFactor`` or ``LowRankFactor``), when every
    coordinate has the same mask.
    """
    x = np.array(x, dtype=np.float64)
    m = len(x) // 12
    gradient = np.empty(len(x))
    symmetric_product(pattern.indptr, pattern.indices, pattern.base_data, x, gradient)
    gradient += smoothing.laplacian @ x - b_lin - smoothing.pull * identity_transforms(m)
    coordinates = _coordinate_unknowns(m)
    held = eliminated[coordinates]
    if np.array_equal(held[0], held[1]) and np.array_equal(held[0], held[2]):
        if factor_for is not None:
            step = _step_with(factor_for(~held[0]), gradient, coordinates, ~held[0])
        else:
            step = _coordinate_step(system, gradient, coordinates, ~held[0], factors,
                                    pattern.node_order)  # fmt: skip
    else:  # a mask that holds one coordinate of a node and not another: the whole system
        upper = sp.csc_matrix((pattern.base_data, pattern.indices, pattern.indptr),
                              shape=(len(x), len(x)))  # fmt: skip
        matrix = (upper + sp.triu(upper, 1).T + smoothing.laplacian).tocsc()
        step = _whole_step(matrix, gradient, eliminated)
    if step is None or not np.all(np.isfinite(step)):
        return None
    linear = x + step
    blocks = linear.reshape(-1, 12)
    blocks[:, :9] = nearest_rotations(blocks[:, :9].reshape(-1, 3, 3)).reshape(-1, 9)
    linear[eliminated] = x[eliminated]
    return linear


def nearest_rotations(matrices: np.ndarray) -> np.ndarray:
    """The rotation nearest each 3×3 matrix M (Frobenius norm), (k, 3, 3) → (k, 3, 3)::

        R = argmin_{R ∈ SO(3)} ‖R − M‖_F = argmax_{R ∈ SO(3)} tr(RᵀM) = U diag(1, 1, det UVᵀ) Vᵀ

    (M = U Σ Vᵀ), found as Horn's (1987) unit quaternion q that maximises qᵀ N(M) q — the
    eigenvector of the largest eigenvalue of the symmetric 4×4 N(M) (Jacobi sweeps) — and
    R = R(q): a rotation by construction, the same as the SVD's to round-off (tested), in a
    third of the time of numpy's batched SVD on the horse's 200 nodes (issue 20).
    """
    matrices = np.ascontiguousarray(matrices, dtype=np.float64)
    out = np.empty_like(matrices)
    _nearest_rotations(matrices, out)
    return out


@nb.njit(cache=True)
def _nearest_rotations(matrices, out):  # noqa: C901 - one closed-form step after another
    n4 = np.empty((4, 4))
    vec = np.empty((4, 4))
    for i in range(matrices.shape[0]):
        s = matrices[i]
        xx, xy, xz = s[0, 0], s[0, 1], s[0, 2]
        yx, yy, yz = s[1, 0], s[1, 1], s[1, 2]
        zx, zy, zz = s[2, 0], s[2, 1], s[2, 2]
        n4[0, 0], n4[0, 1], n4[0, 2], n4[0, 3] = xx + yy + zz, zy - yz, xz - zx, yx - xy
        n4[1, 1], n4[1, 2], n4[1, 3] = xx - yy - zz, xy + yx, zx + xz
        n4[2, 2], n4[2, 3] = -xx + yy - zz, yz + zy
        n4[3, 3] = -xx - yy + zz
        total = 0.0
        for a in range(4):
            for b in range(4):
                if b < a:
                    n4[a, b] = n4[b, a]
                vec[a, b] = 1.0 if a == b else 0.0
                total += n4[a, b] * n4[a, b]
        for _ in range(30):  # cyclic Jacobi; 4–6 sweeps reach round-off
            off = 0.0
            for a in range(4):
                for b in range(a + 1, 4):
                    off += n4[a, b] * n4[a, b]
            if off <= 1e-36 * total:
                break
            for p in range(3):
                for q in range(p + 1, 4):
                    apq = n4[p, q]
                    if apq == 0.0:
                        continue
                    theta = (n4[q, q] - n4[p, p]) / (2.0 * apq)
                    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    c = 1.0 / np.sqrt(t * t + 1.0)
                    sn = t * c
                    for k in range(4):
                        kp, kq = n4[k, p], n4[k, q]
                        n4[k, p], n4[k, q] = c * kp - sn * kq, sn * kp + c * kq
                    for k in range(4):
                        pk, qk = n4[p, k], n4[q, k]
                        n4[p, k], n4[q, k] = c * pk - sn * qk, sn * pk + c * qk
                    for k in range(4):
                        kp, kq = vec[k, p], vec[k, q]
                        vec[k, p], vec[k, q] = c * kp - sn * kq, sn * kp + c * kq
        best = 0
        for a in range(1, 4):
            if n4[a, a] > n4[best, best]:
                best = a
        w, x, y, z = vec[0, best], vec[1, best], vec[2, best], vec[3, best]
        norm = np.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        r = out[i]  # R(q)
        r[0, 0] = 1 - 2 * (y * y + z * z)
        r[0, 1], r[0, 2] = 2 * (x * y - w * z), 2 * (x * z + w * y)
        r[1, 1] = 1 - 2 * (x * x + z * z)
        r[1, 0], r[1, 2] = 2 * (x * y + w * z), 2 * (y * z - w * x)
        r[2, 2] = 1 - 2 * (x * x + y * y)
        r[2, 0], r[2, 1] = 2 * (x * z - w * y), 2 * (y * z + w * x)


def _coordinate_unknowns(m: int) -> np.ndarray:
    """(3, 4m) the unknowns of coordinate a: row a of every R_i and T_i[a], node by node."""
    base = 12 * np.arange(m)[:, None]
    return np.stack([np.concatenate([base + 3 * a + np.arange(3), base + 9 + a], axis=1).ravel()
                     for a in range(3)])  # fmt: skip


def _coordinate_index(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Per unknown (12m,): its coordinate a (row a of R_i, T_i[a]) and its place in that
    coordinate's own numbering (``_coordinate_unknowns``: 4i + 0..2 for R_i's row, 4i + 3 for
    T_i[a]), which keeps the order of the unknowns."""
    k = np.arange(12)
    coordinate = np.where(k < 9, k // 3, k - 9)
    offset = np.where(k < 9, k % 3, 3)
    node = np.repeat(np.arange(m), 12)
    return np.tile(coordinate, m), 4 * node + np.tile(offset, m)


# Free masks whose coordinate-system factorisation a ``factors`` dict keeps (a cold solve per
# set of hard constraints: a batch of poses with a few masks reuses them, more cannot grow it).
_FACTORS_KEPT = 4


def _coordinate_step(
    system: tuple[np.ndarray, np.ndarray, np.ndarray],
    gradient: np.ndarray,
    coordinates: np.ndarray,
    free: np.ndarray,
    factors: dict[bytes, UpperFactor] | None = None,
    node_order: np.ndarray | None = None,
) -> np.ndarray | None:
    """The step (12m,) of the system (A + laplacian) step = −``gradient`` over the free
    unknowns, solved as the three coordinate systems with one matrix, coordinate 0's
    (``system``), over ``free`` (4m,), the free unknowns of every coordinate; its factorisation
    taken from / kept in ``factors`` (``linear_start``); ``node_order`` (m,), optional, the
    nodes' order of its factorisation when every node has a free unknown
    (``JtJPattern.node_order``). None when it cannot be factorised."""
    key = free.tobytes()
    factor = None if factors is None else factors.get(key)
    if factor is None:
        factor = coordinate_factor(system, free, node_order)
        if factors is not None:
            keep_factor(factors, key, factor)
    return _step_with(factor, gradient, coordinates, free)


def keep_factor(factors: dict, key: bytes, factor: CoordinateFactor) -> None:
    """``factors[key] = factor``, the oldest entry dropped first beyond ``_FACTORS_KEPT``."""
    if len(factors) >= _FACTORS_KEPT:  # insertion order
        del factors[next(iter(factors))]
    factors[key] = factor


def _free_block(
    system: tuple[np.ndarray, np.ndarray, np.ndarray], free: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The upper-triangular CSC (indptr, rows, values) of ``system`` over the ``free``
    unknowns, numbered in order (still CSC order: no conversion, no sort)."""
    indptr, rows, values = system
    cols = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    keep = free[rows] & free[cols]
    number = np.cumsum(free) - 1
    size = int(np.count_nonzero(free))
    kept_cols = number[cols[keep]]
    return np.searchsorted(kept_cols, np.arange(size + 1)), number[rows[keep]], values[keep]


def coordinate_factor(
    system: tuple[np.ndarray, np.ndarray, np.ndarray],
    free: np.ndarray,
    node_order: np.ndarray | None = None,
    pins: np.ndarray | None = None,
    pin: float = 0.0,
) -> UpperFactor:
    """The factorisation of ``system`` (a coordinate system, ``coordinate_system``) over the
    ``free`` unknowns (4m,). The direct CHOLMOD orders node by node (4 unknowns of a
    coordinate a node), in ``node_order`` when given and no node is held whole. ``pins``,
    optional: unknowns (in the free numbering) whose diagonal gets ``pin`` added
    (``graph_coordinate_factor``)."""
    indptr, rows, values = _free_block(system, free)
    if pins is not None and len(pins):
        values = values.copy()
        values[indptr[pins + 1] - 1] += pin  # the diagonal: the last entry of its column
    node_of = np.flatnonzero(free) // 4
    every_node = node_order is not None and np.all(free.reshape(-1, 4).any(axis=1))
    return UpperFactor(indptr, rows, values, node_of, node_order if every_node else None)


def _step_with(
    factor: CoordinateFactor, gradient: np.ndarray, coordinates: np.ndarray, free: np.ndarray
) -> np.ndarray | None:
    """The step (12m,) of the three coordinate systems over ``free`` (4m,), solved by
    ``factor``; None when it failed."""
    if factor is None or not factor.ok:
        return None
    chosen = coordinates[:, free]  # (3, size)
    solution = factor.solve(-gradient[chosen].T)
    step = np.zeros(len(gradient))
    step[chosen] = solution.T
    return step


# The most rows (a soft handle's coordinate-0 row each, and the pins) for which the linear
# start solves a handle set's coordinate system around the graph's factorisation
# (``LowRankFactor``) rather than factorising it: its cost grows with the rows (a solve
# with that many columns, a dense capacitance matrix), the factorisation's does not.
LOW_RANK_ROWS = 64


def graph_coordinate_factor(
    smoothing: RotationSmoothing, free: np.ndarray, component: np.ndarray,
    node_order: np.ndarray | None = None,
) -> GraphCoordinateFactor | None:  # fmt: skip
    """The graph's coordinate system G (``smoothing``: w_reg E_reg plus the smoothness, no
    handle) over the ``free`` unknowns (4m,), made well conditioned by pins, factorised.

    G alone is singular or nearly so: the affine maps of a component (every R_i row a the
    same r, T_i[a] = r·P_i + t) cost no E_reg and no smoothness, only the faint pull on R
    (cond G ≈ 5e13 on the horse with a held T), and the handles are what fix them. So each
    component's first node whose four unknowns are free (else the first with any free) gets
    a pin on each free unknown: G' = G + Σ_p s e_p e_pᵀ, s the larger of the means of G's
    free R and T diagonals, which fixes r and t (cond G' ≈ 2e8, as M's);
    ``LowRankFactor`` takes the pins back out. None when a pinned unknown has no diagonal
    entry (a node without edges)."""
    m = len(component)
    node_free = free.reshape(m, 4)
    score = np.where(node_free.all(axis=1), 0, np.where(node_free.any(axis=1), 1, 2))
    by = np.lexsort((np.arange(m), score, component))  # per component, the best node first
    first = by[np.unique(component[by], return_index=True)[1]]
    first = first[score[first] < 2]
    unknowns = (4 * first[:, None] + np.arange(4)).ravel()
    unknowns = unknowns[free[unknowns]]
    indptr, rows, values = _free_block((smoothing.indptr, smoothing.rows, smoothing.values),
                                       free)  # fmt: skip
    number = np.cumsum(free) - 1
    pins = number[unknowns]
    last = indptr[1:] - 1  # the diagonal is the last entry of its column (upper CSC)
    if np.any(rows[last[pins]] != pins):
        return None
    is_t = (np.flatnonzero(free) % 4 == 3)
    diagonal = values[last]
    means = [float(np.mean(diagonal[kind])) if kind.any() else 1.0 for kind in (~is_t, is_t)]
    stiffness = np.full(len(pins), max(means))
    pinned = values.copy()
    pinned[last[pins]] += stiffness
    node_of = np.flatnonzero(free) // 4
    every_node = node_order is not None and np.all(node_free.any(axis=1))
    factor = UpperFactor(indptr, rows, pinned, node_of, node_order if every_node else None)
    return GraphCoordinateFactor(factor, (indptr, rows, values), pins, stiffness)


@dataclass(frozen=True)
class GraphCoordinateFactor:
    """``graph_coordinate_factor``: G' = G + Σ_p s_p e_p e_pᵀ over a free mask, factorised.

    Attributes
    ----------
    factor : UpperFactor
        G''s factorisation.
    system : (indptr, rows, values)
        G over the free unknowns (upper-triangular CSC, the free numbering), without pins.
    pins, stiffness : (p,)
        The pinned unknowns (free numbering) and their s_p.
    """

    factor: UpperFactor
    system: tuple[np.ndarray, np.ndarray, np.ndarray]
    pins: np.ndarray
    stiffness: np.ndarray


class LowRankFactor:
    """A handle set's coordinate system over the free unknowns, M = G + w J₀ᵀJ₀, solved around
    the graph's factorisation (``graph_coordinate_factor``: G' = G + Σ_p s_p e_p e_pᵀ) by the
    Sherman–Morrison–Woodbury identity, with W the q rows of J₀ (restricted to the free
    unknowns) and of the pins, C = diag(w, …, w, −s_1, …)::

        M = G' + Wᵀ C W,    M⁻¹ b = z − Y K⁻¹ (W z),   z = G'⁻¹ b,  Y = G'⁻¹ Wᵀ,
        K = C⁻¹ + W Y   (q × q, dense, LU with partial pivoting)

    A new handle set then costs a solve with q columns and a q × q LU instead of a merge of
    its pattern, a symbolic analysis and a factorisation (issue 20: 29–31 handles on the
    horse). ``rows`` (indptr, indices, data): W as CSR (q × size), the ``handle_rows`` handle
    rows first; ``weights`` (q,) C's diagonal. Every solve checks its residual against M
    (applied as G plus the handles' rows, ``_product``) and refines (``solve``); past
    ``_REFINEMENTS`` it solves with ``fallback()`` (a factorisation of M itself) instead, and
    keeps that.
    """

    def __init__(self, graph: GraphCoordinateFactor,
                 rows: tuple[np.ndarray, np.ndarray, np.ndarray], weights: np.ndarray,
                 handle_rows: int,
                 fallback: Callable[[], UpperFactor] | None) -> None:  # fmt: skip
        self.graph = graph
        self.rows = rows
        self.weights = weights
        self.handle_rows = handle_rows
        self._fallback = fallback
        self.direct: UpperFactor | None = None  # the fallback, once used
        self.ok = graph.factor.ok
        if not self.ok:
            return
        size = len(graph.system[0]) - 1
        q = len(weights)
        transposed = np.zeros((q, size))  # Wᵀ's columns as rows: Fortran order of (size, q)
        _scatter_rows(*rows, transposed)
        self.y = graph.factor.solve_block(transposed.T)  # (size, q)
        self.lu = np.empty((q, q))
        _rows_times(*rows, self.y, self.lu)
        self.lu[np.diag_indices_from(self.lu)] += 1.0 / weights
        self.pivots = np.empty(q, dtype=np.int64)
        self.ok = bool(np.all(np.isfinite(self.lu))) and _lu_factor(self.lu, self.pivots)
        # ‖M‖'s scale for the residual test: G's largest entry plus w (Σ_j |J_rj|)².
        values = graph.system[2]
        spread = _largest_row_sum(rows[0], rows[2], handle_rows)
        self._norm = float(np.max(np.abs(values), initial=0.0)) + float(
            np.max(np.abs(weights[:handle_rows]), initial=0.0)) * spread**2  # fmt: skip

    def _product(self, x: np.ndarray) -> np.ndarray:
        """M x (size, k): G x plus the handles' w J₀ᵀ J₀ x."""
        indptr, rows, values = self.graph.system
        out = np.empty((x.shape[1], x.shape[0]))
        for c in range(x.shape[1]):
            symmetric_product(indptr, rows, values, np.ascontiguousarray(x[:, c]), out[c])
        out = np.ascontiguousarray(out.T)
        _add_handle_product(*self.rows, self.weights, self.handle_rows, x, out)
        return out

    def _woodbury(self, rhs: np.ndarray) -> np.ndarray:
        z = self.graph.factor.solve_block(rhs)
        coefficients = np.empty((len(self.weights), z.shape[1]))
        _rows_times(*self.rows, z, coefficients)
        _lu_solve(self.lu, self.pivots, coefficients)
        _subtract_product(z, self.y, coefficients)
        return z

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """X (size, k) with M X = ``rhs`` (size, k); only when ``ok``. The identity's solution
        is refined (x += M⁻¹(b − M x), the same identity) until ‖b − M x‖∞ ≤
        ``_LOW_RANK_ERROR`` (‖M‖ ‖x‖∞ + ‖b‖∞), at most ``_REFINEMENTS`` times: G' is as ill
        conditioned as M (cond ≈ 2e8 on the horse: the smoothness alone holds some R
        directions), and the identity's first solution is off by about 1e-11 relative."""
        rhs = np.ascontiguousarray(rhs, dtype=np.float64)
        if self.direct is None:
            x = self._woodbury(rhs)
            for refinement in range(_REFINEMENTS + 1):
                residual = rhs - self._product(x)
                error = float(np.max(np.abs(residual)))
                scale = self._norm * float(np.max(np.abs(x))) + float(np.max(np.abs(rhs)))
                if not np.isfinite(error):
                    break
                if error <= _LOW_RANK_ERROR * scale:
                    return x
                if refinement < _REFINEMENTS:
                    x = x + self._woodbury(residual)
            if self._fallback is None:  # the caller falls back (``HeldFactor``)
                return np.full(rhs.shape, np.nan)
            self.direct = self._fallback()
        if not self.direct.ok:
            return np.full(rhs.shape, np.nan)
        return self.direct.solve(rhs)


class HeldFactor:
    """The coordinate system over a free mask, M_ff x_f = b_f, solved with a ``LowRankFactor``
    of the whole M (every unknown free: one graph factorisation for every mask) and the held
    unknowns (the columns E of the identity) as constraints Eᵀx = 0::

        x = z − Z λ,   z = M⁻¹ b,   Z = M⁻¹ E,   (Eᵀ Z) λ = Eᵀ z

    — M_ff's solution on the free unknowns, whatever M does on the held ones. A new set of
    held key points then costs a solve with as many columns, not a factorisation of the
    graph's system over its mask. Every solve checks and refines its residual against M_ff as
    ``LowRankFactor`` does; when that fails (M itself singular: fewer soft handles than the
    affine maps need, the held ones fixing the rest) it solves with ``fallback()`` (the mask's
    own factorisation) instead, and keeps that.
    """

    def __init__(self, whole: LowRankFactor, free: np.ndarray,
                 fallback: Callable[[], CoordinateFactor]) -> None:  # fmt: skip
        self.whole = whole
        self.free = free
        self.held = np.flatnonzero(~free)
        self._fallback = fallback
        self.direct: CoordinateFactor | None = None  # the fallback, once used
        self.ok = whole.ok
        if not self.ok:
            self.direct = fallback()
            self.ok = self.direct.ok
            return
        columns = np.zeros((len(free), len(self.held)))
        columns[self.held, np.arange(len(self.held))] = 1.0
        # The identity's solves unrefined: ``solve`` refines the whole answer against M_ff.
        self.z = whole._woodbury(columns) if len(self.held) else columns  # (n, h)
        self.schur = np.ascontiguousarray(self.z[self.held])
        self.pivots = np.empty(len(self.held), dtype=np.int64)
        if not (np.all(np.isfinite(self.schur)) and _lu_factor(self.schur, self.pivots)):
            self.direct = fallback()
            self.ok = self.direct.ok

    def _once(self, rhs: np.ndarray) -> np.ndarray:
        whole = np.zeros((len(self.free), rhs.shape[1]))
        whole[self.free] = rhs
        x = self.whole._woodbury(whole)
        multipliers = np.ascontiguousarray(x[self.held])
        _lu_solve(self.schur, self.pivots, multipliers)
        _subtract_product(x, self.z, multipliers)
        x[self.held] = 0.0
        return x

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """X (size, k) with M_ff X = ``rhs`` (size, k); only when ``ok``."""
        rhs = np.ascontiguousarray(rhs, dtype=np.float64)
        if self.direct is None:
            x = self._once(rhs)
            for refinement in range(_REFINEMENTS + 1):
                residual = rhs - self.whole._product(x)[self.free]
                error = float(np.max(np.abs(residual)))
                scale = self.whole._norm * float(np.max(np.abs(x))) + float(np.max(np.abs(rhs)))
                if not np.isfinite(error):
                    break
                if error <= _LOW_RANK_ERROR * scale:
                    return np.ascontiguousarray(x[self.free])
                if refinement < _REFINEMENTS:
                    x = x + self._once(residual)
            self.direct = self._fallback()
        if not self.direct.ok:
            return np.full(rhs.shape, np.nan)
        return self.direct.solve(rhs)


# The most held unknowns (of a coordinate) a ``HeldFactor`` takes as constraints; beyond, the
# graph's system is factorised over the mask itself (``graph_coordinate_factor``).
LOW_RANK_HELD = 16


# ``LowRankFactor``'s residual bound (relative to ‖M‖ ‖x‖ + ‖b‖; a factorisation's is about
# 1e-17 on the horse) and its most refinements before it falls back to a factorisation.
_LOW_RANK_ERROR = 1e-15
_REFINEMENTS = 2


# Small dense kernels of ``LowRankFactor`` in numba, not numpy/scipy's BLAS and LAPACK: their
# OpenBLAS starts threads for a 33 × 33 LU or an 800 × 33 product, which then spin against the
# solver's own thread on a busy machine (5 ms a solve measured on two shared cores).


@nb.njit(cache=True)
def _largest_row_sum(indptr, data, rows):
    """max over the first ``rows`` rows r of Σ_p |data_p| (CSR), 0 without rows."""
    largest = 0.0
    for r in range(rows):
        total = 0.0
        for p in range(indptr[r], indptr[r + 1]):
            total += abs(data[p])
        largest = max(largest, total)
    return largest


@nb.njit(cache=True)
def _scatter_rows(indptr, indices, data, out):
    """out[r, indices] = data of CSR row r (``out`` zeroed, (q, size))."""
    for r in range(len(indptr) - 1):
        for p in range(indptr[r], indptr[r + 1]):
            out[r, indices[p]] = data[p]


@nb.njit(cache=True)
def _rows_times(indptr, indices, data, x, out):
    """out (q, k) = W x, W the CSR (indptr, indices, data) (q × n), x (n, k)."""
    k = x.shape[1]
    for r in range(len(indptr) - 1):
        for c in range(k):
            acc = 0.0
            for p in range(indptr[r], indptr[r + 1]):
                acc += data[p] * x[indices[p], c]
            out[r, c] = acc


@nb.njit(cache=True)
def _add_handle_product(indptr, indices, data, weights, handle_rows, x, out):
    """out (n, k) += Σ_r<handle_rows w_r W_rᵀ (W_r x)."""
    k = x.shape[1]
    for r in range(handle_rows):
        for c in range(k):
            acc = 0.0
            for p in range(indptr[r], indptr[r + 1]):
                acc += data[p] * x[indices[p], c]
            acc *= weights[r]
            for p in range(indptr[r], indptr[r + 1]):
                out[indices[p], c] += data[p] * acc


@nb.njit(cache=True)
def _coordinate_rows(j_indptr, j_indices, j_data, coordinate, local, number, pins):
    """W as CSR: the coordinate-0 rows (3c) of E_con's Jacobian J (CSR, 12m columns) over the
    free unknowns (``local``: a column's place in its coordinate's numbering, ``number``: its
    place among the free ones or −1), then a row e_p per pin; −1 rows when a coordinate-0
    row touches another coordinate (not ``core.handles``' layout)."""
    h = (len(j_indptr) - 1) // 3
    count = 0
    for c in range(h):
        count += j_indptr[3 * c + 1] - j_indptr[3 * c]
    indptr = np.zeros(h + len(pins) + 1, dtype=np.int64)
    indices = np.empty(count + len(pins), dtype=np.int64)
    data = np.empty(count + len(pins))
    t = 0
    for c in range(h):
        for p in range(j_indptr[3 * c], j_indptr[3 * c + 1]):
            if coordinate[j_indices[p]] != 0:
                indptr[0] = -1
                return indptr, indices, data
            column = number[local[j_indices[p]]]
            if column >= 0:  # entries on held unknowns leave M's free block
                indices[t] = column
                data[t] = j_data[p]
                t += 1
        indptr[c + 1] = t
    for e in range(len(pins)):
        indices[t] = pins[e]
        data[t] = 1.0
        t += 1
        indptr[h + e + 1] = t
    return indptr, indices[:t], data[:t]


@nb.njit(cache=True)
def _lu_factor(a, pivots):
    """A = P L U in place (partial pivoting, row swaps recorded in ``pivots``, as LAPACK's
    getrf); False for a zero pivot."""
    q = a.shape[0]
    for k in range(q):
        best = k
        for i in range(k + 1, q):
            if abs(a[i, k]) > abs(a[best, k]):
                best = i
        pivots[k] = best
        if a[best, k] == 0.0:
            return False
        if best != k:
            for j in range(q):
                a[k, j], a[best, j] = a[best, j], a[k, j]
        inverse = 1.0 / a[k, k]
        for i in range(k + 1, q):
            a[i, k] *= inverse
            factor = a[i, k]
            if factor != 0.0:
                for j in range(k + 1, q):
                    a[i, j] -= factor * a[k, j]
    return True


@nb.njit(cache=True)
def _lu_solve(lu, pivots, b):
    """b (q, k) ← A⁻¹ b with ``_lu_factor``'s factors."""
    q, k = b.shape
    for i in range(q):
        p = pivots[i]
        if p != i:
            for c in range(k):
                b[i, c], b[p, c] = b[p, c], b[i, c]
    for c in range(k):
        for i in range(q):
            acc = b[i, c]
            for j in range(i):
                acc -= lu[i, j] * b[j, c]
            b[i, c] = acc
        for i in range(q - 1, -1, -1):
            acc = b[i, c]
            for j in range(i + 1, q):
                acc -= lu[i, j] * b[j, c]
            b[i, c] = acc / lu[i, i]


@nb.njit(cache=True)
def _subtract_product(z, y, c):
    """z (n, k) −= y (n, q) c (q, k), each sum in order of q."""
    n, k = z.shape
    q = y.shape[1]
    for i in range(n):
        for col in range(k):
            acc = 0.0
            for j in range(q):
                acc += y[i, j] * c[j, col]
            z[i, col] -= acc


def low_rank_factor(
    graph: GraphCoordinateFactor, free: np.ndarray, jacobian: sp.spmatrix, weight: float,
    fallback: Callable[[], UpperFactor] | None,
) -> LowRankFactor | None:  # fmt: skip
    """The ``LowRankFactor`` of a handle set (E_con's Jacobian ``jacobian`` (3h, 12m), its Gram
    weight ``weight``) over ``free`` (4m,) around the graph's factor ``graph``
    (``graph_coordinate_factor``); ``fallback`` makes the factorisation of the handle set's
    own system. None beyond ``LOW_RANK_ROWS`` rows."""
    jacobian = sp.csr_matrix(jacobian)
    h = jacobian.shape[0] // 3
    if h + len(graph.pins) > LOW_RANK_ROWS:
        return None
    if not jacobian.has_canonical_format:  # a column twice in a row would count once in W
        jacobian = jacobian.copy()
        jacobian.sum_duplicates()
    m = jacobian.shape[1] // 12
    coordinate, local = _coordinate_index(m)
    number = np.full(4 * m, -1, dtype=np.int64)
    number[free] = np.arange(int(np.count_nonzero(free)))
    rows = _coordinate_rows(jacobian.indptr.astype(np.int64), jacobian.indices.astype(np.int64),
                            jacobian.data, coordinate, local, number, graph.pins)  # fmt: skip
    if rows[0][0] < 0:  # core.handles' layout: row 3c + a, coordinate a
        raise ValueError("a soft handle's coordinate-0 row touches another coordinate")
    weights = np.r_[np.full(h, weight), -graph.stiffness]
    return LowRankFactor(graph, rows, weights, h, fallback)


CoordinateFactor = UpperFactor | LowRankFactor | HeldFactor


def _whole_step(
    matrix: sp.csc_matrix, gradient: np.ndarray, eliminated: np.ndarray
) -> np.ndarray | None:
    """The same step solved as one system over all free unknowns (any ``eliminated``)."""
    free = np.flatnonzero(~eliminated)
    reduced = sp.triu(matrix[free][:, free]).tocsc()
    try:
        solved = qdldl.Solver(reduced, upper=True).solve(-gradient[free])
    except (ValueError, RuntimeError):
        return None
    step = np.zeros(len(gradient))
    step[free] = solved
    return step
