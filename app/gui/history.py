"""The edit model's undo history (no Qt): every constraint change is a
:class:`~app.gui.records.Change` applied to the deformer and recorded; undo and redo replay it.

:class:`UndoHistory` is a part of :class:`~app.gui.model.EditModel` (a mix-in over its deformer,
constraints and handle groups); a drag is one record however many frames it had.
"""

from __future__ import annotations

import numpy as np
from edgedeform.app.gui.records import FIXED, Change, Constraint, frozen
from edgedeform.core.deformer import Deformer


class UndoHistory:
    """Changes, undo and redo (mix-in of ``EditModel``)."""

    def _change(
        self, label: str, values: dict[int, Constraint], *, keeps_shape: bool = False,
        group: bool = False,
    ) -> Change | None:  # fmt: skip
        self.require_graph()
        self.require_idle()
        items = []
        for vid, value in values.items():
            vid = int(vid)
            value = frozen(value)
            self.deformer.is_key_point(vid)  # ConstraintError before anything changes
            before = self._constraints.get(vid)
            if before != value:
                items.append((vid, before, value))
        if not items:
            return None
        gid = self._next_group if group else None
        self._next_group += bool(group)
        groups = tuple(
            (vid, self._group_of.get(vid),
             None if after is None else (gid if group else self._group_of.get(vid)))
            for vid, _, after in items
        )  # fmt: skip
        change = Change(label, tuple(items), keeps_shape, groups)
        self._apply(change, forward=True)
        self._record(change)
        return change

    def _landmark_change(self, label: str, edit) -> Change | None:
        """Run ``edit()`` (it changes the deformer's landmarks, or raises before changing
        anything) and record the landmarks before and after it as one undo step."""
        self.require_graph()
        self.require_idle()
        before = self._landmark_state()
        edit()
        after = self._landmark_state()
        self._solution_current = False
        if after == before:
            self._changed()
            return None
        change = Change(label, (), landmarks=(before, after))
        self._record(change)
        return change

    def _record(self, change: Change) -> None:
        """Append an applied change to the history (dropping the undone ones)."""
        del self._history[self._position :]
        self._history.append(change)
        if len(self._history) > self.history_limit:
            del self._history[: len(self._history) - self.history_limit]
        self._position = len(self._history)
        self._changed()

    # -- undo -----------------------------------------------------------------------------------

    @property
    def history_length(self) -> int:
        """Undo steps recorded (undone ones included: Redo can repeat them)."""
        return len(self._history)

    @property
    def can_undo(self) -> bool:
        return self._position > 0

    @property
    def can_redo(self) -> bool:
        return self._position < len(self._history)

    def undo_label(self) -> str | None:
        """Label of the step Undo would revert."""
        return self._history[self._position - 1].label if self.can_undo else None

    def redo_label(self) -> str | None:
        """Label of the step Redo would repeat."""
        return self._history[self._position].label if self.can_redo else None

    def undo(self) -> Change | None:
        """Revert the last change; None when there is nothing to undo."""
        self.require_idle()
        if not self.can_undo:
            return None
        self._position -= 1
        change = self._history[self._position]
        self._apply(change, forward=False)
        self._changed()
        return change

    def redo(self) -> Change | None:
        """Repeat the last undone change; None when there is nothing to redo."""
        self.require_idle()
        if not self.can_redo:
            return None
        change = self._history[self._position]
        self._position += 1
        self._apply(change, forward=True)
        self._changed()
        return change

    def _reset_history(self) -> None:
        self._history.clear()
        self._position = 0

    @staticmethod
    def _apply_to(deformer: Deformer, vid: int, value: Constraint) -> None:
        if value is None:
            deformer.release(vid)
        elif isinstance(value, str) and value == FIXED:
            deformer.fix([vid])
        else:
            deformer.move({vid: value})

    def _apply(self, change: Change, forward: bool) -> None:
        self._solution_current = self._solution_current and change.keeps_shape
        items = change.items if forward else reversed(change.items)
        for vid, before, after in items:
            value = after if forward else before
            self._apply_to(self.deformer, vid, value)
            if value is None:
                self._constraints.pop(vid, None)
            else:
                self._constraints[vid] = value
        for vid, before, after in change.groups:
            value = after if forward else before
            if value is None:
                self._group_of.pop(vid, None)
            else:
                self._group_of[vid] = value
        if change.landmarks is not None:
            self._set_landmark_state(change.landmarks[1 if forward else 0])

    def _set_landmark_state(self, state: tuple) -> None:
        """Make the deformer's landmarks exactly ``state`` (``_landmark_state``'s form)."""
        for label in list(self.deformer.points):
            self.deformer.release_point(label)
        if state:
            labels = [label for label, _, _ in state]
            self.deformer.move_points(labels, np.array([at for _, at, _ in state]),
                                      [np.array(target) for _, _, target in state])  # fmt: skip
