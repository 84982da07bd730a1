"""Property tests (hypothesis): random small closed and open meshes, random constraints.

For any mesh, node count, K, weights, fixed and moved sets and targets: the output is finite, the
constraints hold, a rigid motion of all nodes is reproduced, and two runs give the same bytes.
Kept quick: small meshes, few examples, no deadline (the first example pays numba's start-up).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from conftest import bumpy_grid
from edgedeform.core import Deformer
from edgedeform.core.intake import prepare_mesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

SETTINGS = settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
RIGID_TOLERANCE = 1e-5  # of the bbox diagonal, as in tests/test_robust_input.py


def closed_mesh(subdivisions: int, seed: int, squash: float) -> pv.PolyData:
    """A bumpy, squashed icosphere (42 or 162 points)."""
    sphere = pv.Icosphere(nsub=subdivisions)
    rng = np.random.default_rng(seed)
    noise = 1 + 0.1 * rng.standard_normal((sphere.n_points, 1))
    points = np.asarray(sphere.points, float) * noise
    points[:, 2] *= squash
    return pv.PolyData.from_regular_faces(points, np.asarray(sphere.regular_faces))


def open_mesh(n: int, seed: int, holes: int) -> pv.PolyData:
    """A bumpy height field with ``holes`` random triangles removed."""
    grid = bumpy_grid(n, seed=seed)
    faces = np.asarray(grid.regular_faces)
    rng = np.random.default_rng(seed)
    keep = np.ones(len(faces), dtype=bool)
    keep[rng.choice(len(faces), holes, replace=False)] = False
    return pv.PolyData.from_regular_faces(np.asarray(grid.points, float), faces[keep])


meshes = st.one_of(
    st.builds(closed_mesh, st.integers(1, 2), st.integers(0, 10**6), st.floats(0.3, 1.0)),
    st.builds(open_mesh, st.integers(5, 9), st.integers(0, 10**6), st.integers(0, 6)),
)


@st.composite
def problems(draw):
    """(mesh, deformer options, fixed node indices, moved node indices, target offsets)."""
    mesh = draw(meshes)
    nodes = draw(st.integers(4, min(30, usable_vertices(mesh))))
    options = {"nodes": nodes, "k": draw(st.integers(1, 6)),
               "weights": draw(st.sampled_from(["uniform", "sumner"]))}  # fmt: skip
    order = draw(st.permutations(range(nodes)))
    n_fixed = draw(st.integers(0, nodes - 1))
    n_moved = draw(st.integers(0, nodes - n_fixed))
    scale = draw(st.sampled_from([1e-3, 0.1, 1.0, 10.0]))
    seed = draw(st.integers(0, 10**6))
    offsets = scale * np.random.default_rng(seed).standard_normal((n_moved, 3))
    return mesh, options, order[:n_fixed], order[n_fixed : n_fixed + n_moved], offsets


def usable_vertices(mesh: pv.PolyData) -> int:
    return len(prepare_mesh(mesh).vertices)


def _deformer(mesh, options) -> Deformer:
    return Deformer(mesh, **options)


@SETTINGS
@given(problems())
def test_output_is_finite_and_constraints_hold(problem):
    mesh, options, fixed, moved, offsets = problem
    d = _deformer(mesh, options)
    fixed = [i for i in fixed if i < d.n_nodes]
    moved = [i for i in moved if i < d.n_nodes]
    offsets = offsets[: len(moved)]
    ids, rest = d.node_vertex_ids, d.rest_positions
    diagonal = d.tri.bbox_diagonal
    targets = rest[moved] + offsets * diagonal
    if fixed:
        d.fix(ids[fixed])
    if moved:
        d.move({int(ids[i]): t for i, t in zip(moved, targets, strict=True)})
    out = np.asarray(d.deform().points)
    assert np.isfinite(out).all()
    assert np.isfinite(d.stats.energy)
    positions = d.node_positions()
    assert np.abs(positions[fixed] - rest[fixed]).max(initial=0) <= 1e-9 * diagonal
    size = diagonal + np.abs(targets).max(initial=0)
    assert np.abs(positions[moved] - targets).max(initial=0) <= 1e-9 * size
    if not fixed and not moved:
        np.testing.assert_array_equal(out, np.asarray(mesh.points))


def _rigid_error(mesh: pv.PolyData, nodes: int, rotation: np.ndarray, translation) -> float:
    """Max point error / bbox diagonal after moving every node by ``rotation``, ``translation``."""
    d = Deformer(mesh, nodes=min(nodes, usable_vertices(mesh)))
    d.move({int(v): rotation @ p + translation
            for v, p in zip(d.node_vertex_ids, d.rest_positions, strict=True)})  # fmt: skip
    out = np.asarray(d.deform().points)
    expected = np.asarray(mesh.points) @ rotation.T + translation
    return float(np.abs(out - expected).max() / d.tri.bbox_diagonal)


unit_axes = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


@SETTINGS
@given(meshes, st.integers(4, 30), unit_axes, st.floats(0, 180), st.floats(-10, 10))
def test_rigid_motions_are_reproduced(mesh, nodes, axis, angle_deg, shift):
    """Any turn up to a half turn (the solver's initial guess copes with large rotations)."""
    axis = np.asarray(axis) / np.linalg.norm(axis)
    rotation = Rotation.from_rotvec(np.radians(angle_deg) * axis).as_matrix()
    translation = shift * np.array([1.0, -0.5, 0.25])
    assert _rigid_error(mesh, nodes, rotation, translation) <= RIGID_TOLERANCE


def test_a_rigid_half_turn_is_reproduced():
    rotation = Rotation.random(random_state=10).as_matrix()  # 180 degrees
    assert _rigid_error(closed_mesh(1, 0, 0.5), 4, rotation, np.zeros(3)) <= RIGID_TOLERANCE


@SETTINGS
@given(problems())
def test_two_runs_give_the_same_bytes(problem):
    mesh, options, fixed, moved, offsets = problem
    outputs = []
    for _ in range(2):
        d = _deformer(mesh.copy(deep=True), options)
        f = [i for i in fixed if i < d.n_nodes]
        m = [i for i in moved if i < d.n_nodes]
        if f:
            d.fix(d.node_vertex_ids[f])
        if m:
            d.move({int(d.node_vertex_ids[i]): d.rest_positions[i] + o
                    for i, o in zip(m, offsets, strict=False)})  # fmt: skip
        outputs.append(np.asarray(d.deform().points).tobytes())
    assert outputs[0] == outputs[1]
