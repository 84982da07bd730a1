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
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np
import pyvista as pv

from core.collapse.fast import _area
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
        polygons = []
        for row in body[n_points : n_points + n_faces]:
            polygon = [int(v) for v in row[1 : 1 + int(row[0])]]
            if len(polygon) != int(row[0]):
                raise ValueError  # a face row with fewer indices than it announces
            polygons.append(polygon)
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
    number = 0
    try:
        with open(path, encoding="utf-8", errors="replace") as stream:
            for number, line in enumerate(stream, start=1):  # noqa: B007 (used in the error)
                words = line.split()
                if not words:
                    continue
                if words[0] == "v":
                    coordinates = [float(v) for v in words[1:4]]
                    if len(coordinates) < 3:
                        raise ValueError
                    positions.append(coordinates)
                elif words[0] == "f":
                    refs = [int(item.split("/", 1)[0]) for item in words[1:]]
                    count = len(positions)
                    # OBJ indices are 1-based; negative ones count back from the last vertex.
                    polygons.append([r - 1 if r > 0 else count + r for r in refs])
    except ValueError:
        raise MeshReadError(f"{path} is a malformed OBJ file (line {number}).") from None
    points = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    faces = _fan_triangulate(polygons)
    if faces.size and (faces.min() < 0 or faces.max() >= len(points)):
        raise MeshReadError(f"{path} has faces that refer to vertices that do not exist.")
    return _polydata_from_triangles(points, faces)


class _VtkMessages:
    """Text VTK printed while a file was read (its errors and warnings), for the one sentence."""

    def __init__(self) -> None:
        self.window = None

    @property
    def text(self) -> str:
        return self.window.GetOutput() if self.window is not None else ""

    def first_error(self) -> str | None:
        """The first message line that reports an error ("Error reading binary data!"), if any.

        VTK writes "ERROR: In file.cxx, line N" or "Generic Warning: In ..." before each message;
        those location lines and the "vtkReader (0x...): " prefix are left out.
        """
        for line in self.text.splitlines():
            line = line.strip()
            if not line or line.startswith(("ERROR: In ", "Warning: In ", "Generic Warning: In ")):
                continue
            if "error" in line.lower():
                return re.sub(r"^vtk\w+ \(0x[0-9a-fA-F]+\): ", "", line)
        return None


@contextlib.contextmanager
def _vtk_quiet():
    """Silence VTK while reading and collect what it says instead.

    A bad file becomes one MeshReadError, not a dump: VTK's output window is replaced by a string
    window (whose text the caller inspects), VTK's logger is muted, and the warnings and root
    ``logging`` records that pyvista's readers emit are dropped. (These settings are process-wide;
    while a file is read, other threads' VTK messages are collected here too.)
    """
    import logging

    from vtkmodules.vtkCommonCore import vtkLogger, vtkOutputWindow, vtkStringOutputWindow

    pyvista_folder = os.path.dirname(pv.__file__)

    def not_from_pyvista(record: logging.LogRecord) -> bool:
        return not record.pathname.startswith(pyvista_folder)

    messages = _VtkMessages()
    window = vtkStringOutputWindow()
    previous_window = vtkOutputWindow.GetInstance()
    previous_verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkOutputWindow.SetInstance(window)
    messages.window = window
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    logging.root.addFilter(not_from_pyvista)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield messages
    finally:
        logging.root.removeFilter(not_from_pyvista)
        vtkLogger.SetStderrVerbosity(vtkLogger.ConvertToVerbosity(previous_verbosity))
        vtkOutputWindow.SetInstance(previous_window)


# -- checks before VTK sees a file: its STL reader silently reads part of a truncated file and
#    its PLY reader crashes the process (segmentation fault) on a truncated binary file or on
#    face indices out of range.

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_INDEX_NAMES = ("vertex_indices", "vertex_index")


def check_stl(path: Path) -> None:
    """Refuse a truncated binary STL (fewer bytes than its header's triangle count needs) or a
    truncated ASCII STL (no ``endsolid``) before VTK, which reads the part that is there."""
    size = path.stat().st_size
    with open(path, "rb") as stream:
        head = stream.read(1024)
        stream.seek(max(size - 1024, 0))
        tail = stream.read()
    count = int.from_bytes(head[80:84], "little") if size >= 84 else -1
    if count >= 0 and size >= 84 + 50 * count:
        if count == 0:
            raise MeshReadError(f"{path} is a binary STL with no triangles.")
        return  # binary; trailing bytes beyond the triangles are VTK's to judge
    if head.lstrip().lower().startswith(b"solid") and b"\0" not in head:
        if b"endsolid" not in tail.lower():
            raise MeshReadError(f"{path} is a truncated ASCII STL file (it has no endsolid line).")
        return
    if count > 0:
        raise MeshReadError(
            f"{path} is truncated or not an STL file: its header announces {count} triangles "
            f"({84 + 50 * count} bytes) but the file has {size} bytes."
        )
    raise MeshReadError(f"{path} is not an STL file.")


def _ply_header(path: Path, data: bytes) -> tuple[str, list, int]:
    """(format, elements, body offset) of a PLY file; elements are (name, count, properties)
    with properties ("name", dtype) or ("name", count dtype, item dtype) for lists."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshReadError(f"{path} is not a PLY file (no ply ... end_header header).")
    newline = data.find(b"\n", end)
    body = newline + 1 if newline >= 0 else len(data)
    fmt = ""
    elements: list = []
    try:
        for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
            words = line.split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and words[1] == "list":
                elements[-1][2].append((words[4], _PLY_TYPES[words[2]], _PLY_TYPES[words[3]]))
            elif words[0] == "property":
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
    except (IndexError, KeyError, ValueError):
        raise MeshReadError(f"{path} has a malformed PLY header.") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshReadError(f"{path} has an unknown PLY format {fmt!r}.")
    if any(count < 0 for _, count, _ in elements):
        raise MeshReadError(f"{path} has a malformed PLY header (a negative element count).")
    return fmt, elements, body


def _ply_binary_faces(path, data, offset, count, properties, order) -> tuple[int, list]:
    """Walk one binary element with list properties; returns (end offset, [index arrays])."""
    truncated = MeshReadError(f"{path} is a truncated binary PLY file.")
    # Fast path: every list as long as the first row's (all triangles, say): one strided view.
    lengths = []
    probe = offset
    for prop in properties:
        if len(prop) == 2:
            probe += np.dtype(prop[1]).itemsize
            continue
        length_type = np.dtype(prop[1]).newbyteorder(order)
        if probe + length_type.itemsize > len(data):
            raise truncated
        length = int(np.frombuffer(data, length_type, 1, probe)[0])
        lengths.append(length)
        probe += length_type.itemsize + length * np.dtype(prop[2]).itemsize
    fields = []
    for index, prop in enumerate(properties):
        if len(prop) == 2:
            fields.append((f"f{index}", np.dtype(prop[1]).newbyteorder(order)))
        else:
            fields.append((f"n{index}", np.dtype(prop[1]).newbyteorder(order)))
            fields.append((f"l{index}", np.dtype(prop[2]).newbyteorder(order), (lengths.pop(0),)))
    row = np.dtype(fields)
    list_ids = [i for i, prop in enumerate(properties) if len(prop) == 3]
    if offset + row.itemsize * count <= len(data):
        table = np.frombuffer(data, row, count, offset)
        if all(np.all(table[f"n{i}"] == table.dtype[f"l{i}"].shape[0]) for i in list_ids):
            lists = [table[f"l{i}"].reshape(-1) for i in list_ids]
            return offset + row.itemsize * count, lists
    # Mixed polygon sizes: walk row by row.
    lists: list = [[] for p in properties if len(p) == 3]
    for _ in range(count):
        slot = 0
        for prop in properties:
            if len(prop) == 2:
                offset += np.dtype(prop[1]).itemsize
                continue
            length_type = np.dtype(prop[1]).newbyteorder(order)
            item_type = np.dtype(prop[2]).newbyteorder(order)
            if offset + length_type.itemsize > len(data):
                raise truncated
            length = int(np.frombuffer(data, length_type, 1, offset)[0])
            offset += length_type.itemsize
            if length < 0 or offset + length * item_type.itemsize > len(data):
                raise truncated
            lists[slot].append(np.frombuffer(data, item_type, length, offset))
            offset += length * item_type.itemsize
            slot += 1
    return offset, [np.concatenate(items) if items else np.empty(0, np.int64) for items in lists]


def check_ply(path: Path) -> None:
    """Refuse a truncated PLY or one whose faces name vertices that do not exist, before VTK
    (whose reader crashes on the first and reads zeros for the missing part of the second)."""
    data = path.read_bytes()
    fmt, elements, offset = _ply_header(path, data)
    n_vertices = next((count for name, count, _ in elements if name == "vertex"), 0)
    indices: list = []
    if fmt == "ascii":
        lines = [line for line in data[offset:].split(b"\n") if line.strip()]
        needed = sum(count for _, count, _ in elements)
        if len(lines) < needed:
            raise MeshReadError(
                f"{path} is a truncated ASCII PLY file: its header announces {needed} rows, "
                f"the file has {len(lines)}."
            )
        row = 0
        for name, count, properties in elements:
            if name == "face" and len(properties) == 1 and len(properties[0]) == 3:
                try:
                    for line in lines[row : row + count]:
                        words = line.split()
                        length = int(words[0])
                        if len(words) < 1 + length:
                            raise ValueError
                        indices.append(np.array(words[1 : 1 + length], dtype=np.int64))
                except ValueError:
                    raise MeshReadError(f"{path} has a malformed face row.") from None
            row += count
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        for name, count, properties in elements:
            if all(len(prop) == 2 for prop in properties):
                offset += count * sum(np.dtype(prop[1]).itemsize for prop in properties)
                if offset > len(data):
                    raise MeshReadError(f"{path} is a truncated binary PLY file.")
                continue
            offset, lists = _ply_binary_faces(path, data, offset, count, properties, order)
            if name == "face":
                names = [prop[0] for prop in properties if len(prop) == 3]
                which = next((names.index(n) for n in _PLY_INDEX_NAMES if n in names), 0)
                indices.append(lists[which].astype(np.int64))
    if indices:
        flat = np.concatenate(indices)
        if flat.size and (flat.min() < 0 or flat.max() >= n_vertices):
            raise MeshReadError(f"{path} has faces that refer to vertices that do not exist.")


def _check_cells(data, path: Path) -> None:
    """Refuse cells that name points that do not exist (VTK filters would crash on them)."""
    n_points = data.n_points
    arrays = []
    if isinstance(data, pv.PolyData):
        for cells in (data.GetPolys(), data.GetStrips(), data.GetLines(), data.GetVerts()):
            if cells is not None and cells.GetNumberOfCells():
                arrays.append(pv.convert_array(cells.GetConnectivityArray()))
    elif hasattr(data, "cell_connectivity"):
        arrays.append(np.asarray(data.cell_connectivity))
    for connectivity in arrays:
        if connectivity.size and (connectivity.min() < 0 or connectivity.max() >= n_points):
            raise MeshReadError(f"{path} has cells that refer to points that do not exist.")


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
    if suffix in (".off", ".obj"):
        data = read_off(path) if suffix == ".off" else read_obj(path)
        if data.n_points == 0:
            raise MeshReadError(f"{path} holds no vertices (it is empty or not a mesh file).")
        return data
    if suffix == ".stl":
        check_stl(path)
    elif suffix == ".ply":
        check_ply(path)
    try:
        with _vtk_quiet() as messages:
            data = pv.read(path)
            if isinstance(data, pv.MultiBlock):
                data = data.combine()
            if data is None:
                raise ValueError("no data")
            _check_cells(data, path)
            if not isinstance(data, pv.PolyData):
                data = data.extract_surface()
    except MeshReadError:
        raise
    except Exception as exc:  # VTK readers raise many kinds; the user needs one sentence.
        raise MeshReadError(f"{path} could not be read as a mesh ({exc}).") from None
    error = messages.first_error()
    if error:
        raise MeshReadError(f"{path} is corrupt or truncated (VTK: {error}).")
    if data.n_points == 0:
        raise MeshReadError(f"{path} holds no points (it is empty, truncated or not a mesh file).")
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


@nb.njit(cache=True)
def _first_occurrence_groups(keys):
    """Group identical rows of ``keys`` (n, 3) uint64 with a hash table, in one pass.

    Returns ``label`` (n,) int64, the group of every row, groups numbered in order of their
    first row, and ``first`` (g,) int64, the first row of every group (ascending). The same
    groups as ``np.unique(keys, axis=0)`` and the same first rows as its ``return_index``, in
    O(n) instead of a lexicographic sort of n rows (the sort was most of the intake at 1M
    points). The hash (a fixed multiply–xorshift of the three words) and the probing are
    deterministic.
    """
    n = len(keys)
    size = 1
    while size < 2 * n:
        size *= 2
    mask = np.uint64(size - 1)
    table = np.full(size, -1, np.int64)
    label = np.empty(n, np.int64)
    first = np.empty(n, np.int64)
    count = 0
    for i in range(n):
        h = np.uint64(0x9E3779B97F4A7C15)
        for k in range(3):
            h = (h ^ keys[i, k]) * np.uint64(0xBF58476D1CE4E5B9)
            h ^= h >> np.uint64(31)
        slot = h & mask
        while True:
            j = table[slot]
            if j < 0:
                table[slot] = i
                label[i] = count
                first[count] = i
                count += 1
                break
            if keys[j, 0] == keys[i, 0] and keys[j, 1] == keys[i, 1] and keys[j, 2] == keys[i, 2]:
                label[i] = label[j]
                break
            slot = (slot + np.uint64(1)) & mask
    return label, first[:count]


@nb.njit(cache=True)
def _degenerate_faces(positions, tri):
    """(f,) bool: a face of ``tri`` (f, 3) repeats a vertex or has zero area (every component
    of (b − a) × (c − a) squares to 0, which is exactly ``np.linalg.norm(np.cross(...)) == 0``:
    a sum of non-negative squares is 0 only when each is; the same operations as ``np.cross``)."""
    out = np.empty(len(tri), np.bool_)
    for f in range(len(tri)):
        i, j, k = tri[f, 0], tri[f, 1], tri[f, 2]
        if i == j or j == k or i == k:
            out[f] = True
            continue
        c0, c1, c2 = _area(positions, i, j, k)
        out[f] = c0 * c0 == 0.0 and c1 * c1 == 0.0 and c2 * c2 == 0.0
    return out


def prepare_mesh(mesh: pv.PolyData, source: str = "the mesh") -> TriMesh:
    """Check, weld and clean a PolyData into a ``TriMesh`` (see the module docstring).

    Raises
    ------
    MeshValidationError
        No points, no triangles, non-finite or overflowing coordinates, only degenerate faces.
    """
    points = np.asarray(mesh.points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise MeshValidationError(f"{source} has no points.")
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise MeshValidationError(f"{source} has {bad} points with NaN or infinite coordinates.")
    with np.errstate(over="ignore", invalid="ignore"):
        overflows = not np.isfinite(np.linalg.norm(np.ptp(points, axis=0)))
    if overflows:
        raise MeshValidationError(
            f"{source} has coordinates too large to compute with (its bounding box overflows)."
        )
    triangles = polydata_triangles(mesh)
    if len(triangles) == 0:
        raise MeshValidationError(f"{source} has no faces (a point cloud cannot be deformed).")

    # Weld identical positions (equal as numbers: + 0.0 turns -0.0 into 0.0, so equal
    # coordinates have equal bits), welded groups numbered by their first point.
    weld, first_user = _first_occurrence_groups((points + 0.0).view(np.uint64))
    unique_positions = points[first_user]
    welded_points = len(points) - len(unique_positions)
    tri = weld[triangles]

    degenerate = _degenerate_faces(unique_positions, tri)
    tri = tri[~degenerate]
    # Duplicate faces: the same vertex set, whatever the orientation; keep the first.
    _, keep = _first_occurrence_groups(np.sort(tri, axis=1).view(np.uint64))
    duplicate_faces = len(tri) - len(keep)
    tri = tri[keep]
    if len(tri) == 0:
        raise MeshValidationError(f"{source} has only degenerate faces.")

    used = np.zeros(len(unique_positions), dtype=bool)
    used[tri.ravel()] = True
    # Number the used welded positions in order of their first user point, so the clean
    # mesh follows the user's layout (a welded vertex takes the id of its first occurrence).
    # (groups are numbered in that order already: first_user ascends)
    order = np.flatnonzero(used)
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
