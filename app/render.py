"""Deterministic off-screen rendering shared by the CLI, the GUI's image export and the tests.

Every setting that changes pixels is fixed here: window size, background, surface colour and
material, the light kit, no anti-aliasing, a theme of pyvista's defaults (so a user's global theme
cannot leak in) and a camera computed from bounds rather than from ``reset_camera``.

Views (the camera looks at the centre of the reference bounds; "up" is the screen's up):

============  ==============================  ======  =============================
view          camera sits on the side of      up      shows
============  ==============================  ======  =============================
``"iso"``     +x, -y, +z (a diagonal)         +z      three faces, x to the right
``"front"``   -y                              +z      the x-z plane (x right, z up)
``"side"``    +x                              +z      the y-z plane (y right, z up)
``"top"``     +z                              +y      the x-y plane (x right, y up)
============  ==============================  ======  =============================

The table is for a Z-up mesh (``up="+z"``, the default). For another up axis (``UP_AXES``) the
same views turn with the mesh (:func:`view_frame`): "front" looks at the mesh from the side of the
axis ``up × right`` points away from, "top" looks down the up axis, and the screen's up is the
mesh's up. :func:`detect_up_axis` guesses the up axis of a scan (the GUI opens meshes upright).

The camera is fitted to ``reference_bounds``: its distance makes the bounding sphere of those
bounds (times a margin) fill the view. Pass the *undeformed* mesh's bounds when rendering a
deformed mesh so that the motion is visible and frames of one session line up.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

# Without an X display, VTK's default (GLX) window prints "bad X server connection" before it
# falls back; go straight to EGL off-screen rendering instead.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista as pv  # noqa: E402
from edgedeform.app.views import DEFAULT_VIEW, RENDER_SIZE, VIEW_NAMES  # noqa: E402
from edgedeform.core.graph import edges_polydata  # noqa: E402
from edgedeform.core.output import write_atomically  # noqa: E402

# (direction from focal point to camera, view-up) of each view of ``app.views.VIEW_NAMES``.
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = dict(
    zip(VIEW_NAMES, (
        ((1.0, -1.0, 0.8), (0.0, 0.0, 1.0)),  # iso
        ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),  # front
        ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # side
        ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),  # top
    ), strict=True)
)  # fmt: skip

BACKGROUND = "white"
SURFACE_COLOR = (0.85, 0.70, 0.50)  # a light tan
GRAPH_LINE_COLOR = (0.10, 0.20, 0.60)
NODE_COLOR = (0.85, 0.10, 0.10)
VIEW_ANGLE_DEG = 30.0
FIT_MARGIN = 1.0  # the reference bounding sphere just fills the view (ample room to deform)
SURFACE_OPACITY_WITH_GRAPH = 0.45


UP_AXES = ("+z", "+y", "+x", "-z", "-y", "-x")
AUTO_UP_CANDIDATES = ("+z", "+y", "-z", "-y")  # x is "right" in both Y-up and Z-up conventions
UP_FOOTPRINT_BAND = 0.03  # of the bbox diagonal: points this close to the floor touch it
UP_OUTSIDE_FALLOFF = 0.05  # of the diagonal: a centroid this far outside the footprint scores 0
UP_PREFER_Z = 0.9  # +z wins unless another candidate scores better than +z / 0.9


def _axis_vector(up: str) -> np.ndarray:
    if up not in UP_AXES:
        raise ValueError(f"unknown up axis {up!r}; choose one of {', '.join(UP_AXES)}")
    vector = np.zeros(3)
    vector["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
    return vector


def view_frame(up: str = "+z") -> np.ndarray:
    """(3, 3) rotation whose columns are where the Z-up table's x, y and z axes go for ``up``.

    z goes to the up axis u; x (the screen's right in the front view) to +x, or to +y when u is
    ±x; y to u × right, so the frame stays right-handed. ``"+z"`` gives the identity and
    ``"+y"`` the usual Y-up convention (x right, y up, the front camera on +z).
    """
    u = _axis_vector(up)
    right = np.array([0.0, 1.0, 0.0]) if up[1] == "x" else np.array([1.0, 0.0, 0.0])
    return np.column_stack([right, np.cross(u, right), u])


def up_axis_scores(points: np.ndarray) -> dict[str, float]:
    """How well the mesh stands on a floor with each of ``AUTO_UP_CANDIDATES`` as up.

    For a candidate up u the floor is the lowest point along u; the footprint is the 2-D
    convex hull, in the plane normal to u, of the convex-hull points within
    ``UP_FOOTPRINT_BAND`` × D of the floor (D the bbox diagonal). The score is the footprint's
    area over the bbox's cross-section, times 1 when the vertex centroid lies over the footprint
    (the mesh stands) and falling linearly to 0 at ``UP_OUTSIDE_FALLOFF`` × D outside it.

    Parameters
    ----------
    points : (n, 3) float
        Mesh points (n ≥ 4, not all in one plane; otherwise every score is 0).
    """
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    scores = dict.fromkeys(AUTO_UP_CANDIDATES, 0.0)
    extent = np.ptp(p, axis=0) if len(p) else np.zeros(3)
    diagonal = float(np.linalg.norm(extent))
    if len(p) < 4 or not np.isfinite(diagonal) or diagonal <= 0.0:
        return scores
    try:
        hull = p[ConvexHull(p).vertices]
    except QhullError:  # flat: no side stands better than another
        return scores
    centre = p.mean(axis=0)
    for up in AUTO_UP_CANDIDATES:
        axis = "xyz".index(up[1])
        others = [a for a in range(3) if a != axis]
        cross = float(np.prod(extent[others]))
        height = hull[:, axis] * (1.0 if up[0] == "+" else -1.0)
        foot = hull[height <= height.min() + UP_FOOTPRINT_BAND * diagonal][:, others]
        if len(foot) < 3 or cross <= 0.0:
            continue
        try:
            footprint = ConvexHull(foot)
        except QhullError:  # the floor touches a line or a point
            continue
        outside = float((footprint.equations[:, :2] @ centre[others]
                         + footprint.equations[:, 2]).max())  # fmt: skip
        stands = 1.0 - max(outside, 0.0) / (UP_OUTSIDE_FALLOFF * diagonal)
        scores[up] = float(footprint.volume / cross * max(stands, 0.0))  # 2-D hull volume: area
    return scores


def detect_up_axis(points: np.ndarray) -> str:
    """The up axis a scan most likely has: ``"+z"``, ``"+y"``, ``"-z"`` or ``"-y"``.

    The rule (``up_axis_scores``): the candidate the mesh stands on best — largest footprint
    with its centroid over it — so a creature on its paws or a bust on its base opens upright,
    whichever of the Y-up (Stanford scans, OBJ) and Z-up (CAD, STL) conventions it follows.
    ``"+z"`` is kept unless another candidate scores more than 1 / ``UP_PREFER_Z`` times better,
    so symmetric shapes (a box, a sphere) keep the Z-up default. x is never guessed; pick it by
    hand (the GUI's View > Up axis).
    """
    scores = up_axis_scores(points)
    best = max(AUTO_UP_CANDIDATES, key=lambda up: scores[up])  # ties: the first, +z
    return "+z" if scores["+z"] >= UP_PREFER_Z * scores[best] else best


def camera_for_bounds(
    bounds: Sequence[float], view: str = DEFAULT_VIEW, aspect: float = 4 / 3, up: str = "+z"
) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """Camera (position, focal point, view-up) that frames ``bounds`` from ``view``.

    Parameters
    ----------
    bounds : sequence of 6 floats
        ``(xmin, xmax, ymin, ymax, zmin, zmax)``.
    view : {"iso", "front", "side", "top"}
    aspect : float
        Width / height of the image; a portrait image moves the camera back so the sphere fits
        the narrower horizontal angle.
    up : one of ``UP_AXES``
        The mesh's up axis; the views turn with it (:func:`view_frame`).

    Returns
    -------
    tuple of three (3,) tuples
        Position, focal point and view-up, as ``pyvista.Plotter.camera_position`` takes them.
    """
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; choose one of {', '.join(VIEWS)}")
    b = np.asarray(bounds, dtype=float).reshape(3, 2)
    center = b.mean(axis=1)
    radius = 0.5 * float(np.linalg.norm(b[:, 1] - b[:, 0]))
    if not np.isfinite(radius) or radius <= 0.0:
        radius = 1.0
    half_angle = math.radians(VIEW_ANGLE_DEG) / 2.0
    if aspect < 1.0:  # vertical view angle is fixed; the horizontal one is narrower
        half_angle = math.atan(math.tan(half_angle) * aspect)
    distance = FIT_MARGIN * radius / math.sin(half_angle)
    frame = view_frame(up)
    direction, view_up = (frame @ np.asarray(v, dtype=float) for v in VIEWS[view])
    direction /= np.linalg.norm(direction)
    position = center + distance * direction
    return tuple(position.tolist()), tuple(center.tolist()), tuple(view_up.tolist())


def _unit_scene(mesh: pv.PolyData, bounds, graph_points):
    """The scene moved and scaled so that ``bounds`` have a unit diagonal, when their size is
    far from 1 (below 1e-6 or above 1e12): VTK's camera and depth buffer lose a 1e-25-scale mesh
    (a blank image). The picture is the same, since the camera frames the bounds."""
    lows, highs = np.asarray(bounds, dtype=np.float64)[0::2], np.asarray(bounds, float)[1::2]
    diagonal = float(np.linalg.norm(highs - lows))
    if not np.isfinite(diagonal) or 1e-6 <= diagonal <= 1e12 or diagonal == 0.0:
        return mesh, bounds, graph_points
    centre = (lows + highs) / 2
    moved = mesh.copy()
    moved.points = (np.asarray(mesh.points, dtype=np.float64) - centre) / diagonal
    unit = np.column_stack([(lows - centre) / diagonal, (highs - centre) / diagonal]).ravel()
    if graph_points is not None and len(graph_points):
        graph_points = (np.asarray(graph_points, dtype=np.float64) - centre) / diagonal
    return moved, tuple(unit), graph_points


def build_plotter(
    mesh: pv.PolyData,
    *,
    camera: str = DEFAULT_VIEW,
    size: tuple[int, int] = RENDER_SIZE,
    reference_bounds: Sequence[float] | None = None,
    graph_points: np.ndarray | None = None,
    graph_lines: np.ndarray | None = None,
    node_colors: np.ndarray | None = None,
) -> pv.Plotter:
    """An off-screen plotter holding the fixed scene; the caller must ``close()`` it.

    Parameters are those of :func:`render_mesh`. Every argument is checked before the plotter
    (and its render window) is created, so a bad argument leaks nothing.
    """
    width, height = (int(v) for v in size)
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {size!r}")
    bounds = mesh.bounds if reference_bounds is None else reference_bounds
    mesh, bounds, graph_points = _unit_scene(mesh, bounds, graph_points)
    camera_position = camera_for_bounds(bounds, camera, aspect=width / height)
    points = None
    lines = None
    node_kwargs: dict = {"color": NODE_COLOR}
    if graph_points is not None and len(graph_points) > 0:
        points = np.asarray(graph_points, dtype=float).reshape(-1, 3)
        if graph_lines is not None and len(graph_lines):
            lines = edges_polydata(points, graph_lines)
        if node_colors is not None:
            colors = np.asarray(node_colors)
            if colors.shape != (len(points), 3):
                raise ValueError(
                    f"node_colors must have shape ({len(points)}, 3), got {colors.shape}"
                )
            if colors.dtype.kind == "f":
                colors = np.clip(np.round(colors * 255.0), 0, 255)
            node_kwargs = {"scalars": colors.astype(np.uint8), "rgb": True}

    plotter = pv.Plotter(
        off_screen=True,
        window_size=[width, height],
        lighting="light kit",
        theme=pv.themes.Theme(),
    )
    try:
        plotter.set_background(BACKGROUND)
        plotter.add_mesh(
            mesh,
            color=SURFACE_COLOR,
            scalars=None,
            smooth_shading=True,
            split_sharp_edges=True,
            opacity=1.0 if points is None else SURFACE_OPACITY_WITH_GRAPH,
            ambient=0.15,
            diffuse=0.8,
            specular=0.2,
            specular_power=20.0,
            show_scalar_bar=False,
        )
        if lines is not None:
            plotter.add_mesh(lines, color=GRAPH_LINE_COLOR, line_width=2.0, show_scalar_bar=False)
        if points is not None:
            plotter.add_points(
                pv.PolyData(points),
                point_size=10.0,
                render_points_as_spheres=True,
                show_scalar_bar=False,
                **node_kwargs,
            )
        plotter.camera_position = camera_position
        plotter.camera.view_angle = VIEW_ANGLE_DEG
        plotter.reset_camera_clipping_range()
    except BaseException:
        plotter.close()
        raise
    return plotter


def render_mesh(
    mesh: pv.PolyData,
    path: str | os.PathLike,
    *,
    camera: str = DEFAULT_VIEW,
    size: tuple[int, int] = RENDER_SIZE,
    reference_bounds: Sequence[float] | None = None,
    graph_points: np.ndarray | None = None,
    graph_lines: np.ndarray | None = None,
    node_colors: np.ndarray | None = None,
) -> Path:
    """Render ``mesh`` off screen with the fixed scene and write a PNG atomically.

    Parameters
    ----------
    mesh : pyvista.PolyData
        Surface to draw (not modified).
    path : path-like
        PNG to write; its folder is created if missing. The image is rendered to a temporary file
        in that folder and moved into place with ``os.replace``, so readers never see half a file.
    camera : {"iso", "front", "side", "top"}
        View, see the module docstring.
    size : (width, height)
        Image size in pixels.
    reference_bounds : sequence of 6 floats, optional
        Bounds the camera frames; defaults to ``mesh.bounds``.
    graph_points : (N, 3) float array, optional
        Deformation-graph node positions, drawn as spheres; the surface turns translucent.
    graph_lines : (E, 2) int array, optional
        Graph edges as pairs of indices into ``graph_points``.
    node_colors : (N, 3) array, optional
        Per-node RGB, floats in [0, 1] or integers in [0, 255]; default all red.

    Returns
    -------
    pathlib.Path
        The written PNG.
    """
    path = Path(path)
    plotter = build_plotter(
        mesh,
        camera=camera,
        size=size,
        reference_bounds=reference_bounds,
        graph_points=graph_points,
        graph_lines=graph_lines,
        node_colors=node_colors,
    )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda temp: plotter.screenshot(str(temp), return_img=False))
    finally:
        plotter.close()
    return path


def compare_images(a_path: str | os.PathLike, b_path: str | os.PathLike) -> float:
    """Mean per-pixel error between two images (0 for identical), via ``pyvista.compare_images``.

    Uses VTK's image difference with a per-channel threshold of 1, so anti-aliasing noise of one
    grey level does not count. Images of different sizes raise ``RuntimeError``.
    """
    return float(pv.compare_images(str(a_path), str(b_path), threshold=1, use_vtk=True))
