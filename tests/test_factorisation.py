"""The factorisation backends (core.solver.pattern): CHOLMOD's supernodal Cholesky and qdldl's
LDLᵀ solve the solver's own systems alike (against a dense solve and each other), each is
deterministic, and qdldl takes over when cvxopt is missing."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import bumpy_sphere
from edgedeform.core.solver import GraphSolver, identity_transforms
from edgedeform.core.solver import gauss_newton as gn
from edgedeform.core.solver import pattern as pattern_module
from edgedeform.core.solver.pattern import Factorisation
from test_solver import _graph, _tiny_problem

pytest.importorskip("cvxopt")


def _system(solver, x, eliminated, mu=1e-6):
    """The damped Gauss–Newton system as ``gauss_newton`` builds it: (data (nnz,), rhs (n,))."""
    held, held_diagonal, free_diagonal, weight = solver.pattern.mask_data(
        eliminated, gn._DAMPING_WEIGHT
    )
    data = solver.matrix(x)
    data[held] = 0.0
    data[held_diagonal] = 1.0
    data[free_diagonal] += mu * np.mean(data[solver.pattern.diag_positions]) * weight
    gradient = solver.gradient(x)
    gradient[eliminated] = 0.0
    return data, -gradient


def _dense(solver, data):
    n = solver.pattern.n
    upper = sp.csc_matrix((data, solver.pattern.indices, solver.pattern.indptr), shape=(n, n))
    upper = upper.toarray()
    return upper + upper.T - np.diag(np.diag(upper))


def _sphere(nodes=40):
    positions, edges, scale = _graph(bumpy_sphere(2), nodes)
    solver = GraphSolver(positions, edges, scale=scale)
    moved = np.array([3, 20])
    x0, mask = solver.apply_constraints(
        identity_transforms(nodes), np.arange(0, nodes, 7), moved,
        positions[moved] + [[0.5, 0.2, 0.0], [-0.3, 0.4, 0.6]],
    )  # fmt: skip
    rng = np.random.default_rng(1)
    return solver, x0 + 0.05 * rng.standard_normal(x0.shape) * ~mask, mask


@pytest.mark.parametrize("problem", ["sphere", "soft handles"])
def test_backends_solve_the_solver_system_alike(problem):
    if problem == "sphere":
        solver, x, mask = _sphere()
    else:
        solver, x, _ = _tiny_problem()
        mask = np.zeros(x.shape, dtype=bool)
    data, rhs = _system(solver, x, mask)
    reference = np.linalg.solve(_dense(solver, data), rhs)
    steps = {}
    for backend in ("cholmod", "qdldl"):
        factorisation = Factorisation(solver.pattern, backend)
        steps[backend] = factorisation.factor_and_solve(data, rhs)
        scale = np.max(np.abs(reference))
        assert np.max(np.abs(steps[backend] - reference)) <= 1e-10 * scale
        # A solve with the kept factor is the same solve.
        np.testing.assert_array_equal(factorisation.solve(rhs), steps[backend])
    difference = np.max(np.abs(steps["cholmod"] - steps["qdldl"]))
    assert difference <= 1e-12 * np.max(np.abs(steps["qdldl"]))


def test_cholmod_is_deterministic_and_refactorises_with_the_kept_analysis():
    solver, x, mask = _sphere()
    data, rhs = _system(solver, x, mask)
    other, _ = _system(solver, 1.1 * x, mask, mu=1e-3)
    first = Factorisation(solver.pattern, "cholmod").factor_and_solve(data, rhs)
    factorisation = Factorisation(solver.pattern, "cholmod")
    factorisation.factor_and_solve(other, rhs)
    again = factorisation.factor_and_solve(data, rhs)  # numeric only, on the kept analysis
    assert first.tobytes() == again.tobytes()
    # A matrix that is not positive definite fails (None); the next one succeeds again.
    assert factorisation.factor_and_solve(-data, rhs) is None
    assert factorisation.factor_and_solve(data, rhs).tobytes() == first.tobytes()


def test_whole_solves_agree_and_repeat_bit_for_bit():
    results = {}
    for backend in ("cholmod", "qdldl", "cholmod"):
        solver, x0, mask = _sphere()
        solver.factorisation = Factorisation(solver.pattern, backend)
        x, stats = solver.solve(x0, mask)
        assert stats.stop_reason in ("converged", "stationary")
        if backend in results:
            assert x.tobytes() == results[backend].tobytes()
        results[backend] = x
    np.testing.assert_allclose(results["cholmod"], results["qdldl"], rtol=0, atol=1e-9)


def test_qdldl_takes_over_without_cvxopt(monkeypatch):
    assert pattern_module.available_backends()[0] == "cholmod"
    monkeypatch.setattr(pattern_module, "_cholmod", None)
    assert pattern_module.available_backends() == ("qdldl",)
    solver, x0, mask = _sphere()
    assert solver.factorisation.backend == "qdldl"
    with pytest.raises(ValueError):
        Factorisation(solver.pattern, "cholmod")
    x, stats = solver.solve(x0, mask)
    assert stats.factorisations >= 1 and np.all(np.isfinite(x))


def _soft_sphere(nodes=60, handles=3):
    """A graph with a few soft handles (their nodes' R blocks stay in S) and a fixed node."""
    positions, edges, scale = _graph(bumpy_sphere(2), nodes)
    solver = GraphSolver(positions, edges, scale=scale)
    rng = np.random.default_rng(7)
    chosen = rng.choice(nodes, size=(handles, 2), replace=False)
    points = positions[chosen].mean(axis=1)
    solver.set_soft_handles(points, chosen, np.full((handles, 2), 0.5))
    solver.set_handle_targets(points + 0.05 * scale)
    x0, mask = solver.apply_constraints(identity_transforms(nodes), [0], [], np.empty((0, 3)))
    return solver, x0 + 0.05 * rng.standard_normal(x0.shape) * ~mask, mask


@pytest.mark.parametrize("case", ["hard constraints", "a few soft handles", "many soft handles"])
def test_the_r_block_elimination_solves_the_whole_system(case):
    """The R blocks eliminated densely around a sparse factorisation of the rest (S) solve the
    whole system, against a dense solve: every node's R eliminated (S = every T), the nodes
    tied by soft handles kept, or (handles tying most nodes) nothing eliminated."""
    if case == "hard constraints":
        solver, x, mask = _sphere()
    elif case == "a few soft handles":
        solver, x, mask = _soft_sphere()
    else:
        solver, x, mask = _soft_sphere(nodes=40, handles=20)
    elimination = solver.pattern.elimination
    m = solver.m
    coupled = np.unique(solver.handles.nodes) if solver.handles is not None else []
    expected = {"hard constraints": m, "a few soft handles": m - len(coupled),
                "many soft handles": 0}[case]  # fmt: skip
    assert elimination.ne == expected
    assert elimination.nk == 12 * m - 9 * expected
    data, rhs = _system(solver, x, mask)
    reference = np.linalg.solve(_dense(solver, data), rhs)
    for backend in ("cholmod", "qdldl"):
        step = Factorisation(solver.pattern, backend).factor_and_solve(data, rhs)
        assert np.max(np.abs(step - reference)) <= 1e-10 * np.max(np.abs(reference))


def test_nothing_eliminated_shortcut_gives_the_general_maps():
    """When soft handles tie most nodes' R together, the shortcut's index maps (S = the whole
    pattern) are the general construction's, array for array and dtype for dtype."""
    from edgedeform.core.solver.elimination import RBlockElimination

    solver, _, _ = _soft_sphere(nodes=40, handles=20)
    fast = RBlockElimination(solver.pattern)
    general = RBlockElimination(solver.pattern, shortcut=False)
    assert fast.ne == general.ne == 0
    names = ("kept", "block_unknowns", "d_positions", "coupled_columns", "column_ptr", "b_ptr",
             "b_positions", "pair_ptr", "pair_positions", "s_indices", "s_indptr",
             "s_entry_col", "c_source", "c_target")  # fmt: skip
    for name in names:
        a, b = getattr(fast, name), getattr(general, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert (fast.n, fast.nk) == (general.n, general.nk)


@pytest.mark.parametrize("problem", ["sphere", "soft handles"])
def test_pattern_by_one_sort_is_scipys_csc_pattern(problem):
    """JᵀJ's pattern, built by one sort of (column, row) keys, is the CSC pattern scipy makes
    of the same entries (E_reg [+ E_con], every R block, the diagonal; upper triangle), with
    the same index dtype, and its data starts as the linear part's upper triangle."""
    solver = _sphere()[0] if problem == "sphere" else _soft_sphere()[0]
    pattern, m = solver.pattern, solver.m
    n = 12 * m
    node = np.repeat(np.arange(m), 81)
    rows = 12 * node + np.tile(np.repeat(np.arange(9), 9), m)
    cols = 12 * node + np.tile(np.tile(np.arange(9), 9), m)
    upper = sp.triu(solver.a_lin).tocoo()
    rows = np.concatenate([upper.row, rows, np.arange(n)])
    cols = np.concatenate([upper.col, cols, np.arange(n)])
    keep = rows <= cols
    expected = sp.csc_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(n, n))
    expected.sum_duplicates()
    expected.sort_indices()
    for name in ("indptr", "indices"):
        got, want = getattr(pattern, name), getattr(expected, name)
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    base = sp.csc_matrix((pattern.base_data, pattern.indices, pattern.indptr), shape=(n, n))
    np.testing.assert_array_equal(base.toarray(), sp.triu(solver.a_lin).toarray())


def _assert_same_pattern(got, want, exact_data=True):
    """Two ``JtJPattern``s: the same structure and maps, array for array and dtype for dtype,
    and the same data (to round-off unless ``exact_data``)."""
    for name in ("indptr", "indices", "entry_row", "entry_col", "rot_positions",
                 "diag_positions"):  # fmt: skip
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    if exact_data:
        np.testing.assert_array_equal(got.base_data, want.base_data)
    else:
        np.testing.assert_allclose(got.base_data, want.base_data, rtol=1e-13,
                                   atol=1e-13 * np.max(np.abs(want.base_data)))  # fmt: skip


@pytest.mark.parametrize("case", ["vertex handles", "vertex and surface handles", "many"])
def test_a_handle_set_added_to_the_graph_pattern_is_the_freshly_built_pattern(case):
    """A soft-handle set's pattern is the graph's (kept from the constructor) with E_con's
    entries merged in (``JtJPattern.with_gram``, no sort of the graph's entries): the same
    structure, maps and data as a pattern built from scratch of a_lin = A_reg + w J_conᵀJ_con
    (scipy's product), also for surface-point handles (3K nodes each) and for handles that
    tie most of the graph; and removing the handles gives the graph's pattern back."""
    from edgedeform.core.solver.pattern import JtJPattern

    nodes = 40 if case == "many" else 60
    solver, _, _ = _soft_sphere(nodes=nodes, handles=20 if case == "many" else 3)
    if case == "vertex and surface handles":
        rng = np.random.default_rng(5)
        chosen = rng.choice(nodes, size=(4, 2), replace=False)
        points = solver.to_world(solver.positions[chosen].mean(axis=1))
        entry_nodes = rng.choice(nodes, size=(2, 6))
        entry_points = solver.to_world(solver.positions[entry_nodes])
        solver.set_soft_handles(points, chosen, np.full((4, 2), 0.5),
                                surface=(entry_points, entry_nodes, np.full((2, 6), 1 / 6)))
    fresh = JtJPattern(solver.a_lin, solver.m)
    assert len(fresh.indices) > len(solver._graph_pattern.indices)  # E_con adds entries
    _assert_same_pattern(solver.pattern, fresh, exact_data=False)
    solver.set_soft_handles(None)
    _assert_same_pattern(solver.pattern, JtJPattern(solver.a_reg, solver.m))


def test_solve_upper_backends_agree_with_a_dense_solve(monkeypatch):
    """``solve_upper`` (the linear start's one-off factorisation, several right-hand sides)
    solves an SPD system given by its upper triangle, with CHOLMOD (None for a matrix that is
    not positive definite) and with qdldl."""
    from edgedeform.core.solver.pattern import solve_upper

    rng = np.random.default_rng(2)
    a = sp.random(30, 30, density=0.15, random_state=rng)
    full = (a @ a.T + sp.eye(30)).toarray()
    upper = sp.csc_matrix(np.triu(full))
    rhs = rng.standard_normal((30, 3))
    reference = np.linalg.solve(full, rhs)
    got = solve_upper(upper.indptr, upper.indices, upper.data, rhs)
    np.testing.assert_allclose(got, reference, rtol=1e-10, atol=1e-12)
    assert solve_upper(upper.indptr, upper.indices, -upper.data, rhs) is None  # not SPD
    monkeypatch.setattr(pattern_module, "_cholmod", None)  # qdldl's LDLᵀ
    got = solve_upper(upper.indptr, upper.indices, upper.data, rhs)
    np.testing.assert_allclose(got, reference, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("backend", ["cholmod", "qdldl"])
def test_a_solve_without_eliminated_blocks_skips_the_block_passes_bit_for_bit(backend):
    """With nothing eliminated (soft handles tying most nodes), ``Factorisation`` hands the
    matrix and right-hand side to the backend directly; the result has the same bytes as the
    R-block passes around it (``reduce``, ``forward``, ``backward``) give."""
    solver, x, mask = _soft_sphere(nodes=40, handles=20)
    data, rhs = _system(solver, x, mask)
    factorisation = Factorisation(solver.pattern, backend)
    assert factorisation.elimination.ne == 0
    step = factorisation.factor_and_solve(data, rhs)
    elimination = factorisation.elimination
    lower, w = elimination.blocks()
    reference = Factorisation(solver.pattern, backend)
    s_data = elimination.reduce(data, lower, w)
    np.testing.assert_array_equal(s_data, data)
    assert reference.factor_and_solve(s_data, rhs) is not None
    y, reduced = elimination.forward(rhs, lower, w)
    if backend == "cholmod" and reference._direct is not None:
        kept = reference._direct.solve(reduced)
    elif backend == "cholmod":
        solution = pattern_module._cvx_matrix(reduced)
        pattern_module._cholmod.solve(reference._symbolic, solution)
        kept = np.array(solution).ravel()
    else:
        kept = reference.solver.solve(reduced)
    np.testing.assert_array_equal(step, elimination.backward(y, kept, lower, w))


def test_a_gram_of_rows_with_a_repeated_column_is_the_product():
    """``add_gram`` of a Jacobian whose rows name a column twice (not summed yet) and in any
    order adds JᵀJ exactly as scipy's product of the summed matrix does."""
    from edgedeform.core.solver.pattern import JtJPattern

    rng = np.random.default_rng(6)
    n, m = 24, 2
    cols = rng.integers(0, n, size=30)
    cols[1] = cols[0]  # row 0 names a column twice
    # Built from its arrays, so the repeat and the order stay (a COO conversion sums them).
    jacobian = sp.csr_matrix((rng.standard_normal(30), cols, np.arange(0, 31, 6)), shape=(5, n))
    assert not jacobian.has_canonical_format
    base = JtJPattern(sp.csc_matrix((n, n)), m)
    merged = base.with_gram(jacobian, 2.0)
    summed = jacobian.copy()
    summed.sum_duplicates()
    want = np.triu((2.0 * summed.T @ summed).toarray())
    got = sp.csc_matrix((merged.base_data, merged.indices, merged.indptr), shape=(n, n))
    np.testing.assert_allclose(got.toarray(), want, rtol=1e-13, atol=1e-13)


def test_direct_cholmod_is_found_and_checked():
    """Where cvxopt is installed, CHOLMOD is reached directly (``core.solver.cholmod``) and the
    ``cholmod_common`` layout it writes is where the defaults say; the backend uses it."""
    from edgedeform.core.solver import cholmod

    assert cholmod.available() and cholmod._layout_holds(cholmod._LIBRARY)
    assert pattern_module._DIRECT
    solver, x, mask = _sphere()
    data, rhs = _system(solver, x, mask)
    factorisation = Factorisation(solver.pattern, "cholmod")
    assert factorisation.factor_and_solve(data, rhs) is not None
    assert factorisation._direct is not None and factorisation._symbolic is None


@pytest.mark.parametrize("case", ["hard constraints", "many soft handles"])
def test_direct_cholmod_equals_cvxopt_without_a_given_ordering(monkeypatch, case):
    """Without an ordering of its own (CHOLMOD's AMD), the direct call factorises and solves
    with the same bytes as cvxopt's interface to the same library; with the node ordering
    (nothing eliminated: soft handles tie most nodes) it solves the system to round-off."""
    solver, x, mask = _sphere() if case == "hard constraints" else _soft_sphere(40, 20)
    data, rhs = _system(solver, x, mask)
    direct = Factorisation(solver.pattern, "cholmod")
    step = direct.factor_and_solve(data, rhs)
    again = direct.factor_and_solve(data, 2.0 * rhs)  # a refactorisation, the analysis kept
    monkeypatch.setattr(pattern_module, "_DIRECT", False)
    through_cvxopt = Factorisation(solver.pattern, "cholmod")
    expected = through_cvxopt.factor_and_solve(data, rhs)
    assert through_cvxopt._direct is None and through_cvxopt._symbolic is not None
    if case == "hard constraints":
        assert step.tobytes() == expected.tobytes()
        assert again.tobytes() == through_cvxopt.factor_and_solve(data, 2.0 * rhs).tobytes()
    else:
        reference = np.linalg.solve(_dense(solver, data), rhs)
        scale = np.max(np.abs(reference))
        assert np.max(np.abs(step - reference)) <= 1e-10 * scale
        assert np.max(np.abs(step - expected)) <= 1e-10 * scale
        np.testing.assert_allclose(again, 2.0 * step, rtol=0, atol=1e-10 * scale)


def test_direct_cholmod_reports_a_matrix_that_is_not_positive_definite():
    """A matrix with a negative pivot fails the factorisation (False), and the same factor
    then factorises a positive definite matrix of the pattern again."""
    from edgedeform.core.solver.cholmod import DirectFactor

    rng = np.random.default_rng(3)
    a = sp.random(40, 40, density=0.1, random_state=rng)
    full = (a @ a.T + sp.eye(40)).toarray()
    upper = sp.csc_matrix(np.triu(full))
    factor = DirectFactor(upper.indptr, upper.indices)
    bad = upper.data.copy()
    bad[upper.indptr[1:] - 1] *= -1.0  # every diagonal entry negative
    assert not factor.factorize(bad)
    assert factor.factorize(upper.data)
    rhs = rng.standard_normal((40, 2))
    np.testing.assert_allclose(factor.solve(rhs), np.linalg.solve(full, rhs), atol=1e-12)


def test_the_node_ordering_keeps_nodes_together_and_follows_amd_on_the_node_graph():
    """``node_ordering``: a permutation that lists each node's unknowns together in their own
    order, the nodes in the order AMD gives their graph (built here by brute force)."""
    from edgedeform.core.solver import cholmod
    from edgedeform.core.solver.pattern import node_ordering

    solver, _, _ = _soft_sphere(nodes=40, handles=20)
    pattern = solver.pattern
    node_of = np.arange(pattern.n) // 12
    perm = node_ordering(pattern.indptr, pattern.indices, node_of)
    assert np.array_equal(np.sort(perm), np.arange(pattern.n))
    blocks = perm.reshape(-1, 12)
    assert np.all(blocks == blocks[:, :1] + np.arange(12))  # a node's 12, in their order
    graph = np.zeros((40, 40), dtype=bool)
    graph[node_of[pattern.entry_row], node_of[pattern.entry_col]] = True
    upper = sp.csc_matrix(np.triu(graph | graph.T).astype(float))
    upper.sort_indices()
    assert np.array_equal(blocks[:, 0] // 12, cholmod.amd_order(upper.indptr, upper.indices))


def test_a_handle_sets_node_order_serves_the_linear_starts_coordinate_system():
    """``JtJPattern.node_order`` (kept per pattern) is AMD on the node graph built by brute
    force; the linear start's coordinate system has the same node graph here, so its
    factorisation in that order gives the same bytes as one ordered on its own graph; a free
    mask that holds a node whole orders on its own, and every variant solves the system
    (against a dense solve)."""
    from edgedeform.core.solver import cholmod
    from edgedeform.core.solver.initial_guess import (
        _coordinate_step,
        _coordinate_unknowns,
        coordinate_system,
        rotation_smoothing,
    )
    from edgedeform.core.solver.pattern import UpperFactor, node_graph_order

    solver, _, _ = _soft_sphere(nodes=40, handles=20)
    pattern = solver.pattern
    order = pattern.node_order
    assert pattern.node_order is order  # made once
    node_of = np.arange(pattern.n) // 12
    graph = np.zeros((40, 40), dtype=bool)
    graph[node_of[pattern.entry_row], node_of[pattern.entry_col]] = True
    upper = sp.csc_matrix(np.triu(graph | graph.T).astype(float))
    upper.sort_indices()
    assert np.array_equal(order, cholmod.amd_order(upper.indptr, upper.indices))
    smoothing = rotation_smoothing(solver.a_reg, solver.edges, 40, 1e-2, 1e-8)
    indptr, rows, values = coordinate_system(smoothing, solver.handles.jacobian,
                                             solver.con_weight)  # fmt: skip
    own_node = np.arange(len(indptr) - 1) // 4
    assert np.array_equal(node_graph_order(indptr, rows, own_node), order)
    rhs = np.random.default_rng(3).standard_normal((len(indptr) - 1, 3))
    shared = UpperFactor(indptr, rows, values, own_node, order)
    alone = UpperFactor(indptr, rows, values, own_node)
    np.testing.assert_array_equal(shared.solve(rhs), alone.solve(rhs))
    full = sp.csc_matrix((values, rows, indptr), shape=(160, 160)).toarray()
    full = full + np.triu(full, 1).T
    gradient = np.random.default_rng(4).standard_normal(pattern.n)
    coordinates = _coordinate_unknowns(40)
    for held_node in (None, 39):  # node 39 held whole: its own ordering (node_order unused)
        free = np.ones(160, dtype=bool)
        if held_node is not None:
            free[4 * held_node:4 * held_node + 4] = False
        step = _coordinate_step((indptr, rows, values), gradient, coordinates, free,
                                node_order=order)  # fmt: skip
        chosen = coordinates[:, free]
        expected = np.linalg.solve(full[np.ix_(free, free)], -gradient[chosen].T)
        np.testing.assert_allclose(step[chosen].T, expected, atol=1e-9 * np.abs(expected).max())
