"""The edit model's records: constraint values, undo steps and drawn frames (no Qt).

See :mod:`app.gui.model` for what the constraint values mean.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from edgedeform.core.deformer import DeformStats

FIXED = "fixed"


class Held(tuple):
    """A position constraint made by "fix" (held where the point was): drawn as fixed, saved
    as a move."""

    __slots__ = ()


Constraint = None | str | tuple[float, float, float]


def is_held(value: Constraint) -> bool:
    """True for a constraint drawn as fixed: ``FIXED`` or held where it was (``Held``)."""
    return isinstance(value, Held) or (isinstance(value, str) and value == FIXED)


@dataclass(frozen=True)
class Change:
    """One undo step: ``items`` are (vertex id, value before, value after)."""

    label: str
    items: tuple[tuple[int, Constraint, Constraint], ...]
    keeps_shape: bool = False  # a hold: the current solution satisfies it both ways
    # (vertex id, handle group before, after): which vertices form one surface handle (a patch
    # held or dragged together), so a click or right-click on any of it frees all of it.
    groups: tuple[tuple[int, int | None, int | None], ...] = ()
    # (before, after) of the landmarks when the step changed them: each the whole set, in
    # order, as (label, where given (3,), target (3,)) tuples (``EditModel._landmark_state``).
    landmarks: tuple[tuple, tuple] | None = None


@dataclass(frozen=True)
class Frame:
    """What the scene draws after a solve.

    Attributes
    ----------
    points, normals : (n_user, 3) float64
        Deformed user points and their unit normals.
    nodes : (m, 3) float64
        Deformed key-point positions.
    stats : DeformStats
        Of the solve and blend that made the frame.
    normals_ms : float
        Time spent blending normals.
    exact : bool
        True for a cold solve (the reproducible result), False for a live drag frame.
    proxy : bool
        ``points`` and ``normals`` are those of the model's drag proxy (p, 3), deformed by the
        same node transforms, instead of the mesh's.
    tracked : (t, 3) float64 or None
        Deformed positions of the user vertices ``live_frame`` was asked to track (the surface
        handles drawn as markers), when ``points`` does not hold them.
    settled : bool
        A drag frame solved cold because the pointer rested (``EditModel.live_frame``): what
        the release will show.
    """

    points: np.ndarray
    normals: np.ndarray
    nodes: np.ndarray
    stats: DeformStats
    normals_ms: float
    exact: bool
    proxy: bool = False  # points/normals are the drag proxy's (``app.gui.proxy``), not the mesh's
    tracked: np.ndarray | None = None  # (t, 3) positions of the user vertices asked for
    settled: bool = False


def frozen(value: Constraint) -> Constraint:
    if value is None or (isinstance(value, str) and value == FIXED):
        return value
    kind = Held if isinstance(value, Held) else tuple
    return kind(float(c) for c in np.asarray(value, dtype=np.float64).reshape(3))
