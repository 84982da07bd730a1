"""The 3-D view draws in a native child window (``app.gui.view``, issue 22 item 13's frame rate):
the main window is no longer composed through OpenGL, the X server shows exactly VTK's frames,
and the pointer's real window-system events reach the view through the child window.

Real window under Xvfb, real ``QTest`` events, pictures grabbed from the X server.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import shutil

import numpy as np
import pytest
from edgedeform.app.paths import REPO
from gui_support import node_display, open_editor, pickable_nodes, widget_point
from PySide6.QtCore import QPoint, Qt
from PySide6.QtGui import QSurface
from PySide6.QtOpenGLWidgets import QOpenGLWidget
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

pytestmark = pytest.mark.gui

SAMPLE = REPO / "sample_meshes" / "creature.ply"
LEFT = Qt.MouseButton.LeftButton
NO_MODIFIER = Qt.KeyboardModifier.NoModifier


@pytest.fixture
def opened(qtbot, tmp_path, monkeypatch):
    """The editor at its default size with the sample creature and a 60-node graph."""
    mesh = tmp_path / "creature.ply"
    shutil.copyfile(SAMPLE, mesh)
    w, _ = open_editor(qtbot, monkeypatch, tmp_path, mesh, nodes=60)
    yield w
    w.model.mark_saved()
    w.close()


def on_screen(w) -> np.ndarray:
    """The view's pixels as the X server shows them (its native window and the child)."""
    image = QApplication.primaryScreen().grabWindow(w.plotter.winId()).toImage()
    image = image.convertToFormat(image.Format.Format_RGB888)
    rows = np.frombuffer(image.constBits(), dtype=np.uint8).reshape(image.height(), -1)
    return rows[:, : 3 * image.width()].reshape(image.height(), image.width(), 3).astype(int)


def shown(qtbot, w) -> np.ndarray:
    """Render, let the event loop show the frame, grab the screen."""
    w.editor.render()
    qtbot.wait(50)
    return on_screen(w)


def nearest_upscaled(small: np.ndarray, height: int, width: int) -> np.ndarray:
    """``small`` stretched to height × width with nearest filtering (glBlitFramebuffer's
    GL_NEAREST: the texel under each target pixel's centre)."""
    rows = np.minimum(((np.arange(height) + 0.5) * small.shape[0] / height).astype(int),
                      small.shape[0] - 1)  # fmt: skip
    cols = np.minimum(((np.arange(width) + 0.5) * small.shape[1] / width).astype(int),
                      small.shape[1] - 1)  # fmt: skip
    return small[rows][:, cols]


def test_the_window_is_not_composed_through_opengl_and_the_screen_shows_vtk_s_frames(
        opened, qtbot):  # fmt: skip
    """No texture-backed widget turns on Qt's OpenGL composition of the whole window; the
    screen shows the full-resolution frame exactly, a reduced-resolution drag frame as its
    nearest-neighbour stretch, and the frame after the release exactly again."""
    from edgedeform.app.gui.interaction import REDUCED_SCALE

    w = opened
    # A QOpenGLWidget anywhere in the window makes Qt compose all of it through OpenGL on
    # every frame (the top-level surface becomes an OpenGL one): 25-30 ms a frame on llvmpipe.
    assert w.windowHandle().surfaceType() == QSurface.SurfaceType.RasterSurface
    assert w.findChildren(QOpenGLWidget) == []

    before = shown(qtbot, w)
    picture = np.asarray(w.plotter.screenshot(return_img=True)).astype(int)
    assert before.shape == picture.shape
    assert np.array_equal(before, picture)
    assert before.std() > 10  # a drawn scene, not a blank window

    w.editor.drag_scale = REDUCED_SCALE
    node = pickable_nodes(w)[0]
    start = widget_point(w, node_display(w, node))
    QTest.mousePress(w.plotter, LEFT, NO_MODIFIER, start)
    for i in range(1, 6):
        QTest.mouseMove(w.plotter, start + QPoint(0, -6 * i))
        qtbot.wait(20)
    assert w.scene.render_scale == REDUCED_SCALE and w.model.dragging
    screen = shown(qtbot, w)
    small = np.asarray(w.plotter.screenshot(return_img=True)).astype(int)
    assert small.shape[0] < screen.shape[0] / 1.5
    stretched = nearest_upscaled(small, *screen.shape[:2])
    assert np.abs(screen - stretched).mean() < 1.0
    assert np.abs(screen - before).mean() > 0.2  # the drag shows

    QTest.mouseRelease(w.plotter, LEFT, NO_MODIFIER, start + QPoint(0, -30))
    qtbot.wait(50)
    assert w.scene.render_scale == 1 and not w.model.dragging
    after = shown(qtbot, w)
    assert np.array_equal(after, np.asarray(w.plotter.screenshot(return_img=True)).astype(int))


def _xtest():
    """libX11 + libXtst through ctypes (the X server's own test extension), or a skip."""
    if not os.environ.get("DISPLAY") or QApplication.platformName() != "xcb":
        pytest.skip("needs an X display")
    x11, xtst = ctypes.util.find_library("X11"), ctypes.util.find_library("Xtst")
    if not x11 or not xtst:
        pytest.skip("libX11 / libXtst not installed")
    x11, xtst = ctypes.CDLL(x11), ctypes.CDLL(xtst)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XFlush.argtypes = [ctypes.c_void_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    xtst.XTestFakeMotionEvent.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int,
                                          ctypes.c_int, ctypes.c_ulong]  # fmt: skip
    xtst.XTestFakeButtonEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int,
                                          ctypes.c_ulong]  # fmt: skip
    display = x11.XOpenDisplay(os.environ["DISPLAY"].encode())
    if not display:
        pytest.skip("cannot open the X display")
    return x11, xtst, display


def test_the_x_server_s_pointer_events_reach_the_view_through_its_child_window(opened, qtbot):
    """A drag made by the X server itself (XTest: the events a real mouse makes) lands on the
    view although its frames are in a child window: the node follows and the release ends
    the drag. An input-taking child window would swallow them (nothing would move)."""
    x11, xtst, display = _xtest()
    w = opened
    w.raise_()
    w.activateWindow()
    node = pickable_nodes(w)[0]
    start = w.plotter.mapToGlobal(widget_point(w, node_display(w, node)))
    before = w.scene.node_points[node].copy()

    def pointer(x: int, y: int) -> None:
        xtst.XTestFakeMotionEvent(display, -1, x, y, 0)
        x11.XFlush(display)
        qtbot.wait(30)

    def button(down: bool) -> None:
        xtst.XTestFakeButtonEvent(display, 1, int(down), 0)
        x11.XFlush(display)
        qtbot.wait(30)

    try:
        pointer(start.x(), start.y())
        button(True)
        for i in range(1, 9):
            pointer(start.x(), start.y() - 8 * i)
        qtbot.waitUntil(lambda: w.model.dragging, timeout=5000)
        button(False)
        qtbot.waitUntil(lambda: not w.model.dragging, timeout=5000)
    finally:
        x11.XCloseDisplay(display)
    moved = np.linalg.norm(w.scene.node_points[node] - before)
    assert moved > 1e-3 * w.model.mesh.length
    assert w.model.counts()[1] == 1  # one moved vertex: the dragged node's


def test_a_view_with_updates_disabled_makes_no_vtk_call_and_paints_when_enabled(opened, qtbot):
    """While a reader thread runs VTK (``open_mesh`` disables the view's updates), neither a
    requested paint nor an expose of the child window renders; enabling paints the scene."""
    w = opened
    renders = []
    w.plotter.ren_win.AddObserver("StartEvent", lambda *_: renders.append(1))
    w.plotter.setUpdatesEnabled(False)
    w.plotter.update()
    w.plotter.surface.exposeEvent(None)  # what the window system sends when a dialog goes
    qtbot.wait(50)
    assert renders == []
    w.plotter.setUpdatesEnabled(True)
    qtbot.waitUntil(lambda: len(renders) >= 1, timeout=2000)
