"""The worker side of a batch (``app.checks.batch``): one case of ``deform`` or ``check`` per task.

Each Dask worker thread keeps one *case process*: a child ``python -m
edgedeform.app.checks.runner`` that runs the cases sent to it one after another and lives as
long as the worker. So

- the compiled numba code and the imports are paid once per worker, at its first case;
- the child keeps a cache of built Deformers (:class:`DeformerCache`, keyed by the mesh file's
  SHA-256, its extension, the graph options ``core.options.GraphOptions`` and the two energy
  weights the solver is built with): many sessions on one scan pay simplification once per
  worker. A case gets a deep copy of the never-solved template, so its result is byte for byte
  the one of a fresh ``Deformer`` (``tests/test_batch.py`` checks it);
- a case that crashes its process (a segfault, ``os._exit``) or hangs past the timeout kills only
  the child: the task reports it as that case's error row and the worker lives on, starting a
  new child for its next case. A worker that dies (killed from outside, out of memory) is what
  Dask's scheduler sees and retries elsewhere, a bounded number of times
  (``distributed.scheduler.allowed-failures``). The two are never confused: a case cannot kill
  its worker, only its child.

Protocol between the task and its child: pickled, length-prefixed frames on the child's stdin
and on a copy of its stdout (the child's own fd 1 goes to stderr, so a stray print cannot break
a frame). The child ignores SIGINT (the batch client cancels it) and exits as soon as its parent
is gone.

Test hook (tests only, never set in production): ``EDGEDEFORM_DEBUG_CASE_FAULT=NAME=ACTION,…``
makes the case process, when it starts the case named NAME, call ``os._exit(1)`` (ACTION
``exit``), kill itself with SIGSEGV (``segfault``) or sleep for an hour (``hang``), so the fault
paths are tested with real processes. It is read from the case process's environment only.
"""

from __future__ import annotations

import collections
import contextlib
import io
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from edgedeform.core.options import GraphOptions, SolverOptions

FAULT_HOOK = "EDGEDEFORM_DEBUG_CASE_FAULT"
CACHE_SIZE = 8  # Deformer templates kept per worker (least recently used dropped first)
START_TIMEOUT = 120.0  # seconds for a new case process to import everything and say ready
POLL = 0.2  # seconds between looks at the case process, the timeout and the cancel event
_HEADER = struct.Struct("!Q")


# -- frames ---------------------------------------------------------------------------------------


def write_frame(stream: io.BufferedIOBase, value: Any) -> None:
    data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def read_frame(stream: io.BufferedIOBase) -> Any:
    """The next frame's value, or raise EOFError when the other side is gone."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError
    return pickle.loads(data)


# -- the cache of built Deformers (in the case process) -------------------------------------------


class DeformerCache:
    """``make_deformer`` for ``core.session.build_deformer``: built graphs, kept per worker.

    Key: (SHA-256 of the mesh file, its extension, ``GraphOptions``) — everything the graph
    (key points, edges, skin) depends on. Each case gets ``Deformer.from_graph`` of the cached
    graph with its own ``SolverOptions``, equal bit for bit to a Deformer built from scratch.
    """

    def __init__(self, size: int = CACHE_SIZE) -> None:
        self.size = size
        self._graphs: collections.OrderedDict = collections.OrderedDict()
        self.last_hit = False
        self.last_build_s = 0.0  # seconds the graph of the last case took to build

    def __call__(self, mesh_path: Path, graph: GraphOptions, solver: SolverOptions):
        from edgedeform.core.deformer import Deformer
        from edgedeform.core.graph import build_graph
        from edgedeform.core.intake import file_sha256, prepare_mesh, read_mesh

        key = (file_sha256(mesh_path), mesh_path.suffix.lower(), graph)
        entry = self._graphs.get(key)
        self.last_hit = entry is not None
        if entry is None:
            start = time.perf_counter()
            mesh = read_mesh(mesh_path)
            tri = prepare_mesh(mesh)
            entry = (mesh, tri, build_graph(tri, graph), time.perf_counter() - start)
            self._graphs[key] = entry
            while len(self._graphs) > self.size:
                self._graphs.popitem(last=False)
        self._graphs.move_to_end(key)
        mesh, tri, built, self.last_build_s = entry
        return Deformer.from_graph(mesh, tri, built, solver)


# -- one case (in the case process) ---------------------------------------------------------------


def _materialise(task: dict, scratch: Path) -> tuple[Path, dict[str, Path]]:
    """With shipped inputs: write the session, its mesh, baseline and reference into
    ``scratch`` and point the session at the mesh copy. Returns (session path, inputs)."""
    import json

    from edgedeform.core.session import parse_session_text

    # Parsed as load_session parses (a key given twice is refused, not collapsed to its last).
    document = parse_session_text(task["session_bytes"], task["name"])
    mesh = scratch / ("mesh" + task["mesh_suffix"])
    mesh.write_bytes(task["mesh_bytes"])
    if isinstance(document, dict):
        document["mesh"] = mesh.name
    session = scratch / f"{task['name']}.json"
    session.write_text(json.dumps(document), encoding="utf-8")
    inputs = {}
    for role in ("baseline", "reference"):
        if task.get(f"{role}_bytes") is not None:
            inputs[role] = scratch / (f"{role}" + task[f"{role}_suffix"])
            inputs[role].write_bytes(task[f"{role}_bytes"])
    return session, inputs


def _deform_case(task: dict, session_path: Path, out: Path, cache: DeformerCache) -> dict:
    from edgedeform.app.checks.regression import render_metadata, render_result, session_sha256
    from edgedeform.app.views import RENDER_SIZE
    from edgedeform.core.output import write_mesh
    from edgedeform.core.session import build_deformer, load_session

    session = load_session(session_path)
    deformer = build_deformer(session, make_deformer=cache)
    result = deformer.deform()
    files = {"mesh": write_mesh(result, out / f"{task['name']}{task['mesh_ext']}",
                                [session.mesh, session_path])}  # fmt: skip
    if task["screenshot"]:
        files["screenshot"] = render_result(
            result, out / f"{task['name']}.png", camera=task["camera"],
            reference_bounds=deformer.mesh.bounds, size=RENDER_SIZE,
            metadata=render_metadata(task["camera"], RENDER_SIZE,
                                     task.get("session_sha256") or session_sha256(session_path)),
        )  # fmt: skip
    stats = deformer.stats
    return {"status": "ok", "files": files, "nodes": deformer.n_nodes,
            "iterations": stats.iterations, "stop_reason": stats.stop_reason}  # fmt: skip


def _check_case(task: dict, session_path: Path, inputs: dict, out: Path, cache) -> dict:
    from edgedeform.app.checks.images import ImageTolerance
    from edgedeform.app.checks.regression import evaluate

    result, files = evaluate(
        session_path, inputs.get("baseline", task.get("baseline")), out,
        reference=inputs.get("reference", task.get("reference")),
        tolerance=ImageTolerance(**task["tolerance"]), mesh_tolerance=task["mesh_tolerance"],
        camera=task["camera"], make_deformer=cache, keep_mesh=task.get("update", False),
        sha256=task.get("session_sha256"),
    )  # fmt: skip
    return {"status": result.status, "files": files, "check": result}


def _debug_fault(name: str) -> None:
    """The test hook (module docstring): crash or hang when the environment asks for it."""
    hooks = dict(item.split("=", 1) for item in os.environ.get(FAULT_HOOK, "").split(",")
                 if "=" in item)  # fmt: skip
    action = hooks.get(name)
    if action == "exit":
        os._exit(1)
    elif action == "segfault":
        os.kill(os.getpid(), signal.SIGSEGV)
    elif action == "hang":
        time.sleep(3600)


def execute(task: dict, cache: DeformerCache) -> dict:
    """Run one case; never raises for the case's own problems (they become its error row).

    Path mode writes the outputs into ``task["scratch"]`` (a folder beside the final outputs,
    on the same file system), from where the client renames them into place; with shipped
    inputs the outputs come back as bytes and the client writes them.
    """
    from edgedeform.core.errors import EdgeDeformError

    _debug_fault(task["name"])
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="edgedeform-case-") as temp:
        temp = Path(temp)
        shipped = task.get("session_bytes") is not None
        try:
            if shipped:
                (temp / "in").mkdir()
                (temp / "out").mkdir()
                session, inputs = _materialise(task, temp / "in")
                out = temp / "out"
            else:
                session, inputs, out = Path(task["session"]), {}, Path(task["scratch"])
            if task["kind"] == "deform":
                row = _deform_case(task, session, out, cache)
            else:
                row = _check_case(task, session, inputs, out, cache)
        except EdgeDeformError as exc:
            row = {"status": "error", "message": str(exc), "files": {}}
        except Exception as exc:  # a bug: still only this case's error
            row = {"status": "error", "message": f"{type(exc).__name__}: {exc}", "files": {}}
        if shipped:
            row["files"] = {role: Path(p).read_bytes() for role, p in row["files"].items()}
        else:
            row["files"] = {role: str(p) for role, p in row["files"].items()}
    row.update(seconds=time.perf_counter() - start, graph_cached=cache.last_hit,
               graph_build_s=cache.last_build_s, pid=os.getpid())  # fmt: skip
    cache.last_hit, cache.last_build_s = False, 0.0
    return row


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(3)
        time.sleep(POLL)


def main() -> None:
    """The case process: read tasks, answer rows, until stdin closes or the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    import edgedeform.core.deformer  # noqa: F401
    import pyvista  # noqa: F401  (the heavy imports, before saying ready)

    cache = DeformerCache()
    write_frame(answers, "ready")
    requests = sys.stdin.buffer
    while True:
        try:
            task = read_frame(requests)
        except EOFError:
            return
        write_frame(answers, execute(task, cache))


# -- the Dask task (in the worker) ----------------------------------------------------------------


class CaseProcess:
    """A worker thread's case process: started on first use, restarted after a crash."""

    def __init__(self) -> None:
        self.process: subprocess.Popen | None = None

    def start(self) -> None:
        env = dict(os.environ)
        for variable in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env.setdefault(variable, "1")  # one case per worker thread
        self.process = subprocess.Popen(
            [sys.executable, "-m", "edgedeform.app.checks.runner"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, env=env, start_new_session=True,
        )  # fmt: skip
        if self._wait(START_TIMEOUT, None) != "ready":
            self.stop()
            raise RuntimeError("the case process did not start")

    def stop(self) -> None:
        if self.process is not None:
            with contextlib.suppress(OSError):
                self.process.kill()
            self.process.wait()
            for stream in (self.process.stdin, self.process.stdout):
                with contextlib.suppress(OSError):
                    stream.close()
            self.process = None

    def _wait(self, timeout: float | None, cancelled) -> Any:
        """The next answer; "timeout", "cancelled" or ("died", returncode) otherwise."""
        deadline = None if timeout is None else time.monotonic() + timeout
        stdout = self.process.stdout
        while True:
            ready, _, _ = select.select([stdout], [], [], POLL)
            if ready:
                try:
                    return read_frame(stdout)
                except EOFError:
                    return ("died", self.process.wait())
            if self.process.poll() is not None:
                return ("died", self.process.returncode)
            if deadline is not None and time.monotonic() > deadline:
                return "timeout"
            if cancelled is not None and cancelled():
                return "cancelled"

    def run(self, task: dict, timeout: float | None, cancelled) -> dict:
        if self.process is None:
            self.start()
        start = time.perf_counter()
        try:
            write_frame(self.process.stdin, task)
        except OSError:
            answer = ("died", self.process.wait())
        else:
            answer = self._wait(timeout, cancelled)
        seconds = time.perf_counter() - start
        if isinstance(answer, dict):
            return answer
        self.stop()
        if answer == "timeout":
            message = f"timed out after {timeout:g} s"
        elif answer == "cancelled":
            message = "cancelled"
        elif answer[1] < 0:
            message = f"crashed (signal {-answer[1]})"
        else:
            message = f"crashed (exit status {answer[1]})"
        return {"status": "error", "message": message, "files": {}, "seconds": seconds,
                "graph_cached": False, "graph_build_s": 0.0, "pid": None}  # fmt: skip


def dask_setup(worker) -> None:
    """Dask preload (``batch._local_cluster``): an embedded cluster's worker ignores SIGINT, so
    a terminal's Ctrl-C stops the batch through its client and prints no worker traceback."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


_local = threading.local()


def _cancel_check(name: str | None):
    if not name:
        return None
    from distributed import Event

    event = Event(name)
    last = [0.0, False]

    def cancelled() -> bool:
        now = time.monotonic()
        if now - last[0] >= 0.5:  # one look at the scheduler every half second at most
            last[0] = now
            with contextlib.suppress(Exception):
                last[1] = event.is_set()
        return last[1]

    return cancelled


def run_case(task: dict, mesh_bytes: bytes | None = None) -> dict:
    """The Dask task: run ``task`` in this worker thread's case process and return its row.

    ``mesh_bytes`` (shipped inputs) is a separate argument so the client can scatter each mesh
    once instead of sending it with every session.
    """
    cancelled = _cancel_check(task.get("cancel_event"))
    if cancelled is not None and cancelled():
        return {"status": "error", "message": "cancelled", "files": {}, "seconds": 0.0,
                "graph_cached": False, "graph_build_s": 0.0, "pid": None}  # fmt: skip
    if mesh_bytes is not None:
        task = dict(task, mesh_bytes=mesh_bytes)
    process = getattr(_local, "process", None)
    if process is None:
        process = _local.process = CaseProcess()
    return process.run(task, task.get("timeout"), cancelled)


if __name__ == "__main__":
    main()
