"""Up-axis detection and views turned to an up axis (``app.render``), against shapes whose up is
known by construction and the real scans of ../shared/meshes (skipped when absent)."""

from __future__ import annotations

import numpy as np
import pytest
from edgedeform.app.paths import shared_mesh
from edgedeform.app.render import UP_AXES, VIEWS, camera_for_bounds, detect_up_axis, view_frame
from edgedeform.core.intake import read_mesh

# Y-up: x right, y up, front camera on +z. Maps Z-up coordinates (x, y, z) to (x, z, -y).
Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def lamp() -> np.ndarray:
    """Points of a frustum standing on +z's floor: a disc of radius 1 at z = 0 narrowing to
    radius 0.2 at z = 2 (rings of 24 points). It stands on its base; on its side it touches the
    floor along a line, upside down on the small disc."""
    angles = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    rings = [np.column_stack([r * np.cos(angles), r * np.sin(angles), np.full(24, z)])
             for z, r in zip(np.linspace(0, 2, 9), np.linspace(1.0, 0.2, 9), strict=True)]
    return np.vstack(rings)


def test_view_frame_is_a_rotation_mapping_z_to_up():
    for up in UP_AXES:
        frame = view_frame(up)
        assert np.allclose(frame.T @ frame, np.eye(3)) and np.isclose(np.linalg.det(frame), 1.0)
        axis = np.zeros(3)
        axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
        assert np.allclose(frame[:, 2], axis)
    assert np.allclose(view_frame("+z"), np.eye(3))
    assert np.allclose(view_frame("+y"), Z_TO_Y)


def test_views_of_a_turned_mesh_are_the_turned_views():
    """A Z-up box seen from any view equals the same box turned Y-up, seen with up="+y"."""
    corners = np.array([[x, y, z] for x in (0, 3) for y in (-1, 1) for z in (2, 2.5)], float)
    turned = corners @ Z_TO_Y.T
    for view in VIEWS:
        bounds = np.column_stack([corners.min(0), corners.max(0)]).ravel()
        bounds_turned = np.column_stack([turned.min(0), turned.max(0)]).ravel()
        position, focal, up = (np.array(v) for v in camera_for_bounds(bounds, view))
        position_t, focal_t, up_t = (
            np.array(v) for v in camera_for_bounds(bounds_turned, view, up="+y")
        )
        assert np.allclose(Z_TO_Y @ position, position_t)
        assert np.allclose(Z_TO_Y @ focal, focal_t)
        assert np.allclose(Z_TO_Y @ up, up_t)
    with pytest.raises(ValueError):
        camera_for_bounds(bounds, "iso", up="up")


def test_a_lamp_is_found_upright_in_every_candidate_orientation():
    points = lamp()
    assert detect_up_axis(points) == "+z"
    assert detect_up_axis(points @ Z_TO_Y.T) == "+y"
    assert detect_up_axis(points * [1, 1, -1]) == "-z"
    assert detect_up_axis(points @ Z_TO_Y.T * [1, -1, 1]) == "-y"


def test_symmetric_and_degenerate_shapes_keep_z_up():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    assert detect_up_axis(cube) == "+z"
    assert detect_up_axis(np.zeros((10, 3))) == "+z"
    flat = np.column_stack([np.arange(10.0), np.arange(10.0) % 3, np.zeros(10)])
    assert detect_up_axis(flat) == "+z"


@pytest.mark.parametrize(
    ("name", "up"),
    [
        ("lion_deftransfer_reference_5000v.obj", "+y"),
        ("armadillo_stanford_remeshed_14587v.obj", "+y"),
        ("camel_deftransfer_reference_21887v.obj", "+y"),
        ("horse_deftransfer_reference_8431v.obj", "+y"),
        ("horse_gatech_cyberware_48485v.ply", "+z"),
        ("cactus_deformation_survey_5261v.off", "+z"),
    ],
)
def test_real_scans_open_upright(name, up):
    path = shared_mesh(name)
    if path is None:
        pytest.skip(f"{name} is not in ../shared/meshes")
    assert detect_up_axis(read_mesh(path).points) == up
