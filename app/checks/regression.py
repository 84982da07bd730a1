"""Headless regression checks: re-run a session, render it, compare with a baseline image and an
optional reference mesh; run a whole folder of such cases in parallel processes.

One case is a session file with a baseline image, a reference mesh, or both. In a batch folder
they are found by name::

    DIR/NAME.json       the session (every *.json in DIR, not recursive)
    DIR/NAME.png        its baseline image (made with ``edgedeform render NAME.json -o NAME.png``)
    DIR/NAME.ref.ply    optional reference mesh (any mesh extension: NAME.ref.vtp, NAME.ref.obj …)

A case with a reference mesh and no baseline image is a mesh-only check.

Figures and what passes:

- image: :func:`app.checks.images.image_difference` — the changed pixels and the largest
  connected changed area, in percent of the image's pixels (so the same at any image size);
  passes within :class:`app.checks.images.ImageTolerance` (defaults measured, see there and
  ``docs/QUALITY.md``). The render uses the baseline's camera and size, read from the PNG's
  text chunks that ``edgedeform render`` writes (camera, size, session SHA-256, version); a
  mismatch (the session changed since, another version made it, no metadata) is named in the
  result's ``notes``;
- vertex distance: max and mean distance between the deformed points and the reference mesh's
  points (same count and order), divided by the bounding-box diagonal of the undeformed mesh;
  passes when the max is at or below ``mesh_tolerance`` (default 1e-5: float32 files round at
  about 1e-7 of the coordinates);
- handle residuals (reported, not judged): how far each handle ends from its target (moved) or
  its rest position (fixed), divided by the diagonal; the largest is ``handle_residual``.

Outputs are all or nothing (:func:`commit_outputs`): a check first *evaluates* into a scratch
folder (:func:`evaluate`: the render, the diff picture and a copy of the baseline), then every
output — ``-o``, ``NAME.actual.png`` / ``NAME.diff.png`` / ``NAME.baseline.png`` of failed
cases in the diff folder, rewritten baselines with ``update_baselines``, the JUnit XML and the
HTML report — is renamed into place together, and only then are the stale diff files of
passing cases removed (only files whose text chunks say edgedeform wrote them as such).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

from edgedeform.app.checks.images import ImageError, ImageTolerance, png_size  # noqa: F401
from edgedeform.app.views import DEFAULT_VIEW, RENDER_SIZE
from edgedeform.core.errors import EdgeDeformError

MESH_TOLERANCE = 1e-5
DEFAULT_TOLERANCE = ImageTolerance()  # the measured defaults (app.checks.images)
DIFF_ROLES = ("actual", "diff", "baseline")  # NAME.<role>.png in the diff folder
# file role -> the "role" text chunk edgedeform wrote into it
METADATA_ROLE = {"actual": "render", "diff": "diff", "baseline": "baseline-copy"}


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
    changed: float | None = None  # % of the pixels
    region: float | None = None  # % of the pixels
    colour: float = ImageTolerance.colour
    max_changed: float = ImageTolerance.changed
    max_region: float = ImageTolerance.region
    max_distance: float | None = None
    mean_distance: float | None = None
    mesh_tolerance: float = MESH_TOLERANCE
    handle_residual: float | None = None  # largest handle residual / bbox diagonal
    handles: int = 0
    camera: str | None = None
    size: list[int] | None = None
    notes: list[str] = field(default_factory=list)
    message: str = ""
    session: str | None = None
    baseline: str | None = None
    reference: str | None = None
    actual_image: str | None = None
    diff_image: str | None = None
    baseline_image: str | None = None
    updated: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def exit_status(self) -> int:
        if self.status == "fail" and self.updated:
            return 0  # --update-baselines made the baselines this run's results
        return {"pass": 0, "fail": 1}.get(self.status, 2)

    @property
    def image_failed(self) -> bool:
        return self.changed is not None and not (
            self.changed <= self.max_changed and self.region <= self.max_region
        )

    @property
    def mesh_failed(self) -> bool:
        return self.max_distance is not None and not self.max_distance <= self.mesh_tolerance

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> CheckResult:
        return cls(**json.loads(text))

    def failure_lines(self) -> list[str]:
        """The figures that failed, with their limits (for JUnit's <failure>)."""
        return [line for line in self.figures() if "TOO HIGH" in line]

    def figures(self) -> list[str]:
        """Human-readable lines with the figures (for the single-case command)."""
        lines = []
        if self.changed is not None:
            verdict = "TOO HIGH" if self.image_failed else "ok"
            lines.append(
                f"image: {self.changed:.4f} % of the pixels changed (at most {self.max_changed:g} "
                f"%), largest changed area {self.region:.4f} % (at most {self.max_region:g} %; "
                f"colour threshold {self.colour:g}): {verdict}"
            )
        if self.max_distance is not None:
            verdict = "TOO HIGH" if self.mesh_failed else "ok"
            lines.append(
                f"vertex distance / bbox diagonal: max {self.max_distance:.3g}, "
                f"mean {self.mean_distance:.3g} (tolerance {self.mesh_tolerance:g}): {verdict}"
            )
        if self.handle_residual is not None:
            lines.append(f"handles: largest residual {self.handle_residual:.3g} of the bbox "
                         f"diagonal ({self.handles} handles)")  # fmt: skip
        return lines


# -- single pieces ------------------------------------------------------------------------------


def render_metadata(camera: str, size: Sequence[int], session_sha256: str | None,
                    role: str = "render") -> dict[str, str]:  # fmt: skip
    """The text chunks a render carries: how it was made (``app.checks.images``)."""
    from edgedeform import __version__

    metadata = {"camera": camera, "size": f"{int(size[0])}x{int(size[1])}",
                "version": __version__, "role": role}  # fmt: skip
    if session_sha256:
        metadata["session_sha256"] = session_sha256
    return metadata


def render_result(
    mesh, path: str | os.PathLike, *, reference_bounds, camera: str = DEFAULT_VIEW,
    size=RENDER_SIZE, metadata: dict[str, str] | None = None,
) -> Path:  # fmt: skip
    """Render ``mesh`` with the camera fitted to ``reference_bounds`` (pass the *undeformed*
    mesh's bounds) and write the PNG atomically, with the permissions of an ordinary file and
    ``metadata`` as text chunks (:func:`render_metadata`)."""
    from edgedeform.app.checks.images import add_text
    from edgedeform.app.render import render_mesh
    from edgedeform.core.output import write_atomically

    def write(temp: Path) -> None:
        render_mesh(mesh, temp, camera=camera, size=tuple(size),
                    reference_bounds=reference_bounds)  # fmt: skip
        if metadata:
            add_text(temp, metadata)

    return write_atomically(path, write)


def session_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a session file's bytes (renders record it)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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


def handle_residuals(deformer, points) -> tuple[float | None, int]:
    """(largest handle residual / bbox diagonal, number of handles) of a solved deformer.

    Residual of a moved handle: ‖p'_v − q_v‖ (q_v its target); of a fixed one: ‖p'_v − p_v‖
    (p_v its rest position); p'_v the deformed (blended) user point.
    """
    import numpy as np

    rest = np.asarray(deformer.mesh.points, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    moved = {**deformer.moved_targets, **deformer.soft_moved_targets}
    fixed = list(deformer.fixed_vertex_ids) + list(deformer.soft_fixed_vertex_ids)
    ids = np.array(list(moved) + fixed, dtype=np.int64)
    if not len(ids):
        return None, 0
    targets = np.vstack([np.array(list(moved.values()), dtype=np.float64).reshape(-1, 3),
                         rest[np.array(fixed, dtype=np.int64)]])  # fmt: skip
    residual = np.linalg.norm(points[ids] - targets, axis=1).max()
    return float(residual / deformer.tri.bbox_diagonal), len(ids)


def find_reference(session: Path) -> Path | None:
    """``NAME.ref.<mesh extension>`` beside ``NAME.json``, if one exists (first by extension)."""
    from edgedeform.core.intake import MESH_EXTENSIONS

    for suffix in MESH_EXTENSIONS:
        candidate = session.with_name(f"{session.stem}.ref{suffix}")
        if candidate.is_file():
            return candidate
    return None


def diff_paths(name: str, folder: Path) -> dict[str, Path]:
    """Where a failed check writes its rendering, diff picture and baseline copy."""
    return {role: folder / f"{name}.{role}.png" for role in DIFF_ROLES}


def baseline_notes(metadata: dict[str, str], current_sha256: str | None, camera: str,
                   size: Sequence[int] | None = None) -> list[str]:  # fmt: skip
    """Sentences naming how the baseline's making differs from this check's."""
    from edgedeform import __version__

    if not metadata:
        return [f"the baseline carries no edgedeform metadata (made by an older edgedeform or "
                f"another tool): drawn with --camera {camera}; pass --camera if it was made "
                "with another"]  # fmt: skip
    notes = []
    recorded = metadata.get("session_sha256")
    if recorded and current_sha256 and recorded != current_sha256:
        notes.append(f"the session changed since the baseline was made (SHA-256 "
                     f"{recorded[:12]}… then, {current_sha256[:12]}… now)")  # fmt: skip
    recorded_size = metadata.get("size")
    if size is not None and recorded_size and recorded_size != f"{size[0]}x{size[1]}":
        notes.append(f"the baseline was rendered at {recorded_size} but is {size[0]}x{size[1]} "
                     "pixels now (resized since?)")  # fmt: skip
    version = metadata.get("version")
    if version and version != __version__:
        notes.append(f"the baseline was made by edgedeform {version}; this is {__version__}")
    return notes


def _baseline_view(info, camera: str | None, size) -> tuple[str, tuple[int, int]]:
    """The camera and size to render with: the baseline's (its metadata and header); an explicit
    ``camera`` or ``size`` that contradicts them is refused."""
    from edgedeform.app.commands.render import CAMERAS

    recorded = info.metadata.get("camera")
    if recorded is not None and recorded not in CAMERAS:
        raise RegressionError(f"the baseline's metadata names an unknown camera {recorded!r}.")
    if camera is not None and recorded is not None and camera != recorded:
        raise RegressionError(
            f"--camera {camera} differs from the baseline's camera {recorded} (its metadata); "
            "leave --camera out to use the baseline's."
        )
    if size is not None and tuple(size) != info.size:
        raise RegressionError(
            f"--size {size[0]} {size[1]} differs from the baseline's size "
            f"{info.width}x{info.height}."
        )
    return camera or recorded or "iso", info.size


# -- one check --------------------------------------------------------------------------------


def evaluate(
    session_path: str | os.PathLike,
    baseline: str | os.PathLike | None,
    scratch: str | os.PathLike,
    *,
    tolerance: ImageTolerance = DEFAULT_TOLERANCE,
    reference: str | os.PathLike | None = None,
    mesh_tolerance: float = MESH_TOLERANCE,
    camera: str | None = None,
    size: Sequence[int] | None = None,
    make_deformer=None,
    keep_mesh: bool = False,
    sha256: str | None = None,
) -> tuple[CheckResult, dict[str, Path]]:
    """Re-run a session, render it and compare with ``baseline`` (and ``reference``); write
    nothing but into ``scratch``.

    ``baseline`` None (or a missing file when a ``reference`` is given) is a mesh-only check.
    The image is rendered with the baseline's camera and size (its metadata; ``camera`` and
    ``size``, when given, must agree). Returns the result and the files made in ``scratch``:
    "render" (the rendering), "diff" (the diff picture) and "baseline" (a copy of the baseline
    marked as such) for an image check; "mesh" (the deformed mesh, in the reference's format)
    with ``keep_mesh``. ``make_deformer`` is passed to ``core.session.build_deformer`` (the batch
    workers' cache); ``sha256`` overrides the session file's hash (shipped inputs).

    Raises
    ------
    EdgeDeformError
        The case cannot be checked (bad session, mesh, baseline or reference): exit status 2.
    """
    from edgedeform.app.checks.images import (
        diff_picture,
        image_difference,
        read_png,
        read_rgb,
        with_text,
        write_rgb,
    )
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.output import write_mesh
    from edgedeform.core.session import build_deformer, load_session

    start = time.perf_counter()
    session_path, scratch = Path(session_path), Path(scratch)
    name = session_path.stem
    if not (math.isfinite(mesh_tolerance) and mesh_tolerance >= 0):
        raise RegressionError(
            f"the mesh tolerance must be a finite number of at least 0, not {mesh_tolerance}."
        )
    if baseline is not None and reference is not None and not Path(baseline).exists():
        baseline = None  # a reference without an image: a mesh-only check
    if baseline is None and reference is None:
        raise RegressionError(f"{name} has neither a baseline image nor a reference mesh.")
    info = read_png(baseline) if baseline is not None else None  # size checked before decoding
    view = _baseline_view(info, camera, size) if info is not None else None
    session = load_session(session_path)
    deformer = build_deformer(session, make_deformer=make_deformer)
    result = deformer.deform()
    outcome = CheckResult(
        name, "pass", colour=tolerance.colour, max_changed=tolerance.changed,
        max_region=tolerance.region, mesh_tolerance=mesh_tolerance, session=str(session_path),
        baseline=None if baseline is None else str(baseline),
        reference=None if reference is None else str(reference),
    )  # fmt: skip
    outcome.handle_residual, outcome.handles = handle_residuals(deformer, result.points)
    files: dict[str, Path] = {}
    if reference is not None:
        outcome.max_distance, outcome.mean_distance = vertex_distances(
            result.points, read_mesh(reference).points, deformer.tri.bbox_diagonal
        )
        if keep_mesh:
            files["mesh"] = write_mesh(result, scratch / f"{name}.mesh{Path(reference).suffix}")
    if info is not None:
        outcome.camera, outcome.size = view[0], list(view[1])
        current = sha256 or session_sha256(session_path)
        actual = scratch / f"{name}.render.png"
        render_result(result, actual, reference_bounds=deformer.mesh.bounds, camera=view[0],
                      size=view[1],
                      metadata=render_metadata(view[0], view[1], current))  # fmt: skip
        rendered, expected = read_rgb(actual), read_rgb(baseline, info)
        difference = image_difference(rendered, expected, tolerance.colour)
        outcome.changed, outcome.region = difference.changed, difference.region
        outcome.notes = baseline_notes(info.metadata, current, view[0], view[1])
        files["render"] = actual
        files["diff"] = scratch / f"{name}.diff.png"
        write_rgb(files["diff"], diff_picture(rendered, difference),
                  render_metadata(view[0], view[1], current, role="diff"))  # fmt: skip
        files["baseline"] = scratch / f"{name}.baseline.png"
        files["baseline"].write_bytes(with_text(Path(baseline).read_bytes(),
                                                {"role": "baseline-copy"}))  # fmt: skip
    if outcome.image_failed or outcome.mesh_failed:
        outcome.status = "fail"
    outcome.seconds = time.perf_counter() - start
    return outcome, files


@dataclass
class Planned:
    """One case's evaluated files and where they go (``commit_outputs``)."""

    result: CheckResult
    files: dict[str, Path]  # role -> file in a scratch folder (see ``evaluate``)
    diff_folder: Path
    output: Path | None = None  # -o: the rendering
    update: bool = False  # --update-baselines


def diff_folder_for(baseline: Path | None, session: Path, output, diff_dir) -> Path:
    """--diff-dir, else the folder of -o, else the baseline's (the session's, mesh-only)."""
    if diff_dir is not None:
        return Path(diff_dir)
    if output is not None:
        return Path(output).parent
    return (baseline or session).parent


def check_paths(plans_or_paths: Sequence[Path], protected: Sequence) -> None:
    """Every output path checked before any work (``core.output.check_output_path``)."""
    from edgedeform.core.output import check_output_path

    for path in plans_or_paths:
        if Path(path).parent.is_dir():
            check_output_path(path, protected, (".png",))


def is_ours(path: Path, role: str) -> bool:
    """True when ``path`` is a PNG that edgedeform wrote as a check output of ``role``."""
    from edgedeform.app.checks.images import read_png

    try:
        return read_png(path).metadata.get("role") == METADATA_ROLE[role]
    except EdgeDeformError:
        return False


def commit_outputs(
    plans: Sequence[Planned],
    protected: Sequence,
    extra: Sequence[tuple[Path, Callable[[Path], None], tuple[str, ...]]] = (),
    report: tuple[Path, Callable[[Path], None]] | None = None,
) -> None:
    """Write every output of a check run together, all or nothing, then remove stale files.

    Per case (``Planned``): ``-o`` gets the rendering; a failed case's diff folder gets
    ``NAME.actual.png`` (unless ``-o`` holds it and no separate diff folder was asked),
    ``NAME.diff.png`` and ``NAME.baseline.png``; with ``update`` a failed case's baseline (and
    reference mesh) are rewritten from this run. ``extra`` are (path, writer, extensions) files
    (the JUnit XML), ``report`` a (folder, writer) pair for the HTML report. Paths are recorded
    in each result. Only after all were renamed into place are the stale ``NAME.<role>.png`` of
    passing cases removed (those edgedeform marked as its own).
    """
    from edgedeform.core.output import Outputs

    updated = {Path(p.result.baseline) for p in plans if p.update and p.result.image_failed}
    updated |= {Path(p.result.reference) for p in plans if p.update and p.result.mesh_failed}
    keep = [p for p in protected if p is not None and Path(p) not in updated]
    stale: list[Path] = []
    with Outputs(keep) as out:
        moves: list[tuple[Path, Path]] = []
        for plan in plans:
            result, files = plan.result, plan.files
            if plan.output is not None and "render" in files:
                moves.append((out.add(plan.output, (".png",)), files["render"]))
                result.actual_image = str(plan.output)
            targets = diff_paths(result.name, plan.diff_folder)
            if result.status == "fail" and "render" in files:
                plan.diff_folder.mkdir(parents=True, exist_ok=True)
                for role, target in targets.items():
                    source = files["render" if role == "actual" else role]
                    if role == "actual" and plan.output is not None and \
                            plan.diff_folder == Path(plan.output).parent:  # fmt: skip
                        continue  # -o is the rendering
                    moves.append((out.add(target, (".png",)), source))
                    setattr(result, f"{role}_image", str(target))
            elif result.status == "pass":
                stale += [t for role, t in targets.items() if t.is_file() and is_ours(t, role)]
            if plan.update and result.image_failed:
                moves.append((out.add(result.baseline, (".png",)), files["render"]))
                result.updated.append(result.baseline)
            if plan.update and result.mesh_failed and "mesh" in files:
                moves.append((out.add(result.reference), files["mesh"]))
                result.updated.append(result.reference)
        for path, write, extensions in extra:
            moves.append((out.add(path, extensions), None))
            out.write(path, write)
        if report is not None:
            from edgedeform.app.checks.report import is_report

            out.write_folder(out.add_folder(report[0], is_report), report[1])
        for target, source in moves:
            if source is not None:
                out.write(target, lambda temp, s=source: shutil.copyfile(s, temp))
        out.commit()
    for path in stale:
        with contextlib.suppress(OSError):
            path.unlink()


def run_context() -> dict[str, str]:
    """What a report and a JUnit file say about the run: command, versions, machine, time."""
    import datetime
    import platform
    import shlex

    import numpy
    from edgedeform import __version__
    from vtkmodules.vtkCommonCore import vtkVersion  # not ``vtk``: that loads all 220 modules

    return {
        "command": "edgedeform " + shlex.join(sys.argv[1:]),
        "edgedeform": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "vtk": vtkVersion.GetVTKVersion(),
        "machine": f"{platform.node()} ({platform.platform()}, {os.cpu_count()} cores)",
        "hostname": platform.node(),
        "timestamp": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S"),
    }


def finish(
    plans: Sequence[Planned],
    protected: Sequence,
    *,
    suite: str,
    junit_xml: str | os.PathLike | None = None,
    report_dir: str | os.PathLike | None = None,
    context: dict[str, str] | None = None,
) -> None:
    """Commit a run's outputs (:func:`commit_outputs`) with its JUnit XML and HTML report."""
    from edgedeform.app.checks.junit import junit_xml as make_junit
    from edgedeform.app.checks.report import write_report

    context = run_context() if context is None else context
    results = [p.result for p in plans]
    extra = []
    if junit_xml is not None:
        # Written after the diff paths are known, so the XML names them.
        extra.append((Path(junit_xml),
                      lambda temp: temp.write_bytes(make_junit(results, suite, context)),
                      (".xml",)))  # fmt: skip
    report = None
    if report_dir is not None:
        shown = {k: v for k, v in context.items() if k != "hostname"}
        report = (Path(report_dir), lambda folder: write_report(folder, plans, shown))
    commit_outputs(plans, protected, extra, report)


def check_report_paths(junit_xml, report_dir, protected: Sequence) -> None:
    """Refuse a bad --junit-xml or --report before any work."""
    from edgedeform.app.checks.report import is_report
    from edgedeform.core.output import Outputs, check_output_path

    if junit_xml is not None:
        check_output_path(junit_xml, protected, (".xml",))
    if report_dir is not None:
        with Outputs(protected) as probe:  # checks the folder; its temporary one is removed
            probe.add_folder(report_dir, is_report)


def check_session(
    session_path: str | os.PathLike,
    baseline: str | os.PathLike | None,
    *,
    tolerance: ImageTolerance = DEFAULT_TOLERANCE,
    reference: str | os.PathLike | None = None,
    mesh_tolerance: float = MESH_TOLERANCE,
    camera: str | None = None,
    size: Sequence[int] | None = None,
    output: str | os.PathLike | None = None,
    diff_dir: str | os.PathLike | None = None,
    update_baselines: bool = False,
    junit_xml: str | os.PathLike | None = None,
    report_dir: str | os.PathLike | None = None,
    context: dict[str, str] | None = None,
) -> CheckResult:
    """Check one session and write its outputs (see :func:`evaluate`, :func:`finish`).

    Every output path is checked before any work, so a bad one leaves nothing behind.
    """
    from edgedeform.core.output import check_output_path
    from edgedeform.core.session import load_session

    session_path = Path(session_path)
    session = load_session(session_path)
    protected = [session.mesh, session_path, baseline, reference]
    folder = diff_folder_for(None if baseline is None else Path(baseline), session_path, output,
                             diff_dir)  # fmt: skip
    if output is not None:
        check_output_path(output, protected, (".png",))
    check_paths(list(diff_paths(session_path.stem, folder).values()), protected)
    check_report_paths(junit_xml, report_dir, protected)
    with tempfile.TemporaryDirectory(prefix="edgedeform-check-") as scratch:
        result, files = evaluate(
            session_path, baseline, scratch, tolerance=tolerance, reference=reference,
            mesh_tolerance=mesh_tolerance, camera=camera, size=size, keep_mesh=update_baselines,
        )  # fmt: skip
        plan = Planned(result, files, folder, None if output is None else Path(output),
                       update_baselines)  # fmt: skip
        finish([plan], protected, suite=session_path.resolve().parent.name or "check",
               junit_xml=junit_xml, report_dir=report_dir, context=context)  # fmt: skip
    return result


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
    tolerance = options["tolerance"]
    # No --baseline: the case's is the convention's NAME.png (absent with a reference: mesh-only).
    command = [sys.executable, "-m", "edgedeform.app.cli", "check", str(case.session),
               "--json", "--stage", str(options["stage"]),
               "--colour-threshold", repr(tolerance.colour),
               "--max-changed", repr(tolerance.changed), "--max-region", repr(tolerance.region),
               "--mesh-tolerance", repr(options["mesh_tolerance"])]  # fmt: skip
    if options.get("camera"):
        command += ["--camera", options["camera"]]
    if case.reference is not None:
        command += ["--reference-mesh", str(case.reference)]
    if options.get("update_baselines"):
        command += ["--update-baselines"]
    return command


def run_case_process(case: Case, options: dict, env: dict,
                     timeout: float | None) -> tuple[CheckResult, dict[str, Path]]:  # fmt: skip
    """Run one case in its own ``edgedeform check --json --stage`` process; never raises.
    Returns its result and the files it left in the stage folder."""
    start = time.perf_counter()
    tolerance = options["tolerance"]
    base = {"name": case.name, "colour": tolerance.colour, "max_changed": tolerance.changed,
            "max_region": tolerance.region,
            "mesh_tolerance": options["mesh_tolerance"]}  # fmt: skip
    try:
        done = subprocess.run(
            _case_command(case, options), capture_output=True, text=True, env=env,
            timeout=timeout, cwd=os.getcwd(),
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return CheckResult(**base, status="error", message=f"timed out after {timeout:g} s",
                           seconds=time.perf_counter() - start), {}  # fmt: skip
    except OSError as exc:
        return CheckResult(**base, status="error", message=f"could not start: {exc}",
                           seconds=time.perf_counter() - start), {}  # fmt: skip
    seconds = time.perf_counter() - start
    lines = done.stdout.strip().splitlines()
    if done.returncode in (0, 1) and lines:
        try:
            row = json.loads(lines[-1])
            result = CheckResult(**row["check"])
            result.seconds = seconds
            return result, {role: Path(p) for role, p in row.get("files", {}).items()}
        except (ValueError, TypeError, KeyError):
            pass
    stderr = [line for line in done.stderr.strip().splitlines() if line.strip()]
    if done.returncode < 0:
        message = f"crashed (signal {-done.returncode})"
    elif stderr:
        message = stderr[-1].removeprefix("edgedeform: error: ")
    else:
        message = f"exit status {done.returncode}"
    return CheckResult(**base, status="error", message=message, seconds=seconds), {}


def run_batch(
    folder: str | os.PathLike,
    *,
    stage: str | os.PathLike,
    jobs: int | None = None,
    tolerance: ImageTolerance = DEFAULT_TOLERANCE,
    mesh_tolerance: float = MESH_TOLERANCE,
    camera: str | None = None,
    timeout: float | None = None,
    update_baselines: bool = False,
    progress: Callable[[int, int, CheckResult], None] | None = None,
) -> list[tuple[CheckResult, dict[str, Path]]]:
    """Check every case of ``folder``, ``jobs`` processes at a time (default: all cores), each
    leaving its files in ``stage/NAME/`` (``app.checks.batch.run_check_batch`` commits them).

    Each case runs in its own process, so one that fails, raises or even crashes does not stop
    the others. Results come back in the cases' (sorted) order; ``progress(done, total,
    result)`` is called as each one finishes.
    """
    cases = batch_cases(folder)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(cases)))
    env = dict(os.environ)
    if jobs > 1:  # one process per core: keep each process to one thread
        for variable in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env.setdefault(variable, "1")
    results: dict[str, tuple] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {}
        for case in cases:
            (Path(stage) / case.name).mkdir()
            options = {"tolerance": tolerance, "mesh_tolerance": mesh_tolerance,
                       "camera": camera, "stage": Path(stage) / case.name,
                       "update_baselines": update_baselines}  # fmt: skip
            futures[pool.submit(run_case_process, case, options, env, timeout)] = case
        for future in as_completed(futures):
            pair = future.result()
            results[futures[future].name] = pair
            if progress is not None:
                progress(len(results), len(cases), pair[0])
    return [results[case.name] for case in cases]


def _number(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def summary_table(results: Sequence[CheckResult]) -> str:
    """A plain-text table of the results and a count line."""
    header = ("case", "result", "changed %", "area %", "max dist", "mean dist", "time", "note")
    rows = [
        (r.name, r.status.upper() if r.status != "pass" else "pass",
         _number(r.changed, ".4f"), _number(r.region, ".4f"), _number(r.max_distance, ".2e"),
         _number(r.mean_distance, ".2e"), f"{r.seconds:.1f} s",
         r.message or ("baseline updated" if r.updated else "")
         or (f"diff: {r.diff_image}" if r.diff_image else ""))
        for r in results
    ]  # fmt: skip
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    right = {2, 3, 4, 5, 6}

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
