"""Every case of issue 10: a correct result, or one clear line and exit 2 within seconds, with no
file left at or beside the output path.

Input files go through ``graph`` (in process, file descriptors captured), outputs through
``deform``/``render``/``demo``; signals and native-reader cases run in real processes.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    as_under_nohup,
    bumpy_sphere,
    default_signals,
    graph_refuses,
    leftovers,
    one_line_error,
    sphere_session,
)
from edgedeform.app.cli import main
from edgedeform.core.errors import MeshReadError, MeshValidationError, OutputError
from edgedeform.core.intake import prepare_mesh, read_mesh
from edgedeform.core.output import TEMP_PREFIX, Outputs, sweep_stale_temps, write_mesh

SPHERE = bumpy_sphere(1)
POINTS = np.asarray(SPHERE.points, dtype=np.float32)
FACES = np.asarray(SPHERE.regular_faces, dtype=np.int64)





def ascii_ply(face_rows: str, n_faces: int) -> str:
    rows = "\n".join(" ".join(map(str, p)) for p in POINTS.tolist())
    return (f"ply\nformat ascii 1.0\nelement vertex {len(POINTS)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {n_faces}\n"
            f"property list uchar int vertex_indices\nend_header\n{rows}\n{face_rows}\n")


def binary_ply(count_type: str, count_bytes: bytes) -> bytes:
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(POINTS)}\n"
              "property float x\nproperty float y\nproperty float z\nelement face 2\n"
              f"property list {count_type} int vertex_indices\nend_header\n")
    return header.encode() + POINTS.tobytes() + (count_bytes + struct.pack("<3i", 0, 1, 2)) * 2


def off_text(n_faces_header: int | str, header: str = "OFF\n") -> str:
    body = "\n".join(" ".join(map(str, p)) for p in POINTS.tolist())
    faces = "\n".join(f"3 {a} {b} {c}" for a, b, c in FACES[:4])
    return f"{header}{len(POINTS)} {n_faces_header} 0\n{body}\n{faces}\n"


def stl_text(lines_edit=None) -> str:
    lines = ["solid s"]
    for a, b, c in FACES:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"vertex {x} {y} {z}" for x, y, z in POINTS[[a, b, c]].tolist()]
        lines += ["endloop", "endfacet"]
    lines.append("endsolid s")
    if lines_edit:
        lines_edit(lines)
    return "\n".join(lines) + "\n"


def _set(lines, index, value):
    lines[index] = value


INPUT_CASES = [
    ("negative_list.ply", ascii_ply("-3 0 2 1\n3 0 1 2", 2), "malformed face row"),
    ("count_minus_one.ply", binary_ply("char", struct.pack("<b", -1)), "face list of length -1"),
    ("count_4e9.ply", binary_ply("uint", struct.pack("<I", 4_000_000_000)), "cannot hold"),
    ("count_nan.ply", binary_ply("float", struct.pack("<f", float("nan"))), "malformed PLY header"),
    ("index_2_63.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9223372036854775808\n", "do not exist"),
    ("index_2_64.off", off_text(4).replace("3 0 ", "3 18446744073709551616 ", 1), "do not exist"),
    ("bad_line.stl", stl_text(lambda ls: _set(ls, 20, "vertex 1 2 x")), "malformed ASCII STL"),
    ("no_endloop.stl", stl_text(lambda ls: _set(ls, 6, "endfacet")), "endloop"),
    ("more_faces.off", off_text(2), "rows more than its header announces"),
    ("negative.off", off_text(-4), "negative vertex or face count"),
    ("tiny.obj", "".join(f"v {x * 1e-300} {y * 1e-300} {z * 1e-300}\n" for x, y, z in
                         POINTS.tolist()) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c
                                                    in FACES), "too small"),  # fmt: skip
    ("huge_points.vtp", '<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1">'
     '<PolyData><Piece NumberOfPoints="1000000000000" NumberOfPolys="0"></Piece></PolyData>'
     "</VTKFile>\n", "claims 1000000000000"),
]


@pytest.mark.parametrize("name, content, pattern", INPUT_CASES, ids=[c[0] for c in INPUT_CASES])
def test_bad_input_is_one_line(tmp_path, capfd, name, content, pattern):
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    graph_refuses(tmp_path, capfd, path, pattern)


def test_truncated_ascii_vtk_is_refused_not_zero_filled(tmp_path, capfd):
    mesh = bumpy_sphere(1)
    mesh.point_data["Normals"] = mesh.point_normals
    whole = mesh.save(tmp_path / "whole.vtk", binary=False) or tmp_path / "whole.vtk"
    text = whole.read_text()
    cut = tmp_path / "cut.vtk"
    cut.write_text(text[: text.index("LOOKUP_TABLE") + 300])
    graph_refuses(tmp_path, capfd, cut, "truncated ASCII VTK file")
    whole_mesh = read_mesh(whole)  # the whole file still reads, normals and all
    np.testing.assert_allclose(whole_mesh.point_data["Normals"], mesh.point_normals, atol=1e-6)


def test_special_files_and_paths_are_one_line(tmp_path, capfd):
    fifo = tmp_path / "pipe.ply"
    os.mkfifo(fifo)
    graph_refuses(tmp_path, capfd, fifo, "not a regular file")
    fifo.unlink()
    graph_refuses(tmp_path, capfd, Path("/dev/zero"), "not a regular file")
    loop = tmp_path / "loop.ply"
    loop.symlink_to(loop)
    graph_refuses(tmp_path, capfd, loop, "loop of symbolic links")
    loop.unlink()
    with pytest.raises(MeshReadError, match="NUL"):
        read_mesh("mesh\0.ply")
    line = graph_refuses(tmp_path, capfd, Path("x" * 4000 + ".ply"), "does not exist|too long")
    assert "…" in line  # a 4,000-character path is cut, not printed whole


def test_a_session_on_dev_zero_is_refused(tmp_path, capfd):
    session = tmp_path / "s.json"
    session.write_text(json.dumps({"edgedeform_session": 2, "mesh": "/dev/zero", "nodes": 4}))
    out = tmp_path / "o.ply"
    one_line_error(main(["deform", str(session), "-o", str(out)]), capfd,
                   "does not exist|regular file")  # fmt: skip
    assert not out.exists() and leftovers(tmp_path) == []


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("s10")
    mesh_path, session_path, _ = sphere_session(folder, 2, 20, 3, 10, 1.3)
    return session_path


def test_upper_case_extensions_write_the_file(session, tmp_path, capfd):
    out, shot = tmp_path / "out.PLY", tmp_path / "S.PNG"
    out.write_bytes(b"old")
    assert main(["deform", str(session), "-o", str(out), "--screenshot", str(shot)]) == 0
    assert read_mesh(out).n_points == read_mesh(session.parent / "sphere.ply").n_points
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = tmp_path / "X.PNG"
    assert main(["render", str(session), "-o", str(png), "--size", "48", "32"]) == 0
    assert png.stat().st_size > 100
    assert leftovers(tmp_path) == []


def test_outputs_are_checked_before_any_work(session, tmp_path, capfd):
    same = tmp_path / "x.vtp"
    one_line_error(main(["deform", str(session), "-o", str(same), "--graph-out", str(same)]), capfd,
             "named as two outputs")  # fmt: skip
    ok = tmp_path / "ok.ply"
    started = time.perf_counter()
    one_line_error(main(["deform", str(session), "-o", str(ok), "--screenshot",
                   str(tmp_path / "missing" / "x.png")]), capfd, "does not exist")  # fmt: skip
    assert time.perf_counter() - started < 5  # refused before the solve
    loop = tmp_path / "loop.ply"
    loop.symlink_to(loop)
    one_line_error(main(["deform", str(session), "-o", str(loop)]), capfd, "loop of symbolic links")
    loop.unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_huge_target_is_refused_not_written_as_inf(tmp_path, capfd):
    _, session_path, _ = sphere_session(tmp_path, 2, 20, 3, 10, 1.5)
    document = json.loads(session_path.read_text())
    document["moved"][0]["to"] = [1e150 * c for c in document["moved"][0]["to"]]
    session_path.write_text(json.dumps(document))
    out = tmp_path / "out.ply"
    one_line_error(main(["deform", str(session_path), "-o", str(out)]), capfd,
             "NaN or infinite|times the mesh's size")  # fmt: skip
    assert not out.exists() and leftovers(tmp_path) == []


def test_no_error_names_a_temporary_file(tmp_path):
    target = tmp_path / "r.ply"
    with Outputs() as outputs:
        outputs.add(target, (".ply",))

        def fail(temp: Path) -> None:
            raise OSError(f"cannot open {temp}")

        with pytest.raises(OutputError) as error:
            outputs.write(target, fail)
    assert TEMP_PREFIX not in str(error.value) and str(target) in str(error.value)
    assert leftovers(tmp_path) == []


def test_look_alike_files_of_dead_processes_are_kept(tmp_path):
    """Files merely named like the temporary files of the first releases (a dead PID in the
    name, no marker) are the user's: the sweep keeps them (issue 21; the sweep of ours is
    tested in test_robust_issue21_outputs.py)."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    look_alike = tmp_path / f"{TEMP_PREFIX}{dead}-abc123-out.ply"
    other = tmp_path / ".out.abc.ply"  # not our pattern
    for path in (look_alike, other):
        path.write_bytes(b"partial")
        os.utime(path, (1, 1))
    write_mesh(SPHERE, tmp_path / "out.ply")
    assert look_alike.exists() and other.exists()
    assert sweep_stale_temps(tmp_path, min_age=0) == []


def test_tiny_mesh_renders_something(tmp_path, capfd):
    import pyvista as pv

    mesh = bumpy_sphere(2)
    mesh.points = np.asarray(mesh.points, dtype=np.float64) * 1e-25
    path = write_mesh(mesh, tmp_path / "tiny.vtp")
    png = tmp_path / "tiny.png"
    assert main(["render", str(path), "-o", str(png), "--size", "64", "48"]) == 0
    pixels = np.asarray(pv.read(png).active_scalars)[:, :3].astype(int)
    background = pixels[0]
    assert (np.abs(pixels - background).max(axis=1) > 30).mean() > 0.05  # not blank


def test_failed_demo_leaves_no_folders(tmp_path, capfd):
    target = tmp_path / "a" / "b" / "c"
    status = main(["demo", "--mesh", str(tmp_path / "missing.ply"), "--output-dir", str(target)])
    one_line_error(status, capfd, "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_obj_output_keeps_rotated_normals_and_texture(tmp_path):
    from edgedeform.core import Deformer

    mesh = bumpy_sphere(2)
    normals = mesh.point_normals
    lines = [f"v {x} {y} {z}" for x, y, z in np.asarray(mesh.points).tolist()]
    lines += [f"vn {x} {y} {z}" for x, y, z in normals.tolist()]
    lines += [f"vt {i / mesh.n_points} 0.5" for i in range(mesh.n_points)]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in
              (np.asarray(mesh.regular_faces) + 1).tolist()]  # fmt: skip
    source = tmp_path / "in.obj"
    source.write_text("\n".join(lines) + "\n")
    d = Deformer(read_mesh(source), nodes=20)
    turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # a quarter turn about z, rigid
    d.move({int(v): turn @ p for v, p in zip(d.node_vertex_ids, d.rest_positions, strict=True)})
    out = write_mesh(d.deform(), tmp_path / "out.obj")
    text = out.read_text().splitlines()
    vn = np.array([[float(w) for w in t.split()[1:]] for t in text if t.startswith("vn ")])
    vt = [t for t in text if t.startswith("vt ")]
    assert len(vn) == mesh.n_points and len(vt) == mesh.n_points
    np.testing.assert_allclose(vn, normals @ turn.T, atol=1e-3)


def test_peer_variants_load(tmp_path):
    """OBJ faces continued with a backslash, OFF with leading whitespace and glued counts, and
    empty or point-only binary PLYs (a point cloud, not "truncated")."""
    obj = tmp_path / "wrap.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 \\\n 4 3\n")
    assert prepare_mesh(read_mesh(obj)).faces.shape == (2, 3)
    off = tmp_path / "ws.off"
    off.write_text("   \t  OFF4 2 0 # counts glued\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n"
                   "3 0 1 2 1 0 0\n3 1 3 2\n")  # fmt: skip
    assert prepare_mesh(read_mesh(off)).faces.shape == (2, 3)
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n"
              "property float y\nproperty float z\nelement face 0\n"
              "property list uchar int vertex_indices\nend_header\n")
    points = tmp_path / "points_bin.ply"
    points.write_bytes(header.format(n=3).encode() + np.eye(3, dtype=np.float32).tobytes())
    with pytest.raises(MeshValidationError, match="no faces"):
        prepare_mesh(read_mesh(points))
    empty = tmp_path / "empty_bin.ply"
    empty.write_bytes(header.format(n=0).encode())
    with pytest.raises(MeshReadError, match="no points|no vertices") as error:
        read_mesh(empty)
    assert "truncated" not in str(error.value)


def _run_and_signal(tmp_path: Path, session: Path, number: int, preexec=default_signals):
    """Start ``deform`` in a process (set up by ``preexec``), send ``number`` once its temporary
    file exists."""
    out = tmp_path / "out.ply"
    env = dict(os.environ)
    process = subprocess.Popen([sys.executable, "-m", "edgedeform.app.cli", "deform",
                                str(session), "-o", str(out), "--screenshot",
                                str(tmp_path / "out.png")],
                               stderr=subprocess.PIPE, text=True, env=env,
                               preexec_fn=preexec)  # fmt: skip
    deadline = time.monotonic() + 60
    while not any(p.name.startswith(TEMP_PREFIX) for p in tmp_path.iterdir()):
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.005)
    process.send_signal(number)
    _, err = process.communicate(timeout=60)
    return process.returncode, err, out


@pytest.mark.parametrize("number, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_a_run_leaves_nothing(session, tmp_path, number, status):
    work = tmp_path / "w"
    work.mkdir()
    code, err, out = _run_and_signal(work, session, number)
    assert code == status, err
    assert "Traceback" not in err and "Failed to load" not in err
    assert err.strip().count("\n") == 0
    assert not out.exists() and leftovers(work) == []


def test_a_run_started_under_nohup_outlives_a_hangup(session, tmp_path):
    """``nohup edgedeform deform … &`` and then the terminal closes: SIGHUP, which nohup set to
    be ignored, stays ignored (the handlers took it and exited 143 with nothing written), and
    the run writes its outputs."""
    work = tmp_path / "w"
    work.mkdir()
    code, err, out = _run_and_signal(work, session, signal.SIGHUP, preexec=as_under_nohup)
    assert code == 0, err
    assert read_mesh(out).n_points == read_mesh(session.parent / "sphere.ply").n_points
    assert (work / "out.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert leftovers(work) == []


def test_an_ignored_signal_inside_a_held_step_lets_the_next_one_through():
    """Two signals inside ``signals_deferred``, the first of them ignored by the launcher (nohup's
    SIGHUP): the ignored one is passed over and the second unwinds as itself."""
    from edgedeform.core.signals import Terminated, install_signal_handlers, signals_deferred

    previous = {number: signal.signal(number, signal.SIG_IGN) for number in [signal.SIGHUP]}
    previous.update(install_signal_handlers())
    try:
        with pytest.raises(Terminated, match="SIGTERM"), signals_deferred():
            os.kill(os.getpid(), signal.SIGHUP)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


@pytest.mark.parametrize("number, raised", [(signal.SIGTERM, "Terminated"),
                                           (signal.SIGINT, "KeyboardInterrupt")])  # fmt: skip
def test_a_signal_during_an_import_lands_after_it(tmp_path, number, raised):
    """A real process with the CLI's handlers sends itself the signal from inside a module's
    body (as VTK's lazy imports were caught by SIGTERM in CI, ending with signal 11): the
    import finishes, then the signal unwinds as usual. The child gets the signals' defaults
    (``default_signals``): a test run started with SIGINT ignored (``nohup … &``) passes that
    on, and the handlers rightly leave an ignored signal ignored."""
    (tmp_path / "slow_module.py").write_text(
        f"import os, time\nos.kill(os.getpid(), {int(number)})\ntime.sleep(0.2)\nWHOLE = True\n"
    )
    script = (
        "import sys, time\n"
        f"sys.path.insert(0, {str(tmp_path)!r})\n"
        "from edgedeform.core.signals import install_signal_handlers\n"
        "install_signal_handlers()\n"
        "try:\n"
        "    import slow_module\n"
        "    time.sleep(5)\n"
        "    print('never interrupted')\n"
        "except KeyboardInterrupt as exc:\n"
        "    print(type(exc).__name__, getattr(sys.modules.get('slow_module'), 'WHOLE', False))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, preexec_fn=default_signals)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [raised, "True"]


def test_ctrl_c_inside_a_write_waits_for_the_writer_then_cleans_up(tmp_path, python_sigint):
    """SIGINT while a writer runs is held until the writer returns (it never lands inside VTK);
    then it interrupts, the temporary file is removed and the target keeps its old content."""
    target = tmp_path / "r.ply"
    target.write_bytes(b"old")
    finished = []

    def writer(temp: Path) -> None:
        os.kill(os.getpid(), signal.SIGINT)  # arrives while the writer runs
        SPHERE.save(temp, binary=True)
        finished.append(temp.stat().st_size)

    with pytest.raises(KeyboardInterrupt), Outputs() as outputs:
        outputs.add(target, (".ply",))
        outputs.write(target, writer)
        outputs.commit()
    assert finished and finished[0] > 0  # the writer ran to its end
    assert target.read_bytes() == b"old" and leftovers(tmp_path) == []


@pytest.mark.parametrize("how", ["outputs", "write_mesh"])
def test_a_signal_as_a_temporary_file_is_made_leaves_nothing(tmp_path, monkeypatch, how,
                                                             python_sigint):  # fmt: skip
    """SIGINT right after the temporary file is created (before anyone had noted it: a SIGTERM
    race that the signal test above met once in CI) still ends with the file removed."""
    from edgedeform.core import output as output_module

    real = output_module._create_temp

    def create_then_signal(*args, **kwargs):
        made = real(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # handled as soon as the file exists
        return made

    monkeypatch.setattr(output_module, "_create_temp", create_then_signal)
    with pytest.raises(KeyboardInterrupt):
        if how == "outputs":
            with Outputs() as outputs:
                outputs.add(tmp_path / "a.ply", (".ply",))
        else:
            write_mesh(SPHERE, tmp_path / "a.ply")
    assert leftovers(tmp_path) == [] and not (tmp_path / "a.ply").exists()


def test_a_vtk_reader_that_dies_is_one_sentence(tmp_path, monkeypatch):
    """VTK's readers run in a child process: one that runs out of memory (here: an address
    space too small to load VTK at all) is a MeshReadError, and this process lives on."""
    from edgedeform.core import native_read

    path = write_mesh(SPHERE, tmp_path / "m.vtp")
    monkeypatch.setattr(native_read, "BASE_MEMORY", 64 << 20)
    monkeypatch.setattr(native_read, "MEMORY_PER_BYTE", 0)
    with pytest.raises(MeshReadError, match="VTK's reader|memory") as error:
        read_mesh(path)
    assert "\n" not in str(error.value)
    monkeypatch.undo()
    assert read_mesh(path).n_points == SPHERE.n_points


def test_a_session_path_loop_or_a_nul_mesh_is_one_line(tmp_path, capfd):
    loop = tmp_path / "loop.json"
    loop.symlink_to(loop)
    out = tmp_path / "o.ply"
    one_line_error(main(["deform", str(loop), "-o", str(out)]), capfd, "loop of symbolic links")
    loop.unlink()
    session = tmp_path / "s.json"
    session.write_text(json.dumps({"edgedeform_session": 2, "mesh": "m\u0000.ply", "nodes": 4}))
    one_line_error(main(["deform", str(session), "-o", str(out)]), capfd,
             "does not exist|NUL|must be a path")  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]


def test_a_signal_during_a_numba_compile_lands_after_it(tmp_path):
    """SIGTERM that arrives while numba compiles (here from inside its typing of an overload,
    so the compiler's frames are on the stack) waits for the compile: the function works, no
    half-built llvmlite object prints a traceback, then the signal unwinds as usual."""
    script = (
        "import os, signal, sys, time\n"
        "import numba\n"
        "from numba.extending import overload\n"
        "from edgedeform.core.signals import Terminated, install_signal_handlers\n"
        "install_signal_handlers()\n"
        "def twice(x):\n"
        "    return 2 * x\n"
        "@overload(twice)\n"
        "def _twice(x):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(0.2)\n"
        "    return lambda x: 2 * x\n"
        "@numba.njit\n"
        "def use(x):\n"
        "    return twice(x) + 1\n"
        "try:\n"
        "    value = use(20)\n"
        "    time.sleep(5)\n"
        "    print('never interrupted')\n"
        "except Terminated:\n"
        "    print('Terminated', value)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["Terminated", "41"]
    assert "Traceback" not in done.stderr, done.stderr


def test_a_signal_as_an_input_opens_unwinds_as_a_signal(tmp_path, monkeypatch):
    """A signal that lands the moment ``os.fdopen`` has made the input's descriptor a stream
    (CI: ``deform`` interrupted while it read its mesh exited 2 with "[Errno 9] Bad file
    descriptor"): the stream, dropped by the unwinding, closed the descriptor and the clean-up
    closed it again, an OSError in place of the signal. The signal must unwind as itself."""
    from edgedeform.core import intake
    from edgedeform.core.signals import Terminated, install_signal_handlers

    path = tmp_path / "in.ply"
    path.write_bytes(b"ply\n")
    real_fdopen = os.fdopen

    def fdopen_then_signal(fd, *args, **kwargs):
        # The stream is on the value stack when the handler runs, as inside os.fdopen itself.
        return (real_fdopen(fd, *args, **kwargs), os.kill(os.getpid(), signal.SIGTERM))[0]

    monkeypatch.setattr(intake.os, "fdopen", fdopen_then_signal)
    previous = install_signal_handlers()
    try:
        with pytest.raises(Terminated):
            intake.read_input_bytes(path)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
