"""The GUI's editing model: mesh, graph, constraints, undo history, dirty flag, autosave (no Qt).

The window observes an :class:`EditModel` (``subscribe``) and calls its verbs; the model drives
one ``core.Deformer``. Every constraint change is a :class:`Change` record (vertex id, old value,
new value) on a capped undo history; a drag is one record however many frames it had.

Constraint values, per user vertex id (any vertex: a key point is held exactly, any other
vertex softly — a "soft handle", ``Deformer.fix`` / ``move`` with ``soft=None``):

``None``
    free;
``FIXED`` (the string ``"fixed"``)
    held at its rest position;
``(x, y, z)``
    moved to that world position;
``Held((x, y, z))``
    held where it was when the user fixed it (a tuple, saved as a move): "fix" holds a point at
    its *current* deformed position, so the mesh does not move.

Frames: :meth:`EditModel.exact_frame` solves from the identity (``Deformer.solve(cold=True)``),
so what the window shows after every discrete change, undo included, is a function of the
constraints alone and equals what ``Deformer.deform`` — and so ``edgedeform deform`` — produces.
The one exception is a *hold* (fix, Fix region, a click on the surface) and its undo/redo: it adds
or removes constraints that the current solution already satisfies, so the model keeps that
solution instead of solving again (a fresh solve would agree only to the solver's tolerance,
about 1e-6 of the diagonal, and the mesh would visibly twitch); Save deformed mesh and
``edgedeform deform`` still solve from scratch.
:meth:`EditModel.live_frame` warm-starts a few Gauss–Newton iterations per drag frame; it touches
only the deformer, so it may run in a worker thread while the GUI thread leaves the model alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyvista as pv
from edgedeform.app.gui.proxy import PROXY_MIN_FACES, Proxy, build_proxy, deform_proxy
from edgedeform.core.deformer import Deformer, DeformStats
from edgedeform.core.distortion import VertexDistortion
from edgedeform.core.errors import ConstraintError, EdgeDeformError
from edgedeform.core.intake import file_sha256, prepare_mesh
from edgedeform.core.options import GraphOptions, SolverOptions
from edgedeform.core.selection import vertices_within
from edgedeform.core.session import Session, save_session, session_from_deformer
from edgedeform.core.skin import Skin, blend_normals, blend_points, vertex_normals

FIXED = "fixed"


class Held(tuple):
    """A position constraint made by "fix" (held where the point was): drawn as fixed, saved
    as a move."""

    __slots__ = ()


Constraint = None | str | tuple[float, float, float]


def is_held(value: Constraint) -> bool:
    """True for a constraint drawn as fixed: ``FIXED`` or held where it was (``Held``)."""
    return isinstance(value, Held) or (isinstance(value, str) and value == FIXED)
HISTORY_LIMIT = 1000
LIVE_ITERATIONS = 3
REGION_RADIUS_OF_DIAGONAL = 0.05  # Fix region's default radius
# Surface handles: a patch of at most HANDLE_SAMPLES vertices (farthest-point samples, the
# picked vertex first) within the handle radius, held or moved together. The default radius is
# HANDLE_RADIUS_OF_EDGE × the median graph-edge length, clipped to the diagonal fractions below.
HANDLE_SAMPLES = 16
HANDLE_RADIUS_OF_EDGE = 0.6
HANDLE_RADIUS_MIN_OF_DIAGONAL = 0.005
HANDLE_RADIUS_MAX_OF_DIAGONAL = 0.15


@dataclass(frozen=True)
class Change:
    """One undo step: ``items`` are (vertex id, value before, value after)."""

    label: str
    items: tuple[tuple[int, Constraint, Constraint], ...]
    keeps_shape: bool = False  # a hold: the current solution satisfies it both ways
    # (vertex id, handle group before, after): which vertices form one surface handle (a patch
    # held or dragged together), so a click or right-click on any of it frees all of it.
    groups: tuple[tuple[int, int | None, int | None], ...] = ()


@dataclass(frozen=True)
class Frame:
    """What the scene draws after a solve.

    Attributes
    ----------
    points, normals : (n_user, 3) float64
        Deformed user points and their unit normals.
    nodes : (m, 3) float64
        Deformed key-point positions.
    stats : DeformStats
        Of the solve and blend that made the frame.
    normals_ms : float
        Time spent blending normals.
    exact : bool
        True for a cold solve (the reproducible result), False for a live drag frame.
    proxy : bool
        ``points`` and ``normals`` are those of the model's drag proxy (p, 3), deformed by the
        same node transforms, instead of the mesh's.
    tracked : (t, 3) float64 or None
        Deformed positions of the user vertices ``live_frame`` was asked to track (the surface
        handles drawn as markers), when ``points`` does not hold them.
    """

    points: np.ndarray
    normals: np.ndarray
    nodes: np.ndarray
    stats: DeformStats
    normals_ms: float
    exact: bool
    proxy: bool = False  # points/normals are the drag proxy's (``app.gui.proxy``), not the mesh's
    tracked: np.ndarray | None = None  # (t, 3) positions of the user vertices asked for


def _frozen(value: Constraint) -> Constraint:
    if value is None or (isinstance(value, str) and value == FIXED):
        return value
    kind = Held if isinstance(value, Held) else tuple
    return kind(float(c) for c in np.asarray(value, dtype=np.float64).reshape(3))


def farthest_samples(points: np.ndarray, first: int, count: int) -> np.ndarray:
    """Indices of ``count`` farthest-point samples of ``points`` (p, 3), starting at ``first``.

    Deterministic (ties go to the lowest index); O(count · p) with numpy.
    """
    count = min(int(count), len(points))
    chosen = [int(first)]
    distance = np.linalg.norm(points - points[first], axis=1)
    for _ in range(count - 1):
        nxt = int(np.argmax(distance))
        if distance[nxt] <= 0.0:
            break
        chosen.append(nxt)
        distance = np.minimum(distance, np.linalg.norm(points - points[nxt], axis=1))
    return np.array(chosen, dtype=np.int64)


class EditModel:
    """The document the GUI edits.

    Parameters
    ----------
    recovery_file : path, optional
        Where to autosave the session after every change while there are unsaved edits (removed
        again when the state is saved or clean); None disables autosave.
    history_limit : int
        Undo steps kept.
    live_iterations : int
        Gauss–Newton iterations per live drag frame.
    """

    def __init__(
        self,
        recovery_file: Path | None = None,
        *,
        history_limit: int = HISTORY_LIMIT,
        live_iterations: int = LIVE_ITERATIONS,
    ) -> None:
        self.recovery_file = recovery_file
        self.history_limit = int(history_limit)
        self.live_iterations = int(live_iterations)
        self.mesh: pv.PolyData | None = None
        self.mesh_path: Path | None = None
        self.mesh_sha256: str | None = None
        self.rest_normals: np.ndarray | None = None
        self.deformer: Deformer | None = None
        self._proxy: tuple[Deformer, Proxy | None] | None = None  # (for this deformer, proxy)
        self.graph_options = GraphOptions()
        self.solver_options = SolverOptions()
        self.session_path: Path | None = None
        self.autosave_error: str | None = None
        self._constraints: dict[int, Constraint] = {}
        self._group_of: dict[int, int] = {}  # vertex id -> handle group (``Change.groups``)
        self._next_group = 1
        self._history: list[Change] = []
        self._position = 0  # number of history records applied
        self._saved: tuple = self._snapshot()
        self.handle_radius: float | None = None  # None: the default for the graph
        # True while the deformer's solution is the one for the current constraints (a hold
        # keeps it so; every other change makes it stale until the next exact frame).
        self._solution_current = False
        self._drag: dict[int, Constraint] | None = None  # vertex -> constraint before the drag
        self._drag_base: dict[int, np.ndarray] = {}  # vertex -> position when the drag began
        self._drag_anchor: int | None = None  # the vertex the pointer holds
        self._drag_target: dict[int, tuple[float, float, float]] | None = None
        self._listeners: list[Callable[[str], None]] = []

    # -- observation ----------------------------------------------------------------------------

    def subscribe(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(event)`` on "mesh", "graph", "constraints" and "saved"."""
        self._listeners.append(listener)

    def _emit(self, event: str) -> None:
        for listener in list(self._listeners):
            listener(event)

    # -- document -------------------------------------------------------------------------------

    def open_mesh(self, mesh: pv.PolyData, path: str | Path, tri=None) -> None:
        """Start over on a mesh (checked first: MeshValidationError leaves the model as it was);
        ``tri``: its ``prepare_mesh`` result when the caller checked it already."""
        tri = prepare_mesh(mesh, str(path)) if tri is None else tri
        self.require_idle()
        self.mesh = mesh
        self.mesh_path = Path(path)
        self.mesh_sha256 = file_sha256(path) if Path(path).is_file() else None
        self.rest_normals = vertex_normals(tri)
        self.deformer = None
        self.session_path = None
        self._constraints = {}
        self._group_of = {}
        self._reset_history()
        self._saved = self._snapshot()
        self._autosave()
        self._emit("mesh")

    def new_deformer(
        self,
        graph: GraphOptions,
        solver: SolverOptions,
        progress: Callable[[float], bool | None] | None = None,
    ) -> Deformer:
        """A Deformer of the current mesh with these options; the model does not change.

        Pure, so the window may run it in its worker thread and adopt the result on success.
        """
        if self.mesh is None:
            raise EdgeDeformError("there is no mesh; open one first.")
        return Deformer(self.mesh, graph, solver, progress=progress)

    @staticmethod
    def make_proxy(deformer: Deformer) -> Proxy | None:
        """The drag proxy of a deformer's mesh (``app.gui.proxy``), None for meshes with fewer
        than PROXY_MIN_FACES triangles (drawn as they are). Pure: the build worker calls it."""
        if len(deformer.tri.faces) < PROXY_MIN_FACES:
            return None
        return build_proxy(deformer.tri, deformer.skin)

    @property
    def proxy(self) -> Proxy | None:
        """The current graph's drag proxy (built on first use when ``adopt_deformer`` got none)."""
        if self.deformer is None:
            return None
        if self._proxy is None or self._proxy[0] is not self.deformer:
            self._proxy = (self.deformer, self.make_proxy(self.deformer))
        return self._proxy[1]

    def options_differ(self, graph: GraphOptions, solver: SolverOptions) -> bool:
        """True when a graph built with these options would differ from the current one."""
        return (graph, solver) != (self.graph_options, self.solver_options)

    def adopt_deformer(
        self,
        deformer: Deformer,
        constraints: dict[int, Constraint] | None = None,
        *,
        saved: bool = False,
        proxy: Proxy | None | bool = False,
    ) -> tuple[int, int]:
        """Use a newly built graph; re-apply ``constraints`` (default: the current ones).

        ``proxy``: the graph's drag proxy if the caller built it (``make_proxy``, None for none);
        left out (False), it is built on first use.

        A constraint on a vertex that is not a key point of the new graph becomes a soft handle;
        only ones the deformer refuses (a vertex the mesh lacks) are dropped. The undo history
        starts over. Returns (kept, dropped).
        """
        self.require_idle()
        wanted = dict(self._constraints if constraints is None else constraints)
        deformer.clear()
        kept: dict[int, Constraint] = {}
        for vid, value in wanted.items():
            value = _frozen(value)
            try:
                self._apply_to(deformer, vid, value)
            except ConstraintError:
                continue
            if value is not None:
                kept[int(vid)] = value
        if self.rest_normals is None or deformer.mesh is not self.mesh:
            self.rest_normals = vertex_normals(deformer.tri)
        self.deformer = deformer
        self._proxy = None if proxy is False else (deformer, proxy)
        self.mesh = deformer.mesh
        self.graph_options = deformer.graph_options
        self.solver_options = deformer.solver_options
        self._constraints = kept
        self._group_of = {v: g for v, g in self._group_of.items() if v in kept}
        self._solution_current = False
        self._reset_history()
        if saved:
            self._saved = self._snapshot()
        self._autosave()
        self._emit("graph")
        return len(kept), len(wanted) - len(kept)

    def adopt_session(
        self, session: Session, deformer: Deformer, *, path: Path | None = None,
        saved: bool = True, proxy: Proxy | None | bool = False,
    ) -> tuple[int, int]:  # fmt: skip
        """Take a session's mesh, settings and constraints with its built deformer."""
        self.require_idle()
        self.mesh_path = Path(session.mesh)
        self.mesh_sha256 = session.mesh_sha256 or (
            file_sha256(session.mesh) if Path(session.mesh).is_file() else None
        )
        self.session_path = path
        self.mesh = deformer.mesh
        self.rest_normals = vertex_normals(deformer.tri)
        self.deformer = None
        self._constraints = {}
        self._group_of = {}
        self._reset_history()
        self._emit("mesh")
        constraints: dict[int, Constraint] = {int(v): FIXED for v in session.fixed}
        constraints.update({int(v): tuple(to) for v, to in session.moved.items()})
        constraints.update({int(v): FIXED for v in session.soft_fixed})
        constraints.update({int(v): tuple(to) for v, to in session.soft_moved.items()})
        return self.adopt_deformer(deformer, constraints, saved=saved, proxy=proxy)

    def session(self) -> Session:
        """The current state as a ``core.session.Session`` (what Save session writes)."""
        if self.mesh_path is None:
            raise EdgeDeformError("there is no mesh to describe; open one first.")
        if self.deformer is None:
            session = Session(self.mesh_path, self.graph_options, self.solver_options)
        else:
            session = session_from_deformer(self.deformer, self.mesh_path, with_hash=False)
        session.mesh_sha256 = self.mesh_sha256
        return session

    def save_session(self, path: str | Path) -> Path:
        """Write the session atomically and mark the state saved."""
        written = save_session(self.session(), path)
        self.session_path = Path(path)
        self.mark_saved()
        return written

    def deformed_mesh(self) -> pv.PolyData:
        """A new PolyData of the deformation, solved cold (what ``edgedeform deform`` writes)."""
        if self.deformer is None:
            raise EdgeDeformError("there is no graph yet; build it first.")
        self.require_idle()
        return self.deformer.deform()

    # -- state ----------------------------------------------------------------------------------

    @property
    def constraints(self) -> dict[int, Constraint]:
        """{vertex id: FIXED or (x, y, z)} of the constrained vertices (a copy)."""
        return dict(self._constraints)

    def constraint_of(self, vertex_id: int) -> Constraint:
        """The constraint on a vertex (None when free)."""
        return self._constraints.get(int(vertex_id))

    def node_vertex_id(self, node: int) -> int:
        """User vertex id of a node index."""
        if self.deformer is None:
            raise EdgeDeformError("there is no graph yet; build it first.")
        return int(self.deformer.node_vertex_ids[node])

    def is_soft(self, vertex_id: int) -> bool:
        """True when a constraint on the vertex is a soft handle (it is not a key point)."""
        self.require_graph()
        return not self.deformer.is_key_point(vertex_id)

    def soft_handles(self) -> dict[int, Constraint]:
        """{vertex id: FIXED or (x, y, z)} of the constrained vertices that are not key points."""
        if self.deformer is None:
            return {}
        return {v: c for v, c in self._constraints.items() if not self.deformer.is_key_point(v)}

    def counts(self, vertex_ids: Iterable[int] | None = None) -> tuple[int, int]:
        """(fixed, moved) numbers of constrained vertices (of ``vertex_ids``, default all), as
        they are drawn: held where it is (``Held``) counts as fixed, like ``FIXED``."""
        values = (self._constraints.values() if vertex_ids is None
                  else [self._constraints[v] for v in vertex_ids if v in self._constraints])
        values = list(values)  # fmt: skip
        fixed = sum(1 for v in values if is_held(v))
        return fixed, len(values) - fixed

    def soft_count(self) -> int:
        """Number of soft handles (constrained vertices that are not key points)."""
        return len(self.soft_handles())

    @property
    def dirty(self) -> bool:
        """True when there are constraint edits that no saved session holds."""
        current = self._snapshot()
        return current != self._saved and bool(current[3] or self._saved[3])

    def mark_saved(self) -> None:
        """The current state is now the saved one."""
        self._saved = self._snapshot()
        self._autosave()
        self._emit("saved")

    def _snapshot(self) -> tuple:
        return (
            str(self.mesh_path),
            self.graph_options,
            self.solver_options,
            tuple(sorted(self._constraints.items(), key=lambda item: item[0])),
        )

    # -- edits ----------------------------------------------------------------------------------

    def toggle_fixed(self, vertex_id: int) -> Change | None:
        """A click: a free or moved vertex is held where it is now (the mesh does not move); a
        held or fixed one becomes free.

        Any vertex: a key point is held exactly, any other vertex as a soft handle.
        """
        before = self.constraint_of(vertex_id)
        if before is not None and (isinstance(before, Held) or before == FIXED):
            return self.release(vertex_id)
        return self.hold([vertex_id], "fix")

    def current_positions(self, vertex_ids: Iterable[int]) -> np.ndarray:
        """(h, 3) world positions of user vertices in the exact solution (solved if stale)."""
        self.require_graph()
        self._ensure_solved()
        d = self.deformer
        ids = np.asarray(list(vertex_ids), dtype=np.int64)
        rotations, translations = d.transforms()
        skin = Skin(d.skin.node_ids[ids], d.skin.weights[ids])
        return blend_points(d.tri.points[ids], skin, d.rest_positions, rotations, translations)

    def hold(
        self, vertex_ids: Iterable[int], label: str = "fix", *, group: bool = False
    ) -> Change | None:
        """Hold vertices where they are *now* (one undo step); the mesh does not move.

        A vertex at its rest position (within 1e-12 of the diagonal: blending the identity is
        exact only to rounding) is held as FIXED, any other one as ``Held(position)``; the
        current solution satisfies the new constraints, so it is kept (see the module).
        """
        self.require_graph()
        self.require_idle()
        ids = [int(v) for v in vertex_ids]
        for v in ids:
            self.deformer.is_key_point(v)  # ConstraintError before anything changes
        if not ids:
            return None
        positions = self.current_positions(ids)
        rest = self.deformer.tri.points[np.asarray(ids, dtype=np.int64)]
        tolerance = 1e-12 * self.deformer.tri.bbox_diagonal
        at_rest = np.linalg.norm(positions - rest, axis=1) <= tolerance
        values: dict[int, Constraint] = {
            v: FIXED if still else Held(position.tolist())
            for v, position, still in zip(ids, positions, at_rest, strict=True)
        }
        return self._change(label, values, keeps_shape=True, group=group)

    def fix(self, vertex_id: int) -> Change | None:
        """Hold a vertex at its rest position (a non-key vertex softly)."""
        return self._change("fix", {vertex_id: FIXED})

    def fix_many(self, vertex_ids: Iterable[int], label: str = "fix region") -> Change | None:
        """Hold many vertices at rest as one undo step; moved vertices among them stay moved."""
        ids = [int(v) for v in vertex_ids]
        return self._change(label, {v: FIXED for v in ids if self.constraint_of(v) is None})

    def release_many(self, vertex_ids: Iterable[int], label: str = "release") -> Change | None:
        """Free many vertices as one undo step."""
        return self._change(label, dict.fromkeys(int(v) for v in vertex_ids))

    # -- regions and surface handles --------------------------------------------------------

    def default_region_radius(self) -> float:
        """Fix region's default radius: 5 % of the bounding-box diagonal."""
        self.require_graph()
        return REGION_RADIUS_OF_DIAGONAL * float(self.deformer.tri.bbox_diagonal)

    def vertices_near(self, vertex_id: int, radius: float) -> np.ndarray:
        """User vertex ids within ``radius`` of a vertex, measured on the rest shape (so a region
        does not depend on the deformation shown)."""
        self.require_graph()
        rest = np.asarray(self.deformer.tri.points, dtype=np.float64)
        return vertices_within(rest, rest[int(vertex_id)], float(radius))

    def hold_region(self, vertex_id: int, radius: float | None = None) -> Change | None:
        """Fix region: hold every free vertex within ``radius`` (default 5 % of the diagonal)
        where it is now, one undo step."""
        radius = self.default_region_radius() if radius is None else float(radius)
        ids = [int(v) for v in self.vertices_near(vertex_id, radius) if v not in self._constraints]
        return self.hold(ids, "fix region")

    def default_handle_radius(self) -> float:
        """Surface-handle radius for the graph: HANDLE_RADIUS_OF_EDGE × the median graph-edge
        length, between HANDLE_RADIUS_MIN/MAX_OF_DIAGONAL of the diagonal."""
        self.require_graph()
        d = self.deformer
        diagonal = float(d.tri.bbox_diagonal)
        e = d.graph_edges
        if len(e):
            lengths = np.linalg.norm(d.rest_positions[e[:, 0]] - d.rest_positions[e[:, 1]], axis=1)
            radius = HANDLE_RADIUS_OF_EDGE * float(np.median(lengths))
        else:
            radius = HANDLE_RADIUS_MIN_OF_DIAGONAL * diagonal
        return float(np.clip(radius, HANDLE_RADIUS_MIN_OF_DIAGONAL * diagonal,
                             HANDLE_RADIUS_MAX_OF_DIAGONAL * diagonal))  # fmt: skip

    def current_handle_radius(self) -> float:
        """The handle radius in use (the user's, else the default)."""
        return self.default_handle_radius() if self.handle_radius is None else self.handle_radius

    def handle_patch(self, vertex_id: int) -> np.ndarray:
        """The vertices a surface handle at ``vertex_id`` constrains: the vertex itself and up to
        HANDLE_SAMPLES − 1 farthest-point samples within the handle radius (rest shape)."""
        near = self.vertices_near(vertex_id, self.current_handle_radius())
        near = np.union1d(near, [int(vertex_id)])
        first = int(np.flatnonzero(near == int(vertex_id))[0])
        rest = np.asarray(self.deformer.tri.points, dtype=np.float64)[near]
        return near[farthest_samples(rest, first, HANDLE_SAMPLES)]

    def handles_near(self, vertex_id: int) -> list[int]:
        """The surface handle at a vertex, ascending: the constrained vertices that are not key
        points within the handle radius, with every vertex of their handle groups (a patch held
        or dragged together, however far it reaches from the vertex clicked)."""
        near = set(self.vertices_near(vertex_id, self.current_handle_radius()).tolist())
        near.add(int(vertex_id))
        soft = self.soft_handles()
        found = {v for v in soft if v in near}
        groups = {self._group_of[v] for v in found if v in self._group_of}
        found |= {v for v, g in self._group_of.items() if g in groups and v in soft}
        return sorted(found)

    def drag_patch(self, vertex_id: int) -> np.ndarray:
        """What a Shift-drag at a vertex moves: the handle there (``handles_near``) when there
        is one, else a new patch (``handle_patch``)."""
        found = self.handles_near(vertex_id)
        if not found:
            return self.handle_patch(vertex_id)
        rest = np.asarray(self.deformer.tri.points, dtype=np.float64)[found]
        start = int(np.argmin(np.linalg.norm(rest - self.deformer.tri.points[int(vertex_id)],
                                             axis=1)))  # fmt: skip
        found = np.asarray(found, dtype=np.int64)
        return np.concatenate([[found[start]], np.delete(found, start)])

    def toggle_handle(self, vertex_id: int) -> Change | None:
        """A click on the surface: free the handle there, else hold a new patch where it is."""
        found = self.handles_near(vertex_id)
        if found:
            return self.release_many(found, "release handle")
        ids = [int(v) for v in self.handle_patch(vertex_id) if int(v) not in self._constraints]
        return self.hold(ids, "hold handle", group=True)

    def release_at(self, vertex_id: int) -> Change | None:
        """A right-click on the surface: free the handle there (None when there is none)."""
        found = self.handles_near(vertex_id)
        if int(vertex_id) in self._constraints and int(vertex_id) not in found:
            found.append(int(vertex_id))
        return self.release_many(found, "release handle") if found else None

    def hover_hint(self, vertex_id: int | None, node: int | None) -> str:
        """What a click at the pointer would do, in words (the status bar's hover text)."""
        if self.deformer is None:
            return ""
        if node is not None:
            c = self.constraint_of(self.node_vertex_id(node))
            if c is None:
                return f"node {node}: click holds it here, drag moves it"
            if isinstance(c, Held) or c == FIXED:
                return f"node {node} (held): click or right-click frees it, drag moves it"
            return f"node {node} (moved): click holds it here, right-click frees it, drag moves it"
        if vertex_id is None:
            return ""
        found = self.handles_near(vertex_id)
        if found:
            return (f"handle of {len(found)} vertices: click or right-click frees it, "
                    "Shift+drag moves it")  # fmt: skip
        return (f"surface: click holds {len(self.handle_patch(vertex_id))} vertices here "
                "(a handle), Shift+drag moves them")  # fmt: skip

    def node_states(self) -> np.ndarray:
        """(m,) int8 for drawing: 0 free, 1 fixed or held, 2 moved."""
        self.require_graph()
        state = self.deformer.node_state()
        for vid, value in self._constraints.items():
            if isinstance(value, Held) and self.deformer.is_key_point(vid):
                state[self.deformer.node_of(vid)] = 1
        return state

    def release(self, vertex_id: int) -> Change | None:
        """Free a vertex."""
        return self._change("release", {vertex_id: None})

    def move(self, vertex_id: int, target: Iterable[float]) -> Change | None:
        """Send a vertex to a world position (one undo step; a non-key vertex softly)."""
        return self._change("move", {vertex_id: tuple(target)})

    def reset_all(self) -> Change | None:
        """Free every vertex (one undo step)."""
        return self._change("reset all", dict.fromkeys(self._constraints))

    def _change(
        self, label: str, values: dict[int, Constraint], *, keeps_shape: bool = False,
        group: bool = False,
    ) -> Change | None:  # fmt: skip
        self.require_graph()
        self.require_idle()
        items = []
        for vid, value in values.items():
            vid = int(vid)
            value = _frozen(value)
            self.deformer.is_key_point(vid)  # ConstraintError before anything changes
            before = self._constraints.get(vid)
            if before != value:
                items.append((vid, before, value))
        if not items:
            return None
        gid = self._next_group if group else None
        self._next_group += bool(group)
        groups = tuple(
            (vid, self._group_of.get(vid),
             None if after is None else (gid if group else self._group_of.get(vid)))
            for vid, _, after in items
        )  # fmt: skip
        change = Change(label, tuple(items), keeps_shape, groups)
        self._apply(change, forward=True)
        del self._history[self._position :]
        self._history.append(change)
        if len(self._history) > self.history_limit:
            del self._history[: len(self._history) - self.history_limit]
        self._position = len(self._history)
        self._changed()
        return change

    # -- undo -----------------------------------------------------------------------------------

    @property
    def history_length(self) -> int:
        """Undo steps recorded (undone ones included: Redo can repeat them)."""
        return len(self._history)

    @property
    def can_undo(self) -> bool:
        return self._position > 0

    @property
    def can_redo(self) -> bool:
        return self._position < len(self._history)

    def undo_label(self) -> str | None:
        """Label of the step Undo would revert."""
        return self._history[self._position - 1].label if self.can_undo else None

    def redo_label(self) -> str | None:
        """Label of the step Redo would repeat."""
        return self._history[self._position].label if self.can_redo else None

    def undo(self) -> Change | None:
        """Revert the last change; None when there is nothing to undo."""
        self.require_idle()
        if not self.can_undo:
            return None
        self._position -= 1
        change = self._history[self._position]
        self._apply(change, forward=False)
        self._changed()
        return change

    def redo(self) -> Change | None:
        """Repeat the last undone change; None when there is nothing to redo."""
        self.require_idle()
        if not self.can_redo:
            return None
        change = self._history[self._position]
        self._position += 1
        self._apply(change, forward=True)
        self._changed()
        return change

    def _reset_history(self) -> None:
        self._history.clear()
        self._position = 0

    # -- dragging -------------------------------------------------------------------------------

    @property
    def dragging(self) -> bool:
        return self._drag is not None

    def begin_drag(self, vertex_id: int, patch: Iterable[int] | None = None) -> None:
        """Start moving a vertex (key point or soft handle), or a surface patch around it
        (``patch``: the vertices that move rigidly with it, see ``handle_patch``); nothing is
        recorded until ``end_drag``."""
        self.require_graph()
        self.require_idle()
        anchor = int(vertex_id)
        ids = [anchor] + [int(v) for v in (() if patch is None else patch) if int(v) != anchor]
        for v in ids:
            self.deformer.is_key_point(v)  # ConstraintError for a vertex the mesh lacks
        bases = self.current_positions(ids)
        self._drag = {v: self._constraints.get(v) for v in ids}
        self._drag_base = dict(zip(ids, bases, strict=True))
        self._drag_anchor = anchor
        self._drag_target = None

    def drag_to(self, target: Iterable[float]) -> None:
        """Move the dragged vertex to ``target``, a patch by the same offset (deformer only; safe
        from the live worker thread)."""
        if self._drag is None:
            raise EdgeDeformError("no drag is in progress.")
        point = np.asarray(_frozen(tuple(target)), dtype=np.float64)
        offset = point - self._drag_base[self._drag_anchor]
        targets = {
            v: point if v == self._drag_anchor else base + offset
            for v, base in self._drag_base.items()
        }
        self.deformer.move(targets)
        self._drag_target = {v: _frozen(t) for v, t in targets.items()}

    def end_drag(self) -> Change | None:
        """Finish the drag as one undo step (None when nothing moved)."""
        if self._drag is None:
            return None
        before, targets = self._drag, self._drag_target
        self._drag = self._drag_target = self._drag_anchor = None
        self._drag_base = {}
        if targets is None:
            return None
        # The constraint dict still holds ``before``; the deformer already holds the targets.
        change = self._change("move", targets, group=len(targets) > 1)
        if change is None:
            for v, value in before.items():
                self._apply_to(self.deformer, v, value)
        return change

    def cancel_drag(self) -> None:
        """Abandon the drag and put the vertices back as they were."""
        if self._drag is None:
            return
        before = self._drag
        self._drag = self._drag_target = self._drag_anchor = None
        self._drag_base = {}
        for v, value in before.items():
            self._apply_to(self.deformer, v, value)

    # -- solving --------------------------------------------------------------------------------

    def exact_frame(self) -> Frame:
        """Solve cold under the current constraints (the reproducible result)."""
        self.require_graph()
        self._ensure_solved()
        return self._frame(exact=True)

    def _ensure_solved(self) -> None:
        if not self._solution_current:
            self.deformer.solve(cold=True)
            self._solution_current = True

    def live_frame(
        self, target: Iterable[float] | None = None, *, proxy: bool = False,
        track: np.ndarray | None = None,
    ) -> Frame:  # fmt: skip
        """One drag frame: move the dragged node to ``target`` and warm-start a few iterations.

        With ``proxy`` (and a proxy for the graph) only the drag proxy is blended, and the user
        vertices ``track`` (t,) are blended on their own into ``Frame.tracked``.
        """
        self.require_graph()
        if target is not None:
            self.drag_to(target)
        self._solution_current = False  # a live frame is not the exact solution
        self.deformer.solve(max_iterations=self.live_iterations)
        chosen = self.proxy if proxy else None
        if chosen is None:
            return self._frame(exact=False)
        return self._proxy_frame(chosen, track)

    def _proxy_frame(self, proxy: Proxy, track: np.ndarray | None) -> Frame:
        deformer = self.deformer
        start = time.perf_counter()
        rotations, translations = deformer.transforms()
        points, normals = deform_proxy(proxy, deformer.rest_positions, rotations, translations)
        tracked = None
        if track is not None and len(track):
            ids = np.asarray(track, dtype=np.int64)
            skin = deformer.skin
            tracked = blend_points(deformer.tri.points[ids], Skin(skin.node_ids[ids],
                                   skin.weights[ids]), deformer.rest_positions, rotations,
                                   translations)  # fmt: skip
        blend_ms = (time.perf_counter() - start) * 1e3
        stats = replace(deformer.stats, blend_ms=blend_ms)
        nodes = deformer.rest_positions + translations
        return Frame(points, normals, nodes, stats, 0.0, False, proxy=True, tracked=tracked)

    def distortion(self, points: np.ndarray) -> np.ndarray:
        """(n_user,) per-point ARAP energy a_i (``core.distortion``) of user points (n_user, 3)
        against the rest shape; zeros before a graph exists."""
        if self.deformer is None:
            return np.zeros(len(points))
        tri = self.deformer.tri
        if getattr(self, "_distortion_of", None) is not tri:
            self._distortion = VertexDistortion(tri.vertices, tri.faces, tri.user_to_vertex)
            self._distortion_of = tri
        return self._distortion(points)

    def rest_frame(self) -> Frame:
        """The undeformed mesh (before a graph exists)."""
        if self.mesh is None or self.rest_normals is None:
            raise EdgeDeformError("there is no mesh; open one first.")
        points = np.asarray(self.mesh.points, dtype=np.float64)
        return Frame(points, self.rest_normals, np.zeros((0, 3)),
                     DeformStats(0, 0.0, "rest", 0, 0.0, 0.0), 0.0, True)  # fmt: skip

    def _frame(self, exact: bool) -> Frame:
        deformer = self.deformer
        start = time.perf_counter()
        rotations, translations = deformer.transforms()
        # Blended here, not by ``deformed_points``: that would solve again after a hold.
        points = blend_points(deformer.tri.points, deformer.skin, deformer.rest_positions,
                              rotations, translations)  # fmt: skip
        blend_ms = (time.perf_counter() - start) * 1e3
        start = time.perf_counter()
        normals = blend_normals(self.rest_normals, deformer.skin, rotations)
        normals_ms = (time.perf_counter() - start) * 1e3
        stats = replace(deformer.stats, blend_ms=blend_ms)
        nodes = deformer.rest_positions + translations
        return Frame(points, normals, nodes, stats, normals_ms, exact)

    # -- internals ------------------------------------------------------------------------------

    def require_graph(self) -> None:
        """The rule for edits: there must be a graph (EdgeDeformError, one sentence)."""
        if self.deformer is None:
            raise EdgeDeformError("there is no graph yet; build it first.")

    def require_idle(self) -> None:
        """The rule for changes of document: no drag in progress."""
        if self._drag is not None:
            raise EdgeDeformError("finish the drag first.")

    @staticmethod
    def _apply_to(deformer: Deformer, vid: int, value: Constraint) -> None:
        if value is None:
            deformer.release(vid)
        elif isinstance(value, str) and value == FIXED:
            deformer.fix([vid])
        else:
            deformer.move({vid: value})

    def _apply(self, change: Change, forward: bool) -> None:
        self._solution_current = self._solution_current and change.keeps_shape
        items = change.items if forward else reversed(change.items)
        for vid, before, after in items:
            value = after if forward else before
            self._apply_to(self.deformer, vid, value)
            if value is None:
                self._constraints.pop(vid, None)
            else:
                self._constraints[vid] = value
        for vid, before, after in change.groups:
            value = after if forward else before
            if value is None:
                self._group_of.pop(vid, None)
            else:
                self._group_of[vid] = value

    def _changed(self) -> None:
        self._autosave()
        self._emit("constraints")

    def _autosave(self) -> None:
        """Write the recovery file while there are unsaved edits; remove it otherwise."""
        if self.recovery_file is None:
            return
        from edgedeform.app.gui.state import (  # local: keeps imports light
            clear_recovery,
            write_recovery,
        )

        try:
            if self.dirty and self.mesh_path is not None:
                write_recovery(self.session(), self.recovery_file)
            else:
                clear_recovery(self.recovery_file)
            self.autosave_error = None
        except (OSError, EdgeDeformError) as exc:
            self.autosave_error = f"autosave failed: {exc}"
