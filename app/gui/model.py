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

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pyvista as pv
from edgedeform.app.gui.frames import DragFrames
from edgedeform.app.gui.handles import SurfaceHandles
from edgedeform.app.gui.history import UndoHistory
from edgedeform.app.gui.proxy import PROXY_MIN_FACES, Proxy, build_proxy
from edgedeform.app.gui.records import (  # noqa: F401 - the records are the model's words too
    FIXED,
    Change,
    Constraint,
    Frame,
    Held,
    frozen,
    is_held,
)
from edgedeform.core.deformer import Deformer
from edgedeform.core.errors import ConstraintError, EdgeDeformError
from edgedeform.core.graph import build_graph
from edgedeform.core.intake import file_sha256, prepare_mesh
from edgedeform.core.options import GraphOptions, SolverOptions
from edgedeform.core.session import Session, save_session, session_from_deformer
from edgedeform.core.skin import Skin, blend_points, vertex_normals

HISTORY_LIMIT = 1000
LIVE_ITERATIONS = 3

class EditModel(SurfaceHandles, DragFrames, UndoHistory):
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
        self.tri = None  # ``core.intake.TriMesh`` of ``mesh`` (its check, reused by the build)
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
        self.tri = tri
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
        tri = self.tri if self.tri is not None else prepare_mesh(self.mesh)
        # The mesh was checked when it opened (``prepare_mesh``: 4 s at 776k vertices under
        # load, spent at 0 % when ``Deformer`` did it again); equal to ``Deformer(mesh, graph,
        # solver)`` bit for bit (``Deformer.from_graph``).
        return Deformer.from_graph(self.mesh, tri, build_graph(tri, graph, progress), solver)

    @staticmethod
    def make_proxy(deformer: Deformer) -> Proxy | None:
        """The drag proxy of a deformer's mesh (``app.gui.proxy``), None for meshes with fewer
        than PROXY_MIN_FACES triangles (drawn as they are). VTK: call it on the GUI thread."""
        if len(deformer.tri.faces) < PROXY_MIN_FACES:
            return None
        return build_proxy(deformer.tri, deformer.skin)

    @property
    def proxy(self) -> Proxy | None:
        """The current graph's drag proxy (built by ``adopt_deformer``; on first use for a
        deformer set otherwise)."""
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
        landmarks: dict | None = None,
    ) -> tuple[int, int]:
        """Use a newly built graph; re-apply ``constraints`` (default: the current ones) and
        the landmarks (``landmarks``, {label: SurfaceHandle}; default: the current ones).

        The graph's drag proxy is built here (``make_proxy``), so on the caller's thread: the
        GUI thread (VTK beside the view's render in a worker deadlocked), before the first drag.

        A constraint on a vertex that is not a key point of the new graph becomes a soft handle;
        only ones the deformer refuses (a vertex the mesh lacks) are dropped. The undo history
        starts over. Returns (kept, dropped).
        """
        self.require_idle()
        wanted = dict(self._constraints if constraints is None else constraints)
        # Landmarks: the session's (adopt_session), else those of the graph this one replaces.
        points = landmarks if landmarks is not None else (
            {} if self.deformer is None else self.deformer.points)
        deformer.clear()
        kept: dict[int, Constraint] = {}
        for vid, value in wanted.items():
            value = frozen(value)
            try:
                self._apply_to(deformer, vid, value)
            except ConstraintError:
                continue
            if value is not None:
                kept[int(vid)] = value
        if points:
            deformer.move_points(list(points), np.array([h.at for h in points.values()]),
                                 [h.target for h in points.values()])  # fmt: skip
        if self.rest_normals is None or deformer.mesh is not self.mesh:
            self.rest_normals = vertex_normals(deformer.tri)
        self.deformer = deformer
        self._proxy = (deformer, self.make_proxy(deformer))
        self.mesh, self.tri = deformer.mesh, deformer.tri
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
        saved: bool = True,
    ) -> tuple[int, int]:  # fmt: skip
        """Take a session's mesh, settings and constraints with its built deformer."""
        self.require_idle()
        self.mesh_path = Path(session.mesh)
        self.mesh_sha256 = session.mesh_sha256 or (
            file_sha256(session.mesh) if Path(session.mesh).is_file() else None
        )
        self.session_path = path
        self.mesh, self.tri = deformer.mesh, deformer.tri
        self.rest_normals = vertex_normals(deformer.tri)
        self.deformer = None
        self._constraints = {}
        self._group_of = {}
        self._reset_history()
        self._emit("mesh")
        # The built deformer holds every constraint, the session's regions expanded to vertices.
        constraints: dict[int, Constraint] = {int(v): FIXED for v in deformer.fixed_vertex_ids}
        constraints.update({int(v): tuple(map(float, to))
                            for v, to in deformer.moved_targets.items()})  # fmt: skip
        constraints.update({int(v): FIXED for v in deformer.soft_fixed_vertex_ids})
        constraints.update({int(v): tuple(map(float, to))
                            for v, to in deformer.soft_moved_targets.items()})  # fmt: skip
        return self.adopt_deformer(deformer, constraints, saved=saved,
                                   landmarks=deformer.points)  # fmt: skip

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
        return current != self._saved and bool(current[3] or self._saved[3] or current[4]
                                               or self._saved[4])  # constraints or landmarks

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
            self._landmark_state(),
        )

    def _landmark_state(self) -> tuple:
        """The landmarks (label, where, target) of the deformer, for the saved-state test."""
        if self.deformer is None:
            return ()
        return tuple((label, tuple(h.at), tuple(h.target))
                     for label, h in self.deformer.points.items())  # fmt: skip

    def set_landmarks(self, labels, at: np.ndarray, targets, label: str = "landmarks"
                      ) -> Change | None:  # fmt: skip
        """Bind landmarks (``Deformer.move_points``: closest surface points) and send them to
        ``targets`` (a row None: held); a label given before is replaced. One undo step
        (``label``); None when nothing changed."""
        labels = list(labels)
        return self._landmark_change(label, lambda: self.deformer.move_points(labels, at,
                                                                              targets))

    def clear_landmarks(self) -> Change | None:
        """Release every landmark (one undo step)."""

        def release() -> None:
            for name in list(self.deformer.points):
                self.deformer.release_point(name)

        return self._landmark_change("clear landmarks", release)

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

    def release(self, vertex_id: int) -> Change | None:
        """Free a vertex."""
        return self._change("release", {vertex_id: None})

    def move(self, vertex_id: int, target: Iterable[float]) -> Change | None:
        """Send a vertex to a world position (one undo step; a non-key vertex softly)."""
        return self._change("move", {vertex_id: tuple(target)})

    def reset_all(self) -> Change | None:
        """Free every vertex (one undo step)."""
        return self._change("reset all", dict.fromkeys(self._constraints))

    # -- internals ------------------------------------------------------------------------------

    def require_graph(self) -> None:
        """The rule for edits: there must be a graph (EdgeDeformError, one sentence)."""
        if self.deformer is None:
            raise EdgeDeformError("there is no graph yet; build it first.")

    def require_idle(self) -> None:
        """The rule for changes of document: no drag in progress."""
        if self._drag is not None:
            raise EdgeDeformError("finish the drag first.")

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
