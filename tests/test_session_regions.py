"""Sessions keep landmarks and regions by definition, read with the rules of every other key;
the GUI's path (a Deformer with landmarks → session → deform) gives the same bytes."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from edgedeform.app.paths import SAMPLES
from edgedeform.core import Deformer
from edgedeform.core.errors import SessionError
from edgedeform.core.intake import read_mesh
from edgedeform.core.session import (
    build_deformer,
    load_session,
    save_session,
    session_from_deformer,
)


@pytest.fixture
def bar(tmp_path):
    path = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", path)
    return path


def _write(tmp_path, **keys):
    document = {"edgedeform_session": 2, "mesh": "bar.ply", "graph": {"nodes": 40}, **keys}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(document))
    return path


def test_regions_and_landmarks_round_trip(tmp_path, bar):
    (tmp_path / "holds.csv").write_text("label,x,y,z\nh,-5,0,0\n")
    (tmp_path / "tip.sel").write_text("\n".join("2" if i < 5 else "1" for i in range(4202)))
    path = _write(tmp_path, regions=[
        {"name": "left", "sphere": {"center": [-5, 0, 0], "radius": 0.5}},
        {"name": "holds", "landmarks": "holds.csv", "radius": 0.4},
        {"name": "tip", "sel": "tip.sel", "by": [0, 0.2, 0]},
    ], landmarks=[{"label": "a", "at": [5.0, 0.0, 0.5], "to": [5.0, 0.5, 0.5]},
                  {"label": "b", "at": [0.0, 0.5, 0.0]}])  # fmt: skip
    session = load_session(path)
    assert [r.kind for r in session.regions] == ["sphere", "landmarks", "sel"]
    assert session.landmarks[1].to is None
    again = tmp_path / "again.json"
    save_session(session, again)
    assert json.loads(again.read_text())["regions"] == json.loads(path.read_text())["regions"]
    a = build_deformer(session).deform()
    b = build_deformer(load_session(again)).deform()
    assert np.asarray(a.points).tobytes() == np.asarray(b.points).tobytes()


BAD = {
    "regions not a list": {"regions": {}},
    "region not an object": {"regions": [3]},
    "unknown region key": {"regions": [{"sphere": {"center": [0, 0, 0], "radius": 1}, "x": 1}]},
    "two kinds": {"regions": [{"sphere": {"center": [0, 0, 0], "radius": 1}, "sel": "a.sel"}]},
    "no kind": {"regions": [{"name": "x"}]},
    "negative radius": {"regions": [{"sphere": {"center": [0, 0, 0], "radius": -1}}]},
    "boolean radius": {"regions": [{"sphere": {"center": [0, 0, 0], "radius": True}}]},
    "nan center": {"regions": [{"sphere": {"center": [0, 1e999, 0], "radius": 1}}]},
    "short center": {"regions": [{"sphere": {"center": [0, 0], "radius": 1}}]},
    "landmarks without radius": {"regions": [{"landmarks": "a.csv"}]},
    "radius on a sphere": {"regions": [{"sphere": {"center": [0, 0, 0], "radius": 1},
                                        "radius": 2}]},  # fmt: skip
    "empty name": {"regions": [{"name": "", "sel": "a.sel"}]},
    "bad by": {"regions": [{"sel": "a.sel", "by": [1, "2", 3]}]},
    "landmarks not a list": {"landmarks": {"a": 1}},
    "landmark without at": {"landmarks": [{"label": "a"}]},
    "landmark unknown key": {"landmarks": [{"label": "a", "at": [0, 0, 0], "from": [0, 0, 0]}]},
    "empty label": {"landmarks": [{"label": " ", "at": [0, 0, 0]}]},
    "duplicate label": {"landmarks": [{"label": "a", "at": [0, 0, 0]},
                                      {"label": "a", "at": [1, 0, 0]}]},  # fmt: skip
    "nan target": {"landmarks": [{"label": "a", "at": [0, 0, 0], "to": [0, None, 0]}]},
    "econ": {"solver": {"econ": "median"}},
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_region_or_landmark_is_one_sentence(tmp_path, bar, case):
    path = _write(tmp_path, **BAD[case])
    with pytest.raises(SessionError) as caught:
        load_session(path)
    assert "\n" not in str(caught.value) and str(path) in str(caught.value)


def test_regions_that_do_not_fit_the_mesh_are_refused(tmp_path, bar):
    for keys, message in (
        ({"regions": [{"name": "far", "sphere": {"center": [50, 0, 0], "radius": 1}}]},
         '"far" holds no vertex'),
        ({"regions": [{"sel": "missing.sel"}]}, "cannot read the selection"),
        ({"landmarks": [{"label": "off", "at": [0, 0, 9]}]}, "'off' is 8.5 from the surface"),
    ):  # fmt: skip
        with pytest.raises(SessionError, match=message):
            build_deformer(load_session(_write(tmp_path, **keys)))


def test_deformer_with_landmarks_to_session_to_deform_is_byte_identical(tmp_path, bar):
    """What the GUI saves: the Deformer's landmarks (held and moved) go into the session, and the
    session deforms to the same bytes as the Deformer did."""
    d = Deformer(read_mesh(bar), nodes=40)
    d.fix(d.node_vertex_ids[np.argsort(d.rest_positions[:, 0])[:3]])
    d.move_points(["a", "b"], np.array([[5.0, 0.1, 0.5], [4.0, 0.5, 0.2]]),
                  [(5.0, 1.0, 0.5), None])  # fmt: skip
    direct = np.asarray(d.deform().points).tobytes()
    path = save_session(session_from_deformer(d, bar), tmp_path / "gui.json")
    document = json.loads(path.read_text())
    assert [m["label"] for m in document["landmarks"]] == ["a", "b"]
    assert "to" not in document["landmarks"][1]
    again = build_deformer(load_session(path)).deform()
    assert np.asarray(again.points).tobytes() == direct
