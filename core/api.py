"""``deform``: the one-call filter, mesh in, deformed mesh out (the library's front door).

``deform(mesh, fixed=…, moved=…, **settings)`` is ``Deformer`` in one call, in the style of a
PyVista filter: the input (a PolyData, a ``(vertices, faces)`` pair of arrays, a path, or a
volume grid's surface; ``core.intake.as_polydata``) is never modified and a new PolyData comes
back with the input's point order, faces and point data.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import pyvista as pv
from edgedeform.core.deformer import Deformer
from edgedeform.core.errors import ConstraintError
from edgedeform.core.intake import MeshLike
from edgedeform.core.options import GraphOptions, SolverOptions


def deform(
    mesh: MeshLike,
    *,
    fixed: int | Iterable[int] = (),
    moved: Mapping[int, Iterable[float]] | None = None,
    graph: GraphOptions | None = None,
    solver: SolverOptions | None = None,
    progress: Callable[[float], bool | None] | None = None,
    **settings: Any,
) -> pv.PolyData:
    """Deform a triangle mesh so that ``fixed`` vertices stay and ``moved`` ones reach targets.

    Builds the deformation graph (``GraphOptions``), solves min w_reg E_reg + w_rot E_rot
    (+ w_con E_con) by Gauss–Newton under the constraints and blends the node transforms onto
    every point (Eq. 4), exactly as ``Deformer(mesh, …).deform()``.

    Parameters
    ----------
    mesh : pyvista.PolyData, (vertices, faces), path or pyvista.UnstructuredGrid
        The surface (``core.intake.as_polydata``); never modified.
    fixed : int or iterable of int
        Vertex ids (the input's point order) held where they are.
    moved : mapping {vertex id: (x, y, z)}
        Vertex ids and their world targets.
    graph, solver : GraphOptions, SolverOptions, optional
        Option objects (``core.options``; ``PAPER`` is the seed paper's graph).
    progress : callable, optional
        ``progress(fraction)`` while the graph is built; returning True cancels.
    **settings
        Any setting by name, overriding the option objects: ``nodes=100, w_rot=2.0``.

    Any vertex may be fixed or moved: a key point (graph node) is constrained exactly, any
    other vertex is a soft handle (E_con) that reaches its target to the solver's tolerance.

    Returns
    -------
    pyvista.PolyData
        A new mesh: the input's faces, point order and point data; deformed points.

    Raises
    ------
    MeshTypeError, MeshReadError, MeshValidationError, ConstraintError, SettingError
        One sentence each (all ``EdgeDeformError``).

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> import edgedeform
    >>> bar = pv.Box(bounds=(0, 4, 0, 1, 0, 1), level=6, quads=False).clean().triangulate()
    >>> x = bar.points[:, 0]
    >>> tip = int(np.argmax(x))
    >>> target = bar.points[tip] + (0.0, 0.5, 0.0)
    >>> out = edgedeform.deform(bar, fixed=np.flatnonzero(x == 0), moved={tip: target},
    ...                         nodes=40)
    >>> bool(np.linalg.norm(out.points[tip] - target) < 1e-3 * bar.length)
    True
    >>> float(np.abs(out.points[x == 0] - bar.points[x == 0]).max()) < 1e-3
    True
    >>> out.n_points == bar.n_points and out is not bar
    True
    """
    if moved is not None and not isinstance(moved, Mapping):
        raise ConstraintError(
            f"moved must map vertex ids to targets ({{id: (x, y, z)}}), not "
            f"{type(moved).__name__}."
        )
    deformer = Deformer(mesh, graph, solver, progress=progress, **settings)
    deformer.fix(fixed)
    if moved:
        deformer.move(moved)
    return deformer.deform()
