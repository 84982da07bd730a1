"""Region selections: many vertices at once, for fixing a whole area or moving it as a handle.

- ``vertices_within``: every user point within a radius of a picked point;
- ``read_selection``: a per-vertex status file like the deformation survey's ``.sel``
  (``#`` comments, then one integer per vertex: 0 fixed, 1 free, 2 handle).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from edgedeform.core.errors import ConstraintError


def vertices_within(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Ids (ascending) of the points within ``radius`` of ``centre``."""
    if not (np.isfinite(radius) and radius >= 0):
        raise ConstraintError("the selection radius must be a finite, non-negative number.")
    distance = np.linalg.norm(np.asarray(points) - np.asarray(centre, dtype=np.float64), axis=1)
    return np.flatnonzero(distance <= radius)


def read_sel(path: str | os.PathLike, n_points: int | None = None) -> np.ndarray:
    """Per-vertex status (n,) int8 of a ``.sel`` file: 0 fixed, 1 free, 2 handle.

    ``#`` starts a comment; the remaining words are one integer per vertex. With ``n_points``
    the count must match the mesh.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConstraintError(
            f"cannot read the selection {path} ({exc.__class__.__name__})."
        ) from None
    words = [w for line in text.splitlines() for w in line.split("#", 1)[0].split()]
    try:
        status = np.array([int(w) for w in words], dtype=np.int64)
    except ValueError:
        raise ConstraintError(f"{path} is not a .sel file (one integer per vertex).") from None
    if n_points is not None and len(status) != n_points:
        raise ConstraintError(
            f"{path} has {len(status)} entries but the mesh has {n_points} points."
        )
    if not np.isin(status, (0, 1, 2)).all():
        raise ConstraintError(f"{path}: every entry must be 0 (fixed), 1 (free) or 2 (handle).")
    return status.astype(np.int8)


def read_selection(path: str | os.PathLike, n_points: int) -> dict[str, np.ndarray]:
    """Read a ``.sel`` file as {"fixed": ids with 0, "handle": ids with 2} (1 is free)."""
    status = read_sel(path, n_points)
    return {"fixed": np.flatnonzero(status == 0), "handle": np.flatnonzero(status == 2)}
