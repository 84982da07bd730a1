"""``edgedeform check``: headless regression checks of saved deformations against baselines."""

from __future__ import annotations

import argparse

from edgedeform.app.views import VIEW_NAMES

DESCRIPTION = """\
Re-run the deformation of SESSION.json, render it off screen as `edgedeform render` does, and
compare it with a baseline image and, optionally, a reference mesh. The image check counts the
pixels a person would see change (a colour outside the other image's 3x3 neighbourhood by more
than --colour-threshold grey levels) and their largest connected area, both in percent of the
image's pixels, so the limits mean the same at any image size. The mesh check measures the max
and mean vertex distance divided by the bounding-box diagonal. The render uses the camera and
size the baseline was made with (from its PNG text chunks). With --batch DIR, checks every
session of a folder as Dask tasks (an embedded local cluster, one worker process per core, on
127.0.0.1; or an existing cluster with --scheduler) and prints a summary table.
"""

EPILOG = """\
exit status: 0 every check within tolerance, 1 a check out of tolerance, 2 a check could not run
(bad session, missing baseline, ...; with --batch: any such case). With --update-baselines a
failed case whose baseline was rewritten counts as passing.

image tolerance (defaults measured on the sample bar, docs/QUALITY.md): --max-changed 0.02 %
of the pixels, --max-region 0.01 % (at 800x600: 96 and 48 pixels), --colour-threshold 16.
Another Mesa rasteriser gives at most 0.003 %; moving every handle of the sample bar by 0.5 %
of its length gives 0.09-0.53 % at 800x600. Changes under about two pixels are forgiven.

batch folder convention (--batch DIR, not recursive):
  DIR/NAME.json      a session
  DIR/NAME.png       its baseline image:  edgedeform render DIR/NAME.json -o DIR/NAME.png
  DIR/NAME.ref.ply   optional reference mesh (any mesh extension): the expected deformed mesh,
                     e.g. from  edgedeform deform DIR/NAME.json -o DIR/NAME.ref.ply
A case with a reference mesh and no NAME.png is a mesh-only check. A single SESSION uses the
same convention (--baseline and --reference-mesh name other files). A failed check writes
NAME.actual.png (its rendering), NAME.diff.png (changed pixels highlighted over the dimmed
render) and NAME.baseline.png into --diff-dir, else next to --output, else next to the baseline
(with --batch: into DIR); those of a case that passes again are removed. All outputs (-o, the
diff files, --junit-xml, --report, rewritten baselines) are written together or not at all.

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
        "--scheduler", metavar="tls://HOST:PORT",
        help="with --batch: run on this Dask cluster (default: $DASK_SCHEDULER_ADDRESS, else "
        "an embedded local cluster, TLS with credentials of its own); tcp:// is allowed, with a "
        "warning",
    )  # fmt: skip
    for flag, what in (("--tls-ca-file", "the CA certificate"),
                       ("--tls-cert", "the client certificate"),
                       ("--tls-key", "the client's private key")):  # fmt: skip
        parser.add_argument(
            flag, metavar="PEM",
            help=f"with a tls:// --scheduler: {what} (default: Dask's distributed.comm.tls "
            "configuration)",
        )  # fmt: skip
    parser.add_argument(
        "--ship-inputs", action="store_true",
        help="with --batch: send sessions and meshes to the workers as bytes and write the "
        "results here (default: by path, for a shared file system)",
    )  # fmt: skip


def add_parser(subparsers) -> argparse.ArgumentParser:
    from edgedeform.app.checks.images import ImageTolerance

    default = ImageTolerance()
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
        "--max-changed", type=float, default=default.changed, metavar="PERCENT",
        help=f"largest share of changed pixels that passes ({default.changed:g} %%)",
    )  # fmt: skip
    parser.add_argument(
        "--max-region", type=float, default=default.region, metavar="PERCENT",
        help="largest connected changed area that passes, in %% of the pixels "
        f"({default.region:g} %%)",
    )  # fmt: skip
    parser.add_argument(
        "--colour-threshold", type=float, default=default.colour, metavar="LEVELS",
        help="grey levels (of 255) beyond the other image's 3x3 neighbourhood that make a "
        f"pixel changed ({default.colour:g})",
    )  # fmt: skip
    parser.add_argument("--tolerance", type=float, help=argparse.SUPPRESS)  # refused, see run
    parser.add_argument(
        "--reference-mesh", metavar="REF",
        help="expected deformed mesh, same points in the same order (default: NAME.ref.* "
        "beside the session, if any); without a baseline image a mesh-only check",
    )  # fmt: skip
    parser.add_argument(
        "--mesh-tolerance", type=float, default=1e-5,
        help="largest max vertex distance / bbox diagonal that passes (1e-5)",
    )  # fmt: skip
    parser.add_argument(
        "--camera", default=None, choices=VIEW_NAMES,
        help="view (default: the baseline's, from its metadata; else iso)",
    )  # fmt: skip
    parser.add_argument("--size", nargs=2, type=int, metavar=("W", "H"),
                        help="image size (default: the baseline's)")  # fmt: skip
    parser.add_argument("-o", "--output", help="also keep the rendering as this PNG")
    parser.add_argument("--diff-dir", help="folder for NAME.actual/diff/baseline.png of failures")
    parser.add_argument("--junit-xml", metavar="PATH",
                        help="write the results as JUnit XML (a testcase per session)")
    parser.add_argument("--report", metavar="DIR",
                        help="write a static HTML report: DIR/index.html and its images")
    parser.add_argument(
        "--update-baselines", action="store_true",
        help="rewrite the baseline (and reference mesh) of each case that changed, atomically",
    )  # fmt: skip
    parser.add_argument("--jobs", type=int, help="with --batch: parallel processes (all cores)")
    parser.add_argument("--timeout", type=float, help="with --batch: seconds per case (none)")
    add_batch_engine_options(parser)
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    parser.add_argument("--stage", help=argparse.SUPPRESS)  # internal: --engine threads' cases
    return parser


def _tolerance(args: argparse.Namespace):
    from edgedeform.app.checks.images import ImageTolerance

    return ImageTolerance(colour=args.colour_threshold, changed=args.max_changed,
                          region=args.max_region)  # fmt: skip


def _run_one(args: argparse.Namespace) -> int:
    import json
    from dataclasses import asdict
    from pathlib import Path

    from edgedeform.app.checks.images import read_png
    from edgedeform.app.checks.regression import (
        RegressionError,
        check_session,
        evaluate,
        find_reference,
    )

    session = Path(args.session)
    if args.jobs is not None or args.timeout is not None:
        raise RegressionError("--jobs and --timeout go with --batch.")
    if args.scheduler or args.ship_inputs or args.engine != "dask" or tls_options(args).given():
        raise RegressionError("--engine, --scheduler, --tls-* and --ship-inputs go with --batch.")
    reference = args.reference_mesh or find_reference(session)
    baseline = Path(args.baseline) if args.baseline else session.with_suffix(".png")
    if args.baseline or reference is None:
        read_png(baseline)  # an explicit (or the only) baseline must be there: one sentence
    elif not baseline.exists():
        baseline = None  # a reference mesh and no image: a mesh-only check
    options = dict(tolerance=_tolerance(args), reference=reference,
                   mesh_tolerance=args.mesh_tolerance, camera=args.camera, size=args.size)
    if args.stage is not None:  # a case of an --engine threads batch: evaluate only
        result, files = evaluate(session, baseline, args.stage,
                                 keep_mesh=args.update_baselines, **options)  # fmt: skip
        print(json.dumps({"check": asdict(result),
                          "files": {role: str(p) for role, p in files.items()}}))  # fmt: skip
        return 0 if result.status == "pass" else 1
    result = check_session(
        session, baseline, output=args.output, diff_dir=args.diff_dir,
        update_baselines=args.update_baselines, junit_xml=args.junit_xml,
        report_dir=args.report, **options,
    )  # fmt: skip
    if args.json:
        print(result.to_json())
        return result.exit_status
    for line in result.figures():
        print(line)
    if result.status != "pass":
        for note in result.notes:
            print(f"note: {note}")
    if result.status == "pass":
        print(f"{session.name}: pass")
    else:
        written = [p for p in (result.actual_image, result.diff_image, result.baseline_image) if p]
        print(f"{session.name}: FAIL" + (f"; wrote {', '.join(written)}" if written else ""))
    if result.updated:
        print(f"{session.name}: baseline updated: {', '.join(result.updated)}")
    _print_reports(args)
    return result.exit_status


def _print_reports(args: argparse.Namespace) -> None:
    from pathlib import Path

    if args.junit_xml:
        print(f"wrote {args.junit_xml}")
    if args.report:
        print(f"wrote {Path(args.report) / 'index.html'}")


def tls_options(args: argparse.Namespace):
    """``--tls-ca-file``, ``--tls-cert``, ``--tls-key`` as a ``batch.SchedulerTLS``."""
    from edgedeform.app.checks.batch import SchedulerTLS

    return SchedulerTLS(args.tls_ca_file, args.tls_cert, args.tls_key)


def warn(message: str) -> None:
    """One line on stderr, ``edgedeform: warning: <message>``."""
    import sys

    print(f"edgedeform: warning: {' '.join(message.split())}", file=sys.stderr, flush=True)


def check_engine_options(args: argparse.Namespace):
    """The scheduler address of a batch's engine options, after checking them together."""
    from edgedeform.app.checks.batch import BatchError, scheduler_address

    if args.jobs is not None and args.jobs < 1:
        raise BatchError("--jobs must be at least 1.")
    if args.timeout is not None and not args.timeout > 0:
        raise BatchError("--timeout must be a positive number of seconds.")
    if args.engine == "threads":
        if args.scheduler or args.ship_inputs or tls_options(args).given():
            raise BatchError("--scheduler, --tls-* and --ship-inputs go with --engine dask.")
        return None
    from edgedeform.app.extras import require

    require("batch", "--batch with --engine dask")
    scheduler = scheduler_address(args.scheduler)
    if scheduler is not None and args.jobs is not None:
        raise BatchError("--jobs sizes the embedded cluster; a --scheduler's cluster has its own.")
    if scheduler is None and tls_options(args).given():
        raise BatchError("--tls-ca-file, --tls-cert and --tls-key go with --scheduler (the "
                         "embedded cluster makes credentials of its own).")  # fmt: skip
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
                         (args.output, "--output"), (args.size, "--size"),
                         (args.stage, "--stage")):  # fmt: skip
        if option is not None:
            raise RegressionError(f"{name} goes with a single SESSION, not with --batch.")
    scheduler = check_engine_options(args)
    progress = Progress("check", len(batch_cases(args.batch)), sys.stderr)
    results = run_check_batch(
        args.batch, tolerance=_tolerance(args), mesh_tolerance=args.mesh_tolerance,
        camera=args.camera, diff_dir=args.diff_dir, engine=args.engine, scheduler=scheduler,
        jobs=args.jobs, timeout=args.timeout, ship_inputs=args.ship_inputs,
        progress=lambda name, status, message, running: progress(name, status, message, running),
        update_baselines=args.update_baselines, junit_xml=args.junit_xml,
        report_dir=args.report,
        tls=tls_options(args), warn=warn,
    )  # fmt: skip
    if args.json:
        for result in results:
            print(result.to_json())
    else:
        print(summary_table(results))
        for result in results:
            if result.updated:
                print(f"{result.name}: baseline updated: {', '.join(result.updated)}")
        _print_reports(args)
    return batch_exit_status(results)


def run(args: argparse.Namespace) -> int:
    from edgedeform.app.checks.regression import RegressionError
    from edgedeform.app.commands.options import check_number

    if args.tolerance is not None:
        raise RegressionError(
            "--tolerance (VTK's image error, which grew with the image size) is gone: use "
            "--max-changed PERCENT and --max-region PERCENT of the pixels (defaults 0.02 and "
            "0.01; see edgedeform check --help)."
        )
    check_number(args.max_changed, "--max-changed", low=0.0, high=100.0)
    check_number(args.max_region, "--max-region", low=0.0, high=100.0)
    check_number(args.colour_threshold, "--colour-threshold", low=0.0, high=255.0)
    check_number(args.mesh_tolerance, "--mesh-tolerance", low=0.0)
    check_number(args.jobs, "--jobs", low=1, high=1024, integer=True)
    check_number(args.timeout, "--timeout", low=0.0, low_open=True)
    for side in args.size or ():
        check_number(side, "--size", low=1, high=10_000, integer=True)
    if (args.session is None) == (args.batch is None):
        raise RegressionError("give either one SESSION or --batch DIR.")
    return _run_batch(args) if args.batch else _run_one(args)
