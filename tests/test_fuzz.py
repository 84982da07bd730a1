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
from edgedeform.core.landmarks import read_landmarks
from edgedeform.core.session import load_session

LANDMARK_ENDINGS = (".mrk.json", ".fcsv", ".csv")

REPRODUCERS = sorted((REPO / "tests" / "fuzz_reproducers").iterdir())
# Found by the atheris comparison run; core/session.py quotes an unknown key as it is, newlines
# and all (the CLI still prints one line: it joins the message's whitespace).
PENDING: dict[str, str] = {}  # reproducers whose fix has not landed yet: name -> why


@pytest.mark.parametrize("path", [
    pytest.param(p, marks=pytest.mark.xfail(reason=PENDING[p.name], strict=True))
    if p.name in PENDING else p for p in REPRODUCERS], ids=[p.name for p in REPRODUCERS])
def test_reproducer_is_read_or_refused_in_one_sentence(path: Path):
    try:
        if path.name.endswith(LANDMARK_ENDINGS):
            read_landmarks(path)
        elif path.suffix == ".json":
            load_session(path)
        else:
            prepare_mesh(read_mesh(path), source=str(path))
    except EdgeDeformError as exc:
        assert "\n" not in str(exc)


def test_seeds_are_valid_files():
    seeds = REPO / "tests" / "fuzz_seeds"
    for path in sorted(seeds.iterdir()):
        if path.name.endswith(LANDMARK_ENDINGS):
            assert read_landmarks(path).labels == ("a", "b", "c"), path.name
        elif path.suffix == ".json":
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


@pytest.mark.slow
def test_a_short_batch_campaign_finds_nothing(tmp_path):
    """Whole ``deform --batch`` / ``check --batch`` runs on random folders and options
    (``tools/fuzz.py --batches``): every one ends with its results or one line, exit 0/1/2,
    with no input changed and no temporary file left."""
    batches = int(os.environ.get("FUZZ_BATCHES", 3))
    done = subprocess.run(
        [sys.executable, str(REPO / "tools" / "fuzz.py"), "--seconds", "0", "--batches",
         str(batches), "--seed", "1", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=600 * batches,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["batches"] == batches and summary["batch_findings"] == [], done.stdout
    assert done.stdout.count(": ok\n") == batches and done.returncode == 0, done.stdout
