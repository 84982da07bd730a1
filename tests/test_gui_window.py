"""The interactive window, end to end: a real window under Xvfb, real VTK rendering, real mouse
events sent to the interactor widget, dialogs captured.

The mesh is the sample creature (8,001 points) with a 60-node graph, so each test builds in about
a second once numba's cache is warm.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from conftest import BASELINE_TOLERANCE, BASELINES, baseline_error
from edgedeform.app.gui.model import FIXED
from edgedeform.app.gui.state import STATE_DIR_ENV, read_recovery
from edgedeform.app.paths import REPO
from edgedeform.app.render import compare_images
from edgedeform.app.studies.quality import local_rotations, normal_deviation, unique_edges
from edgedeform.core.intake import read_mesh
from edgedeform.core.session import build_deformer, load_session
from gui_support import (
    BUILD_TIMEOUT_MS,
    bent_creature,
    click,
    drag,
    free_surface_vertex,
    install_dialogs,
    node_display,
    pickable_nodes,
    wait_idle,
    widget_point,
)
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QFileDialog, QMessageBox

pytestmark = pytest.mark.gui

SAMPLE = REPO / "sample_meshes" / "creature.ply"
NODES = 60


@pytest.fixture
def dialogs(monkeypatch):
    return install_dialogs(monkeypatch)


@pytest.fixture
def state_dir(tmp_path, monkeypatch):
    folder = tmp_path / "state"
    monkeypatch.setenv(STATE_DIR_ENV, str(folder))
    return folder


def make_window(qtbot, live_mode="sync"):
    from edgedeform.app.gui.window import MainWindow

    window = MainWindow(live_mode=live_mode)
    qtbot.addWidget(window)
    window.resize(1100, 760)
    window.show()
    qtbot.waitExposed(window)
    return window


@pytest.fixture
def window(qtbot, dialogs, state_dir):
    window = make_window(qtbot)
    yield window
    window.close()


@pytest.fixture
def mesh_copy(tmp_path):
    path = tmp_path / "creature.ply"
    shutil.copyfile(SAMPLE, path)
    return path


@pytest.fixture
def opened(window, qtbot, mesh_copy, dialogs):
    window.panel.nodes.setValue(NODES)
    assert window.open_mesh(mesh_copy)
    wait_idle(qtbot, window)
    assert window.model.deformer is not None and window.model.deformer.n_nodes == NODES
    assert dialogs.errors == []
    return window


def screenshot(window, path) -> Path:
    return window.export_screenshot(path)


def surface_points(window) -> np.ndarray:
    return np.array(window.scene.surface.points)


def two_far_nodes(window) -> tuple[int, int]:
    nodes = pickable_nodes(window)
    assert len(nodes) >= 2, "no visible nodes to click"
    xy = np.array([node_display(window, n)[:2] for n in nodes])
    a = nodes[0]
    b = nodes[int(np.argmax(np.linalg.norm(xy - xy[0], axis=1)))]
    return a, b


def test_empty_window_offers_open_and_sample_meshes(window):
    assert window.model.mesh is None
    assert window.act_open.isEnabled() and window.panel.open_button.isVisible()
    names = [a.text() for a in window.samples_menu.actions()]
    assert "creature.ply" in names
    assert window.scene.hint_actor.GetVisibility()
    assert window.mesh_label.text() == "no mesh"
    assert not window.act_save_mesh.isEnabled()


def test_click_fixes_drag_moves_and_undo_restores(opened, qtbot, tmp_path):
    w = opened
    model, scene = w.model, w.scene
    a, b = two_far_nodes(w)
    vid_a, vid_b = model.node_vertex_id(a), model.node_vertex_id(b)

    # A click on a node's screen position fixes it.
    click(w, widget_point(w, node_display(w, a)))
    assert model.constraint_of(vid_a) == FIXED
    assert scene.node_states()[a] == 1
    assert model.deformer.node_state()[a] == 1
    after_click = surface_points(w)
    image_before = screenshot(w, tmp_path / "before.png")

    # A press–move–release drag from another node moves it in the camera-facing plane.
    anchor = scene.node_points[b]
    start_display = node_display(w, b)
    start = widget_point(w, start_display)
    end = start + QPoint(70, -45)
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 16):
        QTest.mouseMove(w.plotter, start + QPoint(round(70 * i / 15), round(-45 * i / 15)))
        qtbot.wait(15)
    # The mesh follows during the drag, before the release.
    assert model.dragging and len(w.editor.frame_log) >= 3
    if scene.showing_proxy:  # a slow renderer draws the drag proxy (app.gui.proxy) meanwhile
        drawn, before = np.array(scene.proxy_surface.points), model.proxy.points  # rest: a hold
    else:
        drawn, before = surface_points(w), after_click
    assert np.abs(drawn - before).max() > 0.02
    assert "fps" in w.fps_label.text()
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, end)
    assert not model.dragging
    target = model.constraint_of(vid_b)
    assert isinstance(target, tuple)
    # Expected: the node's screen position moves with the pointer, in the plane through the node
    # that faces the camera (its depth along the view direction does not change).
    offset = np.asarray(target) - anchor
    view = np.asarray(w.plotter.camera.direction)
    assert abs(offset @ view) < 1e-9 * np.linalg.norm(offset)
    pointer_moved = np.array([end.x() - start.x(), start.y() - end.y()])  # display y points up
    moved_display = scene.world_to_display(np.asarray(target))
    np.testing.assert_allclose(moved_display[:2] - start_display[:2], pointer_moved, atol=1e-6)
    assert np.linalg.norm(offset) > 0.05 * np.linalg.norm(
        np.ptp(model.deformer.rest_positions, axis=0)
    )
    np.testing.assert_allclose(scene.node_points[b], target, atol=1e-9)  # drawn where it was put
    assert scene.node_states()[b] == 2
    assert model.constraint_of(vid_a) == FIXED

    # The drawn mesh changed.
    assert w.live.frames_computed <= w.live.targets_received
    after_drag = surface_points(w)
    assert np.abs(after_drag - after_click).max() > 0.05
    image_after = screenshot(w, tmp_path / "after.png")
    assert compare_images(image_after, image_before) > 5 * BASELINE_TOLERANCE

    # One drag is one undo step; undo (Ctrl+Z) brings the previous state back exactly.
    assert model.undo_label() == "move"
    w.raise_()
    w.activateWindow()  # shortcuts need the active window (Xvfb has no window manager)
    qtbot.waitUntil(w.isActiveWindow, timeout=5000)
    QTest.keyClick(w.plotter, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert model.constraint_of(vid_b) is None
    assert model.constraints == {vid_a: FIXED}
    np.testing.assert_array_equal(surface_points(w), after_click)
    assert scene.node_states()[b] == 0
    assert compare_images(screenshot(w, tmp_path / "undone.png"), image_before) == 0.0

    ctrl_shift = Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier
    QTest.keyClick(w.plotter, Qt.Key.Key_Z, ctrl_shift)  # redo
    np.testing.assert_array_equal(surface_points(w), after_drag)
    w.act_undo.trigger()
    w.act_undo.trigger()
    assert model.constraints == {}
    np.testing.assert_array_equal(np.asarray(model.mesh.points), np.asarray(pv.read(SAMPLE).points))


def test_drag_events_are_coalesced(opened, qtbot):
    w = opened
    _, b = two_far_nodes(w)
    start = widget_point(w, node_display(w, b))
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 31):  # thirty moves with no event processing in between
        QTest.mouseMove(w.plotter, start + QPoint(2 * i, -i))
    qtbot.wait(50)
    assert w.live.targets_received >= 25
    assert w.live.frames_computed <= 2  # only the newest position was solved
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       start + QPoint(60, -30))  # fmt: skip
    assert w.model.constraint_of(w.model.node_vertex_id(b)) is not None
    assert not w.model.dragging and w.model.undo_label() == "move"


def test_slow_frames_move_the_drag_to_the_worker_thread(opened, qtbot):
    w = opened
    w.live.mode, w.live.budget_ms = "auto", 0.0  # every frame is "too slow"
    a, b = two_far_nodes(w)
    start = widget_point(w, node_display(w, b))
    drag(qtbot, w, start, start + QPoint(-50, 40), steps=10, pause_ms=30)
    assert w.live.threaded
    assert len(w.editor.frame_log) >= 2, "no live frame came from the worker"
    assert isinstance(w.model.constraint_of(w.model.node_vertex_id(b)), tuple)
    assert not w.model.dragging


def test_right_click_releases_and_camera_works_off_nodes(opened, qtbot):
    w = opened
    a, _ = two_far_nodes(w)
    vid = w.model.node_vertex_id(a)
    point = widget_point(w, node_display(w, a))
    click(w, point)
    assert w.model.constraint_of(vid) == FIXED
    camera = w.plotter.camera_position
    click(w, point, Qt.MouseButton.RightButton)
    assert w.model.constraint_of(vid) is None
    assert w.plotter.camera_position == camera  # the right click was not a zoom

    # A left drag that starts on the background rotates the camera and edits nothing.
    steps = len(w.model._history)
    drag(qtbot, w, QPoint(20, 20), QPoint(140, 90), steps=8)
    assert w.plotter.camera_position != camera
    assert len(w.model._history) == steps and w.model.constraint_of(vid) is None
    w.reset_camera()
    home = w.plotter.camera_position
    drag(qtbot, w, QPoint(30, 30), QPoint(60, 80), steps=5, button=Qt.MouseButton.RightButton)
    assert w.plotter.camera_position != home  # right-drag off the nodes zooms


def test_saved_mesh_and_session_match_edgedeform_deform(opened, tmp_path, monkeypatch, dialogs):
    w = opened
    d = w.model.deformer
    xmin, xmax = int(np.argmin(d.rest_positions[:, 0])), int(np.argmax(d.rest_positions[:, 0]))
    w.model.fix(w.model.node_vertex_id(xmin))
    w.model.move(w.model.node_vertex_id(xmax), d.rest_positions[xmax] + [0.1, 0.2, 0.9])
    out_mesh, out_session = tmp_path / "gui_out.ply", tmp_path / "gui_session.json"
    answers = iter([(str(out_mesh), ""), (str(out_session), "")])
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: next(answers))
    w.act_save_mesh.trigger()
    w.act_save_session.trigger()
    assert dialogs.errors == []
    assert not w.model.dirty
    saved = np.asarray(read_mesh(out_mesh).points)
    shown = surface_points(w)
    np.testing.assert_array_equal(saved, shown.astype(saved.dtype))

    reference = build_deformer(load_session(out_session)).deform()
    np.testing.assert_array_equal(saved, np.asarray(reference.points))

    from edgedeform.app.cli import main

    cli_out = tmp_path / "cli_out.ply"
    assert main(["deform", str(out_session), "-o", str(cli_out)]) == 0
    np.testing.assert_array_equal(np.asarray(read_mesh(cli_out).points), saved)


def test_saving_onto_the_input_is_refused(opened, dialogs):
    w = opened
    before = w.model.mesh_path.read_bytes()
    w.model.fix(w.model.node_vertex_id(0))
    assert w.save_mesh(w.model.mesh_path) is None
    assert len(dialogs.errors) == 1 and "overwrite" in dialogs.errors[0]
    assert w.model.mesh_path.read_bytes() == before


def test_screenshot_matches_baseline(window, qtbot, tmp_path):
    """The GUI's scene in the real window, from inputs fixed here (not from the core's graph or
    solver, whose improvements must not move the baseline): the creature with its neck bent by a
    formula, 60 nodes on its points, edges to their nearest nodes, all three node states."""
    from scipy.spatial import cKDTree

    w = window
    w.plotter.setFixedSize(480, 360)
    qtbot.waitUntil(lambda: tuple(w.plotter.window_size) == (480, 360))
    w.act_help_overlay.setChecked(False)
    n_points = read_mesh(SAMPLE).n_points
    nodes = np.arange(0, n_points, n_points // 60)[:60]
    mesh, rest_frame, frame = bent_creature(SAMPLE, nodes)
    rest = rest_frame.points
    neighbours = cKDTree(rest[nodes]).query(rest[nodes], k=4)[1][:, 1:]
    edges = np.unique(np.sort(np.column_stack([np.repeat(np.arange(60), 3), neighbours.ravel()]),
                              axis=1), axis=0)  # fmt: skip
    states = np.zeros(60, dtype=np.int8)
    states[rest[nodes, 2] < rest[:, 2].min() + 0.4] = 1  # feet fixed
    states[rest[nodes, 0] > 1.8] = 2  # head moved

    w.scene.set_mesh(mesh, rest_frame)
    w.scene.set_graph(rest[nodes], edges, float(np.linalg.norm(np.ptp(rest, axis=0))))
    w.scene.reset_camera(mesh.bounds)
    plain = screenshot(w, tmp_path / "plain.png")
    w.scene.update(frame)
    w.scene.set_node_states(states)
    image = screenshot(w, tmp_path / "gui_scene.png")
    baseline = BASELINES / "gui_creature.png"
    assert baseline_error(image, baseline.name) <= BASELINE_TOLERANCE
    assert compare_images(plain, baseline) > 5 * BASELINE_TOLERANCE  # the comparison can fail
    assert pv.read(image).dimensions[:2] == (480, 360)
    assert set(w.scene.node_states().tolist()) == {0, 1, 2}


def test_cancelled_build_leaves_previous_state(opened, qtbot, dialogs):
    w = opened
    vid = w.model.node_vertex_id(3)
    w.model.fix(vid)
    deformer, points = w.model.deformer, surface_points(w)
    constraints, steps = w.model.constraints, len(w.model._history)
    w.panel.nodes.setValue(NODES - 20)
    dialogs.answers.append(QMessageBox.StandardButton.Yes)  # "a new graph keeps only …?"
    w.panel.build_button.click()
    assert w.task is not None
    assert w.panel.progress.isVisible() and w.panel.cancel_button.isEnabled()
    assert w.editor.node_at(10, 10) is None  # no editing while a build runs
    qtbot.mouseClick(w.panel.cancel_button, Qt.MouseButton.LeftButton)
    wait_idle(qtbot, w)
    assert "Cancelled" in w.statusBar().currentMessage()
    assert w.model.deformer is deformer and w.model.constraints == constraints
    assert len(w.model._history) == steps
    np.testing.assert_array_equal(surface_points(w), points)
    assert not w.panel.progress.isVisible() and w.editor.enabled
    assert dialogs.errors == []

    # Building again (not cancelled) replaces the graph.
    dialogs.answers.append(QMessageBox.StandardButton.Yes)
    w.build_graph()
    wait_idle(qtbot, w)
    assert w.model.deformer is not deformer and w.model.deformer.n_nodes == NODES - 20


def test_bad_files_show_an_error_dialog(window, qtbot, tmp_path, monkeypatch, dialogs, mesh_copy):
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (str(bad), ""))
    window.act_open.trigger()
    assert len(dialogs.errors) == 1
    message = dialogs.errors[0]
    assert "broken.ply" in message and "\n" not in message and "Traceback" not in message
    assert window.model.mesh is None

    # With a mesh open, a bad file or a bad session changes nothing.
    window.panel.nodes.setValue(NODES)
    window.open_mesh(mesh_copy)
    wait_idle(qtbot, window)
    deformer = window.model.deformer
    window.open_mesh(tmp_path / "missing.obj")
    session = tmp_path / "bad_session.json"
    session.write_text('{"edgedeform_session": 2, "mesh": "creature.ply", "nodes": "many"}')
    window.load_session(session)
    not_json = tmp_path / "not_json.json"
    not_json.write_text("{")
    window.load_session(not_json)
    assert len(dialogs.errors) == 4
    assert all("\n" not in e for e in dialogs.errors)
    assert window.model.deformer is deformer and window.model.mesh_path == mesh_copy


def test_recovery_file_is_offered_at_next_start(qtbot, dialogs, state_dir, mesh_copy, tmp_path):
    first = make_window(qtbot)
    first.panel.nodes.setValue(NODES)
    first.open_mesh(mesh_copy)
    wait_idle(qtbot, first)
    d = first.model.deformer
    first.model.fix(first.model.node_vertex_id(0))
    first.model.move(first.model.node_vertex_id(9), d.rest_positions[9] + [0.25, 0.0, 0.5])
    recovery = state_dir / "recovery.json"
    assert recovery.is_file()
    constraints = first.model.constraints
    crashed = tmp_path / "left_behind.json"
    shutil.copyfile(recovery, crashed)
    first.close()  # a normal exit (edits discarded) removes the file …
    assert not recovery.exists()
    shutil.copyfile(crashed, recovery)  # … a crash would have left it

    second = make_window(qtbot)
    dialogs.answers.append(QMessageBox.StandardButton.Yes)
    second.start(mesh=None)
    assert "Restore" in dialogs.questions[-1]
    wait_idle(qtbot, second)
    assert second.model.constraints == constraints
    assert second.model.dirty  # restored, still not saved
    assert read_recovery(recovery) is not None
    second.close()

    shutil.copyfile(crashed, recovery)
    third = make_window(qtbot)
    dialogs.answers.append(QMessageBox.StandardButton.No)
    third.start(mesh=None)
    assert not recovery.exists() and third.model.mesh is None
    third.close()


def test_quit_asks_before_discarding_edits(opened, dialogs, monkeypatch, tmp_path):
    w = opened
    w.model.fix(w.model.node_vertex_id(1))
    dialogs.answers.append(QMessageBox.StandardButton.Cancel)
    assert not w.close()
    assert w.isVisible() and "unsaved" in dialogs.questions[-1]
    session = tmp_path / "on_quit.json"
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(session), ""))
    dialogs.answers.append(QMessageBox.StandardButton.Save)
    assert w.close()
    assert load_session(session).fixed == [w.model.node_vertex_id(1)]


def test_status_bar_and_panel(opened):
    w = opened
    assert "8,001 points" in w.mesh_label.text()
    assert f"{NODES} nodes" in w.graph_label.text()
    assert "solve" in w.solve_label.text() and "ms" in w.solve_label.text()
    w.model.fix(w.model.node_vertex_id(2))
    assert "1 fixed" in w.panel.constraint_info.text()
    assert w.windowTitle().endswith("*")
    w.act_lines.setChecked(False)
    assert not w.scene.lines_actor.GetVisibility() and not w.panel.show_lines.isChecked()
    w.panel.show_lines.setChecked(True)
    assert w.scene.lines_actor.GetVisibility()
    w.act_see_through.setChecked(True)
    assert w.scene.surface_actor.prop.opacity < 1.0
    w.act_help.trigger()


def test_click_on_the_surface_adds_a_soft_handle(opened, qtbot, tmp_path):
    w = opened
    model, scene = w.model, w.scene
    vertex, point = free_surface_vertex(w)
    camera = w.plotter.camera_position
    # Hovering says what a click will do, before it does it.
    QTest.mouseMove(w.plotter, point)
    qtbot.waitUntil(lambda: "click holds" in w.statusBar().currentMessage(), timeout=3000)
    assert scene.hover_actor.GetVisibility()
    assert model.constraints == {}
    patch = model.handle_patch(vertex)
    click(w, point)
    assert model.constraint_of(vertex) == FIXED and model.is_soft(vertex)
    assert set(model.deformer.soft_fixed_vertex_ids) == set(patch.tolist())
    assert 1 < len(patch) <= 16
    rest = model.deformer.tri.points
    assert np.linalg.norm(rest[patch] - rest[vertex], axis=1).max() <= (
        model.current_handle_radius() * (1 + 1e-12)
    )
    assert set(scene.handle_ids.tolist()) == set(patch.tolist())
    assert scene.handle_actor.GetVisibility()
    assert w.plotter.camera_position == camera  # a click, not a rotation
    assert f"surface handles: {len(patch)} fixed, 0 moved" in w.panel.constraint_info.text()
    click(w, point)  # toggles it off again
    assert model.constraints == {} and scene.handle_ids.tolist() == []
    model.undo()
    assert model.constraint_of(vertex) == FIXED
    # A right-click on the handle releases it (soft handles too), and is not a zoom.
    click(w, point, Qt.MouseButton.RightButton)
    assert model.constraints == {} and w.plotter.camera_position == camera
    model.undo()

    # Shift+drag from the surface moves a patch (one undo step) without a crease.
    other, start = free_surface_vertex(w, margin_px=120, exclude=set(patch.tolist()))
    steps = model._position
    shift = Qt.KeyboardModifier.ShiftModifier
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, shift, start)
    for t in np.linspace(0.0, 1.0, 7)[1:]:
        QTest.mouseMove(w.plotter, QPoint(start.x() + round(20 * t), start.y() - round(15 * t)))
        qtbot.wait(0)
    end = QPoint(start.x() + 20, start.y() - 15)
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, shift, end)
    qtbot.wait(10)
    assert w.plotter.camera_position == camera
    assert model._position == steps + 1 and model.undo_label() == "move"
    assert other in model.deformer.soft_moved_targets
    assert len(model.deformer.soft_moved_targets) > 1  # the patch moved, not one vertex
    tri = model.deformer.tri
    deformed = surface_points(w)[tri.vertex_to_user]
    moved = np.linalg.norm(deformed - tri.vertices, axis=1).max() / tri.bbox_diagonal
    assert moved > 0.01

    # Fix region: every free vertex within the radius of the last picked point, held where it
    # is, one undo step; the mesh does not move.
    before = model.constraints
    click(w, point)  # picks the first vertex again (and frees the patch held there)
    assert model.undo_label() == "release handle"
    shown = surface_points(w)
    steps = model._position
    count = w.fix_region()
    assert count and model._position == steps + 1
    np.testing.assert_array_equal(surface_points(w), shown)
    near = np.linalg.norm(rest - rest[vertex], axis=1) <= w.default_region_radius()
    assert near.sum() > 1
    assert set(np.flatnonzero(near).tolist()) <= set(model.constraints)
    model.undo()
    model.undo()
    assert model.constraints == before

    # A .sel file: 0 fixed, 2 handles held at rest, one undo step.
    before = model.constraints
    status = np.ones(model.mesh.n_points, dtype=int)
    status[:5], status[100:103] = 0, 2
    sel = tmp_path / "part.sel"
    sel.write_text("# survey selection\n" + "\n".join(map(str, status)) + "\n")
    assert w.load_selection(sel) == 8
    assert all(model.constraint_of(v) == FIXED for v in [0, 1, 2, 3, 4, 100, 101, 102])
    model.undo()
    assert model.constraints == before


def test_fixing_after_a_drag_holds_the_current_shape(opened, qtbot):
    """Fix = hold where it is now: after a drag, fixing another node (or the dragged one, or a
    surface patch) leaves every vertex where it was, to 1e-9 of the diagonal."""
    w = opened
    model, scene = w.model, w.scene
    a, b = two_far_nodes(w)
    start = widget_point(w, node_display(w, b))
    drag(qtbot, w, start, start + QPoint(60, -40), steps=8)
    assert isinstance(model.constraint_of(model.node_vertex_id(b)), tuple)
    shown = surface_points(w)
    diagonal = model.deformer.tri.bbox_diagonal
    assert np.abs(shown - np.asarray(model.mesh.points)).max() > 0.02 * diagonal
    click(w, widget_point(w, node_display(w, a)))
    assert model.node_states()[a] == 1 and scene.node_states()[a] == 1
    assert np.abs(surface_points(w) - shown).max() <= 1e-9 * diagonal
    click(w, widget_point(w, node_display(w, b)))  # the moved node: held where it is
    assert scene.node_states()[b] == 1
    vertex, point = free_surface_vertex(w)
    click(w, point)
    assert model.soft_count() > 1
    assert np.abs(surface_points(w) - shown).max() <= 1e-9 * diagonal
    model.undo()
    model.undo()
    assert np.abs(surface_points(w) - shown).max() <= 1e-9 * diagonal
    assert w.model.dirty


def test_surface_handle_drag_makes_no_crease(opened, qtbot):
    """No face normal turns more than 30 degrees against its rest neighbours' best rotation
    (issue 11). With the default collapse key points (α = 100, issue 20) it holds, as with
    farthest-point nodes (issue 12); with the old tie-break α = 0.001 a face of the 60-node
    creature turned 40°: the long graph edges of that cost made the crease."""
    w = opened
    model = w.model
    vertex, point = free_surface_vertex(w)
    click(w, point)  # a held patch
    patch = set(model.handle_patch(vertex).tolist())
    _, start = free_surface_vertex(w, margin_px=120, exclude=patch)
    shift = Qt.KeyboardModifier.ShiftModifier
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, shift, start)
    for t in np.linspace(0.0, 1.0, 7)[1:]:
        QTest.mouseMove(w.plotter, QPoint(start.x() + round(20 * t), start.y() - round(15 * t)))
        qtbot.wait(0)
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, shift, start + QPoint(20, -15))
    qtbot.wait(10)
    assert model.undo_label() == "move"
    tri = model.deformer.tri
    deformed = surface_points(w)[tri.vertex_to_user]
    _, covariances = local_rotations(tri.vertices, deformed, unique_edges(tri.faces))
    turn = normal_deviation(tri.vertices, deformed, tri.faces, covariances)
    assert turn.max() <= 30.0, f"a face turned {turn.max():.1f} degrees"


@pytest.mark.parametrize("moment", ["at-start", "mid-collapse", "after-collapse", "computed"])
def test_cancel_works_at_any_moment_of_a_build(opened, qtbot, dialogs, moment):
    """Cancel at the start, during the collapse, after the collapse's share of the bar (the
    skin is being computed), and after the worker finished but before its result was shown:
    every time the old graph stays, the status is clean and editing works again at once."""
    w = opened
    w.model.fix(w.model.node_vertex_id(3))
    deformer, constraints, points = w.model.deformer, w.model.constraints, surface_points(w)
    w.panel.nodes.setValue(NODES + 40)
    dialogs.answers.append(QMessageBox.StandardButton.Yes)  # "a new graph keeps only …?"
    seen: list[float] = []
    w.build_graph()
    thread = w.task
    thresholds = {"mid-collapse": 0.3, "after-collapse": 0.9}

    def on_progress(fraction: float) -> None:
        seen.append(fraction)
        if moment in thresholds and w.task is thread and fraction >= thresholds[moment]:
            qtbot.mouseClick(w.panel.cancel_button, Qt.MouseButton.LeftButton)

    thread.progress.connect(on_progress)
    if moment == "at-start":
        qtbot.mouseClick(w.panel.cancel_button, Qt.MouseButton.LeftButton)
    elif moment == "computed":
        thread.wait()  # the result is queued, not yet delivered
        assert thread.outcome == "succeeded"
        qtbot.mouseClick(w.panel.cancel_button, Qt.MouseButton.LeftButton)
    else:
        qtbot.waitUntil(lambda: w.task is not thread, timeout=BUILD_TIMEOUT_MS)
    assert w.task is None and w.editor.enabled and not w.panel.progress.isVisible()
    assert w.statusBar().currentMessage() == "Cancelled; nothing changed"
    qtbot.waitUntil(lambda: not w._abandoned, timeout=BUILD_TIMEOUT_MS)
    qtbot.wait(20)
    assert w.model.deformer is deformer and w.model.constraints == constraints
    np.testing.assert_array_equal(surface_points(w), points)
    assert "cancelling" not in w.statusBar().currentMessage()
    assert dialogs.errors == []
    # The bar reaches 100 % only when the worker is done, and never goes back.
    assert all(f <= 0.9 + 1e-12 for f in seen[:-1])
    assert all(b >= a for a, b in zip(seen, seen[1:], strict=False))
