"""The GUI's Qt-free editing model: undo/redo, drags as one step, dirty flag, autosave, recovery."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import bumpy_sphere
from edgedeform.app.gui import state
from edgedeform.app.gui.model import FIXED, EditModel
from edgedeform.app.paths import REPO
from edgedeform.core.deformer import Deformer
from edgedeform.core.errors import ConstraintError, EdgeDeformError
from edgedeform.core.intake import prepare_mesh
from edgedeform.core.session import build_deformer, load_session
from edgedeform.core.skin import vertex_normals

NODES = 40


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "sphere.ply"
    bumpy_sphere(3, seed=5).save(path)
    return path


@pytest.fixture(scope="module")
def built(mesh_file):
    from edgedeform.core.intake import read_mesh

    mesh = read_mesh(mesh_file)
    return mesh, Deformer(mesh, nodes=NODES)


@pytest.fixture
def model(tmp_path, mesh_file, built):
    mesh, deformer = built
    m = EditModel(tmp_path / "state" / "recovery.json")
    m.open_mesh(mesh, mesh_file)
    m.adopt_deformer(deformer)
    return m


def vid(model, node):
    return model.node_vertex_id(node)


def test_gui_model_imports_no_qt():
    code = (
        "import sys, app.gui, app.gui.model, app.gui.state\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('PySide6', 'pyvistaqt', 'PyQt5', 'PyQt6'))\n"
        "print(' '.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True
    )
    assert result.stdout.strip() == ""


def test_vertex_normals_are_unit_and_outward(built):
    mesh, deformer = built
    normals = vertex_normals(prepare_mesh(mesh))
    assert normals.shape == (mesh.n_points, 3)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    points = np.asarray(mesh.points)
    assert (np.einsum("ij,ij->i", normals, points - points.mean(axis=0)) > 0).mean() > 0.95


def test_toggle_fix_undo_redo_restores_exactly(model):
    rest = model.exact_frame().points
    a, b = vid(model, 0), vid(model, 7)
    model.toggle_fixed(a)
    target = model.deformer.rest_positions[7] + [0.0, 0.0, 0.3]
    model.move(b, target)
    moved = model.exact_frame().points
    assert model.constraints == {a: FIXED, b: tuple(float(c) for c in target)}
    assert not np.array_equal(moved, rest)
    assert model.undo().label == "move"
    assert model.constraints == {a: FIXED}
    assert model.undo().label == "fix"
    assert model.constraints == {}
    np.testing.assert_array_equal(model.exact_frame().points, rest)
    assert model.undo() is None
    model.redo()
    model.redo()
    np.testing.assert_array_equal(model.exact_frame().points, moved)
    assert not model.can_redo
    model.toggle_fixed(a)  # fixed -> free
    assert model.constraint_of(a) is None
    assert model.deformer.node_state()[0] == 0


def test_drag_is_one_undo_step(model):
    b = vid(model, 5)
    model.fix(vid(model, 1))
    steps = len(model._history)
    model.begin_drag(b)
    start = model.deformer.node_positions()[5].copy()
    for dz in np.linspace(0.01, 0.25, 12):
        frame = model.live_frame(start + [0.0, 0.0, dz])
        assert not frame.exact
        assert frame.points.shape == (model.mesh.n_points, 3)
    with pytest.raises(EdgeDeformError):
        model.undo()  # not during a drag
    change = model.end_drag()
    assert len(model._history) == steps + 1
    assert change.items == ((b, None, tuple(start + [0.0, 0.0, 0.25])),)
    np.testing.assert_allclose(model.exact_frame().nodes[5], start + [0.0, 0.0, 0.25], atol=1e-9)
    model.undo()
    assert model.constraint_of(b) is None
    assert model.deformer.node_state()[5] == 0


def test_cancelled_drag_changes_nothing(model):
    b = vid(model, 3)
    model.fix(b)
    before = model.exact_frame().points
    model.begin_drag(b)
    model.live_frame(model.deformer.rest_positions[3] + 0.2)
    model.cancel_drag()
    assert model.constraints == {b: FIXED}
    np.testing.assert_array_equal(model.exact_frame().points, before)
    model.begin_drag(b)
    assert model.end_drag() is None  # pressed, never moved
    assert model.constraints == {b: FIXED}


def test_reset_all_is_undoable(model):
    ids = [vid(model, i) for i in (0, 4, 9)]
    for v in ids:
        model.fix(v)
    model.reset_all()
    assert model.constraints == {}
    model.undo()
    assert sorted(model.constraints) == sorted(ids)


def non_key_vertex(model, skip=0):
    ids = set(model.deformer.node_vertex_ids.tolist())
    return [v for v in range(model.mesh.n_points) if v not in ids][skip]


def test_non_key_vertex_becomes_a_soft_handle(model):
    v = non_key_vertex(model)
    model.fix(v)
    assert model.constraints == {v: FIXED} and model.is_soft(v)
    assert model.deformer.soft_fixed_vertex_ids == [v]
    assert model.deformer.fixed_vertex_ids == [] and model.soft_handles() == {v: FIXED}
    model.undo()
    assert model.constraints == {} and model.deformer.soft_fixed_vertex_ids == []


def test_bad_vertex_is_refused_before_any_change(model):
    with pytest.raises(ConstraintError):
        model.fix(model.mesh.n_points + 3)
    with pytest.raises(ConstraintError):
        model._change("fix", {vid(model, 0): FIXED, -1: FIXED})
    assert not model.can_undo and model.constraints == {}
    assert model.deformer.fixed_vertex_ids == []


def test_soft_handles_undo_redo_and_drag(model):
    rest = model.exact_frame().points
    a, b = non_key_vertex(model, 0), non_key_vertex(model, 40)
    model.fix(vid(model, 0))
    model.toggle_fixed(a)
    target = tuple(model.mesh.points[b] + np.array([0.0, 0.0, 0.3]))
    model.move(b, target)
    moved = model.exact_frame().points
    assert model.deformer.soft_moved_targets.keys() == {b}
    assert not np.array_equal(moved, rest)
    assert np.linalg.norm(moved[b] - target) < np.linalg.norm(rest[b] - target)
    model.undo()
    assert model.deformer.soft_moved_targets == {} and model.constraint_of(a) == FIXED
    model.redo()
    np.testing.assert_array_equal(model.exact_frame().points, moved)
    # A drag of a soft handle is one undo step, too.
    steps = len(model._history)
    model.begin_drag(a)
    start = np.asarray(model.mesh.points[a], dtype=np.float64)
    for dz in np.linspace(0.01, 0.2, 5):
        model.live_frame(start + [0.0, 0.0, dz])
    change = model.end_drag()
    assert len(model._history) == steps + 1 and change.items[0][:2] == (a, FIXED)
    assert a in model.deformer.soft_moved_targets
    model.undo()
    assert model.deformer.soft_fixed_vertex_ids == [a]
    model.toggle_fixed(a)  # fixed -> free
    assert model.constraint_of(a) is None and model.deformer.soft_fixed_vertex_ids == []


def test_fix_many_is_one_step(model):
    ids = [non_key_vertex(model, i) for i in range(0, 60, 6)] + [vid(model, 3)]
    model.move(ids[0], model.mesh.points[ids[0]] + 0.1)
    change = model.fix_many(ids)
    assert len(change.items) == len(ids) - 1  # the moved one stays moved
    assert model.counts() == (len(ids) - 1, 1) and model.soft_count() == len(ids) - 1
    model.undo()
    assert list(model.constraints) == [ids[0]]


def test_soft_handles_round_trip_through_session_and_recovery(model, tmp_path, built):
    a, b = non_key_vertex(model, 5), non_key_vertex(model, 70)
    target = tuple(float(c) for c in model.mesh.points[b] + np.array([0.125, -0.25, 0.5]))
    model.fix(vid(model, 1))
    model.fix(a)
    model.move(b, target)
    shown = model.deformed_mesh().points
    session, _ = state.read_recovery(model.recovery_file)
    assert session.soft_fixed == [a] and session.soft_moved == {b: target}
    path = model.save_session(tmp_path / "soft.json")
    document = json.loads(path.read_text())
    assert document["soft_fixed"] == [a] and document["fixed"] == [vid(model, 1)]
    loaded = load_session(path)
    np.testing.assert_array_equal(np.asarray(build_deformer(loaded).deform().points), shown)
    _, deformer = built
    other = EditModel(None)
    other.adopt_session(loaded, deformer, path=path)
    assert other.constraints == model.constraints and not other.dirty
    np.testing.assert_array_equal(np.asarray(other.deformed_mesh().points), shown)


def test_history_is_capped(tmp_path, built, mesh_file):
    mesh, deformer = built
    m = EditModel(None, history_limit=5)
    m.open_mesh(mesh, mesh_file)
    m.adopt_deformer(deformer)
    for _ in range(8):
        m.toggle_fixed(m.node_vertex_id(0))
    assert len(m._history) == 5


def test_dirty_flag_follows_saved_state(model, tmp_path):
    assert not model.dirty
    a = vid(model, 2)
    model.fix(a)
    assert model.dirty
    model.undo()
    assert not model.dirty  # back to the saved state
    model.fix(a)
    model.save_session(tmp_path / "s.json")
    assert not model.dirty
    model.release(a)
    assert model.dirty


def test_autosave_writes_and_clears_recovery(model, tmp_path):
    recovery = model.recovery_file
    a, b = vid(model, 2), vid(model, 11)
    model.fix(a)
    assert recovery.is_file()
    target = tuple(model.deformer.rest_positions[11] + [0.125, -0.5, 1.0 / 3.0])
    model.move(b, target)
    session, written = state.read_recovery(recovery)
    assert written
    assert session.fixed == [a] and session.moved == {b: target}  # floats round-trip exactly
    assert session.mesh.is_absolute() and session.mesh == model.mesh_path.resolve()
    model.save_session(tmp_path / "saved.json")
    assert not recovery.exists()  # nothing unsaved any more


def test_saved_session_reproduces_the_model(model, tmp_path):
    model.fix(vid(model, 0))
    model.move(vid(model, 20), model.deformer.rest_positions[20] + [0.3, 0.1, -0.2])
    shown = model.exact_frame().points
    path = model.save_session(tmp_path / "s.json")
    document = json.loads(path.read_text())
    assert document["graph"]["nodes"] == NODES and document["mesh_sha256"] == model.mesh_sha256
    replay = build_deformer(load_session(path)).deform()
    np.testing.assert_array_equal(
        np.asarray(replay.points), np.asarray(model.deformed_mesh().points)
    )
    np.testing.assert_array_equal(np.asarray(model.deformed_mesh().points, dtype=np.float64),
                                  shown.astype(np.asarray(replay.points).dtype))  # fmt: skip


def test_adopting_a_new_graph_keeps_fitting_constraints(model, built):
    mesh, _ = built
    a = vid(model, 0)
    model.fix(a)
    other = Deformer(mesh, nodes=NODES - 10)
    kept, dropped = model.adopt_deformer(other)
    assert (kept, dropped) == (1, 0)  # kept: exactly on a key point, else as a soft handle
    assert model.constraints == {a: FIXED}
    assert model.is_soft(a) == (a not in set(other.node_vertex_ids.tolist()))
    assert not model.can_undo


def test_recent_files_and_state_dir(tmp_path, monkeypatch, mesh_file):
    monkeypatch.setenv(state.STATE_DIR_ENV, str(tmp_path / "st"))
    assert state.recovery_path() == tmp_path / "st" / "recovery.json"
    assert state.load_recent() == []
    state.add_recent(mesh_file)
    state.add_recent(tmp_path / "missing.ply")
    assert state.load_recent() == [mesh_file.resolve()]  # the missing file is left out
    (tmp_path / "st" / "recovery.json").write_text("{not json")
    with pytest.raises(EdgeDeformError):
        state.read_recovery()


def test_a_surface_handle_holds_no_key_point_and_clicks_off_completely(model):
    """A patch near a key point (the collapse's key points are surface vertices) holds only
    vertices that are not key points, so clicking the handle off frees all it held."""
    d = model.deformer
    rest = np.asarray(d.tri.points, dtype=np.float64)
    keys = set(d.node_vertex_ids.tolist())
    radius = model.current_handle_radius()
    clicked = []
    for node in d.node_vertex_ids[:20]:
        # The free vertex farthest from the key point within the radius: a farthest-point
        # patch around it reaches for the key point first.
        distance = np.linalg.norm(rest - rest[int(node)], axis=1)
        inside = [int(v) for v in np.argsort(distance) if distance[v] < radius and v not in keys]
        clicked.append(inside[-1])
    for vertex in clicked:
        patch = model.handle_patch(vertex)
        assert vertex in patch and not keys & set(patch.tolist())
    vertex = clicked[0]
    patch = model.handle_patch(vertex)
    model.toggle_handle(vertex)
    assert set(model.constraints) == set(patch.tolist()) and model.deformer.fixed_vertex_ids == []
    model.toggle_handle(vertex)
    assert model.constraints == {}
