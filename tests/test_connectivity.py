"""Connectivity-aware blending: candidates by graph hops; touching parts do not drag each other."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bumpy_sphere, u_bend
from edgedeform.core import Deformer
from edgedeform.core.connectivity import compute_graph_skin, node_candidates
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path


def test_candidates_are_the_hop_neighbourhoods():
    d = Deformer(bumpy_sphere(3), nodes=60)
    m, edges = d.n_nodes, d.graph_edges
    candidates = node_candidates(m, edges, minimum=10, max_hops=3)
    hops = shortest_path(
        coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), (m, m)),
        directed=False, unweighted=True,
    )  # fmt: skip
    for i in range(m):
        row = candidates[i][candidates[i] >= 0]
        # The smallest hop radius h with at least 10 nodes, everything within it.
        counts = [(hops[i] <= h).sum() for h in (1, 2, 3)]
        h = next((h for h, c in zip((1, 2, 3), counts, strict=True) if c >= 10), 3)
        np.testing.assert_array_equal(np.sort(row), np.flatnonzero(hops[i] <= h))


def test_graph_skin_is_the_euclidean_one_among_candidates():
    d = Deformer(bumpy_sphere(3), nodes=60)
    skin = compute_graph_skin(d.tri.points, d.point_owner, d.rest_positions, d.graph_edges,
                              k=4, mode="sumner")  # fmt: skip
    candidates = node_candidates(d.n_nodes, d.graph_edges, minimum=10)
    rng = np.random.default_rng(0)
    for j in rng.choice(len(d.tri.points), 50, replace=False):
        row = candidates[d.point_owner[j]]
        row = row[row >= 0]
        distance = np.linalg.norm(d.rest_positions[row] - d.tri.points[j], axis=1)
        order = row[np.argsort(distance, kind="stable")]
        np.testing.assert_array_equal(skin.node_ids[j], order[:4])
    np.testing.assert_allclose(skin.weights.sum(axis=1), 1.0)


@pytest.fixture(scope="module")
def u_shape():
    return u_bend(gap=0.1)


@pytest.mark.parametrize("blending, moves", [("graph", False), ("euclidean", True)])
def test_lifting_one_arm_leaves_the_other(u_shape, blending, moves):
    """Collapse key points with the curvature-led cost (α = 0.001): with farthest points, and
    with the default α = 100 (0.049), the free arm moves 0.03–0.05 for the 1.5 lift, without any
    graph edge or skin weight across the gap — through the rotations of the bend's nodes (their
    T is held, R free), an elastic coupling the U-tube test below rules out by pinning the arm."""
    d = Deformer(u_shape, nodes=150, blending=blending, sampling="collapse", length_weight=1e-3)
    p = d.rest_positions
    arm1 = (p[:, 1] > 0) & (p[:, 0] > 0.5)
    base = p[:, 0] < 0.5
    tip = np.flatnonzero(arm1)[np.argmax(p[arm1, 0])]
    d.fix(d.node_vertex_ids[base])
    d.move({int(d.node_vertex_ids[tip]): p[tip] + [0, 0, 1.5]})
    out = np.asarray(d.deform().points)
    rest = np.asarray(u_shape.points)
    other_arm = (rest[:, 1] < 0) & (rest[:, 0] > 1.0)
    lifted_arm = (rest[:, 1] > 0) & (rest[:, 0] > 3.0)
    assert np.linalg.norm(out - rest, axis=1)[lifted_arm].mean() > 0.5
    drift = np.linalg.norm(out - rest, axis=1)[other_arm].max()
    if moves:
        assert drift > 0.1  # Euclidean K-nearest drags the other arm across the 0.1 gap
    else:
        assert drift < 0.01


@pytest.mark.parametrize(
    "blending, sampling", [("graph", "collapse"), ("euclidean", "collapse"), ("graph", "farthest")]
)
def test_u_tube_with_touching_arms_keeps_the_pinned_arm(blending, sampling):
    """Issue 12 item 5: arms 1 % of the diagonal apart; one arm pinned, the other's tip dragged.
    With graph blending (the default in core.options) the pinned arm moves less than 0.3 % of
    the drag, with collapse key points and with farthest points (whose graph then joins cells
    that touch along the surface, not Sumner's nearest nodes across the gap: 0.044 of 0.3
    before); Euclidean blending, the paper's, drags it along (so the test can fail)."""
    probe = u_bend(gap=0.05, level=10)
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(probe.points), axis=0)))
    shape = u_bend(gap=0.01 * diagonal, level=10)
    d = Deformer(shape, blending=blending, sampling=sampling)
    p = d.rest_positions
    pinned = (p[:, 1] < 0) & (p[:, 0] > 0.5)  # arm 2, beyond the bend
    arm1 = (p[:, 1] > 0) & (p[:, 0] > 0.5)
    tip = np.flatnonzero(arm1)[np.argmax(p[arm1, 0])]
    drag = 0.3
    d.fix(d.node_vertex_ids[pinned])
    d.move({int(d.node_vertex_ids[tip]): p[tip] + [0, 0, drag]})
    out = np.asarray(d.deform().points)
    rest = np.asarray(shape.points)
    moved = np.linalg.norm(out - rest, axis=1)
    assert moved[(rest[:, 1] > 0) & (rest[:, 0] > 3.0)].max() > 0.5 * drag
    pinned_arm = moved[(rest[:, 1] < 0) & (rest[:, 0] > 1.0)].max()
    if blending == "euclidean":
        assert pinned_arm > 0.03 * drag
    else:
        assert pinned_arm < 0.003 * drag
