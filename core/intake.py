"""Mesh intake: read a file, triangulate, weld, clean, and check it — keeping the user's layout.

Every later stage works on a clean, welded triangle mesh (``TriMesh.vertices``,
``TriMesh.faces``), while output files keep the user's own points in the user's order
(``TriMesh.points``). ``TriMesh.user_to_vertex`` maps each user point to its welded vertex
(-1 for points no face uses) and ``TriMesh.vertex_to_user`` maps back to the first user point
at that position.

Cleaning steps, all reported in ``CleanReport``:

1. polygons are fan-triangulated (pyvista ``triangulate``; OFF/OBJ polygons by fan);
2. points with identical coordinates are welded (STL triangle soups, OBJ texture seams);
3. faces with a repeated vertex or zero area are dropped (degenerate);
4. faces with the same three vertices as an earlier face are dropped (duplicate);
5. vertices that no remaining face uses are left out of the clean mesh (unused).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyvista as pv

from core.errors import MeshReadError, MeshValidationError

MESH_EXTENSIONS = (".stl", ".ply", ".obj", ".vtk", ".vtp", ".off")


@dataclass(frozen=True)
class CleanReport:
    """What cleaning did: counts of welded points, dropped faces and unused points."""

    user_points: int
    user_faces: int
    welded_points: int
    degenerate_faces: int
    duplicate_faces: int
    unused_points: int

    def summary(self) -> str:
        parts = []
        if self.welded_points:
            parts.append(f"welded {self.welded_points} duplicate points")
        if self.degenerate_faces:
            parts.append(f"dropped {self.degenerate_faces} degenerate faces")
        if self.duplicate_faces:
            parts.append(f"dropped {self.duplicate_faces} duplicate faces")
        if self.unused_points:
            parts.append(f"{self.unused_points} points used by no face")
        return "; ".join(parts) if parts else "clean"


@dataclass(frozen=True)
class TriMesh:
    """A welded, cleaned triangle mesh plus the map back to the user's points.

    Attributes
    ----------
    points : (n_user, 3) float64
        The user's points, in the user's order (all of them, used or not).
    vertices : (n, 3) float64
        Unique positions that faces use.
    faces : (f, 3) int64
        Triangles as indices into ``vertices``.
    user_to_vertex : (n_user,) int64
        Welded vertex of each user point, -1 for points that no face uses.
    vertex_to_user : (n,) int64
        First user point at each welded vertex.
    report : CleanReport
    """

    points: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    user_to_vertex: np.ndarray
    vertex_to_user: np.ndarray
    report: CleanReport

    @property
    def bbox_diagonal(self) -> float:
        """Length of the diagonal of the vertices' axis-aligned bounding box."""
        return float(np.linalg.norm(self.vertices.max(axis=0) - self.vertices.min(axis=0)))


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes (sessions store it to recognise their mesh)."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _polydata_from_triangles(points: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    if len(faces) == 0:
        return pv.PolyData(points)
    return pv.PolyData.from_regular_faces(points, faces)


def _fan_triangulate(polygons: list[list[int]]) -> np.ndarray:
    triangles = [
        (poly[0], poly[j], poly[j + 1]) for poly in polygons for j in range(1, len(poly) - 1)
    ]
    return np.asarray(triangles, dtype=np.int64).reshape(-1, 3)


def read_off(path: str | os.PathLike) -> pv.PolyData:
    """Read an ASCII OFF file (``OFF`` header, counts, points, polygons; comments with #)."""
    with open(path, encoding="utf-8", errors="replace") as stream:
        tokens = [line.split("#", 1)[0].split() for line in stream]
    lines = [t for t in tokens if t]
    if not lines:
        raise MeshReadError(f"{path} is empty.")
    header = lines[0]
    if not header[0].upper().endswith("OFF"):
        raise MeshReadError(f"{path} is not an OFF file (its first word is not OFF).")
    rest = header[1:] if len(header) > 1 else []
    body = lines[1:]
    if not rest:
        if not body:
            raise MeshReadError(f"{path} has no vertex and face counts.")
        rest, body = body[0], body[1:]
    try:
        n_points, n_faces = int(rest[0]), int(rest[1])
        if len(body) < n_points + n_faces:
            raise ValueError
        points = np.array([[float(v) for v in row[:3]] for row in body[:n_points]])
        polygons = [
            [int(v) for v in row[1 : 1 + int(row[0])]]
            for row in body[n_points : n_points + n_faces]
        ]
    except (ValueError, IndexError):
        raise MeshReadError(f"{path} is a truncated or malformed OFF file.") from None
    points = points.reshape(-1, 3)
    faces = _fan_triangulate(polygons)
    if faces.size and (faces.min() < 0 or faces.max() >= n_points):
        raise MeshReadError(f"{path} has faces that refer to vertices that do not exist.")
    return _polydata_from_triangles(points, faces)


def read_obj(path: str | os.PathLike) -> pv.PolyData:
    """Read an OBJ's positions and faces, keeping its ``v`` lines as the points, in order.

    VTK's reader splits a vertex wherever texture or normal indices differ (texture seams);
    this reader keeps the user's ``v`` layout so output files line up with the input.
    """
    positions: list[list[float]] = []
    polygons: list[list[int]] = []
    try:
        with open(path, encoding="utf-8", errors="replace") as stream:
            for line in stream:
                if line.startswith("v "):
                    positions.append([float(v) for v in line.split()[1:4]])
                elif line.startswith("f "):
                    refs = [int(item.split("/", 1)[0]) for item in line.split()[1:]]
                    count = len(positions)
                    # OBJ indices are 1-based; negative ones count back from the last vertex.
                    polygons.append([r - 1 if r > 0 else count + r for r in refs])
    except ValueError:
        raise MeshReadError(f"{path} is a malformed OBJ file.") from None
    points = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    faces = _fan_triangulate(polygons)
    if faces.size and (faces.min() < 0 or faces.max() >= len(points)):
        raise MeshReadError(f"{path} has faces that refer to vertices that do not exist.")
    return _polydata_from_triangles(points, faces)


@contextlib.contextmanager
def _vtk_quiet():
    """Silence VTK's own error printing: a bad file becomes one MeshReadError, not a dump."""
    from vtkmodules.vtkCommonCore import vtkObject

    previous = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        vtkObject.SetGlobalWarningDisplay(previous)


def read_mesh(path: str | os.PathLike) -> pv.PolyData:
    """Read STL, PLY, OBJ, VTK, VTP or OFF into a PolyData (points keep the file's order).

    Raises
    ------
    MeshReadError
        Missing, empty, unknown-format or unreadable file.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshReadError(f"{path} does not exist or is not a file.")
    suffix = path.suffix.lower()
    if suffix not in MESH_EXTENSIONS:
        raise MeshReadError(
            f"{path} has an unsupported extension; use one of {', '.join(MESH_EXTENSIONS)}."
        )
    if path.stat().st_size == 0:
        raise MeshReadError(f"{path} is an empty (zero-byte) file.")
    if suffix == ".off":
        return read_off(path)
    if suffix == ".obj":
        return read_obj(path)
    try:
        with _vtk_quiet():
            data = pv.read(path)
    except Exception as exc:  # VTK readers raise many kinds; the user needs one sentence.
        raise MeshReadError(f"{path} could not be read as a mesh ({exc}).") from None
    if isinstance(data, pv.MultiBlock):
        data = data.combine().extract_surface()
    if not isinstance(data, pv.PolyData):
        data = data.extract_surface()
    return data


def polydata_triangles(mesh: pv.PolyData) -> np.ndarray:
    """The mesh's polygons as a (f, 3) triangle array (polygons fan-triangulated)."""
    cells = np.asarray(mesh.faces, dtype=np.int64)
    if cells.size == 0:
        return np.empty((0, 3), dtype=np.int64)
    if cells.size % 4 == 0 and (cells[::4] == 3).all():
        return cells.reshape(-1, 4)[:, 1:].copy()
    only_polys = pv.PolyData(np.asarray(mesh.points), faces=cells)
    return np.asarray(only_polys.triangulate().regular_faces, dtype=np.int64).reshape(-1, 3)


def prepare_mesh(mesh: pv.PolyData, source: str = "the mesh") -> TriMesh:
    """Check, weld and clean a PolyData into a ``TriMesh`` (see the module docstring).

    Raises
    ------
    MeshValidationError
        No points, no triangles, non-finite coordinates.
    """
    points = np.asarray(mesh.points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise MeshValidationError(f"{source} has no points.")
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise MeshValidationError(f"{source} has {bad} points with NaN or infinite coordinates.")
    triangles = polydata_triangles(mesh)
    if len(triangles) == 0:
        raise MeshValidationError(f"{source} has no faces (a point cloud cannot be deformed).")

    # Weld identical positions: np.unique on rows gives a deterministic (sorted) order.
    unique_positions, weld = np.unique(points, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    welded_points = len(points) - len(unique_positions)
    tri = weld[triangles]

    a, b, c = (unique_positions[tri[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    repeated = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
    degenerate = repeated | (area2 == 0.0)
    tri = tri[~degenerate]
    # Duplicate faces: the same vertex set, whatever the orientation; keep the first.
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    keep = np.sort(first)
    duplicate_faces = len(tri) - len(keep)
    tri = tri[keep]
    if len(tri) == 0:
        raise MeshValidationError(f"{source} has only degenerate faces.")

    used = np.zeros(len(unique_positions), dtype=bool)
    used[tri.ravel()] = True
    # Number the used welded positions in order of their first user point, so the clean
    # mesh follows the user's layout (a welded vertex takes the id of its first occurrence).
    first_user = np.full(len(unique_positions), len(points), dtype=np.int64)
    np.minimum.at(first_user, weld, np.arange(len(points)))
    used_ids = np.flatnonzero(used)
    order = used_ids[np.argsort(first_user[used_ids], kind="stable")]
    renumber = np.full(len(unique_positions), -1, dtype=np.int64)
    renumber[order] = np.arange(len(order))

    faces = renumber[tri]
    user_to_vertex = renumber[weld]
    vertex_to_user = first_user[order]
    report = CleanReport(
        user_points=len(points),
        user_faces=len(triangles),
        welded_points=int(welded_points),
        degenerate_faces=int(degenerate.sum()),
        duplicate_faces=int(duplicate_faces),
        unused_points=int((user_to_vertex < 0).sum()),
    )
    return TriMesh(
        points=points,
        vertices=points[vertex_to_user],
        faces=faces,
        user_to_vertex=user_to_vertex,
        vertex_to_user=vertex_to_user,
        report=report,
    )
