"""Live deformation during a drag, with coalescing: the newest pointer position always wins.

Mouse moves only store the latest target. At most one frame is in flight: when it is done the
next one starts from whatever target is newest then, so a slow solve skips positions instead of
queueing them and the mesh never trails the pointer by more than one frame.

Two ways to compute a frame (``mode``):

``"sync"``
    On the GUI thread, from a zero-delay timer (input events that arrived meanwhile are handled
    first, and just overwrite the target).
``"thread"``
    In one worker thread; the GUI thread only draws finished frames and keeps handling input
    while the next one is computed. The worker touches only the deformer
    (``EditModel.live_frame``); the GUI thread waits for it before ending the drag.
``"auto"`` (default)
    Starts synchronously and switches to the worker for the rest of the drag as soon as a frame's
    solve and blend take longer than ``budget_ms`` (100 ms: several frames) twice in a row.

When the pointer rests (no new target for ``SETTLE_MS`` after a frame) one more frame is
computed, solved cold: the exact solution the release will show, so what the user sees before
letting go is what the release gives (warm frames lag it, and can differ from it by far more:
``EditModel.live_frame``).

Why the worker is not used for every slow frame: the numba kernels, numpy and VTK's render all
hold the GIL, so a worker cannot overlap solving with drawing; it only keeps the event loop
alive between GIL switches. Measured on the 2-core test machine (creature, 200 nodes), the
worker made drags slower (7 drawn frames for 59 pointer moves against 58 on the GUI thread), so
it is kept for solves long enough that an unresponsive window would be worse.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
from edgedeform.app.gui.model import Change, EditModel, Frame
from PySide6.QtCore import QObject, QTimer, Signal, Slot

LIVE_MODES = ("auto", "sync", "thread")
FRAME_BUDGET_MS = 100.0
SLOW_FRAMES = 2  # consecutive frames over budget before switching (the first may load caches)
# The pointer has rested this long: the settled (cold-solved) frame. Longer than the gap
# between two moves of a hand-held drag, short enough to be done before a release.
SETTLE_MS = 120
SETTLE_MAX_MS = 1000


class LiveDrag(QObject):
    """Coalescing driver of ``EditModel.live_frame`` for one drag at a time."""

    frame_ready = Signal(object)  # Frame
    failed = Signal(str)
    _worker_done = Signal(int, object)  # generation, Future

    def __init__(
        self, model: EditModel, parent: QObject | None = None, *, mode: str = "auto",
        budget_ms: float = FRAME_BUDGET_MS,
    ) -> None:  # fmt: skip
        super().__init__(parent)
        if mode not in LIVE_MODES:
            raise ValueError(f"mode must be one of {LIVE_MODES}, not {mode!r}")
        self.model = model
        self.mode = mode
        self.budget_ms = float(budget_ms)
        self.threaded = False
        self.proxy = False  # ask the model for proxy frames (``EditModel.live_frame``)
        self.track: np.ndarray | None = None  # user vertices whose positions a frame carries
        self.frames_computed = 0
        self.targets_received = 0
        self._slow_frames = 0
        self._generation = 0
        self._latest: np.ndarray | None = None
        self._busy = False
        self._future: Future | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._worker_done.connect(self._on_worker_done)
        self._settled = True  # the last frame drawn is the settled one (or there is none)
        self._settle_pending = False
        self._rest = QTimer(self)
        self._rest.setSingleShot(True)
        self._rest.setInterval(SETTLE_MS)
        self._rest.timeout.connect(self._on_rest)

    @property
    def active(self) -> bool:
        return self.model.dragging

    @property
    def settled(self) -> bool:
        """The last frame drawn was solved cold at the newest target (the pointer rested)."""
        return self.model.dragging and self._settled and self._latest is None and not self._busy

    def begin(self, vertex_id: int, patch=None) -> None:
        """Start a drag of a vertex (and of a surface patch around it, ``EditModel.begin_drag``)."""
        self.model.begin_drag(vertex_id, patch)
        self._generation += 1
        self._latest = None
        self._busy = False
        self.threaded = self.mode == "thread"
        self.frames_computed = 0
        self.targets_received = 0
        self._slow_frames = 0
        self._settled = True
        self._settle_pending = False
        self._rest.stop()

    def request(self, target: np.ndarray) -> None:
        """Ask for a frame with the dragged node at ``target``; replaces any pending target."""
        if not self.model.dragging:
            return
        self._latest = np.asarray(target, dtype=np.float64).copy()
        self.targets_received += 1
        self._settled = False
        self._settle_pending = False
        self._rest.stop()  # started again when a frame is done and no newer target waits
        self._kick()

    def finish(self) -> Change | None:
        """End the drag at the newest target: one undo step (None when nothing moved)."""
        self._settle()
        if self._latest is not None:
            self.model.drag_to(self._latest)
            self._latest = None
        return self.model.end_drag()

    def cancel(self) -> None:
        """Abandon the drag; the node goes back to what it was."""
        self._settle()
        self._latest = None
        self.model.cancel_drag()

    def shutdown(self) -> None:
        """Stop the worker thread (call before the window goes away)."""
        self._settle()
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    # -- internals ------------------------------------------------------------------------------

    def _settle(self) -> None:
        """Wait for a frame in flight and drop every result not yet drawn."""
        if self._future is not None:
            try:
                self._future.result()
            except Exception:  # noqa: BLE001 - the drag is ending; its last frame does not matter
                pass
            self._future = None
        self._generation += 1
        self._busy = False
        self._rest.stop()
        self._settle_pending = False

    @Slot()
    def _on_rest(self) -> None:
        """The pointer rests: ask for the settled frame (after any frame in flight)."""
        if self.model.dragging and not self._settled:
            self._settle_pending = True
            self._kick()

    def _kick(self) -> None:
        settle = self._latest is None and self._settle_pending
        if self._busy or (self._latest is None and not settle):
            return
        self._busy = True
        if self.threaded:
            target, self._latest = self._latest, None
            self._settle_pending = False
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="live-drag")
            generation = self._generation
            future = self._executor.submit(self._compute, target, settle)
            self._future = future
            future.add_done_callback(lambda done: self._worker_done.emit(generation, done))
        else:
            QTimer.singleShot(0, self._run_sync)

    def _compute(self, target: np.ndarray | None, settle: bool = False) -> Frame:
        return self.model.live_frame(target, proxy=self.proxy, track=self.track, settle=settle)

    @Slot()
    def _run_sync(self) -> None:
        self._busy = False
        settle = self._latest is None and self._settle_pending
        if not self.model.dragging or (self._latest is None and not settle):
            return
        target, self._latest = self._latest, None
        self._settle_pending = False
        try:
            frame = self._compute(target, settle)
        except Exception as exc:  # noqa: BLE001 - reported, the drag goes on
            self.failed.emit(str(exc))
            return
        self._after_frame(frame)

    @Slot(int, object)
    def _on_worker_done(self, generation: int, future: Future) -> None:
        if generation != self._generation:
            return  # a result of an ended drag
        self._future = None
        self._busy = False
        exc = future.exception()
        if exc is not None:
            self.failed.emit(str(exc))
            return
        self._after_frame(future.result())

    def _after_frame(self, frame: Frame) -> None:
        self.frames_computed += 1
        self._settled = frame.settled
        cost = frame.stats.solve_ms + frame.stats.blend_ms + frame.normals_ms
        if frame.settled:
            cost = 0.0  # a cold solve, once per rest: not the pace of the drag
        self._slow_frames = self._slow_frames + 1 if cost > self.budget_ms else 0
        if self.mode == "auto" and not self.threaded and self._slow_frames >= SLOW_FRAMES:
            self.threaded = True
        start = time.perf_counter()
        self.frame_ready.emit(frame)  # drawn now (the window renders it)
        if not frame.settled and self._latest is None and self.model.dragging:
            # Timed from the frame's end, not the move's, and at least 1.5 frames (solve and
            # render): on a slow renderer the next move may come only after the paint.
            frame_ms = cost + (time.perf_counter() - start) * 1e3
            self._rest.start(int(min(SETTLE_MAX_MS, max(SETTLE_MS, 1.5 * frame_ms))))
        self._kick()
