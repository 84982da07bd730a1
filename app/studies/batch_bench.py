"""``edgedeform bench --batch``: one batch of ``deform`` cases run three ways, side by side.

The batch: 8 sessions on each of 6 real meshes of ``../shared/meshes`` (48 cases; ``quick``: 4 on
2, 8 cases), each with the first 4 key points fixed and one other key point moved by 10 % of the
bounding-box diagonal, 100 nodes, ``--screenshot`` off. The sessions name the shared meshes by
absolute path (nothing is copied). Run

1. ``threads``: the old runner, one ``edgedeform deform`` process per case, 2 at a time;
2. ``local``: the embedded Dask LocalCluster, 2 worker processes (started inside the timing);
3. ``cluster``: an external ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1
   (started before the timing: a cluster one already runs).

Reported: wall time, cases per second, and for the Dask runs the per-worker graph cache's hits
and the seconds of graph building the hits did not pay (each hit saves its template's build
time). The three output folders are compared byte for byte.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

MESHES = (
    "knight_libigl_decimated_502v.off",
    "lion_deftransfer_reference_5000v.obj",
    "cactus_deformation_survey_5261v.off",
    "bar_deformation_survey_6084v.off",
    "horse_deftransfer_reference_8431v.obj",
    "femur_gfxmorph_10156v.stl",
)
SESSIONS_PER_MESH = 8
NODES = 100
WORKERS = 2


def make_sessions(folder: Path, meshes: list[Path], per_mesh: int) -> int:
    """``per_mesh`` sessions per mesh into ``folder``; returns the number of cases."""
    import numpy as np
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.session import save_session, session_from_deformer

    count = 0
    for mesh_path in meshes:
        d = Deformer(read_mesh(mesh_path), nodes=NODES)
        step = 0.1 * d.tri.bbox_diagonal
        for i in range(per_mesh):
            d.clear()
            d.fix(d.node_vertex_ids[:4])
            node = 10 + 7 * i
            d.move({int(d.node_vertex_ids[node]): d.rest_positions[node] + np.array([0, step, 0])})
            session = session_from_deformer(d, mesh_path)
            save_session(session, folder / f"{mesh_path.stem}_{i}.json")
            count += 1
    return count


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _start_cluster() -> tuple[str, list[subprocess.Popen]]:
    from distributed import Client

    dask = str(Path(sys.executable).parent / "dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    processes = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                   "--no-dashboard"], **quiet)]  # fmt: skip
    for _ in range(WORKERS):
        processes.append(subprocess.Popen([dask, "worker", address, "--host", "127.0.0.1",
                                           "--nthreads", "1", "--no-dashboard"], **quiet))
    with Client(address, timeout="60s") as client:
        client.wait_for_workers(WORKERS, timeout=120)
    return address, processes


def run_batch_benchmark(quick: bool = False, echo: Callable[[str], None] = print) -> dict:
    """Time the three ways on one batch; a dict of the figures (see the module docstring)."""
    from edgedeform.app.checks.batch import BatchStats, run_deform_batch
    from edgedeform.app.paths import shared_mesh

    names = MESHES[:2] if quick else MESHES
    meshes = [shared_mesh(name) for name in names]
    if any(m is None for m in meshes):
        raise FileNotFoundError("the batch benchmark needs ../shared/meshes")
    per_mesh = 4 if quick else SESSIONS_PER_MESH
    results: dict = {"load_avg_before": os.getloadavg()[0], "runs": {}}
    with tempfile.TemporaryDirectory(prefix="edgedeform-batch-bench-") as temp:
        temp = Path(temp)
        (temp / "cases").mkdir()
        cases = make_sessions(temp / "cases", meshes, per_mesh)
        results["cases"] = cases
        echo(f"batch benchmark: {cases} cases ({len(meshes)} meshes x {per_mesh} sessions)")
        address, processes = _start_cluster()
        try:
            ways = (("threads", {"engine": "threads", "jobs": WORKERS}),
                    ("local", {"engine": "dask", "jobs": WORKERS}),
                    ("cluster", {"engine": "dask", "scheduler": address}))  # fmt: skip
            for label, options in ways:
                out = temp / label
                stats = BatchStats()
                start = time.perf_counter()
                rows = run_deform_batch(temp / "cases", out, stats_out=stats, **options)
                wall = time.perf_counter() - start
                failed = [r.name for r in rows if r.status != "ok"]
                results["runs"][label] = {
                    "wall_s": wall, "cases_per_s": cases / wall, "failed": failed,
                    "cache_hits": stats.cache_hits, "graph_build_s": stats.build_s,
                    "graph_saved_s": stats.saved_s,
                }  # fmt: skip
                echo(f"  {label}: {wall:.1f} s, {cases / wall:.2f} cases/s")
        finally:
            for process in processes:
                process.kill()
                process.wait()
        files = {label: {p.name: p.read_bytes() for p in (temp / label).iterdir()}
                 for label in results["runs"]}  # fmt: skip
        results["identical_outputs"] = files["threads"] == files["local"] == files["cluster"]
    results["load_avg_after"] = os.getloadavg()[0]
    return results


def format_batch_report(results: dict) -> str:
    lines = [f"batch of {results['cases']} deform cases, {WORKERS} workers each "
             f"(load average {results['load_avg_before']:.1f} before, "
             f"{results['load_avg_after']:.1f} after)", "",
             "way      wall s  cases/s  graph cache hits  build s  saved s  errors",
             "-------  ------  -------  ----------------  -------  -------  ------"]  # fmt: skip
    for label, run in results["runs"].items():
        dask = label != "threads"
        lines.append(
            f"{label:<7}  {run['wall_s']:6.1f}  {run['cases_per_s']:7.2f}  "
            f"{(str(run['cache_hits']) if dask else '-'):>16}  "
            f"{(format(run['graph_build_s'], '.1f') if dask else '-'):>7}  "
            f"{(format(run['graph_saved_s'], '.1f') if dask else '-'):>7}  {len(run['failed']):6d}"
        )
    lines.append("")
    lines.append("outputs byte-identical across the three ways: "
                 + ("yes" if results["identical_outputs"] else "NO"))  # fmt: skip
    return "\n".join(lines)
