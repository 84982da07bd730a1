"""Soft vertex handles: the linear model equals blending; handles anywhere pull the surface."""

from __future__ import annotations

import numpy as np
from edgedeform.core.handles import soft_handles
from edgedeform.core.skin import blend_points, compute_skin
from edgedeform.core.solver import split_transforms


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
