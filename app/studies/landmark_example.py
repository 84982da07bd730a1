"""The femur landmark example of ``docs/QUALITY.md`` (issue 17), against a thin-plate spline.

    python -m edgedeform.app.studies.landmark_example OUT_DIR [--mesh FEMUR.stl]

Writes, into OUT_DIR, the landmark files of the case (three landmarks inside triangles of the
proximal end moved 12 mm along x, three hold points at the condyles; Slicer markups in RAS, as
Slicer would export them), runs ``edgedeform warp`` on them (the library path of the command:
``core.session.build_deformer``), and warps the same scan with the tool landmark users have
today: a thin-plate spline of the landmark displacements
(``scipy.interpolate.RBFInterpolator(kernel="thin_plate_spline")``, what Slicer's landmark
warps do), once from the six landmarks alone (the three hold points with zero displacement) and
once with every vertex of the held region as a zero-displacement control point. Prints a
Markdown table (landmark residual, how far the held region moved, local distortion, time) and
writes ``femur-landmarks.json`` and the session ``femur-landmarks.session.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

LABELS = ("head", "greater trochanter", "neck")
HOLD_LABELS = ("condyle 1", "condyle 2", "condyle 3")
MOVE = np.array([12.0, 0.0, 0.0])
HOLD_RADIUS = 40.0


def case_points(tri) -> tuple[np.ndarray, np.ndarray]:
    """(at (3, 3), holds (3, 3)): landmarks inside triangles of the top 40 mm (barycentric
    coordinates away from every corner), hold points at face centres of the lowest 30 mm."""
    z = tri.vertices[:, 2]
    centroids = tri.vertices[tri.faces].mean(axis=1)
    rng = np.random.default_rng(1)
    top = rng.choice(np.flatnonzero(centroids[:, 2] > z.max() - 40), 3, replace=False)
    bary = np.array([[0.2, 0.3, 0.5], [0.6, 0.25, 0.15], [0.1, 0.45, 0.45]])
    at = np.einsum("nk,nka->na", bary, tri.vertices[tri.faces[top]])
    holds = centroids[rng.choice(np.flatnonzero(centroids[:, 2] < z.min() + 30), 3,
                                 replace=False)]  # fmt: skip
    return at, holds


def main(argv=None) -> int:
    from edgedeform.app.paths import shared_mesh
    from edgedeform.core.distortion import VertexDistortion
    from edgedeform.core.intake import prepare_mesh, read_mesh
    from edgedeform.core.landmarks import markups_json
    from edgedeform.core.regions import Region, SessionLandmark
    from edgedeform.core.session import Session, build_deformer, save_session
    from scipy.interpolate import RBFInterpolator

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--mesh", type=Path, default=shared_mesh("femur_gfxmorph_10156v.stl"))
    args = parser.parse_args(argv)
    if args.mesh is None or not Path(args.mesh).is_file():
        raise SystemExit("the femur scan is not available (../shared/meshes)")
    args.out.mkdir(parents=True, exist_ok=True)
    mesh = read_mesh(args.mesh)
    tri = prepare_mesh(mesh)
    at, holds = case_points(tri)
    ras = np.array([-1.0, -1.0, 1.0])
    files = {}
    for name, labels, points in (("from", LABELS, at), ("to", LABELS, at + MOVE),
                                 ("hold", HOLD_LABELS, holds)):  # fmt: skip
        files[name] = args.out / f"femur-{name}.mrk.json"
        files[name].write_text(markups_json(labels, points * ras, "RAS"))
    session = Session(
        mesh=Path(args.mesh).resolve(),
        regions=[Region("condyles", "landmarks", HOLD_RADIUS, path=files["hold"])],
        landmarks=[SessionLandmark(label, tuple(a), tuple(a + MOVE))
                   for label, a in zip(LABELS, at.tolist(), strict=True)],
    )  # fmt: skip
    save_session(session, args.out / "femur-landmarks.session.json")
    rest = np.asarray(mesh.points, dtype=np.float64)
    held = np.zeros(len(rest), dtype=bool)
    for point in holds:
        held |= np.linalg.norm(rest - point, axis=1) <= HOLD_RADIUS
    distortion = VertexDistortion(tri.vertices, tri.faces, tri.user_to_vertex)

    def measure(name: str, points: np.ndarray, reached: np.ndarray, seconds: float) -> dict:
        a = distortion(points)
        return {"method": name,
                "landmark_max_mm": float(np.linalg.norm(reached - at - MOVE, axis=1).max()),
                "held_max_mm": float(np.linalg.norm(points[held] - rest[held], axis=1).max()),
                "held_mean_mm": float(np.linalg.norm(points[held] - rest[held], axis=1).mean()),
                "distortion_mean_pct": float(100 * a.mean()),
                "distortion_p95_pct": float(100 * np.percentile(a, 95)), "seconds": seconds}

    rows = []
    start = time.perf_counter()
    deformer = build_deformer(session)
    ours = np.asarray(deformer.deform().points, dtype=np.float64)
    seconds = time.perf_counter() - start
    rows.append(measure("edgedeform warp (200 nodes, per-handle E_con)", ours,
                        deformer.point_positions(ours), seconds))  # fmt: skip
    for name, controls, values in (
        ("thin-plate spline, 6 landmarks", np.vstack([at, holds]),
         np.vstack([np.tile(MOVE, (3, 1)), np.zeros((3, 3))])),
        (f"thin-plate spline, 3 landmarks + {int(held.sum())} held vertices",
         np.vstack([at, rest[held]]), np.vstack([np.tile(MOVE, (3, 1)),
                                                 np.zeros((int(held.sum()), 3))])),
    ):  # fmt: skip
        start = time.perf_counter()
        spline = RBFInterpolator(controls, values, kernel="thin_plate_spline")
        points = rest + spline(rest)
        seconds = time.perf_counter() - start
        # The landmark's position on the warped surface: its barycentric point (as for ours).
        reached = np.array([h.bary @ points[h.corners] for h in deformer.points.values()])
        rows.append(measure(name, points, reached, seconds))
    (args.out / "femur-landmarks.json").write_text(json.dumps(rows, indent=2) + "\n")
    print("| method | landmark residual, max mm | held region moved, max / mean mm | "
          "distortion a_i mean / p95 % | seconds |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['method']} | {r['landmark_max_mm']:.2g} | {r['held_max_mm']:.3g} / "
              f"{r['held_mean_mm']:.3g} | {r['distortion_mean_pct']:.3f} / "
              f"{r['distortion_p95_pct']:.3f} | {r['seconds']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
