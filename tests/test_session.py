"""Session files: round trip bit for bit, relative mesh paths, validation with clear errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import bumpy_sphere, edgedeform, sphere_session
from edgedeform.core import Deformer, SessionError
from edgedeform.core.intake import file_sha256, read_mesh
from edgedeform.core.output import write_mesh
from edgedeform.core.session import (
    build_deformer,
    load_session,
    save_session,
    session_from_deformer,
)


def test_round_trip_reproduces_the_deformation_exactly(tmp_path):
    (tmp_path / "meshes").mkdir()
    mesh_path = write_mesh(bumpy_sphere(3), tmp_path / "meshes" / "s.ply")
    d = Deformer(read_mesh(mesh_path), nodes=40, weights="uniform", k=5)
    d.fix(d.node_vertex_ids[[1, 2]])
    d.move({int(d.node_vertex_ids[9]): d.rest_positions[9] + [0.1 / 3, 0.2, -1 / 7]})
    expected = d.deform()
    (tmp_path / "sessions").mkdir()
    path = save_session(session_from_deformer(d, mesh_path), tmp_path / "sessions" / "a.json")
    document = json.loads(path.read_text())
    assert document["mesh"] == "../meshes/s.ply"  # relative to the session file
    assert document["mesh_sha256"] == file_sha256(mesh_path)
    assert document["graph"]["k"] == 5 and document["graph"]["weights"] == "uniform"
    session = load_session(path)
    again = build_deformer(session).deform()
    np.testing.assert_array_equal(again.points, expected.points)


@pytest.mark.parametrize(
    "document, pattern",
    [
        ([], "JSON object"),
        ({"mesh": "a.ply"}, "not an edgedeform session"),
        ({"edgedeform_session": 2}, '"mesh"'),
        ({"edgedeform_session": 2, "mesh": "a.ply", "k": 0}, '"k"'),
        ({"edgedeform_session": 2, "mesh": "a.ply", "weights": "cubic"}, '"weights"'),
        ({"edgedeform_session": 2, "mesh": "a.ply", "fixed": [-1]}, 'vertex id in "fixed"'),
        (
            {
                "edgedeform_session": 2,
                "mesh": "a.ply",
                "fixed": [1],
                "moved": [{"vertex": 1, "to": [0, 0, 0]}],
            },
            "named twice",
        ),
        ({"edgedeform_session": 2, "mesh": "a.ply", "solver": {"w_reg": -1}}, "positive"),
        ({"edgedeform_session": 2, "mesh": "a.ply", "solver": {"speed": 1}}, "unknown"),
    ],
)
def test_invalid_documents_are_refused(tmp_path, document, pattern):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(document))
    with pytest.raises(SessionError, match=pattern):
        load_session(path)


def test_non_finite_targets_are_refused(tmp_path):
    path = tmp_path / "s.json"
    path.write_text('{"edgedeform_session": 2, "mesh": "a.ply", '
                    '"moved": [{"vertex": 0, "to": [0, NaN, 0]}]}')  # fmt: skip
    with pytest.raises(SessionError, match="finite"):
        load_session(path)


def test_soft_handles_round_trip(tmp_path):
    mesh_path = write_mesh(bumpy_sphere(3), tmp_path / "s.ply")
    d = Deformer(read_mesh(mesh_path), nodes=40)
    others = np.setdiff1d(np.arange(d.tri.points.shape[0]), d.node_vertex_ids)
    d.fix([int(others[0]), int(d.node_vertex_ids[0])])
    d.move({int(others[5]): d.tri.points[others[5]] * 1.2})
    expected = d.deform()
    path = save_session(session_from_deformer(d, mesh_path), tmp_path / "a.json")
    document = json.loads(path.read_text())
    assert document["fixed"] == [int(d.node_vertex_ids[0])]
    assert document["soft_fixed"] == [int(others[0])]
    assert [m["vertex"] for m in document["soft_moved"]] == [int(others[5])]
    again = build_deformer(load_session(path)).deform()
    np.testing.assert_array_equal(again.points, expected.points)
    # "fixed" still insists on key points: a session naming another vertex there is refused.
    document["fixed"] = [int(others[1])]
    path.write_text(json.dumps(document))
    with pytest.raises(SessionError, match="not a key point"):
        build_deformer(load_session(path))


# -- issue 10's strict sessions, through the real CLI: one line, exit 2, nothing written ----------

STRICT_CASES = [
    ("misspelt_key", lambda d: {**{k: v for k, v in d.items() if k != "fixed"},
                                "fixd": d["fixed"]}, '"fixd"'),
    ("version_true", lambda d: {**d, "edgedeform_session": True}, "not an edgedeform session"),
    ("negative_w_rot", lambda d: {**d, "solver": {"w_rot": -1}}, '"w_rot"'),
    ("nan_w_reg", lambda d: {**d, "solver": {"w_reg": float("nan")}}, '"w_reg"'),
    ("nan_w_con", lambda d: {**d, "solver": {"w_con": float("nan")}}, '"w_con"'),
    ("negative_iterations", lambda d: {**d, "solver": {"max_iterations": -5}}, '"max_iterations"'),
    ("endless_solve", lambda d: {**d, "solver": {"max_iterations": 1e9, "epsilon": 1e-300}},
     '"epsilon"|"max_iterations"'),
    ("float_vertex", lambda d: {**d, "fixed": [3.7]}, 'vertex id in "fixed"'),
    ("bool_vertex", lambda d: {**d, "fixed": [True]}, 'vertex id in "fixed"'),
    ("bool_nodes", lambda d: {**d, "graph": {**d["graph"], "nodes": True}}, '"nodes"'),
    ("unknown_graph_key", lambda d: {**d, "graph": {**d["graph"], "speed": 2}}, '"speed"'),
]  # fmt: skip


@pytest.mark.parametrize("name, edit, pattern", STRICT_CASES, ids=[c[0] for c in STRICT_CASES])
def test_strict_session_is_refused_by_the_cli(tmp_path, name, edit, pattern):

    _, session_path, _ = sphere_session(tmp_path, 2, 20, 3, 8, 1.2)
    bad = tmp_path / f"{name}.json"
    bad.write_text(json.dumps(edit(json.loads(session_path.read_text()))))
    out = tmp_path / "out.ply"
    result = edgedeform("deform", bad, "-o", out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("edgedeform: error:"), lines
    assert re.search(pattern, lines[0]), lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["sphere.ply", "session.json", bad.name]
    )


def test_a_byte_order_mark_is_accepted(tmp_path):

    _, session_path, _ = sphere_session(tmp_path, 2, 20, 3, 8, 1.2)
    with_bom = tmp_path / "bom.json"
    with_bom.write_bytes(b"\xef\xbb\xbf" + session_path.read_bytes())
    plain = edgedeform("deform", session_path, "-o", tmp_path / "plain.ply")
    bom = edgedeform("deform", with_bom, "-o", tmp_path / "bom.ply")
    assert plain.returncode == bom.returncode == 0, bom.stderr
    assert (tmp_path / "plain.ply").read_bytes() == (tmp_path / "bom.ply").read_bytes()
