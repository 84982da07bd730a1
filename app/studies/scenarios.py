"""Quality scenarios: the paper's and the survey's test deformations, as vertex regions.

A scenario says *which surface regions* are held and which are moved, not which key points, so it
applies to every variant of the method (edge-collapse or farthest-point nodes pick different key
points). It is three things over the mesh file's own points:

- a fixed region F (vertices held at rest),
- a handle region H (vertices moved rigidly),
- a 4×4 transform M of the handle (targets q_j = M p_j, p_j the rest position, homogeneous).

Regions are unions of boxes in *normalised* bounding-box coordinates (u = (p − min) / (max − min)
per axis, so ``{"z": [0.9, 1]}`` is the top tenth) or, for the deformation-survey meshes, a
per-vertex ``.sel`` file (``0`` fixed, ``1`` free, ``2`` handle) with the ``.def`` 4×4 transform.

Mapping to key points (``apply_to_deformer``): a key point is **fixed** when its vertex is in F and
**moved** to M p when its vertex is in H; every other key point is free. Vertices of F and H that
are not key points are not constrained (the method constrains key points only); they follow the
blend. A variant whose key points miss H (or F) entirely cannot express the scenario and is
reported as such.

A scenario is stored as a session file (``write_scenario_session``): the usual session fields hold
the paper variant's settings (edge collapse with α = 0, uniform weights, Euclidean blending) and
its key-point constraints, so ``edgedeform deform`` reproduces the paper's variant; an extra
``"scenario"`` object, which ``core.session`` ignores, holds the regions and the transform for
``edgedeform compare``. A session without a ``"scenario"`` object is turned into
regions by ``regions_from_session``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from edgedeform.app.paths import SHARED_MESHES
from edgedeform.core.errors import SessionError
from edgedeform.core.selection import read_sel

CONSTRAINTS = "constraints"
AXES = {"x": 0, "y": 1, "z": 2}


# -- transforms -------------------------------------------------------------------------------


def rotation_matrix(axis: str, degrees: float) -> np.ndarray:
    """3×3 rotation about a coordinate axis ("x", "y" or "z"), right-handed."""
    a = AXES[axis]
    b, c = (a + 1) % 3, (a + 2) % 3
    t = math.radians(degrees)
    r = np.eye(3)
    r[b, b], r[b, c], r[c, b], r[c, c] = math.cos(t), -math.sin(t), math.sin(t), math.cos(t)
    return r


def affine(rotation: np.ndarray | None = None, pivot=None, translation=None) -> np.ndarray:
    """4×4 matrix of p ↦ R (p − c) + c + t."""
    r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    c = np.zeros(3) if pivot is None else np.asarray(pivot, dtype=np.float64)
    t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = c - r @ c + t
    return m


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """M p for points (n, 3) and a 4×4 M (the survey's homogeneous convention)."""
    m = np.asarray(matrix, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


# -- survey files -----------------------------------------------------------------------------


def _numbers(path: Path) -> list[str]:
    tokens = []
    with open(path, encoding="utf-8") as stream:
        for line in stream:
            tokens.extend(line.split("#", 1)[0].split())
    return tokens


def read_def(path: str | os.PathLike) -> np.ndarray:
    """The 4×4 handle transform of a survey ``.def`` file."""
    path = Path(path)
    try:
        values = np.array([float(t) for t in _numbers(path)], dtype=np.float64)
    except ValueError:
        raise SessionError(f"{path} is not a .def file (a 4×4 matrix).") from None
    if values.shape != (16,):
        raise SessionError(f"{path} must hold 16 numbers (a 4×4 matrix), not {len(values)}.")
    return values.reshape(4, 4)


# -- regions ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Regions:
    """Vertex-level constraints over the user's points.

    Attributes
    ----------
    fixed, handle : (n_user,) bool
        The regions F and H (disjoint).
    targets : (n_user, 3) float
        Target of every handle point (rest position elsewhere).
    """

    fixed: np.ndarray
    handle: np.ndarray
    targets: np.ndarray

    def arap_constraints(self, tri) -> tuple[np.ndarray, np.ndarray]:
        """All region vertices as clean-mesh constraints (ids, positions) for a reference."""
        users = np.flatnonzero((self.fixed | self.handle) & (tri.user_to_vertex >= 0))
        vertices, first = np.unique(tri.user_to_vertex[users], return_index=True)
        return vertices, self.targets[users[first]]


def box_mask(points: np.ndarray, boxes: list[Mapping[str, Any]]) -> np.ndarray:
    """Points inside any of the boxes, given in normalised bounding-box coordinates."""
    points = np.asarray(points, dtype=np.float64)
    low, high = points.min(axis=0), points.max(axis=0)
    u = (points - low) / np.where(high > low, high - low, 1.0)
    mask = np.zeros(len(points), dtype=bool)
    for box in boxes:
        inside = np.ones(len(points), dtype=bool)
        for axis, (lo, hi) in box.items():
            inside &= (u[:, AXES[axis]] >= lo) & (u[:, AXES[axis]] <= hi)
        mask |= inside
    return mask


def _resolve(path: str, base: Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() else base / p


def regions_from_spec(spec: Mapping[str, Any], points: np.ndarray, base: Path) -> Regions:
    """Evaluate a ``"scenario"`` object (see ``Scenario.spec``) on the mesh's user points."""
    n = len(points)
    status = None
    if "sel" in spec:
        status = read_sel(_resolve(spec["sel"], base), n)

    def region(key: str, code: int) -> np.ndarray:
        value = spec.get(key)
        if value == "sel":
            if status is None:
                raise SessionError(f'the scenario\'s "{key}" region names a .sel file it lacks.')
            return status == code
        if not isinstance(value, list):
            raise SessionError(f'the scenario\'s "{key}" must be a list of boxes or "sel".')
        return box_mask(points, value)

    fixed = region("fixed", 0)
    handle = region("handle", 2)
    fixed &= ~handle
    if "def" in spec:
        matrix = read_def(_resolve(spec["def"], base))
    else:
        matrix = np.asarray(spec.get("transform", np.eye(4)), dtype=np.float64).reshape(4, 4)
    targets = np.asarray(points, dtype=np.float64).copy()
    targets[handle] = apply_transform(matrix, targets[handle])
    return Regions(fixed, handle, targets)


def regions_from_session(deformer) -> Regions:
    """Regions for a plain session (no ``"scenario"``), built on its own key points.

    ``deformer`` is the session's own (``build_deformer``: edge-collapse key points). F is every
    point owned by a fixed key point, H every point owned by a moved one, moved with its owner's
    translation (target − rest). On the session's own variant this gives back exactly the
    session's constraints (a key point owns itself); other variants get the constraints of the
    region their key points fall in.
    """
    owner = deformer.point_owner
    state = deformer.node_state()
    node_targets = deformer.rest_positions.copy()
    for vid, target in deformer.moved_targets.items():
        node_targets[deformer.node_of(vid)] = target
    shift = node_targets - deformer.rest_positions
    valid = owner >= 0
    safe = np.maximum(owner, 0)
    fixed = valid & (state[safe] == 1)
    handle = valid & (state[safe] == 2)
    points = np.asarray(deformer.tri.points, dtype=np.float64)
    targets = points + np.where(handle[:, None], shift[safe], 0.0)
    return Regions(fixed, handle, targets)


def apply_to_deformer(deformer, regions: Regions) -> tuple[int, int]:
    """Fix the key points in F, move those in H to their targets; (n_fixed, n_moved)."""
    ids = deformer.node_vertex_ids
    fixed = ids[regions.fixed[ids]]
    moved = ids[regions.handle[ids]]
    deformer.clear()
    if len(fixed):
        deformer.fix(fixed.tolist())
    if len(moved):
        deformer.move({int(v): regions.targets[v] for v in moved})
    return len(fixed), len(moved)


# -- the scenarios ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Scenario:
    """One test deformation of one mesh of ``../shared/meshes``.

    ``fixed`` / ``handle`` are lists of boxes (normalised coordinates) or ``"sel"``; ``motion``
    is ``"def"`` (the survey file) or a dict with ``rotate`` ({"axis", "degrees", "pivot"}, the
    pivot in normalised coordinates) and/or ``translate`` (a fraction of the bounding-box
    diagonal per axis).
    """

    name: str
    mesh: str
    title: str
    view: str
    fixed: Any
    handle: Any
    motion: Any = field(default_factory=dict)
    survey: str | None = None  # stem of the .sel/.def files in meshes/constraints
    up: str = "z"  # the figure's screen-up axis (the camel and the lion stand along +y)

    def mesh_path(self, meshes: Path = SHARED_MESHES) -> Path:
        return meshes / self.mesh

    def available(self, meshes: Path = SHARED_MESHES) -> bool:
        paths = [self.mesh_path(meshes)]
        if self.survey:
            paths += [meshes / CONSTRAINTS / f"{self.survey}.{ext}" for ext in ("sel", "def")]
        return all(p.is_file() for p in paths)

    def transform(self, points: np.ndarray) -> np.ndarray:
        """The handle's 4×4 transform in world coordinates for this mesh's points."""
        low, high = points.min(axis=0), points.max(axis=0)
        diagonal = float(np.linalg.norm(high - low))
        rotation, pivot, shift = None, None, np.zeros(3)
        if "rotate" in self.motion:
            spec = self.motion["rotate"]
            rotation = rotation_matrix(spec["axis"], spec["degrees"])
            pivot = low + np.asarray(spec["pivot"], dtype=np.float64) * (high - low)
        if "translate" in self.motion:
            shift = np.asarray(self.motion["translate"], dtype=np.float64) * diagonal
        return affine(rotation, pivot, shift)

    def spec(self, points: np.ndarray, base: Path, meshes: Path = SHARED_MESHES) -> dict:
        """The session's ``"scenario"`` object; file paths relative to ``base``."""
        out: dict[str, Any] = {
            "name": self.name, "title": self.title, "view": self.view, "up": self.up,
        }  # fmt: skip
        if self.survey:
            stem = meshes / CONSTRAINTS / self.survey
            for ext in ("sel", "def"):
                out[ext] = Path(os.path.relpath(f"{stem}.{ext}", base.resolve())).as_posix()
        out["fixed"] = self.fixed
        out["handle"] = self.handle
        if self.motion != "def":
            out["transform"] = self.transform(points).tolist()
        return out


SCENARIOS: tuple[Scenario, ...] = (
    # Horse (the paper's 48,485-vertex Cyberware horse; z up, head towards +y): figure 5.
    Scenario(
        "horse-neck", "horse_gatech_cyberware_48485v.ply",
        "horse: neck stretched (head forward and up, body held)", "side",
        fixed=[{"y": [0.0, 0.55]}, {"z": [0.0, 0.45]}],
        handle=[{"y": [0.85, 1.0], "z": [0.68, 1.0]}],
        motion={"translate": [0.0, 0.08, 0.06]},
    ),
    Scenario(
        "horse-leg", "horse_gatech_cyberware_48485v.ply",
        "horse: front leg stretched forward (body held)", "side",
        fixed=[{"z": [0.55, 1.0]}],
        handle=[{"x": [0.7, 1.0], "y": [0.5, 1.0], "z": [0.0, 0.07]}],
        motion={"translate": [0.0, 0.12, 0.06]},
    ),
    # Camel (21,887 vertices; y up, head towards +z): figure 6, two deformations.
    Scenario(
        "camel-head", "camel_deftransfer_reference_21887v.obj",
        "camel: head lowered and turned down (feet and hump held)", "side",
        fixed=[{"y": [0.0, 0.06]}, {"z": [0.0, 0.55], "y": [0.45, 1.0]}],
        handle=[{"z": [0.85, 1.0], "y": [0.7, 1.0]}],
        motion={"rotate": {"axis": "x", "degrees": 40.0, "pivot": [0.5, 0.6, 0.72]}},
        up="y",
    ),
    Scenario(
        "camel-leg", "camel_deftransfer_reference_21887v.obj",
        "camel: a front leg lifted forward (other feet and the body held)", "side",
        fixed=[{"y": [0.5, 1.0], "z": [0.0, 0.8]}, {"y": [0.0, 0.08], "z": [0.0, 0.5]},
               {"y": [0.0, 0.08], "x": [0.0, 0.5]}],
        handle=[{"x": [0.5, 1.0], "y": [0.0, 0.08], "z": [0.5, 1.0]}],
        motion={"translate": [0.0, 0.12, 0.12]},
        up="y",
    ),
    # Lion (5,000 vertices; y up, head towards +z): figure 4, head lifted, body follows.
    Scenario(
        "lion-head", "lion_deftransfer_reference_5000v.obj",
        "lion: head lifted, body follows (hind paws held)", "side",
        fixed=[{"y": [0.0, 0.08], "z": [0.0, 0.5]}],
        handle=[{"z": [0.82, 1.0], "y": [0.55, 1.0]}],
        motion={"translate": [0.0, 0.12, 0.0]},
        up="y",
    ),
    # Botsch & Sorkine's survey meshes with their own constraints.
    Scenario(
        "bar-survey", "bar_deformation_survey_6084v.off",
        "bar: survey constraints (top end twisted by 135 degrees)", "iso",
        fixed="sel", handle="sel", motion="def", survey="bar_deformation_survey",
    ),
    Scenario(
        "cactus-survey", "cactus_deformation_survey_5261v.off",
        "cactus: survey constraints (top bent over)", "side",
        fixed="sel", handle="sel", motion="def", survey="cactus_deformation_survey",
    ),
    # Femur (10,156 vertices, mm; z along the shaft, head at the top).
    Scenario(
        "femur-bend", "femur_gfxmorph_10156v.stl",
        "femur: shaft bent by 30 degrees (condyles held, head turned)", "front",
        fixed=[{"z": [0.0, 0.15]}],
        handle=[{"z": [0.85, 1.0]}],
        motion={"rotate": {"axis": "y", "degrees": 30.0, "pivot": [0.5, 0.5, 0.5]}},
    ),
)  # fmt: skip

QUICK_SCENARIOS = ("lion-head", "bar-survey", "cactus-survey")


def scenario_by_name(name: str) -> Scenario:
    for scenario in SCENARIOS:
        if scenario.name == name:
            return scenario
    raise KeyError(name)


def write_scenario_session(
    scenario: Scenario, folder: str | os.PathLike, nodes: int | None = None,
    meshes: Path = SHARED_MESHES
) -> Path:
    """Write ``<folder>/<name>.json``: the paper's graph (``core.options.PAPER`` at ``nodes``:
    edge collapse with α = 0, uniform weights, Euclidean blending), its key-point constraints
    and the regions."""
    from dataclasses import replace

    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.options import PAPER
    from edgedeform.core.output import write_text
    from edgedeform.core.session import session_from_deformer, session_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{scenario.name}.json"
    mesh_path = scenario.mesh_path(meshes)
    mesh = read_mesh(mesh_path)
    points = np.asarray(mesh.points, dtype=np.float64)
    spec = scenario.spec(points, folder, meshes)
    regions = regions_from_spec(spec, points, folder)
    deformer = Deformer(mesh, PAPER if nodes is None else replace(PAPER, nodes=nodes))
    apply_to_deformer(deformer, regions)
    session = session_from_deformer(deformer, mesh_path)
    return write_text(path, session_text(session, base=folder, scenario=spec))


def read_scenario_spec(path: str | os.PathLike) -> dict | None:
    """The ``"scenario"`` object of a session file, or None."""
    from edgedeform.core.session import read_session_document

    document = read_session_document(path)
    spec = document.get("scenario") if isinstance(document, dict) else None
    if spec is not None and not isinstance(spec, dict):
        raise SessionError(f'{path}: "scenario" must be an object.')
    return spec
