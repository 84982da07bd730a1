"""``edgedeform check``: headless regression checks of saved deformations against baselines."""

from __future__ import annotations

import argparse

from edgedeform.app.views import DEFAULT_VIEW, IMAGE_TOLERANCE, VIEW_NAMES

DESCRIPTION = """\
Re-run the deformation of SESSION.json, render it off screen as `edgedeform render` does, and
compare it with a baseline image and, optionally, a reference mesh. Prints the image error
(VTK's image difference: 0 for identical images, growing with the image size) and the max and
mean vertex distance divided by the bounding-box diagonal. With --batch DIR, checks every
session of a folder as Dask tasks (an embedded local cluster, one worker process per core, on
127.0.0.1; or an existing cluster with --scheduler) and prints a summary table.
"""

EPILOG = """\
exit status: 0 every check within tolerance, 1 a check out of tolerance, 2 a check could not run
(bad session, missing baseline, ...; with --batch: any such case).

batch folder convention (--batch DIR, not recursive):
  DIR/NAME.json      a session
  DIR/NAME.png       its baseline image:  edgedeform render DIR/NAME.json -o DIR/NAME.png
  DIR/NAME.ref.ply   optional reference mesh (any mesh extension): the expected deformed mesh,
                     e.g. from  edgedeform deform DIR/NAME.json -o DIR/NAME.ref.ply
Without --baseline, a single SESSION uses the same convention. A failed check writes
NAME.actual.png (its rendering) and NAME.diff.png (differing pixels in red) into --diff-dir,
else next to --output, else next to the baseline (with --batch: into DIR).

batch engines: --engine dask (default) runs each case as a Dask task; a worker keeps each mesh's
built graph, so many sessions on one scan pay simplification once per worker. A case that
crashes, raises or passes --timeout is its own error row; a lost worker's cases run again
elsewhere. Inputs go by path (a shared file system) unless --ship-inputs sends them as bytes.
--engine threads is the single-machine runner of before: one process per case.
"""


def add_batch_engine_options(parser: argparse.ArgumentParser) -> None:
    """--engine, --scheduler and --ship-inputs (shared by ``check`` and ``deform``)."""
    parser.add_argument(
        "--engine", choices=["dask", "threads"], default="dask",
        help="with --batch: Dask tasks (default) or the old one-process-per-case thread pool",
    )  # fmt: skip
    parser.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT",
        help="with --batch: run on this Dask cluster (default: $DASK_SCHEDULER_ADDRESS, else "
        "an embedded local cluster)",
    )  # fmt: skip
    parser.add_argument(
        "--ship-inputs", action="store_true",
        help="with --batch: send sessions and meshes to the workers as bytes and write the "
        "results here (default: by path, for a shared file system)",
    )  # fmt: skip


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "check",
        help="re-run sessions and compare with baseline images and reference meshes",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("session", nargs="?", metavar="SESSION", help="session file (.json)")
    parser.add_argument("--baseline", help="baseline PNG (default: SESSION's NAME.png beside it)")
    parser.add_argument("--batch", metavar="DIR", help="check every NAME.json of DIR instead")
    parser.add_argument(
        "--tolerance", type=float, default=IMAGE_TOLERANCE,
        help=f"largest image error that passes ({IMAGE_TOLERANCE:g}, for 800x600 images)",
    )  # fmt: skip
    parser.add_argument(
        "--reference-mesh", metavar="REF",
        help="expected deformed mesh, same points in the same order (without --baseline: "
        "NAME.ref.* beside the session, if any)",
    )  # fmt: skip
    parser.add_argument(
        "--mesh-tolerance", type=float, default=1e-5,
        help="largest max vertex distance / bbox diagonal that passes (1e-5)",
    )  # fmt: skip
    parser.add_argument("--camera", default=DEFAULT_VIEW, choices=VIEW_NAMES,
                        help="view; must be the baseline's (iso)")  # fmt: skip
    parser.add_argument("--size", nargs=2, type=int, metavar=("W", "H"),
                        help="image size (default: the baseline's)")  # fmt: skip
    parser.add_argument("-o", "--output", help="also keep the rendering as this PNG")
    parser.add_argument("--diff-dir", help="folder for NAME.actual.png / NAME.diff.png on failure")
    parser.add_argument("--jobs", type=int, help="with --batch: parallel processes (all cores)")
    parser.add_argument("--timeout", type=float, help="with --batch: seconds per case (none)")
    add_batch_engine_options(parser)
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    return parser


def _run_one(args: argparse.Namespace) -> int:
    from pathlib import Path

    from edgedeform.app.checks.regression import RegressionError, check_session, find_reference

    session = Path(args.session)
    if args.jobs is not None or args.timeout is not None:
        raise RegressionError("--jobs and --timeout go with --batch.")
    if args.scheduler or args.ship_inputs or args.engine != "dask":
        raise RegressionError("--engine, --scheduler and --ship-inputs go with --batch.")
    baseline = Path(args.baseline) if args.baseline else session.with_suffix(".png")
    reference = args.reference_mesh
    if reference is None and not args.baseline:
        reference = find_reference(session)
    result = check_session(
        session, baseline, tolerance=args.tolerance, reference=reference,
        mesh_tolerance=args.mesh_tolerance, camera=args.camera, size=args.size,
        output=args.output, diff_dir=args.diff_dir,
    )  # fmt: skip
    if args.json:
        print(result.to_json())
        return result.exit_status
    for line in result.figures():
        print(line)
    if result.status == "pass":
        print(f"{session.name}: pass")
    else:
        print(f"{session.name}: FAIL; wrote {result.actual_image} and {result.diff_image}")
    return result.exit_status


def check_engine_options(args: argparse.Namespace):
    """The scheduler address of a batch's engine options, after checking them together."""
    from edgedeform.app.checks.batch import BatchError, scheduler_address

    if args.jobs is not None and args.jobs < 1:
        raise BatchError("--jobs must be at least 1.")
    if args.timeout is not None and not args.timeout > 0:
        raise BatchError("--timeout must be a positive number of seconds.")
    if args.engine == "threads":
        if args.scheduler or args.ship_inputs:
            raise BatchError("--scheduler and --ship-inputs go with --engine dask.")
        return None
    from edgedeform.app.extras import require

    require("batch", "--batch with --engine dask")
    scheduler = scheduler_address(args.scheduler)
    if scheduler is not None and args.jobs is not None:
        raise BatchError("--jobs sizes the embedded cluster; a --scheduler's cluster has its own.")
    return scheduler


def _run_batch(args: argparse.Namespace) -> int:
    import sys

    from edgedeform.app.checks.batch import Progress, run_check_batch
    from edgedeform.app.checks.regression import (
        RegressionError,
        batch_cases,
        batch_exit_status,
        summary_table,
    )

    for option, name in ((args.baseline, "--baseline"), (args.reference_mesh, "--reference-mesh"),
                         (args.output, "--output"), (args.size, "--size")):  # fmt: skip
        if option is not None:
            raise RegressionError(f"{name} goes with a single SESSION, not with --batch.")
    scheduler = check_engine_options(args)
    progress = Progress("check", len(batch_cases(args.batch)), sys.stderr)
    results = run_check_batch(
        args.batch, tolerance=args.tolerance, mesh_tolerance=args.mesh_tolerance,
        camera=args.camera, diff_dir=args.diff_dir, engine=args.engine, scheduler=scheduler,
        jobs=args.jobs, timeout=args.timeout, ship_inputs=args.ship_inputs,
        progress=lambda name, status, message, running: progress(name, status, message, running),
    )  # fmt: skip
    if args.json:
        for result in results:
            print(result.to_json())
    else:
        print(summary_table(results))
    return batch_exit_status(results)


def run(args: argparse.Namespace) -> int:
    from edgedeform.app.checks.regression import RegressionError
    from edgedeform.app.commands.options import check_number

    check_number(args.tolerance, "--tolerance", low=0.0)
    check_number(args.mesh_tolerance, "--mesh-tolerance", low=0.0)
    check_number(args.jobs, "--jobs", low=1, high=1024, integer=True)
    check_number(args.timeout, "--timeout", low=0.0, low_open=True)
    for side in args.size or ():
        check_number(side, "--size", low=1, high=10_000, integer=True)
    if (args.session is None) == (args.batch is None):
        raise RegressionError("give either one SESSION or --batch DIR.")
    return _run_batch(args) if args.batch else _run_one(args)
