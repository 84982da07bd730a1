"""Quality measures of a deformation: a full-resolution reference and local distortion.

Plain functions over arrays; ``edgedeform compare`` (``app/commands/compare.py``) runs them over
the variants of the method. All measures are taken on the clean, welded mesh (``TriMesh.vertices``
and ``TriMesh.faces``): rest positions p, deformed positions p', faces F, and the unique edges E of
F. Every relative measure is dimensionless, so numbers compare across meshes of any scale.

Against a reference (``reference_distance``), q the reference positions, D the diagonal of the rest
bounding box::

    d_j = ‖p'_j − q_j‖ ,   mean_j d_j / D ,   max_j d_j / D

The reference (``arap_reference``) is Open3D's ``deform_as_rigid_as_possible`` (Sorkine & Alexa
2007, cotangent "spokes" energy, local/global iterations from the rest shape) on the whole mesh,
with the constrained vertices as hard position constraints.

Local distortion against the rest shape (``distortion``):

- edge length change, per edge (i, j) ∈ E::

      ε_ij = | ‖p'_i − p'_j‖ / ‖p_i − p_j‖ − 1 |

  reported as mean and 95th percentile. A uniform scale by s gives ε = |s − 1| everywhere.

- ARAP energy per vertex after the best local rotation (``core.distortion``, shared with the GUI's
  colouring), N(i) the 1-ring, e_ij = p_j − p_i and
  e'_ij = p'_j − p'_i::

      R_i = argmin_{R ∈ SO(3)} Σ_{j ∈ N(i)} ‖e'_ij − R e_ij‖²   (Kabsch: SVD of Σ e_ij e'_ijᵀ)
      a_i = sqrt( Σ_j ‖e'_ij − R_i e_ij‖² / Σ_j ‖e_ij‖² )

  a relative RMS edge error with the rotation taken out: 0 for a rigid motion, |s − 1| for a
  uniform scale by s (the best rotation of s·e is I). Reported as mean and 95th percentile.

- normal deviation per face f = (a, b, c), after removing the best rotation of the face's
  neighbourhood (R_f from S_f = S_a + S_b + S_c, the union of the three 1-rings), n_f and n'_f
  the unit face normals::

      θ_f = angle(n'_f, R_f n_f)      (degrees; mean and 95th percentile)

  It is 0 for any similarity transform and measures how much fine detail turns against its
  surroundings (wrinkles, dents, flattened features).

- area change: total A'/A − 1 (signed) and the mean per-face |A'_f / A_f − 1|. A uniform
  scale by s gives s² − 1 and |s² − 1|.
"""

from __future__ import annotations

import numpy as np
from edgedeform.core.distortion import arap_energy, kabsch_rotations, local_rotations
from edgedeform.core.meshops import face_area_vectors, unique_edges

DISTORTION_KEYS = (
    "edge_mean", "edge_p95", "arap_mean", "arap_p95", "normal_mean_deg", "normal_p95_deg",
    "area_change", "face_area_change",
)  # fmt: skip


def face_normals_and_areas(
    vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (f, 3) (zero for degenerate faces) and face areas (f,)."""
    cross = face_area_vectors(vertices, faces)
    norm = np.linalg.norm(cross, axis=1)
    normals = np.divide(cross, norm[:, None], out=np.zeros_like(cross), where=norm[:, None] > 0)
    return normals, 0.5 * norm


def edge_length_change(rest: np.ndarray, deformed: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per-edge relative length change ε_ij = |ℓ'_ij / ℓ_ij − 1| (e,); zero-length edges give 0."""
    rest_len = np.linalg.norm(rest[edges[:, 1]] - rest[edges[:, 0]], axis=1)
    new_len = np.linalg.norm(deformed[edges[:, 1]] - deformed[edges[:, 0]], axis=1)
    ratio = np.divide(new_len, rest_len, out=np.ones_like(rest_len), where=rest_len > 0)
    return np.abs(ratio - 1.0)


def normal_deviation(
    rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray, covariances: np.ndarray
) -> np.ndarray:
    """Per-face angle θ_f in degrees between n'_f and R_f n_f (see module)."""
    rotations = kabsch_rotations(covariances[faces].sum(axis=1))
    n_rest, _ = face_normals_and_areas(rest, faces)
    n_new, _ = face_normals_and_areas(deformed, faces)
    turned = np.einsum("fab,fb->fa", rotations, n_rest)
    sine = np.linalg.norm(np.cross(turned, n_new), axis=1)
    cosine = np.einsum("fa,fa->f", turned, n_new)
    return np.degrees(np.arctan2(sine, cosine))


def area_change(
    rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray
) -> tuple[float, np.ndarray]:
    """Total relative area change A'/A − 1 and per-face |A'_f / A_f − 1| (f,)."""
    _, a_rest = face_normals_and_areas(rest, faces)
    _, a_new = face_normals_and_areas(deformed, faces)
    per_face = np.abs(np.divide(a_new, a_rest, out=np.ones_like(a_rest), where=a_rest > 0) - 1.0)
    return float(a_new.sum() / a_rest.sum() - 1.0), per_face


def distortion(
    rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray
) -> tuple[dict[str, float], np.ndarray]:
    """All local distortion measures of ``deformed`` against ``rest`` (same faces).

    Returns
    -------
    summary : dict
        ``DISTORTION_KEYS``: edge_mean, edge_p95 (ε), arap_mean, arap_p95 (a), normal_mean_deg,
        normal_p95_deg (θ), area_change (signed total), face_area_change (mean per face).
    per_vertex : (n,) float
        a_i, the per-vertex ARAP energy (for colour maps).
    """
    rest = np.asarray(rest, dtype=np.float64)
    deformed = np.asarray(deformed, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    edges = unique_edges(faces)
    eps = edge_length_change(rest, deformed, edges)
    rotations, covariances = local_rotations(rest, deformed, edges)
    energy = arap_energy(rest, deformed, edges, rotations)
    theta = normal_deviation(rest, deformed, faces, covariances)
    total_area, face_area = area_change(rest, deformed, faces)
    summary = {
        "edge_mean": float(eps.mean()),
        "edge_p95": float(np.percentile(eps, 95)),
        "arap_mean": float(energy.mean()),
        "arap_p95": float(np.percentile(energy, 95)),
        "normal_mean_deg": float(theta.mean()),
        "normal_p95_deg": float(np.percentile(theta, 95)),
        "area_change": total_area,
        "face_area_change": float(face_area.mean()),
    }
    return summary, energy


def reference_distance(
    deformed: np.ndarray, reference: np.ndarray, diagonal: float
) -> dict[str, float]:
    """Mean and max vertex distance ‖p'_j − q_j‖ divided by ``diagonal`` (the rest bbox's)."""
    d = np.linalg.norm(np.asarray(deformed, float) - np.asarray(reference, float), axis=1)
    return {"mean": float(d.mean() / diagonal), "max": float(d.max() / diagonal)}


def arap_reference(
    vertices: np.ndarray,
    faces: np.ndarray,
    constrained: np.ndarray,
    positions: np.ndarray,
    iterations: int = 200,
) -> np.ndarray:
    """Open3D's as-rigid-as-possible deformation of the whole mesh (n, 3).

    Parameters
    ----------
    vertices, faces : the clean mesh (indices of ``constrained`` refer to ``vertices``).
    constrained : (c,) int
        Vertices held at ``positions`` (hard constraints).
    positions : (c, 3) float
    iterations : int
        Local/global iterations (Open3D runs exactly this many; there is no early stop).
    """
    import open3d as o3d  # slow import; only when a reference is asked for

    constrained = np.asarray(constrained, dtype=np.int64).reshape(-1)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(constrained) != len(positions):
        raise ValueError("one position per constrained vertex is needed")
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.ascontiguousarray(vertices, dtype=np.float64)),
        o3d.utility.Vector3iVector(np.ascontiguousarray(faces, dtype=np.int32)),
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        result = mesh.deform_as_rigid_as_possible(
            o3d.utility.IntVector(constrained.astype(np.int32).tolist()),
            o3d.utility.Vector3dVector(np.ascontiguousarray(positions)),
            max_iter=int(iterations),
        )
    return np.asarray(result.vertices, dtype=np.float64)


def keypoint_constraints(deformer) -> tuple[np.ndarray, np.ndarray]:
    """A ``Deformer``'s constraints as clean-mesh vertex ids and positions.

    Fixed key points' vertices at their rest positions, moved ones at their targets — the same
    constraints the deformer solves, in the form ``arap_reference`` takes.
    """
    state = deformer.node_state()
    fixed = np.flatnonzero(state == 1)
    targets = deformer.moved_targets  # {user vertex id: target}, in node order
    moved_users = np.array(list(targets), dtype=np.int64)
    ids = np.concatenate(
        [deformer.node_vertices[fixed], deformer.tri.user_to_vertex[moved_users]]
    ).astype(np.int64)
    positions = np.concatenate(
        [deformer.rest_positions[fixed], np.array(list(targets.values())).reshape(-1, 3)]
    )
    return ids, positions


def clean_points(deformer, user_points: np.ndarray) -> np.ndarray:
    """User-ordered points (n_user, 3) → the clean mesh's vertex order (n, 3)."""
    return np.asarray(user_points, dtype=np.float64)[deformer.tri.vertex_to_user]
