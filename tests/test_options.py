"""One source of truth: every setting checked once, every workflow built from the same options.

- ``core.options``: types and ranges, refused with the setting's name;
- ``edgedeform graph`` with any combination of graph options lists exactly the key points of
  ``Deformer`` with the same options, and a session naming them deforms (four meshes, two of them
  with exact collapse-cost ties);
- the GUI's edit model with a non-default value for every option and hard and soft constraints:
  build → save session → recovery file → ``edgedeform deform`` give byte-identical meshes;
- no subcommand ends in a traceback on an out-of-range number.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import fields

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, edgedeform, icosphere
from edgedeform.app.cli import main
from edgedeform.app.paths import SAMPLES
from edgedeform.core import Deformer, GraphOptions, SettingError, SolverOptions
from edgedeform.core.intake import read_mesh
from edgedeform.core.options import SETTINGS, resolve_options
from edgedeform.core.output import write_mesh
from edgedeform.core.session import Session, build_deformer, load_session, save_session

NODES = 40


# -- the options themselves ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, value",
    [
        ("nodes", 3), ("nodes", True), ("nodes", 3.5), ("nodes", "200"), ("nodes", float("inf")),
        ("k", 0), ("k", 33), ("weights", "cubic"), ("sampling", None), ("blending", 1),
        ("length_weight", -1e-9), ("length_weight", float("nan")), ("w_reg", 0.0),
        ("w_rot", -1.0), ("w_con", float("inf")), ("epsilon", 0.0), ("epsilon", 1.0),
        ("max_iterations", 0), ("max_iterations", 10_001), ("max_iterations", False),
        ("collapse_order", "greedy"), ("collapse_order", None),
    ],
)  # fmt: skip
def test_a_bad_value_is_refused_with_its_name(name, value):
    with pytest.raises(SettingError, match=f'"{name}"'):
        resolve_options(**{name: value})


def test_integral_floats_are_integers_and_ints_are_floats():
    graph, solver = resolve_options(nodes=100.0, w_reg=3)
    assert graph.nodes == 100 and type(graph.nodes) is int
    assert solver.w_reg == 3.0 and type(solver.w_reg) is float


def test_every_field_has_one_setting_and_its_default():
    names = [f.name for f in fields(GraphOptions)] + [f.name for f in fields(SolverOptions)]
    assert sorted(names) == sorted(SETTINGS)
    for options in (GraphOptions(), SolverOptions()):
        for f in fields(options):
            assert getattr(options, f.name) == SETTINGS[f.name].default


def test_unknown_settings_are_refused():
    with pytest.raises(SettingError, match='"fixd"'):
        resolve_options(fixd=1)
    with pytest.raises(SettingError, match='"speed"'):
        SolverOptions.from_dict({"speed": 1})


# -- graph listing == Deformer, for every combination ----------------------------------------------


def _meshes(folder):
    meshes = {
        "bar": SAMPLES / "bar.ply",  # flat: λ_u = 0 almost everywhere, every cost ties
        "icosphere": write_mesh(icosphere(3), folder / "icosphere.ply"),  # symmetric ties
        "bumpy": write_mesh(bumpy_sphere(3), folder / "bumpy.ply"),
        "creature": SAMPLES / "creature.ply",
    }
    return meshes


GRAPH_COMBINATIONS = [
    dict(zip(("sampling", "blending", "weights", "length_weight", "k"), values, strict=True))
    for values in itertools.product(
        SETTINGS["sampling"].choices, SETTINGS["blending"].choices, SETTINGS["weights"].choices,
        (0.0, SETTINGS["length_weight"].default), (1, SETTINGS["k"].default),
    )
]  # fmt: skip


def _flags(options: dict) -> list[str]:
    return [x for name, value in options.items() for x in (f"--{name.replace('_', '-')}",
                                                          str(value))]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("mesh_name", ["bar", "icosphere", "bumpy", "creature"])
def test_graph_lists_the_key_points_of_the_deformer(tmp_path, monkeypatch, capsys, mesh_name):
    mesh_path = _meshes(tmp_path)[mesh_name]
    mesh = read_mesh(mesh_path)
    monkeypatch.chdir(tmp_path)
    for i, options in enumerate(GRAPH_COMBINATIONS):
        listing = tmp_path / f"graph_{i}.vtp"
        # The CLI exactly as a user runs it (in this process, so a traceback fails the test).
        assert main(["graph", str(mesh_path), "--nodes", str(NODES), *_flags(options),
                     "-o", str(listing)]) == 0  # fmt: skip
        ids = np.asarray(pv.read(listing).point_data["vertex_id"])
        deformer = Deformer(mesh, nodes=NODES, **options)
        np.testing.assert_array_equal(ids, deformer.node_vertex_ids, err_msg=str(options))
        # A session naming the listed key points (the README's workflow) deforms.
        low, high = ids[:3], ids[-1]
        target = (np.asarray(mesh.points)[high] + [0.0, 0.0, 0.05]).tolist()
        session = Session(
            mesh_path, GraphOptions(nodes=NODES, **options), SolverOptions(),
            fixed=[int(v) for v in low], moved={int(high): tuple(target)},
        )  # fmt: skip
        session_path = save_session(session, tmp_path / f"session_{i}.json")
        out = tmp_path / f"out_{i}.ply"
        assert main(["deform", str(session_path), "-o", str(out)]) == 0, options
        # The blended vertex of a moved key point follows its node (K nodes blend it, so it
        # need not land exactly): most of the 0.05 lift arrives.
        lift = np.asarray(read_mesh(out).points)[high, 2] - np.asarray(mesh.points)[high, 2]
        assert 0.025 < lift < 0.075, (options, lift)
    capsys.readouterr()


# -- the GUI's options through every file they pass ------------------------------------------------

def _changed(name: str, factor: float):
    """A value of the setting other than its default (within its range)."""
    setting = SETTINGS[name]
    if setting.choices:
        return next(c for c in setting.choices if c != setting.default)
    if name == "nodes":
        return 50
    value = setting.default * factor if setting.default else 0.002
    return int(round(value)) if setting.kind is int else value


def _every_option_changed(factor: float, **keep) -> tuple[GraphOptions, SolverOptions]:
    values = {name: keep.get(name, _changed(name, factor)) for name in SETTINGS}
    return resolve_options(**values)


# The first case changes every setting; the second keeps the default sampling, so both ways of
# placing nodes go through the files.
EVERY_OPTION_CHANGED = [
    _every_option_changed(0.75),
    _every_option_changed(1.5, sampling=SETTINGS["sampling"].default),
]


def _bytes(mesh: pv.PolyData, path) -> bytes:
    return write_mesh(mesh, path).read_bytes()


@pytest.mark.parametrize("graph, solver", EVERY_OPTION_CHANGED)
def test_gui_options_survive_save_recovery_and_the_cli(tmp_path, monkeypatch, graph, solver):
    from edgedeform.app.gui.model import FIXED, EditModel
    from edgedeform.app.gui.state import read_recovery, write_recovery

    changed = {n for n in SETTINGS if getattr(graph, n, getattr(solver, n, None)) !=
               SETTINGS[n].default}  # fmt: skip
    assert changed >= set(SETTINGS) - {"sampling"}
    mesh_path = write_mesh(bumpy_sphere(3), tmp_path / "sphere.ply")
    model = EditModel()
    model.open_mesh(read_mesh(mesh_path), mesh_path)
    model.adopt_deformer(model.new_deformer(graph, solver))
    d = model.deformer
    assert (d.graph_options, d.solver_options) == (graph, solver)
    key = [int(v) for v in d.node_vertex_ids]
    soft = [v for v in range(0, 600, 37) if v not in key][:2]
    model.fix(key[0])
    model.fix(key[1])
    model.move(key[5], tuple(d.rest_positions[5] + [0.0, 0.1, 0.05]))
    model.fix(soft[0])
    model.move(soft[1], tuple(np.asarray(d.mesh.points)[soft[1]] + [0.05, 0.0, 0.0]))
    assert model.soft_count() == 2 and model.constraint_of(soft[0]) == FIXED

    built = _bytes(model.deformed_mesh(), tmp_path / "built.ply")
    session_path = model.save_session(tmp_path / "gui.json")
    on_disk = load_session(session_path)
    assert (on_disk.graph, on_disk.solver) == (graph, solver)
    assert _bytes(build_deformer(on_disk).deform(), tmp_path / "saved.ply") == built

    recovery = write_recovery(model.session(), tmp_path / "state" / "recovery.json")
    restored, _ = read_recovery(recovery)
    assert (restored.graph, restored.solver) == (graph, solver)
    assert _bytes(build_deformer(restored).deform(), tmp_path / "recovered.ply") == built

    result = edgedeform("deform", session_path, "-o", tmp_path / "cli.ply")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "cli.ply").read_bytes() == built

    # A session loaded from disk into a fresh model gives the same bytes again.
    again = EditModel()
    again.adopt_session(on_disk, build_deformer(on_disk), path=session_path)
    assert (again.graph_options, again.solver_options) == (graph, solver)
    assert _bytes(again.deformed_mesh(), tmp_path / "reloaded.ply") == built
    assert json.loads(session_path.read_text())["graph"] == graph.to_dict()


# -- no traceback from any subcommand on a bad number ----------------------------------------------

BAD_NUMBERS = [
    ["graph", "MESH", "-o", "g.vtp", "--nodes", "0"],
    ["graph", "MESH", "-o", "g.vtp", "--nodes", "-5"],
    ["graph", "MESH", "-o", "g.vtp", "--nodes", "3.5"],
    ["graph", "MESH", "-o", "g.vtp", "--nodes", "nan"],
    ["graph", "MESH", "-o", "g.vtp", "--nodes", "1e30"],
    ["graph", "MESH", "-o", "g.vtp", "--k", "0"],
    ["graph", "MESH", "-o", "g.vtp", "--length-weight", "-1"],
    ["graph", "MESH", "-o", "g.vtp", "--length-weight", "inf"],
    ["demo", "--mesh", "MESH", "--nodes", "3"],
    ["demo", "--mesh", "MESH", "--angle", "nan"],
    ["demo", "--mesh", "MESH", "--w-rot", "-1"],
    ["demo", "--mesh", "MESH", "--epsilon", "0"],
    ["demo", "--mesh", "MESH", "--max-iterations", "0"],
    ["demo", "--mesh", "MESH", "--max-iterations", "1e9"],
    ["render", "SESSION", "-o", "r.png", "--size", "0", "600"],
    ["render", "SESSION", "-o", "r.png", "--size", "-800", "600"],
    ["render", "SESSION", "-o", "r.png", "--size", "100000", "100000"],
    ["check", "SESSION", "--max-changed", "-1"],
    ["check", "SESSION", "--max-region", "nan"],
    ["check", "SESSION", "--colour-threshold", "300"],
    ["check", "SESSION", "--mesh-tolerance", "-1e-5"],
    ["check", "SESSION", "--size", "0", "0"],
    ["check", "--batch", ".", "--jobs", "0"],
    ["check", "--batch", ".", "--timeout", "-1"],
    ["check", "--batch", ".", "--timeout", "nan"],
    ["compare", "SESSION", "--arap-iterations", "0"],
    ["compare", "--scenarios", "--nodes", "0"],
    ["compare", "SESSION", "--size", "0x300"],
    ["compare", "SESSION", "--size", "axb"],
    ["deform", "SESSION", "-o", "x.ply", "--camera", "nowhere"],
]


@pytest.mark.parametrize("argv", BAD_NUMBERS, ids=[" ".join(a) for a in BAD_NUMBERS])
def test_bad_numbers_are_one_line_errors(tmp_path, monkeypatch, capsys, argv):
    mesh = write_mesh(bumpy_sphere(2), tmp_path / "m.ply")
    session = save_session(Session(mesh, GraphOptions(nodes=20)), tmp_path / "s.json")
    monkeypatch.chdir(tmp_path)
    argv = [str(mesh) if a == "MESH" else str(session) if a == "SESSION" else a for a in argv]
    assert main(argv) == 2  # an exception here (a traceback for a user) fails the test
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith(("edgedeform: error:", "usage:", "edgedeform ")), err
    assert "Traceback" not in "\n".join(err)
    assert not (tmp_path / "out").exists()  # nothing was started


@pytest.mark.parametrize("bad", [3.7, 3.0, True, "3", None])
def test_library_refuses_non_integer_vertex_ids(bad):
    from edgedeform.core import ConstraintError

    d = Deformer(bumpy_sphere(2), nodes=20)
    with pytest.raises(ConstraintError, match="not an integer"):
        d.fix(bad)
    with pytest.raises(ConstraintError, match="not an integer"):
        d.move({bad: (0.0, 0.0, 0.0)})
    d.fix(np.int64(d.node_vertex_ids[0]))  # numpy integers are ids
    assert d.fixed_vertex_ids == [int(d.node_vertex_ids[0])]


def test_the_presets_name_whole_methods():
    from dataclasses import replace

    from edgedeform.app.studies.comparison import make_variants, variant_name
    from edgedeform.core.options import DEFAULT, PAPER, PRESETS, GraphOptions, is_paper

    assert DEFAULT == GraphOptions() and PRESETS == {"default": DEFAULT, "paper": PAPER}
    assert (PAPER.sampling, PAPER.weights, PAPER.blending, PAPER.length_weight) == (
        "collapse", "uniform", "euclidean", 0.0)  # fmt: skip
    assert PAPER.nodes == 200  # the paper's examples
    assert PAPER.collapse_order == "exact"  # the paper's greedy order, not our rounds
    assert is_paper(replace(PAPER, nodes=50, k=4)) and not is_paper(DEFAULT)
    assert not is_paper(replace(PAPER, length_weight=1e-3))
    # The comparison's variants are option objects: the first is PAPER at the session's size.
    variants = make_variants(replace(DEFAULT, nodes=120))
    assert variants[0] == replace(PAPER, nodes=120)
    assert len(set(variants)) == 9 and all(v.nodes == 120 for v in variants)
    assert replace(DEFAULT, nodes=120) in variants  # the session's own graph is one of them
    assert [variant_name(v) for v in variants[:2]] == [
        "collapse(α=0)/uniform/euclidean", "collapse/uniform/euclidean"]  # fmt: skip
    # The pose study takes a preset by name.
    from edgedeform.app.studies.poses import parse_variant

    chosen = parse_variant("paper").options()
    assert GraphOptions.from_dict({k: chosen[k] for k in PAPER.to_dict()}) == PAPER
