"""The measurements behind ``app.checks.images.ImageTolerance`` (docs/QUALITY.md, "Image
tolerance"): the sample bar's demo session rendered unchanged by Mesa's two software rasterisers
(llvmpipe, the default, and softpipe, a stand-in for "another install"), and with every handle
target moved by a fraction of the bar's length, at three image sizes and two views; each against
the llvmpipe render of the unchanged session.

    python tools/image_tolerance_study.py --out out/tolerance   # prints a markdown table

softpipe renders run in a child process (``GALLIUM_DRIVER=softpipe``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

SIZES = ((400, 300), (800, 600), (1600, 1200))
CAMERAS = ("iso", "front")
MOVES = ((0.005, 0), (0.005, 1), (0.005, 2), (0.0025, 0), (0.0025, 2))  # (fraction, axis)


def render_all(out: Path, label: str) -> None:
    import numpy as np
    from edgedeform.app.checks.regression import render_result
    from edgedeform.app.commands.demo import bend_session
    from edgedeform.app.paths import SAMPLES

    deformer, _ = bend_session(SAMPLES / "bar.ply", 45.0)
    length = float(np.ptp(deformer.rest_positions, axis=0).max())
    variants = {"same": deformer.deform()}
    if label == "llvmpipe":
        moved = dict(deformer.moved_targets)
        for fraction, axis in MOVES:
            shift = np.zeros(3)
            shift[axis] = fraction * length
            deformer.move({v: t + shift for v, t in moved.items()})
            variants[f"moved {100 * fraction:g} % along {'xyz'[axis]}"] = deformer.deform()
    for name, mesh in variants.items():
        for width, height in SIZES:
            for camera in CAMERAS:
                render_result(mesh, out / f"{label}|{name}|{camera}|{width}.png",
                              reference_bounds=deformer.mesh.bounds, camera=camera,
                              size=(width, height))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/tolerance")
    parser.add_argument("--render", help=argparse.SUPPRESS)  # the child: llvmpipe or softpipe
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.render:
        render_all(out, args.render)
        return
    render_all(out, "llvmpipe")
    env = dict(os.environ, GALLIUM_DRIVER="softpipe")
    subprocess.run([sys.executable, __file__, "--out", str(out), "--render", "softpipe"],
                   check=True, env=env)  # fmt: skip

    from edgedeform.app.checks.images import ImageTolerance, image_difference, read_rgb

    tolerance = ImageTolerance()
    names = sorted({p.name.split("|")[1] for p in out.glob("llvmpipe|*.png")},
                   key=lambda n: (n != "same", n))  # fmt: skip
    print("| case | view | size | changed % | largest area % | verdict |")
    print("|---|---|---|---|---|---|")
    for label, name in [("softpipe", "same")] + [("llvmpipe", n) for n in names if n != "same"]:
        for camera in CAMERAS:
            for width, height in SIZES:
                reference = read_rgb(out / f"llvmpipe|same|{camera}|{width}.png")
                other = read_rgb(out / f"{label}|{name}|{camera}|{width}.png")
                diff = image_difference(other, reference, tolerance.colour)
                verdict = "pass" if diff.passes(tolerance) else "FAIL"
                what = "unchanged, softpipe" if label == "softpipe" else name
                print(f"| {what} | {camera} | {width} × {height} | {diff.changed:.4f} | "
                      f"{diff.region:.4f} | {verdict} |")


if __name__ == "__main__":
    main()
