"""A mesh file's bytes, made in memory, so that writing them can be checked byte for byte.

VTK's file writers ignore a full disk or a file-size limit (a truncated PLY or OBJ, reported as
written) or crash on it (VTP: "double free or corruption"). Here every format is produced in
memory — VTK's writers into a string (VTP) or into an anonymous in-memory file (legacy VTK, STL,
OBJ; ``memfd_create``, a private temporary file where that does not exist) with their errors
caught by status (the writer's return value, its error code and its ``ErrorEvent``), PLY and
OFF with numpy — and :mod:`edgedeform.core.output` writes the bytes with checked ``write`` calls
and ``fsync``.

Point data is kept or the write is refused with the reason (:func:`check_point_data_fits`):
PLY carries every one-component array and ``Normals``, ``TCoords``, ``RGB``/``RGBA``; OBJ
carries ``Normals`` and ``TCoords``; STL and OFF carry none. ``Normals`` never blocks a format
(every reader recomputes them from the surface). Array names that XML must escape
(``" < > & '``) are escaped in VTP.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pyvista as pv
from edgedeform.core.errors import OutputError

# Point-data arrays each format holds (None: all). "Normals" is always allowed to be dropped.
_HOLDS = {".vtp": None, ".vtk": None, ".ply": None, ".obj": ("Normals", "TCoords"),
          ".stl": (), ".off": ()}  # fmt: skip
_PLY_TYPES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
              "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip
_PLY_RESERVED = {"x", "y", "z", "nx", "ny", "nz", "u", "v", "red", "green", "blue", "alpha"}
_XML_SPECIAL = re.compile(r"[\"<>&'\x00-\x1f]")


def _ply_name_problem(name: str) -> str | None:
    if not name or not name.isascii() or any(c.isspace() for c in name):
        return "PLY property names are single ASCII words"
    if name in _PLY_RESERVED:
        return f"{name!r} is a reserved PLY property"
    return None


def _ply_scalar(values: np.ndarray) -> np.ndarray | None:
    """A one-component array as a dtype PLY has (int64 kept exact, bool as uchar), or None."""
    values = np.asarray(values)
    if values.dtype == np.bool_:
        return values.astype(np.uint8)
    if values.dtype.str[1:] in _PLY_TYPES:
        return values
    if values.dtype.kind in "iu":
        if values.size == 0 or (values.min() >= -(2**31) and values.max() < 2**31):
            return values.astype(np.int32)
        if np.abs(values.astype(np.float64)).max() < 2**53:
            return values.astype(np.float64)
    return None


def _dropped(mesh: pv.PolyData, suffix: str) -> list[tuple[str, str]]:
    """(name, reason) for every point-data array a ``suffix`` file would lose."""
    holds = _HOLDS.get(suffix)
    lost = []
    for name in mesh.point_data.keys():
        values = np.asarray(mesh.point_data[name])
        if name == "Normals":
            continue
        if holds is not None:
            if name not in holds:
                lost.append((name, f"{suffix.upper()[1:]} files hold no such point data"))
            continue
        if suffix != ".ply":
            continue
        if name == "TCoords" and values.shape[1:] == (2,):
            continue
        if name in ("RGB", "RGBA") and values.dtype == np.uint8 and values.shape[1:] in ((3,),
                                                                                       (4,)):
            continue
        if values.ndim != 1:
            lost.append((name, "PLY holds one number per property, this array has "
                               f"{values.shape[1] if values.ndim == 2 else 'several'}"))
            continue
        problem = _ply_name_problem(name) or (None if _ply_scalar(values) is not None else
                                              f"PLY has no {values.dtype} type")  # fmt: skip
        if problem:
            lost.append((name, problem))
    return lost


def check_point_data_fits(mesh: pv.PolyData, path: str | os.PathLike) -> None:
    """Refuse an output format that would silently drop some of ``mesh``'s point data.

    Raises
    ------
    OutputError
        Naming the first arrays lost, why, and the formats that keep them.
    """
    lost = _dropped(mesh, Path(path).suffix.lower())
    if lost:
        names = ", ".join(repr(name) for name, _ in lost[:4]) + (" …" if len(lost) > 4 else "")
        raise OutputError(
            f"refusing to write {Path(path).name}: it would drop the point data {names} "
            f"({lost[0][1]}); write .vtp or .vtk, which keep every array."
        )


def ply_bytes(mesh: pv.PolyData) -> bytes:
    """Binary little-endian PLY: x y z (float32, as VTK's writer), nx ny nz (float32) from
    ``Normals``, u v from ``TCoords``, red green blue [alpha] (uchar) from ``RGB``/``RGBA``,
    every other one-component point-data array as a property of its own type, and the
    polygons as ``list uchar int vertex_indices``."""
    check_point_data_fits(mesh, "mesh.ply")
    n = mesh.n_points
    columns: list[tuple[str, np.ndarray]] = []
    points = np.asarray(mesh.points, dtype=np.float32).reshape(-1, 3)
    columns += [(axis, points[:, i]) for i, axis in enumerate("xyz")]
    data = mesh.point_data
    normals = np.asarray(data["Normals"]) if "Normals" in data else None
    if normals is not None and normals.shape == (n, 3):
        columns += [(k, normals[:, i].astype(np.float32)) for i, k in enumerate(("nx", "ny", "nz"))]
    if "TCoords" in data and np.asarray(data["TCoords"]).shape == (n, 2):
        tcoords = np.asarray(data["TCoords"], dtype=np.float32)
        columns += [("u", tcoords[:, 0]), ("v", tcoords[:, 1])]
    for key in ("RGB", "RGBA"):
        if key in data and np.asarray(data[key]).dtype == np.uint8:
            colours = np.asarray(data[key]).reshape(n, -1)
            names = ("red", "green", "blue", "alpha")[: colours.shape[1]]
            columns += [(k, colours[:, i]) for i, k in enumerate(names)]
            break
    for key in data.keys():
        values = np.asarray(data[key])
        if key not in ("Normals", "TCoords", "RGB", "RGBA") and values.ndim == 1:
            columns.append((key, _ply_scalar(values)))
    row = np.dtype([(name, values.dtype.newbyteorder("<")) for name, values in columns])
    vertices = np.empty(n, dtype=row)
    for name, values in columns:
        vertices[name] = values
    polys = mesh.GetPolys()
    from vtkmodules.util.numpy_support import vtk_to_numpy

    if polys is not None and polys.GetNumberOfCells():
        offsets = vtk_to_numpy(polys.GetOffsetsArray()).astype(np.int64)
        connectivity = vtk_to_numpy(polys.GetConnectivityArray()).astype("<i4")
    else:
        offsets, connectivity = np.zeros(1, np.int64), np.empty(0, "<i4")
    lengths = np.diff(offsets)
    if len(lengths) and lengths.max() > 255:
        raise OutputError("a polygon has more than 255 corners, more than a PLY face holds.")
    faces = np.zeros(len(lengths) + 4 * len(connectivity), dtype=np.uint8)
    starts = np.arange(len(lengths)) + 4 * offsets[:-1]  # each face: 1 count byte + 4 per index
    faces[starts] = lengths
    if len(connectivity):
        owner = np.repeat(np.arange(len(lengths)), lengths)
        corner = np.arange(len(connectivity)) - offsets[:-1][owner]
        at = (starts[owner] + 1 + 4 * corner)[:, None] + np.arange(4)
        faces[at.reshape(-1)] = connectivity.view(np.uint8)
    header = ["ply", "format binary_little_endian 1.0", "comment VTK generated PLY File",
              "obj_info vtkPolyData points and polygons: vtk4.0", f"element vertex {n}"]
    header += [f"property {_PLY_TYPES[values.dtype.str[1:]]} {name}" for name, values in columns]
    header += [f"element face {len(lengths)}", "property list uchar int vertex_indices",
               "end_header", ""]  # fmt: skip
    return "\n".join(header).encode("ascii") + vertices.tobytes() + faces.tobytes()


def off_bytes(mesh: pv.PolyData) -> bytes:
    """ASCII OFF: counts, points (%.17g), triangles."""
    import io

    from edgedeform.core.intake import polydata_triangles  # local: intake imports output

    points = np.asarray(mesh.points, dtype=np.float64)
    faces = polydata_triangles(mesh)
    stream = io.StringIO()
    stream.write(f"OFF\n{len(points)} {len(faces)} 0\n")
    np.savetxt(stream, points, fmt="%.17g")
    np.savetxt(stream, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")
    return stream.getvalue().encode("ascii")


class _Errors:
    """Collects a VTK object's ErrorEvent (its status channel, whatever the text says)."""

    def __init__(self, *objects) -> None:
        self.messages: list[str] = []
        for obj in objects:
            obj.AddObserver("ErrorEvent", self)

    CallDataType = "string0"  # VTK passes the message text as call data

    def __call__(self, obj, event, data=None) -> None:
        self.messages.append(" ".join(str(data or event).split())[:200])


@contextlib.contextmanager
def _quiet_vtk():
    """Keep VTK's own error text off the terminal (the error is reported in one line)."""
    from vtkmodules.vtkCommonCore import vtkObject

    previous = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    try:
        yield
    finally:
        vtkObject.SetGlobalWarningDisplay(previous)


def _run_writer(writer, mesh) -> None:
    errors = _Errors(writer)
    writer.SetInputData(mesh)
    with _quiet_vtk():
        ok = writer.Write()
    if not ok or writer.GetErrorCode() or errors.messages:
        from vtkmodules.vtkCommonMisc import vtkErrorCode

        code = writer.GetErrorCode()
        reason = (errors.messages[0] if errors.messages else
                  vtkErrorCode.GetStringFromErrorCode(code) if code else "it reported failure")
        raise OSError(f"VTK's {writer.GetClassName()} failed: {reason}")


def _through_memory_file(writer, mesh) -> bytes:
    """Run a VTK file writer into an anonymous in-memory file and return its bytes."""
    in_memory = hasattr(os, "memfd_create") and os.path.isdir("/proc/self/fd")
    if in_memory:
        fd = os.memfd_create("edgedeform-write", os.MFD_CLOEXEC)
        name = f"/proc/self/fd/{fd}"
    else:  # no memfd (or no /proc to name it): a private temporary file, removed at the end
        fd, name = tempfile.mkstemp(prefix="edgedeform-write-")
    try:
        writer.SetFileName(name)
        try:
            _run_writer(writer, mesh)
        except OSError:
            _check_limit(os.fstat(fd).st_size)  # the writer stopped at ``ulimit -f``
            raise
        size = os.fstat(fd).st_size
        chunks, at = [], 0
        while at < size:
            chunk = os.pread(fd, min(size - at, 1 << 24), at)
            if not chunk:
                break
            chunks.append(chunk)
            at += len(chunk)
        data = b"".join(chunks)
    finally:
        os.close(fd)
        if not in_memory:
            with contextlib.suppress(OSError):
                os.unlink(name)
    _check_limit(len(data))
    return data


def _check_limit(size: int) -> None:
    """A file the writer filled up to ``ulimit -f`` was cut there (VTK's OBJ writer says
    nothing): the same error as the output file itself would give."""
    if size >= file_size_limit():
        raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))


def file_size_limit() -> float:
    """The soft RLIMIT_FSIZE in bytes (``ulimit -f``), inf when there is none."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (ImportError, ValueError, OSError):
        return float("inf")
    return float("inf") if soft == resource.RLIM_INFINITY else float(soft)


def _check_complete(data: bytes, suffix: str, mesh: pv.PolyData) -> bytes:
    """Refuse bytes a VTK writer cut short without an error: a binary STL's size is fixed by
    its triangle count, an OBJ has one ``v`` line per point and ends with a line end."""
    if suffix == ".stl":
        count = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
        complete = count == mesh.n_cells and len(data) == 84 + 50 * count
    else:
        complete = data.endswith(b"\n") and data.count(b"\nv ") == mesh.n_points
    if not complete:
        raise OSError(errno.EIO, f"VTK's {suffix[1:].upper()} writer wrote an incomplete file")
    return data


def _escaped_names(mesh: pv.PolyData) -> tuple[pv.PolyData, dict[str, str]]:
    """A copy sharing ``mesh``'s arrays under placeholder names, for names XML must escape;
    returns it and {placeholder: escaped name}."""
    from xml.sax.saxutils import quoteattr

    attributes = (mesh.GetPointData(), mesh.GetCellData(), mesh.GetFieldData())
    names = [attributes[k].GetAbstractArray(i).GetName() or "" for k in range(3)
             for i in range(attributes[k].GetNumberOfArrays())]  # fmt: skip
    if not any(_XML_SPECIAL.search(name) for name in names):
        return mesh, {}
    out = pv.PolyData()
    out.CopyStructure(mesh)
    mapping: dict[str, str] = {}
    for source, target in zip(attributes, (out.GetPointData(), out.GetCellData(),
                                           out.GetFieldData()), strict=True):  # fmt: skip
        for index in range(source.GetNumberOfArrays()):
            array = source.GetAbstractArray(index)
            twin = array.NewInstance()
            twin.ShallowCopy(array)  # shares the values, not the name
            name = array.GetName() or ""
            if _XML_SPECIAL.search(name):
                placeholder = f"edgedeform_escaped_name_{len(mapping)}"
                # quoteattr escapes & < > and picks the quote; the file's attributes use "...
                text = quoteattr(name, {'"': "&quot;", "'": "&apos;", "\n": "&#10;",
                                        "\r": "&#13;", "\t": "&#9;"})[1:-1]  # fmt: skip
                mapping[placeholder] = re.sub(r"[\x00-\x1f]",
                                              lambda m: f"&#{ord(m.group())};", text)
                twin.SetName(placeholder)
            target.AddArray(twin)
        for kind in ("Scalars", "Vectors", "Normals", "TCoords") if source is not \
                attributes[2] else ():  # fmt: skip
            active = getattr(source, f"Get{kind}")()
            index = next((i for i in range(source.GetNumberOfArrays())
                          if source.GetAbstractArray(i) is active), None)  # fmt: skip
            if active is not None and index is not None:
                getattr(target, f"Set{kind}")(target.GetArray(index))
    return out, mapping


def vtp_bytes(mesh: pv.PolyData) -> bytes:
    """VTK XML PolyData, inline binary, zlib (as ``pyvista.PolyData.save``), names escaped."""
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    mesh._store_metadata()  # pyvista's bit and complex arrays, as its own save does
    source, mapping = _escaped_names(mesh)
    writer = vtkXMLPolyDataWriter()
    writer.SetDataModeToBinary()
    writer.SetCompressorTypeToZLib()
    writer.WriteToOutputStringOn()
    _run_writer(writer, source)
    text = writer.GetOutputString()
    for placeholder, escaped in mapping.items():
        text = text.replace(f'"{placeholder}"', f'"{escaped}"')
    return text.encode("utf-8")


def mesh_bytes(mesh: pv.PolyData, suffix: str) -> bytes:
    """The bytes of ``mesh`` as a ``suffix`` file (.ply .stl .obj .vtp .vtk .off).

    Raises
    ------
    OutputError
        The format would drop point data (see :func:`check_point_data_fits`).
    OSError
        VTK's writer reported an error.
    """
    suffix = suffix.lower()
    check_point_data_fits(mesh, f"mesh{suffix}")
    if suffix == ".ply":
        return ply_bytes(mesh)
    if suffix == ".off":
        return off_bytes(mesh)
    if suffix == ".vtp":
        return vtp_bytes(mesh)
    if suffix == ".vtk":
        from vtkmodules.vtkIOLegacy import vtkPolyDataWriter

        writer = vtkPolyDataWriter()
        writer.SetFileTypeToBinary()
        mesh._store_metadata()
        return _through_memory_file(writer, mesh)
    if suffix == ".stl":
        from vtkmodules.vtkIOGeometry import vtkSTLWriter

        writer = vtkSTLWriter()
        writer.SetFileTypeToBinary()
        surface = mesh.extract_surface(algorithm="dataset_surface").triangulate()
        return _check_complete(_through_memory_file(writer, surface), suffix, surface)
    if suffix == ".obj":
        from vtkmodules.vtkIOGeometry import vtkOBJWriter

        data = _through_memory_file(vtkOBJWriter(), _obj_ready(mesh))
        return _check_complete(data, suffix, mesh)
    raise OutputError(f"cannot write {suffix} files.")


def _obj_ready(mesh: pv.PolyData) -> pv.PolyData:
    """A shallow copy whose ``Normals`` and ``TCoords`` are the active normals and texture
    coordinates, which VTK's OBJ writer writes as ``vn`` and ``vt`` lines."""
    if "Normals" not in mesh.point_data and "TCoords" not in mesh.point_data:
        return mesh
    out = mesh.copy(deep=False)
    if "Normals" in out.point_data and np.asarray(out.point_data["Normals"]).shape[1:] == (3,):
        out.point_data.active_normals_name = "Normals"
    if "TCoords" in out.point_data and np.asarray(out.point_data["TCoords"]).shape[1:] == (2,):
        out.point_data.active_texture_coordinates_name = "TCoords"
    return out
