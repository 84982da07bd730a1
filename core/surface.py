"""Points on the surface: the closest point of a triangle mesh, as a triangle and barycentric
coordinates (what a landmark binds to, ``core.deformer.Deformer.move_points``).

The closest point of a triangle (a, b, c) to p is found by Ericson's region tests (Real-Time
Collision Detection, 5.1.5): p projects onto a vertex region, an edge region or the face; the
result is β = (β_a, β_b, β_c) with β ≥ 0, Σ β = 1, and the point β_a a + β_b b + β_c c. Over a
mesh, only triangles whose bounding box is within the distance to the nearest vertex can hold a
closer point; of equally close triangles the first (lowest index) is taken, so a binding is a
function of the mesh and the point alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SurfacePoints:
    """Points bound to the surface.

    Attributes
    ----------
    faces : (n,) int64
        The triangle of each point (an index into the faces given).
    corners : (n, 3) int64
        That triangle's vertex ids.
    bary : (n, 3) float64
        Barycentric coordinates β (non-negative, summing to 1).
    closest : (n, 3) float64
        Σ_t β_t v_t, the closest surface point.
    distance : (n,) float64
        From each query point to its closest surface point.
    """

    faces: np.ndarray
    corners: np.ndarray
    bary: np.ndarray
    closest: np.ndarray
    distance: np.ndarray


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (f, 3) of the point of each triangle (a, b, c (f, 3)) closest to
    p (3,): Ericson's vertex, edge and face regions, tested in his order (the first that holds
    wins)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        total = va + vb + vc
        face = np.column_stack([va, vb, vc]) / np.where(total != 0, total, 1.0)[:, None]
        t_ab = d1 / np.where(d1 - d3 != 0, d1 - d3, 1.0)
        t_ac = d2 / np.where(d2 - d6 != 0, d2 - d6, 1.0)
        e_bc = (d4 - d3) + (d5 - d6)
        t_bc = (d4 - d3) / np.where(e_bc != 0, e_bc, 1.0)
    f = len(a)
    one = np.ones(f)
    zero = np.zeros(f)
    regions = [  # (condition, β) in Ericson's order
        ((d1 <= 0) & (d2 <= 0), np.column_stack([one, zero, zero])),
        ((d3 >= 0) & (d4 <= d3), np.column_stack([zero, one, zero])),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.column_stack([1 - t_ab, t_ab, zero])),
        ((d6 >= 0) & (d5 <= d6), np.column_stack([zero, zero, one])),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.column_stack([1 - t_ac, zero, t_ac])),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.column_stack([zero, 1 - t_bc, t_bc])),
    ]
    bary = face
    for condition, value in reversed(regions):
        bary = np.where(condition[:, None], value, bary)
    return bary


def closest_surface_points(
    vertices: np.ndarray, faces: np.ndarray, queries: np.ndarray
) -> SurfacePoints:
    """The closest point of the triangle mesh (vertices (n, 3), faces (f, 3)) to each query
    (q, 3), as a ``SurfacePoints``."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    queries = np.asarray(queries, dtype=np.float64).reshape(-1, 3)
    corners = vertices[faces]  # (f, 3, 3)
    low, high = corners.min(axis=1), corners.max(axis=1)
    out_faces = np.empty(len(queries), dtype=np.int64)
    out_bary = np.empty((len(queries), 3))
    for i, p in enumerate(queries):  # a few landmarks; each query is vectorised over faces
        bound = np.sqrt(((vertices - p) ** 2).sum(axis=1).min())
        gap = np.maximum(np.maximum(low - p, p - high), 0.0)
        candidates = np.flatnonzero((gap**2).sum(axis=1) <= bound * bound * (1 + 1e-12))
        tri = corners[candidates]
        bary = closest_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
        points = np.einsum("fk,fka->fa", bary, tri)
        best = int(np.argmin(((points - p) ** 2).sum(axis=1)))
        out_faces[i] = candidates[best]
        out_bary[i] = bary[best]
    closest = np.einsum("nk,nka->na", out_bary, corners[out_faces])
    return SurfacePoints(
        faces=out_faces,
        corners=faces[out_faces],
        bary=out_bary,
        closest=closest,
        distance=np.linalg.norm(queries - closest, axis=1),
    )
