"""``edgedeform graph MESH --nodes N -o GRAPH.vtp``: the key points and graph edges of a mesh."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "graph",
        help="extract the key points and deformation graph of a mesh",
        description="Simplify MESH by directed edge collapse and write the key points (point "
        "data 'vertex_id': their index in MESH) and the graph edges (lines) as a VTP file.",
    )
    parser.add_argument("mesh", help="input mesh (STL, PLY, OBJ, VTK, VTP, OFF)")
    parser.add_argument("--nodes", type=int, default=200, help="number of key points (200)")
    parser.add_argument("-o", "--output", required=True, help="graph file to write (.vtp)")
    return parser


def run(args: argparse.Namespace) -> int:
    from app.progress import terminal_progress
    from core.collapse import simplify
    from core.errors import MeshValidationError
    from core.graph import graph_polydata
    from core.intake import prepare_mesh, read_mesh
    from core.output import Outputs

    with Outputs(protected=[args.mesh]) as outputs:  # checked before any work
        out = outputs.add(args.output, (".vtp", ".vtk"))
        tri = prepare_mesh(read_mesh(args.mesh), source=args.mesh)
        if len(tri.vertices) < args.nodes:
            raise MeshValidationError(
                f"{args.mesh} has {len(tri.vertices)} usable vertices, fewer than "
                f"--nodes {args.nodes}."
            )
        keypoints = simplify(tri.vertices, tri.faces, args.nodes,
                             terminal_progress("simplifying"))  # fmt: skip
        graph = graph_polydata(
            tri.vertices[keypoints.node_vertices],
            keypoints.graph_edges,
            tri.vertex_to_user[keypoints.node_vertices],
        )
        outputs.write_mesh(out, graph)
        outputs.commit()
    note = " (no valid collapse left)" if keypoints.stopped_early else ""
    print(
        f"wrote {args.output}: {graph.n_points} key points{note}, "
        f"{len(keypoints.graph_edges)} graph edges"
    )
    return 0
