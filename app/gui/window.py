"""The main window: the 3-D view, side panel, status bar and dialogs, wired to the edit model.

The window owns an :class:`~app.gui.model.EditModel` (the document), a
:class:`~app.gui.scene.Scene` on a pyvista plotter drawing in a native child window (the view,
``app.gui.view``), a
:class:`~app.gui.interaction.NodeEditor` with its interactor style (mouse → model), and at most one
:class:`~app.gui.workers.TaskThread` (graph building). The commands live in their own modules,
as parts of this class: files (``app.gui.files``), graph building (``app.gui.builds``), edits and
views (``app.gui.commands``); actions, menus and the tool bar are declared in
``app.gui.actions``. Every slot that can fail on user input is wrapped by
:func:`~app.gui.guard.guarded`: a typed error becomes a one-sentence dialog, never a crash.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edgedeform.app.gui.actions import build_actions, build_menus, build_toolbar
from edgedeform.app.gui.builds import BuildCommands
from edgedeform.app.gui.buttons import ReleaseWatch
from edgedeform.app.gui.commands import EditCommands, ViewCommands
from edgedeform.app.gui.files import FileCommands
from edgedeform.app.gui.gestures import help_html
from edgedeform.app.gui.guard import TITLE, capitalised, count, guarded, idle
from edgedeform.app.gui.interaction import NodeEditor, NodeInteractorStyle
from edgedeform.app.gui.landmarks import LandmarkLayer
from edgedeform.app.gui.live import LiveDrag
from edgedeform.app.gui.model import EditModel, Frame
from edgedeform.app.gui.panel import SidePanel
from edgedeform.app.gui.scene import Scene
from edgedeform.app.gui.state import clear_recovery, recovery_path
from edgedeform.app.gui.status import StatusFields
from edgedeform.app.gui.view import View
from edgedeform.app.gui.workers import TaskThread
from PySide6.QtCore import Qt, Slot
from PySide6.QtGui import QCloseEvent, QDragEnterEvent, QDropEvent
from PySide6.QtWidgets import QApplication, QDockWidget, QMainWindow, QMessageBox, QWidget

# A drag updates the status bar's numbers at most this often: each update repaints the status
# bar, which Qt composes into the window again (measured: several ms a frame under llvmpipe).
LIVE_STATUS_INTERVAL_S = 0.25


class MainWindow(FileCommands, BuildCommands, EditCommands, ViewCommands, QMainWindow):
    """edgedeform's interactive editor.

    Parameters
    ----------
    live_mode : {"auto", "sync", "thread"}
        How drag frames are computed (see :mod:`app.gui.live`).
    recovery_file : path, optional
        Autosave target; default ``app.gui.state.recovery_path()``.
    """

    def __init__(
        self,
        live_mode: str = "auto",
        recovery_file: Path | None = None,
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.setWindowTitle(TITLE)
        self.setAcceptDrops(True)
        self.recovery_file = recovery_path() if recovery_file is None else recovery_file
        self.model = EditModel(self.recovery_file)
        self.plotter = View(self, off_screen=False, auto_update=False, multi_samples=0)
        self.plotter.setAcceptDrops(False)  # drops go to the window, which opens them properly
        self.plotter.iren.clear_key_event_callbacks()  # no pyvista key bindings; Qt actions rule
        self.setCentralWidget(self.plotter)
        self.scene = Scene(self.plotter)
        self.live = LiveDrag(self.model, self, mode=live_mode)
        self.editor = NodeEditor(self.model, self.scene, self.live, self)
        self.style = NodeInteractorStyle(self.plotter.iren, self.editor)
        self.plotter.iren.style = self.style
        self.release_watch = ReleaseWatch(self.plotter, self)  # every press gets its release
        self.panel = SidePanel()
        # A fixed width: longer status texts in the panel must not resize the 3-D view (image
        # exports of one session would then change size between edits).
        self.panel.setFixedWidth(max(240, self.panel.sizeHint().width()))
        dock = QDockWidget("Controls", self)
        dock.setObjectName("controls")
        dock.setWidget(self.panel)
        dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable)
        self.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, dock)
        self.landmarks = LandmarkLayer(self)  # File ▸ Load landmarks (app.gui.landmarks)
        self.editor.landmarks = self.landmarks  # the interactor style drags their markers
        self.task: TaskThread | None = None
        self.loading: Path | None = None  # the mesh file being read (``open_mesh``)
        self._load_cancelled = False
        self._task_success: Callable[[Any], None] | None = None
        self._closing = False
        self.terminated_by: int | None = None  # the signal that ends the window (``terminate``)
        self._build_status_bar()  # first: building the actions may already say something
        build_actions(self)
        build_menus(self)
        build_toolbar(self)
        self._connect_panel()
        self.model.subscribe(self._on_model)
        self.editor.frame_shown.connect(self._on_frame)
        self.editor.error.connect(self.show_error)
        self.editor.hint.connect(self._show_hint)
        self._abandoned: list[TaskThread] = []  # cancelled builds still finishing their step
        self._save_folder: Path | None = None
        self._status_time = -1e9  # when the status bar last showed a live frame's numbers
        self.resize(1200, 800)
        self._update_ui()

    def _build_status_bar(self) -> None:
        self.status = StatusFields(self.statusBar())
        self.mesh_label, self.graph_label = self.status.mesh, self.status.graph
        self.solve_label, self.fps_label = self.status.solve, self.status.fps

    def _connect_panel(self) -> None:
        p = self.panel
        p.open_button.clicked.connect(self.open_dialog)
        p.build_button.clicked.connect(self.build_graph)
        p.cancel_button.clicked.connect(self.cancel)
        p.show_lines.toggled.connect(self.act_lines.setChecked)
        self.act_lines.toggled.connect(p.show_lines.setChecked)
        p.see_through.toggled.connect(self.act_see_through.setChecked)
        self.act_see_through.toggled.connect(p.see_through.setChecked)
        p.show_help.toggled.connect(self.act_help_overlay.setChecked)
        self.act_help_overlay.toggled.connect(p.show_help.setChecked)
        p.undo_button.clicked.connect(self.undo)
        p.redo_button.clicked.connect(self.redo)
        p.reset_button.clicked.connect(self.reset_all)

    # -- the build task's signals (slots of this QObject: ``sender()`` names the task) -----

    def _is_current(self) -> bool:
        return self.sender() is not None and self.sender() is self.task

    @Slot(float)
    def _task_progress(self, fraction: float) -> None:
        if self._is_current():
            self.panel.progress.setValue(round(100 * fraction))

    @Slot(object)
    def _task_succeeded(self, result: Any) -> None:
        if self._is_current() and not self.task.cancel_requested:
            guarded(lambda window: self._task_success(result))(self)

    @Slot(str)
    def _task_failed(self, message: str) -> None:
        if self._is_current():
            self.show_error(message)

    @Slot()
    def _task_cancelled(self) -> None:
        if self._is_current():
            self.say("cancelled; nothing changed")

    @Slot()
    def _task_finished(self) -> None:
        sender = self.sender()
        if sender is self.task:
            self.task = None
            self._task_done_ui()
        if sender in self._abandoned:
            self._abandoned.remove(sender)
        if isinstance(sender, TaskThread):
            sender.deleteLater()

    # -- messages ------------------------------------------------------------------------------

    def pointer_busy(self) -> bool:
        """True while a mouse button is down on the view (a drag, a click, a camera move)."""
        return bool(self.release_watch.held) or self.editor.dragging

    def say(self, text: str, ms: int | None = None) -> None:
        """A status-bar message, as a sentence, shown long enough to read."""
        self.status.say(capitalised(text), ms)

    def _show_hint(self, text: str) -> None:
        self.status.hint(capitalised(text))

    @idle
    def show_help(self) -> None:
        QMessageBox.information(self, f"{TITLE}: interaction", help_html())

    @idle
    def show_about(self) -> None:
        QMessageBox.about(
            self, f"About {TITLE}",
            "Deform triangle meshes with edge-collapse key points, embedded deformation and "
            "Gauss–Newton.",
        )  # fmt: skip

    def show_error(self, message: str) -> None:
        """One sentence in a dialog (and the status bar)."""
        message = capitalised(message)
        self.say(message)
        QMessageBox.critical(self, TITLE, message)

    # -- observing ------------------------------------------------------------------------------

    def _on_model(self, event: str) -> None:
        self._update_ui()

    def _on_frame(self, frame: Frame, render_ms: float) -> None:
        if frame.exact and not frame.proxy and self.model.deformer is not None and (
                self.model.deformer.points or self.landmarks.markers is not None):
            self.landmarks.refresh(frame.points)
            self.editor.render()
        now = time.perf_counter()
        recent = now - self._status_time < LIVE_STATUS_INTERVAL_S
        if not frame.exact and recent and (self.fps_label.text() or not self.editor.fps):
            return  # a drag: the numbers change too fast to read, and repainting them costs
        self._status_time = now
        s = frame.stats
        self.solve_label.setText(
            f"solve {s.solve_ms:.1f} ms, {s.iterations} it · blend "
            f"{s.blend_ms + frame.normals_ms:.1f} ms · draw {render_ms:.0f} ms"
        )
        if frame.exact and s.stop_reason == "max-iterations":
            self.solve_label.setText(
                self.solve_label.full_text() + " · stopped at the iteration limit (raise it or add "
                "nodes)"
            )
        # Frames per second only while a drag runs; an exact frame ends it.
        live = not frame.exact and self.editor.fps
        self.fps_label.setText(f"{self.editor.fps:.0f} fps" if live else "")
        self.fps_label.setToolTip("frames per second of the current drag")

    def _update_ui(self) -> None:
        m = self.model
        has_mesh = m.mesh is not None
        has_graph = m.deformer is not None
        busy = self.task is not None or self.loading is not None
        if has_mesh:
            # The file's name is in the title bar; the field keeps to the numbers.
            self.mesh_label.setText(f"{m.mesh.n_points:,} points, {m.mesh.n_cells:,} faces")
            self.mesh_label.setToolTip(f"{m.mesh_path}: {m.mesh.n_points:,} points, "
                                       f"{m.mesh.n_cells:,} faces")  # fmt: skip
        else:
            self.mesh_label.setText("no mesh")
        if has_graph:
            d = m.deformer
            self.graph_label.setText(f"{d.n_nodes} nodes, {len(d.graph_edges)} edges")
            self.panel.graph_info.setText(
                f"{d.n_nodes} key points, {len(d.graph_edges)} edges, "
                f"K={d.graph_options.k}, {d.graph_options.weights}"
            )
        else:
            self.graph_label.setText("no graph")
            self.panel.graph_info.setText("no graph")
        self.panel.constraint_info.setText(self.constraint_summary())
        self.act_undo.setEnabled(m.can_undo and not busy)
        self.act_undo.setToolTip(f"Undo {m.undo_label()} (Ctrl+Z)" if m.can_undo else "Undo")
        self.act_redo.setEnabled(m.can_redo and not busy)
        self.act_redo.setToolTip(f"Redo {m.redo_label()} (Ctrl+Shift+Z)" if m.can_redo else "Redo")
        self.panel.undo_button.setEnabled(self.act_undo.isEnabled())
        self.panel.redo_button.setEnabled(self.act_redo.isEnabled())
        for action in (self.act_save_mesh, self.act_release, self.act_reset_all,
                       self.act_fix_region, self.act_load_selection,
                       self.act_load_landmarks):  # fmt: skip
            action.setEnabled(has_graph and not busy)
        self.panel.reset_button.setEnabled(has_graph and not busy and bool(m.constraints))
        self.act_save_session.setEnabled(has_mesh)
        self.act_build.setEnabled(has_mesh and not busy)
        self.panel.build_button.setEnabled(has_mesh and not busy)
        self.act_screenshot.setEnabled(True)
        name = m.mesh_path.name if has_mesh else ""
        self.setWindowTitle(f"{TITLE} — {name}{' *' if m.dirty else ''}" if name else TITLE)
        if m.autosave_error:
            self.say(m.autosave_error)

    def constraint_summary(self) -> str:
        """The panel's counts, by what is drawn: nodes fixed (held: blue) and moved
        (vermillion), then the surface handles' vertices the same way."""
        m = self.model
        soft = m.soft_handles()
        keys = [v for v in m.constraints if v not in soft]
        fixed, moved = m.counts(keys)
        text = f"Nodes: {fixed} fixed, {moved} moved"
        if soft:
            held, pulled = m.counts(soft)
            text += (f"; surface handles: {held} fixed, {pulled} moved "
                     f"({count(len(soft), 'vertex', 'vertices')})")  # fmt: skip
        return text

    # -- leaving --------------------------------------------------------------------------------

    def terminate(self, signum: int) -> None:
        """SIGTERM or SIGHUP (``app.gui.signals``): close now, as File ▸ Quit would but without
        asking; unsaved work stays in the recovery file, which the next start offers."""
        self.terminated_by = int(signum)
        if self.editor.dragging:
            self.style.cancel()
            self.editor.cancel_drag()
        self.release_watch.held.clear()
        self._closing = True  # closeEvent accepts without a question
        for task in [self.task, *self._abandoned]:
            if task is not None:
                task.cancel()
        self.live.shutdown()
        self.close()
        QApplication.exit(128 + int(signum))  # also ends the loop of a dialog that is open

    def wait_tasks(self, timeout_ms: int) -> bool:
        """Wait up to ``timeout_ms`` for every build thread to stop; True when they did."""
        threads = [t for t in [self.task, *self._abandoned] if t is not None]
        return all(t.wait(int(timeout_ms)) for t in threads)

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802 - Qt override
        if self._closing:
            if self.terminated_by is not None:
                self.plotter.close()
            event.accept()
            return
        if self.editor.dragging:
            self.style.cancel()
            self.editor.cancel_drag()
        if not self._confirm_discard("quit"):
            event.ignore()
            return
        self._closing = True
        self.release_watch.held.clear()  # nothing may reach the view once it is closed
        self._stop_task()
        self.live.shutdown()
        clear_recovery(self.recovery_file)
        self.plotter.close()
        event.accept()

    # -- drag and drop of files -----------------------------------------------------------------

    def dragEnterEvent(self, event: QDragEnterEvent) -> None:  # noqa: N802 - Qt override
        urls = event.mimeData().urls()
        if urls and all(u.isLocalFile() for u in urls):
            event.acceptProposedAction()

    def dropEvent(self, event: QDropEvent) -> None:  # noqa: N802 - Qt override
        urls = event.mimeData().urls()
        if urls:
            event.acceptProposedAction()
            self.open_mesh(urls[0].toLocalFile())
