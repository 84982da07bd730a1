"""Session files: round trip bit for bit, relative mesh paths, validation with clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import bumpy_sphere

from core import Deformer, SessionError
from core.intake import file_sha256, read_mesh
from core.output import write_mesh
from core.session import build_deformer, load_session, save_session, session_from_deformer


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
        ({"edgedeform_session": 1}, '"mesh"'),
        ({"edgedeform_session": 1, "mesh": "a.ply", "k": 0}, '"k"'),
        ({"edgedeform_session": 1, "mesh": "a.ply", "weights": "cubic"}, '"weights"'),
        ({"edgedeform_session": 1, "mesh": "a.ply", "fixed": [-1]}, 'vertex id in "fixed"'),
        (
            {
                "edgedeform_session": 1,
                "mesh": "a.ply",
                "fixed": [1],
                "moved": [{"vertex": 1, "to": [0, 0, 0]}],
            },
            "named twice",
        ),
        ({"edgedeform_session": 1, "mesh": "a.ply", "solver": {"w_reg": -1}}, "positive"),
        ({"edgedeform_session": 1, "mesh": "a.ply", "solver": {"speed": 1}}, "unknown"),
    ],
)
def test_invalid_documents_are_refused(tmp_path, document, pattern):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(document))
    with pytest.raises(SessionError, match=pattern):
        load_session(path)


def test_non_finite_targets_are_refused(tmp_path):
    path = tmp_path / "s.json"
    path.write_text('{"edgedeform_session": 1, "mesh": "a.ply", '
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
