"""edgedeform: detail-preserving deformation of triangle surfaces.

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
    MeshValidationError,
    OutputError,
    SessionError,
    SettingError,
    SolverOptions,
)
from edgedeform.core.intake import read_mesh

try:
    __version__ = _metadata.version("edgedeform")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "ConstraintError",
    "DeformStats",
    "Deformer",
    "EdgeDeformError",
    "GraphOptions",
    "MeshReadError",
    "MeshValidationError",
    "OutputError",
    "SessionError",
    "SettingError",
    "SolverOptions",
    "__version__",
    "read_mesh",
]
