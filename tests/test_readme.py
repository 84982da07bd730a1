"""The README's workflows, run exactly as written, so the docs cannot drift.

Each fenced block after a ``<!-- readme-test: NAME -->`` marker is run line by line: ``edgedeform``
commands as real CLI processes in a scratch copy of the layout they name, Python blocks with the
repository as the working folder. A ``# write …`` line is the one step a person does by hand (pick
key points); the test does it the way the README says. The workflow runs on the README's own
mesh, on a mesh whose collapse costs tie (the flat bar) and on a scan (the frog liver from a CT
volume, and the shared femur scan when present).
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys

import numpy as np
import pytest
import pyvista as pv
from conftest import edgedeform
from edgedeform.app.commands.options import settings_markdown
from edgedeform.app.paths import REPO, SAMPLES, shared_mesh

README = (REPO / "README.md").read_text(encoding="utf-8")


def readme_block(name: str) -> tuple[str, str]:
    """(language, text) of the fenced block after ``<!-- readme-test: name -->``."""
    match = re.search(
        rf"<!-- readme-test: {re.escape(name)} -->\s*```(\w+)\n(.*?)```", README, re.S
    )
    assert match, f"README has no block marked readme-test: {name}"
    return match.group(1), match.group(2)


def commands(text: str) -> list[list[str] | str]:
    """Each line as argv without ``edgedeform`` (a trailing ``# comment`` dropped), a whole
    ``mkdir -p`` line, or the text of a ``#`` line."""
    steps: list[list[str] | str] = []
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            steps.append(line.lstrip("# "))
            continue
        argv = shlex.split(line, comments=True)
        if argv[:2] == ["mkdir", "-p"]:
            steps.append(argv)
            continue
        assert argv[0] == "edgedeform", line
        steps.append(argv[1:])
    return steps


def test_settings_table_is_made_from_the_settings():
    table = re.search(r"<!-- settings:begin[^>]*-->\n(.*?)\n<!-- settings:end -->", README, re.S)
    assert table and table.group(1) == settings_markdown()


def test_library_example_runs():
    language, text = readme_block("library")
    assert language == "python"
    result = subprocess.run([sys.executable, "-c", text], cwd=REPO, capture_output=True,
                            text=True, timeout=300)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "DeformStats(iterations=" in result.stdout
    assert library_example_reach(result.stdout) < 1e-3


def library_example_reach(stdout: str) -> float:
    """The fraction of the mesh size the library example's handles stayed from their targets."""
    found = re.search(r"the handles are within (\S+) of their targets", stdout)
    assert found, stdout
    return float(found.group(1))


def _regions_for(mesh_path) -> list[str]:
    """``session new``'s region flags for a mesh other than the README's creature, the way the
    README's spheres are meant: hold the low end along the longest axis, lift the far end."""
    points = np.asarray(pv.read(mesh_path).points, dtype=np.float64)
    axis = int(np.argmax(np.ptp(points, axis=0)))
    length = float(np.ptp(points[:, axis]))
    low, high = points[np.argmin(points[:, axis])], points[np.argmax(points[:, axis])]
    lift = np.zeros(3)
    lift[(axis + 1) % 3] = 0.1 * length
    return ["--hold-sphere", *map(repr, low.tolist()), repr(0.3 * length),
            "--move-sphere", *map(repr, high.tolist()), repr(0.15 * length),
            *map(repr, lift.tolist())]  # fmt: skip


WORKFLOW_MESHES = {
    "creature (the README's)": SAMPLES / "creature.ply",
    "bar (cost ties)": SAMPLES / "bar.ply",
    "frog liver (CT scan)": SAMPLES / "frog.ply",
    "femur (scan, shared)": "femur_gfxmorph_10156v.stl",
}


@pytest.mark.parametrize("label", list(WORKFLOW_MESHES))
def test_workflow_runs_as_written(tmp_path, label):
    mesh = WORKFLOW_MESHES[label]
    if isinstance(mesh, str):
        mesh = shared_mesh(mesh)
        if mesh is None:
            pytest.skip("../shared/meshes is absent")
    (tmp_path / "sample_meshes").mkdir()
    # The README's path, holding this mesh (in its own format: the commands name that file).
    readme_mesh = f"sample_meshes/creature{mesh.suffix}"
    shutil.copy(mesh, tmp_path / readme_mesh)
    _, text = readme_block("workflow")
    for step in commands(text):
        assert not isinstance(step, str), step  # no step by hand: session new writes the JSON
        step = [readme_mesh if a == "sample_meshes/creature.ply" else a for a in step]
        if step[:2] == ["mkdir", "-p"]:
            for folder in step[2:]:
                (tmp_path / folder).mkdir(parents=True, exist_ok=True)
            continue
        if step[:2] == ["session", "new"] and mesh.name != "creature.ply":
            step = step[:step.index("--hold-sphere")] + _regions_for(tmp_path / readme_mesh)
        result = edgedeform(*step, cwd=tmp_path)
        assert result.returncode == 0, (step, result.stderr)
    bent = pv.read(tmp_path / "out" / "creature_bent.ply")
    rest = pv.read(tmp_path / readme_mesh)
    assert bent.n_points == rest.n_points
    assert np.abs(np.asarray(bent.points) - np.asarray(rest.points)).max() > 0.01 * rest.length
    assert (tmp_path / "out" / "creature_bent.png").stat().st_size > 1000


def test_upgrade_of_old_sessions_runs_as_written(tmp_path):
    """The README's upgrade lines on sessions main wrote after and before the energy change
    (tests/fixtures/sessions), moved to a scratch folder with their mesh named absolutely."""
    fixtures = REPO / "tests" / "fixtures" / "sessions"
    for name, folder in (("old.json", "v1-2026-12-15-main"),
                         ("older.json", "v1-2026-12-15-before-scale-free")):  # fmt: skip
        source = fixtures / folder / "creature_soft.json"
        document = json.loads(source.read_text())
        document["mesh"] = str((source.parent / document["mesh"]).resolve())
        (tmp_path / name).write_text(json.dumps(document))
    refused = edgedeform("deform", "older.json", "-o", "x.ply", cwd=tmp_path)
    assert refused.returncode == 2 and "session upgrade" in refused.stderr
    for argv in commands(readme_block("upgrade")[1]):
        done = edgedeform(*argv, cwd=tmp_path)
        assert done.returncode == 0, (argv, done.stderr)
    for name in ("new.json", "older_v2.json"):
        assert json.loads((tmp_path / name).read_text())["edgedeform_session"] == 3
    old = pv.read(fixtures / "v1-2026-12-15-before-scale-free" / "creature_soft.ply").points
    new = pv.read(tmp_path / "older.ply").points
    assert np.abs(new - old).max() < 2.5e-4 * np.linalg.norm(np.ptp(old, axis=0))


def test_regression_workflow_runs_as_written(tmp_path):
    (tmp_path / "cases").mkdir()
    (tmp_path / "sample_meshes").mkdir()
    shutil.copy(SAMPLES / "bar.ply", tmp_path / "sample_meshes" / "bar.ply")
    _, text = readme_block("regression")
    for step in commands(text):
        result = edgedeform(*step, cwd=tmp_path)
        assert result.returncode == 0, (step, result.stdout, result.stderr)
    assert "pass" in result.stdout
    cases = tmp_path / "cases"
    assert (cases / "bend.png").is_file() and (cases / "bend.ref.ply").is_file()
    document = json.loads((cases / "bend.json").read_text())
    assert [r["name"] for r in document["regions"]] == ["hold sphere 1", "move sphere 1"]


def test_warp_workflow_runs_as_written(tmp_path):
    (tmp_path / "sample_meshes").mkdir()
    for name in ("bar.ply", "bar_from.mrk.json", "bar_to.mrk.json", "bar_hold.csv"):
        shutil.copy(SAMPLES / name, tmp_path / "sample_meshes" / name)
    _, text = readme_block("warp")
    for step in commands(text):
        if step[:2] == ["mkdir", "-p"]:
            (tmp_path / step[2]).mkdir(parents=True, exist_ok=True)
            continue
        result = edgedeform(*step, cwd=tmp_path)
        assert result.returncode == 0, (step, result.stdout, result.stderr)
    out = tmp_path / "out"
    assert (out / "bar_again.ply").read_bytes() == (out / "bar_warped.ply").read_bytes()
    report = json.loads((out / "bar_warp.json").read_text())
    assert len(report["landmarks"]) == 4 and report["max"] < 0.01
    assert report["held"]["max_displacement"] < 0.01
    assert (out / "bar_warped.mrk.json").is_file()
