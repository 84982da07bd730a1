"""The command line, run as a user would: a real process, real files, one-line errors."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, edgedeform
from conftest import sphere_session as make_sphere_session
from edgedeform.app.paths import SAMPLES
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import write_mesh


@pytest.fixture(scope="module")
def sphere_session(tmp_path_factory):
    """A small mesh and a session that fixes a few key points and moves one."""
    folder = tmp_path_factory.mktemp("session")
    mesh_path, session_path, d = make_sphere_session(folder, 3, 40, 4, 30, 1.5)
    return folder, mesh_path, session_path, d.deform()


def test_graph_command(tmp_path):
    mesh_path = write_mesh(bumpy_sphere(3), tmp_path / "sphere.stl")
    result = edgedeform("graph", mesh_path, "--nodes", "30", "-o", tmp_path / "g.vtp")
    assert result.returncode == 0, result.stderr
    graph = pv.read(tmp_path / "g.vtp")
    assert graph.n_points == 30 and graph.n_lines > 30
    ids = graph.point_data["vertex_id"]
    np.testing.assert_allclose(read_mesh(mesh_path).points[ids], graph.points)


def test_deform_command_matches_the_library_and_is_deterministic(sphere_session, tmp_path):
    folder, mesh_path, session_path, expected = sphere_session
    outputs = []
    for run in range(2):
        out = tmp_path / f"out{run}.ply"
        result = edgedeform("deform", session_path, "-o", out, "--graph-out", tmp_path / "g.vtp")
        assert result.returncode == 0, result.stderr
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1]
    np.testing.assert_array_equal(read_mesh(tmp_path / "out0.ply").points, expected.points)


def test_deform_writes_a_screenshot(sphere_session, tmp_path):
    _, _, session_path, _ = sphere_session
    shot = tmp_path / "shot.png"
    result = edgedeform("deform", session_path, "-o", tmp_path / "o.obj", "--screenshot", shot)
    assert result.returncode == 0, result.stderr
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # It says how it was made, like `edgedeform render` does: `check` can tell what it shows.
    from edgedeform.app.checks.images import read_png

    info = read_png(shot)
    assert info.size == (800, 600)
    metadata = info.metadata
    assert metadata["camera"] == "iso" and metadata["size"] == "800x600"
    assert metadata["session_sha256"] == hashlib.sha256(session_path.read_bytes()).hexdigest()
    assert metadata["role"] == "render"


def _assert_clean_failure(result, pattern, *unwritten: Path):
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("edgedeform: error:"), result.stderr
    assert "Traceback" not in result.stderr
    assert pattern in lines[0], lines[0]
    for path in unwritten:
        assert not path.exists()
        assert not list(path.parent.glob(f".{path.stem}*"))  # no temporary left either


def test_deform_refuses_to_overwrite_its_input(sphere_session):
    folder, mesh_path, session_path, _ = sphere_session
    before = mesh_path.read_bytes()
    result = edgedeform("deform", session_path, "-o", mesh_path)
    _assert_clean_failure(result, "refusing to overwrite")
    assert mesh_path.read_bytes() == before


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (lambda doc: "{not json", "malformed JSON"),
        (lambda doc: {**doc, "mesh": "missing.ply"}, "does not exist"),
        (lambda doc: {**doc, "fixed": [10**9]}, "has 642 points"),
        (lambda doc: {**doc, "nodes": "many"}, '"nodes"'),
        (lambda doc: {**doc, "moved": [{"vertex": 1, "to": [0, 0]}]}, "three numbers"),
        (lambda doc: {**doc, "mesh_sha256": "0" * 64}, "differs"),
    ],
)
def test_bad_sessions_fail_in_one_line_without_output(sphere_session, tmp_path, edit, pattern):
    folder, mesh_path, session_path, _ = sphere_session
    document = json.loads(session_path.read_text())
    edited = edit(document)
    bad = folder / f"bad_{abs(hash(pattern))}.json"
    bad.write_text(edited if isinstance(edited, str) else json.dumps(edited))
    out = tmp_path / "never.ply"
    _assert_clean_failure(edgedeform("deform", bad, "-o", out), pattern, out)


def test_non_key_point_in_session_is_refused(sphere_session, tmp_path):
    folder, mesh_path, session_path, _ = sphere_session
    document = json.loads(session_path.read_text())
    graph = tmp_path / "g.vtp"
    edgedeform("graph", mesh_path, "--nodes", "40", "-o", graph)
    nodes = set(pv.read(graph).point_data["vertex_id"].tolist())
    document["fixed"] = [next(v for v in range(1000) if v not in nodes)]
    bad = tmp_path / "s.json"
    document["mesh"] = str(mesh_path)
    bad.write_text(json.dumps(document))
    out = tmp_path / "o.ply"
    _assert_clean_failure(edgedeform("deform", bad, "-o", out), "not a key point", out)


def test_bad_meshes_fail_in_one_line(tmp_path):
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    out = tmp_path / "g.vtp"
    _assert_clean_failure(edgedeform("graph", empty, "-o", out), "empty", out)
    few = write_mesh(bumpy_sphere(1), tmp_path / "few.ply")
    _assert_clean_failure(edgedeform("graph", few, "--nodes", "500", "-o", out), "fewer", out)


def test_demo_writes_a_mesh_a_png_and_a_session_that_reproduces(tmp_path):
    result = edgedeform("demo", "--output-dir", tmp_path / "demo", "--nodes", "80")
    assert result.returncode == 0, result.stderr
    mesh = tmp_path / "demo" / "bar_deformed.ply"
    png = tmp_path / "demo" / "bar_deformed.png"
    session = tmp_path / "demo" / "bar_session.json"
    assert mesh.is_file() and png.is_file() and session.is_file()
    again = tmp_path / "again.ply"
    assert edgedeform("deform", session, "-o", again).returncode == 0
    np.testing.assert_array_equal(read_mesh(again).points, read_mesh(mesh).points)
    bar = read_mesh(SAMPLES / "bar.ply")
    assert not np.allclose(read_mesh(mesh).points, bar.points)


def test_terminal_progress_counts_from_the_first_report(capsys):
    """Quick work stays silent even when it starts late (slow loading before it); work that
    runs past the delay shows its progress and its end."""
    import time

    from edgedeform.app.progress import terminal_progress

    late = terminal_progress("quick", delay_s=0.2)
    time.sleep(0.3)  # loading before the work: not counted
    for fraction in (0.0, 0.5, 1.0):
        late(fraction)
    assert capsys.readouterr().err == ""
    slow = terminal_progress("slow", delay_s=0.05)
    slow(0.0)
    time.sleep(0.1)
    slow(1.0)
    assert capsys.readouterr().err.splitlines()[-1] == "slow: 100%"
