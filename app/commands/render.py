"""``edgedeform render SESSION.json -o OUT.png``: a deterministic off-screen render of a session's
result (or of a mesh file as it is), for baselines and reports."""

from __future__ import annotations

import argparse

from edgedeform.app.commands import MESH_SUFFIXES
from edgedeform.app.views import DEFAULT_VIEW, RENDER_SIZE
from edgedeform.app.views import VIEW_NAMES as CAMERAS


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "render",
        help="render a session's deformed mesh (or a mesh) to a PNG, off screen",
        description="Re-run the deformation of SESSION.json and render the result off screen with "
        "fixed lighting, background and a camera fitted to the undeformed mesh's bounds (so the "
        "motion shows and images of one session line up). Given a mesh file instead of a "
        "session, render the mesh as it is. The same input gives the same pixels on every run; "
        "such an image is the baseline that `edgedeform check` compares with.",
    )
    parser.add_argument(
        "input", metavar="SESSION", help=f"session file (.json), or a mesh ({MESH_SUFFIXES})"
    )
    parser.add_argument("-o", "--output", required=True, help="PNG to write")
    parser.add_argument("--camera", default=DEFAULT_VIEW, choices=CAMERAS,
                        help=f"view ({DEFAULT_VIEW})")  # fmt: skip
    parser.add_argument(
        "--size", nargs=2, type=int, default=list(RENDER_SIZE), metavar=("W", "H"),
        help="image size in pixels (800 600)",
    )  # fmt: skip
    parser.add_argument(
        "--annotate", action="store_true",
        help="for a session: draw the rest shape as a ghost, fixed and moved handles with a "
        "legend, seen obliquely (not for baselines; the plain render is)",
    )  # fmt: skip
    return parser


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from edgedeform.app.checks.regression import render_metadata, render_result, session_sha256
    from edgedeform.app.commands.options import check_number
    from edgedeform.core.errors import SessionError
    from edgedeform.core.output import Outputs

    width, height = args.size
    for side in args.size:
        check_number(side, "--size", low=1, high=10_000, integer=True)
    source = Path(args.input)
    is_session = source.suffix.lower() == ".json"
    if args.annotate and not is_session:
        raise SessionError("--annotate needs a SESSION (it shows the handles and the rest shape).")
    if is_session:
        from edgedeform.core.session import build_deformer, load_session

        session = load_session(source)
        protected = [session.mesh, source]
    else:
        from edgedeform.core.intake import prepare_mesh, read_mesh

        protected = [source]
    with Outputs(protected) as outputs:  # the PNG's path is checked before any work
        png = outputs.add(args.output, (".png",))
        if is_session:
            deformer = build_deformer(session)
            result = deformer.deform()
            bounds = deformer.mesh.bounds
            what = f"{source.name} ({deformer.n_nodes} nodes, {deformer.stats.stop_reason})"
        else:
            result = read_mesh(source)
            prepare_mesh(result, source=str(source))  # the same checks as for deforming it
            bounds = result.bounds
            what = source.name
        if args.annotate:
            from edgedeform.app.annotate import annotate_deformer

            outputs.write(png, lambda temp: annotate_deformer(
                deformer, result, temp, size=(width, height), title=source.name))  # fmt: skip
        else:
            # How the image was made, in its text chunks: `check` renders the same way.
            metadata = render_metadata(args.camera, (width, height),
                                       session_sha256(source) if is_session else None,
                                       role="baseline" if is_session else "mesh")  # fmt: skip
            outputs.write(png, lambda temp: render_result(
                result, temp, reference_bounds=bounds, camera=args.camera, size=(width, height),
                metadata=metadata,
            ))  # fmt: skip
        written = outputs.commit()[0]
    print(f"rendered {what}: wrote {written}")
    return 0
