"""Issue 22, item 9: a big mesh loads in the background with the window alive, and a graph
build's progress bar moves through the build's stages instead of sitting at 0 %.

A real window under Xvfb; a ``QTimer`` of the test ticks while the window works and records
what the window shows (the work runs off the GUI thread only if the ticks keep coming); Esc is a
real key event.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import pyvista as pv
from edgedeform.app.studies.bench import bumpy_torus
from gui_support import install_dialogs, show_editor, wait_idle
from PySide6.QtCore import Qt, QTimer
from PySide6.QtTest import QTest

pytestmark = pytest.mark.gui

BIG = 300_000  # vertices: about 2 s to read and check on the 2-core machine


@pytest.fixture
def window(qtbot, monkeypatch, tmp_path):
    dialogs = install_dialogs(monkeypatch)
    w = show_editor(qtbot, monkeypatch, tmp_path, active=True)  # Esc is a window shortcut
    w.dialogs = dialogs
    yield w
    w.model.mark_saved()
    w.close()


def torus_file(tmp_path, n: int):
    path = tmp_path / f"torus{n}.ply"
    pv.PolyData.from_regular_faces(*bumpy_torus(n)).save(str(path))
    return path


class Ticks:
    """A 10 ms timer recording (time, what the window shows) at every tick."""

    def __init__(self, w, on_tick=None) -> None:
        self.w, self.on_tick, self.seen = w, on_tick, []
        self.timer = QTimer()
        self.timer.setInterval(10)
        self.timer.timeout.connect(self._tick)
        self.timer.start()

    def _tick(self) -> None:
        bar, message = self.w.panel.progress, self.w.statusBar().currentMessage()
        loading = getattr(self.w, "loading", None) is not None  # (the old window had none)
        self.seen.append((time.perf_counter(), loading, bar.isVisible(), bar.maximum() == 0,
                          bar.value(), message))  # fmt: skip
        if self.on_tick is not None:
            self.on_tick(len(self.seen))

    def stop(self) -> None:
        self.timer.stop()


def test_the_window_keeps_running_while_a_big_mesh_loads(window, tmp_path):
    path = torus_file(tmp_path, BIG)
    ticks = Ticks(window)
    assert window.open_mesh(path, build=False)
    ticks.stop()
    loading = [s for s in ticks.seen if s[1]]
    # Before: the read and check ran on the GUI thread and no tick came while they did.
    assert len(loading) >= 5, f"{len(loading)} timer ticks while the mesh loaded"
    assert all(visible and busy for _, _, visible, busy, _, _ in loading)  # a busy bar
    assert any(f"Loading {path.name}" in text for *_, text in loading)
    gaps = np.diff([s[0] for s in loading])
    print(f"{len(loading)} ticks while loading, longest gap {gaps.max() * 1e3:.0f} ms")
    assert window.model.mesh.n_points == BIG and window.loading is None
    assert not window.panel.progress.isVisible() and window.act_build.isEnabled()


def test_esc_cancels_a_load_and_nothing_changes(window, tmp_path, qtbot):
    path = torus_file(tmp_path, BIG)

    def press_esc(n: int) -> None:
        if n == 3:
            QTest.keyClick(window, Qt.Key.Key_Escape)

    ticks = Ticks(window, press_esc)
    started = time.perf_counter()
    assert window.open_mesh(path) is False
    seconds = time.perf_counter() - started
    ticks.stop()
    assert window.model.mesh is None and window.task is None and window.loading is None
    assert "Cancelled" in window.statusBar().currentMessage()
    assert window.dialogs.errors == [] and window.dialogs.questions == []
    print(f"Esc answered in {seconds:.2f} s")


def test_build_progress_moves_through_the_stages(window, tmp_path, qtbot):
    """Farthest-point key points, whose stages reported nothing: the bar sat at 0 % until 90 %
    and 100 % came together at the end. Now it rises monotonically with a value between."""
    path = torus_file(tmp_path, 150_000)
    window.panel.fields["sampling"].set("farthest")
    assert window.open_mesh(path, build=False)
    ticks = Ticks(window)
    window.build_graph()
    assert window.task is not None
    wait_idle(qtbot, window)
    ticks.stop()
    assert window.model.deformer is not None and window.dialogs.errors == []
    values = [value for _, _, visible, _, value, _ in ticks.seen if visible]
    assert values and np.all(np.diff(values) >= 0), values
    between = sorted({v for v in values if 0 < v < 90})
    assert between, f"the bar showed only {sorted(set(values))}"
    print(f"progress values shown: {sorted(set(values))}")
