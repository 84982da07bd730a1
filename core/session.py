"""Session files: one JSON format for the GUI and the command line.

::

    {
      "edgedeform_session": 1,
      "mesh": "relative/to/this/file.ply",      # or an absolute path
      "mesh_sha256": "…",                        # optional: refuse a different mesh
      "graph": {"nodes": 200, "k": 6, "weights": "sumner", "sampling": "collapse",
                "blending": "graph", "length_weight": 100.0},
      "solver": {"w_reg": 10.0, "w_rot": 5.0, "w_con": 30000.0, "epsilon": 1e-6,
                 "max_iterations": 50},
      "fixed": [vertex ids],
      "moved": [{"vertex": id, "to": [x, y, z]}],
      "soft_fixed": [vertex ids], "soft_moved": [...]  # optional: any vertex, held softly
    }

``graph`` and ``solver`` hold ``core.options.GraphOptions`` and ``SolverOptions``: any key may be
left out (its default applies), none may be unknown, and every value is checked against its
range. ``nodes``, ``k`` and ``weights`` may also stand at the top level (the first format, and a
quick way to write a session by hand). Objects under ``"scenario"`` (``edgedeform compare``) and
``"recovery"`` (the GUI's recovery file) belong to those tools and do not change the result; any
other key is refused, so a misspelt ``"fixd"`` cannot silently drop constraints. A UTF-8 byte
order mark is accepted.

Vertex ids are the mesh file's own point indices. Floats are written with Python's shortest
round-trip repr, so a saved session reproduces the GUI's result bit for bit.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgedeform.core.errors import EdgeDeformError, SessionError, quoted
from edgedeform.core.intake import file_sha256, read_mesh
from edgedeform.core.options import GraphOptions, SolverOptions
from edgedeform.core.output import write_text

SESSION_VERSION = 1
# Graph settings that may also stand at the top level of a session (the first format).
TOP_LEVEL_GRAPH_KEYS = ("nodes", "k", "weights")
# Objects of other tools that a session may carry; the deformation ignores them.
EXTENSION_KEYS = ("scenario", "recovery")
SESSION_KEYS = (
    "edgedeform_session", "mesh", "mesh_sha256", "graph", "solver",
    "fixed", "moved", "soft_fixed", "soft_moved", *TOP_LEVEL_GRAPH_KEYS, *EXTENSION_KEYS,
)  # fmt: skip
Target = tuple[float, float, float]


@dataclass
class Session:
    """A mesh, the graph and solver options and the constraints: all a deformation depends on."""

    mesh: Path
    graph: GraphOptions = field(default_factory=GraphOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    fixed: list[int] = field(default_factory=list)
    moved: dict[int, Target] = field(default_factory=dict)
    soft_fixed: list[int] = field(default_factory=list)
    soft_moved: dict[int, Target] = field(default_factory=dict)
    mesh_sha256: str | None = None

    def to_json(self, base: Path | None = None) -> dict[str, Any]:
        """The JSON document; the mesh path is made relative to ``base`` when it can be."""
        mesh = Path(self.mesh)
        if base is not None:
            try:
                mesh = Path(os.path.relpath(mesh.resolve(), base.resolve()))
            except ValueError:  # another drive on Windows
                mesh = mesh.resolve()
        document: dict[str, Any] = {
            "edgedeform_session": SESSION_VERSION,
            "mesh": mesh.as_posix(),
        }
        if self.mesh_sha256:
            document["mesh_sha256"] = self.mesh_sha256
        document.update(
            graph=self.graph.to_dict(),
            solver=self.solver.to_dict(),
            fixed=[int(v) for v in self.fixed],
            moved=_moved_json(self.moved),
        )
        if self.soft_fixed or self.soft_moved:
            document["soft_fixed"] = [int(v) for v in self.soft_fixed]
            document["soft_moved"] = _moved_json(self.soft_moved)
        return document


def _moved_json(moved: dict[int, Target]) -> list[dict[str, Any]]:
    return [{"vertex": int(v), "to": [float(c) for c in to]} for v, to in moved.items()]


def _fail(source: str, message: str) -> SessionError:
    return SessionError(f"{source}: {message}")


def _vertex_id(value: Any, what: str, source: str) -> int:
    # JSON booleans are Python ints, and 3.7 must not become vertex 3.
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise _fail(source, f"{what} must be a non-negative integer, not {quoted(value)}.")
    return value


def _finite(value: Any, what: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, f"{what} must be a finite number, not {quoted(value)}.")
    return float(value)


def _options(document: dict, source: str) -> tuple[GraphOptions, SolverOptions]:
    graph_raw = document.get("graph", {})
    if not isinstance(graph_raw, dict):
        raise _fail(source, '"graph" must be an object.')
    graph_raw = dict(graph_raw)
    for key in TOP_LEVEL_GRAPH_KEYS:
        if key in document:
            if key in graph_raw:
                raise _fail(source, f'"{key}" is given both at the top level and in "graph".')
            graph_raw[key] = document[key]
    try:
        graph = GraphOptions.from_dict(graph_raw, source)
        solver = SolverOptions.from_dict(document.get("solver", {}), source)
    except EdgeDeformError as exc:
        raise SessionError(str(exc)) from None
    return graph, solver


def session_from_json(document: Any, base: Path, source: str = "session") -> Session:
    """Validate a parsed JSON document; relative mesh paths are resolved against ``base``."""
    if not isinstance(document, dict):
        raise _fail(source, "the top level must be a JSON object.")
    version = document.get("edgedeform_session")
    if isinstance(version, bool) or version != SESSION_VERSION:
        raise _fail(
            source, f'not an edgedeform session (needs "edgedeform_session": {SESSION_VERSION}).'
        )
    unknown = sorted(set(document) - set(SESSION_KEYS))
    if unknown:
        raise _fail(
            source, f'unknown key {quoted(unknown[0])} (known: {", ".join(SESSION_KEYS)}).'
        )
    mesh = document.get("mesh")
    if not isinstance(mesh, str) or not mesh or "\0" in mesh:
        raise _fail(source, '"mesh" must be a path to the mesh file.')
    mesh_path = Path(mesh) if Path(mesh).is_absolute() else base / mesh
    graph, solver = _options(document, source)
    fixed = _id_list(document.get("fixed", []), '"fixed"', source)
    moved = _moved_list(document.get("moved", []), '"moved"', source)
    soft_fixed = _id_list(document.get("soft_fixed", []), '"soft_fixed"', source)
    soft_moved = _moved_list(document.get("soft_moved", []), '"soft_moved"', source)
    named = fixed + list(moved) + soft_fixed + list(soft_moved)
    if len(set(named)) != len(named):
        seen: set[int] = set()
        twice = next(v for v in named if v in seen or seen.add(v))
        raise _fail(source, f"vertex {twice} is named twice among the fixed and moved vertices.")
    sha = document.get("mesh_sha256")
    if sha is not None and not isinstance(sha, str):
        raise _fail(source, '"mesh_sha256" must be a hex string.')
    for key in EXTENSION_KEYS:
        if key in document and not isinstance(document[key], dict):
            raise _fail(source, f'"{key}" must be an object.')
    return Session(mesh_path, graph, solver, fixed, moved, soft_fixed, soft_moved, sha)


def _id_list(raw: Any, what: str, source: str) -> list[int]:
    if not isinstance(raw, list):
        raise _fail(source, f"{what} must be a list of vertex ids.")
    return [_vertex_id(v, f"each vertex id in {what}", source) for v in raw]


def _moved_list(raw: Any, what: str, source: str) -> dict[int, Target]:
    if not isinstance(raw, list):
        raise _fail(source, f'{what} must be a list of {{"vertex": id, "to": [x, y, z]}}.')
    moved: dict[int, Target] = {}
    for item in raw:
        if not isinstance(item, dict) or set(item) != {"vertex", "to"}:
            raise _fail(source, f'each {what} entry must be {{"vertex": id, "to": [x, y, z]}}.')
        vertex = _vertex_id(item["vertex"], f"each vertex id in {what}", source)
        if vertex in moved:
            raise _fail(source, f"vertex {vertex} is moved twice.")
        to = item["to"]
        if not isinstance(to, list) or len(to) != 3:
            raise _fail(source, f'the "to" of vertex {vertex} must be three numbers.')
        moved[vertex] = tuple(_finite(c, f"the target of vertex {vertex}", source) for c in to)
    return moved


def load_session(path: str | os.PathLike) -> Session:
    """Read and validate a session file (SessionError with one sentence on any problem)."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM is not an error
    except (OSError, UnicodeDecodeError) as exc:
        raise SessionError(f"cannot read the session {path} ({exc.__class__.__name__}).") from None
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(source, f"malformed JSON at line {exc.lineno}, column {exc.colno}.") from None
    except (ValueError, RecursionError) as exc:  # 5,000-digit integers, [[[[...]]]] 100,000 deep
        raise _fail(source, f"unreadable JSON ({exc.__class__.__name__}).") from None
    return session_from_json(document, path.parent, source)


def save_session(session: Session, path: str | os.PathLike) -> Path:
    """Write the session atomically; the mesh path is stored relative to the session's folder."""
    path = Path(path)
    document = session.to_json(base=path.parent)
    return write_text(path, json.dumps(document, indent=2) + "\n")


def session_from_deformer(
    deformer, mesh_path: str | os.PathLike, with_hash: bool = True
) -> Session:
    """A session describing a ``Deformer``'s mesh file, options and current constraints."""
    mesh_path = Path(mesh_path)
    return Session(
        mesh=mesh_path,
        graph=deformer.graph_options,
        solver=deformer.solver_options,
        fixed=deformer.fixed_vertex_ids,
        moved={v: tuple(float(c) for c in t) for v, t in deformer.moved_targets.items()},
        soft_fixed=deformer.soft_fixed_vertex_ids,
        soft_moved={v: tuple(float(c) for c in t) for v, t in deformer.soft_moved_targets.items()},
        mesh_sha256=file_sha256(mesh_path) if with_hash and mesh_path.is_file() else None,
    )


def build_deformer(
    session: Session,
    progress: Callable[[float], bool | None] | None = None,
    *,
    make_deformer: Callable[[Path, GraphOptions, SolverOptions], Any] | None = None,
):
    """Read the session's mesh, check its hash, build a ``Deformer`` and apply the constraints.

    ``make_deformer(mesh_path, graph, solver)``, when given, returns a fresh, unconstrained
    Deformer of that mesh equal to ``Deformer(mesh, graph, solver)`` (the batch workers' cache,
    ``app.checks.runner``); the vertex ids are then checked against its mesh.
    """
    from edgedeform.core.deformer import Deformer  # local: deformer is the heavier import

    if not Path(session.mesh).is_file():
        raise SessionError(f"the session's mesh {session.mesh} does not exist.")
    if session.mesh_sha256 and file_sha256(session.mesh) != session.mesh_sha256:
        raise SessionError(
            f"the mesh {session.mesh} differs from the one this session was made on "
            "(hash mismatch)."
        )
    named = session.fixed + list(session.moved) + session.soft_fixed + list(session.soft_moved)

    def check_vertex_ids(n_points: int) -> None:
        if named and max(named) >= n_points:
            raise SessionError(
                f"the session names vertex {max(named)}, but {session.mesh} has {n_points} "
                "points."
            )

    if make_deformer is None:
        mesh = read_mesh(session.mesh)
        check_vertex_ids(mesh.n_points)
        deformer = Deformer(mesh, session.graph, session.solver, progress=progress)
    else:
        deformer = make_deformer(Path(session.mesh), session.graph, session.solver)
        check_vertex_ids(deformer.mesh.n_points)
    try:
        # "fixed" / "moved" name key points (held exactly); "soft_*" any vertex (held softly).
        if session.fixed:
            deformer.fix(session.fixed, soft=False)
        if session.moved:
            deformer.move(session.moved, soft=False)
        if session.soft_fixed:
            deformer.fix(session.soft_fixed, soft=True)
        if session.soft_moved:
            deformer.move(session.soft_moved, soft=True)
    except EdgeDeformError as exc:
        raise SessionError(f"the session does not fit its mesh: {exc}") from None
    return deformer
