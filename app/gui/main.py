"""Start the GUI: ``run(mesh=..., session=...)`` is what ``edgedeform gui`` calls."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from core.errors import EdgeDeformError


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


def run(
    mesh: str | os.PathLike | None = None,
    session: str | os.PathLike | None = None,
    *,
    live_mode: str = "auto",
) -> int:
    """Open the main window (optionally on a mesh or a session) and run Qt's event loop."""
    check_display()
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    from app.gui.window import MainWindow

    app = QApplication.instance() or QApplication([sys.argv[0] if sys.argv else "edgedeform"])
    app.setApplicationName("edgedeform")
    window = MainWindow(live_mode=live_mode)
    window.show()
    QTimer.singleShot(
        0,
        lambda: window.start(
            mesh=Path(mesh) if mesh is not None else None,
            session=Path(session) if session is not None else None,
        ),
    )
    return int(app.exec())
