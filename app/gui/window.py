"""The main window: menus, tool bar, side panel, status bar, dialogs, and the wiring between them.

The window owns an :class:`~app.gui.model.EditModel` (the document), a
:class:`~app.gui.scene.Scene` on a pyvistaqt ``QtInteractor`` (the view), a
:class:`~app.gui.interaction.NodeEditor` with its interactor style (mouse → model), and at most one
:class:`~app.gui.workers.TaskThread` (graph building). Every slot that can fail on user input is
wrapped by :func:`guarded`: a typed error becomes a one-sentence dialog, never a crash.
"""

from __future__ import annotations

import functools
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edgedeform.app.gui.gestures import help_html
from edgedeform.app.gui.interaction import NodeEditor, NodeInteractorStyle
from edgedeform.app.gui.landmarks import LandmarkLayer
from edgedeform.app.gui.live import LiveDrag
from edgedeform.app.gui.model import EditModel, Frame
from edgedeform.app.gui.panel import SidePanel
from edgedeform.app.gui.scene import Scene
from edgedeform.app.gui.state import (
    add_recent,
    clear_recovery,
    load_recent,
    read_recovery,
    recovery_path,
)
from edgedeform.app.gui.workers import TaskThread
from edgedeform.app.paths import SAMPLES
from edgedeform.app.render import UP_AXES
from edgedeform.core.errors import EdgeDeformError, OutputError
from edgedeform.core.intake import MESH_EXTENSIONS, read_mesh
from edgedeform.core.options import GraphOptions, SolverOptions
from edgedeform.core.output import (
    MESH_OUTPUT_EXTENSIONS,
    POINT_DATA_EXTENSIONS,
    check_point_data_output,
    with_displacement,
    write_atomically,
    write_mesh,
)
from edgedeform.core.selection import read_selection
from edgedeform.core.session import build_deformer, load_session
from PySide6.QtCore import Qt, Slot
from PySide6.QtGui import (
    QAction,
    QActionGroup,
    QCloseEvent,
    QDragEnterEvent,
    QDropEvent,
    QKeySequence,
)
from PySide6.QtWidgets import (
    QApplication,
    QDockWidget,
    QDoubleSpinBox,
    QFileDialog,
    QInputDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QSizePolicy,
    QWidget,
)
from pyvistaqt import QtInteractor

TITLE = "edgedeform"
MESH_FILTER = "Meshes (" + " ".join(f"*{e}" for e in MESH_EXTENSIONS) + ");;All files (*)"
OUTPUT_FILTER = ";;".join(f"{e[1:].upper()} (*{e})" for e in MESH_OUTPUT_EXTENSIONS)
SESSION_FILTER = "Sessions (*.json);;All files (*)"
PNG_FILTER = "PNG images (*.png)"
SELECTION_FILTER = "Selections (*.sel);;All files (*)"
HANDLE_RADIUS_STEP = 1.25  # [ and ] divide or multiply the handle radius by this
# Guard rail: a drag frame costs about this much per graph node on the 2-core test machine
# (software OpenGL): 20,000 nodes gave 1.5 s a frame (issue 11), 200 nodes 7 ms of solve plus
# about 8 ms of node spheres (``edgedeform bench --gui``). Building a graph whose estimate is
# above SLOW_DRAG_MS (under 10 frames per second) asks first.
DRAG_MS_PER_NODE = 0.075
SLOW_DRAG_MS = 100.0
# A drag updates the status bar's numbers at most this often: each update repaints the status
# bar, which Qt composes into the window again (measured: several ms a frame under llvmpipe).
LIVE_STATUS_INTERVAL_S = 0.25
VIEW_KEYS = (("front", "1"), ("side", "3"), ("top", "7"), ("iso", "0"))


def _sentence(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    return " ".join(str(exc).split()) or exc.__class__.__name__


def guarded(method: Callable[..., Any]) -> Callable[..., Any]:
    """Turn any exception of a slot into an error dialog (typed errors without a traceback)."""

    @functools.wraps(method)
    def wrapper(self: MainWindow, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except (EdgeDeformError, OSError) as exc:
            self.show_error(_sentence(exc))
        except Exception as exc:  # noqa: BLE001 - a bug; keep the window and the user's work
            traceback.print_exc()
            self.show_error(f"unexpected error: {_sentence(exc)}")
        return None

    return wrapper


COLLAPSE_SHARE = 0.9  # of a build's progress bar; skin and solver set-up take the rest


def _collapse_share(progress: Callable[[float], bool]) -> Callable[[float], bool]:
    """The core reports the edge collapse's progress 0..1; the bar shows it as 0..90 %, and the
    task's end as 100 %, so it does not sit at 100 % while the skin is computed."""
    return lambda fraction: progress(COLLAPSE_SHARE * float(fraction))


def drag_estimate_ms(nodes: int) -> float:
    """Expected time of one drag frame for a graph of ``nodes`` nodes, in ms:
    ``DRAG_MS_PER_NODE × nodes`` (the solve, blend and node spheres grow with the nodes; the drawn
    surface does not, a proxy stands in for big meshes)."""
    return DRAG_MS_PER_NODE * float(nodes)


def _with_proxy(deformer, progress: Callable[[float], bool]) -> tuple[Any, Any]:
    """(deformer, its drag proxy or None): the proxy is built in the worker too (about a second
    at 1M vertices), after a last chance to cancel."""
    if progress(COLLAPSE_SHARE):
        raise InterruptedError
    return deformer, EditModel.make_proxy(deformer)


def _count(n: int, one: str, many: str | None = None) -> str:
    """ "1 vertex", "2 vertices": a number with its noun in the right form."""
    return f"{n} {one if n == 1 else (many or one + 's')}"


ELLIPSIS = " …"


def fit_fields(text: str, fits: Callable[[str], bool]) -> str:
    """The longest head of ``text`` that ``fits``, cut only between fields (" · ") or words,
    never inside a number or a word, and marked with " …" when cut."""
    if fits(text):
        return text
    fields = text.split(" · ")
    for n in range(len(fields) - 1, 0, -1):
        head = " · ".join(fields[:n]) + ELLIPSIS
        if fits(head):
            return head
    words = fields[0].split(" ")
    for n in range(len(words) - 1, 0, -1):
        head = " ".join(words[:n]).rstrip(",:;") + ELLIPSIS
        if fits(head):
            return head
    return ELLIPSIS.strip()


class FieldLabel(QLabel):
    """A status-bar field that never overlaps its neighbours nor shows half a number: it may
    shrink to ``min_chars`` characters; a text that does not fit is cut between fields or words
    (``fit_fields``) and shown whole in the tooltip."""

    def __init__(self, text: str = "", min_chars: int = 8, parent: QWidget | None = None):
        super().__init__(parent)
        self._full = ""
        self.setMinimumWidth(self.fontMetrics().horizontalAdvance("0" * min_chars))
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.setText(text)

    def full_text(self) -> str:
        return self._full

    def setText(self, text: str) -> None:  # noqa: N802 - Qt override
        self._full = str(text)
        self.setToolTip(self._full)
        self._fit()

    def sizeHint(self):  # noqa: N802 - Qt override
        hint = super().sizeHint()
        hint.setWidth(self.fontMetrics().horizontalAdvance(self._full) + 8)
        return hint

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt override
        super().resizeEvent(event)
        self._fit()

    def _fit(self) -> None:
        metrics, width = self.fontMetrics(), max(self.contentsRect().width(), 1)
        super().setText(fit_fields(self._full, lambda t: metrics.horizontalAdvance(t) <= width))


def sample_meshes() -> list[Path]:
    """Mesh files in the repository's ``sample_meshes`` folder."""
    if not SAMPLES.is_dir():
        return []
    return sorted(p for p in SAMPLES.iterdir() if p.suffix.lower() in MESH_EXTENSIONS)


class MainWindow(QMainWindow):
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
        self.plotter = QtInteractor(self, off_screen=False, auto_update=False, multi_samples=0)
        self.plotter.setAcceptDrops(False)  # drops go to the window, which opens them properly
        self.plotter.iren.clear_key_event_callbacks()  # no pyvista key bindings; Qt actions rule
        self.setCentralWidget(self.plotter)
        self.scene = Scene(self.plotter)
        self.live = LiveDrag(self.model, self, mode=live_mode)
        self.editor = NodeEditor(self.model, self.scene, self.live, self)
        self.style = NodeInteractorStyle(self.plotter.iren, self.editor)
        self.plotter.iren.style = self.style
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
        self._task_success: Callable[[Any], None] | None = None
        self._closing = False
        self._build_actions()
        self._build_menus()
        self._build_toolbar()
        self._build_status_bar()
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

    # -- construction ---------------------------------------------------------------------------

    def _action(self, text: str, slot: Callable[[], Any], shortcut=None, tip: str = "",
                checkable: bool = False) -> QAction:  # fmt: skip
        action = QAction(text, self)
        if shortcut is not None:
            shortcuts = shortcut if isinstance(shortcut, list) else [shortcut]
            action.setShortcuts([QKeySequence(s) for s in shortcuts])
        if tip:
            action.setStatusTip(tip)
            action.setToolTip(tip)
        action.setCheckable(checkable)
        if checkable:
            action.toggled.connect(slot)
        else:
            action.triggered.connect(lambda _checked=False: slot())
        return action

    def _build_actions(self) -> None:
        a = self._action
        self.act_open = a("&Open mesh…", self.open_dialog, QKeySequence.StandardKey.Open,
                          "Open an STL, PLY, OBJ, VTK, VTP or OFF file")  # fmt: skip
        self.act_save_mesh = a("&Save deformed mesh as…", self.save_mesh_dialog, "Ctrl+S",
                               "Write the deformed mesh (never onto the input)")  # fmt: skip
        self.act_save_displacement = a(
            "Save &displacement with the mesh", lambda _on: None, None,
            "Add point data 'displacement' and 'displacement_magnitude' (VTP or VTK) when saving "
            "the deformed mesh, for ParaView", checkable=True,
        )  # fmt: skip
        self.act_save_session = a("Save s&ession as…", self.save_session_dialog, "Ctrl+Shift+S",
                                  "Write mesh, settings and constraints as a session")  # fmt: skip
        self.act_load_session = a("&Load session…", self.load_session_dialog, "Ctrl+Shift+O",
                                  "Open a session made here or by hand")  # fmt: skip
        self.act_load_landmarks = a("Load lan&dmarks…", self.load_landmarks_dialog, None,
                                    "Landmarks where they are and where they go (Slicer "
                                    ".mrk.json, .fcsv, CSV), paired by label")  # fmt: skip
        self.act_screenshot = a("Export screens&hot…", self.screenshot_dialog, "Ctrl+E",
                                "Save the 3-D view as a PNG")  # fmt: skip
        self.act_quit = a("&Quit", self.close, QKeySequence.StandardKey.Quit)
        self.act_undo = a("&Undo", self.undo, ["Ctrl+Z"])
        self.act_redo = a("&Redo", self.redo, ["Ctrl+Shift+Z", "Ctrl+Y"])
        self.act_release = a("Re&lease last node", self.release_last, "Delete",
                             "Free the node clicked or dragged last")  # fmt: skip
        self.act_reset_all = a("Reset &all constraints", self.reset_all, "Ctrl+Shift+R",
                               "Free every node (undoable)")  # fmt: skip
        self.act_fix_region = a("Fix &region…", self.fix_region_dialog, "Ctrl+R",
                                "Fix every vertex within a radius of the last picked surface "
                                "point (soft handles)")  # fmt: skip
        self.act_load_selection = a("Load selection (.&sel)…", self.load_selection_dialog, None,
                                    "Fix the 0 vertices and add the 2 vertices as handles at "
                                    "rest")  # fmt: skip
        self.act_build = a("&Build graph", self.build_graph, "Ctrl+B",
                           "Build key points and graph with the panel's settings")  # fmt: skip
        self.act_cancel = a("&Cancel", self.cancel, "Esc", "Cancel the build or the drag")
        self.act_lines = a("Graph &lines", self.set_lines_visible, "G", checkable=True)
        self.act_lines.setChecked(True)
        self.act_see_through = a("&See-through surface", self.set_see_through, "T", checkable=True)
        self.act_distortion = a("Colour by &distortion", self.set_distortion_visible, "D",
                                "Colour the surface by the local ARAP energy a_i (0 = rigid)",
                                checkable=True)  # fmt: skip
        self.act_ghost = a("&Rest ghost", self.set_ghost_visible, "R",
                           "Show the undeformed shape as a translucent ghost", checkable=True)
        self.act_help_overlay = a("&Help overlay", self.set_help_visible, "F1", checkable=True)
        self.act_help_overlay.setChecked(True)
        self.act_reset_camera = a("Reset &camera", self.reset_camera, "Home")
        self.act_views = {
            name: a(f"&{name.capitalize()} view", lambda n=name: self.set_view(n), key,
                    f"Look at the mesh from the {name} ({key})")
            for name, key in VIEW_KEYS
        }  # fmt: skip
        self.up_group = QActionGroup(self)
        self.act_up = {}
        for choice in ("auto", *UP_AXES):
            text = "&Auto (detected)" if choice == "auto" else f"{choice.upper()} up"
            action = a(text, lambda checked, c=choice: checked and self.set_up_axis(c),
                       tip="Which axis of the mesh points up in the views", checkable=True)
            self.up_group.addAction(action)
            self.act_up[choice] = action
        self.act_up["auto"].setChecked(True)
        self.act_smaller_handle = a("S&maller handle", lambda: self.scale_handle_radius(
            1.0 / HANDLE_RADIUS_STEP), "[", "Shrink the surface-handle radius")  # fmt: skip
        self.act_larger_handle = a("L&arger handle", lambda: self.scale_handle_radius(
            HANDLE_RADIUS_STEP), "]", "Grow the surface-handle radius")  # fmt: skip
        self.act_help = a("&Interaction…", self.show_help)
        self.act_about = a("&About", self.show_about)

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        file.addAction(self.act_open)
        self.recent_menu = file.addMenu("Open &recent")
        self.recent_menu.aboutToShow.connect(self._fill_recent_menu)
        self.samples_menu = file.addMenu("&Samples")
        for path in sample_meshes():
            action = self.samples_menu.addAction(path.name)
            action.triggered.connect(lambda _checked=False, p=path: self.open_mesh(p))
        self.samples_menu.setEnabled(bool(sample_meshes()))
        file.addSeparator()
        for action in (self.act_save_mesh, self.act_save_displacement, self.act_save_session,
                       self.act_load_session, self.act_load_landmarks,
                       self.act_screenshot):  # fmt: skip
            file.addAction(action)
        file.addSeparator()
        file.addAction(self.act_quit)
        edit = bar.addMenu("&Edit")
        for action in (self.act_undo, self.act_redo, self.act_release, self.act_reset_all,
                       self.act_fix_region, self.act_load_selection, self.act_smaller_handle,
                       self.act_larger_handle, self.act_cancel):  # fmt: skip
            edit.addAction(action)
        graph = bar.addMenu("&Graph")
        graph.addAction(self.act_build)
        graph.addAction(self.act_cancel)
        view = bar.addMenu("&View")
        for action in (self.act_lines, self.act_see_through, self.act_distortion, self.act_ghost,
                       self.act_help_overlay,
                       self.act_reset_camera, *self.act_views.values()):  # fmt: skip
            view.addAction(action)
        self.up_menu = view.addMenu("&Up axis")
        for action in self.act_up.values():
            self.up_menu.addAction(action)
        self.up_menu.aboutToShow.connect(self._label_detected_up)
        help_menu = bar.addMenu("&Help")
        help_menu.addAction(self.act_help)
        help_menu.addAction(self.act_about)

    def _build_toolbar(self) -> None:
        tools = self.addToolBar("Main")
        tools.setObjectName("main-toolbar")
        for action in (self.act_open, self.act_save_mesh, self.act_save_session, None,
                       self.act_undo, self.act_redo, self.act_reset_all, None,
                       self.act_build, self.act_lines, self.act_distortion, self.act_ghost,
                       self.act_reset_camera):  # fmt: skip
            if action is None:
                tools.addSeparator()
            else:
                tools.addAction(action)
        for action in self.act_views.values():
            tools.addAction(action)
        tools.addSeparator()
        tools.addWidget(QLabel(" Handle radius "))
        self.handle_radius = QDoubleSpinBox()
        self.handle_radius.setDecimals(4)
        self.handle_radius.setRange(0.0, 1e9)
        self.handle_radius.setToolTip(
            "Radius of a surface handle in world units ([ and ] change it); the circle around the "
            "pointer shows it"
        )
        self.handle_radius.valueChanged.connect(self._handle_radius_changed)
        tools.addWidget(self.handle_radius)

    def _build_status_bar(self) -> None:
        status = self.statusBar()
        self.mesh_label = FieldLabel("no mesh", 10)
        self.graph_label = FieldLabel("", 10)
        self.solve_label = FieldLabel("", 12)
        self.fps_label = FieldLabel("", 6)
        for label, stretch in ((self.mesh_label, 3), (self.graph_label, 2),
                               (self.solve_label, 4), (self.fps_label, 0)):  # fmt: skip
            status.addPermanentWidget(label, stretch)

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

    # -- start-up -------------------------------------------------------------------------------

    @guarded
    def start(self, mesh: str | Path | None = None, session: str | Path | None = None) -> None:
        """What ``edgedeform gui`` does once the window shows: recovery offer, then the file."""
        if self.offer_recovery():
            return
        if session is not None:
            self.load_session(session)
        elif mesh is not None:
            self.open_mesh(mesh)

    def offer_recovery(self) -> bool:
        """Offer to restore an unsaved session left by a run that did not end normally."""
        try:
            found = read_recovery(self.recovery_file)
        except EdgeDeformError as exc:
            clear_recovery(self.recovery_file)
            self.statusBar().showMessage(f"discarded a broken recovery file ({exc})", 8000)
            return False
        if found is None:
            return False
        session, written = found
        nodes = len(session.fixed) + len(session.moved)
        soft = len(session.soft_fixed) + len(session.soft_moved)
        what = _count(nodes, "constrained node")
        if soft:
            what += " and " + _count(soft, "surface-handle vertex", "surface-handle vertices")
        answer = QMessageBox.question(
            self, TITLE,
            f"The last session ({Path(session.mesh).name}, {what}, saved "
            f"{written or 'earlier'}) was not saved. Restore it?",
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.Yes,
        )  # fmt: skip
        if answer != QMessageBox.StandardButton.Yes:
            clear_recovery(self.recovery_file)
            return False
        self._start_session(session, path=None, saved=False, label="restoring the last session")
        return True

    # -- files ----------------------------------------------------------------------------------

    def _start_folder(self) -> str:
        path = self.model.mesh_path
        return str(path.parent) if path is not None else str(Path.cwd())

    @guarded
    def open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open mesh", self._start_folder(), MESH_FILTER)
        if path:
            self.open_mesh(path)

    @guarded
    def open_mesh(self, path: str | Path, build: bool = True) -> bool:
        """Open a mesh file (a ``.json`` is loaded as a session) and build its graph."""
        path = Path(path)
        if path.suffix.lower() == ".json":
            return self.load_session(path)
        if not self._confirm_discard("open another mesh"):
            return False
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        try:
            mesh = read_mesh(path)  # MeshReadError before anything changes
            self._stop_task()
            self.model.open_mesh(mesh, path)
        finally:
            QApplication.restoreOverrideCursor()
        add_recent(path)
        self.statusBar().showMessage(f"opened {path}", 5000)
        if build:
            self.build_graph()
        return True

    def _fill_recent_menu(self) -> None:
        self.recent_menu.clear()
        recent = load_recent()
        for path in recent:
            action = self.recent_menu.addAction(str(path))
            action.triggered.connect(lambda _checked=False, p=path: self.open_mesh(p))
        if not recent:
            self.recent_menu.addAction("(none)").setEnabled(False)

    def _ask_save_path(self, title: str, suggestion: Path, filters: str) -> Path | None:
        """A save dialog: the folder saved to last (else the input's), the filter that matches the
        suggestion, and our own overwrite rules: the input is refused before any "Replace?"."""
        folder = self._save_folder or suggestion.parent
        selected = next((f for f in filters.split(";;") if f"*{suggestion.suffix}" in f), "")
        path, _ = QFileDialog.getSaveFileName(
            self, title, str(folder / suggestion.name), filters, selected,
            QFileDialog.Option.DontConfirmOverwrite,
        )  # fmt: skip
        if not path:
            return None
        path = Path(path)
        if self.model.mesh_path is not None and path.resolve() == self.model.mesh_path.resolve():
            raise OutputError(f"refusing to overwrite the input {path}; choose another name.")
        if path.exists():
            answer = QMessageBox.question(
                self, TITLE, f"{path.name} exists. Replace it?",
                QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                QMessageBox.StandardButton.No,
            )  # fmt: skip
            if answer != QMessageBox.StandardButton.Yes:
                return None
        self._save_folder = path.parent
        return path

    @guarded
    def save_mesh_dialog(self) -> None:
        self.model.require_graph()
        source = self.model.mesh_path
        extension = source.suffix.lower()
        extension = extension if extension in MESH_OUTPUT_EXTENSIONS else ".ply"
        if self.act_save_displacement.isChecked() and extension not in POINT_DATA_EXTENSIONS:
            extension = ".vtp"  # the formats that hold the displacement arrays
        path = self._ask_save_path(
            "Save deformed mesh", source.with_name(f"{source.stem}_deformed{extension}"),
            OUTPUT_FILTER,
        )  # fmt: skip
        if path:
            self.save_mesh(path)

    @guarded
    def save_mesh(self, path: str | Path, displacement: bool | None = None) -> Path:
        """Write the deformed mesh atomically (refuses to overwrite the input); with
        ``displacement`` (default: File > Save displacement with the mesh) also the point data
        of ``edgedeform deform --displacement`` (VTP or VTK only)."""
        self.model.require_graph()
        path = Path(path)
        if displacement is None:
            displacement = self.act_save_displacement.isChecked()
        if not path.suffix:
            path = path.with_suffix(".vtp" if displacement else ".ply")
        if displacement:
            check_point_data_output(path, "saving the displacement")
        mesh = self.model.deformed_mesh()
        if displacement:
            mesh = with_displacement(mesh, self.model.mesh.points)
        written = write_mesh(mesh, path, protected=[self.model.mesh_path])
        self.editor.show_exact()
        self.statusBar().showMessage(f"saved {written}", 5000)
        return written

    @guarded
    def save_session_dialog(self) -> bool:
        if self.model.mesh_path is None:
            raise EdgeDeformError("there is nothing to save; open a mesh first.")
        default = self.model.session_path or self.model.mesh_path.with_suffix(".json")
        path = self._ask_save_path("Save session", default, SESSION_FILTER)
        if not path:
            return False
        return self.save_session(path) is not None

    @guarded
    def save_session(self, path: str | Path) -> Path:
        """Write the session (mesh, settings, constraints) atomically."""
        self.model.require_idle()
        path = Path(path)
        if not path.suffix:
            path = path.with_suffix(".json")
        if self.model.mesh_path is not None and path.resolve() == self.model.mesh_path.resolve():
            raise OutputError(f"refusing to overwrite the input {path}; choose another name.")
        written = self.model.save_session(path)
        add_recent(written)
        self.statusBar().showMessage(f"saved session {written}", 5000)
        return written

    @guarded
    def load_session_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Load session", self._start_folder(), SESSION_FILTER
        )
        if path:
            self.load_session(path)

    @guarded
    def load_session(self, path: str | Path) -> bool:
        """Load a session: its mesh, graph settings and constraints (built in the worker)."""
        session = load_session(path)  # SessionError before anything changes
        if not self._confirm_discard("load a session"):
            return False
        self._start_session(session, path=Path(path), saved=True, label="loading the session")
        add_recent(path)
        return True

    def _start_session(self, session, path: Path | None, saved: bool, label: str) -> None:
        def done(result) -> None:
            deformer, proxy = result
            self.model.adopt_session(session, deformer, path=path, saved=saved, proxy=proxy)
            self.panel.show_options(self.model.graph_options, self.model.solver_options)
            self.scene.reset_camera()
            self.editor.render()
            self.statusBar().showMessage(f"{label}: done", 5000)

        self._stop_task()
        self._start_task(
            lambda progress: _with_proxy(
                build_deformer(session, _collapse_share(progress)), progress
            ),
            label,
            done,
        )

    @guarded
    def screenshot_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, "Export screenshot", self._start_folder(), PNG_FILTER
        )
        if path:
            self.export_screenshot(path)

    @guarded
    def export_screenshot(self, path: str | Path) -> Path:
        """Write the 3-D view as a PNG (atomically)."""
        path = Path(path)
        if path.suffix.lower() != ".png":
            path = path.with_suffix(".png")
        self.editor.render()
        written = write_atomically(path, lambda temp: self.plotter.screenshot(str(temp)))
        self.statusBar().showMessage(f"saved {written}", 5000)
        return written

    # -- graph building -------------------------------------------------------------------------

    @guarded
    def build_graph(self, options: tuple[GraphOptions, SolverOptions] | None = None) -> None:
        """Build key points and graph in the worker thread (the model changes only on success).

        ``options`` defaults to what the panel shows.
        """
        if self.model.mesh is None:
            raise EdgeDeformError("there is no mesh; open one first.")
        self.model.require_idle()
        if self.task is not None:
            raise EdgeDeformError("a build is already running; wait for it or cancel it.")
        graph, solver = self.panel.options() if options is None else options
        if (
            self.model.constraints
            and self.model.deformer is not None
            and self.model.options_differ(graph, solver)
        ):
            answer = QMessageBox.question(
                self, TITLE,
                "Constraints on vertices that are not key points of the new graph become "
                "vertex handles (held softly), and the undo history starts over. Build it?",
                QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                QMessageBox.StandardButton.No,
            )  # fmt: skip
            if answer != QMessageBox.StandardButton.Yes:
                return

        if not self._accept_drag_speed(graph.nodes):
            return

        def task(progress):
            return _with_proxy(self.model.new_deformer(graph, solver, _collapse_share(progress)),
                               progress)  # fmt: skip

        def done(result) -> None:
            deformer, proxy = result
            first = self.model.deformer is None
            kept, dropped = self.model.adopt_deformer(deformer, proxy=proxy)
            note = f"; {dropped} constraints did not fit the new graph" if dropped else ""
            self.statusBar().showMessage(f"graph built: {deformer.n_nodes} nodes{note}", 8000)
            if first:
                self.scene.reset_camera()
                self.editor.render()

        self._start_task(task, "building the graph", done)

    def _accept_drag_speed(self, nodes: int) -> bool:
        """Warn before a graph whose drag frames would be slow (``drag_estimate_ms``); True to
        build."""
        estimate = drag_estimate_ms(nodes)
        if estimate <= SLOW_DRAG_MS:
            return True
        answer = QMessageBox.question(
            self, TITLE,
            f"A graph of {nodes:,} nodes would drag at about {1e3 / estimate:.0f} frames per "
            f"second ({estimate:.0f} ms a frame); fewer nodes drag faster. Build it?",
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No,
        )  # fmt: skip
        return answer == QMessageBox.StandardButton.Yes

    def _start_task(self, task, label: str, on_success: Callable[[Any], None]) -> None:
        thread = TaskThread(task, label, self)
        thread.progress.connect(self._task_progress)
        thread.succeeded.connect(self._task_succeeded)
        thread.failed.connect(self._task_failed)
        thread.cancelled.connect(self._task_cancelled)
        thread.finished.connect(self._task_finished)
        self.task = thread
        self._task_success = on_success
        self.editor.enabled = False
        self.panel.set_building(True)
        self.solve_label.setText("")  # the last graph's numbers are not this one's
        self.fps_label.setText("")
        self.statusBar().showMessage(f"{label}…")
        self._update_ui()
        thread.start()

    def _stop_task(self) -> None:
        """Cancel a running task and wait for it and for abandoned ones (late signals are
        ignored)."""
        if self.task is not None:
            task, self.task = self.task, None
            task.cancel()
            task.wait()
            self._task_done_ui()
        for task in list(self._abandoned):
            task.wait()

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
            self.statusBar().showMessage("cancelled; nothing changed", 5000)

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

    def _task_done_ui(self) -> None:
        self._task_success = None
        self.editor.enabled = True
        self.panel.set_building(False)
        self._update_ui()

    @guarded
    def cancel(self) -> None:
        """Esc: cancel a drag in progress, else the running build."""
        if self.editor.dragging:
            self.style.cancel()
            self.editor.cancel_drag()
        elif self.task is not None:
            # Abandon the task at once, whatever it is doing (the core checks Cancel only between
            # steps): its thread stops at its next check or finishes unseen, and every signal it
            # still sends, a finished graph included, is ignored.
            task, self.task = self.task, None
            task.cancel()
            self._abandoned.append(task)
            self._task_done_ui()
            self.statusBar().showMessage("cancelled; nothing changed", 5000)

    # -- edits ----------------------------------------------------------------------------------

    @guarded
    def undo(self) -> None:
        if self.editor.dragging:  # a key pressed mid-drag: the drag comes first
            return
        self.model.undo()

    @guarded
    def redo(self) -> None:
        if self.editor.dragging:  # a key pressed mid-drag: the drag comes first
            return
        self.model.redo()

    @guarded
    def reset_all(self) -> None:
        if self.editor.dragging:  # a key pressed mid-drag: the drag comes first
            return
        self.model.reset_all()

    @guarded
    def release_last(self) -> None:
        self.model.require_graph()
        self.model.require_idle()
        node = self.editor.last_node
        if node is None:
            raise EdgeDeformError("no node was picked yet; right-click a node to release it.")
        self.model.release(self.model.node_vertex_id(node))

    def default_region_radius(self) -> float:
        """5 % of the mesh's bounding-box diagonal (``EditModel.default_region_radius``)."""
        return self.model.default_region_radius()

    @guarded
    def fix_region_dialog(self) -> None:
        self.model.require_graph()
        self.model.require_idle()
        if self.editor.last_vertex is None:
            raise EdgeDeformError("no surface point was picked yet; click the surface first.")
        diagonal = float(self.model.deformer.tri.bbox_diagonal)
        radius, ok = QInputDialog.getDouble(
            self, f"{TITLE}: fix region", "Radius (world units):", self.default_region_radius(),
            0.0, diagonal, 4,
        )  # fmt: skip
        if ok:
            self.fix_region(radius)

    @guarded
    def fix_region(self, radius: float | None = None) -> int:
        """Hold every free vertex within ``radius`` (default 5 % of the bbox diagonal) of the
        last picked surface vertex where it is now, as one undo step; the number newly held."""
        self.model.require_graph()
        self.model.require_idle()
        vertex = self.editor.last_vertex
        if vertex is None:
            raise EdgeDeformError("no surface point was picked yet; click the surface first.")
        radius = self.default_region_radius() if radius is None else float(radius)
        change = self.model.hold_region(vertex, radius)
        count = 0 if change is None else len(change.items)
        self.statusBar().showMessage(f"held {_count(count, 'vertex', 'vertices')} within "
                                     f"{radius:.4g}", 8000)  # fmt: skip
        return count

    @guarded
    def load_landmarks_dialog(self) -> None:
        self.landmarks.load_dialog()

    @guarded
    def load_landmarks(self, source: str | Path, target: str | Path) -> int:
        """Load landmarks (where they are, where they go); the number loaded."""
        return self.landmarks.load(source, target)

    @guarded
    def load_selection_dialog(self) -> None:
        self.model.require_graph()
        path, _ = QFileDialog.getOpenFileName(
            self, "Load selection", self._start_folder(), SELECTION_FILTER
        )
        if path:
            self.load_selection(path)

    @guarded
    def load_selection(self, path: str | Path) -> int:
        """Fix the selection's 0 vertices and hold its 2 vertices (handles) at rest, one undo
        step; the number of vertices newly constrained."""
        self.model.require_graph()
        self.model.require_idle()
        selection = read_selection(path, self.model.mesh.n_points)
        ids = selection["fixed"].tolist() + selection["handle"].tolist()
        change = self.model.fix_many(ids, "load selection")
        count = 0 if change is None else len(change.items)
        self.statusBar().showMessage(
            f"{Path(path).name}: {len(selection['fixed'])} fixed, "
            f"{len(selection['handle'])} handles at rest", 8000,
        )  # fmt: skip
        return count

    # -- view -----------------------------------------------------------------------------------

    def set_lines_visible(self, visible: bool) -> None:
        self.scene.set_lines_visible(visible)
        self.editor.render()

    def set_see_through(self, on: bool) -> None:
        self.scene.set_see_through(on)
        self.editor.render()

    def set_distortion_visible(self, on: bool) -> None:
        """Colour the surface by the per-vertex ARAP energy of what is drawn (``D``)."""
        if on:
            self.scene.set_distortion(self.model.distortion(self.scene.surface.points)
                                      if self.scene.surface is not None else None)  # fmt: skip
            self.scene.distortion_on = True
        else:
            self.scene.set_distortion(None)
        self.editor.render()

    def set_ghost_visible(self, on: bool) -> None:
        """Show the rest shape as a translucent ghost (``R``)."""
        self.scene.set_ghost(on)
        self.editor.render()

    def set_help_visible(self, visible: bool) -> None:
        self.scene.set_help_visible(visible)
        self.editor.render()

    def reset_camera(self) -> None:
        self.scene.reset_camera()
        self.editor.render()

    def set_view(self, view: str) -> None:
        """Look from the front, side, top or iso direction (``app.render.VIEWS``)."""
        self.scene.reset_camera(view=view)
        self.editor.render()

    def set_up_axis(self, choice: str) -> None:
        """Which axis is up ("auto": detected per mesh, or one of ``app.render.UP_AXES``); the
        view turns to the iso view of that up axis."""
        self.scene.set_up_choice(choice)
        if not self.act_up[choice].isChecked():
            self.act_up[choice].setChecked(True)
        self.scene.reset_camera()
        self.editor.render()
        self.statusBar().showMessage(f"up axis {self.scene.up.upper()}"
                                     + (" (detected)" if choice == "auto" else ""), 5000)

    def _label_detected_up(self) -> None:
        detected = self.scene.detected_up.upper() if self.scene.surface is not None else "–"
        self.act_up["auto"].setText(f"&Auto (detected: {detected})")

    def scale_handle_radius(self, factor: float) -> None:
        if self.model.deformer is not None:
            self.handle_radius.setValue(self.model.current_handle_radius() * float(factor))

    def _handle_radius_changed(self, value: float) -> None:
        if self.model.deformer is not None and value > 0.0:
            self.model.handle_radius = float(value)

    def _show_hint(self, text: str) -> None:
        if text:
            self.statusBar().showMessage(text)
        else:
            self.statusBar().clearMessage()

    def show_help(self) -> None:
        QMessageBox.information(self, f"{TITLE}: interaction", help_html())

    def show_about(self) -> None:
        QMessageBox.about(
            self, f"About {TITLE}",
            "Deform triangle meshes with edge-collapse key points, embedded deformation and "
            "Gauss–Newton.",
        )  # fmt: skip

    def show_error(self, message: str) -> None:
        """One sentence in a dialog (and the status bar)."""
        self.statusBar().showMessage(message, 10000)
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
        busy = self.task is not None
        if has_mesh:
            self.mesh_label.setText(f"{m.mesh_path.name}: {m.mesh.n_points:,} points, "
                                    f"{m.mesh.n_cells:,} faces")  # fmt: skip
        else:
            self.mesh_label.setText("no mesh")
        fixed, moved = m.counts()
        if has_graph:
            d = m.deformer
            self.graph_label.setText(f"{d.n_nodes} nodes, {len(d.graph_edges)} edges")
            self.graph_label.setToolTip(f"{fixed} fixed, {moved} moved")
            self.panel.graph_info.setText(
                f"{d.n_nodes} key points, {len(d.graph_edges)} edges, "
                f"K={d.graph_options.k}, {d.graph_options.weights}"
            )
        else:
            self.graph_label.setText("no graph")
            self.panel.graph_info.setText("no graph")
        soft = m.soft_count()
        handles = _count(soft, "surface-handle vertex", "surface-handle vertices")
        self.panel.constraint_info.setText(
            f"{fixed} fixed, {moved} moved" + (f" ({handles})" if soft else "")
        )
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
            self.statusBar().showMessage(m.autosave_error, 8000)

    # -- leaving --------------------------------------------------------------------------------

    def _confirm_discard(self, action: str) -> bool:
        """True when there are no unsaved edits or the user saved or discarded them."""
        if not self.model.dirty:
            return True
        answer = QMessageBox.question(
            self, TITLE,
            f"The constraints have unsaved changes. Save the session before you {action}?",
            QMessageBox.StandardButton.Save | QMessageBox.StandardButton.Discard
            | QMessageBox.StandardButton.Cancel,
            QMessageBox.StandardButton.Save,
        )  # fmt: skip
        if answer == QMessageBox.StandardButton.Save:
            return bool(self.save_session_dialog())
        return answer == QMessageBox.StandardButton.Discard

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802 - Qt override
        if self._closing:
            event.accept()
            return
        if self.editor.dragging:
            self.style.cancel()
            self.editor.cancel_drag()
        if not self._confirm_discard("quit"):
            event.ignore()
            return
        self._closing = True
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
