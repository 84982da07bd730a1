"""What every command of the window shares: the title, one-sentence errors, and ``guarded``.

A slot wrapped by :func:`guarded` never lets an exception reach Qt's event loop: a typed error
(``EdgeDeformError``, ``OSError``) becomes a one-sentence dialog, anything else a dialog that says
it was unexpected (with the traceback on stderr), and the window and the user's work stay.
"""

from __future__ import annotations

import functools
import traceback
from collections.abc import Callable
from typing import Any

from edgedeform.core.errors import EdgeDeformError

TITLE = "edgedeform"
# What a command that needs an idle model says while a mouse button is down on the view (in the
# status bar: a dialog would take the pointer, and the drag would never see its release).
DRAG_FIRST = "Finish the drag first: release the mouse button."
LOADING_FIRST = "A mesh is loading: wait for it, or press Esc to cancel."


def capitalised(message: str) -> str:
    """A message as the window shows it: a sentence, first letter upper case (the core's
    messages are lower case for ``edgedeform: error: …``)."""
    return message[:1].upper() + message[1:]


def sentence(exc: BaseException) -> str:
    """One line for a dialog: an OSError's reason and file, else the exception's text."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    return " ".join(str(exc).split()) or exc.__class__.__name__


def guarded(method: Callable[..., Any]) -> Callable[..., Any]:
    """Turn any exception of a slot into an error dialog (typed errors without a traceback)."""

    @functools.wraps(method)
    def wrapper(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except (EdgeDeformError, OSError) as exc:
            self.show_error(sentence(exc))
        except Exception as exc:  # noqa: BLE001 - a bug; keep the window and the user's work
            traceback.print_exc()
            self.show_error(f"unexpected error: {sentence(exc)}")
        return None

    return wrapper


def idle(method: Callable[..., Any]) -> Callable[..., Any]:
    """Refuse a command while a mouse button is down on the view (a drag, a click, a camera
    move) or a mesh loads: before any dialog opens, with a status-bar message, and nothing
    changes."""

    @functools.wraps(method)
    def wrapper(self, *args: Any, **kwargs: Any) -> Any:
        if self.pointer_busy():
            self.say(DRAG_FIRST)
            return None
        if getattr(self, "loading", None) is not None:
            self.say(LOADING_FIRST)
            return None
        return method(self, *args, **kwargs)

    return wrapper


def count(n: int, one: str, many: str | None = None) -> str:
    """ "1 vertex", "2 vertices": a number with its noun in the right form."""
    return f"{n} {one if n == 1 else (many or one + 's')}"
