"""VTK and VTP files: header counts checked here, then VTK's readers run in a child process.

VTK's readers trust the counts in a file: a VTP header that claims 10^12 points aborts the
process (``std::bad_alloc``), a truncated ASCII legacy file is zero-filled without a word. So,
before any reader sees a file:

* every count of a legacy ASCII file is checked against the values that follow it (a section
  with fewer values than its count needs is refused: "truncated ASCII VTK file");
* the counts of a binary legacy file and of a VTP file are checked against the file's size
  (a VTP's data may be zlib-compressed, at most ``ZLIB_RATIO`` to one);

and then the reader runs in a child process (this file run as a script, importing only VTK and
numpy) under an address-space limit proportional to the file's size and a time limit. Whatever
happens there — a crash, an abort, memory exhausted, a hang — the parent turns it into one
``MeshReadError`` sentence. The child hands back points, polygons (offsets and connectivity,
checked again here) and point-data arrays in an ``.npz`` file (no pickles).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ZLIB_RATIO = 1100  # zlib cannot compress better than about 1032:1
BASE_MEMORY = 1536 << 20  # address space of a Python with VTK's IO modules loaded, with room
MEMORY_PER_BYTE = 64  # plus this many bytes of address space per byte of file
BASE_SECONDS = 30.0
SECONDS_PER_MB = 2.0

_LEGACY_TYPES = {"bit": 1, "unsigned_char": 1, "char": 1, "unsigned_short": 2, "short": 2,
                 "unsigned_int": 4, "int": 4, "unsigned_long": 8, "long": 8, "float": 4,
                 "double": 8, "vtkidtype": 8, "vtktypeint64": 8, "vtktypeuint64": 8,
                 "vtktypeint32": 4, "vtktypeuint32": 4, "string": 1, "utf8_string": 1}  # fmt: skip
_CELL_KEYS = {"POLYGONS", "LINES", "VERTICES", "TRIANGLE_STRIPS", "CELLS"}


def _fail(path, reason: str):
    from edgedeform.core.errors import MeshReadError, one_line

    return MeshReadError(f"{one_line(path)} {reason}")


def _int(word: bytes) -> int:
    value = int(word)
    if value < 0:
        raise ValueError
    return value


def check_legacy_ascii(path, data: bytes) -> None:
    """Walk an ASCII legacy VTK file's sections and refuse one with fewer values than its
    counts need (VTK fills the rest with zeros) or a malformed count."""
    lines = data.split(b"\n")
    words: list[bytes] = []
    for line in lines[4:]:  # version, title, ASCII, DATASET: the header
        words.extend(line.split())
    at = 0
    n_points = 0
    count = 0  # tuples of the current POINT_DATA / CELL_DATA block

    def need(values: int, what: str) -> None:
        nonlocal at
        if values > len(words) - at:
            raise _fail(path, f"is a truncated ASCII VTK file: its {what} needs {values} values, "
                              f"the file has {len(words) - at} left.")  # fmt: skip
        at += values

    try:
        while at < len(words):
            key = words[at].decode("ascii", errors="replace").upper()
            if key == "POINTS":
                n_points = _int(words[at + 1])
                at += 3
                need(3 * n_points, "POINTS section")
            elif key in _CELL_KEYS:
                n_cells, size = _int(words[at + 1]), _int(words[at + 2])
                at += 3
                if at < len(words) and words[at].upper() == b"OFFSETS":
                    at += 2
                    need(n_cells, f"{key} OFFSETS")
                    if at < len(words) and words[at].upper() == b"CONNECTIVITY":
                        at += 2
                        need(size, f"{key} CONNECTIVITY")
                else:
                    need(size, f"{key} section")
            elif key == "CELL_TYPES":
                at += 2
                need(_int(words[at - 1]), "CELL_TYPES")
            elif key in ("POINT_DATA", "CELL_DATA"):
                count = _int(words[at + 1])
                at += 2
            elif key == "SCALARS":
                components = 1
                at += 3
                if at < len(words) and words[at].isdigit():
                    components = _int(words[at])
                    at += 1
                if at < len(words) and words[at].upper() == b"LOOKUP_TABLE":
                    at += 2
                need(components * count, "SCALARS section")
            elif key in ("NORMALS", "VECTORS"):
                at += 3
                need(3 * count, f"{key} section")
            elif key == "TENSORS":
                at += 3
                need(9 * count, "TENSORS section")
            elif key == "TEXTURE_COORDINATES":
                dimension = _int(words[at + 2])
                at += 4
                need(dimension * count, "TEXTURE_COORDINATES section")
            elif key == "COLOR_SCALARS":
                components = _int(words[at + 2])
                at += 3
                need(components * count, "COLOR_SCALARS section")
            elif key == "LOOKUP_TABLE":
                entries = _int(words[at + 2])
                at += 3
                need(4 * entries, "LOOKUP_TABLE section")
            elif key == "FIELD":
                arrays = _int(words[at + 2])
                at += 3
                for _ in range(arrays):
                    if at + 4 > len(words):
                        raise _fail(path, "is a truncated ASCII VTK file (a FIELD array is cut).")
                    components, tuples = _int(words[at + 1]), _int(words[at + 2])
                    at += 4
                    if at < len(words) and words[at].upper() == b"METADATA":
                        break
                    need(components * tuples, "FIELD array")
            elif key == "METADATA":
                at += 1
                while at < len(words) and words[at].upper() in (b"INFORMATION", b"COMPONENT_NAMES",
                                                                b"NAME", b"DATA"):  # fmt: skip
                    at += 1
                    while at < len(words) and not words[at].isupper():
                        at += 1
            else:
                at += 1  # a value VTK will judge, or a keyword it reads without counts
    except (ValueError, IndexError):
        raise _fail(path, "has a malformed count in its VTK sections.") from None


def check_header_counts(path: Path, data: bytes) -> None:
    """Refuse counts that the file's size cannot hold, before a reader allocates for them."""
    size = len(data)
    if path.suffix.lower() == ".vtp":
        compressed = b"compressor=" in data[:4096]
        for key, values in ((b"NumberOfPoints", 3), (b"NumberOfPolys", 1), (b"NumberOfStrips", 1),
                            (b"NumberOfLines", 1), (b"NumberOfVerts", 1),
                            (b"NumberOfTuples", 1), (b"NumberOfComponents", 0)):  # fmt: skip
            for match in re.finditer(rb'\b' + key + rb'\s*=\s*"\s*([^"]*)"', data):
                try:
                    count = int(match.group(1))
                except ValueError:
                    raise _fail(path, f"has a malformed {key.decode()} attribute.") from None
                if count < 0:
                    raise _fail(path, f"has a negative {key.decode()} attribute.")
                limit = size * (ZLIB_RATIO if compressed else 1)
                if key == b"NumberOfComponents":
                    if count > 1 << 16:
                        raise _fail(path, f"claims {count} components per value.")
                elif count * values > limit:
                    raise _fail(path, f"claims {count} in {key.decode()}, more than a file of "
                                      f"{size} bytes can hold (a corrupt VTP file).")  # fmt: skip
        return
    head = data[:256].split(b"\n")
    if len(head) < 4:
        raise _fail(path, "is not a VTK legacy file (its header is incomplete).")
    if head[2].strip().upper() == b"ASCII":
        check_legacy_ascii(path, data)
        return
    for match in re.finditer(rb"\n\s*POINTS\s+(\d+)\s+(\w+)", data):
        count, kind = int(match.group(1)), match.group(2).decode("ascii", "replace").lower()
        if count * 3 * _LEGACY_TYPES.get(kind, 1) > size:
            raise _fail(path, f"claims {count} points, more than a file of {size} bytes holds.")
    for match in re.finditer(rb"\n\s*(?:POLYGONS|TRIANGLE_STRIPS|LINES|VERTICES|CELLS)\s+(\d+)"
                             rb"\s+(\d+)", data):  # fmt: skip
        if int(match.group(1)) + int(match.group(2)) > size:
            raise _fail(path, "claims more cells than the file holds (a corrupt VTK file).")


def _apply_limits(memory: int) -> None:
    """In the child, before VTK is imported: cap its address space, no core dumps. (Set here,
    not with ``preexec_fn``, which may deadlock when the parent has threads, as the GUI has.)"""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def read_vtk_isolated(path: str | os.PathLike, data: bytes):
    """Read a .vtk or .vtp file (its bytes ``data``, read by the caller) with VTK in a child
    process. Raises ``MeshReadError``.

    Returns
    -------
    points : (n, 3) array
    lengths : (p,) int64, the number of indices of each polygon
    connectivity : (Σ lengths,) array, the polygons' point indices (checked by the caller);
        triangle strips follow as their triangles (``strip_triangles``)
    point_data : dict of name to array
    """
    import numpy as np

    path = Path(path)
    check_header_counts(path, data)
    timeout = BASE_SECONDS + SECONDS_PER_MB * len(data) / 1e6
    with tempfile.TemporaryDirectory(prefix="edgedeform-read-") as scratch:
        out = Path(scratch) / "mesh.npz"
        try:
            done = subprocess.run(
                [sys.executable, "-P", __file__, os.fspath(path), os.fspath(out),
                 str(BASE_MEMORY + MEMORY_PER_BYTE * len(data))],
                capture_output=True, timeout=timeout,
                env=dict(os.environ, PYTHONWARNINGS="ignore"), stdin=subprocess.DEVNULL,
            )  # fmt: skip
        except subprocess.TimeoutExpired:
            reason = f"took VTK's reader more than {timeout:.0f} s (a corrupt file?)."
            raise _fail(path, reason) from None
        message = done.stdout.decode("utf-8", "replace").strip()
        if done.returncode < 0:
            name = signal.Signals(-done.returncode).name
            raise _fail(path, f"crashed VTK's reader ({name}): a corrupt or truncated file.")
        if done.returncode == 3:
            raise _fail(path, message)
        if done.returncode != 0 or not out.is_file():
            if b"MemoryError" in done.stderr or b"bad_alloc" in done.stderr:
                raise _fail(path, "needs more memory than a file of its size can justify "
                                  "(a corrupt file).")  # fmt: skip
            raise _fail(path, f"could not be read by VTK's reader (exit status "
                              f"{done.returncode}).")  # fmt: skip
        held = out.stat().st_size
        if held > MEMORY_PER_BYTE * len(data) + (1 << 20):
            # A compressed VTP of constant values (or a header that claims far more than its
            # data): this process would hold many times the file; refused before it is loaded.
            raise _fail(path, f"unpacks to {held} bytes of arrays, more than {MEMORY_PER_BYTE} "
                              "times its size (a compression bomb or a corrupt file).")  # fmt: skip
        with np.load(out, allow_pickle=False) as arrays:
            points = np.asarray(arrays["points"]).reshape(-1, 3)
            offsets = np.asarray(arrays["offsets"], dtype=np.int64)
            connectivity = np.asarray(arrays["connectivity"])
            strip_offsets = np.asarray(arrays["strip_offsets"], dtype=np.int64)
            strip_connectivity = np.asarray(arrays["strip_connectivity"])
            names = json.loads(str(arrays["names"]))
            point_data = {name: np.asarray(arrays[f"pd{i}"]) for i, name in enumerate(names)}
    lengths = np.diff(offsets) if len(offsets) else offsets
    strip_lengths = np.diff(strip_offsets) if len(strip_offsets) else strip_offsets
    for cells, ids, cell_lengths in ((offsets, connectivity, lengths),
                                     (strip_offsets, strip_connectivity, strip_lengths)):
        if len(cells) and (cells[0] != 0 or (cell_lengths < 0).any() or cells[-1] != len(ids)):
            raise _fail(path, "has malformed polygons.")
    if len(strip_lengths):  # strips become triangles, as VTK decomposes them
        triangles = strip_triangles(strip_connectivity, strip_lengths)
        lengths = np.concatenate([lengths, np.full(len(triangles), 3, dtype=np.int64)])
        connectivity = np.concatenate([np.asarray(connectivity, dtype=np.int64),
                                       triangles.ravel()])  # fmt: skip
    return points, lengths, connectivity, point_data


def strip_triangles(flat, lengths):
    """Triangles of triangle strips, as VTK decomposes them (``vtkTriangleStrip``): strip
    s_0 … s_{L-1} gives, for k = 0 … L-3, (s_k, s_k+1, s_k+2) for even k and
    (s_k+1, s_k, s_k+2) for odd k (every triangle keeps the strip's orientation).
    Returns (t, 3) int64."""
    import numpy as np

    flat = np.asarray(flat, dtype=np.int64).reshape(-1)
    lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(lengths) else lengths
    counts = np.maximum(lengths - 2, 0)
    total = int(counts.sum())
    if total == 0:
        return np.empty((0, 3), dtype=np.int64)
    owner = np.repeat(np.arange(len(lengths)), counts)
    k = np.arange(total) - np.concatenate([[0], np.cumsum(counts)[:-1]])[owner]
    at = starts[owner] + k
    odd = (k % 2).astype(bool)
    first = np.where(odd, flat[at + 1], flat[at])
    second = np.where(odd, flat[at], flat[at + 1])
    return np.column_stack([first, second, flat[at + 2]])


def _child(path: str, out: str) -> int:
    """Read ``path`` with VTK and save its arrays to ``out`` (.npz). Exit 3 with one line on
    stdout when VTK reports an error."""
    import numpy as np
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkLogger, vtkOutputWindow, vtkStringOutputWindow
    from vtkmodules.vtkCommonDataModel import vtkPolyData

    window = vtkStringOutputWindow()
    vtkOutputWindow.SetInstance(window)
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    errors: list[str] = []

    def on_error(obj, event, text=None) -> None:  # every error and warning, whatever its words
        errors.append(str(text or "no message"))

    on_error.CallDataType = "string0"
    # A reader's warnings count too: vtkDataReader reports a short binary array as a warning
    # ("Error reading binary data!") and goes on with zeros.
    window.AddObserver("ErrorEvent", on_error)
    window.AddObserver("WarningEvent", on_error)
    if path.lower().endswith(".vtp"):
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

        reader = vtkXMLPolyDataReader()
    else:
        from vtkmodules.vtkIOLegacy import vtkDataSetReader

        reader = vtkDataSetReader()
        for flag in ("Scalars", "Vectors", "Normals", "Tensors", "ColorScalars", "TCoords",
                     "Fields"):  # fmt: skip
            getattr(reader, f"ReadAll{flag}On")()
    reader.SetFileName(path)
    reader.AddObserver("ErrorEvent", on_error)
    reader.AddObserver("WarningEvent", on_error)
    updated = reader.Update()

    def first_error() -> str | None:
        """The reader's first error, by status (an ErrorEvent, the error code, a failed
        update), not by the words of VTK's text ("Unrecognized keyword" is one)."""
        for text in errors:
            lines = [line.strip() for line in text.splitlines() if line.strip()
                     and not line.strip().startswith(("ERROR: In ", "Warning: In ",
                                                      "Generic Warning: In "))]
            if lines:
                return re.sub(r"^vtk\w+ \(0x[0-9a-fA-F]+\): ", "", lines[0])
        if errors or reader.GetErrorCode():
            return f"error code {reader.GetErrorCode()}"
        if updated is False or updated == 0:
            return "the reader failed"
        return None

    data = reader.GetOutput()
    error = first_error()
    if error or data is None:
        print(f"is corrupt or truncated (VTK: {error or 'no data'}).")
        return 3
    points = data.GetPoints() if hasattr(data, "GetPoints") else None
    n_points = data.GetNumberOfPoints()
    coordinates = (vtk_to_numpy(points.GetData()) if points is not None and n_points
                   else np.empty((0, 3)))  # fmt: skip
    empty = (np.zeros(1, dtype=np.int64), np.empty(0, dtype=np.int64))
    polygons, strips = empty, empty

    def cell_arrays(cells):
        if cells is None or not cells.GetNumberOfCells():
            return empty
        return (vtk_to_numpy(cells.GetOffsetsArray()).astype(np.int64),
                vtk_to_numpy(cells.GetConnectivityArray()).astype(np.int64))

    def of_types(all_offsets, all_ids, types, wanted):
        keep = np.isin(types, wanted)
        starts, ends = all_offsets[:-1][keep], all_offsets[1:][keep]
        lengths = ends - starts
        owner = np.repeat(np.arange(len(starts)), lengths)
        within = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        return np.concatenate([[0], np.cumsum(lengths)]), all_ids[starts[owner] + within]

    if isinstance(data, vtkPolyData):
        polygons, strips = cell_arrays(data.GetPolys()), cell_arrays(data.GetStrips())
    elif hasattr(data, "GetCells") and data.GetNumberOfCells():
        # An unstructured grid: its 2-D cells (triangles, quads, polygons; strips) as ours.
        all_offsets, all_ids = cell_arrays(data.GetCells())
        types = vtk_to_numpy(data.GetCellTypesArray())
        polygons = of_types(all_offsets, all_ids, types, (5, 7, 9))  # triangle, polygon, quad
        strips = of_types(all_offsets, all_ids, types, (6,))  # VTK_TRIANGLE_STRIP
    offsets, connectivity = polygons
    names, arrays = [], {}
    attributes = data.GetPointData()
    for index in range(attributes.GetNumberOfArrays()):
        array = attributes.GetArray(index)
        if array is None or array.GetName() is None:
            continue
        arrays[f"pd{len(names)}"] = vtk_to_numpy(array)
        names.append(array.GetName())
    np.savez(out, points=coordinates, offsets=offsets, connectivity=connectivity,
             strip_offsets=strips[0], strip_connectivity=strips[1],
             names=np.array(json.dumps(names)), **arrays)  # fmt: skip
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 3:
        _apply_limits(int(sys.argv[3]))
    sys.exit(_child(sys.argv[1], sys.argv[2]))
