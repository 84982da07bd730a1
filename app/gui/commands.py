"""The window's edit and view commands: undo, redo, releases, Fix region, selections, toggles,
cameras and the handle radius.

:class:`EditCommands` and :class:`ViewCommands` are parts of
:class:`~app.gui.window.MainWindow` (mix-ins): each command calls the edit model
(``app.gui.model``) or the scene (``app.gui.scene``) and lets the editor render.
"""

from __future__ import annotations

from pathlib import Path

from edgedeform.app.gui.guard import TITLE, count, guarded, idle
from edgedeform.core.errors import EdgeDeformError
from edgedeform.core.selection import read_selection
from PySide6.QtWidgets import QFileDialog, QInputDialog

SELECTION_FILTER = "Selections (*.sel);;All files (*)"


class EditCommands:
    """Edits of the constraints (mix-in of ``MainWindow``)."""

    @idle
    @guarded
    def undo(self) -> None:
        self.model.undo()

    @idle
    @guarded
    def redo(self) -> None:
        self.model.redo()

    @idle
    @guarded
    def reset_all(self) -> None:
        self.model.reset_all()

    @idle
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

    @idle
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

    @idle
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
        held = 0 if change is None else len(change.items)
        self.say(f"held {count(held, 'vertex', 'vertices')} within "
                                     f"{radius:.4g}", 8000)  # fmt: skip
        return held

    @idle
    @guarded
    def load_landmarks_dialog(self) -> None:
        self.landmarks.load_dialog()

    @idle
    @guarded
    def load_landmarks(self, source: str | Path, target: str | Path) -> int:
        """Load landmarks (where they are, where they go); the number loaded."""
        return self.landmarks.load(source, target)

    @idle
    @guarded
    def load_selection_dialog(self) -> None:
        self.model.require_graph()
        path, _ = QFileDialog.getOpenFileName(
            self, "Load selection", self._start_folder(), SELECTION_FILTER
        )
        if path:
            self.load_selection(path)

    @idle
    @guarded
    def load_selection(self, path: str | Path) -> int:
        """Fix the selection's 0 vertices and hold its 2 vertices (handles) at rest, one undo
        step; the number of vertices newly constrained."""
        self.model.require_graph()
        self.model.require_idle()
        selection = read_selection(path, self.model.mesh.n_points)
        ids = selection["fixed"].tolist() + selection["handle"].tolist()
        change = self.model.fix_many(ids, "load selection")
        held = 0 if change is None else len(change.items)
        self.say(
            f"{Path(path).name}: {len(selection['fixed'])} fixed, "
            f"{len(selection['handle'])} handles at rest", 8000,
        )  # fmt: skip
        return held

    # -- view -----------------------------------------------------------------------------------

class ViewCommands:
    """What the view shows and from where (mix-in of ``MainWindow``)."""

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
        self.panel.legend.set_ghost(on)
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
        self.say(f"up axis {self.scene.up.upper()}"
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

