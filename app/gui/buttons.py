"""A press on the 3-D view always gets its release, whatever happened in between.

VTK's interactor learns of a release only from the widget's ``mouseReleaseEvent``. When the
release goes elsewhere — a dialog or another window took the pointer mid-drag, the window lost
the focus, the button came up outside the window with the grab broken — VTK (and a node drag)
would think the button is still held and keep following the pointer. :class:`ReleaseWatch`, an
event filter on the view, remembers which buttons it saw go down and sends the missing release
to the view itself (so it travels the normal path: the drag ends as one undo step) as soon as

* a mouse move over the view says the button is no longer held, or
* the window stops being the active one (a dialog, another window, focus loss),

at the last position the pointer had while the button was held.
"""

from __future__ import annotations

from PySide6.QtCore import QEvent, QObject, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QWidget

BUTTONS = (Qt.MouseButton.LeftButton, Qt.MouseButton.RightButton, Qt.MouseButton.MiddleButton)


class ReleaseWatch(QObject):
    """Event filter of ``view`` (and of its top-level window for deactivation)."""

    def __init__(self, view: QWidget, window: QWidget) -> None:
        super().__init__(view)
        self.view = view
        self.held: set[Qt.MouseButton] = set()
        self.position = QPointF(0.0, 0.0)  # last pointer position with a button held
        self.modifiers = Qt.KeyboardModifier.NoModifier
        self.releases_sent = 0
        self._sending = False
        view.installEventFilter(self)
        window.installEventFilter(self)

    def eventFilter(self, watched: QObject, event: QEvent) -> bool:  # noqa: N802 - Qt override
        kind = event.type()
        if watched is self.view:
            if kind in (QEvent.Type.MouseButtonPress, QEvent.Type.MouseButtonDblClick):
                self.held.add(event.button())
                self.position, self.modifiers = event.position(), event.modifiers()
            elif kind == QEvent.Type.MouseButtonRelease:
                self.held.discard(event.button())
            elif kind == QEvent.Type.MouseMove and self.held:
                lost = [b for b in self.held if not event.buttons() & b]
                if lost:
                    self.release(lost)
                else:
                    self.position, self.modifiers = event.position(), event.modifiers()
        elif kind == QEvent.Type.WindowDeactivate and self.held:
            self.release(list(self.held))
        return False

    def release(self, buttons=None) -> None:
        """Send the view a release of ``buttons`` (default: every held one) where the pointer
        last was with them held."""
        if self._sending or getattr(self.view, "_closed", False):
            self.held.clear()
            return
        self._sending = True
        try:
            for button in list(self.held if buttons is None else buttons):
                self.held.discard(button)
                remaining = Qt.MouseButton.NoButton
                for other in self.held:
                    remaining |= other
                event = QMouseEvent(
                    QEvent.Type.MouseButtonRelease, self.position,
                    self.view.mapToGlobal(self.position), button, remaining, self.modifiers,
                )  # fmt: skip
                QApplication.sendEvent(self.view, event)
                self.releases_sent += 1
        finally:
            self._sending = False
