"""``edgedeform deform SESSION.json -o OUT``: re-run a saved deformation headless."""

from __future__ import annotations

import argparse

from edgedeform.app.commands import MESH_SUFFIXES
from edgedeform.app.views import DEFAULT_VIEW, RENDER_SIZE, VIEW_NAMES

BATCH_HELP = """\
batch (--batch DIR -o OUTDIR): every DIR/NAME.json (not recursive) is deformed into
OUTDIR/NAME.<ext>, where <ext> is the extension of that session's own mesh (NAME.ply for a
session on a .ply scan; --format EXT for another), and with --screenshot also OUTDIR/NAME.png.
The cases run as Dask tasks: an embedded local cluster (one worker process per core, on
127.0.0.1), or an existing cluster with --scheduler tcp://HOST:PORT or $DASK_SCHEDULER_ADDRESS.
Each worker keeps each mesh's built graph, so sessions on one scan pay simplification once per
worker. A case that fails, crashes or passes --timeout is its own error row, the others finish;
Ctrl-C leaves no partial files. The files are byte for byte those of one `edgedeform deform`.
Exit status 2 when any case could not be deformed.
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    from edgedeform.app.commands.check import add_batch_engine_options

    parser = subparsers.add_parser(
        "deform",
        help="deform the mesh of a session file (or a folder of them) and write the result",
        description="Load SESSION.json (mesh, graph settings, fixed and moved key points), solve, "
        "and write the deformed mesh atomically. The input mesh is never overwritten.",
        epilog=BATCH_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("session", nargs="?", help="session file (.json)")
    parser.add_argument("--batch", metavar="DIR", help="deform every NAME.json of DIR instead")
    parser.add_argument(
        "-o", "--output", required=True,
        help=f"deformed mesh ({MESH_SUFFIXES}); with --batch: the output folder",
    )  # fmt: skip
    parser.add_argument(
        "--screenshot", nargs="?", const=True, default=None,
        help="also render the result to this PNG (with --batch: a flag, NAME.png each)",
    )  # fmt: skip
    parser.add_argument("--graph-out", help="also write the deformed graph (.vtp)")
    parser.add_argument(
        "--displacement", action="store_true",
        help="add point data 'displacement' (n, 3) and 'displacement_magnitude' (n,) to the "
        "output (.vtp or .vtk), to colour and measure it in ParaView; the input's point data "
        "are kept",
    )  # fmt: skip
    parser.add_argument("--camera", default=DEFAULT_VIEW, choices=VIEW_NAMES)
    parser.add_argument("--format", metavar="EXT",
                        help="with --batch: mesh extension of the outputs (the input's)")
    parser.add_argument("--jobs", type=int, help="with --batch: local worker processes (cores)")
    parser.add_argument("--timeout", type=float, help="with --batch: seconds per case (none)")
    parser.add_argument("--json", action="store_true",
                        help="with --batch: one JSON line per case on stdout")  # fmt: skip
    add_batch_engine_options(parser)
    return parser


def _run_batch(args: argparse.Namespace) -> int:
    import sys

    from edgedeform.app.checks.batch import BatchError, Progress, run_deform_batch
    from edgedeform.app.checks.regression import session_files
    from edgedeform.app.commands.check import check_engine_options, tls_options, warn

    if args.graph_out:
        raise BatchError("--graph-out goes with a single SESSION, not with --batch.")
    scheduler = check_engine_options(args)
    progress = Progress("deform", len(session_files(args.batch)), sys.stderr)
    results = run_deform_batch(
        args.batch, args.output, screenshot=bool(args.screenshot), camera=args.camera,
        fmt=args.format, engine=args.engine, scheduler=scheduler, jobs=args.jobs,
        timeout=args.timeout, ship_inputs=args.ship_inputs, progress=progress,
        tls=tls_options(args), warn=warn,
    )  # fmt: skip
    for result in results:
        if args.json:
            print(result.to_json())
        elif result.status == "ok":
            print(f"{result.name}: wrote {result.mesh}"
                  + (f" and {result.screenshot}" if result.screenshot else ""))  # fmt: skip
        else:
            print(f"{result.name}: ERROR {result.message}")
    if not args.json:
        failed = sum(r.status != "ok" for r in results)
        print(f"{len(results) - failed} deformed, {failed} errors")
    return max((r.exit_status for r in results), default=0)


def run(args: argparse.Namespace) -> int:
    from edgedeform.app.progress import terminal_progress
    from edgedeform.core.errors import SessionError
    from edgedeform.core.graph import graph_polydata
    from edgedeform.core.mesh_bytes import check_point_data_fits
    from edgedeform.core.output import (
        MESH_OUTPUT_EXTENSIONS,
        Outputs,
        check_point_data_output,
        with_displacement,
    )
    from edgedeform.core.session import build_deformer, load_session

    if (args.session is None) == (args.batch is None):
        raise SessionError("give either one SESSION or --batch DIR.")
    if args.batch:
        if args.displacement:
            raise SessionError("--displacement goes with a single SESSION, not with --batch.")
        return _run_batch(args)
    for value, name in ((args.format, "--format"), (args.jobs, "--jobs"),
                        (args.timeout, "--timeout"), (args.scheduler, "--scheduler"),
                        (args.tls_ca_file, "--tls-ca-file"), (args.tls_cert, "--tls-cert"),
                        (args.tls_key, "--tls-key")):  # fmt: skip
        if value is not None:
            raise SessionError(f"{name} goes with --batch.")
    if args.screenshot is True:
        raise SessionError("--screenshot needs a PNG path for a single SESSION.")
    session = load_session(args.session)
    # Every output path is checked (and its temporary file made) before any work; the files are
    # renamed into place only when all of them were written, so a failure leaves none.
    if args.displacement:
        check_point_data_output(args.output)
    with Outputs(protected=[session.mesh, args.session]) as outputs:
        mesh_out = outputs.add(args.output, MESH_OUTPUT_EXTENSIONS)
        graph_out = outputs.add(args.graph_out, (".vtp", ".vtk")) if args.graph_out else None
        shot = outputs.add(args.screenshot, (".png",)) if args.screenshot else None
        deformer = build_deformer(session, terminal_progress("simplifying"))
        check_point_data_fits(deformer.mesh, mesh_out)  # before the solve, not after it
        result = deformer.deform()
        saved = with_displacement(result, deformer.mesh.points) if args.displacement else result
        outputs.write_mesh(mesh_out, saved)
        if graph_out:
            graph = graph_polydata(deformer.node_positions(), deformer.graph_edges,
                                   deformer.node_vertex_ids)  # fmt: skip
            outputs.write_mesh(graph_out, graph)
        if shot:
            from edgedeform.app.checks.regression import (
                render_metadata,
                render_result,
                session_sha256,
            )

            # The same text chunks as `edgedeform render` writes: how the image was made.
            metadata = render_metadata(args.camera, RENDER_SIZE, session_sha256(args.session))
            outputs.write(shot, lambda temp: render_result(
                result, temp, reference_bounds=deformer.mesh.bounds, camera=args.camera,
                size=RENDER_SIZE, metadata=metadata))  # fmt: skip
        written = outputs.commit()
    stats = deformer.stats
    print(
        f"deformed {session.mesh.name}: {deformer.n_nodes} nodes, {stats.iterations} iterations "
        f"({stats.stop_reason}), solve {stats.solve_ms:.1f} ms, blend {stats.blend_ms:.1f} ms"
    )
    for path in written:
        print(f"wrote {path}")
    return 0
