"""The public API: ``edgedeform.deform`` and ``Deformer`` take what a user has (a PolyData, a
pair of arrays, a path, a volume grid), leave it as it was, and refuse anything else with a
typed one-sentence error."""

from __future__ import annotations

import edgedeform
import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere
from edgedeform import (
    ConstraintError,
    Deformer,
    EdgeDeformError,
    GraphOptions,
    MeshTypeError,
    SettingError,
)
from edgedeform.core.output import write_mesh


def _bend(mesh: pv.PolyData):
    """Fixed: the 20 lowest points; moved: the 5 highest, up and sideways (most of them are
    not key points: soft handles)."""
    order = np.argsort(np.asarray(mesh.points)[:, 2], kind="stable")
    fixed = order[:20]
    top = order[-5:]
    moved = {int(v): np.asarray(mesh.points[v]) + (0.3, 0.0, 0.2) for v in top}
    return fixed, moved


def test_arrays_paths_and_polydata_give_the_same_bytes(tmp_path):
    mesh = bumpy_sphere(3)
    mesh.points = np.asarray(mesh.points, dtype=np.float32)  # what a PLY file holds
    fixed, moved = _bend(mesh)
    path = write_mesh(mesh, tmp_path / "ball.ply")
    results = [
        edgedeform.deform(m, fixed=fixed, moved=moved, nodes=60)
        for m in (mesh, (mesh.points, mesh.regular_faces), path, str(path),
                  (np.asarray(mesh.points).tolist(), np.asarray(mesh.regular_faces).tolist()))
    ]  # fmt: skip
    # Lists of Python numbers become float64 points: the same numbers before the cast.
    assert [r.points.dtype for r in results] == [np.float32] * 4 + [np.float64]
    for other in results[1:]:
        assert np.array_equal(np.asarray(other.points, np.float32), results[0].points)
        assert np.array_equal(other.regular_faces, mesh.regular_faces)
    d = Deformer(mesh.points, mesh.regular_faces, GraphOptions(nodes=60))
    d.fix(fixed)
    d.move(moved)
    assert np.array_equal(np.asarray(d.deform().points), np.asarray(results[0].points))


def test_any_vertex_is_a_handle_and_reaches_its_target():
    mesh = bumpy_sphere(3)
    fixed, moved = _bend(mesh)
    d = Deformer(mesh, nodes=60)
    soft = [v for v in [*fixed, *moved] if not d.is_key_point(v)]
    assert len(soft) >= 15  # the test is about soft handles
    out = edgedeform.deform(mesh, fixed=fixed, moved=moved, nodes=60)
    points = np.asarray(out.points)
    scale = mesh.length
    assert np.linalg.norm(points[fixed] - mesh.points[fixed], axis=1).max() < 1e-3 * scale
    reached = {v: np.linalg.norm(points[v] - t) for v, t in moved.items()}
    assert max(r for v, r in reached.items() if not d.is_key_point(v)) < 1e-3 * scale
    # A moved key point's node is exact; its own vertex is the blend of its K nodes (known to
    # miss by up to about 1e-3 of the size with the collapse graph: see the closing notes).
    assert max(reached.values()) < 2e-3 * scale
    # It deformed: the points between moved well away from rest.
    assert np.linalg.norm(points - mesh.points, axis=1).max() > 0.2


def test_the_input_is_never_modified():
    mesh = bumpy_sphere(2)
    mesh.point_data["Normals"] = mesh.point_normals
    before = mesh.copy(deep=True)
    vertices = np.array(mesh.points)
    faces = np.array(mesh.regular_faces)
    v0, f0 = vertices.copy(), faces.copy()
    fixed = np.arange(10)
    moved = {50: (2.0, 0.0, 0.0)}
    for m in (mesh, (vertices, faces)):
        out = edgedeform.deform(m, fixed=fixed, moved=moved, nodes=30)
        assert out is not mesh
    assert np.array_equal(mesh.points, before.points)
    assert np.array_equal(mesh.point_data["Normals"], before.point_data["Normals"])
    assert np.array_equal(vertices, v0) and np.array_equal(faces, f0)
    assert np.array_equal(fixed, np.arange(10)) and moved == {50: (2.0, 0.0, 0.0)}


def test_a_volume_grid_is_deformed_by_its_surface_on_its_own_point_ids():
    grid = pv.ImageData(dimensions=(9, 3, 3), spacing=(0.5, 0.5, 0.5))
    grid = grid.cast_to_unstructured_grid()
    grid.point_data["label"] = np.arange(grid.n_points)
    points = np.asarray(grid.points)
    end = np.flatnonzero(points[:, 0] == points[:, 0].max())
    start = np.flatnonzero(points[:, 0] == 0)
    target = {int(v): points[v] + (0.0, 1.0, 0.0) for v in end}
    out = edgedeform.deform(grid, fixed=start, moved=target, nodes=20, k=4)
    assert isinstance(out, pv.PolyData) and out.n_points == grid.n_points
    assert np.array_equal(out.point_data["label"], np.arange(grid.n_points))
    moved = np.asarray(out.points)
    key = Deformer(grid, nodes=20, k=4).is_key_point
    soft = [v for v in target if not key(v)]
    assert soft and max(np.linalg.norm(moved[v] - target[v]) for v in soft) < 1e-3 * grid.length
    # Moved key points: their nodes exact, their vertices the blend (see the test above).
    assert max(np.linalg.norm(moved[v] - t) for v, t in target.items()) < 5e-3 * grid.length
    # The grid's interior points (no face uses them) follow their nearest nodes.
    inner = np.flatnonzero((points[:, 1] == 0.5) & (points[:, 2] == 0.5) & (points[:, 0] > 0))
    assert (moved[inner, 1] > points[inner, 1] + 0.01).all()
    assert grid.n_points == 81 and np.array_equal(grid.points, points)  # untouched


def test_a_grid_with_no_surface_is_refused_in_one_sentence():
    lines = pv.UnstructuredGrid({pv.CellType.LINE: np.array([[0, 1], [1, 2]])}, np.eye(3))
    with pytest.raises(MeshTypeError, match=r"^the UnstructuredGrid has no surface to deform"):
        edgedeform.deform(lines, fixed=[0])


@pytest.mark.parametrize(
    ("mesh", "message"),
    [
        (42, "a mesh must be a pyvista.PolyData, a (vertices, faces) pair of arrays or a path "
             "to a mesh file, not int."),
        ((np.zeros((4, 2)), np.zeros((1, 3), int)), "the vertices must be an (n, 3) array"),
        ((np.eye(4, 3), np.zeros((1, 3))), "the faces must be an (f, 3) array of vertex indices"),
        ((np.eye(4, 3), [[0, 1, 7]]), "the faces refer to vertices that do not exist"),
        ((np.eye(4, 3), [["a", "b", "c"]]), "the faces must be an (f, 3) array"),
        (pv.PointSet(np.eye(3)), "a PointSet has no faces (a point cloud cannot be deformed)."),
        ("not a mesh".split(), "a mesh must be a pyvista.PolyData"),
    ],
)  # fmt: skip
def test_wrong_inputs_are_typed_errors(mesh, message):
    with pytest.raises(MeshTypeError) as caught:
        edgedeform.deform(mesh, fixed=[0])
    assert str(caught.value).startswith(message)
    assert isinstance(caught.value, EdgeDeformError) and isinstance(caught.value, TypeError)
    assert "\n" not in str(caught.value)


def test_wrong_settings_and_constraints_are_typed_errors():
    mesh = bumpy_sphere(2)
    with pytest.raises(TypeError):
        edgedeform.deform(mesh, [0])  # settings and constraints are keyword-only
    with pytest.raises(SettingError, match='"nodes" must be an integer'):
        edgedeform.deform(mesh, fixed=[0], nodes="many")
    with pytest.raises(SettingError, match="graph must be a GraphOptions, not str"):
        Deformer(mesh, "nodes")
    with pytest.raises(ConstraintError, match="moved must map vertex ids to targets"):
        edgedeform.deform(mesh, fixed=[0], moved=[(1, 2, 3)], nodes=20)
    with pytest.raises(ConstraintError, match="vertex 9999 does not exist"):
        edgedeform.deform(mesh, fixed=[9999], nodes=20)
    with pytest.raises(ConstraintError, match="the target of vertex 3 must be three finite"):
        edgedeform.deform(mesh, moved={3: (0.0, np.nan, 0.0)}, nodes=20)
