"""``edgedeform compare``: the variants of the method on one set of constraints, against Open3D.

For one session (a mesh, a node count and constraints) every variant (``make_variants``) — the
paper's (edge collapse with its exact cost, equal 1/K weights, Euclidean blending), then every
combination of edge-collapse key points with the tie-break α or farthest-point nodes (Sumner),
equal or Sumner's weights, Euclidean or connectivity-aware ("graph") blending — is built at the
session's node count, given the same constraints, solved cold (``Deformer.deform``) and
measured with ``app.studies.quality``:

- against Open3D's ARAP on the full mesh with the same constraints: each variant's fixed key
  points' vertices held at rest and its moved ones at their targets (so one reference per set
  of key points), mean and max distance / bbox diagonal;
- against Open3D's ARAP with the *whole regions* constrained (every vertex of F at rest, every
  vertex of H at M p): the deformation the scenario asks for, the same for all variants;
- local distortion against the rest shape (edge length, ARAP energy, normal deviation, area).

The constraints come from the session's ``"scenario"`` object (``app.studies.scenarios``), or,
for a plain session, from its own key points (``regions_from_session``). Open3D's ARAP has no
stopping test:
it runs the given number of local/global iterations from the rest shape (by default 400 to 1600
by mesh size, ``default_arap_iterations``); the *drift* — the distance between the results after
N/2 and N iterations — says how far from converged it is.

"Best" variant (``pick_best``): the lowest d / d_min + a / a_min, d the mean distance to the
whole-regions ARAP reference (the one target all variants share) and a the mean ARAP energy,
each relative to the smallest in the case.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.app.studies import quality
from edgedeform.app.studies.scenarios import (
    Regions,
    apply_to_deformer,
    read_scenario_spec,
    regions_from_session,
    regions_from_spec,
)
from edgedeform.core.options import DEFAULT, PAPER, GraphOptions, is_paper, method_of

# Open3D's ARAP converges slowly (sub-linearly on twists and bends) and costs about n per
# iteration: by default a mesh of n vertices gets the most of ARAP_ITERATION_STEPS with
# n · N ≤ ARAP_WORK, at least the first (so 400 for the horse and the camel, 800 for the femur,
# 1600 for the lion, the bar and the cactus).
ARAP_ITERATION_STEPS = (400, 800, 1600)
ARAP_WORK = 1.0e7
QUICK_ARAP_ITERATIONS = 60


def variant_name(graph: GraphOptions) -> str:
    """``nodes/weights/blending``, nodes "collapse(α=0)" (the paper's exact cost), "collapse"
    (with the tie-break α) or "farthest"."""
    sampling, weights, blending, alpha = method_of(graph)
    nodes = "collapse(α=0)" if alpha == 0.0 else sampling
    return f"{nodes}/{weights}/{blending}"


def nodes_label(graph: GraphOptions) -> str:
    """The key-point set of a variant (variants that share it share their ARAP reference)."""
    return variant_name(graph).split("/")[0]


def make_variants(base: GraphOptions = DEFAULT) -> tuple[GraphOptions, ...]:
    """The paper's variant (``PAPER``), then every combination of {edge collapse with the default
    tie-break α, farthest-point} × {uniform, sumner} × {euclidean, graph}; nodes and K are
    ``base``'s (a session's graph), and so is α for farthest-point sampling (it does not use it),
    so the variant that is the session's own graph equals it and reuses its deformer; the
    paper's variant keeps the paper's exact collapse order too."""
    def variant(sampling: str, weights: str, blending: str, alpha: float) -> GraphOptions:
        return replace(base, sampling=sampling, weights=weights, blending=blending,
                       length_weight=alpha)  # fmt: skip

    paper = replace(PAPER, nodes=base.nodes, k=base.k)
    return (paper,) + tuple(
        variant(s, w, b, DEFAULT.length_weight if s == "collapse" else base.length_weight)
        for s in ("collapse", "farthest")
        for w in ("uniform", "sumner")
        for b in ("euclidean", "graph")
    )


@dataclass
class VariantRun:
    """One variant's deformer, result (clean vertex order) and per-vertex ARAP energy."""

    variant: GraphOptions
    deformer: Any
    points: np.ndarray | None
    energy: np.ndarray | None
    row: dict[str, Any]


@dataclass
class CaseResult:
    """Everything ``compare`` measured on one session: a JSON-able summary and the meshes."""

    summary: dict[str, Any]
    rest: Any  # PolyData of the clean rest mesh
    runs: list[VariantRun]
    view: str
    up: str

    @property
    def paper(self) -> VariantRun | None:
        return next((r for r in self.runs if is_paper(r.variant) and r.points is not None), None)

    @property
    def best(self) -> VariantRun | None:
        name = self.summary.get("best")
        return next((r for r in self.runs if variant_name(r.variant) == name), None)


def _log_default(message: str) -> None:
    print(message, flush=True)


def default_arap_iterations(n_vertices: int) -> int:
    """Iterations of the Open3D reference for a mesh of ``n_vertices`` (see ARAP_WORK)."""
    fitting = [n for n in ARAP_ITERATION_STEPS if n * n_vertices <= ARAP_WORK]
    return max(fitting, default=ARAP_ITERATION_STEPS[0])


def _arap(tri, ids, positions, iterations: int, drift: bool) -> tuple[np.ndarray, dict]:
    start = time.perf_counter()
    result = quality.arap_reference(tri.vertices, tri.faces, ids, positions, iterations)
    info: dict[str, Any] = {
        "constrained_vertices": int(len(ids)),
        "iterations": int(iterations),
        "seconds": round(time.perf_counter() - start, 2),
    }
    if drift and iterations >= 2:
        half = quality.arap_reference(tri.vertices, tri.faces, ids, positions, iterations // 2)
        moved = quality.reference_distance(result, half, tri.bbox_diagonal)
        info["drift_mean"], info["drift_max"] = moved["mean"], moved["max"]
    return result, info


def _distance(run: VariantRun) -> float:
    """Mean distance to the whole-regions reference (to the variant's own one without it)."""
    row = run.row
    return (row["regions"] if "regions" in row else row["reference"])["mean"]


def pick_best(runs: Sequence[VariantRun]) -> VariantRun | None:
    """The variant that is both closest to the reference and least distorted.

    score = d / d_min + a / a_min, d the mean distance to the whole-regions ARAP reference, a the
    mean ARAP energy, each divided by the smallest value among the variants of the case (so
    both count equally); the lowest score wins, ties go to the smaller d. Distance alone is not
    enough: a kinked result can lie as close to the reference on average as a smooth one (the
    twisted bar).
    """
    done = [r for r in runs if r.points is not None]
    if not done:
        return None
    tiny = 1e-300
    d_min = max(min(_distance(r) for r in done), tiny)
    a_min = max(min(r.row["distortion"]["arap_mean"] for r in done), tiny)

    def score(run: VariantRun) -> tuple[float, float]:
        d, a = _distance(run), run.row["distortion"]["arap_mean"]
        return round(d / d_min + a / a_min, 9), d

    return min(done, key=score)


def compare_session(
    session_path: str | os.PathLike,
    *,
    arap_iterations: int | None = None,
    drift: bool = True,
    region_reference: bool = True,
    variants: Sequence[GraphOptions] | None = None,
    log: Callable[[str], None] = _log_default,
) -> CaseResult:
    """Run every variant (``make_variants`` of the session's graph, or ``variants``: graph
    options) on the session's constraints and measure it (see the module)."""
    import pyvista as pv
    from edgedeform.core import Deformer
    from edgedeform.core.errors import EdgeDeformError
    from edgedeform.core.session import build_deformer, load_session

    session_path = Path(session_path)
    session = load_session(session_path)
    if variants is None:
        variants = make_variants(session.graph)
    spec = read_scenario_spec(session_path)
    base = build_deformer(session)  # checks the mesh (hash, ids) and gives the plain regions
    mesh = base.mesh
    if spec is not None:
        regions: Regions = regions_from_spec(
            spec, np.asarray(mesh.points, float), session_path.parent
        )
    else:
        regions = regions_from_session(base)
        spec = {"name": session_path.stem, "title": session_path.stem, "view": "iso", "up": "z"}
    tri = base.tri
    diagonal = tri.bbox_diagonal
    rest = tri.vertices
    if arap_iterations is None:
        arap_iterations = default_arap_iterations(len(rest))
    log(
        f"{spec['name']}: {Path(session.mesh).name}, {len(rest)} vertices, "
        f"{session.graph.nodes} nodes; "
        f"fixed region {int(regions.fixed.sum())} points, handle {int(regions.handle.sum())}"
    )
    references: dict[str, dict[str, Any]] = {}
    reference_points: dict[str, np.ndarray] = {}
    runs: list[VariantRun] = []
    for variant in variants:
        start = time.perf_counter()
        deformer = base if base.graph_options == variant else Deformer(
            mesh, variant, session.solver)  # fmt: skip
        build_s = time.perf_counter() - start
        n_fixed, n_moved = apply_to_deformer(deformer, regions)
        name = variant_name(variant)
        sampling, weights, blending, alpha = method_of(variant)
        row: dict[str, Any] = {
            "variant": name, "sampling": sampling, "weights": weights,
            "blending": blending, "length_weight": alpha, "paper": is_paper(variant),
            "fixed_nodes": n_fixed, "moved_nodes": n_moved, "build_s": round(build_s, 2),
        }  # fmt: skip
        if n_moved == 0:
            row["error"] = "no key point lies in the handle region"
            log(f"  {name:32s} skipped: {row['error']}")
            runs.append(VariantRun(variant, deformer, None, None, row))
            continue
        try:
            result = deformer.deform()
        except EdgeDeformError as exc:
            row["error"] = str(exc)
            log(f"  {name:32s} failed: {exc}")
            runs.append(VariantRun(variant, deformer, None, None, row))
            continue
        stats = deformer.stats
        points = quality.clean_points(deformer, np.asarray(result.points, dtype=np.float64))
        key = nodes_label(variant)
        if key not in references:
            ids, positions = quality.keypoint_constraints(deformer)
            log(f"  Open3D ARAP, {key} key points ({len(ids)} constrained) …")
            # The drift (convergence) is measured on the first reference only: it costs half
            # a reference again and is much the same for every set of key points.
            ref, info = _arap(tri, ids, positions, arap_iterations, drift and not references)
            info["distortion"], _ = quality.distortion(rest, ref, tri.faces)
            references[key] = info
            reference_points[key] = ref
        summary, energy = quality.distortion(rest, points, tri.faces)
        row.update(
            iterations=stats.iterations, stop_reason=stats.stop_reason,
            solve_ms=round(stats.solve_ms, 1), blend_ms=round(stats.blend_ms, 1),
            reference=quality.reference_distance(points, reference_points[key], diagonal),
            distortion=summary,
        )  # fmt: skip
        runs.append(VariantRun(variant, deformer, points, energy, row))
        log(
            f"  {name:32s} {n_fixed:3d} fixed {n_moved:3d} moved  vs ARAP "
            f"{100 * row['reference']['mean']:.2f}% / {100 * row['reference']['max']:.2f}%  "
            f"edge p95 {100 * summary['edge_p95']:.2f}%  "
            f"ARAP energy {100 * summary['arap_mean']:.2f}%"
        )
    if region_reference:
        ids, positions = regions.arap_constraints(tri)
        log(f"  Open3D ARAP, whole regions ({len(ids)} constrained) …")
        ref, info = _arap(tri, ids, positions, arap_iterations, drift=False)
        info["distortion"], _ = quality.distortion(rest, ref, tri.faces)
        references["regions"] = info
        for run in runs:
            if run.points is not None:
                run.row["regions"] = quality.reference_distance(run.points, ref, diagonal)
    best = pick_best(runs)
    summary = {
        "name": spec["name"],
        "title": spec.get("title", spec["name"]),
        "session": str(session_path),
        "mesh": Path(session.mesh).name,
        "vertices": int(len(rest)),
        "faces": int(len(tri.faces)),
        "nodes": int(session.graph.nodes),
        "k": int(session.graph.k),
        "fixed_points": int(regions.fixed.sum()),
        "handle_points": int(regions.handle.sum()),
        "bbox_diagonal": diagonal,
        "arap_iterations": int(arap_iterations),
        "references": references,
        "variants": [r.row for r in runs],
        "best": variant_name(best.variant) if best else None,
    }
    rest_mesh = pv.PolyData.from_regular_faces(rest, tri.faces)
    return CaseResult(summary, rest_mesh, runs, spec.get("view", "iso"), spec.get("up", "z"))


# -- output -----------------------------------------------------------------------------------


def pct(value: float | None, digits: int = 2, signed: bool = False) -> str:
    if value is None:
        return "–"
    return f"{100 * value:+.{digits}f}" if signed else f"{100 * value:.{digits}f}"


TABLE_HEADER = (
    "| variant | fixed / moved nodes | vs ARAP mean % | vs ARAP max % | vs regions mean % "
    "| edge mean % | edge p95 % | ARAP energy mean % | ARAP energy p95 % | normal mean ° "
    "| normal p95 ° | area Δ % | solve ms |"
)
TABLE_RULE = "|---|---|---|---|---|---|---|---|---|---|---|---|---|"


def _distortion_cells(d: dict[str, float]) -> list[str]:
    return [
        pct(d["edge_mean"]), pct(d["edge_p95"]), pct(d["arap_mean"]), pct(d["arap_p95"]),
        f"{d['normal_mean_deg']:.2f}", f"{d['normal_p95_deg']:.2f}",
        pct(d["area_change"], signed=True),
    ]  # fmt: skip


def markdown_table(summary: dict[str, Any]) -> str:
    """The case's table: one row per variant (the paper's in bold, the best marked), then the
    Open3D references' own distortion."""
    lines = [TABLE_HEADER, TABLE_RULE]
    for row in summary["variants"]:
        name = f"`{row['variant']}`"
        if row["paper"]:
            name = f"**{name}** (paper)"
        if row["variant"] == summary["best"]:
            name += " ★"
        nodes = f"{row['fixed_nodes']} / {row['moved_nodes']}"
        if "error" in row:
            lines.append(f"| {name} | {nodes} | {row['error']} |" + " |" * 10)
            continue
        regions = row.get("regions", {}).get("mean")
        cells = [
            name, nodes, pct(row["reference"]["mean"]), pct(row["reference"]["max"]),
            pct(regions), *_distortion_cells(row["distortion"]), f"{row['solve_ms']:.0f}",
        ]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    labels = {"regions": "Open3D ARAP, whole regions"}
    for key, info in summary["references"].items():
        drift = ""
        if "drift_mean" in info:
            drift = f" (drift {pct(info['drift_mean'], 3)} / {pct(info['drift_max'], 2)})"
        cells = [
            f"*{labels.get(key, f'Open3D ARAP, {key} key points')}*{drift}",
            f"{info['constrained_vertices']} vertices",
            "0" if key != "regions" else "–", "0" if key != "regions" else "–",
            "0" if key == "regions" else "–", *_distortion_cells(info["distortion"]),
            f"{1000 * info['seconds']:.0f}",
        ]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def text_table(summary: dict[str, Any]) -> str:
    """A plain-text table for the terminal."""
    head = (
        f"{'variant':34s} {'fix/mov':>8s} {'vsARAP%':>8s} {'max%':>7s} {'region%':>8s} "
        f"{'edge%':>6s} {'e95%':>6s} {'arap%':>6s} {'a95%':>6s} {'nrm°':>6s} {'n95°':>6s} "
        f"{'area%':>7s} {'ms':>6s}"
    )
    lines = [f"{summary['title']} — {summary['mesh']}, {summary['vertices']} vertices", head]
    for row in summary["variants"]:
        mark = (" P" if row["paper"] else "") + (" *" if row["variant"] == summary["best"] else "")
        label = f"{row['variant']}{mark}"
        nodes = f"{row['fixed_nodes']}/{row['moved_nodes']}"
        if "error" in row:
            lines.append(f"{label:34s} {nodes:>8s} {row['error']}")
            continue
        d = row["distortion"]
        regions = row.get("regions", {}).get("mean")
        lines.append(
            f"{label:34s} {nodes:>8s} {pct(row['reference']['mean']):>8s} "
            f"{pct(row['reference']['max']):>7s} {pct(regions):>8s} {pct(d['edge_mean']):>6s} "
            f"{pct(d['edge_p95']):>6s} {pct(d['arap_mean']):>6s} {pct(d['arap_p95']):>6s} "
            f"{d['normal_mean_deg']:6.2f} {d['normal_p95_deg']:6.2f} "
            f"{pct(d['area_change'], signed=True):>7s} {row['solve_ms']:6.0f}"
        )
    for key, info in summary["references"].items():
        d = info["distortion"]
        drift = f" drift {pct(info.get('drift_mean'), 3)}%" if "drift_mean" in info else ""
        lines.append(
            f"{'ARAP ' + key:34s} {info['constrained_vertices']:>8d} {'':>8s} {'':>7s} {'':>8s} "
            f"{pct(d['edge_mean']):>6s} {pct(d['edge_p95']):>6s} {pct(d['arap_mean']):>6s} "
            f"{pct(d['arap_p95']):>6s} {d['normal_mean_deg']:6.2f} {d['normal_p95_deg']:6.2f} "
            f"{pct(d['area_change'], signed=True):>7s} {1000 * info['seconds']:6.0f}{drift}"
        )
    lines.append(
        "P = the paper's variant, * = best (lowest d/d_min + a/a_min: distance to the "
        "whole-regions ARAP, ARAP energy)"
    )
    return "\n".join(lines)


def write_json(summary: dict[str, Any], path: str | os.PathLike) -> Path:
    from edgedeform.core.output import write_text

    return write_text(Path(path), json.dumps(summary, indent=2) + "\n")


# -- figure -----------------------------------------------------------------------------------

FIGURE_SIZE = (900, 300)
COLORMAP = "viridis"


def study_camera(bounds, view: str, up: str, aspect: float):
    from edgedeform.app.render import camera_for_bounds

    position, focal, view_up = camera_for_bounds(bounds, view, aspect=aspect)
    if up != "z" and view != "top":
        view_up = tuple(float(v) for v in np.eye(3)["xyz".index(up)])
    return position, focal, view_up


def write_figure(case: CaseResult, path: str | os.PathLike, size=FIGURE_SIZE,
                 write=None) -> Path | None:  # fmt: skip
    """Rest / paper variant / best variant side by side, the variants coloured by the per-vertex
    ARAP energy a_i (one colour scale for both, 0 … the larger 95th percentile). Each title gives
    the mean distance to the whole-regions ARAP reference and the mean a_i, in %. Written
    atomically — by ``write(path, writer)`` when given (``Outputs.write``, so the figure goes
    with a command's other outputs, all or none); None when no variant ran."""
    import pyvista as pv
    from edgedeform.app.render import BACKGROUND, SURFACE_COLOR, VIEW_ANGLE_DEG
    from edgedeform.core.output import write_atomically

    paper, best = case.paper, case.best
    shown = [r for r in (paper, best) if r is not None]
    if not shown:
        return None
    if paper is not None and best is not None and paper.variant == best.variant:
        shown = [paper]
    path = Path(path)
    width, height = (int(v) for v in size)
    panels = 1 + len(shown)
    rest = case.rest
    all_points = np.vstack([rest.points] + [r.points for r in shown])
    bounds = np.ravel(np.column_stack([all_points.min(axis=0), all_points.max(axis=0)]))
    top = max(float(np.percentile(r.energy, 95)) for r in shown)
    clim = (0.0, top if top > 0 else 1.0)
    camera = study_camera(bounds, case.view, case.up, aspect=(width / panels) / height)
    plotter = pv.Plotter(
        off_screen=True, window_size=[width, height], shape=(1, panels),
        lighting="light kit", theme=pv.themes.Theme(), border=False,
    )  # fmt: skip
    try:
        titles = ["rest"]
        meshes: list[tuple[Any, np.ndarray | None]] = [(rest.copy(), None)]
        for run in shown:
            label = "paper" if is_paper(run.variant) else "best"
            if run is best and run is paper:
                label = "paper = best"
            mean = _distance(run)
            energy = run.row["distortion"]["arap_mean"]
            titles.append(
                f"{label}: {variant_name(run.variant).replace('α', 'alpha')}\n"
                f"distance {100 * mean:.2f}%, energy {100 * energy:.1f}%"
            )
            meshes.append((pv.PolyData.from_regular_faces(run.points, rest.regular_faces),
                           run.energy))  # fmt: skip
        for index, ((mesh, scalars), title) in enumerate(zip(meshes, titles, strict=True)):
            plotter.subplot(0, index)
            plotter.set_background(BACKGROUND)
            kwargs: dict[str, Any] = dict(
                smooth_shading=True, ambient=0.15, diffuse=0.8, specular=0.2,
                specular_power=20.0, show_scalar_bar=False,
            )  # fmt: skip
            if scalars is None:
                plotter.add_mesh(mesh, color=SURFACE_COLOR, **kwargs)
            else:
                mesh.point_data["ARAP energy"] = scalars
                plotter.add_mesh(mesh, scalars="ARAP energy", cmap=COLORMAP, clim=clim, **kwargs)
            plotter.add_text(title, position=(0.02, 0.87), viewport=True, font_size=6,
                             color="black")  # fmt: skip
            plotter.camera_position = camera
            plotter.camera.view_angle = VIEW_ANGLE_DEG
            plotter.reset_camera_clipping_range()
        plotter.subplot(0, 0)  # the bar of the last mesh's colours, beside the rest shape
        plotter.add_scalar_bar(
            title="a_i", n_labels=3, fmt="%.2f", color="black", vertical=True,
            position_x=0.03, position_y=0.08, width=0.07, height=0.45, title_font_size=9,
            label_font_size=8,
        )  # fmt: skip
        if write is None:
            path.parent.mkdir(parents=True, exist_ok=True)
        (write or write_atomically)(path, lambda temp: plotter.screenshot(str(temp),
                                                                          return_img=False))
    finally:
        plotter.close()
    return path
