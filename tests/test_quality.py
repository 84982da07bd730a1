"""Quality measures (app.studies.quality), scenarios and ``edgedeform compare``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, edgedeform, shared_mesh
from edgedeform.app.paths import REPO
from edgedeform.app.studies import quality
from edgedeform.app.studies.scenarios import (
    SCENARIOS,
    Regions,
    affine,
    apply_to_deformer,
    apply_transform,
    box_mask,
    read_def,
    regions_from_session,
    regions_from_spec,
    rotation_matrix,
    write_scenario_session,
)
from edgedeform.core import Deformer
from edgedeform.core.errors import ConstraintError
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import write_mesh
from edgedeform.core.selection import read_sel
from edgedeform.core.session import save_session, session_from_deformer
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def sphere():
    mesh = bumpy_sphere(2)
    return np.asarray(mesh.points, dtype=np.float64), np.asarray(mesh.regular_faces)


ROTATION = Rotation.from_euler("zyx", [40, -25, 10], degrees=True).as_matrix()
SHIFT = np.array([0.3, -1.2, 0.7])


# -- distortion -------------------------------------------------------------------------------


def test_rigid_motion_has_no_distortion(sphere):
    rest, faces = sphere
    summary, per_vertex = quality.distortion(rest, rest @ ROTATION.T + SHIFT, faces)
    assert set(summary) == set(quality.DISTORTION_KEYS)
    for key, value in summary.items():
        assert abs(value) < 1e-9, key
    assert per_vertex.shape == (len(rest),) and per_vertex.max() < 1e-9


@pytest.mark.parametrize("s", [0.5, 1.3, 2.0])
def test_uniform_scale(sphere, s):
    rest, faces = sphere
    summary, per_vertex = quality.distortion(rest, s * (rest @ ROTATION.T) + SHIFT, faces)
    assert summary["edge_mean"] == pytest.approx(abs(s - 1), abs=1e-12)
    assert summary["edge_p95"] == pytest.approx(abs(s - 1), abs=1e-12)
    assert summary["arap_mean"] == pytest.approx(abs(s - 1), abs=1e-9)
    np.testing.assert_allclose(per_vertex, abs(s - 1), atol=1e-9)
    assert summary["normal_mean_deg"] < 1e-6 and summary["normal_p95_deg"] < 1e-6
    assert summary["area_change"] == pytest.approx(s * s - 1, abs=1e-12)
    assert summary["face_area_change"] == pytest.approx(abs(s * s - 1), abs=1e-12)


def test_local_dent_shows_in_normals_and_energy(sphere):
    rest, faces = sphere
    bent = rest.copy()
    bent[0] *= 0.8  # push one vertex in: its faces turn against their neighbourhood
    summary, per_vertex = quality.distortion(rest, bent, faces)
    assert per_vertex[0] == per_vertex.max() > 0.05
    assert summary["normal_p95_deg"] > 1.0
    ring = np.unique(faces[(faces == 0).any(axis=1)])
    assert np.all(per_vertex[np.setdiff1d(np.arange(len(rest)), ring)] < 1e-12)


def test_edge_length_change_and_edges():
    faces = np.array([[0, 1, 2], [2, 1, 3]])
    edges = quality.unique_edges(faces)
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])
    rest = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    stretched = rest * [2.0, 1.0, 1.0]
    eps = quality.edge_length_change(rest, stretched, edges)
    np.testing.assert_allclose(eps, [1.0, 0.0, np.sqrt(5 / 2) - 1, 0.0, 1.0])


def test_kabsch_gives_proper_rotations():
    rng = np.random.default_rng(0)
    e = rng.standard_normal((10, 3))
    covariance = e.T @ (e @ ROTATION.T)
    mirrored = e.T @ (e * [1, 1, -1])  # the best orthogonal map is a reflection
    rotations = quality.kabsch_rotations(np.stack([covariance, mirrored]))
    np.testing.assert_allclose(rotations[0], ROTATION, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0)


def test_reference_distance():
    a = np.zeros((4, 3))
    b = np.array([[0, 0, 0], [3, 4, 0], [0, 0, 1], [0, 0, 0]], dtype=float)
    assert quality.reference_distance(a, b, 10.0) == {"mean": 0.15, "max": 0.5}


# -- the Open3D reference ---------------------------------------------------------------------


def test_arap_reference_all_constrained_is_the_constraints(sphere):
    rest, faces = sphere
    target = rest @ ROTATION.T + SHIFT
    result = quality.arap_reference(rest, faces, np.arange(len(rest)), target, iterations=3)
    np.testing.assert_allclose(result, target, atol=1e-9)


def test_arap_reference_reproduces_a_rigid_motion(sphere):
    rest, faces = sphere
    target = rest @ ROTATION.T + SHIFT
    held = np.arange(0, len(rest), 3)  # a third of the vertices constrained
    result = quality.arap_reference(rest, faces, held, target[held], iterations=100)
    diagonal = float(np.linalg.norm(np.ptp(rest, axis=0)))
    assert quality.reference_distance(result, target, diagonal)["max"] < 1e-3
    np.testing.assert_allclose(result[held], target[held], atol=1e-9)


def test_keypoint_constraints_name_the_deformers_constraints():
    d = Deformer(bumpy_sphere(3), nodes=30)
    d.fix(d.node_vertex_ids[:3])
    d.move({int(d.node_vertex_ids[10]): d.rest_positions[10] + 0.2})
    ids, positions = quality.keypoint_constraints(d)
    np.testing.assert_array_equal(ids, d.node_vertices[[0, 1, 2, 10]])
    np.testing.assert_allclose(positions[:3], d.rest_positions[:3])
    np.testing.assert_allclose(positions[3], d.rest_positions[10] + 0.2)


# -- scenarios --------------------------------------------------------------------------------


def test_transforms():
    np.testing.assert_allclose(rotation_matrix("z", 90) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation_matrix("x", 90) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    m = affine(rotation_matrix("y", 30), pivot=[1, 2, 3], translation=[0, 0, 1])
    np.testing.assert_allclose(apply_transform(m, [[1, 2, 3]]), [[1, 2, 4]])


def test_box_mask_uses_normalised_coordinates():
    points = np.array([[0, 0, 0], [10, 1, 5], [5, 0.5, 2.5], [9.5, 0.9, 0]])
    np.testing.assert_array_equal(box_mask(points, [{"x": [0.9, 1]}]), [0, 1, 0, 1])
    np.testing.assert_array_equal(box_mask(points, [{"x": [0.9, 1], "z": [0.5, 1]},
                                                    {"x": [0, 0.1]}]), [1, 1, 0, 0])  # fmt: skip


def test_survey_files(tmp_path):
    sel = tmp_path / "a.sel"
    sel.write_text("# per vertex status\n# 4 vertices\n0\n1\n2\n2\n")
    np.testing.assert_array_equal(read_sel(sel, 4), [0, 1, 2, 2])
    with pytest.raises(ConstraintError):
        read_sel(sel, 5)
    matrix = tmp_path / "a.def"
    matrix.write_text(
        "# 4x4 handle transformation matrix\n" + "1 0 0 2\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"
    )
    assert read_def(matrix)[0, 3] == 2.0
    spec = {"sel": "a.sel", "def": "a.def", "fixed": "sel", "handle": "sel"}
    points = np.arange(12, dtype=float).reshape(4, 3)
    regions = regions_from_spec(spec, points, tmp_path)
    np.testing.assert_array_equal(regions.fixed, [1, 0, 0, 0])
    np.testing.assert_array_equal(regions.handle, [0, 0, 1, 1])
    np.testing.assert_allclose(regions.targets, points + np.outer([0, 0, 1, 1], [2, 0, 0]))


def test_key_points_take_the_constraint_of_their_region():
    mesh = bumpy_sphere(3)
    points = np.asarray(mesh.points, dtype=np.float64)
    move = affine(translation=[0, 0, 0.5])
    spec = {"fixed": [{"z": [0, 0.3]}], "handle": [{"z": [0.7, 1]}], "transform": move.tolist()}
    regions = regions_from_spec(spec, points, REPO)
    for sampling in ("collapse", "farthest"):
        d = Deformer(mesh, nodes=40, sampling=sampling)
        n_fixed, n_moved = apply_to_deformer(d, regions)
        state = d.node_state()
        u = (d.rest_positions[:, 2] - points[:, 2].min()) / np.ptp(points[:, 2])
        np.testing.assert_array_equal(state == 1, u <= 0.3)
        np.testing.assert_array_equal(state == 2, u >= 0.7)
        assert n_fixed == (u <= 0.3).sum() > 0 and n_moved == (u >= 0.7).sum() > 0
        for vid, target in d.moved_targets.items():
            np.testing.assert_allclose(target, points[vid] + [0, 0, 0.5])


def test_regions_of_a_plain_session_give_back_its_constraints():
    d = Deformer(bumpy_sphere(3), nodes=40)
    d.fix(d.node_vertex_ids[:5])
    d.move({int(d.node_vertex_ids[20]): d.rest_positions[20] + [0.1, 0.2, 0.3]})
    fixed, moved = d.fixed_vertex_ids, d.moved_targets
    regions = regions_from_session(d)
    assert isinstance(regions, Regions) and regions.fixed.sum() > 5
    apply_to_deformer(d, regions)
    assert d.fixed_vertex_ids == fixed
    assert list(d.moved_targets) == list(moved)
    np.testing.assert_allclose(d.moved_targets[int(d.node_vertex_ids[20])],
                               moved[int(d.node_vertex_ids[20])])  # fmt: skip


def test_scenario_definitions_are_well_formed():
    names = [s.name for s in SCENARIOS]
    assert len(set(names)) == len(names) == 8
    for s in SCENARIOS:
        assert s.view in ("iso", "front", "side", "top") and s.up in "xyz"
        assert (s.survey is None) == (s.motion != "def")


# -- edgedeform compare -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    mesh_path = write_mesh(bumpy_sphere(3), folder / "sphere.ply")
    # the paper's key points (α = 0: the default α = 100 orders the collapses differently)
    d = Deformer(read_mesh(mesh_path), nodes=40, sampling="collapse", length_weight=0.0)
    z = d.rest_positions[:, 2]
    d.fix(d.node_vertex_ids[z < -0.6])
    d.move(
        {
            int(v): p + [0.3, 0, 0.2]
            for v, p in zip(d.node_vertex_ids[z > 0.6], d.rest_positions[z > 0.6], strict=True)
        }
    )
    return save_session(session_from_deformer(d, mesh_path), folder / "edit.json")


def test_compare_session_runs_every_variant(small_session, tmp_path):
    from edgedeform.app.studies.comparison import (
        compare_session,
        make_variants,
        markdown_table,
        variant_name,
        write_figure,
    )
    from edgedeform.core.session import load_session

    case = compare_session(small_session, arap_iterations=10, log=lambda _: None)
    rows = case.summary["variants"]
    variants = make_variants(load_session(small_session).graph)
    assert [r["variant"] for r in rows] == [variant_name(v) for v in variants]
    assert rows[0]["paper"] and sum(r["paper"] for r in rows) == 1
    assert all("error" not in r and r["moved_nodes"] > 0 for r in rows)
    # The paper's variant gets exactly the session's constraints.
    assert rows[0]["fixed_nodes"] == len(json.loads(small_session.read_text())["fixed"])
    assert set(case.summary["references"]) == {"collapse(α=0)", "collapse", "farthest", "regions"}
    assert case.summary["best"] in {r["variant"] for r in rows}
    references = len(case.summary["references"])
    assert markdown_table(case.summary).count("\n") == 2 + len(rows) + references - 1
    png = write_figure(case, tmp_path / "fig.png", size=(450, 150))
    assert pv.read(png).dimensions[:2] == (450, 150)


def test_compare_command(small_session, tmp_path):
    out_json, out_png = tmp_path / "q.json", tmp_path / "q.png"
    result = edgedeform("compare", small_session, "--quick", "--arap-iterations", "5",
                        "--json", out_json, "--figure", out_png)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "collapse(α=0)/uniform/euclidean" in result.stdout
    summary = json.loads(out_json.read_text())
    assert len(summary["variants"]) == 9 and out_png.stat().st_size > 0
    bad = edgedeform("compare")
    assert bad.returncode == 2 and "either SESSION.json or --scenarios" in bad.stderr


def test_compare_scenarios_skip_without_the_meshes(tmp_path):
    result = edgedeform("compare", "--scenarios", "--out-dir", tmp_path / "q",
                        env={"EDGEDEFORM_SHARED_MESHES": str(tmp_path / "none")})  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "skipped lion-head" in result.stdout and not (tmp_path / "q").exists()


@pytest.mark.realmesh
def test_scenario_sessions_on_the_real_meshes(tmp_path):
    shared_mesh("lion_deftransfer_reference_5000v.obj")
    from dataclasses import replace

    from edgedeform.app.studies.comparison import compare_session
    from edgedeform.app.studies.scenarios import scenario_by_name
    from edgedeform.core.options import DEFAULT, PAPER
    from edgedeform.core.session import load_session

    session = write_scenario_session(scenario_by_name("lion-head"), tmp_path, nodes=100)
    document = json.loads(session.read_text())
    assert document["scenario"]["name"] == "lion-head" and document["fixed"] and document["moved"]
    # The scenario's session is the paper's method (so ``edgedeform deform`` on it gives the
    # paper variant's result), at the asked node count.
    assert load_session(session).graph == replace(PAPER, nodes=100)
    variants = [replace(PAPER, nodes=100), replace(DEFAULT, nodes=100)]
    case = compare_session(session, arap_iterations=5, drift=False, region_reference=False,
                           variants=variants, log=lambda _: None)  # fmt: skip
    rows = case.summary["variants"]
    assert [r["variant"] for r in rows] == ["collapse(α=0)/uniform/euclidean",
                                            "collapse/sumner/graph"]  # fmt: skip
    assert [r["paper"] for r in rows] == [True, False]
    assert all(r["moved_nodes"] > 0 for r in rows)
    # The paper's variant is the session's own deformer: its constraints are the session's.
    assert case.runs[0].deformer.graph_options == load_session(session).graph


def test_default_arap_iterations_follow_the_mesh_size():
    from edgedeform.app.studies.comparison import default_arap_iterations

    assert default_arap_iterations(48485) == default_arap_iterations(21887) == 400
    assert default_arap_iterations(10156) == 800
    assert default_arap_iterations(5261) == default_arap_iterations(100) == 1600


def test_best_weighs_distance_and_distortion_equally():
    from edgedeform.app.studies.comparison import VariantRun, pick_best
    from edgedeform.core.options import GraphOptions

    def run(nodes, distance, energy):
        row = {"regions": {"mean": distance}, "distortion": {"arap_mean": energy}}
        return VariantRun(GraphOptions(nodes=nodes), None, np.zeros(1), None, row)

    closest_but_kinked = run(10, 0.0277, 0.297)
    smooth = run(11, 0.0363, 0.0972)
    failed = VariantRun(GraphOptions(nodes=12), None, None, None, {})
    assert pick_best([closest_but_kinked, smooth, failed]) is smooth
    assert pick_best([run(10, 0.01, 0.02), run(11, 0.011, 0.02)]).variant.nodes == 10
    assert pick_best([failed]) is None
