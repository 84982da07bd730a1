"""Mesh intake: every format reads, welding keeps the user's layout, bad input gets one sentence."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, shared_mesh
from edgedeform.core.errors import MeshReadError, MeshValidationError
from edgedeform.core.intake import prepare_mesh, read_mesh
from edgedeform.core.output import write_mesh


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



def _sorted_cleanup(points, triangles):
    """The intake's welding and face cleanup by sorting (np.unique on rows, norm of the cross
    product): an independent reference for the hash-based ``prepare_mesh``."""
    unique_positions, weld = np.unique(points, axis=0, return_inverse=True)
    tri = weld.reshape(-1)[triangles]
    a, b, c = (unique_positions[tri[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    repeated = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
    degenerate = repeated | (area2 == 0.0)
    tri = tri[~degenerate]
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    tri = tri[np.sort(first)]
    first_user = np.full(len(unique_positions), len(points), dtype=np.int64)
    np.minimum.at(first_user, weld.reshape(-1), np.arange(len(points)))
    used_ids = np.unique(tri)
    order = used_ids[np.argsort(first_user[used_ids], kind="stable")]
    renumber = np.full(len(unique_positions), -1, dtype=np.int64)
    renumber[order] = np.arange(len(order))
    return renumber[tri], renumber[weld.reshape(-1)], first_user[order], int(degenerate.sum())


def test_hash_welding_matches_sorting_on_a_nasty_soup():
    """-0.0 next to 0.0, many identical positions, collinear and repeated-index faces, the same
    face in three orientations, shuffled: the same clean mesh as the sort-based reference."""
    rng = np.random.default_rng(3)
    mesh = bumpy_sphere(2)
    points = np.round(np.asarray(mesh.points), 1)  # coarse grid: many identical positions
    points[::7] *= -1.0
    points[points == 0.0] = -0.0
    points[1::3, 2] = np.where(points[1::3, 2] == -0.0, 0.0, points[1::3, 2])
    line = [[0.0, 0.0, -0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]]  # a collinear face
    soup = np.concatenate([points[np.asarray(mesh.regular_faces).ravel()], line])
    faces = np.arange(len(soup)).reshape(-1, 3)
    flipped, rotated, repeated = faces[::5, ::-1], faces[::3][:, [1, 2, 0]], faces[::11, [0, 0, 1]]
    faces = np.concatenate([faces, flipped, rotated, repeated])
    faces = faces[rng.permutation(len(faces))]
    tri = prepare_mesh(pv.PolyData.from_regular_faces(soup, faces))
    ref_faces, ref_user_to_vertex, ref_vertex_to_user, ref_degenerate = _sorted_cleanup(soup, faces)
    assert tri.report.degenerate_faces == ref_degenerate
    assert 0 < tri.report.duplicate_faces and 0 < tri.report.welded_points
    np.testing.assert_array_equal(tri.faces, ref_faces)
    np.testing.assert_array_equal(tri.user_to_vertex, ref_user_to_vertex)
    np.testing.assert_array_equal(tri.vertex_to_user, ref_vertex_to_user)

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
