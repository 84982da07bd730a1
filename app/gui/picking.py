"""Camera, coordinates and picking of the 3-D view: views about the up axis, display ↔ world,
the pointer's ray on a drag plane, the node or surface vertex under the pointer (a part of
:class:`~app.gui.scene.Scene`, a mix-in over its plotter, renderer and pickers).

"Display" means VTK's render-window pixels, origin at the bottom left, in the widget's pixels
while a drag renders at a reduced resolution.
"""

from __future__ import annotations

import numpy as np
from edgedeform.app.render import UP_AXES, VIEW_ANGLE_DEG, camera_for_bounds


class ViewGeometry:
    """Camera and picking (mix-in of ``Scene``)."""

    @property
    def up(self) -> str:
        """The up axis the views use: the user's choice, or the one detected for this mesh."""
        return self.detected_up if self.up_choice == "auto" else self.up_choice

    def set_up_choice(self, choice: str) -> None:
        """"auto" or one of ``app.render.UP_AXES`` (the camera is not moved here)."""
        if choice != "auto" and choice not in UP_AXES:
            raise ValueError(f"unknown up axis {choice!r}")
        self.up_choice = choice

    def reset_camera(self, bounds=None, view: str = "iso") -> None:
        """Frame ``bounds`` (default: the surface) from a view of ``app.render`` (iso, front,
        side, top), turned to the up axis (``up``)."""
        if bounds is None:
            if self.surface is None:
                return
            bounds = self.surface.bounds
        width, height = self.plotter.window_size
        self.plotter.camera_position = camera_for_bounds(
            bounds, view, aspect=width / max(height, 1), up=self.up
        )
        self.plotter.camera.view_angle = VIEW_ANGLE_DEG
        self.renderer.ResetCameraClippingRange()

    def _display_ratio(self) -> np.ndarray:
        """(2,) render-window pixels per widget pixel: 1 at full resolution; W'/W, H'/H (not
        1/scale: a rounded-up odd size) while ``set_render_scale`` has shrunk the window."""
        if self.render_scale == 1 or self._full_size is None:
            return np.ones(2)
        return np.asarray(self.plotter.ren_win.GetSize(), dtype=float) / np.asarray(
            self._full_size, dtype=float
        )

    def world_to_display(self, point: np.ndarray) -> np.ndarray:
        """(3,) display x, y (pixels) and depth of a world point."""
        self.renderer.SetWorldPoint(*(float(c) for c in point), 1.0)
        self.renderer.WorldToDisplay()
        display = np.array(self.renderer.GetDisplayPoint(), dtype=float)
        display[:2] /= self._display_ratio()
        return display

    def display_to_world(self, x: float, y: float, depth: float) -> np.ndarray:
        """(3,) world point at display (x, y) and depth."""
        ratio = self._display_ratio()
        self.renderer.SetDisplayPoint(float(x) * ratio[0], float(y) * ratio[1], float(depth))
        self.renderer.DisplayToWorld()
        world = np.array(self.renderer.GetWorldPoint(), dtype=float)
        return world[:3] / world[3]

    def view_direction(self) -> np.ndarray:
        """(3,) unit direction the camera looks along."""
        camera = self.renderer.GetActiveCamera()
        direction = np.array(camera.GetDirectionOfProjection(), dtype=float)
        return direction / np.linalg.norm(direction)

    def pointer_on_plane(
        self, x: float, y: float, point: np.ndarray, normal: np.ndarray
    ) -> np.ndarray | None:
        """(3,) where the pointer's ray at display (x, y) meets the plane (point, normal).

        None when the ray runs parallel to the plane. The ray goes through the near and far
        clipping planes' points under the pointer, so the result does not depend on the
        clipping range (which follows the deforming mesh).
        """
        near = self.display_to_world(x, y, 0.0)
        ray = self.display_to_world(x, y, 1.0) - near
        denominator = float(ray @ normal)
        if abs(denominator) < 1e-12 * max(np.linalg.norm(ray), 1e-300):
            return None
        return near + (float((point - near) @ normal) / denominator) * ray

    def node_at(self, x: int, y: int) -> int | None:
        """Index of the node sphere visible at display (x, y), None for anything else.

        VTK's prop picker finds the front-most of the surface and the spheres under the pixel
        (so a node behind the surface is not picked); the sphere whose centre is nearest to the
        picked point is the node.
        """
        if self.node_actor is None or not self.node_actor.GetVisibility():
            return None
        if not self._picker.Pick(float(x), float(y), 0.0, self.renderer):
            return None
        if self._picker.GetViewProp() is not self.node_actor:
            return None
        picked = np.array(self._picker.GetPickPosition())
        squared = np.einsum("ij,ij->i", self.nodes.points - picked, self.nodes.points - picked)
        node = int(np.argmin(squared))
        return node if squared[node] <= (2.0 * self.radii[node]) ** 2 else None

    def surface_vertex_at(self, x: int, y: int) -> tuple[int, np.ndarray] | None:
        """(user vertex id, picked world point) of the surface under display (x, y), or None.

        A cell picker finds the triangle under the pixel; of its corners the one nearest to
        the picked position is the vertex.
        """
        if self.surface_actor is None or self.surface is None:
            return None
        if not self._cell_picker.Pick(float(x), float(y), 0.0, self.renderer):
            return None
        cell = self._cell_picker.GetCellId()
        if cell < 0:
            return None
        picked = np.array(self._cell_picker.GetPickPosition(), dtype=float)
        ids = vtk_id_list(self.surface.GetCell(cell).GetPointIds())
        corners = np.asarray(self.surface.points[ids], dtype=float)
        nearest = ids[int(np.argmin(np.linalg.norm(corners - picked, axis=1)))]
        return int(nearest), picked


def vtk_id_list(ids) -> np.ndarray:
    """A ``vtkIdList`` as an int64 array."""
    return np.array([ids.GetId(i) for i in range(ids.GetNumberOfIds())], dtype=np.int64)
