"""Where things are: the package's folder, its sample meshes and the shared real meshes beside it.

``REPO`` is the folder of the package ``edgedeform``: in a checkout the repository itself (its
root is the package), in an installed wheel ``site-packages/edgedeform``; the sample meshes are
package data, so ``SAMPLES`` is found either way.
``SHARED_MESHES`` is ``../shared/meshes`` next to the repository, or ``$EDGEDEFORM_SHARED_MESHES``;
the studies and the tests read real meshes from there and skip cleanly when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_meshes"
SHARED_MESHES = Path(os.environ.get("EDGEDEFORM_SHARED_MESHES", REPO.parent / "shared" / "meshes"))


def shared_mesh(name: str) -> Path | None:
    """Path of a file under ``SHARED_MESHES``, or None when it is not there."""
    path = SHARED_MESHES / name
    return path if path.is_file() else None
