"""Headless regression checks: re-run a session, render it, compare with a baseline image and an
optional reference mesh; run a whole folder of such cases in parallel processes.

One case is a session file with a baseline image and, optionally, a reference mesh. In a batch
folder they are found by name::

    DIR/NAME.json       the session (every *.json in DIR, not recursive)
    DIR/NAME.png        its baseline image (made with ``edgedeform render NAME.json -o NAME.png``)
    DIR/NAME.ref.ply    optional reference mesh (any mesh extension: NAME.ref.vtp, NAME.ref.obj …)

Figures and what passes:

- image error: VTK's thresholded image difference, :func:`app.render.compare_images` (0 for
  identical images); passes at or below ``tolerance``. It grows with the image size: moving the
  sample creature by 1 % of its length gives 78 at 160 x 120, 660 at 400 x 300 and 2,981 at the
  default 800 x 600, by 0.2 % 389 there. The default 200 suits the default size (identical
  renders give 0 on one machine, Mesa's other software rasteriser up to 156: see
  ``tests/test_render.py``); pass a smaller tolerance for small images;
- vertex distance: max and mean distance between the deformed points and the reference mesh's
  points (same count and order), divided by the bounding-box diagonal of the undeformed mesh;
  passes when the max is at or below ``mesh_tolerance`` (default 1e-5: float32 files round at
  about 1e-7 of the coordinates).

On a failure the rendered image and a diff image (the rendering dimmed, differing pixels red)
are written as ``NAME.actual.png`` and ``NAME.diff.png`` into the diff folder.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from edgedeform.app.views import DEFAULT_VIEW, IMAGE_TOLERANCE
from edgedeform.core.errors import EdgeDeformError

MESH_TOLERANCE = 1e-5
DIFF_THRESHOLD = 1  # grey levels per channel, as in app.render.compare_images
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class RegressionError(EdgeDeformError):
    """A regression check cannot run: missing or unreadable baseline, mismatched reference."""


@dataclass(frozen=True)
class Case:
    """One regression case of a batch folder."""

    name: str
    session: Path
    baseline: Path
    reference: Path | None


@dataclass
class CheckResult:
    """The outcome of one check: ``status`` is "pass", "fail" or "error"."""

    name: str
    status: str
    image_error: float | None = None
    tolerance: float = IMAGE_TOLERANCE
    max_distance: float | None = None
    mean_distance: float | None = None
    mesh_tolerance: float = MESH_TOLERANCE
    message: str = ""
    actual_image: str | None = None
    diff_image: str | None = None
    seconds: float = 0.0

    @property
    def exit_status(self) -> int:
        return {"pass": 0, "fail": 1}.get(self.status, 2)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> CheckResult:
        return cls(**json.loads(text))

    def figures(self) -> list[str]:
        """Human-readable lines with the figures (for the single-case command)."""
        lines = []
        if self.image_error is not None:
            verdict = "ok" if self.image_error <= self.tolerance else "TOO HIGH"
            lines.append(
                f"image error {self.image_error:.1f} (tolerance {self.tolerance:g}): {verdict}"
            )
        if self.max_distance is not None:
            verdict = "ok" if self.max_distance <= self.mesh_tolerance else "TOO HIGH"
            lines.append(
                f"vertex distance / bbox diagonal: max {self.max_distance:.3g}, "
                f"mean {self.mean_distance:.3g} (tolerance {self.mesh_tolerance:g}): {verdict}"
            )
        return lines


# -- single pieces ------------------------------------------------------------------------------


def png_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of a PNG after checking all of it: chunk lengths and CRCs, IHDR first,
    IEND last, and image data that inflates to the size the header announces.

    VTK's PNG reader crashes the process on a truncated file, so nothing reaches it unchecked.
    RegressionError (one sentence) when the file is missing or not a whole PNG.
    """
    path = Path(path)
    if not path.is_file():
        raise RegressionError(
            f"the baseline {path} does not exist; make it with: edgedeform render SESSION.json "
            f"-o {path}"
        )
    data = path.read_bytes()
    if not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise RegressionError(f"{path} is not a PNG image.")
    broken = RegressionError(f"{path} is a truncated or corrupt PNG image.")
    offset, chunks, idat = len(PNG_SIGNATURE), [], []
    while offset + 12 <= len(data):
        length = int.from_bytes(data[offset : offset + 4], "big")
        kind = data[offset + 4 : offset + 8]
        body = data[offset + 8 : offset + 8 + length]
        crc = data[offset + 8 + length : offset + 12 + length]
        if len(crc) != 4 or zlib.crc32(kind + body) != int.from_bytes(crc, "big"):
            raise broken  # cut short (the CRC is missing or covers fewer bytes) or damaged
        chunks.append((kind, body))
        if kind == b"IDAT":
            idat.append(body)
        offset += 12 + length
        if kind == b"IEND":
            break
    if not chunks or chunks[-1][0] != b"IEND" or not idat:
        raise broken
    header = chunks[0][1]
    width, height = int.from_bytes(header[0:4], "big"), int.from_bytes(header[4:8], "big")
    depth, colour, interlace = header[8], header[9], header[12]
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(colour)
    if channels is None or width == 0 or height == 0:
        raise broken
    try:
        inflated = zlib.decompress(b"".join(idat))
    except zlib.error:
        raise broken from None
    if not interlace and len(inflated) != height * (1 + (width * channels * depth + 7) // 8):
        raise broken
    return width, height


def render_result(
    mesh, path: str | os.PathLike, *, reference_bounds, camera: str = DEFAULT_VIEW, size=(800, 600)
) -> Path:
    """Render ``mesh`` with the camera fitted to ``reference_bounds`` (pass the *undeformed*
    mesh's bounds) and write the PNG atomically, with the permissions of an ordinary file."""
    from edgedeform.app.render import render_mesh
    from edgedeform.core.output import write_atomically

    return write_atomically(
        path,
        lambda temp: render_mesh(
            mesh, temp, camera=camera, size=tuple(size), reference_bounds=reference_bounds
        ),
    )


def _pixels(path: Path):
    import numpy as np
    import pyvista as pv

    image = pv.read(path)
    width, height = image.dimensions[:2]
    values = np.asarray(image.active_scalars)
    values = values.reshape(height, width, -1)[:, :, :3].astype(np.int16)
    return values, image.dimensions


def write_diff_image(actual: str | os.PathLike, baseline: str | os.PathLike, path) -> Path:
    """Write a PNG showing where two same-sized images differ: the actual image dimmed to a
    faint grey, pixels that differ by more than one grey level in any channel in red."""
    import numpy as np
    import pyvista as pv
    from edgedeform.core.output import write_atomically

    a, dimensions = _pixels(Path(actual))
    b, other = _pixels(Path(baseline))
    if a.shape != b.shape:
        raise RegressionError(
            f"{actual} is {dimensions[0]}x{dimensions[1]} but {baseline} is {other[0]}x{other[1]}."
        )
    differs = np.abs(a - b).max(axis=2) > DIFF_THRESHOLD
    grey = a.mean(axis=2, keepdims=True)
    out = np.repeat(200 + 0.2 * grey, 3, axis=2)
    out[differs] = (220, 0, 0)
    image = pv.ImageData(dimensions=dimensions)
    image.point_data["rgb"] = out.reshape(-1, 3).astype(np.uint8)
    return write_atomically(path, lambda temp: image.save(temp))


def vertex_distances(points, reference_points, diagonal: float) -> tuple[float, float]:
    """(max, mean) distance between corresponding points, divided by ``diagonal``."""
    import numpy as np

    points = np.asarray(points, dtype=np.float64)
    reference_points = np.asarray(reference_points, dtype=np.float64)
    if points.shape != reference_points.shape:
        raise RegressionError(
            f"the reference mesh has {len(reference_points)} points but the deformed mesh has "
            f"{len(points)}; it must be the same mesh in the same point order."
        )
    distances = np.linalg.norm(points - reference_points, axis=1) / diagonal
    return float(distances.max()), float(distances.mean())


def find_reference(session: Path) -> Path | None:
    """``NAME.ref.<mesh extension>`` beside ``NAME.json``, if one exists (first by extension)."""
    from edgedeform.core.intake import MESH_EXTENSIONS

    for suffix in MESH_EXTENSIONS:
        candidate = session.with_name(f"{session.stem}.ref{suffix}")
        if candidate.is_file():
            return candidate
    return None


def diff_paths(name: str, folder: Path) -> tuple[Path, Path]:
    """Where a failed check writes its rendering and diff image."""
    return folder / f"{name}.actual.png", folder / f"{name}.diff.png"


# -- one check --------------------------------------------------------------------------------


def check_session(
    session_path: str | os.PathLike,
    baseline: str | os.PathLike,
    *,
    tolerance: float = IMAGE_TOLERANCE,
    reference: str | os.PathLike | None = None,
    mesh_tolerance: float = MESH_TOLERANCE,
    camera: str = DEFAULT_VIEW,
    size: Sequence[int] | None = None,
    output: str | os.PathLike | None = None,
    diff_dir: str | os.PathLike | None = None,
    make_deformer=None,
) -> CheckResult:
    """Re-run a session, render it and compare with ``baseline`` (and ``reference``).

    The image is rendered at the baseline's size unless ``size`` is given (then they must
    agree). ``output`` keeps the rendering; on a failure ``NAME.actual.png`` and
    ``NAME.diff.png`` go to ``diff_dir``, else next to ``output``, else next to the baseline.
    ``make_deformer`` is passed to ``core.session.build_deformer`` (the batch workers' cache).

    Raises
    ------
    EdgeDeformError
        The case cannot be checked (bad session, mesh, baseline or reference): exit status 2.
    """
    import shutil

    from edgedeform.app.render import compare_images
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.output import check_output_path, write_atomically
    from edgedeform.core.session import build_deformer, load_session

    start = time.perf_counter()
    session_path = Path(session_path)
    baseline = Path(baseline)
    name = session_path.stem
    for value, what in ((tolerance, "tolerance"), (mesh_tolerance, "mesh tolerance")):
        if not (math.isfinite(value) and value >= 0):
            raise RegressionError(f"the {what} must be a finite number of at least 0, not {value}.")
    width, height = png_size(baseline)
    if size is not None and tuple(size) != (width, height):
        raise RegressionError(
            f"--size {size[0]} {size[1]} differs from the baseline's size {width}x{height}."
        )
    session = load_session(session_path)
    # Every path is checked before any work, so a bad one leaves nothing behind.
    protected = [session.mesh, session_path, baseline] + ([reference] if reference else [])
    if output is not None:
        check_output_path(output, protected, (".png",))
    folder = Path(diff_dir or (Path(output).parent if output is not None else baseline.parent))
    kept, diff = diff_paths(name, folder)
    if folder.is_dir():
        for path in (kept, diff):
            check_output_path(path, protected, (".png",))
    deformer = build_deformer(session, make_deformer=make_deformer)
    result = deformer.deform()
    outcome = CheckResult(name, "pass", tolerance=tolerance, mesh_tolerance=mesh_tolerance)
    if reference is not None:
        outcome.max_distance, outcome.mean_distance = vertex_distances(
            result.points, read_mesh(reference).points, deformer.tri.bbox_diagonal
        )
    with tempfile.TemporaryDirectory(prefix="edgedeform-check-") as scratch:
        actual = Path(output) if output is not None else Path(scratch) / f"{name}.png"
        render_result(result, actual, reference_bounds=deformer.mesh.bounds, camera=camera,
                      size=(width, height))  # fmt: skip
        outcome.image_error = compare_images(actual, baseline)
        if output is not None:
            outcome.actual_image = str(actual)
        failed = outcome.image_error > tolerance or (
            outcome.max_distance is not None and outcome.max_distance > mesh_tolerance
        )
        if failed:
            outcome.status = "fail"
            folder.mkdir(parents=True, exist_ok=True)
            if output is None:
                write_atomically(kept, lambda temp: shutil.copyfile(actual, temp))
                outcome.actual_image = str(kept)
            outcome.diff_image = str(write_diff_image(actual, baseline, diff))
    outcome.seconds = time.perf_counter() - start
    return outcome


# -- a folder of checks -------------------------------------------------------------------------


def session_files(folder: str | os.PathLike) -> list[Path]:
    """Every ``NAME.json`` of ``folder`` (not recursive), sorted: the cases of a batch."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RegressionError(f"{folder} is not a folder.")
    sessions = sorted(p for p in folder.glob("*.json") if p.is_file())
    if not sessions:
        raise RegressionError(f"{folder} holds no session files (*.json).")
    return sessions


def batch_cases(folder: str | os.PathLike) -> list[Case]:
    """Every ``NAME.json`` of ``folder`` (sorted) with ``NAME.png`` and ``NAME.ref.*``."""
    return [Case(p.stem, p, p.with_suffix(".png"), find_reference(p))
            for p in session_files(folder)]  # fmt: skip


def _case_command(case: Case, options: dict) -> list[str]:
    command = [sys.executable, "-m", "edgedeform.app.cli", "check", str(case.session),
               "--baseline", str(case.baseline), "--json",
               "--tolerance", repr(options["tolerance"]),
               "--mesh-tolerance", repr(options["mesh_tolerance"]),
               "--camera", options["camera"]]  # fmt: skip
    if case.reference is not None:
        command += ["--reference-mesh", str(case.reference)]
    if options.get("diff_dir") is not None:
        command += ["--diff-dir", str(options["diff_dir"])]
    return command


def run_case_process(case: Case, options: dict, env: dict, timeout: float | None) -> CheckResult:
    """Run one case in its own ``edgedeform check --json`` process; never raises."""
    start = time.perf_counter()
    base = {"name": case.name, "tolerance": options["tolerance"],
            "mesh_tolerance": options["mesh_tolerance"]}  # fmt: skip
    try:
        done = subprocess.run(
            _case_command(case, options), capture_output=True, text=True, env=env,
            timeout=timeout, cwd=os.getcwd(),
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return CheckResult(**base, status="error", message=f"timed out after {timeout:g} s",
                           seconds=time.perf_counter() - start)  # fmt: skip
    except OSError as exc:
        return CheckResult(**base, status="error", message=f"could not start: {exc}",
                           seconds=time.perf_counter() - start)  # fmt: skip
    seconds = time.perf_counter() - start
    lines = done.stdout.strip().splitlines()
    if done.returncode in (0, 1) and lines:
        try:
            result = CheckResult.from_json(lines[-1])
            result.seconds = seconds
            return result
        except (ValueError, TypeError):
            pass
    stderr = [line for line in done.stderr.strip().splitlines() if line.strip()]
    if done.returncode < 0:
        message = f"crashed (signal {-done.returncode})"
    elif stderr:
        message = stderr[-1].removeprefix("edgedeform: error: ")
    else:
        message = f"exit status {done.returncode}"
    return CheckResult(**base, status="error", message=message, seconds=seconds)


def run_batch(
    folder: str | os.PathLike,
    *,
    jobs: int | None = None,
    tolerance: float = IMAGE_TOLERANCE,
    mesh_tolerance: float = MESH_TOLERANCE,
    camera: str = DEFAULT_VIEW,
    diff_dir: str | os.PathLike | None = None,
    timeout: float | None = None,
    progress: Callable[[int, int, CheckResult], None] | None = None,
) -> list[CheckResult]:
    """Check every case of ``folder``, ``jobs`` processes at a time (default: all cores).

    Each case runs in its own process, so one that fails, raises or even crashes does not stop
    the others. Results come back in the cases' (sorted) order; ``progress(done, total,
    result)`` is called as each one finishes.
    """
    cases = batch_cases(folder)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(cases)))
    options = {"tolerance": tolerance, "mesh_tolerance": mesh_tolerance, "camera": camera,
               "diff_dir": diff_dir}  # fmt: skip
    env = dict(os.environ)
    if jobs > 1:  # one process per core: keep each process to one thread
        for variable in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env.setdefault(variable, "1")
    results: dict[str, CheckResult] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_case_process, c, options, env, timeout): c for c in cases}
        for future in as_completed(futures):
            result = future.result()
            results[futures[future].name] = result
            if progress is not None:
                progress(len(results), len(cases), result)
    return [results[case.name] for case in cases]


def _number(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def summary_table(results: Sequence[CheckResult]) -> str:
    """A plain-text table of the results and a count line."""
    header = ("case", "result", "image error", "max dist", "mean dist", "time", "note")
    rows = [
        (r.name, r.status.upper() if r.status != "pass" else "pass",
         _number(r.image_error, ".1f"), _number(r.max_distance, ".2e"),
         _number(r.mean_distance, ".2e"), f"{r.seconds:.1f} s",
         r.message or (f"diff: {r.diff_image}" if r.diff_image else ""))
        for r in results
    ]  # fmt: skip
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    right = {2, 3, 4, 5}

    def line(row) -> str:
        cells = [
            str(cell).rjust(widths[i]) if i in right else str(cell).ljust(widths[i])
            for i, cell in enumerate(row)
        ]
        return "  ".join(cells).rstrip()

    counts = {
        status: sum(r.status == status for r in results) for status in ("pass", "fail", "error")
    }
    footer = f"{counts['pass']} passed, {counts['fail']} failed, {counts['error']} errors"
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows), footer])


def batch_exit_status(results: Sequence[CheckResult]) -> int:
    """2 when any case could not be checked, else 1 when any failed, else 0."""
    return max((r.exit_status for r in results), default=0)
