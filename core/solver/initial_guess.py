"""The cold-start initial guess: the linear part of F plus smoothness, snapped to rotations.

Gauss–Newton from the identity stalls in a false minimum when the constraints turn parts by
more than about 140°. Instead, solve the linear part of F (E_reg and E_con) plus a smoothness
term that asks neighbouring nodes for equal matrices and a faint pull towards the identity
(which only keeps the system regular)::

    w_reg E_reg + w_con E_con + s Σ_(i,l) ‖R_i − R_l‖² + p Σ_i ‖R_i − I‖²

and snap its R_i to the nearest rotations (SVD). A rigid motion is then found exactly, also for
nodes whose neighbours lie on a line (E_reg leaves their rotation about that line open; the
smoothness term copies it from their neighbours).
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
    free = np.flatnonzero(~eliminated)
    laplacian, p = smoothing
    m = len(x) // 12
    matrix = (a_lin + laplacian).tocsc()
    gradient = a_lin @ x - b_lin + laplacian @ x - p * identity_transforms(m)
    reduced = sp.triu(matrix[free][:, free]).tocsc()
    try:
        step = qdldl.Solver(reduced, upper=True).solve(-gradient[free])
    except (ValueError, RuntimeError):
        return None
    if not np.all(np.isfinite(step)):
        return None
    linear = x.copy()
    linear[free] += step
    blocks = linear.reshape(-1, 12)
    u, _, vt = np.linalg.svd(blocks[:, :9].reshape(-1, 3, 3))
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1.0
    blocks[:, :9] = (u @ vt).reshape(-1, 9)
    linear[eliminated] = x[eliminated]
    return linear
