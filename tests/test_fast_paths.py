"""The fast paths compute what the plain ones do: collapse tables, kept-factor steps, blend kernels.

No timings here (speed lives in ``edgedeform bench``); these check that the optimisations of
issue 4 leave the results alone.
"""

from __future__ import annotations

import edgedeform.core.solver.gauss_newton as gauss_newton_module
import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_grid, bumpy_sphere
from edgedeform.core import collapse
from edgedeform.core.collapse import fast as twin
from edgedeform.core.collapse import rules
from edgedeform.core.intake import prepare_mesh
from edgedeform.core.skin import (
    _blend_normals_parallel,
    _blend_normals_serial,
    _blend_points_parallel,
    _blend_points_serial,
    compute_skin,
)
from edgedeform.core.solver import GraphSolver, identity_transforms


def _clean(mesh: pv.PolyData):
    tri = prepare_mesh(mesh)
    return tri.vertices, tri.faces


def star_disk(spokes: int = 40, rings: int = 3, seed: int = 2) -> pv.PolyData:
    """An open, bumpy disk whose centre has ``spokes`` faces: the fast path's marker arrays
    (rings larger than ``twin.SMALL_RING``) are used from the first collapse on."""
    rng = np.random.default_rng(seed)
    points = [[0.0, 0.0, 0.0]]
    for r in range(1, rings + 1):
        for s in range(spokes):
            angle = 2 * np.pi * (s + 0.5 * (r % 2)) / spokes
            points.append([r * np.cos(angle), r * np.sin(angle), 0.1 * rng.standard_normal()])
    faces = [[0, 1 + s, 1 + (s + 1) % spokes] for s in range(spokes)]
    for r in range(1, rings):
        inner, outer = 1 + (r - 1) * spokes, 1 + r * spokes
        for s in range(spokes):
            a, b = inner + s, inner + (s + 1) % spokes
            c, d = outer + s, outer + (s + 1) % spokes
            faces += [[a, c, b], [b, c, d]] if r % 2 else [[a, c, d], [a, d, b]]
    return pv.PolyData.from_regular_faces(np.array(points), np.array(faces))


MESHES = {
    "sphere": lambda: bumpy_sphere(2),
    "grid with holes": lambda: bumpy_grid(12, holes=True),
    "flat plane": lambda: pv.Plane(i_resolution=8, j_resolution=8).triangulate(),
    "star": star_disk,
}


def _plain_and_fast(vertices, faces):
    """Two collapse states of one mesh, the plain rules' and the fast kernels', with the fast
    kernels' tables: (plain, fast, corners, normals, vtab, work, costs)."""
    plain = rules.CollapseState(vertices, faces)
    fast = rules.CollapseState(vertices, faces)
    corners, normals, vtab = twin.fast_tables(fast.positions, fast.faces)
    work = twin.work_table(len(vertices), len(faces))
    return plain, fast, corners, normals, vtab, work, np.empty(work.shape[1])


@pytest.mark.parametrize("length_weight", [0.0, 1e-3, 100.0])  # 100: the default (issue 20)
@pytest.mark.parametrize("name", list(MESHES))
def test_fast_best_edge_equals_the_plain_one_along_a_simplification(name, length_weight):
    vertices, faces = _clean(MESHES[name]())
    kp = collapse.simplify(vertices, faces, target=12, length_weight=length_weight)
    sequence = kp.sequence
    plain, fast, corners, normals, vtab, work, costs = _plain_and_fast(vertices, faces)
    checkpoints = set(np.linspace(0, len(sequence), 5).astype(int).tolist())
    for step, (u, v) in enumerate([*sequence.tolist(), (-1, -1)]):
        if step in checkpoints:
            for w in np.flatnonzero(plain.vertex_alive):
                expected = plain.best_edge(int(w), length_weight)
                got = twin.best_edge_fast(
                    int(w), fast.positions, normals, corners, vtab, work, costs, length_weight
                )
                assert got[1] == expected[1] and (got[0] == expected[0] or got[1] < 0), (step, w)
        if u < 0:
            break
        plain.collapse(u, v)
        twin.collapse_fast(u, v, fast.positions, normals, corners, vtab, work, fast.face_alive, -1)
    np.testing.assert_array_equal(corners[fast.face_alive, :3], plain.faces[plain.face_alive])


def _plain_list(w, state):
    out, c = [], state.head[w]
    while c >= 0:
        out.append(int(c))
        c = state.next_corner[c]
    return out


def _fast_list(w, corners, vtab):
    out, c = [], vtab[w, twin.HEAD]
    while c >= 0:
        out.append(int(c))
        c = twin.corner_after(corners, c)
    return out


@pytest.mark.parametrize("name", list(MESHES))
def test_fast_collapse_leaves_the_plain_corner_lists_and_stamps_the_new_star(name):
    # Issue 20: the fast collapse unlinks only the dead corners and chains u's kept corners
    # from its gathered faces; every list must come out as rules._relink leaves it (the cost
    # sums run in list order), and its stamps must be v and every corner of v's new faces.
    vertices, faces = _clean(MESHES[name]())
    kp = collapse.simplify(vertices, faces, target=12, length_weight=1e-3)
    plain, fast, corners, normals, vtab, work, costs = _plain_and_fast(vertices, faces)
    for w in range(len(vertices)):  # fast_tables links them as rules._link_corners does
        assert _fast_list(w, corners, vtab) == _plain_list(w, plain), w
    counts = np.bincount(faces.ravel(), minlength=len(vertices))
    assert np.array_equal(vtab[:, twin.N_FACES], counts)
    for step, (u, v) in enumerate(kp.sequence.tolist()):
        before = vtab[:, twin.CHANGED].copy()
        plain.collapse(u, v)
        twin.collapse_fast(
            u, v, fast.positions, normals, corners, vtab, work, fast.face_alive, step + 1
        )
        star = {v} | {int(w) for c in _plain_list(v, plain) for w in plain.faces[c // 3]}
        changed = set(np.flatnonzero(vtab[:, twin.CHANGED] != before).tolist())
        assert changed == star, step  # stamps only grow: every earlier one is below step + 1
        assert np.all(vtab[sorted(star), twin.CHANGED] == step + 1)
        if step % 7 == 0 or step == len(kp.sequence) - 1:
            for w in np.flatnonzero(plain.vertex_alive).tolist():
                assert _fast_list(w, corners, vtab) == _plain_list(w, plain), (step, w)
            assert _fast_list(u, corners, vtab) == []
    np.testing.assert_array_equal(corners[fast.face_alive, :3], plain.faces[plain.face_alive])


@pytest.mark.parametrize("name", list(MESHES))
def test_checked_cheapest_edge_is_the_cheapest_edge_and_its_plain_validity(name):
    # The rounds' fused kernel (issue 20) against the fast cheapest edge and the plain rules'
    # validity, on every vertex halfway through a simplification.
    vertices, faces = _clean(MESHES[name]())
    kp = collapse.simplify(vertices, faces, target=12, length_weight=100.0)
    plain, fast, corners, normals, vtab, work, costs = _plain_and_fast(vertices, faces)
    for u, v in kp.sequence[: len(kp.sequence) // 2].tolist():
        plain.collapse(u, v)
        twin.collapse_fast(u, v, fast.positions, normals, corners, vtab, work, fast.face_alive, -1)
    tables = (fast.positions, normals, corners, vtab, work, costs, 100.0)
    answers = set()
    for w in np.flatnonzero(plain.vertex_alive).tolist():
        cost, b = twin.cheapest_edge_fast(w, *tables)
        got = twin.cheapest_edge_checked_fast(w, *tables, np.inf)
        assert got[:2] == (cost, b)
        if b < 0:
            assert not got[2]
            continue
        faces_w = rules._faces_of(w, plain.head, plain.next_corner, plain.face_alive)
        ring, _ = rules._ring(w, faces_w, plain.faces)
        valid = rules.is_valid(w, b, plain.positions, plain.faces, faces_w, ring, plain.head,
                               plain.next_corner, plain.face_alive)  # fmt: skip
        assert got[2] == valid
        answers.add(got[2])
        # Above the threshold: the same cost and vertex, no validity test.
        assert twin.cheapest_edge_checked_fast(w, *tables, np.nextafter(cost, -np.inf)) == (
            cost, b, False
        )  # fmt: skip
    assert True in answers


def test_star_vertex_simplifies_as_the_brute_force_does():
    vertices, faces = _clean(star_disk())
    fast = collapse.simplify(vertices, faces, target=15, length_weight=0.0)
    slow = collapse.simplify_reference(vertices, faces, target=15, length_weight=0.0)
    np.testing.assert_array_equal(fast.sequence, slow.sequence)


def _drag_solves(solver, rest, steps=8):
    """A short scripted drag (four fixed nodes, one moved), warm-started; the solve stats."""
    low, high = rest.min(axis=0), rest.max(axis=0)
    fixed = np.argsort(rest[:, 2])[:4]
    dragged = int(np.argmax(rest[:, 2]))
    x = identity_transforms(len(rest))
    out = []
    for step in range(1, steps + 1):
        target = rest[dragged] + 0.2 * np.linalg.norm(high - low) * step / steps * np.array(
            [0.6, 0.0, 0.8]
        )
        x0, mask = solver.apply_constraints(x, fixed, [dragged], target[None])
        x, stats = solver.solve(x0, mask, max_iterations=50)
        out.append((x, stats, fixed, dragged, target))
    return out


def test_kept_factor_steps_keep_the_solution(monkeypatch):
    tri = prepare_mesh(bumpy_sphere(3))
    kp = collapse.simplify(tri.vertices, tri.faces, target=300, length_weight=0.0)
    rest = tri.vertices[kp.node_vertices]
    solver = GraphSolver(rest, kp.graph_edges, scale=tri.bbox_diagonal)
    with_kept = _drag_solves(solver, rest)
    monkeypatch.setattr(gauss_newton_module, "_KEPT_FACTOR_STEPS", False)
    exact = _drag_solves(GraphSolver(rest, kp.graph_edges, scale=tri.bbox_diagonal), rest)
    assert sum(s.kept_factor_steps for _, s, *_ in with_kept) > 0  # the path is exercised
    assert all(s.kept_factor_steps == 0 for _, s, *_ in exact)
    # A warm update factorises once; the exact path once per iteration.
    assert all(s.factorisations == 1 for _, s, *_ in with_kept[1:])
    assert all(s.factorisations == s.iterations for _, s, *_ in exact)
    for (x, stats, fixed, dragged, target), (x_exact, stats_exact, *_) in zip(
        with_kept, exact, strict=True
    ):
        assert np.all(np.diff(stats.energies) <= 0)
        assert stats.stop_reason in ("converged", "stationary")
        blocks = x.reshape(-1, 12)
        np.testing.assert_allclose(blocks[fixed, 9:], 0.0, atol=1e-15)
        np.testing.assert_allclose(
            rest[dragged] + blocks[dragged, 9:] * tri.bbox_diagonal, target, atol=1e-12
        )
        # Both stop within the stopping tests of the same minimum.
        assert abs(stats.energy - stats_exact.energy) <= 1e-6 * (1 + stats_exact.energy)
        # The step test is in displacement units (R steps times the node's longest edge).
        np.testing.assert_allclose((x - x_exact) * solver.step_scale, 0.0, atol=1e-3)


def test_solves_are_deterministic_and_independent_of_earlier_ones():
    tri = prepare_mesh(bumpy_sphere(3))
    kp = collapse.simplify(tri.vertices, tri.faces, target=200, length_weight=0.0)
    rest = tri.vertices[kp.node_vertices]
    solver = GraphSolver(rest, kp.graph_edges, scale=tri.bbox_diagonal)
    first = _drag_solves(solver, rest)
    again = _drag_solves(solver, rest)  # same solver object, after other solves
    fresh = _drag_solves(GraphSolver(rest, kp.graph_edges, scale=tri.bbox_diagonal), rest)
    for (a, *_), (b, *_), (c, *_) in zip(first, again, fresh, strict=True):
        assert a.tobytes() == b.tobytes() == c.tobytes()


def test_serial_and_parallel_blends_agree_bit_for_bit():
    rng = np.random.default_rng(3)
    points = rng.standard_normal((5000, 3))
    nodes = rng.standard_normal((60, 3))
    skin = compute_skin(points, nodes, k=4, mode="sumner")
    matrices = np.eye(3) + 0.2 * rng.standard_normal((60, 3, 3))
    offsets = rng.standard_normal((60, 3))
    args = (points, skin.node_ids, skin.weights, matrices, offsets)
    assert np.array_equal(_blend_points_serial(*args), _blend_points_parallel(*args))
    normals = rng.standard_normal((5000, 3))
    args = (normals, skin.node_ids, skin.weights, matrices)
    assert np.array_equal(_blend_normals_serial(*args), _blend_normals_parallel(*args))


def test_kept_factor_false_refactorises_until_a_step_is_small(monkeypatch):
    """``kept_factor=False`` (what a cold ``Deformer.solve`` asks for) starts by refactorising:
    without the retry after a small step (``_KEPT_RETRY_STEP`` = 0) it takes no kept-factor
    step and gives the same bytes as the solver with kept-factor steps switched off, where a
    warm update with them on does take some; with the retry, its last steps are kept-factor
    ones and it stops on the same minimum within the step test (issue 20)."""
    tri = prepare_mesh(bumpy_sphere(3))
    kp = collapse.simplify(tri.vertices, tri.faces, target=300, length_weight=0.0)
    rest = tri.vertices[kp.node_vertices]
    solver = GraphSolver(rest, kp.graph_edges, scale=tri.bbox_diagonal)
    x, _, fixed, dragged, target = _drag_solves(solver, rest, steps=2)[0]
    x0, mask = solver.apply_constraints(x, fixed, [dragged], (target + 0.05)[None])
    kept, kept_stats = solver.solve(x0, mask)
    retried, retried_stats = solver.solve(x0, mask, kept_factor=False)
    monkeypatch.setattr(gauss_newton_module, "_KEPT_RETRY_STEP", 0.0)
    cold, cold_stats = solver.solve(x0, mask, kept_factor=False)
    assert 0 < retried_stats.kept_factor_steps and retried_stats.factorisations > 1
    assert retried_stats.stop_reason == cold_stats.stop_reason == "converged"
    np.testing.assert_allclose((retried - cold) * solver.step_scale, 0.0, atol=1e-3)
    monkeypatch.setattr(gauss_newton_module, "_KEPT_FACTOR_STEPS", False)
    exact, exact_stats = solver.solve(x0, mask)
    assert kept_stats.kept_factor_steps > 0
    assert cold_stats.kept_factor_steps == 0 and cold_stats.cg_iterations == 0
    assert cold_stats.factorisations == cold_stats.iterations
    assert cold.tobytes() == exact.tobytes()
    assert cold_stats.energies == exact_stats.energies
