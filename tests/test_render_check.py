"""``edgedeform render`` and ``edgedeform check`` (single and --batch): headless regression checks.

Images are small (160 x 120) to keep this quick; the image figures are percentages of the
pixels, so the default limits apply at any size (the calibration cases are in
``tests/test_check_reports.py``).
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, one_line_error
from edgedeform.app.checks import regression
from edgedeform.app.checks.images import HIGHLIGHT
from edgedeform.app.checks.regression import CheckResult, png_size
from edgedeform.app.cli import main
from edgedeform.app.render import compare_images
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import write_mesh

SIZE = ["--size", "160", "120"]


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A session (bend.json) on a small sphere, its baseline bend.png and reference bend.ref.ply,
    and a deliberately changed copy (changed.json: one target moved) with the same baseline."""
    from edgedeform.core import Deformer
    from edgedeform.core.session import save_session, session_from_deformer

    folder = tmp_path_factory.mktemp("cases")
    (folder / "meshes").mkdir()
    mesh_path = write_mesh(bumpy_sphere(3), folder / "meshes" / "sphere.ply")
    d = Deformer(read_mesh(mesh_path), nodes=40)
    d.fix(d.node_vertex_ids[:4])
    d.move({int(d.node_vertex_ids[30]): d.rest_positions[30] * 1.5})
    session = save_session(session_from_deformer(d, mesh_path), folder / "bend.json")
    assert main(["render", str(session), "-o", str(folder / "bend.png"), *SIZE]) == 0
    assert main(["deform", str(session), "-o", str(folder / "bend.ref.ply")]) == 0
    document = json.loads(session.read_text())
    document["moved"][0]["to"][2] += 0.3
    (folder / "changed.json").write_text(json.dumps(document))
    return folder


def red_pixels(path) -> int:
    """Pixels of a diff picture highlighted as changed."""
    image = pv.read(path)
    pixels = np.asarray(image.active_scalars)[:, :3]
    return int(np.all(pixels == HIGHLIGHT, axis=1).sum())


# -- render ---------------------------------------------------------------------------------------


def test_render_is_deterministic_and_shows_the_motion(case, tmp_path, capfd):
    session = case / "bend.json"
    a, b, rest = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "rest.png"
    assert main(["render", str(session), "-o", str(a), *SIZE]) == 0
    assert main(["render", str(session), "-o", str(b), *SIZE]) == 0
    assert a.read_bytes() == b.read_bytes() and compare_images(a, b) == 0.0
    assert png_size(a) == (160, 120)
    # The mesh itself, undeformed: the camera is fitted to the same (undeformed) bounds.
    assert main(["render", str(case / "meshes" / "sphere.ply"), "-o", str(rest), *SIZE]) == 0
    assert compare_images(a, rest) > 200
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(a.stat().st_mode) == 0o666 & ~umask  # an ordinary file, not 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png", "rest.png"]
    assert "wrote" in capfd.readouterr().out


def test_render_cameras_give_distinct_images(case, tmp_path):
    paths = []
    for camera in ("iso", "front", "side", "top"):
        paths.append(tmp_path / f"{camera}.png")
        argv = ["render", str(case / "bend.json"), "-o", str(paths[-1]), "--camera", camera]
        assert main([*argv, "--size", "80", "60"]) == 0
    for i, first in enumerate(paths):
        for second in paths[i + 1 :]:  # a bumpy sphere looks alike from every side, but not quite
            assert compare_images(first, second) > 20


@pytest.mark.parametrize(
    "extra, pattern",
    [(["--size", "0", "10"], "--size"),
     (["-o", "x.jpg"], "use one of the extensions .png")],  # fmt: skip
)
def test_render_refuses_bad_options(case, tmp_path, capfd, extra, pattern):
    argv = ["render", str(case / "bend.json"), "-o", str(tmp_path / "x.png"), *extra]
    one_line_error(main(argv), capfd, pattern)
    assert not (tmp_path / "x.png").exists()


# -- check, one session ---------------------------------------------------------------------------


def test_check_passes_on_its_own_baseline_and_reference(case, capfd):
    status = main(["check", str(case / "bend.json")])  # NAME.png and NAME.ref.ply beside it
    out = capfd.readouterr().out
    assert status == 0, out
    assert "image: 0.0000 % of the pixels changed (at most 0.02 %)" in out and ": ok" in out
    assert "vertex distance / bbox diagonal: max 0, mean 0" in out
    assert "handles: largest residual" in out
    assert not list(case.glob("bend.*.png"))  # no diff images on a pass


def test_a_changed_deformation_fails_and_writes_a_diff(case, tmp_path, capfd):
    diffs = tmp_path / "diffs"
    argv = ["check", str(case / "changed.json"), "--baseline", str(case / "bend.png"),
            "--diff-dir", str(diffs)]  # fmt: skip
    assert main(argv) == 1
    out = capfd.readouterr().out
    assert "TOO HIGH" in out and "FAIL" in out
    diff, actual = diffs / "changed.diff.png", diffs / "changed.actual.png"
    copy = diffs / "changed.baseline.png"
    assert png_size(diff) == png_size(actual) == png_size(copy) == png_size(case / "bend.png")
    assert red_pixels(diff) > 100
    assert compare_images(actual, case / "bend.png") > 200
    assert compare_images(copy, case / "bend.png") == 0.0  # the baseline beside them
    # Limits that large let it pass, and the stale diff files go ...
    loose = ["--max-changed", "100", "--max-region", "100"]
    assert main([*argv, *loose]) == 0
    assert sorted(p.name for p in diffs.iterdir()) == []
    # ... but not past the reference mesh (which --baseline no longer turns off).
    (case / "changed.ref.ply").write_bytes((case / "bend.ref.ply").read_bytes())
    try:
        assert main([*argv, *loose]) == 1
    finally:
        (case / "changed.ref.ply").unlink()
    out = capfd.readouterr().out
    assert "vertex distance" in out and out.count("TOO HIGH") == 1


def test_check_keeps_its_rendering_with_output_and_diffs_go_next_to_it(case, tmp_path, capfd):
    kept = tmp_path / "render" / "changed.png"
    kept.parent.mkdir()
    argv = ["check", str(case / "changed.json"), "--baseline", str(case / "bend.png"),
            "-o", str(kept)]  # fmt: skip
    assert main(argv) == 1
    assert kept.is_file() and (kept.parent / "changed.diff.png").is_file()
    assert not (kept.parent / "changed.actual.png").exists()  # the output is the rendering


def test_check_json_is_one_parsable_line(case, capfd):
    assert main(["check", str(case / "bend.json"), "--json"]) == 0
    lines = capfd.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    result = CheckResult.from_json(lines[0])
    assert result.status == "pass" and result.changed == 0.0 and result.max_distance == 0.0


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["check"], "either one SESSION or --batch"),
        (["check", "{case}/bend.json", "--batch", "{case}"], "either one SESSION or --batch"),
        (["check", "{case}/bend.json", "--baseline", "{case}/none.png"], "does not exist"),
        (["check", "{case}/bend.json", "--baseline", "{case}/bend.json"], "is not a PNG"),
        # VTK's PNG reader crashes the process on these two: they never reach it.
        (["check", "{case}/bend.json", "--baseline", "{case}/cut.png"], "truncated or corrupt"),
        (["check", "{case}/bend.json", "--baseline", "{case}/flip.png"], "truncated or corrupt"),
        (["check", "{case}/bend.json", "--size", "100", "100"], "differs from the baseline"),
        (["check", "{case}/bend.json", "--tolerance", "200"], "use --max-changed PERCENT"),
        (["check", "{case}/bend.json", "--max-changed", "nan"], "--max-changed"),
        (["check", "{case}/bend.json", "--mesh-tolerance", "-1"], "finite number"),
        (["check", "{case}/bend.json", "--jobs", "2"], "go with --batch"),
        (["check", "{case}/bend.json", "--reference-mesh", "{case}/meshes/small.ply"],
         "reference mesh has 42 points"),
        (["check", "--batch", "{case}/meshes"], "holds no session files"),
        (["check", "--batch", "{case}/nowhere"], "is not a folder"),
        (["check", "--batch", "{case}", "--baseline", "{case}/bend.png"], "single SESSION"),
        (["check", "--batch", "{case}", "--jobs", "0"], "--jobs"),
    ],  # fmt: skip
)
def test_check_errors_exit_2_in_one_line(case, capfd, argv, pattern):
    write_mesh(bumpy_sphere(1), case / "meshes" / "small.ply")
    png = (case / "bend.png").read_bytes()
    (case / "cut.png").write_bytes(png[: len(png) // 2])
    (case / "flip.png").write_bytes(png[:300] + bytes([png[300] ^ 0xFF]) + png[301:])
    status = main([a.format(case=case) for a in argv])
    one_line_error(status, capfd, pattern)


# -- check --batch --------------------------------------------------------------------------------


def test_batch_checks_every_case_in_separate_processes(case, tmp_path):
    """A real command line: one case passes, one fails, one cannot run; all three are reported."""
    folder = tmp_path / "batch"
    shutil.copytree(case, folder)
    for path in folder.glob("*.diff.png"):
        path.unlink()
    shutil.copyfile(folder / "bend.png", folder / "changed.png")
    broken = json.loads((folder / "bend.json").read_text())
    broken["mesh"] = "meshes/missing.ply"
    (folder / "broken.json").write_text(json.dumps(broken))
    shutil.copyfile(folder / "bend.png", folder / "broken.png")
    env = dict(os.environ)
    done = subprocess.run(
        [sys.executable, "-m", "edgedeform.app.cli", "check", "--batch", str(folder),
         "--jobs", "2"],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr  # an error outranks a failure
    rows = {line.split()[0]: line.split()[1] for line in done.stdout.splitlines()[2:-1]}
    assert rows == {"bend": "pass", "broken": "ERROR", "changed": "FAIL"}, done.stdout
    assert "1 passed, 1 failed, 1 errors" in done.stdout
    assert "does not exist" in done.stdout  # the broken case's one sentence
    assert "Traceback" not in done.stderr
    progress = [line for line in done.stderr.splitlines() if line.startswith("check [")]
    assert [line.split()[2] for line in progress] == ["1/3", "2/3", "3/3"], done.stderr
    assert red_pixels(folder / "changed.diff.png") > 100
    assert not (folder / "bend.diff.png").exists()


def test_batch_survives_crashes_and_timeouts(case, monkeypatch, tmp_path):
    """Each case is its own process: one that aborts or hangs does not stop the others."""
    passing = json.dumps({"check": json.loads(CheckResult("bend", "pass", changed=0.0).to_json()),
                          "files": {}})
    scripts = {"bend": f"print({passing!r})",
               "changed": "import os; os.abort()",
               "slow": "import time; time.sleep(60)"}  # fmt: skip
    (case / "slow.json").write_text("{}")
    monkeypatch.setattr(
        regression, "_case_command",
        lambda c, options: [sys.executable, "-c", scripts[c.name]],
    )  # fmt: skip
    seen = []
    try:
        pairs = regression.run_batch(
            case, stage=tmp_path, jobs=3, timeout=3.0,
            progress=lambda done, total, r: seen.append((done, total)),
        )  # fmt: skip
    finally:
        (case / "slow.json").unlink()
    results = [result for result, _ in pairs]
    assert [r.name for r in results] == ["bend", "changed", "slow"]
    assert [r.status for r in results] == ["pass", "error", "error"]
    assert results[1].message.startswith("crashed (signal")
    assert results[2].message == "timed out after 3 s"
    assert sorted(seen) == [(1, 3), (2, 3), (3, 3)]
    assert regression.batch_exit_status(results) == 2


def test_summary_table_lines_up():
    results = [
        CheckResult("a", "pass", changed=0.0, region=0.0, max_distance=0.0, mean_distance=0.0,
                    seconds=1),
        CheckResult("long_name", "fail", changed=0.5125, region=0.25,
                    diff_image="x/long_name.diff.png"),
        CheckResult("c", "error", message="the baseline c.png does not exist"),
    ]
    table = regression.summary_table(results).splitlines()
    assert table[0].split()[:4] == ["case", "result", "changed", "%"]
    assert table[2].startswith("a          pass")
    assert "0.5125" in table[3] and "x/long_name.diff.png" in table[3]
    assert table[4].split()[1] == "ERROR" and table[-1] == "1 passed, 1 failed, 1 errors"
    assert regression.batch_exit_status(results[:2]) == 1
    assert regression.batch_exit_status(results[:1]) == 0
