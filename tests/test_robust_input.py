"""Real-world input that must *deform* correctly, not just load.

Every case goes through :func:`assert_deforms_correctly`: constraints met, finite output, motion
bounded by the handle's, and a rigid motion of all nodes reproduced for every user point (points
no face uses included). All tolerances are relative to the bounding-box diagonal.
"""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_grid, bumpy_sphere, shared_mesh
from edgedeform.core import Deformer
from edgedeform.core.intake import prepare_mesh, read_mesh, read_obj
from edgedeform.core.output import write_mesh
from scipy.spatial.transform import Rotation

RIGID_TOLERANCE = 1e-5  # of the bbox diagonal, at the default epsilon (see below)
ROTATION = Rotation.from_euler("zyx", [35, -20, 50], degrees=True).as_matrix()


def regular(points, faces) -> pv.PolyData:
    return pv.PolyData.from_regular_faces(np.asarray(points, float), np.asarray(faces))


def assert_deforms_correctly(mesh: pv.PolyData, nodes: int = 40, **options) -> Deformer:
    """Fix the lowest fifth of the key points along the longest axis, pull the highest one
    sideways by a tenth of the diagonal, then move every node rigidly; check both results."""
    d = Deformer(mesh, nodes=nodes, **options)
    ids, rest = d.node_vertex_ids, d.rest_positions
    diagonal = d.tri.bbox_diagonal
    axis = int(np.argmax(np.ptp(rest, axis=0)))
    fixed = np.flatnonzero(rest[:, axis] <= np.quantile(rest[:, axis], 0.2))
    handle = int(np.argmax(rest[:, axis]))
    target = rest[handle] + 0.1 * diagonal * np.eye(3)[(axis + 1) % 3]
    d.fix(ids[fixed])
    d.move({int(ids[handle]): target})
    points = np.asarray(d.deform().points, dtype=np.float64)
    user = np.asarray(mesh.points, dtype=np.float64)
    assert np.isfinite(points).all()
    np.testing.assert_allclose(d.node_positions()[fixed], rest[fixed], atol=1e-9 * diagonal)
    np.testing.assert_allclose(d.node_positions()[handle], target, atol=1e-9 * diagonal)
    assert np.linalg.norm(points - user, axis=1).max() <= 3 * 0.1 * diagonal  # no blow-up
    assert np.linalg.norm(points - user, axis=1).max() >= 0.05 * diagonal  # it did move

    shift = np.array([0.3, -0.7, 0.2]) * diagonal
    d.clear()
    d.move({int(v): ROTATION @ p + shift for v, p in zip(ids, rest, strict=True)})
    rigid = np.asarray(d.deform().points, dtype=np.float64)
    expected = user @ ROTATION.T + shift
    # Exact up to the solver's tolerance: at the default epsilon 1e-6 Gauss-Newton stops with
    # rotations up to 1e-4 off (the horse: 1.8e-6 of the diagonal); float32 output rounds at
    # 1e-7 of the coordinates.
    rounding = 1e-7 * np.abs(expected).max() if out_dtype(mesh) == np.float32 else 0.0
    assert np.abs(rigid - expected).max() <= RIGID_TOLERANCE * diagonal + rounding
    return d


def out_dtype(mesh: pv.PolyData):
    return np.asarray(mesh.points).dtype


def boundary_loops(tri) -> int:
    """Number of boundary loops (edges used by one face) of a clean mesh."""
    mesh = regular(tri.vertices, tri.faces)
    edges = mesh.extract_feature_edges(
        boundary_edges=True, non_manifold_edges=False, feature_edges=False, manifold_edges=False
    )
    return 0 if edges.n_points == 0 else int(edges.connectivity().point_data["RegionId"].max() + 1)


def non_manifold_edges(tri) -> int:
    edges = np.sort(tri.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int((counts > 2).sum())


def components(tri) -> np.ndarray:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f, n = tri.faces, len(tri.vertices)
    graph = sp.coo_matrix((np.ones(f.size), (f.ravel(), np.roll(f, 1, axis=1).ravel())), (n, n))
    return connected_components(graph, directed=False)[1]


# -- open surfaces, holes, unused points --------------------------------------------------------


def test_open_surface_with_several_boundary_loops():
    mesh = bumpy_grid(14, holes=True)
    assert boundary_loops(prepare_mesh(mesh)) == 3
    assert_deforms_correctly(mesh)


def test_open_tube_with_two_rims():
    tube = pv.Cylinder(resolution=24, capping=False, height=3.0).triangulate().subdivide(2)
    points = np.asarray(tube.points, float)
    points *= 1.0 + 0.02 * np.random.default_rng(4).standard_normal((len(points), 1))
    tube = regular(points, tube.regular_faces)
    assert boundary_loops(prepare_mesh(tube)) == 2
    assert_deforms_correctly(tube)


def test_many_small_holes():
    n = 21
    rng = np.random.default_rng(7)
    xs, ys = np.meshgrid(np.linspace(0, 2, n), np.linspace(0, 1, n), indexing="ij")
    points = np.column_stack([xs.ravel(), ys.ravel(), 0.02 * rng.standard_normal(n * n)])
    idx = np.arange(n * n).reshape(n, n)
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            if i % 3 == 1 and j % 3 == 1:
                continue  # a one-quad hole every third row and column
            faces += [(idx[i, j], idx[i + 1, j], idx[i + 1, j + 1]),
                      (idx[i, j], idx[i + 1, j + 1], idx[i, j + 1])]  # fmt: skip
    mesh = regular(points, faces)
    assert boundary_loops(prepare_mesh(mesh)) == 1 + 6 * 6  # the last row opens the outline
    assert_deforms_correctly(mesh, nodes=60)


def test_unused_points_follow_and_change_nothing_else():
    """Points no face uses, interleaved with the real ones: the used points deform exactly as
    in the clean mesh, the unused ones follow their nearest nodes (and keep their place)."""
    clean = bumpy_sphere(3)
    rng = np.random.default_rng(2)
    n = clean.n_points
    stray = rng.uniform(-1.2, 1.2, (12, 3))
    slots = np.sort(rng.choice(n + 12, 12, replace=False))
    used = np.setdiff1d(np.arange(n + 12), slots)
    points = np.empty((n + 12, 3))
    points[used], points[slots] = clean.points, stray
    renumber = np.empty(n, dtype=np.int64)
    renumber[:] = used
    dirty = regular(points, renumber[np.asarray(clean.regular_faces)])
    tri = prepare_mesh(dirty)
    assert tri.report.unused_points == 12

    d_clean, d_dirty = Deformer(clean, nodes=40), Deformer(dirty, nodes=40)
    np.testing.assert_array_equal(used[d_clean.node_vertex_ids], d_dirty.node_vertex_ids)
    for d in (d_clean, d_dirty):
        d.fix(d.node_vertex_ids[:6])
        d.move({int(d.node_vertex_ids[30]): d.rest_positions[30] + [0.4, 0.1, 0.0]})
    out_clean, out_dirty = d_clean.deform().points, d_dirty.deform().points
    np.testing.assert_allclose(out_dirty[used], out_clean, rtol=0, atol=1e-12)
    assert np.isfinite(out_dirty[slots]).all()
    assert_deforms_correctly(dirty)


# -- file formats: OBJ seams, STL soups, polygons -----------------------------------------------


def _write_obj_soup(mesh: pv.PolyData, path) -> np.ndarray:
    """An OBJ whose every face has its own three ``v`` lines (a seam everywhere), with vt and vn
    indices as exporters write them; returns the user points."""
    faces = np.asarray(mesh.regular_faces)
    points = np.asarray(mesh.points, dtype=np.float64)[faces.ravel()]
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in points.tolist()]
    lines += [f"vt {u:.3f} {v:.3f}" for u, v in np.random.default_rng(0).random((len(points), 2))]
    lines += ["vn 0 0 1"]
    lines += [f"f {3 * i + 1}/{3 * i + 1}/1 {3 * i + 2}/{3 * i + 2}/1 {3 * i + 3}/{3 * i + 3}/1"
              for i in range(len(faces))]  # fmt: skip
    path.write_text("\n".join(lines) + "\n")
    return points


def test_obj_with_seams_deforms_as_one_surface_in_the_users_layout(tmp_path):
    sphere = bumpy_sphere(2)
    source = tmp_path / "soup.obj"
    user_points = _write_obj_soup(sphere, source)
    mesh = read_mesh(source)
    assert mesh.n_points == len(user_points)  # the v lines, in order
    tri = prepare_mesh(mesh)
    assert len(tri.vertices) == sphere.n_points  # welded into one piece
    d = assert_deforms_correctly(mesh)
    d.clear()
    d.fix(d.node_vertex_ids[:5])
    d.move({int(d.node_vertex_ids[20]): d.rest_positions[20] + [0.0, 0.5, 0.2]})
    out = d.deform()
    deformed = np.asarray(out.points)
    # Copies of one position stay together (no crack along a seam) ...
    spread = np.zeros(len(tri.vertices))
    np.maximum.at(spread, tri.user_to_vertex,
                  np.abs(deformed - deformed[tri.vertex_to_user[tri.user_to_vertex]]).max(axis=1))
    assert spread.max() == 0.0  # fmt: skip
    # ... and the written OBJ has the input's v lines, in the input's order, deformed.
    written = write_mesh(out, tmp_path / "out.obj", protected=[source])
    back = read_obj(written)
    np.testing.assert_allclose(back.points, deformed, atol=1e-12)
    np.testing.assert_array_equal(back.regular_faces, mesh.regular_faces)


def test_obj_with_shared_v_lines_and_texture_indices(tmp_path):
    """``f v/vt/vn`` with differing vt per corner (what VTK's reader splits) keeps the v lines."""
    grid = bumpy_grid(10)
    faces = np.asarray(grid.regular_faces)
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(grid.points, float).tolist()]
    lines += [f"vt {k / (3 * len(faces)):.6f} 0.5" for k in range(3 * len(faces))]
    lines += [f"vn 0 0 {1 + k}" for k in range(3)]
    lines += [f"f {a + 1}/{3 * i + 1}/1 {b + 1}/{3 * i + 2}/2 {c + 1}/{3 * i + 3}/3"
              for i, (a, b, c) in enumerate(faces)]  # fmt: skip
    path = tmp_path / "textured.obj"
    path.write_text("\n".join(lines) + "\n")
    mesh = read_mesh(path)
    assert mesh.n_points == grid.n_points
    np.testing.assert_array_equal(mesh.regular_faces, faces)
    assert_deforms_correctly(mesh)


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_stl_triangle_soup_is_welded_and_deforms(tmp_path, binary):
    sphere = bumpy_sphere(2)
    path = tmp_path / "s.stl"
    sphere.save(path, binary=binary)
    assert (path.read_bytes()[:5] == b"solid") is not binary
    mesh = read_mesh(path)
    assert len(prepare_mesh(mesh).vertices) == sphere.n_points
    d = assert_deforms_correctly(mesh)
    reference = assert_deforms_correctly(sphere)
    # The same surface gives the same graph (up to the file's float32 rounding).
    np.testing.assert_allclose(
        np.sort(d.rest_positions, axis=0), np.sort(reference.rest_positions, axis=0), atol=1e-6
    )


def test_quads_keep_their_cells_and_deform():
    plane = pv.Plane(i_size=2, j_size=1, i_resolution=16, j_resolution=8)
    points = np.asarray(plane.points, float)
    points[:, 2] = 0.03 * np.sin(7 * points[:, 0]) * np.cos(5 * points[:, 1])
    quads = pv.PolyData(points, faces=plane.faces)
    assert (np.asarray(quads.faces)[::5] == 4).all()
    d = assert_deforms_correctly(quads)
    d.clear()
    d.fix(d.node_vertex_ids[:3])
    out = d.deform()
    np.testing.assert_array_equal(out.faces, quads.faces)  # still quads, same order


def test_polygons_of_an_off_file_are_triangulated_and_deform(tmp_path):
    """A hexagonal prism with hexagon caps and quad sides, refined by its quad sides."""
    angles = np.linspace(0, 2 * np.pi, 7)[:-1]
    rows = 9
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    points = [[x, y, 4.0 * r / (rows - 1)] for r in range(rows) for x, y in ring.tolist()]
    faces = [[5, 4, 3, 2, 1, 0], [6 * (rows - 1) + k for k in range(6)]]
    for r in range(rows - 1):
        for k in range(6):
            a, b = 6 * r + k, 6 * r + (k + 1) % 6
            faces.append([a, b, b + 6, a + 6])
    text = f"OFF\n{len(points)} {len(faces)} 0\n"
    text += "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in points)
    text += "".join(f"{len(f)} {' '.join(map(str, f))}\n" for f in faces)
    path = tmp_path / "prism.off"
    path.write_text(text)
    mesh = read_mesh(path)
    assert prepare_mesh(mesh).faces.shape == (2 * 4 + 2 * 6 * (rows - 1), 3)
    assert_deforms_correctly(mesh, nodes=20)


# -- non-manifold, degenerate, duplicate --------------------------------------------------------


def fins(count: int = 3, n: int = 9, seed: int = 0) -> pv.PolyData:
    """``count`` bumpy flaps hinged on the x axis: every hinge edge has ``count`` faces."""
    rng = np.random.default_rng(seed)
    points, faces = [], []
    for k in range(count):
        angle = 2 * np.pi * k / count
        base = len(points)
        for x in np.linspace(0, 2, 2 * n):
            for j, r in enumerate(np.linspace(0, 1, n)):
                bump = 0.0 if j == 0 else 0.03 * rng.standard_normal()
                points.append([x, r * np.cos(angle) - bump * np.sin(angle),
                               r * np.sin(angle) + bump * np.cos(angle)])  # fmt: skip
        for i in range(2 * n - 1):
            for j in range(n - 1):
                a = base + i * n + j
                faces += [(a, a + n, a + n + 1), (a, a + n + 1, a + 1)]
    return regular(points, faces)


def test_non_manifold_edges():
    mesh = fins()
    tri = prepare_mesh(mesh)
    assert non_manifold_edges(tri) == 2 * 9 - 1
    assert tri.report.welded_points == 2 * 2 * 9  # the hinge points of two of the three flaps
    assert_deforms_correctly(mesh)


def test_non_manifold_vertex_joining_two_spheres():
    a = np.asarray(bumpy_sphere(2, seed=3).points, float)
    b = np.asarray(bumpy_sphere(2, seed=4).points, float)
    i, j = int(np.argmax(a[:, 0])), int(np.argmin(b[:, 0]))
    b = b - b[j] + a[i]
    b[j] = a[i]  # exactly the same position: welded into one vertex
    faces = np.asarray(bumpy_sphere(2).regular_faces)
    mesh = regular(np.vstack([a, b]), np.vstack([faces, faces + len(a)]))
    tri = prepare_mesh(mesh)
    assert tri.report.welded_points == 1 and len(np.unique(components(tri))) == 1
    assert_deforms_correctly(mesh)


def test_degenerate_and_duplicate_triangles_change_nothing():
    clean = bumpy_sphere(3)
    faces = np.asarray(clean.regular_faces)
    points = np.asarray(clean.points, float)
    twin = len(points)  # a second point exactly on point 0: faces through both are degenerate
    extra = [faces[5], faces[9][::-1], faces[9][[1, 2, 0]],  # duplicates, either orientation
             [0, 0, 7], [3, 8, 3], [0, twin, faces[0][1]]]  # repeated vertices
    dirty = regular(np.vstack([points, points[:1]]), np.vstack([faces, extra]))
    tri = prepare_mesh(dirty)
    assert tri.report.duplicate_faces == 3 and tri.report.degenerate_faces == 3
    a, b = Deformer(clean, nodes=40), Deformer(dirty, nodes=40)
    np.testing.assert_array_equal(a.node_vertex_ids, b.node_vertex_ids)
    for d in (a, b):
        d.fix(d.node_vertex_ids[:4])
        d.move({int(d.node_vertex_ids[25]): d.rest_positions[25] * 1.3})
    out_a, out_b = np.asarray(a.deform().points), np.asarray(b.deform().points)
    np.testing.assert_allclose(out_b[: len(points)], out_a, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out_b[twin], out_b[0])  # the welded twin moves with point 0


def test_a_sliver_triangle_on_an_edge():
    """A nearly flat triangle on an edge of a closed mesh: non-manifold, tiny area, finite."""
    sphere = bumpy_sphere(2)
    points = np.asarray(sphere.points, float)
    faces = np.asarray(sphere.regular_faces)
    a, b = faces[0][:2]
    middle = 0.5 * (points[a] + points[b]) + 1e-9
    mesh = regular(np.vstack([points, middle]), np.vstack([faces, [[a, len(points), b]]]))
    assert_deforms_correctly(mesh)


# -- components ----------------------------------------------------------------------------------


def _component_motion(mesh: pv.PolyData, **options) -> tuple[np.ndarray, np.ndarray, Deformer]:
    """Move every node of the first component up; return each point's component and motion."""
    d = Deformer(mesh, nodes=40, **options)
    point_component = components(d.tri)[d.tri.user_to_vertex]
    node_component = point_component[d.node_vertex_ids]
    first = np.flatnonzero(node_component == 0)
    lift = 0.2 * d.tri.bbox_diagonal
    d.move({int(d.node_vertex_ids[i]): d.rest_positions[i] + [0, 0, lift] for i in first})
    motion = np.linalg.norm(np.asarray(d.deform().points) - np.asarray(mesh.points), axis=1)
    return point_component, motion / lift, d


def test_every_component_gets_nodes_and_an_unconstrained_one_stays_put():
    """Documented behaviour: a graph component with no constraint keeps R = I, T = 0 (it stays
    where it is; it does not follow the nearest constrained part)."""
    a = bumpy_sphere(2, seed=3)
    b = bumpy_sphere(2, seed=4).translate((3.0, 0.0, 0.0))
    faces = np.vstack([a.regular_faces, np.asarray(b.regular_faces) + a.n_points])
    mesh = regular(np.vstack([a.points, b.points]), faces)
    component, motion, d = _component_motion(mesh)
    counts = np.bincount(component[d.node_vertex_ids])
    assert len(counts) == 2 and counts.min() >= 4
    assert d.solver.n_components == 2
    np.testing.assert_allclose(motion[component == 0], 1.0, atol=1e-9)  # moved rigidly up
    assert motion[component == 1].max() <= 1e-12  # stayed put


def two_close_plates(gap: float = 0.05) -> pv.PolyData:
    """Two wavy plates ``gap`` apart: separate components, close in space."""
    meshes = []
    for z, seed in ((0.0, 1), (gap, 2)):
        plate = pv.Plane(center=(0, 0, z), i_resolution=20, j_resolution=20).triangulate()
        points = np.asarray(plate.points, float)
        points[:, 2] += 0.01 * np.random.default_rng(seed).standard_normal(len(points))
        meshes.append((points, np.asarray(plate.regular_faces)))
    (pa, fa), (pb, fb) = meshes
    return regular(np.vstack([pa, pb]), np.vstack([fa, fb + len(pa)]))


def test_unconstrained_component_does_not_follow_a_close_one():
    # The default blending is along the graph, so the other plate keeps its place.
    component, motion, _ = _component_motion(two_close_plates())
    assert motion[component == 1].max() <= 1e-9
    np.testing.assert_allclose(motion[component == 0], 1.0, atol=1e-6)


def test_euclidean_blending_lets_a_close_component_follow():
    # The paper's Euclidean K-nearest takes nodes of the close plate (why it is not the default).
    component, motion, _ = _component_motion(two_close_plates(), blending="euclidean")
    assert motion[component == 1].max() > 0.1


# -- units ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1e-3, 1e4])
def test_millimetres_and_kilometres_give_the_same_shape(scale):
    unit = bumpy_sphere(3)
    faces = np.asarray(unit.regular_faces)
    results = []
    for s in (1.0, scale):
        d = Deformer(regular(np.asarray(unit.points, float) * s, faces), nodes=40)
        d.fix(d.node_vertex_ids[:5])
        d.move({int(d.node_vertex_ids[20]): d.rest_positions[20] + s * np.array([0.3, 0.2, -0.1])})
        results.append(np.asarray(d.deform().points) / s)
        diagonal = d.tri.bbox_diagonal
        assert np.abs(d.node_positions()[:5] - d.rest_positions[:5]).max() <= 1e-9 * diagonal
    assert np.abs(results[1] - results[0]).max() <= 1e-9 * np.ptp(results[0], axis=0).max()
    assert_deforms_correctly(regular(np.asarray(unit.points, float) * scale, faces))


# -- the real meshes ---------------------------------------------------------------------------


@pytest.mark.realmesh
def test_camel_with_non_manifold_edges_and_holes():
    mesh = read_mesh(shared_mesh("camel_deftransfer_reference_21887v.obj"))
    tri = prepare_mesh(mesh)
    assert non_manifold_edges(tri) > 0 and boundary_loops(tri) >= 2
    assert tri.report.duplicate_faces > 0
    assert_deforms_correctly(mesh, nodes=100)


@pytest.mark.realmesh
def test_femur_stl_in_millimetres():
    mesh = read_mesh(shared_mesh("femur_gfxmorph_10156v.stl"))
    d = assert_deforms_correctly(mesh, nodes=100)
    assert 300 < d.tri.bbox_diagonal < 600  # millimetres


@pytest.mark.realmesh
def test_horse_with_a_slit_in_one_hoof():
    mesh = read_mesh(shared_mesh("horse_deftransfer_reference_8431v.obj"))
    assert boundary_loops(prepare_mesh(mesh)) == 2
    assert_deforms_correctly(mesh, nodes=100)
