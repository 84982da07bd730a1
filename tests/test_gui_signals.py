"""Issue 22, item 12: SIGTERM and SIGHUP close a running editor within a second, as File ▸ Quit
would but without asking, and unsaved work stays in the recovery file.

A real ``edgedeform gui`` process on the test's X server (pytest-xvfb); the window is found with
``xwininfo`` (x11-utils), the signal is sent with ``os.kill``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from edgedeform.app.gui.state import RECOVERY_NAME, STATE_DIR_ENV, write_recovery
from edgedeform.app.paths import REPO, SAMPLES
from edgedeform.core.options import GraphOptions
from edgedeform.core.session import Session

pytestmark = pytest.mark.gui

START_TIMEOUT_S = 180.0  # a cold start imports numba, VTK and Qt
CLOSE_WITHIN_S = 1.0


def window_names() -> str:
    """The X server's window tree, with the windows' names."""
    result = subprocess.run(["xwininfo", "-root", "-tree"], capture_output=True, text=True,
                            timeout=10)  # fmt: skip
    return result.stdout


def start_gui(tmp_path, *args: str) -> subprocess.Popen:
    if shutil.which("xwininfo") is None:
        pytest.skip("xwininfo (x11-utils) is not installed")
    env = dict(os.environ, **{STATE_DIR_ENV: str(tmp_path / "state")})
    return subprocess.Popen(
        [sys.executable, "-m", "edgedeform.app.cli", "gui", *args, "--live", "sync"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def wait_for_window(process: subprocess.Popen, name: str) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the editor ended early: {process.communicate()[1][-2000:]}")
        if name in window_names():
            time.sleep(0.5)  # mapped: let it reach the event loop
            return
        time.sleep(0.2)
    process.kill()
    pytest.fail(f"no window named {name!r} appeared")


def stop_within(process: subprocess.Popen, signum: int) -> tuple[int, float]:
    start = time.monotonic()
    os.kill(process.pid, signum)
    try:
        process.wait(timeout=10 * CLOSE_WITHIN_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        pytest.fail(f"signal {signum} did not end the editor")
    return process.returncode, time.monotonic() - start


# Known defect (issue 22, open): passes when this file runs alone, but inside the whole suite
# the editor sometimes aborts or does not end when the signal comes during the recovery
# question. Not strict, so it keeps running and reports XPASS when it passes.
@pytest.mark.xfail(strict=False, reason="a signal during the recovery question fails inside "
                   "the whole suite (SIGABRT or no exit), passes alone: under investigation")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_a_signal_during_the_recovery_question_keeps_the_work(tmp_path, signum):
    """The session manager ends the editor while it asks whether to restore unsaved work: it
    ends at once, and the work is still there for the next start (not discarded as a "No")."""
    mesh = tmp_path / "bar.ply"
    shutil.copyfile(SAMPLES / "bar.ply", mesh)
    recovery = tmp_path / "state" / RECOVERY_NAME
    write_recovery(Session(mesh, GraphOptions(nodes=20), fixed=[0]), recovery)
    before = recovery.read_bytes()
    process = start_gui(tmp_path)
    wait_for_window(process, "edgedeform")
    time.sleep(1.5)  # the question is asked from the first turn of the event loop
    status, seconds = stop_within(process, signum)
    assert status == 128 + signum, process.stderr.read()[-2000:]
    assert seconds <= CLOSE_WITHIN_S
    assert recovery.read_bytes() == before
    assert "Traceback" not in process.stderr.read()


def test_sigterm_closes_an_editing_window(tmp_path):
    """An open mesh with its graph: SIGTERM closes the window within a second, status 143."""
    mesh = tmp_path / "bar.ply"
    shutil.copyfile(SAMPLES / "bar.ply", mesh)
    process = start_gui(tmp_path, str(mesh))
    wait_for_window(process, "bar.ply")
    time.sleep(3.0)  # the graph build of the small bar
    status, seconds = stop_within(process, signal.SIGTERM)
    assert status == 128 + signal.SIGTERM, process.stderr.read()[-2000:]
    assert seconds <= CLOSE_WITHIN_S
    assert not (tmp_path / "state" / RECOVERY_NAME).exists()  # nothing unsaved: nothing kept
