"""Writing results without losing anything: atomic replacement, the input never overwritten.

Every file is written to a temporary file in the target folder and renamed into place
(``os.replace`` is atomic on one file system), so an interrupted write leaves the old file
intact and never a partial one.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pyvista as pv

from core.errors import OutputError

MESH_OUTPUT_EXTENSIONS = (".ply", ".stl", ".obj", ".vtp", ".vtk", ".off")


POINT_DATA_EXTENSIONS = (".vtp", ".vtk")  # outputs whose point data arrays ParaView reads


def check_point_data_output(path: str | os.PathLike, what: str = "--displacement") -> None:
    """Refuse an output format that would drop point data arrays (PLY, STL, OBJ, OFF)."""
    if Path(path).suffix.lower() not in POINT_DATA_EXTENSIONS:
        raise OutputError(
            f"{what} needs a .vtp or .vtk output: {Path(path).suffix or 'no extension'} cannot "
            "hold point data arrays that ParaView reads."
        )


def with_displacement(mesh: pv.PolyData, rest_points: np.ndarray) -> pv.PolyData:
    """``mesh`` (deformed, not modified) plus point data "displacement" u_j = p'_j − p_j (n, 3)
    and "displacement_magnitude" ‖u_j‖ (n,), float64; the mesh's other point data are kept.

    Parameters
    ----------
    mesh : pyvista.PolyData
        The deformed mesh, points p' (n, 3) in the input's order.
    rest_points : (n, 3) float
        The undeformed points p of the same mesh.
    """
    rest = np.asarray(rest_points, dtype=np.float64).reshape(-1, 3)
    deformed = np.asarray(mesh.points, dtype=np.float64)
    if rest.shape != deformed.shape:
        raise OutputError(f"displacement needs {len(deformed)} rest points, got {len(rest)}.")
    out = mesh.copy(deep=True)
    displacement = deformed - rest
    out.point_data["displacement"] = displacement
    out.point_data["displacement_magnitude"] = np.linalg.norm(displacement, axis=1)
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output_path(
    path: str | os.PathLike, protected: Iterable[str | os.PathLike] = (), extensions=None
) -> Path:
    """Validate an output path: known extension, writable folder, not one of ``protected``."""
    path = Path(path)
    if extensions is not None and path.suffix.lower() not in extensions:
        raise OutputError(
            f"cannot write {path}: use one of the extensions {', '.join(extensions)}."
        )
    for other in protected:
        if other is not None and (
            _same_file(path, Path(other)) or path.resolve() == Path(other).resolve()
        ):
            raise OutputError(
                f"refusing to overwrite the input {other}; choose another output path."
            )
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"cannot write {path}: the folder {folder} does not exist.")
    return path


def _new_file_mode(path: Path) -> int:
    """Permission bits for ``path``: those of the file it replaces, else 0o666 less the umask
    (``mkstemp`` creates its file 0o600, which would hide outputs from the user's group)."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_atomically(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(temp_path)`` and rename the temporary file onto ``path``.

    The temporary file keeps the target's extension (VTK writers choose the format by it) and
    takes the permissions of the file it replaces (or the umask's, for a new file). If ``write``
    raises — or the process is interrupted — the temporary file is removed and ``path`` keeps
    its old content.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    handle, temp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=folder)
    os.close(handle)
    temp = Path(temp_name)
    try:
        write(temp)
        with contextlib.suppress(OSError):  # a file system without permission bits
            os.chmod(temp, _new_file_mode(path))
        os.replace(temp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temp.unlink()
        raise
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically."""
    return write_atomically(path, lambda temp: temp.write_text(text, encoding="utf-8"))


def _write_off(mesh: pv.PolyData, path: Path) -> None:
    from core.intake import polydata_triangles  # local: intake imports nothing from here

    points = np.asarray(mesh.points, dtype=np.float64)
    faces = polydata_triangles(mesh)
    with open(path, "w", encoding="ascii") as stream:
        stream.write(f"OFF\n{len(points)} {len(faces)} 0\n")
        np.savetxt(stream, points, fmt="%.17g")
        np.savetxt(stream, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")


def write_mesh(
    mesh: pv.PolyData, path: str | os.PathLike, protected: Iterable[str | os.PathLike] = ()
) -> Path:
    """Write a mesh (PLY, STL, OBJ, VTP, VTK or OFF) atomically; never onto ``protected``.

    PLY and STL are written binary; point data travels in VTP, VTK and PLY.
    """
    path = check_output_path(path, protected, MESH_OUTPUT_EXTENSIONS)
    suffix = path.suffix.lower()

    def write(temp: Path) -> None:
        if suffix == ".off":
            _write_off(mesh, temp)
        elif suffix == ".stl":
            mesh.extract_surface(algorithm="dataset_surface").triangulate().save(temp, binary=True)
        else:
            mesh.save(temp, binary=True) if suffix in (".ply", ".vtp", ".vtk") else mesh.save(temp)

    try:
        return write_atomically(path, write)
    except OutputError:
        raise
    except Exception as exc:
        raise OutputError(f"could not write {path} ({exc}).") from None
