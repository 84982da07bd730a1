"""``edgedeform session …``: work on session files themselves.

``session upgrade OLD.json -o NEW.json [--energy sums|scale-free]`` reads a session of any earlier
version with the rules and defaults it was written under (``core.session_versions``) and writes
it as a current-version session with every setting explicit, so that it gives the same mesh.
Further subcommands join ``SUBCOMMANDS`` (one ``add_<name>`` / ``run_<name>`` pair each).
"""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "session",
        help="work on session files (upgrade an old session to the current version)",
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


SUBCOMMANDS = {"upgrade": (add_upgrade, run_upgrade)}


def run(args: argparse.Namespace) -> int:
    return SUBCOMMANDS[args.session_command][1](args)
