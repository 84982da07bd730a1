"""Subcommands of the ``edgedeform`` CLI, one module each.

Each module ``app/commands/<name>.py`` listed in :data:`COMMAND_MODULES` defines

``add_parser(subparsers) -> argparse.ArgumentParser``
    Add one subparser with ``subparsers.add_parser(name, help=..., description=...)``, declare its
    arguments and return it.
``run(args: argparse.Namespace) -> int``
    Do the work and return the exit status (0 on success). Raise a ``core.errors.EdgeDeformError``
    for a problem the user can fix; ``app.cli.main`` prints it as one line and returns 2.

Keep the module's top level light (argparse only) and import ``core``, pyvista and the rest inside
``run``, so that ``edgedeform --help`` stays fast. A name listed here whose module does not exist
yet is skipped by the CLI.
"""

COMMAND_MODULES = [
    "graph", "deform", "warp", "session", "demo", "gui", "render", "check", "bench", "compare",
]  # fmt: skip

MESH_SUFFIXES = ".ply, .stl, .obj, .vtp, .vtk or .off"
