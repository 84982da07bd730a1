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

import numpy as np
import qdldl
import scipy.sparse as sp
from edgedeform.core.solver.energy import identity_transforms


def rotation_smoothing(
    a_reg: sp.spmatrix, edges: np.ndarray, m: int, smoothness: float, pull: float
) -> tuple[sp.csc_matrix, float]:
    """The s Σ_(i,l) ‖R_i − R_l‖² + p Σ_i ‖R_i‖² matrix (12m, 12m) and p.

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
    return laplacian, p


def linear_start(
    x: np.ndarray,
    eliminated: np.ndarray,
    a_lin: sp.spmatrix,
    b_lin: np.ndarray,
    smoothing: tuple[sp.csc_matrix, float],
) -> np.ndarray | None:
    """The minimiser of the linear part plus ``smoothing`` over the free unknowns, with every
    R_i snapped to its nearest rotation (SVD, det = +1); None when that system cannot be solved.

    ``x`` (12m,) carries the constraint values; ``eliminated`` (12m,) bool the held unknowns;
    the linear part is ½ xᵀ a_lin x − b_linᵀ x (up to a constant).
    """
    x = np.array(x, dtype=np.float64)
    laplacian, p = smoothing
    m = len(x) // 12
    matrix = (a_lin + laplacian).tocsc()
    gradient = a_lin @ x - b_lin + laplacian @ x - p * identity_transforms(m)
    coordinates = _coordinate_unknowns(m)
    held = eliminated[coordinates]
    if np.array_equal(held[0], held[1]) and np.array_equal(held[0], held[2]):
        step = _coordinate_step(matrix, gradient, coordinates, ~held[0])
    else:  # a mask that holds one coordinate of a node and not another: the whole system
        step = _whole_step(matrix, gradient, eliminated)
    if step is None or not np.all(np.isfinite(step)):
        return None
    linear = x + step
    blocks = linear.reshape(-1, 12)
    u, _, vt = np.linalg.svd(blocks[:, :9].reshape(-1, 3, 3))
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1.0
    blocks[:, :9] = (u @ vt).reshape(-1, 9)
    linear[eliminated] = x[eliminated]
    return linear


def _coordinate_unknowns(m: int) -> np.ndarray:
    """(3, 4m) the unknowns of coordinate a: row a of every R_i and T_i[a], node by node."""
    base = 12 * np.arange(m)[:, None]
    return np.stack([np.concatenate([base + 3 * a + np.arange(3), base + 9 + a], axis=1).ravel()
                     for a in range(3)])  # fmt: skip


def _coordinate_step(
    matrix: sp.csc_matrix, gradient: np.ndarray, coordinates: np.ndarray, free: np.ndarray
) -> np.ndarray | None:
    """The step (12m,) of the system ``matrix`` step = −``gradient`` over the free unknowns,
    solved as the three coordinate systems (one matrix: coordinate 0's) with ``free`` (4m,)
    the free unknowns of every coordinate. None when it cannot be factorised."""
    own = coordinates[0][free]
    reduced = sp.triu(matrix[own][:, own]).tocsc()
    try:
        solver = qdldl.Solver(reduced, upper=True)
    except (ValueError, RuntimeError):
        return None
    step = np.zeros(len(gradient))
    for unknowns in coordinates:
        chosen = unknowns[free]
        step[chosen] = solver.solve(-gradient[chosen])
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
