"""Mesh intake: every format reads, welding keeps the user's layout, bad input gets one sentence."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, shared_mesh

from core.errors import MeshReadError, MeshValidationError
from core.intake import prepare_mesh, read_mesh
from core.output import write_mesh


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj", ".vtp", ".vtk", ".off"])
def test_every_format_round_trips(tmp_path, suffix):
    mesh = bumpy_sphere(2)
    path = write_mesh(mesh, tmp_path / f"sphere{suffix}")
    back = prepare_mesh(read_mesh(path))
    reference = prepare_mesh(mesh)
    assert len(back.vertices) == len(reference.vertices)
    assert len(back.faces) == len(reference.faces)
    # Same surface: every welded vertex position is found in the reference (float32 formats).
    distance = np.abs(np.sort(back.vertices, axis=0) - np.sort(reference.vertices, axis=0)).max()
    assert distance < 1e-6


def test_triangle_soup_is_welded_and_maps_back():
    mesh = bumpy_sphere(1)
    faces = np.asarray(mesh.regular_faces)
    soup_points = np.asarray(mesh.points)[faces.ravel()]
    soup = pv.PolyData.from_regular_faces(soup_points, np.arange(len(soup_points)).reshape(-1, 3))
    tri = prepare_mesh(soup)
    assert len(tri.vertices) == mesh.n_points
    assert tri.report.welded_points == len(soup_points) - mesh.n_points
    np.testing.assert_array_equal(tri.vertices[tri.user_to_vertex], soup_points)
    np.testing.assert_array_equal(tri.points[tri.vertex_to_user], tri.vertices)


def test_degenerate_duplicate_and_unused_are_dropped_and_reported():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5], [2, 0, 0]], float)
    faces = np.array([[0, 1, 2], [1, 3, 2], [2, 1, 0], [0, 1, 5], [1, 1, 3]])
    tri = prepare_mesh(pv.PolyData.from_regular_faces(points, faces))
    assert tri.report.duplicate_faces == 1  # [2, 1, 0] repeats [0, 1, 2]
    assert tri.report.degenerate_faces == 2  # collinear [0, 1, 5] and repeated index [1, 1, 3]
    assert tri.report.unused_points == 2  # points 4 and 5
    assert len(tri.faces) == 2 and len(tri.vertices) == 4
    assert tri.user_to_vertex[4] == -1 and tri.user_to_vertex[5] == -1
    # The clean vertices follow the user's order.
    np.testing.assert_array_equal(tri.vertex_to_user, [0, 1, 2, 3])


def test_polygons_are_triangulated(tmp_path):
    path = tmp_path / "quads.off"
    path.write_text("OFF\n# a square\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    tri = prepare_mesh(read_mesh(path))
    assert tri.faces.shape == (2, 3)


def test_obj_keeps_its_v_lines_across_texture_seams(tmp_path):
    path = tmp_path / "seam.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\n"
        "f 1/1 2/2 3/3\nf 2/5 4/4 3/3\n"
    )
    mesh = read_mesh(path)
    assert mesh.n_points == 4
    assert prepare_mesh(mesh).faces.tolist() == [[0, 1, 2], [1, 3, 2]]


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "empty"),
        (b"\x00\x01garbage" * 10, "could not|no faces|no points|not an STL"),
    ],
)
def test_bad_files_get_one_clear_error(tmp_path, content, message):
    path = tmp_path / "bad.stl"
    path.write_bytes(content)
    with pytest.raises((MeshReadError, MeshValidationError), match=message):
        prepare_mesh(read_mesh(path))


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(MeshReadError, match="does not exist"):
        read_mesh(tmp_path / "nope.ply")
    (tmp_path / "mesh.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshReadError, match="unsupported extension"):
        read_mesh(tmp_path / "mesh.xyz")


def test_point_cloud_and_non_finite_are_refused():
    with pytest.raises(MeshValidationError, match="no faces"):
        prepare_mesh(pv.PolyData(np.random.default_rng(0).random((10, 3))))
    mesh = bumpy_sphere(1)
    points = np.asarray(mesh.points).copy()
    points[3, 1] = np.nan
    with pytest.raises(MeshValidationError, match="NaN"):
        prepare_mesh(pv.PolyData.from_regular_faces(points, mesh.regular_faces))


@pytest.mark.realmesh
def test_binary_stl_scan_welds_into_one_surface():
    tri = prepare_mesh(read_mesh(shared_mesh("femur_gfxmorph_10156v.stl")))
    assert len(tri.vertices) == 10156
