"""``edgedeform warp MESH --from SRC --to DST [--hold HOLD --hold-radius R] -o OUT``: move
landmarks in world coordinates to their targets, hold regions, and say how close each got."""

from __future__ import annotations

import argparse

from edgedeform.app.commands import MESH_SUFFIXES
from edgedeform.app.commands.options import add_option_arguments

FORMATS = ("Slicer .mrk.json, .fcsv or control points table, CSV/TSV/text label,x,y,z or x,y,z, "
           "or a point set in a mesh format")

EPILOG = """\
Landmarks are paired by label (a point set in a mesh format is labelled by point index). Each
source landmark binds to the closest point of the surface (a triangle and barycentric
coordinates; refused, with its label, when farther than 2 % of the mesh's diagonal) and is pulled
to its target; the points of each --hold file hold the surface within --hold-radius of them where
it is. Files in Slicer's RAS frame are converted to the mesh's (its SPACE= header tag, else LPS).
Slicer control points without a defined position (positionStatus undefined, preview or
missing) are left out and listed. --json writes {"landmarks": [{"label", "target", "reached",
"residual"}], "rms", "max", "held", "not_placed"} in mesh units, measured on the output mesh as
written. Exit status 1 when a residual exceeds
--max-residual, 2 for a bad input (no output is written then).
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "warp",
        help="move landmarks (Slicer markups, CSV) to their targets, holding regions",
        description="Warp MESH so that the landmarks of --from reach those of --to, with the "
        "surface around the --hold points held where it is; report each landmark's residual.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("mesh", help=f"input mesh ({MESH_SUFFIXES})")
    parser.add_argument("--from", dest="source", required=True, metavar="SRC",
                        help=f"landmarks where they are ({FORMATS})")  # fmt: skip
    parser.add_argument("--to", dest="target", required=True, metavar="DST",
                        help="the same labels where they go")  # fmt: skip
    parser.add_argument("--hold", nargs="+", default=[], metavar="HOLD",
                        help="landmark files whose points hold the surface around them")
    parser.add_argument("--hold-radius", type=float, metavar="R",
                        help="radius of the held surface around each --hold point (mesh units)")
    parser.add_argument("-o", "--output", required=True, help=f"warped mesh ({MESH_SUFFIXES})")
    parser.add_argument("--json", metavar="REPORT.json", help="write the report as JSON")
    parser.add_argument("--session-out", metavar="S.json",
                        help="write the session (edgedeform deform re-runs it to the same bytes)")
    parser.add_argument("--landmarks-out", metavar="FILE",
                        help="write the warped landmarks (.mrk.json in the --from file's frame, "
                        "or .csv)")  # fmt: skip
    parser.add_argument("--max-residual", type=float, metavar="D",
                        help="exit status 1 when a landmark misses its target by more than D")
    add_option_arguments(parser, "graph", "solver")
    return parser


def run(args: argparse.Namespace) -> int:
    import json
    import sys
    from pathlib import Path

    import numpy as np
    from edgedeform.app.commands.options import check_number, options_from_args
    from edgedeform.app.progress import terminal_progress
    from edgedeform.core.errors import LandmarkError
    from edgedeform.core.intake import check_input_file, file_sha256
    from edgedeform.core.landmarks import (
        convert,
        landmarks_csv,
        markups_json,
        mesh_space,
        pair_landmarks,
        read_landmarks,
    )
    from edgedeform.core.output import MESH_OUTPUT_EXTENSIONS, Outputs
    from edgedeform.core.regions import Region, SessionLandmark, region_constraints
    from edgedeform.core.session import Session, build_deformer, session_text

    graph_options, solver_options = options_from_args(args)
    check_number(args.hold_radius, "--hold-radius", low=0.0, low_open=True, high=1e300)
    check_number(args.max_residual, "--max-residual", low=0.0, high=1e300)
    if bool(args.hold) != (args.hold_radius is not None):
        raise LandmarkError("--hold and --hold-radius go together.")
    mesh_path = Path(args.mesh)
    check_input_file(mesh_path)
    frame = mesh_space(mesh_path)
    source = read_landmarks(args.source)
    target = read_landmarks(args.target)
    pairs = pair_landmarks(source, target, frame)
    for path in args.hold:  # every file is checked before any work
        read_landmarks(path)
    session = Session(
        mesh=mesh_path, graph=graph_options, solver=solver_options,
        mesh_sha256=file_sha256(mesh_path),
        regions=[Region(f"hold {Path(p).name}", "landmarks", args.hold_radius, path=Path(p))
                 for p in args.hold],
        landmarks=[SessionLandmark(label, tuple(float(c) for c in at), tuple(float(c) for c in to))
                   for label, at, to in zip(pairs.labels, pairs.at, pairs.to, strict=True)],
    )  # fmt: skip
    protected = [mesh_path, args.source, args.target, *args.hold]
    with Outputs(protected) as outputs:
        mesh_out = outputs.add(args.output, MESH_OUTPUT_EXTENSIONS)
        report_out = outputs.add(args.json, (".json",)) if args.json else None
        session_out = outputs.add(args.session_out, (".json",)) if args.session_out else None
        landmarks_out = None
        if args.landmarks_out:
            landmarks_out = outputs.add(args.landmarks_out, (".json", ".csv"))
        deformer = build_deformer(session, terminal_progress("simplifying"))
        result = deformer.deform()
        # Measured on the points as the output file holds them (an STL keeps float32).
        written = np.asarray(result.points).astype(_file_dtype(mesh_out, result), copy=False)
        reached = deformer.point_positions(np.asarray(written, dtype=np.float64))
        residual = np.linalg.norm(reached - pairs.to, axis=1)
        rest = np.asarray(deformer.mesh.points, dtype=np.float64)
        held = np.zeros(len(rest), dtype=bool)
        used = deformer.tri.user_to_vertex >= 0
        for region in session.regions:
            held[region_constraints(region, rest, used, mesh_path)[0]] = True
        moved_held = np.linalg.norm(np.asarray(written, dtype=np.float64)[held] - rest[held],
                                    axis=1)  # fmt: skip
        report = {
            "mesh": str(mesh_path), "output": str(mesh_out), "frame": frame,
            "landmarks": [
                {"label": label, "at": [float(c) for c in at],
                 "bound": [float(c) for c in h.rest], "surface_distance": h.distance,
                 "target": [float(c) for c in to], "reached": [float(c) for c in r],
                 "residual": float(d)}
                for label, at, to, r, d, h in zip(pairs.labels, pairs.at, pairs.to, reached,
                                                  residual, deformer.points.values(),
                                                  strict=True)
            ],
            "rms": float(np.sqrt(np.mean(residual**2))), "max": float(residual.max()),
            "held": {"vertices": int(held.sum()),
                     "max_displacement": float(moved_held.max()) if held.any() else 0.0},
            "nodes": deformer.n_nodes, "iterations": deformer.stats.iterations,
            "stop_reason": deformer.stats.stop_reason, "not_placed": list(pairs.unplaced),
        }  # fmt: skip
        outputs.write_mesh(mesh_out, result)
        if report_out:
            text = json.dumps(report, indent=2) + "\n"
            outputs.write(report_out, lambda temp: temp.write_text(text, encoding="utf-8"))
        if session_out:
            text_session = session_text(session, base=Path(session_out).parent)
            outputs.write(session_out,
                          lambda temp: temp.write_text(text_session, encoding="utf-8"))
        if landmarks_out:
            system = source.system or frame
            points = convert(reached, frame, system)
            body = (markups_json(pairs.labels, points, system)
                    if landmarks_out.suffix.lower() == ".json"
                    else landmarks_csv(pairs.labels, points, system))  # fmt: skip
            outputs.write(landmarks_out, lambda temp: temp.write_text(body, encoding="utf-8"))
        paths = outputs.commit()
    width = max(len("landmark"), *(len(label) for label in pairs.labels))
    print(f"warped {mesh_path.name}: {len(pairs.labels)} landmarks, {int(held.sum())} held "
          f"vertices, {deformer.n_nodes} nodes, {deformer.stats.iterations} iterations "
          f"({deformer.stats.stop_reason})")  # fmt: skip
    print(f"  {'landmark':<{width}}  residual")
    for label, d in zip(pairs.labels, residual, strict=True):
        print(f"  {label:<{width}}  {d:.6g}")
    print(f"RMS {report['rms']:.6g}, max {report['max']:.6g} (mesh units); held surface moved "
          f"{report['held']['max_displacement']:.6g} at most")  # fmt: skip
    if pairs.unplaced:  # Slicer control points without a defined position
        print(f"not placed, left out: {', '.join(pairs.unplaced)}")
    for path in paths:
        print(f"wrote {path}")
    if args.max_residual is not None and report["max"] > args.max_residual:
        worst = int(np.argmax(residual))
        print(f"edgedeform: landmark {pairs.labels[worst]!r} missed its target by "
              f"{residual[worst]:.6g} > --max-residual {args.max_residual:g}",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


def _file_dtype(path, mesh):
    """The coordinate type an output file stores: float32 for STL, else the points' own."""
    import numpy as np

    if path.suffix.lower() == ".stl":
        return np.float32
    return np.asarray(mesh.points).dtype
