"""``edgedeform deform SESSION.json -o OUT``: re-run a saved deformation headless."""

from __future__ import annotations

import argparse

from app.commands import MESH_SUFFIXES


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "deform",
        help="deform the mesh of a session file and write the result",
        description="Load SESSION.json (mesh, graph settings, fixed and moved key points), solve, "
        "and write the deformed mesh atomically. The input mesh is never overwritten.",
    )
    parser.add_argument("session", help="session file (.json)")
    parser.add_argument("-o", "--output", required=True, help=f"deformed mesh ({MESH_SUFFIXES})")
    parser.add_argument("--screenshot", help="also render the result to this PNG")
    parser.add_argument("--graph-out", help="also write the deformed graph (.vtp)")
    parser.add_argument("--camera", default="iso", choices=["iso", "front", "side", "top"])
    return parser


def run(args: argparse.Namespace) -> int:
    from app.progress import terminal_progress
    from core.graph import graph_polydata
    from core.output import MESH_OUTPUT_EXTENSIONS, Outputs
    from core.session import build_deformer, load_session

    session = load_session(args.session)
    # Every output path is checked (and its temporary file made) before any work; the files are
    # renamed into place only when all of them were written, so a failure leaves none.
    with Outputs(protected=[session.mesh, args.session]) as outputs:
        mesh_out = outputs.add(args.output, MESH_OUTPUT_EXTENSIONS)
        graph_out = outputs.add(args.graph_out, (".vtp", ".vtk")) if args.graph_out else None
        shot = outputs.add(args.screenshot, (".png",)) if args.screenshot else None
        deformer = build_deformer(session, terminal_progress("simplifying"))
        result = deformer.deform()
        outputs.write_mesh(mesh_out, result)
        if graph_out:
            graph = graph_polydata(deformer.node_positions(), deformer.graph_edges,
                                   deformer.node_vertex_ids)  # fmt: skip
            outputs.write_mesh(graph_out, graph)
        if shot:
            from app.render import render_mesh

            outputs.write(shot, lambda temp: render_mesh(
                result, temp, camera=args.camera, reference_bounds=deformer.mesh.bounds))
        written = outputs.commit()
    stats = deformer.stats
    print(
        f"deformed {session.mesh.name}: {deformer.n_nodes} nodes, {stats.iterations} iterations "
        f"({stats.stop_reason}), solve {stats.solve_ms:.1f} ms, blend {stats.blend_ms:.1f} ms"
    )
    for path in written:
        print(f"wrote {path}")
    return 0
