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
"""

from __future__ import annotations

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
    system: tuple[np.ndarray, np.ndarray, np.ndarray],
    factors: dict[bytes, UpperFactor] | None = None,
) -> np.ndarray | None:
    """The minimiser of the linear part plus ``smoothing`` over the free unknowns, with every
    R_i snapped to its nearest rotation (SVD, det = +1); None when that system cannot be solved.

    ``x`` (12m,) carries the constraint values; ``eliminated`` (12m,) bool the held unknowns;
    the linear part is ½ xᵀ A x − b_linᵀ x (up to a constant), A the matrix whose upper triangle
    ``pattern.base_data`` holds (``JtJPattern``: E_reg and E_con); ``system`` is coordinate 0's
    block of A + laplacian (``coordinate_system``). ``factors``, optional: the factorisations
    of ``system`` over the free unknowns, by mask (``free.tobytes()``), kept for the next call
    with the same ``system`` (its owner empties it when ``system`` changes); a mask found there
    costs no factorisation, and gives the same bytes as a new one.
    """
    x = np.array(x, dtype=np.float64)
    m = len(x) // 12
    gradient = np.empty(len(x))
    symmetric_product(pattern.indptr, pattern.indices, pattern.base_data, x, gradient)
    gradient += smoothing.laplacian @ x - b_lin - smoothing.pull * identity_transforms(m)
    coordinates = _coordinate_unknowns(m)
    held = eliminated[coordinates]
    if np.array_equal(held[0], held[1]) and np.array_equal(held[0], held[2]):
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
        indptr, rows, values = system
        cols = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
        keep = free[rows] & free[cols]
        number = np.cumsum(free) - 1
        size = int(np.count_nonzero(free))
        kept_cols = number[cols[keep]]
        # Still in CSC order (the numbering keeps the order): no conversion, no sort.
        # The direct CHOLMOD orders node by node (4 unknowns of a coordinate a node), in the
        # handle set's node order when no node is held whole.
        node_of = np.flatnonzero(free) // 4
        every_node = node_order is not None and np.all(free.reshape(-1, 4).any(axis=1))
        factor = UpperFactor(np.searchsorted(kept_cols, np.arange(size + 1)),
                             number[rows[keep]], values[keep], node_of,
                             node_order if every_node else None)  # fmt: skip
        if factors is not None:
            if len(factors) >= _FACTORS_KEPT:  # the oldest mask goes (insertion order)
                del factors[next(iter(factors))]
            factors[key] = factor
    if not factor.ok:
        return None
    chosen = coordinates[:, free]  # (3, size)
    solution = factor.solve(-gradient[chosen].T)
    step = np.zeros(len(gradient))
    step[chosen] = solution.T
    return step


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
