"""Issue 21, outputs: nothing of the user's is touched.

Temporary files are random, marked and locked, and the sweep removes only a dead run's; a full
disk (a real tmpfs, when this process may mount one) or the file-size limit (RLIMIT_FSIZE in a
child) fails the run in one line with the previous files intact and nothing left; several
outputs are all or none up to the last rename; every format keeps the input's point data or
refuses to drop it; VTP escapes array names.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from conftest import bumpy_sphere, leftovers, one_line_error, sphere_session
from edgedeform.app.cli import main
from edgedeform.app.paths import REPO
from edgedeform.core import output
from edgedeform.core.errors import OutputError
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import (
    OWNER_SUFFIX,
    TEMP_PREFIX,
    Outputs,
    sweep_stale_temps,
    write_mesh,
)

OLD = b"the user's previous file\n"
MESH_FORMATS = [".ply", ".obj", ".stl", ".vtk", ".vtp"]




def child_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO))


# -- temporary files and the sweep ------------------------------------------------------------

_MAKE_TEMP = """
import os, signal, sys, time
from pathlib import Path
from edgedeform.core import output
if sys.argv[2] == "noxattr":
    def refuse(*args, **kwargs):
        raise OSError(95, "Operation not supported")
    os.setxattr = refuse
temp = output._reserve_temp(Path(sys.argv[1]))
print(temp, flush=True)
if sys.argv[3] == "die":
    os.kill(os.getpid(), signal.SIGKILL)  # a crash: the temporary file stays behind
time.sleep(60)
"""


def make_temp(target: Path, xattr: bool = True, die: bool = True, namespace: bool = False):
    """A temporary file for ``target`` made by another process that is killed (``die``) or
    keeps running (returned with its process; in a new PID namespace when ``namespace``)."""
    command = [sys.executable, "-c", _MAKE_TEMP, str(target), "xattr" if xattr else "noxattr",
               "die" if die else "live"]  # fmt: skip
    if namespace:
        command = ["unshare", "--pid", "--fork", "--kill-child", *command]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=child_env())
    temp = Path(process.stdout.readline().strip())
    if die:
        process.wait(timeout=60)
    assert temp.name.startswith(TEMP_PREFIX) and temp.is_file()
    return temp, process


def age(*paths: Path, seconds: float = 3 * output.STALE_AGE_S) -> None:
    for path in paths:
        then = time.time() - seconds
        os.utime(path, (then, then), follow_symlinks=False)


def test_temporary_names_are_random_and_carry_no_pid(tmp_path):
    names = set()
    for _ in range(3):
        with Outputs() as outputs:
            outputs.add(tmp_path / "r.ply", (".ply",))
            (temp,) = [p.name for p in tmp_path.iterdir()]
            names.add(temp)
    token = [name[len(TEMP_PREFIX):].split("-")[0] for name in names]
    assert len(names) == 3 and all(len(t) == 16 and int(t, 16) >= 0 for t in token)
    assert all(str(os.getpid()) not in t for t in token) and leftovers(tmp_path) == []


@pytest.mark.parametrize("xattr", [True, False], ids=["xattr", "owner-file"])
def test_the_sweep_removes_only_a_dead_runs_marked_old_file(tmp_path, xattr):
    target = tmp_path / "out.ply"
    dead, _ = make_temp(target, xattr=xattr)
    owner = dead.with_name(dead.name + OWNER_SUFFIX)
    assert owner.is_file() != xattr  # the marker: an xattr, or an owner file where none exist
    # A file of the user's named exactly like ours (even copied from ours, xattrs and all)
    look_alike = tmp_path / f"{TEMP_PREFIX}0123456789abcdef-out.ply"
    look_alike.write_bytes(OLD)
    copy = tmp_path / f"{TEMP_PREFIX}fedcba9876543210-out.ply"
    shutil.copy2(dead, copy)
    if not xattr:
        shutil.copy2(owner, copy.with_name(copy.name + OWNER_SUFFIX))
    assert sweep_stale_temps(tmp_path) == []  # a dead run's file, but a young one
    age(*tmp_path.iterdir())
    swept = sweep_stale_temps(tmp_path)
    assert swept[:1] == [dead] and not dead.exists() and not owner.exists()
    assert look_alike.read_bytes() == OLD and copy.exists()
    write_mesh(bumpy_sphere(1), target)  # every write sweeps its folder: still nothing of theirs
    assert look_alike.read_bytes() == OLD and copy.exists()


def test_a_live_run_in_another_pid_namespace_keeps_its_file(tmp_path):
    """The run's lock is seen across PID namespaces (containers sharing the folder); without
    ``unshare`` the other run is a plain process, which the PID-free sweep treats alike."""
    namespace = shutil.which("unshare") is not None and subprocess.run(
        ["unshare", "--pid", "--fork", "--kill-child", "true"], capture_output=True).returncode == 0
    live, process = make_temp(tmp_path / "out.ply", die=False, namespace=namespace)
    try:
        age(live)
        assert sweep_stale_temps(tmp_path) == [] and live.exists()
        write_mesh(bumpy_sphere(1), tmp_path / "out.ply")
        assert live.exists()
    finally:
        process.kill()
        process.wait(timeout=30)
    deadline = time.monotonic() + 20  # the namespace's processes die just after unshare
    while sweep_stale_temps(tmp_path) != [live] and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not live.exists()  # its run is gone now


def test_a_committed_file_carries_no_marker(tmp_path):
    path = write_mesh(bumpy_sphere(1), tmp_path / "r.ply")
    with pytest.raises(OSError):
        os.getxattr(path, output.MARK_ATTRIBUTE)
    assert leftovers(tmp_path) == []


# -- all or nothing up to the last rename ------------------------------------------------------


def test_a_later_rename_that_fails_puts_the_earlier_outputs_back(tmp_path):
    first, second, third = tmp_path / "a.ply", tmp_path / "b.vtp", tmp_path / "c.json"
    first.write_bytes(OLD)
    with pytest.raises(OutputError, match="could not write .*c.json"), Outputs() as outputs:
        for path in (first, second, third):
            outputs.add(path)
        outputs.write_mesh(first, bumpy_sphere(1))
        outputs.write_mesh(second, bumpy_sphere(1))
        outputs.write_bytes(third, b"{}")
        third.mkdir()  # after the checks: the last rename fails for real (a folder is there)
        (third / "x").write_bytes(b"")
        outputs.commit()
    assert first.read_bytes() == OLD and not second.exists() and third.is_dir()
    assert leftovers(tmp_path) == []


# -- full disk (a real tmpfs) and the file-size limit (RLIMIT_FSIZE) ---------------------------


@pytest.fixture
def full_disk(tmp_path):
    """A 16 KiB tmpfs (skips where this process may not mount one) with an old file in it."""
    mount = tmp_path / "small"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mount)],
                          capture_output=True)  # fmt: skip
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode(errors='replace')}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """A 2,562-vertex session (every mesh format > 16 KiB) and a 162-vertex one (its PLY is
    small, its screenshot is not)."""
    big = tmp_path_factory.mktemp("big")
    small = tmp_path_factory.mktemp("small")
    return sphere_session(big, 4, 40, 4, 30, 1.3)[1], sphere_session(small, 2, 20, 3, 10, 1.3)[1]


@pytest.mark.parametrize("suffix", MESH_FORMATS)
def test_a_full_disk_keeps_the_previous_file(full_disk, sessions, capfd, suffix):
    out = full_disk / f"out{suffix}"
    out.write_bytes(OLD)
    status = main(["deform", str(sessions[0]), "-o", str(out)])
    one_line_error(status, capfd, "no space left on the device")
    assert out.read_bytes() == OLD and leftovers(full_disk) == []


def test_a_full_disk_under_the_screenshot_keeps_both_files(full_disk, sessions, capfd, tmp_path):
    mesh_out, shot = tmp_path / "out.ply", full_disk / "shot.png"
    mesh_out.write_bytes(OLD)
    shot.write_bytes(OLD)
    status = main(["deform", str(sessions[1]), "-o", str(mesh_out), "--screenshot", str(shot)])
    one_line_error(status, capfd, "no space left on the device")
    assert mesh_out.read_bytes() == OLD and shot.read_bytes() == OLD
    assert leftovers(full_disk) == [] and leftovers(tmp_path) == []


_UNDER_LIMIT = """
import contextlib, io, json, resource, sys
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from edgedeform.app.cli import main
results = []
for argv in json.loads(sys.argv[2]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = main(argv)
    results.append([status, err.getvalue()])
print(json.dumps(results))
"""


def test_the_file_size_limit_fails_every_format_in_one_line(sessions, tmp_path):
    """RLIMIT_FSIZE (``ulimit -f``) of 16 KiB: SIGXFSZ does not kill the run, every format is
    refused in one line, the previous file intact (PNG: with the small session's PLY)."""
    runs, targets = [], []
    for suffix in MESH_FORMATS:
        targets.append(tmp_path / f"out{suffix}")
        runs.append(["deform", str(sessions[0]), "-o", str(targets[-1])])
    shot = tmp_path / "shot.png"
    targets += [tmp_path / "small.ply", shot]
    runs.append(["deform", str(sessions[1]), "-o", str(targets[-2]), "--screenshot", str(shot)])
    for target in targets:
        target.write_bytes(OLD)
    done = subprocess.run([sys.executable, "-c", _UNDER_LIMIT, str(16 << 10), json.dumps(runs)],
                          capture_output=True, text=True, env=child_env(), timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    for (status, err), argv in zip(json.loads(done.stdout.splitlines()[-1]), runs, strict=True):
        lines = err.strip().splitlines()
        assert status == 2 and len(lines) == 1, (argv, err)
        assert "the file-size limit (ulimit -f) is reached" in lines[0], lines[0]
    assert all(t.read_bytes() == OLD for t in targets) and leftovers(tmp_path) == []


def test_compare_json_and_figure_are_all_or_nothing(full_disk, sessions, capfd, tmp_path):
    """``compare --json X --figure Y`` with Y on a full disk: X keeps its old content and no
    error names a temporary file."""
    results, figure = tmp_path / "q.json", full_disk / "q.png"
    results.write_bytes(OLD)
    status = main(["compare", str(sessions[1]), "--quick", "--arap-iterations", "3",
                   "--json", str(results), "--figure", str(figure)])  # fmt: skip
    line = one_line_error(status, capfd, "no space left on the device")
    assert TEMP_PREFIX not in line and results.read_bytes() == OLD and not figure.exists()
    assert leftovers(full_disk) == [] and leftovers(tmp_path) == []


@pytest.fixture
def fake_bench(monkeypatch):
    """The benchmark itself takes minutes; its results are replaced, the writing is real."""
    from edgedeform.app.studies import bench

    monkeypatch.setattr(bench, "run_benchmark", lambda **kwargs: {"drag_ms": 1.25})
    monkeypatch.setattr(bench, "format_report", lambda results: "report")


def test_bench_json_never_writes_through_a_symbolic_link(fake_bench, tmp_path, capfd):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(OLD)
    link = tmp_path / "results.json"
    link.symlink_to(victim)
    assert main(["bench", "--quick", "--json", str(link)]) == 0
    assert victim.read_bytes() == OLD and not link.is_symlink()
    assert json.loads(link.read_text()) == {"drag_ms": 1.25}


def test_bench_json_on_a_full_disk_keeps_the_previous_results(fake_bench, full_disk, capfd):
    results = full_disk / "results.json"
    results.write_bytes(OLD)
    (full_disk / "filler").write_bytes(b"x" * (12 << 10))
    filler_size = (full_disk / "filler").stat().st_size
    while True:  # fill every block that is left
        try:
            with open(full_disk / "filler", "ab") as stream:
                stream.write(b"x" * 1024)
        except OSError:
            break
    assert (full_disk / "filler").stat().st_size >= filler_size
    one_line_error(main(["bench", "--quick", "--json", str(results)]), capfd, "no space left")
    assert results.read_bytes() == OLD and leftovers(full_disk) == []


# -- point data kept or refused; names escaped -------------------------------------------------


def coloured_sphere() -> pv.PolyData:
    mesh = bumpy_sphere(2)
    n = mesh.n_points
    mesh.point_data["RGB"] = (np.arange(3 * n).reshape(n, 3) * 7 % 256).astype(np.uint8)
    mesh.point_data["quality"] = np.linspace(0.0, 1.0, n)
    mesh.point_data["label"] = np.arange(n, dtype=np.int32)
    return mesh


@pytest.fixture
def coloured_session(tmp_path):
    from edgedeform.core import Deformer
    from edgedeform.core.session import save_session, session_from_deformer

    mesh_path = write_mesh(coloured_sphere(), tmp_path / "scan.ply")
    d = Deformer(read_mesh(mesh_path), nodes=20)
    d.fix(d.node_vertex_ids[:3])
    d.move({int(d.node_vertex_ids[10]): d.rest_positions[10] * 1.3})
    return save_session(session_from_deformer(d, mesh_path), tmp_path / "s.json")


def test_ply_to_ply_keeps_colours_and_scalar_properties(coloured_session, tmp_path, capfd):
    out = tmp_path / "out.ply"
    assert main(["deform", str(coloured_session), "-o", str(out)]) == 0
    scan, result = read_mesh(tmp_path / "scan.ply"), read_mesh(out)
    for name in ("RGB", "quality", "label"):
        assert np.array_equal(result.point_data[name], scan.point_data[name]), name
    assert not np.allclose(result.points, scan.points)  # it was deformed
    header = out.read_bytes()[:600]
    assert b"property uchar red" in header and b"property double quality" in header


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".off"])
def test_a_format_that_would_drop_point_data_is_refused(coloured_session, tmp_path, capfd,
                                                         suffix):  # fmt: skip
    out = tmp_path / f"out{suffix}"
    line = one_line_error(main(["deform", str(coloured_session), "-o", str(out)]), capfd,
                    "would drop the point data 'RGB'")  # fmt: skip
    assert ".vtp" in line and not out.exists() and leftovers(tmp_path) == []


def test_vtp_escapes_point_data_names(tmp_path, capfd):
    from edgedeform.core import Deformer
    from edgedeform.core.session import save_session, session_from_deformer

    mesh = bumpy_sphere(2)
    names = ['say "hi"', "a < b & c > d", "it's"]
    for index, name in enumerate(names):
        mesh.point_data[name] = np.full(mesh.n_points, float(index))
    mesh_path = write_mesh(mesh, tmp_path / "in.vtp")
    loaded = read_mesh(mesh_path)
    assert all(np.all(loaded.point_data[name] == i) for i, name in enumerate(names))
    d = Deformer(loaded, nodes=20)
    d.fix(d.node_vertex_ids[:3])
    session = save_session(session_from_deformer(d, mesh_path), tmp_path / "s.json")
    out = tmp_path / "out.vtp"
    assert main(["deform", str(session), "-o", str(out)]) == 0
    result = read_mesh(out)
    assert all(np.all(result.point_data[name] == i) for i, name in enumerate(names))
    assert list(mesh.point_data.keys()) == list(bumpy_sphere(2).point_data.keys()) + names
