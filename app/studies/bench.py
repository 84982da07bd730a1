"""The benchmark behind ``edgedeform bench`` (issue 4): speed and scale, side by side in one run.

What is measured, all in one process run on the same meshes and the same constraints:

1. **Per-drag update** — ``Deformer.move`` + warm-started ``solve`` + ``deformed_points`` (the
   blend of every vertex), the work of one mouse move, over a scripted drag: the paper's horse
   (48,485 vertices, or a generated bumpy torus of about that size when ``../shared/meshes`` is
   absent), 200 nodes, the default K, four fixed nodes (the lowest node of each quarter of the
   ground plan: the hooves) and one dragged node (the highest and foremost: the head), moved in
   equal steps by (0, 0.08, 0.06) of the bounding-box diagonal (forward and up).
2. **Open3D's ``deform_as_rigid_as_possible``** (max_iter = 10) on the full mesh with the same
   constraints (the constrained key points' vertices at the drag's final targets): the ratio of
   its time to our median update.
3. **Preprocessing** (intake, simplification to 200 nodes, K-nearest + weights, solver set-up)
   for meshes of about 10k, 50k, 200k and 1M vertices, each in a fresh process for its peak
   memory, and ``fast-simplification`` (Fast Quadric Mesh Simplification) reducing the same mesh
   to the same vertex count in another fresh process. Meshes: a bumpy torus generated at exactly
   10,000 and 1,000,000 vertices, the horse and the horse after one and two Loop subdivisions
   (193,934 and 775,730 vertices; real scan structure, built once into ``.cache/bench``).
4. **Graph size scaling**: the per-drag update for 100, 200, 500, 1000 and 2000 nodes on the
   horse.
5. **Solver internals**: iterations, factorisations and kept-factor steps per update, and the
   share of the update time in assembly (gradient and JᵀJ), factorisation, conjugate gradients
   with the kept factor, energy evaluations and blending.
6. **First-call latency of the compiled (numba) code**: a fresh process's first deformation of a
   small mesh with an empty on-disk cache (compilation) and with the cache filled (loading).

7. **The drags of issue 12** (first, ``--drags`` runs only these): the scripted drag at 200,
   1,000 and 2,000 nodes with every factorisation backend (``core.solver.pattern``: CHOLMOD's
   supernodal Cholesky, qdldl's LDLᵀ) side by side on the same deformer; the stretching drag
   (200 nodes, the nodes in the lowest fifth of the y range fixed, the head dragged up and
   forward in 60 steps of 0.36 % of the diagonal), with the solves stopped by the iteration
   limit counted; and libigl's ARAP as a warm drag (``arap_precomputation`` once, one
   local/global iteration per step from the last result) with the same vertices held.

Timings are wall-clock medians of one run on whatever else the machine is doing; ratios come from
the same run. ``--quick`` runs fewer steps, the two small preprocessing meshes and no
compilation-from-scratch measurement, in about a minute.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.app.paths import REPO, SHARED_MESHES
from edgedeform.core.options import GraphOptions

HORSE = "horse_gatech_cyberware_48485v.ply"
CACHE = REPO / ".cache" / "bench"

# The measurement: the paper's 200 nodes, the default K.
NODES = 200
K = GraphOptions().k
DRAG = np.array([0.0, 0.08, 0.06])  # of the bounding-box diagonal
GRAPH_SIZES = (100, 200, 500, 1000, 2000)
# The stretching drag (issue 12): the nodes in the lowest fifth of the height range fixed, the
# head dragged up and forward in steps of 0.36 % of the diagonal.
STRETCH_FIXED = 0.2
STRETCH_STEPS = 60
STRETCH_DRAG = STRETCH_STEPS * 0.0036 * DRAG / np.linalg.norm(DRAG)
# The backends side by side at these graph sizes (core.solver.pattern).
BACKEND_SIZES = (200, 1000, 2000)
ARAP_ITERATIONS = 10

# The targets (medians, this machine).
TARGETS = {
    "update_ms": 10.0,  # per-drag update, 48k vertices, 200 nodes
    "arap_ratio": 100.0,  # at least this many times faster than Open3D ARAP
    "update_1000_ms": 15.0,  # per-drag update with 1000 nodes (issue 12)
    "update_2000_ms": 40.0,  # per-drag update with 2000 nodes (issue 12; issue 4 had 60)
    "stretch_p95_ms": 10.0,  # stretching drag, 200 nodes, p95 (issue 12)
    "stretch_at_limit": 0,  # stretching drag: solves stopped by the iteration limit
    "simplify_50k_s": 1.0,  # 48,485 -> 200
    "simplify_1m_s": 20.0,  # 1M -> 200
    "fqmr_ratio": 3.0,  # simplification within this factor of fast-simplification
    "peak_1m_gib": 3.0,  # whole 1M preprocessing
    "cold_ms": 20.0,  # cold solve, 32 soft handles, 200 nodes (issue 20)
    "cold_libigl_ratio": 20.0,  # at least this many times faster than libigl's 100 iterations
    "build_776k_ratio": 1.5,  # collapse nodes / farthest nodes, CPU s, 776k horse (issue 20)
}

Echo = Callable[[str], None]


# -- machine ----------------------------------------------------------------------------------


def machine() -> dict[str, Any]:
    """CPU, cores, memory, load and library versions."""
    info: dict[str, Any] = {"platform": platform.platform(), "python": platform.python_version()}
    try:
        text = Path("/proc/cpuinfo").read_text()
        names = [line.split(":", 1)[1].strip() for line in text.splitlines()
                 if line.startswith("model name")]  # fmt: skip
        info["cpu"] = names[0] if names else platform.processor()
    except OSError:
        info["cpu"] = platform.processor()
    info["logical_cpus"] = os.cpu_count()
    try:
        info["usable_cpus"] = len(os.sched_getaffinity(0))
    except AttributeError:
        info["usable_cpus"] = os.cpu_count()
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                info["memory_gib"] = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    try:
        info["load_average_at_start"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    versions = {}
    for name in ("numpy", "scipy", "numba", "qdldl", "open3d", "pyvista", "fast_simplification"):
        try:
            from importlib.metadata import version

            versions[name] = version(name.replace("_", "-"))
        except Exception:  # noqa: BLE001 - a missing package is reported, not fatal
            versions[name] = None
    info["versions"] = versions
    return info


# -- meshes -----------------------------------------------------------------------------------


def bumpy_torus(n_vertices: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus grid of about ``n_vertices`` (exactly when it factors as b × 4b-ish) with
    deterministic bumps, two triangles per quad: a stand-in for a scan of that size."""
    n_minor = max(3, int(round(np.sqrt(n_vertices / 4.0))))
    while n_vertices % n_minor and n_minor > 3:
        n_minor -= 1
    if n_vertices % n_minor:
        n_minor = max(3, int(round(np.sqrt(n_vertices / 4.0))))
    n_major = max(3, int(round(n_vertices / n_minor)))
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 2.0 * np.pi, n_major, endpoint=False)
    v = np.linspace(0.0, 2.0 * np.pi, n_minor, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    bump = (0.04 * np.sin(7 * uu) * np.cos(5 * vv) + 0.02 * np.sin(23 * uu + 3 * vv)
            + 0.003 * rng.standard_normal(uu.shape))  # fmt: skip
    radius = 0.35 * (1.0 + bump)
    points = np.column_stack([
        ((1.0 + radius * np.cos(vv)) * np.cos(uu)).ravel(),
        ((1.0 + radius * np.cos(vv)) * np.sin(uu)).ravel(),
        (radius * np.sin(vv)).ravel(),
    ])  # fmt: skip
    i = np.arange(n_major)[:, None]
    j = np.arange(n_minor)[None, :]
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    faces = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return points, faces.astype(np.int64)


def _clean(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import pyvista as pv
    from edgedeform.core.intake import prepare_mesh

    tri = prepare_mesh(pv.PolyData.from_regular_faces(points, faces))
    return tri.vertices, tri.faces


def horse() -> tuple[np.ndarray, np.ndarray, str]:
    """The paper's horse (clean vertices, faces, label), or a torus of its size when absent."""
    path = SHARED_MESHES / HORSE
    if path.is_file():
        from edgedeform.core.intake import prepare_mesh, read_mesh

        tri = prepare_mesh(read_mesh(path))
        return tri.vertices, tri.faces, "horse"
    points, faces = bumpy_torus(48_485)
    return points, faces, "torus (horse absent)"


def subdivided_horse(levels: int) -> tuple[np.ndarray, np.ndarray, str] | None:
    """The horse after ``levels`` Loop subdivisions (cached in .cache/bench), or None."""
    if not (SHARED_MESHES / HORSE).is_file():
        return None
    cached = CACHE / f"horse_loop{levels}.npz"
    if cached.is_file():
        data = np.load(cached)
        return data["vertices"], data["faces"], f"horse, {levels}x Loop"
    import pyvista as pv

    vertices, faces, _ = horse()
    mesh = pv.PolyData.from_regular_faces(vertices, faces).subdivide(levels, "loop")
    vertices, faces = _clean(np.asarray(mesh.points), np.asarray(mesh.regular_faces))
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(cached, vertices=vertices, faces=faces)
    return vertices, faces, f"horse, {levels}x Loop"


def _polydata(vertices: np.ndarray, faces: np.ndarray):
    import pyvista as pv

    return pv.PolyData.from_regular_faces(np.asarray(vertices), np.asarray(faces))


# -- the scripted drag ------------------------------------------------------------------------


def drag_constraints(rest: np.ndarray) -> tuple[list[int], int]:
    """Node indices: the lowest node of each quarter of the ground plan (fixed) and the node
    highest and foremost (dragged)."""
    low, high = rest.min(axis=0), rest.max(axis=0)
    u = (rest - low) / np.where(high > low, high - low, 1.0)
    fixed: list[int] = []
    for qx in (False, True):
        for qy in (False, True):
            quarter = np.flatnonzero(((u[:, 0] > 0.5) == qx) & ((u[:, 1] > 0.5) == qy))
            if len(quarter):
                fixed.append(int(quarter[np.argmin(rest[quarter, 2])]))
    fixed = sorted(set(fixed))
    order = np.argsort(-(u[:, 1] + u[:, 2]), kind="stable")
    dragged = int(next(i for i in order if i not in fixed))
    return fixed, dragged


def stretch_constraints(rest: np.ndarray) -> tuple[list[int], int]:
    """The stretching drag's node indices: every node in the lowest ``STRETCH_FIXED`` of the
    range of y (the drag's forward axis; on the horse the hind quarters and hind legs, 65 of 200
    nodes, issue 12's set) fixed, and the head (dragged, as ``drag_constraints``)."""
    low, high = rest[:, 1].min(), rest[:, 1].max()
    fixed = np.flatnonzero(rest[:, 1] <= low + STRETCH_FIXED * (high - low))
    _, head = drag_constraints(rest)
    return [int(i) for i in fixed if i != head], head


def drag_benchmark(
    deformer,
    steps: int,
    constraints: Callable[[np.ndarray], tuple[list[int], int]] = drag_constraints,
    drag: np.ndarray = DRAG,
    backend: str | None = None,
) -> dict[str, Any]:
    """Time ``steps`` warm-started updates of a scripted drag on ``deformer``: the nodes of
    ``constraints(rest)`` fixed and dragged, the dragged one moved to ``drag`` (3,) times the
    bounding-box diagonal in equal steps; ``backend`` the factorisation (default: the
    solver's)."""
    from edgedeform.core.solver import SolveStats
    from edgedeform.core.solver.pattern import Factorisation

    solver = deformer.solver
    captured: list[SolveStats] = []
    plain_solve = solver.solve

    def recording_solve(*args, **kwargs):
        x, stats = plain_solve(*args, **kwargs)
        captured.append(stats)
        return x, stats

    rest = deformer.rest_positions
    fixed, dragged = constraints(rest)
    diagonal = deformer.tri.bbox_diagonal
    vid = int(deformer.node_vertex_ids[dragged])
    deformer.clear()
    deformer.fix([int(deformer.node_vertex_ids[i]) for i in fixed])
    deformer.move({vid: rest[dragged]})
    solver.factorisation = Factorisation(solver.pattern, backend)
    deformer.deformed_points()  # compiled code loaded, first factorisation's ordering done
    solver.solve = recording_solve
    update_ms, blend_ms = [], []
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        for step in range(1, steps + 1):
            target = rest[dragged] + drag * diagonal * step / steps
            start = time.perf_counter()
            deformer.move({vid: target})
            deformer.solve()
            deformer.deformed_points()
            update_ms.append((time.perf_counter() - start) * 1e3)
            blend_ms.append(deformer.stats.blend_ms)
    finally:
        solver.solve = plain_solve
    cpu_share = (time.process_time() - cpu) / (time.perf_counter() - wall)
    update = np.array(update_ms)
    solves = captured[-steps:]

    def per_update(field: str) -> np.ndarray:
        return np.array([getattr(s, field) for s in solves], dtype=np.float64)

    total = update.sum()
    shares = {
        "assembly": per_update("assembly_ms").sum() / total,
        "factorisation": per_update("factor_ms").sum() / total,
        "kept_factor_cg": per_update("cg_ms").sum() / total,
        "energy": per_update("energy_ms").sum() / total,
        "blend": float(np.sum(blend_ms)) / total,
    }
    shares["other"] = 1.0 - sum(shares.values())
    iterations = per_update("iterations")
    return {
        "vertices": int(len(deformer.tri.vertices)),
        "nodes": int(deformer.n_nodes),
        "k": int(deformer.graph_options.k),
        "steps": steps,
        "fixed_nodes": len(fixed),
        "dragged_nodes": 1,
        "backend": solver.factorisation.backend,
        "update_ms_median": float(np.median(update)),
        "update_ms_p95": float(np.percentile(update, 95)),
        "solve_ms_median": float(np.median(per_update("solve_ms"))),
        "blend_ms_median": float(np.median(blend_ms)),
        "iterations_median": float(np.median(iterations)),
        "iterations_max": int(iterations.max()),
        "factorisations_mean": float(per_update("factorisations").mean()),
        "kept_factor_steps_mean": float(per_update("kept_factor_steps").mean()),
        "cg_iterations_mean": float(per_update("cg_iterations").mean()),
        "stop_reasons": sorted({s.stop_reason for s in solves}),
        "at_iteration_limit": sum(s.stop_reason == "max-iterations" for s in solves),
        "cpu_share": round(float(cpu_share), 3),  # process CPU time / wall time (1: not shared)
        "time_shares": {key: round(float(value), 4) for key, value in shares.items()},
    }


COLD_HANDLES = 32
COLD_SEEDS = (0, 1, 2)


def cold_solve_benchmark(
    settings: dict[str, Any] | None = None,
    echo: Echo = print,
    libigl: bool = True,
    seeds: tuple[int, ...] = COLD_SEEDS,
    recurring: bool = False,
) -> dict[str, Any] | None:
    """Cold solves with 32 soft handles (issue 20): what ``deform``, batches and every pose
    comparison pay.

    The shared horse poses (``app.studies.poses``, 8,431 vertices), 200 nodes (``settings``
    over the defaults), 32 farthest-point handle vertices sent to their pose positions. Every
    solve has another handle set than the one before (seeds ``COLD_SEEDS`` in turn, five poses
    each). By default the solver's kept handle sets are dropped first, so each solve pays the
    soft-handle set-up as a new process (``deform``, a batch case) does: E_con's model and the
    sparsity pattern it changes, ``Deformer``'s ``_update_soft_handles``. ``recurring``: the
    sets are kept, so the handle sets seen before cost only their model (a pose comparison
    solving every pose with the same handles). Then the constraints and the linear initial
    guess, then
    Gauss–Newton (assembly, factorisations, kept-factor conjugate gradients, line-search
    energies), then the blend. Medians over the 15 solves (5 per seed), in ms; libigl's ARAP (100
    iterations, the same handles held) on the same poses for the ratio. None without the
    poses.
    """
    from edgedeform.app.studies.poses import LibiglArap, load_poses, pose_handles, pose_set
    from edgedeform.core.deformer import Deformer

    found = pose_set("horse-poses")
    if found is None:
        return None
    mesh, poses = load_poses(*found)
    settings = {"nodes": NODES, **(settings or {})}
    deformer = Deformer(mesh, **settings)
    tri = deformer.tri
    solver = deformer.solver
    captured: dict[str, Any] = {}
    plain_solve, plain_guess = solver.solve, solver.initial_guess

    def recording_solve(*args, **kwargs):
        x, stats = plain_solve(*args, **kwargs)
        captured["stats"] = stats
        return x, stats

    def timed_guess(*args, **kwargs):
        start = time.perf_counter()
        x = plain_guess(*args, **kwargs)
        captured["guess_ms"] = (time.perf_counter() - start) * 1e3
        return x

    handle_sets = {s: tri.vertex_to_user[pose_handles(tri.vertices, COLD_HANDLES, s)]
                   for s in seeds}  # fmt: skip
    rows = []
    solver.solve, solver.initial_guess = recording_solve, timed_guess
    try:
        for run in range(-1, len(poses) * len(seeds)):
            # run −1 loads the compiled code (with the last seed's set, so the first measured
            # solve's set is another); the next ones are measured
            pose = poses[max(run, 0) // len(seeds)]
            ids = handle_sets[seeds[run % len(seeds)]]
            deformer.clear()
            if not recurring:
                solver.forget_handle_sets()
            deformer.move({int(v): pose[v] for v in ids})
            start, cpu = time.perf_counter(), time.process_time()
            deformer._update_soft_handles()  # the new set's E_con model and pattern
            handles_ms = (time.perf_counter() - start) * 1e3
            deformer.solve(cold=True)
            solve_ms = (time.perf_counter() - start) * 1e3 - handles_ms
            deformer.deformed_points()
            total_ms = (time.perf_counter() - start) * 1e3
            cpu_ms = (time.process_time() - cpu) * 1e3  # this process's CPU time (all threads)
            stats = captured["stats"]
            if run < 0:
                continue
            rows.append({
                "total_ms": total_ms, "cpu_ms": cpu_ms, "soft_handles_ms": handles_ms,
                "initial_guess_ms": captured["guess_ms"], "gauss_newton_ms": stats.solve_ms,
                "other_ms": solve_ms - captured["guess_ms"] - stats.solve_ms,
                "blend_ms": deformer.stats.blend_ms, "assembly_ms": stats.assembly_ms,
                "factor_ms": stats.factor_ms, "cg_ms": stats.cg_ms, "energy_ms": stats.energy_ms,
                "iterations": stats.iterations, "factorisations": stats.factorisations,
                "kept_factor_steps": stats.kept_factor_steps, "stop": stats.stop_reason,
            })  # fmt: skip
    finally:
        solver.solve, solver.initial_guess = plain_solve, plain_guess
    numbers = [k for k, v in rows[0].items() if not isinstance(v, str)]
    result: dict[str, Any] = {
        "settings": settings, "recurring": recurring,
        "vertices": int(len(tri.vertices)), "nodes": deformer.n_nodes,
        "handles": COLD_HANDLES, "solves": len(rows),
        "median": {k: float(np.median([r[k] for r in rows])) for k in numbers},
        "max": {k: float(np.max([r[k] for r in rows])) for k in numbers},
        "stops": sorted({r["stop"] for r in rows}),
        "backend": solver.factorisation.backend,
        "pattern_unknowns": int(solver.pattern.n),
        "reduced_unknowns": int(solver.pattern.elimination.nk),
    }  # fmt: skip
    if libigl:
        times = []
        for seed in seeds[:1]:
            handles = pose_handles(tri.vertices, COLD_HANDLES, seed)
            arap = LibiglArap(tri.vertices, tri.faces, handles)
            for pose in poses:
                start = time.perf_counter()
                arap.solve(pose[tri.vertex_to_user][handles], 100)
                times.append((time.perf_counter() - start) * 1e3)
        result["libigl_100_ms_median"] = float(np.median(times))
        result["libigl_ratio"] = result["libigl_100_ms_median"] / result["median"]["total_ms"]
    echo(f"cold solves {settings}: median {result['median']['total_ms']:.1f} ms")
    return result


def _cold_report(rows: list[dict[str, Any]]) -> list[str]:
    """The cold solves as a table (medians over the solves, ms)."""
    header = ["settings", "total", "CPU", "soft handles", "initial guess", "Gauss–Newton",
              "(factor)", "(assembly)", "(CG)", "(energy)", "blend", "iterations med/max",
              "factorisations", "libigl 100 its", "libigl / ours"]  # fmt: skip
    table = []
    for r in rows:
        m, x = r["median"], r["max"]
        label = ",".join(f"{k}={v}" for k, v in r["settings"].items())
        label += " (handle sets seen before)" if r.get("recurring") else ""
        table.append([
            label, f"{m['total_ms']:.1f}", f"{m['cpu_ms']:.1f}", f"{m['soft_handles_ms']:.1f}",
            f"{m['initial_guess_ms']:.1f}", f"{m['gauss_newton_ms']:.1f}",
            f"{m['factor_ms']:.1f}", f"{m['assembly_ms']:.1f}", f"{m['cg_ms']:.1f}",
            f"{m['energy_ms']:.1f}", f"{m['blend_ms']:.2f}",
            f"{m['iterations']:.0f} / {x['iterations']:.0f}", f"{m['factorisations']:.0f}",
            # libigl runs once per bench (the headline row's): "–" in the other rows
            f"{r['libigl_100_ms_median']:.0f}" if "libigl_100_ms_median" in r else "–",
            f"{r['libigl_ratio']:.1f}x" if "libigl_ratio" in r else "–",
        ])  # fmt: skip
    first = rows[0]
    return [f"cold solves, {first['handles']} soft handles, horse poses ({first['vertices']:,} "
            f"vertices), a new handle set each unless seen before, {first['solves']} solves; "
            f"medians in ms "
            f"(CPU: this process's CPU time of the same span, the measure on a shared machine; "
            f"the parenthesised columns are parts of Gauss–Newton):",
            *columns(header, table)]  # fmt: skip


def libigl_drag_benchmark(
    deformer,
    steps: int,
    constraints: Callable[[np.ndarray], tuple[list[int], int]] = drag_constraints,
    drag: np.ndarray = DRAG,
) -> dict[str, Any]:
    """libigl's ARAP as a warm drag (``igl.arap_precomputation`` once, then per step one
    local/global iteration, ``arap_solve`` with max_iter = 1, from the last step's result) on the
    full mesh, the constrained nodes' vertices held as ``drag_benchmark`` holds them."""
    import igl

    rest = deformer.rest_positions
    fixed, dragged = constraints(rest)
    vertices = np.ascontiguousarray(deformer.tri.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(deformer.tri.faces, dtype=np.int64)
    ids = deformer.node_vertices[[*fixed, dragged]].astype(np.int32)
    data = igl.ARAPData()
    data.max_iter = 1
    start = time.perf_counter()
    igl.arap_precomputation(vertices, faces, 3, ids, data)
    precompute_ms = (time.perf_counter() - start) * 1e3
    handles = vertices[ids].copy()
    current = vertices.copy()
    times = []
    for step in range(1, steps + 1):
        handles[-1] = rest[dragged] + drag * deformer.tri.bbox_diagonal * step / steps
        start = time.perf_counter()
        current = igl.arap_solve(handles, data, current)
        times.append((time.perf_counter() - start) * 1e3)
    return {
        "vertices": int(len(vertices)),
        "constrained_vertices": int(len(ids)),
        "steps": steps,
        "precompute_ms": precompute_ms,
        "step_ms_median": float(np.median(times)),
        "step_ms_p95": float(np.percentile(times, 95)),
    }


def solver_benchmark(mesh, label: str, steps: int, echo: Echo) -> dict[str, Any]:
    """The drags of issue 12: the stretching drag at 200 nodes, the scripted drag at
    ``BACKEND_SIZES`` with every factorisation backend side by side, and libigl's warm ARAP drag
    step with the same constraints."""
    from edgedeform.core.deformer import Deformer
    from edgedeform.core.solver.pattern import available_backends

    out: dict[str, Any] = {"backends": list(available_backends())}
    echo(f"stretching drag, {NODES} nodes ...")
    deformer = Deformer(mesh, nodes=NODES, k=K)
    out["stretch"] = [
        {**drag_benchmark(deformer, STRETCH_STEPS, stretch_constraints, STRETCH_DRAG, b),
         "mesh": label}
        for b in available_backends()
    ]  # fmt: skip
    out["stretch_libigl"] = libigl_drag_benchmark(
        deformer, STRETCH_STEPS, stretch_constraints, STRETCH_DRAG
    )
    out["backend_sizes"] = []
    for nodes in BACKEND_SIZES:
        echo(f"factorisation backends side by side, {nodes} nodes ...")
        deformer = Deformer(mesh, nodes=nodes, k=K)
        for backend in available_backends():
            row = drag_benchmark(deformer, steps, backend=backend)
            row["mesh"] = label
            out["backend_sizes"].append(row)
    echo("libigl ARAP warm drag step ...")
    out["libigl"] = libigl_drag_benchmark(deformer, steps)
    return out


def arap_benchmark(deformer, repeats: int) -> dict[str, Any]:
    """Open3D's ARAP on the full mesh with the deformer's current key-point constraints."""
    import open3d as o3d
    from edgedeform.app.studies.quality import keypoint_constraints

    ids, positions = keypoint_constraints(deformer)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.ascontiguousarray(deformer.tri.vertices)),
        o3d.utility.Vector3iVector(np.ascontiguousarray(deformer.tri.faces, dtype=np.int32)),
    )
    handles = o3d.utility.IntVector(ids.astype(np.int32).tolist())
    targets = o3d.utility.Vector3dVector(np.ascontiguousarray(positions))
    times = []
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        for _ in range(repeats):
            start = time.perf_counter()
            mesh.deform_as_rigid_as_possible(handles, targets, max_iter=ARAP_ITERATIONS)
            times.append((time.perf_counter() - start) * 1e3)
    return {
        "max_iter": ARAP_ITERATIONS,
        "constrained_vertices": int(len(ids)),
        "repeats": repeats,
        "ms_median": float(np.median(times)),
    }


# -- preprocessing and fast-simplification, each in a fresh process --------------------------


def _peak_rss_mib() -> float:
    """Peak resident memory of this process's address space (VmHWM). Not ``ru_maxrss``: Linux
    carries that over from the parent through fork and exec, so a worker would report the
    benchmark process's own peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _current_rss_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return _peak_rss_mib()


def preprocess_worker(path: str, nodes: int, k: int) -> dict[str, Any]:
    """What ``Deformer`` does before the first drag, stage by stage (intake, the graph pipeline
    ``core.graph.build_graph``: simplification, K-nearest + weights; solver set-up), on the mesh
    saved at ``path``."""
    import open3d.core  # noqa: F401 - slow imports, done before the clock and the baseline
    import pyvista as pv  # noqa: F401
    from edgedeform.core.graph import build_graph
    from edgedeform.core.intake import prepare_mesh
    from edgedeform.core.options import GraphOptions, SolverOptions
    from edgedeform.core.solver import GraphSolver

    data = np.load(path)
    mesh = _polydata(data["vertices"], data["faces"])
    baseline = _current_rss_mib()
    times = {}
    start = time.perf_counter()
    tri = prepare_mesh(mesh)
    times["intake_s"] = time.perf_counter() - start
    graph = build_graph(tri, GraphOptions(nodes=nodes, k=k))
    times["simplify_s"] = graph.seconds["nodes_s"]
    times["skin_s"] = graph.seconds["skin_s"]
    solver = SolverOptions()
    start = time.perf_counter()
    GraphSolver(graph.rest_positions, graph.edges, tri.bbox_diagonal, solver)
    times["solver_setup_s"] = time.perf_counter() - start
    return {
        "vertices": int(len(tri.vertices)),
        "faces": int(len(tri.faces)),
        "nodes": int(graph.n_nodes),
        **times,
        "preprocess_s": times["simplify_s"] + times["skin_s"],
        "total_s": sum(times.values()),
        # single-threaded: below the wall time when descheduled
        "simplify_cpu_s": graph.seconds["nodes_cpu_s"],
        "baseline_rss_mib": baseline,
        "peak_rss_mib": _peak_rss_mib(),
    }


def fqmr_worker(path: str, nodes: int) -> dict[str, Any]:
    """fast-simplification reducing the mesh at ``path`` to about ``nodes`` vertices."""
    import fast_simplification

    data = np.load(path)
    vertices, faces = data["vertices"], data["faces"]
    baseline = _current_rss_mib()
    target_faces = int(round(nodes * len(faces) / len(vertices)))
    start, cpu = time.perf_counter(), time.process_time()
    points, _ = fast_simplification.simplify(vertices, faces, target_count=target_faces)
    seconds = time.perf_counter() - start
    return {
        "seconds": seconds,
        "cpu_s": time.process_time() - cpu,
        "vertices_out": int(len(points)),
        "baseline_rss_mib": baseline,
        "peak_rss_mib": _peak_rss_mib(),
    }


def first_call_worker() -> dict[str, Any]:
    """A fresh process deforms a small mesh twice (new ``Deformer`` each time): the first time
    numba compiles its functions or loads them from the on-disk cache, the second time they are
    ready; the difference is the one-time latency."""
    start = time.perf_counter()
    import open3d.core  # noqa: F401 - a slow import, not compiled code: kept out of the latency
    from edgedeform.core.deformer import Deformer

    imported = time.perf_counter()
    vertices, faces = bumpy_torus(2_000)

    def deform_once() -> float:
        begin = time.perf_counter()
        d = Deformer(_polydata(vertices, faces), nodes=50, k=K)
        fixed, dragged = drag_constraints(d.rest_positions)
        d.fix([int(d.node_vertex_ids[i]) for i in fixed])
        d.move({int(d.node_vertex_ids[dragged]): d.rest_positions[dragged] + 0.05})
        d.solve()
        d.deformed_points()
        d.deform()
        return time.perf_counter() - begin

    first = deform_once()
    second = deform_once()
    return {
        "import_s": imported - start,
        "first_deformation_s": first,
        "second_deformation_s": second,
        "latency_s": first - second,
    }


def _clear_peak_rss() -> bool:
    """Reset this process's VmHWM to its current RSS (Linux ≥ 4.0), so that the peak that
    follows is the next stage's own."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def build_worker(path: str, variant: str) -> dict[str, Any]:
    """The graph's nodes stage (nodes, edges, owners) on the mesh at ``path``: ``farthest``
    and ``collapse`` through ``core.graph.build_graph`` with the defaults otherwise,
    ``exact`` the collapse in the exact greedy order throughout (``build_graph`` with its
    ``simplify`` given ``exact_vertices`` above the vertex count: the order before issue 20's
    rounds). CPU and wall seconds of the nodes stage, the build's peak memory, and the
    graph's long edges (edge length / median nearest-node spacing) and node spacing spread."""
    import pyvista as pv  # noqa: F401 - slow import, before the clock
    from edgedeform.core.collapse import simplify
    from edgedeform.core.graph import build_graph
    from edgedeform.core.intake import prepare_mesh
    from scipy.spatial import cKDTree

    data = np.load(path)
    tri = prepare_mesh(_polydata(data["vertices"], data["faces"]))
    sampling = "farthest" if variant == "farthest" else "collapse"
    options = GraphOptions(nodes=NODES, sampling=sampling)
    # Compiled code loaded from the on-disk cache before the clock: a small torus through the
    # same path (the collapse's rounds forced).
    small_v, small_f = bumpy_torus(2_000)
    simplify(small_v, small_f, target=10, length_weight=1.0, exact_vertices=0, rounds_down_to=0)
    small = prepare_mesh(_polydata(small_v, small_f))
    build_graph(small, GraphOptions(nodes=10, sampling=sampling))
    baseline = _current_rss_mib()
    cleared = _clear_peak_rss()
    import edgedeform.core.graph as graph_module

    if variant == "exact":
        # The whole build as the other two (so the peaks compare), with the exact order
        # throughout; put back after (the tests call the worker in their own process).
        graph_module.simplify = functools.partial(simplify, exact_vertices=len(tri.vertices))
    try:
        graph = build_graph(tri, options)
    finally:
        graph_module.simplify = simplify
    seconds, cpu_s = graph.seconds["nodes_s"], graph.seconds["nodes_cpu_s"]
    nodes, edges = graph.node_vertices, graph.edges
    peak = _peak_rss_mib()
    positions = tri.vertices[nodes]
    spacing = cKDTree(positions).query(positions, 2)[0][:, 1]
    ratio = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
    ratio /= np.median(spacing)
    return {
        "variant": variant,
        "vertices": int(len(tri.vertices)),
        "nodes": int(len(nodes)),
        "edges": int(len(edges)),
        "nodes_s": seconds,
        "nodes_cpu_s": cpu_s,
        "baseline_rss_mib": baseline,
        "peak_rss_mib": peak,
        "peak_is_the_stage_s": cleared,
        "edge_over_spacing_p50": float(np.percentile(ratio, 50)),
        "edge_over_spacing_p95": float(np.percentile(ratio, 95)),
        "spacing_cv": float(spacing.std() / spacing.mean()),
    }


def build_benchmark(echo: Echo) -> list[dict[str, Any]]:
    """Issue 20's collapse build: farthest points, the collapse (default) and the exact-order
    collapse, each in a fresh process, on the 776k horse (skipped when ``../shared/meshes``
    lacks the horse) and the 1M torus."""
    meshes = []
    horse2 = subdivided_horse(2)
    if horse2 is None:
        echo("  the horse is not in the shared meshes: the 776k build is skipped")
    else:
        meshes.append(horse2)
    meshes.append((*bumpy_torus(1_000_000), "bumpy torus"))
    rows = []
    with tempfile.TemporaryDirectory(prefix="edgedeform-build-") as folder:
        for vertices, faces, label in meshes:
            path = Path(folder) / "mesh.npz"
            np.savez(path, vertices=vertices, faces=faces)
            for variant in ("farthest", "collapse", "exact"):
                echo(f"  nodes stage, {label} ({len(vertices):,} vertices), {variant} ...")
                row = _run_worker("build", str(path), variant)
                row["mesh"] = label
                rows.append(row)
    return rows


def _build_report(rows: list[dict[str, Any]]) -> list[str]:
    header = ["mesh", "variant", "CPU s", "wall s", "/ farthest (CPU)", "peak MiB (stage)",
              "edge/spacing p50", "p95", "spacing CV"]  # fmt: skip
    table = []
    for r in rows:
        farthest = next(x for x in rows if x["mesh"] == r["mesh"] and x["variant"] == "farthest")
        table.append([
            f"{r['mesh']} ({r['vertices']:,} v)", r["variant"], f"{r['nodes_cpu_s']:.2f}",
            f"{r['nodes_s']:.2f}", f"{r['nodes_cpu_s'] / farthest['nodes_cpu_s']:.2f}",
            f"{r['peak_rss_mib'] - r['baseline_rss_mib']:.0f}",
            f"{r['edge_over_spacing_p50']:.2f}", f"{r['edge_over_spacing_p95']:.2f}",
            f"{r['spacing_cv']:.2f}",
        ])  # fmt: skip
    return [f"graph nodes stage ({NODES} nodes; peak memory above the stage's start; exact = "
            "the collapse in the exact greedy order throughout, the code before issue 20):",
            *columns(header, table)]  # fmt: skip


WORKERS = {
    "build": build_worker,
    "preprocess": preprocess_worker,
    "fqmr": fqmr_worker,
    "first-call": first_call_worker,
}


def _run_worker(name: str, *args: str, env: dict[str, str] | None = None) -> dict[str, Any]:
    command = [sys.executable, "-m", "edgedeform.app.studies.bench", "--worker", name, *args]
    environment = dict(os.environ)
    environment.update(env or {})
    done = subprocess.run(
        command, cwd=REPO, env=environment, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"bench worker {name} failed:\n{done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def preprocessing_benchmark(meshes, folder: Path, echo: Echo) -> list[dict[str, Any]]:
    """Ours and fast-simplification's, each mesh in fresh processes."""
    rows = []
    for label, vertices, faces in meshes:
        path = folder / f"mesh_{len(rows)}.npz"
        np.savez(path, vertices=vertices, faces=faces)
        echo(f"  preprocessing {label} ({len(vertices):,} vertices) ...")
        ours = _run_worker("preprocess", str(path), str(NODES), str(K))
        fqmr = _run_worker("fqmr", str(path), str(NODES))
        ours["mesh"] = label
        ours["fqmr_s"] = fqmr["seconds"]
        ours["fqmr_cpu_s"] = fqmr["cpu_s"]
        ours["fqmr_vertices_out"] = fqmr["vertices_out"]
        ours["fqmr_peak_rss_mib"] = fqmr["peak_rss_mib"]
        ours["simplify_over_fqmr"] = ours["simplify_s"] / fqmr["seconds"]
        rows.append(ours)
        path.unlink()
    return rows


def numba_latency(quick: bool) -> dict[str, Any]:
    """First-call latency with the on-disk cache (and, unless quick, with an empty one)."""
    out: dict[str, Any] = {"cache_dir": os.environ.get("NUMBA_CACHE_DIR", "next to the sources")}
    if not quick:
        with tempfile.TemporaryDirectory(prefix="edgedeform-numba-") as empty:
            out["cold"] = _run_worker("first-call", env={"NUMBA_CACHE_DIR": empty})
            out["cached_fresh_dir"] = _run_worker("first-call", env={"NUMBA_CACHE_DIR": empty})
    out["cached"] = _run_worker("first-call")
    return out


# -- the whole benchmark ----------------------------------------------------------------------


def run_benchmark(
    quick: bool = False, echo: Echo = print, drags: bool = False, cold: bool = False,
    build: bool = False,
) -> dict[str, Any]:
    """Every measurement of the module docstring; returns the results (JSON-ready).
    ``drags``: only the drags of issue 12 (``solver_benchmark``); ``cold``: only the cold
    solves of issue 20 (``cold_solve_benchmark``); ``build``: only issue 20's collapse build
    (``build_benchmark``)."""
    from edgedeform.core.deformer import Deformer

    steps = 50 if quick else 60
    results: dict[str, Any] = {"quick": quick, "machine": machine(), "targets": TARGETS}
    if build:
        echo("graph nodes stage: farthest points, collapse, exact-order collapse ...")
        results["build"] = build_benchmark(echo)
        results["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
        results["verdicts"] = verdicts(results)
        return results
    echo("cold solves with 32 soft handles ...")
    # The defaults, then the other key points side by side (the defaults' libigl ratio only).
    cold_rows = [cold_solve_benchmark(None, echo),
                 cold_solve_benchmark(None, echo, libigl=False, recurring=True),
                 cold_solve_benchmark({"sampling": "farthest"}, echo, libigl=False)]  # fmt: skip
    results["cold"] = [r for r in cold_rows if r is not None]
    if cold:
        results["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
        results["verdicts"] = verdicts(results)
        return results
    vertices, faces, label = horse()
    mesh = _polydata(vertices, faces)
    results["solver"] = solver_benchmark(mesh, label, steps, echo)
    if drags:
        results["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
        results["verdicts"] = verdicts(results)
        return results
    echo(f"per-drag update on the {label} ({len(vertices):,} vertices), {NODES} nodes ...")
    deformer = Deformer(mesh, nodes=NODES, k=K)
    drag = drag_benchmark(deformer, steps)
    drag["mesh"] = label
    results["drag"] = drag
    echo("Open3D ARAP with the same constraints ...")
    arap = arap_benchmark(deformer, repeats=1 if quick else 3)
    arap["ratio"] = arap["ms_median"] / drag["update_ms_median"]
    results["arap"] = arap

    echo("graph sizes ...")
    sizes = []
    for nodes in GRAPH_SIZES:
        row = drag_benchmark(Deformer(mesh, nodes=nodes, k=K), steps)
        row["mesh"] = label
        sizes.append(row)
    results["graph_sizes"] = sizes

    echo("preprocessing (fresh processes) ...")
    meshes = [("torus 10k", *bumpy_torus(10_000)), (label, vertices, faces)]
    if not quick:
        for levels in (1, 2):
            found = subdivided_horse(levels)
            if found is not None:
                meshes.append((found[2], found[0], found[1]))
        meshes.append(("torus 1M", *bumpy_torus(1_000_000)))
    with tempfile.TemporaryDirectory(prefix="edgedeform-bench-") as folder:
        results["preprocessing"] = preprocessing_benchmark(meshes, Path(folder), echo)

    echo("first-call latency of the compiled code (fresh processes) ...")
    results["numba"] = numba_latency(quick)
    try:
        results["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    results["verdicts"] = verdicts(results)
    return results


def verdicts(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target with the measured value and met / missed / not measured."""
    out = []

    def add(name: str, value: float | None, target: float, at_most: bool = True) -> None:
        if value is None:
            status = "not measured"
        else:
            status = "met" if (value <= target if at_most else value >= target) else "missed"
        out.append({"target": name, "value": value, "limit": target, "status": status})

    build = results.get("build", [])
    for mesh in dict.fromkeys(r["mesh"] for r in build):
        rows = {r["variant"]: r for r in build if r["mesh"] == mesh}
        ratio = rows["collapse"]["nodes_cpu_s"] / rows["farthest"]["nodes_cpu_s"]
        if rows["collapse"]["vertices"] < 900_000:
            add(f"collapse build / farthest build, {mesh}, CPU (x)", ratio,
                TARGETS["build_776k_ratio"])  # fmt: skip
        add(f"collapse build / before (exact order), {mesh}, CPU (x)",
            rows["collapse"]["nodes_cpu_s"] / rows["exact"]["nodes_cpu_s"], 1.0)  # fmt: skip
        stage = {k: r["peak_rss_mib"] - r["baseline_rss_mib"] for k, r in rows.items()}
        add(f"collapse build peak memory / before, {mesh} (x)",
            stage["collapse"] / max(stage["exact"], 1.0), 1.0)  # fmt: skip
    for row in results.get("cold", [])[:1]:
        add("cold solve, 32 soft handles, 200 nodes (ms)", row["median"]["total_ms"],
            TARGETS["cold_ms"])  # fmt: skip
        add("cold solve faster than libigl ARAP, 100 iterations (x)", row.get("libigl_ratio"),
            TARGETS["cold_libigl_ratio"], False)  # fmt: skip
    if "solver" not in results:
        return out
    solver = results["solver"]
    best = solver["backends"][0]
    sizes = {r["nodes"]: r for r in solver["backend_sizes"] if r["backend"] == best}
    for nodes in (1000, 2000):
        row = sizes.get(nodes)
        add(f"per-drag update, {nodes} nodes, {best} (ms)", row and row["update_ms_median"],
            TARGETS[f"update_{nodes}_ms"])  # fmt: skip
    stretch = next(r for r in solver["stretch"] if r["backend"] == best)
    add("stretching drag, 200 nodes, p95 (ms)", stretch["update_ms_p95"], TARGETS["stretch_p95_ms"])
    add("stretching drag, solves at the iteration limit", stretch["at_iteration_limit"],
        TARGETS["stretch_at_limit"])  # fmt: skip
    if "drag" not in results:
        return out
    drag = results["drag"]
    add("per-drag update, horse, 200 nodes (ms)", drag["update_ms_median"], TARGETS["update_ms"])
    add("faster than Open3D ARAP (x)", results["arap"]["ratio"], TARGETS["arap_ratio"], False)
    rows = results["preprocessing"]
    horse_row = next((r for r in rows if 40_000 <= r["vertices"] <= 60_000), None)
    add("simplification 48,485 -> 200 (s)", horse_row and horse_row["simplify_s"],
        TARGETS["simplify_50k_s"])  # fmt: skip
    million = next((r for r in rows if r["vertices"] >= 1_000_000), None)
    add("simplification 1M -> 200 (s)", million and million["simplify_s"],
        TARGETS["simplify_1m_s"])  # fmt: skip
    add("1M simplification / fast-simplification (x)", million and million["simplify_over_fqmr"],
        TARGETS["fqmr_ratio"])  # fmt: skip
    add("peak memory, 1M preprocessing (GiB)", million and million["peak_rss_mib"] / 1024.0,
        TARGETS["peak_1m_gib"])  # fmt: skip
    return out


def columns(header: list[str], rows: list[list[str]]) -> list[str]:
    """Right-aligned columns (the first left-aligned) under a header."""
    widths = [max(len(str(cell)) for cell in column) for column in zip(header, *rows, strict=True)]
    out = []
    for row in [header, *rows]:
        cells = [str(c).ljust(w) if i == 0 else str(c).rjust(w)
                 for i, (c, w) in enumerate(zip(row, widths, strict=True))]  # fmt: skip
        out.append("  " + "  ".join(cells).rstrip())
    return out


def _solver_report(solver: dict[str, Any]) -> list[str]:
    """The drags of issue 12 as tables: backends side by side, the stretching drag, libigl."""
    header = ["nodes", "backend", "median ms", "p95 ms", "factor share", "iterations med/max",
              "factorisations", "kept-factor steps (CG its)", "at limit"]  # fmt: skip

    def row(r: dict[str, Any]) -> list[str]:
        return [
            str(r["nodes"]), r["backend"], f"{r['update_ms_median']:.2f}",
            f"{r['update_ms_p95']:.2f}", f"{100 * r['time_shares']['factorisation']:.0f}%",
            f"{r['iterations_median']:.1f} / {r['iterations_max']}",
            f"{r['factorisations_mean']:.2f}",
            f"{r['kept_factor_steps_mean']:.2f} ({r['cg_iterations_mean']:.1f})",
            str(r["at_iteration_limit"]),
        ]  # fmt: skip

    lib, stretch_lib = solver["libigl"], solver["stretch_libigl"]
    first = solver["backend_sizes"][0]
    lines = [f"scripted drag ({first['fixed_nodes']} fixed + 1 dragged node, {first['steps']} "
             "steps), factorisation backends side by side:"]  # fmt: skip
    lines += columns(header, [row(r) for r in solver["backend_sizes"]])
    lines.append(f"  libigl ARAP warm drag step (arap_solve, max_iter 1, same "
                 f"{lib['constrained_vertices']} vertices held, full mesh): median "
                 f"{lib['step_ms_median']:.1f} ms, p95 {lib['step_ms_p95']:.1f} ms "
                 f"(precomputation {lib['precompute_ms']:.0f} ms)")  # fmt: skip
    s = solver["stretch"][0]
    lines += ["", f"stretching drag ({s['fixed_nodes']} fixed + 1 dragged node, {s['steps']} steps "
              "of 0.36 % of the diagonal):"]  # fmt: skip
    lines += columns(header, [row(r) for r in solver["stretch"]])
    lines.append(f"  libigl ARAP warm drag step, same {stretch_lib['constrained_vertices']} "
                 f"vertices held: median {stretch_lib['step_ms_median']:.1f} ms, p95 "
                 f"{stretch_lib['step_ms_p95']:.1f} ms")  # fmt: skip
    return lines


def format_report(results: dict[str, Any]) -> str:
    """The results as plain-text tables."""
    m = results["machine"]
    lines = [
        f"machine: {m.get('cpu')}, {m.get('usable_cpus')} usable CPUs, {m.get('memory_gib')} GiB,"
        f" load average {m.get('load_average_at_start')} at start,"
        f" {m.get('load_average_at_end')} at the end",
        "",
        *(_cold_report(results["cold"]) + [""] if results.get("cold") else []),
        *(_build_report(results["build"]) + [""] if results.get("build") else []),
    ]
    if "solver" not in results:
        return "\n".join(lines + ["targets:", *_verdict_table(results)])
    lines += [*_solver_report(results["solver"]), ""]
    if "drag" not in results:
        return "\n".join(lines + ["targets:", *_verdict_table(results)])
    d = results["drag"]
    a = results["arap"]
    lines += [
        f"per-drag update: {d['mesh']}, {d['vertices']:,} vertices, {d['nodes']} nodes, "
        f"K = {d['k']}, {d['fixed_nodes']} fixed + 1 dragged node, {d['steps']} steps",
        f"  median {d['update_ms_median']:.2f} ms, p95 {d['update_ms_p95']:.2f} ms "
        f"(solve {d['solve_ms_median']:.2f} ms, blend {d['blend_ms_median']:.2f} ms; "
        f"CPU time / wall time {d['cpu_share']:.2f})",
        f"  Open3D deform_as_rigid_as_possible (max_iter {a['max_iter']}, the same "
        f"{a['constrained_vertices']} constrained vertices): {a['ms_median']:.0f} ms, "
        f"{a['ratio']:.0f}x our update",
        "",
        "per-drag update by graph size:",
    ]
    rows = []
    for r in results["graph_sizes"]:
        rows.append([
            str(r["nodes"]), f"{r['update_ms_median']:.2f}", f"{r['update_ms_p95']:.2f}",
            f"{r['solve_ms_median']:.2f}", f"{r['blend_ms_median']:.2f}",
            f"{r['iterations_median']:.1f} / {r['iterations_max']}",
            f"{r['factorisations_mean']:.2f}",
            f"{r['kept_factor_steps_mean']:.2f} ({r['cg_iterations_mean']:.1f})",
        ])  # fmt: skip
    lines += columns(["nodes", "median ms", "p95 ms", "solve ms", "blend ms", "iterations med/max",
                     "factorisations", "kept-factor steps (CG its)"], rows)  # fmt: skip
    lines += ["", "share of the update time:"]
    keys = list(results["graph_sizes"][0]["time_shares"])
    rows = [[str(r["nodes"])] + [f"{100 * r['time_shares'][k]:.0f}%" for k in keys]
            for r in results["graph_sizes"]]  # fmt: skip
    lines += columns(["nodes", *keys], rows)
    lines += ["", "preprocessing to 200 nodes, fresh process per mesh (simplify + knn/weights is "
              "'preprocess'):"]  # fmt: skip
    rows = []
    for r in results["preprocessing"]:
        rows.append([
            r["mesh"], f"{r['vertices']:,}", f"{r['intake_s']:.2f}", f"{r['simplify_s']:.2f}",
            f"{r['simplify_cpu_s']:.2f}", f"{r['skin_s']:.2f}", f"{r['preprocess_s']:.2f}",
            f"{r['total_s']:.2f}",
            f"{r['peak_rss_mib']:.0f}", f"{r['fqmr_s']:.2f}", f"{r['simplify_over_fqmr']:.1f}x",
        ])  # fmt: skip
    lines += columns(["mesh", "vertices", "intake s", "simplify s", "(CPU s)", "knn+w s",
                     "preprocess s", "total s", "peak MiB", "FQMR s", "simplify/FQMR"],
                    rows)  # fmt: skip
    n = results["numba"]
    cached = n["cached"]
    lines += ["", "compiled code (numba) in a fresh process, small mesh, new Deformer twice:"]
    if "cold" in n:
        cold = n["cold"]
        lines.append(f"  empty on-disk cache (compiles): one-time latency {cold['latency_s']:.1f} s"
                     f" (first deformation {cold['first_deformation_s']:.1f} s, next "
                     f"{cold['second_deformation_s']:.2f} s)")  # fmt: skip
    lines.append(f"  on-disk cache filled: one-time latency {cached['latency_s']:.2f} s (first "
                 f"deformation {cached['first_deformation_s']:.2f} s, next "
                 f"{cached['second_deformation_s']:.2f} s)")  # fmt: skip
    lines.append(f"  (imports before that, not counted: {cached['import_s']:.2f} s)")
    lines += ["", "targets:", *_verdict_table(results)]
    return "\n".join(lines)


def _verdict_table(results: dict[str, Any]) -> list[str]:
    rows = []
    for v in results["verdicts"]:
        value = "-" if v["value"] is None else f"{v['value']:.3g}"
        bound = ">=" if "faster" in v["target"] else "<="
        rows.append([v["target"], value, f"{bound} {v['limit']:g}", v["status"]])
    return columns(["target", "measured", "limit", ""], rows)


def _worker_main(argv: list[str]) -> int:
    name, args = argv[0], argv[1:]
    worker = WORKERS[name]
    converted = [int(a) if a.isdigit() else a for a in args]
    print(json.dumps(worker(*converted)))
    return 0


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "--worker":
        sys.exit(_worker_main(sys.argv[2:]))
    print("usage: edgedeform bench [--quick] [--json OUT.json]", file=sys.stderr)
    sys.exit(2)
