"""Picking and dragging key points with the mouse; the camera keeps the rest of the mouse.

:class:`NodeInteractorStyle` (``app.gui.style``) is VTK's trackball-camera style with the button
handlers replaced:
a left or right press is first offered to the :class:`NodeEditor`, which picks the node sphere
under the pointer (``Scene.node_at``). On a node, the press is the editor's:

* left press and release within ``CLICK_TOLERANCE_PX``: hold it where it is now, or free a held
  one (``EditModel.toggle_fixed``);
* left press, move, release: drag the node in the plane through it that faces the camera —
  every move maps the pointer to that plane and asks :class:`LiveDrag` for a frame (coalesced),
  the release records one undo step and shows the exact (cold-solved) result;
* right press: release the node (free it).

On the surface away from a node (``Scene.surface_vertex_at``: the picked triangle's corner
nearest to the pick), a click or drag works on a surface handle, a patch of vertices around the
vertex there (``EditModel.handle_patch``, the handle radius):

* left press and release within ``CLICK_TOLERANCE_PX``: hold a patch there where it is now, or
  free the handle there (the press still goes to the camera, so a plain left drag on the surface
  rotates as before);
* Shift+left press, move, release: drag the patch (same plane math; it moves rigidly with the
  pointer, the graph spreads the motion smoothly around it);
* right press on a handle: release it.

Hovering (no button) asks the model what a click there would do (``EditModel.hover_hint``),
after the pointer rested ``HOVER_DELAY_MS``; the window shows it in the status bar and the scene
marks the handle radius around the pointer.

What a drag draws (``NodeEditor._begin_display``): when the last full-resolution frames took
longer than ``DRAG_RENDER_BUDGET_MS`` to render (software OpenGL on a big scan) and the graph
has a drag proxy (``EditModel.proxy``), drag frames show the proxy deformed by the same node
transforms; when drag frames still render slower than the budget twice in a row, the rest of
the drag, and later drags of the graph, render at 1/``REDUCED_SCALE`` of the pixels
(``Scene.set_render_scale``). The release always shows the full mesh at full resolution. On a
GPU the full mesh renders in a few ms, so neither is used: nothing is drawn coarser than needed.

Anywhere else the event goes to the camera unchanged (left rotate, middle pan, right or wheel
zoom). The plane math: at the press the plane through the node's drawn centre with the view
direction as normal is fixed; every pointer position is cast as a ray (through the near and far
clipping planes) and met with that plane, and the node moves by the difference from where the
press ray met it: ``target = anchor + hit(x, y) − hit(x₀, y₀)``. The pointer therefore keeps its
grip on the sphere, and the plane stays put while the clipping range follows the deforming mesh.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from edgedeform.app.gui.live import LiveDrag
from edgedeform.app.gui.model import EditModel, Frame, is_held
from edgedeform.app.gui.scene import Scene
from edgedeform.app.gui.style import CLICK_TOLERANCE_PX, NodeInteractorStyle  # noqa: F401
from PySide6.QtCore import QObject, QTimer, Signal

HOVER_DELAY_MS = 80
FPS_WINDOW_S = 1.0
FRAME_LOG_LENGTH = 10_000
# Colour live drag frames by distortion up to this many points: a_i costs ~4.6 µs a point on the
# 2-core test machine (the batched 3 × 3 SVD dominates), ~23 ms for the 5k lion, 335 ms for the
# 48k horse; bigger meshes are coloured on release only.
DISTORTION_LIVE_MAX_POINTS = 5_000
# Render time above which a drag draws coarser (proxy, then ½ resolution): half of a frame at
# 24 fps, the rest being solve, upload and Qt's composition of the window (docs/BENCHMARKS.md).
DRAG_RENDER_BUDGET_MS = 0.5 * 1e3 / 24
REDUCED_SCALE = 2  # render 1/REDUCED_SCALE of the pixels per axis while a drag is too slow
SLOW_RENDERS = 2  # consecutive slow drag renders before the resolution drops
EXACT_RENDERS_KEPT = 3  # full-resolution render times the proxy decision looks at (their min)


class NodeEditor(QObject):
    """Connects picks and drags to the model, the live solver and the scene.

    Signals
    -------
    frame_shown(Frame, float)
        After a frame was drawn, with the render time in ms.
    error(str)
        A user-facing message (an edit the model refused).
    """

    frame_shown = Signal(object, float)
    error = Signal(str)
    hint = Signal(str)  # what a click under the pointer would do ("" for nothing)

    def __init__(
        self, model: EditModel, scene: Scene, live: LiveDrag, parent: QObject | None = None
    ) -> None:
        super().__init__(parent)
        self.model = model
        self.scene = scene
        self.live = live
        self.enabled = True
        self.last_node: int | None = None
        self.last_vertex: int | None = None  # surface vertex picked last
        self.last_surface_point: np.ndarray | None = None  # world point picked on the surface
        self.frame_log: deque[dict[str, float]] = deque(
            maxlen=FRAME_LOG_LENGTH
        )  # drawn live frames
        self._frame_times: deque[float] = deque()
        self._drag: tuple[int | None, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._drag_states: np.ndarray | None = None
        self.fps = 0.0
        self.exact_render_ms: deque[float] = deque(maxlen=EXACT_RENDERS_KEPT)
        self.drag_scale = 1  # resolution divisor for drags of this graph (grows when slow)
        self._slow_renders = 0
        self._pending_scale: int | None = None  # resolution for the next drag render
        self._scene_proxy = None  # the model's Proxy the scene holds
        self._drag_xy: tuple[int, int] | None = None  # the pointer of the newest drag target
        self._hover_xy: tuple[int, int] | None = None
        self._hover_timer = QTimer(self)
        self._hover_timer.setSingleShot(True)
        self._hover_timer.setInterval(HOVER_DELAY_MS)
        self._hover_timer.timeout.connect(self._show_hover)
        live.frame_ready.connect(self._show_live)
        live.failed.connect(self.error)
        model.subscribe(self._on_model)

    # -- model events ---------------------------------------------------------------------------

    def _on_model(self, event: str) -> None:
        if event == "mesh":
            self.scene.set_mesh(self.model.mesh, self.model.rest_frame())
            self.scene.reset_camera()
            self.render()
        elif event == "graph":
            self.drag_scale = 1
            self.exact_render_ms.clear()
            d = self.model.deformer
            self.scene.set_graph(d.rest_positions, d.graph_edges, d.tri.bbox_diagonal)
            self.show_exact()
        elif event == "constraints":
            self.show_exact()

    def show_exact(self) -> Frame | None:
        """Solve cold, draw the result and the node states."""
        if self.model.deformer is None or self.model.dragging:
            return None
        frame = self.model.exact_frame()
        soft = self.model.soft_handles()
        self.scene.set_handles(soft, moved=[v for v, c in soft.items() if not is_held(c)])
        self.scene.update(frame)
        self.scene.set_node_states(self.model.node_states())
        self._paint_distortion(frame)
        render_ms = self.render()
        self.exact_render_ms.append(render_ms)
        self.frame_shown.emit(frame, render_ms)
        return frame

    def _paint_distortion(self, frame: Frame) -> None:
        """Colour by a_i when the toggle is on: every exact frame, and live frames of meshes up
        to ``DISTORTION_LIVE_MAX_POINTS`` points (where it costs a few ms)."""
        if not self.scene.distortion_on:
            return
        if frame.exact or len(frame.points) <= DISTORTION_LIVE_MAX_POINTS:
            self.scene.set_distortion(self.model.distortion(frame.points), fit=frame.exact)

    # -- what a drag draws ----------------------------------------------------------------------

    def _begin_display(self) -> None:
        """Choose proxy and resolution for the drag that starts (module docstring)."""
        self._drag_xy = None  # the pointer of the newest target
        slow = bool(self.exact_render_ms) and min(self.exact_render_ms) > DRAG_RENDER_BUDGET_MS
        proxy = self.model.proxy if slow else None
        if proxy is not None and proxy is not self._scene_proxy:
            self.scene.set_proxy(proxy.points, proxy.faces, proxy.normals)
            self._scene_proxy = proxy
        self.live.proxy = proxy is not None
        self.live.track = np.asarray(self.scene.handle_ids, dtype=np.int64)
        self._slow_renders = 0
        # The resolution changes with the drag's first render, not now: a render window whose
        # size changed shows, until it renders again, its old picture's lower-left part
        # stretched over the view (a one-frame flash when the event loop paints in between).
        self._pending_scale = self.drag_scale
        self.scene.set_coarse_nodes(slow or self.drag_scale > 1)

    def _end_display(self) -> None:
        """Back to full resolution (the exact frame that follows shows the full surface, in the
        same call: no event is handled in between)."""
        self._pending_scale = None
        self.scene.set_render_scale(1)
        self.scene.set_coarse_nodes(False)

    def _after_drag_render(self, render_ms: float) -> None:
        self._slow_renders = self._slow_renders + 1 if render_ms > DRAG_RENDER_BUDGET_MS else 0
        if self._slow_renders >= SLOW_RENDERS and self.drag_scale < REDUCED_SCALE:
            self.drag_scale = REDUCED_SCALE
            self._pending_scale = self.drag_scale  # applied with the next frame's render
            self.scene.set_coarse_nodes(True)

    def render(self) -> float:
        """Render now; the time it took in ms."""
        start = time.perf_counter()
        self.scene.plotter.render()
        return (time.perf_counter() - start) * 1e3

    # -- NodeInteractorStyle's handler ----------------------------------------------------------

    def node_at(self, x: int, y: int) -> int | None:
        """Node under display (x, y) when editing is possible, else None."""
        if not self.enabled or self.model.deformer is None or self.model.dragging:
            return None
        return self.scene.node_at(x, y)

    def surface_vertex_at(self, x: int, y: int) -> int | None:
        """User vertex of the surface under display (x, y) when editing is possible, else None;
        remembers the picked point (for Fix region)."""
        if not self.enabled or self.model.deformer is None or self.model.dragging:
            return None
        found = self.scene.surface_vertex_at(x, y)
        if found is None:
            return None
        self.last_vertex, self.last_surface_point = found
        return found[0]

    def click_vertex(self, vertex: int) -> None:
        """A click on the surface: hold a handle patch there, or free the handle there."""
        try:
            self.model.toggle_handle(vertex)
        except Exception as exc:  # noqa: BLE001
            self.error.emit(str(exc))
        self._hover_xy = None

    def release_handle(self, vertex: int) -> bool:
        """A right-click on the surface: free the handle there; False when there is none."""
        try:
            return self.model.release_at(vertex) is not None
        except Exception as exc:  # noqa: BLE001
            self.error.emit(str(exc))
            return True

    def hover(self, x: int, y: int) -> None:
        """The pointer moved with no button held: describe the click there once it rests."""
        if not self.enabled or self.model.deformer is None or self.model.dragging:
            return
        self._hover_xy = (x, y)
        self._hover_timer.start()

    def _show_hover(self) -> None:
        if self._hover_xy is None or not self.enabled or self.model.deformer is None:
            return
        if self.model.dragging:
            return
        x, y = self._hover_xy
        node = self.scene.node_at(x, y)
        found = None if node is not None else self.scene.surface_vertex_at(x, y)
        vertex = None if found is None else found[0]
        try:
            text = self.model.hover_hint(vertex, node)
        except Exception:  # noqa: BLE001 - a hint must never interrupt the user
            text = ""
        point = None if found is None else found[1]
        if self.scene.set_hover(point, self.model.current_handle_radius()):
            self.render()
        self.hint.emit(text)

    def begin_vertex_drag(self, vertex: int, x: int, y: int) -> bool:
        """Start dragging the surface handle patch around a vertex, grabbed at display (x, y)."""
        anchor = np.array(self.scene.surface.points[vertex], dtype=float)
        normal = self.scene.view_direction()
        grab = self.scene.pointer_on_plane(x, y, anchor, normal)
        if grab is None:
            return False
        try:
            patch = self.model.drag_patch(vertex)
            self.live.begin(vertex, patch)
        except Exception as exc:  # noqa: BLE001
            self.error.emit(str(exc))
            return False
        self.last_vertex = vertex
        self._drag = (None, anchor, normal, grab)
        soft = {int(v) for v in patch if not self.model.deformer.is_key_point(int(v))}
        handles = self.model.soft_handles()
        moved = soft | {v for v, c in handles.items() if not is_held(c)}
        self.scene.set_handles(set(handles) | soft, moved=moved)
        self.scene.set_hover(None, 0.0)
        self._begin_display()
        self._frame_times.clear()
        self.fps = 0.0
        return True

    def click_node(self, node: int) -> None:
        self.last_node = node
        self._edit(self.model.toggle_fixed, node)

    def release_node(self, node: int) -> None:
        self.last_node = node
        self._edit(self.model.release, node)

    def _edit(self, verb, node: int) -> None:
        try:
            verb(self.model.node_vertex_id(node))
        except Exception as exc:  # noqa: BLE001 - shown to the user, the scene stays as it was
            self.error.emit(str(exc))

    def begin_drag(self, node: int, x: int, y: int) -> bool:
        """Start dragging ``node`` grabbed at display (x, y); False when it cannot be."""
        anchor = self.scene.node_points[node]
        normal = self.scene.view_direction()
        grab = self.scene.pointer_on_plane(x, y, anchor, normal)
        if grab is None:
            return False
        try:
            self.live.begin(self.model.node_vertex_id(node))
        except Exception as exc:  # noqa: BLE001
            self.error.emit(str(exc))
            return False
        self.last_node = node
        self._drag = (node, anchor, normal, grab)
        self.scene.set_hover(None, 0.0)
        self._drag_states = self.model.node_states()
        self._drag_states[node] = 2
        self.scene.set_node_states(self._drag_states)
        self._begin_display()
        self._frame_times.clear()
        self.fps = 0.0
        return True

    def drag_target(self, x: int, y: int) -> np.ndarray | None:
        """World target of the dragged node for the pointer at display (x, y)."""
        _, anchor, normal, grab = self._drag
        hit = self.scene.pointer_on_plane(x, y, anchor, normal)
        return None if hit is None else anchor + (hit - grab)

    def drag(self, x: int, y: int) -> None:
        if self._drag is not None:
            target = self.drag_target(x, y)
            if target is not None:
                self._drag_xy = (x, y)
                self.live.request(target)

    def end_drag(self, x: int | None = None, y: int | None = None) -> None:
        """Finish the drag, with the pointer last at display (x, y) when given.

        The full resolution comes back first, so the final target is mapped with the widget's
        own projection (at a reduced resolution the window's rounded size changes the aspect
        ratio slightly, and a drag frame's target may be off by under half a pixel).
        """
        if self._drag is None:
            return
        self._end_display()
        # A release where the pointer rested keeps the rested frame's target: the settled frame
        # on screen is then what the release gives, bit for bit (a cold solve can turn a
        # leaf-held part for a sub-pixel change of the target, issue 22 item 10).
        rested = self.live.settled and (x, y) == self._drag_xy
        if x is not None and y is not None and not rested:
            self.drag(x, y)
        self._drag = None
        try:
            change = self.live.finish()
        except Exception as exc:  # noqa: BLE001
            self.error.emit(str(exc))
            self.live.cancel()
            change = None
        if change is None:  # nothing recorded: draw the state as it is
            self.show_exact()

    def cancel_drag(self) -> None:
        """Abandon a drag in progress (Esc)."""
        if self._drag is None:
            return
        self._drag = None
        self._end_display()
        self.live.cancel()
        self.show_exact()

    @property
    def dragging(self) -> bool:
        return self._drag is not None

    def _show_live(self, frame: Frame) -> None:
        if self._drag is None:
            return
        start = time.perf_counter()
        self.scene.update(frame)
        upload_ms = (time.perf_counter() - start) * 1e3
        self._paint_distortion(frame)
        if self._pending_scale is not None:
            self.scene.set_render_scale(self._pending_scale)
            self._pending_scale = None
        render_ms = self.render()
        self._after_drag_render(render_ms)
        now = time.perf_counter()
        self._frame_times.append(now)
        while self._frame_times and now - self._frame_times[0] > FPS_WINDOW_S:
            self._frame_times.popleft()
        if len(self._frame_times) > 1:
            self.fps = (len(self._frame_times) - 1) / (self._frame_times[-1] - self._frame_times[0])
        s = frame.stats
        self.frame_log.append({
            "solve_ms": s.solve_ms, "blend_ms": s.blend_ms, "normals_ms": frame.normals_ms,
            "upload_ms": upload_ms, "render_ms": render_ms, "iterations": s.iterations,
            "frame_ms": s.solve_ms + s.blend_ms + frame.normals_ms + upload_ms + render_ms,
            "proxy": bool(frame.proxy), "scale": self.scene.render_scale, "time": now,
            "vertices": len(frame.points),
        })  # fmt: skip
        self.frame_shown.emit(frame, render_ms)
