"""Session files are files: opened like meshes, checked on the open descriptor, duplicate keys
refused (issue 21). Each case failed before: a FIFO blocked for ever, a device read until memory
ran out, a mesh swapped for a FIFO between stat and open hung, a second "mesh" key won."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import textwrap
import time

import pytest
from conftest import edgedeform
from edgedeform.app.paths import REPO
from edgedeform.core.errors import MeshReadError, SessionError
from edgedeform.core.intake import read_input_bytes
from edgedeform.core.session import MAX_SESSION_BYTES, load_session, parse_session_text

SAMPLE = REPO / "sample_meshes" / "bar.ply"


def _limited_cli(*args, timeout: float = 60) -> tuple[subprocess.CompletedProcess, float]:
    """The CLI with 3 GiB of address space (a read without end fails instead of eating the
    machine) and a wall-clock limit; (result, seconds)."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))

    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "edgedeform.app.cli", *map(str, args)], capture_output=True,
        text=True, timeout=timeout, env=dict(os.environ, PYTHONPATH=str(REPO)), preexec_fn=limit,
    )  # fmt: skip
    return done, time.monotonic() - start


@pytest.mark.parametrize("kind", ["fifo", "device", "folder", "link-to-fifo", "too-big"])
def test_a_session_that_is_not_a_regular_file_is_one_line_at_once(tmp_path, kind):
    path = tmp_path / "s.json"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "device":
        path.symlink_to("/dev/zero")
    elif kind == "folder":
        path.mkdir()
    elif kind == "link-to-fifo":
        os.mkfifo(tmp_path / "pipe")
        path.symlink_to(tmp_path / "pipe")
    else:  # sparse: no disk used, but more bytes than a session may have
        with open(path, "wb") as stream:
            stream.truncate(MAX_SESSION_BYTES + 1)
    out = tmp_path / "out.ply"
    done, seconds = _limited_cli("deform", path, "-o", out)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("edgedeform: error: ")
    assert "Traceback" not in done.stderr and not out.exists()
    assert seconds < 30
    with pytest.raises(SessionError, match="not a regular file|folder|more than a session"):
        load_session(path)


def test_a_session_through_a_symbolic_link_is_read(tmp_path):
    """O_NOFOLLOW refuses a link at the last step; a link the user names is resolved once."""
    real = tmp_path / "real.json"
    real.write_text(json.dumps({"edgedeform_session": 2, "mesh": str(SAMPLE), "nodes": 10}))
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert load_session(link).graph.nodes == 10
    loop = tmp_path / "loop.json"
    loop.symlink_to(loop)
    with pytest.raises(SessionError, match="loop of symbolic links"):
        load_session(loop)


SWAP = textwrap.dedent("""
    import os, sys
    from edgedeform.core import intake
    fifo, decoy = sys.argv[1], sys.argv[2]
    real_stat = os.stat
    def stat_before_the_swap(path, *args, **kwargs):
        # What a stat made just before the file was swapped for a FIFO saw: a regular file.
        return real_stat(decoy if os.fspath(path) == fifo else path, *args, **kwargs)
    os.stat = stat_before_the_swap
    try:
        getattr(intake, sys.argv[3])(fifo)
    except intake.MeshReadError as exc:
        print("refused:", exc)
""")


@pytest.mark.parametrize("function", ["read_mesh", "file_sha256", "read_input_bytes"])
def test_a_mesh_swapped_for_a_fifo_after_its_check_does_not_hang(tmp_path, function):
    fifo = tmp_path / "mesh.ply"
    os.mkfifo(fifo)
    done = subprocess.run(
        [sys.executable, "-c", SWAP, str(fifo), str(SAMPLE), function], capture_output=True,
        text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "refused:" in done.stdout and "not a regular file" in done.stdout


def test_mesh_checks_are_made_on_the_descriptor(tmp_path):
    with pytest.raises(MeshReadError, match="a device, FIFO or socket"):
        read_input_bytes("/dev/zero")
    fifo = tmp_path / "m.ply"
    os.mkfifo(fifo)
    with pytest.raises(MeshReadError, match="a device, FIFO or socket"):
        read_input_bytes(fifo)
    assert read_input_bytes(SAMPLE) == SAMPLE.read_bytes()


@pytest.mark.parametrize(("text", "key"), [
    ('{"edgedeform_session": 2, "mesh": "a.ply", "mesh": "b.ply"}', "mesh"),
    ('{"edgedeform_session": 2, "mesh": "a.ply", "graph": {"k": 4, "k": 5}}', "k"),
    ('{"edgedeform_session": 2, "mesh": "a.ply", "moved": [{"vertex": 1, "vertex": 2, '
     '"to": [0, 0, 0]}]}', "vertex"),
])  # fmt: skip
def test_a_key_given_twice_is_refused_with_its_name(tmp_path, text, key):
    with pytest.raises(SessionError, match=f'the key "{key}" is given twice'):
        parse_session_text(text, "s.json")
    path = tmp_path / "s.json"
    path.write_text(text)
    done = edgedeform("deform", path, "-o", tmp_path / "out.ply")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert f'"{key}" is given twice' in done.stderr


def test_a_batch_folder_with_a_fifo_session_does_not_hang(tmp_path):
    """The batch's own readers (output extension, shipped inputs) open sessions the same way."""
    script = textwrap.dedent("""
        import sys
        from pathlib import Path
        from edgedeform.app.checks import batch
        fifo = Path(sys.argv[1])
        print(batch.output_extension(fifo, None))
        task = {}
        batch._ship([task], [fifo])
        print(len(task["session_bytes"]))
    """)
    fifo = tmp_path / "case.json"
    os.mkfifo(fifo)
    done = subprocess.run(
        [sys.executable, "-c", script, str(fifo)], capture_output=True, text=True, timeout=60,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [".ply", "0"]
