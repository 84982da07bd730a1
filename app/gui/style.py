"""The interactor style of the 3-D view: VTK's trackball camera with the button handlers
replaced, so that presses on a node, a surface handle or a landmark go to the
:class:`~app.gui.interaction.NodeEditor` (what each gesture does: ``app.gui.interaction``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pyvista.plotting.render_window_interactor import (
    InteractorStyleTrackballCamera,
    RenderWindowInteractor,
)

if TYPE_CHECKING:
    from edgedeform.app.gui.interaction import NodeEditor

CLICK_TOLERANCE_PX = 4  # a press and release this close is a click, farther a drag


class NodeInteractorStyle(InteractorStyleTrackballCamera):
    """Trackball camera, except for presses that start on a node sphere."""

    def __init__(
        self, render_window_interactor: RenderWindowInteractor, editor: NodeEditor
    ) -> None:
        super().__init__(render_window_interactor)
        self.editor = editor
        self._node: int | None = None  # left press on this node
        self._vertex: int | None = None  # Shift+left press on this surface vertex
        self._surface_click: int | None = None  # plain left press on this surface vertex
        self._landmark: str | None = None  # left press on this landmark marker (app.gui.landmarks)
        self._press_xy = (0, 0)
        self._dragging = False
        self._right_on_node = False
        self.add_observer("MouseMoveEvent", self._on_move)
        self.add_observer("RightButtonPressEvent", self._on_right_press)
        self.add_observer("RightButtonReleaseEvent", self._on_right_release)
        self.add_observer("CharEvent", lambda *_: None)  # no VTK key bindings ('q', 'w', 'e', …)

    def _xy(self) -> tuple[int, int]:
        x, y = self.GetInteractor().GetEventPosition()
        return int(x), int(y)

    # pyvista's capture mixin routes the left button here.
    def _press(self, *_) -> None:
        x, y = self._xy()
        self._press_xy, self._dragging, self._surface_click = (x, y), False, None
        landmarks = getattr(self.editor, "landmarks", None)
        if landmarks is not None and not self.editor.dragging:
            self._landmark = landmarks.landmark_at(x, y)
            if self._landmark is not None:
                return
        node = self.editor.node_at(x, y)
        if node is not None:
            self._node = node
            return
        vertex = self.editor.surface_vertex_at(x, y)
        if vertex is not None and self.GetInteractor().GetShiftKey():
            self._vertex = vertex
            return
        self._surface_click = vertex
        self.OnLeftButtonDown()

    def _moved_off(self, x: int, y: int) -> bool:
        return max(abs(x - self._press_xy[0]), abs(y - self._press_xy[1])) > CLICK_TOLERANCE_PX

    def _on_move(self, *_) -> None:
        if self._landmark is not None:
            x, y = self._xy()
            if self._dragging or self._moved_off(x, y):
                if not self._dragging:
                    self._dragging = self.editor.landmarks.begin_drag(self._landmark,
                                                                      *self._press_xy)
                if self._dragging:
                    self.editor.landmarks.drag(x, y)
            return
        if self._node is None and self._vertex is None:
            if self._surface_click is not None and self._moved_off(*self._xy()):
                self._surface_click = None  # a camera drag, not a click
            if self.GetState() == 0:  # VTKIS_NONE: no button held, the pointer hovers
                self.editor.hover(*self._xy())
            self.OnMouseMove()
            return
        x, y = self._xy()
        if not self._dragging:
            if not self._moved_off(x, y):
                return
            if self._node is not None:
                self._dragging = self.editor.begin_drag(self._node, *self._press_xy)
            else:
                self._dragging = self.editor.begin_vertex_drag(self._vertex, *self._press_xy)
            if not self._dragging:
                self._node = self._vertex = None
                return
        self.editor.drag(x, y)

    def _release(self, *_) -> None:
        if self._landmark is not None:
            dragging, self._landmark, self._dragging = self._dragging, None, False
            if dragging:
                self.editor.landmarks.end_drag(*self._xy())
            return
        if self._node is None and self._vertex is None:
            self.OnLeftButtonUp()
            vertex, self._surface_click = self._surface_click, None
            if vertex is not None and not self._moved_off(*self._xy()):
                self.editor.click_vertex(vertex)
            return
        node, vertex, dragging = self._node, self._vertex, self._dragging
        self._node, self._vertex, self._dragging = None, None, False
        if dragging:
            self.editor.end_drag(*self._xy())
        elif node is not None:
            self.editor.click_node(node)
        else:
            self.editor.click_vertex(vertex)

    def _on_right_press(self, *_) -> None:
        node = None if self._node is not None else self.editor.node_at(*self._xy())
        if node is None:
            self._right_on_node = self._node is not None
            if not self._right_on_node and self._vertex is None:
                vertex = self.editor.surface_vertex_at(*self._xy())
                if vertex is not None and self.editor.release_handle(vertex):
                    self._right_on_node = True  # consumed: not a zoom
                    return
            if not self._right_on_node:
                self.OnRightButtonDown()
            return
        self._right_on_node = True
        self.editor.release_node(node)

    def _on_right_release(self, *_) -> None:
        if self._right_on_node:
            self._right_on_node = False
            return
        self.OnRightButtonUp()

    def cancel(self) -> None:
        """Forget a press in progress (the editor cancels its drag itself)."""
        self._node, self._vertex, self._surface_click, self._dragging = None, None, None, False
        self._landmark = None
