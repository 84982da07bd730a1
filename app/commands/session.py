"""``edgedeform session …``: write and upgrade session files headless.

``session new MESH -o S.json [--hold-sphere X Y Z R] [--move-sphere X Y Z R DX DY DZ]
[--hold FILE… --hold-radius R] [--hold-sel F] [--move-sel F DX DY DZ] [--from SRC --to DST]
[--fix-point X Y Z] [--move-point X Y Z TX TY TZ]``: a session whose regions and landmarks are
stored by definition (``core.regions``), checked against the mesh before it is written.

``session upgrade OLD.json -o NEW.json [--energy sums|scale-free]`` reads a session of any earlier
version with the rules and defaults it was written under (``core.session_versions``) and writes
it as a current-version session with every setting explicit, so that it gives the same mesh.
Each subcommand is one ``add_<name>`` / ``run_<name>`` pair in ``SUBCOMMANDS``.
"""

from __future__ import annotations

import argparse

from edgedeform.app.commands import MESH_SUFFIXES
from edgedeform.app.commands.options import add_option_arguments

NEW_EPILOG = """\
Regions are held where they are, or moved by DX DY DZ (mesh units); key points in a region are
held exactly, other vertices softly. Landmarks (--from/--to, --fix-point, --move-point) bind to
the closest surface point. Coordinates are in the mesh's frame (landmark files in Slicer's RAS
are converted). The session is checked against the mesh (every region selects a vertex, every
landmark lies on the surface) before it is written; `edgedeform deform S.json -o OUT` runs it.
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "session",
        help="write session files headless (session new) and upgrade old ones (session upgrade)",
        description="Work on session files themselves.",
    )
    actions = parser.add_subparsers(dest="session_command", metavar="ACTION", required=True)
    for add in SUBCOMMANDS.values():
        add[0](actions)
    return parser


def add_upgrade(actions) -> None:
    from edgedeform.core.session_versions import SESSION_VERSION

    upgrade = actions.add_parser(
        "upgrade",
        help=f"rewrite an old session as a version {SESSION_VERSION} session that gives the "
        "same mesh",
        description="Read OLD.json with the rules and defaults of the version that wrote it and "
        f"write it as a version {SESSION_VERSION} session with every setting explicit (the same "
        "mesh, constraints and results). Version 1 sessions of the form main wrote from "
        "2026-12-15 were written both before and after the energy changed (commit 138e363): "
        "say which with --energy. The input is never changed.",
    )
    upgrade.add_argument("session", metavar="OLD.json", help="session to upgrade")
    upgrade.add_argument("-o", "--output", required=True, metavar="NEW.json",
                         help="upgraded session to write (not OLD.json)")  # fmt: skip
    which = upgrade.add_mutually_exclusive_group()
    which.add_argument(
        "--energy", choices=["sums", "scale-free"], default=None,
        help="for version 1 sessions of the options form only: 'sums' if it was saved before "
        "the scale-free energy (main before 138e363, 2026-12-15), 'scale-free' if since",
    )  # fmt: skip
    which.add_argument(
        "--reference-mesh", metavar="MESH", default=None,
        help="instead of --energy: the mesh the session gave then (a check --reference-mesh, "
        "a deform output); the rules under which the session gives that mesh are chosen",
    )  # fmt: skip


def run_upgrade(args: argparse.Namespace) -> int:
    from pathlib import Path

    from edgedeform.core.output import Outputs
    from edgedeform.core.session import (
        load_session,
        read_session_document,
        session_era,
        session_text,
    )
    from edgedeform.core.session_versions import SESSION_VERSION

    source = Path(args.session)
    energy = args.energy
    if args.reference_mesh is not None:
        energy = _energy_of_reference(source, Path(args.reference_mesh))
    era = session_era(read_session_document(source), str(source), energy)
    session = load_session(source, v1_energy=energy)
    with Outputs([source, session.mesh]) as outputs:  # never the input, never its mesh
        target = outputs.add(args.output, (".json",))
        text = session_text(session, base=target.parent)
        outputs.write(target, lambda temp: temp.write_text(text, encoding="utf-8"))
        outputs.commit()
    print(f"{source}: written {era.written}; wrote {target} (version {SESSION_VERSION}, "
          f'every setting explicit, energy "{session.solver.energy}")')  # fmt: skip
    return 0


def _energy_of_reference(source, reference) -> str | None:
    """The ``--energy`` under which the session gives ``reference`` (within
    ``REPRODUCED`` of its bounding-box diagonal), None when its form needs none; SessionError
    when neither or both do."""
    import numpy as np
    from edgedeform.core.errors import SessionError
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.session import build_deformer, load_session
    from edgedeform.core.session import read_session_document as read
    from edgedeform.core.session_versions import REPRODUCED, V1_BY_ENERGY, v1_era

    if not _needs_energy(read(source), v1_era):
        return None
    points = np.asarray(read_mesh(reference).points, dtype=np.float64)
    distances = {}
    for energy in V1_BY_ENERGY:
        try:
            session = load_session(source, v1_energy=energy)
        except SessionError:
            continue  # it cannot have been written under these rules (its graph, say)
        deformer = build_deformer(session)
        if deformer.mesh.n_points != len(points):
            raise SessionError(f"{reference} has {len(points)} points, the session's mesh "
                               f"{deformer.mesh.n_points}: not the mesh it gave.")  # fmt: skip
        result = np.asarray(deformer.deform().points, dtype=np.float64)
        distances[energy] = float(np.abs(result - points).max() / deformer.mesh.length)
    matching = [energy for energy, d in distances.items() if d < REPRODUCED]
    if len(matching) != 1:
        found = ", ".join(f"{e} {d:.2g}" for e, d in distances.items())
        raise SessionError(f"{source}: {reference} is not the mesh of one energy (largest "
                           f"distance over the diagonal: {found}); give --energy.")  # fmt: skip
    return matching[0]


def _needs_energy(document, v1_era) -> bool:
    return (isinstance(document, dict) and document.get("edgedeform_session") == 1
            and v1_era(document) is None)  # fmt: skip


def add_new(actions) -> None:
    new = actions.add_parser(
        "new",
        help="a new session on MESH with held and moved regions and landmarks",
        description="Write a session on MESH that holds and moves regions (spheres, landmark "
        "files with a radius, .sel files) and landmarks.",
        epilog=NEW_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    new.add_argument("mesh", help=f"the mesh ({MESH_SUFFIXES})")
    new.add_argument("-o", "--output", required=True, help="session file to write (.json)")
    new.add_argument("--hold-sphere", nargs=4, type=float, action="append", default=[],
                     metavar=("X", "Y", "Z", "R"), help="hold the surface within R of a point")
    new.add_argument("--move-sphere", nargs=7, type=float, action="append", default=[],
                     metavar=("X", "Y", "Z", "R", "DX", "DY", "DZ"),
                     help="move the surface within R of a point by DX DY DZ")
    new.add_argument("--hold", nargs="+", action="extend", default=[], metavar="FILE",
                     help="landmark files whose points hold the surface within --hold-radius")
    new.add_argument("--hold-radius", type=float, metavar="R",
                     help="radius around the --hold points (mesh units)")
    new.add_argument("--hold-sel", action="append", default=[], metavar="FILE",
                     help="hold the vertices a .sel file marks 0 or 2")
    new.add_argument("--move-sel", nargs=4, action="append", default=[],
                     metavar=("FILE", "DX", "DY", "DZ"),
                     help="hold a .sel file's 0 vertices, move its 2 vertices by DX DY DZ")
    new.add_argument("--from", dest="source", metavar="SRC",
                     help="landmark file: where the landmarks are")
    new.add_argument("--to", dest="target", metavar="DST",
                     help="landmark file: where they go (same labels)")
    new.add_argument("--fix-point", nargs=3, type=float, action="append", default=[],
                     metavar=("X", "Y", "Z"), help="hold a surface point (a landmark)")
    new.add_argument("--move-point", nargs=6, type=float, action="append", default=[],
                     metavar=("X", "Y", "Z", "TX", "TY", "TZ"),
                     help="move a surface point to TX TY TZ (a landmark)")
    add_option_arguments(new, "graph", "solver")


def _floats(words, flag: str) -> tuple[float, ...]:
    from edgedeform.core.errors import SessionError

    try:
        values = tuple(float(w) for w in words)
    except ValueError:
        raise SessionError(f"{flag} takes numbers, not {' '.join(words)!r}.") from None
    import math

    if not all(math.isfinite(v) for v in values):
        raise SessionError(f"{flag} takes finite numbers.")
    return values


def run_new(args: argparse.Namespace) -> int:
    from pathlib import Path

    from edgedeform.app.commands.options import check_number, options_from_args
    from edgedeform.app.progress import terminal_progress
    from edgedeform.core.errors import SessionError
    from edgedeform.core.intake import check_input_file, file_sha256
    from edgedeform.core.landmarks import mesh_space, pair_landmarks, read_landmarks
    from edgedeform.core.output import Outputs
    from edgedeform.core.regions import Region, SessionLandmark
    from edgedeform.core.session import Session, build_deformer, session_text

    graph_options, solver_options = options_from_args(args)
    check_number(args.hold_radius, "--hold-radius", low=0.0, low_open=True, high=1e300)
    if bool(args.hold) != (args.hold_radius is not None):
        raise SessionError("--hold and --hold-radius go together.")
    if (args.source is None) != (args.target is None):
        raise SessionError("--from and --to go together.")
    mesh = Path(args.mesh)
    check_input_file(mesh)
    regions: list[Region] = []
    for i, (x, y, z, r) in enumerate(_floats(v, "--hold-sphere") for v in args.hold_sphere):
        check_number(r, "--hold-sphere R", low=0.0, low_open=True, high=1e300)
        regions.append(Region(f"hold sphere {i + 1}", "sphere", r, center=(x, y, z)))
    for i, values in enumerate(_floats(v, "--move-sphere") for v in args.move_sphere):
        check_number(values[3], "--move-sphere R", low=0.0, low_open=True, high=1e300)
        regions.append(Region(f"move sphere {i + 1}", "sphere", values[3],
                              center=values[:3], by=values[4:]))  # fmt: skip
    for path in args.hold:
        read_landmarks(path)  # checked now, read again when the session runs
        regions.append(Region(f"hold {Path(path).name}", "landmarks", args.hold_radius,
                              path=Path(path)))  # fmt: skip
    for path in args.hold_sel:
        regions.append(Region(f"hold {Path(path).name}", "sel", path=Path(path)))
    for path, *offset in args.move_sel:
        regions.append(Region(f"move {Path(path).name}", "sel", path=Path(path),
                              by=_floats(offset, "--move-sel")))  # fmt: skip
    landmarks: list[SessionLandmark] = []
    unplaced: tuple[str, ...] = ()
    if args.source:
        pairs = pair_landmarks(read_landmarks(args.source), read_landmarks(args.target),
                               mesh_space(mesh))  # fmt: skip
        landmarks += [SessionLandmark(label, tuple(map(float, at)), tuple(map(float, to)))
                      for label, at, to in zip(pairs.labels, pairs.at, pairs.to, strict=True)]
        unplaced = pairs.unplaced
    taken = {m.label for m in landmarks}
    for values in [*args.fix_point, *[v for v in args.move_point]]:
        number = len(landmarks) + 1
        while f"point {number}" in taken:
            number += 1
        label = f"point {number}"
        taken.add(label)
        to = tuple(values[3:]) if len(values) == 6 else None
        landmarks.append(SessionLandmark(label, tuple(values[:3]), to))
    session = Session(mesh, graph_options, solver_options, mesh_sha256=file_sha256(mesh),
                      landmarks=landmarks, regions=regions)  # fmt: skip
    protected = [mesh, args.source, args.target, *args.hold, *args.hold_sel,
                 *(m[0] for m in args.move_sel)]  # fmt: skip
    with Outputs(protected) as outputs:
        out = outputs.add(args.output, (".json",))
        deformer = build_deformer(session, terminal_progress("simplifying"))  # the check
        text = session_text(session, base=out.parent)
        outputs.write(out, lambda temp: temp.write_text(text, encoding="utf-8"))
        outputs.commit()
    soft = len(deformer.soft_fixed_vertex_ids) + len(deformer.soft_moved_targets)
    exact = len(deformer.fixed_vertex_ids) + len(deformer.moved_targets)
    print(f"wrote {out}: {len(regions)} regions ({exact} key points held exactly, {soft} "
          f"vertices softly), {len(landmarks)} landmarks, {deformer.n_nodes} nodes")
    if unplaced:  # Slicer control points without a defined position
        print(f"not placed, left out: {', '.join(unplaced)}")
    return 0


SUBCOMMANDS = {"new": (add_new, run_new), "upgrade": (add_upgrade, run_upgrade)}


def run(args: argparse.Namespace) -> int:
    return SUBCOMMANDS[args.session_command][1](args)
