"""The status bar: messages on the left, the permanent fields (mesh, graph, solve, frame rate)
on the right at their text's width.

Qt draws a status message only in the room the permanent fields leave, so the fields never
stretch (the room is the message's) and a message that would not fit hides the least
important fields while it shows (``StatusFields.HIDE_FIRST``). A message stays at least
``readable_ms`` (about 60 ms a character, four seconds at least); a hover hint stays until the
next one.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6.QtWidgets import QLabel, QSizePolicy, QStatusBar, QWidget

ELLIPSIS = " …"
READ_MS_MIN = 4000  # a status message shows at least this long …
READ_MS_PER_CHAR = 60  # … or this long per character (about 200 words a minute)
MESSAGE_MARGIN_PX = 24  # QStatusBar's margins around the message and between the fields


def readable_ms(text: str) -> int:
    """How long a status message of this text shows, in ms."""
    return max(READ_MS_MIN, READ_MS_PER_CHAR * len(text))


def fit_fields(text: str, fits: Callable[[str], bool]) -> str:
    """The longest head of ``text`` that ``fits``, cut only between fields (" · ") or words,
    never inside a number or a word, and marked with " …" when cut."""
    if fits(text):
        return text
    fields = text.split(" · ")
    for n in range(len(fields) - 1, 0, -1):
        head = " · ".join(fields[:n]) + ELLIPSIS
        if fits(head):
            return head
    words = fields[0].split(" ")
    for n in range(len(words) - 1, 0, -1):
        head = " ".join(words[:n]).rstrip(",:;") + ELLIPSIS
        if fits(head):
            return head
    return ELLIPSIS.strip()


class FieldLabel(QLabel):
    """A status-bar field that never overlaps its neighbours nor shows half a number: it may
    shrink to ``min_chars`` characters; a text that does not fit is cut between fields or words
    (``fit_fields``) and shown whole in the tooltip."""

    def __init__(self, text: str = "", min_chars: int = 8, parent: QWidget | None = None):
        super().__init__(parent)
        self._full = ""
        self._min_width = self.fontMetrics().horizontalAdvance("0" * min_chars)
        # Its text's width when there is room (sizeHint), down to min_chars when there is not.
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Preferred)
        self.setText(text)

    def full_text(self) -> str:
        return self._full

    def setText(self, text: str) -> None:  # noqa: N802 - Qt override
        self._full = str(text)
        self.setMinimumWidth(self._min_width if self._full else 0)  # an empty field takes no room
        self.setToolTip(self._full)
        self._fit()

    def sizeHint(self):  # noqa: N802 - Qt override
        hint = super().sizeHint()
        hint.setWidth(self.fontMetrics().horizontalAdvance(self._full) + 8 if self._full else 0)
        return hint

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt override
        super().resizeEvent(event)
        self._fit()

    def _fit(self) -> None:
        metrics, width = self.fontMetrics(), max(self.contentsRect().width(), 1)
        super().setText(fit_fields(self._full, lambda t: metrics.horizontalAdvance(t) <= width))


class StatusFields:
    """The window's status bar: four fields and the messages (module docstring)."""

    HIDE_FIRST = ("solve", "graph", "mesh")  # the fields a long message may hide, in order

    def __init__(self, bar: QStatusBar) -> None:
        self.bar = bar
        self.mesh = FieldLabel("no mesh", 10)
        self.graph = FieldLabel("", 10)
        self.solve = FieldLabel("", 12)
        self.fps = FieldLabel("", 7)
        self.fields = (self.mesh, self.graph, self.solve, self.fps)
        for label in self.fields:
            bar.addPermanentWidget(label, 0)
        self.hidden: list[FieldLabel] = []  # hidden to make room for the message shown
        bar.messageChanged.connect(self._make_room)

    def say(self, text: str, ms: int | None = None) -> None:
        """Show a message for at least ``readable_ms(text)`` (and at least ``ms``)."""
        self.bar.showMessage(text, max(int(ms or 0), readable_ms(text)))

    def hint(self, text: str) -> None:
        """Show a hover hint until the next one ("" clears it)."""
        if text:
            self.bar.showMessage(text)
        else:
            self.bar.clearMessage()

    def room(self) -> int:
        """Width in pixels the message has with the fields shown now."""
        used = sum(f.sizeHint().width() + 6 for f in self.fields
                   if f.isVisibleTo(self.bar) and f.full_text())  # fmt: skip
        return self.bar.width() - used - MESSAGE_MARGIN_PX

    def _make_room(self, text: str) -> None:
        for label in self.hidden:
            label.setVisible(True)
        self.hidden = []
        if not text:
            return
        needed = self.bar.fontMetrics().horizontalAdvance(text)
        for name in self.HIDE_FIRST:
            if self.room() >= needed:
                break
            label = getattr(self, name)
            if label.isVisibleTo(self.bar):
                label.setVisible(False)
                self.hidden.append(label)
