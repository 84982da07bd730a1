"""The editor's gestures, once: the README table, the help overlay and the Help dialog are made
from :data:`GESTURES` (``tests/test_gui_gestures.py`` checks that the README holds the table).

The overlay over the 3-D view lists only :data:`OVERLAY_GESTURES`, the ones a first drag needs,
and names where the rest is (:data:`OVERLAY_MORE`): all thirteen lines covered the lower ~170 px
of the view at the default 1200 × 800 window, the sample creature's feet (issue 22).

Each row is (gesture, effect). A "handle" on the surface is a small patch of vertices around the
clicked point (the handle radius, ``[`` and ``]``), held softly (``core.handles``); a node is a key
point, held exactly.
"""

from __future__ import annotations

# fmt: off
GESTURES: tuple[tuple[str, str], ...] = (
    ("left-click a node",
     "hold it where it is now (the mesh does not move); click again to free it"),
    ("left-drag a node", "move it in the plane facing the camera; the mesh follows live"),
    ("left-click the surface",
     "hold the patch under the pointer where it is now (a surface handle); click a handle "
     "again to free it"),
    ("Shift+left-drag the surface", "move a surface patch (handle radius) with the pointer"),
    ("right-click a node or a handle", "release it (soft handles too)"),
    ("[ and ]", "shrink or grow the handle radius (shown around the pointer)"),
    ("hover", "the status bar says what a click there will do"),
    ("drag elsewhere, middle-drag, wheel", "rotate, pan, zoom the camera"),
    ("1, 3, 7, 0 (or View menu)",
     "front, side, top, iso view about the up axis (detected, or View > Up axis); Home resets "
     "the camera"),
    ("D, R", "colour by distortion (local ARAP energy), show the rest shape as a ghost"),
    ("Ctrl+Z, Ctrl+Shift+Z", "undo, redo (a whole drag is one step)"),
    ("Esc", "cancel the drag or the graph build"),
    ("F1", "show or hide this overlay"),
)
# fmt: on

# The overlay's rows (gestures of GESTURES, in its order), then the line naming the rest.
OVERLAY_GESTURES: tuple[str, ...] = (
    "left-click a node",
    "left-drag a node",
    "Shift+left-drag the surface",
    "right-click a node or a handle",
    "[ and ]",
    "drag elsewhere, middle-drag, wheel",
    "Ctrl+Z, Ctrl+Shift+Z",
)
OVERLAY_MORE = "Help > Interaction...: every gesture; F1: hide this"


def markdown_table() -> str:
    """The gesture table as GitHub markdown (what the README shows)."""
    lines = ["| gesture | effect |", "| --- | --- |"]
    lines += [f"| {g} | {e} |" for g, e in GESTURES]
    return "\n".join(lines)


def overlay_text() -> str:
    """Plain text for the overlay over the 3-D view: one line for each of
    ``OVERLAY_GESTURES`` (its effect up to the first ";"), then ``OVERLAY_MORE``."""
    effects = dict(GESTURES)
    lines = [f"{g}: {effects[g].split(';')[0]}" for g in OVERLAY_GESTURES]
    return "\n".join([*lines, OVERLAY_MORE])


def help_html() -> str:
    """The Help dialog's table (rich text)."""
    rows = "".join(f"<tr><td><b>{g}</b></td><td>{e}</td></tr>" for g, e in GESTURES)
    return f"<table cellspacing='4'>{rows}</table>"
