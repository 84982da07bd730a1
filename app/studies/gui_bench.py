"""``edgedeform bench --gui``: frame time of the editor while dragging, per mesh size (issue 11).

For each mesh the real main window (default size, ``live_mode="sync"``) opens the mesh from a
file, builds its graph with the default settings, fixes the four lowest nodes (the
``app.studies.bench.drag_constraints`` choice) and drags the node highest on screen through real
Qt mouse events (``QTest`` press, ``DRAG_STEPS`` moves, release) upwards by ``DRAG_FRACTION``
of the view height. After every move the event loop runs until the frame for it is drawn and
painted, so a frame's wall time is everything a user waits for: solve, blend, upload, render
and Qt's paint. The first ``WARM_UP_FRAMES`` frames (shader compilation, the choice of proxy and
resolution) are not timed.

Reported per mesh (medians over the drag frames):

``solve_ms`` / ``blend_ms`` / ``upload_ms`` / ``draw_ms``
    warm-started Gauss–Newton, blending of points and normals (of the proxy when one is drawn),
    writing them into VTK, and VTK's render call;
``frame_ms`` and ``fps``
    wall time per drawn frame over the whole drag, and its inverse;
``render_only_ms``
    the same drawn geometry (same proxy, same resolution, same actors) rendered and painted
    again in the same way with nothing changed: what drawing alone costs;
``overhead_ms``
    ``frame_ms − render_only_ms``: our own work per frame (solve, blend, upload, picking);
``full_render_ms``
    the full mesh at full resolution (the exact frame after a discrete change), for comparison;
``release_full``
    the frame after the release shows the full mesh at full resolution.

Meshes: the sample creature (8k vertices), a generated bumpy torus of the 36k bunny's size
(35,947 vertices; the bunny itself is not among ``../shared/meshes``), the paper's horse
(48,485) and the horse after two Loop subdivisions (775,730), as far as ``../shared/meshes``
has them (``--quick``: creature and horse only).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.app.paths import SAMPLES

DRAG_STEPS = 40
WARM_UP_FRAMES = 5  # drag frames before the timing starts
DRAG_FRACTION = 0.25  # of the view height, upwards
RENDER_ONLY_REPEATS = 10
FRAME_TIMEOUT_S = 30.0
XVFB_SCREEN = "1920x1080x24"
GUI_BENCH_ENV = "EDGEDEFORM_GUI_BENCH_XVFB"  # set inside the xvfb-run child (no second wrap)
TARGETS = {"fps_horse": 15.0, "fps_bunny": 15.0, "fps_1m": 10.0, "overhead_ms": 15.0,
           "fps_every": 24.0}  # issue 22: every mesh of the table, the 8k creature included

Echo = Callable[[str], None]


def needs_display() -> bool:
    """True on an X11-style system with no display to open windows on."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return False
    return not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY")


def rerun_under_xvfb(argv: list[str]) -> int:
    """Run ``python -m edgedeform.app.cli argv`` under ``xvfb-run`` (a private virtual X
    server); its exit status. EdgeDeformError-free: a missing xvfb-run is reported as exit 2
    with one sentence."""
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        print("edgedeform: error: no display and no xvfb-run to make one; install xvfb or run "
              "under an X server.", file=sys.stderr)  # fmt: skip
        return 2
    env = dict(os.environ, **{GUI_BENCH_ENV: "1"})
    env.pop("QT_QPA_PLATFORM", None)
    command = [xvfb, "-a", "-s", f"-screen 0 {XVFB_SCREEN}", sys.executable, "-m",
               "edgedeform.app.cli", *argv]  # fmt: skip
    return subprocess.call(command, env=env)


def _meshes(quick: bool, folder: Path) -> list[tuple[str, Path]]:
    """(name, file) of the benchmark meshes that exist here."""
    from edgedeform.app.paths import SHARED_MESHES
    from edgedeform.app.studies.bench import HORSE, bumpy_torus, subdivided_horse

    found: list[tuple[str, Path]] = []
    creature = SAMPLES / "creature.ply"
    if creature.is_file():
        found.append(("creature 8k", creature))
    if not quick:
        found.append(("torus 36k", _write_ply(folder / "torus36k.ply", *bumpy_torus(35_947))))
    horse = SHARED_MESHES / HORSE
    if horse.is_file():
        found.append(("horse 48k", horse))
    if not quick:
        loop2 = subdivided_horse(2)
        if loop2 is not None:
            found.append(("horse 2x Loop 776k", _write_ply(folder / "horse_loop2.ply", *loop2[:2])))
        else:
            found.append(("torus 1M", _write_ply(folder / "torus1m.ply", *bumpy_torus(1_000_000))))
    return found


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    import pyvista as pv

    pv.PolyData.from_regular_faces(np.asarray(vertices), np.asarray(faces)).save(str(path))
    return path


def _pump(app, seconds: float = 0.0) -> None:
    end = time.perf_counter() + seconds
    app.processEvents()
    while time.perf_counter() < end:
        app.processEvents()
        time.sleep(0.002)


def _wait(app, condition: Callable[[], bool], timeout_s: float) -> bool:
    end = time.perf_counter() + timeout_s
    while not condition():
        if time.perf_counter() > end:
            return False
        app.processEvents()  # no sleep: a real event loop wakes up at once
    return True


def _dragged_node(window) -> int | None:
    """The pickable free node highest on screen, well inside the view."""
    scene = window.scene
    width, height = (int(v) for v in window.plotter.window_size)
    points = scene.node_points
    display = np.array([scene.world_to_display(p)[:2] for p in points])
    inside = (display[:, 0] > 60) & (display[:, 0] < width - 60) & (display[:, 1] > 60)
    inside &= display[:, 1] < height * (1.0 - DRAG_FRACTION) - 20
    states = window.model.node_states()
    for node in np.argsort(-display[:, 1], kind="stable"):
        if inside[node] and states[node] == 0:
            x, y = (int(round(c)) for c in display[node])
            if scene.node_at(x, y) == int(node):
                return int(node)
    return None


def measure_mesh(app, window, name: str, path: Path, echo: Echo) -> dict[str, Any]:
    """Open, build, constrain and drag one mesh in ``window``; the row of the module docstring."""
    from edgedeform.app.studies.bench import drag_constraints
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    start = time.perf_counter()
    window.open_mesh(path, build=False)
    window.build_graph()
    if not _wait(app, lambda: window.task is None, 600.0):
        raise RuntimeError(f"{name}: the graph build did not finish")
    build_s = time.perf_counter() - start
    model, editor, scene = window.model, window.editor, window.scene
    deformer = model.deformer
    fixed, _ = drag_constraints(deformer.rest_positions)
    model.fix_many([model.node_vertex_id(i) for i in fixed], "bench")
    for _ in range(2):  # warm exact renders: the proxy decision looks at these
        editor.show_exact()
        _pump(app, 0.05)
    node = _dragged_node(window)
    if node is None:
        raise RuntimeError(f"{name}: no pickable node to drag")
    plotter = window.plotter
    x, y = (int(round(c)) for c in scene.world_to_display(scene.node_points[node])[:2])
    scale = plotter.devicePixelRatioF()
    height = plotter.height()

    def widget(px: float, py: float) -> QPoint:
        return QPoint(int(round(px / scale)), int(round(height - 1 - py / scale)))

    editor.frame_log.clear()
    rise = DRAG_FRACTION * plotter.window_size[1]
    press = widget(x, y)
    QTest.mousePress(plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, press)
    _pump(app)
    for step in range(1, DRAG_STEPS + 1):
        point = widget(x, y + rise * step / DRAG_STEPS)
        drawn = len(editor.frame_log)
        QTest.mouseMove(plotter, point)
        if not _wait(app, lambda d=drawn: len(editor.frame_log) > d, FRAME_TIMEOUT_S):
            raise RuntimeError(f"{name}: no frame drawn for a drag move")
        app.processEvents()  # the paint of the frame just rendered
        if step == WARM_UP_FRAMES:  # steady state: shaders compiled, proxy and scale chosen
            drag_start = time.perf_counter()
            first_frames = len(editor.frame_log)
    drag_s = time.perf_counter() - drag_start
    frames = list(editor.frame_log)[first_frames:]
    drawn_proxy = bool(frames and frames[-1]["proxy"])
    drawn_scale = scene.render_scale
    drawn_vertices = frames[-1]["vertices"] if frames else 0
    # The same geometry again, nothing changed: render + paint only.
    repeats = []
    for _ in range(RENDER_ONLY_REPEATS):
        t0 = time.perf_counter()
        editor.render()
        app.processEvents()
        repeats.append((time.perf_counter() - t0) * 1e3)
    QTest.mouseRelease(plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                       widget(x, y + rise))  # fmt: skip
    _pump(app, 0.05)
    release_full = (not scene.showing_proxy) and scene.render_scale == 1 and not model.dragging

    def median(field: str) -> float:
        return float(np.median([f[field] for f in frames])) if frames else float("nan")

    frame_ms = drag_s / max(len(frames), 1) * 1e3
    render_only = float(np.median(repeats))
    row = {
        "mesh": name,
        "vertices": int(model.mesh.n_points),
        "faces": int(model.mesh.n_cells),
        "nodes": int(deformer.n_nodes),
        "window": [int(v) for v in plotter.window_size],
        "build_s": round(build_s, 2),
        "frames": len(frames),
        "fps": round(1e3 / frame_ms, 1),
        "frame_ms": round(frame_ms, 1),
        "solve_ms": round(median("solve_ms"), 2),
        "blend_ms": round(median("blend_ms") + median("normals_ms"), 2),
        "upload_ms": round(median("upload_ms"), 2),
        "draw_ms": round(median("render_ms"), 1),
        "render_only_ms": round(render_only, 1),
        "overhead_ms": round(frame_ms - render_only, 1),
        "full_render_ms": round(min(editor.exact_render_ms), 1),
        "proxy": drawn_proxy,
        "drawn_vertices": int(drawn_vertices),
        "render_scale": int(drawn_scale),
        "release_full": bool(release_full),
    }
    echo(f"  {name}: {row['fps']} fps, frame {row['frame_ms']} ms, render-only "
         f"{row['render_only_ms']} ms, overhead {row['overhead_ms']} ms")  # fmt: skip
    return row


def run_gui_benchmark(quick: bool = False, echo: Echo = print) -> list[dict[str, Any]]:
    """Every mesh of the module docstring in one window; the rows (JSON-ready)."""
    from edgedeform.app.gui.main import check_display, preload_before_qt

    check_display()
    preload_before_qt()
    from edgedeform.app.gui.state import STATE_DIR_ENV
    from edgedeform.app.gui.window import MainWindow
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(["edgedeform-bench"])
    with tempfile.TemporaryDirectory(prefix="edgedeform-gui-bench-") as folder:
        state = Path(folder) / "state"
        os.environ.setdefault(STATE_DIR_ENV, str(state))
        meshes = _meshes(quick, Path(folder))
        window = MainWindow(live_mode="sync", recovery_file=state / "recovery.json")
        window.show()
        _pump(app, 0.5)
        rows = []
        try:
            for name, path in meshes:
                echo(f"gui: {name} …")
                rows.append(measure_mesh(app, window, name, path, echo))
                window.model.mark_saved()  # the bench's edits: nothing to ask about
        finally:
            window.model.mark_saved()
            window.close()
            _pump(app, 0.1)
    return rows


def gui_verdicts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Issue 11's targets as met or missed."""
    out = []

    def add(name: str, value: float | None, target: float, at_least: bool) -> None:
        if value is None:
            return
        met = value >= target if at_least else value <= target
        out.append({"target": name, "value": value, "goal": target, "met": bool(met)})

    by = {r["mesh"]: r for r in rows}
    horse = by.get("horse 48k")
    bunny = by.get("torus 36k")
    big = next((r for r in rows if r["vertices"] >= 700_000), None)
    add("fps, horse 48k", horse and horse["fps"], TARGETS["fps_horse"], True)
    add("fps, 36k mesh", bunny and bunny["fps"], TARGETS["fps_bunny"], True)
    add("fps, 776k-1M mesh", big and big["fps"], TARGETS["fps_1m"], True)
    for r in rows:
        add(f"overhead ms, {r['mesh']}", r["overhead_ms"], TARGETS["overhead_ms"], False)
    for r in rows:
        add(f"fps, {r['mesh']} (every mesh)", r["fps"], TARGETS["fps_every"], True)
    return out


def format_gui_report(rows: list[dict[str, Any]]) -> str:
    """The frame-time table and the targets."""
    from edgedeform.app.studies.bench import columns

    lines = ["GUI drag frame time (real Qt events, default window, medians per frame)"]
    header = ["mesh", "vertices", "drawn", "scale", "solve ms", "blend ms", "upload ms",
              "draw ms", "frame ms", "fps", "render-only ms", "overhead ms",
              "full render ms"]  # fmt: skip
    body = []
    for r in rows:
        drawn = f"{r['drawn_vertices']:,}" + (" proxy" if r["proxy"] else "")
        body.append([
            r["mesh"], f"{r['vertices']:,}", drawn, f"1/{r['render_scale']}",
            f"{r['solve_ms']:.1f}", f"{r['blend_ms']:.1f}", f"{r['upload_ms']:.1f}",
            f"{r['draw_ms']:.0f}", f"{r['frame_ms']:.0f}", f"{r['fps']:.1f}",
            f"{r['render_only_ms']:.0f}", f"{r['overhead_ms']:.1f}", f"{r['full_render_ms']:.0f}",
        ])  # fmt: skip
    lines += columns(header, body)
    lines.append("")
    for v in gui_verdicts(rows):
        lines.append(f"{'met   ' if v['met'] else 'MISSED'} {v['target']}: {v['value']} "
                     f"(goal {'≥' if 'fps' in v['target'] else '≤'} {v['goal']})")  # fmt: skip
    return "\n".join(lines)
