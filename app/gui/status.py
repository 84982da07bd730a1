"""Status-bar fields that never overlap nor show half a number."""

from __future__ import annotations

from collections.abc import Callable

from PySide6.QtWidgets import QLabel, QSizePolicy, QWidget

ELLIPSIS = " …"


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
        self.setMinimumWidth(self.fontMetrics().horizontalAdvance("0" * min_chars))
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.setText(text)

    def full_text(self) -> str:
        return self._full

    def setText(self, text: str) -> None:  # noqa: N802 - Qt override
        self._full = str(text)
        self.setToolTip(self._full)
        self._fit()

    def sizeHint(self):  # noqa: N802 - Qt override
        hint = super().sizeHint()
        hint.setWidth(self.fontMetrics().horizontalAdvance(self._full) + 8)
        return hint

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt override
        super().resizeEvent(event)
        self._fit()

    def _fit(self) -> None:
        metrics, width = self.fontMetrics(), max(self.contentsRect().width(), 1)
        super().setText(fit_fields(self._full, lambda t: metrics.horizontalAdvance(t) <= width))
