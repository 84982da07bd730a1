"""core.distortion: the per-vertex ARAP energy against analytic cases and a brute-force loop."""

from __future__ import annotations

import numpy as np
import pyvista as pv
from edgedeform.core.distortion import VertexDistortion, arap_energy
from edgedeform.core.intake import prepare_mesh
from edgedeform.core.meshops import unique_edges
from scipy.spatial.transform import Rotation


def sphere() -> tuple[np.ndarray, np.ndarray]:
    mesh = pv.Sphere(theta_resolution=10, phi_resolution=8)
    return np.asarray(mesh.points, dtype=float), mesh.regular_faces


def brute_force(rest, deformed, faces) -> np.ndarray:
    """a_i vertex by vertex: the 1-ring from the faces, the best rotation by searching SVD."""
    n = len(rest)
    ring = [set() for _ in range(n)]
    for a, b, c in faces:
        for i, j in ((a, b), (b, c), (c, a)):
            ring[i].add(j)
            ring[j].add(i)
    out = np.zeros(n)
    for i in range(n):
        e = np.array([rest[j] - rest[i] for j in sorted(ring[i])])
        e2 = np.array([deformed[j] - deformed[i] for j in sorted(ring[i])])
        u, _, vt = np.linalg.svd(e.T @ e2)
        r = vt.T @ np.diag([1, 1, np.linalg.det(vt.T @ u.T)]) @ u.T
        out[i] = np.sqrt(((e2 - e @ r.T) ** 2).sum() / (e**2).sum())
    return out


def test_rigid_motion_is_zero_and_uniform_scale_is_its_excess():
    points, faces = sphere()
    edges = unique_edges(faces)
    turned = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).apply(points) + [1.0, -2.0, 0.5]
    assert np.abs(arap_energy(points, turned, edges)).max() < 1e-12
    assert np.allclose(arap_energy(points, 1.3 * turned, edges), 0.3)


def test_matches_a_brute_force_loop_on_a_bent_mesh():
    points, faces = sphere()
    bent = points.copy()
    bent[:, 2] += 0.4 * points[:, 0] ** 2 + 0.1 * np.sin(3 * points[:, 1])
    expected = brute_force(points, bent, faces)
    assert expected.max() > 0.05  # the case is not trivial
    assert np.allclose(arap_energy(points, bent, unique_edges(faces)), expected, atol=1e-12)


def test_user_points_with_a_seam_and_an_unused_point():
    """A mesh whose seam points are duplicated (as STL files are) gets the welded mesh's a_i at
    both copies, and a point no face uses gets 0."""
    points, faces = sphere()
    bent = points.copy()
    bent[:, 0] *= 1.0 + 0.5 * (points[:, 2] > 0)
    expected = brute_force(points, bent, faces)
    user_points = np.vstack([points, points[faces[0, 0]], [[5.0, 5.0, 5.0]]])
    user_faces = faces.copy()
    user_faces[0, 0] = len(points)  # the first face uses the duplicate
    mesh = pv.PolyData.from_regular_faces(user_points, user_faces)
    tri = prepare_mesh(mesh)
    measure = VertexDistortion(tri.vertices, tri.faces, tri.user_to_vertex)
    user_bent = np.vstack([bent, bent[faces[0, 0]], [[5.0, 5.0, 5.0]]])
    got = measure(user_bent)
    assert np.allclose(got[: len(points)], expected, atol=1e-12)
    assert np.isclose(got[len(points)], expected[faces[0, 0]]) and got[-1] == 0.0
