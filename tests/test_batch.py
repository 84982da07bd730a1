"""``deform --batch`` / ``check --batch`` on Dask: a real scheduler and two real worker processes.

Everything listens on 127.0.0.1 (``--host 127.0.0.1``, no dashboards). The cases are tiny (a few
hundred vertices, 16 nodes) so each takes well under a second once a worker is warm. Faults are
real: a worker process killed with SIGKILL, a case process that calls ``os._exit(1)`` or hangs
(the documented test hook ``EDGEDEFORM_DEBUG_CASE_FAULT`` of ``app.checks.runner``, set only in
the environment of the workers these tests start), SIGINT to the client.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import bumpy_grid, bumpy_sphere, default_signals
from edgedeform.app.paths import REPO

pytestmark = pytest.mark.slow

FAULTS = "zz_crash=exit,zz_hang=hang"
BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def environment(**extra: str) -> dict[str, str]:
    env = dict(os.environ, **extra)
    env["PATH"] = os.pathsep.join([str(BIN), env.get("PATH", "")])
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    return env


def cli(*args, env=None, timeout=240, cwd=None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "edgedeform.app.cli", *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, env=env or environment(),
                          timeout=timeout, cwd=cwd)  # fmt: skip


def first_progress_line(client: subprocess.Popen) -> str:
    """Read the client's stderr up to its first progress line (a case has finished)."""
    for line in client.stderr:
        if line.startswith("deform ["):
            return line
    raise AssertionError("the client ended before any case finished")


def make_cases(folder: Path, n_per_mesh: int = 6) -> list[str]:
    """Sessions on two small meshes (a .ply sphere, a .vtp open grid), 2 × n_per_mesh cases:
    the same key points fixed, one different key point moved each; one with its own ε."""
    from edgedeform.core import Deformer
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.output import write_mesh
    from edgedeform.core.session import save_session, session_from_deformer

    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for label, mesh in (("sphere", bumpy_sphere(2)), ("grid", bumpy_grid(12))):
        suffix = ".ply" if label == "sphere" else ".vtp"
        (folder / "meshes").mkdir(exist_ok=True)
        mesh_path = write_mesh(mesh, folder / "meshes" / f"{label}{suffix}")
        d = Deformer(read_mesh(mesh_path), nodes=16)
        for i in range(n_per_mesh):
            d.clear()
            d.fix(d.node_vertex_ids[:3])
            d.move({int(d.node_vertex_ids[6 + i]): d.rest_positions[6 + i] + [0.0, 0.0, 0.2]})
            session = session_from_deformer(d, mesh_path)
            if i == n_per_mesh - 1:
                session.solver = replace(session.solver, epsilon=1e-4)  # not in the cache key
            name = f"{label}{i}"
            save_session(session, folder / f"{name}.json")
            names.append(name)
    return sorted(names)


def outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def json_rows(stdout: str) -> dict[str, dict]:
    rows = [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]
    return {row["name"]: row for row in rows}


@pytest.fixture(scope="module")
def cases(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("batch") / "cases"
    make_cases(folder)
    return folder


@pytest.fixture(scope="module")
def reference(cases, tmp_path_factory) -> dict[str, bytes]:
    """The single-machine run: the embedded LocalCluster, two workers."""
    out = tmp_path_factory.mktemp("local")
    done = cli("deform", "--batch", cases, "-o", out, "--screenshot", "--jobs", "2", "--json")
    assert done.returncode == 0, done.stderr
    rows = json_rows(done.stdout)
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows.values())
    # Two meshes on two workers: at most four builds, the other cases hit the worker's cache.
    assert sum(r["graph_cached"] for r in rows.values()) >= 8, rows
    return outputs(out)


def wait_for_workers(address: str, n: int, timeout: float = 90.0) -> None:
    """Until the scheduler at ``address`` has exactly ``n`` workers (it may still be starting)."""
    from distributed import Client

    with Client(address, timeout="60s") as client:
        client.wait_for_workers(n, timeout=timeout)
        while len(client.scheduler_info()["workers"]) != n:
            time.sleep(0.2)


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (a free port)."""

    def __init__(self, env: dict[str, str]) -> None:
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.env = env
        self.scheduler = self._start(["scheduler", "--host", "127.0.0.1", "--port",
                                      str(self.port), "--no-dashboard"])  # fmt: skip
        self.workers: list[subprocess.Popen] = []

    def _start(self, args: list[str]) -> subprocess.Popen:
        # ``python -m dask``: the ``dask`` script may not be installed beside this Python.
        return subprocess.Popen([sys.executable, "-m", "dask", *args], env=self.env,
                                start_new_session=True, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)  # fmt: skip

    def add_worker(self) -> subprocess.Popen:
        worker = self._start(["worker", self.address, "--host", "127.0.0.1", "--nworkers", "1",
                              "--nthreads", "1", "--no-dashboard", "--no-nanny"])  # fmt: skip
        self.workers.append(worker)
        return worker

    def wait_for_workers(self, n: int) -> None:
        wait_for_workers(self.address, n)

    def alive(self) -> list[subprocess.Popen]:
        return [w for w in self.workers if w.poll() is None]

    def close(self) -> None:
        for process in [*self.workers, self.scheduler]:
            if process.poll() is None:
                process.kill()
            process.wait()


@pytest.fixture(scope="module")
def cluster():
    cluster = Cluster(environment(EDGEDEFORM_DEBUG_CASE_FAULT=FAULTS))
    try:
        cluster.add_worker()
        cluster.add_worker()
        cluster.wait_for_workers(2)
        yield cluster
    finally:
        cluster.close()


@pytest.fixture
def two_workers(cluster):
    """The cluster with two live workers (a test before may have killed one)."""
    while len(cluster.alive()) < 2:
        cluster.add_worker()
    cluster.wait_for_workers(2)
    return cluster


# -- results ------------------------------------------------------------------------------------


def test_cluster_batch_equals_the_local_run_and_a_fresh_deformer(cases, reference, two_workers,
                                                                  tmp_path):  # fmt: skip
    from edgedeform.core.output import write_mesh
    from edgedeform.core.session import build_deformer, load_session

    for ship in (False, True):
        out = tmp_path / f"ship{ship}"
        flags = ["--ship-inputs"] if ship else []
        done = cli("deform", "--batch", cases, "-o", out, "--screenshot",
                   "--scheduler", two_workers.address, *flags)  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert "12 deformed, 0 errors" in done.stdout
        assert outputs(out) == reference, f"ship_inputs={ship}"
    # Against a Deformer built from scratch in this process, no cache (mesh files only).
    for name in ("sphere0", "sphere5", "grid3"):
        session = load_session(cases / f"{name}.json")
        path = tmp_path / f"{name}{session.mesh.suffix}"
        write_mesh(build_deformer(session).deform(), path)
        assert path.read_bytes() == reference[path.name], name
    progress = [line for line in done.stderr.splitlines() if line.startswith("deform [")]
    assert len(progress) == 12 and re.search(r"12/12 \w+: ok · 0 failed, 0 running", progress[-1])


def test_cluster_check_batch_passes_baselines_and_writes_diffs(cases, reference, two_workers,
                                                               tmp_path):  # fmt: skip
    folder = tmp_path / "check"
    shutil.copytree(cases, folder)
    for name in ("sphere0", "sphere1", "grid0"):
        (folder / f"{name}.png").write_bytes(reference[f"{name}.png"])
        ext = ".ply" if name.startswith("sphere") else ".vtp"
        (folder / f"{name}.ref{ext}").write_bytes(reference[f"{name}{ext}"])
    for path in folder.glob("*.json"):
        if path.stem not in ("sphere0", "sphere1", "grid0"):
            path.unlink()
    # sphere1 against sphere0's baseline and reference: a failure with diff images.
    (folder / "sphere1.png").write_bytes(reference["sphere0.png"])
    (folder / "sphere1.ref.ply").write_bytes(reference["sphere0.ply"])
    done = cli("check", "--batch", folder, "--scheduler", two_workers.address, "--json")
    assert done.returncode == 1, done.stderr
    rows = json_rows(done.stdout)
    assert {n: r["status"] for n, r in rows.items()} == {
        "grid0": "pass", "sphere0": "pass", "sphere1": "fail"}  # fmt: skip
    assert rows["sphere0"]["changed"] == 0.0 and rows["sphere0"]["max_distance"] == 0.0
    assert rows["sphere1"]["max_distance"] > 1e-3
    assert Path(rows["sphere1"]["diff_image"]) == folder / "sphere1.diff.png"
    assert (folder / "sphere1.diff.png").is_file() and (folder / "sphere1.actual.png").is_file()
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]


# -- faults -------------------------------------------------------------------------------------


def test_crashing_hanging_and_broken_cases_are_their_own_rows(cases, reference, two_workers,
                                                               tmp_path):  # fmt: skip
    folder = tmp_path / "faults"
    shutil.copytree(cases, folder)
    shutil.copyfile(folder / "sphere0.json", folder / "zz_crash.json")  # os._exit(1) (the hook)
    shutil.copyfile(folder / "sphere1.json", folder / "zz_hang.json")  # sleeps: --timeout
    broken = json.loads((folder / "grid0.json").read_text())
    broken["mesh"] = "meshes/missing.vtp"
    (folder / "zz_broken.json").write_text(json.dumps(broken))  # a real EdgeDeformError
    out = tmp_path / "out"
    done = cli("deform", "--batch", folder, "-o", out, "--screenshot", "--json",
               "--timeout", "8", "--scheduler", two_workers.address)  # fmt: skip
    assert done.returncode == 2, done.stderr
    rows = json_rows(done.stdout)
    assert len(rows) == 15
    assert rows["zz_crash"]["message"] == "crashed (exit status 1)"
    assert rows["zz_hang"]["message"] == "timed out after 8 s"
    assert "does not exist" in rows["zz_broken"]["message"]
    assert [n for n, r in rows.items() if r["status"] != "ok"] == ["zz_broken", "zz_crash",
                                                                   "zz_hang"]  # fmt: skip
    assert outputs(out) == reference  # the other twelve, whole; nothing of the three
    assert len(two_workers.alive()) == 2  # the case processes died, not the workers


def test_a_worker_killed_mid_batch_loses_no_case(cases, reference, two_workers, tmp_path):
    out = tmp_path / "out"
    client = subprocess.Popen(
        [sys.executable, "-m", "edgedeform.app.cli", "deform", "--batch", str(cases), "-o",
         str(out), "--screenshot", "--json", "--scheduler", two_workers.address],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environment(),
    )  # fmt: skip
    try:
        first_progress_line(client)  # a case has finished: the batch is under way
        victim = two_workers.alive()[0]
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        stdout, stderr = client.communicate(timeout=180)
    finally:
        if client.poll() is None:
            client.kill()
    assert client.returncode == 0, stderr
    rows = json_rows(stdout)
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows.values()), rows
    assert outputs(out) == reference


@pytest.mark.parametrize("where", ["scheduler", "local"])
def test_ctrl_c_cancels_and_leaves_no_partial_files(cases, reference, two_workers, tmp_path,
                                                    where):  # fmt: skip
    """SIGINT to the client (--scheduler), or to its whole process group as a terminal's
    Ctrl-C does (the embedded cluster's workers get it too): exit 130, every output that is
    there is a whole one, no scratch folder or temporary file is left."""
    out = tmp_path / "out"
    engine = ["--scheduler", two_workers.address] if where == "scheduler" else ["--jobs", "2"]
    client = subprocess.Popen(
        [sys.executable, "-m", "edgedeform.app.cli", "deform", "--batch", str(cases), "-o",
         str(out), "--screenshot", *engine], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=environment(), start_new_session=True, preexec_fn=default_signals,
    )  # fmt: skip
    try:
        first_progress_line(client)
        if where == "scheduler":
            client.send_signal(signal.SIGINT)
        else:
            os.killpg(client.pid, signal.SIGINT)
        _, stderr = client.communicate(timeout=60)
    finally:
        if client.poll() is None:
            os.killpg(client.pid, signal.SIGKILL)
    assert client.returncode == 130, stderr
    # One line: no worker's KeyboardInterrupt traceback, no Dask log.
    lines = [line for line in stderr.splitlines()
             if line.strip() and not line.startswith(("deform [", "edgedeform: warning:"))]
    assert lines == ["edgedeform: error: interrupted"], stderr
    time.sleep(1.0)  # nothing may appear afterwards either
    left = outputs(out)
    assert 0 < len(left) < len(reference), sorted(left)
    assert all(reference[name] == data for name, data in left.items()), sorted(left)


# -- the README's commands ------------------------------------------------------------------------


def readme_batch_commands() -> tuple[list[str], list[str]]:
    """The two ``sh`` blocks of the README's batch section: (local, cluster) lines."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("### Batches: on this machine or on a Dask cluster", 1)[1]
    blocks = re.findall(r"```sh\n(.*?)```", section.split("\n### ", 1)[0], re.S)
    lines = [[line.split("  #")[0].strip() for line in block.strip().splitlines()]
             for block in blocks]  # fmt: skip
    return lines[0], lines[1]


def test_readme_batch_commands_run_as_written(tmp_path):
    """Each command line of the README's batch section, as written; the only change is a free
    port for 8786 (another program may hold it)."""
    from edgedeform.app.render import render_mesh
    from edgedeform.core.session import build_deformer, load_session

    local, remote = readme_batch_commands()
    assert len(local) == 2 and len(remote) == 4
    names = make_cases(tmp_path / "cases", n_per_mesh=2)
    for name in names:  # baselines for `check`
        deformer = build_deformer(load_session(tmp_path / "cases" / f"{name}.json"))
        render_mesh(deformer.deform(), tmp_path / "cases" / f"{name}.png",
                    reference_bounds=deformer.mesh.bounds)  # fmt: skip
    env = environment()
    port = str(free_port())
    background: list[subprocess.Popen] = []

    def shell(line: str) -> subprocess.CompletedProcess:
        done = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=240)  # fmt: skip
        assert done.returncode == 0, (line, done.stdout, done.stderr)
        return done

    try:
        for line in local:
            done = shell(line)
        assert len(json_rows(done.stdout)) == len(names)
        assert all(r["status"] == "pass" for r in json_rows(done.stdout).values())
        first = outputs(tmp_path / "out")
        assert len(first) == 2 * len(names)
        shutil.rmtree(tmp_path / "out")
        for line in remote:
            line = line.replace("8786", port)
            if line.endswith("&"):
                background.append(subprocess.Popen(
                    ["bash", "-c", f"exec {line[:-1]}"], cwd=tmp_path, env=env,
                    start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                ))  # fmt: skip
                if "worker" in line:
                    wait_for_workers(f"tcp://127.0.0.1:{port}", 1)
                continue
            done = shell(line)
        assert "passed, 0 failed, 0 errors" in done.stdout
        meshes = {name: data for name, data in first.items() if not name.endswith(".png")}
        assert outputs(tmp_path / "out") == meshes
    finally:
        for process in background:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
