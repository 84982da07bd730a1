"""Peer projects' test meshes: every file loads, or is refused with its true reason.

The corpus ships in the repository (``tests/peer_corpora/trimesh-models.tar.xz``, MIT, with
trimesh's licence; see the README there) and is unpacked into a temporary folder of the test run,
so nothing outside the repository is needed and nothing is skipped.

trimesh (``models/``, 97 mesh files): the expected outcome of each file was derived from what
trimesh 5.2.5 reads (``trimesh.load(path, force="mesh", process=False)``): every file from which
trimesh gets faces must load here with the same number of triangles; every file from which it
gets none must be refused as empty or as a point cloud (a mesh without faces). ``wallhole.obj``
(faces continued with a backslash) and ``whitespace.off`` (leading whitespace, counts glued to
the ``OFF`` word) also keep trimesh's vertex count. (meshio's test meshes are Git LFS pointers
in its repository, so they are not a usable second corpus; see docs/ROBUSTNESS.md.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from edgedeform.app.paths import REPO
from edgedeform.core.errors import MeshReadError, MeshValidationError
from edgedeform.core.intake import prepare_mesh, read_mesh

sys.path.insert(0, str(REPO / "tools"))
from peer_corpora import archive_path, unpack  # noqa: E402

# file: triangles trimesh reads from it
TRIMESH_LOADS = {
    '1002_tray_bottom.STL': 4520,
    '20mm-xyz-cube.stl': 260,
    '7_8ths_cube.stl': 24,
    'ADIS16480.STL': 7436,
    'BoxTextured.ply': 12,
    'angle_block.STL': 704,
    'ballA.off': 3796,
    'ballB.off': 3796,
    'box.STL': 8954,
    'box.obj': 12,
    'bunny.ply': 16301,
    'busted.STL': 3878,
    'capsule.obj': 10200,
    'chair_model.obj': 12756,
    'comments.off': 12,
    'counter.unitsmm.STL': 83750,
    'cube.OBJ': 12,
    'cube_blender_uv.ply': 12,
    'cube_blender_uv_meshlab.ply': 12,
    'cube_compressed.obj': 12,
    'cubevt.obj': 12,
    'cycloidal.ply': 43368,
    'cylinder.stl': 416,
    'face_in_group_name_mid_file.obj': 2,
    'fandisk.obj': 5750,
    'featuretype.STL': 3476,
    'featuretype.ply': 3476,
    'fixed_top.ply': 4772,
    'fuze.obj': 1000,
    'fuze.ply': 1000,
    'fuze_ascii.ply': 1000,
    'groups.obj': 2308,
    'ico4.obj': 1280,
    'ico4uv.obj': 1280,
    'idler_riser.STL': 1572,
    'jacked.obj': 12,
    'joined_tetrahedra.obj': 8,
    'large_block.STL': 12,
    'large_block_obb.STL': 12,
    'metadata.ply': 2,
    'mirror.ply': 286,
    'multi.ply': 2,
    'multibody.stl': 32,
    'nancolor.obj': 12,
    'negative_indices.obj': 12,
    'noimg.obj': 1000,
    'not_convex.obj': 96,
    'notenoughindices.obj': 1,
    'obj_with_no_face_in_chunk.obj': 1,
    'octagonal_pocket.ply': 3262,
    'octagonal_pocket.stl': 3262,
    'origin_inside.STL': 28,
    'plane.ply': 2,
    'plane_tri.ply': 2,
    'plate_holes.STL': 1252,
    'polygonfaces.obj': 3,
    'quadknot.obj': 2880,
    'rabbit.obj': 1252,
    'reference.obj': 1610,
    'reference.ply': 1610,
    'round.stl': 1120,
    'shared.STL': 24,
    'singlevn.obj': 2,
    'soup.stl': 100,
    'sphere.ply': 1280,
    'suzanne.ply': 968,
    'target.obj': 3318,
    'teapot.stl': 894,
    'tet.ply': 4,
    'textured_tetrahedron.obj': 4,
    'torus.STL': 8700,
    'tube.obj': 120,
    'two_objects.obj': 16,
    'two_objects_mixed_case_names.stl': 24,
    'unit_cube.STL': 12,
    'unit_sphere.STL': 1280,
    'wallhole.obj': 66,
    'whitespace.off': 12,
}
# file: why it must be refused (trimesh reads no faces from it either)
TRIMESH_REFUSALS = {
    'empty.obj': 'empty',
    'empty.ply': 'empty',
    'empty.stl': 'empty',
    'emptyIO/obj_empty.obj': 'empty',
    'emptyIO/obj_points.obj': 'point cloud',
    'emptyIO/obj_wireframe.obj': 'point cloud',
    'emptyIO/ply_empty_ascii.ply': 'empty',
    'emptyIO/ply_empty_bin.ply': 'empty',
    'emptyIO/ply_empty_header.ply': 'empty',
    'emptyIO/ply_points_ascii.ply': 'point cloud',
    'emptyIO/ply_points_bin.ply': 'point cloud',
    'emptyIO/stl_empty_ascii.stl': 'empty',
    'emptyIO/stl_empty_bin.stl': 'empty',
    'face_in_group_name.obj': 'point cloud',
    'points_ascii.ply': 'point cloud',
    'points_ascii_with_lists.ply': 'point cloud',
    'points_bin.ply': 'point cloud',
    'points_emptyascii.ply': 'point cloud',
    'points_emptyface.ply': 'point cloud',
}
REASONS = {
    "empty": "holds no vertices|holds no points|with no triangles",
    "point cloud": "has no faces",
}
# trimesh's (vertices, faces) for the two files the issue found refused
TRIMESH_COUNTS = {"wallhole.obj": (92, 66), "whitespace.off": (8, 12)}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    """trimesh's ``models/``, unpacked from the archive shipped in the repository."""
    return unpack(archive_path("trimesh"), tmp_path_factory.mktemp("trimesh"))


def test_the_archive_and_its_licence_are_shipped():
    assert archive_path("trimesh").is_file()
    assert "MIT License" in (archive_path("trimesh").parent / "trimesh-LICENSE.md").read_text()


def test_the_table_covers_the_corpus(corpus):
    root = corpus
    files = {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}
    assert files == set(TRIMESH_LOADS) | set(TRIMESH_REFUSALS)


@pytest.mark.parametrize("name", sorted(TRIMESH_LOADS))
def test_trimesh_file_loads_with_trimesh_s_triangles(corpus, name):
    path = corpus / name
    tri = prepare_mesh(read_mesh(path), source=name)
    assert tri.report.user_faces == TRIMESH_LOADS[name]
    if name in TRIMESH_COUNTS:
        assert (tri.report.user_points, tri.report.user_faces) == TRIMESH_COUNTS[name]


@pytest.mark.parametrize("name", sorted(TRIMESH_REFUSALS))
def test_trimesh_file_is_refused_for_its_true_reason(corpus, name):
    path = corpus / name
    with pytest.raises((MeshReadError, MeshValidationError)) as error:
        prepare_mesh(read_mesh(path), source=name)
    message = str(error.value)
    assert any(p in message for p in REASONS[TRIMESH_REFUSALS[name]].split("|")), message
    assert "truncated" not in message and "malformed" not in message
