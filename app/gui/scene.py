"""The 3-D scene in the window: surface, key-point spheres, graph lines, legend, overlays.

Every array the GUI changes per frame is written in place into the VTK data the actors already
draw (surface points and normals, node positions), so a drag frame costs one copy and a render.
The node spheres are a ``vtkGlyph3D`` of one small sphere over the node positions, coloured per
node (free / fixed / moved); the graph lines share the nodes' ``vtkPoints``.

Coordinates: "display" means VTK's render-window pixels, origin at the bottom left, as in
``vtkRenderWindowInteractor.GetEventPosition``.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from vtkmodules.vtkFiltersCore import vtkGlyph3D
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import vtkActor, vtkCellPicker, vtkPolyDataMapper, vtkPropPicker

from app.gui.gestures import overlay_text
from app.gui.model import Frame
from app.render import VIEW_ANGLE_DEG, camera_for_bounds

SURFACE_COLOR = (0.85, 0.70, 0.50)
BACKGROUND = (1.0, 1.0, 1.0)
BACKGROUND_TOP = (0.82, 0.86, 0.93)
# Colours from Okabe & Ito's colour-blind-safe palette: graph lines dark grey (not the fixed
# blue), free nodes white, fixed/held blue, moved vermillion, surface handles yellow.
LINE_COLOR = (0.33, 0.33, 0.33)
TEXT_COLOR = (0.15, 0.15, 0.15)
# free, fixed, moved — also the legend.
STATE_NAMES = ("free", "fixed", "moved")
STATE_COLORS = np.array([[240, 240, 240], [0, 114, 178], [213, 94, 0]], dtype=np.uint8)
# Soft handles (constrained vertices that are not key points): markers, in the legend only
# while there are some.
HANDLE_NAME = "surface handle"
HANDLE_COLOR = (0.94, 0.89, 0.26)
HANDLE_OF_NODE_RADIUS = 0.6
HOVER_COLOR = (0.34, 0.71, 0.91)  # sky blue: the handle radius around the pointer
LEGEND_BACKGROUND = (0.22, 0.22, 0.25)
SEE_THROUGH_OPACITY = 0.45
# Sphere radius: this fraction of the median graph-edge length, kept between the two fractions
# of the bounding-box diagonal below.
RADIUS_OF_EDGE = 0.22
RADIUS_MIN_OF_DIAGONAL = 0.004
RADIUS_MAX_OF_DIAGONAL = 0.02

HELP_TEXT = overlay_text()
EMPTY_TEXT = "No mesh open.\nFile > Open... (Ctrl+O), or File > Samples."


def node_radius(rest_positions: np.ndarray, edges: np.ndarray, diagonal: float) -> float:
    """World radius of the node spheres for a graph (see the constants above)."""
    if len(edges):
        lengths = np.linalg.norm(rest_positions[edges[:, 0]] - rest_positions[edges[:, 1]], axis=1)
        radius = RADIUS_OF_EDGE * float(np.median(lengths))
    else:
        radius = RADIUS_MIN_OF_DIAGONAL * diagonal
    return float(
        np.clip(radius, RADIUS_MIN_OF_DIAGONAL * diagonal, RADIUS_MAX_OF_DIAGONAL * diagonal)
    )


class Scene:
    """Actors of one plotter (a pyvistaqt ``QtInteractor`` or any pyvista plotter)."""

    def __init__(self, plotter: pv.BasePlotter) -> None:
        self.plotter = plotter
        self.renderer = plotter.renderer
        plotter.set_background(BACKGROUND, top=BACKGROUND_TOP)
        self.surface: pv.PolyData | None = None
        self.surface_actor = None
        self.nodes: pv.PolyData | None = None
        self.node_actor: vtkActor | None = None
        self.lines: pv.PolyData | None = None
        self.lines_actor = None
        self.legend = None
        self.radius = 0.0
        self.lines_visible = True
        self.see_through = False
        self.help_actor = plotter.add_text(
            HELP_TEXT, position="lower_left", font_size=9, color=TEXT_COLOR, name="help",
            render=False,
        )  # fmt: skip
        self.hint_actor = plotter.add_text(
            EMPTY_TEXT, position="upper_left", font_size=14, color=TEXT_COLOR, name="hint",
            render=False,
        )  # fmt: skip
        self._picker = vtkPropPicker()
        self._picker.PickFromListOn()
        self._cell_picker = vtkCellPicker()
        self._cell_picker.PickFromListOn()
        self._cell_picker.SetTolerance(0.0005)
        self.handles: pv.PolyData | None = None
        self.handle_actor = None
        self.handle_ids = np.zeros(0, dtype=np.int64)
        self._legend_handles = False
        self._hover_source = vtkSphereSource()
        self._hover_source.SetThetaResolution(24)
        self._hover_source.SetPhiResolution(12)
        hover_mapper = vtkPolyDataMapper()
        hover_mapper.SetInputConnection(self._hover_source.GetOutputPort())
        self.hover_actor = vtkActor()
        self.hover_actor.SetMapper(hover_mapper)
        self.hover_actor.GetProperty().SetRepresentationToWireframe()
        self.hover_actor.GetProperty().SetColor(*HOVER_COLOR)
        self.hover_actor.GetProperty().SetLighting(False)
        self.hover_actor.SetPickable(False)
        self.hover_actor.SetVisibility(False)
        plotter.add_actor(self.hover_actor, name="hover", reset_camera=False, render=False)
        self._hover_state: tuple | None = None

    def set_hover(self, point: np.ndarray | None, radius: float) -> bool:
        """Mark the handle radius around ``point`` (None hides it); True when that changed."""
        state = None if point is None else (tuple(np.round(point, 12)), float(radius))
        if state == self._hover_state:
            return False
        self._hover_state = state
        if point is None:
            self.hover_actor.SetVisibility(False)
            return True
        self._hover_source.SetCenter(*(float(c) for c in point))
        self._hover_source.SetRadius(float(radius))
        self.hover_actor.SetVisibility(True)
        return True

    # -- content --------------------------------------------------------------------------------

    def set_mesh(self, mesh: pv.PolyData, frame: Frame) -> None:
        """Show a new surface (the previous one and any graph are removed)."""
        self.clear()
        surface = mesh.copy(deep=True)
        surface.clear_data()
        # Copies: the scene writes into these arrays in place every frame, and VTK would
        # otherwise share the model's memory (the rest normals, the user's points).
        surface.points = np.array(frame.points, dtype=np.float64)
        surface.point_data["Normals"] = np.array(frame.normals, dtype=np.float64)
        surface.point_data.active_normals_name = "Normals"
        self.surface = surface
        self.surface_actor = self.plotter.add_mesh(
            surface, color=SURFACE_COLOR, smooth_shading=False, show_scalar_bar=False,
            ambient=0.15, diffuse=0.8, specular=0.2, specular_power=20.0, name="surface",
            reset_camera=False, render=False,
        )  # fmt: skip
        self.surface_actor.prop.interpolation = "gouraud"
        self._apply_see_through()
        self._picker.AddPickList(self.surface_actor)
        self._cell_picker.AddPickList(self.surface_actor)
        self.hint_actor.SetVisibility(False)

    def set_graph(self, rest_positions: np.ndarray, edges: np.ndarray, diagonal: float) -> None:
        """Show the key points as spheres and the graph edges as lines."""
        self.clear_graph()
        m = len(rest_positions)
        self.radius = node_radius(rest_positions, edges, diagonal)
        nodes = pv.PolyData(np.array(rest_positions, dtype=np.float64))
        nodes.point_data["colors"] = np.repeat(STATE_COLORS[:1], m, axis=0)
        nodes.point_data.active_scalars_name = "colors"
        sphere = vtkSphereSource()
        sphere.SetRadius(self.radius)
        sphere.SetThetaResolution(12)
        sphere.SetPhiResolution(8)
        glyph = vtkGlyph3D()
        glyph.SetInputData(nodes)
        glyph.SetSourceConnection(sphere.GetOutputPort())
        glyph.ScalingOff()
        glyph.OrientOff()
        glyph.SetColorModeToColorByScalar()
        mapper = vtkPolyDataMapper()
        mapper.SetInputConnection(glyph.GetOutputPort())
        mapper.SetColorModeToDirectScalars()
        mapper.SetScalarModeToUsePointData()
        actor = vtkActor()
        actor.SetMapper(mapper)
        prop = actor.GetProperty()
        prop.SetAmbient(0.25)
        prop.SetDiffuse(0.75)
        prop.SetSpecular(0.3)
        prop.SetSpecularPower(30.0)
        self.plotter.add_actor(actor, name="nodes", reset_camera=False, render=False)
        self.nodes, self.node_actor, self._glyph, self._sphere = nodes, actor, glyph, sphere

        lines = pv.PolyData()
        lines.SetPoints(nodes.GetPoints())
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        lines.lines = np.column_stack([np.full(len(edges), 2, dtype=np.int64), edges]).ravel()
        self.lines = lines
        self.lines_actor = self.plotter.add_mesh(
            lines, color=LINE_COLOR, line_width=1.5, show_scalar_bar=False, name="lines",
            lighting=False, reset_camera=False, render=False,
        )  # fmt: skip
        self.lines_actor.SetPickable(False)
        self.lines_actor.SetVisibility(self.lines_visible)
        self._add_legend(with_handles=False)
        self._picker.AddPickList(actor)

    def _add_legend(self, with_handles: bool) -> None:
        if self.legend is not None:
            self.plotter.remove_legend(render=False)
        labels = [[name, tuple(STATE_COLORS[i] / 255.0)] for i, name in enumerate(STATE_NAMES)]
        if with_handles:
            labels.append([HANDLE_NAME, HANDLE_COLOR])
        self.legend = self.plotter.add_legend(
            labels=labels, bcolor=LEGEND_BACKGROUND, border=True,
            size=(0.13, 0.11 * len(labels) / 3), loc="upper right", face="circle", name="legend",
        )  # fmt: skip
        self._legend_handles = with_handles

    def set_handles(self, vertex_ids) -> None:
        """Show markers on these user vertices (the soft handles); their positions follow
        the surface in ``update``."""
        ids = np.asarray(sorted(int(v) for v in vertex_ids), dtype=np.int64)
        if self.handle_actor is not None:
            self.plotter.remove_actor(self.handle_actor, render=False)
            self.handles = self.handle_actor = None
        self.handle_ids = ids
        if self.surface is not None and len(ids):
            self.handles = pv.PolyData(np.array(self.surface.points[ids], dtype=np.float64))
            radius = HANDLE_OF_NODE_RADIUS * (self.radius or RADIUS_MIN_OF_DIAGONAL * 2.5)
            glyphs = self.handles.glyph(
                geom=pv.Sphere(radius=radius, theta_resolution=8, phi_resolution=6),
                scale=False, orient=False,
            )  # fmt: skip
            self._handle_source = glyphs
            self.handle_actor = self.plotter.add_mesh(
                glyphs, color=HANDLE_COLOR, name="handles", reset_camera=False, render=False,
                show_scalar_bar=False,
            )  # fmt: skip
            self.handle_actor.SetPickable(False)
        if self.node_actor is not None and self._legend_handles != bool(len(ids)):
            self._add_legend(with_handles=bool(len(ids)))

    def _update_handles(self) -> None:
        if self.handle_actor is None or self.surface is None:
            return
        radius = HANDLE_OF_NODE_RADIUS * (self.radius or RADIUS_MIN_OF_DIAGONAL * 2.5)
        self.handles.points[:] = self.surface.points[self.handle_ids]
        glyphs = self.handles.glyph(
            geom=pv.Sphere(radius=radius, theta_resolution=8, phi_resolution=6),
            scale=False, orient=False,
        )  # fmt: skip
        self._handle_source.copy_from(glyphs)

    @property
    def handle_points(self) -> np.ndarray:
        """(h, 3) positions the handle markers are drawn at."""
        return np.zeros((0, 3)) if self.handles is None else np.array(self.handles.points)

    def clear_graph(self) -> None:
        """Remove spheres, lines, handle markers and legend."""
        if self.handle_actor is not None:
            self.plotter.remove_actor(self.handle_actor, render=False)
        self.handles = self.handle_actor = None
        self.handle_ids = np.zeros(0, dtype=np.int64)
        self._legend_handles = False
        if self.node_actor is not None:
            self._picker.DeletePickList(self.node_actor)
            self.plotter.remove_actor(self.node_actor, render=False)
        if self.lines_actor is not None:
            self.plotter.remove_actor(self.lines_actor, render=False)
        if self.legend is not None:
            self.plotter.remove_legend(render=False)
        self.nodes = self.node_actor = self.lines = self.lines_actor = self.legend = None

    def clear(self) -> None:
        """Remove everything but the overlays; show the empty-scene hint."""
        self.clear_graph()
        if self.surface_actor is not None:
            self._picker.DeletePickList(self.surface_actor)
            self._cell_picker.DeletePickList(self.surface_actor)
            self.plotter.remove_actor(self.surface_actor, render=False)
        self.surface = self.surface_actor = None
        self.hint_actor.SetVisibility(True)

    # -- per frame ------------------------------------------------------------------------------

    def update(self, frame: Frame) -> None:
        """Write a frame's points, normals and node positions into the drawn data."""
        if self.surface is not None:
            self.surface.points[:] = frame.points
            self.surface.point_data["Normals"][:] = frame.normals
            self.surface.GetPoints().Modified()
            self.surface.GetPointData().GetNormals().Modified()
            self._update_handles()
        if self.nodes is not None and len(frame.nodes) == self.nodes.n_points:
            self.nodes.points[:] = frame.nodes
            self.nodes.GetPoints().Modified()
            self.lines.Modified()
        self.renderer.ResetCameraClippingRange()

    def set_node_states(self, states: np.ndarray) -> None:
        """Colour the spheres by state: (m,) 0 free, 1 fixed, 2 moved."""
        if self.nodes is None:
            return
        self.nodes.point_data["colors"][:] = STATE_COLORS[np.asarray(states, dtype=np.int64)]
        self.nodes.GetPointData().GetArray("colors").Modified()
        self.nodes.Modified()

    @property
    def node_points(self) -> np.ndarray:
        """(m, 3) positions the spheres are drawn at (a copy)."""
        return np.zeros((0, 3)) if self.nodes is None else np.array(self.nodes.points, dtype=float)

    def node_states(self) -> np.ndarray:
        """(m,) state per sphere as drawn."""
        if self.nodes is None:
            return np.zeros(0, dtype=np.int8)
        colors = np.asarray(self.nodes.point_data["colors"])
        return np.argmax((colors[:, None, :] == STATE_COLORS[None]).all(axis=2), axis=1).astype(
            np.int8
        )

    # -- display options ------------------------------------------------------------------------

    def set_lines_visible(self, visible: bool) -> None:
        self.lines_visible = bool(visible)
        if self.lines_actor is not None:
            self.lines_actor.SetVisibility(self.lines_visible)

    def set_see_through(self, on: bool) -> None:
        self.see_through = bool(on)
        self._apply_see_through()

    def _apply_see_through(self) -> None:
        if self.surface_actor is not None:
            self.surface_actor.prop.opacity = SEE_THROUGH_OPACITY if self.see_through else 1.0

    def set_help_visible(self, visible: bool) -> None:
        self.help_actor.SetVisibility(bool(visible))

    # -- camera and coordinates -----------------------------------------------------------------

    def reset_camera(self, bounds=None, view: str = "iso") -> None:
        """Frame ``bounds`` (default: the surface) from a view of ``app.render`` (iso, front,
        side, top)."""
        if bounds is None:
            if self.surface is None:
                return
            bounds = self.surface.bounds
        width, height = self.plotter.window_size
        self.plotter.camera_position = camera_for_bounds(
            bounds, view, aspect=width / max(height, 1)
        )
        self.plotter.camera.view_angle = VIEW_ANGLE_DEG
        self.renderer.ResetCameraClippingRange()

    def world_to_display(self, point: np.ndarray) -> np.ndarray:
        """(3,) display x, y (pixels) and depth of a world point."""
        self.renderer.SetWorldPoint(*(float(c) for c in point), 1.0)
        self.renderer.WorldToDisplay()
        return np.array(self.renderer.GetDisplayPoint(), dtype=float)

    def display_to_world(self, x: float, y: float, depth: float) -> np.ndarray:
        """(3,) world point at display (x, y) and depth."""
        self.renderer.SetDisplayPoint(float(x), float(y), float(depth))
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
        return node if squared[node] <= (2.0 * self.radius) ** 2 else None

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
