"""Edge-collapse simplification (Eq. 1–2): costs by hand, heap == brute force, topology rules."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_grid, bumpy_sphere, icosphere, shared_mesh, two_spheres
from edgedeform.core.collapse import edge_cost, importance, simplify, simplify_reference
from edgedeform.core.errors import MeshValidationError, SettingError
from edgedeform.core.intake import prepare_mesh, read_mesh


def _clean(mesh: pv.PolyData):
    tri = prepare_mesh(mesh)
    return tri.vertices, tri.faces


def test_cost_by_hand():
    # u at the origin, v on +x; T(uv) = two faces with normal +z; two other faces of u whose
    # normal is (1, 0, 1)/√2. λ_u = 2 (1 − 1/√2), ‖v − u‖ = 1, so C = 2 − √2.
    u, v, a, b, c = [0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [-1, 0, 1]
    positions = np.array([u, v, a, b, c], dtype=float)
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 2, 4], [0, 4, 3]])
    cost = edge_cost(0, 1, positions, faces, np.arange(4), 0.0)
    assert cost == pytest.approx(2.0 - np.sqrt(2.0), abs=1e-15)
    # Eq. 1 alone, and Eq. 2 with α: ‖v − u‖ (λ_u + α).
    lam = importance(0, 1, positions, faces, np.arange(4))
    assert lam == pytest.approx(2.0 - np.sqrt(2.0), abs=1e-15)
    assert edge_cost(0, 1, positions, faces, np.arange(4), 0.5) == lam + 0.5
    # Doubling the edge length doubles the cost; a flat fan costs nothing.
    positions[1] = [2, 0, 0]
    expected = pytest.approx(2 * (2 - np.sqrt(2)))
    assert edge_cost(0, 1, positions, faces, np.arange(4), 0.0) == expected
    positions[4] = [-1, 0, 0]
    assert edge_cost(0, 1, positions, faces, np.arange(4), 0.0) == pytest.approx(0.0, abs=1e-15)


def _reference_cost(positions, faces, u, v):
    """Eq. 1–2 straight from the definitions, with numpy."""
    around = [f for f in faces if u in f]
    shared = [f for f in around if v in f]
    rest = [f for f in around if v not in f]

    def normal(f):
        n = np.cross(positions[f[1]] - positions[f[0]], positions[f[2]] - positions[f[0]])
        return n / np.linalg.norm(n)

    lam = sum(min(1.0 - normal(t) @ normal(f) for f in shared) for t in rest)
    return np.linalg.norm(positions[v] - positions[u]) * lam


def test_bad_arguments_are_typed_errors():
    vertices, faces = _clean(bumpy_sphere(1))
    with pytest.raises(SettingError, match="at least 1"):
        simplify(vertices, faces, target=0, length_weight=0.0)
    with pytest.raises(SettingError, match="length_weight"):
        simplify(vertices, faces, target=10, length_weight=-1.0)
    with pytest.raises(MeshValidationError, match="triangles"):
        simplify(vertices, faces[:, :2], target=10, length_weight=0.0)
    with pytest.raises(SettingError):
        simplify_reference(vertices, faces, target=0, length_weight=0.0)


def test_cost_matches_numpy_definition_on_every_directed_edge():
    vertices, faces = _clean(bumpy_sphere(1))
    for u in range(len(vertices)):
        faces_u = np.flatnonzero((faces == u).any(axis=1))
        neighbours = np.unique(faces[faces_u])
        for v in neighbours[neighbours != u]:
            expected = _reference_cost(vertices, faces, u, v)
            cost = edge_cost(u, v, vertices, faces, faces_u, 0.0)
            assert cost == pytest.approx(expected, abs=1e-13)


@pytest.mark.parametrize(
    "make, target",
    [
        (lambda: bumpy_sphere(2), 20),
        (lambda: icosphere(2), 30),  # symmetric: many exact ties
        (lambda: bumpy_grid(12), 15),  # open: boundary rules
        (lambda: bumpy_grid(14, holes=True), 30),  # holes
        (two_spheres, 16),  # two components
        (lambda: pv.Plane(i_resolution=9, j_resolution=9).triangulate(), 12),  # flat: all ties
    ],
)
@pytest.mark.parametrize("length_weight", [0.0, 100.0])  # the paper's cost, the default α
def test_heap_gives_the_brute_force_sequence(make, target, length_weight):
    vertices, faces = _clean(make())
    fast = simplify(vertices, faces, target=target, length_weight=length_weight)
    slow = simplify_reference(vertices, faces, target=target, length_weight=length_weight)
    np.testing.assert_array_equal(fast.sequence, slow.sequence)
    np.testing.assert_array_equal(fast.node_vertices, slow.node_vertices)
    np.testing.assert_array_equal(fast.graph_edges, slow.graph_edges)
    np.testing.assert_array_equal(fast.owner, slow.owner)


def _boundary_loops(faces: np.ndarray) -> int:
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    boundary = unique[counts == 1]
    if len(boundary) == 0:
        return 0
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ids, inverse = np.unique(boundary, return_inverse=True)
    inverse = inverse.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(boundary)), (inverse[:, 0], inverse[:, 1])), (len(ids),) * 2)
    return connected_components(graph, directed=False)[0]


def _components(n: int, edges: np.ndarray) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), (n, n))
    return connected_components(graph, directed=False)[1]



def test_corner_lists_ascend_like_a_search_of_every_corner():
    """Both drivers walk a vertex's faces in ascending corner order; the lists built in one
    pass (``_link_corners``) against np.flatnonzero over all corners, vertex by vertex."""
    from edgedeform.core.collapse.rules import CollapseState

    vertices, faces = _clean(bumpy_grid(9, holes=True))
    faces = faces[np.random.default_rng(5).permutation(len(faces))]
    state = CollapseState(vertices, faces)
    corners = faces.ravel()
    for v in range(len(vertices)):
        walked = []
        c = state.head[v]
        while c >= 0:
            walked.append(c)
            c = state.next_corner[c]
        np.testing.assert_array_equal(walked, np.flatnonzero(corners == v))

def test_result_is_a_subset_with_consistent_owners_and_edges():
    vertices, faces = _clean(bumpy_sphere(3))
    kp = simplify(vertices, faces, target=40, length_weight=0.0)
    assert len(kp.node_vertices) == 40 and not kp.stopped_early
    assert np.all(np.diff(kp.node_vertices) > 0)  # distinct original vertex ids, ascending
    # Every key point owns itself; every vertex has an owner; the graph is the simplified mesh's.
    np.testing.assert_array_equal(kp.owner[kp.node_vertices], np.arange(40))
    assert kp.owner.min() == 0 and kp.owner.max() == 39
    edges = np.sort(
        np.concatenate([kp.simplified_faces[:, [0, 1]], kp.simplified_faces[:, [1, 2]],
                        kp.simplified_faces[:, [2, 0]]]), axis=1,
    )  # fmt: skip
    np.testing.assert_array_equal(np.unique(edges, axis=0), kp.graph_edges)
    # A closed genus-0 surface stays one: V − E + F = 2 and every edge has two faces.
    assert 40 - len(kp.graph_edges) + len(kp.simplified_faces) == 2
    assert _boundary_loops(kp.simplified_faces) == 0
    # No face is inverted: every simplified face still faces outward (a sliver along a great
    # circle may stand perpendicular, hence the small margin).
    p = vertices[kp.node_vertices][kp.simplified_faces]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    radial = p.mean(axis=1) / np.linalg.norm(p.mean(axis=1), axis=1)[:, None]
    assert np.all(np.einsum("ij,ij->i", normals, radial) > -1e-3)


def test_holes_keep_their_outline_and_components_keep_nodes():
    vertices, faces = _clean(bumpy_grid(14, holes=True))
    assert _boundary_loops(faces) == 3
    kp = simplify(vertices, faces, target=20, length_weight=0.0)
    assert _boundary_loops(kp.simplified_faces) == 3

    vertices, faces = _clean(two_spheres())
    kp = simplify(vertices, faces, target=10, length_weight=0.0)
    labels = _components(len(vertices), np.concatenate([faces[:, :2], faces[:, 1:]]))
    assert set(labels[kp.node_vertices]) == {0, 1}
    # Owners never cross components.
    np.testing.assert_array_equal(labels[kp.node_vertices[kp.owner]], labels)


def test_non_manifold_edge_is_simplified_without_pinching():
    # Three fins share one edge: a non-manifold edge with three faces.
    fins = []
    for angle in (0.0, 2.1, 4.2):
        fin = bumpy_grid(8, seed=int(angle * 10)).points
        fin = np.column_stack([fin[:, 0], fin[:, 1] * np.cos(angle), fin[:, 1] * np.sin(angle)])
        fins.append(pv.PolyData.from_regular_faces(fin, bumpy_grid(8).regular_faces))
    mesh = fins[0].merge(fins[1]).merge(fins[2]).clean()
    vertices, faces = _clean(mesh)
    kp = simplify(vertices, faces, target=20, length_weight=0.0)
    slow = simplify_reference(vertices, faces, target=20, length_weight=0.0)
    np.testing.assert_array_equal(kp.sequence, slow.sequence)
    assert len(kp.node_vertices) == 20
    assert len(np.unique(np.sort(kp.simplified_faces, axis=1), axis=0)) == len(kp.simplified_faces)


def test_stops_early_when_nothing_can_collapse():
    tetrahedron = pv.Tetrahedron()
    vertices, faces = _clean(tetrahedron)
    kp = simplify(vertices, faces, target=2, length_weight=0.0)
    assert kp.stopped_early and len(kp.node_vertices) == 4


def test_deterministic():
    vertices, faces = _clean(bumpy_sphere(3))
    a = simplify(vertices, faces, target=50, length_weight=0.0)
    b = simplify(vertices.copy(), faces.copy(), target=50, length_weight=0.0)
    np.testing.assert_array_equal(a.sequence, b.sequence)


@pytest.mark.realmesh
@pytest.mark.parametrize(
    "name, n_vertices",
    [
        ("horse_gatech_cyberware_48485v.ply", 48485),
        ("camel_deftransfer_reference_21887v.obj", 21887),
    ],
)
def test_paper_meshes_reduce_to_200_key_points(name, n_vertices):
    tri = prepare_mesh(read_mesh(shared_mesh(name)))
    assert len(tri.vertices) == n_vertices
    kp = simplify(tri.vertices, tri.faces, target=200, length_weight=0.0)
    assert len(kp.node_vertices) == 200 and not kp.stopped_early
    assert len(kp.graph_edges) > 200
    assert len(np.unique(kp.owner)) == 200
    # The graph of a connected mesh is connected.
    assert len(np.unique(_components(200, kp.graph_edges))) == 1
