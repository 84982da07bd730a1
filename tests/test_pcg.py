"""Conjugate gradients preconditioned by a kept factor (core.solver.pcg), against dense solves."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from edgedeform.core.solver.pcg import preconditioned_cg, symmetric_product


def _spd(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.standard_normal((n, n))
    return q @ q.T + n * np.eye(n), rng


def test_symmetric_product_of_the_upper_triangle_is_the_full_product():
    matrix, rng = _spd(30, 0)
    matrix[np.abs(matrix) < 5.0] = 0.0  # sparse, still symmetric
    upper = sp.csc_matrix(np.triu(matrix))
    upper.sort_indices()
    v = rng.standard_normal(30)
    out = np.empty(30)
    symmetric_product(upper.indptr, upper.indices, upper.data, v, out)
    np.testing.assert_allclose(out, matrix @ v, rtol=1e-13, atol=1e-12)


def test_cg_with_a_nearby_factor_reaches_the_tolerance():
    matrix, rng = _spd(40, 1)
    nearby = matrix + 0.05 * np.diag(np.diag(matrix)) * rng.uniform(-1, 1, 40)
    inverse = np.linalg.inv(nearby)
    rhs = rng.standard_normal(40)
    exact = np.linalg.solve(matrix, rhs)
    for tolerance in (1e-2, 1e-8):
        step, used = preconditioned_cg(
            lambda v: matrix @ v, lambda r: inverse @ r, rhs, tolerance, 40
        )
        assert step is not None and used >= 1
        assert np.linalg.norm(matrix @ step - rhs) <= tolerance * np.linalg.norm(rhs)
        assert np.linalg.norm(step - exact) <= 1e3 * tolerance * np.linalg.norm(exact)
    # With the exact factor, one iteration solves the system.
    exact_inverse = np.linalg.inv(matrix)
    step, used = preconditioned_cg(
        lambda v: matrix @ v, lambda r: exact_inverse @ r, rhs, 1e-10, 5
    )
    assert used == 1 and np.allclose(step, exact, rtol=1e-9)


def test_cg_gives_up_or_stops_when_enough():
    matrix, rng = _spd(40, 2)
    rhs = rng.standard_normal(40)
    identity = lambda r: r.copy()  # noqa: E731 - a poor preconditioner
    step, used = preconditioned_cg(lambda v: matrix @ v, identity, rhs, 1e-12, 2)
    assert step is None and used == 2
    # An absolute residual that is good enough ends it early.
    first, _ = preconditioned_cg(lambda v: matrix @ v, identity, rhs, 1e-12, 1, enough=np.inf)
    assert first is not None
    np.testing.assert_allclose(first, (rhs @ rhs) / (rhs @ matrix @ rhs) * rhs)
    # A matrix that is not positive definite is caught (curvature ≤ 0).
    step, _ = preconditioned_cg(lambda v: -(matrix @ v), identity, rhs, 1e-8, 10)
    assert step is None
    # A zero right-hand side is solved by zero without iterating.
    step, used = preconditioned_cg(lambda v: matrix @ v, identity, np.zeros(40), 1e-8, 10)
    assert used == 0 and not step.any()
