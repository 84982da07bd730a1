"""The level-of-detail proxy drawn while the mouse drags: a decimated copy of the surface.

Why: under software OpenGL (Mesa llvmpipe, the 2-core test machine) a frame's cost is the
surface's triangles and the pixels they cover, not our solve (see docs/BENCHMARKS.md, "GUI
frame time"): the 48k horse's 97k triangles take about 200 ms to draw where a 2k-triangle copy
takes 55 ms and nothing at all 2 ms. So while the pointer moves, the window draws a copy with
about ``PROXY_FACES`` triangles, deformed by the *same* node transforms as the full mesh, and
the full-resolution result (``EditModel.exact_frame``) replaces it on release.

The copy comes from ``vtkQuadricClustering`` (Lindstrom 2000: one representative point per
cell of a uniform grid, placed by the cell's quadric), linear in the mesh size (about a second at
1M vertices), computed once per graph. Its skin is computed once as well: every proxy vertex
takes the skin row (K node ids and weights, Eq. 3–4) of the nearest full-mesh vertex, so it
follows the full mesh's blending mode (Euclidean or graph-nearest nodes) exactly and a proxy
vertex that coincides with a mesh vertex moves exactly as that vertex does. Its rest normals
come from its own faces (``core.skin.vertex_normals``) and are blended per frame like the full
mesh's (``blend_normals``), so nothing is recomputed per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from edgedeform.core.skin import Skin, blend_normals, blend_points, nearest_nodes

PROXY_FACES = 8_000  # triangles of the drag proxy (about; the clustering grid is cubic)
FACES_PER_AREA = 2.6
# Meshes with fewer triangles are drawn as they are: a proxy of about PROXY_FACES would not be
# much lighter. 1.5 × PROXY_FACES gives the 8k sample creature (16k triangles) one too: drawn in
# full it dragged at 18.6 fps where the proxied horses reach 27–29 (issue 22, item 13).
PROXY_MIN_FACES = 12_000


@dataclass(frozen=True)
class Proxy:
    """A decimated rest surface with its skin.

    Attributes
    ----------
    points : (p, 3) float64
        Rest positions of the proxy vertices.
    faces : (f, 3) int64
        Triangles over ``points``.
    normals : (p, 3) float64
        Unit rest normals (area-weighted from ``faces``).
    source : (p,) int64
        User vertex id whose skin row each proxy vertex uses (the nearest mesh vertex).
    skin : core.skin.Skin
        ``(p, K)`` node ids and weights: the rows of the full skin at ``source``.
    """

    points: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    source: np.ndarray
    skin: Skin

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def decimate(
    points: np.ndarray, faces: np.ndarray, target_faces: int
) -> tuple[np.ndarray, np.ndarray]:
    """(points (p, 3), faces (f, 3)) of a copy with about ``target_faces`` triangles.

    ``vtkQuadricClustering`` on a cubic grid; the divisions per axis are chosen from the bounding
    box so the grid has about ``target_faces / 2`` occupied cells on a surface (a surface
    occupies about a cell count proportional to its area / cell²). Deterministic.
    """
    import pyvista as pv
    from vtkmodules.vtkFiltersCore import vtkQuadricClustering

    mesh = pv.PolyData.from_regular_faces(np.asarray(points, dtype=np.float64),
                                          np.asarray(faces, dtype=np.int64))  # fmt: skip
    tri = np.asarray(points, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())  # fmt: skip
    # A cell of side h holds about h² of the area and gives about FACES_PER_AREA triangles
    # (measured: 2.6 on the horse and a torus).
    side = np.sqrt(max(area, 1e-300) * FACES_PER_AREA / max(int(target_faces), 8))
    extent = np.ptp(np.asarray(points, dtype=np.float64), axis=0)
    divisions = [int(max(2, min(2048, np.ceil(e / side)))) for e in extent]
    clustering = vtkQuadricClustering()
    clustering.SetInputData(mesh)
    clustering.SetNumberOfDivisions(*divisions)
    clustering.AutoAdjustNumberOfDivisionsOff()
    clustering.UseInputPointsOff()
    clustering.CopyCellDataOff()
    clustering.Update()
    out = pv.wrap(clustering.GetOutput())
    out = out.triangulate()
    faces_out = np.asarray(out.regular_faces, dtype=np.int64).reshape(-1, 3)
    keep = (
        (faces_out[:, 0] != faces_out[:, 1])
        & (faces_out[:, 1] != faces_out[:, 2])
        & (faces_out[:, 0] != faces_out[:, 2])
    )
    return np.array(out.points, dtype=np.float64), faces_out[keep]


def face_normals_at_vertices(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(p, 3) unit area-weighted vertex normals Σ_{f ∋ v} (b − a) × (c − a), zero where no face
    (as ``core.skin.vertex_normals``, for a bare points/faces pair)."""
    tri = points[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    corners = faces.ravel()
    weights = np.repeat(cross, 3, axis=0)
    acc = np.column_stack(
        [np.bincount(corners, weights=weights[:, a], minlength=len(points)) for a in range(3)]
    )
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def build_proxy(tri, skin: Skin, target_faces: int = PROXY_FACES) -> Proxy:
    """The drag proxy of a clean mesh (``core.intake.TriMesh``) with its full ``skin`` ((n_user,
    K) rows over the user's points); see the module docstring."""
    points, proxy_faces = decimate(tri.vertices, tri.faces, target_faces)
    nearest, _ = nearest_nodes(points, tri.vertices, 1)
    source = np.asarray(tri.vertex_to_user, dtype=np.int64)[nearest[:, 0]]
    proxy_skin = Skin(
        node_ids=np.ascontiguousarray(skin.node_ids[source]),
        weights=np.ascontiguousarray(skin.weights[source]),
    )
    normals = face_normals_at_vertices(points, proxy_faces)
    return Proxy(points, proxy_faces, normals, source, proxy_skin)


def deform_proxy(
    proxy: Proxy, rest_positions: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(points (p, 3), unit normals (p, 3)) of the proxy under node transforms R (m, 3, 3),
    T (m, 3) at rest positions P (m, 3): Eq. 4 for points, Σ w_i cof(R_i) n for normals."""
    points = blend_points(proxy.points, proxy.skin, rest_positions, rotations, translations)
    normals = blend_normals(proxy.normals, proxy.skin, rotations)
    return points, normals
