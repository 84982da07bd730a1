"""Graph building in the background: Build graph, Cancel, and the task's signals.

:class:`BuildCommands` is a part of :class:`~app.gui.window.MainWindow` (a mix-in): at most one
:class:`~app.gui.workers.TaskThread` runs at a time (``self.task``); a cancelled one is abandoned
(``self._abandoned``) and every late signal of it is ignored, so a cancelled build changes
nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from edgedeform.app.gui.guard import TITLE, count, guarded, idle
from edgedeform.app.gui.workers import TaskThread
from edgedeform.core.errors import EdgeDeformError
from edgedeform.core.options import GraphOptions, SolverOptions
from PySide6.QtWidgets import QMessageBox

# Guard rail: a drag frame costs about this much per graph node on the 2-core test machine
# (software OpenGL): 20,000 nodes gave 1.5 s a frame (issue 11), 200 nodes 7 ms of solve plus
# about 8 ms of node spheres (``edgedeform bench --gui``). Building a graph whose estimate is
# above SLOW_DRAG_MS (under 10 frames per second) asks first.
DRAG_MS_PER_NODE = 0.075
SLOW_DRAG_MS = 100.0
COLLAPSE_SHARE = 0.9  # of a build's progress bar; skin and solver set-up take the rest


def collapse_share(progress: Callable[[float], bool]) -> Callable[[float], bool]:
    """The core reports the edge collapse's progress 0..1; the bar shows it as 0..90 %, and the
    task's end as 100 %, so it does not sit at 100 % while the skin is computed."""
    return lambda fraction: progress(COLLAPSE_SHARE * float(fraction))


def drag_estimate_ms(nodes: int) -> float:
    """Expected time of one drag frame for a graph of ``nodes`` nodes, in ms:
    ``DRAG_MS_PER_NODE × nodes`` (the solve, blend and node spheres grow with the nodes; the drawn
    surface does not, a proxy stands in for big meshes)."""
    return DRAG_MS_PER_NODE * float(nodes)


def unless_cancelled(deformer, progress: Callable[[float], bool]) -> Any:
    """``deformer`` after a last chance to cancel (the build worker's last step). The drag proxy
    is *not* built in the worker: its decimation is VTK, and a VTK call in a worker beside the
    view's render deadlocked (paintGL's make-current callback waiting for the GIL the worker
    held); ``EditModel.adopt_deformer`` builds it on the GUI thread (about a second at 1M
    vertices)."""
    if progress(COLLAPSE_SHARE):
        raise InterruptedError
    return deformer


class BuildCommands:
    """Build graph and Cancel (mix-in of ``MainWindow``)."""

    # -- graph building -------------------------------------------------------------------------

    @idle
    @guarded
    def build_graph(self, options: tuple[GraphOptions, SolverOptions] | None = None) -> None:
        """Build key points and graph in the worker thread (the model changes only on success).

        ``options`` defaults to what the panel shows.
        """
        if self.model.mesh is None:
            raise EdgeDeformError("there is no mesh; open one first.")
        self.model.require_idle()
        if self.task is not None:
            raise EdgeDeformError("a build is already running; wait for it or cancel it.")
        graph, solver = self.panel.options() if options is None else options
        model = self.model
        if model.deformer is not None and not model.options_differ(graph, solver):
            # The same graph again would only throw the undo history away.
            self.say("the graph already has these settings; nothing to rebuild (change a "
                     "setting first)")  # fmt: skip
            return
        lost = []
        if model.deformer is not None and model.constraints:
            lost.append("constraints on vertices that are not key points of the new graph "
                        "become surface handles (held softly)")  # fmt: skip
        steps = model.history_length
        if model.deformer is not None and steps:
            lost.append(f"the undo history ({count(steps, 'step')}) is cleared")
        if lost:
            answer = QMessageBox.question(
                self, TITLE,
                f"A new graph: {'; '.join(lost)}. Build it?",
                QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                QMessageBox.StandardButton.No,
            )  # fmt: skip
            if answer != QMessageBox.StandardButton.Yes:
                return

        if not self._accept_drag_speed(graph.nodes):
            return

        def task(progress):
            return unless_cancelled(
                self.model.new_deformer(graph, solver, collapse_share(progress)), progress
            )

        def done(deformer) -> None:
            first = self.model.deformer is None
            kept, dropped = self.model.adopt_deformer(deformer)
            note = f"; {dropped} constraints did not fit the new graph" if dropped else ""
            self.say(f"graph built: {deformer.n_nodes} nodes{note}", 8000)
            if first:
                self.scene.reset_camera()
                self.editor.render()

        self._start_task(task, "building the graph", done)

    def _accept_drag_speed(self, nodes: int) -> bool:
        """Warn before a graph whose drag frames would be slow (``drag_estimate_ms``); True to
        build."""
        estimate = drag_estimate_ms(nodes)
        if estimate <= SLOW_DRAG_MS:
            return True
        answer = QMessageBox.question(
            self, TITLE,
            f"A graph of {nodes:,} nodes would drag at about {1e3 / estimate:.0f} frames per "
            f"second ({estimate:.0f} ms a frame); fewer nodes drag faster. Build it?",
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No,
        )  # fmt: skip
        return answer == QMessageBox.StandardButton.Yes

    def _start_task(self, task, label: str, on_success: Callable[[Any], None]) -> None:
        thread = TaskThread(task, label, self)
        thread.progress.connect(self._task_progress)
        thread.succeeded.connect(self._task_succeeded)
        thread.failed.connect(self._task_failed)
        thread.cancelled.connect(self._task_cancelled)
        thread.finished.connect(self._task_finished)
        self.task = thread
        self._task_success = on_success
        self.editor.enabled = False
        self.panel.set_building(True)
        self.solve_label.setText("")  # the last graph's numbers are not this one's
        self.fps_label.setText("")
        self.say(f"{label}…")
        self._update_ui()
        thread.start()

    def _stop_task(self) -> None:
        """Cancel a running task and wait for it and for abandoned ones (late signals are
        ignored)."""
        if self.task is not None:
            task, self.task = self.task, None
            task.cancel()
            task.wait()
            self._task_done_ui()
        for task in list(self._abandoned):
            task.wait()

    def _task_done_ui(self) -> None:
        self._task_success = None
        self.editor.enabled = True
        self.panel.set_building(False)
        self._update_ui()

    @guarded
    def cancel(self) -> None:
        """Esc: cancel a drag in progress, else the running build."""
        if self.editor.dragging:
            self.style.cancel()
            self.editor.cancel_drag()
        elif self.loading is not None:
            self._load_cancelled = True  # ``_load_mesh`` returns at once and says so
        elif self.task is not None:
            # Abandon the task at once, whatever it is doing (the core checks Cancel only between
            # steps): its thread stops at its next check or finishes unseen, and every signal it
            # still sends, a finished graph included, is ignored.
            task, self.task = self.task, None
            task.cancel()
            self._abandoned.append(task)
            self._task_done_ui()
            self.say("cancelled; nothing changed", 5000)

