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


def _write_session_from_listing(listing, mesh, session_path) -> None:
    """What the README's ``# write …`` line asks: fix the low key points, lift the top one."""
    graph = pv.read(listing)
    ids, points = np.asarray(graph.point_data["vertex_id"]), np.asarray(graph.points)
    axis = int(np.argmax(np.ptp(points, axis=0)))
    low, high = points[:, axis].min(), points[:, axis].max()
    top = int(np.argmax(points[:, axis]))
    target = points[top].copy()
    target[(axis + 1) % 3] += 0.1 * (high - low)
    session_path.write_text(json.dumps({
        "edgedeform_session": 1, "mesh": str(mesh),
        "fixed": [int(i) for i, p in zip(ids, points, strict=True)
                  if p[axis] < low + 0.4 * (high - low)],
        "moved": [{"vertex": int(ids[top]), "to": target.tolist()}],
    }))  # fmt: skip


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
    listing = None
    for step in commands(text):
        if not isinstance(step, str):
            step = [readme_mesh if a == "sample_meshes/creature.ply" else a for a in step]
        if isinstance(step, str):
            assert step.startswith("write out/creature.json")
            _write_session_from_listing(listing, tmp_path / readme_mesh,
                                        tmp_path / "out" / "creature.json")  # fmt: skip
            continue
        if step[:2] == ["mkdir", "-p"]:
            for folder in step[2:]:
                (tmp_path / folder).mkdir(parents=True, exist_ok=True)
            continue
        result = edgedeform(*step, cwd=tmp_path)
        assert result.returncode == 0, (step, result.stderr)
        if step[0] == "graph":
            listing = tmp_path / step[step.index("-o") + 1]
    bent = pv.read(tmp_path / "out" / "creature_bent.ply")
    rest = pv.read(tmp_path / readme_mesh)
    assert bent.n_points == rest.n_points
    assert np.abs(np.asarray(bent.points) - np.asarray(rest.points)).max() > 0.01 * rest.length
    assert (tmp_path / "out" / "creature_bent.png").stat().st_size > 1000


def test_regression_workflow_runs_as_written(tmp_path):
    from edgedeform.core.options import GraphOptions
    from edgedeform.core.session import Session, save_session

    cases = tmp_path / "cases"
    cases.mkdir()
    # The case the README's commands name: a bend of the bar (cost ties), 60 nodes.
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh

    d = Deformer(read_mesh(SAMPLES / "bar.ply"), GraphOptions(nodes=60))
    p = d.rest_positions
    fixed = d.node_vertex_ids[p[:, 0] < p[:, 0].min() + 1.0]
    top = int(np.argmax(p[:, 0]))
    save_session(Session(SAMPLES / "bar.ply", d.graph_options, d.solver_options,
                         fixed=[int(v) for v in fixed],
                         moved={int(d.node_vertex_ids[top]): tuple(p[top] + [0.0, 1.5, 0.0])}),
                 cases / "bend.json")  # fmt: skip
    _, text = readme_block("regression")
    for step in commands(text):
        result = edgedeform(*step, cwd=tmp_path)
        assert result.returncode == 0, (step, result.stdout, result.stderr)
    assert "pass" in result.stdout
    assert (cases / "bend.png").is_file() and (cases / "bend.ref.ply").is_file()
