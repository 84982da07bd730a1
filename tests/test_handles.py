"""Soft vertex handles: the linear model equals blending; handles anywhere pull the surface."""

from __future__ import annotations

import numpy as np
from edgedeform.core.handles import soft_handles
from edgedeform.core.skin import blend_points, compute_skin
from edgedeform.core.solver import split_transforms


def _triplet_jacobian(points, node_ids, weights, nodes):
    """E_con's Jacobian built entry by entry (3 rows a handle, R_k row a and T_k[a] per skin
    entry) through scipy's triplets, duplicates summed: the reference."""
    import scipy.sparse as sp

    rows, cols, values = [], [], []
    for c in range(len(node_ids)):
        for k, w in zip(node_ids[c], weights[c], strict=True):
            local = points[c] - nodes[k]
            for a in range(3):
                rows += [3 * c + a] * 4
                cols += [12 * k + 3 * a, 12 * k + 3 * a + 1, 12 * k + 3 * a + 2, 12 * k + 9 + a]
                values += [w * local[0], w * local[1], w * local[2], w]
    matrix = sp.csr_matrix((values, (rows, cols)), shape=(3 * len(node_ids), 12 * len(nodes)))
    matrix.sum_duplicates()
    return matrix


def test_the_jacobian_is_canonical_and_equals_the_triplet_build():
    """``soft_handles``' Jacobian, built row by row for skins that name each node once and
    from triplets otherwise (a node twice in a row: its entries summed), is scipy's canonical
    CSR of the triplets, bit for bit, with scipy's index type."""
    rng = np.random.default_rng(5)
    nodes = rng.random((20, 3))
    points = rng.random((30, 3))
    skin = compute_skin(points, nodes, k=4, mode="sumner")
    repeated = skin.node_ids.copy()
    repeated[::3, 1] = repeated[::3, 0]  # every third row names a node twice
    for node_ids in (skin.node_ids, repeated):
        model = soft_handles(points, node_ids, skin.weights, nodes, 20)
        expected = _triplet_jacobian(points, node_ids, skin.weights, nodes)
        assert model.jacobian.has_canonical_format
        for name in ("indptr", "indices", "data"):
            got, want = getattr(model.jacobian, name), getattr(expected, name)
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)


def test_linear_model_is_the_blend():
    rng = np.random.default_rng(0)
    nodes = rng.random((20, 3))
    points = rng.random((30, 3))
    skin = compute_skin(points, nodes, k=4, mode="sumner")
    model = soft_handles(points, skin.node_ids, skin.weights, nodes, 20)
    x = np.tile(np.r_[np.eye(3).ravel(), 0, 0, 0], 20) + 0.2 * rng.standard_normal(240)
    rotations, translations = split_transforms(x)
    expected = blend_points(points, skin, nodes, rotations, translations)
    np.testing.assert_allclose(model.jacobian @ x + model.offset, expected.ravel(), atol=1e-12)
