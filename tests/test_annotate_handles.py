"""``render --annotate`` draws every handle kind: soft vertex handles and landmarks (with their
targets) in their colours and in the legend, none of which the plain render has."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyvista as pv
from conftest import edgedeform
from edgedeform.app.annotate import LANDMARK_COLOR, LANDMARK_TARGET_COLOR, SOFT_FIXED_COLOR
from edgedeform.app.paths import SAMPLES
from test_annotate import has_colour


def test_annotate_draws_soft_handles_and_landmarks(tmp_path):
    shutil.copy(SAMPLES / "bar.ply", tmp_path / "bar.ply")
    session = tmp_path / "s.json"
    session.write_text(json.dumps({
        "edgedeform_session": 2, "mesh": "bar.ply", "graph": {"nodes": 40},
        "regions": [{"name": "left", "sphere": {"center": [-5, 0, 0], "radius": 1.5}}],
        "landmarks": [{"label": "tip", "at": [5.0, 0.02, 0.07], "to": [5.0, 1.5, 0.07]}],
    }))  # fmt: skip
    plain, marked = tmp_path / "plain.png", tmp_path / "marked.png"
    assert edgedeform("render", session, "-o", plain).returncode == 0
    result = edgedeform("render", session, "-o", marked, "--annotate")
    assert result.returncode == 0, result.stderr
    image = pv.read(marked).active_scalars.reshape(600, 800, -1)
    plain_image = pv.read(plain).active_scalars.reshape(600, 800, -1)
    for colour in (SOFT_FIXED_COLOR, LANDMARK_COLOR, LANDMARK_TARGET_COLOR):
        assert has_colour(image, colour, tolerance=25), colour
        assert not has_colour(plain_image, colour, tolerance=25), colour
    assert np.asarray(image).std() > 0
