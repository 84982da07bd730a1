"""Writing results without losing anything: all outputs or none, the input never overwritten.

Every file is written to a temporary file in the target folder and renamed into place
(``os.replace`` is atomic on one file system), so an interrupted write leaves the old file
intact and never a partial one. A command with several outputs uses :class:`Outputs`: every
path is checked (and its temporary file created, which proves the folder writable) before any
work, all files are written to their temporary files, and they are renamed only once all of
them were written; a rename that fails puts back every file already renamed (the old ones were
hard-linked aside first). On any error, Ctrl-C or SIGTERM the temporary files are removed.

Bytes are written with checked ``write`` calls and ``fsync`` (mesh formats are made in memory,
:mod:`edgedeform.core.mesh_bytes`), so a full disk or a file-size limit (``ulimit -f``;
SIGXFSZ is ignored so the write fails instead of killing the process) is one error, the old
file intact. A writer given only the temporary file's name (a renderer) is checked after it
returns: ``fsync``, the file-size limit, a file system left without a free block.

Temporary files are named ``.edgedeform-tmp-<16 random hex>-<name>``, carry a marker that
names their own inode (the extended attribute ``user.edgedeform``, or an owner file
``<temp>.owner`` where extended attributes are unsupported) and hold an ``flock`` while their
run lives. The sweep, run whenever a file is written into a folder, removes only a marked,
unlocked temporary file older than ``STALE_AGE_S``: never a user's file that merely looks like
one, never a live run's (the lock is seen from every process and container on the machine).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import signal
import stat
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pyvista as pv
from edgedeform.core.errors import OutputError
from edgedeform.core.signals import signals_deferred

MESH_OUTPUT_EXTENSIONS = (".ply", ".stl", ".obj", ".vtp", ".vtk", ".off")
TEMP_PREFIX = ".edgedeform-tmp-"
OWNER_SUFFIX = ".owner"  # the marker file of a temporary file where xattrs are unsupported
MARK_ATTRIBUTE = "user.edgedeform"
STALE_AGE_S = 24 * 3600.0  # a marked, unlocked temporary file this old is a dead run's
_OWNER_TEXT = re.compile(rb"^edgedeform temporary file (\S+) \d+:\d+\n$")
# Temporary files of this process -> the descriptor holding their lock; removed on SIGINT/TERM.
_LIVE_TEMPS: dict[Path, int] = {}


def _ignore_sigxfsz() -> None:
    """Make a write past ``ulimit -f`` fail with EFBIG (one error line, the temporary file
    removed) instead of SIGXFSZ killing the process with a core dump and the file left."""
    if hasattr(signal, "SIGXFSZ") and threading.current_thread() is threading.main_thread():
        with contextlib.suppress(ValueError, OSError):
            if signal.getsignal(signal.SIGXFSZ) == signal.SIG_DFL:
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


_ignore_sigxfsz()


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


def _marker(name: str, info: os.stat_result) -> bytes:
    """The marker of temporary file ``name``: it names the inode, so a copy or a look-alike
    file never matches."""
    return f"edgedeform temporary file {name} {info.st_dev}:{info.st_ino}\n".encode()


def _read_small(path: Path, limit: int) -> bytes | None:
    """Up to ``limit`` bytes of a regular file, never following a link or blocking."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        return os.read(fd, limit) if stat.S_ISREG(os.fstat(fd).st_mode) else None
    except OSError:
        return None
    finally:
        os.close(fd)


def _is_ours(path: Path, info: os.stat_result) -> bool:
    """Whether ``path`` (lstat ``info``) carries the marker only edgedeform writes."""
    expected = _marker(path.name, info)
    with contextlib.suppress(OSError, AttributeError):
        if os.getxattr(path, MARK_ATTRIBUTE, follow_symlinks=False) == expected:
            return True
    return _read_small(path.with_name(path.name + OWNER_SUFFIX), len(expected) + 1) == expected


def _locked(path: Path) -> bool:
    """Whether a live run holds ``path``'s lock (or the lock cannot be asked: then assume so)."""
    try:
        import fcntl
    except ImportError:  # no flock: the age alone decides
        return False
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def sweep_stale_temps(folder: str | os.PathLike, min_age: float = STALE_AGE_S) -> list[Path]:
    """Remove the temporary files of dead runs in ``folder``; returns them.

    A file goes only if it is named like ours, is a regular file, was last modified at least
    ``min_age`` seconds ago, carries our marker for its own inode (:func:`_is_ours`) and no
    process holds its lock; its owner file goes with it. Owner files whose temporary file is
    gone go when they are as old and hold exactly our marker text.
    """
    removed = []
    now = time.time()
    try:
        entries = [Path(entry.path) for entry in os.scandir(folder)
                   if entry.name.startswith(TEMP_PREFIX)]  # fmt: skip
    except OSError:
        return removed
    for path in entries:
        if path in _LIVE_TEMPS:
            continue
        try:
            info = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISREG(info.st_mode) or now - info.st_mtime < min_age:
            continue
        if path.name.endswith(OWNER_SUFFIX):
            temp = path.with_name(path.name[: -len(OWNER_SUFFIX)])
            text = _read_small(path, 4096) or b""
            match = _OWNER_TEXT.match(text)
            if match and match.group(1) == temp.name.encode() and not os.path.lexists(temp) \
                    and temp not in _LIVE_TEMPS:  # fmt: skip
                with contextlib.suppress(OSError):
                    os.unlink(path)
                    removed.append(path)
            continue
        if not _is_ours(path, info) or _locked(path):
            continue
        with contextlib.suppress(OSError):
            os.unlink(path)
            removed.append(path)
            with contextlib.suppress(OSError):
                os.unlink(path.with_name(path.name + OWNER_SUFFIX))
    return removed


def _create_temp(folder: Path, stem: str, suffix: str) -> tuple[Path, int]:
    """Create a new temporary file with a random name, exclusively, never through a link."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    for _ in range(64):
        temp = folder / f"{TEMP_PREFIX}{secrets.token_hex(8)}-{stem}{suffix}"
        try:
            return temp, os.open(temp, flags, 0o600)
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary file name")


def _mark(temp: Path, fd: int) -> None:
    """Lock the new temporary file for this run's lifetime and mark it as ours."""
    with contextlib.suppress(ImportError, OSError):
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    marker = _marker(temp.name, os.fstat(fd))
    try:
        os.setxattr(fd, MARK_ATTRIBUTE, marker)
        return
    except (OSError, AttributeError):
        pass  # no user xattrs here (tmpfs of old kernels, FAT, some network file systems)
    owner = temp.with_name(temp.name + OWNER_SUFFIX)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    handle = os.open(owner, flags, 0o600)
    try:
        _write_all(handle, marker)
    finally:
        os.close(handle)


def _reserve_temp(path: Path) -> Path:
    """Create the temporary file for ``path`` in its folder (proving the folder writable).

    Signals are held from its creation until it is registered (``_LIVE_TEMPS``), so an
    interruption can never leave a file nobody knows of."""
    folder = path.parent if str(path.parent) else Path(".")
    sweep_stale_temps(folder)
    stem = re.sub(r"[^\w.-]", "_", path.stem)[:40]
    with signals_deferred():
        try:
            temp, fd = _create_temp(folder, stem, path.suffix.lower())
        except OSError as exc:
            raise OutputError(f"cannot write {_name(path)} ({exc.strerror}).") from None
        _LIVE_TEMPS[temp] = fd
        try:
            _mark(temp, fd)
        except OSError as exc:
            _discard(temp)
            raise OutputError(f"cannot write {_name(path)} ({_why(exc)}).") from None
    return temp


def _discard(temp: Path) -> None:
    with contextlib.suppress(OSError):
        temp.unlink()
    with contextlib.suppress(OSError):
        temp.with_name(temp.name + OWNER_SUFFIX).unlink()
    _release(temp)


def _release(temp: Path) -> None:
    """Close the descriptor holding ``temp``'s lock (after its rename or removal)."""
    fd = _LIVE_TEMPS.pop(temp, None)
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)


def _why(exc: OSError) -> str:
    """An OSError as the user's reason: a full disk and the file-size limit said plainly."""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "no space left on the device or in the quota; the previous file is unchanged"
    if exc.errno == errno.EFBIG:
        return "the file-size limit (ulimit -f) is reached; the previous file is unchanged"
    return exc.strerror or str(exc)


def _write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` at the descriptor's position (a short write is retried;
    one that writes nothing is a full disk)."""
    view = memoryview(data)
    while view:
        written = os.write(fd, view[: 1 << 24])
        if written <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        view = view[written:]


def _write_bytes_to(temp: Path, data: bytes) -> None:
    """Replace ``temp``'s content with ``data`` through its own descriptor, then ``fsync``."""
    fd = _LIVE_TEMPS[temp]
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    _write_all(fd, data)
    os.fsync(fd)
    if os.fstat(fd).st_size != len(data):
        raise OSError(errno.EIO, f"wrote {os.fstat(fd).st_size} of {len(data)} bytes")


def _settle(temp: Path) -> None:
    """After a writer that was given only ``temp``'s name: flush it to the disk and refuse a
    file the writer cut short without saying so (at the file-size limit, or on a file system
    left without a free block)."""
    info = os.lstat(temp)
    fd = _LIVE_TEMPS.get(temp)
    if fd is not None and os.path.samestat(info, os.fstat(fd)):
        os.fsync(fd)
    else:  # the writer replaced the file: flush the new one
        handle = os.open(temp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        try:
            os.fsync(handle)
        finally:
            os.close(handle)
    from edgedeform.core.mesh_bytes import file_size_limit

    if info.st_size >= file_size_limit():
        raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))
    space = os.statvfs(temp.parent)
    free = space.f_bfree if hasattr(os, "geteuid") and os.geteuid() == 0 else space.f_bavail
    if space.f_blocks and free == 0:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _unmark(temp: Path) -> None:
    """Take the marker off a temporary file about to become the user's file."""
    fd = _LIVE_TEMPS.get(temp)
    with contextlib.suppress(OSError, AttributeError):
        if fd is not None:
            os.removexattr(fd, MARK_ATTRIBUTE)
        else:
            os.removexattr(temp, MARK_ATTRIBUTE, follow_symlinks=False)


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
        with signals_deferred():  # the temporary file is known to ``discard`` once it exists
            self._temps[path] = _reserve_temp(path)
        return path

    def write(self, path: Path, write: Callable[[Path], None]) -> None:
        """Write ``path``'s content to its temporary file with ``write(temp)``; then the file
        is flushed and checked (see :func:`_settle`)."""
        temp = self._temps[Path(path)]
        with _failures_named(path, temp), signals_deferred():
            write(temp)
            _settle(temp)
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
        with signals_deferred():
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
        with _failures_named(path, temp):
            write(temp)
        self._written.add(Path(path))

    def write_bytes(self, path: Path, data: bytes) -> None:
        """Write ``data`` as ``path``'s content, every byte checked, then ``fsync``."""
        temp = self._temps[Path(path)]
        try:
            with signals_deferred():
                _write_bytes_to(temp, data)
        except OSError as exc:
            raise OutputError(f"could not write {_name(path)} ({_tell_os(exc, temp, path)}).") \
                from None
        self._written.add(Path(path))

    def write_mesh(self, path: Path, mesh: pv.PolyData) -> None:
        """Write ``mesh`` in ``path``'s format (its point data kept, or refused with the
        reason: :func:`edgedeform.core.mesh_bytes.check_point_data_fits`)."""
        from edgedeform.core.mesh_bytes import check_point_data_fits, mesh_bytes

        path = Path(path)
        check_finite(mesh, path)
        check_point_data_fits(mesh, path)
        with _failures_named(path, self._temps[path]), signals_deferred():
            data = mesh_bytes(mesh, path.suffix.lower())
        self.write_bytes(path, data)

    def drop(self, path: Path) -> None:
        """Give up one output (its target stays as it was), keeping the others."""
        temp = self._temps.pop(Path(path), None)
        if temp is not None:
            _discard(temp)
        self._written.discard(Path(path))

    def commit(self) -> list[Path]:
        """Rename every written temporary file (and folder) onto its target; returns the
        targets.

        All or nothing up to the last rename: each existing target file is first hard-linked to
        a backup name in its folder; if any rename fails, the targets already renamed get their
        old files back (or are removed, when they are new) and every temporary file goes. Folder
        outputs are swapped in last (the old folder aside, the new one in, the old one removed).
        """
        missing = [p for p in [*self._temps, *self._folders] if p not in self._written]
        if missing:
            raise OutputError(f"internal error: {_name(missing[0])} was never written.")
        done: list[Path] = []
        backups: dict[Path, Path] = {}
        with signals_deferred():
            try:
                for path in self._temps:
                    backup = _backup(path)
                    if backup is not None:
                        backups[path] = backup
                for path, temp in self._temps.items():
                    _commit_one(temp, path)
                    done.append(path)
                for path, temp in self._folders.items():
                    _swap_folder(path, temp)
                    done.append(path)
            except BaseException:
                for path in reversed(done):
                    with contextlib.suppress(OSError):
                        if path in backups:
                            os.replace(backups.pop(path), path)
                        else:
                            os.unlink(path)
                raise
            finally:
                for backup in backups.values():
                    with contextlib.suppress(OSError):
                        os.unlink(backup)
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


def _swap_folder(path: Path, temp: Path) -> None:
    """Put the finished temporary folder ``temp`` in place of ``path`` (an earlier output
    folder there is moved aside first, and removed once the new one is in)."""
    old = None
    try:
        if path.is_dir():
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


def _backup(path: Path) -> Path | None:
    """Hard-link an existing target to a fresh name beside it (None when there is no target).

    Raises OutputError when the old file cannot be kept aside (no hard links here), before
    anything was replaced."""
    if not os.path.lexists(path):
        return None
    folder = path.parent if str(path.parent) else Path(".")
    for _ in range(64):
        backup = folder / f"{TEMP_PREFIX}{secrets.token_hex(8)}-keep-{path.name[:40]}"
        try:
            os.link(path, backup, follow_symlinks=False)
            return backup
        except FileExistsError:
            continue
        except OSError as exc:
            if exc.errno in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK,
                             getattr(errno, "ENOTSUP", errno.EOPNOTSUPP)):  # fmt: skip
                return None  # no hard links: the renames cannot be undone, but still go
            raise OutputError(f"could not write {_name(path)} ({_why(exc)}).") from None
    return None


def _tell_os(exc: OSError, temp: Path, path: Path) -> str:
    return _why(exc) if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) else \
        _tell(exc, temp, path)


@contextlib.contextmanager
def _failures_named(path: Path, temp: Path):
    """Any failure of writing ``temp`` for ``path`` as one OutputError that names ``path`` (a
    full disk or the file-size limit in the words of :func:`_why`); OutputError, Ctrl-C and
    Terminated pass unchanged."""
    try:
        yield
    except (OutputError, KeyboardInterrupt):
        raise
    except OSError as exc:
        raise OutputError(f"could not write {_name(path)} ({_tell_os(exc, temp, path)}).") \
            from None
    except Exception as exc:
        raise OutputError(f"could not write {_name(path)} ({_tell(exc, temp, path)}).") from None


def write_atomically(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(temp_path)`` and rename the temporary file onto ``path``.

    The temporary file keeps the target's extension, in lower case (VTK writers choose the
    format by it), and takes the permissions of the file it replaces (or the umask's, for a new
    file). If ``write`` raises — or the process is interrupted, or the file is cut short by a
    full disk or the file-size limit — the temporary file is removed and ``path`` keeps its old
    content (an error from ``write`` itself propagates unchanged, an OSError found afterwards is
    an OutputError).
    """
    return _write_through_temp(Path(path), write, _settle)


def _write_through_temp(path: Path, write: Callable[[Path], None],
                        finish: Callable[[Path], None]) -> Path:  # fmt: skip
    """The one atomic write: reserve a marked temporary file, ``write`` it (its errors propagate
    unchanged), ``finish`` it (flush and check; an OSError there is an OutputError), rename."""
    temp = None
    try:
        with signals_deferred():
            temp = _reserve_temp(path)
            write(temp)
            try:
                finish(temp)
            except OSError as exc:
                raise OutputError(f"could not write {_name(path)} ({_tell_os(exc, temp, path)}).") \
                    from None
        _commit_one(temp, path)
    except BaseException:
        if temp is not None:
            _discard(temp)
        raise
    return path


def _commit_one(temp: Path, path: Path) -> None:
    with contextlib.suppress(OSError):  # a file system without permission bits
        os.chmod(temp, _new_file_mode(path))
    _unmark(temp)
    try:
        os.replace(temp, path)
    except OSError as exc:
        raise OutputError(f"could not write {_name(path)} ({_why(exc)}).") from None
    with contextlib.suppress(OSError):
        temp.with_name(temp.name + OWNER_SUFFIX).unlink()
    _release(temp)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically, every byte checked and flushed (a full disk or
    the file-size limit is an OutputError and ``path`` keeps its old content)."""
    return _write_through_temp(Path(path), lambda temp: None,
                               lambda temp: _write_bytes_to(temp, data))  # fmt: skip


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a UTF-8 text file atomically (see :func:`write_bytes`)."""
    return write_bytes(path, text.encode("utf-8"))


def write_mesh(
    mesh: pv.PolyData, path: str | os.PathLike, protected: Iterable[str | os.PathLike] = ()
) -> Path:
    """Write a mesh (PLY, STL, OBJ, VTP, VTK or OFF; the extension in any case) atomically;
    never onto ``protected``, never with a non-finite coordinate.

    PLY and STL are written binary; every point-data array travels in VTP and VTK, the one-
    component ones and colours in PLY; an OBJ keeps its ``Normals`` (vn) and ``TCoords`` (vt).
    A format that would drop other point data is refused (the reason named).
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
