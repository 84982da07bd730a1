"""Shared fixtures: small meshes made here, and the real meshes of ../shared/meshes."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from edgedeform.app.paths import REPO, SHARED_MESHES
from edgedeform.app.views import IMAGE_TOLERANCE

pv.OFF_SCREEN = True

BASELINES = Path(__file__).resolve().parent / "baselines"
FAILED_DIR = REPO / "out" / "failed_images"
BASELINE_TOLERANCE = IMAGE_TOLERANCE  # app.render.compare_images error allowed at 800 x 600


def baseline_error(image: Path, name: str) -> float:
    """Image error of ``image`` against ``tests/baselines/NAME``; the image is kept in
    ``out/failed_images`` when it is over the tolerance. ``EDGEDEFORM_RESET_BASELINES=1``
    rewrites the baseline. A missing baseline fails the test, everywhere (a test that makes its
    own reference would pass whatever it draws); the image is kept in ``out/failed_images``."""
    from edgedeform.app.render import compare_images

    baseline = BASELINES / name
    if os.environ.get("EDGEDEFORM_RESET_BASELINES") == "1":
        BASELINES.mkdir(exist_ok=True)
        shutil.copyfile(image, baseline)
    elif not baseline.exists():
        FAILED_DIR.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(image, FAILED_DIR / name)
        pytest.fail(
            f"baseline {baseline} is missing: the image is in {FAILED_DIR / name}; look at it "
            "and, if it is right, make the baseline with EDGEDEFORM_RESET_BASELINES=1"
        )
    error = compare_images(image, baseline)
    if error > BASELINE_TOLERANCE:
        FAILED_DIR.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(image, FAILED_DIR / name)
    return error


def default_signals() -> None:
    """``preexec_fn`` for a child that a test signals: SIGINT, SIGTERM and SIGHUP back to their
    defaults, so the child's handlers take them even when the test run itself was started with
    them ignored (``nohup`` ignores SIGHUP; ``trap '' INT`` and many CI runners SIGINT), which
    children inherit and the CLI and the editor rightly leave ignored."""
    for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(number, signal.SIG_DFL)


def as_under_nohup() -> None:
    """``preexec_fn``: the signals' defaults, then what ``nohup`` does before it runs a command
    (SIGHUP ignored)."""
    default_signals()
    signal.signal(signal.SIGHUP, signal.SIG_IGN)


@pytest.fixture(scope="session", autouse=True)
def _own_state_dir(tmp_path_factory):
    """The GUI's state folder (recovery file, recent files) in the test run's temporary folder,
    for every test and every process it starts: no test reads or writes ``~/.cache``, so an
    empty or unwritable HOME changes nothing and the user's own recovery file is never touched."""
    from edgedeform.app.gui.state import STATE_DIR_ENV

    previous = os.environ.get(STATE_DIR_ENV)
    os.environ[STATE_DIR_ENV] = str(tmp_path_factory.mktemp("gui-state"))
    yield
    if previous is None:
        os.environ.pop(STATE_DIR_ENV, None)
    else:
        os.environ[STATE_DIR_ENV] = previous


@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler (KeyboardInterrupt) for a test that sends itself SIGINT,
    whatever disposition the test run inherited; the inherited one is restored afterwards."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def leftovers(folder: Path) -> list[str]:
    """Names of hidden files in ``folder``: temporaries a failed write must not leave."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def one_line_error(status: int, capfd, pattern: str, *unwritten: Path,
                   max_length: int | None = 420) -> str:  # fmt: skip
    """Assert a user's error: exit status 2, one line ``edgedeform: error: …`` on stderr, no
    traceback, containing one of the ``|``-separated ``pattern`` s; none of ``unwritten`` exists
    (nor a temporary file of it); the line is at most ``max_length`` characters. Returns it."""
    err = capfd.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and lines[0].startswith("edgedeform: error: "), err
    assert "Traceback" not in err
    assert any(p in lines[0] for p in pattern.split("|")), lines[0]
    if max_length is not None:
        assert len(lines[0]) <= max_length, lines[0]
    for path in unwritten:
        assert not path.exists()
        assert not list(path.parent.glob(f".{path.stem}*")), "a temporary file was left"
    return lines[0]


def graph_refuses(tmp_path: Path, capfd, path: Path, pattern: str, **kwargs) -> str:
    """``edgedeform graph PATH`` (in this process) refuses ``path`` with one line matching
    ``pattern`` and writes nothing."""
    from edgedeform.app.cli import main

    out = tmp_path / "g.vtp"
    status = main(["graph", str(path), "--nodes", "4", "-o", str(out)])
    line = one_line_error(status, capfd, pattern, **kwargs)
    assert not out.exists() and leftovers(tmp_path) == []
    return line


def edgedeform(
    *args: object, cwd: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Run the CLI in a real process (``python -m edgedeform.app.cli ARGS``), capture output."""
    environment = dict(os.environ, **(env or {}))
    return subprocess.run(
        [sys.executable, "-m", "edgedeform.app.cli", *map(str, args)],
        capture_output=True, text=True, cwd=cwd, env=environment, timeout=600,
    )  # fmt: skip


def sphere_session(
    folder: Path, subdivisions: int, nodes: int, n_fixed: int, moved_node: int, factor: float
):
    """A bumpy sphere written to ``folder`` and a saved session on it: its first ``n_fixed``
    key points fixed, key point ``moved_node`` moved to ``factor`` times its rest position.

    Returns (mesh path, session path, the Deformer the session was made from).
    """
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.output import write_mesh
    from edgedeform.core.session import save_session, session_from_deformer

    mesh_path = write_mesh(bumpy_sphere(subdivisions), folder / "sphere.ply")
    d = Deformer(read_mesh(mesh_path), nodes=nodes)
    d.fix(d.node_vertex_ids[:n_fixed])
    d.move({int(d.node_vertex_ids[moved_node]): d.rest_positions[moved_node] * factor})
    session_path = save_session(session_from_deformer(d, mesh_path), folder / "session.json")
    return mesh_path, session_path, d


def shared_mesh(name: str) -> Path:
    """Path of a mesh in ../shared/meshes; skips the test cleanly when it is absent."""
    path = SHARED_MESHES / name
    if not path.is_file():
        pytest.skip(f"{path} is not available")
    return path


def icosphere(subdivisions: int = 2, radius: float = 1.0) -> pv.PolyData:
    return pv.Icosphere(radius=radius, nsub=subdivisions)


def bumpy_sphere(subdivisions: int = 2, seed: int = 0) -> pv.PolyData:
    """A sphere with deterministic radial noise: no two collapse costs tie by symmetry."""
    mesh = icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    points = np.asarray(mesh.points) * (1.0 + 0.05 * rng.standard_normal((mesh.n_points, 1)))
    return pv.PolyData.from_regular_faces(points, np.asarray(mesh.regular_faces))


def bumpy_grid(n: int = 14, seed: int = 1, holes: bool = False) -> pv.PolyData:
    """An open height-field surface (one boundary loop), optionally with two square holes."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    zs = 0.05 * rng.standard_normal(xs.shape)
    points = np.column_stack([xs.ravel(), ys.ravel(), zs.ravel()])
    idx = np.arange(n * n).reshape(n, n)
    quads = []
    for i in range(n - 1):
        for j in range(n - 1):
            if holes and ((3 <= i <= 4 and 3 <= j <= 4) or (8 <= i <= 9 and 8 <= j <= 9)):
                continue
            quads.append((idx[i, j], idx[i + 1, j], idx[i + 1, j + 1]))
            quads.append((idx[i, j], idx[i + 1, j + 1], idx[i, j + 1]))
    mesh = pv.PolyData.from_regular_faces(points, np.array(quads))
    return mesh.clean() if holes else mesh


def two_spheres() -> pv.PolyData:
    a = bumpy_sphere(2, seed=3)
    b = bumpy_sphere(2, seed=4).translate((3.0, 0.0, 0.0))
    return a.merge(b, merge_points=False)


@pytest.fixture
def bar_mesh() -> pv.PolyData:
    """A closed box-shaped bar, long along x (the classic bending test), ~1,500 points."""
    bar = pv.Box(bounds=(0, 4, 0, 1, 0, 1), level=12, quads=False).clean().triangulate()
    return bar


def u_bend(gap: float = 0.1, arm: float = 4.0, level: int = 14) -> pv.PolyData:
    """A 1 × 1 bar bent into a U whose two arms run parallel, ``gap`` apart.

    The arms are close in space but far apart along the surface: the test case for
    connectivity-aware blending. Arm 1 lies at y > 0, arm 2 at y < 0, both towards −x… +x.
    """
    radius = 0.5 + gap / 2
    length = 2 * arm + np.pi * radius
    box = pv.Box(bounds=(0, length, -0.5, 0.5, -0.5, 0.5), level=level, quads=False)
    box = box.clean().triangulate()
    u, y, z = np.asarray(box.points, dtype=float).T
    phi = np.clip((u - arm) / radius, 0, np.pi)
    centre = np.column_stack([-radius * np.sin(phi), radius * np.cos(phi)])
    normal = np.column_stack([-np.sin(phi), np.cos(phi)])
    centre[u < arm] = np.column_stack([arm - u[u < arm], np.full((u < arm).sum(), radius)])
    beyond = u > arm + np.pi * radius
    centre[beyond] = np.column_stack(
        [u[beyond] - arm - np.pi * radius, np.full(beyond.sum(), -radius)]
    )
    xy = centre + y[:, None] * normal
    points = np.column_stack([xy, z])
    return pv.PolyData.from_regular_faces(points, np.asarray(box.regular_faces))
