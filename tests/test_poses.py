"""Pose reconstruction (``app.studies.poses``, ``edgedeform compare --poses``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import pyvista as pv
from conftest import edgedeform
from edgedeform.app.paths import shared_mesh


def bent(points: np.ndarray, radius: float) -> np.ndarray:
    """Bend a bar lying along +x about the z axis: the centre line y = 0 goes onto a circle of
    the given radius, isometrically (arc length = x), every cross-section stays rigid."""
    x, y, z = points.T
    angle = x / radius
    return np.column_stack(
        [(radius - y) * np.sin(angle), radius - (radius - y) * np.cos(angle), z]
    )


@pytest.fixture(scope="module")
def bar_poses(tmp_path_factory):
    """A 4 × 0.5 × 0.5 bar (rest), a rigid motion of it and the bar bent by 90°, as PLY files."""
    folder = tmp_path_factory.mktemp("poses")
    bar = pv.Box(bounds=(0, 4, -0.25, 0.25, -0.25, 0.25), level=(24, 3, 3), quads=False)
    bar = bar.clean().triangulate()
    points = np.asarray(bar.points, dtype=float)
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    paths = [folder / "rest.ply", folder / "rigid.ply", folder / "bent.ply"]
    for path, p in zip(paths, [points, points @ turn.T + [1.0, 2.0, 3.0],
                               bent(points, 4.0 / (np.pi / 2))], strict=True):  # fmt: skip
        pv.PolyData.from_regular_faces(p, bar.regular_faces).save(path)
    return paths


def test_pose_handles_are_a_farthest_point_sample():
    from edgedeform.app.studies.poses import pose_handles

    points = np.random.default_rng(3).random((300, 3))
    chosen = pose_handles(points, 12, seed=5)
    assert chosen[0] == np.random.default_rng(5).integers(300)
    assert len(set(chosen.tolist())) == 12
    for s in range(1, 12):  # brute force: each next one is farthest from those before
        distance = np.linalg.norm(points[:, None] - points[chosen[:s]][None], axis=2).min(axis=1)
        assert chosen[s] == int(np.argmax(distance))
    assert not np.array_equal(pose_handles(points, 12, seed=6), chosen)


def test_compare_poses_on_a_bent_bar(bar_poses):
    from edgedeform.app.studies.poses import (
        PoseVariant,
        anchor_verdict,
        compare_poses,
        markdown_table,
        text_table,
    )

    summary = compare_poses(
        bar_poses[0], bar_poses[1:], variants=[PoseVariant("defaults", {"nodes": 60})],
        handles=12, arap_iterations=(100,), open3d=False, log=lambda _: None,
    )  # fmt: skip
    # ours, the rest shape, libigl after 100 iterations, the thin-plate spline
    ours, rest, arap, tps = summary["methods"]
    assert tps["label"] == "thin-plate spline"
    rigid, bend = 0, 1
    # A rigid motion of the rest shape is reproduced exactly by every method.
    assert ours["poses"][rigid]["max"] < 1e-3
    assert arap["poses"][rigid]["max"] < 1e-3
    assert tps["poses"][rigid]["max"] < 1e-6  # the pose files hold float32
    # Far from the rest shape, each gets close to the analytic bend from 12 handles.
    assert rest["poses"][bend]["mean"] > 0.15
    assert ours["poses"][bend]["mean"] < 0.1 * rest["poses"][bend]["mean"]
    assert arap["poses"][bend]["mean"] < 0.1 * rest["poses"][bend]["mean"]
    assert tps["poses"][bend]["mean"] < 0.2 * rest["poses"][bend]["mean"]
    verdict = anchor_verdict(summary)
    best = min((arap, tps), key=lambda m: m["mean"])
    assert verdict["best_anchor"] == best["label"]
    assert verdict["mean_ratio"] == pytest.approx(ours["mean"] / best["mean"])
    assert verdict["speedup"] == pytest.approx(arap["solve_ms_mean"] / ours["solve_ms_mean"])
    assert "against the best anchor" in text_table(summary)
    for row in ours["poses"]:
        assert row["stop_reason"] != "max-iterations"
        assert row["p95"] <= row["max"]
    assert "libigl ARAP, 100 iterations" in markdown_table(summary)
    assert "ours: defaults" in text_table(summary)


def test_compare_poses_command(bar_poses, tmp_path):
    out = tmp_path / "poses.json"
    result = edgedeform(
        "compare", "--poses", *bar_poses[:2], "--handles", "6", "8", "--variant", "nodes=40",
        "--pose-arap-iterations", "10", "--no-open3d", "--json", out,
        "--figures-dir", tmp_path / "fig", "--markdown", tmp_path / "Q.md",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    runs = json.loads(out.read_text())["runs"]
    assert [r["handles"] for r in runs] == [6, 8]
    assert [len(r["handle_vertices"]) for r in runs] == [6, 8]
    assert [m["label"] for m in runs[1]["methods"]][-1] == "thin-plate spline"
    assert (tmp_path / "fig" / "pose-8h-01.png").stat().st_size > 1000
    text = (tmp_path / "Q.md").read_text()
    assert "poses:begin" in text and "**6 handles**" in text and "**8 handles**" in text
    assert text.count("against the best anchor") == 2
    # A markdown file without the block keeps its text; the block is added at its end.
    notes = tmp_path / "notes.md"
    notes.write_text("# my notes\n\nkeep me\n")
    again = edgedeform(
        "compare", "--poses", *bar_poses[:2], "--handles", "6", "--variant", "nodes=40",
        "--no-open3d", "--no-libigl", "--markdown", notes,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    kept = notes.read_text()
    assert kept.startswith("# my notes\n\nkeep me\n") and "poses:begin" in kept
    unknown = edgedeform("compare", "--poses", "--pose-set", "nope")
    assert unknown.returncode == 2 and "unknown pose set" in unknown.stderr
    other = tmp_path / "other.ply"
    pv.Sphere().save(other)
    refused = edgedeform("compare", "--poses", bar_poses[0], other)
    assert refused.returncode == 2 and "does not have the rest mesh's points" in refused.stderr
    bad = edgedeform("compare", "--poses", bar_poses[0], bar_poses[1], "--variant", "nodes=x")
    assert bad.returncode == 2 and "edgedeform: error:" in bad.stderr


@pytest.mark.realmesh
def test_shared_horse_pose_against_libigl():
    rest = shared_mesh("horse_deftransfer_reference_8431v.obj")
    pose = shared_mesh("poses/horse_deftransfer_pose_01.obj")
    if rest is None or pose is None:
        pytest.skip("the shared horse poses are not there")
    from edgedeform.app.studies.poses import PoseVariant, compare_poses, parse_variant

    summary = compare_poses(rest, [pose], variants=(parse_variant("econ=mean"),
                            PoseVariant("defaults")), arap_iterations=(10,), open3d=False,
                            log=lambda _: None)  # fmt: skip
    mean_rule, ours, rest_row, arap, _tps = summary["methods"]
    # 32 soft handles far from rest: the solve stops on its tests, not at the limit (issue 12),
    # under the mean pull (w_con / 32 each) and per handle (issue 17's default: each pulls 32
    # times harder), since the damping's floor no longer crawls along the flat valleys
    # (issue 20).
    assert mean_rule["poses"][0]["stop_reason"] == "converged"
    assert ours["poses"][0]["stop_reason"] == "converged"
    assert ours["mean"] <= mean_rule["mean"] * 1.001
    for row in (mean_rule, ours):
        assert row["mean"] < 0.2 * rest_row["mean"]
        assert row["mean"] < 1.2 * arap["mean"]  # libigl ARAP after 10 iterations


@pytest.mark.realmesh
def test_cold_solve_benchmark_splits_the_solve_into_its_stages():
    from edgedeform.app.studies.bench import _cold_report, cold_solve_benchmark

    result = cold_solve_benchmark({"nodes": 60}, echo=lambda _: None, libigl=False, seeds=(0, 1))
    if result is None:
        pytest.skip("the shared horse poses are not there")
    assert result["solves"] == 10 and result["handles"] == 32
    assert set(result["stops"]) <= {"converged", "stationary", "max-iterations"}
    m = result["median"]
    assert m["iterations"] >= 1 and m["factorisations"] >= 1
    # Gauss–Newton's parts lie within it, and the stages within the total.
    assert m["factor_ms"] + m["assembly_ms"] + m["energy_ms"] <= 1.05 * m["gauss_newton_ms"]
    for stage in ("soft_handles_ms", "initial_guess_ms", "gauss_newton_ms", "blend_ms"):
        assert 0 < m[stage] < m["total_ms"]
    assert m["cpu_ms"] > 0  # the process's CPU time beside the wall time
    report = "\n".join(_cold_report([result]))
    assert "nodes=60" in report
    assert "nan" not in report  # without libigl its columns say "–"


@pytest.mark.realmesh
def test_cold_solve_benchmark_builds_every_handle_set_unless_told_they_recur(monkeypatch):
    """The headline cold solves pay a new process's set-up (the solver's kept sets are dropped
    before each); ``recurring`` keeps them, so the two seeds' sets are built once each."""
    from edgedeform.app.studies.bench import _cold_report, cold_solve_benchmark
    from edgedeform.core.solver.pattern import JtJPattern

    built = []
    real = JtJPattern.with_gram

    def counting(self, *args, **kwargs):
        built.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(JtJPattern, "with_gram", counting)
    counts = {}
    for recurring in (False, True):
        built.clear()
        result = cold_solve_benchmark({"nodes": 60}, echo=lambda _: None, libigl=False,
                                      seeds=(0, 1), recurring=recurring)  # fmt: skip
        if result is None:
            pytest.skip("the shared horse poses are not there")
        counts[recurring] = len(built)
    assert counts == {False: 1 + 10, True: 2}  # the warm-up's set, then one a solve; or two
    assert "seen before" in "\n".join(_cold_report([result]))


@pytest.mark.realmesh
def test_cold_solve_with_32_soft_handles_lands_on_the_minimiser_and_repeats_bit_for_bit():
    """Issue 20: on the horse pose whose cold solve crept furthest (pose 03, handle seed 0:
    the 50-iteration limit, 2.1 % of the diagonal short of the minimiser with the damping's
    old floor), the default cold solve stops on its tests within 15 iterations, within 1e-3
    of the diagonal of a solve converged to ε = 1e-14, and gives the same bytes twice."""
    from edgedeform.app.studies.poses import load_poses, pose_handles, pose_set

    found = pose_set("horse-poses")
    if found is None:
        pytest.skip("the shared horse poses are not there")
    from edgedeform.core.deformer import Deformer
    from edgedeform.core.options import SolverOptions

    mesh, poses = load_poses(*found)
    deformer = Deformer(mesh, nodes=200)
    tri = deformer.tri
    handles = tri.vertex_to_user[pose_handles(tri.vertices, 32, 0)]
    moves = {int(v): poses[2][v] for v in handles}
    tight = Deformer.from_graph(deformer.mesh, tri, deformer.graph,
                                SolverOptions(epsilon=1e-14, max_iterations=3000))  # fmt: skip
    results = []
    for d in (deformer, deformer, tight):
        d.clear()
        d.move(moves)
        results.append(np.asarray(d.deform().points, dtype=np.float64))
        if d is deformer:
            assert d.stats.stop_reason == "converged" and d.stats.iterations <= 15
    assert results[0].tobytes() == results[1].tobytes()
    assert tight.stats.stop_reason == "converged"
    assert np.abs(results[0] - results[2]).max() < 1e-3 * tri.bbox_diagonal
