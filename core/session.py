"""Session files: one JSON format for the GUI and the command line.

::

    {
      "edgedeform_session": 1,
      "mesh": "relative/to/this/file.ply",      # or an absolute path
      "mesh_sha256": "…",                        # optional: refuse a different mesh
      "nodes": 200, "k": 4, "weights": "sumner",
      "graph": {"sampling": "collapse", "blending": "euclidean", "length_weight": 0.001},
      "fixed": [vertex ids],
      "moved": [{"vertex": id, "to": [x, y, z]}],
      "soft_fixed": [vertex ids], "soft_moved": [...]  # optional: any vertex, held softly
      "solver": {"w_reg": 10.0, "w_rot": 1.0, "epsilon": 1e-6, "max_iterations": 50}
    }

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

from core.deformer import BLENDING_MODES, DEFAULT_LENGTH_WEIGHT, SAMPLING_MODES
from core.errors import EdgeDeformError, SessionError
from core.intake import file_sha256, read_mesh
from core.output import write_text
from core.skin import WEIGHT_MODES

SESSION_VERSION = 1
GRAPH_DEFAULTS = {
    "sampling": "collapse",
    "blending": "euclidean",
    "length_weight": DEFAULT_LENGTH_WEIGHT,
}
SOLVER_DEFAULTS = {
    "w_reg": 10.0,
    "w_rot": 1.0,
    "epsilon": 1e-6,
    "max_iterations": 50,
    "w_con": 1000.0,
}


@dataclass
class Session:
    """A mesh, the graph settings and the constraints: everything a deformation depends on."""

    mesh: Path
    nodes: int = 200
    k: int = 4
    weights: str = "sumner"
    fixed: list[int] = field(default_factory=list)
    moved: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    solver: dict[str, float] = field(default_factory=lambda: dict(SOLVER_DEFAULTS))
    mesh_sha256: str | None = None
    graph: dict[str, Any] = field(default_factory=lambda: dict(GRAPH_DEFAULTS))
    soft_fixed: list[int] = field(default_factory=list)
    soft_moved: dict[int, tuple[float, float, float]] = field(default_factory=dict)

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
            nodes=self.nodes,
            k=self.k,
            weights=self.weights,
            fixed=[int(v) for v in self.fixed],
            moved=[
                {"vertex": int(v), "to": [float(c) for c in to]} for v, to in self.moved.items()
            ],
            graph=dict(self.graph),
            solver=dict(self.solver),
        )
        if self.soft_fixed or self.soft_moved:
            document["soft_fixed"] = [int(v) for v in self.soft_fixed]
            document["soft_moved"] = [
                {"vertex": int(v), "to": [float(c) for c in to]}
                for v, to in self.soft_moved.items()
            ]
        return document


def _fail(source: str, message: str) -> SessionError:
    return SessionError(f"{source}: {message}")


def _integer(value: Any, what: str, source: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _fail(source, f"{what} must be an integer of at least {minimum}, not {value!r}.")
    return value


def _finite(value: Any, what: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, f"{what} must be a finite number, not {value!r}.")
    return float(value)


def session_from_json(document: Any, base: Path, source: str = "session") -> Session:
    """Validate a parsed JSON document; relative mesh paths are resolved against ``base``."""
    if not isinstance(document, dict):
        raise _fail(source, "the top level must be a JSON object.")
    if document.get("edgedeform_session") != SESSION_VERSION:
        raise _fail(
            source, f'not an edgedeform session (needs "edgedeform_session": {SESSION_VERSION}).'
        )
    mesh = document.get("mesh")
    if not isinstance(mesh, str) or not mesh:
        raise _fail(source, '"mesh" must be a path to the mesh file.')
    mesh_path = Path(mesh) if Path(mesh).is_absolute() else base / mesh
    nodes = _integer(document.get("nodes", 200), '"nodes"', source, 4)
    k = _integer(document.get("k", 4), '"k"', source, 1)
    weights = document.get("weights", "sumner")
    if weights not in WEIGHT_MODES:
        raise _fail(source, f'"weights" must be one of {", ".join(WEIGHT_MODES)}, not {weights!r}.')
    fixed_raw = document.get("fixed", [])
    if not isinstance(fixed_raw, list):
        raise _fail(source, '"fixed" must be a list of vertex ids.')
    fixed = [_integer(v, "a fixed vertex id", source) for v in fixed_raw]
    moved = _moved_list(document.get("moved", []), '"moved"', source)
    soft_raw = document.get("soft_fixed", [])
    if not isinstance(soft_raw, list):
        raise _fail(source, '"soft_fixed" must be a list of vertex ids.')
    soft_fixed = [_integer(v, "a soft_fixed vertex id", source) for v in soft_raw]
    soft_moved = _moved_list(document.get("soft_moved", []), '"soft_moved"', source)
    overlap = set(fixed) & set(moved)
    if overlap:
        raise _fail(source, f"vertex {min(overlap)} is both fixed and moved.")
    named = fixed + list(moved) + soft_fixed + list(soft_moved)
    if len(set(named)) != len(named):
        raise _fail(source, "a vertex is named twice among the fixed and moved vertices.")
    solver_raw = document.get("solver", {})
    if not isinstance(solver_raw, dict):
        raise _fail(source, '"solver" must be an object.')
    unknown = set(solver_raw) - set(SOLVER_DEFAULTS)
    if unknown:
        raise _fail(source, f'unknown solver setting "{sorted(unknown)[0]}".')
    solver = dict(SOLVER_DEFAULTS)
    for key, value in solver_raw.items():
        if key == "max_iterations":
            solver[key] = _integer(value, '"max_iterations"', source, 1)
        else:
            solver[key] = _finite(value, f'"{key}"', source)
            if solver[key] <= 0:
                raise _fail(source, f'"{key}" must be positive.')
    sha = document.get("mesh_sha256")
    if sha is not None and not isinstance(sha, str):
        raise _fail(source, '"mesh_sha256" must be a hex string.')
    graph = _graph_settings(document.get("graph", {}), source)
    return Session(
        mesh_path, nodes, k, weights, fixed, moved, solver, sha, graph, soft_fixed, soft_moved
    )


def _moved_list(raw: Any, what: str, source: str) -> dict[int, tuple[float, float, float]]:
    if not isinstance(raw, list):
        raise _fail(source, f'{what} must be a list of {{"vertex": id, "to": [x, y, z]}}.')
    moved: dict[int, tuple[float, float, float]] = {}
    for item in raw:
        if not isinstance(item, dict) or "vertex" not in item or "to" not in item:
            raise _fail(source, f'each {what} entry must be {{"vertex": id, "to": [x, y, z]}}.')
        vertex = _integer(item["vertex"], "a moved vertex id", source)
        if vertex in moved:
            raise _fail(source, f"vertex {vertex} is moved twice.")
        to = item["to"]
        if not isinstance(to, list) or len(to) != 3:
            raise _fail(source, f'the "to" of vertex {vertex} must be three numbers.')
        moved[vertex] = tuple(_finite(c, f"the target of vertex {vertex}", source) for c in to)
    return moved


def _graph_settings(raw: Any, source: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise _fail(source, '"graph" must be an object.')
    unknown = set(raw) - set(GRAPH_DEFAULTS)
    if unknown:
        raise _fail(source, f'unknown graph setting "{sorted(unknown)[0]}".')
    graph = {**GRAPH_DEFAULTS, **raw}
    for key, modes in (("sampling", SAMPLING_MODES), ("blending", BLENDING_MODES)):
        if graph[key] not in modes:
            raise _fail(source, f'"{key}" must be one of {", ".join(modes)}, not {graph[key]!r}.')
    graph["length_weight"] = _finite(graph["length_weight"], '"length_weight"', source)
    if graph["length_weight"] < 0:
        raise _fail(source, '"length_weight" must not be negative.')
    return graph


def load_session(path: str | os.PathLike) -> Session:
    """Read and validate a session file (SessionError with one sentence on any problem)."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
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
    """A session describing a ``Deformer``'s mesh file, settings and current constraints."""
    mesh_path = Path(mesh_path)
    solver = deformer.solver
    return Session(
        mesh=mesh_path,
        nodes=deformer.n_nodes_requested,
        k=deformer.k,
        weights=deformer.weights,
        fixed=deformer.fixed_vertex_ids,
        moved={v: tuple(float(c) for c in t) for v, t in deformer.moved_targets.items()},
        soft_fixed=deformer.soft_fixed_vertex_ids,
        soft_moved={v: tuple(float(c) for c in t) for v, t in deformer.soft_moved_targets.items()},
        solver={
            "w_reg": solver.w_reg,
            "w_rot": solver.w_rot,
            "epsilon": deformer.epsilon,
            "max_iterations": deformer.max_iterations,
            "w_con": deformer.w_con,
        },  # fmt: skip
        mesh_sha256=file_sha256(mesh_path) if with_hash and mesh_path.is_file() else None,
        graph={
            "sampling": deformer.sampling,
            "blending": deformer.blending,
            "length_weight": deformer.length_weight,
        },
    )


def build_deformer(
    session: Session,
    progress: Callable[[float], bool | None] | None = None,
    *,
    make_deformer: Callable[[Path, dict[str, Any]], Any] | None = None,
):
    """Read the session's mesh, check its hash, build a ``Deformer`` and apply the constraints.

    ``make_deformer(mesh_path, settings)``, when given, returns a fresh, unconstrained Deformer
    of that mesh built with ``Deformer(mesh, **settings)`` or an equivalent (the batch workers'
    cache, ``app.checks.runner``); the vertex ids are then checked against its mesh.
    """
    from core.deformer import Deformer  # local: deformer is the heavier import

    if not Path(session.mesh).is_file():
        raise SessionError(f"the session's mesh {session.mesh} does not exist.")
    if session.mesh_sha256 and file_sha256(session.mesh) != session.mesh_sha256:
        raise SessionError(
            f"the mesh {session.mesh} differs from the one this session was made on "
            "(hash mismatch)."
        )
    settings = dict(
        nodes=session.nodes, k=session.k, weights=session.weights,
        w_reg=session.solver["w_reg"], w_rot=session.solver["w_rot"],
        epsilon=session.solver["epsilon"], max_iterations=int(session.solver["max_iterations"]),
        sampling=session.graph["sampling"], blending=session.graph["blending"],
        length_weight=session.graph["length_weight"], w_con=session.solver["w_con"],
    )  # fmt: skip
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
        deformer = Deformer(mesh, **settings, progress=progress)
    else:
        deformer = make_deformer(Path(session.mesh), settings)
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
