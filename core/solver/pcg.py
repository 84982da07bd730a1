"""Conjugate gradients on JᵀJ + μD, preconditioned by a kept factorisation.

After the first Gauss–Newton step of a solve, the matrix changes little from one iterate to the
next: only the 9×9 R blocks of E_rot depend on x. ``gauss_newton`` therefore solves the later
steps' systems (JᵀJ(x_k) + μD) d = −Jᵀf by conjugate gradients with the factor made at the
solve's first iterate as the preconditioner M: a few triangular solves and matrix products
instead of a numeric factorisation. The first iterate, M⁻¹b, is the classic chord step; the
further iterations make the step exact to the tolerance, so the end point is as accurate as with
a fresh factorisation. When the factor has gone stale (the iterations do not reach the tolerance),
``gauss_newton`` refactorises.
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np


@nb.njit(cache=True)
def symmetric_product(indptr, indices, data, v, out):
    """out = A v for the symmetric A whose upper triangle is the CSC (indptr, indices, data)."""
    out[:] = 0.0
    for j in range(len(indptr) - 1):
        vj = v[j]
        acc = 0.0
        # Unsigned indices: no negative-index wrap-around test per access (20 % faster).
        for p in range(np.uint64(indptr[j]), np.uint64(indptr[j + 1])):
            i = np.uint64(indices[p])
            a = data[p]
            out[i] += a * vj
            if i != j:
                acc += a * v[i]
        out[j] += acc


@nb.njit(cache=True)
def _dot(a, b):
    """a·b serially (no threaded BLAS dot: see ``energy.sum_of_squares``)."""
    total = 0.0
    for k in range(len(a)):
        total += a[k] * b[k]
    return total


def preconditioned_cg(
    multiply: Callable[[np.ndarray], np.ndarray],
    precondition: Callable[[np.ndarray], np.ndarray],
    rhs: np.ndarray,
    tolerance: float,
    max_iterations: int,
    enough: float = 0.0,
) -> tuple[np.ndarray | None, int]:
    """Solve A d = rhs (A symmetric positive definite) by preconditioned conjugate gradients
    from d = 0, until ‖A d − rhs‖₂ ≤ ``tolerance`` ‖rhs‖₂ or ‖A d − rhs‖_∞ ≤ ``enough`` (an
    absolute residual below which more accuracy is of no use to the caller).

    ``multiply(v)`` is A v, ``precondition(r)`` is M⁻¹ r. Returns (d, iterations), or
    (None, iterations) when the tolerance is not reached within ``max_iterations`` or a
    curvature p·Ap is not positive (then the preconditioner no longer fits A).
    """
    goal = tolerance * np.sqrt(_dot(rhs, rhs))
    step = np.zeros_like(rhs)
    if goal == 0.0:
        return step, 0
    residual = rhs.copy()
    z = precondition(residual)
    direction = z.copy()
    rz = _dot(residual, z)
    for iteration in range(1, max_iterations + 1):
        product = multiply(direction)
        curvature = _dot(direction, product)
        if not curvature > 0.0:
            return None, iteration
        alpha = rz / curvature
        step += alpha * direction
        residual -= alpha * product
        if np.sqrt(_dot(residual, residual)) <= goal or np.max(np.abs(residual)) <= enough:
            return step, iteration
        z = precondition(residual)
        rz_next = _dot(residual, z)
        direction = z + (rz_next / rz) * direction
        rz = rz_next
    return None, max_iterations
