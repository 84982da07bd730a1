"""Session files: one JSON format for the GUI and the command line.

::

    {
      "edgedeform_session": 3,
      "mesh": "relative/to/this/file.ply",      # or an absolute path
      "mesh_sha256": "…",                        # optional: refuse a different mesh
      "graph": {"nodes": 200, "k": 6, "weights": "sumner", "sampling": "collapse",
                "blending": "graph", "length_weight": 100.0},
      "solver": {"w_reg": 10.0, "w_rot": 1.0, "w_con": 30000.0, "energy": "scale-free",
                 "econ": "per-handle", "epsilon": 1e-6, "max_iterations": 50},
      "fixed": [vertex ids],
      "moved": [{"vertex": id, "to": [x, y, z]}],
      "soft_fixed": [vertex ids], "soft_moved": [...]  # optional: any vertex, held softly
      "landmarks": [{"label": …, "at": [x, y, z], "to": [x, y, z]}],  # optional: surface points
      "regions": [{"name": …, "sphere": {"center": …, "radius": …}}, …]  # optional (core.regions)
    }

``graph`` and ``solver`` hold ``core.options.GraphOptions`` and ``SolverOptions``: any key may be
left out (the value of the session's version applies, ``core.session_versions``: never a later
default), none may be unknown, and every value is checked against its range. Version 1
sessions are read with the rules they were written under, or refused in one line saying how
to convert them (``edgedeform session upgrade``). ``nodes``, ``k`` and ``weights`` may also
stand at the top level (the first format, and a quick way to write a session by hand).
Objects under ``"scenario"`` (``edgedeform compare``) and ``"recovery"`` (the GUI's recovery
file) belong to those tools and do not change the result; any other key is refused, so a
misspelt ``"fixd"`` cannot silently drop constraints, and so is a key given twice in one
object (JSON would let the last one win). A UTF-8 byte order mark is accepted. Session files
are opened like meshes (``core.intake.open_input_file``: regular files only, at most
``MAX_SESSION_BYTES``, checked on the open descriptor).

Vertex ids are the mesh file's own point indices. Floats are written with Python's shortest
round-trip repr, so a saved session reproduces the GUI's result bit for bit.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.core import session_versions as versions
from edgedeform.core.errors import EdgeDeformError, NotAKeyPointError, SessionError, quoted
from edgedeform.core.intake import file_sha256, read_input_bytes, read_mesh
from edgedeform.core.options import GraphOptions, SolverOptions
from edgedeform.core.output import write_text
from edgedeform.core.regions import (
    Region,
    SessionLandmark,
    landmarks_from_json,
    region_constraints,
    regions_from_json,
)
from edgedeform.core.session_versions import SESSION_VERSION

# A session names a few thousand vertices at most in practice; 64 MiB of JSON is already
# millions of handles, and refuses a runaway file before it is parsed into Python objects.
MAX_SESSION_BYTES = 64 << 20
# Graph settings that may also stand at the top level of a session (the first format).
TOP_LEVEL_GRAPH_KEYS = ("nodes", "k", "weights")
# Objects of other tools that a session may carry; the deformation ignores them.
EXTENSION_KEYS = ("scenario", "recovery")
SESSION_KEYS = (
    "edgedeform_session", "mesh", "mesh_sha256", "graph", "solver",
    "fixed", "moved", "soft_fixed", "soft_moved", "landmarks", "regions",
    *TOP_LEVEL_GRAPH_KEYS, *EXTENSION_KEYS,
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
    # Objects of other tools ("scenario", "recovery"), carried along unchanged.
    extensions: dict[str, dict] = field(default_factory=dict)
    landmarks: list[SessionLandmark] = field(default_factory=list)
    regions: list[Region] = field(default_factory=list)

    def to_json(self, base: Path | None = None) -> dict[str, Any]:
        """The JSON document (version ``SESSION_VERSION``, every setting explicit); the mesh
        path is made relative to ``base`` when it can be."""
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
        if self.regions:
            document["regions"] = [r.to_json(base) for r in self.regions]
        if self.landmarks:
            document["landmarks"] = [m.to_json() for m in self.landmarks]
        for key in EXTENSION_KEYS:
            if key in self.extensions:
                document[key] = self.extensions[key]
        return document


def session_text(session: Session, base: Path | None = None, **extensions: dict) -> str:
    """The one writer of session files: the JSON text of ``session.to_json(base)``.

    ``extensions`` (``scenario=…``, ``recovery=…``) are added to (or replace) the session's own.
    Two-space indents, keys in the document's order, ASCII only, floats as Python's shortest
    round-trip repr: the same session gives the same bytes everywhere.
    """
    unknown = sorted(set(extensions) - set(EXTENSION_KEYS))
    if unknown:
        raise ValueError(f"not a session extension: {unknown[0]!r}")
    if extensions:
        session = replace(session, extensions={**session.extensions, **extensions})
    return json.dumps(session.to_json(base), indent=2, allow_nan=False) + "\n"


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


def _options(
    document: dict, source: str, era: versions.Era
) -> tuple[GraphOptions, SolverOptions]:
    graph_raw = document.get("graph", {})
    if not isinstance(graph_raw, dict):
        raise _fail(source, '"graph" must be an object.')
    graph_raw = dict(graph_raw)
    for key in TOP_LEVEL_GRAPH_KEYS:
        if key in document:
            if key in graph_raw:
                raise _fail(source, f'"{key}" is given both at the top level and in "graph".')
            graph_raw[key] = document[key]
    solver_raw = document.get("solver", {})
    try:
        # Checked (names, types, ranges) as the options objects check them; then every setting
        # the session leaves out takes its era's value, never a current default.
        checked_graph = GraphOptions.from_dict(graph_raw, source)
        checked_solver = SolverOptions.from_dict(solver_raw, source)
        graph, solver = versions.pinned_options(
            era,
            {key: getattr(checked_graph, key) for key in graph_raw},
            {key: getattr(checked_solver, key) for key in solver_raw},
        )
    except EdgeDeformError as exc:
        raise SessionError(str(exc)) from None
    why = versions.unreproducible(era, graph)
    if why:
        raise _fail(source, f"this version 1 session was written {era.written}: {why}.")
    return graph, solver


def session_era(document: Any, source: str = "session", v1_energy: str | None = None):
    """The ``core.session_versions.Era`` a parsed document was written under.

    Version 1 documents of the form that two eras wrote (``v1_of_both_eras``) need
    ``v1_energy`` ("sums": written before the scale-free energy, "scale-free": since); without
    it they are refused in one line that says how to convert them. Other version 1 forms no
    writer made were written by hand: the last version 1 release's rules
    (``HAND_WRITTEN_V1``).
    """
    if not isinstance(document, dict):
        raise _fail(source, "the top level must be a JSON object.")
    version = document.get("edgedeform_session")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise _fail(
            source, f'not an edgedeform session (needs "edgedeform_session": {SESSION_VERSION}).'
        )
    if version > SESSION_VERSION:
        raise _fail(
            source, f"a version {version} session, from a newer edgedeform (this one reads "
            f"versions 1 to {SESSION_VERSION}); update edgedeform to read it.",
        )
    unknown = sorted(set(document) - set(SESSION_KEYS))
    if unknown:
        raise _fail(
            source, f'unknown key {quoted(unknown[0])} (known: {", ".join(SESSION_KEYS)}).'
        )
    if version in versions.BY_VERSION:
        if v1_energy is not None:
            raise _fail(source, f"already a version {version} session (--energy is "
                        "for version 1 sessions only).")  # fmt: skip
        return versions.BY_VERSION[version]
    era = versions.v1_era(document)
    if era is not None:
        if v1_energy is not None and v1_energy != era.energy:
            raise _fail(source, f"this version 1 session was written {era.written}, "
                        f'with the energy "{era.energy}", not "{v1_energy}".')  # fmt: skip
        return era
    if v1_energy in versions.V1_BY_ENERGY:
        return versions.V1_BY_ENERGY[v1_energy]
    if v1_energy is not None:
        raise _fail(source, f'--energy must be one of {", ".join(versions.V1_BY_ENERGY)}.')
    if not versions.v1_of_both_eras(document):
        return versions.HAND_WRITTEN_V1
    raise _fail(
        source,
        "a version 1 session of a form saved both before and after the energy change of "
        f'138e363 (different meshes): run "edgedeform session upgrade {source} -o NEW.json '
        '--energy sums" if saved before, "--energy scale-free" if since (or --reference-mesh); '
        f'written by hand, say "edgedeform_session": {SESSION_VERSION}.',
    )


def session_from_json(
    document: Any, base: Path, source: str = "session", *, v1_energy: str | None = None
) -> Session:
    """Validate a parsed JSON document; relative mesh paths are resolved against ``base``.

    The settings are pinned by the version (and era) the document was written under
    (``session_era``; ``v1_energy`` for the version 1 sessions that need it).
    """
    era = session_era(document, source, v1_energy)
    mesh = document.get("mesh")
    if not isinstance(mesh, str) or not mesh or "\0" in mesh:
        raise _fail(source, '"mesh" must be a path to the mesh file.')
    mesh_path = Path(mesh) if Path(mesh).is_absolute() else base / mesh
    graph, solver = _options(document, source, era)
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
    extensions = {key: document[key] for key in EXTENSION_KEYS if key in document}
    landmarks = landmarks_from_json(document.get("landmarks", []), source)
    regions = regions_from_json(document.get("regions", []), base, source)
    return Session(mesh_path, graph, solver, fixed, moved, soft_fixed, soft_moved, sha,
                   extensions, landmarks, regions)  # fmt: skip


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


class _DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``object_pairs_hook``: a JSON object that names a key twice is refused (plain
    ``json.loads`` keeps the last, so a second ``"mesh"`` would swap the mesh silently)."""
    document = dict(pairs)
    if len(document) != len(pairs):
        seen: set[str] = set()
        raise _DuplicateKey(next(k for k, _ in pairs if k in seen or seen.add(k)))
    return document


def parse_session_text(data: bytes | str, source: str = "session") -> Any:
    """The parsed JSON of a session file's bytes (UTF-8, a BOM allowed), duplicate keys refused.

    Raises SessionError with one sentence (the line and column of malformed JSON, the key
    given twice).
    """
    try:
        text = data.decode("utf-8-sig") if isinstance(data, bytes) else data
    except UnicodeDecodeError:
        raise _fail(source, "cannot read it as UTF-8 text (UnicodeDecodeError).") from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as exc:
        raise _fail(source, f"the key {quoted(exc.key)} is given twice in one object.") from None
    except json.JSONDecodeError as exc:
        raise _fail(source, f"malformed JSON at line {exc.lineno}, column {exc.colno}.") from None
    except (ValueError, RecursionError) as exc:  # 5,000-digit integers, [[[[...]]]] 100,000 deep
        raise _fail(source, f"unreadable JSON ({exc.__class__.__name__}).") from None


def read_session_bytes(path: str | os.PathLike) -> bytes:
    """A session file's bytes, opened and checked like a mesh (``open_input_file``): a FIFO,
    a device, a folder or a file over ``MAX_SESSION_BYTES`` is one SessionError at once."""
    return read_input_bytes(path, "session", SessionError, MAX_SESSION_BYTES)


def read_session_document(path: str | os.PathLike) -> Any:
    """The parsed JSON of a session file (``read_session_bytes``, ``parse_session_text``)."""
    return parse_session_text(read_session_bytes(path), str(path))


def load_session(path: str | os.PathLike, *, v1_energy: str | None = None) -> Session:
    """Read and validate a session file (SessionError with one sentence on any problem)."""
    path = Path(path)
    return session_from_json(
        read_session_document(path), path.parent, str(path), v1_energy=v1_energy
    )


def save_session(session: Session, path: str | os.PathLike) -> Path:
    """Write the session atomically; the mesh path is stored relative to the session's folder."""
    path = Path(path)
    return write_text(path, session_text(session, base=path.parent))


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
        landmarks=[SessionLandmark(label, tuple(float(c) for c in h.at),
                                   None if np.array_equal(h.target, h.rest)
                                   else tuple(float(c) for c in h.target))
                   for label, h in deformer.points.items()],
    )  # fmt: skip


def apply_regions(deformer, regions: list[Region], mesh_path: str | os.PathLike) -> None:
    """Hold or move each region on a ``Deformer``, in order (``core.regions``)."""
    points = deformer.tri.points
    used = deformer.tri.user_to_vertex >= 0
    for region in regions:
        held, handle = region_constraints(region, points, used, mesh_path)
        if len(held):
            deformer.fix([int(v) for v in held])
        if len(handle):
            offset = np.asarray(region.by, dtype=np.float64)
            deformer.move({int(v): points[v] + offset for v in handle})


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
        apply_regions(deformer, session.regions, session.mesh)
        if session.landmarks:
            deformer.move_points(
                [m.label for m in session.landmarks], np.array([m.at for m in session.landmarks]),
                [m.to for m in session.landmarks],
            )  # fmt: skip
    except EdgeDeformError as exc:
        hint = _key_point_hint(session) if isinstance(exc, NotAKeyPointError) else ""
        # With a hint, its reason comes first (a truncated line still shows it).
        what = f"vertex {exc.vertex} is not a key point of its graph." if hint else str(exc)
        raise SessionError(f"the session does not fit its mesh: {what}{hint}") from None
    return deformer


def _key_point_hint(session: Session) -> str:
    """For a session whose graph options are not today's defaults (an older version's, or its
    own): why its key points are other vertices, the alternatives, and the ``edgedeform graph``
    flags that list its key points. Empty otherwise."""
    today = versions.CURRENT.settings
    graph = session.graph.to_dict()
    if graph["sampling"] != "collapse":
        del graph["collapse_order"]  # farthest points: no collapse, the flag would mislead
    flags = [f"--{name.replace('_', '-')} {graph[name]}" for name in graph
             if graph[name] != today[name]]  # fmt: skip
    if not flags:
        return ""
    # Most often a session written by hand with an older "edgedeform_session" number: the
    # settings it leaves out take that version's values, whose key points are other vertices.
    # Short enough that the command line's one-line error (400 characters) keeps the flags.
    return (" Its graph settings are not today's defaults (a setting left out takes the value of"
            " the version named in \"edgedeform_session\"; one written for today's key points"
            f" says {SESSION_VERSION}): hold the vertex softly (soft_fixed / soft_moved) or pick"
            f" a key point listed by: edgedeform graph {' '.join(flags)}.")
