"""The 3-D scene in the window: surface, key-point spheres, graph lines, overlays.

The legend of the colours is the side panel's (``app.gui.panel.Legend``): drawn in the view it
hid the part of the model dragged under it.

Every array the GUI changes per frame is written in place into the VTK data the actors already
draw (surface points and normals, node positions), so a drag frame costs one copy and a render.
The node spheres are a ``vtkGlyph3D`` of one small sphere over the node positions, coloured per
node (free / fixed / moved); the graph lines share the nodes' ``vtkPoints``. During drags on a
slow renderer the nodes are drawn as shaded point sprites of the same data instead
(``set_coarse_nodes``), and at a reduced resolution the view blits more cheaply
(``app.gui.view``); every picture after a release is drawn with the spheres.

While the mouse drags on a slow renderer the scene can draw a level-of-detail copy instead of
the surface (``set_proxy`` / ``Frame.proxy``: ``app.gui.proxy``) and render at a fraction of the
widget's pixels (``set_render_scale``: the VTK render window gets smaller and the widget's blit
scales the picture up, so fragments cost 1/scale² while the overlays keep their size through
the DPI); the window picks both from measured render times (``NodeEditor``).

Coordinates: "display" means VTK's render-window pixels, origin at the bottom left, as in
``vtkRenderWindowInteractor.GetEventPosition``.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from edgedeform.app.gui.gestures import overlay_text
from edgedeform.app.gui.model import Frame
from edgedeform.app.gui.overlays import (  # noqa: F401 - the scene's words too
    DISTORTION_CMAP,
    DISTORTION_MIN_TOP,
    DISTORTION_NAME,
    GHOST_COLOR,
    GHOST_OPACITY,
    TEXT_COLOR,
    Overlays,
    distortion_top,
)
from edgedeform.app.gui.picking import ViewGeometry
from edgedeform.app.gui.view import BACKGROUND_ALPHA
from edgedeform.app.render import detect_up_axis
from vtkmodules.vtkCommonDataModel import vtkDataObject
from vtkmodules.vtkFiltersCore import vtkGlyph3D
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import vtkActor, vtkCellPicker, vtkPolyDataMapper, vtkPropPicker

SPRITE_MIN_PX = 2.0  # the smallest sprite drawn (pixels of the render window)

SURFACE_COLOR = (0.85, 0.70, 0.50)
BACKGROUND = (1.0, 1.0, 1.0)
BACKGROUND_TOP = (0.82, 0.86, 0.93)
# Colours from Okabe & Ito's colour-blind-safe palette: graph lines dark grey (not the fixed
# blue), free nodes white, fixed/held blue, moved vermillion, surface handles yellow.
LINE_COLOR = (0.33, 0.33, 0.33)
# free, fixed, moved — also the panel's legend (app.gui.panel.Legend).
STATE_NAMES = ("free", "fixed", "moved")
STATE_COLORS = np.array([[240, 240, 240], [0, 114, 178], [213, 94, 0]], dtype=np.uint8)
# Soft handles (constrained vertices that are not key points): smaller markers in the nodes'
# colours (fixed or held blue, moved vermillion), so the counts and the colours agree.
HANDLE_OF_NODE_RADIUS = 0.6
HOVER_COLOR = (0.34, 0.71, 0.91)  # sky blue: the handle radius around the pointer
SEE_THROUGH_OPACITY = 0.45
# Sphere radius of each node: this fraction of the median length of its graph edges (so nodes
# crowded in detail, paws and faces, get small spheres), kept between the two fractions of the
# bounding-box diagonal below.
RADIUS_OF_EDGE = 0.25
RADIUS_MIN_OF_DIAGONAL = 0.003
RADIUS_MAX_OF_DIAGONAL = 0.02
FULL_SPHERE = (12, 8)  # theta, phi resolution of a node sphere
# During a drag on a slow renderer the nodes are drawn as shaded point sprites of the median
# sphere's size on screen instead (``set_coarse_nodes``, ``render_points_as_spheres``): one
# point a node instead of a glyph's triangles. docs/BENCHMARKS.md has what it saves on
# software GL.

HELP_TEXT = overlay_text()
EMPTY_TEXT = "No mesh open.\nFile > Open... (Ctrl+O), or File > Samples."
HELP_FONT_SIZE = 11  # at 9 the overlay's "[ and ]" read as "( and )"
HELP_BACKGROUND_OPACITY = 0.85  # the overlay's box, so it reads over the model


def node_radii(rest_positions: np.ndarray, edges: np.ndarray, diagonal: float) -> np.ndarray:
    """(m,) world radius of each node's sphere: ``RADIUS_OF_EDGE`` × the median length of the
    node's graph edges (nodes without edges: of all edges), clipped to
    [``RADIUS_MIN_OF_DIAGONAL``, ``RADIUS_MAX_OF_DIAGONAL``] × ``diagonal``."""
    rest_positions = np.asarray(rest_positions, dtype=np.float64).reshape(-1, 3)
    m = len(rest_positions)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    low, high = RADIUS_MIN_OF_DIAGONAL * diagonal, RADIUS_MAX_OF_DIAGONAL * diagonal
    if not len(edges):
        return np.full(m, low)
    lengths = np.linalg.norm(rest_positions[edges[:, 0]] - rest_positions[edges[:, 1]], axis=1)
    ends = edges.ravel()  # each edge at both of its nodes
    both = np.repeat(lengths, 2)
    order = np.lexsort((both, ends))
    sorted_lengths = both[order]
    count = np.bincount(ends, minlength=m)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    median = np.full(m, float(np.median(lengths)))
    has = count > 0
    lower = sorted_lengths[start[has] + (count[has] - 1) // 2]
    upper = sorted_lengths[start[has] + count[has] // 2]
    median[has] = 0.5 * (lower + upper)
    return np.clip(RADIUS_OF_EDGE * median, low, high)


def node_radius(rest_positions: np.ndarray, edges: np.ndarray, diagonal: float) -> float:
    """One typical radius (the median of ``node_radii``), for markers sized like the nodes."""
    radii = node_radii(rest_positions, edges, diagonal)
    return float(np.median(radii)) if len(radii) else RADIUS_MIN_OF_DIAGONAL * diagonal


class Scene(Overlays, ViewGeometry):
    """Actors of one plotter (the editor's ``app.gui.view.View`` or any pyvista plotter)."""

    def __init__(self, plotter: pv.BasePlotter) -> None:
        self.plotter = plotter
        self.renderer = plotter.renderer
        plotter.set_background(BACKGROUND, top=BACKGROUND_TOP)
        # Opaque frames: the view's reduced-resolution blit skips the alpha pass (app.gui.view).
        self.renderer.SetBackgroundAlpha(BACKGROUND_ALPHA)
        self.surface: pv.PolyData | None = None
        self.surface_actor = None
        self.proxy_surface: pv.PolyData | None = None
        self.proxy_actor = None
        self.showing_proxy = False
        self.render_scale = 1
        self._full_size: tuple[int, int] | None = None  # render window size before scaling
        self._full_dpi = 72
        self.nodes: pv.PolyData | None = None
        self.node_actor: vtkActor | None = None
        self.sprite_actor: vtkActor | None = None  # the nodes as sprites (coarse drags)
        self.coarse_nodes = False
        self.lines: pv.PolyData | None = None
        self.lines_actor = None
        self.radius = 0.0
        self.lines_visible = True
        self.see_through = False
        # "auto": each mesh's up axis is guessed when it opens (app.render.detect_up_axis);
        # or one of app.render.UP_AXES, kept for every mesh until the user picks another.
        self.up_choice = "auto"
        self.detected_up = "+z"
        self.radii = np.zeros(0)
        self.distortion_on = False
        self.distortion_bar = None
        self.ghost_on = False
        self.ghost_actor = None
        self._rest_points: np.ndarray | None = None
        self.help_actor = plotter.add_text(
            HELP_TEXT, position="lower_left", font_size=HELP_FONT_SIZE, color=TEXT_COLOR,
            name="help", render=False,
        )  # fmt: skip
        text = self.help_actor.GetTextProperty()
        text.SetBackgroundColor(*BACKGROUND)
        text.SetBackgroundOpacity(HELP_BACKGROUND_OPACITY)
        text.SetFontFamilyToCourier()  # brackets and parentheses differ clearly
        self.help_visible = True
        self.distortion_top = DISTORTION_MIN_TOP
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
        self.detected_up = detect_up_axis(surface.points)
        self.surface_actor = self.plotter.add_mesh(
            surface, color=SURFACE_COLOR, smooth_shading=False, show_scalar_bar=False,
            ambient=0.15, diffuse=0.8, specular=0.2, specular_power=20.0, name="surface",
            reset_camera=False, render=False,
        )  # fmt: skip
        self.surface_actor.prop.interpolation = "gouraud"
        self._rest_points = np.array(frame.points, dtype=np.float64)
        mapper = self.surface_actor.GetMapper()
        mapper.SetLookupTable(pv.LookupTable(cmap=DISTORTION_CMAP))
        mapper.SetScalarRange(0.0, self.distortion_top)
        mapper.SetScalarModeToUsePointFieldData()
        mapper.SelectColorArray(DISTORTION_NAME)
        mapper.SetScalarVisibility(False)
        self._apply_see_through()
        self._apply_ghost()
        if self.distortion_on:
            self.set_distortion(np.zeros(surface.n_points))
        self._picker.AddPickList(self.surface_actor)
        self._cell_picker.AddPickList(self.surface_actor)
        self.hint_actor.SetVisibility(False)

    def set_proxy(self, points: np.ndarray | None, faces=None, normals=None) -> None:
        """The drag proxy's rest surface (points (p, 3), faces (f, 3), normals (p, 3)), drawn in
        place of the surface for ``Frame.proxy`` frames; None removes it."""
        self.show_proxy(False)
        if self.proxy_actor is not None:
            self.plotter.remove_actor(self.proxy_actor, render=False)
        self.proxy_surface = self.proxy_actor = None
        if points is None or self.surface_actor is None:
            return
        proxy = pv.PolyData.from_regular_faces(np.array(points, dtype=np.float64),
                                               np.asarray(faces, dtype=np.int64))  # fmt: skip
        proxy.point_data["Normals"] = np.array(normals, dtype=np.float64)
        proxy.point_data.active_normals_name = "Normals"
        self.proxy_surface = proxy
        self.proxy_actor = self.plotter.add_mesh(
            proxy, color=SURFACE_COLOR, smooth_shading=False, show_scalar_bar=False,
            name="proxy", reset_camera=False, render=False,
        )  # fmt: skip
        self.proxy_actor.SetProperty(self.surface_actor.GetProperty())  # same look, one place
        self.proxy_actor.SetPickable(False)
        self.proxy_actor.SetVisibility(False)

    def show_proxy(self, on: bool) -> None:
        """Draw the proxy (True) or the full surface (False)."""
        on = bool(on) and self.proxy_actor is not None
        self.showing_proxy = on
        if self.proxy_actor is not None:
            self.proxy_actor.SetVisibility(on)
        if self.surface_actor is not None:
            self.surface_actor.SetVisibility(not on)

    def set_render_scale(self, scale: int) -> None:
        """Render at 1/scale of the widget's pixels per axis (1: full resolution).

        The render window shrinks and the view's paint (``app.gui.view``) blits it over the whole
        widget; the DPI shrinks with it so text keeps its size on screen. Display
        coordinates stay the widget's (``world_to_display`` / ``display_to_world`` convert).
        """
        scale = max(1, int(scale))
        if scale == self.render_scale:
            return
        window = self.plotter.ren_win
        if self.render_scale == 1:
            self._full_size = tuple(window.GetSize())
            self._full_dpi = window.GetDPI()
        width, height = self._full_size
        self.render_scale = scale
        self.plotter.reduced = scale > 1  # app.gui.view.View: the cheaper blit
        # The help text would blur at a reduced resolution: it hides until the full one is back.
        self.help_actor.SetVisibility(self.help_visible and scale == 1)
        if scale == 1:
            window.SetSize(width, height)
            window.SetDPI(self._full_dpi)
        else:
            window.SetSize(-(-width // scale), -(-height // scale))
            window.SetDPI(max(1, round(self._full_dpi / scale)))
        self._size_sprites()

    def set_coarse_nodes(self, on: bool) -> None:
        """Draw the nodes cheaper (drags on a slow renderer: 200 spheres of the full resolution
        are about 30k triangles, more than the drag proxy): as sprites. Off: the spheres, as
        every picture after a drag."""
        self.coarse_nodes = bool(on)
        if self.node_actor is not None and self.sprite_actor is not None:
            self.sprite_actor.SetVisibility(self.coarse_nodes)
            self.node_actor.SetVisibility(not self.coarse_nodes)
            self._size_sprites()

    def _size_sprites(self) -> None:
        """Sprite diameter in render-window pixels: the median node sphere's on screen, at the
        distance of the camera's focal point (the camera does not move during a drag)."""
        if self.sprite_actor is None or not self.sprite_actor.GetVisibility():
            return
        camera = self.renderer.GetActiveCamera()
        height = max(1, self.plotter.ren_win.GetSize()[1])
        if camera.GetParallelProjection():
            world_per_px = 2.0 * camera.GetParallelScale() / height
        else:
            distance = camera.GetDistance()
            world_per_px = 2.0 * distance * np.tan(np.radians(camera.GetViewAngle()) / 2) / height
        size = 2.0 * self.radius / max(world_per_px, 1e-300)
        self.sprite_actor.GetProperty().SetPointSize(float(max(size, SPRITE_MIN_PX)))

    def set_graph(self, rest_positions: np.ndarray, edges: np.ndarray, diagonal: float) -> None:
        """Show the key points as spheres and the graph edges as lines."""
        self.clear_graph()
        m = len(rest_positions)
        self.radii = node_radii(rest_positions, edges, diagonal)
        self.radius = float(np.median(self.radii)) if m else 0.0
        nodes = pv.PolyData(np.array(rest_positions, dtype=np.float64))
        nodes.point_data["colors"] = np.repeat(STATE_COLORS[:1], m, axis=0)
        nodes.point_data["radius"] = self.radii
        nodes.point_data.active_scalars_name = "colors"
        sphere = vtkSphereSource()
        sphere.SetRadius(1.0)  # scaled per node by its "radius"
        sphere.SetThetaResolution(FULL_SPHERE[0])
        sphere.SetPhiResolution(FULL_SPHERE[1])
        glyph = vtkGlyph3D()
        glyph.SetInputData(nodes)
        glyph.SetSourceConnection(sphere.GetOutputPort())
        points = vtkDataObject.FIELD_ASSOCIATION_POINTS
        glyph.SetInputArrayToProcess(0, 0, 0, points, "radius")  # scale
        glyph.SetInputArrayToProcess(3, 0, 0, points, "colors")  # colour
        glyph.SetScaleModeToScaleByScalar()
        glyph.SetScaleFactor(1.0)
        glyph.ClampingOff()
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
        self.nodes, self.node_actor = nodes, actor  # the pipeline keeps glyph and sphere
        self.sprite_actor = self._node_sprites(nodes, prop)
        self.set_coarse_nodes(self.coarse_nodes)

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
        self._picker.AddPickList(actor)

    def _node_sprites(self, nodes: pv.PolyData, look) -> vtkActor:
        """The nodes as shaded point sprites in their colours (hidden until a coarse drag);
        they draw the node positions and colours in place, as the glyph does."""
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(nodes)
        mapper.SetColorModeToDirectScalars()
        mapper.SetScalarModeToUsePointFieldData()
        mapper.SelectColorArray("colors")
        mapper.ScalarVisibilityOn()
        actor = vtkActor()
        actor.SetMapper(mapper)
        prop = actor.GetProperty()
        prop.DeepCopy(look)
        prop.SetRepresentationToPoints()
        prop.SetRenderPointsAsSpheres(True)
        actor.SetPickable(False)
        actor.SetVisibility(False)
        self.plotter.add_actor(actor, name="node sprites", reset_camera=False, render=False)
        return actor

    def set_handles(self, vertex_ids, moved=()) -> None:
        """Show markers on these user vertices (the soft handles), coloured as the nodes: fixed
        (held) blue, ``moved`` ones vermillion; their positions follow the surface in
        ``update``."""
        ids = np.asarray(sorted(int(v) for v in vertex_ids), dtype=np.int64)
        moved = {int(v) for v in moved}
        self.handle_state = np.array([2 if int(v) in moved else 1 for v in ids], dtype=np.int8)
        if self.handle_actor is not None:
            self.plotter.remove_actor(self.handle_actor, render=False)
            self.handles = self.handle_actor = None
        self.handle_ids = ids
        if self.surface is not None and len(ids):
            self.handles = pv.PolyData(np.array(self.surface.points[ids], dtype=np.float64))
            self.handles.point_data["colors"] = STATE_COLORS[self.handle_state.astype(np.int64)]
            radius = HANDLE_OF_NODE_RADIUS * (self.radius or RADIUS_MIN_OF_DIAGONAL * 2.5)
            glyphs = self.handles.glyph(
                geom=pv.Sphere(radius=radius, theta_resolution=8, phi_resolution=6),
                scale=False, orient=False,
            )  # fmt: skip
            self._handle_source = glyphs
            self.handle_actor = self.plotter.add_mesh(
                glyphs, scalars="colors", rgb=True, name="handles", reset_camera=False,
                render=False, show_scalar_bar=False,
            )  # fmt: skip
            self.handle_actor.SetPickable(False)

    def _update_handles(self, tracked: np.ndarray | None = None) -> None:
        """Move the handle markers to the surface (or to ``tracked`` (h, 3) positions of
        ``handle_ids``, during a proxy drag)."""
        if self.handle_actor is None or self.surface is None:
            return
        if tracked is not None and len(tracked) != len(self.handle_ids):
            return  # not this set of handles: keep the markers where they are
        radius = HANDLE_OF_NODE_RADIUS * (self.radius or RADIUS_MIN_OF_DIAGONAL * 2.5)
        if tracked is None:
            tracked = self.surface.points[self.handle_ids]
        self.handles.points[:] = tracked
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
        """Remove spheres, lines and handle markers."""
        if self.handle_actor is not None:
            self.plotter.remove_actor(self.handle_actor, render=False)
        self.handles = self.handle_actor = None
        self.handle_ids = np.zeros(0, dtype=np.int64)
        if self.node_actor is not None:
            self._picker.DeletePickList(self.node_actor)
            self.plotter.remove_actor(self.node_actor, render=False)
        if self.sprite_actor is not None:
            self.plotter.remove_actor(self.sprite_actor, render=False)
        self.sprite_actor = None
        if self.lines_actor is not None:
            self.plotter.remove_actor(self.lines_actor, render=False)
        self.nodes = self.node_actor = self.lines = self.lines_actor = None

    def clear(self) -> None:
        """Remove everything but the overlays; show the empty-scene hint."""
        self.clear_graph()
        if self.surface_actor is not None:
            self._picker.DeletePickList(self.surface_actor)
            self._cell_picker.DeletePickList(self.surface_actor)
            self.plotter.remove_actor(self.surface_actor, render=False)
        self.set_proxy(None)
        self.surface = self.surface_actor = None
        self._rest_points = None
        self._apply_ghost()
        self._remove_distortion_bar()
        self.set_hover(None, 0.0)  # the handle radius of the previous mesh's pointer
        self.hint_actor.SetVisibility(True)

    # -- per frame ------------------------------------------------------------------------------

    def update(self, frame: Frame) -> None:
        """Write a frame's points, normals and node positions into the drawn data (the proxy's
        for a ``Frame.proxy`` frame, which also shows the proxy; a full frame shows the
        surface)."""
        if frame.proxy and self.proxy_surface is not None:
            self.show_proxy(True)
            self._write(self.proxy_surface, frame)
            self._update_handles(frame.tracked)
        elif self.surface is not None:
            self.show_proxy(False)
            self._write(self.surface, frame)
            self._update_handles()
        if self.nodes is not None and len(frame.nodes) == self.nodes.n_points:
            self.nodes.points[:] = frame.nodes
            self.nodes.GetPoints().Modified()
            self.lines.Modified()
        self.renderer.ResetCameraClippingRange()

    @staticmethod
    def _write(surface: pv.PolyData, frame: Frame) -> None:
        surface.points[:] = frame.points
        surface.point_data["Normals"][:] = frame.normals
        surface.GetPoints().Modified()
        surface.GetPointData().GetNormals().Modified()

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
        if self.surface_actor is not None:  # the proxy shares the surface's property
            self.surface_actor.prop.opacity = SEE_THROUGH_OPACITY if self.see_through else 1.0
