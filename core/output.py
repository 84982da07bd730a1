"""Writing results without losing anything: all outputs or none, the input never overwritten.

Every file is written to a temporary file in the target folder and renamed into place
(``os.replace`` is atomic on one file system), so an interrupted write leaves the old file
intact and never a partial one. A command with several outputs uses :class:`Outputs`: every
path is checked (and its temporary file created, which proves the folder writable) before any
work, all files are written to their temporary files, and they are renamed only once all of
them were written; on any error, Ctrl-C or SIGTERM the temporary files are removed.

Temporary files are named ``.edgedeform-tmp-<pid>-<random>-<name>``; one whose process is gone
(after a SIGKILL or a power cut) is removed the next time a file is written into its folder.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pyvista as pv
from edgedeform.core.errors import OutputError

MESH_OUTPUT_EXTENSIONS = (".ply", ".stl", ".obj", ".vtp", ".vtk", ".off")
TEMP_PREFIX = ".edgedeform-tmp-"
_TEMP_PATTERN = re.compile(r"^\.edgedeform-tmp-(\d+)-")
_LIVE_TEMPS: set[Path] = set()  # temporary files of this process, removed on SIGINT/SIGTERM
_BLOCKED = {signal.SIGINT, signal.SIGTERM}


def _writer_modules() -> None:
    """Import VTK's writer modules now: pyvista imports them lazily, and a Ctrl-C during that
    import reported "Failed to load vtkIOLegacy" (or crashed) instead of stopping cleanly."""
    import vtkmodules.vtkIOGeometry  # noqa: F401  (STL, OBJ)
    import vtkmodules.vtkIOImage  # noqa: F401  (PNG)
    import vtkmodules.vtkIOLegacy  # noqa: F401
    import vtkmodules.vtkIOPLY  # noqa: F401
    import vtkmodules.vtkIOXML  # noqa: F401


_writer_modules()


def _name(path: object) -> str:
    text = " ".join(str(path).split())
    return text if len(text) <= 240 else text[:239] + "…"


def _real(path: Path) -> str:
    """The path with symbolic links resolved as far as they go (never raises on a loop)."""
    return os.path.realpath(os.path.abspath(path))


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
    except (OSError, ValueError):
        return False


def check_output_path(
    path: str | os.PathLike, protected: Iterable[str | os.PathLike] = (), extensions=None
) -> Path:
    """Validate an output path: known extension (any case), no NUL, not a loop of symbolic
    links, not a folder or device, an existing folder, not one of ``protected``."""
    text = os.fspath(path)
    if "\0" in text:
        raise OutputError(f"cannot write {_name(repr(text))}: the path contains a NUL character.")
    path = Path(text)
    if extensions is not None and path.suffix.lower() not in extensions:
        raise OutputError(
            f"cannot write {_name(path)}: use one of the extensions {', '.join(extensions)}."
        )
    try:
        info = os.stat(path)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            reason = "it is a loop of symbolic links"
            raise OutputError(f"cannot write {_name(path)}: {reason}.") from None
        raise OutputError(f"cannot write {_name(path)} ({exc.strerror}).") from None
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise OutputError(f"cannot write {_name(path)}: it is a folder or a special file.")
    for other in protected:
        if other is None or "\0" in os.fspath(other):
            continue
        if _same_file(path, Path(other)) or _real(path) == _real(Path(other)):
            raise OutputError(
                f"refusing to overwrite the input {_name(other)}; choose another output path."
            )
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(
            f"cannot write {_name(path)}: the folder {_name(folder)} does not exist."
        )
    return path


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _new_file_mode(path: Path) -> int:
    """Permission bits for ``path``: those of the file it replaces, else 0o666 less the umask
    (``mkstemp`` creates its file 0o600, which would hide outputs from the user's group)."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def sweep_stale_temps(folder: str | os.PathLike) -> list[Path]:
    """Remove temporary files of ours in ``folder`` whose process no longer runs; returns them."""
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            match = _TEMP_PATTERN.match(entry.name)
            if match is None or not entry.is_file(follow_symlinks=False):
                continue
            pid = int(match.group(1))
            if pid == os.getpid() and Path(entry.path) in _LIVE_TEMPS:
                continue
            if pid != os.getpid():
                try:
                    os.kill(pid, 0)
                    continue  # its process still runs
                except ProcessLookupError:
                    pass
                except (PermissionError, OverflowError):
                    continue
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def _reserve_temp(path: Path) -> Path:
    """Create the temporary file for ``path`` in its folder (proving the folder writable).

    Signals are held from its creation until it is registered (``_LIVE_TEMPS``), so an
    interruption can never leave a file nobody knows of."""
    folder = path.parent if str(path.parent) else Path(".")
    sweep_stale_temps(folder)
    stem = re.sub(r"[^\w.-]", "_", path.stem)[:40]
    with _signals_deferred():
        try:
            handle, name = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-",
                                            suffix=f"-{stem}{path.suffix.lower()}", dir=folder)
        except OSError as exc:
            raise OutputError(f"cannot write {_name(path)} ({exc.strerror}).") from None
        os.close(handle)
        temp = Path(name)
        _LIVE_TEMPS.add(temp)
    return temp


def _discard(temp: Path) -> None:
    with contextlib.suppress(OSError):
        temp.unlink()
    _LIVE_TEMPS.discard(temp)


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT and SIGTERM while a writer runs, so a signal never lands inside it (VTK's
    lazy imports said "Failed to load vtkIOLegacy", or crashed); the signal takes effect —
    KeyboardInterrupt or Terminated, and the temporary file removed — as soon as the writer
    returns. Python runs signal handlers in the main thread only, so there it swaps them for
    one that notes the signal (blocking the signal would not do: another thread of VTK's or
    numba's would take it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {number: signal.signal(number, lambda n, frame: pending.append(n))
                for number in _BLOCKED}  # fmt: skip
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        if pending:
            number, handler = pending[0], previous[pending[0]]
            if callable(handler):
                handler(number, None)  # default_int_handler raises KeyboardInterrupt
            elif handler == signal.SIG_DFL:
                raise Terminated(signal.Signals(number).name)


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) arrived: unwinds like Ctrl-C so temporary files are removed."""


def _on_terminate(signum, frame) -> None:
    raise Terminated(signal.Signals(signum).name)


def install_signal_handlers() -> dict:
    """Turn SIGTERM and SIGHUP into ``Terminated`` (Ctrl-C already is KeyboardInterrupt), so
    ``finally`` blocks and :class:`Outputs` remove their temporary files. Returns the previous
    handlers ({signal number: handler}); does nothing outside the main thread."""
    previous = {}
    if threading.current_thread() is not threading.main_thread():
        return previous
    for number in (signal.SIGTERM, signal.SIGHUP):
        previous[number] = signal.signal(number, _on_terminate)
    return previous


def _tell(exc: BaseException, temp: Path, path: Path) -> str:
    """An exception's text with the temporary file's name replaced by the user's path."""
    return _name(str(exc).replace(str(temp), str(path)).replace(temp.name, path.name))


def check_finite(mesh: pv.PolyData, path: Path) -> None:
    """Refuse to write a mesh with NaN or infinite coordinates (no reader could use it)."""
    points = np.asarray(mesh.points)
    bad = ~np.isfinite(points).all(axis=1) if points.size else np.zeros(0, bool)
    if bad.any():
        raise OutputError(
            f"refusing to write {_name(path)}: {int(bad.sum())} of its {len(points)} points have "
            "NaN or infinite coordinates (a target too far away, or beyond the precision of "
            "the mesh's coordinates)."
        )


def _mesh_writer(mesh: pv.PolyData, suffix: str) -> Callable[[Path], None]:
    def write(temp: Path) -> None:
        if suffix == ".off":
            _write_off(mesh, temp)
        elif suffix == ".stl":
            mesh.extract_surface(algorithm="dataset_surface").triangulate().save(temp, binary=True)
        elif suffix == ".obj":
            _obj_ready(mesh).save(temp)
        else:
            mesh.save(temp, binary=True)

    return write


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


class Outputs:
    """Several output files, written all or none.

    >>> with Outputs(protected=[mesh_path]) as out:      # doctest: +SKIP
    ...     result = out.add("r.ply", MESH_OUTPUT_EXTENSIONS)
    ...     shot = out.add("r.png", (".png",))
    ...     ...                                           # the work
    ...     out.write_mesh(result, mesh)
    ...     out.write(shot, lambda temp: render(temp))
    ...     written = out.commit()

    ``add`` checks a path (see :func:`check_output_path`; also that no two outputs are one file)
    and creates its temporary file; leaving the block without ``commit`` (an error, Ctrl-C,
    SIGTERM) removes every temporary file and leaves every target as it was.
    """

    def __init__(self, protected: Iterable[str | os.PathLike] = ()) -> None:
        self.protected = [p for p in protected if p is not None]
        self._temps: dict[Path, Path] = {}
        self._written: set[Path] = set()
        self._folders: dict[Path, Path] = {}  # folder outputs: target -> temporary folder

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, *exc_info) -> None:
        self.discard()

    def add(self, path: str | os.PathLike, extensions=None) -> Path:
        path = check_output_path(path, self.protected, extensions)
        for other in self._temps:
            if _real(other) == _real(path) or _same_file(other, path):
                raise OutputError(f"{_name(path)} is named as two outputs; give each its own path.")
        with _signals_deferred():  # the temporary file is known to ``discard`` once it exists
            self._temps[path] = _reserve_temp(path)
        return path

    def write(self, path: Path, write: Callable[[Path], None]) -> None:
        """Write ``path``'s content to its temporary file with ``write(temp)``."""
        temp = self._temps[Path(path)]
        try:
            with _signals_deferred():
                write(temp)
        except (OutputError, KeyboardInterrupt):
            raise
        except Exception as exc:
            reason = _tell(exc, temp, path)
            raise OutputError(f"could not write {_name(path)} ({reason}).") from None
        self._written.add(Path(path))

    def add_folder(self, path: str | os.PathLike, replaceable: Callable[[Path], bool]) -> Path:
        """A folder output (a report of several files), written into a temporary folder beside
        it and swapped in by ``commit``. An existing ``path`` is replaced only when it is an
        empty folder or ``replaceable(path)`` says it is an earlier output of the same kind;
        anything else there (a file, the user's folder) is refused before any work."""
        text = os.fspath(path)
        if "\0" in text:
            raise OutputError(f"cannot write {_name(repr(text))}: the path has a NUL character.")
        path = Path(text)
        if path.is_symlink() or (path.exists() and not path.is_dir()):
            raise OutputError(f"cannot write the folder {_name(path)}: something else is there.")
        if path.is_dir() and any(path.iterdir()) and not replaceable(path):
            raise OutputError(
                f"refusing to replace {_name(path)}: it is a folder with other files; choose a "
                "new or empty folder."
            )
        for other in self.protected:
            if "\0" not in os.fspath(other) and (
                    _real(Path(other)).startswith(_real(path) + os.sep)):  # fmt: skip
                raise OutputError(
                    f"refusing to replace {_name(path)}: it holds the input {_name(other)}."
                )
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError(f"cannot write {_name(path)}: the folder {_name(parent)} does not "
                              "exist.")  # fmt: skip
        with _signals_deferred():
            try:
                temp = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-",
                                             suffix=f"-{path.name[:40]}", dir=parent))  # fmt: skip
            except OSError as exc:
                raise OutputError(f"cannot write {_name(path)} ({exc.strerror}).") from None
            self._folders[path] = temp
        return path

    def write_folder(self, path: Path, write: Callable[[Path], None]) -> None:
        """Fill ``path``'s temporary folder with ``write(temp_folder)``."""
        temp = self._folders[Path(path)]
        try:
            write(temp)
        except (OutputError, KeyboardInterrupt):
            raise
        except Exception as exc:
            reason = _tell(exc, temp, path)
            raise OutputError(f"could not write {_name(path)} ({reason}).") from None
        self._written.add(Path(path))

    def write_mesh(self, path: Path, mesh: pv.PolyData) -> None:
        path = Path(path)
        check_finite(mesh, path)
        self.write(path, _mesh_writer(mesh, path.suffix.lower()))

    def commit(self) -> list[Path]:
        """Rename every written temporary file onto its target; returns the targets."""
        missing = [p for p in [*self._temps, *self._folders] if p not in self._written]
        if missing:
            raise OutputError(f"internal error: {_name(missing[0])} was never written.")
        done = []
        with _signals_deferred():
            for path, temp in self._temps.items():
                with contextlib.suppress(OSError):  # a file system without permission bits
                    os.chmod(temp, _new_file_mode(path))
                try:
                    os.replace(temp, path)
                except OSError as exc:
                    raise OutputError(f"could not write {_name(path)} ({exc.strerror}).") from None
                _LIVE_TEMPS.discard(temp)
                done.append(path)
            for path, temp in self._folders.items():
                old = None
                try:
                    if path.is_dir():  # swapped: the old folder aside, the new one in, old gone
                        old = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-old-",
                                                    dir=path.parent))  # fmt: skip
                        os.replace(path, old)
                    os.replace(temp, path)
                except OSError as exc:
                    if old is not None and not path.exists():
                        with contextlib.suppress(OSError):
                            os.replace(old, path)
                    raise OutputError(f"could not write {_name(path)} ({exc.strerror}).") from None
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
                with contextlib.suppress(OSError):
                    os.chmod(path, 0o777 & ~_umask())
                done.append(path)
        self._temps.clear()
        self._folders.clear()
        return done

    def discard(self) -> None:
        for temp in self._temps.values():
            _discard(temp)
        self._temps.clear()
        for temp in self._folders.values():
            shutil.rmtree(temp, ignore_errors=True)
        self._folders.clear()


def write_atomically(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(temp_path)`` and rename the temporary file onto ``path``.

    The temporary file keeps the target's extension, in lower case (VTK writers choose the
    format by it), and takes the permissions of the file it replaces (or the umask's, for a new
    file). If ``write`` raises — or the process is interrupted — the temporary file is removed
    and ``path`` keeps its old content.
    """
    path = Path(path)
    temp = None
    try:
        with _signals_deferred():
            temp = _reserve_temp(path)
            write(temp)
        with contextlib.suppress(OSError):  # a file system without permission bits
            os.chmod(temp, _new_file_mode(path))
        os.replace(temp, path)
        _LIVE_TEMPS.discard(temp)
    except BaseException:
        if temp is not None:
            _discard(temp)
        raise
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically."""
    return write_atomically(path, lambda temp: temp.write_text(text, encoding="utf-8"))


def _write_off(mesh: pv.PolyData, path: Path) -> None:
    from edgedeform.core.intake import polydata_triangles  # local: intake imports nothing from here

    points = np.asarray(mesh.points, dtype=np.float64)
    faces = polydata_triangles(mesh)
    with open(path, "w", encoding="ascii") as stream:
        stream.write(f"OFF\n{len(points)} {len(faces)} 0\n")
        np.savetxt(stream, points, fmt="%.17g")
        np.savetxt(stream, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")


def write_mesh(
    mesh: pv.PolyData, path: str | os.PathLike, protected: Iterable[str | os.PathLike] = ()
) -> Path:
    """Write a mesh (PLY, STL, OBJ, VTP, VTK or OFF; the extension in any case) atomically;
    never onto ``protected``, never with a non-finite coordinate.

    PLY and STL are written binary; point data travels in VTP, VTK and PLY; an OBJ keeps its
    ``Normals`` (vn) and ``TCoords`` (vt).
    """
    with Outputs(protected) as outputs:
        target = outputs.add(path, MESH_OUTPUT_EXTENSIONS)
        outputs.write_mesh(target, mesh)
        return outputs.commit()[0]


def _cleanup_live_temps() -> None:
    for temp in list(_LIVE_TEMPS):
        _discard(temp)


import atexit  # noqa: E402

atexit.register(_cleanup_live_temps)
