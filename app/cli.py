"""Command-line entry point: ``edgedeform <command> [options]``.

The subcommands live in ``app/commands/<name>.py`` (see :mod:`app.commands` for the contract);
this module only assembles the parser, dispatches, and turns the project's typed errors into a
one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
from collections.abc import Sequence
from types import ModuleType

from edgedeform.app.commands import COMMAND_MODULES

PROG = "edgedeform"
EXIT_USAGE = 2  # argparse's status for a bad command line; also used for EdgeDeformError
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM, as a shell reports a process that SIGTERM ended


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(PROG)
    except PackageNotFoundError:
        return "0+unknown"


def load_command_modules(names: Sequence[str] = COMMAND_MODULES) -> list[ModuleType]:
    """Import ``app.commands.<name>`` for each name whose module exists, in order.

    A missing command module is skipped; an import error *inside* an existing module (a missing
    dependency, a typo) is raised, so a broken command does not silently disappear.
    """
    modules = []
    for name in names:
        qualified = f"edgedeform.app.commands.{name}"
        try:
            modules.append(importlib.import_module(qualified))
        except ModuleNotFoundError as exc:
            if exc.name != qualified:
                raise
    return modules


def build_parser(modules: Sequence[ModuleType] | None = None) -> argparse.ArgumentParser:
    """The top-level parser with one subparser per loaded command module."""
    if modules is None:
        modules = load_command_modules()
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Deform triangle meshes with edge-collapse key points, embedded deformation "
        "and Gauss-Newton.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in modules:
        before = set(subparsers.choices)
        module.add_parser(subparsers)
        for name in set(subparsers.choices) - before:
            subparsers.choices[name].set_defaults(_run=module.run)
    return parser


MAX_ERROR_LINE = 400  # characters; a longer message (a path or file content quoted) is cut


def _error(message: str) -> None:
    from edgedeform.core.errors import one_line

    print(f"{PROG}: error: {one_line(message, MAX_ERROR_LINE)}", file=sys.stderr)


def _safe_streams() -> None:
    """Let stdout and stderr print any path: a file name that is not UTF-8 reaches Python as
    lone surrogates, which a strict stream (``PYTHONIOENCODING=utf-8``) cannot encode — the
    run then died with UnicodeEncodeError after writing its files. A UTF-8 stream gets the
    name's own bytes back (surrogateescape), another encoding a visible escape."""
    for stream in (sys.stdout, sys.stderr):
        if getattr(stream, "errors", None) != "strict" or not hasattr(stream, "reconfigure"):
            continue
        utf8 = (getattr(stream, "encoding", "") or "").lower().replace("-", "") == "utf8"
        with contextlib.suppress(ValueError, OSError):
            stream.reconfigure(errors="surrogateescape" if utf8 else "backslashreplace")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default ``sys.argv[1:]``) and return the exit status.

    Exit status: what the command returns (0 on success); 2 for a bad command line or a
    ``core.errors.EdgeDeformError`` / ``OSError`` (printed as ``edgedeform: error: <message>`` on
    one line, no traceback); 130 on Ctrl-C, 143 on SIGTERM or SIGHUP (temporary files removed;
    a signal ignored at the start, as ``nohup`` ignores SIGHUP, stays ignored). Other exceptions
    are bugs and keep their traceback.
    """
    _safe_streams()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already printed
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    # Imported here: ``core`` loads numba and VTK, which ``--help`` does not need.
    from edgedeform.core.errors import EdgeDeformError
    from edgedeform.core.signals import Terminated, install_signal_handlers

    previous = install_signal_handlers()  # SIGTERM unwinds like Ctrl-C: temporaries removed
    try:
        status = args._run(args)
    except Terminated as exc:
        _error(f"terminated ({exc})")
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        _error("interrupted")
        return EXIT_INTERRUPTED
    except OSError as exc:
        if exc.filename is not None and exc.strerror:
            _error(f"{exc.strerror}: {exc.filename}")
        else:
            _error(exc)
        return EXIT_USAGE
    except EdgeDeformError as exc:
        _error(exc)
        return EXIT_USAGE
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    return 0 if status is None else int(status)


if __name__ == "__main__":
    sys.exit(main())
