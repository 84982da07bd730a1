"""Command-line flags made from ``core.options.SETTINGS``: one flag per setting, no copies.

``add_option_arguments(parser, "graph")`` adds ``--nodes``, ``--k``, ``--weights``, … with the
setting's meaning, range and default in the help; ``options_from_args(args)`` gives the
``(GraphOptions, SolverOptions)`` they describe, every value checked by its setting (a bad one is
a ``SettingError``: one line, exit status 2). A flag left out keeps the library's default.
"""

from __future__ import annotations

import argparse
from typing import Any

from edgedeform.core.options import (
    SETTINGS,
    GraphOptions,
    Setting,
    SolverOptions,
    resolve_options,
    settings_of,
)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_option_arguments(parser: argparse.ArgumentParser, *groups: str) -> None:
    """One flag per setting of each group ("graph", "solver")."""
    for group in groups:
        section = parser.add_argument_group(f"{group} options (core.options)")
        for setting in settings_of(group):
            kind: Any = setting.kind
            if kind is int:
                kind = _integer
            elif kind is float:
                kind = float
            section.add_argument(
                _flag(setting.name),
                dest=setting.name,
                type=kind,
                choices=setting.choices or None,
                default=None,
                help=f"{setting.meaning}; {setting.describe_range()} (default {setting.default})",
            )


def _integer(text: str) -> int | float:
    # "3.5" reaches the setting's check (which names the flag) instead of argparse's message.
    try:
        return int(text)
    except ValueError:
        return float(text)


def options_from_args(
    args: argparse.Namespace,
    graph: GraphOptions | None = None,
    solver: SolverOptions | None = None,
) -> tuple[GraphOptions, SolverOptions]:
    """The options given on the command line over ``graph`` / ``solver`` (default: defaults)."""
    given = {n: getattr(args, n) for n in SETTINGS if getattr(args, n, None) is not None}
    return resolve_options(graph, solver, **given)


def check_number(
    value: float | int | None,
    flag: str,
    *,
    low: float | None = None,
    low_open: bool = False,
    high: float | None = None,
    integer: bool = False,
) -> None:
    """Refuse a command-line number outside its range (SettingError naming the flag).

    For the few flags that are not settings of ``core.options`` (image sizes, tolerances, job
    counts); ``None`` (flag not given) passes.
    """
    if value is None:
        return
    kind = int if integer else float
    Setting(flag, "cli", kind, None, "", low, high, low_open).check(value)


def settings_markdown() -> str:
    """The README's settings table, made from ``SETTINGS`` (a test keeps the README in step)."""
    rows = ["| setting | group | default | range | meaning |", "|---|---|---|---|---|"]
    for setting in SETTINGS.values():
        rows.append(
            f"| `{setting.name}` | {setting.group} | `{setting.default}` | "
            f"{setting.describe_range()} | {setting.meaning} |"
        )
    return "\n".join(rows)
