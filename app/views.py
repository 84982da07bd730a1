"""Names and numbers of the rendering that the command line needs before VTK is loaded.

The camera views (``app.render.VIEWS`` gives each its direction; the CLI's ``--camera`` choices,
the checks and the GUI's View menu are these names) and the image tolerance of a regression
check (``app.render.compare_images``' error, meant for the default 800 × 600). Defined here once;
this module imports nothing heavy, so ``edgedeform --help`` stays fast.
"""

from __future__ import annotations

VIEW_NAMES: tuple[str, ...] = ("iso", "front", "side", "top")
DEFAULT_VIEW = "iso"
#: Width and height in pixels of every render unless a command is given another (--size).
RENDER_SIZE: tuple[int, int] = (800, 600)
IMAGE_TOLERANCE = 200.0  # compare_images error that still passes, at 800 x 600
