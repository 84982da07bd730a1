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
    upgrade.add_argument(
        "--energy", choices=["sums", "scale-free"], default=None,
        help="for version 1 sessions of the options form only: 'sums' if it was saved before "
        "the scale-free energy (main before 138e363, 2026-12-15), 'scale-free' if since",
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
    era = session_era(read_session_document(source), str(source), args.energy)
    session = load_session(source, v1_energy=args.energy)
    with Outputs([source, session.mesh]) as outputs:  # never the input, never its mesh
        target = outputs.add(args.output, (".json",))
        text = session_text(session, base=target.parent)
        outputs.write(target, lambda temp: temp.write_text(text, encoding="utf-8"))
        outputs.commit()
    print(f"{source}: written {era.written}; wrote {target} (version {SESSION_VERSION}, "
          f'every setting explicit, energy "{session.solver.energy}")')  # fmt: skip
    return 0


SUBCOMMANDS = {"upgrade": (add_upgrade, run_upgrade)}


def run(args: argparse.Namespace) -> int:
    return SUBCOMMANDS[args.session_command][1](args)
