"""Batches that no local user gets into, that never wait without an end, and whose outputs never
land on an input (issue 21).

Real processes throughout: the embedded cluster of a real ``deform --batch``; an attacker's
client run as another local user (``nobody``, when these tests run as root) against every port
that batch listens on; a ``dask scheduler`` with TLS certificates made here; a TCP listener that
accepts and never answers. Everything listens on 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

import pytest
from conftest import default_signals
from edgedeform.app.cli import main
from edgedeform.app.paths import REPO
from test_batch import free_port, make_cases, outputs, wait_for_workers

pytestmark = pytest.mark.slow

NOBODY = 65534


def environment(**extra: str) -> dict[str, str]:
    env = {name: value for name, value in os.environ.items()
           if name != "DASK_SCHEDULER_ADDRESS" and not name.startswith("DASK_DISTRIBUTED__COMM__")}
    return dict(env, PYTHONPATH=str(REPO), **extra)


def start_up_seconds(tmp_path: Path) -> float:
    """How long this machine takes now to start the CLI and refuse a batch at once (``--jobs
    0``): what a time limit below adds to its own seconds on a loaded machine."""
    (tmp_path / "startup").mkdir(exist_ok=True)
    (tmp_path / "startup" / "a.json").write_text("{}")
    done, seconds = cli("deform", "--batch", tmp_path / "startup", "-o", tmp_path / "o",
                        "--jobs", "0")  # fmt: skip
    assert done.returncode == 2
    return seconds


def cli(*args, env=None, timeout=180) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "edgedeform.app.cli", *map(str, args)],
                          capture_output=True, text=True, env=env or environment(),
                          timeout=timeout)  # fmt: skip
    return done, time.monotonic() - start


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines()
            if line.strip() and not line.startswith(("deform [", "check ["))]  # fmt: skip


@pytest.fixture(scope="module")
def cases(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sec") / "cases"
    make_cases(folder, n_per_mesh=1)
    return folder


# -- another local user against a running batch ---------------------------------------------------

ATTACK = textwrap.dedent("""
    import asyncio, json, os, sys, urllib.request
    from distributed import Client
    from distributed.security import Security

    async def run_code(address, security):
        # On the scheduler, in the batch's own process (its worker threads may all be busy).
        async with Client(address, security=security, asynchronous=True, timeout=4) as client:
            return await client.run_on_scheduler(os.getuid)

    report = {}
    for port in json.loads(sys.argv[1]):
        tries = {}
        for scheme, security in (("tcp", None), ("tls", Security.temporary())):
            try:
                uid = asyncio.run(asyncio.wait_for(
                    run_code(f"{scheme}://127.0.0.1:{port}", security), 10))
                tries[scheme] = f"ran code as uid {uid}"
            except BaseException as exc:
                tries[scheme] = "refused: " + type(exc).__name__
        for route in ("/info/main/workers.html", "/metrics", "/json/counts.json"):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}{route}", timeout=4) as r:
                    tries[route] = r.status
            except BaseException as exc:
                tries[route] = "refused: " + type(exc).__name__
        report[port] = tries
    print(json.dumps({"uid": os.getuid(), "ports": report}))
""")


def other_user() -> dict:
    """Popen arguments that run a process as another, unprivileged local user (``nobody``) when
    this is root; else as this user (who holds no credentials of the batch either)."""
    if os.geteuid() != 0:
        return {}
    return {"user": NOBODY, "group": NOBODY, "extra_groups": []}


def attacker_python(home: Path) -> tuple[str, dict[str, str]]:
    """A Python the other user can run with ``distributed`` importable (this venv's interpreter
    may sit in a folder only root can enter), and its environment; skips when there is none."""
    import cryptography
    import distributed

    paths = sorted({str(Path(m.__file__).resolve().parents[1]) for m in (distributed,
                                                                          cryptography)})
    env = {"PATH": "/usr/bin:/bin", "HOME": str(home), "PYTHONPATH": os.pathsep.join(paths),
           "PYTHONNOUSERSITE": "1", "DASK_CONFIG": str(home / "dask")}  # fmt: skip
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    candidates = [sys.executable, os.path.realpath(sys.executable), sys._base_executable,
                  shutil.which(version, path="/usr/local/bin:/usr/bin:/bin")]  # fmt: skip
    for candidate in dict.fromkeys(c for c in candidates if c):
        try:
            done = subprocess.run([candidate, "-c", "import distributed, cryptography"], env=env,
                                  cwd="/", capture_output=True, timeout=60, **other_user())
        except (OSError, subprocess.SubprocessError):
            continue
        if done.returncode == 0:
            return candidate, env
    pytest.skip(f"no Python that the user {other_user().get('user', os.getuid())} can run "
                "imports distributed")


def listening_ports(pid: int) -> set[int]:
    import psutil

    root = psutil.Process(pid)
    ports = set()
    for process in [root, *root.children(recursive=True)]:
        try:
            ports |= {c.laddr.port for c in process.net_connections("tcp")
                      if c.status == psutil.CONN_LISTEN}  # fmt: skip
        except psutil.Error:
            continue
    return ports


def running_case_process(pid: int) -> bool:
    import psutil

    for process in psutil.Process(pid).children(recursive=True):
        try:
            if "edgedeform.app.checks.runner" in " ".join(process.cmdline()):
                return True
        except psutil.Error:
            continue
    return False


def test_another_local_user_cannot_run_code_on_a_running_batch(cases, tmp_path):
    """A batch whose one case hangs (the runner's test hook), so its cluster stays up; the other
    user's client tries every TCP port of the batch's processes, as plain Dask (tcp://) and as
    TLS with credentials of its own, and the HTTP routes that would tell it about the cluster.
    Before issue 21 the plain client ran ``os.getuid()`` in the batch's scheduler (0: root)."""
    folder = tmp_path / "cases"
    folder.mkdir()
    shutil.copyfile(cases / "sphere0.json", folder / "zz_hang.json")
    session = json.loads((folder / "zz_hang.json").read_text())
    session["mesh"] = str((cases / session["mesh"]).resolve())
    (folder / "zz_hang.json").write_text(json.dumps(session))
    home = Path(tempfile.mkdtemp(prefix="edgedeform-attacker-"))
    if os.geteuid() == 0:
        os.chown(home, NOBODY, NOBODY)
    python, attacker_env = attacker_python(home)
    batch = subprocess.Popen(
        [sys.executable, "-m", "edgedeform.app.cli", "deform", "--batch", str(folder), "-o",
         str(tmp_path / "out"), "--jobs", "1"],
        env=environment(EDGEDEFORM_DEBUG_CASE_FAULT="zz_hang=hang"), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=default_signals,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 150
        while not running_case_process(batch.pid):  # the cluster is up and runs the case
            assert batch.poll() is None and time.monotonic() < deadline, batch.communicate()
            time.sleep(0.2)
        ports = listening_ports(batch.pid)
        assert len(ports) >= 3  # the scheduler, the nanny and the worker at least
        attack = subprocess.run([python, "-c", ATTACK, json.dumps(sorted(ports))],
                                env=attacker_env, cwd="/", capture_output=True, text=True,
                                timeout=300, **other_user())  # fmt: skip
        assert attack.returncode == 0, attack.stderr
        answer = json.loads(attack.stdout.strip().splitlines()[-1])
        report = answer["ports"]
        assert answer["uid"] == (NOBODY if os.geteuid() == 0 else os.geteuid())
        assert batch.poll() is None  # the batch was still running through the attack
        batch.send_signal(signal.SIGINT)
        _, stderr = batch.communicate(timeout=60)
    finally:
        if batch.poll() is None:
            os.killpg(batch.pid, signal.SIGKILL)
            batch.wait()
        shutil.rmtree(home, ignore_errors=True)
    got_in = {port: tries for port, tries in report.items()
              if any(o == 200 or str(o).startswith("ran code") for o in tries.values())}
    assert not got_in, report
    assert batch.returncode == 130 and error_lines(stderr) == ["edgedeform: error: interrupted"]


# -- --scheduler: what it accepts, and time limits ------------------------------------------------


@pytest.mark.parametrize("address, reason", [
    ("tcp://", "must look like"), ("tcp://localhost:abc", "PORT is a number"),
    ("tcp://[::1", "PORT is a number"), ("foo://x:1", "schemes: tcp, tls"),
    ("tcp://localhost:99999", "PORT is a number"), ("inproc://x", "schemes"),
    ("tcp://:8786", "no HOST"), ("tcp://a b:1", "must look like"), ("tcp://x\n:1", "look like"),
    ("tcp://::1:8786", "brackets"), ("127.0.0.1:8786", "must look like"),
])  # fmt: skip
def test_a_bad_scheduler_address_is_one_line(tmp_path, capfd, address, reason):
    """Checked before anything starts (before issue 21: 50-line tracebacks)."""
    (tmp_path / "a.json").write_text("{}")
    for command in (["deform", "--batch", str(tmp_path), "-o", str(tmp_path / "out")],
                    ["check", "--batch", str(tmp_path)]):  # fmt: skip
        status = main([*command, "--scheduler", address])
        err = capfd.readouterr().err
        assert status == 2 and err.count("\n") == 1 and reason in err, err
        assert err.startswith("edgedeform: error: the scheduler address")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_tls_options_are_checked_together(tmp_path, capfd):
    (tmp_path / "a.json").write_text("{}")
    batch = ["deform", "--batch", str(tmp_path), "-o", str(tmp_path / "out")]
    for extra, message in (
        (["--tls-cert", "c.pem"], "go with --scheduler"),
        (["--scheduler", "tls://127.0.0.1:1"], "needs TLS credentials"),
        (["--scheduler", "tcp://127.0.0.1:1", "--tls-ca-file", __file__, "--tls-cert", __file__],
         "go with a tls:// scheduler address"),
        (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", str(tmp_path / "none.pem")],
         "No such file"),
        (["--engine", "threads", "--tls-key", "k.pem"], "go with --engine dask"),
    ):  # fmt: skip
        assert main([*batch, *extra]) == 2
        err = capfd.readouterr().err
        assert err.count("\n") == 1 and message in err, err


class SilentListener:
    """Accepts TCP connections on 127.0.0.1 and never says a word."""

    def __init__(self) -> None:
        self.socket = socket.create_server(("127.0.0.1", 0))
        self.port = self.socket.getsockname()[1]
        self.accepted: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        with self.socket:
            while True:
                try:
                    self.accepted.append(self.socket.accept()[0])
                except OSError:
                    return

    def close(self) -> None:
        for connection in self.accepted:
            connection.close()
        self.socket.close()


@pytest.mark.parametrize("scheme", ["tcp", "tls"])
def test_a_silent_listener_as_scheduler_is_one_line_within_seconds(cases, tmp_path, scheme,
                                                                   certificates):  # fmt: skip
    """Before issue 21 ``distributed.Client`` waited on it for ever, ``timeout`` notwithstanding."""
    from edgedeform.app.checks.batch import CONNECT_TIMEOUT

    startup = start_up_seconds(tmp_path)
    listener = SilentListener()
    tls = certificates.flags() if scheme == "tls" else []
    try:
        done, seconds = cli("deform", "--batch", cases, "-o", tmp_path / "out", "--scheduler",
                            f"{scheme}://127.0.0.1:{listener.port}", *tls)  # fmt: skip
    finally:
        listener.close()
    assert done.returncode == 2, done.stderr
    lines = error_lines(done.stderr)
    assert lines[-1].startswith("edgedeform: error: the Dask scheduler at") and (
        f"did not answer within {CONNECT_TIMEOUT:g} s" in lines[-1]), lines  # fmt: skip
    assert len([line for line in lines if "error" in line]) == 1
    assert seconds - startup < 2 * CONNECT_TIMEOUT + 15  # before: no end
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_nothing_listening_is_one_line_at_once(cases, tmp_path):
    done, seconds = cli("deform", "--batch", cases, "-o", tmp_path / "out", "--scheduler",
                        f"tcp://127.0.0.1:{free_port()}")  # fmt: skip
    assert done.returncode == 2
    assert error_lines(done.stderr)[-1].endswith("(Connection refused).")
    # One warning (tcp:// is neither encrypted nor authenticated), one error.
    assert [line.split(":")[1] for line in error_lines(done.stderr)] == [" warning", " error"]


def dask_process(*args: str, env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dask", *args], env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip


def stop(*processes: subprocess.Popen) -> None:
    for process in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def wait_for_scheduler(address: str) -> None:
    from distributed import Client

    with Client(address, timeout="90s"):
        pass


def test_a_scheduler_without_workers_is_one_line_within_seconds(cases, tmp_path):
    from edgedeform.app.checks.batch import CONNECT_TIMEOUT, NO_WORKERS_WAIT

    startup = start_up_seconds(tmp_path)
    port = free_port()
    scheduler = dask_process("scheduler", "--host", "127.0.0.1", "--port", str(port),
                             "--no-dashboard", env=environment())  # fmt: skip
    try:
        wait_for_scheduler(f"tcp://127.0.0.1:{port}")
        done, seconds = cli("deform", "--batch", cases, "-o", tmp_path / "out", "--scheduler",
                            f"tcp://127.0.0.1:{port}", "--timeout", "5")  # fmt: skip
    finally:
        stop(scheduler)
    assert done.returncode == 2
    assert error_lines(done.stderr)[-1] == (
        f"edgedeform: error: the Dask scheduler at tcp://127.0.0.1:{port} has no workers (none "
        f"came within {NO_WORKERS_WAIT:g} s).")  # fmt: skip
    assert seconds - startup < NO_WORKERS_WAIT + 2 * CONNECT_TIMEOUT  # before: no end


@contextlib.contextmanager
def a_batch_running_a_hanging_case(cases: Path, tmp_path: Path):
    """A scheduler and one worker (own processes, 127.0.0.1) and a ``deform --batch`` on them
    whose only case hangs; yields (batch, worker, scheduler, address) once the case runs. The
    batch is killed and the cluster stopped (a stopped scheduler continued) afterwards."""
    folder = tmp_path / "cases"
    folder.mkdir()
    session = json.loads((cases / "sphere0.json").read_text())
    session["mesh"] = str((cases / session["mesh"]).resolve())
    (folder / "zz_hang.json").write_text(json.dumps(session))
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = environment(EDGEDEFORM_DEBUG_CASE_FAULT="zz_hang=hang")
    scheduler = dask_process("scheduler", "--host", "127.0.0.1", "--port", str(port),
                             "--no-dashboard", env=env)  # fmt: skip
    worker = dask_process("worker", address, "--host", "127.0.0.1", "--nworkers", "1",
                          "--nthreads", "1", "--no-dashboard", "--no-nanny", env=env)
    batch = None
    try:
        wait_for_workers(address, 1)
        batch = subprocess.Popen(
            [sys.executable, "-m", "edgedeform.app.cli", "deform", "--batch", str(folder), "-o",
             str(tmp_path / "out"), "--scheduler", address], env=environment(),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )  # fmt: skip
        deadline = time.monotonic() + 150
        while not running_case_process(worker.pid):
            assert batch.poll() is None and time.monotonic() < deadline, batch.communicate()
            time.sleep(0.2)
        yield batch, worker, scheduler, address
    finally:
        if batch is not None and batch.poll() is None:
            os.killpg(batch.pid, signal.SIGKILL)
            batch.wait()
        scheduler.send_signal(signal.SIGCONT)
        stop(worker, scheduler)


def test_a_cluster_that_loses_its_last_worker_ends_the_batch_in_one_line(cases, tmp_path):
    """The only worker is killed while it runs a (hanging) case: before issue 21 the client
    waited for a worker for ever; now the batch ends once there has been none for 10 s."""
    import psutil
    from edgedeform.app.checks.batch import NO_WORKERS_WAIT, PING_INTERVAL

    with a_batch_running_a_hanging_case(cases, tmp_path) as (batch, worker, _, address):
        for child in psutil.Process(worker.pid).children(recursive=True):
            child.kill()  # the case process too: nothing of the worker is left
        stop(worker)
        killed = time.monotonic()
        _, stderr = batch.communicate(timeout=120)
        seconds = time.monotonic() - killed
    assert batch.returncode == 2, stderr
    assert error_lines(stderr)[-1] == (
        f"edgedeform: error: the Dask scheduler at {address} has had no workers for "
        f"{NO_WORKERS_WAIT:g} s; the batch cannot finish.")  # fmt: skip
    assert seconds < NO_WORKERS_WAIT + 2 * PING_INTERVAL + 30
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_scheduler_that_stops_answering_ends_the_batch_in_one_line(cases, tmp_path):
    """The scheduler is stopped (SIGSTOP) while a (hanging) case runs: its connections stay
    open and silent. The batch's look at it every few seconds has a time limit: one line."""
    with a_batch_running_a_hanging_case(cases, tmp_path) as (batch, _, scheduler, address):
        scheduler.send_signal(signal.SIGSTOP)
        _, stderr = batch.communicate(timeout=240)
    assert batch.returncode == 2, stderr
    assert error_lines(stderr)[-1].startswith(
        f"edgedeform: error: lost the Dask scheduler at {address}"), stderr


# -- a cluster with TLS certificates ------------------------------------------------------------


class Certificates:
    """A CA and a certificate it signed, as PEM files (``cryptography``), for a TLS cluster."""

    def __init__(self, folder: Path) -> None:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID

        now = datetime.datetime.now(datetime.UTC)
        ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(
            ec.SECP256R1())  # fmt: skip
        ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "edgedeform test CA")])
        ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
              .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
              .not_valid_before(now - datetime.timedelta(minutes=5))
              .not_valid_after(now + datetime.timedelta(days=1))
              .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
              .sign(ca_key, hashes.SHA256()))  # fmt: skip
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "edgedeform test")])
        cert = (x509.CertificateBuilder().subject_name(name).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                            x509.DNSName("edgedeform")]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))  # fmt: skip
        self.ca = folder / "ca.pem"
        self.cert = folder / "cert.pem"
        self.key = folder / "key.pem"
        self.ca.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
        self.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        self.key.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                               serialization.PrivateFormat.PKCS8,
                                               serialization.NoEncryption()))  # fmt: skip
        os.chmod(self.key, 0o600)

    def flags(self) -> list[str]:
        return ["--tls-ca-file", str(self.ca), "--tls-cert", str(self.cert),
                "--tls-key", str(self.key)]  # fmt: skip

    def dask_environment(self) -> dict[str, str]:
        """Dask's own configuration, as environment variables, instead of the flags."""
        return {"DASK_DISTRIBUTED__COMM__TLS__CA_FILE": str(self.ca),
                "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": str(self.cert),
                "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": str(self.key)}  # fmt: skip


@pytest.fixture(scope="module")
def certificates(tmp_path_factory) -> Certificates:
    return Certificates(tmp_path_factory.mktemp("tls"))


def test_a_tls_cluster_runs_the_batch_and_refuses_what_lacks_its_certificates(
    cases, tmp_path, certificates
):
    """``dask scheduler`` / ``dask worker`` with TLS: the batch gets through with --tls-* and
    with Dask's configuration instead, gives byte for byte the embedded cluster's files, and
    prints no warning; without the certificates it is one line."""
    port = free_port()
    address = f"tls://127.0.0.1:{port}"
    env = environment()
    scheduler = dask_process("scheduler", "--host", "127.0.0.1", "--port", str(port),
                             "--no-dashboard", "--protocol", "tls", *certificates.flags(),
                             env=env)  # fmt: skip
    worker = dask_process("worker", address, "--host", "127.0.0.1", "--nworkers", "1",
                          "--nthreads", "1", "--no-dashboard", "--no-nanny", *certificates.flags(),
                          env=env)  # fmt: skip
    try:
        local, _ = cli("deform", "--batch", cases, "-o", tmp_path / "local")
        assert local.returncode == 0, local.stderr
        flagged, _ = cli("deform", "--batch", cases, "-o", tmp_path / "flags", "--scheduler",
                         address, *certificates.flags())  # fmt: skip
        assert flagged.returncode == 0, flagged.stderr
        assert "warning" not in flagged.stderr
        configured, _ = cli("deform", "--batch", cases, "-o", tmp_path / "config", "--scheduler",
                            address, env=environment(**certificates.dask_environment()))
        assert configured.returncode == 0, configured.stderr
        without, _ = cli("deform", "--batch", cases, "-o", tmp_path / "none", "--scheduler",
                         address)  # fmt: skip
        plain, _ = cli("deform", "--batch", cases, "-o", tmp_path / "plain", "--scheduler",
                       f"tcp://127.0.0.1:{port}")  # fmt: skip
    finally:
        stop(worker, scheduler)
    reference = outputs(tmp_path / "local")
    assert len(reference) == 2
    assert outputs(tmp_path / "flags") == reference == outputs(tmp_path / "config")
    assert without.returncode == 2 and error_lines(without.stderr) == [
        f"edgedeform: error: {address} needs TLS credentials: --tls-ca-file and --tls-cert (and "
        "--tls-key), or Dask's distributed.comm.tls configuration."]  # fmt: skip
    assert plain.returncode == 2 and len(error_lines(plain.stderr)) == 2, plain.stderr
    assert "did not answer" in plain.stderr or "cannot talk" in plain.stderr


# -- outputs never on any case's inputs -----------------------------------------------------------


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


@pytest.fixture
def crossed(cases, tmp_path) -> Path:
    """Sessions where one case's output is another case's input: ``horse`` deforms
    ``meshes/scan.ply``, and ``scan`` (another scan) would be written to ``meshes/scan.ply``."""
    folder = tmp_path / "crossed"
    shutil.copytree(cases, folder)
    shutil.copyfile(folder / "meshes" / "sphere.ply", folder / "meshes" / "scan.ply")
    session = json.loads((folder / "sphere0.json").read_text())
    (folder / "horse.json").write_text(json.dumps(dict(session, mesh="meshes/scan.ply")))
    (folder / "scan.json").write_text(json.dumps(session))
    return folder


def test_an_output_on_another_case_s_scan_is_refused_before_any_work(crossed, capfd):
    before = snapshot(crossed)
    start = time.monotonic()
    status = main(["deform", "--batch", str(crossed), "-o", str(crossed / "meshes")])
    err = capfd.readouterr().err
    assert status == 2 and err.count("\n") == 1, err
    assert err.startswith(f"edgedeform: error: refusing to overwrite {crossed / 'meshes/scan.ply'}"
                          ", the mesh of the case horse.json")  # fmt: skip
    assert time.monotonic() - start < 30  # no cluster was started
    assert snapshot(crossed) == before


def test_a_deform_batch_into_its_own_folder_keeps_the_check_baselines(crossed, capfd):
    """``deform --batch cases -o cases --screenshot`` would have replaced every ``check``
    baseline ``cases/NAME.png`` (after which ``check --batch`` passed)."""
    (crossed / "grid0.png").write_bytes(b"the user's baseline")
    (crossed / "grid0.ref.vtp").write_bytes(b"the user's reference")
    (crossed / "horse.json").unlink()
    before = snapshot(crossed)
    assert main(["deform", "--batch", str(crossed), "-o", str(crossed), "--screenshot"]) == 2
    err = capfd.readouterr().err
    assert "the baseline image of the case grid0.json" in err and err.count("\n") == 1, err
    assert main(["deform", "--batch", str(crossed), "-o", str(crossed), "--screenshot",
                 "--engine", "threads"]) == 2  # fmt: skip
    assert "the baseline image of the case grid0.json" in capfd.readouterr().err
    assert snapshot(crossed) == before


def test_a_check_batch_keeps_another_case_s_baseline(crossed, capfd):
    """``check --batch``: case ``sphere0``'s rendering ``sphere0.actual.png`` is the baseline of
    the case ``sphere0.actual``; its diff ``sphere0.diff.png`` that of ``sphere0.diff``."""
    (crossed / "horse.json").unlink()
    (crossed / "scan.json").unlink()
    shutil.copyfile(crossed / "sphere0.json", crossed / "sphere0.actual.json")
    for name in ("sphere0", "grid0", "sphere0.actual"):
        (crossed / f"{name}.png").write_bytes(b"baseline of " + name.encode())
    before = snapshot(crossed)
    for extra in ([], ["--diff-dir", str(crossed)], ["--engine", "threads"]):
        assert main(["check", "--batch", str(crossed), *extra]) == 2
        err = capfd.readouterr().err
        assert err.count("\n") == 1 and (
            "the baseline image of the case sphere0.actual.json" in err), err  # fmt: skip
    assert snapshot(crossed) == before
