"""Time ``read_mesh`` on a binary PLY whose faces have mixed sizes (issue 21).

    python tools/bench_ply_mixed.py [--faces 600000] [--intake OTHER_INTAKE.py]

Writes a binary little-endian PLY of 200,000 random vertices and ``--faces`` faces, half
triangles and half quads (11.4 MB at 600,000), into a temporary folder, reads it once to warm
the compiled code, then times one ``read_mesh`` and prints the seconds and the process's peak
RSS. ``--intake`` loads another version of ``core/intake.py`` instead (e.g. ``git show
9300bb2:core/intake.py > old.py``: the row-by-row walk before issue 21), for a side-by-side run.
"""

from __future__ import annotations

import argparse
import importlib.util
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def mixed_ply(path: Path, n_points: int, n_faces: int) -> None:
    rng = np.random.default_rng(0)
    points = rng.random((n_points, 3)).astype("<f4")
    lengths = np.where(rng.random(n_faces) < 0.5, 3, 4)
    corners = rng.integers(0, n_points, size=(n_faces, 4)).astype("<i4")
    sizes = 1 + 4 * lengths
    body = np.zeros(int(sizes.sum()), np.uint8)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    body[starts] = lengths
    for c in range(4):
        has = lengths > c
        at = starts[has] + 1 + 4 * c
        body[(at[:, None] + np.arange(4)).ravel()] = corners[has, c].view(np.uint8)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n_points}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {n_faces}\nproperty list uchar int vertex_indices\nend_header\n")
    path.write_bytes(header.encode() + points.tobytes() + body.tobytes())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=600_000)
    parser.add_argument("--intake", type=Path, help="another core/intake.py to time instead")
    args = parser.parse_args()
    if args.intake:
        spec = importlib.util.spec_from_file_location("other_intake", args.intake)
        intake = importlib.util.module_from_spec(spec)
        sys.modules["other_intake"] = intake
        spec.loader.exec_module(intake)
    else:
        from edgedeform.core import intake
    with tempfile.TemporaryDirectory() as folder:
        warm, path = Path(folder) / "warm.ply", Path(folder) / "mixed.ply"
        mixed_ply(warm, 100, 100)
        mixed_ply(path, 200_000, args.faces)
        intake.read_mesh(warm)
        start = time.perf_counter()
        mesh = intake.read_mesh(path)
        seconds = time.perf_counter() - start
        size = path.stat().st_size
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(f"{size / 1e6:.1f} MB, {mesh.n_cells} triangles: {seconds:.2f} s, peak RSS {peak:.2f} GB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
