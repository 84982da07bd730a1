"""Gauss–Newton: energy, gradient and JᵀJ against independent references (the paper's sums,
finite differences, a dense Jacobian), monotone energy, exact constraints, units."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import bumpy_sphere, two_spheres
from edgedeform.core.collapse import simplify
from edgedeform.core.intake import prepare_mesh
from edgedeform.core.options import SolverOptions
from edgedeform.core.solver import GraphSolver, identity_transforms


def _graph(mesh, nodes):
    tri = prepare_mesh(mesh)
    kp = simplify(tri.vertices, tri.faces, target=nodes, length_weight=0.0)
    return tri.vertices[kp.node_vertices], kp.graph_edges, tri.bbox_diagonal


def _tiny_problem(scale=3.0, econ="per-handle", scale_rigidity=1.0):
    """Six nodes on two triangles joined by an edge, world units; two soft handles."""
    rng = np.random.default_rng(4)
    positions = scale * rng.standard_normal((6, 3))
    edges = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [3, 4], [4, 5], [5, 3]])
    handle_points = scale * rng.standard_normal((2, 3))
    handle_nodes = np.array([[0, 2], [3, 5]])
    handle_weights = np.array([[0.7, 0.3], [0.25, 0.75]])
    handle_targets = handle_points + scale * 0.2 * rng.standard_normal((2, 3))
    options = SolverOptions(w_reg=10.0, w_rot=2.0, w_con=50.0, econ=econ,
                            scale_rigidity=scale_rigidity)  # fmt: skip
    solver = GraphSolver(positions, edges, scale, options)
    solver.set_soft_handles(handle_points, handle_nodes, handle_weights)
    solver.set_handle_targets(handle_targets)
    x = identity_transforms(6) + 0.2 * rng.standard_normal(72)
    reference = (positions / scale, edges, handle_points / scale, handle_nodes, handle_weights,
                 handle_targets / scale, options)  # fmt: skip
    return solver, x, reference


def _reference_residuals(x, positions, edges, points, nodes, weights, targets, options):
    """f(x) straight from the paper's sums (section 3) and Sumner's E_con, written out term by
    term with the weights as square roots, so that F = f·f; each term a mean (E_reg's edges
    relative to their rest length: ``core.solver.energy``'s scale-free form)."""
    blocks = x.reshape(-1, 12)
    out = []
    directed = np.concatenate([edges, edges[:, ::-1]])
    for i, j in directed:
        r_i, t_i, t_j = blocks[i, :9].reshape(3, 3), blocks[i, 9:], blocks[j, 9:]
        residual = r_i @ (positions[j] - positions[i]) + positions[i] + t_i - (positions[j] + t_j)
        length = np.linalg.norm(positions[j] - positions[i])
        out.extend(np.sqrt(options.w_reg / len(directed)) * residual / length)
    for b in blocks:
        c1, c2, c3 = b[:9].reshape(3, 3).T
        rot = [c1 @ c2, c1 @ c3, c2 @ c3, c1 @ c1 - 1, c2 @ c2 - 1, c3 @ c3 - 1]
        if options.scale_rigidity != 1.0:
            # The shape / uniform-scale split of the length terms, the scale part weighed by λ.
            s2 = (c1 @ c1 + c2 @ c2 + c3 @ c3) / 3
            rot = [*rot[:3], c1 @ c1 - s2, c2 @ c2 - s2, c3 @ c3 - s2,
                   np.sqrt(3 * options.scale_rigidity) * (s2 - 1)]  # fmt: skip
        out.extend(np.sqrt(options.w_rot / len(blocks)) * np.array(rot))
    for v, ks, ws, q in zip(points, nodes, weights, targets, strict=True):
        blended = sum(
            w * (blocks[k, :9].reshape(3, 3) @ (v - positions[k]) + positions[k] + blocks[k, 9:])
            for k, w in zip(ks, ws, strict=True)
        )
        per = options.w_con / (len(points) if options.econ == "mean" else 1)
        out.extend(np.sqrt(per) * (blended - q))
    return np.array(out)


def _dense_upper(solver, data):
    n = 12 * solver.m
    upper = sp.csc_matrix((data, solver.pattern.indices, solver.pattern.indptr), shape=(n, n))
    upper = upper.toarray()
    return upper + upper.T - np.diag(np.diag(upper))


@pytest.mark.parametrize(("econ", "scale_rigidity"),
                         [("per-handle", 1.0), ("mean", 1.0), ("per-handle", 0.0),
                          ("per-handle", 0.3)])  # fmt: skip
def test_energy_matches_the_papers_sums(econ, scale_rigidity):
    solver, x, reference = _tiny_problem(econ=econ, scale_rigidity=scale_rigidity)
    f = _reference_residuals(x, *reference)
    assert solver.energy(x) == pytest.approx(f @ f, rel=1e-12)


@pytest.mark.parametrize("count", [5, 40])
def test_energy_terms_are_means_independent_of_node_count(count):
    """A uniform stretch by s of a chain of nodes (R = I) costs w_reg (s − 1)² whatever the
    number and spacing of the nodes (E_reg is the mean relative strain, analytic); an R of
    2 I costs w_rot · 3 · 3² per node, a mean (E_rot), and two soft handles at distance
    0.1 of their targets cost 2 · w_con 0.01 (a sum over the handles, ``econ="per-handle"``) or
    w_con 0.01 (their mean, ``econ="mean"``)."""
    options = SolverOptions(w_reg=3.0, w_rot=2.0, w_con=50.0)
    positions = np.column_stack([np.linspace(0, 1, count) ** 2, np.zeros(count), np.zeros(count)])
    edges = np.column_stack([np.arange(count - 1), np.arange(1, count)])
    solver = GraphSolver(positions, edges, 1.0, options)
    stretch = identity_transforms(count).reshape(-1, 12)
    stretch[:, 9:] = 0.5 * positions  # P_i + T_i = 1.5 P_i
    assert solver.energy(stretch.ravel()) == pytest.approx(3.0 * 0.25, rel=1e-12)
    doubled = 2.0 * identity_transforms(count)  # R = 2 I, T = 0: E_reg's residual R g − g = g
    rotation = 2.0 * 3 * 3.0**2
    assert solver.energy(doubled) == pytest.approx(3.0 * 1.0 + rotation, rel=1e-12)
    solver.set_soft_handles(positions[[0, 1]], np.array([[0], [1]]), np.ones((2, 1)))
    solver.set_handle_targets(positions[[0, 1]] + [0.0, 0.1, 0.0])
    assert solver.energy(identity_transforms(count)) == pytest.approx(2 * 50.0 * 0.01, rel=1e-12)
    mean = GraphSolver(positions, edges, 1.0, SolverOptions(w_reg=3.0, w_rot=2.0, w_con=50.0,
                                                            econ="mean"))  # fmt: skip
    mean.set_soft_handles(positions[[0, 1]], np.array([[0], [1]]), np.ones((2, 1)))
    mean.set_handle_targets(positions[[0, 1]] + [0.0, 0.1, 0.0])
    assert mean.energy(identity_transforms(count)) == pytest.approx(50.0 * 0.01, rel=1e-12)


@pytest.mark.parametrize("scale_rigidity", [1.0, 0.0, 0.3])
def test_gradient_matches_finite_differences_of_the_energy(scale_rigidity):
    solver, x, _ = _tiny_problem(scale_rigidity=scale_rigidity)
    h = 1e-6
    numeric = np.array([
        (solver.energy(x + h * e) - solver.energy(x - h * e)) / (4 * h) for e in np.eye(len(x))
    ])  # fmt: skip  # Jᵀf = ∇F / 2
    np.testing.assert_allclose(solver.gradient(x), numeric, atol=1e-6 * np.abs(numeric).max())


@pytest.mark.parametrize(("econ", "scale_rigidity"),
                         [("per-handle", 1.0), ("mean", 1.0), ("per-handle", 0.0),
                          ("per-handle", 0.3)])  # fmt: skip
def test_gradient_and_normal_matrix_match_a_dense_jacobian(econ, scale_rigidity):
    solver, x, reference = _tiny_problem(econ=econ, scale_rigidity=scale_rigidity)
    # f is quadratic in x, so central differences give its Jacobian up to rounding.
    h = 1e-4
    jacobian = np.stack([
        (_reference_residuals(x + h * e, *reference) - _reference_residuals(x - h * e, *reference))
        / (2 * h) for e in np.eye(len(x))
    ], axis=1)  # fmt: skip
    f = _reference_residuals(x, *reference)
    np.testing.assert_allclose(solver.gradient(x), jacobian.T @ f, rtol=1e-8, atol=1e-8)
    jtj = jacobian.T @ jacobian
    np.testing.assert_allclose(_dense_upper(solver, solver.matrix(x)), jtj, rtol=1e-8, atol=1e-8)
    # The eliminated rows and columns of the solve are the only ones the pattern may lack: every
    # entry of JᵀJ is inside it.
    assert np.abs(jtj)[_dense_upper(solver, np.ones(len(solver.matrix(x)))) == 0].max() == 0


def test_the_scale_split_is_exact_so_lambda_one_is_the_papers_rotation_term():
    """Σ_k (n_k − 1)² = Σ_k (n_k − s²)² + 3 (s² − 1)²: the seven-residual form just below λ = 1
    gives the paper's six-residual energy, gradient and JᵀJ (the two code paths agree)."""
    paper, x, _ = _tiny_problem()
    split, _, _ = _tiny_problem(scale_rigidity=1.0 - 1e-12)
    assert split.energy(x) == pytest.approx(paper.energy(x), rel=1e-10)
    np.testing.assert_allclose(split.gradient(x), paper.gradient(x), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(split.matrix(x), paper.matrix(x), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("scale_rigidity", [0.0, 0.3, 1.0])
def test_uniform_scale_costs_lambda_and_shear_costs_alike(scale_rigidity):
    """Analytic: R = s I costs 3λ (s² − 1)² per node in E_rot (a mean, times w_rot); a shear
    R = I + γ e1 e2ᵀ costs (c1·c2)² + (c2·c2 − s²)²-type terms that do not depend on λ, and
    with λ = 1 its paper's value γ² + γ⁴."""
    count, w_rot, s = 4, 2.0, 1.3
    positions = np.eye(4, 3) * [1.0, 2.0, 3.0]
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    solver = GraphSolver(positions, edges, 1.0, SolverOptions(w_rot=w_rot, w_reg=1e-30,
                                                              scale_rigidity=scale_rigidity))
    scaled = identity_transforms(count).reshape(-1, 12)
    scaled[:, :9] *= s
    scaled[:, 9:] = (s - 1) * positions  # E_reg is zero: a global similarity
    assert solver.energy(scaled.ravel()) == pytest.approx(
        w_rot * 3 * scale_rigidity * (s**2 - 1) ** 2, rel=1e-9, abs=1e-15)
    gamma = 0.2
    sheared = identity_transforms(count).reshape(-1, 12)
    sheared[:, 1] = gamma  # R[0, 1]: c2 = (γ, 1, 0), c1·c2 = γ, n2 = 1 + γ²
    n = np.array([1.0, 1 + gamma**2, 1.0])
    s2 = n.mean()
    expected = gamma**2 + ((n - s2) ** 2).sum() + 3 * scale_rigidity * (s2 - 1) ** 2
    # (E_reg's weight 1e-30 leaves its part far below the tolerance.)
    assert solver.energy(sheared.ravel()) == pytest.approx(w_rot * expected, rel=1e-9)
    if scale_rigidity == 1.0:
        assert expected == pytest.approx(gamma**2 + gamma**4, rel=1e-12)


def test_world_units_enter_and_leave_at_the_boundary():
    """The same problem in millimetres and in metres: the same unknowns, world results scaled."""
    solver, _, _ = _tiny_problem(scale=1.0)
    positions = solver.positions * solver.scale
    handles = solver.handles
    target = np.array([[0.3, -0.2, 0.5]])
    results = []
    for unit in (1.0, 1000.0):
        s = GraphSolver(positions * unit, solver.edges, 2.0 * unit, solver.options)
        s.set_soft_handles(
            np.array([[0.1, 0.2, 0.3], [-0.4, 0.0, 0.2]]) * unit, handles.nodes,
            np.array([[0.7, 0.3], [0.25, 0.75]]),
        )  # fmt: skip
        s.set_handle_targets(np.array([[0.2, 0.2, 0.3], [-0.4, 0.1, 0.2]]) * unit)
        x0, mask = s.apply_constraints(identity_transforms(6), [0], [4], target * unit)
        x, _ = s.solve(x0, mask)
        rotations, translations = s.world_transforms(x)
        np.testing.assert_allclose(positions[4] * unit + translations[4], target[0] * unit,
                                   rtol=1e-12)  # fmt: skip
        np.testing.assert_array_equal(translations[0], 0.0)
        results.append((x, rotations, translations / unit))
    (x_a, r_a, t_a), (x_b, r_b, t_b) = results
    np.testing.assert_allclose(x_a, x_b, atol=1e-9)
    np.testing.assert_allclose(t_a, t_b, atol=1e-9)


def test_energy_never_increases_and_constraints_are_exact():
    positions, edges, scale = _graph(bumpy_sphere(2), 40)
    solver = GraphSolver(positions, edges, scale=scale)
    fixed = np.arange(0, 40, 7)
    moved = np.array([3, 20])
    targets = positions[moved] + [[0.5, 0.2, 0.0], [-0.3, 0.4, 0.6]]
    x0, mask = solver.apply_constraints(identity_transforms(40), fixed, moved, targets)
    x, stats = solver.solve(x0, mask)
    assert np.all(np.diff(stats.energies) <= 0)
    assert stats.energy < stats.initial_energy
    assert stats.stop_reason in ("converged", "stationary", "max-iterations")
    rotations, translations = solver.world_transforms(x)
    np.testing.assert_allclose(translations[fixed], 0.0, atol=1e-12)
    np.testing.assert_allclose(positions[moved] + translations[moved], targets, atol=1e-12)
    assert np.all(np.isfinite(x))


def _sphere_problem(fixed, moved, offset):
    """A 30-node graph of a bumpy sphere, ``fixed`` nodes held, node ``moved`` sent by offset."""
    positions, edges, scale = _graph(bumpy_sphere(2), 30)
    solver = GraphSolver(positions, edges, scale=scale)
    x0, mask = solver.apply_constraints(
        identity_transforms(30), fixed, [moved], positions[[moved]] + offset
    )
    return solver, x0, mask


def test_paper_stopping_rule_is_available():
    solver, x0, mask = _sphere_problem([0, 1], 10, 0.3)
    _, any_stats = solver.solve(x0, mask, stop_when="any")
    _, all_stats = solver.solve(x0, mask, stop_when="all")
    assert any_stats.stop_reason in ("energy", "step", "gradient")
    assert any_stats.iterations <= all_stats.iterations
    assert all_stats.energy <= any_stats.energy


def test_unconstrained_component_stays_put_and_nothing_is_nan():
    positions, edges, scale = _graph(two_spheres(), 30)
    solver = GraphSolver(positions, edges, scale=scale)
    assert solver.n_components == 2
    first = np.flatnonzero(solver.component == solver.component[0])
    moved = first[:1]
    x0, mask = solver.apply_constraints(identity_transforms(30), [], moved, positions[moved] + 1.0)
    x, stats = solver.solve(x0, mask)
    rotations, translations = solver.world_transforms(x)
    other = solver.component != solver.component[0]
    np.testing.assert_array_equal(translations[other], 0.0)
    np.testing.assert_array_equal(
        rotations[other], np.broadcast_to(np.eye(3), rotations[other].shape)
    )
    # A single moved node, nothing fixed: its component translates rigidly (singular JᵀJ).
    np.testing.assert_allclose(translations[first], 1.0, atol=1e-4)
    assert np.all(np.isfinite(x))


def test_warm_start_at_the_solution_stops_at_once():
    solver, x0, mask = _sphere_problem([0, 5], 12, 0.2)
    x, _ = solver.solve(x0, mask, max_iterations=200)
    again, stats = solver.solve(x, mask)
    assert stats.iterations <= 1
    # "converged" includes the step test (a step below √ε), so the restart may take that one
    # last step, no more (2.4e-5 here with w_rot = 1; none with w_rot = 5).
    np.testing.assert_allclose(again, x, atol=np.sqrt(SolverOptions().epsilon))


def _sphere_with_soft_handles(count: int, seed: int):
    """A 40-node graph of a bumpy sphere with ``count`` soft handles, each the centre of three
    random nodes (weights 1/3): (solver, positions, edges, rng, the handles' rest points)."""
    positions, edges, scale = _graph(bumpy_sphere(2), 40)
    solver = GraphSolver(positions, edges, scale=scale)
    rng = np.random.default_rng(seed)
    chosen = rng.choice(40, size=(count, 3), replace=False)
    points = positions[chosen].mean(axis=1)
    solver.set_soft_handles(points, chosen, np.full((count, 3), 1.0 / 3.0))
    return solver, positions, edges, rng, points


@pytest.mark.parametrize("case", ["soft handles and a fixed node", "a held coordinate"])
def test_initial_guess_by_coordinates_equals_a_dense_solve_of_the_whole_system(case):
    """The linear start solves its 12m-unknown system as three coordinate systems of 4m with
    one matrix; its minimiser is a dense solve of the whole system (before the snap to
    rotations), also when a mask holds one coordinate of a node and not the others (then the
    whole system is solved)."""
    from edgedeform.core.solver.initial_guess import (
        coordinate_system,
        linear_start,
        rotation_smoothing,
    )

    solver, positions, edges, rng, points = _sphere_with_soft_handles(12, seed=3)
    solver.set_handle_targets(points + rng.normal(scale=0.1 * solver.scale, size=points.shape))
    x, mask = solver.apply_constraints(identity_transforms(40), [5], [9], [positions[9] + 0.2])
    if case == "a held coordinate":
        mask = mask.copy()
        mask[12 * 17 + 9] = True  # T_17's x only
    smoothing = rotation_smoothing(solver.a_reg, edges, 40, 1e-2, 1e-8)
    laplacian, p = smoothing.laplacian, smoothing.pull
    matrix = (solver.a_lin + laplacian).toarray()
    gradient = matrix @ x - solver.b_lin - p * identity_transforms(40)
    free = ~mask
    expected = x.copy()
    expected[free] -= np.linalg.solve(matrix[np.ix_(free, free)], gradient[free])
    system = coordinate_system(smoothing, solver.handles.jacobian, solver.con_weight)
    start = linear_start(x, mask, solver.pattern, solver.b_lin, smoothing, system)
    rotations = expected.reshape(-1, 12)[:, :9].reshape(-1, 3, 3)
    u, _, vt = np.linalg.svd(rotations)
    u[np.linalg.det(u @ vt) < 0, :, 2] *= -1.0
    expected.reshape(-1, 12)[:, :9] = (u @ vt).reshape(-1, 9)
    expected[mask] = x[mask]
    np.testing.assert_allclose(start, expected, atol=1e-9)


def test_coordinate_system_is_each_coordinates_block_of_the_linear_start_matrix():
    """The linear start's coordinate system (``coordinate_system``: the graph's E_reg and
    smoothness block, made once, plus w J₀ᵀJ₀ of the handles' coordinate-0 rows) is the block
    of a_lin + laplacian over the unknowns of each coordinate a (row a of every R_i, T_i[a])."""
    from edgedeform.core.solver.initial_guess import (
        _coordinate_unknowns,
        coordinate_system,
        rotation_smoothing,
    )

    solver, positions, edges, rng, _ = _sphere_with_soft_handles(10, seed=4)
    smoothing = rotation_smoothing(solver.a_reg, edges, 40, 1e-2, 1e-8)
    whole = (solver.a_lin + smoothing.laplacian).toarray()
    for jacobian, weight in ((solver.handles.jacobian, solver.con_weight), (None, 0.0)):
        if jacobian is None:
            whole = (solver.a_reg + smoothing.laplacian).toarray()
        indptr, rows, values = coordinate_system(smoothing, jacobian, weight)
        upper = sp.csc_matrix((values, rows, indptr), shape=(160, 160)).toarray()
        got = upper + np.triu(upper, 1).T
        for unknowns in _coordinate_unknowns(40):
            block = whole[np.ix_(unknowns, unknowns)]
            np.testing.assert_allclose(got, block, rtol=1e-12, atol=1e-12 * np.abs(block).max())


def _handle_set(positions, rng, count=10):
    chosen = rng.choice(len(positions), size=(count, 3), replace=False)
    return positions[chosen].mean(axis=1), chosen, np.full((count, 3), 1 / 3)


def _cold_solve(solver, points, targets):
    """A cold solve with only soft handles, as ``Deformer.solve(cold=True)`` runs it."""
    solver.set_handle_targets(targets)
    x, mask = solver.apply_constraints(identity_transforms(solver.m), [], [], np.empty((0, 3)))
    x = solver.initial_guess(x, mask)
    return solver.solve(x, mask)[0]


def test_a_handle_set_taken_back_reuses_its_pattern_factorisation_and_start_factor(monkeypatch):
    """Switching back to one of the last ``_HANDLE_SETS_KEPT`` handle sets takes its pattern,
    factorisation (CHOLMOD's analysis) and linear-start factorisation back instead of building
    them again; only the same bytes of E_con's Jacobian and weight count as the same set, and
    the solves give the same bytes as a solver that meets each set for the first time."""
    from edgedeform.core.solver import graph_solver, initial_guess
    from edgedeform.core.solver.pattern import UpperFactor

    positions, edges, scale = _graph(bumpy_sphere(2), 40)
    rng = np.random.default_rng(6)
    sets = [_handle_set(positions, rng) for _ in range(graph_solver._HANDLE_SETS_KEPT + 1)]
    targets = [p + rng.normal(scale=0.1 * scale, size=p.shape) for p, _, _ in sets]
    built = []
    monkeypatch.setattr(initial_guess, "UpperFactor",
                        lambda *a: built.append(1) or UpperFactor(*a))  # fmt: skip
    solver = GraphSolver(positions, edges, scale=scale)
    solver.set_soft_handles(*sets[0])
    first = solver.pattern, solver.factorisation
    x_first = _cold_solve(solver, sets[0][0], targets[0])
    solver.set_soft_handles(*sets[1])
    assert solver.pattern is not first[0]
    x_second = _cold_solve(solver, sets[1][0], targets[1])
    assert len(built) == 2
    # What the solver keeps from an earlier set changes no byte of a later set's solve.
    other = GraphSolver(positions, edges, scale=scale)
    other.set_soft_handles(*sets[1])
    np.testing.assert_array_equal(x_second, _cold_solve(other, sets[1][0], targets[1]))
    del built[2:]
    solver.set_soft_handles(*sets[0])  # back to the first set: nothing built
    assert (solver.pattern, solver.factorisation) == first
    again = _cold_solve(solver, sets[0][0], targets[1])
    assert len(built) == 2
    fresh = GraphSolver(positions, edges, scale=scale)
    fresh.set_soft_handles(*sets[0])
    np.testing.assert_array_equal(x_first, _cold_solve(fresh, sets[0][0], targets[0]))
    np.testing.assert_array_equal(again, _cold_solve(fresh, sets[0][0], targets[1]))
    # Another weight (or a moved rest point) is another set, though the structure is the same.
    points, nodes, weights = sets[0]
    solver.set_soft_handles(points, nodes, weights[:, [1, 0, 2]] + [0.1, -0.1, 0.0])
    assert solver.pattern is not first[0]
    solver.set_soft_handles(points + 1e-9 * scale, nodes, weights)
    assert solver.pattern is not first[0]
    # Past the last _HANDLE_SETS_KEPT sets the first one is built again.
    for handle_set in sets[1:]:
        solver.set_soft_handles(*handle_set)
    solver.set_soft_handles(*sets[0])
    assert solver.pattern is not first[0]
    np.testing.assert_array_equal(again, _cold_solve(solver, sets[0][0], targets[1]))


def test_the_linear_start_keeps_a_factorisation_per_free_mask():
    """``linear_start`` with ``factors`` keeps the coordinate system's factorisation per free
    mask and reuses it: the same bytes as a start without it, a new mask adds one, and no more
    than ``_FACTORS_KEPT`` masks are kept (the newest)."""
    from edgedeform.core.solver import initial_guess
    from edgedeform.core.solver.initial_guess import (
        coordinate_system,
        linear_start,
        rotation_smoothing,
    )

    positions, edges, scale = _graph(bumpy_sphere(2), 40)
    solver = GraphSolver(positions, edges, scale=scale)
    rng = np.random.default_rng(7)
    points, nodes, weights = _handle_set(positions, rng, 12)
    solver.set_soft_handles(points, nodes, weights)
    solver.set_handle_targets(points + rng.normal(scale=0.1 * scale, size=points.shape))
    smoothing = rotation_smoothing(solver.a_reg, edges, 40, 1e-2, 1e-8)
    system = coordinate_system(smoothing, solver.handles.jacobian, solver.con_weight)
    factors: dict = {}
    for fixed in ([], [], [5], [5]):
        x, mask = solver.apply_constraints(identity_transforms(40), fixed, [], np.empty((0, 3)))
        plain = linear_start(x, mask, solver.pattern, solver.b_lin, smoothing, system)
        kept = linear_start(x, mask, solver.pattern, solver.b_lin, smoothing, system, factors)
        np.testing.assert_array_equal(kept, plain)
    assert len(factors) == 2  # the free mask without and with node 5's T held
    for fixed in ([6], [7], [8], [9]):  # more masks than are kept: the oldest go
        x, mask = solver.apply_constraints(identity_transforms(40), fixed, [], np.empty((0, 3)))
        linear_start(x, mask, solver.pattern, solver.b_lin, smoothing, system, factors)
    assert len(factors) == initial_guess._FACTORS_KEPT
    assert (~mask[initial_guess._coordinate_unknowns(40)[0]]).tobytes() in factors


def test_nearest_rotations_equal_the_svd_projection():
    """``nearest_rotations`` (Horn's quaternion) gives U diag(1, 1, det UVᵀ) Vᵀ of each matrix
    — the SVD's nearest rotation — for matrices near rotations, arbitrary ones, reflections
    (det < 0, distinct singular values: else the nearest rotation is not unique), a rotation
    itself and zero; every result is a rotation."""
    from edgedeform.core.solver.initial_guess import nearest_rotations

    rng = np.random.default_rng(11)
    near = np.linalg.qr(rng.standard_normal((100, 3, 3)))[0]
    near *= np.sign(np.linalg.det(near))[:, None, None]
    matrices = np.concatenate([
        near + 0.1 * rng.standard_normal((100, 3, 3)), rng.standard_normal((300, 3, 3)),
        near @ np.diag([1.0, 0.7, -0.4]), near[:1], np.zeros((1, 3, 3)),
    ])  # fmt: skip
    u, _, vt = np.linalg.svd(matrices)
    u[np.linalg.det(u @ vt) < 0, :, 2] *= -1.0
    expected = u @ vt
    expected[-1] = np.eye(3)  # zero: every rotation is as near; both give the identity
    got = nearest_rotations(matrices)
    assert np.max(np.abs(got - expected)) <= 1e-12
    np.testing.assert_allclose(got @ np.swapaxes(got, 1, 2), np.broadcast_to(np.eye(3), got.shape),
                               atol=1e-14)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(got), 1.0, atol=1e-14)
    assert np.max(np.abs(got[-2] - near[0])) <= 1e-14  # a rotation is its own
