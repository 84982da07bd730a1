"""Issue 22: the editor polished for daily use, tried with real mouse and key events on the real
window under Xvfb (``QTest`` events through Qt to the widgets, as a user's would arrive).

Each test names the issue's item it covers; each failed before its fix.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from edgedeform.app.gui.guard import DRAG_FIRST
from edgedeform.app.gui.state import STATE_DIR_ENV
from edgedeform.app.paths import REPO
from gui_support import (
    activate,
    click,
    drag,
    free_surface_vertex,
    install_dialogs,
    node_display,
    pickable_nodes,
    show_editor,
    wait_idle,
    widget_point,
)
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QFileDialog, QMessageBox, QWidget

pytestmark = pytest.mark.gui

SAMPLE = REPO / "sample_meshes" / "creature.ply"
NODES = 60
LEFT = Qt.MouseButton.LeftButton
NO_MODIFIER = Qt.KeyboardModifier.NoModifier


@pytest.fixture
def dialogs(monkeypatch):
    return install_dialogs(monkeypatch)


@pytest.fixture
def window(qtbot, dialogs, tmp_path, monkeypatch):
    """The editor at its default size (the window sizes itself: 1200 × 800)."""
    w = show_editor(qtbot, monkeypatch, tmp_path, active=True)
    yield w
    w.close()


@pytest.fixture
def opened(window, qtbot, tmp_path, dialogs):
    mesh = tmp_path / "creature.ply"
    shutil.copyfile(SAMPLE, mesh)
    window.panel.nodes.setValue(NODES)
    assert window.open_mesh(mesh)
    wait_idle(qtbot, window)
    assert window.model.deformer is not None and dialogs.errors == []
    return window


def far_node(w) -> int:
    nodes = pickable_nodes(w)
    assert nodes, "no visible node"
    xy = np.array([node_display(w, n)[:2] for n in nodes])
    centre = np.array(w.plotter.window_size) / 2
    return nodes[int(np.argmin(np.linalg.norm(xy - centre, axis=1)))]


def press_and_move(qtbot, w, start: QPoint, offsets) -> QPoint:
    QTest.mousePress(w.plotter, LEFT, NO_MODIFIER, start)
    point = start
    for dx, dy in offsets:
        point = start + QPoint(dx, dy)
        QTest.mouseMove(w.plotter, point)
        qtbot.wait(5)
    return point


def surface(w) -> np.ndarray:
    return np.array(w.scene.surface.points)


def assert_drag_over(qtbot, w, steps: int) -> None:
    """The drag ended as one undo step after ``steps``; the pointer moving on changes
    nothing."""
    assert not w.editor.dragging and not w.model.dragging
    assert w.model._position == steps + 1 and w.model.undo_label() == "move"
    shown = surface(w)
    for i in range(1, 6):
        QTest.mouseMove(w.plotter, QPoint(200 + 10 * i, 200 + 7 * i))
        qtbot.wait(5)
    qtbot.wait(30)
    np.testing.assert_array_equal(surface(w), shown)
    assert not w.release_watch.held


# -- item 1: a drag always ends on its release ------------------------------------------------


def test_item1_a_shortcut_during_a_drag_opens_no_dialog(opened, qtbot, monkeypatch, dialogs):
    """Ctrl+O with the button down: refused before any dialog opens (a status message says
    why); the release then ends the drag as usual."""
    w = opened
    asked = []
    monkeypatch.setattr(QFileDialog, "getOpenFileName",
                        lambda *a, **k: asked.append(a) or ("", ""))  # fmt: skip
    steps = w.model._position
    start = widget_point(w, node_display(w, far_node(w)))
    end = press_and_move(qtbot, w, start, [(6 * i, -4 * i) for i in range(1, 8)])
    assert w.editor.dragging
    QTest.keyClick(w.plotter, Qt.Key.Key_O, Qt.KeyboardModifier.ControlModifier)
    qtbot.wait(20)
    assert asked == [] and dialogs.errors == []
    assert w.statusBar().currentMessage() == DRAG_FIRST
    QTest.mouseRelease(w.plotter, LEFT, NO_MODIFIER, end)
    assert_drag_over(qtbot, w, steps)


def test_item1_a_dialog_during_a_drag_ends_it(opened, qtbot):
    """A dialog opens mid-drag (an error, say) and the button comes up over it: the drag ends
    where the pointer last was, one undo step, and the mesh no longer follows the pointer."""
    w = opened
    steps = w.model._position
    start = widget_point(w, node_display(w, far_node(w)))
    press_and_move(qtbot, w, start, [(5 * i, 5 * i) for i in range(1, 8)])
    assert w.editor.dragging
    box = QMessageBox(QMessageBox.Icon.Warning, "edgedeform", "Something went wrong.",
                      QMessageBox.StandardButton.Ok, w)  # fmt: skip
    box.open()
    qtbot.waitExposed(box)
    box.activateWindow()
    qtbot.waitUntil(lambda: not w.isActiveWindow(), timeout=5000)
    QTest.mouseRelease(box, LEFT, NO_MODIFIER, QPoint(5, 5))  # the release lands on the dialog
    box.accept()
    activate(qtbot, w)
    assert_drag_over(qtbot, w, steps)


def test_item1_focus_loss_and_a_lost_release_end_the_drag(opened, qtbot):
    """Another window takes the focus mid-drag; and a release that never reaches the view (the
    next move comes with no button held): both end the drag."""
    w = opened
    steps = w.model._position
    start = widget_point(w, node_display(w, far_node(w)))
    press_and_move(qtbot, w, start, [(-5 * i, 4 * i) for i in range(1, 8)])
    other = QWidget()
    qtbot.addWidget(other)
    other.resize(200, 100)
    other.show()
    qtbot.waitExposed(other)
    other.activateWindow()
    qtbot.waitUntil(lambda: not w.isActiveWindow(), timeout=5000)
    QTest.mouseRelease(other, LEFT, NO_MODIFIER, QPoint(10, 10))
    other.close()
    activate(qtbot, w)
    assert_drag_over(qtbot, w, steps)

    # The release goes to another widget of the window: the next move over the view says no
    # button is held.
    w.model.undo()
    steps = w.model._position
    start = widget_point(w, node_display(w, far_node(w)))
    press_and_move(qtbot, w, start, [(4 * i, -6 * i) for i in range(1, 8)])
    assert w.editor.dragging
    QTest.mouseRelease(w.statusBar(), LEFT, NO_MODIFIER, QPoint(3, 3))
    for i in range(3):
        QTest.mouseMove(w.plotter, QPoint(100 + 3 * i, 100))
        qtbot.wait(10)
    qtbot.waitUntil(lambda: not w.editor.dragging, timeout=2000)
    assert_drag_over(qtbot, w, steps)


def test_item1_the_pointer_leaving_the_window_keeps_the_drag_to_its_release(opened, qtbot):
    """The pointer leaves the view mid-drag (the view keeps the grab) and the button comes up
    outside: the drag ends there."""
    from PySide6.QtCore import QEvent
    from PySide6.QtWidgets import QApplication

    w = opened
    steps = w.model._position
    start = widget_point(w, node_display(w, far_node(w)))
    press_and_move(qtbot, w, start, [(8 * i, 0) for i in range(1, 6)])
    QApplication.sendEvent(w.plotter, QEvent(QEvent.Type.Leave))
    outside = QPoint(w.plotter.width() + 30, start.y())
    QTest.mouseMove(w.plotter, outside)
    QTest.mouseRelease(w.plotter, LEFT, NO_MODIFIER, outside)
    assert_drag_over(qtbot, w, steps)


def shift_drag(qtbot, w, start: QPoint, offset: QPoint, steps: int = 6) -> None:
    shift = Qt.KeyboardModifier.ShiftModifier
    QTest.mousePress(w.plotter, LEFT, shift, start)
    for i in range(1, steps + 1):
        QTest.mouseMove(w.plotter, start + QPoint(round(offset.x() * i / steps),
                                                  round(offset.y() * i / steps)))  # fmt: skip
        qtbot.wait(0)
    QTest.mouseRelease(w.plotter, LEFT, shift, start + offset)
    qtbot.wait(10)


def vertex_point(w, vertex: int) -> tuple[QPoint, int | None]:
    """Widget point of a drawn surface vertex and the vertex a pick there finds."""
    x, y, _ = w.scene.world_to_display(w.scene.surface.points[vertex])
    point = widget_point(w, (x, y))
    found = w.scene.surface_vertex_at(point.x(), w.plotter.height() - 1 - point.y())
    return point, None if found is None else found[0]


# -- item 3: Build graph with unchanged settings keeps the undo history -------------------------


def test_item3_build_with_unchanged_settings_keeps_the_history(opened, qtbot, dialogs):
    w = opened
    start = widget_point(w, node_display(w, far_node(w)))
    drag(qtbot, w, start, start + QPoint(40, -30), steps=6)
    assert w.act_undo.isEnabled()
    deformer, constraints = w.model.deformer, w.model.constraints
    qtbot.mouseClick(w.panel.build_button, LEFT)
    qtbot.wait(20)
    assert w.task is None and w.model.deformer is deformer
    assert dialogs.questions == []
    assert w.act_undo.isEnabled() and w.panel.undo_button.isEnabled()
    assert "nothing to rebuild" in w.statusBar().currentMessage()
    activate(qtbot, w)
    QTest.keyClick(w.plotter, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert w.model.constraints == {} and constraints != {}

    # Other settings: asked first, naming what goes; "No" keeps everything.
    QTest.keyClick(w.plotter, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier
                   | Qt.KeyboardModifier.ShiftModifier)  # fmt: skip
    w.panel.nodes.setFocus()
    QTest.keyClick(w.panel.nodes, Qt.Key.Key_Up)
    assert w.panel.nodes.value() == NODES + 1
    dialogs.answers.append(QMessageBox.StandardButton.No)
    qtbot.mouseClick(w.panel.build_button, LEFT)
    assert "undo history (1 step)" in dialogs.questions[-1]
    assert w.task is None and w.model.deformer is deformer and w.model.can_undo


# -- item 4: a right-click releases the whole surface handle ----------------------------------


def test_item4_right_click_anywhere_on_a_moved_handle_releases_all_of_it(opened, qtbot):
    w = opened
    model = w.model
    vertex, start = free_surface_vertex(w, margin_px=120)
    shift_drag(qtbot, w, start, QPoint(20, -15))
    soft = set(model.soft_handles())
    assert len(soft) > 1 and model.undo_label() == "move"
    # The patch vertex whose pick leaves most of the patch outside the handle radius.
    radius = model.current_handle_radius()
    best = None
    for v in soft:
        point, found = vertex_point(w, v)
        if found not in soft or w.scene.node_at(point.x(), w.plotter.height() - 1 - point.y()):
            continue
        outside = len(soft - set(model.vertices_near(found, radius).tolist()))
        if best is None or outside > best[0]:
            best = (outside, point)
    assert best is not None and best[0] > 0, "every pick covers the whole patch: no test"
    camera = w.plotter.camera_position
    click(w, best[1], Qt.MouseButton.RightButton)
    assert model.soft_handles() == {} and model.constraints == {}
    assert len(w.scene.handle_ids) == 0 and w.plotter.camera_position == camera
    assert model.undo_label() == "release handle"


# -- item 6: the counts say what the colours show -----------------------------------------------


def drawn_counts(w) -> tuple[int, int, int, int]:
    """(blue nodes, vermillion nodes, blue handle markers, vermillion handle markers) as the
    scene draws them."""
    from edgedeform.app.gui.scene import STATE_COLORS

    nodes = w.scene.node_states()
    markers = np.zeros(0, dtype=int)
    if w.scene.handles is not None:
        colors = np.asarray(w.scene.handles.point_data["colors"])
        markers = np.argmax((colors[:, None, :] == STATE_COLORS[None]).all(axis=2), axis=1)
    return (int((nodes == 1).sum()), int((nodes == 2).sum()), int((markers == 1).sum()),
            int((markers == 2).sum()))  # fmt: skip


def summary_counts(w) -> tuple[int, int, int, int]:
    import re

    numbers = [int(n) for n in re.findall(r"(\d+) (?:fixed|moved)", w.panel.constraint_info.text())]
    return tuple(numbers + [0] * (4 - len(numbers)))


def test_item6_counts_match_the_colours(opened, qtbot):
    w = opened
    a = far_node(w)
    start = widget_point(w, node_display(w, a))
    drag(qtbot, w, start, start + QPoint(50, -35), steps=8)
    assert summary_counts(w) == drawn_counts(w) == (0, 1, 0, 0)
    others = [n for n in pickable_nodes(w) if n != a]
    click(w, widget_point(w, node_display(w, others[0])))  # held where it is after the drag
    click(w, widget_point(w, node_display(w, a)))  # the moved node: held where it is now
    assert drawn_counts(w) == (2, 0, 0, 0)
    assert summary_counts(w) == drawn_counts(w)
    vertex, point = free_surface_vertex(w)
    click(w, point)  # a patch held where it is now
    held = drawn_counts(w)
    assert held[2] > 1 and held[3] == 0
    assert summary_counts(w) == held
    patch = set(w.model.soft_handles())
    _, start = free_surface_vertex(w, margin_px=120, exclude=patch)
    shift_drag(qtbot, w, start, QPoint(15, -12))
    both = drawn_counts(w)
    assert both[2] == held[2] and both[3] > 1
    assert summary_counts(w) == both


# -- item 11: words ------------------------------------------------------------------------------


def test_item11_messages_are_sentences_and_bad_files_are_refused_first(
    opened, qtbot, monkeypatch, dialogs, tmp_path
):
    w = opened
    click(w, widget_point(w, node_display(w, far_node(w))))
    assert w.model.dirty
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (str(bad), ""))
    activate(qtbot, w)
    QTest.keyClick(w.plotter, Qt.Key.Key_O, Qt.KeyboardModifier.ControlModifier)
    assert dialogs.questions == []  # the unsaved-changes question comes only for a good file
    assert len(dialogs.errors) == 1
    assert "broken.ply" in dialogs.errors[0] and w.model.dirty
    QTest.keyClick(w.plotter, Qt.Key.Key_R, Qt.KeyboardModifier.ControlModifier)  # Fix region
    assert dialogs.errors[-1].startswith("No surface point was picked yet")

    # The solver settings fold away behind a button that says so, not a checkbox.
    from PySide6.QtWidgets import QGroupBox

    assert not any(box.isCheckable() for box in w.panel.findChildren(QGroupBox))
    toggle = w.panel.solver_toggle
    assert not w.panel.fields["w_reg"].widget.isVisible()
    qtbot.mouseClick(toggle, LEFT)
    assert w.panel.fields["w_reg"].widget.isVisible()
    qtbot.mouseClick(toggle, LEFT)
    assert not w.panel.fields["w_reg"].widget.isVisible()


def test_item11_the_recovery_question_reads_right(qtbot, dialogs, tmp_path, monkeypatch):
    from edgedeform.app.gui.state import write_recovery
    from edgedeform.app.gui.window import MainWindow
    from edgedeform.core.options import GraphOptions
    from edgedeform.core.session import Session

    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    mesh = tmp_path / "creature.ply"
    shutil.copyfile(SAMPLE, mesh)
    w = MainWindow(live_mode="sync")
    qtbot.addWidget(w)
    write_recovery(Session(mesh, GraphOptions(nodes=NODES), fixed=[0]), w.recovery_file)
    dialogs.answers.append(QMessageBox.StandardButton.No)
    w.start()
    question = dialogs.questions[-1]
    assert "was not saved" not in question and "autosaved" in question
    assert "creature.ply" in question and question.endswith("Restore it?")
    w.close()


# -- item 2: status messages people see -------------------------------------------------------


def assert_message_visible(qtbot, w, text: str) -> None:
    """The message is the status bar's and the permanent fields leave it room."""
    qtbot.waitUntil(lambda: text in w.statusBar().currentMessage(), timeout=3000)
    qtbot.wait(30)  # the status bar lays itself out again
    message = w.statusBar().currentMessage()
    fields = [f for f in w.status.fields if f.isVisible() and f.width() > 0]
    left = min((f.geometry().left() for f in fields), default=w.statusBar().width())
    width = w.statusBar().fontMetrics().horizontalAdvance(message)
    assert width <= left - 8, f"{message!r} needs {width} px, has {left - 8}"


def test_item2_status_messages_show_at_the_default_size(opened, qtbot, monkeypatch, dialogs,
                                                         tmp_path):  # fmt: skip
    w = opened
    assert (w.width(), w.height()) == (1200, 800)
    for field in w.status.fields:  # no field is cut ("15 f", "96,966 …")
        assert field.text() == field.full_text()
    # Hover: the hint the README promises.
    node = far_node(w)
    QTest.mouseMove(w.plotter, widget_point(w, node_display(w, node)))
    assert_message_visible(qtbot, w, f"Node {node}")
    # Saved session, shown long enough to read.
    session = tmp_path / "work.json"
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(session), ""))
    activate(qtbot, w)
    QTest.keyClick(w.plotter, Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier
                   | Qt.KeyboardModifier.ShiftModifier)  # fmt: skip
    assert_message_visible(qtbot, w, "Saved session work.json")
    qtbot.wait(3000)
    assert w.statusBar().currentMessage() == "Saved session work.json"
    # A cancelled build.
    w.panel.nodes.setValue(NODES + 30)
    qtbot.mouseClick(w.panel.build_button, LEFT)
    qtbot.mouseClick(w.panel.cancel_button, LEFT)
    assert_message_visible(qtbot, w, "Cancelled; nothing changed")
    # The echo of a failed open.
    missing = tmp_path / "missing.obj"
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (str(missing), ""))
    QTest.keyClick(w.plotter, Qt.Key.Key_O, Qt.KeyboardModifier.ControlModifier)
    assert dialogs.errors and "missing.obj" in dialogs.errors[-1]
    assert_message_visible(qtbot, w, dialogs.errors[-1])
    # A long message hides fields while it shows, and they come back.
    long = "A long message of many words " * 5
    w.say(long)
    assert_message_visible(qtbot, w, long.strip())
    w.statusBar().clearMessage()
    qtbot.wait(30)
    assert all(f.isVisible() for f in w.status.fields if f.full_text())


# -- item 7: a distortion colour bar that explains itself; the ghost in the legend ---------------


def _drawn_distortion(w) -> tuple[np.ndarray, float, float]:
    """The values the surface is coloured by (the mapper's colour array), and the colour bar's
    range as drawn (its lookup table's)."""
    mapper = w.scene.surface_actor.GetMapper()
    assert mapper.GetScalarVisibility()
    shown = np.asarray(w.scene.surface.point_data[mapper.GetArrayName()], dtype=float)
    low, top = w.scene.distortion_bar.GetLookupTable().GetRange()
    return shown, float(low), float(top)


def _visible_legend_texts(w) -> list[str]:
    """Every legend entry the user can see: the window's visible labels and, if the view has a
    legend, its entries."""
    from PySide6.QtWidgets import QLabel

    texts = [label.text() for label in w.findChildren(QLabel) if label.isVisible()]
    legend = w.plotter.legend
    if legend is not None and legend.GetVisibility():
        texts += [legend.GetEntryString(i) for i in range(legend.GetNumberOfEntries())]
    return texts


def test_item7_distortion_bar_has_a_unit_and_a_fitted_range(opened, qtbot):
    """Through the window only: D colours a bent body; the bar's title names a unit the drawn
    values are in, its range starts at 0 and ends at a round number fitted to the values (most
    of the body below the top colour, the top not far above them), and follows them when the
    body is unbent; R adds a rest-shape entry to the legend and takes it away again."""
    w = opened
    nodes = pickable_nodes(w)
    xy = np.array([node_display(w, n)[:2] for n in nodes])
    anchor, pulled = nodes[int(np.argmin(xy[:, 0]))], nodes[int(np.argmax(xy[:, 0]))]
    click(w, widget_point(w, node_display(w, anchor)))  # held: the drag bends the body
    start = widget_point(w, node_display(w, pulled))
    drag(qtbot, w, start, start + QPoint(30, -110), steps=12)
    activate(qtbot, w)
    QTest.keyClick(w.plotter, Qt.Key.Key_D)
    assert w.act_distortion.isChecked() and w.scene.distortion_bar is not None
    title = w.scene.distortion_bar.GetTitle()
    assert "%" in title, f"no unit in the colour bar's title {title!r}"
    shown, low, top = _drawn_distortion(w)
    # the drawn values are the model's relative edge error in percent, the title's unit
    np.testing.assert_allclose(shown, 100 * w.model.distortion(w.scene.surface.points))
    high = float(np.quantile(shown, 0.98))
    assert low == 0.0 and high <= top < 5 * max(high, 0.1), (top, high, shown.max())
    assert (shown >= top).mean() <= 0.02  # the body is not drawn at the top colour
    mantissa = top / 10.0 ** np.floor(np.log10(top))
    assert min(abs(mantissa - m) for m in (1.0, 2.0, 5.0)) < 1e-9  # a round number
    # unbent (undo the drag): nothing is distorted and the bar's range follows
    QTest.keyClick(w.plotter, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    qtbot.waitUntil(lambda: w.model.undo_label() != "move", timeout=5000)
    rest_shown, _, rest_top = _drawn_distortion(w)
    assert rest_shown.max() < 1e-6 * top and rest_top < top
    # the ghost has an entry in the legend while it shows
    assert not any("rest" in t.lower() for t in _visible_legend_texts(w))
    QTest.keyClick(w.plotter, Qt.Key.Key_R)
    assert w.act_ghost.isChecked() and w.scene.ghost_actor is not None
    assert any("rest" in t.lower() for t in _visible_legend_texts(w))
    QTest.keyClick(w.plotter, Qt.Key.Key_R)
    assert not any("rest" in t.lower() for t in _visible_legend_texts(w))


def test_distortion_top_is_a_round_number_above_the_values():
    """The helper behind the bar's range (``overlays.distortion_top``), on analytic cases."""
    from edgedeform.app.gui.scene import DISTORTION_MIN_TOP, distortion_top

    assert distortion_top(np.linspace(0.0, 3.2, 1001)) == 5.0
    assert distortion_top(np.full(10, 0.17)) == 0.2
    assert distortion_top(np.full(10, 12.0)) == 20.0
    assert distortion_top(np.full(10, 1.0)) == 1.0
    assert distortion_top(np.zeros(5)) == DISTORTION_MIN_TOP


# -- item 8: no leftovers, overlays that do not hide nor blur ----------------------------------


def test_item8_overlays_and_leftovers(opened, qtbot, dialogs):
    from edgedeform.app.gui.interaction import REDUCED_SCALE

    w = opened
    # The legend is the panel's: nothing drawn over the model, the same size whatever it lists.
    assert w.plotter.legend is None
    size = w.panel.legend.sizeHint()
    vertex, point = free_surface_vertex(w)
    click(w, point)
    QTest.keyClick(w.plotter, Qt.Key.Key_R)
    assert w.panel.legend.sizeHint() == size
    # The help text has a box behind it and a face whose brackets are brackets.
    text = w.scene.help_actor.GetTextProperty()
    assert text.GetBackgroundOpacity() > 0.5 and text.GetFontFamilyAsString() == "Courier"
    assert "[ and ]" in w.scene.help_actor.GetText(0)
    # A drag drawn at a reduced resolution hides the help text instead of blurring it.
    w.editor.drag_scale = REDUCED_SCALE
    start = widget_point(w, node_display(w, far_node(w)))
    end = press_and_move(qtbot, w, start, [(4 * i, -3 * i) for i in range(1, 8)])
    qtbot.waitUntil(lambda: w.scene.render_scale == REDUCED_SCALE, timeout=3000)
    assert not w.scene.help_actor.GetVisibility()
    QTest.mouseRelease(w.plotter, LEFT, NO_MODIFIER, end)
    assert w.scene.render_scale == 1 and w.scene.help_actor.GetVisibility()
    # The handle radius drawn around the pointer goes with its mesh.
    vertex, point = free_surface_vertex(w)
    QTest.mouseMove(w.plotter, point)
    qtbot.waitUntil(lambda: w.scene.hover_actor.GetVisibility(), timeout=3000)
    dialogs.default_answer = QMessageBox.StandardButton.Discard
    bar = next(a for a in w.samples_menu.actions() if a.text() == "bar.ply")
    bar.trigger()
    wait_idle(qtbot, w)
    assert not w.scene.hover_actor.GetVisibility()


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(row0, row1, col0, col1) of the True pixels (inclusive), None when there are none."""
    rows, cols = np.nonzero(mask)
    if not len(rows):
        return None
    return int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())


def test_item8_the_help_overlay_leaves_the_model_free_at_the_default_size(opened, qtbot):
    """At 1200 × 800 with the sample creature the help box (the pixels F1 changes) and the
    model (the pixels the surface, spheres and lines change) do not overlap on screen."""
    w = opened
    assert (w.width(), w.height()) == (1200, 800)
    scene = w.scene
    activate(qtbot, w)
    with_help = w.plotter.screenshot(return_img=True)
    QTest.keyClick(w.plotter, Qt.Key.Key_F1)  # the user's key: hide the overlay
    assert not w.act_help_overlay.isChecked()
    without = w.plotter.screenshot(return_img=True)
    model = [scene.surface_actor, scene.node_actor, scene.lines_actor]
    for actor in model:
        actor.SetVisibility(False)
    w.editor.render()
    background = w.plotter.screenshot(return_img=True)
    for actor in model:
        actor.SetVisibility(True)
    w.editor.render()
    QTest.keyClick(w.plotter, Qt.Key.Key_F1)
    assert w.act_help_overlay.isChecked()
    help_box = _box(np.any(with_help != without, axis=2))
    model_box = _box(np.any(without != background, axis=2))
    assert help_box is not None and model_box is not None
    (h0, h1, hc0, hc1), (m0, m1, mc0, mc1) = help_box, model_box
    overlap = h0 <= m1 and m0 <= h1 and hc0 <= mc1 and mc0 <= hc1
    assert not overlap, f"help rows {h0}-{h1}, cols {hc0}-{hc1}; model {m0}-{m1}, {mc0}-{mc1}"
    # and the overlay still names the way to every gesture
    assert "F1" in scene.help_actor.GetText(0) and "Interaction" in scene.help_actor.GetText(0)


# -- item 5: no flash when a drag starts ---------------------------------------------------------


def test_item5_the_view_never_shows_a_picture_of_another_size(opened, qtbot):
    """A drag that renders at a reduced resolution: whenever the event loop runs (and may paint)
    the render window's last picture has the window's current size, and no picture on screen
    differs from the one before by more than the drag's own change."""
    from edgedeform.app.gui.interaction import REDUCED_SCALE

    w = opened
    w.editor.drag_scale = REDUCED_SCALE
    window = w.plotter.ren_win
    rendered = []
    window.AddObserver("EndEvent", lambda *_: rendered.append(tuple(window.GetSize())))
    screen = w.plotter.screen()

    def picture() -> np.ndarray:
        image = screen.grabWindow(w.plotter.winId()).toImage()
        image = image.convertToFormat(image.Format.Format_RGB888)
        return np.frombuffer(image.constBits(), dtype=np.uint8).astype(np.int16)

    pictures = [picture()]
    start = widget_point(w, node_display(w, far_node(w)))
    QTest.mousePress(w.plotter, LEFT, NO_MODIFIER, start)
    for i in range(1, 10):
        QTest.mouseMove(w.plotter, start + QPoint(3 * i, -2 * i))
        # Control is back in the event loop: what it would paint is the last render.
        assert rendered and rendered[-1] == tuple(window.GetSize()), (i, rendered[-3:])
        qtbot.wait(5)
        pictures.append(picture())
    QTest.mouseRelease(w.plotter, LEFT, NO_MODIFIER, start + QPoint(27, -18))
    assert w.scene.render_scale == 1
    changes = [np.abs(b - a).mean() for a, b in zip(pictures, pictures[1:], strict=False)]
    assert max(changes) < 12.0, changes  # a stretched quarter of the view changes far more
