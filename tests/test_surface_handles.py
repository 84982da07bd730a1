"""Handles at any surface point (barycentric), and a handle's pull independent of how many other
handles there are (``econ="per-handle"``), against brute force and the old mean rule."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere
from edgedeform.core import Deformer
from edgedeform.core.errors import ConstraintError
from edgedeform.core.handles import soft_handles, surface_skin
from edgedeform.core.skin import blend_points, compute_skin
from edgedeform.core.solver import split_transforms
from edgedeform.core.surface import closest_on_triangles, closest_surface_points


def _closest_reference(p, a, b, c):
    """The closest point of one triangle by enumeration: the plane projection if it lies inside,
    else the best of the three clamped edge projections (which include the corners)."""
    n = np.cross(b - a, c - a)
    q = p - np.dot(p - a, n) / np.dot(n, n) * n
    m = np.column_stack([b - a, c - a])
    v, w = np.linalg.lstsq(m, q - a, rcond=None)[0]
    if v >= 0 and w >= 0 and v + w <= 1:
        return a + v * (b - a) + w * (c - a)
    best = None
    for s, e in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - s, e - s) / np.dot(e - s, e - s), 0.0, 1.0)
        x = s + t * (e - s)
        if best is None or np.linalg.norm(p - x) < np.linalg.norm(p - best):
            best = x
    return best


def test_closest_point_of_a_triangle_matches_enumeration():
    rng = np.random.default_rng(3)
    for _ in range(300):
        a, b, c = rng.standard_normal((3, 3))
        p = 2.0 * rng.standard_normal(3)
        bary = closest_on_triangles(p, a[None], b[None], c[None])[0]
        assert bary.min() >= -1e-12 and bary.sum() == pytest.approx(1.0)
        point = bary @ np.array([a, b, c])
        np.testing.assert_allclose(point, _closest_reference(p, a, b, c), atol=1e-9)


def test_closest_surface_points_match_brute_force_over_every_face():
    mesh = bumpy_sphere(2, seed=5)
    vertices = np.asarray(mesh.points, dtype=np.float64)
    faces = np.asarray(mesh.regular_faces)
    rng = np.random.default_rng(7)
    queries = 1.3 * rng.standard_normal((40, 3))
    found = closest_surface_points(vertices, faces, queries)
    for i, p in enumerate(queries):
        brute = min(np.linalg.norm(p - _closest_reference(p, *vertices[f])) for f in faces)
        assert found.distance[i] == pytest.approx(brute, abs=1e-9)
        np.testing.assert_allclose(found.bary[i] @ vertices[found.corners[i]], found.closest[i])


def test_surface_handle_model_is_the_barycentric_blend_of_the_corners():
    """ṽ of a surface point = Σ_t β_t (blended corner t), for random transforms."""
    rng = np.random.default_rng(0)
    nodes = rng.random((20, 3))
    points = rng.random((30, 3))
    skin = compute_skin(points, nodes, k=4, mode="sumner")
    corners = np.array([[0, 1, 2], [5, 9, 11], [3, 4, 29]])
    bary = rng.dirichlet(np.ones(3), size=3)
    entries = surface_skin(corners, bary, points, skin.node_ids, skin.weights)
    model = soft_handles(entries[0], entries[1], entries[2], nodes, 20)
    x = np.tile(np.r_[np.eye(3).ravel(), 0, 0, 0], 20) + 0.2 * rng.standard_normal(240)
    blended = blend_points(points, skin, nodes, *split_transforms(x))
    expected = np.einsum("sk,ska->sa", bary, blended[corners])
    np.testing.assert_allclose(model.jacobian @ x + model.offset, expected.ravel(), atol=1e-12)


@pytest.fixture(scope="module")
def long_bar() -> pv.PolyData:
    """A closed bar 8 × 1 × 1, about 3,750 points (room for a 2,000-vertex held region)."""
    return pv.Box(bounds=(0, 8, 0, 1, 0, 1), level=24, quads=False).clean().triangulate()


def _interior_point(deformer, near) -> np.ndarray:
    """A point inside a triangle close to ``near`` (not at a vertex)."""
    tri = deformer.tri
    centroids = tri.vertices[tri.faces].mean(axis=1)
    face = int(np.argmin(np.linalg.norm(centroids - near, axis=1)))
    return np.array([0.2, 0.3, 0.5]) @ tri.vertices[tri.faces[face]]


def test_a_landmark_on_a_triangle_reaches_its_target_on_the_output_mesh(long_bar):
    d = Deformer(long_bar, nodes=60)
    at = _interior_point(d, (8.0, 0.5, 0.5))
    d.fix(d.node_vertex_ids[np.argsort(d.rest_positions[:, 0])[:6]])
    to = at + (0.0, 0.0, 0.8)
    d.move_points(["tip"], at[None], to[None])
    handle = d.points["tip"]
    assert handle.node == -1 and handle.distance < 1e-12 and (handle.bary < 1).all()
    out = d.deform()
    reached = handle.bary @ np.asarray(out.points, dtype=np.float64)[handle.corners]
    assert np.linalg.norm(reached - to) < 1e-3 * 0.8
    np.testing.assert_allclose(d.point_positions(np.asarray(out.points)), reached[None])


def test_a_landmark_exactly_on_a_key_point_is_held_exactly(long_bar):
    d = Deformer(long_bar, nodes=60)
    node = int(np.argmax(d.rest_positions[:, 0]))
    d.fix(d.node_vertex_ids[np.argsort(d.rest_positions[:, 0])[:6]])
    to = d.rest_positions[node] + (0.0, 0.5, 0.0)
    d.move_points(["k"], d.rest_positions[node][None], to[None])
    assert d.points["k"].node == node
    d.deform()
    np.testing.assert_allclose(d.node_positions()[node], to, atol=1e-12)


def test_a_landmark_far_from_the_surface_is_refused_with_its_label(long_bar):
    d = Deformer(long_bar, nodes=60)
    with pytest.raises(ConstraintError, match=r"'far' is 3 from the surface"):
        d.move_points(["far"], np.array([[4.0, 0.5, 4.0]]), np.array([[4.0, 0.5, 5.0]]))


MOVE = np.array([0.0, 0.0, 0.6])


def _residuals(mesh, econ: str, extra_hold: bool) -> dict[str, float]:
    """Residuals of three moved handles at the +x end of the bar, one of each kind, with a few
    fixed key points at the −x end, and optionally 2,000 more held vertices there."""
    d = Deformer(mesh, nodes=80, econ=econ)
    points = d.tri.points
    order = np.argsort(d.rest_positions[:, 0])
    d.fix(d.node_vertex_ids[order[:4]])
    if extra_hold:
        near_end = np.argsort(np.linalg.norm(points - (0.0, 0.5, 0.5), axis=1))[:2000]
        d.fix([int(v) for v in near_end if not d.is_key_point(int(v))][:2000])
    node = int(order[-1])
    d.move({int(d.node_vertex_ids[node]): d.rest_positions[node] + MOVE})
    # A surface handle as the GUI makes it: a patch of vertices moved rigidly (held softly).
    patch = [int(v) for v in np.argsort(np.linalg.norm(points - (8.0, 0.2, 0.8), axis=1))[:8]
             if not d.is_key_point(int(v))]  # fmt: skip
    d.move({v: points[v] + MOVE for v in patch}, soft=True)
    at = _interior_point(d, (7.6, 1.0, 0.5))
    d.move_points(["landmark"], at[None], (at + MOVE)[None])
    out = np.asarray(d.deform().points, dtype=np.float64)
    return {
        "node": float(np.linalg.norm(d.node_positions()[node] - d.rest_positions[node] - MOVE)),
        "surface": float(np.linalg.norm(out[patch] - points[patch] - MOVE, axis=1).max()),
        "landmark": float(np.linalg.norm(d.point_positions(out)[0] - at - MOVE)),
    }


def test_holding_2000_more_vertices_does_not_weaken_the_moved_handles(long_bar):
    alone = _residuals(long_bar, "per-handle", extra_hold=False)
    held = _residuals(long_bar, "per-handle", extra_hold=True)
    move = float(np.linalg.norm(MOVE))
    for kind in ("node", "surface", "landmark"):
        assert abs(held[kind] - alone[kind]) < 1e-3 * move, (kind, alone, held)


def test_the_mean_rule_is_kept_and_weakens_the_moved_handles(long_bar):
    """``econ="mean"`` (sessions of the first format) is today's rule, so old sessions keep
    their meaning: there the 2,000 held vertices take the pull off the moved soft handles."""
    alone = _residuals(long_bar, "mean", extra_hold=False)
    held = _residuals(long_bar, "mean", extra_hold=True)
    move = float(np.linalg.norm(MOVE))
    assert held["node"] < 1e-12  # a key point is held exactly under either rule
    for kind in ("surface", "landmark"):
        assert held[kind] - alone[kind] > 1e-2 * move, (kind, alone, held)


def test_mean_and_per_handle_agree_for_one_handle(long_bar):
    """With one soft handle the sum is the mean: the two rules give the same bytes."""
    results = []
    for econ in ("mean", "per-handle"):
        d = Deformer(long_bar, nodes=40, econ=econ)
        d.fix(d.node_vertex_ids[np.argsort(d.rest_positions[:, 0])[:4]])
        at = _interior_point(d, (8.0, 0.5, 0.5))
        d.move_points(["a"], at[None], (at + MOVE)[None])
        results.append(np.asarray(d.deform().points).tobytes())
    assert results[0] == results[1]


def test_points_and_vertices_combine_in_one_handle_set():
    """A session's soft vertices and landmarks solve together, in a fixed order: the same
    constraints given in any order give the same bytes."""
    mesh = bumpy_sphere(3, seed=2)
    outputs = set()
    for order in itertools.permutations(range(2)):
        d = Deformer(mesh, nodes=50)
        steps = [lambda d: d.fix([3, 17, 40], soft=True),
                 lambda d: d.move_points(["p"], np.asarray(mesh.points)[[100]] * 0.999,
                                         np.asarray(mesh.points)[[100]] * 1.2)]  # fmt: skip
        for i in order:
            steps[i](d)
        outputs.add(np.asarray(d.deform().points).tobytes())
    assert len(outputs) == 1
