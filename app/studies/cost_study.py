"""The collapse-cost study of issue 20: which key points reconstruct captured poses best.

For every training set of ``../shared/meshes/poses`` (``POSE_SETS``), node count, graph variant
and handle seed, the protocol of ``app.studies.poses`` (N farthest-point handles sent to their
pose positions, every vertex's error ‖p'_j − q_j‖ / D) is run on every pose of the set with one
graph per (set, node count, variant): the graph does not depend on the handles, so the seeds
share it. Each line of the output (JSON lines, appended as the study goes, so a cut-off run
keeps what it measured) is one (set, variant, nodes, handles, seed) with the mean / p95 error
averaged over the poses, the graph's set-up time, the mean cold-solve time and the graph's
edge-length spread (p95 of edge length / median nearest-node spacing).

Run (one process, niced, bounded; ``--help`` for the options)::

    nice -n 10 timeout 3000 .venv/bin/python -m edgedeform.app.studies.cost_study \\
        --out study.jsonl --variant sampling=farthest --variant length_weight=100

``summarise(path)`` turns the lines into the markdown table of ``docs/QUALITY.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.app.studies.poses import POSE_SETS, pose_set


def edge_spread(positions: np.ndarray, edges: np.ndarray) -> float:
    """p95 of graph edge length / median distance of a node to its nearest other node."""
    from scipy.spatial import cKDTree

    if len(edges) == 0 or len(positions) < 2:
        return float("nan")
    lengths = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
    spacing, _ = cKDTree(positions).query(positions, k=2)
    return float(np.percentile(lengths, 95) / np.median(spacing[:, 1]))


def run_study(
    sets: Sequence[str],
    nodes: Sequence[int],
    variants: Sequence[str],
    seeds: Sequence[int],
    handles: Sequence[int],
    out: Path,
    log: Callable[[str], None] = lambda m: print(m, flush=True),
) -> None:
    """Append one JSON line per (set, variant, nodes, handles, seed) to ``out``."""
    from edgedeform.app.studies.poses import (
        parse_variant,
        pose_handles,
        prepared_poses,
        solve_ours,
        vertex_errors,
    )
    from edgedeform.core import Deformer
    from edgedeform.core.graph import build_graph
    from edgedeform.core.options import resolve_options

    for name in sets:
        found = pose_set(name)
        if found is None:
            log(f"skipped {name}: not in the shared meshes")
            continue
        problem = prepared_poses(*found)
        mesh, tri, poses, truths = problem.mesh, problem.tri, problem.poses, problem.truths
        chosen = {(h, s): pose_handles(tri.vertices, h, s) for h in handles for s in seeds}
        for count in nodes:
            for text in variants:
                variant = parse_variant(text)
                graph_options, solver_options = resolve_options(
                    **{**variant.settings, "nodes": count}
                )
                start = time.perf_counter()
                graph = build_graph(tri, graph_options)
                setup = time.perf_counter() - start
                deformer = Deformer.from_graph(mesh, tri, graph, solver_options)
                spread = edge_spread(graph.rest_positions, graph.edges)
                for (h, seed), ids in chosen.items():
                    user = tri.vertex_to_user[ids]
                    means, p95s, solves, iterations = [], [], [], []
                    for pose, truth in zip(poses, truths, strict=True):
                        points, info = solve_ours(deformer, user, pose[user])
                        errors = vertex_errors(points, truth, tri.bbox_diagonal)
                        means.append(errors.mean())
                        p95s.append(np.percentile(errors, 95))
                        solves.append(info["solve_ms"])
                        iterations.append(info["iterations"])
                    row: dict[str, Any] = {
                        "set": name, "variant": text, "nodes": count, "handles": h,
                        "seed": seed, "mean": float(np.mean(means)), "p95": float(np.mean(p95s)),
                        "setup_s": round(setup, 3), "solve_ms": round(float(np.mean(solves)), 1),
                        "iterations_max": int(max(iterations)), "edge_spread_p95": spread,
                        "n_nodes": int(graph.n_nodes), "stopped_early": graph.stopped_early,
                    }  # fmt: skip
                    with out.open("a", encoding="utf-8") as stream:
                        stream.write(json.dumps(row) + "\n")
                    log(
                        f"{name:15s} {text:40s} {count:4d} h{h:<3d} s{seed} "
                        f"mean {100 * row['mean']:.3f} p95 {100 * row['p95']:.3f} "
                        f"setup {setup:.2f}s solve {row['solve_ms']:.0f}ms spread {spread:.2f}"
                    )


def summarise(path: str | Path, handles: int = 32) -> str:
    """Markdown: per variant and node count, the mean error (%) of each set averaged over the
    seeds, and the mean over the sets; the best of each column in bold."""
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r["handles"] == handles]
    sets = [s for s in POSE_SETS if any(r["set"] == s for r in rows)]
    keys = sorted({(r["nodes"], r["variant"]) for r in rows}, key=lambda k: (k[0], k[1]))
    table: dict[tuple[int, str], list[float | None]] = {}
    for key in keys:
        cells: list[float | None] = []
        for s in sets:
            picked = [r["mean"] for r in rows
                      if (r["nodes"], r["variant"]) == key and r["set"] == s]  # fmt: skip
            cells.append(100 * float(np.mean(picked)) if picked else None)
        table[key] = cells
    lines = [
        f"| nodes | variant | {' | '.join(sets)} | mean of the sets |",
        "|---:|---|" + "---:|" * (len(sets) + 1),
    ]
    for count in sorted({k[0] for k in keys}):
        group = [k for k in keys if k[0] == count]
        best = [min((table[k][i] for k in group if table[k][i] is not None), default=None)
                for i in range(len(sets))]  # fmt: skip
        for key in group:
            cells = table[key]
            shown = [
                "–" if c is None else (f"**{c:.3f}**" if c == best[i] else f"{c:.3f}")
                for i, c in enumerate(cells)
            ]
            known = [c for c in cells if c is not None]
            mean = f"{np.mean(known):.3f}" if len(known) == len(cells) else "–"
            lines.append(f"| {count} | `{key[1]}` | {' | '.join(shown)} | {mean} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="JSON lines file to append to")
    parser.add_argument("--set", action="append", choices=list(POSE_SETS), dest="sets")
    parser.add_argument("--nodes", type=int, nargs="+", default=[50, 100, 200, 400])
    parser.add_argument("--variant", action="append", required=False,
                        help="NAME=VALUE,… over the defaults (repeatable)")  # fmt: skip
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--handles", type=int, nargs="+", default=[32])
    parser.add_argument("--summary", action="store_true", help="print the table of --out")
    args = parser.parse_args(argv)
    if args.summary:
        for h in args.handles:
            print(f"{h} handles\n\n{summarise(args.out, h)}\n")
        return 0
    run_study(args.sets or list(POSE_SETS), args.nodes, args.variant or ["defaults"],
              args.seeds, args.handles, Path(args.out))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
