"""Issue 22, item 12: SIGTERM and SIGHUP close a running editor within a second, as File ▸ Quit
would but without asking, and unsaved work stays in the recovery file.

A real ``edgedeform gui`` process on the test's X server (pytest-xvfb); the window is found with
``xwininfo`` and ``xprop`` (x11-utils) by its process id, the signal is sent with ``os.kill``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from conftest import as_under_nohup, default_signals
from edgedeform.app.gui.state import RECOVERY_NAME, STATE_DIR_ENV, write_recovery
from edgedeform.app.paths import REPO, SAMPLES
from edgedeform.core.options import GraphOptions
from edgedeform.core.session import Session

pytestmark = pytest.mark.gui

START_TIMEOUT_S = 180.0  # a cold start imports numba, VTK and Qt
CLOSE_WITHIN_S = 1.0


def windows_of(pid: int) -> set[tuple[str, str]]:
    """(type: ``NORMAL`` or ``DIALOG``, title) of the mapped windows of process ``pid``.

    By the process id Qt sets on its windows (``_NET_WM_PID``), not by the title: other tests
    of the run leave windows of their own on the same X server (``test_gui_cli`` runs the
    editor in the test process, and its hidden "edgedeform — bar.ply" stays), and a signal sent
    on a look-alike's appearance reached this editor in the middle of its imports.
    """
    tree = subprocess.run(["xwininfo", "-root", "-tree"], capture_output=True, text=True,
                          timeout=10).stdout  # fmt: skip
    found = set()
    for line in tree.splitlines():
        fields = line.split()
        if not fields or not fields[0].startswith("0x") or "edgedeform" not in line:
            continue
        props = subprocess.run(["xprop", "-id", fields[0], "_NET_WM_PID", "_NET_WM_WINDOW_TYPE"],
                               capture_output=True, text=True, timeout=10).stdout  # fmt: skip
        if f"_NET_WM_PID(CARDINAL) = {pid}" not in props:
            continue
        state = subprocess.run(["xwininfo", "-id", fields[0]], capture_output=True, text=True,
                               timeout=10).stdout  # fmt: skip
        if "IsViewable" in state:
            title = line.split('"')[1] if line.count('"') >= 2 else ""
            # The first type is the one meant ("_DIALOG, _NORMAL" for a message box).
            kinds = props.partition("_NET_WM_WINDOW_TYPE(ATOM) = ")[2].split("\n")[0]
            kind = kinds.split(",")[0].strip().removeprefix("_NET_WM_WINDOW_TYPE_")
            found.add((kind, title))
    return found


def start_gui(tmp_path, *args: str, preexec=default_signals) -> subprocess.Popen:
    """Start ``edgedeform gui *args`` (its process set up by ``preexec``: the signals' defaults,
    however the test run was started)."""
    for tool in ("xwininfo", "xprop"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} (x11-utils) is not installed")
    env = dict(os.environ, **{STATE_DIR_ENV: str(tmp_path / "state")})
    return subprocess.Popen(
        [sys.executable, "-m", "edgedeform.app.cli", "gui", *args, "--live", "sync"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=preexec,
    )  # fmt: skip


def wait_for(process: subprocess.Popen, ready, what: str) -> None:
    """Poll until ``ready()`` (the editor still running), else fail naming ``what``."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the editor ended early: {process.communicate()[1][-2000:]}")
        if ready():
            return
        time.sleep(0.2)
    process.kill()
    pytest.fail(f"{what} did not appear")


def wait_for_window(process: subprocess.Popen, kind: str = "NORMAL", title: str = "") -> None:
    """Wait until the editor's own window of this kind (with ``title`` in its title) is mapped."""
    wait_for(process, lambda: any(k == kind and title in t for k, t in windows_of(process.pid)),
             f"no {kind} window {title!r} of the editor")  # fmt: skip
    time.sleep(0.5)  # mapped: let it reach the event loop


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
    wait_for_window(process, "DIALOG")  # the recovery question itself, mapped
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
    wait_for_window(process, title="bar.ply")
    time.sleep(3.0)  # the graph build of the small bar
    status, seconds = stop_within(process, signal.SIGTERM)
    assert status == 128 + signal.SIGTERM, process.stderr.read()[-2000:]
    assert seconds <= CLOSE_WITHIN_S
    assert not (tmp_path / "state" / RECOVERY_NAME).exists()  # nothing unsaved: nothing kept



def test_an_editor_started_under_nohup_outlives_a_hangup(tmp_path):
    """``nohup edgedeform gui … &``: the hangup nohup set to be ignored stays ignored (the
    editor closed on it), and SIGTERM still closes it within a second."""
    mesh = tmp_path / "bar.ply"
    shutil.copyfile(SAMPLES / "bar.ply", mesh)
    process = start_gui(tmp_path, str(mesh), preexec=as_under_nohup)
    wait_for_window(process, title="bar.ply")
    os.kill(process.pid, signal.SIGHUP)
    time.sleep(3 * CLOSE_WITHIN_S)
    assert process.poll() is None, process.stderr.read()[-2000:]
    assert any(kind == "NORMAL" for kind, _ in windows_of(process.pid))
    status, seconds = stop_within(process, signal.SIGTERM)
    assert status == 128 + signal.SIGTERM, process.stderr.read()[-2000:]
    assert seconds <= CLOSE_WITHIN_S


def test_a_signal_s_exit_raises_the_threads_priorities():
    """The exit after a signal frees the editor's memory in its last thread; Mesa's shader cache
    thread runs at nice 19, and as the last one it made that exit take 6–9 s on a busy machine.
    A thread at nice 19 is brought back to the main thread's nice (where this user may)."""
    import threading

    from edgedeform.app.gui.main import raise_thread_priorities

    ready, done, tid = threading.Event(), threading.Event(), []

    def low_priority_thread():
        tid.append(threading.get_native_id())
        os.setpriority(os.PRIO_PROCESS, tid[0], 19)
        ready.set()
        done.wait(30)

    thread = threading.Thread(target=low_priority_thread, daemon=True)
    thread.start()
    try:
        assert ready.wait(30)
        assert os.getpriority(os.PRIO_PROCESS, tid[0]) == 19
        try:
            os.setpriority(os.PRIO_PROCESS, tid[0], 18)  # may this user raise a priority?
        except PermissionError:
            pytest.skip("raising a thread's priority needs CAP_SYS_NICE or RLIMIT_NICE here")
        os.setpriority(os.PRIO_PROCESS, tid[0], 19)
        raise_thread_priorities()
        assert os.getpriority(os.PRIO_PROCESS, tid[0]) == os.getpriority(os.PRIO_PROCESS, 0)
    finally:
        done.set()
        thread.join()
