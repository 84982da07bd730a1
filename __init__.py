"""edgedeform: detail-preserving deformation of triangle surfaces.

The public API: ``deform`` (one call, mesh in, deformed mesh out), ``Deformer`` (one mesh, many
solves), ``read_mesh`` / ``as_polydata`` (what a mesh may be), ``GraphOptions`` /
``SolverOptions`` and the presets ``DEFAULT`` and ``PAPER`` (every setting, ``core.options``),
and the typed errors (all ``EdgeDeformError``).

>>> import edgedeform, pyvista as pv
>>> out = edgedeform.deform(pv.Icosphere(nsub=3), fixed=[0], moved={5: (0.0, 0.0, 1.2)},
...                         nodes=50)
>>> out.n_points
642

The package's folders stay at the repository's root: ``edgedeform.core`` (``core/``, the
algorithm, no Qt) and ``edgedeform.app`` (``app/``, the command line, rendering and the GUI).
"""

from importlib import metadata as _metadata

from edgedeform.core import (
    ConstraintError,
    Deformer,
    DeformStats,
    EdgeDeformError,
    GraphOptions,
    MeshReadError,
    MeshTypeError,
    MeshValidationError,
    OutputError,
    SessionError,
    SettingError,
    SolverOptions,
)
from edgedeform.core.api import deform
from edgedeform.core.intake import as_polydata, read_mesh
from edgedeform.core.options import DEFAULT, PAPER, PRESETS

try:
    __version__ = _metadata.version("edgedeform")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "DEFAULT",
    "PAPER",
    "PRESETS",
    "ConstraintError",
    "DeformStats",
    "Deformer",
    "EdgeDeformError",
    "GraphOptions",
    "MeshReadError",
    "MeshTypeError",
    "MeshValidationError",
    "OutputError",
    "SessionError",
    "SettingError",
    "SolverOptions",
    "__version__",
    "as_polydata",
    "deform",
    "read_mesh",
]
