"""Pack a peer project's test meshes, from a git checkout or bare mirror, into the archive the
tests read (``tests/peer_corpora/<peer>-models.tar.xz``).

    python tools/peer_corpora.py --git-dir PATH/TO/trimesh.git [--peer trimesh] [--rev HEAD]

The archive is shipped in the repository (trimesh is MIT-licensed; its licence is shipped
beside it in ``tests/peer_corpora/``), so ``tests/test_peer_corpora.py`` needs nothing outside
the repository; this tool only remakes it, e.g. for a newer trimesh. The archive is
deterministic: members sorted, owner 0, mode 0644, mtime 0, so the same revision gives the same
bytes. Nothing is downloaded.
"""

from __future__ import annotations

import argparse
import io
import lzma
import subprocess
import tarfile
from pathlib import Path

MESH_SUFFIXES = (".stl", ".ply", ".obj", ".vtk", ".vtp", ".off")
PEERS = {"trimesh": "models"}  # peer: folder of its test meshes inside its repository
ARCHIVES = Path(__file__).resolve().parents[1] / "tests" / "peer_corpora"


def archive_path(peer: str) -> Path:
    return ARCHIVES / f"{peer}-models.tar.xz"


def mesh_files(git_dir: Path, folder: str, rev: str) -> dict[str, bytes]:
    """Every mesh file under ``folder`` at ``rev``: {path relative to ``folder``: bytes}."""
    git = ["git", "--git-dir", str(git_dir)]
    listing = subprocess.run([*git, "ls-tree", "-r", "--name-only", rev, folder], check=True,
                             capture_output=True, text=True).stdout.splitlines()  # fmt: skip
    return {str(Path(name).relative_to(folder)):
            subprocess.run([*git, "show", f"{rev}:{name}"], check=True,
                           capture_output=True).stdout
            for name in listing if name.lower().endswith(MESH_SUFFIXES)}  # fmt: skip


def pack(files: dict[str, bytes], target: Path) -> None:
    """``files`` as a deterministic ``.tar.xz`` at ``target``."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        for name in sorted(files):
            info = tarfile.TarInfo(name)
            info.size, info.mode, info.mtime = len(files[name]), 0o644, 0
            tar.addfile(info, io.BytesIO(files[name]))
    target.write_bytes(lzma.compress(buffer.getvalue(), preset=9 | lzma.PRESET_EXTREME))


def unpack(archive: Path, target: Path) -> Path:
    """Extract ``archive`` into ``target`` (regular files only, no path outside it)."""
    with tarfile.open(archive, mode="r:xz") as tar:
        tar.extractall(target, filter="data")
    return target


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--git-dir", type=Path, required=True,
                        help="the peer's git directory (a bare mirror or a checkout's .git)")
    parser.add_argument("--peer", default="trimesh", choices=sorted(PEERS))
    parser.add_argument("--rev", default="HEAD")
    args = parser.parse_args()
    files = mesh_files(args.git_dir, PEERS[args.peer], args.rev)
    ARCHIVES.mkdir(parents=True, exist_ok=True)
    pack(files, archive_path(args.peer))
    print(f"{args.peer}: {len(files)} mesh files in {archive_path(args.peer)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
