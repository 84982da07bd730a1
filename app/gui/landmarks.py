"""File ▸ Load landmarks: landmarks from Slicer markups, .fcsv or CSV in the editor.

Two files (where the landmarks are, where they go) are paired by label in the mesh's frame
(``core.landmarks``) and bound to the surface (``Deformer.move_points``). The view shows each
landmark as a labelled marker where it is now (reddish purple), its target (orange) and a line
between them; the side panel lists each landmark's residual (its distance to the target) and
the RMS, updated on every exact frame. A landmark marker can be dragged like a node: its target
follows the pointer in the plane facing the camera, and the mesh follows on release.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv
from edgedeform.app.annotate import LANDMARK_COLOR, LANDMARK_TARGET_COLOR
from edgedeform.core.landmarks import mesh_space, pair_landmarks, read_landmarks
from PySide6.QtWidgets import QFileDialog, QGroupBox, QLabel, QVBoxLayout

LANDMARK_FILTER = ("Landmarks (*.mrk.json *.json *.fcsv *.csv *.tsv *.txt *.ply *.vtp *.vtk *.stl "
                   "*.obj *.off);;All files (*)")  # fmt: skip
MARKER_SCALE = 0.012  # of the diagonal, as the annotated renders
PICK_PIXELS = 12  # a press this close to a landmark marker grabs it


class LandmarkLayer:
    """The landmarks of a window's model: loading, drawing, residuals, dragging.

    ``window`` is the ``MainWindow``; the layer adds a "Landmarks" box to its side panel and
    draws into its scene's plotter.
    """

    def __init__(self, window) -> None:
        self.window = window
        self.model = window.model
        self.scene = window.scene
        self.box = QGroupBox("Landmarks")
        column = QVBoxLayout(self.box)
        self.info = QLabel("none loaded (File ▸ Load landmarks)")
        self.info.setWordWrap(True)
        column.addWidget(self.info)
        layout = window.panel.layout()
        layout.insertWidget(max(layout.count() - 1, 0), self.box)  # above the stretch
        # Shown once landmarks are loaded: the panel keeps its height (the window its size).
        self.box.setVisible(False)
        self.markers: pv.PolyData | None = None
        self.targets: pv.PolyData | None = None
        self.lines: pv.PolyData | None = None
        self.residuals = np.zeros(0)
        self._dragging: tuple | None = None  # (label, target at the grab, plane normal, grab)
        self._pending: np.ndarray | None = None  # the dragged target, set on release

    # -- loading --------------------------------------------------------------------------------

    def load_dialog(self) -> None:
        self.model.require_graph()
        folder = self.window._start_folder()
        source, _ = QFileDialog.getOpenFileName(self.window, "Load landmarks: where they are",
                                                folder, LANDMARK_FILTER)  # fmt: skip
        if not source:
            return
        target, _ = QFileDialog.getOpenFileName(self.window, "Load landmarks: where they go",
                                                str(Path(source).parent), LANDMARK_FILTER)
        if target:
            self.load(source, target)

    def load(self, source: str | Path, target: str | Path) -> int:
        """Read, pair and bind the landmarks; the number loaded (errors: one sentence)."""
        self.model.require_graph()
        self.model.require_idle()
        frame = mesh_space(self.model.mesh_path) if Path(self.model.mesh_path).is_file() else "LPS"
        pairs = pair_landmarks(read_landmarks(source), read_landmarks(target), frame)
        self.model.set_landmarks(list(pairs.labels), pairs.at, list(pairs.to), "load landmarks")
        self.refresh()  # the model's change drew the exact frame already; this adds the markers
        self.window.editor.render()
        left_out = f" ({len(pairs.unplaced)} not placed, left out)" if pairs.unplaced else ""
        self.window.say(f"{len(pairs.labels)} landmarks from {Path(source).name} → "
                        f"{Path(target).name}{left_out}", 8000)  # fmt: skip
        return len(pairs.labels)

    # -- drawing --------------------------------------------------------------------------------

    def _clear_actors(self) -> None:
        for name in ("landmark-markers", "landmark-targets", "landmark-lines",
                     "landmark-labels-points", "landmark-labels-labels"):
            self.scene.plotter.remove_actor(name, render=False)
        self.markers = self.targets = self.lines = None

    def refresh(self, points: np.ndarray | None = None) -> None:
        """Redraw markers, targets and lines and the residuals, on the deformed user points
        ``points`` (default: the model's exact solution)."""
        deformer = self.model.deformer
        handles = {} if deformer is None else deformer.points
        if not handles:
            self._clear_actors()
            self.residuals = np.zeros(0)
            self.info.setText("none loaded (File ▸ Load landmarks)")
            self.box.setVisible(False)
            return
        self.box.setVisible(True)
        if points is None:
            points = self.model.exact_frame().points
        reached = deformer.point_positions(np.asarray(points, dtype=np.float64))
        targets = np.array([h.target for h in handles.values()])
        self.residuals = np.linalg.norm(reached - targets, axis=1)
        radius = MARKER_SCALE * deformer.tri.bbox_diagonal
        sphere = pv.Sphere(radius=radius, theta_resolution=12, phi_resolution=8)
        plotter = self.scene.plotter
        self._clear_actors()
        self.markers = pv.PolyData(reached)
        plotter.add_mesh(self.markers.glyph(geom=sphere, scale=False, orient=False),
                         color=LANDMARK_COLOR, name="landmark-markers", pickable=False,
                         reset_camera=False, render=False)  # fmt: skip
        self.targets = pv.PolyData(targets)
        plotter.add_mesh(self.targets.glyph(geom=sphere.scale(0.7), scale=False, orient=False),
                         color=LANDMARK_TARGET_COLOR, name="landmark-targets", pickable=False,
                         reset_camera=False, render=False)  # fmt: skip
        n = len(reached)
        self.lines = pv.PolyData(np.vstack([reached, targets]))
        self.lines.lines = np.column_stack([np.full(n, 2), np.arange(n), np.arange(n) + n]).ravel()
        plotter.add_mesh(self.lines, color=LANDMARK_TARGET_COLOR, line_width=2.0,
                         name="landmark-lines", pickable=False, reset_camera=False,
                         render=False)  # fmt: skip
        plotter.add_point_labels(reached, list(handles), font_size=11, point_size=1,
                                 shape_opacity=0.6, name="landmark-labels", always_visible=True,
                                 render=False, reset_camera=False)  # fmt: skip
        rms = float(np.sqrt(np.mean(self.residuals**2)))
        rows = [f"{label}: {d:.4g}" for label, d in zip(handles, self.residuals, strict=True)]
        self.info.setText("residuals (mesh units)\n" + "\n".join(rows) + f"\nRMS {rms:.4g}")

    # -- dragging -------------------------------------------------------------------------------

    def landmark_at(self, x: int, y: int) -> str | None:
        """The label of the landmark marker within PICK_PIXELS of display point (x, y)."""
        deformer = self.model.deformer
        if deformer is None or not deformer.points or self.markers is None:
            return None
        best, label = PICK_PIXELS, None
        for name, point in zip(deformer.points, np.asarray(self.markers.points), strict=True):
            sx, sy = self.scene.world_to_display(point)[:2]
            distance = float(np.hypot(sx - x, sy - y))
            if distance <= best:
                best, label = distance, name
        return label

    def begin_drag(self, label: str, x: int, y: int) -> bool:
        """Grab a landmark's marker at display (x, y): its target will follow the pointer in the
        plane through the target that faces the camera. False when it cannot be grabbed."""
        handle = self.model.deformer.points.get(label)
        if handle is None or self.targets is None:
            return False
        normal = self.scene.view_direction()
        grab = self.scene.pointer_on_plane(x, y, handle.target, normal)
        if grab is None:
            return False
        self._dragging = (label, handle.target.copy(), normal, grab)
        self._pending = None
        return True

    def drag_target(self, x: int, y: int) -> np.ndarray | None:
        """World target of the dragged landmark for the pointer at display (x, y)."""
        _, anchor, normal, grab = self._dragging
        hit = self.scene.pointer_on_plane(x, y, anchor, normal)
        return None if hit is None else anchor + (hit - grab)

    def drag(self, x: int, y: int) -> None:
        """Move the dragged landmark's target marker and line (the mesh follows on release)."""
        if self._dragging is None:
            return
        target = self.drag_target(x, y)
        if target is None:
            return
        index = list(self.model.deformer.points).index(self._dragging[0])
        self._pending = target
        self.targets.points[index] = target
        self.lines.points[len(self.targets.points) + index] = target
        self.scene.plotter.remove_actor("landmark-targets", render=False)
        radius = 0.7 * MARKER_SCALE * self.model.deformer.tri.bbox_diagonal
        sphere = pv.Sphere(radius=radius, theta_resolution=12, phi_resolution=8)
        self.scene.plotter.add_mesh(self.targets.glyph(geom=sphere, scale=False, orient=False),
                                    color=LANDMARK_TARGET_COLOR, name="landmark-targets",
                                    pickable=False, reset_camera=False, render=False)
        self.window.editor.render()

    def end_drag(self, x: int | None = None, y: int | None = None) -> None:
        """Set the dragged landmark's new target (the pointer last at (x, y) when given) and
        solve: the model's change draws the exact frame, and the markers with it."""
        if self._dragging is None:
            return
        if x is not None and y is not None:
            self.drag(x, y)
        label, target = self._dragging[0], self._pending
        self._dragging = None
        if target is None:
            self.refresh()
            return
        handle = self.model.deformer.points[label]
        self.model.set_landmarks([label], handle.at[None], [target], "move landmark")
