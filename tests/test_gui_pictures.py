"""Views and pictures of the editor in a real window under Xvfb: meshes open upright, the camera
stays on rebuild, the distortion colouring, the rest ghost and the status bar's fields.

Images are compared as in ``test_gui_window.py`` (same tolerance; EDGEDEFORM_RESET_BASELINES=1
rewrites the baselines, failures are copied to out/failed_images/).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from gui_support import install_dialogs, wait_idle

from app.paths import shared_mesh
from app.render import compare_images
from core.intake import read_mesh

pytestmark = pytest.mark.gui

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_meshes" / "creature.ply"
BASELINES = Path(__file__).resolve().parent / "baselines"
FAILED_DIR = REPO / "out" / "failed_images"
BASELINE_TOLERANCE = 200.0
SIZE = (480, 360)
Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (x, y, z) → (x, z, -y)


@pytest.fixture
def dialogs(monkeypatch):
    return install_dialogs(monkeypatch)


@pytest.fixture
def window(qtbot, dialogs, tmp_path, monkeypatch):
    from app.gui.state import STATE_DIR_ENV
    from app.gui.window import MainWindow

    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    w = MainWindow(live_mode="sync")
    qtbot.addWidget(w)
    w.resize(1100, 760)
    w.show()
    qtbot.waitExposed(w)
    w.plotter.setFixedSize(*SIZE)
    qtbot.waitUntil(lambda: tuple(w.plotter.window_size) == SIZE)
    w.act_help_overlay.setChecked(False)
    yield w
    w.close()


def matches_baseline(image: Path, name: str) -> float:
    baseline = BASELINES / name
    if os.environ.get("EDGEDEFORM_RESET_BASELINES") == "1" or not baseline.exists():
        if not baseline.exists() and os.environ.get("CI"):
            pytest.fail(f"baseline {baseline} is missing")
        shutil.copyfile(image, baseline)
    error = compare_images(image, baseline)
    if error > BASELINE_TOLERANCE:
        FAILED_DIR.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(image, FAILED_DIR / name)
    return error


def test_a_y_up_mesh_opens_upright(window, tmp_path):
    """The creature turned Y-up opens exactly as the Z-up creature does (the views turn with the
    detected up axis), and the Y-up lion scan opens standing (baseline)."""
    w = window
    w.open_mesh(SAMPLE, build=False)
    assert w.scene.up == "+z"
    z_up = w.export_screenshot(tmp_path / "z_up.png")
    mesh = read_mesh(SAMPLE)
    mesh.points = np.asarray(mesh.points) @ Z_TO_Y.T
    turned = tmp_path / "creature_y_up.ply"
    mesh.save(turned)
    w.open_mesh(turned, build=False)
    assert w.scene.up == "+y"
    y_up = w.export_screenshot(tmp_path / "y_up.png")
    assert compare_images(y_up, z_up) <= BASELINE_TOLERANCE
    w.set_up_axis("+z")  # the user's pick wins: the turned creature lies on its back
    lying = w.export_screenshot(tmp_path / "lying.png")
    assert compare_images(lying, z_up) > 5 * BASELINE_TOLERANCE
    w.set_up_axis("auto")
    assert w.scene.up == "+y" and w.act_up["auto"].isChecked()

    lion = shared_mesh("lion_deftransfer_reference_5000v.obj")
    if lion is None:
        pytest.skip("the lion is not in ../shared/meshes")
    w.open_mesh(lion, build=False)
    assert w.scene.up == "+y"
    image = w.export_screenshot(tmp_path / "lion.png")
    assert matches_baseline(image, "gui_lion_upright.png") <= BASELINE_TOLERANCE
    assert pv.read(image).dimensions[:2] == SIZE


def test_rebuilding_the_graph_keeps_the_camera(window, qtbot):
    w = window
    w.panel.nodes.setValue(40)
    w.open_mesh(SAMPLE)
    wait_idle(qtbot, w)
    w.plotter.camera.azimuth = 30.0  # the user turned the view
    w.plotter.camera.elevation = 10.0
    before = np.array(w.plotter.camera_position.to_list())
    w.panel.nodes.setValue(50)
    w.build_graph()
    wait_idle(qtbot, w)
    assert w.model.deformer.n_nodes == 50
    after = np.array(w.plotter.camera_position.to_list())
    assert np.allclose(before, after)
