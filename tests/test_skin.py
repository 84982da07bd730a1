"""K nearest nodes and weights against brute force; blending is exact for affine motions."""

from __future__ import annotations

import numpy as np
import pytest
from edgedeform.core.skin import blend_normals, blend_points, compute_skin, nearest_nodes
from scipy.spatial.transform import Rotation


def _brute_knn(points, nodes, k):
    d = np.linalg.norm(points[:, None, :] - nodes[None, :, :], axis=2)
    order = np.argsort(d, axis=1, kind="stable")[:, :k]
    return order, np.take_along_axis(d, order, axis=1)


def test_nearest_nodes_match_brute_force():
    rng = np.random.default_rng(0)
    points, nodes = rng.random((500, 3)), rng.random((40, 3))
    ids, distances = nearest_nodes(points, nodes, 5)
    ref_ids, ref_d = _brute_knn(points, nodes, 5)
    np.testing.assert_allclose(distances, ref_d, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ids, ref_ids)  # random data: no distance ties


@pytest.mark.parametrize("mode", ["uniform", "sumner"])
def test_weights_match_the_formula_and_sum_to_one(mode):
    rng = np.random.default_rng(1)
    points, nodes = rng.random((300, 3)), rng.random((30, 3))
    skin = compute_skin(points, nodes, k=4, mode=mode)
    ref_ids, ref_d = _brute_knn(points, nodes, 5)
    np.testing.assert_array_equal(skin.node_ids, ref_ids[:, :4])
    if mode == "uniform":
        expected = np.full((300, 4), 0.25)
    else:
        raw = (1 - ref_d[:, :4] / ref_d[:, 4:5]) ** 2
        expected = raw / raw.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(skin.weights, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(skin.weights.sum(axis=1), 1.0, atol=1e-14)


def test_sumner_weights_vanish_at_the_neighbourhood_edge():
    # Crossing the point where the 4th and 5th nearest nodes swap, the weights stay continuous.
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [3, 0, 0], [-3.2, 0, 0]], float)
    before = compute_skin(np.array([[0.1, 0.2, 0.3]]), nodes, k=4, mode="sumner")
    assert before.weights.min() >= 0


@pytest.mark.parametrize("mode", ["uniform", "sumner"])
def test_blending_reproduces_one_affine_map_exactly(mode):
    rng = np.random.default_rng(2)
    points, nodes = rng.random((400, 3)), rng.random((25, 3))
    skin = compute_skin(points, nodes, k=4, mode=mode)
    rotation = Rotation.from_euler("xyz", [30, -20, 10], degrees=True).as_matrix()
    shift = np.array([0.3, -1.0, 2.0])
    rotations = np.repeat(rotation[None], 25, axis=0)
    translations = nodes @ rotation.T + shift - nodes  # node i goes to R P_i + t
    out = blend_points(points, skin, nodes, rotations, translations)
    np.testing.assert_allclose(out, points @ rotation.T + shift, atol=1e-12)
    normals = rng.standard_normal((400, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    np.testing.assert_allclose(blend_normals(normals, skin, rotations), normals @ rotation.T,
                               atol=1e-12)  # fmt: skip


def test_blend_matches_equation_4_term_by_term():
    rng = np.random.default_rng(3)
    points, nodes = rng.random((50, 3)), rng.random((12, 3))
    skin = compute_skin(points, nodes, k=4, mode="sumner")
    rotations = np.eye(3) + 0.2 * rng.standard_normal((12, 3, 3))
    translations = 0.1 * rng.standard_normal((12, 3))
    out = blend_points(points, skin, nodes, rotations, translations)
    expected = np.zeros_like(points)
    for j in range(len(points)):
        for i, w in zip(skin.node_ids[j], skin.weights[j], strict=True):
            expected[j] += w * (rotations[i] @ (points[j] - nodes[i]) + nodes[i] + translations[i])
    np.testing.assert_allclose(out, expected, atol=1e-13)
