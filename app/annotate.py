"""Headless pictures that explain themselves: the deformed mesh over a ghost of its rest shape,
fixed and moved handles as markers with a legend, seen obliquely so a bend shows in 3-D.

Used by ``edgedeform demo`` and ``edgedeform render --annotate`` (opt in: the plain render stays
the regression baseline). Colours are Okabe & Ito's (colour-blind safe), as in the GUI.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from edgedeform.app.render import BACKGROUND, SURFACE_COLOR, VIEW_ANGLE_DEG, camera_for_bounds, pv
from edgedeform.core.output import write_atomically

GHOST_COLOR = (0.55, 0.60, 0.68)
GHOST_OPACITY = 0.3
FIXED_COLOR = (0.0, 114 / 255, 178 / 255)  # blue
MOVED_COLOR = (213 / 255, 94 / 255, 0.0)  # vermillion
TARGET_COLOR = (0.0, 158 / 255, 115 / 255)  # bluish green: where a moved handle started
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
    size: tuple[int, int] = (800, 600),
    title: str = "",
) -> Path:
    """Write a PNG: ``result`` over the ghost of ``rest``, markers and a legend (atomically).

    Parameters
    ----------
    result, rest : the deformed and the undeformed mesh (same points order)
    fixed : (f, 3) positions of fixed handles (blue spheres)
    moved_from, moved_to : (k, 3) rest and target positions of moved handles (green, vermillion
        spheres joined by a line)
    up : the up axis of the views (``app.render.UP_AXES``)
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
        starts = np.asarray(moved_from, dtype=float).reshape(-1, 3)
        ends = np.asarray(moved_to, dtype=float).reshape(-1, 3)
        if len(starts):
            lines = pv.PolyData(np.vstack([starts, ends]))
            n = len(starts)
            lines.lines = np.column_stack([np.full(n, 2), np.arange(n), np.arange(n) + n]).ravel()
            plotter.add_mesh(lines, color=MOVED_COLOR, line_width=2.0, show_scalar_bar=False)
        plotter.add_legend(labels=labels, bcolor=(1.0, 1.0, 1.0), border=True, size=(0.24, 0.22),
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


def annotate_deformer(deformer, result: pv.PolyData, path, *, up: str = "+z",
                      size=(800, 600), title: str = "") -> Path:  # fmt: skip
    """``render_annotated`` with a ``Deformer``'s fixed and moved key points."""
    state = deformer.node_state()
    fixed = deformer.rest_positions[state == 1]
    targets = deformer.moved_targets
    ids = np.array(list(targets), dtype=np.int64)
    starts = np.asarray(deformer.mesh.points, dtype=float)[ids] if len(ids) else np.zeros((0, 3))
    ends = np.array(list(targets.values()), dtype=float).reshape(-1, 3)
    return render_annotated(result, deformer.mesh, path, fixed=fixed, moved_from=starts,
                            moved_to=ends, up=up, size=size, title=title)  # fmt: skip
