"""Regions and surface handles of the edit model (no Qt): Fix region, the handle radius, the
patch a click holds or a Shift-drag moves, and what a click under the pointer would do.

:class:`SurfaceHandles` is a part of :class:`~app.gui.model.EditModel` (a mix-in over its
deformer, constraints and handle groups).
"""

from __future__ import annotations

import numpy as np
from edgedeform.app.gui.records import FIXED, Change, Held
from edgedeform.core.meshops import farthest_points
from edgedeform.core.selection import vertices_within

REGION_RADIUS_OF_DIAGONAL = 0.05  # Fix region's default radius
# Surface handles: a patch of at most HANDLE_SAMPLES vertices (farthest-point samples, the
# picked vertex first) within the handle radius, held or moved together. The default radius is
# HANDLE_RADIUS_OF_EDGE × the median graph-edge length, clipped to the diagonal fractions below.
HANDLE_SAMPLES = 16
HANDLE_RADIUS_OF_EDGE = 0.6
HANDLE_RADIUS_MIN_OF_DIAGONAL = 0.005
HANDLE_RADIUS_MAX_OF_DIAGONAL = 0.15


class SurfaceHandles:
    """Regions and surface handles (mix-in of ``EditModel``)."""

    def default_region_radius(self) -> float:
        """Fix region's default radius: 5 % of the bounding-box diagonal."""
        self.require_graph()
        return REGION_RADIUS_OF_DIAGONAL * float(self.deformer.tri.bbox_diagonal)

    def vertices_near(self, vertex_id: int, radius: float) -> np.ndarray:
        """User vertex ids within ``radius`` of a vertex, measured on the rest shape (so a region
        does not depend on the deformation shown)."""
        self.require_graph()
        rest = np.asarray(self.deformer.tri.points, dtype=np.float64)
        return vertices_within(rest, rest[int(vertex_id)], float(radius))

    def hold_region(self, vertex_id: int, radius: float | None = None) -> Change | None:
        """Fix region: hold every free vertex within ``radius`` (default 5 % of the diagonal)
        where it is now, one undo step."""
        radius = self.default_region_radius() if radius is None else float(radius)
        ids = [int(v) for v in self.vertices_near(vertex_id, radius) if v not in self._constraints]
        return self.hold(ids, "fix region")

    def default_handle_radius(self) -> float:
        """Surface-handle radius for the graph: HANDLE_RADIUS_OF_EDGE × the median graph-edge
        length, between HANDLE_RADIUS_MIN/MAX_OF_DIAGONAL of the diagonal."""
        self.require_graph()
        d = self.deformer
        diagonal = float(d.tri.bbox_diagonal)
        e = d.graph_edges
        if len(e):
            lengths = np.linalg.norm(d.rest_positions[e[:, 0]] - d.rest_positions[e[:, 1]], axis=1)
            radius = HANDLE_RADIUS_OF_EDGE * float(np.median(lengths))
        else:
            radius = HANDLE_RADIUS_MIN_OF_DIAGONAL * diagonal
        return float(np.clip(radius, HANDLE_RADIUS_MIN_OF_DIAGONAL * diagonal,
                             HANDLE_RADIUS_MAX_OF_DIAGONAL * diagonal))  # fmt: skip

    def current_handle_radius(self) -> float:
        """The handle radius in use (the user's, else the default)."""
        return self.default_handle_radius() if self.handle_radius is None else self.handle_radius

    def handle_patch(self, vertex_id: int) -> np.ndarray:
        """The vertices a surface handle at ``vertex_id`` constrains: the vertex itself and up to
        HANDLE_SAMPLES − 1 farthest-point samples within the handle radius (rest shape) that are
        not key points — a key point is a node, held by its own clicks, and a patch that took one
        would hold it exactly and leave it held when the handle is clicked off (the collapse's
        key points are surface vertices)."""
        near = self.vertices_near(vertex_id, self.current_handle_radius())
        near = near[~np.array([self.deformer.is_key_point(int(v)) for v in near], dtype=bool)]
        near = np.union1d(near, [int(vertex_id)])
        first = int(np.flatnonzero(near == int(vertex_id))[0])
        rest = np.asarray(self.deformer.tri.points, dtype=np.float64)[near]
        return near[farthest_points(rest, HANDLE_SAMPLES, first)]

    def handles_near(self, vertex_id: int) -> list[int]:
        """The surface handle at a vertex, ascending: the constrained vertices that are not key
        points within the handle radius, with every vertex of their handle groups (a patch held
        or dragged together, however far it reaches from the vertex clicked)."""
        near = set(self.vertices_near(vertex_id, self.current_handle_radius()).tolist())
        near.add(int(vertex_id))
        soft = self.soft_handles()
        found = {v for v in soft if v in near}
        groups = {self._group_of[v] for v in found if v in self._group_of}
        found |= {v for v, g in self._group_of.items() if g in groups and v in soft}
        return sorted(found)

    def drag_patch(self, vertex_id: int) -> np.ndarray:
        """What a Shift-drag at a vertex moves: the handle there (``handles_near``) when there
        is one, else a new patch (``handle_patch``)."""
        found = self.handles_near(vertex_id)
        if not found:
            return self.handle_patch(vertex_id)
        rest = np.asarray(self.deformer.tri.points, dtype=np.float64)[found]
        start = int(np.argmin(np.linalg.norm(rest - self.deformer.tri.points[int(vertex_id)],
                                             axis=1)))  # fmt: skip
        found = np.asarray(found, dtype=np.int64)
        return np.concatenate([[found[start]], np.delete(found, start)])

    def toggle_handle(self, vertex_id: int) -> Change | None:
        """A click on the surface: free the handle there, else hold a new patch where it is."""
        found = self.handles_near(vertex_id)
        if found:
            return self.release_many(found, "release handle")
        ids = [int(v) for v in self.handle_patch(vertex_id) if int(v) not in self._constraints]
        return self.hold(ids, "hold handle", group=True)

    def release_at(self, vertex_id: int) -> Change | None:
        """A right-click on the surface: free the handle there (None when there is none)."""
        found = self.handles_near(vertex_id)
        if int(vertex_id) in self._constraints and int(vertex_id) not in found:
            found.append(int(vertex_id))
        return self.release_many(found, "release handle") if found else None

    def hover_hint(self, vertex_id: int | None, node: int | None) -> str:
        """What a click at the pointer would do, in words (the status bar's hover text)."""
        if self.deformer is None:
            return ""
        if node is not None:
            c = self.constraint_of(self.node_vertex_id(node))
            if c is None:
                return f"node {node}: click holds it here, drag moves it"
            if isinstance(c, Held) or c == FIXED:
                return f"node {node} (held): click or right-click frees it, drag moves it"
            return f"node {node} (moved): click holds it here, right-click frees it, drag moves it"
        if vertex_id is None:
            return ""
        found = self.handles_near(vertex_id)
        if found:
            return (f"handle of {len(found)} vertices: click or right-click frees it, "
                    "Shift+drag moves it")  # fmt: skip
        return (f"surface: click holds {len(self.handle_patch(vertex_id))} vertices here "
                "(a handle), Shift+drag moves them")  # fmt: skip

    def node_states(self) -> np.ndarray:
        """(m,) int8 for drawing: 0 free, 1 fixed or held, 2 moved."""
        self.require_graph()
        state = self.deformer.node_state()
        for vid, value in self._constraints.items():
            if isinstance(value, Held) and self.deformer.is_key_point(vid):
                state[self.deformer.node_of(vid)] = 1
        return state
