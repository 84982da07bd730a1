"""The Deformer facade end to end: rigid motions exact, constraints met, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bumpy_sphere, shared_mesh
from edgedeform.core import ConstraintError, Deformer, MeshValidationError
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import write_mesh
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def sphere():
    return bumpy_sphere(3)


@pytest.mark.parametrize("weights", ["uniform", "sumner"])
def test_exact_rigid_motion(sphere, weights):
    d = Deformer(sphere, nodes=60, k=4, weights=weights)
    rotation = Rotation.from_euler("zyx", [30, 15, -10], degrees=True).as_matrix()
    shift = np.array([0.4, -0.2, 1.5])
    d.move({int(v): p @ rotation.T + shift for v, p in zip(d.node_vertex_ids, d.rest_positions,
                                                            strict=True)})  # fmt: skip
    out = d.deform()
    diagonal = np.linalg.norm(np.ptp(np.asarray(sphere.points), axis=0))
    expected = np.asarray(sphere.points) @ rotation.T + shift
    assert np.abs(np.asarray(out.points) - expected).max() < 1e-6 * diagonal


@pytest.mark.parametrize("scale_rigidity", [0.0, 1.0])
def test_uniform_growth_is_free_only_without_scale_rigidity(sphere, scale_rigidity):
    """Soft handles that ask for a uniform growth by 1.25 about a point: with λ = 0 (as similar
    as possible) R_i = 1.25 I is an exact minimum (F = 0) and the whole mesh grows; with the
    paper's E_rot (λ = 1) the nodes resist the scale and the mesh misses it."""
    d = Deformer(sphere, nodes=40, scale_rigidity=scale_rigidity)
    points = np.asarray(sphere.points)
    centre = points.mean(axis=0)
    ids = np.linspace(0, len(points) - 1, 12).astype(int)
    d.move({int(v): centre + 1.25 * (points[v] - centre) for v in ids}, soft=True)
    out = np.asarray(d.deform().points)
    diagonal = np.linalg.norm(np.ptp(points, axis=0))
    miss = np.abs(out - (centre + 1.25 * (points - centre))).max() / diagonal
    if scale_rigidity == 0.0:
        assert miss < 1e-5
    else:
        assert miss > 1e-3


def test_constraints_hold_and_no_constraint_gives_the_input(sphere):
    d = Deformer(sphere, nodes=50)
    ids = d.node_vertex_ids
    targets = {int(ids[7]): d.rest_positions[7] + [0.3, 0.1, -0.2]}
    d.fix(ids[:5])
    d.move(targets)
    d.deform()
    positions = d.node_positions()
    np.testing.assert_allclose(positions[:5], d.rest_positions[:5], atol=1e-9)
    np.testing.assert_allclose(positions[7], targets[int(ids[7])], atol=1e-9)
    assert d.stats.stop_reason in ("converged", "max-iterations")
    assert d.stats.solve_ms > 0 and d.stats.blend_ms > 0
    d.clear()
    out = d.deform()
    diagonal = np.linalg.norm(np.ptp(np.asarray(sphere.points), axis=0))
    assert np.abs(np.asarray(out.points) - np.asarray(sphere.points)).max() < 1e-12 * diagonal


def test_output_keeps_layout_and_point_data(sphere):
    mesh = sphere.copy()
    mesh.point_data["temperature"] = np.arange(mesh.n_points, dtype=float)
    mesh.point_data["Normals"] = mesh.point_normals
    d = Deformer(mesh, nodes=40)
    d.move({int(d.node_vertex_ids[0]): d.rest_positions[0] + 0.5})
    d.fix(d.node_vertex_ids[20:25])
    out = d.deform()
    assert out is not mesh and out.n_points == mesh.n_points
    np.testing.assert_array_equal(out.faces, mesh.faces)
    np.testing.assert_array_equal(out.point_data["temperature"], mesh.point_data["temperature"])
    np.testing.assert_allclose(np.linalg.norm(out.point_data["Normals"], axis=1), 1.0)
    assert not np.allclose(out.points, mesh.points)
    np.testing.assert_array_equal(mesh.points, sphere.points)  # input untouched


def test_release_and_move_replace_each_other(sphere):
    d = Deformer(sphere, nodes=30)
    v = int(d.node_vertex_ids[3])
    d.fix([v])
    assert d.fixed_vertex_ids == [v]
    d.move({v: (0.0, 0.0, 0.0)})
    assert d.fixed_vertex_ids == [] and list(d.moved_targets) == [v]
    d.release(v)
    assert d.node_state().sum() == 0


def test_bad_constraints_are_clear_errors(sphere):
    d = Deformer(sphere, nodes=30)
    not_a_node = int(np.setdiff1d(np.arange(sphere.n_points), d.node_vertex_ids)[0])
    with pytest.raises(ConstraintError, match="not a key point"):
        d.fix([not_a_node], soft=False)
    with pytest.raises(ConstraintError, match="does not exist"):
        d.move({sphere.n_points + 5: (0, 0, 0)})
    with pytest.raises(ConstraintError, match="finite"):
        d.move({int(d.node_vertex_ids[0]): (0, np.nan, 0)})
    with pytest.raises(MeshValidationError, match="fewer than"):
        Deformer(bumpy_sphere(1), nodes=200)


def test_two_runs_give_identical_bytes(sphere, tmp_path):
    paths = []
    for run in range(2):
        d = Deformer(sphere.copy(), nodes=40)
        d.fix(d.node_vertex_ids[:3])
        d.move({int(d.node_vertex_ids[30]): d.rest_positions[30] * 1.4})
        paths.append(write_mesh(d.deform(), tmp_path / f"run{run}.ply"))
    assert paths[0].read_bytes() == paths[1].read_bytes()


@pytest.mark.realmesh
def test_horse_leg_stretch():
    mesh = read_mesh(shared_mesh("horse_gatech_cyberware_48485v.ply"))
    d = Deformer(mesh, nodes=200)
    p = d.rest_positions
    lowest = int(np.argmin(p[:, 1]))
    top = np.flatnonzero(p[:, 1] > np.percentile(p[:, 1], 70))
    d.fix(d.node_vertex_ids[top])
    target = p[lowest] + [0.0, -0.02, 0.0]
    d.move({int(d.node_vertex_ids[lowest]): target})
    out = d.deform()
    assert np.all(np.isfinite(out.points))
    np.testing.assert_allclose(d.node_positions()[lowest], target, atol=1e-9)


def test_large_rigid_turns_are_reproduced_from_a_cold_start(sphere):
    # Gauss–Newton from the identity stalls beyond ~140°; the linear initial guess does not.
    d = Deformer(sphere, nodes=40)
    diagonal = np.linalg.norm(np.ptp(np.asarray(sphere.points), axis=0))
    for angle in (150.0, 170.0, 179.0):
        rotation = Rotation.from_rotvec(np.radians(angle) * np.array([0.3, 1.0, 0.2]) /
                                        np.linalg.norm([0.3, 1.0, 0.2])).as_matrix()  # fmt: skip
        d.move({int(v): rotation @ p for v, p in zip(d.node_vertex_ids, d.rest_positions,
                                                     strict=True)})  # fmt: skip
        out = np.asarray(d.deform().points)
        expected = np.asarray(sphere.points) @ rotation.T
        assert np.abs(out - expected).max() < 1e-6 * diagonal, angle


def test_soft_handles_anywhere_pull_the_surface(sphere):
    d = Deformer(sphere, nodes=40)
    free_vertices = np.setdiff1d(np.arange(sphere.n_points), d.node_vertex_ids)
    handle = int(free_vertices[0])
    anchor = free_vertices[np.argsort(np.asarray(sphere.points)[free_vertices] @
                                      np.asarray(sphere.points)[handle])[:20]]  # fmt: skip
    d.fix(anchor)  # the far side, softly
    goal = np.asarray(sphere.points)[handle] * 1.3
    d.move({handle: goal})
    out = np.asarray(d.deform().points)
    assert d.soft_fixed_vertex_ids == sorted(int(a) for a in anchor)
    assert list(d.soft_moved_targets) == [handle]
    start = np.linalg.norm(np.asarray(sphere.points)[handle] - goal)
    # A soft handle gets close (not exactly there), the softly fixed side stays near rest.
    assert np.linalg.norm(out[handle] - goal) < 0.2 * start
    assert np.abs(out[anchor] - np.asarray(sphere.points)[anchor]).max() < 0.1 * start
    d.release(handle)
    d.fix(anchor[:3].tolist() + [int(d.node_vertex_ids[0])])
    d.clear()
    np.testing.assert_allclose(d.deform().points, sphere.points, atol=1e-12)


def test_farthest_point_builds_report_their_stages_and_cancel_between_them(sphere):
    """Farthest points report ½ after the sampling and 1 after the owners (they reported
    nothing: a GUI bar sat at 0 %); True from the callback stops the build there."""
    seen = []
    Deformer(sphere, nodes=40, sampling="farthest", progress=lambda f: seen.append(f) and None)
    assert seen == [0.5, 1.0]
    with pytest.raises(InterruptedError):
        Deformer(sphere, nodes=40, sampling="farthest", progress=lambda f: f >= 0.5)
