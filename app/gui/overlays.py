"""What the 3-D view draws to explain the model: the distortion colouring with its bar, the rest
shape's ghost and the help text (a part of :class:`~app.gui.scene.Scene`, a mix-in over its
plotter, surface and actors).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv

TEXT_COLOR = (0.15, 0.15, 0.15)
# Distortion colouring: the per-vertex ARAP energy a_i (core.distortion), a relative RMS edge
# error after the best local rotation, drawn in percent on viridis (colour-blind safe, light =
# more). The bar runs from 0 to a round number just above the DISTORTION_QUANTILE of the
# values shown (fitted on every exact frame, kept during a drag so colours compare while it
# runs), at least DISTORTION_MIN_TOP percent: a fixed 0 … 10 % scale left most of a bent
# body at its top colour and a stiff one all dark.
DISTORTION_NAME = "distortion"
DISTORTION_TITLE = "edge error (%)"
DISTORTION_QUANTILE = 0.98
DISTORTION_MIN_TOP = 0.1
DISTORTION_CMAP = "viridis"
# The rest shape's ghost: a light grey, translucent copy drawn behind coincident surface.
GHOST_COLOR = (0.55, 0.60, 0.68)
GHOST_OPACITY = 0.25


def distortion_top(percent: np.ndarray) -> float:
    """Top of the distortion colour bar: the ``DISTORTION_QUANTILE`` of the values (percent),
    rounded up to 1, 2 or 5 × 10^k, at least ``DISTORTION_MIN_TOP``."""
    values = np.asarray(percent, dtype=np.float64).reshape(-1)
    high = float(np.quantile(values, DISTORTION_QUANTILE)) if len(values) else 0.0
    high = max(high, DISTORTION_MIN_TOP)
    exponent = np.floor(np.log10(high))
    for step in (1.0, 2.0, 5.0, 10.0):
        top = step * 10.0**exponent
        if top >= high * (1 - 1e-12):
            return float(top)
    return float(10.0 ** (exponent + 1))


class Overlays:
    """Distortion, ghost and help text (mix-in of ``Scene``)."""

    def set_distortion(self, values: np.ndarray | None, fit: bool = True) -> None:
        """Colour the surface by (n_user,) a_i values (``core.distortion``, drawn in percent);
        None: plain colour.

        The values are written into the drawn data in place after the first call; with
        ``fit`` the colour bar's top is fitted to them (``distortion_top``), else kept.
        """
        self.distortion_on = values is not None
        if self.surface is None or self.surface_actor is None:
            return
        mapper = self.surface_actor.GetMapper()
        if values is None:
            mapper.SetScalarVisibility(False)
            self._remove_distortion_bar()
            return
        values = 100.0 * np.asarray(values, dtype=np.float64).reshape(-1)
        if fit:
            self.distortion_top = distortion_top(values)
            mapper.SetScalarRange(0.0, self.distortion_top)
        data = self.surface.point_data
        if DISTORTION_NAME in data and len(data[DISTORTION_NAME]) == len(values):
            data[DISTORTION_NAME][:] = values
            self.surface.GetPointData().GetArray(DISTORTION_NAME).Modified()
        else:
            data[DISTORTION_NAME] = values
            data.active_normals_name = "Normals"
        mapper.SetScalarVisibility(True)
        if self.distortion_bar is None:
            self.distortion_bar = self.plotter.add_scalar_bar(
                title=DISTORTION_TITLE, mapper=mapper, n_labels=3, fmt="%.3g", color=TEXT_COLOR,
                vertical=True, position_x=0.86, position_y=0.08, width=0.06, height=0.35,
                title_font_size=12, label_font_size=11, render=False,
            )  # fmt: skip

    def _remove_distortion_bar(self) -> None:
        if self.distortion_bar is not None:
            self.plotter.remove_scalar_bar(DISTORTION_TITLE, render=False)
            self.distortion_bar = None

    def set_ghost(self, on: bool) -> None:
        """Show the rest shape as a translucent ghost behind the deformed surface."""
        self.ghost_on = bool(on)
        self._apply_ghost()

    def _apply_ghost(self) -> None:
        if self.ghost_actor is not None:
            self.plotter.remove_actor(self.ghost_actor, render=False)
            self.ghost_actor = None
        if not self.ghost_on or self.surface is None or self._rest_points is None:
            return
        ghost = pv.PolyData(self._rest_points.copy(), faces=self.surface.faces)
        self.ghost_actor = self.plotter.add_mesh(
            ghost, color=GHOST_COLOR, opacity=GHOST_OPACITY, smooth_shading=False,
            show_scalar_bar=False, name="ghost", reset_camera=False, render=False, lighting=True,
        )  # fmt: skip
        self.ghost_actor.SetPickable(False)
        # Where the surface has not moved, the ghost lies on it: push the ghost back in depth.
        mapper = self.ghost_actor.GetMapper()
        mapper.SetResolveCoincidentTopologyToPolygonOffset()
        mapper.SetRelativeCoincidentTopologyPolygonOffsetParameters(4.0, 4.0)

    def set_help_visible(self, visible: bool) -> None:
        self.help_visible = bool(visible)
        self.help_actor.SetVisibility(self.help_visible and self.render_scale == 1)
