"""Drags and frames of the edit model (no Qt): a drag's live frames (warm-started, possibly in
a worker thread), the exact frame after every change, the drag proxy's frames and distortion.

:class:`DragFrames` is a part of :class:`~app.gui.model.EditModel` (a mix-in over its
deformer and constraints); see :mod:`app.gui.model` for why exact frames solve cold.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import replace

import numpy as np
from edgedeform.app.gui.proxy import Proxy, deform_proxy
from edgedeform.app.gui.records import Change, Frame, frozen
from edgedeform.core.deformer import DeformStats
from edgedeform.core.distortion import VertexDistortion
from edgedeform.core.errors import EdgeDeformError
from edgedeform.core.skin import Skin, blend_normals, blend_points


class DragFrames:
    """Dragging and solving (mix-in of ``EditModel``)."""

    # -- dragging -------------------------------------------------------------------------------

    @property
    def dragging(self) -> bool:
        return self._drag is not None

    def begin_drag(self, vertex_id: int, patch: Iterable[int] | None = None) -> None:
        """Start moving a vertex (key point or soft handle), or a surface patch around it
        (``patch``: the vertices that move rigidly with it, see ``handle_patch``); nothing is
        recorded until ``end_drag``."""
        self.require_graph()
        self.require_idle()
        anchor = int(vertex_id)
        ids = [anchor] + [int(v) for v in (() if patch is None else patch) if int(v) != anchor]
        for v in ids:
            self.deformer.is_key_point(v)  # ConstraintError for a vertex the mesh lacks
        bases = self.current_positions(ids)
        self._drag = {v: self._constraints.get(v) for v in ids}
        self._drag_base = dict(zip(ids, bases, strict=True))
        self._drag_anchor = anchor
        self._drag_target = None

    def drag_to(self, target: Iterable[float]) -> None:
        """Move the dragged vertex to ``target``, a patch by the same offset (deformer only; safe
        from the live worker thread)."""
        if self._drag is None:
            raise EdgeDeformError("no drag is in progress.")
        point = np.asarray(frozen(tuple(target)), dtype=np.float64)
        offset = point - self._drag_base[self._drag_anchor]
        targets = {
            v: point if v == self._drag_anchor else base + offset
            for v, base in self._drag_base.items()
        }
        self.deformer.move(targets)
        self._drag_target = {v: frozen(t) for v, t in targets.items()}
        self._solution_current = False

    def end_drag(self) -> Change | None:
        """Finish the drag as one undo step (None when nothing moved)."""
        if self._drag is None:
            return None
        before, targets = self._drag, self._drag_target
        self._drag = self._drag_target = self._drag_anchor = None
        self._drag_base = {}
        if targets is None:
            return None
        # The constraint dict still holds ``before``; the deformer already holds the targets.
        # A drag that settled at its last target already holds the exact solution for them.
        settled = self._solution_current
        change = self._change("move", targets, group=len(targets) > 1)
        if change is not None and settled:
            self._solution_current = True
        if change is None:
            for v, value in before.items():
                self._apply_to(self.deformer, v, value)
        return change

    def cancel_drag(self) -> None:
        """Abandon the drag and put the vertices back as they were."""
        if self._drag is None:
            return
        before = self._drag
        self._drag = self._drag_target = self._drag_anchor = None
        self._drag_base = {}
        for v, value in before.items():
            self._apply_to(self.deformer, v, value)

    # -- solving --------------------------------------------------------------------------------

    def exact_frame(self) -> Frame:
        """Solve cold under the current constraints (the reproducible result)."""
        self.require_graph()
        self._ensure_solved()
        return self._frame(exact=True)

    def _ensure_solved(self) -> None:
        if not self._solution_current:
            self.deformer.solve(cold=True)
            self._solution_current = True

    def live_frame(
        self, target: Iterable[float] | None = None, *, proxy: bool = False,
        track: np.ndarray | None = None, settle: bool = False,
    ) -> Frame:  # fmt: skip
        """One drag frame: move the dragged node to ``target`` and warm-start a few iterations.

        With ``proxy`` (and a proxy for the graph) only the drag proxy is blended, and the user
        vertices ``track`` (t,) are blended on their own into ``Frame.tracked``. With ``settle``
        (the pointer rests, ``LiveDrag``) the frame solves cold instead: the exact solution the
        release will show. Warm frames can differ from it by far more than their lag: on the 48k
        horse with farthest-point nodes, its hooves held by one node each, the cold solve stops
        at the iteration limit with a hoof turned by 40 degrees from the warm frames' (issue 22,
        item 10).
        """
        self.require_graph()
        if target is not None:
            self.drag_to(target)
        if settle:
            self._solution_current = False
            self._ensure_solved()
        else:
            self._solution_current = False  # a live frame is not the exact solution
            self.deformer.solve(max_iterations=self.live_iterations)
        chosen = self.proxy if proxy else None
        frame = self._frame(exact=False) if chosen is None else self._proxy_frame(chosen, track)
        return replace(frame, settled=True) if settle else frame

    def _proxy_frame(self, proxy: Proxy, track: np.ndarray | None) -> Frame:
        deformer = self.deformer
        start = time.perf_counter()
        rotations, translations = deformer.transforms()
        points, normals = deform_proxy(proxy, deformer.rest_positions, rotations, translations)
        tracked = None
        if track is not None and len(track):
            ids = np.asarray(track, dtype=np.int64)
            skin = deformer.skin
            tracked = blend_points(deformer.tri.points[ids], Skin(skin.node_ids[ids],
                                   skin.weights[ids]), deformer.rest_positions, rotations,
                                   translations)  # fmt: skip
        blend_ms = (time.perf_counter() - start) * 1e3
        stats = replace(deformer.stats, blend_ms=blend_ms)
        nodes = deformer.rest_positions + translations
        return Frame(points, normals, nodes, stats, 0.0, False, proxy=True, tracked=tracked)

    def distortion(self, points: np.ndarray) -> np.ndarray:
        """(n_user,) per-point ARAP energy a_i (``core.distortion``) of user points (n_user, 3)
        against the rest shape; zeros before a graph exists."""
        if self.deformer is None:
            return np.zeros(len(points))
        tri = self.deformer.tri
        if getattr(self, "_distortion_of", None) is not tri:
            self._distortion = VertexDistortion(tri.vertices, tri.faces, tri.user_to_vertex)
            self._distortion_of = tri
        return self._distortion(points)

    def rest_frame(self) -> Frame:
        """The undeformed mesh (before a graph exists)."""
        if self.mesh is None or self.rest_normals is None:
            raise EdgeDeformError("there is no mesh; open one first.")
        points = np.asarray(self.mesh.points, dtype=np.float64)
        return Frame(points, self.rest_normals, np.zeros((0, 3)),
                     DeformStats(0, 0.0, "rest", 0, 0.0, 0.0), 0.0, True)  # fmt: skip

    def _frame(self, exact: bool) -> Frame:
        deformer = self.deformer
        start = time.perf_counter()
        rotations, translations = deformer.transforms()
        # Blended here, not by ``deformed_points``: that would solve again after a hold.
        points = blend_points(deformer.tri.points, deformer.skin, deformer.rest_positions,
                              rotations, translations)  # fmt: skip
        blend_ms = (time.perf_counter() - start) * 1e3
        start = time.perf_counter()
        normals = blend_normals(self.rest_normals, deformer.skin, rotations)
        normals_ms = (time.perf_counter() - start) * 1e3
        stats = replace(deformer.stats, blend_ms=blend_ms)
        nodes = deformer.rest_positions + translations
        return Frame(points, normals, nodes, stats, normals_ms, exact)
