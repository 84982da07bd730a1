"""``edgedeform graph MESH --nodes N -o GRAPH.vtp``: the key points and graph edges of a mesh."""

from __future__ import annotations

import argparse

from edgedeform.app.commands.options import add_option_arguments, options_from_args


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "graph",
        help="extract the key points and deformation graph of a mesh",
        description="Pick the key points of MESH with the graph options a session uses "
        "(the paper's directed edge collapse or farthest-point sampling: --sampling; each "
        "option's default is listed below) and write them (point data 'vertex_id': their "
        "index in MESH) and the graph edges (lines) as a VTP file.",
    )
    parser.add_argument("mesh", help="input mesh (STL, PLY, OBJ, VTK, VTP, OFF)")
    parser.add_argument("-o", "--output", required=True, help="graph file to write (.vtp)")
    add_option_arguments(parser, "graph")
    return parser


def run(args: argparse.Namespace) -> int:
    from edgedeform.app.progress import terminal_progress
    from edgedeform.core.graph import build_graph, graph_polydata
    from edgedeform.core.intake import prepare_mesh, read_mesh
    from edgedeform.core.output import Outputs

    options, _ = options_from_args(args)  # checked before any work
    with Outputs(protected=[args.mesh]) as outputs:  # so is the output path
        out = outputs.add(args.output, (".vtp", ".vtk"))
        tri = prepare_mesh(read_mesh(args.mesh), source=args.mesh)
        # The same pipeline as Deformer: these are exactly the key points a session may name.
        graph = build_graph(tri, options, terminal_progress("building the graph"))
        polydata = graph_polydata(graph.rest_positions, graph.edges, graph.node_vertex_ids)
        outputs.write_mesh(out, polydata)
        outputs.commit()
    note = " (no valid collapse left)" if graph.stopped_early else ""
    print(
        f"wrote {args.output}: {graph.n_nodes} key points{note}, {len(graph.edges)} graph edges"
    )
    return 0
