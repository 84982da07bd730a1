"""Poses of a humanoid made by linear blend skinning, for ``edgedeform compare --poses``.

People captured from video are usually fitted with a skinned body model (SMPL and its kin):
each vertex follows a blend of its bones' rigid motions, nearly rigid along the limbs and
stretched or squeezed at the joints. No such set is in ``../shared/meshes/poses``; this makes
one from the shared Stanford armadillo (a standing humanoid, y up) with six smooth "bones"
— two arms at the shoulders, two legs at the hips, the head at the neck, the upper body at the
waist — each a rotation about a joint, blended in by a sigmoid of the distance past the joint
(width 3 % of the diagonal), applied in turn. The rest mesh and four poses (arms lowered, legs
apart, head turned with the torso bent, and all of these at once) are written as OBJ with the
rest mesh's faces, so the poses have its vertices and faces (what ``compare --poses`` needs).
Deterministic: the same files every run. Used in docs/QUALITY.md ("A skinned humanoid").

    EDGEDEFORM_SHARED_MESHES=../shared/meshes python tools/skinned_poses.py OUT_DIR
    edgedeform compare --poses OUT_DIR/armadillo_ref.obj \\
        OUT_DIR/armadillo_{arms,legs,head,all}.obj --handles 8 32 --no-open3d
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ARMADILLO = "armadillo_stanford_remeshed_14587v.obj"

# Joints (in the armadillo's own units: its box is about 0.84 × 1.0 × 0.75, y up, facing +z).
SHOULDER_L, SHOULDER_R = np.array([-0.17, 0.2, 0.0]), np.array([0.17, 0.2, 0.0])
HIP_L, HIP_R = np.array([-0.1, -0.2, 0.0]), np.array([0.1, -0.2, 0.0])
NECK, WAIST = np.array([0.0, 0.28, 0.05]), np.array([0.0, -0.1, 0.0])
X, Y, Z = np.eye(3)


def rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues' rotation about the unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = np.radians(degrees)
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def bone_weights(points: np.ndarray, width: float) -> dict[str, np.ndarray]:
    """Each bone's blend weight per point: a sigmoid past its joint (and of its side)."""
    x, y = points[:, 0], points[:, 1]

    def past(t: np.ndarray, scale: float = 1.0) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-t / (scale * width)))

    return {
        "arm_l": past(SHOULDER_L[0] - x) * past(y),
        "arm_r": past(x - SHOULDER_R[0]) * past(y),
        "leg_l": past(HIP_L[1] - y) * past(-x),
        "leg_r": past(HIP_R[1] - y) * past(x),
        "head": past(y - NECK[1]) * past(0.15 - np.abs(x)),
        "upper": past(y - WAIST[1], 2.0),
    }


# Each pose: (bone, joint, axis, degrees), applied in order.
POSES = {
    "arms": [("arm_l", SHOULDER_L, Z, 50), ("arm_r", SHOULDER_R, Z, -50)],
    "legs": [("leg_l", HIP_L, X, -35), ("leg_r", HIP_R, X, 20)],
    "head": [("head", NECK, Y, 35), ("upper", WAIST, X, 20)],
    "all": [("arm_l", SHOULDER_L, Y, 40), ("arm_r", SHOULDER_R, Z, 60), ("leg_l", HIP_L, X, 25),
            ("head", NECK, X, -20), ("upper", WAIST, Y, 25)],
}  # fmt: skip


def pose(points: np.ndarray, weights: dict[str, np.ndarray], bones) -> np.ndarray:
    """The points after each bone's rotation about its joint, blended by its weights."""
    out = points.copy()
    for name, joint, axis, degrees in bones:
        turned = (out - joint) @ rotation(axis, degrees).T + joint
        out += weights[name][:, None] * (turned - out)
    return out


def write_obj(path: Path, points: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}" for p in points]
    lines += [f"f {a} {b} {c}" for a, b, c in faces + 1]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the rest mesh and its poses")
    out = parser.parse_args().out
    from edgedeform.app.paths import SHARED_MESHES
    from edgedeform.core.intake import read_mesh

    source = SHARED_MESHES / ARMADILLO
    if not source.is_file():
        raise SystemExit(f"{source} is not there (set EDGEDEFORM_SHARED_MESHES)")
    mesh = read_mesh(source)
    points = np.asarray(mesh.points, dtype=np.float64)
    faces = np.asarray(mesh.regular_faces, dtype=np.int64)
    width = 0.03 * float(np.linalg.norm(points.max(0) - points.min(0)))
    weights = bone_weights(points, width)
    out.mkdir(parents=True, exist_ok=True)
    write_obj(out / "armadillo_ref.obj", points, faces)
    for name, bones in POSES.items():
        write_obj(out / f"armadillo_{name}.obj", pose(points, weights, bones), faces)
    print(f"wrote {len(POSES) + 1} meshes to {out}")


if __name__ == "__main__":
    main()
