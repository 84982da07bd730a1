"""core/ is the algorithm: it must not import Qt, pyvistaqt or the app layer."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import edgedeform.core as core
from edgedeform.app.paths import REPO


def test_core_imports_no_gui_or_app_module():
    modules = [f"edgedeform.core.{m.name}" for m in pkgutil.iter_modules(core.__path__)]
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('PySide6', 'pyvistaqt', 'PyQt5', 'PyQt6') or m.startswith('edgedeform.app'))\n"
        "print(' '.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True
    )
    assert len(modules) >= 8
    assert result.stdout.strip() == ""
