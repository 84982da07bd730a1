"""Gauss–Newton: Jacobian against finite differences, monotone energy, exact constraints."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bumpy_sphere, two_spheres

from core.collapse import simplify
from core.intake import prepare_mesh
from core.solver import GraphSolver, identity_transforms


def _graph(mesh, nodes):
    tri = prepare_mesh(mesh)
    kp = simplify(tri.vertices, tri.faces, nodes)
    return tri.vertices[kp.node_vertices], kp.graph_edges, tri.bbox_diagonal


def _reference_energy(positions, edges, x, w_reg, w_rot):
    """F straight from the paper's sums (Eq. in section 3), node by node."""
    blocks = x.reshape(-1, 12)
    total = 0.0
    for i, j in np.concatenate([edges, edges[:, ::-1]]):
        r_i, t_i, t_j = blocks[i, :9].reshape(3, 3), blocks[i, 9:], blocks[j, 9:]
        residual = r_i @ (positions[j] - positions[i]) + positions[i] + t_i - (positions[j] + t_j)
        total += w_reg * residual @ residual
    for b in blocks:
        c1, c2, c3 = b[:9].reshape(3, 3).T
        orthogonality = (c1 @ c2) ** 2 + (c1 @ c3) ** 2 + (c2 @ c3) ** 2
        unit_length = (c1 @ c1 - 1) ** 2 + (c2 @ c2 - 1) ** 2 + (c3 @ c3 - 1) ** 2
        total += w_rot * (orthogonality + unit_length)
    return total


def test_energy_and_gradient_match_the_definition():
    positions, edges, _ = _graph(bumpy_sphere(2), 15)
    solver = GraphSolver(positions, edges, scale=1.0, w_reg=10.0, w_rot=1.0)
    x = identity_transforms(15) + 0.1 * np.random.default_rng(0).standard_normal(180)
    assert solver.energy(x) == pytest.approx(
        _reference_energy(positions, edges, x, 10, 1), rel=1e-12
    )
    gradient, blocks = solver._gradient_and_blocks(x)
    h = 1e-6
    numeric = np.array([
        (solver.energy(x + h * e) - solver.energy(x - h * e)) / (4 * h) for e in np.eye(len(x))
    ])  # fmt: skip
    np.testing.assert_allclose(gradient, numeric, atol=1e-6 * np.abs(numeric).max())
    assert blocks.shape == (15, 9, 9)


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


def test_paper_stopping_rule_is_available():
    positions, edges, scale = _graph(bumpy_sphere(2), 30)
    solver = GraphSolver(positions, edges, scale=scale)
    x0, mask = solver.apply_constraints(
        identity_transforms(30), [0, 1], [10], positions[[10]] + 0.3
    )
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
    positions, edges, scale = _graph(bumpy_sphere(2), 30)
    solver = GraphSolver(positions, edges, scale=scale)
    x0, mask = solver.apply_constraints(
        identity_transforms(30), [0, 5], [12], positions[[12]] + 0.2
    )
    x, _ = solver.solve(x0, mask, max_iterations=200)
    again, stats = solver.solve(x, mask)
    assert stats.iterations <= 1
    np.testing.assert_allclose(again, x, atol=1e-9)
