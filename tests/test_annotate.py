"""``edgedeform render --annotate`` and the demo's picture: ghost, handle markers and legend in
their colours (real process, real off-screen render)."""

from __future__ import annotations

import numpy as np
import pyvista as pv
from conftest import edgedeform
from conftest import sphere_session as make_sphere_session
from edgedeform.app.annotate import FIXED_COLOR, MOVED_COLOR


def has_colour(image: np.ndarray, rgb, tolerance: int = 40, count: int = 20) -> bool:
    target = np.round(np.asarray(rgb) * 255.0)
    close = np.abs(image[..., :3].astype(int) - target).max(axis=-1) <= tolerance
    return int(close.sum()) >= count


def test_render_annotate_shows_the_handles_and_refuses_a_plain_mesh(tmp_path):
    mesh_path, session_path, _ = make_sphere_session(tmp_path, 3, 40, 4, 30, 2.0)
    plain, marked = tmp_path / "plain.png", tmp_path / "marked.png"
    assert edgedeform("render", session_path, "-o", plain).returncode == 0
    result = edgedeform("render", session_path, "-o", marked, "--annotate")
    assert result.returncode == 0, result.stderr
    image = pv.read(marked).active_scalars.reshape(600, 800, -1)
    plain_image = pv.read(plain).active_scalars.reshape(600, 800, -1)
    for colour in (FIXED_COLOR, MOVED_COLOR):  # the start of the move is inside the result here
        assert has_colour(image, colour) and not has_colour(plain_image, colour)
    refused = edgedeform("render", mesh_path, "-o", tmp_path / "x.png", "--annotate")
    assert refused.returncode == 2 and "--annotate needs a SESSION" in refused.stderr
    assert not (tmp_path / "x.png").exists()
