"""Nothing is lost: an interrupted write leaves the old file and no temporary file behind, outputs
get ordinary permissions, and no command writes onto its inputs."""

from __future__ import annotations

import json
import os
import stat

import pytest
from conftest import bumpy_sphere, leftovers
from edgedeform.app.cli import main
from edgedeform.core import output
from edgedeform.core.errors import OutputError
from edgedeform.core.options import GraphOptions
from edgedeform.core.output import write_atomically, write_mesh, write_text
from edgedeform.core.session import load_session, save_session


@pytest.fixture
def old_mesh(tmp_path):
    path = write_mesh(bumpy_sphere(1), tmp_path / "result.ply")
    return path, path.read_bytes()


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj", ".vtp", ".vtk", ".off"])
def test_a_writer_that_fails_midway_leaves_the_old_file(tmp_path, monkeypatch, suffix):
    target = write_mesh(bumpy_sphere(1), tmp_path / f"result{suffix}")
    before = target.read_bytes()
    real = output._write_all

    def half_then_fail(fd, data):
        real(fd, data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output, "_write_all", half_then_fail)
    with pytest.raises(OutputError, match="could not write .*no space left"):
        write_mesh(bumpy_sphere(2), target)
    assert target.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_an_interrupt_midway_leaves_the_old_file(old_mesh, monkeypatch):
    target, before = old_mesh

    real = output._write_all

    def interrupted(fd, data):
        real(fd, b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "_write_all", interrupted)
    with pytest.raises(KeyboardInterrupt):  # not turned into an OutputError: Ctrl-C stays Ctrl-C
        write_mesh(bumpy_sphere(2), target)
    assert target.read_bytes() == before
    assert leftovers(target.parent) == []


def test_a_failing_rename_leaves_the_old_file(old_mesh, monkeypatch):
    target, before = old_mesh

    def no_rename(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output.os, "replace", no_rename)
    with pytest.raises(OutputError, match="no space left"):
        write_mesh(bumpy_sphere(2), target)
    assert target.read_bytes() == before
    assert leftovers(target.parent) == []


def test_an_interrupted_session_save_keeps_the_old_session(tmp_path, monkeypatch):
    mesh = write_mesh(bumpy_sphere(1), tmp_path / "m.ply")
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"edgedeform_session": 2, "mesh": "m.ply", "nodes": 10}))
    before = path.read_bytes()
    session = load_session(path)
    session.graph = GraphOptions(nodes=12)

    real = output._write_all

    def broken_write(fd, data):
        real(fd, data[:10])
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(output, "_write_all", broken_write)
    with pytest.raises(OutputError, match="Input/output"):
        save_session(session, path)
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []
    assert mesh.is_file()


def test_new_files_get_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    previous = os.umask(0o027)
    try:
        fresh = write_text(tmp_path / "fresh.txt", "a")
        assert stat.S_IMODE(fresh.stat().st_mode) == 0o640  # not mkstemp's 0o600
        fresh.chmod(0o604)
        write_text(fresh, "b")
        assert stat.S_IMODE(fresh.stat().st_mode) == 0o604
        assert fresh.read_text() == "b"
    finally:
        os.umask(previous)


def test_write_atomically_returns_the_path_and_replaces_content(tmp_path):
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")
    assert write_atomically(target, lambda temp: temp.write_bytes(b"new")) == target
    assert target.read_bytes() == b"new" and leftovers(tmp_path) == []


def test_no_command_writes_onto_its_inputs(tmp_path, capfd):
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.session import session_from_deformer

    mesh_path = write_mesh(bumpy_sphere(2), tmp_path / "sphere.ply")
    d = Deformer(read_mesh(mesh_path), nodes=20)
    d.fix(d.node_vertex_ids[:3])
    session = save_session(session_from_deformer(d, mesh_path), tmp_path / "s.json")
    baseline = tmp_path / "s.png"
    assert main(["render", str(session), "-o", str(baseline), "--size", "64", "48"]) == 0
    capfd.readouterr()
    inputs = {p: p.read_bytes() for p in (mesh_path, session, baseline)}
    attempts = [
        ["deform", str(session), "-o", str(mesh_path)],
        ["render", str(mesh_path), "-o", str(mesh_path.with_suffix(".png"))],  # fine: a new PNG
        ["render", str(session), "-o", str(session)],
        ["check", str(session), "--baseline", str(baseline), "-o", str(baseline)],
    ]
    statuses = [main(argv) for argv in attempts]
    assert statuses == [2, 0, 2, 2]
    errors = [line for line in capfd.readouterr().err.splitlines() if line]
    assert len(errors) == 3
    assert all(("refusing to overwrite" in e or "use one of" in e) for e in errors), errors
    assert {p: p.read_bytes() for p in inputs} == inputs
