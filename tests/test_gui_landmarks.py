"""File ▸ Load landmarks in the real window: markers, lines and labels drawn, residuals in the
side panel, and GUI → session → ``edgedeform deform`` byte-identical with landmarks."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from edgedeform.app.gui.landmarks import LandmarkLayer
from edgedeform.app.paths import REPO
from edgedeform.core.intake import prepare_mesh, read_mesh
from edgedeform.core.landmarks import markups_json
from gui_support import open_editor, wait_idle
from PySide6.QtWidgets import QFileDialog

pytestmark = pytest.mark.gui

SAMPLE = REPO / "sample_meshes" / "creature.ply"


@pytest.fixture
def opened(qtbot, tmp_path, monkeypatch):
    mesh = tmp_path / "creature.ply"
    shutil.copyfile(SAMPLE, mesh)
    window, dialogs = open_editor(qtbot, monkeypatch, tmp_path, mesh, nodes=60,
                                  size=(1100, 760))  # fmt: skip
    yield window, mesh, dialogs
    window.close()


def _files(tmp_path, mesh):
    tri = prepare_mesh(read_mesh(mesh))
    centroids = tri.vertices[tri.faces].mean(axis=1)
    head = centroids[np.argsort(-centroids[:, 0])[:2]]
    feet = centroids[np.argsort(centroids[:, 2])[:1]]
    at = np.vstack([head, feet])
    to = at + [[0.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]]
    labels = ["nose", "crown", "foot"]
    source, target = tmp_path / "from.mrk.json", tmp_path / "to.mrk.json"
    source.write_text(markups_json(labels, at * [-1, -1, 1], "RAS"))  # converted on loading
    target.write_text(markups_json(labels, to, "LPS"))
    return source, target, at, to


def test_loaded_landmarks_are_drawn_with_residuals_and_saved_in_the_session(opened, tmp_path,
                                                                            monkeypatch):
    window, mesh, dialogs = opened
    source, target, at, to = _files(tmp_path, mesh)
    answers = iter([(str(source), ""), (str(target), "")])
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: next(answers))
    window.act_load_landmarks.trigger()
    assert dialogs.errors == []
    layer: LandmarkLayer = window.landmarks
    d = window.model.deformer
    assert list(d.points) == ["nose", "crown", "foot"]
    np.testing.assert_allclose([h.at for h in d.points.values()], at, atol=1e-12)
    assert window.model.dirty
    # Markers where the landmarks are now, on the shown surface, and their targets.
    shown = np.asarray(window.scene.surface.points, dtype=np.float64)
    np.testing.assert_allclose(layer.markers.points, d.point_positions(shown), atol=1e-5)
    np.testing.assert_allclose(layer.targets.points, to, atol=1e-6)
    for name in ("landmark-markers", "landmark-targets", "landmark-lines",
                 "landmark-labels-labels"):
        assert name in window.plotter.actors
    # The residuals in the panel are those of the shown surface.
    residuals = np.linalg.norm(d.point_positions(shown) - to, axis=1)
    np.testing.assert_allclose(layer.residuals, residuals, atol=1e-5)
    assert "nose:" in layer.info.text() and "RMS" in layer.info.text()
    assert layer.residuals.max() < 1e-2
    # GUI → session → deform: the same bytes.
    out_mesh, out_session = tmp_path / "gui.ply", tmp_path / "gui.json"
    saves = iter([(str(out_mesh), ""), (str(out_session), "")])
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: next(saves))
    window.act_save_mesh.trigger()
    window.act_save_session.trigger()
    assert dialogs.errors == []
    document = json.loads(out_session.read_text())
    assert [m["label"] for m in document["landmarks"]] == ["nose", "crown", "foot"]
    from edgedeform.app.cli import main

    cli_out = tmp_path / "cli.ply"
    assert main(["deform", str(out_session), "-o", str(cli_out)]) == 0
    assert cli_out.read_bytes() == out_mesh.read_bytes()


def test_landmarks_survive_a_graph_rebuild_and_a_session_reload(opened, tmp_path, qtbot):
    window, mesh, dialogs = opened
    source, target, _, _ = _files(tmp_path, mesh)
    assert window.load_landmarks(source, target) == 3
    window.panel.nodes.setValue(50)
    window.build_graph()
    wait_idle(qtbot, window)
    assert list(window.model.deformer.points) == ["nose", "crown", "foot"]
    session = tmp_path / "s.json"
    window.save_session(session)
    window.load_session(session)
    wait_idle(qtbot, window)
    assert list(window.model.deformer.points) == ["nose", "crown", "foot"]
    assert not window.model.dirty and dialogs.errors == []


def test_a_slicer_template_point_not_placed_is_left_out_and_said(opened, tmp_path):
    """A control point Slicer saved without a position, in both files, is not loaded, and the
    status bar says one was left out."""
    window, mesh, dialogs = opened
    source, target, _, _ = _files(tmp_path, mesh)
    for path in (source, target):
        document = json.loads(path.read_text())
        document["markups"][0]["controlPoints"].append(
            {"label": "tail", "position": "", "positionStatus": "undefined"})
        path.write_text(json.dumps(document))
    assert window.load_landmarks(source, target) == 3
    assert dialogs.errors == [] and list(window.model.deformer.points) == ["nose", "crown", "foot"]
    assert "1 not placed, left out" in window.statusBar().currentMessage()


def test_a_bad_landmark_file_is_one_error_dialog(opened, tmp_path):
    window, mesh, dialogs = opened
    (tmp_path / "bad.mrk.json").write_text('{"markups": [{"coordinateSystem": "IJK"}]}')
    source, _, _, _ = _files(tmp_path, mesh)
    window.load_landmarks(source, tmp_path / "bad.mrk.json")
    assert len(dialogs.errors) == 1 and "unknown coordinate system" in dialogs.errors[0]
    assert window.model.deformer.points == {}


def test_a_landmark_marker_is_dragged_like_a_node(opened, tmp_path, qtbot):
    from gui_support import drag, widget_point

    window, mesh, dialogs = opened
    source, target, _, to = _files(tmp_path, mesh)
    window.load_landmarks(source, target)
    window.scene.reset_camera(view="front")
    window.editor.render()
    layer = window.landmarks
    d = window.model.deformer
    marker = np.asarray(layer.markers.points)[2]  # the foot: held where it is
    x, y, _ = window.scene.world_to_display(marker)
    assert layer.landmark_at(int(round(x)), int(round(y))) == "foot"
    start = widget_point(window, (x, y))
    end = start + type(start)(0, -60)  # up the screen
    drag(qtbot, window, start, end)
    assert dialogs.errors == []
    moved = d.points["foot"].target
    assert moved[2] - to[2][2] > 0.05  # the target went up (front view: z is up)
    assert abs(moved[1] - to[2][1]) < 1e-9  # in the plane facing the camera (front: normal y)
    shown = np.asarray(window.scene.surface.points, dtype=np.float64)
    assert np.linalg.norm(d.point_positions(shown)[2] - moved) < 1e-2  # the mesh followed
    np.testing.assert_allclose(layer.targets.points[2], moved)


def test_loading_and_dragging_landmarks_are_undo_steps(opened, tmp_path, qtbot, monkeypatch):
    """A landmark load and a marker drag are each one undo step, undone and redone with the
    keyboard shortcuts: the targets, the markers and the drawn surface come back exactly."""
    from gui_support import drag, widget_point
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    window, mesh, dialogs = opened
    source, target, _, to = _files(tmp_path, mesh)
    answers = iter([(str(source), ""), (str(target), "")])
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: next(answers))
    model, layer, scene = window.model, window.landmarks, window.scene
    scene.reset_camera(view="front")
    window.editor.render()
    rest = np.array(scene.surface.points)
    window.act_load_landmarks.trigger()
    assert dialogs.errors == [] and model.undo_label() == "load landmarks"
    assert window.act_undo.isEnabled()
    loaded = np.array(scene.surface.points)
    loaded_targets = np.array(layer.targets.points)
    x, y, _ = scene.world_to_display(np.asarray(layer.markers.points)[2])  # the foot
    start = widget_point(window, (x, y))
    drag(qtbot, window, start, start + type(start)(0, -60))
    assert model.undo_label() == "move landmark"
    moved = model.deformer.points["foot"].target.copy()
    assert moved[2] - to[2][2] > 0.05
    dragged = np.array(scene.surface.points)
    assert np.abs(dragged - loaded).max() > 1e-3

    def key(sequence: str) -> None:
        modifiers = Qt.KeyboardModifier.ControlModifier
        if sequence == "redo":
            modifiers |= Qt.KeyboardModifier.ShiftModifier
        QTest.keyClick(window.plotter, Qt.Key.Key_Z, modifiers)
        qtbot.wait(20)

    window.raise_()
    window.activateWindow()  # shortcuts need the active window (Xvfb has no window manager)
    qtbot.waitUntil(window.isActiveWindow, timeout=5000)
    key("undo")  # the drag
    np.testing.assert_array_equal(model.deformer.points["foot"].target, to[2])
    np.testing.assert_array_equal(np.array(layer.targets.points), loaded_targets)
    assert np.array(scene.surface.points).tobytes() == loaded.tobytes()
    assert model.undo_label() == "load landmarks" and model.redo_label() == "move landmark"
    key("undo")  # the load
    assert model.deformer.points == {} and layer.markers is None
    assert np.array(scene.surface.points).tobytes() == rest.tobytes()
    assert not layer.box.isVisible()
    key("redo")
    key("redo")
    assert list(model.deformer.points) == ["nose", "crown", "foot"]
    np.testing.assert_array_equal(model.deformer.points["foot"].target, moved)
    assert np.array(scene.surface.points).tobytes() == dragged.tobytes()
    assert dialogs.errors == []
