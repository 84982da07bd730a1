"""The cross-validated rigidity study of issue 20 (docs/QUALITY.md, "Rigidity chosen from the
user's handles by cross-validation"): can w_rot (or ``scale_rigidity``) be chosen per problem
from the handles alone, and how close does that come to the best anchor?

For every training set (``app.studies.poses.POSE_SETS``), with 200 default key points, each
handle count and handle seed, every pose is solved cold (the protocol of ``app.studies.poses``:
N farthest-point handles sent to their pose positions, error ‖p'_j − q_j‖ / D over every
vertex) once with all handles at each grid value, and for each cross-validation scheme once per
fold and grid value with the fold's handles left out. Handle c (in farthest-point order) is in
fold c mod K, so every fold is spread over the body; ``loo`` is K = the handle count. The CV
error of a grid value is the mean of ‖p'_c − q_c‖ / D over every held-out handle c; the CV
choice is the grid value with the lowest, and its all-handle solve is the result.

    EDGEDEFORM_SHARED_MESHES=../shared/meshes nice -n 10 timeout 1500 \\
        python tools/cv_rigidity_study.py --out cv.jsonl --set cat-poses --seeds 0 \\
        --grid w_rot=0.1 w_rot=0.3 defaults w_rot=3
    python tools/cv_rigidity_study.py --summary cv.jsonl

One JSON line per (set, handles, seed, pose), appended as it goes. ``--summary`` prints, per
(set, handles, seed), the mean / p95 (% of D, averaged over the poses) of each fixed grid value,
the best fixed value of the set ("oracle set"), the best value of each pose ("oracle pose"), each
CV scheme's choice (the values it picked, pose by pose) and its CV time; at seed 0 also the
ratios against the best anchors of the set's ``compare --poses`` block (``ANCHORS``). Files
with different grids may be summarised together (one table per grid).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

# Best anchor mean and lowest anchor p95 (% of D) of each set's `compare --poses` block in
# docs/QUALITY.md (seed 0; the anchors do not depend on our settings).
ANCHORS = {
    ("horse-poses", 8): (3.810, 13.391), ("horse-poses", 32): (1.179, 3.166),
    ("horse-gallop", 8): (4.645, 17.338), ("horse-gallop", 32): (1.409, 3.704),
    ("cat-poses", 8): (6.224, 16.921), ("cat-poses", 32): (1.759, 4.855),
    ("elephant-poses", 8): (4.023, 12.332), ("elephant-poses", 32): (1.487, 4.562),
}  # fmt: skip


def run(sets, seeds, handles, grid, folds, loo_max, out: Path) -> None:
    from edgedeform.app.studies.poses import (
        parse_variant,
        pose_handles,
        pose_set,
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
            print(f"skipped {name}: not in the shared meshes")
            continue
        problem = prepared_poses(*found)
        mesh, tri, poses, truths = problem.mesh, problem.tri, problem.poses, problem.truths
        graph = build_graph(tri, resolve_options(nodes=200)[0])
        deformers = {}
        for g in grid:  # one graph, one Deformer per grid value
            solver = resolve_options(**{**parse_variant(g).settings, "nodes": 200})[1]
            deformers[g] = Deformer.from_graph(mesh, tri, graph, solver)
        diagonal = tri.bbox_diagonal
        for h in handles:
            for seed in seeds:
                ids = pose_handles(tri.vertices, h, seed)
                user = tri.vertex_to_user[ids]
                for k, (pose, truth) in enumerate(zip(poses, truths, strict=True)):
                    row = {"set": name, "handles": h, "seed": seed, "pose": k,
                           "full": {}, "full_ms": {}, "cv": {}, "cv_s": {}}  # fmt: skip
                    for g, d in deformers.items():
                        start = time.perf_counter()
                        points, _ = solve_ours(d, user, pose[user])
                        row["full_ms"][g] = 1e3 * (time.perf_counter() - start)
                        e = vertex_errors(points, truth, diagonal)
                        row["full"][g] = [float(e.mean()), float(np.percentile(e, 95))]
                    for scheme in folds:
                        K = h if scheme == "loo" else int(scheme)
                        if (scheme != "loo" and K >= h) or (scheme == "loo" and h > loo_max):
                            continue
                        fold = np.arange(h) % K
                        row["cv"][scheme], row["cv_s"][scheme] = {}, {}
                        for g, d in deformers.items():
                            start = time.perf_counter()
                            errors = []
                            for f in range(K):
                                keep, held = fold != f, fold == f
                                points, _ = solve_ours(d, user[keep], pose[user[keep]])
                                errors.append(vertex_errors(points[ids[held]], truth[ids[held]],
                                                            diagonal))  # fmt: skip
                            row["cv"][scheme][g] = float(np.concatenate(errors).mean())
                            row["cv_s"][scheme][g] = time.perf_counter() - start
                    with out.open("a", encoding="utf-8") as stream:
                        stream.write(json.dumps(row) + "\n")
                    picks = {sc: min(v, key=v.get) for sc, v in row["cv"].items()}
                    print(name, h, seed, k, picks, flush=True)


def short(g: str) -> str:
    return "1" if g == "defaults" else g.replace("w_rot=", "").replace("scale_rigidity=", "λ")


def summary(paths) -> str:
    rows = [json.loads(line) for p in paths for line in Path(p).read_text().splitlines() if line]
    groups = defaultdict(list)
    for r in rows:
        groups[(r["set"], r["handles"], r["seed"], tuple(r["full"]))].append(r)  # one per grid
    lines = []
    for key, rs in groups.items():
        grid = list(rs[0]["full"])
        result = {g: (np.mean([r["full"][g] for r in rs], axis=0) * 100, "") for g in grid}
        best = min(grid, key=lambda g: result[g][0][0])
        result[f"oracle set ({short(best)})"] = result[best]
        result["oracle pose"] = (np.mean([min(r["full"].values()) for r in rs], axis=0) * 100, "")
        for sc in rs[0]["cv"]:
            picks = [min(r["cv"][sc], key=r["cv"][sc].get) for r in rs]
            value = np.mean([r["full"][p] for r, p in zip(rs, picks, strict=True)], axis=0) * 100
            cost = np.mean([sum(r["cv_s"][sc].values()) for r in rs])
            label = f"cv {sc} ({','.join(map(short, picks))})"
            result[label] = (value, f"  CV {cost:.2f} s/pose")
        anchor = ANCHORS.get(key[:2]) if key[2] == 0 else None
        full_ms = np.mean([np.mean(list(r["full_ms"].values())) for r in rs])
        lines.append(f"\n{key[:3]}  {len(rs)} poses, one solve {full_ms:.0f} ms")
        for label, (v, extra) in result.items():
            ratio = f"  {v[0] / anchor[0]:.3f} / {v[1] / anchor[1]:.3f}" if anchor else ""
            lines.append(f"  {label:44s} {v[0]:.3f} / {v[1]:.3f}{ratio}{extra}")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", help="JSON lines file to append to")
    parser.add_argument("--set", action="append", dest="sets")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--handles", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--grid", nargs="+", default=["w_rot=0.1", "w_rot=0.3", "defaults",
                                                      "w_rot=3"])  # fmt: skip
    parser.add_argument("--folds", nargs="+", default=["4", "loo"], help="K or loo")
    parser.add_argument("--loo-max", type=int, default=8, help="leave-one-out up to N handles")
    parser.add_argument("--summary", nargs="+", metavar="JSONL", help="print the tables")
    args = parser.parse_args()
    if args.summary:
        print(summary(args.summary))
        return 0
    if not args.out:
        parser.error("--out is required")
    from edgedeform.app.studies.poses import POSE_SETS

    run(args.sets or list(POSE_SETS), args.seeds, args.handles, args.grid, args.folds,
        args.loo_max, Path(args.out))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
