"""edgedeform's core: mesh intake, edge-collapse key points, skinning, Gauss–Newton, sessions.

No Qt here: the GUI and the command line in ``app`` call these modules.
"""

import os

# numba's parallel loops: OpenMP (libgomp) is safe when the GUI's worker thread and the main
# thread both blend; the TBB found on these machines is too old and only warns.
os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

from edgedeform.core.deformer import Deformer, DeformStats
from edgedeform.core.errors import (
    ConstraintError,
    EdgeDeformError,
    MeshReadError,
    MeshTypeError,
    MeshValidationError,
    OutputError,
    SessionError,
    SettingError,
)
from edgedeform.core.options import GraphOptions, SolverOptions

__all__ = [
    "ConstraintError",
    "DeformStats",
    "Deformer",
    "EdgeDeformError",
    "MeshReadError",
    "MeshTypeError",
    "MeshValidationError",
    "OutputError",
    "SessionError",
    "SettingError",
    "GraphOptions",
    "SolverOptions",
]
