"""Input that must be refused with one clear sentence: no crash, no traceback, no partial file.

The library raises a typed error; the CLI (run in process here, with the file descriptors
captured so that anything VTK prints shows up too) exits 2 with exactly one line on stderr.
Cases already covered elsewhere are not repeated: tests/test_intake.py (zero-byte STL, garbage
bytes, missing file, unknown extension, point cloud and NaN through ``prepare_mesh``),
tests/test_session.py (invalid documents, NaN targets) and tests/test_cli.py (malformed JSON,
missing mesh, out-of-range and non-key vertex ids, hash mismatch, too many nodes for ``graph``).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import bumpy_sphere, one_line_error, sphere_session
from edgedeform.app.cli import main
from edgedeform.app.paths import REPO
from edgedeform.core.errors import MeshReadError, MeshValidationError
from edgedeform.core.intake import prepare_mesh, read_mesh
from edgedeform.core.output import write_mesh

SPHERE = bumpy_sphere(2)
POINTS = np.asarray(SPHERE.points, dtype=np.float32)
FACES = np.asarray(SPHERE.regular_faces, dtype=np.int32)


def binary_stl() -> bytes:
    normals = np.zeros((len(FACES), 3), np.float32)
    rows = [struct.pack("<12fH", *n, *POINTS[a], *POINTS[b], *POINTS[c], 0)
            for n, (a, b, c) in zip(normals, FACES, strict=True)]  # fmt: skip
    return b"binary stl".ljust(80, b" ") + struct.pack("<I", len(FACES)) + b"".join(rows)


def ascii_stl() -> str:
    lines = ["solid s"]
    for a, b, c in FACES:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"vertex {x} {y} {z}" for x, y, z in POINTS[[a, b, c]].tolist()]
        lines += ["endloop", "endfacet"]
    return "\n".join(lines + ["endsolid s"]) + "\n"


def binary_ply(faces: np.ndarray = FACES) -> bytes:
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(POINTS)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\n"
              "property list uchar int vertex_indices\nend_header\n")  # fmt: skip
    rows = b"".join(struct.pack("<B3i", 3, *f) for f in faces)
    return header.encode() + POINTS.tobytes() + rows


def ascii_ply(with_faces: bool = True) -> str:
    n_faces = len(FACES) if with_faces else 0
    text = (f"ply\nformat ascii 1.0\nelement vertex {len(POINTS)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {n_faces}\n"
            "property list uchar int vertex_indices\nend_header\n")  # fmt: skip
    text += "".join(f"{x} {y} {z}\n" for x, y, z in POINTS.tolist())
    if with_faces:
        text += "".join(f"3 {a} {b} {c}\n" for a, b, c in FACES.tolist())
    return text


def obj(points=POINTS, faces=FACES) -> str:
    return "".join(f"v {x} {y} {z}\n" for x, y, z in np.asarray(points).tolist()) + "".join(
        f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in np.asarray(faces).tolist()
    )


def off(points=POINTS, faces=FACES) -> str:
    text = f"OFF\n{len(points)} {len(faces)} 0\n"
    text += "".join(f"{x} {y} {z}\n" for x, y, z in np.asarray(points).tolist())
    return text + "".join(f"3 {a} {b} {c}\n" for a, b, c in np.asarray(faces).tolist())


def vtk_file(suffix: str) -> bytes:
    path = REPO / "out" / f"robust_refuse_source{suffix}"
    path.parent.mkdir(exist_ok=True)
    write_mesh(SPHERE, path)
    data = path.read_bytes()
    path.unlink()
    return data


def _with(points_edit=None, faces=FACES):
    points = POINTS.astype(np.float64)
    if points_edit is not None:
        points = points.copy()
        points_edit(points)
    return points, faces


NAN_POINTS, _ = _with(lambda p: p.__setitem__((4, 1), np.nan))
INF_POINTS, _ = _with(lambda p: p.__setitem__((7, 2), np.inf))
HUGE_POINTS, _ = _with(lambda p: p.__imul__(1.5e308))
FLAT_FACES = np.array([[0, 0, 1], [2, 3, 3], [5, 5, 5]])
RANDOM = np.random.default_rng(0).bytes(4000)

# name, file content, pattern of the one sentence
BAD_FILES = [
    *[(f"zero{s}", b"", "empty") for s in (".ply", ".obj", ".off", ".vtp", ".vtk")],
    ("comments.obj", "# only a comment\n", "holds no vertices"),
    ("header.off", "OFF\n", "no vertex and face counts"),
    ("one_triangle_short.stl", binary_stl()[:-50], "announces 320 triangles"),
    ("cut_inside_a_triangle.stl", binary_stl()[:-17], "announces 320 triangles"),
    ("header_only.stl", binary_stl()[:84], "announces 320 triangles"),
    ("cut_ascii.stl", ascii_stl()[:5000], "truncated ASCII STL"),
    ("cut_ascii.ply", ascii_ply()[:-4000], "truncated ASCII PLY"),
    ("cut_legacy.vtk", vtk_file(".vtk")[:-1500], "corrupt or truncated"),
    ("cut_xml.vtp", vtk_file(".vtp")[:-700], "corrupt or truncated"),
    ("short_v_line.obj", obj()[: obj().index("\nv ", 2000) + 5], "malformed OBJ"),
    ("index.obj", obj() + "f 1 2 999\n", "do not exist"),
    ("short_face_row.off", off()[: off().rindex(" ")], "truncated or malformed OFF"),
    ("index.off", off().replace("3 0 ", "3 700 ", 1), "do not exist"),
    *[(f"random{s}", RANDOM, "could not|not a|not an|corrupt|truncated|holds no|malformed")
      for s in (".stl", ".ply", ".obj", ".off", ".vtp", ".vtk")],  # fmt: skip
    ("cloud.ply", ascii_ply(with_faces=False), "no faces"),
    ("nan.obj", obj(NAN_POINTS), "NaN or infinite"),
    ("inf.off", off(INF_POINTS), "NaN or infinite"),
    ("huge.obj", obj(HUGE_POINTS), "too large"),
    ("flat.obj", obj(faces=FLAT_FACES), "only degenerate"),
]
# VTK's own PLY reader crashes the process (SIGSEGV) on these: they run in a subprocess so a
# regression cannot take the test run down with it.
CRASHERS = [
    ("cut_binary.ply", binary_ply()[:-1000], "truncated binary PLY"),
    ("cut_binary_vertices.ply", binary_ply()[:400], "truncated binary PLY"),
    ("big_index.ply", binary_ply(np.where(FACES == 5, 10**6, FACES)), "do not exist"),
    ("negative_index.ply", binary_ply(np.where(FACES == 5, -3, FACES)), "do not exist"),
]


def _write(folder: Path, name: str, content) -> Path:
    path = folder / name
    if isinstance(content, str):
        path.write_text(content)
    else:
        path.write_bytes(content)
    return path


@pytest.mark.parametrize("name, content, pattern", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_file_is_one_sentence_from_the_library(tmp_path, name, content, pattern):
    path = _write(tmp_path, name, content)
    with pytest.raises((MeshReadError, MeshValidationError), match=pattern) as error:
        prepare_mesh(read_mesh(path), source=str(path))
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("name, content, pattern", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_file_is_one_line_on_the_command_line(tmp_path, capfd, name, content, pattern):
    path = _write(tmp_path, name, content)
    out = tmp_path / "graph.vtp"
    status = main(["graph", str(path), "--nodes", "4", "-o", str(out)])
    one_line_error(status, capfd, pattern, out)


def test_crashing_ply_files_are_refused_in_a_real_process(tmp_path):
    env = dict(os.environ)
    code = (
        "import sys\nfrom edgedeform.core.intake import read_mesh\n"
        "from edgedeform.core.errors import MeshReadError\n"
        "for path in sys.argv[1:]:\n"
        "    try:\n        read_mesh(path)\n        print('read', path)\n"
        "    except MeshReadError as exc:\n        print(exc)\n"
    )
    paths = [_write(tmp_path, name, content) for name, content, _ in CRASHERS]
    done = subprocess.run([sys.executable, "-c", code, *map(str, paths)], capture_output=True,
                          text=True, env=env, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == len(CRASHERS)
    for line, (name, _, pattern) in zip(lines, CRASHERS, strict=True):
        assert name in line and pattern in line, line
    assert done.stderr.strip() == ""


def test_truncated_stl_is_not_read_in_part(tmp_path):
    """VTK reads the whole triangles of a cut binary STL and says nothing; intake refuses."""
    path = _write(tmp_path, "cut.stl", binary_stl()[:-50])
    with pytest.raises(MeshReadError, match="announces 320 triangles .* the file has"):
        read_mesh(path)
    whole = _write(tmp_path, "whole.stl", binary_stl())
    assert prepare_mesh(read_mesh(whole)).report.user_faces == len(FACES)


def test_valid_files_of_every_kind_still_read(tmp_path):
    """The checks above refuse nothing that is well formed (binary and ASCII variants)."""
    files = {"b.stl": binary_stl(), "a.stl": ascii_stl(), "b.ply": binary_ply(),
             "a.ply": ascii_ply(), "m.obj": obj(), "m.off": off(),
             "m.vtk": vtk_file(".vtk"), "m.vtp": vtk_file(".vtp")}  # fmt: skip
    for name, content in files.items():
        tri = prepare_mesh(read_mesh(_write(tmp_path, name, content)))
        assert len(tri.vertices) == len(POINTS) and len(tri.faces) == len(FACES), name


# -- sessions: deform, render and check refuse them alike ----------------------------------------


@pytest.fixture(scope="module")
def session_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sessions")
    mesh_path, session, _ = sphere_session(folder, 2, 20, 3, 10, 1.3)
    baseline = folder / "good.png"
    assert main(["render", str(session), "-o", str(baseline), "--size", "64", "48"]) == 0
    return folder, mesh_path, session, baseline


def _edit(document: dict, key: str, value):
    return {**document, key: value}


BAD_SESSIONS = [
    ("deep", lambda doc: "[" * 100_000 + "]" * 100_000, "unreadable JSON"),
    ("huge_integer", lambda doc: json.dumps(doc).replace('"nodes": 20', '"nodes": ' + "9" * 5000),
     "unreadable JSON"),  # fmt: skip
    ("zero_bytes", lambda doc: "", "malformed JSON"),
    ("not_utf8", lambda doc: b"\xff\xfe\x00garbage", "cannot read"),
    ("infinite_target", lambda doc: json.dumps(doc).replace(
        json.dumps(doc["moved"][0]["to"][0]), "Infinity", 1), "finite"),  # fmt: skip
    ("overflowing_target", lambda doc: json.dumps(doc).replace(
        json.dumps(doc["moved"][0]["to"][0]), "1e400", 1), "finite"),  # fmt: skip
    ("nan_setting", lambda doc: _edit(doc, "solver", {"w_reg": float("nan")}), "finite"),
    ("moved_twice", lambda doc: _edit(doc, "moved", doc["moved"] * 2), "moved twice"),
    ("too_many_nodes", lambda doc: _edit(doc, "graph", {**doc["graph"], "nodes": 5000}),
     "fewer than"),  # fmt: skip
    ("float_vertex", lambda doc: _edit(doc, "fixed", [1.5]), 'vertex id in "fixed"'),
    ("mesh_is_a_folder", lambda doc: _edit(doc, "mesh", "."), "does not exist"),
    ("bad_mesh", lambda doc: _edit(doc, "mesh", "cut.stl"), "announces 320 triangles"),
]


@pytest.mark.parametrize("command", ["deform", "render", "check"])
@pytest.mark.parametrize("name, edit, pattern", BAD_SESSIONS, ids=[c[0] for c in BAD_SESSIONS])
def test_bad_session_is_one_line_for_every_command(session_folder, capfd, command, name, edit,
                                                   pattern):  # fmt: skip
    folder, mesh_path, session, baseline = session_folder
    _write(folder, "cut.stl", binary_stl()[:-50])
    document = json.loads(session.read_text())
    document.pop("mesh_sha256")
    bad = _write(folder, f"bad_{name}.json", edit(document) if not isinstance(
        edit(document), dict) else json.dumps(edit(document)))  # fmt: skip
    out = folder / f"out_{command}_{name}{'.ply' if command == 'deform' else '.png'}"
    argv = [command, str(bad), "-o", str(out)]
    if command == "check":
        argv += ["--baseline", str(baseline)]
    one_line_error(main(argv), capfd, pattern, out)


def test_a_session_refuses_a_changed_mesh_before_any_work(session_folder, tmp_path, capfd):
    folder, mesh_path, session, baseline = session_folder
    copy = tmp_path / "sphere.ply"
    data = bytearray(mesh_path.read_bytes())
    data[-5] ^= 1  # one bit of one face index
    copy.write_bytes(bytes(data))
    document = json.loads(session.read_text())
    document["mesh"] = str(copy)
    edited = _write(tmp_path, "s.json", json.dumps(document))
    out = tmp_path / "o.png"
    status = main(["render", str(edited), "-o", str(out)])
    one_line_error(status, capfd, "differs from the one this session was made on", out)
