"""The drag proxy and the reduced resolution (``app.gui.proxy``, ``NodeEditor._begin_display``),
end to end: a real window under Xvfb, real mouse events, the proxy forced on by thresholds of 0
(the sample creature is small enough to draw fast, so the window would not choose it)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import edgedeform.app.gui.interaction as interaction
import edgedeform.app.gui.model as gui_model
import numpy as np
import pytest
from edgedeform.app.gui.proxy import build_proxy, decimate, deform_proxy
from edgedeform.app.studies.bench import bumpy_torus
from edgedeform.core.options import GraphOptions
from gui_support import (
    install_dialogs,
    node_display,
    open_editor,
    pickable_nodes,
    wait_idle,
    widget_point,
)
from PySide6.QtCore import QPoint, Qt
from PySide6.QtGui import QImage
from PySide6.QtTest import QTest

pytestmark = pytest.mark.gui

SAMPLE = Path(__file__).resolve().parents[1] / "sample_meshes" / "creature.ply"
NODES = 60


def test_decimate_hits_the_face_budget_and_is_deterministic():
    points, faces = bumpy_torus(20_000)
    a = decimate(points, faces, 2_000)
    b = decimate(points, faces, 2_000)
    assert 1_000 <= len(a[1]) <= 4_000
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert a[1].min() >= 0 and a[1].max() < len(a[0])


@pytest.fixture
def window(qtbot, monkeypatch, tmp_path):
    monkeypatch.setattr(gui_model, "PROXY_MIN_FACES", 0)  # every mesh gets a proxy
    monkeypatch.setattr(interaction, "DRAG_RENDER_BUDGET_MS", 0.0)  # every render is "slow"
    w, _ = open_editor(qtbot, monkeypatch, tmp_path, SAMPLE, nodes=NODES, size=(1000, 700))
    yield w
    w.model.mark_saved()
    w.close()


def brute_force_blend(points, skin_ids, skin_weights, rest, rotations, translations):
    """Eq. 4 vertex by vertex: v' = Σ_i w_i [R_i (v − P_i) + P_i + T_i]."""
    out = np.zeros_like(points)
    for v in range(len(points)):
        for i, w in zip(skin_ids[v], skin_weights[v], strict=True):
            out[v] += w * (rotations[i] @ (points[v] - rest[i]) + rest[i] + translations[i])
    return out


def test_proxy_drag_shows_the_proxy_deformed_and_release_the_exact_mesh(window, qtbot):
    w = window
    model, scene, deformer = w.model, w.scene, w.model.deformer
    proxy = model.proxy
    assert proxy is not None and proxy.n_faces < len(deformer.tri.faces)
    full_size = tuple(w.plotter.ren_win.GetSize())
    node = pickable_nodes(w)[0]
    start = widget_point(w, node_display(w, node))
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 13):
        QTest.mouseMove(w.plotter, start + QPoint(round(60 * i / 12), round(-40 * i / 12)))
        qtbot.wait(15)
    assert model.dragging and len(w.editor.frame_log) >= 3
    # Drawn: the proxy instead of the surface, at half the pixels after two slow renders.
    assert scene.showing_proxy and scene.proxy_actor.GetVisibility()
    assert not scene.surface_actor.GetVisibility()
    assert scene.render_scale == interaction.REDUCED_SCALE
    assert tuple(w.plotter.ren_win.GetSize()) == tuple(-(-s // 2) for s in full_size)
    # ... deformed by the node transforms the solver holds now (the last live frame's).
    rotations, translations = deformer.transforms()
    points, normals = deform_proxy(proxy, deformer.rest_positions, rotations, translations)
    drawn = np.array(scene.proxy_surface.points)
    assert drawn.tobytes() == points.tobytes()
    assert np.array(scene.proxy_surface.point_data["Normals"]).tobytes() == normals.tobytes()
    assert np.abs(drawn - proxy.points).max() > 1e-3 * deformer.tri.bbox_diagonal  # it moved
    np.testing.assert_array_equal(scene.node_points, deformer.rest_positions + translations)
    # Independent reference: Eq. 4 vertex by vertex on some proxy vertices, with the skin rows
    # of the nearest mesh vertex.
    some = np.linspace(0, len(proxy.points) - 1, 25).astype(int)
    full_ids = deformer.skin.node_ids[proxy.source[some]]
    full_weights = deformer.skin.weights[proxy.source[some]]
    expected = brute_force_blend(proxy.points[some], full_ids, full_weights,
                                 deformer.rest_positions, rotations, translations)  # fmt: skip
    np.testing.assert_allclose(
        drawn[some], expected, rtol=0, atol=1e-12 * deformer.tri.bbox_diagonal
    )
    # The drag target maps pointer positions with the widget's pixels, not the smaller window's.
    drag_point = start + QPoint(60, -40)
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       drag_point)  # fmt: skip
    qtbot.wait(20)
    assert not model.dragging and model.undo_label() == "move"
    # Release: the full mesh at full resolution, equal to Deformer.deform() (a cold solve).
    assert not scene.showing_proxy and scene.surface_actor.GetVisibility()
    assert not scene.proxy_actor.GetVisibility()
    assert scene.render_scale == 1 and tuple(w.plotter.ren_win.GetSize()) == full_size
    shown = np.array(scene.surface.points)
    deformed = deformer.deform()
    assert shown.astype(deformed.points.dtype).tobytes() == np.asarray(deformed.points).tobytes()
    np.testing.assert_allclose(shown, deformer.deformed_points(), rtol=0, atol=1e-12)


def test_proxy_skin_rows_are_the_nearest_vertex_rows(window):
    d = window.model.deformer
    proxy = build_proxy(d.tri, d.skin, 3_000)
    # Brute-force nearest welded vertex of a few proxy vertices.
    some = np.linspace(0, len(proxy.points) - 1, 20).astype(int)
    for p in some:
        nearest = int(np.argmin(np.linalg.norm(d.tri.vertices - proxy.points[p], axis=1)))
        source = int(d.tri.vertex_to_user[nearest])
        assert np.array_equal(proxy.skin.node_ids[p], d.skin.node_ids[source])
        assert np.array_equal(proxy.skin.weights[p], d.skin.weights[source])


def test_a_graph_that_would_drag_slowly_is_built_only_when_confirmed(window, monkeypatch):
    from edgedeform.app.gui.builds import SLOW_DRAG_MS, drag_estimate_ms
    from PySide6.QtWidgets import QMessageBox

    w = window
    graph, solver = w.panel.options()
    nodes = next(
        n for n in (500, 1_000, 2_000, 5_000, 20_000) if drag_estimate_ms(n) > SLOW_DRAG_MS
    )
    assert drag_estimate_ms(GraphOptions().nodes) <= SLOW_DRAG_MS  # the default: no warning
    asked: list[str] = []

    def answer_no(parent, title, text, *args, **kwargs):
        asked.append(text)
        return QMessageBox.StandardButton.No

    monkeypatch.setattr(QMessageBox, "question", answer_no)
    before = w.model.deformer
    w.build_graph((replace(graph, nodes=nodes), solver))
    assert w.task is None and w.model.deformer is before
    assert len(asked) == 1 and f"{nodes:,} nodes" in asked[0] and "frames per second" in asked[0]


def test_the_8k_creature_drags_through_the_proxy_on_a_slow_renderer(qtbot, monkeypatch, tmp_path):
    """Issue 22, item 13: the fastest path serves every size. With the window's own thresholds
    (none forced), the sample creature (16k triangles) has a drag proxy, a drag draws it
    whenever the full mesh's renders were over the budget (always so under llvmpipe here), and
    the release shows the full mesh equal to ``Deformer.deform()``."""
    from edgedeform.app.gui.proxy import PROXY_FACES
    from edgedeform.app.gui.state import STATE_DIR_ENV
    from edgedeform.app.gui.window import MainWindow

    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    install_dialogs(monkeypatch)
    w = MainWindow(live_mode="sync")
    qtbot.addWidget(w)
    w.show()  # the default size, as a user gets it
    qtbot.waitExposed(w)
    w.panel.nodes.setValue(NODES)
    assert w.open_mesh(SAMPLE)
    wait_idle(qtbot, w)
    model, scene, deformer = w.model, w.scene, w.model.deformer
    proxy = model.proxy
    assert proxy is not None, "the 8k creature has no drag proxy"
    assert proxy.n_faces <= 1.25 * PROXY_FACES < len(deformer.tri.faces)
    w.editor.show_exact()  # full-resolution renders: what the drag's choice looks at
    w.editor.show_exact()
    slow = min(w.editor.exact_render_ms) > interaction.DRAG_RENDER_BUDGET_MS
    node = pickable_nodes(w)[0]
    start = widget_point(w, node_display(w, node))
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 11):
        QTest.mouseMove(w.plotter, start + QPoint(round(50 * i / 10), round(-40 * i / 10)))
        qtbot.wait(15)
    assert model.dragging and w.editor.frame_log
    assert all(f["proxy"] == slow for f in w.editor.frame_log)
    assert scene.showing_proxy == slow and scene.surface_actor.GetVisibility() != slow
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       start + QPoint(50, -40))  # fmt: skip
    qtbot.wait(20)
    assert not model.dragging and model.undo_label() == "move"
    assert not scene.showing_proxy and scene.surface_actor.GetVisibility()
    shown = np.array(scene.surface.points)
    deformed = deformer.deform()
    assert shown.astype(deformed.points.dtype).tobytes() == np.asarray(deformed.points).tobytes()
    print(f"full renders {list(w.editor.exact_render_ms)} ms, proxy drawn: {slow}")
    w.model.mark_saved()
    w.close()


def test_a_slow_frame_is_not_a_rest_and_a_rest_settles_the_drag(window, qtbot):
    """The rested frame (``LiveDrag``, issue 22 item 10) comes once the pointer rests, never
    between the moves of a drag on a slow renderer: frames that take 250 ms to draw, each next
    move 200 ms after the last frame (longer than ``SETTLE_MS``, shorter than 1.5 frames)."""
    import time

    from edgedeform.app.gui.live import SETTLE_MS

    w = window
    settled = []

    def slow_draw(frame) -> None:
        settled.append(frame.settled)
        time.sleep(0.25)

    w.live.frame_ready.connect(slow_draw)
    start = widget_point(w, node_display(w, pickable_nodes(w)[0]))
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 7):
        drawn = len(settled)
        QTest.mouseMove(w.plotter, start + QPoint(8 * i, -6 * i))
        qtbot.waitUntil(lambda d=drawn: len(settled) > d, timeout=5000)
        qtbot.wait(200)
    assert 200 > SETTLE_MS and len(settled) >= 6 and not any(settled)
    qtbot.waitUntil(lambda: bool(settled) and settled[-1], timeout=5000)  # the pointer rests
    assert w.live.settled and settled.count(True) == 1
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       start + QPoint(48, -36))  # fmt: skip
    qtbot.wait(20)
    assert not w.model.dragging and w.model.undo_label() == "move"
    w.live.frame_ready.disconnect(slow_draw)


def proxy_resolution(tri, target_faces: int) -> float:
    """The proxy's resolution: the diagonal of a clustering cell (``decimate``'s side √3), how
    far a proxy vertex may sit from the surface points it stands for."""
    from edgedeform.app.gui.proxy import FACES_PER_AREA

    corners = tri.vertices[tri.faces]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                         corners[:, 2] - corners[:, 0]), axis=1).sum()  # fmt: skip
    return float(np.sqrt(area * FACES_PER_AREA / target_faces) * np.sqrt(3.0))


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Degrees of the best-fit rotation taking the point set a (n, 3) onto b (Kabsch)."""
    u, _, vt = np.linalg.svd((a - a.mean(axis=0)).T @ (b - b.mean(axis=0)))
    d = np.sign(np.linalg.det(u @ vt))
    rotation = (u @ np.diag([1.0, 1.0, d]) @ vt).T
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0))))


# "farthest" was the default key points when issue 22 was filed (and is a choice of the panel).
@pytest.mark.parametrize("sampling", ["default", "farthest"])
def test_the_released_horse_is_what_the_proxy_drag_showed(qtbot, monkeypatch, tmp_path, sampling):
    """Issue 22, item 10: the 48k horse, its four hooves held by one node each, the head
    dragged up through the proxy with real mouse events; after the pointer rested, the last
    drag frame is what the release shows: the proxy under the released transforms is where it
    was drawn, no hoof turned (best-fit rotation of each held node's part of the proxy), and
    the released full mesh has the proxy's source vertices within the proxy's resolution,
    everywhere. Before the rested frame was solved cold (and kept by a release where the
    pointer rested), the farthest graph's cold release solve stopped at the iteration limit with
    the hoof of node 118 turned by 40 degrees from the last drag frame (3.6 % of the diagonal,
    over the 2.3 % resolution); the default graph's release differed by the warm frames' lag."""
    from edgedeform.app.gui.proxy import PROXY_FACES
    from edgedeform.app.gui.state import STATE_DIR_ENV
    from edgedeform.app.gui.window import MainWindow
    from edgedeform.app.paths import shared_mesh
    from edgedeform.app.studies.bench import HORSE, drag_constraints
    from edgedeform.core.options import SolverOptions

    horse = shared_mesh(HORSE)
    if horse is None:
        pytest.skip(f"{HORSE} is not in ../shared/meshes")
    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    install_dialogs(monkeypatch)
    monkeypatch.setattr(interaction, "DRAG_RENDER_BUDGET_MS", 0.0)  # the proxy on any renderer
    w = MainWindow(live_mode="sync")
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    assert w.open_mesh(horse, build=False)
    graph = GraphOptions() if sampling == "default" else GraphOptions(sampling=sampling)
    w.build_graph((graph, SolverOptions()))
    wait_idle(qtbot, w)
    model, scene, deformer = w.model, w.scene, w.model.deformer
    assert deformer.graph_options.sampling == graph.sampling
    fixed, _ = drag_constraints(deformer.rest_positions)
    model.fix_many([model.node_vertex_id(i) for i in fixed], "hooves")
    w.editor.show_exact()
    width, height = w.plotter.window_size
    free = [n for n in pickable_nodes(w) if n not in fixed]
    node = max(free, key=lambda n: node_display(w, n)[1] if node_display(w, n)[1] < 0.7 * height
               else -1)  # fmt: skip
    start = widget_point(w, node_display(w, node))
    rise = round(0.2 * w.plotter.height())
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 21):
        QTest.mouseMove(w.plotter, start + QPoint(0, -round(rise * i / 20)))
        qtbot.wait(10)
    qtbot.wait(1500)  # the pointer rests: what the user sees before letting go
    assert model.dragging and scene.showing_proxy
    proxy = model.proxy
    shown = np.array(scene.proxy_surface.points)
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       start + QPoint(0, -rise))  # fmt: skip
    qtbot.wait(20)
    assert not model.dragging and not scene.showing_proxy
    released = np.array(scene.surface.points)
    rotations, translations = deformer.transforms()
    again, _ = deform_proxy(proxy, deformer.rest_positions, rotations, translations)
    diagonal = deformer.tri.bbox_diagonal
    owner = proxy.skin.node_ids[np.arange(len(proxy.points)), np.argmax(proxy.skin.weights, 1)]
    turns = {int(f): rotation_angle(shown[owner == f], again[owner == f]) for f in fixed
             if np.count_nonzero(owner == f) >= 4}  # fmt: skip
    moved = np.linalg.norm(released[proxy.source] - proxy.points, axis=1).max()
    deviation = np.linalg.norm(shown - released[proxy.source], axis=1)
    resolution = proxy_resolution(deformer.tri, PROXY_FACES)
    same = np.linalg.norm(shown - again, axis=1).max() / diagonal
    print(f"{sampling}: moved up to {moved / diagonal:.3f}, proxy vs released: max "
          f"{deviation.max() / diagonal:.4f}, resolution {resolution / diagonal:.4f} (of the "
          f"diagonal); the proxy drawn vs under the released transforms {same:.2e}; held "
          f"hooves turned {turns} degrees")  # fmt: skip
    assert moved > 2 * resolution  # a real drag, not one within the tolerance
    assert turns and max(turns.values()) < 0.5
    assert same < 1e-6
    assert deviation.max() <= resolution
    w.model.mark_saved()
    w.close()


def test_a_reduced_resolution_drag_draws_the_nodes_as_sprites_and_the_release_the_spheres(
    qtbot, monkeypatch, tmp_path
):
    """Drag frames at ½ resolution draw each node as one shaded point sprite (the glyph's
    spheres hidden) where the node is drawn, in its state's colour, of the spheres' size on
    screen, and are shown opaque by the view's cheaper blit; the release draws the spheres
    again, and after Undo the picture is the one before the drag to the pixel."""
    from edgedeform.app.gui.scene import STATE_COLORS
    from edgedeform.app.gui.state import STATE_DIR_ENV
    from edgedeform.app.gui.window import MainWindow

    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path / "state"))
    install_dialogs(monkeypatch)
    w = MainWindow(live_mode="sync")
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    w.panel.nodes.setValue(NODES)
    assert w.open_mesh(SAMPLE)
    wait_idle(qtbot, w)
    scene = w.scene
    before = w.plotter.screenshot(return_img=True)
    w.editor.drag_scale = interaction.REDUCED_SCALE  # as after slow drags of this graph
    node = pickable_nodes(w)[0]
    start = widget_point(w, node_display(w, node))
    QTest.mousePress(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    for i in range(1, 9):
        QTest.mouseMove(w.plotter, start + QPoint(5 * i, -4 * i))
        qtbot.wait(15)
    assert w.model.dragging and scene.render_scale == interaction.REDUCED_SCALE
    sprites = getattr(scene, "sprite_actor", None)
    assert sprites is not None and sprites.GetVisibility() and not scene.node_actor.GetVisibility()
    assert sprites.GetProperty().GetRenderPointsAsSpheres()
    drawn = np.array(sprites.GetMapper().GetInput().GetPoints().GetData())
    np.testing.assert_array_equal(drawn, scene.node_points)  # where the nodes are drawn
    # the sprite's diameter is the median sphere's on screen (render-window pixels)
    camera = scene.renderer.GetActiveCamera()
    centre = np.array(camera.GetFocalPoint())
    look = np.array(camera.GetDirectionOfProjection())
    up = np.array(camera.GetViewUp()) - np.dot(camera.GetViewUp(), look) * look  # on screen
    up /= np.linalg.norm(up)
    on_screen = np.linalg.norm(
        scene.world_to_display(centre + scene.radius * up)[:2] - scene.world_to_display(centre)[:2]
    )  # widget pixels
    expected = 2 * on_screen / scene.render_scale
    assert abs(sprites.GetProperty().GetPointSize() - expected) <= 0.05 * expected + 0.5
    # the dragged node's sprite is drawn in the moved colour
    image = w.plotter.screenshot(return_img=True)
    x, y = scene.world_to_display(scene.node_points[node])[:2] / scene.render_scale
    pixel = image[image.shape[0] - 1 - int(round(y)), int(round(x))].astype(float)
    colours = STATE_COLORS.astype(float)
    hues = colours / colours.max(axis=1, keepdims=True)
    nearest = int(np.argmin(np.linalg.norm(hues - pixel / max(pixel.max(), 1.0), axis=1)))
    assert nearest == 2, pixel  # moved
    # the view's cheaper blit (app.gui.view) leaves it opaque: every pixel has alpha 1
    grabbed = w.plotter.grabFramebuffer().convertToFormat(QImage.Format.Format_ARGB32)
    argb = np.frombuffer(grabbed.constBits(), np.uint8).reshape(grabbed.height(), -1)
    alpha = argb[:, : 4 * grabbed.width()].reshape(grabbed.height(), grabbed.width(), 4)[..., 3]
    assert w.plotter.reduced and alpha.min() == 255
    QTest.mouseRelease(w.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       start + QPoint(40, -32))  # fmt: skip
    qtbot.wait(20)
    assert not w.model.dragging and scene.render_scale == 1 and not w.plotter.reduced
    assert scene.node_actor.GetVisibility() and not sprites.GetVisibility()
    w.undo()
    qtbot.wait(20)
    after = w.plotter.screenshot(return_img=True)
    assert after.shape == before.shape and np.array_equal(after, before)
    w.model.mark_saved()
    w.close()
