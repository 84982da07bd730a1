"""Region selections: many vertices at once, for fixing a whole area or moving it as a handle.

- ``vertices_within``: every user point within a radius of a picked point;
- ``read_selection``: a per-vertex status file like the deformation survey's ``.sel``
  (``#`` comments, then one integer per vertex: 0 fixed, 1 free, 2 handle).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from core.errors import ConstraintError


def vertices_within(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Ids (ascending) of the points within ``radius`` of ``centre``."""
    if not (np.isfinite(radius) and radius >= 0):
        raise ConstraintError("the selection radius must be a finite, non-negative number.")
    distance = np.linalg.norm(np.asarray(points) - np.asarray(centre, dtype=np.float64), axis=1)
    return np.flatnonzero(distance <= radius)


def read_selection(path: str | os.PathLike, n_points: int) -> dict[str, np.ndarray]:
    """Read a ``.sel`` file: {"fixed": ids with 0, "handle": ids with 2} (1 is free)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConstraintError(
            f"cannot read the selection {path} ({exc.__class__.__name__})."
        ) from None
    values = [line.split("#", 1)[0].strip() for line in lines]
    values = [v for v in values if v]
    try:
        status = np.array([int(v) for v in values], dtype=np.int64)
    except ValueError:
        raise ConstraintError(f"{path}: every line must be 0, 1 or 2.") from None
    if len(status) != n_points:
        raise ConstraintError(
            f"{path} has {len(status)} entries but the mesh has {n_points} points."
        )
    if not np.isin(status, (0, 1, 2)).all():
        raise ConstraintError(f"{path}: every line must be 0 (fixed), 1 (free) or 2 (handle).")
    return {"fixed": np.flatnonzero(status == 0), "handle": np.flatnonzero(status == 2)}
