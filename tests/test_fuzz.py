"""The fuzz campaign's reproducers stay fixed, and a short campaign finds nothing.

``tests/fuzz_reproducers/`` holds every input that tools/fuzz.py found to end in a traceback,
crash or hang (each fixed since); each must now be read or refused with one ``EdgeDeformError``
sentence. The short campaign (``FUZZ_SECONDS``, 60 by default; marked slow) runs the fuzzer
itself in a subprocess and fails on any finding.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from edgedeform.app.paths import REPO
from edgedeform.core.errors import EdgeDeformError
from edgedeform.core.intake import prepare_mesh, read_mesh
from edgedeform.core.session import load_session

REPRODUCERS = sorted((REPO / "tests" / "fuzz_reproducers").iterdir())
# Found by the atheris comparison run; core/session.py quotes an unknown key as it is, newlines
# and all (the CLI still prints one line: it joins the message's whitespace).
PENDING: dict[str, str] = {}  # reproducers whose fix has not landed yet: name -> why


@pytest.mark.parametrize("path", [
    pytest.param(p, marks=pytest.mark.xfail(reason=PENDING[p.name], strict=True))
    if p.name in PENDING else p for p in REPRODUCERS], ids=[p.name for p in REPRODUCERS])
def test_reproducer_is_read_or_refused_in_one_sentence(path: Path):
    try:
        if path.suffix == ".json":
            load_session(path)
        else:
            prepare_mesh(read_mesh(path), source=str(path))
    except EdgeDeformError as exc:
        assert "\n" not in str(exc)


def test_seeds_are_valid_files():
    seeds = REPO / "tests" / "fuzz_seeds"
    for path in sorted(seeds.iterdir()):
        if path.suffix == ".json":
            assert load_session(path).graph.nodes == 6
        else:
            assert len(prepare_mesh(read_mesh(path)).faces) == 20, path.name


@pytest.mark.slow
def test_a_short_campaign_finds_nothing(tmp_path):
    seconds = float(os.environ.get("FUZZ_SECONDS", 60))
    done = subprocess.run(
        [sys.executable, str(REPO / "tools" / "fuzz.py"), "--seconds", str(seconds), "--out",
         str(tmp_path), "--cli-every", "1500"],
        capture_output=True, text=True, timeout=seconds + 300,
        env=dict(os.environ),
    )  # fmt: skip
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["findings"] == 0, (summary, done.stdout[-2000:])
    assert summary["inputs"] > 10 * seconds  # it did run (about 130 inputs a second on 1 core)
    assert done.returncode == 0, done.stderr[-2000:]
