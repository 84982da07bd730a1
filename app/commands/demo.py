"""``edgedeform demo``: bend the sample bar headless; write the session, the mesh and a PNG."""

from __future__ import annotations

import argparse
from pathlib import Path

from edgedeform.app.commands.options import add_option_arguments, options_from_args
from edgedeform.app.paths import SAMPLES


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
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.session import session_from_deformer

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


def _make_folder(folder: Path) -> list[Path]:
    """Create ``folder`` and missing parents; returns the folders created, deepest first."""
    created = []
    probe = folder
    while not probe.exists() and probe != probe.parent:
        created.append(probe)
        probe = probe.parent
    folder.mkdir(parents=True, exist_ok=True)
    return created


def run(args: argparse.Namespace) -> int:
    import contextlib

    from edgedeform.app.annotate import annotate_deformer
    from edgedeform.app.commands.options import check_number
    from edgedeform.core.output import MESH_OUTPUT_EXTENSIONS, Outputs
    from edgedeform.core.session import session_text

    graph, solver = options_from_args(args)  # checked before any work
    check_number(args.angle, "--angle", low=-360.0, high=360.0)
    mesh_path = Path(args.mesh)
    out = Path(args.output_dir)
    stem = mesh_path.stem
    created = _make_folder(out)
    try:
        with Outputs(protected=[mesh_path]) as outputs:
            session_path = outputs.add(out / f"{stem}_session.json", (".json",))
            mesh_out = outputs.add(out / f"{stem}_deformed.ply", MESH_OUTPUT_EXTENSIONS)
            png = outputs.add(out / f"{stem}_deformed.png", (".png",))
            deformer, session = bend_session(mesh_path, args.angle, graph, solver)
            result = deformer.deform()
            # The session names its mesh relative to its own folder (as save_session does).
            text = session_text(session, base=session_path.parent)
            outputs.write(session_path, lambda temp: temp.write_text(text, encoding="utf-8"))
            outputs.write_mesh(mesh_out, result)
            title = (f"{mesh_path.name} bent by {args.angle:g} degrees: one end fixed, the "
                     "other moved")  # fmt: skip
            outputs.write(png, lambda temp: annotate_deformer(deformer, result, temp,
                                                              title=title))  # fmt: skip
            outputs.commit()
    except BaseException:
        for folder in created:  # leave no empty folders behind
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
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
