"""SIGTERM and SIGHUP close the editor as File ▸ Quit would, without asking.

Qt's event loop runs in C++, where Python's signal handlers never get a turn: the default action
of SIGTERM would kill the window with no chance to keep anything, and a Python handler alone
would wait for the next Python call (possibly forever in an idle window). So the handler is a
no-op and ``signal.set_wakeup_fd`` writes the signal's number into a socket that a
``QSocketNotifier`` watches: the event loop wakes at once and calls ``on_signal(signum)`` on the
GUI thread, inside a modal dialog's loop too. A signal the editor was started with ignored
(``nohup``'s SIGHUP) stays ignored.
"""

from __future__ import annotations

import signal
import socket
from collections.abc import Callable

from edgedeform.core.signals import ignored_by_launcher
from PySide6.QtCore import QObject, QSocketNotifier

SIGNALS = (signal.SIGTERM, signal.SIGHUP)


def install(parent: QObject, on_signal: Callable[[int], None]) -> Callable[[], None]:
    """Route SIGTERM and SIGHUP to ``on_signal`` through the Qt event loop; returns a function
    that puts the previous handlers back."""
    reader, writer = socket.socketpair()
    reader.setblocking(False)
    writer.setblocking(False)
    previous_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    previous = {s: signal.signal(s, lambda *_: None)
                for s in SIGNALS if not ignored_by_launcher(s)}  # nohup's SIGHUP stays ignored
    notifier = QSocketNotifier(reader.fileno(), QSocketNotifier.Type.Read, parent)

    def wake() -> None:
        try:
            data = reader.recv(64)
        except BlockingIOError:
            return
        for signum in data:
            if signum in SIGNALS:
                on_signal(int(signum))
                return

    notifier.activated.connect(wake)

    def restore() -> None:
        notifier.setEnabled(False)
        for s, handler in previous.items():
            signal.signal(s, handler)
        signal.set_wakeup_fd(previous_fd)
        reader.close()
        writer.close()

    return restore
