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
    moved to that world position.

Frames: :meth:`EditModel.exact_frame` solves from the identity (``Deformer.solve(cold=True)``),
so what the window shows after every discrete change, undo included, is a function of the
constraints alone and equals what ``Deformer.deform`` — and so ``edgedeform deform`` — produces.
:meth:`EditModel.live_frame` warm-starts a few Gauss–Newton iterations per drag frame; it touches
only the deformer, so it may run in a worker thread while the GUI thread leaves the model alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyvista as pv

from core.deformer import Deformer, DeformStats
from core.errors import ConstraintError, EdgeDeformError
from core.intake import TriMesh, file_sha256, prepare_mesh
from core.options import GraphOptions, SolverOptions
from core.session import Session, save_session, session_from_deformer
from core.skin import blend_normals

FIXED = "fixed"
Constraint = None | str | tuple[float, float, float]
HISTORY_LIMIT = 1000
LIVE_ITERATIONS = 3


@dataclass(frozen=True)
class Change:
    """One undo step: ``items`` are (vertex id, value before, value after)."""

    label: str
    items: tuple[tuple[int, Constraint, Constraint], ...]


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
    """

    points: np.ndarray
    normals: np.ndarray
    nodes: np.ndarray
    stats: DeformStats
    normals_ms: float
    exact: bool


def vertex_normals(tri: TriMesh) -> np.ndarray:
    """(n_user, 3) unit area-weighted normals of the welded mesh, in the user's point order.

    Points that no face uses get a zero normal.
    """
    v, f = tri.vertices, tri.faces
    face_normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    corners = f.ravel()
    weights = np.repeat(face_normals, 3, axis=0)
    acc = np.column_stack(
        [np.bincount(corners, weights=weights[:, a], minlength=len(v)) for a in range(3)]
    )
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    acc = np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)
    out = np.zeros((len(tri.points), 3))
    used = tri.user_to_vertex >= 0
    out[used] = acc[tri.user_to_vertex[used]]
    return out


def _frozen(value: Constraint) -> Constraint:
    if value is None or value == FIXED:
        return value
    return tuple(float(c) for c in np.asarray(value, dtype=np.float64).reshape(3))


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
        self.graph_options = GraphOptions()
        self.solver_options = SolverOptions()
        self.session_path: Path | None = None
        self.autosave_error: str | None = None
        self._constraints: dict[int, Constraint] = {}
        self._history: list[Change] = []
        self._position = 0  # number of history records applied
        self._saved: tuple = self._snapshot()
        self._drag: tuple[int, Constraint] | None = None
        self._drag_target: tuple[float, float, float] | None = None
        self._listeners: list[Callable[[str], None]] = []

    # -- observation ----------------------------------------------------------------------------

    def subscribe(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(event)`` on "mesh", "graph", "constraints" and "saved"."""
        self._listeners.append(listener)

    def _emit(self, event: str) -> None:
        for listener in list(self._listeners):
            listener(event)

    # -- document -------------------------------------------------------------------------------

    def open_mesh(self, mesh: pv.PolyData, path: str | Path) -> None:
        """Start over on a mesh (checked first: MeshValidationError leaves the model as it was)."""
        tri = prepare_mesh(mesh, str(path))
        self._require_idle()
        self.mesh = mesh
        self.mesh_path = Path(path)
        self.mesh_sha256 = file_sha256(path) if Path(path).is_file() else None
        self.rest_normals = vertex_normals(tri)
        self.deformer = None
        self.session_path = None
        self._constraints = {}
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

    def options_differ(self, graph: GraphOptions, solver: SolverOptions) -> bool:
        """True when a graph built with these options would differ from the current one."""
        return (graph, solver) != (self.graph_options, self.solver_options)

    def adopt_deformer(
        self,
        deformer: Deformer,
        constraints: dict[int, Constraint] | None = None,
        *,
        saved: bool = False,
    ) -> tuple[int, int]:
        """Use a newly built graph; re-apply ``constraints`` (default: the current ones).

        A constraint on a vertex that is not a key point of the new graph becomes a soft handle;
        only ones the deformer refuses (a vertex the mesh lacks) are dropped. The undo history
        starts over. Returns (kept, dropped).
        """
        self._require_idle()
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
        self.mesh = deformer.mesh
        self.graph_options = deformer.graph_options
        self.solver_options = deformer.solver_options
        self._constraints = kept
        self._reset_history()
        if saved:
            self._saved = self._snapshot()
        self._autosave()
        self._emit("graph")
        return len(kept), len(wanted) - len(kept)

    def adopt_session(
        self, session: Session, deformer: Deformer, *, path: Path | None = None, saved: bool = True
    ) -> tuple[int, int]:
        """Take a session's mesh, settings and constraints with its built deformer."""
        self._require_idle()
        self.mesh_path = Path(session.mesh)
        self.mesh_sha256 = session.mesh_sha256 or (
            file_sha256(session.mesh) if Path(session.mesh).is_file() else None
        )
        self.session_path = path
        self.mesh = deformer.mesh
        self.rest_normals = vertex_normals(deformer.tri)
        self.deformer = None
        self._constraints = {}
        self._reset_history()
        self._emit("mesh")
        constraints: dict[int, Constraint] = {int(v): FIXED for v in session.fixed}
        constraints.update({int(v): tuple(to) for v, to in session.moved.items()})
        constraints.update({int(v): FIXED for v in session.soft_fixed})
        constraints.update({int(v): tuple(to) for v, to in session.soft_moved.items()})
        return self.adopt_deformer(deformer, constraints, saved=saved)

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
        self._require_idle()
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
        self._require_graph()
        return not self.deformer.is_key_point(vertex_id)

    def soft_handles(self) -> dict[int, Constraint]:
        """{vertex id: FIXED or (x, y, z)} of the constrained vertices that are not key points."""
        if self.deformer is None:
            return {}
        return {v: c for v, c in self._constraints.items() if not self.deformer.is_key_point(v)}

    def counts(self) -> tuple[int, int]:
        """(fixed, moved) numbers of constrained vertices (key points and soft handles)."""
        fixed = sum(1 for v in self._constraints.values() if v == FIXED)
        return fixed, len(self._constraints) - fixed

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
        """Fixed becomes free; free or moved becomes fixed (at its rest position).

        Any vertex: a key point is held exactly, any other vertex as a soft handle.
        """
        before = self.constraint_of(vertex_id)
        return self._change(
            "fix" if before != FIXED else "free", {vertex_id: None if before == FIXED else FIXED}
        )

    def fix(self, vertex_id: int) -> Change | None:
        """Hold a vertex at its rest position (a non-key vertex softly)."""
        return self._change("fix", {vertex_id: FIXED})

    def fix_many(self, vertex_ids: Iterable[int], label: str = "fix region") -> Change | None:
        """Hold many vertices at rest as one undo step; moved vertices among them stay moved."""
        ids = [int(v) for v in vertex_ids]
        return self._change(label, {v: FIXED for v in ids if self.constraint_of(v) is None})

    def release(self, vertex_id: int) -> Change | None:
        """Free a vertex."""
        return self._change("release", {vertex_id: None})

    def move(self, vertex_id: int, target: Iterable[float]) -> Change | None:
        """Send a vertex to a world position (one undo step; a non-key vertex softly)."""
        return self._change("move", {vertex_id: tuple(target)})

    def reset_all(self) -> Change | None:
        """Free every vertex (one undo step)."""
        return self._change("reset all", dict.fromkeys(self._constraints))

    def _change(self, label: str, values: dict[int, Constraint]) -> Change | None:
        self._require_graph()
        self._require_idle()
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
        change = Change(label, tuple(items))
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
        self._require_idle()
        if not self.can_undo:
            return None
        self._position -= 1
        change = self._history[self._position]
        self._apply(change, forward=False)
        self._changed()
        return change

    def redo(self) -> Change | None:
        """Repeat the last undone change; None when there is nothing to redo."""
        self._require_idle()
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

    def begin_drag(self, vertex_id: int) -> None:
        """Start moving a vertex (key point or soft handle); nothing is recorded until
        ``end_drag``."""
        self._require_graph()
        self._require_idle()
        self.deformer.is_key_point(vertex_id)  # ConstraintError for a vertex the mesh lacks
        self._drag = (int(vertex_id), self._constraints.get(int(vertex_id)))
        self._drag_target = None

    def drag_to(self, target: Iterable[float]) -> None:
        """Move the dragged vertex (deformer only; safe from the live worker thread)."""
        if self._drag is None:
            raise EdgeDeformError("no drag is in progress.")
        point = _frozen(tuple(target))
        self.deformer.move({self._drag[0]: point})
        self._drag_target = point

    def end_drag(self) -> Change | None:
        """Finish the drag as one undo step (None when the node did not move)."""
        if self._drag is None:
            return None
        vid, before = self._drag
        target = self._drag_target
        self._drag = None
        self._drag_target = None
        if target is None:
            return None
        # The constraint dict still holds ``before``; the deformer already holds the target.
        change = self._change("move", {vid: target})
        if change is None:
            self._apply_to(self.deformer, vid, before)
        return change

    def cancel_drag(self) -> None:
        """Abandon the drag and put the node back as it was."""
        if self._drag is None:
            return
        vid, before = self._drag
        self._drag = None
        self._drag_target = None
        self._apply_to(self.deformer, vid, before)

    # -- solving --------------------------------------------------------------------------------

    def exact_frame(self) -> Frame:
        """Solve cold under the current constraints (the reproducible result)."""
        self._require_graph()
        self.deformer.solve(cold=True)
        return self._frame(exact=True)

    def live_frame(self, target: Iterable[float] | None = None) -> Frame:
        """One drag frame: move the dragged node to ``target`` and warm-start a few iterations."""
        self._require_graph()
        if target is not None:
            self.drag_to(target)
        self.deformer.solve(max_iterations=self.live_iterations)
        return self._frame(exact=False)

    def rest_frame(self) -> Frame:
        """The undeformed mesh (before a graph exists)."""
        if self.mesh is None or self.rest_normals is None:
            raise EdgeDeformError("there is no mesh; open one first.")
        points = np.asarray(self.mesh.points, dtype=np.float64)
        return Frame(points, self.rest_normals, np.zeros((0, 3)),
                     DeformStats(0, 0.0, "rest", 0, 0.0, 0.0), 0.0, True)  # fmt: skip

    def _frame(self, exact: bool) -> Frame:
        deformer = self.deformer
        points = deformer.deformed_points()
        start = time.perf_counter()
        rotations, _ = deformer.transforms()
        normals = blend_normals(self.rest_normals, deformer.skin, rotations)
        normals_ms = (time.perf_counter() - start) * 1e3
        return Frame(points, normals, deformer.node_positions(), deformer.stats, normals_ms, exact)

    # -- internals ------------------------------------------------------------------------------

    def _require_graph(self) -> None:
        if self.deformer is None:
            raise EdgeDeformError("there is no graph yet; build it first.")

    def _require_idle(self) -> None:
        if self._drag is not None:
            raise EdgeDeformError("finish the drag first.")

    @staticmethod
    def _apply_to(deformer: Deformer, vid: int, value: Constraint) -> None:
        if value is None:
            deformer.release(vid)
        elif value == FIXED:
            deformer.fix([vid])
        else:
            deformer.move({vid: value})

    def _apply(self, change: Change, forward: bool) -> None:
        items = change.items if forward else reversed(change.items)
        for vid, before, after in items:
            value = after if forward else before
            self._apply_to(self.deformer, vid, value)
            if value is None:
                self._constraints.pop(vid, None)
            else:
                self._constraints[vid] = value

    def _changed(self) -> None:
        self._autosave()
        self._emit("constraints")

    def _autosave(self) -> None:
        """Write the recovery file while there are unsaved edits; remove it otherwise."""
        if self.recovery_file is None:
            return
        from app.gui.state import clear_recovery, write_recovery  # local: keeps imports light

        try:
            if self.dirty and self.mesh_path is not None:
                write_recovery(self.session(), self.recovery_file)
            else:
                clear_recovery(self.recovery_file)
            self.autosave_error = None
        except (OSError, EdgeDeformError) as exc:
            self.autosave_error = f"autosave failed: {exc}"
