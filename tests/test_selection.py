"""Region selections: radius picks and survey .sel files."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_mesh
from edgedeform.core import ConstraintError, Deformer
from edgedeform.core.intake import read_mesh
from edgedeform.core.selection import read_selection, vertices_within


def test_vertices_within_matches_a_direct_check():
    points = np.random.default_rng(0).random((500, 3))
    ids = vertices_within(points, points[7], 0.2)
    assert 7 in ids
    np.testing.assert_array_equal(ids, np.flatnonzero(((points - points[7]) ** 2).sum(1) <= 0.04))


def test_selection_file_errors(tmp_path):
    path = tmp_path / "a.sel"
    path.write_text("# header\n0\n1\n2\n")
    assert read_selection(path, 3)["handle"].tolist() == [2]
    with pytest.raises(ConstraintError, match="entries"):
        read_selection(path, 4)
    path.write_text("0\n5\n1\n")
    with pytest.raises(ConstraintError, match="0 \\(fixed\\)"):
        read_selection(path, 3)


@pytest.mark.realmesh
def test_bar_survey_selection_bends_the_bar():
    mesh = read_mesh(shared_mesh("bar_deformation_survey_6084v.off"))
    selection = read_selection(shared_mesh("constraints/bar_deformation_survey.sel"), mesh.n_points)
    d = Deformer(mesh, nodes=150)
    points = np.asarray(mesh.points)
    d.fix(selection["fixed"])
    turn = np.array([[-0.707107, -0.707107, 0], [0.707107, -0.707107, 0], [0, 0, 1]])
    handle = selection["handle"]
    d.move(dict(zip(handle.tolist(), points[handle] @ turn.T, strict=True)))
    out = np.asarray(d.deform().points)
    diagonal = np.linalg.norm(np.ptp(points, axis=0))
    assert np.isfinite(out).all()
    assert np.abs(out[selection["fixed"]] - points[selection["fixed"]]).max() < 0.02 * diagonal
    assert np.linalg.norm(out[handle] - points[handle] @ turn.T, axis=1).mean() < 0.05 * diagonal
