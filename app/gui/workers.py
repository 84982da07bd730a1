"""Long work off the GUI thread: building a graph (or a whole session) with progress and Cancel.

A :class:`TaskThread` runs ``task(progress)`` once. ``progress(fraction)`` is the callback that
``core.Deformer`` and ``core.session.build_deformer`` accept; it returns True once Cancel was
pressed, which makes the core raise ``InterruptedError``. A result that arrives after Cancel is
dropped too, so a cancelled task never changes anything: the window keeps its previous state.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from typing import Any

from edgedeform.core.errors import EdgeDeformError
from PySide6.QtCore import QThread, Signal


class TaskThread(QThread):
    """Run one task in a thread; exactly one of ``succeeded``, ``failed``, ``cancelled`` follows.

    Signals
    -------
    progress(float)
        Fraction done, 0..1 (emitted when it grows by a percent or more).
    succeeded(object)
        The task's return value.
    failed(str)
        One sentence for an error dialog.
    cancelled()
        Cancel was requested; the result, if any, was dropped.
    """

    progress = Signal(float)
    succeeded = Signal(object)
    failed = Signal(str)
    cancelled = Signal()

    def __init__(
        self, task: Callable[[Callable[[float], bool]], Any], label: str = "", parent=None
    ) -> None:
        super().__init__(parent)
        self.task = task
        self.label = label
        self._cancel = threading.Event()
        self._last_fraction = -1.0
        self.outcome: str | None = None  # "succeeded", "failed" or "cancelled" once finished

    def cancel(self) -> None:
        """Ask the task to stop at its next progress report."""
        self._cancel.set()

    @property
    def cancel_requested(self) -> bool:
        return self._cancel.is_set()

    def _progress(self, fraction: float) -> bool:
        fraction = float(fraction)
        if fraction - self._last_fraction >= 0.01 or fraction >= 1.0:
            self._last_fraction = fraction
            self.progress.emit(fraction)
        return self._cancel.is_set()

    def run(self) -> None:  # noqa: D102 - QThread entry point
        try:
            if self._cancel.is_set():
                raise InterruptedError
            result = self.task(self._progress)
            if not self._cancel.is_set():
                self._progress(1.0)
        except InterruptedError:
            self.outcome = "cancelled"
            self.cancelled.emit()
            return
        except (EdgeDeformError, ValueError) as exc:
            self.outcome = "failed"
            self.failed.emit(str(exc))
            return
        except MemoryError:
            self.outcome = "failed"
            self.failed.emit("not enough memory for this graph; ask for fewer nodes.")
            return
        except Exception as exc:  # noqa: BLE001 - a bug: report it instead of losing the window
            traceback.print_exc()
            self.outcome = "failed"
            self.failed.emit(f"unexpected error while {self.label or 'working'}: {exc}")
            return
        if self._cancel.is_set():
            self.outcome = "cancelled"
            self.cancelled.emit()
            return
        self.outcome = "succeeded"
        self.succeeded.emit(result)


def run_responsive(
    work: Callable[[], Any], cancelled: Callable[[], bool], interval_ms: int = 20
) -> Any:
    """``work()`` in a thread while a local Qt event loop runs: the window repaints, its
    progress indicator moves and Esc reaches it. Returns the result or raises the work's error;
    ``InterruptedError`` as soon as ``cancelled()`` is true (or the application exits), the
    thread then finishing unseen (nothing it made is used).

    For work that must finish before the caller goes on (reading a mesh before anything asks or
    changes): a :class:`TaskThread` suits work whose result arrives later, in a slot.
    """
    from PySide6.QtCore import QEventLoop, QTimer

    outcome: dict[str, Any] = {}

    def target() -> None:
        try:
            outcome["value"] = work()
        except BaseException as exc:  # noqa: BLE001 - re-raised on the GUI thread
            outcome["error"] = exc

    thread = threading.Thread(target=target, name="edgedeform-load", daemon=True)
    loop = QEventLoop()
    timer = QTimer()
    timer.setInterval(int(interval_ms))
    timer.timeout.connect(lambda: (not thread.is_alive() or cancelled()) and loop.quit())
    thread.start()
    timer.start()
    loop.exec()
    timer.stop()
    if thread.is_alive() or cancelled():
        raise InterruptedError("cancelled")
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]
