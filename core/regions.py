"""Regions and landmarks of a session: constraints by definition, not thousands of vertex ids.

A session may hold (``core.session``)::

    "landmarks": [{"label": "head", "at": [x, y, z], "to": [x, y, z]}, ...]
    "regions": [
      {"name": "condyles", "sphere": {"center": [x, y, z], "radius": 40.0}},
      {"name": "holds", "landmarks": "holds.mrk.json", "radius": 40.0},
      {"name": "tip", "sel": "tip.sel", "by": [0.0, 0.0, 12.0]}
    ]

A landmark binds to the closest point of the surface and is moved to ``to`` (held where it is
without one; ``core.deformer.Deformer.move_points``); ``at`` and ``to`` are in the mesh's frame
and units. A region is defined by a sphere, by a landmark file's points and a radius (the union
of the spheres; the file's points are converted to the mesh's frame, ``core.landmarks``), or by
a ``.sel`` file (its 0 entries held, its 2 entries the region's handle). A region without
``by`` is held where it is; with ``by`` = [dx, dy, dz] its vertices (a ``.sel``'s handle) move by
that offset. Key points in a region are held exactly, other vertices softly (``Deformer.fix``).
File paths are relative to the session file. Regions are applied in order after the vertex
lists, then the landmarks; a vertex named again takes its last constraint.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.core.errors import SessionError, quoted

REGION_KINDS = ("sphere", "landmarks", "sel")
REGION_KEYS = ("name", "by", "radius", *REGION_KINDS)
LANDMARK_KEYS = ("label", "at", "to")


@dataclass(frozen=True)
class SessionLandmark:
    """A landmark of a session: ``at`` on (or near) the surface, ``to`` its target (None: held
    where it is), both in the mesh's frame."""

    label: str
    at: tuple[float, float, float]
    to: tuple[float, float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        item: dict[str, Any] = {"label": self.label, "at": [float(c) for c in self.at]}
        if self.to is not None:
            item["to"] = [float(c) for c in self.to]
        return item


@dataclass(frozen=True)
class Region:
    """A held or moved region, by definition (see the module docstring).

    ``kind`` is "sphere" (``center``, ``radius``), "landmarks" (``path`` to a landmark file,
    ``radius``) or "sel" (``path`` to a ``.sel`` file); ``by`` the offset of a moved region.
    """

    name: str
    kind: str
    radius: float | None = None
    center: tuple[float, float, float] | None = None
    path: Path | None = None
    by: tuple[float, float, float] | None = None

    def to_json(self, base: Path | None = None) -> dict[str, Any]:
        item: dict[str, Any] = {"name": self.name}
        if self.kind == "sphere":
            item["sphere"] = {"center": [float(c) for c in self.center],
                              "radius": float(self.radius)}  # fmt: skip
        else:
            item[self.kind] = _relative(self.path, base)
            if self.kind == "landmarks":
                item["radius"] = float(self.radius)
        if self.by is not None:
            item["by"] = [float(c) for c in self.by]
        return item


def _relative(path: Path, base: Path | None) -> str:
    if base is None:
        return Path(path).as_posix()
    try:
        return Path(os.path.relpath(Path(path).resolve(), base.resolve())).as_posix()
    except ValueError:  # another drive on Windows
        return Path(path).resolve().as_posix()


def _fail(source: str, message: str) -> SessionError:
    return SessionError(f"{source}: {message}")


def _point(raw: Any, what: str, source: str) -> tuple[float, float, float]:
    if not isinstance(raw, list) or len(raw) != 3:
        raise _fail(source, f"{what} must be three numbers.")
    out = []
    for value in raw:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _fail(source, f"{what} must be three finite numbers, not {quoted(value)}.")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise _fail(source, f"{what} must be three finite numbers, not {quoted(value)}.")
        out.append(number)
    return tuple(out)


def _radius(raw: Any, what: str, source: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise _fail(source, f"{what} must be a positive number, not {quoted(raw)}.")
    try:
        value = float(raw)
    except OverflowError:
        value = math.inf
    if not (math.isfinite(value) and value > 0):
        raise _fail(source, f"{what} must be a positive finite number, not {quoted(raw)}.")
    return value


def _path(raw: Any, what: str, base: Path, source: str) -> Path:
    if not isinstance(raw, str) or not raw or "\0" in raw:
        raise _fail(source, f"{what} must be a path to a file.")
    return Path(raw) if Path(raw).is_absolute() else base / raw


def landmarks_from_json(raw: Any, source: str) -> list[SessionLandmark]:
    """Validate a session's ``"landmarks"`` list (unique, non-empty labels; finite points)."""
    if not isinstance(raw, list):
        raise _fail(source, '"landmarks" must be a list of {"label", "at", "to"}.')
    out: list[SessionLandmark] = []
    seen: set[str] = set()
    for item in raw:
        if not isinstance(item, dict) or not {"label", "at"} <= set(item) or set(item) - set(
            LANDMARK_KEYS
        ):
            raise _fail(source, 'each "landmarks" entry must be {"label": …, "at": [x, y, z], '
                                '"to": [x, y, z]} ("to" optional).')  # fmt: skip
        label = item["label"]
        if not isinstance(label, str) or not label.strip():
            raise _fail(source, f"a landmark label must be a non-empty string, not "
                                f"{quoted(label)}.")  # fmt: skip
        if label in seen:
            raise _fail(source, f"the landmark {quoted(label)} is given twice.")
        seen.add(label)
        at = _point(item["at"], f'the "at" of landmark {quoted(label)}', source)
        to = None
        if "to" in item:
            to = _point(item["to"], f'the "to" of landmark {quoted(label)}', source)
        out.append(SessionLandmark(label, at, to))
    return out


def regions_from_json(raw: Any, base: Path, source: str) -> list[Region]:
    """Validate a session's ``"regions"`` list; file paths are resolved against ``base``."""
    if not isinstance(raw, list):
        raise _fail(source, '"regions" must be a list of region objects.')
    out: list[Region] = []
    for number, item in enumerate(raw, start=1):
        if not isinstance(item, dict):
            raise _fail(source, f"region {number} must be an object.")
        unknown = sorted(set(item) - set(REGION_KEYS))
        if unknown:
            raise _fail(source, f"region {number} has an unknown key {quoted(unknown[0])} "
                                f"(known: {', '.join(REGION_KEYS)}).")  # fmt: skip
        name = item.get("name", f"region {number}")
        if not isinstance(name, str) or not name.strip():
            raise _fail(source, f'the "name" of region {number} must be a non-empty string.')
        what = f"region {quoted(name)}"
        kinds = [k for k in REGION_KINDS if k in item]
        if len(kinds) != 1:
            raise _fail(source, f"{what} must have exactly one of "
                                f"{', '.join(REGION_KINDS)}.")  # fmt: skip
        kind = kinds[0]
        by = _point(item["by"], f'the "by" of {what}', source) if "by" in item else None
        if kind == "landmarks" and "radius" not in item:
            raise _fail(source, f'{what} needs a "radius" around its landmarks.')
        if kind != "landmarks" and "radius" in item:
            raise _fail(source, f'{what}: "radius" goes with "landmarks" (a sphere has its own).')
        if kind == "sphere":
            sphere = item["sphere"]
            if not isinstance(sphere, dict) or set(sphere) != {"center", "radius"}:
                raise _fail(source, f'the "sphere" of {what} must be {{"center": [x, y, z], '
                                    '"radius": r}.')  # fmt: skip
            out.append(Region(name, kind, _radius(sphere["radius"], f"the radius of {what}",
                                                  source),
                              center=_point(sphere["center"], f"the center of {what}", source),
                              by=by))  # fmt: skip
        elif kind == "landmarks":
            out.append(Region(name, kind, _radius(item["radius"], f"the radius of {what}", source),
                              path=_path(item[kind], f'the "landmarks" of {what}', base, source),
                              by=by))  # fmt: skip
        else:
            out.append(Region(name, kind, path=_path(item[kind], f'the "sel" of {what}', base,
                                                     source), by=by))  # fmt: skip
    return out


def region_constraints(
    region: Region, points: np.ndarray, used: np.ndarray, mesh_path: str | os.PathLike
) -> tuple[np.ndarray, np.ndarray]:
    """(held ids, moved ids) of a region over the mesh's user points (n, 3); ``used`` (n,) marks
    the points a face uses (only those are taken). A region that selects no point is refused."""
    from edgedeform.core.landmarks import mesh_space, read_landmarks
    from edgedeform.core.selection import read_selection

    what = f"the region {quoted(region.name)}"
    if region.kind == "sel":
        selection = read_selection(region.path, len(points))
        held, handle = selection["fixed"], selection["handle"]
        if region.by is None:
            held, handle = np.union1d(held, handle), handle[:0]
    else:
        if region.kind == "sphere":
            centres = np.array([region.center], dtype=np.float64)
        else:
            centres = read_landmarks(region.path).in_frame(mesh_space(mesh_path))
        inside = np.zeros(len(points), dtype=bool)
        for centre in centres:  # a few spheres; each is vectorised over the points
            inside |= np.linalg.norm(points - centre, axis=1) <= region.radius
        ids = np.flatnonzero(inside & used)
        held, handle = (ids, ids[:0]) if region.by is None else (ids[:0], ids)
    held = held[used[held]]
    handle = handle[used[handle]]
    if not len(held) and not len(handle):
        raise SessionError(f"{what} holds no vertex of the mesh.")
    return held, handle
