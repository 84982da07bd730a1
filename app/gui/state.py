"""Where the GUI keeps its own files: the recovery session and the recent-files list (no Qt).

Both live in one folder, ``$EDGEDEFORM_STATE_DIR`` when set (tests point it at a temporary
folder), else ``$XDG_CACHE_HOME/edgedeform`` or ``~/.cache/edgedeform``:

``recovery.json``
    The current session in the ``core.session`` format (mesh path absolute), rewritten after every
    change and removed on a normal exit, so finding it at start-up means the last run ended
    without saving. A top-level ``"recovery"`` object adds when it was written.
``recent.json``
    ``{"recent": [absolute paths, newest first]}``.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import replace
from pathlib import Path

from edgedeform.core.errors import EdgeDeformError, SessionError
from edgedeform.core.output import write_text
from edgedeform.core.session import (
    Session,
    read_session_document,
    session_from_json,
    session_text,
)

STATE_DIR_ENV = "EDGEDEFORM_STATE_DIR"
RECOVERY_NAME = "recovery.json"
RECENT_NAME = "recent.json"
RECENT_LIMIT = 10


def state_dir() -> Path:
    """The folder of the GUI's own files (not created here)."""
    override = os.environ.get(STATE_DIR_ENV)
    if override:
        return Path(override)
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "edgedeform"


def recovery_path() -> Path:
    """Path of the recovery session file."""
    return state_dir() / RECOVERY_NAME


def write_recovery(session: Session, path: Path | None = None) -> Path:
    """Write ``session`` atomically as the recovery file; the mesh path is stored absolute."""
    path = recovery_path() if path is None else path
    path.parent.mkdir(parents=True, exist_ok=True)
    session = replace(session, mesh=Path(session.mesh).resolve())
    written = {"written": time.strftime("%Y-%m-%d %H:%M:%S")}
    return write_text(path, session_text(session, base=None, recovery=written))


def read_recovery(path: Path | None = None) -> tuple[Session, str] | None:
    """(session, time written) from the recovery file, or None when there is none.

    Raises SessionError when the file exists but is not a valid session.
    """
    path = recovery_path() if path is None else path
    if not path.is_file():
        return None
    document = read_session_document(path)
    try:
        session = session_from_json(document, path.parent, str(path))
    except SessionError as exc:
        if isinstance(document, dict) and document.get("edgedeform_session") == 1:
            # Unsaved work of an older version: kept beside, never discarded with the file.
            kept = path.with_name(f"recovery-v1-{time.strftime('%Y%m%d-%H%M%S')}.json")
            os.replace(path, kept)
            raise SessionError(f"{exc} The recovery file is kept as {kept}.") from None
        raise
    info = document.get("recovery") if isinstance(document, dict) else None
    written = str(info.get("written", "")) if isinstance(info, dict) else ""
    return session, written


def clear_recovery(path: Path | None = None) -> None:
    """Remove the recovery file if there is one."""
    path = recovery_path() if path is None else path
    with contextlib.suppress(FileNotFoundError):
        path.unlink()


def load_recent() -> list[Path]:
    """Recently opened files, newest first (files that no longer exist are left out)."""
    path = state_dir() / RECENT_NAME
    try:
        entries = json.loads(path.read_text(encoding="utf-8")).get("recent", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [Path(p) for p in entries if isinstance(p, str) and Path(p).is_file()][:RECENT_LIMIT]


def add_recent(file: str | os.PathLike) -> list[Path]:
    """Put ``file`` first in the recent list, save the list and return it."""
    file = Path(file).resolve()
    entries = [file] + [p for p in load_recent() if p.resolve() != file]
    entries = entries[:RECENT_LIMIT]
    folder = state_dir()
    with contextlib.suppress(OSError, EdgeDeformError):
        folder.mkdir(parents=True, exist_ok=True)
        write_text(folder / RECENT_NAME, json.dumps({"recent": [str(p) for p in entries]}) + "\n")
    return entries
