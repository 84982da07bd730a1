"""``edgedeform compare --poses``: reconstruct captured poses from a few handles, against ARAP.

Protocol (issue 12). Given a rest mesh and pose meshes with the same points in the same order
(same connectivity), N handle vertices are picked on the rest mesh by farthest-point sampling
(``pose_handles``: the first one drawn by the seed, each next one the vertex farthest from those
chosen), the same set for every method. Each method sends the handles to their pose positions
and deforms the rest mesh; the error of every vertex j of the clean mesh against the pose q::

    e_j = ‖p'_j − q_j‖ / D,   D = diagonal of the rest bounding box

is reported as mean, 95th percentile and max, with the set-up time (graph or factorisation),
the solve time, iterations and the stop reason. Methods:

- our variants (``PoseVariant``: settings of ``core.options`` over the defaults), each solved
  cold (``Deformer.deform``); a handle that is a key point is held exactly, any other softly
  (E_con, ``core.handles``);
- libigl's ARAP (``igl.arap_precomputation`` / ``igl.arap_solve``, spokes-and-rims energy, hard
  handles, from the rest shape), at each of ``ARAP_ITERATIONS``;
- Open3D's ARAP (``TriangleMesh.deform_as_rigid_as_possible``, spokes energy, hard handles), at
  the same iteration counts (its set-up is inside its solve time);
- a thin-plate-spline warp of the handle displacements (``thin_plate_spline``, scipy's
  ``RBFInterpolator``): the smooth interpolant that knows nothing of the surface.

``anchor_verdict`` compares our first variant with the best of these anchors: the ratios of the
mean and p95 errors and libigl's solve time (its most iterations) over ours.

A figure per pose shows rest, truth, our first variant and the best ARAP, coloured by e_j.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ARAP_ITERATIONS = (10, 100)
DEFAULT_HANDLES = 32

# The training sets (``--pose-set NAME``): (rest mesh, glob of its poses) under SHARED_MESHES.
POSE_SETS: dict[str, tuple[str, str]] = {
    "horse-poses": ("horse_deftransfer_reference_8431v.obj", "poses/horse_deftransfer_pose_*.obj"),
    "horse-gallop": ("poses/horse-gallop/horse-gallop_ref.obj", "poses/horse-gallop/*_0*.obj"),
    "cat-poses": ("poses/cat-poses/cat-poses_ref.obj", "poses/cat-poses/cat-poses_0*.obj"),
    "elephant-poses": (
        "poses/elephant-poses/elephant-poses_ref.obj", "poses/elephant-poses/elephant-poses_0*.obj"
    ),
}  # fmt: skip


def pose_set(name: str) -> tuple[Path, list[Path]] | None:
    """(rest mesh, pose meshes) of a training set of ``POSE_SETS``, or None when absent."""
    from edgedeform.app.paths import SHARED_MESHES

    rest, pattern = POSE_SETS[name]
    rest_path = SHARED_MESHES / rest
    poses = sorted(SHARED_MESHES.glob(pattern))
    if not rest_path.is_file() or not poses:
        return None
    return rest_path, poses


@dataclass(frozen=True)
class PoseVariant:
    """One of our configurations: a label and settings (``core.options.SETTINGS`` names) that
    override the defaults. ``PoseVariant("defaults")`` is the default settings."""

    label: str
    settings: dict[str, Any] = field(default_factory=dict)

    def options(self) -> dict[str, Any]:
        """Every graph and solver setting (the defaults of ``core.options`` overridden)."""
        from edgedeform.core.options import GraphOptions, SolverOptions, settings_of

        graph = {s.name for s in settings_of("graph")}
        chosen = GraphOptions.from_dict({k: v for k, v in self.settings.items() if k in graph})
        solver = SolverOptions.from_dict(
            {k: v for k, v in self.settings.items() if k not in graph}
        )
        return {**chosen.to_dict(), **solver.to_dict()}


def parse_variant(text: str) -> PoseVariant:
    """``"defaults"``, a preset's name (``core.options.PRESETS``: ``"paper"``) or
    ``"nodes=800,k=8"`` (setting names of ``core.options``) → a variant."""
    from edgedeform.core.errors import SettingError
    from edgedeform.core.options import PRESETS, SETTINGS

    text = text.strip()
    if text in ("", "defaults"):
        return PoseVariant("defaults")
    if text in PRESETS:
        return PoseVariant(text, PRESETS[text].to_dict())
    settings: dict[str, Any] = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in SETTINGS:
            raise SettingError(
                f"variant {text!r}: expected NAME=VALUE with NAME one of {', '.join(SETTINGS)}."
            )
        setting = SETTINGS[name]
        raw: Any = value.strip()
        if setting.kind is not str:
            try:
                raw = float(raw)
            except ValueError:
                raise SettingError(f'variant {text!r}: "{name}" must be a number.') from None
        settings[name] = setting.check(raw, f"variant {text!r}")
    return PoseVariant(text, settings)


def pose_handles(vertices: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """(count,) vertex indices of a farthest-point sample, in the order chosen.

    The first vertex is drawn by ``numpy.random.default_rng(seed)``; each next one maximises
    the Euclidean distance to those already chosen (``core.meshops.farthest_points``).
    """
    from edgedeform.core.meshops import farthest_points

    start = int(np.random.default_rng(seed).integers(len(vertices)))
    return farthest_points(vertices, count, start)


def vertex_errors(deformed: np.ndarray, truth: np.ndarray, diagonal: float) -> np.ndarray:
    """e_j = ‖p'_j − q_j‖ / D (n,)."""
    return np.linalg.norm(np.asarray(deformed, float) - np.asarray(truth, float), axis=1) / diagonal


def error_summary(errors: np.ndarray) -> dict[str, float]:
    """Mean, 95th percentile and max of e_j (fractions of D)."""
    return {
        "mean": float(errors.mean()),
        "p95": float(np.percentile(errors, 95)),
        "max": float(errors.max()),
    }


def load_poses(rest_path: str | os.PathLike, pose_paths: Sequence[str | os.PathLike]):
    """The rest PolyData and each pose's points (n_user, 3), checked to match the rest mesh."""
    import pyvista as pv
    from edgedeform.core.errors import MeshValidationError
    from edgedeform.core.intake import read_mesh

    rest = read_mesh(rest_path)
    poses = []
    for path in pose_paths:
        pose = read_mesh(path)
        if pose.n_points != rest.n_points or not np.array_equal(
            np.asarray(pose.faces), np.asarray(rest.faces)
        ):
            raise MeshValidationError(
                f"{Path(path).name} does not have the rest mesh's points and faces "
                f"({pose.n_points} points against {rest.n_points})."
            )
        poses.append(np.asarray(pose.points, dtype=np.float64))
    assert isinstance(rest, pv.PolyData)
    return rest, poses


@dataclass
class PoseProblem:
    """A pose set ready to solve: the rest mesh as read, its clean form and the poses' points."""

    mesh: Any  # pv.PolyData, the rest mesh as read
    tri: Any  # core.intake.TriMesh, its clean form (the solver's vertex order)
    poses: list[np.ndarray]  # each pose's points (n_user, 3), the file's order
    truths: list[np.ndarray]  # the same points in the clean order (compared with our results)


def prepared_poses(
    rest_path: str | os.PathLike, pose_paths: Sequence[str | os.PathLike]
) -> PoseProblem:
    """``load_poses`` and ``core.intake.prepare_mesh`` of the rest mesh, with each pose's points
    taken into the clean vertex order (the one set-up of every pose study)."""
    from edgedeform.core.intake import prepare_mesh

    mesh, poses = load_poses(rest_path, pose_paths)
    tri = prepare_mesh(mesh)
    return PoseProblem(mesh, tri, poses, [pose[tri.vertex_to_user] for pose in poses])


@dataclass
class PoseRun:
    """One method on one pose: its label, result (clean order), errors and a JSON-able row."""

    label: str
    points: np.ndarray
    errors: np.ndarray
    row: dict[str, Any]


def solve_ours(deformer, handles_user: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, dict]:
    from edgedeform.app.studies.quality import clean_points

    deformer.clear()
    deformer.move({int(v): t for v, t in zip(handles_user, targets, strict=True)})
    start = time.perf_counter()
    result = deformer.deform()
    total_ms = (time.perf_counter() - start) * 1e3
    stats = deformer.stats
    info = {
        "solve_ms": round(total_ms, 1),
        "iterations": int(stats.iterations),
        "stop_reason": stats.stop_reason,
    }
    return clean_points(deformer, np.asarray(result.points, dtype=np.float64)), info


def thin_plate_spline(rest: np.ndarray, handles: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Every vertex moved by the thin-plate spline of the handle displacements.

    d(x) = Σ_c a_c φ(‖x − x_c‖) + b·(1, x), φ(r) = r² log r, with d(x_c) = q_c − x_c at the
    handles and the side conditions Σ_c a_c = 0, Σ_c a_c x_c = 0 (scipy's ``RBFInterpolator``,
    ``kernel="thin_plate_spline"``, degree 1); returns (n, 3) rest + d(rest). An affine motion
    of the handles is reproduced exactly.
    """
    from scipy.interpolate import RBFInterpolator

    rest = np.asarray(rest, dtype=np.float64)
    warp = RBFInterpolator(rest[handles], np.asarray(targets, float) - rest[handles],
                           kernel="thin_plate_spline", degree=1)  # fmt: skip
    return rest + warp(rest)


class LibiglArap:
    """libigl's ARAP with hard handles, precomputed once for a handle set (spokes and rims)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, handles: np.ndarray) -> None:
        import igl

        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.handles = np.ascontiguousarray(handles, dtype=np.int32)
        start = time.perf_counter()
        self.data = igl.ARAPData()
        self.data.energy = igl.ARAP_ENERGY_TYPE_SPOKES_AND_RIMS
        igl.arap_precomputation(self.vertices, self.faces, 3, self.handles, self.data)
        self.setup_ms = (time.perf_counter() - start) * 1e3

    def solve(self, targets: np.ndarray, iterations: int, start: np.ndarray | None = None):
        """(n, 3) result of ``iterations`` local/global steps from ``start`` (the rest shape)."""
        import igl

        self.data.max_iter = int(iterations)
        initial = self.vertices if start is None else np.ascontiguousarray(start, np.float64)
        return np.asarray(
            igl.arap_solve(np.ascontiguousarray(targets, dtype=np.float64), self.data, initial)
        )


def compare_poses(
    rest_path: str | os.PathLike,
    pose_paths: Sequence[str | os.PathLike],
    *,
    variants: Sequence[PoseVariant] = (PoseVariant("defaults"),),
    handles: int = DEFAULT_HANDLES,
    seed: int = 0,
    arap_iterations: Sequence[int] = ARAP_ITERATIONS,
    libigl: bool = True,
    open3d: bool = True,
    tps: bool = True,
    log: Callable[[str], None] = lambda message: print(message, flush=True),
) -> dict[str, Any]:
    """Run the protocol of the module; returns a JSON-able summary plus, under ``"_runs"``, the
    meshes for the figures (a list per pose of ``PoseRun``) and ``"_rest"`` (clean rest mesh)."""
    import pyvista as pv
    from edgedeform.app.studies.quality import arap_reference
    from edgedeform.core import Deformer

    problem = prepared_poses(rest_path, pose_paths)
    mesh, tri, poses, truths = problem.mesh, problem.tri, problem.poses, problem.truths
    diagonal = tri.bbox_diagonal
    rest = tri.vertices
    chosen = pose_handles(rest, handles, seed)  # clean-mesh vertex ids
    chosen_user = tri.vertex_to_user[chosen]
    log(
        f"{Path(rest_path).name}: {len(rest)} vertices, {len(poses)} poses, "
        f"{len(chosen)} handles (seed {seed})"
    )
    methods: list[dict[str, Any]] = []
    runs: list[list[PoseRun]] = [[] for _ in poses]

    def record(label: str, kind: str, setup_ms: float, per_pose: list) -> None:
        rows = []
        for index, (points, info) in enumerate(per_pose):
            errors = vertex_errors(points, truths[index], diagonal)
            row = {"pose": Path(pose_paths[index]).name, **error_summary(errors), **info}
            rows.append(row)
            runs[index].append(PoseRun(label, points, errors, row))
        mean = float(np.mean([r["mean"] for r in rows]))
        solve = float(np.mean([r["solve_ms"] for r in rows]))
        methods.append({"label": label, "kind": kind, "setup_ms": round(setup_ms, 1),
                        "mean": mean, "solve_ms_mean": round(solve, 1), "poses": rows})  # fmt: skip
        stops = sorted({str(r.get("stop_reason", "")) for r in rows} - {""})
        log(
            f"  {label:34s} mean {100 * mean:.3f} %  p95 "
            f"{100 * np.mean([r['p95'] for r in rows]):.3f} %  max "
            f"{100 * np.mean([r['max'] for r in rows]):.2f} %  set-up {setup_ms:7.0f} ms  "
            f"solve {solve:7.1f} ms" + (f"  stops {', '.join(stops)}" if stops else "")
        )

    for variant in variants:
        start = time.perf_counter()
        deformer = Deformer(mesh, **variant.options())
        setup_ms = (time.perf_counter() - start) * 1e3
        # Untimed: a process's first solve also loads the compiled kernels (numba's cache;
        # 100–170 ms of a 75 ms solve on the horse), a one-off like libigl's own loading.
        solve_ours(deformer, chosen_user, poses[0][chosen_user])
        per_pose = [solve_ours(deformer, chosen_user, pose[chosen_user]) for pose in poses]
        for (_, info), _pose in zip(per_pose, poses, strict=True):
            info["nodes"] = deformer.n_nodes
        record(f"ours: {variant.label}", "ours", setup_ms, per_pose)
    identity = [(rest.copy(), {"solve_ms": 0.0}) for _ in poses]
    record("rest shape (no deformation)", "rest", 0.0, identity)
    if libigl:
        arap = LibiglArap(rest, tri.faces, chosen)
        for iterations in arap_iterations:
            per_pose = []
            for truth in truths:
                t = time.perf_counter()
                points = arap.solve(truth[chosen], iterations)
                info = {"solve_ms": round((time.perf_counter() - t) * 1e3, 1),
                        "iterations": int(iterations)}  # fmt: skip
                per_pose.append((points, info))
            record(f"libigl ARAP, {iterations} iterations", "libigl", arap.setup_ms, per_pose)
    if open3d:
        for iterations in arap_iterations:
            per_pose = []
            for truth in truths:
                t = time.perf_counter()
                points = arap_reference(rest, tri.faces, chosen, truth[chosen], iterations)
                info = {"solve_ms": round((time.perf_counter() - t) * 1e3, 1),
                        "iterations": int(iterations)}  # fmt: skip
                per_pose.append((points, info))
            record(f"Open3D ARAP, {iterations} iterations", "open3d", 0.0, per_pose)
    if tps:
        per_pose = []
        for truth in truths:
            t = time.perf_counter()
            points = thin_plate_spline(rest, chosen, truth[chosen])
            per_pose.append((points, {"solve_ms": round((time.perf_counter() - t) * 1e3, 1)}))
        record("thin-plate spline", "tps", 0.0, per_pose)
    return {
        "rest": Path(rest_path).name,
        "poses": [Path(p).name for p in pose_paths],
        "vertices": int(len(rest)),
        "handles": int(len(chosen)),
        "seed": int(seed),
        "handle_vertices": [int(v) for v in chosen_user],
        "bbox_diagonal": diagonal,
        "methods": methods,
        "_runs": runs,
        "_rest": pv.PolyData.from_regular_faces(rest, tri.faces),
        "_truths": truths,
    }


def anchor_verdict(summary: dict[str, Any]) -> dict[str, Any] | None:
    """Our first variant against the best anchor (ARAP or thin-plate spline, lowest mean error).

    ``mean_ratio`` = our mean / the best anchor's mean (the goal: ≤ 0.9), ``p95_ratio`` = our
    p95 / the lowest anchor p95 (goal ≤ 1), ``speedup`` = libigl's solve time at its most
    iterations / our cold solve (goal ≥ 20); each averaged over the poses first. None without
    an anchor.
    """
    methods = summary["methods"]
    ours = next((m for m in methods if m["kind"] == "ours"), None)
    anchors = [m for m in methods if m["kind"] in ("libigl", "open3d", "tps")]
    if ours is None or not anchors:
        return None

    def p95(m):
        return float(np.mean([r["p95"] for r in m["poses"]]))

    best = min(anchors, key=lambda m: m["mean"])
    best_p95 = min(anchors, key=p95)
    libigl = [m for m in methods if m["kind"] == "libigl"]
    verdict = {
        "ours": ours["label"], "best_anchor": best["label"],
        "mean_ratio": ours["mean"] / best["mean"],
        "best_p95_anchor": best_p95["label"], "p95_ratio": p95(ours) / p95(best_p95),
    }  # fmt: skip
    if libigl:
        verdict["speedup"] = libigl[-1]["solve_ms_mean"] / max(ours["solve_ms_mean"], 1e-9)
    return verdict


def verdict_line(summary: dict[str, Any]) -> str:
    """One sentence of ``anchor_verdict`` for the tables."""
    v = anchor_verdict(summary)
    if v is None:
        return ""
    speed = f"; libigl's solve / ours {v['speedup']:.1f}× (goal ≥ 20)" if "speedup" in v else ""
    return (
        f"{v['ours']} against the best anchor: mean {v['mean_ratio']:.2f}× {v['best_anchor']} "
        f"(goal ≤ 0.9), p95 {v['p95_ratio']:.2f}× {v['best_p95_anchor']} (goal ≤ 1){speed}."
    )


def public(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without the meshes (for JSON)."""
    return {k: v for k, v in summary.items() if not k.startswith("_")}


# -- output -----------------------------------------------------------------------------------


def text_table(summary: dict[str, Any]) -> str:
    """Plain text: one line per method, errors averaged over the poses."""
    lines = [
        f"{summary['rest']}: {summary['vertices']} vertices, {len(summary['poses'])} poses, "
        f"{summary['handles']} handles (seed {summary['seed']}); errors in % of the diagonal, "
        "mean over the poses",
        f"{'method':38s} {'mean%':>7s} {'p95%':>7s} {'max%':>7s} {'setup ms':>9s} "
        f"{'solve ms':>9s} {'iters':>6s}  stop",
    ]
    for m in summary["methods"]:
        rows = m["poses"]
        iters = [r["iterations"] for r in rows if "iterations" in r]
        stops = sorted({r["stop_reason"] for r in rows if "stop_reason" in r})
        lines.append(
            f"{m['label']:38s} {100 * m['mean']:7.3f} "
            f"{100 * np.mean([r['p95'] for r in rows]):7.3f} "
            f"{100 * np.mean([r['max'] for r in rows]):7.2f} {m['setup_ms']:9.0f} "
            f"{m['solve_ms_mean']:9.1f} {(f'{np.mean(iters):.1f}' if iters else '–'):>6s}  "
            + ", ".join(stops)
        )
    verdict = verdict_line(summary)
    return "\n".join(lines + ([verdict] if verdict else []))


def markdown_table(summary: dict[str, Any]) -> str:
    """Markdown: per method the errors averaged over the poses, then one column per pose."""
    names = summary["poses"]
    head = ("| method | mean % | p95 % | max % | set-up ms | solve ms | iterations | stop | "
            + " | ".join(f"{n.removesuffix('.obj')} mean %" for n in names) + " |")  # fmt: skip
    rule = "|" + "---|" * (8 + len(names))
    lines = [head, rule]
    for m in summary["methods"]:
        rows = m["poses"]
        iters = [r["iterations"] for r in rows if "iterations" in r]
        stops = sorted({r["stop_reason"] for r in rows if "stop_reason" in r})
        iter_cell = (f"{min(iters)}–{max(iters)}" if min(iters) != max(iters) else
                     str(iters[0])) if iters else "–"  # fmt: skip
        cells = [
            m["label"], f"{100 * m['mean']:.3f}", f"{100 * np.mean([r['p95'] for r in rows]):.3f}",
            f"{100 * np.mean([r['max'] for r in rows]):.2f}", f"{m['setup_ms']:.0f}",
            f"{m['solve_ms_mean']:.0f}", iter_cell, ", ".join(stops) or "–",
            *[f"{100 * r['mean']:.3f}" for r in rows],
        ]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_figures(
    summary: dict[str, Any], folder: str | os.PathLike, size=(1200, 330), prefix: str = "pose"
) -> list[Path]:
    """One figure per pose: rest, truth, our first variant, the best ARAP; the last two
    coloured by e_j in % (one scale, 0 … the larger 95th percentile). Written atomically."""
    import pyvista as pv
    from edgedeform.app.render import BACKGROUND, SURFACE_COLOR, VIEW_ANGLE_DEG
    from edgedeform.app.studies.comparison import study_camera
    from edgedeform.core.output import write_atomically

    rest = summary["_rest"]
    folder = Path(folder)
    written = []
    width, height = (int(v) for v in size)
    for index, pose_runs in enumerate(summary["_runs"]):
        ours = next(r for r in pose_runs if r.label.startswith("ours"))
        araps = [r for r in pose_runs if "ARAP" in r.label]
        shown = [ours] + ([min(araps, key=lambda r: r.row["mean"])] if araps else [])
        truth = summary["_truths"][index]
        all_points = np.vstack([rest.points, truth] + [r.points for r in shown])
        bounds = np.ravel(np.column_stack([all_points.min(axis=0), all_points.max(axis=0)]))
        panels = 2 + len(shown)
        top = max(float(np.percentile(r.errors, 95)) for r in shown) * 100
        camera = study_camera(bounds, "side", "y", aspect=(width / panels) / height)
        plotter = pv.Plotter(
            off_screen=True, window_size=[width, height], shape=(1, panels),
            lighting="light kit", theme=pv.themes.Theme(), border=False,
        )  # fmt: skip
        try:
            pose_name = summary["poses"][index]
            items = [("rest", rest.points, None), (f"truth: {pose_name}", truth, None)]
            items += [(f"{r.label}\nmean {100 * r.row['mean']:.2f}%, max {100 * r.row['max']:.1f}%",
                       r.points, 100 * r.errors) for r in shown]  # fmt: skip
            for panel, (title, points, scalars) in enumerate(items):
                plotter.subplot(0, panel)
                plotter.set_background(BACKGROUND)
                mesh = pv.PolyData.from_regular_faces(points, rest.regular_faces)
                kwargs: dict[str, Any] = dict(smooth_shading=True, ambient=0.15, diffuse=0.8,
                                              show_scalar_bar=False)  # fmt: skip
                if scalars is None:
                    plotter.add_mesh(mesh, color=SURFACE_COLOR, **kwargs)
                else:
                    mesh.point_data["error %"] = scalars
                    plotter.add_mesh(mesh, scalars="error %", cmap="viridis",
                                     clim=(0.0, top if top > 0 else 1.0), **kwargs)  # fmt: skip
                plotter.add_text(title, position=(0.02, 0.85), viewport=True, font_size=6,
                                 color="black")  # fmt: skip
                plotter.camera_position = camera
                plotter.camera.view_angle = VIEW_ANGLE_DEG
                plotter.reset_camera_clipping_range()
            plotter.subplot(0, panels - 1)
            plotter.add_scalar_bar(title="error %", n_labels=3, fmt="%.1f", color="black",
                                   vertical=True, position_x=0.85, position_y=0.08, width=0.07,
                                   height=0.45, title_font_size=9, label_font_size=8)  # fmt: skip
            path = folder / f"{prefix}-{index + 1:02d}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            shot = plotter.screenshot
            write_atomically(path, lambda temp, shot=shot: shot(str(temp), return_img=False))
            written.append(path)
        finally:
            plotter.close()
    return written
