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
    from core.output import MESH_OUTPUT_EXTENSIONS, check_output_path, write_mesh
    from core.session import build_deformer, load_session

    session = load_session(args.session)
    protected = [session.mesh, args.session]
    # Every output path is checked before any work, so a bad one leaves nothing behind.
    check_output_path(args.output, protected, MESH_OUTPUT_EXTENSIONS)
    if args.screenshot:
        check_output_path(args.screenshot, protected, (".png",))
    if args.graph_out:
        check_output_path(args.graph_out, protected, (".vtp", ".vtk"))
    deformer = build_deformer(session, terminal_progress("simplifying"))
    result = deformer.deform()
    written = [write_mesh(result, args.output, protected)]
    if args.graph_out:
        graph = graph_polydata(deformer.node_positions(), deformer.graph_edges,
                               deformer.node_vertex_ids)  # fmt: skip
        written.append(write_mesh(graph, args.graph_out, protected))
    if args.screenshot:
        from app.render import render_mesh

        written.append(
            render_mesh(
                result, args.screenshot, camera=args.camera, reference_bounds=deformer.mesh.bounds
            )  # fmt: skip
        )
    stats = deformer.stats
    print(
        f"deformed {session.mesh.name}: {deformer.n_nodes} nodes, {stats.iterations} iterations "
        f"({stats.stop_reason}), solve {stats.solve_ms:.1f} ms, blend {stats.blend_ms:.1f} ms"
    )
    for path in written:
        print(f"wrote {path}")
    return 0
