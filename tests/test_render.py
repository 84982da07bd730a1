"""Off-screen rendering: determinism, a committed baseline, camera fitting, atomic writes.

Tolerance, measured on Debian 12 with Mesa 22.3 (VTK 9.7 wheel):
- the same scene rendered twice, through EGL without X or through GLX under Xvfb, and with
  llvmpipe forced to 128-bit vectors, gave byte-identical PNGs (error 0);
- Mesa's other software rasteriser (softpipe) gave visually identical images with errors of
  28-156 (pixels along silhouettes differ);
- moving the creature by 0.2 % of its length (about one pixel) gave 398, by 1 % gave 3,027, and
  raising its head gave 1,605.
So a baseline matches below BASELINE_TOLERANCE = 200 (also pytest-pyvista's warning level) and a
moved mesh must exceed it several times over.

Set EDGEDEFORM_RESET_BASELINES=1 to rewrite the baselines from the current rendering; a failed
comparison leaves its image in out/failed_images/ for inspection.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from conftest import BASELINE_TOLERANCE, BASELINES, baseline_error
from edgedeform.app import render
from edgedeform.app.paths import REPO
from edgedeform.app.render import VIEWS, camera_for_bounds, compare_images, render_mesh

SAMPLES = REPO / "sample_meshes"
SIZE = (400, 300)


@pytest.fixture(scope="module", autouse=True)
def _close_leaked_plotters():
    """Close any plotter a failing test left open: under pytest-xvfb a render window that is
    still open when Xvfb stops makes the process exit with "XIO: fatal IO error" and status 1."""
    yield
    pv.close_all()


@pytest.fixture(scope="module")
def creature() -> pv.PolyData:
    return pv.read(SAMPLES / "creature.ply")


def _pixels(path: Path) -> np.ndarray:
    image = pv.read(path)
    return np.asarray(image.active_scalars).copy()



def test_rendering_twice_gives_identical_pixels(creature, tmp_path):
    a = render_mesh(creature, tmp_path / "a.png", size=SIZE)
    b = render_mesh(creature, tmp_path / "b.png", size=SIZE)
    assert np.array_equal(_pixels(a), _pixels(b))
    assert compare_images(a, b) == 0.0


def test_image_has_requested_size_and_shows_the_mesh(creature, tmp_path):
    path = render_mesh(creature, tmp_path / "c.png", size=(320, 200))
    image = pv.read(path)
    assert image.dimensions[:2] == (320, 200)
    pixels = _pixels(path)[:, :3]
    background = np.all(pixels == 255, axis=1)
    assert 0.05 < 1.0 - background.mean() < 0.9  # the mesh covers part of the frame


@pytest.mark.parametrize("view", ["iso", "front"])
def test_matches_committed_baseline(creature, tmp_path, view):
    path = render_mesh(creature, tmp_path / f"{view}.png", camera=view, size=SIZE)
    error = baseline_error(path, f"creature_{view}.png")
    assert error <= BASELINE_TOLERANCE


def test_moved_mesh_differs_clearly(creature, tmp_path):
    reference = render_mesh(creature, tmp_path / "ref.png", size=SIZE)
    length = creature.bounds[1] - creature.bounds[0]
    moved = creature.translate((0.02 * length, 0.0, 0.0), inplace=False)
    path = render_mesh(moved, tmp_path / "moved.png", size=SIZE, reference_bounds=creature.bounds)
    assert compare_images(path, reference) > 5 * BASELINE_TOLERANCE


def test_camera_follows_reference_bounds_not_the_mesh(creature, tmp_path):
    moved = creature.translate((1.0, 0.0, 0.0), inplace=False)
    reference = render_mesh(creature, tmp_path / "ref.png", size=SIZE)
    # Framed on its own bounds the moved mesh looks the same as the original ...
    own = render_mesh(moved, tmp_path / "own.png", size=SIZE)
    assert compare_images(own, reference) <= BASELINE_TOLERANCE
    # ... framed on the original bounds it visibly moves.
    fixed = render_mesh(moved, tmp_path / "fixed.png", size=SIZE, reference_bounds=creature.bounds)
    assert compare_images(fixed, reference) > 5 * BASELINE_TOLERANCE


@pytest.mark.parametrize("view", list(VIEWS))
def test_every_view_renders_a_distinct_image(creature, tmp_path, view):
    path = render_mesh(creature, tmp_path / f"{view}.png", camera=view, size=SIZE)
    others = [v for v in VIEWS if v != view]
    for other in others:
        other_path = render_mesh(creature, tmp_path / f"{other}.png", camera=other, size=SIZE)
        assert compare_images(path, other_path) > 5 * BASELINE_TOLERANCE


def test_unknown_view_is_rejected(creature, tmp_path):
    with pytest.raises(ValueError, match="unknown view"):
        render_mesh(creature, tmp_path / "x.png", camera="bottom")
    assert not list(tmp_path.iterdir())


def test_camera_looks_at_the_centre_from_the_named_side():
    bounds = (-5.0, 5.0, -0.5, 0.5, -0.5, 0.5)
    position, focal, up = camera_for_bounds(bounds, "front")
    assert focal == (0.0, 0.0, 0.0)
    assert position[1] < 0 and position[0] == 0.0 and position[2] == 0.0
    assert up == (0.0, 0.0, 1.0)
    position, _, up = camera_for_bounds(bounds, "top")
    assert position[2] > 0 and up == (0.0, 1.0, 0.0)


def test_graph_overlay_with_node_colors(creature, tmp_path):
    plain = render_mesh(creature, tmp_path / "plain.png", size=SIZE)
    nodes = np.asarray(creature.points[::500])
    edges = np.column_stack([np.arange(len(nodes) - 1), np.arange(1, len(nodes))])
    colors = np.linspace(0.0, 1.0, 3 * len(nodes)).reshape(-1, 3)
    graph = render_mesh(
        creature,
        tmp_path / "graph.png",
        size=SIZE,
        graph_points=nodes,
        graph_lines=edges,
        node_colors=colors,
    )
    again = render_mesh(
        creature,
        tmp_path / "again.png",
        size=SIZE,
        graph_points=nodes,
        graph_lines=edges,
        node_colors=colors,
    )
    assert compare_images(graph, plain) > 5 * BASELINE_TOLERANCE
    assert compare_images(graph, again) == 0.0
    with pytest.raises(ValueError, match="node_colors"):
        render_mesh(creature, tmp_path / "bad.png", graph_points=nodes, node_colors=colors[:2])


def test_write_is_atomic_and_leaves_no_temporary_files(creature, tmp_path, monkeypatch):
    target = tmp_path / "sub" / "img.png"
    render_mesh(creature, target, size=SIZE)  # creates the folder
    before = target.read_bytes()

    def broken_screenshot(self, filename=None, **kwargs):
        Path(filename).write_bytes(b"partial")
        raise RuntimeError("render failed")

    monkeypatch.setattr(render.pv.Plotter, "screenshot", broken_screenshot)
    with pytest.raises(RuntimeError, match="render failed"):
        render_mesh(creature, target, size=SIZE)
    assert target.read_bytes() == before
    assert [p.name for p in target.parent.iterdir()] == ["img.png"]


def test_a_missing_baseline_fails_the_test_and_makes_nothing(creature, tmp_path, monkeypatch):
    monkeypatch.delenv("EDGEDEFORM_RESET_BASELINES", raising=False)
    monkeypatch.delenv("CI", raising=False)  # not only under CI
    path = render_mesh(creature, tmp_path / "new.png", size=(200, 150))
    name = "no_such_baseline_i18.png"
    with pytest.raises(pytest.fail.Exception, match="is missing"):
        baseline_error(path, name)
    assert not (BASELINES / name).exists()
    kept = REPO / "out" / "failed_images" / name
    assert kept.read_bytes() == path.read_bytes()
    kept.unlink()
