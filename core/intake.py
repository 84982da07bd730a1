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

import errno
import hashlib
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np
import pyvista as pv
from edgedeform.core.errors import (
    EdgeDeformError,
    MeshReadError,
    MeshTypeError,
    MeshValidationError,
    one_line,
)
from edgedeform.core.meshops import area_vector, fan_triangles
from edgedeform.core.signals import signals_deferred

MESH_EXTENSIONS = (".stl", ".ply", ".obj", ".vtk", ".vtp", ".off")
TINY_DIAGONAL = 1e-100  # smaller meshes: squared lengths underflow in the solver's energies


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


# Flags of every input open: never block (a FIFO opens at once and is then refused by fstat),
# never follow a link at the last step (a link the user named is resolved once, explicitly).
_OPEN_FLAGS = (
    os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    | getattr(os, "O_BINARY", 0)
)  # fmt: skip


def open_input_file(
    path: str | os.PathLike,
    kind: str = "mesh",
    error: type[EdgeDeformError] = MeshReadError,
    max_bytes: int | None = None,
):
    """Open an input file for reading, checked on the open descriptor: (binary stream, fstat).

    The file is opened with ``O_NONBLOCK | O_NOFOLLOW`` and then checked with ``fstat`` on that
    descriptor, so there is no stat-then-open race: a path swapped for a FIFO or a device
    between a check and the open is refused at once, never read (a FIFO blocks, a device reads
    without end). A symbolic link the user named is resolved once and its target opened the
    same way. Devices, FIFOs, sockets, folders, files over ``max_bytes``, a NUL character, a
    link loop or a missing file are one ``error`` sentence naming the path (``kind`` says what
    to give instead), never an OSError or ValueError.
    """
    raw = os.fspath(path)
    name = one_line(raw)
    if ("\0" if isinstance(raw, str) else b"\0") in raw:
        raise error(f"the path {name!r} contains a NUL character.")
    try:
        try:
            fd = os.open(raw, _OPEN_FLAGS)
        except OSError as exc:
            if exc.errno != errno.ELOOP or not os.path.islink(raw):
                raise
            fd = os.open(os.path.realpath(raw), _OPEN_FLAGS)  # the link's target, once
    except FileNotFoundError:
        raise error(f"{name} does not exist or is not a file.") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise error(f"{name} is a loop of symbolic links.") from None
        if exc.errno == errno.ENXIO:  # a socket
            raise error(
                f"{name} is not a regular file (a device, FIFO or socket); give a {kind} file."
            ) from None
        raise error(f"{name} cannot be opened ({exc.strerror}).") from None
    except ValueError:
        raise error(f"the path {name!r} cannot be used ({raw!r}).") from None
    stream = None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise error(f"{name} does not exist or is not a file (it is a folder).")
        if not stat.S_ISREG(info.st_mode):
            raise error(
                f"{name} is not a regular file (a device, FIFO or socket); give a {kind} file."
            )
        if max_bytes is not None and info.st_size > max_bytes:
            raise error(
                f"{name} is {info.st_size:,} bytes, more than a {kind} file may be "
                f"({max_bytes:,})."
            )
        # A signal landing as os.fdopen returns would drop the new stream, which closes the
        # descriptor, and the clean-up would close it again: EBADF in place of the signal.
        with signals_deferred():
            stream = os.fdopen(fd, "rb")
    except BaseException:
        if stream is None:
            os.close(fd)
        else:  # the stream owns the descriptor
            stream.close()
        raise
    return stream, info


def check_input_file(
    path: str | os.PathLike, kind: str = "mesh", error: type[EdgeDeformError] = MeshReadError
) -> os.stat_result:
    """The ``fstat`` of an input path, refusing what is not a readable regular file.

    Devices (``/dev/zero``), FIFOs, sockets and folders are refused before a byte is read
    (``open_input_file``: the check is made on the open descriptor).
    """
    stream, info = open_input_file(path, kind, error)
    stream.close()
    return info


def read_input_bytes(
    path: str | os.PathLike,
    kind: str = "mesh",
    error: type[EdgeDeformError] = MeshReadError,
    max_bytes: int | None = None,
) -> bytes:
    """The bytes of a regular file, read from the descriptor ``open_input_file`` checked, with
    a budget of its size at that moment.

    A file that grows while it is read is refused rather than read without end.
    """
    stream, info = open_input_file(path, kind, error, max_bytes)
    try:
        with stream:
            data = stream.read(info.st_size + 1)
    except OSError as exc:
        raise error(f"{one_line(path)} cannot be read ({exc.strerror}).") from None
    if len(data) > info.st_size:
        raise error(f"{one_line(path)} changed while it was read.")
    return data


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes (sessions store it to recognise their mesh)."""
    stream, _ = open_input_file(path)
    digest = hashlib.sha256()
    with stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _polydata_from_triangles(points: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    if len(faces) == 0:
        return pv.PolyData(points)
    return pv.PolyData.from_regular_faces(points, faces)


def _fan_triangulate(polygons: list[list[int]]) -> np.ndarray:
    lengths = np.array([len(p) for p in polygons], dtype=np.int64)
    flat = np.array([i for p in polygons for i in p], dtype=np.int64)
    return fan_triangles(flat, lengths)


_INDEX_LIMIT = 2**62  # larger indices (up to and past 2**63) cannot name a vertex of any file


def _check_indices(path, indices, n_points: int) -> np.ndarray:
    """Indices as int64 after checking every one names one of ``n_points`` vertices."""
    flat = np.asarray(indices)
    if flat.size == 0:
        return flat.astype(np.int64)
    if flat.dtype.kind not in "iu" or flat.min() < 0 or flat.max() >= n_points:
        raise MeshReadError(f"{one_line(path)} has faces that refer to vertices that do not exist.")
    return flat.astype(np.int64)


def _int_words(words: list[str]) -> list[int]:
    values = [int(w) for w in words]
    if any(abs(v) >= _INDEX_LIMIT for v in values):
        raise OverflowError
    return values


def _lines(data: bytes) -> list[str]:
    return data.decode("utf-8", errors="replace").splitlines()


def read_off(path: str | os.PathLike) -> pv.PolyData:
    """Read an ASCII OFF file (``OFF`` header, counts, points, polygons; comments with #).

    As trimesh and Geomview read it: whitespace before the header word, the counts on the
    header line (even glued to it: ``OFF8 6 12``), colours after a face's indices. More rows
    than the header announces, or fewer, are refused.
    """
    name = one_line(path)
    tokens = [line.split("#", 1)[0].split() for line in _lines(read_input_bytes(path))]
    lines = [t for t in tokens if t]
    if not lines:
        raise MeshReadError(f"{name} is empty.")
    header = lines[0]
    word = re.match(r"^(ST)?(C)?(N)?(4)?(n)?OFF", header[0], re.IGNORECASE)
    if word is None:
        raise MeshReadError(f"{name} is not an OFF file (its first word is not OFF).")
    glued = header[0][word.end():]
    rest = ([glued] if glued else []) + header[1:]
    body = lines[1:]
    if not rest:
        if not body:
            raise MeshReadError(f"{name} has no vertex and face counts.")
        rest, body = body[0], body[1:]
    try:
        n_points, n_faces = _int_words(rest[:2])
    except (ValueError, OverflowError):
        raise MeshReadError(f"{name} has malformed vertex and face counts.") from None
    if n_points < 0 or n_faces < 0:
        raise MeshReadError(f"{name} has a negative vertex or face count ({n_points} {n_faces}).")
    if len(body) < n_points + n_faces:
        raise MeshReadError(
            f"{name} is a truncated or malformed OFF file: its header announces {n_points} "
            f"vertices and {n_faces} faces, the file has {len(body)} rows."
        )
    if len(body) > n_points + n_faces:
        raise MeshReadError(
            f"{name} has {len(body) - n_points - n_faces} rows more than its header announces "
            f"({n_points} vertices, {n_faces} faces): a malformed OFF file."
        )
    try:
        rows = body[:n_points]
        if any(len(row) < 3 for row in rows):
            raise ValueError
        points = np.array([row[:3] for row in rows], dtype=np.float64).reshape(-1, 3)
        lengths, flat = [], []
        for row in body[n_points:]:
            count = _int_words(row[:1])[0]
            if count < 0 or len(row) < 1 + count:
                raise ValueError  # a face row with fewer indices than it announces
            lengths.append(count)
            flat.extend(_int_words(row[1 : 1 + count]))
    except OverflowError:
        raise MeshReadError(f"{name} has faces that refer to vertices that do not exist.") from None
    except (ValueError, IndexError):
        raise MeshReadError(f"{name} is a truncated or malformed OFF file.") from None
    flat = _check_indices(path, np.array(flat, dtype=np.int64), n_points)
    return _polydata_from_triangles(points, fan_triangles(flat, lengths))


def _per_point(refs: np.ndarray, values: list, n_points: int, vertex_refs: np.ndarray):
    """Per-point values from per-corner references, or None unless every point gets exactly
    one value (an OBJ's ``vn``/``vt`` map onto points only where no point has two)."""
    if not values or not len(refs) or len(refs) != len(vertex_refs) or (refs < 0).any():
        return None
    table = np.asarray(values, dtype=np.float64)
    if refs.max() >= len(table):
        return None
    chosen = np.full(n_points, -1, dtype=np.int64)
    chosen[vertex_refs] = refs
    if (chosen < 0).any() or (chosen[vertex_refs] != refs).any():
        return None  # a point without one, or a seam: VTK would split the point
    return table[chosen]


def read_obj(path: str | os.PathLike) -> pv.PolyData:
    """Read an OBJ's positions and faces, keeping its ``v`` lines as the points, in order.

    VTK's reader splits a vertex wherever texture or normal indices differ (texture seams);
    this reader keeps the user's ``v`` layout so output files line up with the input. Lines
    ending in a backslash continue on the next line. Normals (``vn``) and texture coordinates
    (``vt``) become the point data ``Normals`` and ``TCoords`` when each point has one.
    """
    positions: list[list[float]] = []
    normals: list[list[float]] = []
    textures: list[list[float]] = []
    lengths: list[int] = []
    flat: list[int] = []
    normal_refs: list[int] = []
    texture_refs: list[int] = []
    number = 0
    text = read_input_bytes(path).decode("utf-8", errors="replace")
    text = re.sub(r"\\[ \t]*\r?\n", " ", text)  # a trailing backslash continues the line
    name = one_line(path)
    try:
        for number, line in enumerate(text.splitlines(), start=1):  # noqa: B007 (the error)
            words = line.split("#", 1)[0].split()
            if not words:
                continue
            if words[0] == "v":
                if len(words) < 4:
                    raise ValueError
                positions.append([float(v) for v in words[1:4]])
            elif words[0] == "vn" and len(words) >= 4:
                normals.append([float(v) for v in words[1:4]])
            elif words[0] == "vt" and len(words) >= 3:
                textures.append([float(v) for v in words[1:3]])
            elif words[0] == "f":
                count = len(positions)
                for item in words[1:]:
                    parts = item.split("/")
                    ref = _int_words(parts[:1])[0]
                    if ref == 0:  # 1-based: 0 names no vertex (it is not "the next one")
                        raise OverflowError
                    # OBJ indices are 1-based; negative ones count back from the last vertex.
                    flat.append(ref - 1 if ref > 0 else count + ref)
                    for k, table, refs in ((1, textures, texture_refs), (2, normals, normal_refs)):
                        if len(parts) > k and parts[k]:
                            r = _int_words(parts[k : k + 1])[0]
                            if r == 0:
                                raise OverflowError
                            refs.append(r - 1 if r > 0 else len(table) + r)
                lengths.append(len(words) - 1)
    except OverflowError:
        raise MeshReadError(f"{name} has faces that refer to vertices that do not exist "
                            f"(line {number}).") from None  # fmt: skip
    except ValueError:
        raise MeshReadError(f"{name} is a malformed OBJ file (line {number}), or a truncated "
                            "one.") from None  # fmt: skip
    last = text.rstrip(" \t").rsplit("\n", 1)[-1].split("#", 1)[0].split()
    if text and not text.endswith(("\n", "\r")) and last and last[0] == "f" and len(last) < 4:
        # OBJ has no counts: a last face of one or two corners with no line end is a file cut
        # short (an interrupted download). Elsewhere such faces are skipped, as trimesh does.
        raise MeshReadError(f"{name} ends in the middle of a line (line {number}): a truncated "
                            "OBJ file?")  # fmt: skip
    points = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    indices = _check_indices(path, np.array(flat, dtype=np.int64), len(points))
    mesh = _polydata_from_triangles(points, fan_triangles(indices, lengths))
    for key, values, refs in (("Normals", normals, normal_refs), ("TCoords", textures,
                                                                  texture_refs)):  # fmt: skip
        per_point = _per_point(np.array(refs, dtype=np.int64), values, len(points), indices)
        if per_point is not None and len(points):
            mesh.point_data[key] = per_point
    if "TCoords" in mesh.point_data:
        mesh.point_data.active_texture_coordinates_name = "TCoords"
    return mesh


# -- STL, read here (VTK's reader reads part of a truncated file, and re-reads an ASCII file with
#    one bad line as binary: hundreds of thousands of garbage points).

_STL_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf(?:inity)?)"


def _weld_soup(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge identical corners of a triangle soup, points in order of first appearance (as
    VTK's STL reader does). corners: (3t, 3) -> (points (n, 3), faces (t, 3))."""
    unique, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)].reshape(-1, 3)


def read_stl(path: str | os.PathLike) -> pv.PolyData:
    """Read a binary or ASCII STL (several ``solid`` blocks allowed) with numpy.

    Binary: 80-byte header, uint32 count, 50 bytes a triangle; a file shorter than its count
    needs is refused. ASCII: every line must be one of the STL keywords, ``endloop`` and
    ``endsolid`` included; the first line that is not names its number.
    """
    data = read_input_bytes(path)
    name = one_line(path)
    size = len(data)
    count = int.from_bytes(data[80:84], "little") if size >= 84 else -1
    looks_ascii = data.lstrip()[:5].lower() == b"solid" and b"\0" not in data[:1024]
    if count >= 0 and size == 84 + 50 * count or (count > 0 and size > 84 + 50 * count
                                                  and not looks_ascii):  # fmt: skip
        if count == 0:
            raise MeshReadError(f"{name} is a binary STL with no triangles.")
        rows = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                             ("a", "<u2")]), count, 84)  # fmt: skip
        points, faces = _weld_soup(rows["v"].reshape(-1, 3))
        return _polydata_from_triangles(points, faces)
    if not looks_ascii:
        if count > 0:
            raise MeshReadError(
                f"{name} is truncated or not an STL file: its header announces {count} "
                f"triangles ({84 + 50 * count} bytes) but the file has {size} bytes."
            )
        raise MeshReadError(f"{name} is not an STL file.")
    return _read_ascii_stl(name, data)


def _read_ascii_stl(name: str, data: bytes) -> pv.PolyData:
    lines = data.decode("ascii", errors="replace").splitlines()
    state = "solid"  # what may come next
    corners: list[list[str]] = []
    loop: list[list[str]] = []
    lengths: list[int] = []
    number = 0
    number_re = re.compile(rf"^(?:{_STL_FLOAT})$", re.IGNORECASE)

    last = max((i for i, line in enumerate(lines, start=1) if line.strip()), default=0)

    def bad(expected: str) -> MeshReadError:
        if number == last:
            return MeshReadError(f"{name} is a truncated ASCII STL file (it ends inside a facet, "
                                 f"line {number}, with no endsolid line).")
        return MeshReadError(
            f"{name} is a malformed ASCII STL file (line {number}: expected {expected})."
        )

    for number, line in enumerate(lines, start=1):  # noqa: B007 (the error)
        words = line.split()
        if not words:
            continue
        key = words[0].lower()
        if state == "solid":
            if key != "solid":
                raise bad("solid")
            state = "facet"
        elif state == "facet":
            if key == "endsolid":
                state = "solid"
            elif key == "facet" and len(words) >= 2 and words[1].lower() == "normal":
                state = "outer"
            else:
                raise bad("facet normal or endsolid")
        elif state == "outer":
            if key != "outer" or len(words) < 2 or words[1].lower() != "loop":
                raise bad("outer loop")
            state, loop = "vertex", []
        elif state == "vertex":
            if key == "vertex" and len(words) == 4 and all(number_re.match(w) for w in words[1:]):
                loop.append(words[1:])
            elif key == "endloop" and len(loop) >= 3:
                corners.extend(loop)
                lengths.append(len(loop))
                state = "endfacet"
            else:
                raise bad("a vertex line with three numbers, or endloop after three vertices")
        elif state == "endfacet":
            if key != "endfacet":
                raise bad("endfacet")
            state = "facet"
    if state != "solid":
        raise MeshReadError(f"{name} is a truncated ASCII STL file (it has no endsolid line).")
    if not corners:
        raise MeshReadError(f"{name} is an ASCII STL with no triangles.")
    flat_points = np.array(corners, dtype=np.float64)
    triangles = fan_triangles(np.arange(len(flat_points)), lengths)
    points, faces = _weld_soup(flat_points[triangles].reshape(-1, 3))
    return _polydata_from_triangles(points, faces)


# -- PLY, read here (VTK's PLY reader crashes the process on a truncated binary file, on face
#    indices out of range and on a negative list length).

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_INDEX_NAMES = ("vertex_indices", "vertex_index")


def _ply_header(path, data: bytes) -> tuple[str, list, int]:
    """(format, elements, body offset) of a PLY file; elements are (name, count, properties)
    with properties ("name", dtype) or ("name", count dtype, item dtype) for lists."""
    name = one_line(path)
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshReadError(f"{name} is not a PLY file (no ply ... end_header header).")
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
                count_type = _PLY_TYPES[words[2]]
                if count_type[0] == "f":
                    raise ValueError  # a list length must be an integer
                elements[-1][2].append((words[4], count_type, _PLY_TYPES[words[3]]))
            elif words[0] == "property":
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
    except (IndexError, KeyError, ValueError):
        raise MeshReadError(f"{name} has a malformed PLY header.") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshReadError(f"{name} has an unknown PLY format {one_line(fmt)!r}.")
    if any(count < 0 for _, count, _ in elements):
        raise MeshReadError(f"{name} has a malformed PLY header (a negative element count).")
    return fmt, elements, body


def _ply_binary_element(path, data, offset, count, properties, order) -> tuple[int, dict, dict]:
    """Walk one binary element; returns (end offset, {scalar name: (count,) array},
    {list name: (concatenated items, (count,) lengths)}). Every length and offset is checked
    against the file's size before it is used."""
    truncated = MeshReadError(f"{one_line(path)} is a truncated binary PLY file.")
    size = len(data)
    if count == 0:
        return offset, {p[0]: np.empty(0, p[1]) for p in properties if len(p) == 2}, {
            p[0]: (np.empty(0, p[2]), np.empty(0, np.int64)) for p in properties if len(p) == 3}
    if all(len(prop) == 2 for prop in properties):
        row = np.dtype([(f"f{i}", np.dtype(p[1]).newbyteorder(order))
                        for i, p in enumerate(properties)])  # fmt: skip
        if row.itemsize == 0:  # an element without properties holds no bytes
            return offset, {}, {}
        if row.itemsize * count > size - offset:
            raise truncated
        table = np.frombuffer(data, row, count, offset)
        return offset + row.itemsize * count, {
            p[0]: table[f"f{i}"] for i, p in enumerate(properties)}, {}  # fmt: skip
    # Fast path: every list as long as the first row's (all triangles, say): one strided view.
    lengths = []
    probe = offset
    for prop in properties:
        if len(prop) == 2:
            probe += np.dtype(prop[1]).itemsize
            continue
        length_type = np.dtype(prop[1]).newbyteorder(order)
        if probe + length_type.itemsize > size:
            raise truncated
        length = int(np.frombuffer(data, length_type, 1, probe)[0])
        if length < 0 or probe + length_type.itemsize + length * np.dtype(prop[2]).itemsize > size:
            raise MeshReadError(f"{one_line(path)} has a face list of length {length} that the "
                                "file cannot hold (a truncated or corrupt binary PLY file).")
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
    if row.itemsize * count <= size - offset:
        table = np.frombuffer(data, row, count, offset)
        if all(np.all(table[f"n{i}"] == table.dtype[f"l{i}"].shape[0])
               for i, p in enumerate(properties) if len(p) == 3):  # fmt: skip
            scalars = {p[0]: table[f"f{i}"] for i, p in enumerate(properties) if len(p) == 2}
            lists = {p[0]: (table[f"l{i}"].reshape(-1), table[f"n{i}"].astype(np.int64))
                     for i, p in enumerate(properties) if len(p) == 3}  # fmt: skip
            return offset + row.itemsize * count, scalars, lists
    # Mixed polygon sizes: walked in compiled code (each row is at least one byte, so
    # ``count`` rows cannot outnumber the bytes left).
    if count > size - offset:
        raise truncated
    from edgedeform.core.ply_walk import walk_element

    try:
        return walk_element(data, offset, count, properties, order)
    except ValueError:
        raise truncated from None


def _ply_ascii_element(path, rows: list[list[bytes]], properties) -> tuple[dict, dict]:
    """Parse an element's ASCII rows (each a list of words) into scalars and lists."""
    name = one_line(path)
    if all(len(prop) == 2 for prop in properties):
        width = len(properties)
        if any(len(row) < width for row in rows):
            raise MeshReadError(f"{name} has a PLY row with fewer values than its properties.")
        try:  # values beyond a row's properties are ignored, as trimesh and VTK ignore them
            table = np.array([row[:width] for row in rows], dtype=np.float64).reshape(-1, width)
        except ValueError:
            raise MeshReadError(f"{name} has a malformed PLY row.") from None
        return {p[0]: table[:, i] for i, p in enumerate(properties)}, {}
    scalar_values: dict = {p[0]: [] for p in properties if len(p) == 2}
    list_values: dict = {p[0]: ([], []) for p in properties if len(p) == 3}
    item_types = {p[0]: np.float64 if p[2][0] == "f" else np.int64 for p in properties
                  if len(p) == 3}  # fmt: skip
    try:
        for row in rows:
            at = 0
            for prop in properties:
                if len(prop) == 2:
                    scalar_values[prop[0]].append(float(row[at]))
                    at += 1
                    continue
                length = _int_words([row[at]])[0]
                if length < 0 or len(row) < at + 1 + length:
                    raise ValueError
                items, counts = list_values[prop[0]]
                words = row[at + 1 : at + 1 + length]
                items.extend(float(w) if prop[2][0] == "f" else _int_words([w])[0] for w in words)
                counts.append(length)
                at += 1 + length
    except (ValueError, IndexError, OverflowError):
        raise MeshReadError(f"{name} has a malformed face row.") from None
    scalars = {k: np.array(v, dtype=np.float64) for k, v in scalar_values.items()}
    lists = {k: (np.array(items, dtype=item_types[k]), np.array(counts, dtype=np.int64))
             for k, (items, counts) in list_values.items()}  # fmt: skip
    return scalars, lists


def _ply_point_data(vertex: dict, dtypes: dict) -> dict:
    """Point-data arrays of a PLY's vertex properties, named as VTK's PLY reader names them:
    nx ny nz -> Normals, red green blue [alpha] -> RGB / RGBA (uint8), u v or s t -> TCoords,
    others by their own name."""
    out = {}
    used = {"x", "y", "z"}
    if {"nx", "ny", "nz"} <= vertex.keys():
        out["Normals"] = np.column_stack([vertex[k] for k in ("nx", "ny", "nz")]).astype(np.float32)
        used |= {"nx", "ny", "nz"}
    colours = [k for k in ("red", "green", "blue", "alpha") if k in vertex]
    if colours[:3] == ["red", "green", "blue"]:
        name = "RGBA" if len(colours) == 4 else "RGB"
        stacked = np.column_stack([vertex[k] for k in colours])
        out[name] = np.clip(stacked, 0, 255).astype(np.uint8)
        used |= set(colours)
    for pair in (("u", "v"), ("s", "t"), ("texture_u", "texture_v")):
        if set(pair) <= vertex.keys():
            out["TCoords"] = np.column_stack([vertex[k] for k in pair]).astype(np.float32)
            used |= set(pair)
            break
    for key, values in vertex.items():
        if key not in used and key not in out:
            out[key] = np.asarray(values).astype(dtypes.get(key, np.float64))
    return out


def read_ply(path: str | os.PathLike) -> pv.PolyData:
    """Read an ASCII or binary PLY with numpy: its ``vertex`` (x, y, z and other properties as
    point data) and ``face`` (the index list, fan-triangulated) elements; others are skipped.

    Every element count, list length and offset is checked against the file before it is used:
    a truncated file, a negative or oversized list length or an index out of range is one
    ``MeshReadError``; a file whose ``face`` element is empty is read as a point cloud.
    """
    data = read_input_bytes(path)
    name = one_line(path)
    fmt, elements, offset = _ply_header(path, data)
    parsed: dict = {}
    if fmt == "ascii":
        lines = [line.split() for line in data[offset:].split(b"\n")]
        rows = [words for words in lines if words]
        needed = sum(count for _, count, _ in elements)
        if len(rows) < needed:
            raise MeshReadError(
                f"{name} is a truncated ASCII PLY file: its header announces {needed} rows, "
                f"the file has {len(rows)}."
            )
        at = 0
        for element, count, properties in elements:
            if element in ("vertex", "face"):
                try:
                    decoded = [[w.decode("ascii") for w in row] for row in rows[at : at + count]]
                except UnicodeDecodeError:
                    raise MeshReadError(f"{name} has a malformed PLY row.") from None
                parsed[element] = _ply_ascii_element(path, decoded, properties)
            at += count
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        for element, count, properties in elements:
            offset, scalars, lists = _ply_binary_element(path, data, offset, count, properties,
                                                         order)  # fmt: skip
            parsed[element] = (scalars, lists)
    vertex, _ = parsed.get("vertex", ({}, {}))
    if not {"x", "y", "z"} <= vertex.keys():
        if not vertex or not next(iter(vertex.values())).size:
            raise MeshReadError(f"{name} holds no points (its PLY vertex element is empty).")
        raise MeshReadError(f"{name} has PLY vertices without x, y and z properties.")
    kinds = {vertex[k].dtype for k in "xyz"}
    points = np.column_stack([vertex[k] for k in "xyz"]).astype(
        np.float32 if kinds == {np.dtype("float32")} else np.float64
    )
    triangles = np.empty((0, 3), dtype=np.int64)
    _, lists = parsed.get("face", ({}, {}))
    if lists:
        key = next((k for k in _PLY_INDEX_NAMES if k in lists), next(iter(lists)))
        items, lengths = lists[key]
        if items.dtype.kind == "f":
            raise MeshReadError(f"{name} has face indices that are not integers.")
        triangles = fan_triangles(_check_indices(path, items, len(points)), lengths)
    mesh = _polydata_from_triangles(points, triangles)
    dtypes = {}
    for element, _, properties in elements:
        if element == "vertex":
            dtypes = {p[0]: np.dtype(p[1]) for p in properties if len(p) == 2}
    for key, values in _ply_point_data(vertex, dtypes).items() if len(points) else ():
        mesh.point_data[key] = values
    if "TCoords" in mesh.point_data:
        mesh.point_data.active_texture_coordinates_name = "TCoords"
    return mesh


def read_mesh(path: str | os.PathLike) -> pv.PolyData:
    """Read STL, PLY, OBJ, VTK, VTP or OFF into a PolyData (points keep the file's order).

    STL, PLY, OBJ and OFF are parsed here with numpy, every count checked against the file's
    size; VTK and VTP go to VTK's readers in a child process (``core.native_read``) with a
    memory limit proportional to the file's size and a time limit, after their header counts
    are checked, so a crash or runaway allocation there is one sentence, not the end of the
    process.

    Raises
    ------
    MeshReadError
        Missing, special (device, FIFO), empty, unknown-format or unreadable file.

    Examples
    --------
    >>> import pathlib, tempfile, pyvista as pv
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ball.ply"
    >>> pv.Icosphere(nsub=2).save(path)
    >>> mesh = read_mesh(path)
    >>> mesh.n_points, mesh.n_cells
    (162, 320)
    >>> read_mesh(path.with_suffix(".stl"))
    Traceback (most recent call last):
    ...
    edgedeform.core.errors.MeshReadError: /.../ball.stl does not exist or is not a file.
    """
    info = check_input_file(path)
    path = Path(path)
    name = one_line(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_EXTENSIONS:
        raise MeshReadError(
            f"{name} has an unsupported extension; use one of {', '.join(MESH_EXTENSIONS)}."
        )
    if info.st_size == 0:
        raise MeshReadError(f"{name} is an empty (zero-byte) file.")
    readers = {".off": read_off, ".obj": read_obj, ".stl": read_stl, ".ply": read_ply}
    if suffix in readers:
        with np.errstate(all="ignore"):  # overflowing casts are refused later, not printed
            data = readers[suffix](path)
        if data.n_points == 0:
            raise MeshReadError(f"{name} holds no vertices (it is empty or not a mesh file).")
        return data
    from edgedeform.core.native_read import read_vtk_isolated

    points, lengths, connectivity, point_data = read_vtk_isolated(path, read_input_bytes(path))
    triangles = fan_triangles(_check_indices(path, connectivity, len(points)), lengths)
    data = _polydata_from_triangles(points, triangles)
    for array_name, values in point_data.items():
        if len(values) == len(points) and len(points):
            data.point_data[array_name] = values
    if data.n_points == 0:
        raise MeshReadError(f"{name} holds no points (it is empty, truncated or not a mesh file).")
    return data


MeshLike = "pv.PolyData | pv.UnstructuredGrid | tuple[np.ndarray, np.ndarray] | str | os.PathLike"


def as_polydata(mesh: MeshLike) -> pv.PolyData:
    """The surface a mesh-like object stands for, as a ``pyvista.PolyData``; never a copy made
    by modifying the input.

    Parameters
    ----------
    mesh : pyvista.PolyData, pyvista.UnstructuredGrid, (vertices, faces) or path
        A PolyData is returned as it is. A pair ``(vertices (n, 3), faces (f, 3))`` of arrays
        becomes a new PolyData. A path is read with ``read_mesh``. Any other pyvista dataset (an
        UnstructuredGrid of tetrahedra or hexahedra, say) gives its boundary surface, on *all* of
        its points, so vertex ids stay the grid's own (interior points are used by no face and
        follow the nearest nodes).

    Raises
    ------
    MeshTypeError
        Any other type, arrays of the wrong shape or kind, or a dataset with no surface.

    Examples
    --------
    >>> import numpy as np
    >>> tetra = as_polydata((np.eye(4, 3), [[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]]))
    >>> tetra.n_points, tetra.n_cells
    (4, 4)
    >>> as_polydata(42)
    Traceback (most recent call last):
    ...
    edgedeform.core.errors.MeshTypeError: a mesh must be a pyvista.PolyData, a (vertices, \
faces) pair of arrays or a path to a mesh file, not int.
    """
    if isinstance(mesh, pv.PolyData):
        return mesh
    if isinstance(mesh, (str, os.PathLike)):
        return read_mesh(mesh)
    if isinstance(mesh, pv.PointSet):
        raise MeshTypeError("a PointSet has no faces (a point cloud cannot be deformed).")
    if isinstance(mesh, pv.DataSet):
        return _surface_of(mesh)
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        return _polydata_from_arrays(*mesh)
    raise MeshTypeError(
        "a mesh must be a pyvista.PolyData, a (vertices, faces) pair of arrays or a path to a "
        f"mesh file, not {type(mesh).__name__}."
    )


def _polydata_from_arrays(vertices, faces) -> pv.PolyData:
    try:
        points = np.asarray(vertices)
        triangles = np.asarray(faces)
    except (TypeError, ValueError):
        raise MeshTypeError("the vertices and faces must be arrays of numbers.") from None
    if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind not in "iuf":
        raise MeshTypeError(
            f"the vertices must be an (n, 3) array of numbers, not {points.dtype} of shape "
            f"{points.shape}."
        )
    if triangles.size == 0:
        triangles = triangles.reshape(0, 3).astype(np.int64)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or triangles.dtype.kind not in "iu":
        raise MeshTypeError(
            f"the faces must be an (f, 3) array of vertex indices, not {triangles.dtype} of "
            f"shape {triangles.shape}."
        )
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(points)):
        raise MeshTypeError(
            f"the faces refer to vertices that do not exist (the mesh has {len(points)})."
        )
    # A copy (the user's array is never aliased), keeping float32 as float32: the result has the
    # dtype a PolyData of the same points would give.
    points = np.array(points, dtype=points.dtype if points.dtype.kind == "f" else np.float64)
    return _polydata_from_triangles(points, triangles.astype(np.int64))


def _surface_of(dataset: pv.DataSet) -> pv.PolyData:
    surface = dataset.extract_surface(pass_pointid=True, algorithm="dataset_surface")
    triangles = polydata_triangles(surface)
    if len(triangles) == 0:
        raise MeshTypeError(
            f"the {type(dataset).__name__} has no surface to deform (no faces or volume cells)."
        )
    original = np.asarray(surface.point_data["vtkOriginalPointIds"], dtype=np.int64)
    out = _polydata_from_triangles(np.array(dataset.points, dtype=np.float64), original[triangles])
    for name in dataset.point_data.keys():
        out.point_data[name] = np.asarray(dataset.point_data[name]).copy()
    return out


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
        c0, c1, c2 = area_vector(positions, i, j, k)
        out[f] = c0 * c0 == 0.0 and c1 * c1 == 0.0 and c2 * c2 == 0.0
    return out


def prepare_mesh(mesh: pv.PolyData, source: str = "the mesh") -> TriMesh:
    """Check, weld and clean a PolyData into a ``TriMesh`` (see the module docstring).

    Raises
    ------
    MeshValidationError
        No points, no triangles, non-finite or overflowing coordinates, only degenerate faces.
    """
    with np.errstate(all="ignore"):  # non-finite values are counted below, not printed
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
    extent = np.ptp(points, axis=0)
    largest = float(extent.max())
    diagonal = largest * float(np.linalg.norm(extent / largest)) if largest > 0 else 0.0
    if 0.0 < diagonal < TINY_DIAGONAL:
        raise MeshValidationError(
            f"{source} is too small to compute with (its bounding box diagonal is "
            f"{diagonal:.3g}); scale it up (to millimetres or metres, say)."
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

    # Areas in coordinates scaled to a unit box, so a millimetre mesh in kilometres (or a
    # 1e-100-scale one) does not underflow to "degenerate".
    scaled = (unique_positions - unique_positions.min(axis=0)) / (diagonal or 1.0)
    degenerate = _degenerate_faces(scaled, tri)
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
