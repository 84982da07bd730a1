"""``edgedeform demo``: bend the sample bar headless; write the session, the mesh and a PNG."""

from __future__ import annotations

import argparse

from app.commands.options import add_option_arguments, options_from_args
from app.paths import SAMPLES


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "demo",
        help="bend a sample mesh headless and write the result and a PNG",
        description="Fix one end of the sample bar, lift the other end through 45 degrees, "
        "and write the session, the deformed mesh and an off-screen render.",
    )
    parser.add_argument("--mesh", default=str(SAMPLES / "bar.ply"), help="mesh to bend")
    parser.add_argument("--angle", type=float, default=45.0, help="bend angle in degrees (45)")
    parser.add_argument("--output-dir", default="out/demo", help="folder for the results")
    add_option_arguments(parser, "graph", "solver")
    return parser


def bend_session(mesh_path, angle_deg: float, graph=None, solver=None):
    """A session that fixes the key points of the first tenth of the mesh along its longest axis
    and turns those of the last tenth about the middle by ``angle_deg`` (a cantilever bend)."""
    import numpy as np

    from core import Deformer
    from core.intake import read_mesh
    from core.session import session_from_deformer

    deformer = Deformer(read_mesh(mesh_path), graph, solver)
    p = deformer.rest_positions
    extent = np.ptp(p, axis=0)
    axis = int(np.argmax(extent))  # the long axis
    up = int(np.argsort(extent)[1])  # bend towards the next longest
    low, high = p[:, axis].min(), p[:, axis].max()
    start = p[:, axis] < low + 0.1 * (high - low)
    end = p[:, axis] > high - 0.1 * (high - low)
    pivot = p.mean(axis=0)
    theta = np.radians(angle_deg)
    turn = np.eye(3)
    turn[np.ix_([axis, up], [axis, up])] = [[np.cos(theta), -np.sin(theta)],
                                             [np.sin(theta), np.cos(theta)]]  # fmt: skip
    deformer.fix(deformer.node_vertex_ids[start])
    targets = (p[end] - pivot) @ turn.T + pivot
    deformer.move(dict(zip(deformer.node_vertex_ids[end].tolist(), targets, strict=True)))
    return deformer, session_from_deformer(deformer, mesh_path)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.annotate import annotate_deformer
    from app.commands.options import check_number
    from core.output import write_mesh
    from core.session import save_session

    graph, solver = options_from_args(args)  # checked before any work
    check_number(args.angle, "--angle", low=-360.0, high=360.0)
    mesh_path = Path(args.mesh)
    out = Path(args.output_dir)
    deformer, session = bend_session(mesh_path, args.angle, graph, solver)
    out.mkdir(parents=True, exist_ok=True)
    stem = mesh_path.stem
    session_path = save_session(session, out / f"{stem}_session.json")
    result = deformer.deform()
    mesh_out = write_mesh(result, out / f"{stem}_deformed.ply", protected=[mesh_path])
    title = (f"{mesh_path.name} bent by {args.angle:g} degrees: one end fixed, the other "
             "moved")  # fmt: skip
    png = annotate_deformer(deformer, result, out / f"{stem}_deformed.png", title=title)
    stats = deformer.stats
    print(
        f"bent {mesh_path.name} by {args.angle:g} degrees: {deformer.n_nodes} key points, "
        f"{len(deformer.fixed_vertex_ids)} fixed, {len(deformer.moved_targets)} moved; "
        f"{stats.iterations} Gauss-Newton iterations ({stats.stop_reason}), "
        f"solve {stats.solve_ms:.1f} ms, blend {stats.blend_ms:.1f} ms"
    )
    print(f"wrote {session_path}")
    print(f"wrote {mesh_out}")
    print(f"wrote {png}")
    print(f"re-run it with: edgedeform deform {session_path} -o OUT.ply --screenshot OUT.png")
    return 0
