"""``edgedeform deform --displacement``: point data for ParaView, through real files and a real
process; the input's own point data travel along."""

from __future__ import annotations

import numpy as np
import pyvista as pv
from conftest import bumpy_sphere, edgedeform


def vtp_session(folder):
    """A bumpy sphere as VTP with a "temperature" point array, and a session bending it."""
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.output import write_mesh
    from edgedeform.core.session import save_session, session_from_deformer

    mesh = bumpy_sphere(3)
    mesh.point_data["temperature"] = np.asarray(mesh.points)[:, 2] * 10.0 + 20.0
    mesh_path = write_mesh(mesh, folder / "sphere.vtp")
    d = Deformer(read_mesh(mesh_path), nodes=30)
    d.fix(d.node_vertex_ids[:4])
    d.move({int(d.node_vertex_ids[20]): d.rest_positions[20] * 1.4})
    return mesh_path, save_session(session_from_deformer(d, mesh_path), folder / "session.json")


def test_displacement_round_trip_through_vtp_and_vtk(tmp_path):
    mesh_path, session_path = vtp_session(tmp_path)
    rest = pv.read(mesh_path)
    for suffix in (".vtp", ".vtk"):
        out = tmp_path / f"out{suffix}"
        result = edgedeform("deform", session_path, "-o", out, "--displacement")
        assert result.returncode == 0, result.stderr
        got = pv.read(out)
        u = np.asarray(got.point_data["displacement"])
        assert u.shape == (rest.n_points, 3)
        moved = np.asarray(got.points, float) - np.asarray(rest.points, float)
        np.testing.assert_allclose(u, moved, atol=1e-6)
        np.testing.assert_allclose(got.point_data["displacement_magnitude"],
                                   np.linalg.norm(u, axis=1))  # fmt: skip
        assert np.linalg.norm(u, axis=1).max() > 0.1  # something moved
        np.testing.assert_array_equal(got.point_data["temperature"], rest.point_data["temperature"])
    plain = tmp_path / "plain.vtp"
    assert edgedeform("deform", session_path, "-o", plain).returncode == 0
    assert "displacement" not in pv.read(plain).point_data


def test_displacement_refuses_formats_without_point_data(tmp_path):
    _, session_path = vtp_session(tmp_path)
    out = tmp_path / "out.ply"
    result = edgedeform("deform", session_path, "-o", out, "--displacement")
    assert result.returncode == 2
    assert result.stderr.strip().startswith("edgedeform: error: --displacement needs a .vtp")
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()
