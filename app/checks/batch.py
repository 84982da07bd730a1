"""Batches of ``deform`` and ``check`` cases on Dask distributed, or on the old thread pool.

Engines (``engine=``):

- ``"dask"`` (default): every case is one Dask task (``app.checks.runner.run_case``). Without a
  scheduler address an embedded ``LocalCluster`` is started: processes, one worker per core
  (``jobs`` to choose), one thread each, bound to 127.0.0.1, no dashboard, so nothing listens
  beyond the loopback. With ``scheduler="tcp://HOST:PORT"`` (or ``DASK_SCHEDULER_ADDRESS``) the
  cases go to an existing cluster (``dask scheduler`` / ``dask worker``, dask-jobqueue,
  dask-kubernetes …);
- ``"threads"``: the single-machine runner of before: one ``edgedeform`` process per case from a
  thread pool (``app.checks.regression.run_batch`` for checks). Kept for comparison
  (``edgedeform bench --batch``).

Inputs reach the workers by path (default: the cluster shares the file system, as the batch
folder, the meshes and the output folder must then be visible at the same paths everywhere;
nothing is copied), or with ``ship_inputs`` as bytes in the task: the client reads each session,
its mesh (scattered once per mesh, not once per case), baseline and reference, and writes the
results it gets back as bytes. Either way the outputs are the bytes of a single
``edgedeform deform`` / ``check`` run.

Where outputs appear: a worker writes into a hidden scratch folder beside the outputs
(``.edgedeform-batch-<token>``, same file system); the client renames each finished case's files
into place (``os.replace``: atomic) and removes the scratch folder at the end. So an output file
is either whole or absent — also after Ctrl-C, which cancels the batch (the running cases' case
processes are killed through a Dask ``Event``), removes the scratch folder and re-raises
``KeyboardInterrupt``.

Faults: a case that raises, crashes its case process or passes ``timeout`` is its own error row
(``app.checks.runner``). A worker lost mid-batch has its cases run again on another worker by
the scheduler, at most ``distributed.scheduler.allowed-failures`` times (the embedded cluster
sets 1; a cluster's own setting applies otherwise, 3 by default); past that the case is an
error row ("its worker died …").
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from edgedeform.app.checks.regression import session_files
from edgedeform.app.views import DEFAULT_VIEW
from edgedeform.core.errors import EdgeDeformError

ENGINES = ("dask", "threads")
SCHEDULER_VARIABLE = "DASK_SCHEDULER_ADDRESS"
LOCAL_ALLOWED_FAILURES = 1  # the embedded cluster: a case whose worker dies twice is an error
CANCEL_WAIT = 15.0  # seconds to let running cases stop after Ctrl-C (an external cluster)
LOCAL_CANCEL_WAIT = 3.0  # the embedded cluster: its case processes stop within runner.POLL
SCHEDULER_SCHEMES = ("tcp", "tls")
CONNECT_TIMEOUT = 10.0  # seconds for each step of reaching a scheduler (name, TCP, handshake)
NO_WORKERS_WAIT = 10.0  # seconds a batch waits for a worker before it gives up
PING_INTERVAL = 5.0  # seconds between looks at the scheduler while the cases run
RESULT_TIMEOUT = 120.0  # seconds to fetch one finished case's row (its files' bytes) from a worker


class BatchError(EdgeDeformError):
    """A batch cannot start: bad folder, output folder, scheduler address or engine option."""


@dataclass
class DeformResult:
    """One row of ``deform --batch``: ``status`` is "ok" or "error"."""

    name: str
    status: str
    mesh: str | None = None
    screenshot: str | None = None
    nodes: int | None = None
    iterations: int | None = None
    stop_reason: str | None = None
    message: str = ""
    seconds: float = 0.0
    graph_cached: bool = False
    graph_build_s: float = 0.0

    @property
    def exit_status(self) -> int:
        return 0 if self.status == "ok" else 2

    def to_json(self) -> str:
        return json.dumps(asdict(self))


@dataclass
class BatchStats:
    """What a Dask batch measured: per-worker graph cache hits and the build time they saved."""

    cases: int = 0
    cache_hits: int = 0
    build_s: float = 0.0  # seconds spent building graphs (cache misses)
    saved_s: float = 0.0  # build seconds the hits did not pay
    workers: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


# -- finding the cases ----------------------------------------------------------------------------



def output_extension(session: Path, fmt: str | None) -> str:
    """The deformed mesh's extension: ``fmt`` if given, else the session's mesh's own (a
    ``.ply`` when the session cannot be read: that case then reports its error)."""
    from edgedeform.core.output import MESH_OUTPUT_EXTENSIONS

    if fmt:
        return fmt if fmt.startswith(".") else "." + fmt
    from edgedeform.core.session import read_session_document

    try:
        document = read_session_document(session)
        suffix = Path(document["mesh"]).suffix.lower()
    except (EdgeDeformError, KeyError, TypeError):
        return ".ply"
    return suffix if suffix in MESH_OUTPUT_EXTENSIONS else ".ply"


# -- progress -------------------------------------------------------------------------------------


class Progress:
    """Lines on stderr: ``LABEL [####....] done/total NAME: status · F failed, R running, ETA``.

    On a terminal the line is redrawn in place; otherwise one line per finished case.
    """

    def __init__(self, label: str, total: int, stream=None) -> None:
        self.label, self.total = label, total
        self.stream = stream or sys.stderr
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self.interactive = self.stream.isatty()

    def __call__(self, name: str, status: str, message: str = "", running: int = 0) -> None:
        self.done += 1
        self.failed += status not in ("ok", "pass")
        elapsed = time.perf_counter() - self.start
        left = self.total - self.done
        eta = f"ETA {elapsed / self.done * left:.0f} s" if left else f"{elapsed:.1f} s"
        width = 20
        filled = round(width * self.done / self.total)
        note = f" ({message})" if message else ""
        end = "\r" if self.interactive and left else "\n"
        print(f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
              f"{name}: {status}{note} · {self.failed} failed, {running} running, {eta}",
              end=end, file=self.stream, flush=True)  # fmt: skip


# -- the cluster ----------------------------------------------------------------------------------


def scheduler_address(option: str | None) -> str | None:
    """``--scheduler``, else ``$DASK_SCHEDULER_ADDRESS``, else None (the embedded cluster);
    checked to be ``tcp://HOST:PORT`` or ``tls://HOST:PORT``."""
    address = option or os.environ.get(SCHEDULER_VARIABLE) or None
    if address is not None:
        parse_scheduler_address(address)
    return address


def parse_scheduler_address(address: str) -> tuple[str, str, int]:
    """(scheme, host, port) of ``tcp://HOST:PORT`` / ``tls://HOST:PORT`` (IPv6 in brackets), or
    a BatchError that says what is wrong with it, in one line."""
    shape = (f"the scheduler address {address!r} must look like tcp://HOST:PORT or "
             "tls://HOST:PORT")  # fmt: skip
    scheme, separator, rest = address.partition("://")
    if not separator or scheme not in SCHEDULER_SCHEMES:
        raise BatchError(f"{shape} (schemes: {', '.join(SCHEDULER_SCHEMES)}).")
    if not rest or any(c.isspace() or not c.isprintable() for c in rest) or "/" in rest:
        raise BatchError(f"{shape}.")
    if rest.startswith("["):
        host, bracket, tail = rest[1:].partition("]")
        port = tail[1:] if bracket and tail.startswith(":") else ""
    else:
        host, _, port = rest.rpartition(":")
        if ":" in host:
            raise BatchError(f"{shape} (an IPv6 address goes in brackets: tcp://[::1]:8786).")
    if not host:
        raise BatchError(f"{shape} (no HOST).")
    if not (port.isascii() and port.isdigit() and 0 < int(port) < 65536):
        raise BatchError(f"{shape} (PORT is a number from 1 to 65535).")
    return scheme, host, int(port)


@dataclass(frozen=True)
class SchedulerTLS:
    """``--tls-ca-file``, ``--tls-cert``, ``--tls-key`` for a ``--scheduler`` (None: Dask's
    configuration, ``distributed.comm.tls.ca-file`` / ``client.cert`` / ``client.key``)."""

    ca_file: str | None = None
    cert: str | None = None
    key: str | None = None

    def given(self) -> bool:
        return any((self.ca_file, self.cert, self.key))


def scheduler_security(address: str, tls: SchedulerTLS | None = None, warn=None):
    """The ``distributed.security.Security`` to reach ``address`` with: the TLS files given,
    the rest from Dask's configuration. A ``tls://`` address needs a CA file and a client
    certificate; a ``tcp://`` one is allowed with a one-line warning through ``warn`` (it is
    neither encrypted nor authenticated: whoever reaches it runs code on its workers)."""
    from distributed.security import Security

    tls = tls or SchedulerTLS()
    scheme, _, _ = parse_scheduler_address(address)
    given = {}
    for field_name, flag, value in (("tls_ca_file", "--tls-ca-file", tls.ca_file),
                                    ("tls_client_cert", "--tls-cert", tls.cert),
                                    ("tls_client_key", "--tls-key", tls.key)):  # fmt: skip
        if value is None:
            continue
        try:
            with open(value, "rb") as stream:
                stream.read(1)
        except OSError as exc:
            raise BatchError(f"{flag} {value}: {exc.strerror or exc}.") from None
        given[field_name] = value
    try:
        security = Security(**given)
    except (ValueError, TypeError, ImportError) as exc:
        raise BatchError(f"Dask's TLS configuration cannot be used ({_short(exc)}).") from None
    has_tls = bool(security.tls_ca_file and security.tls_client_cert)
    if scheme == "tcp":
        if given:
            raise BatchError("--tls-ca-file, --tls-cert and --tls-key go with a tls:// "
                             "scheduler address.")  # fmt: skip
        if security.require_encryption:
            raise BatchError("Dask's configuration requires encryption (distributed.comm."
                             f"require-encryption); {address} is not tls://.")  # fmt: skip
        if warn is not None:
            warn(f"{address} is neither encrypted nor authenticated: whoever can reach it "
                 "can run code on its workers; use tls:// with --tls-ca-file/--tls-cert/"
                 "--tls-key or Dask's TLS configuration.")  # fmt: skip
    elif not has_tls:
        raise BatchError(f"{address} needs TLS credentials: --tls-ca-file and --tls-cert (and "
                         "--tls-key), or Dask's distributed.comm.tls configuration.")  # fmt: skip
    return security


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:199] + "…"


def _resolve(host: str, port: int, timeout: float) -> tuple:
    """``getaddrinfo`` in a daemon thread, so that a resolver that hangs cannot hold the batch."""
    found: list = []

    def look_up() -> None:
        try:
            found.append(socket.getaddrinfo(host, port, type=socket.SOCK_STREAM))
        except (OSError, UnicodeError) as exc:
            found.append(exc)

    thread = threading.Thread(target=look_up, daemon=True)
    thread.start()
    thread.join(timeout)
    if not found:
        raise BatchError(f"cannot resolve the scheduler's host {host!r} "
                         f"(no answer within {timeout:g} s).")  # fmt: skip
    if isinstance(found[0], BaseException) or not found[0]:
        reason = _short(found[0]) if found[0] else "no address"
        raise BatchError(f"cannot resolve the scheduler's host {host!r} ({reason}).")
    return found[0][0]


def probe_scheduler(address: str, security, timeout: float = CONNECT_TIMEOUT) -> dict:
    """Reach the scheduler at ``address`` and hear its identity within ``timeout`` seconds
    each step (name, TCP connection, Dask's handshake, TLS included), or a one-line BatchError.
    ``distributed.Client`` itself waits for ever on a listener that accepts and stays silent."""
    import asyncio

    from distributed.comm import connect

    scheme, host, port = parse_scheduler_address(address)
    family, _, _, _, sockaddr = _resolve(host, port, timeout)
    try:
        socket.create_connection(sockaddr[:2], timeout=timeout).close()
    except OSError as exc:
        raise BatchError(f"cannot reach the Dask scheduler at {address} "
                         f"({exc.strerror or _short(exc)}).") from None  # fmt: skip
    ip = f"[{sockaddr[0]}]" if family == socket.AF_INET6 else sockaddr[0]

    async def hello():
        comm = await connect(f"{scheme}://{ip}:{port}", timeout=timeout,
                             **security.get_connection_args("client"))  # fmt: skip
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        identity = asyncio.run(asyncio.wait_for(hello(), timeout))
    except TimeoutError:
        raise BatchError(f"the Dask scheduler at {address} did not answer within {timeout:g} s "
                         "(is it a Dask scheduler, with the same TLS setting?).") from None
    except Exception as exc:
        raise BatchError(f"cannot talk to the Dask scheduler at {address} "
                         f"({_short(exc)}).") from None  # fmt: skip
    if not isinstance(identity, dict) or identity.get("type") != "Scheduler":
        raise BatchError(f"{address} did not answer as a Dask scheduler.")
    return identity


@contextlib.contextmanager
def _children_ignore_sigint():
    """SIGINT ignored while the embedded cluster starts its worker processes: they inherit it,
    so a terminal's Ctrl-C (sent to the whole process group) reaches only this process, which
    cancels the batch, instead of printing each worker's KeyboardInterrupt traceback. (A worker
    started again later ignores it through the ``runner.dask_setup`` preload.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _local_cluster(n_workers: int):
    """The embedded cluster: TLS with credentials made for this run and held in memory only
    (``Security.temporary``), so no other process, local user or not, can connect to its
    scheduler, nannies or workers; their HTTP servers answer ``/health`` and nothing else."""
    from distributed import LocalCluster
    from distributed.security import Security

    try:
        security = Security.temporary()
    except ImportError:
        raise BatchError("the embedded cluster's TLS credentials need the Python package "
                         "cryptography (pip install cryptography).") from None  # fmt: skip
    with _children_ignore_sigint():
        return LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, silence_logs=logging.ERROR, security=security,
            preload=["edgedeform.app.checks.runner"],
            # No dashboard; the scheduler's bare HTTP routes (health) on a free loopback port.
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )  # fmt: skip


LOCAL_CONFIG = {
    "distributed.scheduler.allowed-failures": LOCAL_ALLOWED_FAILURES,
    "distributed.scheduler.http.routes": ["distributed.http.health"],
    "distributed.worker.http.routes": ["distributed.http.health"],
}


@contextlib.contextmanager
def dask_client(scheduler: str | None, jobs: int | None, tls: SchedulerTLS | None = None,
                warn=None):  # fmt: skip
    """A ``distributed.Client``: connected to ``scheduler`` (TLS from ``tls`` or Dask's
    configuration; see ``scheduler_security``), or to an embedded, TLS-only LocalCluster of
    ``jobs`` single-threaded worker processes (default: one per core) on 127.0.0.1. Every step
    has a time limit: a scheduler that does not answer, or has no workers, is a BatchError."""
    import dask
    from distributed import Client

    if scheduler is not None:
        security = scheduler_security(scheduler, tls, warn)
        probe_scheduler(scheduler, security)
        try:
            client = Client(scheduler, security=security, timeout=f"{CONNECT_TIMEOUT}s")
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise BatchError(f"cannot reach the Dask scheduler at {scheduler} "
                             f"({_short(exc)}).") from None  # fmt: skip
        try:
            _wait_for_a_worker(client, scheduler)
            yield client
        finally:
            with contextlib.suppress(Exception):
                client.close(timeout=CONNECT_TIMEOUT)
        return
    n_workers = max(1, jobs or os.cpu_count() or 1)
    with dask.config.set(LOCAL_CONFIG):
        cluster = _local_cluster(n_workers)
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
    try:
        _wait_for_a_worker(client, "the embedded cluster")
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close(timeout=CONNECT_TIMEOUT)
        with contextlib.suppress(Exception):
            cluster.close(timeout=CONNECT_TIMEOUT)


def _wait_for_a_worker(client, where: str) -> None:
    try:
        client.wait_for_workers(1, timeout=NO_WORKERS_WAIT)
    except TimeoutError:
        raise BatchError(f"the Dask scheduler at {where} has no workers (none came within "
                         f"{NO_WORKERS_WAIT:g} s).") from None  # fmt: skip


class _Watch:
    """Looks at the scheduler every ``PING_INTERVAL`` seconds while cases run, each look bounded
    by ``CONNECT_TIMEOUT``: a scheduler that stops answering, or that has had no worker for
    ``NO_WORKERS_WAIT`` seconds, ends the batch with a BatchError instead of a wait for ever."""

    def __init__(self, client, where: str) -> None:
        self.client, self.where = client, where
        self.last_look = self.last_worker = time.monotonic()

    def identity(self) -> dict:
        """The scheduler's ``identity`` (its workers among it), within ``CONNECT_TIMEOUT``."""
        try:
            return self.client.sync(self.client.scheduler.identity,
                                    callback_timeout=CONNECT_TIMEOUT)  # fmt: skip
        except Exception as exc:
            raise BatchError(f"lost the Dask scheduler at {self.where} ({_short(exc)}).") from None

    def __call__(self) -> None:
        now = time.monotonic()
        if now - self.last_look < PING_INTERVAL:
            return
        self.last_look = now
        if self.identity().get("workers"):
            self.last_worker = now
        elif now - self.last_worker > NO_WORKERS_WAIT:
            raise BatchError(f"the Dask scheduler at {self.where} has had no workers for "
                             f"{NO_WORKERS_WAIT:g} s; the batch cannot finish.")  # fmt: skip


class _Noted:
    """A SIGINT noted by ``_sigint_noted``; ``check`` raises KeyboardInterrupt once it came."""

    def __init__(self) -> None:
        self.came = threading.Event()

    def check(self) -> None:
        if self.came.is_set():
            raise KeyboardInterrupt


@contextlib.contextmanager
def _sigint_noted():
    """While a Dask batch runs, Ctrl-C is noted, and raised as KeyboardInterrupt by the batch
    loop at its next look (within a second), never inside Dask's own waits (there it makes
    Dask log tracebacks). An ignored SIGINT (``nohup``, some CI runners) stays ignored."""
    noted = _Noted()
    main = threading.current_thread() is threading.main_thread()
    if not main or not callable(signal.getsignal(signal.SIGINT)):
        yield noted
        return
    previous = signal.signal(signal.SIGINT, lambda number, frame: noted.came.set())
    try:
        yield noted
    finally:
        signal.signal(signal.SIGINT, previous)
    noted.check()  # a Ctrl-C while the cluster closed


def _killed_worker_row(exc: BaseException) -> dict:
    return {"status": "error", "files": {}, "seconds": 0.0, "graph_cached": False,
            "graph_build_s": 0.0,
            "message": "its worker died each time it ran it (the case crashes its worker, "
                       f"or the cluster is failing): {type(exc).__name__}"}  # fmt: skip


def _commit(files: dict[str, Any], destinations: dict[str, Path], protected) -> dict[str, str]:
    """Move (path mode) or write (shipped bytes) each output to its final path."""
    from edgedeform.core.output import check_output_path, write_atomically

    done = {}
    for role, value in files.items():
        final = check_output_path(destinations[role], protected)
        if isinstance(value, bytes):
            write_atomically(final, lambda temp, data=value: temp.write_bytes(data))
        else:
            os.replace(value, final)
        done[role] = str(final)
    return done


def _fetch(get, scheduler: str | None):
    """``future.result`` / ``future.exception`` within ``RESULT_TIMEOUT`` seconds."""
    try:
        return get(timeout=RESULT_TIMEOUT)
    except TimeoutError:
        raise BatchError(f"a finished case's row did not arrive from "
                         f"{scheduler or 'the embedded cluster'} within {RESULT_TIMEOUT:g} s."
                         ) from None  # fmt: skip


def rows_missing(rows: list) -> list[bool]:
    return [row is None for row in rows]


def run_dask(
    tasks: list[dict],
    destinations: list[dict[str, Path]],
    protected: list[list[Path]],
    scratch_folders: Sequence[Path],
    *,
    scheduler: str | None = None,
    jobs: int | None = None,
    ship_inputs: bool = False,
    on_result: Callable[[int, dict, int], None] | None = None,
    tls: SchedulerTLS | None = None,
    warn: Callable[[str], None] | None = None,
) -> tuple[list[dict], BatchStats]:
    """Run ``tasks`` (see ``app.checks.runner.execute``) as Dask tasks; rows in task order.

    ``destinations[i]`` maps an output role ("mesh", "screenshot", "actual", "diff") to its final
    path; ``on_result(index, row, running)`` is called as each case finishes and is committed.
    ``tls`` and ``warn``: see ``scheduler_security``.
    """
    from distributed import wait
    from distributed.scheduler import KilledWorker
    from edgedeform.app.checks.runner import POLL, run_case

    token = uuid.uuid4().hex[:12]
    cancel_name = f"edgedeform-cancel-{token}"
    scratch = {folder: folder / f".edgedeform-batch-{token}" for folder in scratch_folders}
    rows: list[dict | None] = [None] * len(tasks)
    stats = BatchStats(cases=len(tasks))
    try:
        with _sigint_noted() as interrupted, dask_client(scheduler, jobs, tls, warn) as client:
            interrupted.check()
            watch = _Watch(client, scheduler or "the embedded cluster")
            stats.workers = len(watch.identity().get("workers") or ())
            for folder in scratch.values():
                folder.mkdir()
            meshes: dict[str, Any] = {}
            futures = {}
            for index, task in enumerate(tasks):
                task = dict(task, cancel_event=cancel_name, token=token)
                if not ship_inputs:
                    task["scratch"] = str(scratch[Path(task.pop("scratch_folder"))])
                    mesh = None
                else:
                    task.pop("scratch_folder")
                    mesh_path = task.pop("mesh_path")
                    if mesh_path not in meshes:
                        meshes[mesh_path] = client.scatter(_mesh_bytes(mesh_path),
                                                           hash=False,
                                                           timeout=RESULT_TIMEOUT)  # fmt: skip
                    mesh = meshes[mesh_path]
                key = f"edgedeform-{task['kind']}-{index}-{task['name']}-{token}"
                futures[client.submit(run_case, task, mesh, key=key, pure=False)] = index
            pending = set(futures)
            try:
                while pending:
                    interrupted.check()
                    try:
                        finished, pending = wait(pending, timeout=1.0,
                                                 return_when="FIRST_COMPLETED")  # fmt: skip
                    except TimeoutError:
                        watch()
                        continue
                    for future in finished:
                        index = futures[future]
                        if future.status == "finished":
                            row = _fetch(future.result, scheduler)
                        else:
                            exc = _fetch(future.exception, scheduler)
                            row = (_killed_worker_row(exc) if isinstance(exc, KilledWorker)
                                   else {"status": "error", "files": {}, "seconds": 0.0,
                                         "message": f"{type(exc).__name__}: {exc}"})  # fmt: skip
                        row["files"] = _commit(row.get("files", {}), destinations[index],
                                               protected[index])  # fmt: skip
                        rows[index] = row
                        if row.get("graph_cached"):
                            stats.cache_hits += 1
                            stats.saved_s += row.get("graph_build_s", 0.0)
                        elif row.get("graph_build_s"):
                            stats.build_s += row["graph_build_s"]
                        if on_result is not None:
                            on_result(index, row, min(len(pending), stats.workers))
            except BaseException:  # Ctrl-C: stop the running cases before anything is removed
                with contextlib.suppress(BaseException):
                    # The scheduler's Event, set with a time limit (Event.set has none).
                    client.sync(client.scheduler.event_set, name=cancel_name,
                                callback_timeout=CONNECT_TIMEOUT)  # fmt: skip
                    wait(pending, timeout=CANCEL_WAIT if scheduler else LOCAL_CANCEL_WAIT)
                with contextlib.suppress(BaseException):
                    client.sync(client._cancel, list(pending), callback_timeout=CONNECT_TIMEOUT)
                raise
    finally:
        # The cluster is closed here: a case process whose worker is gone exits within
        # runner.POLL seconds, so a second sweep after that catches a file it was writing.
        for attempt in range(2):
            for folder in scratch.values():
                shutil.rmtree(folder, ignore_errors=True)
            if attempt == 0 and any(rows_missing(rows)):
                time.sleep(2 * POLL)
    return rows, stats  # type: ignore[return-value]


# -- deform --batch -------------------------------------------------------------------------------


def _deform_thread_case(session: Path, mesh: Path, screenshot: Path | None, camera: str,
                        timeout: float | None, env: dict) -> dict:  # fmt: skip
    command = [sys.executable, "-m", "edgedeform.app.cli", "deform", str(session), "-o", str(mesh),
               "--camera", camera]  # fmt: skip
    if screenshot is not None:
        command += ["--screenshot", str(screenshot)]
    start = time.perf_counter()
    try:
        done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": "error", "message": f"timed out after {timeout:g} s",
                "seconds": time.perf_counter() - start}  # fmt: skip
    seconds = time.perf_counter() - start
    if done.returncode == 0:
        files = {"mesh": str(mesh)} | ({"screenshot": str(screenshot)} if screenshot else {})
        return {"status": "ok", "files": files, "seconds": seconds}
    if done.returncode < 0:
        message = f"crashed (signal {-done.returncode})"
    else:
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        message = lines[-1].removeprefix("edgedeform: error: ") if lines else (
            f"exit status {done.returncode}")  # fmt: skip
    return {"status": "error", "message": message, "seconds": seconds}


def run_deform_batch(
    folder: str | os.PathLike,
    output: str | os.PathLike,
    *,
    screenshot: bool = False,
    camera: str = DEFAULT_VIEW,
    fmt: str | None = None,
    engine: str = "dask",
    scheduler: str | None = None,
    jobs: int | None = None,
    timeout: float | None = None,
    ship_inputs: bool = False,
    progress: Callable[[str, str, str, int], None] | None = None,
    stats_out: BatchStats | None = None,
    tls: SchedulerTLS | None = None,
    warn: Callable[[str], None] | None = None,
) -> list[DeformResult]:
    """Deform every ``NAME.json`` of ``folder`` into ``output/NAME<ext>`` (and ``NAME.png``).

    ``<ext>`` is ``fmt`` or the session's mesh's extension. Rows come in the sessions' sorted
    order; ``progress(name, status, message, running)`` as each case finishes.
    """
    from edgedeform.app.checks.regression import batch_cases, session_sha256
    from edgedeform.core.output import MESH_OUTPUT_EXTENSIONS

    sessions = session_files(folder)
    cases = batch_cases(folder)  # check's baselines and references: never overwritten either
    output = Path(output)
    made = False
    if not output.is_dir():
        if not output.parent.is_dir():
            raise BatchError(f"the output folder {output} cannot be made: no {output.parent}.")
        output.mkdir(exist_ok=True)
        made = True
    if fmt and output_extension(sessions[0], fmt) not in MESH_OUTPUT_EXTENSIONS:
        raise BatchError(f"--format must be one of {', '.join(MESH_OUTPUT_EXTENSIONS)}.")
    if engine not in ENGINES:
        raise BatchError(f"the engine must be one of {', '.join(ENGINES)}, not {engine!r}.")
    destinations, protected, tasks = [], [], []
    for session in sessions:
        ext = output_extension(session, fmt)
        dest = {"mesh": output / f"{session.stem}{ext}"}
        if screenshot:
            dest["screenshot"] = output / f"{session.stem}.png"
        destinations.append(dest)
        protected.append([session, _session_mesh(session)])
        # The screenshot records the user's session file, not the copy a worker may be shipped.
        digest = session_sha256(session) if screenshot else None
        tasks.append({"kind": "deform", "name": session.stem, "session": str(session),
                      "mesh_ext": ext, "screenshot": screenshot, "camera": camera,
                      "timeout": timeout, "scratch_folder": str(output),
                      "session_sha256": digest})  # fmt: skip
    guarded = [[("session", session), ("mesh", mesh), ("baseline image", case.baseline),
                ("reference mesh", case.reference)]
               for session, (_, mesh), case in zip(sessions, protected, cases, strict=True)]
    _refuse_outputs_on_inputs(destinations, sessions, guarded, output if made else None)
    if engine == "threads":
        rows = _run_threads(
            [lambda s=s, d=d, env=env: _deform_thread_case(s, d["mesh"], d.get("screenshot"),
                                                           camera, timeout, env)
             for s, d, env in zip(sessions, destinations,
                                  [_thread_env(jobs)] * len(sessions), strict=True)],
            [s.stem for s in sessions], jobs, progress,
        )  # fmt: skip
    else:
        rows = _run_on_dask(tasks, destinations, protected, output, sessions,
                            [s.stem for s in sessions], scheduler, jobs, ship_inputs, progress,
                            stats_out, tls, warn)  # fmt: skip
    results = []
    for session, row in zip(sessions, rows, strict=True):
        files = row.get("files", {})
        results.append(DeformResult(
            session.stem, row["status"], mesh=files.get("mesh"), screenshot=files.get("screenshot"),
            nodes=row.get("nodes"), iterations=row.get("iterations"),
            stop_reason=row.get("stop_reason"), message=row.get("message", ""),
            seconds=row.get("seconds", 0.0), graph_cached=bool(row.get("graph_cached")),
            graph_build_s=row.get("graph_build_s", 0.0),
        ))  # fmt: skip
    return results


def _run_on_dask(tasks: list[dict], destinations: list, protected: list, scratch: Path,
                 sessions: list[Path], names: list[str], scheduler: str | None,
                 jobs: int | None, ship_inputs: bool, progress, stats_out, tls=None,
                 warn=None) -> list[dict]:  # fmt: skip
    """The cases of a deform or check batch on Dask (``run_dask``): inputs shipped when asked,
    ``progress(name, status, message, running)`` per finished case, statistics copied into
    ``stats_out``. Returns the rows in case order."""
    if ship_inputs:
        _ship(tasks, sessions)
    rows, stats = run_dask(
        tasks, destinations, protected, [scratch], scheduler=scheduler, jobs=jobs,
        ship_inputs=ship_inputs, tls=tls, warn=warn,
        on_result=None if progress is None else (
            lambda i, row, running: progress(names[i], row["status"],
                                             row.get("message", ""), running)),
    )  # fmt: skip
    if stats_out is not None:
        stats_out.__dict__.update(stats.__dict__)
    return rows


def _mesh_bytes(path: str) -> bytes:
    """A shipped mesh's bytes, read as intake reads (a mesh swapped for a FIFO or a device since
    it was listed is not read: b"", which the worker reports as an empty mesh)."""
    from edgedeform.core.intake import read_input_bytes

    try:
        return read_input_bytes(path)
    except EdgeDeformError:
        return b""


def _refuse_outputs_on_inputs(destinations: list[dict[str, Path]], sessions: list[Path],
                              inputs: list[list[tuple[str, Path | None]]],
                              made: Path | None) -> None:  # fmt: skip
    """Before any work: no output of any case may be an input of any case of the batch (its
    session, its mesh, its check baseline or reference mesh) — case A's output is not case B's
    scan. Files are compared by device and inode and by resolved path, through two lookups
    (not cases × cases comparisons). On a refusal the output folder this batch made is removed.
    """
    from edgedeform.core.output import check_output_path

    by_inode: dict[tuple[int, int], tuple[str, Path, Path]] = {}
    by_path: dict[str, tuple[str, Path, Path]] = {}
    for session, roles in zip(sessions, inputs, strict=True):
        for role, path in roles:
            if path is None or (role == "baseline image" and not os.path.lexists(path)):
                continue  # no baseline yet: a rendering may become one
            entry = (role, path, session)
            by_path.setdefault(os.path.realpath(os.path.abspath(path)), entry)
            with contextlib.suppress(OSError, ValueError):
                info = os.stat(path)
                by_inode.setdefault((info.st_dev, info.st_ino), entry)
    try:
        for dest in destinations:
            for path in dest.values():
                check_output_path(path)
                found = by_path.get(os.path.realpath(os.path.abspath(path)))
                with contextlib.suppress(OSError, ValueError):
                    info = os.stat(path)
                    found = found or by_inode.get((info.st_dev, info.st_ino))
                if found is not None:
                    role, other, session = found
                    raise BatchError(f"refusing to overwrite {other}, the {role} of the case "
                                     f"{session.name}, with an output of this batch ({path}); "
                                     "choose another output folder.")  # fmt: skip
    except BaseException:
        if made is not None:
            with contextlib.suppress(OSError):
                made.rmdir()
        raise


def _session_mesh(session: Path) -> Path | None:
    from edgedeform.core.session import load_session

    try:
        return Path(load_session(session).mesh)
    except EdgeDeformError:
        return None


def _ship(tasks: list[dict], sessions: list[Path]) -> None:
    """Read each session (and, for checks, its baseline and reference) into its task."""
    from edgedeform.core.session import load_session, read_session_bytes

    for task, session in zip(tasks, sessions, strict=True):
        try:
            task["session_bytes"] = read_session_bytes(session)
            mesh = Path(load_session(session).mesh)
        except EdgeDeformError:
            # A FIFO or device is not read here; the worker reports the session's own error.
            task.setdefault("session_bytes", b"")
            mesh = None
        if mesh is None or not mesh.is_file():
            # The worker reports the session's own error; an empty mesh cannot be read.
            task["mesh_path"], task["mesh_suffix"] = str(session), ".ply"
        else:
            task["mesh_path"], task["mesh_suffix"] = str(mesh), mesh.suffix.lower()
        for role in ("baseline", "reference"):
            path = task.pop(role, None)
            if path is not None and Path(path).is_file():
                task[f"{role}_bytes"] = Path(path).read_bytes()
                task[f"{role}_suffix"] = Path(path).suffix.lower()
            elif path is not None:
                task[role] = path  # missing: the worker reports it in the case's words


def _thread_env(jobs: int | None) -> dict:
    env = dict(os.environ)
    if (jobs or os.cpu_count() or 1) > 1:
        for variable in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env.setdefault(variable, "1")
    return env


def _run_threads(calls, names, jobs, progress) -> list[dict]:
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(calls)))
    rows: dict[int, dict] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(call): i for i, call in enumerate(calls)}
        for future in as_completed(futures):
            index = futures[future]
            rows[index] = future.result()
            if progress is not None:
                running = min(jobs, len(calls) - len(rows))
                progress(names[index], rows[index]["status"], rows[index].get("message", ""),
                         running)  # fmt: skip
    return [rows[i] for i in range(len(calls))]


# -- check --batch --------------------------------------------------------------------------------


def run_check_batch(
    folder: str | os.PathLike,
    *,
    tolerance=None,
    mesh_tolerance: float,
    camera: str | None = None,
    diff_dir: str | os.PathLike | None = None,
    engine: str = "dask",
    scheduler: str | None = None,
    jobs: int | None = None,
    timeout: float | None = None,
    ship_inputs: bool = False,
    progress: Callable[[str, str, str, int], None] | None = None,
    stats_out: BatchStats | None = None,
    update_baselines: bool = False,
    junit_xml: str | os.PathLike | None = None,
    report_dir: str | os.PathLike | None = None,
    context: dict[str, str] | None = None,
    tls: SchedulerTLS | None = None,
    warn: Callable[[str], None] | None = None,
):
    """``check`` every case of ``folder`` (``app.checks.regression`` conventions); rows of
    ``CheckResult`` in the cases' sorted order.

    Every output path is checked before any work. The cases' files (render, diff picture,
    baseline copy) are gathered in a staging folder beside the diff folder and committed all
    together at the end with the JUnit XML and the report (``regression.finish``), so an
    interrupted batch changes nothing.
    """
    import tempfile

    from edgedeform.app.checks.images import ImageTolerance
    from edgedeform.app.checks.regression import (
        CheckResult,
        Planned,
        batch_cases,
        check_paths,
        check_report_paths,
        diff_paths,
        finish,
        run_batch,
        session_sha256,
    )

    tolerance = tolerance or ImageTolerance()
    if engine not in ENGINES:
        raise BatchError(f"the engine must be one of {', '.join(ENGINES)}, not {engine!r}.")
    cases = batch_cases(folder)
    diffs = Path(diff_dir) if diff_dir is not None else Path(folder)
    protected: list[Path] = []
    for case in cases:
        protected += [p for p in (case.session, case.baseline, case.reference,
                                  _session_mesh(case.session)) if p is not None]  # fmt: skip
    guarded = [[("session", case.session), ("mesh", _session_mesh(case.session)),
                ("baseline image", case.baseline), ("reference mesh", case.reference)]
               for case in cases]  # fmt: skip
    # First the refusal that names the case whose input an output would be.
    _refuse_outputs_on_inputs([diff_paths(c.name, diffs) for c in cases],
                              [c.session for c in cases], guarded, None)  # fmt: skip
    if diffs.is_dir():
        check_paths([p for c in cases for p in diff_paths(c.name, diffs).values()], protected)
    check_report_paths(junit_xml, report_dir, protected)
    diffs.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".edgedeform-stage-", dir=diffs))
    try:
        if engine == "threads":
            def adapter(done, total, result):  # regression.run_batch's progress signature
                if progress is not None:
                    progress(result.name, result.status, result.message,
                             min(jobs or os.cpu_count() or 1, total - done))  # fmt: skip

            pairs = run_batch(folder, jobs=jobs, tolerance=tolerance, mesh_tolerance=mesh_tolerance,
                              camera=camera, stage=stage, timeout=timeout, progress=adapter,
                              update_baselines=update_baselines)  # fmt: skip
        else:
            pairs = _check_on_dask(cases, stage, tolerance, mesh_tolerance, camera, scheduler,
                                   jobs, timeout, ship_inputs, progress, stats_out,
                                   update_baselines, session_sha256, tls, warn)  # fmt: skip
        plans = []
        for case, (result, files) in zip(cases, pairs, strict=True):
            if result is None:
                result = CheckResult(case.name, "error", message="no result")
            plans.append(Planned(result, files, diffs, None, update_baselines))
        finish(plans, protected, suite=Path(folder).resolve().name or "check",
               junit_xml=junit_xml, report_dir=report_dir, context=context)  # fmt: skip
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return [plan.result for plan in plans]


def _check_on_dask(cases, stage: Path, tolerance, mesh_tolerance: float, camera, scheduler,
                   jobs, timeout, ship_inputs: bool, progress, stats_out, update: bool,
                   sha256, tls=None, warn=None) -> list[tuple]:  # fmt: skip
    """The check cases on Dask: (CheckResult or None, {role: staged file}) per case."""
    from dataclasses import asdict

    from edgedeform.app.checks.regression import CheckResult

    tasks, destinations, protected = [], [], []
    for case in cases:
        try:
            digest = sha256(case.session)
        except OSError:
            digest = None
        tasks.append({"kind": "check", "name": case.name, "session": str(case.session),
                      "baseline": str(case.baseline),
                      "reference": None if case.reference is None else str(case.reference),
                      "tolerance": asdict(tolerance), "mesh_tolerance": mesh_tolerance,
                      "camera": camera, "timeout": timeout, "update": update,
                      "session_sha256": digest, "scratch_folder": str(stage)})  # fmt: skip
        mesh_suffix = case.reference.suffix if case.reference is not None else ".ply"
        destinations.append({"render": stage / f"{case.name}.render.png",
                             "diff": stage / f"{case.name}.diff.png",
                             "baseline": stage / f"{case.name}.baseline.png",
                             "mesh": stage / f"{case.name}.mesh{mesh_suffix}"})  # fmt: skip
        protected.append([p for p in (case.session, case.baseline, case.reference) if p])
    rows = _run_on_dask(tasks, destinations, protected, stage, [c.session for c in cases],
                        [c.name for c in cases], scheduler, jobs, ship_inputs, progress,
                        stats_out, tls, warn)  # fmt: skip
    pairs = []
    for case, row in zip(cases, rows, strict=True):
        result = row.get("check")
        if result is None:
            result = CheckResult(case.name, "error", message=row.get("message", ""))
        result.seconds = row.get("seconds", result.seconds)
        pairs.append((result, {role: Path(p) for role, p in row.get("files", {}).items()}))
    return pairs
