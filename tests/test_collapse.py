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


# -- meshes over EXACT_VERTICES: threshold rounds, then the exact order (issue 20) -------------


def _round_run(vertices, faces, target, length_weight, progress=None):
    """``simplify`` with the rounds forced on a small mesh (down to 20 × target vertices)."""
    return simplify(vertices, faces, target=target, length_weight=length_weight,
                    progress=progress, exact_vertices=0, rounds_down_to=0)  # fmt: skip


@pytest.mark.parametrize("length_weight", [0.0, 100.0])
@pytest.mark.parametrize(
    "make", [lambda: bumpy_sphere(4), lambda: bumpy_grid(40, holes=True)], ids=["sphere", "holes"]
)
def test_rounds_make_valid_collapses_then_the_exact_greedy_order(make, length_weight):
    from edgedeform.core.collapse import rules
    from edgedeform.core.collapse.locality import locality_order

    vertices, faces = _clean(make())
    # In the rounds' own vertex order (``locality``), so that the plain rules below break
    # exact cost ties by the same ids as the exact tail did.
    order, faces = locality_order(vertices, faces)
    vertices = vertices[order]
    target = 12
    kp = _round_run(vertices, faces, target, length_weight)
    hand_over = len(vertices) - 20 * target  # the rounds stop at 20 × target vertices
    assert len(kp.node_vertices) == target or kp.stopped_early
    assert len(kp.sequence) > hand_over > len(vertices) / 2
    state = rules.CollapseState(vertices, faces)
    # Every collapse of the rounds is valid by the plain rules when it is made.
    for u, v in kp.sequence[:hand_over].tolist():
        faces_u = rules._faces_of(u, state.head, state.next_corner, state.face_alive)
        ring_u, _ = rules._ring(u, faces_u, state.faces)
        assert v in ring_u.tolist()
        assert rules.is_valid(u, v, state.positions, state.faces, faces_u, ring_u, state.head,
                              state.next_corner, state.face_alive)  # fmt: skip
        state.collapse(u, v)
    # From there on, the brute-force greedy loop (every cost recomputed each step).
    for u, v in kp.sequence[hand_over:].tolist():
        best = (np.inf, -1, -1)
        for w in np.flatnonzero(state.vertex_alive):
            cost, b = state.best_edge(int(w), length_weight)
            if b >= 0 and (cost, int(w), b) < best:
                best = (cost, int(w), b)
        assert (u, v) == best[1:]
        state.collapse(u, v)
    np.testing.assert_array_equal(np.flatnonzero(state.vertex_alive), kp.node_vertices)
    if kp.stopped_early:  # then no valid collapse is left
        assert all(state.best_edge(int(w), length_weight)[1] < 0
                   for w in np.flatnonzero(state.vertex_alive))  # fmt: skip


def test_locality_order_keeps_an_ordered_mesh_and_puts_neighbours_near():
    from edgedeform.core.collapse.locality import locality_order

    vertices, faces = _clean(bumpy_sphere(5))
    rng = np.random.default_rng(0)
    shuffle = rng.permutation(len(vertices))
    new_id = np.argsort(shuffle)
    vertices, faces = vertices[shuffle], new_id[faces][rng.permutation(len(faces))]
    order, near = locality_order(vertices, faces)
    assert sorted(order.tolist()) == list(range(len(vertices)))
    # The same faces (rows with the new ids), sorted by their smallest vertex.
    np.testing.assert_array_equal(np.sort(near.ravel()), np.sort(np.argsort(order)[faces].ravel()))
    assert np.all(np.diff(near.min(axis=1)) >= 0)
    # Neighbours near in memory: a face's ids spread over far less than the shuffled ones.
    spread = lambda f: np.median(f.max(axis=1) - f.min(axis=1))  # noqa: E731
    assert spread(near) < 0.1 * spread(faces)
    # Applied again: the identity.
    again, near_again = locality_order(vertices[order], near)
    np.testing.assert_array_equal(again, np.arange(len(vertices)))
    np.testing.assert_array_equal(near_again, near)


def test_locality_order_is_the_stable_sort_of_the_bit_by_bit_morton_codes():
    # The codes by magic-number bit spreading and the radix sort (issue 20) against the
    # formula of ``locality``'s docstring, bit by bit, and numpy's stable argsort; with many
    # equal codes (repeated and nearly equal points), whose ties keep the input order.
    from edgedeform.core.collapse import locality

    rng = np.random.default_rng(4)
    points = rng.standard_normal((3000, 3)) * [1.0, 0.3, 2.0]
    points = np.concatenate([points, points[:500], points[:200] + 1e-9])[rng.permutation(3700)]
    lo = points.min(axis=0)
    top = (1 << locality.MORTON_BITS) - 1
    q = np.clip(((points - lo) / (points.max(axis=0) - lo).max() * top).astype(np.int64), 0, top)
    expected = np.zeros(len(points), np.int64)
    for b in range(locality.MORTON_BITS):
        for k in range(3):
            expected |= ((q[:, k] >> b) & 1) << (3 * b + k)
    codes = locality._morton_codes(points)
    np.testing.assert_array_equal(codes, expected)
    assert len(np.unique(codes)) < 3200  # ties to break
    np.testing.assert_array_equal(locality._stable_argsort(codes),
                                  np.argsort(expected, kind="stable"))  # fmt: skip
    wide = rng.integers(0, 1 << 62, 5000)  # every digit used
    wide[::3] = wide[1::3][: len(wide[::3])]
    np.testing.assert_array_equal(locality._stable_argsort(wide), np.argsort(wide, kind="stable"))
    order, _ = locality.locality_order(points, np.zeros((0, 3), np.int64))
    np.testing.assert_array_equal(order, np.argsort(expected, kind="stable"))


def test_rounds_do_not_depend_on_the_input_vertex_numbering():
    # The rounds run on the locality-ordered copy and map back (``locality.in_input_ids``):
    # the same mesh with its vertices renumbered gives the same key points, edges, owners and
    # collapses, renumbered.
    vertices, faces = _clean(bumpy_sphere(5))
    shuffle = np.random.default_rng(1).permutation(len(vertices))  # new vertex i = old shuffle[i]
    new_id = np.argsort(shuffle)
    a = _round_run(vertices, faces, 50, 100.0)
    b = _round_run(vertices[shuffle], new_id[faces], 50, 100.0)
    np.testing.assert_array_equal(np.sort(shuffle[b.node_vertices]), a.node_vertices)
    assert np.all(np.diff(b.node_vertices) > 0)
    np.testing.assert_array_equal(shuffle[b.sequence], a.sequence)
    # Node k of b is vertex shuffle[b.node_vertices[k]], node index_a[k] of a.
    index_a = np.searchsorted(a.node_vertices, shuffle[b.node_vertices])
    np.testing.assert_array_equal(index_a[b.owner][new_id], a.owner)
    edges = np.sort(index_a[b.graph_edges], axis=1)
    np.testing.assert_array_equal(edges[np.lexsort((edges[:, 1], edges[:, 0]))], a.graph_edges)
    np.testing.assert_array_equal(np.sort(np.sort(index_a[b.simplified_faces], axis=1), axis=0),
                                  np.sort(np.sort(a.simplified_faces, axis=1), axis=0))  # fmt: skip
    np.testing.assert_array_equal(a.owner[a.node_vertices], np.arange(50))


@pytest.mark.parametrize(
    "make", [lambda: bumpy_sphere(5), lambda: bumpy_grid(90, holes=True)], ids=["sphere", "holes"]
)
def test_compacted_rounds_give_the_uncompacted_result_bit_for_bit(make, monkeypatch):
    # Issue 20: the rounds move to a compacted copy of their tables (``greedy._compact``) once
    # few vertices are left; a monotone renumbering with every list order kept, so the result
    # must not change by a bit, however often it happens (0: never, 0.9: nearly every round).
    from edgedeform.core.collapse import greedy

    vertices, faces = _clean(make())
    compactions = []
    compact = greedy._Working.compact

    def counted(self, cost, best):
        compactions.append(len(self.positions))
        return compact(self, cost, best)

    monkeypatch.setattr(greedy._Working, "compact", counted)
    results, default = {}, greedy.COMPACT_BELOW
    for fraction in (0.0, default, 0.9):
        monkeypatch.setattr(greedy, "COMPACT_BELOW", fraction)
        compactions.clear()
        kp = _round_run(vertices, faces, 40, 100.0)
        results[fraction] = (kp, len(compactions))
    plain, _ = results[0.0]
    assert results[0.0][1] == 0 and results[default][1] >= 1
    assert results[0.9][1] > results[default][1] + 2  # compactions of compactions
    for kp, _ in results.values():
        for field in ("node_vertices", "graph_edges", "simplified_faces", "owner", "sequence"):
            assert getattr(kp, field).tobytes() == getattr(plain, field).tobytes(), field


def test_rounds_are_deterministic_and_report_progress_steadily():
    vertices, faces = _clean(bumpy_sphere(5))
    fractions: list[float] = []
    a = _round_run(vertices, faces, 50, 100.0, progress=lambda f: fractions.append(f))
    b = _round_run(vertices.copy(), faces.copy(), 50, 100.0)
    assert a.sequence.tobytes() == b.sequence.tobytes()
    assert a.graph_edges.tobytes() == b.graph_edges.tobytes()
    assert fractions[0] == 0.0 and fractions[-1] == 1.0
    assert np.all(np.diff(fractions) >= 0.0)
    assert len(fractions) >= 10 and np.max(np.diff(fractions)) < 0.25
    # Cancel in the middle of the rounds.
    with pytest.raises(InterruptedError):
        _round_run(vertices, faces, 50, 100.0, progress=lambda f: f > 0.3)


def _edge_spacing_p95(vertices, kp) -> float:
    from scipy.spatial import cKDTree

    nodes = vertices[kp.node_vertices]
    spacing = cKDTree(nodes).query(nodes, 2)[0][:, 1]
    lengths = np.linalg.norm(nodes[kp.graph_edges[:, 0]] - nodes[kp.graph_edges[:, 1]], axis=1)
    return float(np.percentile(lengths / np.median(spacing), 95))


@pytest.mark.realmesh
def test_rounds_spread_the_nodes_as_the_exact_order_does():
    # The 48k horse through the rounds (down to 10,000 vertices) against its exact order:
    # the graph's long edges (edge length / median nearest-node spacing, p95) as the issue
    # measured them, and the node spacing's spread.
    from scipy.spatial import cKDTree

    tri = prepare_mesh(read_mesh(shared_mesh("horse_gatech_cyberware_48485v.ply")))
    exact = simplify(tri.vertices, tri.faces, target=200, length_weight=100.0)
    rounds = simplify(tri.vertices, tri.faces, target=200, length_weight=100.0, exact_vertices=0)
    assert len(rounds.node_vertices) == 200 and not rounds.stopped_early
    assert _edge_spacing_p95(tri.vertices, rounds) <= 1.15 * _edge_spacing_p95(tri.vertices, exact)

    def spacing_cv(kp):
        nodes = tri.vertices[kp.node_vertices]
        spacing = cKDTree(nodes).query(nodes, 2)[0][:, 1]
        return spacing.std() / spacing.mean()

    assert spacing_cv(rounds) <= 1.15 * spacing_cv(exact)
    assert len(np.unique(_components(200, rounds.graph_edges))) == 1


@pytest.mark.realmesh
@pytest.mark.parametrize(
    "name, length_weight, digest",
    [
        ("horse_gatech_cyberware_48485v.ply", 100.0, "47167b64b9f41842"),
        ("horse_gatech_cyberware_48485v.ply", 0.001, "e93d4f649a015fea"),
        ("camel_deftransfer_reference_21887v.obj", 100.0, "5a0074f2d0d72f1b"),
        ("horse_deftransfer_reference_8431v.obj", 100.0, "ca7f4d3ef3b57587"),
    ],
)
def test_meshes_up_to_the_exact_limit_keep_their_sequence(name, length_weight, digest):
    # sha256 of sequence, nodes, edges and owners as the code before the rounds (main at
    # 7aeaf44) gave them: the exact path, which every mesh below 50,000 vertices takes, is
    # unchanged bit for bit.
    import hashlib

    tri = prepare_mesh(read_mesh(shared_mesh(name)))
    kp = simplify(tri.vertices, tri.faces, target=200, length_weight=length_weight)
    data = b"".join(a.tobytes() for a in (kp.sequence, kp.node_vertices, kp.graph_edges, kp.owner))
    assert hashlib.sha256(data).hexdigest()[:16] == digest


def test_exact_collapse_order_skips_the_rounds_at_any_size():
    # collapse_order="exact" (sessions of versions 1-2): the exact greedy sequence even where
    # the rounds would run (forced here on a small mesh), and an unknown order is refused.
    mesh = bumpy_sphere(4)
    vertices, faces = np.asarray(mesh.points), np.asarray(mesh.regular_faces)
    exact = simplify(vertices, faces, target=40, length_weight=100.0)
    forced = dict(target=40, length_weight=100.0, exact_vertices=0, rounds_down_to=0)
    kept = simplify(vertices, faces, order="exact", **forced)
    assert np.array_equal(kept.sequence, exact.sequence)
    assert np.array_equal(kept.node_vertices, exact.node_vertices)
    rounds = simplify(vertices, faces, order="rounds", **forced)
    assert not np.array_equal(rounds.node_vertices, exact.node_vertices)
    with pytest.raises(SettingError, match='"collapse_order"'):
        simplify(vertices, faces, target=40, length_weight=100.0, order="greedy")
