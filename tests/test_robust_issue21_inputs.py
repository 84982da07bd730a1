"""Issue 21, inputs: read correctly or refused in one line.

Triangle strips are triangulated as VTK does; VTK reader errors are seen by status; a cut OBJ
and OBJ index 0 are refused; binary PLY faces of mixed sizes go through the compiled walk
(same result as VTK's reader); a VTP that unpacks to far more than its size is refused before
it is loaded; a target beyond the solve's reach is refused naming its vertex; a name that is
not UTF-8 prints under ``PYTHONIOENCODING=utf-8``.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, graph_refuses, one_line_error, sphere_session
from edgedeform.app.cli import main
from edgedeform.app.paths import REPO
from edgedeform.core.errors import MeshReadError
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import write_mesh

# -- triangle strips ----------------------------------------------------------------------------

STRIPS_VTK = """# vtk DataFile Version 4.2
one triangle and one strip of four points
ASCII
DATASET POLYDATA
POINTS 7 float
0 0 0 1 0 0 0 1 0 1 1 0 2 0 0 2 1 0 3 3 1
POLYGONS 1 4
3 0 1 2
TRIANGLE_STRIPS 1 5
4 1 3 4 5
"""


@pytest.mark.parametrize("suffix", [".vtk", ".vtp"])
def test_triangle_strips_are_triangulated_as_vtk_does(tmp_path, suffix):
    legacy = tmp_path / "strips.vtk"
    legacy.write_text(STRIPS_VTK)
    path = legacy
    if suffix == ".vtp":
        path = tmp_path / "strips.vtp"
        pv.read(legacy).save(path)
    mesh = read_mesh(path)
    reference = pv.read(path).triangulate()  # VTK's own decomposition
    assert mesh.n_cells == 3
    assert np.array_equal(mesh.regular_faces, reference.regular_faces)
    assert np.array_equal(mesh.regular_faces, [[0, 1, 2], [1, 3, 4], [4, 3, 5]])


# -- VTK reader errors by status ----------------------------------------------------------------


def test_a_binary_vtk_with_bytes_removed_at_polygons_is_refused(tmp_path, capfd):
    data = write_mesh(bumpy_sphere(2), tmp_path / "whole.vtk").read_bytes()
    at = data.index(b"POLYGONS")
    cut = tmp_path / "cut.vtk"
    cut.write_bytes(data[:at] + data[at + 8:])  # VTK says "Unrecognized keyword", no "error"
    (tmp_path / "whole.vtk").unlink()
    graph_refuses(tmp_path, capfd, cut, "is corrupt or truncated (VTK: Unrecognized keyword")


# -- OBJ ------------------------------------------------------------------------------------------


def obj_text() -> str:
    mesh = bumpy_sphere(3)
    rows = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(mesh.points).tolist()]
    rows += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.regular_faces.tolist()]
    return "\n".join(rows) + "\n"


def test_an_obj_cut_like_an_interrupted_download_is_refused(tmp_path, capfd):
    text = obj_text()
    cut = tmp_path / "cut.obj"
    cut.write_text(text[: len(text) * 13 // 20])
    graph_refuses(tmp_path, capfd, cut, "truncated")
    whole = tmp_path / "whole.obj"
    whole.write_text(text)
    assert read_mesh(whole).n_points == 642


@pytest.mark.parametrize("edit, pattern", [
    (lambda t: t.replace("f 1 ", "f 0 ", 1), "refer to vertices that do not exist"),
    (lambda t: t.rstrip("\n").rsplit(" ", 1)[0], "ends in the middle of a line"),  # f a b|
    (lambda t: t.rstrip("\n").rsplit(" ", 2)[0], "ends in the middle of a line"),  # f a|
], ids=["index-0", "two-vertex-face-cut", "one-vertex-face-cut"])  # fmt: skip
def test_invalid_obj_faces_are_refused(tmp_path, capfd, edit, pattern):
    path = tmp_path / "bad.obj"
    path.write_text(edit(obj_text()))
    graph_refuses(tmp_path, capfd, path, pattern)


def test_an_obj_without_a_final_line_end_after_a_comment_still_reads(tmp_path):
    path = tmp_path / "ok.obj"
    path.write_text(obj_text() + "# exported by hand")
    assert read_mesh(path).n_cells == 1280


def test_obj_index_0_no_longer_names_the_vertex_after_the_face(tmp_path):
    path = tmp_path / "zero.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\nv 5 5 5\n")
    with pytest.raises(MeshReadError, match="do not exist"):
        read_mesh(path)


# -- binary PLY, faces of mixed sizes ---------------------------------------------------------


def mixed_ply(order: str, count_type: str = "uchar", n_faces: int = 4000):
    """A binary PLY of polygons of 3, 4 and 5 corners with a per-face tag after the list;
    returns (bytes, faces, quality)."""
    rng = np.random.default_rng(5)
    points = rng.random((500, 3)).astype(order + "f4")
    quality = rng.random(500).astype(order + "f8")
    rows, faces = [], []
    count_dtype = {"uchar": "u1", "char": "i1", "int": "i4", "ushort": "u2"}[count_type]
    for index in range(n_faces):
        size = 3 + index % 3  # triangles, quads, pentagons
        face = rng.integers(0, 500, size)
        faces.append(face)
        rows.append(np.array([size], order + count_dtype).tobytes()
                    + face.astype(order + "i4").tobytes()
                    + np.array([index], order + "u2").tobytes())  # fmt: skip
    vertices = np.empty(500, [("p", order + "f4", 3), ("q", order + "f8")])
    vertices["p"], vertices["q"] = points, quality
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex 500\nproperty float x\nproperty float y\n"
              f"property float z\nproperty double quality\nelement face {n_faces}\n"
              f"property list {count_type} int vertex_indices\nproperty ushort tag\n"
              "end_header\n").encode()  # fmt: skip
    return header + vertices.tobytes() + b"".join(rows), faces, quality


@pytest.mark.parametrize("order, count_type", [("<", "uchar"), (">", "char"), ("<", "int"),
                                                (">", "ushort")])  # fmt: skip
def test_binary_ply_faces_of_mixed_sizes(tmp_path, order, count_type):
    data, faces, quality = mixed_ply(order, count_type)
    path = tmp_path / "mixed.ply"
    path.write_bytes(data)
    mesh = read_mesh(path)
    fans = [(f[0], f[j], f[j + 1]) for f in faces for j in range(1, len(f) - 1)]
    assert np.array_equal(mesh.regular_faces, fans)  # the fan of every face, in file order
    reference = pv.read(path)  # VTK's PLY reader, which has no such slow path
    assert np.allclose(mesh.points, reference.points)
    assert np.array_equal(mesh.point_data["quality"], quality)
    assert reference.n_cells == len(faces)


def test_binary_ply_mixed_faces_cut_or_negative_are_refused(tmp_path, capfd):
    data, _, _ = mixed_ply("<", "char", 50)
    cut = tmp_path / "cut.ply"
    cut.write_bytes(data[:-7])
    graph_refuses(tmp_path, capfd, cut, "truncated binary PLY")
    body = bytearray(data)
    first = data.index(b"end_header\n") + 11 + 500 * 20
    body[first + 15] = 0xFF  # the second face's count (after a 15-byte triangle row): -1
    negative = tmp_path / "negative.ply"
    negative.write_bytes(bytes(body))
    graph_refuses(tmp_path, capfd, negative, "truncated binary PLY")


# -- VTP that unpacks to far more than its size -------------------------------------------------


def test_a_vtp_compression_bomb_is_refused_before_it_is_loaded(tmp_path, capfd):
    bomb = pv.PolyData()
    bomb.points = np.zeros((2_000_000, 3))
    bomb.point_data["zero"] = np.zeros(2_000_000)
    path = tmp_path / "bomb.vtp"
    bomb.save(path)  # zlib: ~150 KB for 64 MB of arrays
    assert path.stat().st_size < 1 << 20
    graph_refuses(tmp_path, capfd, path, "more than 64 times its size")


# -- a target beyond the solve's reach ----------------------------------------------------------


@pytest.mark.parametrize("factor", [1e20, 1e150, 1e308])
def test_a_target_beyond_the_solves_reach_is_refused_naming_the_handle(tmp_path, capfd,
                                                                        factor):  # fmt: skip
    _, session, _ = sphere_session(tmp_path, 2, 20, 3, 10, 1.5)
    document = json.loads(session.read_text())
    vertex = document["moved"][0]["vertex"]
    document["moved"][0]["to"] = [factor * c for c in document["moved"][0]["to"]]
    session.write_text(json.dumps(document))
    out = tmp_path / "out.ply"
    line = one_line_error(main(["deform", str(session), "-o", str(out)]), capfd,
                    f"the target of vertex {vertex} is")  # fmt: skip
    assert "times the mesh's size" in line and not out.exists()


def test_a_far_but_representable_target_still_deforms(tmp_path, capfd):
    _, session, d = sphere_session(tmp_path, 2, 20, 3, 10, 1e4)
    out = tmp_path / "out.ply"
    assert main(["deform", str(session), "-o", str(out)]) == 0
    iterations = re.search(r"nodes, (\d+) iterations", capfd.readouterr().out)
    assert iterations and int(iterations.group(1)) > 0
    moved = read_mesh(out).points[d.node_vertex_ids[10]]
    assert np.linalg.norm(moved) > 100  # the handle went far out, not left at rest


# -- names that are not UTF-8 -------------------------------------------------------------------


def test_a_name_that_is_not_utf8_prints_under_pythonioencoding_utf8(tmp_path):
    _, session, _ = sphere_session(tmp_path, 2, 20, 3, 10, 1.3)
    name = b"caf\xe9-\xff.ply"  # Latin-1 bytes: not UTF-8
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONIOENCODING="utf-8")
    done = subprocess.run([sys.executable, "-m", "edgedeform.app.cli", "deform", session, "-o",
                           os.fsdecode(name)], cwd=tmp_path, capture_output=True, env=env,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr.decode(errors="replace")
    assert b"wrote " + name in done.stdout and b"Traceback" not in done.stderr
    assert (tmp_path / os.fsdecode(name)).is_file()
