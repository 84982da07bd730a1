"""``edgedeform bench [--quick] [--drags] [--cold] [--build] [--json OUT.json]``: speed, scale.

Side by side in one run."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Measure, in one run on the same meshes and the same constraints: the per-drag update (warm-started
solve + blend of every vertex) on the paper's horse with 200 nodes over a scripted drag, against
Open3D's as-rigid-as-possible deformation; preprocessing (simplification to 200 nodes, K-nearest
and weights) from 10k to 1M vertices with peak memory, against fast-simplification; the update for
100 to 2000 nodes; solver internals; and the first-call latency of the compiled code. Prints
tables and the targets of issue 4 as met or missed.
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "bench",
        help="measure speed and scale (drag updates, preprocessing, peers)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--quick", action="store_true",
        help="fewer steps, small meshes only, no compile-from-scratch timing (about a minute)",
    )  # fmt: skip
    parser.add_argument(
        "--batch", action="store_true",
        help="instead: a 48-case deform batch on the thread pool, the embedded Dask cluster and "
        "an external two-worker Dask cluster (app/studies/batch_bench.py)",
    )  # fmt: skip
    parser.add_argument(
        "--drags", action="store_true",
        help="only the drags: factorisation backends side by side at 200/1000/2000 nodes, the "
        "stretching drag, libigl's warm ARAP step (a few minutes)",
    )  # fmt: skip
    parser.add_argument(
        "--gui", action="store_true",
        help="instead: the editor's frame time while dragging, per mesh size, through real Qt "
        "events (app/studies/gui_bench.py; runs itself under xvfb-run when there is no display)",
    )  # fmt: skip
    parser.add_argument(
        "--cold", action="store_true",
        help="only the cold solves: 32 soft handles at 200 nodes on the horse poses, stage by "
        "stage, against libigl's ARAP (under a minute)",
    )  # fmt: skip
    parser.add_argument(
        "--build", action="store_true",
        help="only the graph build: farthest points, the collapse and the exact-order collapse "
        "on the 776k horse (skipped without ../shared/meshes) and the 1M torus, CPU time and "
        "peak memory, each in a fresh process (a few minutes)",
    )  # fmt: skip
    parser.add_argument("--json", metavar="OUT.json", help="also write the results as JSON")
    return parser


def run(args: argparse.Namespace) -> int:
    import json
    import os
    import sys

    from edgedeform.app.studies.bench import format_report, run_benchmark
    from edgedeform.core.output import check_output_path, write_text

    if args.json:
        check_output_path(args.json, [], (".json",))

    def echo(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    if args.gui:
        from edgedeform.app.studies import gui_bench

        if gui_bench.needs_display() and not os.environ.get(gui_bench.GUI_BENCH_ENV):
            return gui_bench.rerun_under_xvfb(sys.argv[1:])
        results = {"gui": gui_bench.run_gui_benchmark(quick=args.quick, echo=echo)}
        print(gui_bench.format_gui_report(results["gui"]))
    elif args.batch:
        from edgedeform.app.studies.batch_bench import format_batch_report, run_batch_benchmark

        results = run_batch_benchmark(quick=args.quick, echo=echo)
        print(format_batch_report(results))
    else:
        results = run_benchmark(quick=args.quick, echo=echo, drags=args.drags, cold=args.cold,
                                build=args.build)  # fmt: skip
        print(format_report(results))
    if args.json:
        # Atomic: a full disk keeps the previous results, a symbolic link is replaced, not
        # written through.
        print(f"wrote {write_text(args.json, json.dumps(results, indent=2) + chr(10))}")
    return 0
