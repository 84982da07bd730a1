"""Progress on the terminal for long work (simplifying a big mesh): shown only past one second."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable


def terminal_progress(label: str, delay_s: float = 1.0) -> Callable[[float], None]:
    """A ``progress(fraction)`` callback that draws ``label: NN%`` on stderr once the work has
    run ``delay_s`` (counted from its first report, so slow loading before it — a busy
    machine reading the compiled code — does not make quick work print)."""
    start: float | None = None
    shown = False

    def report(fraction: float) -> None:
        nonlocal shown, start
        if start is None:
            start = time.perf_counter()
        if not shown and time.perf_counter() - start < delay_s:
            return  # quick work stays silent, its end included
        if not (shown and fraction < 1.0) or sys.stderr.isatty():
            end = "\n" if fraction >= 1.0 else ("\r" if sys.stderr.isatty() else "\n")
            print(f"{label}: {100.0 * fraction:3.0f}%", end=end, file=sys.stderr, flush=True)
        shown = True

    return report
