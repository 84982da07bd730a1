"""Saved sessions keep their meaning: every earlier version is read with the rules it was written
under (issue 21), or refused in one line that says how to convert it.

The fixtures in tests/fixtures/sessions were written by earlier commits of main, session and mesh
both (their README says how): each must give the mesh it gave then, with today's code.
"""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from conftest import edgedeform
from edgedeform.app.paths import REPO
from edgedeform.core import session_versions as versions
from edgedeform.core.errors import SessionError
from edgedeform.core.options import SETTINGS, GraphOptions, SolverOptions
from edgedeform.core.session import (
    build_deformer,
    load_session,
    session_era,
    session_from_json,
)

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "sessions"
# Largest point distance from the old mesh, over the bounding-box diagonal (measured at most
# 1.2e-4; under the other era's rules the same sessions are 4e-3 to 9e-2 away).
TOLERANCE = versions.REPRODUCED
# (folder, session, --energy needed for the form both eras wrote, or None)
CASES = [
    ("v1-2026-12-12-first-release", "bar_demo.json", None),
    ("v1-2026-12-12-graph-settings", "bar_demo.json", None),
    ("v1-2026-12-15-before-scale-free", "bar_demo.json", "sums"),
    ("v1-2026-12-15-before-scale-free", "creature_soft.json", "sums"),
    ("v1-2026-12-15-scale-free", "bar_demo.json", "scale-free"),
    ("v1-2026-12-15-main", "bar_demo.json", "scale-free"),
    ("v1-2026-12-15-main", "creature_soft.json", "scale-free"),
]
OTHER = {"sums": "scale-free", "scale-free": "sums"}


def _deviation(session, old_mesh: Path) -> tuple[float, bool]:
    deformer = build_deformer(session)
    points = np.asarray(deformer.deform().points, dtype=np.float32)  # the PLY's own precision
    old = np.asarray(pv.read(old_mesh).points)
    deviation = float(np.abs(points - old).max() / deformer.mesh.length)
    return deviation, bool(np.array_equal(points, old))


@pytest.mark.parametrize(("folder", "name", "energy"), CASES, ids=lambda v: str(v))
def test_old_session_gives_its_old_mesh(folder, name, energy):
    path = FIXTURES / folder / name
    session = load_session(path, v1_energy=energy)
    deviation, _ = _deviation(session, path.with_suffix(".ply"))
    assert deviation < TOLERANCE


TWO_ERA_CASES = [c for c in CASES if c[2] is not None][:3]


@pytest.mark.parametrize(("folder", "name", "energy"), TWO_ERA_CASES, ids=lambda v: str(v))
def test_the_other_eras_rules_give_another_mesh(folder, name, energy):
    """The tolerance tells the eras apart: read under the other energy, a session is far off."""
    path = FIXTURES / folder / name
    session = load_session(path, v1_energy=energy)
    session.solver = replace(session.solver, energy=OTHER[energy])
    deviation, _ = _deviation(session, path.with_suffix(".ply"))
    assert deviation > 10 * TOLERANCE


def test_main_sessions_old_and_new_meshes_lie_on_the_same_minimum():
    """Sessions of the last commit before the package layout (5e8fd54) gave the same bytes of
    points until issue 20 changed the solver (the damping's floor: another path to the same
    minimum, within the stopping tests); now the old mesh and today's both lie within the
    tolerance of a solve converged to ε = 1e-14 (measured: 1.3e-4 / 1.5e-4 old, 6.9e-5 / 2.2e-4
    today), so what moved is where the iterations stop, not the problem solved."""
    for name in ("bar_demo.json", "creature_soft.json"):
        path = FIXTURES / "v1-2026-12-15-main" / name
        session = load_session(path, v1_energy="scale-free")
        tight = replace(session, solver=replace(session.solver, epsilon=1e-14,
                                                max_iterations=3000))  # fmt: skip
        deformer = build_deformer(tight)
        minimum = np.asarray(deformer.deform().points, dtype=np.float64)
        assert deformer.stats.stop_reason == "converged"
        size = deformer.mesh.length
        old = np.asarray(pv.read(path.with_suffix(".ply")).points, dtype=np.float64)
        today = np.asarray(build_deformer(session).deform().points, dtype=np.float64)
        assert np.abs(old - minimum).max() < TOLERANCE * size, name
        assert np.abs(today - minimum).max() < TOLERANCE * size, name


def test_first_forms_are_recognised_by_their_keys():
    first = json.loads((FIXTURES / "v1-2026-12-12-first-release" / "bar_demo.json").read_text())
    graph = json.loads((FIXTURES / "v1-2026-12-12-graph-settings" / "bar_demo.json").read_text())
    options = json.loads((FIXTURES / "v1-2026-12-15-main" / "bar_demo.json").read_text())
    assert versions.v1_era(first) is versions.FIRST_RELEASE
    assert versions.v1_era(graph) is versions.GRAPH_SETTINGS
    assert versions.v1_era(options) is None
    # A hand-written session with only some keys is no writer's form.
    assert versions.v1_era({"edgedeform_session": 1, "mesh": "m.ply", "nodes": 10}) is None


def test_the_era_tables_are_what_those_commits_wrote():
    """The demo sessions of the options form were written with their era's defaults (except
    the demo's own choices): the frozen tables must hold exactly those values."""
    for folder, era in (("v1-2026-12-15-before-scale-free", versions.BEFORE_SCALE_FREE),
                        ("v1-2026-12-15-scale-free", versions.SCALE_FREE),
                        ("v1-2026-12-15-main", versions.SCALE_FREE)):  # fmt: skip
        document = json.loads((FIXTURES / folder / "bar_demo.json").read_text())
        written = {**document["graph"], **document["solver"]}
        assert written == {k: v for k, v in era.settings.items() if k in written}, folder
        assert era.energy == ("sums" if era is versions.BEFORE_SCALE_FREE else "scale-free")
    first = json.loads((FIXTURES / "v1-2026-12-12-first-release" / "bar_demo.json").read_text())
    for key in ("nodes", "k", "weights"):
        assert first[key] == versions.FIRST_RELEASE.settings[key]
    for key, value in first["solver"].items():
        assert versions.FIRST_RELEASE.settings[key] == value


def test_current_version_table_is_the_settings_table():
    """Changing a default of core.options needs a new session version (or, before the version
    is released, this table): otherwise sessions that leave it out would change meaning."""
    assert versions.CURRENT is versions.BY_VERSION[versions.SESSION_VERSION] is versions.V3
    assert dict(versions.V3.settings) == {name: s.default for name, s in SETTINGS.items()}


def test_version_2_keeps_its_own_defaults():
    """Version 3 changed w_rot's default (5 → 1, issue 20) and collapses big meshes in rounds;
    version 2's table is frozen as it was, and the two differ in those settings alone."""
    v2, v3 = dict(versions.V2.settings), dict(versions.V3.settings)
    assert {k for k in v2 if v2[k] != v3[k]} == {"w_rot", "collapse_order"}
    assert (v2["w_rot"], v3["w_rot"]) == (5.0, 1.0)
    assert (v2["collapse_order"], v3["collapse_order"]) == ("exact", "rounds")


def test_a_version_2_session_that_leaves_w_rot_out_keeps_its_mesh(tmp_path):
    """A hand-written version 2 session without w_rot is solved with version 2's 5.0 (the same
    mesh, bit for bit, as one that names it), not today's default; as version 3 it takes 1.0
    and gives another mesh. Its upgrade writes a version 3 session naming 5.0: the same mesh."""
    bar = REPO / "sample_meshes" / "bar.ply"
    base = {"mesh": str(bar), "graph": {"nodes": 40}, "fixed": [], "soft_fixed": [0, 1, 2],
            "soft_moved": [{"vertex": 3000, "to": [4.0, 3.0, 0.5]}]}  # fmt: skip
    docs = {
        "v2": {"edgedeform_session": 2, **base},
        "v2-named": {"edgedeform_session": 2, **base, "solver": {"w_rot": 5.0}},
        "v3": {"edgedeform_session": 3, **base},
    }
    sessions = {key: session_from_json(doc, tmp_path) for key, doc in docs.items()}
    assert [sessions[k].solver.w_rot for k in docs] == [5.0, 5.0, 1.0]
    points = {k: build_deformer(s).deform().points for k, s in sessions.items()}
    assert np.array_equal(points["v2"], points["v2-named"])
    assert np.abs(points["v2"] - points["v3"]).max() > 1e-4 * pv.read(bar).length
    old = tmp_path / "v2.json"
    old.write_text(json.dumps(docs["v2"]))
    new = tmp_path / "v3.json"
    done = edgedeform("session", "upgrade", old, "-o", new)
    assert done.returncode == 0, done.stderr
    document = json.loads(new.read_text())
    assert document["edgedeform_session"] == 3 and document["solver"]["w_rot"] == 5.0
    assert np.array_equal(build_deformer(load_session(new)).deform().points, points["v2"])


def test_every_era_pins_every_setting():
    for era in (*versions.V1_ERAS, versions.V2, versions.V3):
        graph, solver = versions.pinned_options(era, {}, {})
        table = {**era.settings, **era.later}
        assert graph.to_dict() == {f.name: table[f.name] for f in fields(GraphOptions)}
        assert solver.to_dict() == {f.name: table[f.name] for f in fields(SolverOptions)}
    # Version 1 was solved with E_con a mean over all handles; a later setting for it is
    # pinned once, here (issue 17's "econ").
    assert versions.V1_LATER_SETTINGS["econ"] == "mean"
    # Every graph of versions 1 and 2 was built in the exact greedy order (issue 20's rounds
    # are version 3's rule).
    assert versions.V1_LATER_SETTINGS["collapse_order"] == "exact"
    assert (versions.V2.settings["collapse_order"], versions.V3.settings["collapse_order"]) == (
        "exact", "rounds")
    incomplete = versions.Era("x", "by a test", {"nodes": 5})
    with pytest.raises(RuntimeError, match="pins no value"):
        versions.pinned_options(incomplete, {}, {})


def test_old_defaults_never_leak_from_today():
    """A version 1 session that leaves settings out gets its era's values, not today's."""
    document = {"edgedeform_session": 1, "mesh": "m.ply", "moved": []}
    before = session_from_json(document, Path("."), v1_energy="sums")
    assert (before.graph.k, before.graph.sampling, before.solver.w_rot, before.solver.w_con,
            before.solver.energy) == (4, "collapse", 1.0, 1000.0, "sums")  # fmt: skip
    since = session_from_json(document, Path("."), v1_energy="scale-free")
    assert (since.graph.k, since.graph.sampling, since.solver.w_rot, since.solver.energy) == (
        6, "farthest", 5.0, "scale-free")
    first = {"edgedeform_session": 1, "mesh": "m.ply", "nodes": 50, "k": 5, "weights": "uniform",
             "fixed": [], "moved": [], "solver": {"w_reg": 2.0, "w_rot": 3.0, "epsilon": 1e-5,
                                                  "max_iterations": 9}}  # fmt: skip
    session = session_from_json(first, Path("."))
    assert (session.graph.sampling, session.graph.blending, session.graph.length_weight,
            session.solver.energy) == ("collapse", "euclidean", 0.0, "sums")  # fmt: skip


def test_ambiguous_version_1_is_one_line_naming_the_conversion(tmp_path):
    source = FIXTURES / "v1-2026-12-15-before-scale-free" / "bar_demo.json"
    with pytest.raises(SessionError) as info:
        load_session(source)
    message = str(info.value)
    assert "\n" not in message and "version 1" in message and "session upgrade" in message
    assert "--energy sums" in message and "138e363" in message
    assert 'say "edgedeform_session": 3' in message  # the hand-written case
    out = tmp_path / "out.ply"
    done = edgedeform("deform", source, "-o", out)
    assert done.returncode == 2 and not out.exists()
    assert done.stderr.count("\n") == 1 and "edgedeform session upgrade" in done.stderr


def test_a_hand_written_version_1_session_is_read_with_the_last_version_1_rules(tmp_path):
    """A version 1 session in a form no writer made (here: no mesh_sha256, graph options of a
    key-point list from `edgedeform graph`) was written by hand after that release's README: it
    is read with the last version 1 era's rules (the scale-free energy and its defaults), the
    same mesh as its upgrade with --energy scale-free; the writers' own form stays refused."""
    bar = REPO / "sample_meshes" / "bar.ply"
    writer = json.loads((FIXTURES / "v1-2026-12-15-scale-free" / "bar_demo.json").read_text())
    assert versions.v1_of_both_eras(writer)
    by_hand = {k: v for k, v in writer.items() if k != "mesh_sha256"}
    by_hand["mesh"] = str(bar)
    by_hand["solver"] = {"w_reg": 10.0}
    assert not versions.v1_of_both_eras(by_hand)
    assert session_era(by_hand) is versions.HAND_WRITTEN_V1 is versions.SCALE_FREE
    session = session_from_json(by_hand, tmp_path)
    assert session.solver.energy == "scale-free" and session.solver.w_rot == 5.0
    assert session.graph.sampling == "farthest"  # that era's default, not today's
    old = tmp_path / "by_hand.json"
    old.write_text(json.dumps(by_hand))
    new = tmp_path / "v3.json"
    done = edgedeform("session", "upgrade", old, "-o", new, "--energy", "scale-free")
    assert done.returncode == 0, done.stderr
    assert np.array_equal(build_deformer(load_session(old)).deform().points,
                          build_deformer(load_session(new)).deform().points)  # fmt: skip
    with pytest.raises(SessionError, match="138e363"):
        session_era(dict(writer, mesh=str(bar)))
    # Key points of today's `edgedeform graph` are not that era's: the refusal names the flags
    # that list its own.
    bare = dict(by_hand, graph={}, fixed=[], moved=[])
    key_points = {version: set(build_deformer(session_from_json(
        dict(bare, edgedeform_session=version), tmp_path)).node_vertex_ids.tolist())
        for version in (1, 3)}  # fmt: skip
    others = sorted(key_points[3] - key_points[1])
    with pytest.raises(SessionError) as info:
        build_deformer(session_from_json(dict(bare, fixed=others[:1]), tmp_path))
    assert str(info.value).endswith("edgedeform graph --sampling farthest --length-weight 0.001.")
    assert "not today's defaults" in str(info.value) and '"edgedeform_session"' in str(info.value)
    assert f"today's key points says {versions.SESSION_VERSION})" in str(info.value)
    assert str(info.value).index("says") < 300  # the reason first, where a cut line keeps it
    # The command line's one-line error keeps it whole, flags and all.
    refused = tmp_path / "refused.json"
    refused.write_text(json.dumps(dict(bare, fixed=others[:1])))
    done = edgedeform("deform", refused, "-o", tmp_path / "refused.ply")
    assert done.returncode == 2
    flags = "edgedeform graph --sampling farthest --length-weight 0.001."
    assert done.stderr.strip().endswith(flags)


def test_upgrade_writes_a_version_2_session_with_the_same_mesh(tmp_path):
    old = FIXTURES / "v1-2026-12-15-before-scale-free" / "creature_soft.json"
    before = old.read_bytes()
    new = tmp_path / "elsewhere" / "creature_v2.json"
    new.parent.mkdir()
    done = edgedeform("session", "upgrade", old, "-o", new, "--energy", "sums")
    assert done.returncode == 0, done.stderr
    assert old.read_bytes() == before  # the input is never changed
    document = json.loads(new.read_text())
    assert document["edgedeform_session"] == versions.SESSION_VERSION
    assert set(document["graph"]) == {f.name for f in fields(GraphOptions)}
    assert set(document["solver"]) == {f.name for f in fields(SolverOptions)}
    assert document["solver"]["energy"] == "sums"
    upgraded = load_session(new)  # no --energy needed any more
    assert upgraded.mesh.resolve() == load_session(old, v1_energy="sums").mesh.resolve()
    deviation, _ = _deviation(upgraded, FIXTURES / "v1-2026-12-15-before-scale-free"
                              / "creature_soft.ply")  # fmt: skip
    assert deviation < TOLERANCE
    # The same mesh as reading the old one with --energy, bit for bit.
    a = build_deformer(load_session(old, v1_energy="sums")).deform().points
    b = build_deformer(upgraded).deform().points
    assert np.array_equal(a, b)
    # Never onto its input.
    copy = tmp_path / "copy.json"
    copy.write_text(new.read_text())
    again = edgedeform("session", "upgrade", copy, "-o", copy)
    assert again.returncode == 2 and copy.read_text() == new.read_text()


def test_upgrade_finds_the_energy_from_the_mesh_the_session_gave(tmp_path):
    for folder, energy in (("v1-2026-12-15-before-scale-free", "sums"),
                           ("v1-2026-12-15-main", "scale-free")):  # fmt: skip
        old = FIXTURES / folder / "creature_soft.json"
        new = tmp_path / f"{folder}.json"
        done = edgedeform("session", "upgrade", old, "-o", new, "--reference-mesh",
                          old.with_suffix(".ply"))  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert json.loads(new.read_text())["solver"]["energy"] == energy
    # A mesh neither energy gives: refused, nothing written.
    old = FIXTURES / "v1-2026-12-15-before-scale-free" / "bar_demo.json"
    done = edgedeform("session", "upgrade", old, "-o", tmp_path / "x.json", "--reference-mesh",
                      FIXTURES / "v1-2026-12-15-main" / "bar_demo.ply")  # fmt: skip
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "not the mesh of one energy" in done.stderr and not (tmp_path / "x.json").exists()


def test_upgrade_refusals_are_one_line(tmp_path):
    first = FIXTURES / "v1-2026-12-12-first-release" / "bar_demo.json"
    wrong = edgedeform("session", "upgrade", first, "-o", tmp_path / "n.json", "--energy",
                       "scale-free")  # fmt: skip
    assert wrong.returncode == 2 and wrong.stderr.count("\n") == 1
    assert "first release" in wrong.stderr and not (tmp_path / "n.json").exists()
    missing = edgedeform("session", "upgrade", FIXTURES / "v1-2026-12-15-main" / "bar_demo.json",
                         "-o", tmp_path / "n.json")  # fmt: skip
    assert missing.returncode == 2 and "--energy" in missing.stderr
    assert not (tmp_path / "n.json").exists()


def test_newer_and_bad_versions_are_refused():
    for version, words in ((4, "version 4 session, from a newer edgedeform"),
                           (True, "not an edgedeform session"), (0, "not an edgedeform session"),
                           (1.5, "not an edgedeform session")):  # fmt: skip
        with pytest.raises(SessionError, match=words):
            session_era({"edgedeform_session": version, "mesh": "m.ply"})


def test_farthest_graph_of_the_plain_sums_is_refused_with_the_reason():
    document = {"edgedeform_session": 1, "mesh": "m.ply",
                "graph": {"sampling": "farthest", "blending": "graph"}}  # fmt: skip
    with pytest.raises(SessionError, match="cannot be reproduced"):
        session_from_json(document, Path("."), v1_energy="sums")
    # Euclidean blending with farthest nodes was built then as now.
    document["graph"]["blending"] = "euclidean"
    assert session_from_json(document, Path("."), v1_energy="sums").graph.sampling == "farthest"


def test_an_old_recovery_file_is_kept_not_discarded(tmp_path):
    """The GUI discards a broken recovery file; unsaved work of version 1 is moved aside."""
    from edgedeform.app.gui.state import read_recovery

    source = FIXTURES / "v1-2026-12-15-main" / "creature_soft.json"
    recovery = tmp_path / "recovery.json"
    recovery.write_bytes(source.read_bytes())
    with pytest.raises(SessionError, match="kept as") as info:
        read_recovery(recovery)
    assert "\n" not in str(info.value) and not recovery.exists()
    kept = list(tmp_path.glob("recovery-v1-*.json"))
    assert len(kept) == 1 and kept[0].read_bytes() == source.read_bytes()


# -- the collapse order of a big mesh (issue 20): versions 1-2 keep the exact greedy order ------

BIG_NODES = 40


@pytest.fixture(scope="module")
def big_grid(tmp_path_factory):
    """A mesh just over the rounds' 50,000 vertices (a noisy 226 × 226 grid, 51,076 vertices),
    with the key points of the exact greedy order (``simplify`` told the mesh is small: the
    path every version 1-2 graph took, not the ``collapse_order`` setting) and of the rounds,
    in the mesh file's ids. The exact build takes about 1.5 s."""
    from conftest import bumpy_grid
    from edgedeform.core.collapse import simplify
    from edgedeform.core.collapse.greedy import EXACT_VERTICES
    from edgedeform.core.intake import prepare_mesh, read_mesh
    from edgedeform.core.output import write_mesh

    folder = tmp_path_factory.mktemp("big")
    path = write_mesh(bumpy_grid(226), folder / "grid.ply")
    tri = prepare_mesh(read_mesh(path))
    assert len(tri.vertices) > EXACT_VERTICES
    alpha = versions.V2.settings["length_weight"]

    def ids(**kwargs):
        kp = simplify(tri.vertices, tri.faces, target=BIG_NODES, length_weight=alpha, **kwargs)
        return np.sort(tri.vertex_to_user[kp.node_vertices])

    exact, rounds = ids(exact_vertices=len(tri.vertices)), ids()
    # The test means something only if the two orders keep other key points.
    only_exact = np.setdiff1d(exact, rounds)
    assert len(only_exact) >= 4
    return folder, path, exact, rounds, only_exact


def test_version_2_session_on_a_big_mesh_keeps_the_exact_orders_key_points(big_grid, tmp_path):
    """A version 2 session holding handles on key points of the exact order (as version 2
    built them) loads with those key points and gives the bytes of a version 3 session that
    names the exact order and version 2's w_rot; as version 3 its handles are no key points
    (the rounds keep others). Its upgrade names the exact order."""
    folder, path, exact, rounds, only_exact = big_grid
    points = np.asarray(pv.read(path).points)
    moved = int(only_exact[-1])
    base = {"mesh": str(path), "graph": {"nodes": BIG_NODES},
            "fixed": [int(v) for v in only_exact[:3]],
            "moved": [{"vertex": moved, "to": (points[moved] + [0.0, 0.0, 0.2]).tolist()}]}
    v2 = session_from_json({"edgedeform_session": 2, **base}, folder)
    assert v2.graph.collapse_order == "exact"
    deformer = build_deformer(v2)
    assert np.array_equal(np.sort(deformer.node_vertex_ids), exact)
    result = np.asarray(deformer.deform().points)
    assert result[moved, 2] - points[moved, 2] > 0.1  # the handle moved the mesh

    named = {"edgedeform_session": 3, **base, "graph": {"nodes": BIG_NODES,
             "collapse_order": "exact"}, "solver": {"w_rot": versions.V2.settings["w_rot"]}}
    v3_named = build_deformer(session_from_json(named, folder))
    assert np.asarray(v3_named.deform().points).tobytes() == result.tobytes()

    v3 = session_from_json({"edgedeform_session": 3, **base}, folder)
    assert v3.graph.collapse_order == "rounds"
    with pytest.raises(SessionError, match="is not a key point"):
        build_deformer(v3)

    old = tmp_path / "v2.json"
    old.write_text(json.dumps({"edgedeform_session": 2, **base}))
    done = edgedeform("session", "upgrade", old, "-o", tmp_path / "v3.json")
    assert done.returncode == 0, done.stderr
    document = json.loads((tmp_path / "v3.json").read_text())
    assert document["edgedeform_session"] == 3
    assert document["graph"]["collapse_order"] == "exact"


def test_version_3_session_on_a_big_mesh_uses_the_rounds(big_grid):
    folder, path, exact, rounds, _ = big_grid
    session = session_from_json({"edgedeform_session": 3, "mesh": str(path),
                                 "graph": {"nodes": BIG_NODES}, "fixed": [int(rounds[0])],
                                 "moved": []}, folder)  # fmt: skip
    assert np.array_equal(np.sort(build_deformer(session).node_vertex_ids), rounds)


def test_graph_command_lists_either_orders_key_points(big_grid, tmp_path, monkeypatch, capsys):
    from edgedeform.app.cli import main

    _, path, exact, rounds, _ = big_grid
    monkeypatch.chdir(tmp_path)
    for order, expected in (("exact", exact), ("rounds", rounds)):
        listing = tmp_path / f"{order}.vtp"
        assert main(["graph", str(path), "--nodes", str(BIG_NODES), "--collapse-order", order,
                     "-o", str(listing)]) == 0  # fmt: skip
        ids = np.asarray(pv.read(listing).point_data["vertex_id"])
        assert np.array_equal(np.sort(ids), expected), order
    capsys.readouterr()
