"""Extract peer projects' test meshes from local git mirrors into a cache outside the repository.

    python tools/peer_corpora.py [--mirror-root DIR] [--cache DIR]

For each peer (trimesh: ``models/``) whose mirror (``<root>/<owner>+<name>/repo``, a bare git
directory) exists, the mesh files of its test folder at the mirror's HEAD are written to
``<cache>/<peer>/``. Nothing is downloaded and nothing goes into the repository; the tests in
``tests/test_peer_corpora.py`` skip when the cache is absent. Re-running replaces the files.
"""

from __future__ import annotations

import argparse
import os
import subprocess
from pathlib import Path

MESH_SUFFIXES = (".stl", ".ply", ".obj", ".vtk", ".vtp", ".off")
PEERS = {  # cache name: (mirror folder, folder inside the repository)
    "trimesh": ("mikedh+trimesh", "models"),
    "meshio": ("nschloe+meshio", "tests/meshes"),
}
DEFAULT_CACHE = Path(
    os.environ.get("EDGEDEFORM_PEER_CORPORA", Path.home() / ".cache/edgedeform/peer-corpora")
)


def extract(git_dir: Path, folder: str, target: Path) -> int:
    """Write every mesh file under ``folder`` at HEAD of ``git_dir`` into ``target``; count."""
    listing = subprocess.run(
        ["git", "--git-dir", str(git_dir), "ls-tree", "-r", "--name-only", "HEAD", folder],
        check=True, capture_output=True, text=True,
    ).stdout.splitlines()  # fmt: skip
    count = 0
    for name in listing:
        if not name.lower().endswith(MESH_SUFFIXES):
            continue
        blob = subprocess.run(
            ["git", "--git-dir", str(git_dir), "show", f"HEAD:{name}"],
            check=True, capture_output=True,
        ).stdout  # fmt: skip
        out = target / Path(name).relative_to(folder)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(blob)
        count += 1
    return count


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mirror-root", type=Path, default=Path("/work/.mirror"))
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    args = parser.parse_args()
    for peer, (mirror, folder) in PEERS.items():
        git_dir = args.mirror_root / mirror / "repo"
        if not git_dir.is_dir():
            print(f"{peer}: no mirror at {git_dir}, skipped")
            continue
        count = extract(git_dir, folder, args.cache / peer)
        print(f"{peer}: {count} mesh files in {args.cache / peer}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
