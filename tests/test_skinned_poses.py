"""tools/skinned_poses.py: the skinned humanoid of docs/QUALITY.md is what its text says."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from edgedeform.app.paths import REPO, SHARED_MESHES
from edgedeform.core.intake import read_mesh


def _tool():
    spec = importlib.util.spec_from_file_location(
        "skinned_poses", REPO / "tools" / "skinned_poses.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_bone_turns_its_far_part_rigidly_about_its_joint_and_leaves_the_rest():
    tool = _tool()
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.5, 0.5, (4000, 3))
    width = 0.01
    weights = tool.bone_weights(points, width)
    bones = [("arm_l", tool.SHOULDER_L, tool.Z, 50.0)]
    posed = tool.pose(points, weights, bones)
    rotation = tool.rotation(tool.Z, 50.0)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(rotation), 1.0)
    # Far past the shoulder (and above the waist) the arm turns rigidly about the joint ...
    far = (points[:, 0] < tool.SHOULDER_L[0] - 20 * width) & (points[:, 1] > 20 * width)
    turned = (points[far] - tool.SHOULDER_L) @ rotation.T + tool.SHOULDER_L
    np.testing.assert_allclose(posed[far], turned, atol=1e-6)
    # ... far on the other side nothing moves, and in between the blend lies between the two.
    still = points[:, 0] > tool.SHOULDER_L[0] + 20 * width
    np.testing.assert_allclose(posed[still], points[still], atol=1e-6)
    assert 0 < weights["arm_l"].min() and weights["arm_l"].max() < 1


def test_the_poses_have_the_rest_meshs_points_and_faces_and_repeat(tmp_path, monkeypatch):
    source = SHARED_MESHES / "armadillo_stanford_remeshed_14587v.obj"
    if not source.is_file():
        pytest.skip("the shared armadillo is not there")
    tool = _tool()
    monkeypatch.setattr("sys.argv", ["skinned_poses.py", str(tmp_path / "a")])
    tool.main()
    monkeypatch.setattr("sys.argv", ["skinned_poses.py", str(tmp_path / "b")])
    tool.main()
    rest = read_mesh(tmp_path / "a" / "armadillo_ref.obj")
    original = read_mesh(source)
    np.testing.assert_array_equal(np.asarray(rest.points), np.asarray(original.points))
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(rest.points), axis=0)))
    for name in ("arms", "legs", "head", "all"):
        a = (tmp_path / "a" / f"armadillo_{name}.obj").read_bytes()
        assert a == (tmp_path / "b" / f"armadillo_{name}.obj").read_bytes()  # deterministic
        posed = read_mesh(tmp_path / "a" / f"armadillo_{name}.obj")
        np.testing.assert_array_equal(posed.regular_faces, rest.regular_faces)
        moved = np.linalg.norm(np.asarray(posed.points) - np.asarray(rest.points), axis=1)
        assert 0.1 * diagonal < moved.max() < 0.35 * diagonal  # a real pose, not a wreck
