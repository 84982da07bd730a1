"""Regenerate the sample meshes in this folder: bar.ply, creature.ply and frog.ply.

Run from the repository root::

    .venv/bin/python sample_meshes/make_samples.py            # all three
    .venv/bin/python sample_meshes/make_samples.py creature   # only one

Everything is deterministic: no random numbers, fixed grid sizes and filter parameters, and the
frog volume comes from ``pyvista.examples.load_frog_tissues()``, which ships inside the pyvista
wheel (no download). Each mesh is written as a binary little-endian PLY holding only float32
points and triangles, after checking that it is one closed, edge- and vertex-manifold component
with outward normals.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pyvista as pv

HERE = Path(__file__).resolve().parent

# --------------------------------------------------------------------------------------------
# bar: a closed 10 x 1 x 1 box along x, triangulated on a uniform 0.1 grid (4,202 vertices).
# --------------------------------------------------------------------------------------------

BAR_LENGTH = 10.0
BAR_WIDTH = 1.0
BAR_SPACING = 0.1


def make_bar() -> pv.PolyData:
    """Closed rectangular bar centred at the origin, long axis x, near-uniform right triangles.

    The surface of a ``(101, 11, 11)`` point grid is split into quads, each quad into two
    triangles, so the triangle size is the same on the long sides and the end caps.
    """
    n_long = round(BAR_LENGTH / BAR_SPACING) + 1
    n_short = round(BAR_WIDTH / BAR_SPACING) + 1
    grid = pv.ImageData(
        dimensions=(n_long, n_short, n_short),
        spacing=(BAR_SPACING,) * 3,
        origin=(-BAR_LENGTH / 2, -BAR_WIDTH / 2, -BAR_WIDTH / 2),
    )
    surface = grid.extract_surface(algorithm="dataset_surface").triangulate()
    return surface.clean()


# --------------------------------------------------------------------------------------------
# creature: a four-legged animal as a smooth union of an ellipsoid body and capsules.
# --------------------------------------------------------------------------------------------

CREATURE_SPACING = 0.035  # grid step of the signed-distance samples
CREATURE_BLEND = 0.18  # radius of the smooth union at the joints
CREATURE_TARGET_POINTS = 8000

# (start, end, radius) of each capsule; x forward, z up, the feet stand on z = -2.
CREATURE_CAPSULES = [
    ((0.95, 0.48, -0.35), (1.05, 0.55, -1.75), 0.24),  # front left leg
    ((0.95, -0.48, -0.35), (1.05, -0.55, -1.75), 0.24),  # front right leg
    ((-0.95, 0.48, -0.35), (-1.10, 0.55, -1.75), 0.26),  # hind left leg
    ((-0.95, -0.48, -0.35), (-1.10, -0.55, -1.75), 0.26),  # hind right leg
    ((1.35, 0.0, 0.25), (2.05, 0.0, 1.25), 0.27),  # neck
    ((2.05, 0.0, 1.35), (2.75, 0.0, 1.20), 0.38),  # head
    ((-1.55, 0.0, 0.20), (-2.65, 0.0, 0.75), 0.13),  # tail
]
CREATURE_BODY_RADII = (1.65, 0.78, 0.62)  # ellipsoid semi-axes, centred at the origin


def _capsule_distance(points: np.ndarray, a, b, radius: float) -> np.ndarray:
    """Signed distance (N,) from points (N, 3) to the capsule around segment a-b."""
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    ap = points - a
    t = np.clip(ap @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(ap - t[:, None] * ab, axis=1) - radius


def _ellipsoid_distance(points: np.ndarray, radii) -> np.ndarray:
    """Approximate signed distance (N,) to an origin-centred ellipsoid (Quilez's bound)."""
    radii = np.asarray(radii, dtype=float)
    k0 = np.linalg.norm(points / radii, axis=1)
    k1 = np.linalg.norm(points / radii**2, axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _smooth_union(d1: np.ndarray, d2: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields with blend radius k."""
    h = np.clip(0.5 + 0.5 * (d2 - d1) / k, 0.0, 1.0)
    return d2 * (1.0 - h) + d1 * h - k * h * (1.0 - h)


def make_creature() -> pv.PolyData:
    """Contour the creature's distance field, smooth it and decimate it to about 8,000 points."""
    lo = np.array([-3.0, -1.2, -2.2])
    hi = np.array([3.4, 1.2, 1.9])
    dims = np.ceil((hi - lo) / CREATURE_SPACING).astype(int) + 1
    grid = pv.ImageData(dimensions=dims, spacing=(CREATURE_SPACING,) * 3, origin=lo)
    points = np.asarray(grid.points)
    distance = _ellipsoid_distance(points, CREATURE_BODY_RADII)
    for a, b, radius in CREATURE_CAPSULES:
        distance = _smooth_union(distance, _capsule_distance(points, a, b, radius), CREATURE_BLEND)
    grid.point_data["distance"] = distance
    surface = grid.contour([0.0], scalars="distance", method="flying_edges")
    surface = surface.connectivity("largest").clean()
    surface = surface.smooth_taubin(n_iter=30, pass_band=0.05)
    return _decimate_to(surface, CREATURE_TARGET_POINTS)


# --------------------------------------------------------------------------------------------
# frog: the liver of pyvista's frog tissue segmentation (label 10), shipped with pyvista.
# --------------------------------------------------------------------------------------------

FROG_LABEL = 10  # liver, in the label table of VTK's frog segmentation example
FROG_TARGET_POINTS = 10000


def make_frog() -> pv.PolyData:
    """Contour one organ of the frog label volume, keep the largest piece, smooth, decimate.

    The binary mask is cropped to the organ, padded with 3 empty voxels so the surface closes,
    blurred with a Gaussian (sigma 1.6 voxels) to remove the voxel staircase, contoured at 0.5,
    reduced to its largest connected component, Taubin-smoothed and decimated.
    """
    from pyvista import examples

    volume = examples.load_frog_tissues()
    labels = np.asarray(volume.active_scalars).reshape(volume.dimensions[::-1])  # (z, y, x)
    mask = labels == FROG_LABEL
    zs, ys, xs = np.nonzero(mask)
    lo = np.array([xs.min(), ys.min(), zs.min()])
    hi = np.array([xs.max(), ys.max(), zs.max()])
    pad = 3
    crop = mask[lo[2] : hi[2] + 1, lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
    crop = np.pad(crop, pad).astype(np.float32)
    spacing = np.array(volume.spacing)
    image = pv.ImageData(
        dimensions=crop.shape[::-1],
        spacing=spacing,
        origin=np.array(volume.origin) + (lo - pad) * spacing,
    )
    image.point_data["mask"] = crop.ravel()
    image = image.gaussian_smooth(std_dev=1.6, radius_factor=2.5, scalars="mask")
    surface = image.contour([0.5], method="flying_edges")
    surface = surface.connectivity("largest").clean()
    surface = surface.smooth_taubin(n_iter=60, pass_band=0.05)
    surface = _decimate_to(surface, FROG_TARGET_POINTS)
    # Centre at the origin and scale to unit-ish size so it sits beside the other samples.
    surface.points = (surface.points - np.asarray(surface.center)) / 20.0
    return surface


# --------------------------------------------------------------------------------------------
# shared steps
# --------------------------------------------------------------------------------------------


def _decimate_to(surface: pv.PolyData, target_points: int) -> pv.PolyData:
    """Quadric decimation (vtkQuadricDecimation) to about target_points points, then cleaned.

    ``decimate_pro`` with topology preservation left non-manifold edges on the frog; the quadric
    decimation did not, and ``check_closed_manifold`` verifies every result anyway.
    """
    reduction = 1.0 - target_points / surface.n_points
    if reduction <= 0.0:
        return surface
    return surface.decimate(reduction, volume_preservation=True).clean()


def finish(surface: pv.PolyData) -> pv.PolyData:
    """Strip arrays, orient faces outward, store float32 points and an all-triangle face list."""
    surface = pv.PolyData(np.asarray(surface.points, dtype=float), surface.faces)
    surface = surface.compute_normals(
        cell_normals=True,
        point_normals=False,
        split_vertices=False,
        auto_orient_normals=True,
        consistent_normals=True,
    )
    out = pv.PolyData(surface.points.astype(np.float32), surface.faces)
    return out


def check_closed_manifold(surface: pv.PolyData, name: str) -> str:
    """Raise ValueError unless surface is one closed, manifold, outward triangle mesh."""
    import open3d as o3d

    faces = surface.regular_faces
    if not surface.is_all_triangles:
        raise ValueError(f"{name}: not all triangles")
    n_regions = len(np.unique(surface.connectivity("all")["RegionId"]))
    if n_regions != 1:
        raise ValueError(f"{name}: {n_regions} connected components")
    tm = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(surface.points, dtype=float)),
        o3d.utility.Vector3iVector(faces.astype(np.int32)),
    )
    checks = {
        "edge manifold": tm.is_edge_manifold(allow_boundary_edges=False),
        "vertex manifold": tm.is_vertex_manifold(),
        "watertight": tm.is_watertight(),
        "oriented": tm.is_orientable(),
        "self-intersection free": not tm.is_self_intersecting(),
    }
    failed = [k for k, ok in checks.items() if not ok]
    if failed:
        raise ValueError(f"{name}: not {', '.join(failed)}")
    if surface.volume <= 0:
        raise ValueError(f"{name}: faces point inward")
    areas = surface.compute_cell_sizes(length=False, volume=False)["Area"]
    if areas.min() <= 0:
        raise ValueError(f"{name}: degenerate triangles")
    euler = surface.n_points - 3 * surface.n_cells // 2 + surface.n_cells  # closed: E = 3F/2
    return (
        f"{name}: {surface.n_points} points, {surface.n_cells} triangles, genus "
        f"{(2 - euler) // 2}, bounds {np.round(surface.bounds, 3).tolist()}"
    )


MAKERS = {"bar": make_bar, "creature": make_creature, "frog": make_frog}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"any of {', '.join(MAKERS)}")
    parser.add_argument("--out", type=Path, default=HERE, help="output folder (default: here)")
    args = parser.parse_args(argv)
    names = args.names or list(MAKERS)
    unknown = sorted(set(names) - set(MAKERS))
    if unknown:
        parser.error(f"unknown mesh {', '.join(unknown)}; choose from {', '.join(MAKERS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for name in names:
        surface = finish(MAKERS[name]())
        print(check_closed_manifold(surface, name))
        path = args.out / f"{name}.ply"
        surface.save(path, binary=True, recompute_normals=False)  # points and faces only
        reread = pv.read(path)
        if not (
            np.array_equal(reread.points, surface.points)
            and np.array_equal(reread.regular_faces, surface.regular_faces)
        ):
            raise RuntimeError(f"{path} does not read back as written")
        print(f"  wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
