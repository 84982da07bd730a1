"""Signals that unwind: SIGTERM, SIGHUP and SIGINT become exceptions raised where Python code
may stop, never inside an import, a numba compile, or a step that must finish whole.

:func:`install_signal_handlers` turns SIGTERM and SIGHUP into :class:`Terminated` and SIGINT into
``KeyboardInterrupt``, so ``finally`` blocks and ``Outputs`` remove their temporary files and the
command line exits 143 or 130; a signal the launcher ignores (``nohup``'s SIGHUP) stays
ignored. :func:`signals_deferred` holds all three over a step that an exception must not split
(a writer, the creation of a temporary file, a descriptor handed to its stream) and raises the
held signal as soon as the step is done.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading

# The signals that unwind (SIGHUP is POSIX's); ``signals_deferred`` holds them all.
_UNWINDING = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                   if hasattr(signal, name))  # fmt: skip


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT, SIGTERM and SIGHUP over a step an exception must not split; the signal takes
    effect — KeyboardInterrupt or Terminated, and the temporary files removed — once it is done.

    The steps: a writer (a signal inside VTK's lazy imports said "Failed to load vtkIOLegacy",
    or crashed), a temporary file's creation until it is registered, an input's descriptor
    handed to its stream (one raised as ``os.fdopen`` returned dropped the stream, which closed
    the descriptor, and the clean-up closed it again: "[Errno 9] Bad file descriptor" in place
    of the signal). Python runs signal handlers in the main thread only, so there it swaps them
    for one that notes the signal (blocking the signal would not do: another thread of VTK's or
    numba's would take it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {number: signal.signal(number, lambda n, frame: pending.append(n))
                for number in _UNWINDING}  # fmt: skip
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        for number in dict.fromkeys(pending):  # an ignored one (nohup's SIGHUP) is passed over
            handler = previous[number]
            if callable(handler):
                handler(number, None)  # default_int_handler raises KeyboardInterrupt
            elif handler == signal.SIG_DFL:
                raise Terminated(signal.Signals(number).name)


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) arrived: unwinds like Ctrl-C so temporary files are removed."""


SIGNAL_RETRY_S = 0.02  # a signal that arrived during an import is taken again this much later
# Code an exception must not interrupt between two bytecodes: importlib (VTK's module set-up,
# run from C++, crashed with signal 11) and numba's compiler with llvmlite (a half-built
# llvmlite object printed a traceback from its __del__ when SIGTERM landed in a JIT compile).
_DEFERRING_CODE = ("<frozen importlib", f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")


def _in_deferring_code(frame) -> bool:
    """Whether the main thread is inside an ``import`` or a numba compile (``_DEFERRING_CODE``'s
    frames on its stack)."""
    while frame is not None:
        name = frame.f_code.co_filename
        if name.startswith(_DEFERRING_CODE[0]) or any(part in name
                                                      for part in _DEFERRING_CODE[1:]):
            return True
        frame = frame.f_back
    return False


def _unless_deferring(signum, frame) -> bool:
    """True when the signal may take effect now; else it is sent again shortly.

    An exception raised inside an import that VTK's lazy loading runs from C++ (``import vtk``,
    a reader's module) ended the process with signal 11 instead of unwinding, and one raised
    inside numba's compiler left llvmlite objects half built. Python runs handlers in the main
    thread between bytecodes, so a handler that finds such code on the stack
    (``_DEFERRING_CODE``) returns and a timer thread re-sends the signal until it lands outside
    it."""
    if frame is None or not _in_deferring_code(frame):
        return True
    retry = threading.Timer(SIGNAL_RETRY_S, os.kill, (os.getpid(), signum))
    retry.daemon = True
    retry.start()
    return False


def _on_terminate(signum, frame) -> None:
    if _unless_deferring(signum, frame):
        raise Terminated(signal.Signals(signum).name)


def _on_interrupt(signum, frame) -> None:
    if _unless_deferring(signum, frame):
        raise KeyboardInterrupt


def ignored_by_launcher(number: int) -> bool:
    """Whether signal ``number`` is ignored (SIG_IGN), as a launcher leaves it: ``nohup``'s
    SIGHUP, ``trap '' INT``, a job started with ``&`` by a shell without job control. Asked
    before a handler is installed, it tells what the launcher wanted, which then stays."""
    return signal.getsignal(number) == signal.SIG_IGN


def install_signal_handlers() -> dict:
    """Turn SIGTERM and SIGHUP into ``Terminated`` and SIGINT into ``KeyboardInterrupt``, each
    raised outside imports and numba compiles (see :func:`_unless_deferring`), so ``finally``
    blocks and :class:`Outputs` remove their temporary files. A signal the launcher ignores
    stays ignored (:func:`ignored_by_launcher`): ``nohup edgedeform deform … &`` outlives the
    terminal. Returns the previous handlers ({signal number: handler}); does nothing outside
    the main thread."""
    previous = {}
    if threading.current_thread() is not threading.main_thread():
        return previous
    for number in _UNWINDING:
        if not ignored_by_launcher(number):
            handler = _on_interrupt if number == signal.SIGINT else _on_terminate
            previous[number] = signal.signal(number, handler)
    return previous
