"""The optional parts of edgedeform and the extra that installs each.

The plain install (``pip install edgedeform``) scripts, deforms, renders and checks; the editor
needs ``edgedeform[gui]`` (PySide6, pyvistaqt) and the Dask batches ``edgedeform[batch]``
(dask distributed). ``require`` turns a missing one into one sentence naming the extra.
"""

from __future__ import annotations

import importlib.util
import sys

from edgedeform.core.errors import EdgeDeformError

EXTRAS: dict[str, tuple[str, ...]] = {
    "gui": ("PySide6", "pyvistaqt"),
    "batch": ("distributed",),
}


class MissingExtraError(EdgeDeformError):
    """A feature whose optional dependencies are not installed."""


def missing_modules(extra: str) -> list[str]:
    """The modules of ``extra`` (a key of ``EXTRAS``) that are not installed.

    Looked up, not imported (``importlib.util.find_spec``): cheap, and a module that is there
    but fails inside (a missing system library) keeps its own error for when it is used. A
    module blocked by ``sys.modules[name] = None`` counts as absent, as Python's import does.
    """
    return [m for m in EXTRAS[extra] if m in sys.modules and sys.modules[m] is None
            or m not in sys.modules and importlib.util.find_spec(m) is None]  # fmt: skip


def require(extra: str, feature: str) -> None:
    """Raise ``MissingExtraError`` (one sentence) when ``extra`` is not installed.

    >>> require("batch", "--batch")  # installed here: nothing happens
    """
    missing = missing_modules(extra)
    if missing:
        raise MissingExtraError(
            f"{feature} needs the [{extra}] extra ({', '.join(missing)} not installed): "
            f"pip install 'edgedeform[{extra}]'."
        )
