"""``edgedeform warp`` and ``edgedeform session new``: real processes on real files; the femur
landmark case of issue 17 on the shared scan."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import edgedeform, shared_mesh
from edgedeform.app.paths import SAMPLES
from edgedeform.app.studies.landmark_example import case_points
from edgedeform.core.intake import prepare_mesh, read_mesh
from edgedeform.core.landmarks import markups_json, read_landmarks

LABELS = ["tip", "edge", "corner"]


def _landmark_files(folder, mesh_path, *, move, hold_at_start=True, count=3, seed=0):
    """Landmarks inside triangles near the +x end of a mesh, moved by ``move``, and hold points
    near its −x end, as LPS and RAS markup files. Returns {name: path}."""
    tri = prepare_mesh(read_mesh(mesh_path))
    centroids = tri.vertices[tri.faces].mean(axis=1)
    x = centroids[:, 0]
    rng = np.random.default_rng(seed)
    ends = np.flatnonzero(x > x.max() - 0.1 * np.ptp(x))
    faces = rng.choice(ends, count, replace=False)
    bary = np.array([[0.2, 0.3, 0.5], [0.6, 0.25, 0.15], [0.1, 0.45, 0.45]])[:count]
    at = np.einsum("nk,nka->na", bary, tri.vertices[tri.faces[faces]])
    holds = centroids[rng.choice(np.flatnonzero(x < x.min() + 0.05 * np.ptp(x)), 2,
                                 replace=False)]  # fmt: skip
    files = {}
    for system, sign in (("LPS", 1.0), ("RAS", -1.0)):
        flip = np.array([sign, sign, 1.0])
        for name, labels, points in (("src", LABELS[:count], at), ("dst", LABELS[:count],
                                     at + move), ("hold", ["h1", "h2"], holds)):  # fmt: skip
            path = folder / f"{name}_{system}.mrk.json"
            path.write_text(markups_json(labels, points * flip, system))
            files[f"{name}_{system}"] = path
    return files


def _warp(mesh, files, system, out, *extra, radius=1.0):
    return edgedeform("warp", mesh, "--from", files[f"src_{system}"], "--to",
                      files[f"dst_{system}"], "--hold", files[f"hold_{system}"], "--hold-radius",
                      radius, "-o", out, *extra)  # fmt: skip


def test_warp_reaches_the_landmarks_in_either_frame_and_reports_what_the_output_has(tmp_path):
    mesh = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", mesh)
    files = _landmark_files(tmp_path, mesh, move=(0.0, 0.8, 0.0))
    lps, ras, again = tmp_path / "lps.ply", tmp_path / "ras.ply", tmp_path / "again.ply"
    result = _warp(mesh, files, "LPS", lps, "--nodes", "60", "--json", tmp_path / "r.json",
                   "--session-out", tmp_path / "s.json", "--landmarks-out",
                   tmp_path / "warped.mrk.json")  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "RMS" in result.stdout and all(label in result.stdout for label in LABELS)
    assert _warp(mesh, files, "RAS", ras, "--nodes", "60").returncode == 0
    assert lps.read_bytes() == ras.read_bytes()  # the same mesh whether the files say LPS or RAS
    # The session re-runs to the same bytes.
    rerun = edgedeform("deform", tmp_path / "s.json", "-o", again)
    assert rerun.returncode == 0, rerun.stderr
    assert again.read_bytes() == lps.read_bytes()
    # The report's residuals are those measured on the output mesh as written.
    report = json.loads((tmp_path / "r.json").read_text())
    out = np.asarray(read_mesh(lps).points, dtype=np.float64)
    rest = np.asarray(read_mesh(mesh).points, dtype=np.float64)
    tri = prepare_mesh(read_mesh(mesh))
    targets = read_landmarks(files["dst_LPS"]).points
    for entry, target in zip(report["landmarks"], targets, strict=True):
        bound = np.array(entry["bound"])
        # Re-find the bound point's triangle independently: the face whose plane holds it.
        from edgedeform.core.surface import closest_surface_points

        found = closest_surface_points(tri.vertices, tri.faces, bound[None])
        corners = tri.vertex_to_user[found.corners[0]]
        reached = found.bary[0] @ out[corners]
        assert entry["residual"] == pytest.approx(np.linalg.norm(reached - target), abs=1e-12)
        assert entry["residual"] < 1e-3 * 0.8
    assert report["max"] == max(e["residual"] for e in report["landmarks"])
    held = report["held"]
    assert held["vertices"] > 0 and held["max_displacement"] < 1e-2
    assert np.abs(out - rest).max() > 0.5  # it did move
    # The warped landmarks come back in the source file's frame.
    warped = read_landmarks(tmp_path / "warped.mrk.json")
    assert warped.system == "LPS" and warped.labels == tuple(LABELS)
    np.testing.assert_allclose(warped.points, [e["reached"] for e in report["landmarks"]])


def test_a_slicer_template_point_not_placed_is_left_out_and_said(tmp_path):
    """A control point Slicer saved without a position (``"position": ""``, positionStatus
    "undefined", in both files) is listed and left out; the rest warp as without it."""
    mesh = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", mesh)
    files = _landmark_files(tmp_path, mesh, move=(0.0, 0.8, 0.0))
    for name in ("src_LPS", "dst_LPS"):
        document = json.loads(files[name].read_text())
        document["markups"][0]["controlPoints"].append(
            {"label": "knee", "position": "", "positionStatus": "undefined"})
        files[f"{name}_template"] = files[name].with_name(f"{name}_template.mrk.json")
        files[f"{name}_template"].write_text(json.dumps(document))
    plain = _warp(mesh, files, "LPS", tmp_path / "plain.ply", "--nodes", "60")
    files = {**files, "src_T": files["src_LPS_template"], "dst_T": files["dst_LPS_template"],
             "hold_T": files["hold_LPS"]}  # fmt: skip
    template = _warp(mesh, files, "T", tmp_path / "t.ply", "--nodes", "60", "--json",
                     tmp_path / "t.json")  # fmt: skip
    assert plain.returncode == 0 and template.returncode == 0, template.stderr
    assert "not placed, left out: knee" in template.stdout
    report = json.loads((tmp_path / "t.json").read_text())
    assert report["not_placed"] == ["knee"] and len(report["landmarks"]) == len(LABELS)
    assert (tmp_path / "t.ply").read_bytes() == (tmp_path / "plain.ply").read_bytes()


def test_max_residual_fails_a_warp_that_misses(tmp_path):
    mesh = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", mesh)
    files = _landmark_files(tmp_path, mesh, move=(0.0, 0.8, 0.0))
    ok = _warp(mesh, files, "LPS", tmp_path / "a.ply", "--nodes", "60", "--max-residual", "0.01")
    assert ok.returncode == 0, ok.stderr
    # A weak pull (w_con 1) leaves the landmarks short of their targets.
    weak = _warp(mesh, files, "LPS", tmp_path / "b.ply", "--nodes", "60", "--w-con", "1",
                 "--max-residual", "0.01")  # fmt: skip
    assert weak.returncode == 1 and "missed its target" in weak.stderr


BAD = {
    "unmatched": ("dst", '{"markups": [{"controlPoints": [{"label": "other", "position": [0, 0, '
                         '0]}]}]}'),  # fmt: skip
    "duplicated": ("src", '{"markups": [{"controlPoints": [{"label": "a", "position": [0, 0, 0]},'
                          ' {"label": "a", "position": [1, 0, 0]}]}]}'),  # fmt: skip
    "empty label": ("src", '{"markups": [{"controlPoints": [{"label": "", "position": [0, 0, 0]}'
                           "]}]}"),  # fmt: skip
    "nan": ("dst", '{"markups": [{"controlPoints": [{"label": "tip", "position": [0, NaN, 0]}]}]}'),
    "system": ("src", '{"markups": [{"coordinateSystem": "XYZ", "controlPoints": [{"label": "a",'
                      ' "position": [0, 0, 0]}]}]}'),  # fmt: skip
    "far": ("src", '{"markups": [{"controlPoints": [{"label": "tip", "position": [0, 0, 40]}]}]}'),
}


@pytest.mark.parametrize("case", list(BAD))
def test_every_bad_landmark_input_is_one_line_exit_2_and_no_output(tmp_path, case):
    mesh = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", mesh)
    good = '{"markups": [{"controlPoints": [{"label": "tip", "position": [5, 0, 0]}]}]}'
    which, text = BAD[case]
    (tmp_path / "src.mrk.json").write_text(text if which == "src" else good)
    (tmp_path / "dst.mrk.json").write_text(text if which == "dst" else good)
    if case == "far":
        (tmp_path / "dst.mrk.json").write_text(text)
    result = edgedeform("warp", mesh, "--from", tmp_path / "src.mrk.json", "--to",
                        tmp_path / "dst.mrk.json", "--nodes", "40", "-o", tmp_path / "out.ply",
                        "--json", tmp_path / "r.json")  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("edgedeform: error: "), result.stderr
    assert not (tmp_path / "out.ply").exists() and not (tmp_path / "r.json").exists()
    if case == "far":
        assert "'tip'" in lines[0] and "from the surface" in lines[0]


def test_session_new_writes_regions_and_landmarks_that_deform_runs(tmp_path):
    mesh = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", mesh)
    files = _landmark_files(tmp_path, mesh, move=(0.0, 0.0, 0.5), count=1)
    session = tmp_path / "s.json"
    result = edgedeform("session", "new", mesh, "-o", session, "--nodes", "60",
                        "--hold-sphere", "-5", "0", "0", "1.0",
                        "--move-sphere", "5", "0", "0", "0.6", "0", "0.5", "0",
                        "--from", files["src_RAS"], "--to", files["dst_RAS"],
                        "--move-point", "0", "0.5", "0", "0", "0.7", "0")  # fmt: skip
    assert result.returncode == 0, result.stderr
    document = json.loads(session.read_text())
    assert [r["name"] for r in document["regions"]] == ["hold sphere 1", "move sphere 1"]
    assert [m["label"] for m in document["landmarks"]] == ["tip", "point 2"]
    assert "fixed" in document and len(document["fixed"]) == 0  # by definition, not by ids
    out = tmp_path / "out.ply"
    assert edgedeform("deform", session, "-o", out).returncode == 0
    points = np.asarray(read_mesh(out).points, dtype=np.float64)
    rest = np.asarray(read_mesh(mesh).points, dtype=np.float64)
    left = rest[:, 0] < -4.5
    right = np.linalg.norm(rest - (5.0, 0.0, 0.0), axis=1) <= 0.6
    assert np.abs(points[left] - rest[left]).max() < 1e-2
    np.testing.assert_allclose((points - rest)[right].mean(axis=0), (0, 0.5, 0), atol=2e-2)
    # An empty region is refused, naming it, and nothing is written.
    bad = edgedeform("session", "new", mesh, "-o", tmp_path / "bad.json",
                     "--hold-sphere", "50", "50", "50", "1")  # fmt: skip
    assert bad.returncode == 2 and '"hold sphere 1" holds no vertex' in bad.stderr
    assert not (tmp_path / "bad.json").exists()


@pytest.mark.realmesh
def test_femur_landmarks_reach_their_targets_and_the_held_condyles_stay(tmp_path):
    """Issue 17's case: three landmarks inside triangles at the proximal end moved 12 mm, three
    hold points at the condyles with --hold-radius 40: every landmark within 0.01 mm, the held
    region within 0.05 mm, LPS and RAS files give the same mesh (to 1e-6 mm), the report equals
    the output mesh, and the session re-runs to the same bytes."""
    femur = shared_mesh("femur_gfxmorph_10156v.stl")
    tri = prepare_mesh(read_mesh(femur))
    at, holds = case_points(tri)  # the points of QUALITY.md's femur example
    outputs = {}
    for system, flip in (("LPS", [1, 1, 1]), ("RAS", [-1, -1, 1])):
        names = {}
        for name, labels, points in (("src", LABELS, at), ("dst", LABELS, at + [12.0, 0, 0]),
                                     ("hold", ["a", "b", "c"], holds)):  # fmt: skip
            names[name] = tmp_path / f"{name}_{system}.mrk.json"
            names[name].write_text(markups_json(labels, points * flip, system))
        out = tmp_path / f"{system}.stl"
        result = edgedeform("warp", femur, "--from", names["src"], "--to", names["dst"],
                            "--hold", names["hold"], "--hold-radius", "40", "-o", out, "--json",
                            tmp_path / f"{system}.json", "--session-out",
                            tmp_path / f"{system}_session.json", "--max-residual", "0.01")
        assert result.returncode == 0, result.stderr
        outputs[system] = out
    lps = np.asarray(read_mesh(outputs["LPS"]).points, dtype=np.float64)
    ras = np.asarray(read_mesh(outputs["RAS"]).points, dtype=np.float64)
    assert np.abs(lps - ras).max() <= 1e-6
    report = json.loads((tmp_path / "LPS.json").read_text())
    assert report["max"] < 0.01
    rest = np.asarray(read_mesh(femur).points, dtype=np.float64)
    held = np.zeros(len(rest), dtype=bool)
    for point in holds:
        held |= np.linalg.norm(rest - point, axis=1) <= 40.0
    assert np.linalg.norm(lps[held] - rest[held], axis=1).max() < 0.05
    assert report["held"]["vertices"] == int(held.sum())
    from edgedeform.core.surface import closest_surface_points

    found = closest_surface_points(tri.vertices, tri.faces, at)
    assert (found.bary < 1 - 1e-3).all()  # inside triangles, not at vertices
    for i, entry in enumerate(report["landmarks"]):
        reached = found.bary[i] @ lps[tri.vertex_to_user[found.corners[i]]]
        assert entry["residual"] == pytest.approx(np.linalg.norm(reached - at[i] - [12, 0, 0]),
                                                  abs=1e-9)  # fmt: skip
    again = tmp_path / "again.stl"
    assert edgedeform("deform", tmp_path / "RAS_session.json", "-o", again).returncode == 0
    assert again.read_bytes() == outputs["LPS"].read_bytes()


def test_session_new_with_sel_files_and_points_and_csv_landmarks_out(tmp_path):
    mesh = tmp_path / "bar.ply"
    shutil.copy(SAMPLES / "bar.ply", mesh)
    rest = np.asarray(read_mesh(mesh).points, dtype=np.float64)
    status = np.where(rest[:, 0] < -4.5, 0, np.where(rest[:, 0] > 4.5, 2, 1))
    (tmp_path / "ends.sel").write_text("# the survey's format\n" + "\n".join(map(str, status)))
    session = tmp_path / "s.json"
    result = edgedeform("session", "new", mesh, "-o", session, "--nodes", "60",
                        "--move-sel", tmp_path / "ends.sel", "0", "0.4", "0",
                        "--fix-point", "0", "0.5", "0.05")  # fmt: skip
    assert result.returncode == 0, result.stderr
    document = json.loads(session.read_text())
    assert document["regions"] == [{"name": "move ends.sel", "sel": "ends.sel",
                                    "by": [0.0, 0.4, 0.0]}]  # fmt: skip
    assert document["landmarks"] == [{"label": "point 1", "at": [0.0, 0.5, 0.05]}]
    out = tmp_path / "out.ply"
    assert edgedeform("deform", session, "-o", out).returncode == 0
    points = np.asarray(read_mesh(out).points, dtype=np.float64)
    np.testing.assert_allclose((points - rest)[status == 2].mean(axis=0), (0, 0.4, 0), atol=1e-2)
    assert np.abs(points - rest)[status == 0].max() < 1e-2
    # The deformed landmarks as CSV, in the mesh's frame (the CSV source has none).
    (tmp_path / "a.csv").write_text("label,x,y,z\ntip,5.0,0.02,0.07\n")
    (tmp_path / "b.csv").write_text("label,x,y,z\ntip,5.0,0.52,0.07\n")
    warped = tmp_path / "w.csv"
    result = edgedeform("warp", mesh, "--from", tmp_path / "a.csv", "--to", tmp_path / "b.csv",
                        "--nodes", "60", "-o", tmp_path / "w.ply", "--landmarks-out", warped)
    assert result.returncode == 0, result.stderr
    back = read_landmarks(warped)
    assert back.labels == ("tip",) and back.system == "LPS"
    np.testing.assert_allclose(back.points, [[5.0, 0.52, 0.07]], atol=1e-3)
