"""Views and pictures of the editor in a real window under Xvfb: meshes open upright, the camera
stays on rebuild, the distortion colouring, the rest ghost and the status bar's fields.

Images are compared as in ``test_gui_window.py`` (same tolerance; EDGEDEFORM_RESET_BASELINES=1
rewrites the baselines, failures are copied to out/failed_images/).
"""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from conftest import BASELINE_TOLERANCE, baseline_error
from edgedeform.app.paths import REPO, shared_mesh
from edgedeform.app.render import compare_images
from edgedeform.core.intake import read_mesh
from gui_support import bent_creature, install_dialogs, show_editor, wait_idle

pytestmark = pytest.mark.gui

SAMPLE = REPO / "sample_meshes" / "creature.ply"
SIZE = (480, 360)
Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (x, y, z) → (x, z, -y)


@pytest.fixture
def dialogs(monkeypatch):
    return install_dialogs(monkeypatch)


@pytest.fixture
def window(qtbot, dialogs, tmp_path, monkeypatch):
    w = show_editor(qtbot, monkeypatch, tmp_path, size=(1100, 760))
    w.plotter.setFixedSize(*SIZE)
    qtbot.waitUntil(lambda: tuple(w.plotter.window_size) == SIZE)
    w.act_help_overlay.setChecked(False)
    yield w
    w.close()


def test_a_y_up_mesh_opens_upright(window, tmp_path):
    """The creature turned Y-up opens exactly as the Z-up creature does (the views turn with the
    detected up axis), and the Y-up lion scan opens standing (baseline)."""
    w = window
    w.open_mesh(SAMPLE, build=False)
    assert w.scene.up == "+z"
    z_up = w.export_screenshot(tmp_path / "z_up.png")
    mesh = read_mesh(SAMPLE)
    mesh.points = np.asarray(mesh.points) @ Z_TO_Y.T
    turned = tmp_path / "creature_y_up.ply"
    mesh.save(turned)
    w.open_mesh(turned, build=False)
    assert w.scene.up == "+y"
    y_up = w.export_screenshot(tmp_path / "y_up.png")
    assert compare_images(y_up, z_up) <= BASELINE_TOLERANCE
    w.set_up_axis("+z")  # the user's pick wins: the turned creature lies on its back
    lying = w.export_screenshot(tmp_path / "lying.png")
    assert compare_images(lying, z_up) > 5 * BASELINE_TOLERANCE
    w.set_up_axis("auto")
    assert w.scene.up == "+y" and w.act_up["auto"].isChecked()

    lion = shared_mesh("lion_deftransfer_reference_5000v.obj")
    if lion is None:
        pytest.skip("the lion is not in ../shared/meshes")
    w.open_mesh(lion, build=False)
    assert w.scene.up == "+y"
    image = w.export_screenshot(tmp_path / "lion.png")
    assert baseline_error(image, "gui_lion_upright.png") <= BASELINE_TOLERANCE
    assert pv.read(image).dimensions[:2] == SIZE


def test_rebuild_keeps_the_camera_distortion_shows_and_displacement_saves(
    window, qtbot, tmp_path, dialogs
):
    w = window
    w.panel.nodes.setValue(40)
    w.open_mesh(SAMPLE)
    wait_idle(qtbot, w)
    w.plotter.camera.azimuth = 30.0  # the user turned the view
    w.plotter.camera.elevation = 10.0
    before = np.array(w.plotter.camera_position.to_list())
    w.panel.nodes.setValue(50)
    w.build_graph()
    wait_idle(qtbot, w)
    assert w.model.deformer.n_nodes == 50
    after = np.array(w.plotter.camera_position.to_list())
    assert np.allclose(before, after)

    d = w.model.deformer
    w.model.fix(int(d.node_vertex_ids[0]))
    w.model.move(int(d.node_vertex_ids[30]), d.rest_positions[30] + [0.0, 0.0, 0.5])
    w.act_distortion.setChecked(True)
    shown = np.array(w.scene.surface.point_data["distortion"])  # a copy: drawn data change
    np.testing.assert_array_equal(shown, 100.0 * w.model.distortion(w.scene.surface.points))
    assert shown.max() > 0.01
    w.model.move(int(d.node_vertex_ids[30]), d.rest_positions[30] + [0.0, 0.0, 1.0])
    assert np.asarray(w.scene.surface.point_data["distortion"]).mean() > shown.mean()  # follows
    w.act_distortion.setChecked(False)
    assert not w.scene.surface_actor.GetMapper().GetScalarVisibility()

    w.act_save_displacement.setChecked(True)
    saved = pv.read(w.save_mesh(tmp_path / "bent.vtp"))
    rest = read_mesh(SAMPLE)
    np.testing.assert_allclose(saved.point_data["displacement"],
                               np.asarray(saved.points, float) - np.asarray(rest.points, float),
                               atol=1e-6)  # fmt: skip
    assert saved.point_data["displacement_magnitude"].max() > 0.1
    assert w.save_mesh(tmp_path / "bent.ply") is None and not (tmp_path / "bent.ply").exists()
    assert "needs a .vtp or .vtk output" in dialogs.errors[-1]


def test_distortion_colouring_matches_baseline_and_the_ghost_shows_the_rest(window, tmp_path):
    """The surface coloured by a_i of a fixed bend (inputs fixed here, not from the solver), then
    the rest shape's ghost on top of it."""
    from edgedeform.core.distortion import VertexDistortion
    from edgedeform.core.intake import prepare_mesh

    w = window
    mesh, rest_frame, frame = bent_creature(SAMPLE)
    tri = prepare_mesh(mesh)
    values = VertexDistortion(tri.vertices, tri.faces, tri.user_to_vertex)(frame.points)
    assert values.max() > 0.05 and np.median(values) < 1e-9  # bent neck, rigid body
    w.scene.set_mesh(mesh, rest_frame)
    w.scene.reset_camera(mesh.bounds)
    w.scene.update(frame)
    plain = w.export_screenshot(tmp_path / "plain.png")
    w.scene.set_distortion(values)
    image = w.export_screenshot(tmp_path / "distortion.png")
    assert baseline_error(image, "gui_distortion.png") <= BASELINE_TOLERANCE
    assert compare_images(plain, image) > 5 * BASELINE_TOLERANCE  # the comparison can fail
    assert np.array_equal(w.scene.surface.point_data["distortion"], 100.0 * values)  # percent
    w.scene.set_ghost(True)
    ghosted = w.export_screenshot(tmp_path / "ghost.png")
    assert compare_images(ghosted, image) > 2 * BASELINE_TOLERANCE  # a small region changes
    assert np.array_equal(w.scene.ghost_actor.GetMapper().GetInput().points, rest_frame.points)
    w.scene.set_ghost(False)
    w.scene.set_distortion(None)
    assert compare_images(w.export_screenshot(tmp_path / "off.png"), plain) == 0.0


def test_node_spheres_follow_the_local_spacing():
    """0.25 × the median length of each node's edges, clipped to the diagonal's fractions."""
    from edgedeform.app.gui.scene import RADIUS_MAX_OF_DIAGONAL, RADIUS_MIN_OF_DIAGONAL, node_radii

    # A chain 0-1-2-3 with spacings 1, 1, 4 and a lone node 4; diagonal 100.
    points = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [6, 0, 0], [50, 50, 50]], float)
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    radii = node_radii(points, edges, 100.0)
    expected = 0.25 * np.array([1.0, 1.0, 2.5, 4.0, 1.0])  # lone node: median of all edges
    assert np.allclose(radii, np.clip(expected, 100 * RADIUS_MIN_OF_DIAGONAL,
                                      100 * RADIUS_MAX_OF_DIAGONAL))  # fmt: skip
    assert np.allclose(node_radii(points, edges, 10.0), np.clip(expected, 0.03, 0.2))


def test_status_fields_never_overlap_nor_cut_a_number(window, qtbot):
    """In a narrow window each status field shows a head of its text cut between fields or
    words (marked " …", the whole text in the tooltip) and the fields do not overlap."""
    from edgedeform.app.gui.status import fit_fields

    w = window
    w.plotter.setMinimumSize(1, 1)
    w.plotter.setMaximumSize(16777215, 16777215)
    text = "solve 12.3 ms, 7 it · blend 4.56 ms · draw 135 ms · stopped at the iteration limit"
    w.mesh_label.setText("lion_deftransfer_reference_5000v.obj: 5,000 points, 9,996 faces")
    w.graph_label.setText("200 nodes, 1,234 edges")
    w.solve_label.setText(text)
    w.fps_label.setText("16 fps")
    for width in (1400, 700):
        w.resize(width, 500)
        qtbot.waitUntil(lambda width=width: abs(w.width() - width) < 50)
        qtbot.wait(30)
        labels = (w.mesh_label, w.graph_label, w.solve_label, w.fps_label)
        for label in labels:
            shown, full = label.text(), label.full_text()
            assert label.fontMetrics().horizontalAdvance(shown) <= label.contentsRect().width()
            assert label.toolTip() == full
            assert shown in (full, "…") or (shown.endswith(" …") and full.startswith(shown[:-2])
                                     and full[len(shown) - 2] in " ·,")  # fmt: skip
        boxes = sorted((label.geometry().left(), label.geometry().right()) for label in labels
                       if label.isVisible())  # fmt: skip
        assert all(a[1] < b[0] for a, b in zip(boxes, boxes[1:], strict=False))
    assert w.solve_label.text() != text  # 700 px is too narrow for all of it: it was cut
    # Cutting itself: between fields, then words; a number is never split.
    assert fit_fields(text, lambda t: len(t) <= 40) == "solve 12.3 ms, 7 it · blend 4.56 ms …"
    assert fit_fields(text, lambda t: len(t) <= 14) == "solve 12.3 …"
