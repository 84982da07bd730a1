"""Headless pictures that explain themselves: the deformed mesh over a ghost of its rest shape,
fixed and moved handles as markers with a legend, seen obliquely so a bend shows in 3-D.

Used by ``edgedeform demo`` and ``edgedeform render --annotate`` (opt in: the plain render stays
the regression baseline). Colours are Okabe & Ito's (colour-blind safe), as in the GUI.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from edgedeform.app.render import (
    BACKGROUND,
    RENDER_SIZE,
    SURFACE_COLOR,
    VIEW_ANGLE_DEG,
    camera_for_bounds,
    pv,
)
from edgedeform.core.output import write_atomically

GHOST_COLOR = (0.55, 0.60, 0.68)
GHOST_OPACITY = 0.3
FIXED_COLOR = (0.0, 114 / 255, 178 / 255)  # blue
MOVED_COLOR = (213 / 255, 94 / 255, 0.0)  # vermillion
TARGET_COLOR = (0.0, 158 / 255, 115 / 255)  # bluish green: where a moved handle started
SOFT_FIXED_COLOR = (86 / 255, 180 / 255, 233 / 255)  # sky blue: vertices held softly
LANDMARK_COLOR = (204 / 255, 121 / 255, 167 / 255)  # reddish purple: a landmark where it was
LANDMARK_TARGET_COLOR = (230 / 255, 159 / 255, 0.0)  # orange: its target
SOFT_POINT_SIZE = 7.0  # pixels: soft vertices are many, drawn as dots, not spheres
ELEVATION_DEG = 25.0  # the oblique view: above the front view and turned about the up axis
AZIMUTH_DEG = -35.0


def render_annotated(
    result: pv.PolyData,
    rest: pv.PolyData,
    path: str | os.PathLike,
    *,
    fixed: np.ndarray,
    moved_from: np.ndarray,
    moved_to: np.ndarray,
    up: str = "+z",
    size: tuple[int, int] = RENDER_SIZE,
    title: str = "",
    soft_fixed: np.ndarray | None = None,
    soft_from: np.ndarray | None = None,
    soft_to: np.ndarray | None = None,
    landmarks_from: np.ndarray | None = None,
    landmarks_to: np.ndarray | None = None,
) -> Path:
    """Write a PNG: ``result`` over the ghost of ``rest``, markers and a legend (atomically).

    Parameters
    ----------
    result, rest : the deformed and the undeformed mesh (same points order)
    fixed : (f, 3) positions of fixed handles (blue spheres)
    moved_from, moved_to : (k, 3) rest and target positions of moved handles (green, vermillion
        spheres joined by a line)
    up : the up axis of the views (``app.render.UP_AXES``)
    soft_fixed : (s, 3) vertices held softly (sky-blue dots)
    soft_from, soft_to : vertices moved softly (dots in the moved colours, joined by lines)
    landmarks_from, landmarks_to : (l, 3) surface points (landmarks) where they were and their
        targets (reddish-purple and orange spheres joined by a line)
    """
    width, height = (int(v) for v in size)
    both = np.vstack([np.asarray(rest.points), np.asarray(result.points)])
    bounds = np.column_stack([both.min(axis=0), both.max(axis=0)]).ravel()
    diagonal = float(np.linalg.norm(np.ptp(both, axis=0)))
    marker = 0.012 * diagonal
    plotter = pv.Plotter(off_screen=True, window_size=[width, height], lighting="light kit",
                         theme=pv.themes.Theme())  # fmt: skip
    try:
        plotter.set_background(BACKGROUND, top=(0.86, 0.89, 0.94))
        plotter.add_mesh(rest, color=GHOST_COLOR, opacity=GHOST_OPACITY, smooth_shading=True,
                         show_scalar_bar=False)  # fmt: skip
        plotter.add_mesh(result, color=SURFACE_COLOR, smooth_shading=True, split_sharp_edges=True,
                         ambient=0.15, diffuse=0.8, specular=0.3, specular_power=20.0,
                         show_scalar_bar=False)  # fmt: skip
        sphere = pv.Sphere(radius=marker, theta_resolution=12, phi_resolution=8)
        labels = [["rest shape", GHOST_COLOR], ["deformed", SURFACE_COLOR]]
        for points, color, label in ((fixed, FIXED_COLOR, "fixed"),
                                     (moved_from, TARGET_COLOR, "moved: from"),
                                     (moved_to, MOVED_COLOR, "moved: to")):  # fmt: skip
            points = np.asarray(points, dtype=float).reshape(-1, 3)
            if len(points):
                glyphs = pv.PolyData(points).glyph(geom=sphere, scale=False, orient=False)
                plotter.add_mesh(glyphs, color=color, show_scalar_bar=False)
                labels.append([f"{label} ({len(points)})", color])
        _segments(plotter, moved_from, moved_to, MOVED_COLOR)
        for points, color, label in ((soft_fixed, SOFT_FIXED_COLOR, "held softly"),
                                     (soft_from, TARGET_COLOR, "moved softly: from"),
                                     (soft_to, MOVED_COLOR, "moved softly: to")):  # fmt: skip
            points = np.asarray([] if points is None else points, dtype=float).reshape(-1, 3)
            if len(points):
                plotter.add_mesh(pv.PolyData(points), color=color, point_size=SOFT_POINT_SIZE,
                                 render_points_as_spheres=True, show_scalar_bar=False)
                labels.append([f"{label} ({len(points)})", color])
        _segments(plotter, soft_from, soft_to, MOVED_COLOR)
        for points, color, label in ((landmarks_from, LANDMARK_COLOR, "landmark: from"),
                                     (landmarks_to, LANDMARK_TARGET_COLOR, "landmark: to")):
            points = np.asarray([] if points is None else points, dtype=float).reshape(-1, 3)
            if len(points):
                glyphs = pv.PolyData(points).glyph(geom=sphere, scale=False, orient=False)
                plotter.add_mesh(glyphs, color=color, show_scalar_bar=False)
                labels.append([f"{label} ({len(points)})", color])
        _segments(plotter, landmarks_from, landmarks_to, LANDMARK_TARGET_COLOR)
        legend_height = 0.22 if len(labels) <= 5 else 0.044 * len(labels)
        plotter.add_legend(labels=labels, bcolor=(1.0, 1.0, 1.0), border=True,
                           size=(0.24, legend_height),
                           loc="upper right", face="circle")  # fmt: skip
        if title:
            plotter.add_text(title, position="upper_left", font_size=10, color="black")
        plotter.camera_position = camera_for_bounds(bounds, "front", aspect=width / height, up=up)
        plotter.camera.view_angle = VIEW_ANGLE_DEG
        plotter.camera.elevation = ELEVATION_DEG
        plotter.camera.azimuth = AZIMUTH_DEG
        plotter.reset_camera_clipping_range()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda temp: plotter.screenshot(str(temp), return_img=False))
    finally:
        plotter.close()
    return path


def _segments(plotter, starts, ends, color) -> None:
    """Lines from each start (n, 3) to its end (n, 3)."""
    starts = np.asarray([] if starts is None else starts, dtype=float).reshape(-1, 3)
    ends = np.asarray([] if ends is None else ends, dtype=float).reshape(-1, 3)
    if len(starts):
        lines = pv.PolyData(np.vstack([starts, ends]))
        n = len(starts)
        lines.lines = np.column_stack([np.full(n, 2), np.arange(n), np.arange(n) + n]).ravel()
        plotter.add_mesh(lines, color=color, line_width=2.0, show_scalar_bar=False)


def annotate_deformer(deformer, result: pv.PolyData, path, *, up: str = "+z",
                      size=RENDER_SIZE, title: str = "") -> Path:  # fmt: skip
    """``render_annotated`` with every handle of a ``Deformer``: fixed and moved key points,
    vertices held or moved softly, and landmarks (surface points) with their targets."""
    points = np.asarray(deformer.mesh.points, dtype=float)
    state = deformer.node_state()
    fixed = deformer.rest_positions[state == 1]
    targets = deformer.moved_targets
    ids = np.array(list(targets), dtype=np.int64)
    starts = points[ids] if len(ids) else np.zeros((0, 3))
    ends = np.array(list(targets.values()), dtype=float).reshape(-1, 3)
    soft_ids = np.array(deformer.soft_fixed_vertex_ids, dtype=np.int64)
    soft_moved = deformer.soft_moved_targets
    soft_moved_ids = np.array(list(soft_moved), dtype=np.int64)
    handles = list(deformer.points.values())
    return render_annotated(
        result, deformer.mesh, path, fixed=fixed, moved_from=starts, moved_to=ends, up=up,
        size=size, title=title, soft_fixed=points[soft_ids] if len(soft_ids) else None,
        soft_from=points[soft_moved_ids] if len(soft_moved_ids) else None,
        soft_to=np.array(list(soft_moved.values())) if len(soft_moved_ids) else None,
        landmarks_from=np.array([h.rest for h in handles]) if handles else None,
        landmarks_to=np.array([h.target for h in handles]) if handles else None,
    )  # fmt: skip
