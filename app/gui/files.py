"""The window's file commands: start-up and recovery, Open, Save, sessions, screenshots.

:class:`FileCommands` is a part of :class:`~app.gui.window.MainWindow` (a mix-in: it uses the
window's ``model``, ``editor``, ``panel``, ``scene``, ``plotter`` and its task runner,
``app.gui.builds``); each command checks the user's input before the document changes.
"""

from __future__ import annotations

from pathlib import Path

from edgedeform.app.gui.builds import collapse_share, unless_cancelled
from edgedeform.app.gui.guard import TITLE, count, guarded, idle
from edgedeform.app.gui.state import add_recent, clear_recovery, load_recent, read_recovery
from edgedeform.app.gui.workers import run_responsive
from edgedeform.core.errors import EdgeDeformError, OutputError
from edgedeform.core.intake import MESH_EXTENSIONS, prepare_mesh, read_mesh
from edgedeform.core.output import (
    MESH_OUTPUT_EXTENSIONS,
    POINT_DATA_EXTENSIONS,
    check_point_data_output,
    with_displacement,
    write_atomically,
    write_mesh,
)
from edgedeform.core.session import build_deformer, load_session
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QApplication, QFileDialog, QMessageBox

MESH_FILTER = "Meshes (" + " ".join(f"*{e}" for e in MESH_EXTENSIONS) + ");;All files (*)"
OUTPUT_FILTER = ";;".join(f"{e[1:].upper()} (*{e})" for e in MESH_OUTPUT_EXTENSIONS)
SESSION_FILTER = "Sessions (*.json);;All files (*)"
PNG_FILTER = "PNG images (*.png)"


class FileCommands:
    """Files in and out of the window (mix-in of ``MainWindow``)."""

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
            self.say(f"discarded a broken recovery file ({exc})", 8000)
            return False
        if found is None:
            return False
        session, written = found
        nodes = len(session.fixed) + len(session.moved)
        soft = len(session.soft_fixed) + len(session.soft_moved)
        what = count(nodes, "constrained node")
        if soft:
            what += " and " + count(soft, "surface-handle vertex", "surface-handle vertices")
        when = f", autosaved {written}" if written else ""
        answer = QMessageBox.question(
            self, TITLE,
            f"{TITLE} did not close normally last time and left unsaved work on "
            f"{Path(session.mesh).name} ({what}{when}). Restore it?",
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.Yes,
        )  # fmt: skip
        if self.terminated_by is not None:
            return True  # a signal ended the question: the work stays for the next start
        if answer != QMessageBox.StandardButton.Yes:
            clear_recovery(self.recovery_file)
            return False
        self._start_session(session, path=None, saved=False, label="restoring the last session")
        return True

    # -- files ----------------------------------------------------------------------------------

    def _start_folder(self) -> str:
        path = self.model.mesh_path
        return str(path.parent) if path is not None else str(Path.cwd())

    @idle
    @guarded
    def open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open mesh", self._start_folder(), MESH_FILTER)
        if path:
            self.open_mesh(path)

    @idle
    @guarded
    def open_mesh(self, path: str | Path, build: bool = True) -> bool:
        """Open a mesh file (a ``.json`` is loaded as a session) and build its graph."""
        path = Path(path)
        if path.suffix.lower() == ".json":
            return self.load_session(path)
        # Read and check the file first: a bad file is refused before anything is asked (the
        # unsaved-changes question) or changes. In a thread: a big scan takes seconds (776k
        # vertices: 3 s to read, 4 s to check under load), and the window must not freeze.
        loaded = self._load_mesh(path)
        if loaded is None:
            return False
        mesh, tri = loaded
        if not self._confirm_discard("open another mesh"):
            return False
        self._stop_task()
        self.model.open_mesh(mesh, path, tri=tri)
        add_recent(path)
        self.say(f"opened {path.name}")
        if build:
            self.build_graph()
        return True

    def _load_mesh(self, path: Path):
        """(mesh, its ``prepare_mesh``) read in the background (``workers.run_responsive``)
        with a busy bar and Cancel; None when cancelled (Esc, Cancel, closing the window)."""
        self.loading = path
        self._load_cancelled = False
        self.editor.enabled = False
        self.panel.set_building(True)
        self.panel.progress.setRange(0, 0)  # busy: a file's read has no fraction to show
        self.say(f"loading {path.name}…")
        self._update_ui()
        QApplication.setOverrideCursor(Qt.CursorShape.BusyCursor)
        # The reader is VTK, and VTK must not run on two threads at once: a render beside a
        # worker's VTK call deadlocked (paintGL's make-current callback waiting for the GIL the
        # worker held). The view keeps its last picture meanwhile; the rest of the window runs.
        self.plotter.setUpdatesEnabled(False)
        try:
            return run_responsive(
                lambda: self._read_checked(path),
                lambda: self._load_cancelled or self._closing or self.terminated_by is not None,
            )  # fmt: skip
        except InterruptedError:
            if not self._closing:
                self.say("cancelled; nothing changed", 5000)
            return None
        finally:
            self.plotter.setUpdatesEnabled(True)
            QApplication.restoreOverrideCursor()
            self.loading = None
            self.panel.progress.setRange(0, 100)
            if not self._closing:
                self.panel.set_building(self.task is not None)
                self.editor.enabled = self.task is None
                self._update_ui()

    @staticmethod
    def _read_checked(path: Path):
        mesh = read_mesh(path)
        return mesh, prepare_mesh(mesh, str(path))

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

    @idle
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

    @idle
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
        self.say(f"saved {written.name}")
        return written

    @idle
    @guarded
    def save_session_dialog(self) -> bool:
        if self.model.mesh_path is None:
            raise EdgeDeformError("there is nothing to save; open a mesh first.")
        default = self.model.session_path or self.model.mesh_path.with_suffix(".json")
        path = self._ask_save_path("Save session", default, SESSION_FILTER)
        if not path:
            return False
        return self.save_session(path) is not None

    @idle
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
        self.say(f"saved session {written.name}")
        return written

    @idle
    @guarded
    def load_session_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Load session", self._start_folder(), SESSION_FILTER
        )
        if path:
            self.load_session(path)

    @idle
    @guarded
    def load_session(self, path: str | Path) -> bool:
        """Load a session: its mesh, graph settings and constraints (built in the worker)."""
        session = load_session(path)  # SessionError before anything is asked or changes
        if not self._confirm_discard("load a session"):
            return False
        self._start_session(session, path=Path(path), saved=True, label="loading the session")
        add_recent(path)
        return True

    def _start_session(self, session, path: Path | None, saved: bool, label: str) -> None:
        def done(deformer) -> None:
            self.model.adopt_session(session, deformer, path=path, saved=saved)
            self.panel.show_options(self.model.graph_options, self.model.solver_options)
            self.scene.reset_camera()
            self.editor.render()
            self.say(f"{label}: done")

        self._stop_task()
        self._start_task(
            lambda progress: unless_cancelled(
                build_deformer(session, collapse_share(progress)), progress
            ),
            label,
            done,
        )

    @idle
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
        self.say(f"saved {written.name}")
        return written

    def _confirm_discard(self, action: str) -> bool:
        """True when there are no unsaved edits or the user saved or discarded them."""
        if not self.model.dirty:
            return True
        if self.terminated_by is not None:
            return False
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

