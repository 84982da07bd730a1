"""Typed errors of edgedeform: each carries one sentence a user can act on.

The command line prints ``edgedeform: error: <message>`` and exits 2; the GUI shows the
message in a dialog. Nothing else in the project raises bare exceptions for bad input.
"""

from __future__ import annotations


class EdgeDeformError(Exception):
    """Base class of every error edgedeform reports to a user."""


class MeshReadError(EdgeDeformError):
    """The file could not be read as a mesh (missing, empty, unknown format, corrupt)."""


class MeshTypeError(EdgeDeformError, TypeError):
    """The object given as a mesh is of a kind edgedeform cannot take (not a surface, a pair of
    arrays or a path), or its arrays have the wrong shape or type."""


class MeshValidationError(EdgeDeformError):
    """The mesh was read but cannot be deformed (no faces, non-finite coordinates, too small)."""


class ConstraintError(EdgeDeformError):
    """A constraint names a vertex that does not exist or is not a key point, or a bad target."""


class NotAKeyPointError(ConstraintError):
    """An exact constraint names a vertex that is not a key point of the graph (``vertex``)."""

    def __init__(self, message: str, vertex: int) -> None:
        super().__init__(message)
        self.vertex = vertex


class LandmarkError(EdgeDeformError):
    """A landmark file is malformed, or its points do not pair up or do not lie on the mesh."""


class SessionError(EdgeDeformError):
    """A session file is malformed, refers to a missing mesh, or does not match its mesh."""


class OutputError(EdgeDeformError):
    """An output file could not be written (unsupported extension, would overwrite the input)."""


class SettingError(EdgeDeformError):
    """A setting (``core.options``) has a wrong type or a value outside its range."""


MAX_MESSAGE = 240  # characters of file content or reader text quoted in one error sentence


def one_line(text: object, limit: int = MAX_MESSAGE) -> str:
    r"""``text`` on one line, cut to ``limit`` characters (an error sentence stays readable).

    >>> one_line("a   file\nname")
    'a file name'
    """
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def quoted(value: object, limit: int = 60) -> str:
    """``value`` as it may appear in a one-sentence message: JSON-quoted (so a newline or a
    control character shows as an escape, never breaks the line) and cut to ``limit`` characters."""
    import json

    try:
        text = json.dumps(value, ensure_ascii=False, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    text = text.encode("unicode_escape").decode("ascii") if not text.isprintable() else text
    return text if len(text) <= limit else text[: limit - 1] + "…"
