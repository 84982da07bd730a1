"""Helpers of the GUI tests: a real window under Xvfb, dialogs captured, real mouse events.

Mouse events are Qt events sent with ``QTest`` to the 3-D view (``app.gui.view.View``); its
handlers (pyvistaqt's) turn them into VTK interactor events exactly as for a user.
Screen positions come from projecting a node's world position through the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QMessageBox

BUILD_TIMEOUT_MS = 240_000  # a cold numba cache compiles the collapse kernels first


@dataclass
class Dialogs:
    """Message boxes shown by the window, recorded instead of blocking the test."""

    errors: list[str] = field(default_factory=list)
    questions: list[str] = field(default_factory=list)
    infos: list[str] = field(default_factory=list)
    answers: list[QMessageBox.StandardButton] = field(default_factory=list)
    default_answer: QMessageBox.StandardButton = QMessageBox.StandardButton.Discard

    def critical(self, parent, title, text, *args, **kwargs):
        self.errors.append(text)
        return QMessageBox.StandardButton.Ok

    def question(self, parent, title, text, buttons=None, default=None, *args, **kwargs):
        self.questions.append(text)
        answer = self.answers.pop(0) if self.answers else self.default_answer
        if buttons is not None and not (buttons & answer):
            # Discard is not offered (a yes/no question): "No" keeps everything as it is.
            answer = QMessageBox.StandardButton.No
        return answer

    def information(self, parent, title, text, *args, **kwargs):
        self.infos.append(text)
        return QMessageBox.StandardButton.Ok


def install_dialogs(monkeypatch) -> Dialogs:
    dialogs = Dialogs()
    monkeypatch.setattr(QMessageBox, "critical", dialogs.critical)
    monkeypatch.setattr(QMessageBox, "question", dialogs.question)
    monkeypatch.setattr(QMessageBox, "information", dialogs.information)
    monkeypatch.setattr(QMessageBox, "about", dialogs.information)
    return dialogs


def wait_idle(qtbot, window, timeout: int = BUILD_TIMEOUT_MS) -> None:
    """Wait until no build is running and the event queue is drained."""
    qtbot.waitUntil(lambda: window.task is None, timeout=timeout)
    qtbot.wait(20)


def show_editor(qtbot, monkeypatch, tmp_path, size=None, active: bool = False):
    """A real ``MainWindow`` (sync live mode, its state under ``tmp_path``), shown at ``size``
    (default: its own) and exposed; ``active``: also the active window (``activate``)."""
    from edgedeform.app.gui.state import STATE_DIR_ENV
    from edgedeform.app.gui.window import MainWindow

    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    window = MainWindow(live_mode="sync")
    qtbot.addWidget(window)
    if size is not None:
        window.resize(*size)
    window.show()
    qtbot.waitExposed(window)
    if active:
        activate(qtbot, window)
    return window


def activate(qtbot, window) -> None:
    """Make ``window`` the active window: shortcuts (Esc, Ctrl+Z) need it, and Xvfb has no
    window manager to give it."""
    window.raise_()
    window.activateWindow()
    qtbot.waitUntil(window.isActiveWindow, timeout=5000)


def open_editor(qtbot, monkeypatch, tmp_path, mesh, nodes: int, size=None):
    """The editor as a user gets it (``show_editor``, dialogs recorded) with ``mesh`` opened
    and a ``nodes``-node graph built. Returns (window, dialogs)."""
    dialogs = install_dialogs(monkeypatch)
    window = show_editor(qtbot, monkeypatch, tmp_path, size)
    window.panel.nodes.setValue(nodes)
    assert window.open_mesh(mesh)
    wait_idle(qtbot, window)
    assert window.model.deformer is not None and dialogs.errors == []
    return window, dialogs


def widget_point(window, display_xy) -> QPoint:
    """Qt widget coordinates of a VTK display position (origin bottom left)."""
    plotter = window.plotter
    scale = plotter.devicePixelRatioF()
    x, y = display_xy[0] / scale, display_xy[1] / scale
    return QPoint(int(round(x)), int(round(plotter.height() - 1 - y)))


def node_display(window, node: int) -> np.ndarray:
    """Display (x, y, depth) of a node's sphere centre."""
    return window.scene.world_to_display(window.scene.node_points[node])


def pickable_nodes(window, margin_px: int = 40) -> list[int]:
    """Nodes whose sphere centre pixel picks that very node, well inside the view."""
    scene = window.scene
    width, height = window.plotter.window_size
    found = []
    for node in range(len(scene.node_points)):
        x, y, _ = node_display(window, node)
        if not (margin_px < x < width - margin_px and margin_px < y < height - margin_px):
            continue
        if scene.node_at(int(round(x)), int(round(y))) == node:
            found.append(node)
    return found


def _display_of_point(window, point: QPoint) -> tuple[int, int]:
    plotter = window.plotter
    return point.x(), plotter.height() - 1 - point.y()


def click(window, point: QPoint, button=Qt.MouseButton.LeftButton) -> None:
    QTest.mousePress(window.plotter, button, Qt.KeyboardModifier.NoModifier, point)
    QTest.mouseRelease(window.plotter, button, Qt.KeyboardModifier.NoModifier, point)


def drag(
    qtbot, window, start: QPoint, end: QPoint, steps: int = 12,
    button=Qt.MouseButton.LeftButton, pause_ms: int = 0,
) -> None:  # fmt: skip
    """Press at ``start``, move in ``steps`` to ``end`` (letting the event loop run), release."""
    plotter = window.plotter
    QTest.mousePress(plotter, button, Qt.KeyboardModifier.NoModifier, start)
    for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
        p = QPoint(round(start.x() + t * (end.x() - start.x())),
                   round(start.y() + t * (end.y() - start.y())))  # fmt: skip
        QTest.mouseMove(plotter, p)
        qtbot.wait(pause_ms)
    QTest.mouseRelease(plotter, button, Qt.KeyboardModifier.NoModifier, end)
    qtbot.wait(10)


def bent_creature(sample, nodes: np.ndarray | None = None):
    """The sample creature with its neck bent by a formula (a fixed scene for image baselines,
    independent of the solver): (mesh, rest frame, bent frame); the frames' node positions are
    the points ``nodes`` (none by default)."""
    from edgedeform.app.gui.model import Frame
    from edgedeform.core.deformer import DeformStats
    from edgedeform.core.intake import prepare_mesh, read_mesh
    from edgedeform.core.skin import vertex_normals

    mesh = read_mesh(sample)
    rest = np.asarray(mesh.points, dtype=np.float64)
    bent = rest.copy()
    bent[:, 2] += 0.25 * np.maximum(rest[:, 0] - 1.0, 0.0) ** 2  # the head rises
    bent_mesh = mesh.copy()
    bent_mesh.points = bent
    stats = DeformStats(0, 0.0, "fixed scene", 0, 0.0, 0.0)
    ids = np.zeros(0, dtype=np.int64) if nodes is None else np.asarray(nodes)
    rest_frame = Frame(rest, vertex_normals(prepare_mesh(mesh)), rest[ids], stats, 0.0, True)
    frame = Frame(bent, vertex_normals(prepare_mesh(bent_mesh)), bent[ids], stats, 0.0, True)
    return mesh, rest_frame, frame


def free_surface_vertex(window, margin_px: int = 60, exclude=()) -> tuple[int, QPoint]:
    """A surface vertex whose pixel picks that very vertex and no node, well inside the view."""
    scene = window.scene
    width, height = window.plotter.window_size
    node_ids = set(window.model.deformer.node_vertex_ids.tolist())
    for vertex in range(0, window.model.mesh.n_points, 37):
        if vertex in node_ids or vertex in exclude:
            continue
        x, y, _ = scene.world_to_display(scene.surface.points[vertex])
        point = widget_point(window, (x, y))
        px, py = point.x(), window.plotter.height() - 1 - point.y()
        if not (margin_px < px < width - margin_px and margin_px < py < height - margin_px):
            continue
        found = scene.surface_vertex_at(px, py)
        if scene.node_at(px, py) is None and found is not None and found[0] == vertex:
            return vertex, point
    pytest.fail("no visible surface vertex away from the nodes")
