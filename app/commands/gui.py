"""``edgedeform gui [MESH]``: the interactive editor."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "gui",
        help="open the interactive editor",
        description="Open the interactive editor: click key points to fix them, drag them to "
        "move them, and watch the mesh follow. Needs a display (use xvfb-run on a headless "
        "machine).",
    )
    parser.add_argument("mesh", nargs="?", help="mesh to open (STL, PLY, OBJ, VTK, VTP, OFF)")
    parser.add_argument("--session", help="session file (JSON) to load instead of a mesh")
    parser.add_argument(
        "--live", choices=("auto", "sync", "thread"), default="auto",
        help="where drag frames are solved: on the GUI thread, in a worker, or auto (default)",
    )  # fmt: skip
    return parser


def run(args: argparse.Namespace) -> int:
    from edgedeform.app.extras import require

    require("gui", "edgedeform gui")
    from edgedeform.app.gui.main import run as run_gui

    return run_gui(mesh=args.mesh, session=args.session, live_mode=args.live)
