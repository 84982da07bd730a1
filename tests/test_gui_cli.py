"""``edgedeform gui``: its command line, the no-display error, and a real start on a mesh."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest
from edgedeform.app.gui.state import STATE_DIR_ENV
from edgedeform.app.paths import REPO, SAMPLES
from gui_support import install_dialogs


def edgedeform(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "edgedeform.app.cli", *args],
        capture_output=True, text=True, cwd=REPO, env=env, timeout=120,
    )  # fmt: skip


def test_gui_help():
    result = edgedeform("gui", "--help", env=dict(os.environ))
    assert result.returncode == 0
    assert "MESH" in result.stdout.upper() and "--session" in result.stdout


@pytest.mark.parametrize(
    ("variables", "pattern"),
    [({}, "no display"), ({"QT_QPA_PLATFORM": "offscreen"}, "QT_QPA_PLATFORM=offscreen")],
)
def test_gui_without_a_display_fails_in_one_line(variables, pattern, tmp_path):
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")
    }
    env.update(variables, **{STATE_DIR_ENV: str(tmp_path)})
    result = edgedeform("gui", str(SAMPLES / "bar.ply"), env=env)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("edgedeform: error:") and pattern in lines[0]


@pytest.mark.gui
def test_gui_command_opens_the_mesh_and_builds_the_graph(qapp, monkeypatch, tmp_path):
    from edgedeform.app.cli import main
    from edgedeform.app.gui.window import MainWindow
    from PySide6.QtCore import QCoreApplication, QEvent, QTimer

    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    install_dialogs(monkeypatch)
    mesh = tmp_path / "bar.ply"
    shutil.copyfile(SAMPLES / "bar.ply", mesh)
    seen = {}
    deadline = time.monotonic() + 240

    def poll() -> None:
        windows = [w for w in qapp.topLevelWidgets() if isinstance(w, MainWindow)]
        done = windows and windows[0].model.deformer is not None and windows[0].task is None
        if done or time.monotonic() > deadline:
            if windows:
                seen["nodes"] = windows[0].model.deformer.n_nodes if done else None
                seen["mesh"] = windows[0].model.mesh_path
                windows[0].close()
            return
        QTimer.singleShot(100, poll)

    QTimer.singleShot(100, poll)
    assert main(["gui", str(mesh), "--live", "sync"]) == 0
    assert seen == {"nodes": 200, "mesh": mesh}
    # Not left behind as a hidden "edgedeform — bar.ply" window for the tests that follow.
    for widget in qapp.topLevelWidgets():
        if isinstance(widget, MainWindow):
            widget.deleteLater()
    QCoreApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
