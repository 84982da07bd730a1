"""Start the GUI: ``run(mesh=..., session=...)`` is what ``edgedeform gui`` calls."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from edgedeform.core.errors import EdgeDeformError

TERMINATE_WAIT_MS = 400  # SIGTERM: how long a running build may take to stop before exiting


def raise_thread_priorities() -> None:
    """Give every thread of this process the main thread's nice value, where allowed.

    The last thread to exit frees the process's memory (0.7 GB for the editor). Mesa's shader
    cache thread runs at nice 19 (SCHED_BATCH): when it was the last one, on a busy machine the
    exit took 6–9 s instead of 0.3 s after the window had closed. Raising a priority needs
    CAP_SYS_NICE or RLIMIT_NICE; without them nothing changes.
    """
    if not sys.platform.startswith("linux"):
        return
    mine = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        threads = os.listdir("/proc/self/task")
    except OSError:
        return
    for tid in threads:
        try:
            if os.getpriority(os.PRIO_PROCESS, int(tid)) > mine:
                os.setpriority(os.PRIO_PROCESS, int(tid), mine)
        except (OSError, ValueError):
            pass


def check_display() -> None:
    """Raise EdgeDeformError when Qt would find no display to open a window on (Linux/BSD)."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return
    platform = os.environ.get("QT_QPA_PLATFORM", "")
    if platform.startswith("offscreen") or platform.startswith("minimal"):
        raise EdgeDeformError(
            f"QT_QPA_PLATFORM={platform} cannot show the 3-D view; unset it and run under an X "
            "server (xvfb-run for a virtual one)."
        )
    if not platform and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise EdgeDeformError(
            "no display to open the window on (DISPLAY is not set); run under an X server, "
            "e.g. xvfb-run edgedeform gui, or use the headless commands."
        )


def preload_before_qt() -> None:
    """Import the heavy non-Qt modules before PySide6.

    Once PySide6 is loaded, shiboken's import hook reads the source of every module imported
    afterwards; open3d (which pulls in dash and plotly) and numba's lazily loaded typing
    registries then made the first graph build take 15–50 s instead of about 3 s (measured on the
    2-core test machine).
    """
    import edgedeform.core.deformer  # noqa: F401 - numba and the compiled kernels' modules

    try:
        import open3d  # noqa: F401 - imported lazily by core.skin otherwise
    except ImportError:  # reported by core.skin when the graph is built
        pass
    try:  # what numba imports on the first call of a compiled function
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
    except Exception:  # noqa: BLE001 - only an optimisation; numba's internals may move
        pass


def run(
    mesh: str | os.PathLike | None = None,
    session: str | os.PathLike | None = None,
    *,
    live_mode: str = "auto",
) -> int:
    """Open the main window (optionally on a mesh or a session) and run Qt's event loop."""
    check_display()
    preload_before_qt()
    from edgedeform.app.gui import signals
    from edgedeform.app.gui.window import MainWindow
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([sys.argv[0] if sys.argv else "edgedeform"])
    app.setApplicationName("edgedeform")
    window = MainWindow(live_mode=live_mode)
    restore = signals.install(window, window.terminate)
    window.show()
    QTimer.singleShot(
        0,
        lambda: window.start(
            mesh=Path(mesh) if mesh is not None else None,
            session=Path(session) if session is not None else None,
        ),
    )
    try:
        status = int(app.exec())
    finally:
        restore()
    if window.terminated_by is not None:
        # Everything is saved (the recovery file is written atomically after every change).
        # Python's own exit would take seconds (VTK, numba and open3d tear down; measured 3.8 s
        # under load) and abort on a build thread still in a long step of the core, which
        # cannot be stopped: a signal must end the process within a second.
        window.wait_tasks(TERMINATE_WAIT_MS)
        sys.stdout.flush()
        sys.stderr.flush()
        raise_thread_priorities()
        os._exit(128 + window.terminated_by)  # the shell's code for "ended by that signal"
    return status
