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
import subprocess
import sys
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
LOCAL_CANCEL_WAIT = 3.0  # the embedded cluster: a terminal's Ctrl-C may have hit its workers too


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
    try:
        document = json.loads(session.read_text(encoding="utf-8"))
        suffix = Path(document["mesh"]).suffix.lower()
    except (OSError, ValueError, KeyError, TypeError):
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
    """``--scheduler``, else ``$DASK_SCHEDULER_ADDRESS``, else None (the embedded cluster)."""
    address = option or os.environ.get(SCHEDULER_VARIABLE) or None
    if address is not None and "://" not in address:
        raise BatchError(f"the scheduler address {address!r} must look like tcp://HOST:PORT.")
    return address


@contextlib.contextmanager
def dask_client(scheduler: str | None, jobs: int | None):
    """A ``distributed.Client``: connected to ``scheduler``, or to an embedded LocalCluster of
    ``jobs`` single-threaded worker processes (default: one per core) on 127.0.0.1."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise BatchError(f"cannot reach the Dask scheduler at {scheduler} ({exc}).") from None
        try:
            yield client
        finally:
            client.close()
        return
    n_workers = max(1, jobs or os.cpu_count() or 1)
    with dask.config.set({"distributed.scheduler.allowed-failures": LOCAL_ALLOWED_FAILURES}):
        cluster = LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, silence_logs=logging.ERROR,
            # No dashboard; the scheduler's bare HTTP routes (health) on a free loopback port.
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )  # fmt: skip
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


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
) -> tuple[list[dict], BatchStats]:
    """Run ``tasks`` (see ``app.checks.runner.execute``) as Dask tasks; rows in task order.

    ``destinations[i]`` maps an output role ("mesh", "screenshot", "actual", "diff") to its final
    path; ``on_result(index, row, running)`` is called as each case finishes and is committed.
    """
    from distributed import Event, wait
    from distributed.scheduler import KilledWorker
    from edgedeform.app.checks.runner import POLL, run_case

    token = uuid.uuid4().hex[:12]
    cancel_name = f"edgedeform-cancel-{token}"
    scratch = {folder: folder / f".edgedeform-batch-{token}" for folder in scratch_folders}
    rows: list[dict | None] = [None] * len(tasks)
    stats = BatchStats(cases=len(tasks))
    try:
        with dask_client(scheduler, jobs) as client:
            stats.workers = len(client.scheduler_info()["workers"])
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
                        meshes[mesh_path] = client.scatter(Path(mesh_path).read_bytes(),
                                                           hash=False)  # fmt: skip
                    mesh = meshes[mesh_path]
                key = f"edgedeform-{task['kind']}-{index}-{task['name']}-{token}"
                futures[client.submit(run_case, task, mesh, key=key, pure=False)] = index
            pending = set(futures)
            try:
                while pending:
                    try:
                        finished, pending = wait(pending, timeout=1.0,
                                                 return_when="FIRST_COMPLETED")  # fmt: skip
                    except TimeoutError:
                        continue
                    for future in finished:
                        index = futures[future]
                        if future.status == "finished":
                            row = future.result()
                        else:
                            exc = future.exception()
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
                    Event(cancel_name, client=client).set()
                    wait(pending, timeout=CANCEL_WAIT if scheduler else LOCAL_CANCEL_WAIT)
                with contextlib.suppress(BaseException):
                    client.cancel(list(pending))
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
) -> list[DeformResult]:
    """Deform every ``NAME.json`` of ``folder`` into ``output/NAME<ext>`` (and ``NAME.png``).

    ``<ext>`` is ``fmt`` or the session's mesh's extension. Rows come in the sessions' sorted
    order; ``progress(name, status, message, running)`` as each case finishes.
    """
    from edgedeform.core.output import MESH_OUTPUT_EXTENSIONS

    sessions = session_files(folder)
    output = Path(output)
    if not output.is_dir():
        if not output.parent.is_dir():
            raise BatchError(f"the output folder {output} cannot be made: no {output.parent}.")
        output.mkdir(exist_ok=True)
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
        inputs = [session]
        mesh_path = _session_mesh(session)
        if mesh_path is not None:
            inputs.append(mesh_path)
        protected.append(inputs)
        tasks.append({"kind": "deform", "name": session.stem, "session": str(session),
                      "mesh_ext": ext, "screenshot": screenshot, "camera": camera,
                      "timeout": timeout, "scratch_folder": str(output)})  # fmt: skip
    for dest, inputs in zip(destinations, protected, strict=True):
        from edgedeform.core.output import check_output_path

        for path in dest.values():  # every output path is checked before any work
            check_output_path(path, inputs)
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
                            stats_out)  # fmt: skip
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
                 jobs: int | None, ship_inputs: bool, progress, stats_out) -> list[dict]:
    """The cases of a deform or check batch on Dask (``run_dask``): inputs shipped when asked,
    ``progress(name, status, message, running)`` per finished case, statistics copied into
    ``stats_out``. Returns the rows in case order."""
    if ship_inputs:
        _ship(tasks, sessions)
    rows, stats = run_dask(
        tasks, destinations, protected, [scratch], scheduler=scheduler, jobs=jobs,
        ship_inputs=ship_inputs,
        on_result=None if progress is None else (
            lambda i, row, running: progress(names[i], row["status"],
                                             row.get("message", ""), running)),
    )  # fmt: skip
    if stats_out is not None:
        stats_out.__dict__.update(stats.__dict__)
    return rows


def _session_mesh(session: Path) -> Path | None:
    from edgedeform.core.session import load_session

    try:
        return Path(load_session(session).mesh)
    except EdgeDeformError:
        return None


def _ship(tasks: list[dict], sessions: list[Path]) -> None:
    """Read each session (and, for checks, its baseline and reference) into its task."""
    from edgedeform.core.session import load_session

    for task, session in zip(tasks, sessions, strict=True):
        task["session_bytes"] = session.read_bytes()
        try:
            mesh = Path(load_session(session).mesh)
        except EdgeDeformError:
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
    tolerance: float,
    mesh_tolerance: float,
    camera: str = DEFAULT_VIEW,
    diff_dir: str | os.PathLike | None = None,
    engine: str = "dask",
    scheduler: str | None = None,
    jobs: int | None = None,
    timeout: float | None = None,
    ship_inputs: bool = False,
    progress: Callable[[str, str, str, int], None] | None = None,
    stats_out: BatchStats | None = None,
):
    """``check`` every case of ``folder`` (``app.checks.regression`` conventions); rows of
    ``CheckResult`` in the cases' sorted order."""
    from edgedeform.app.checks.regression import CheckResult, batch_cases, run_batch

    if engine not in ENGINES:
        raise BatchError(f"the engine must be one of {', '.join(ENGINES)}, not {engine!r}.")
    if engine == "threads":
        def adapter(done, total, result):  # regression.run_batch's progress signature
            if progress is not None:
                progress(result.name, result.status, result.message,
                         min(jobs or os.cpu_count() or 1, total - done))  # fmt: skip

        return run_batch(folder, jobs=jobs, tolerance=tolerance, mesh_tolerance=mesh_tolerance,
                         camera=camera, diff_dir=diff_dir, timeout=timeout,
                         progress=adapter)  # fmt: skip
    cases = batch_cases(folder)
    diffs = Path(diff_dir) if diff_dir is not None else Path(folder)
    diffs.mkdir(parents=True, exist_ok=True)
    tasks, destinations, protected = [], [], []
    for case in cases:
        tasks.append({"kind": "check", "name": case.name, "session": str(case.session),
                      "baseline": str(case.baseline),
                      "reference": None if case.reference is None else str(case.reference),
                      "tolerance": tolerance, "mesh_tolerance": mesh_tolerance,
                      "camera": camera, "timeout": timeout,
                      "scratch_folder": str(diffs)})  # fmt: skip
        destinations.append({"actual": diffs / f"{case.name}.actual.png",
                             "diff": diffs / f"{case.name}.diff.png"})  # fmt: skip
        protected.append([p for p in (case.session, case.baseline, case.reference) if p])
    rows = _run_on_dask(tasks, destinations, protected, diffs, [c.session for c in cases],
                        [c.name for c in cases], scheduler, jobs, ship_inputs, progress,
                        stats_out)  # fmt: skip
    results = []
    for case, row in zip(cases, rows, strict=True):
        result = row.get("check")
        if result is None:
            result = CheckResult(case.name, "error", tolerance=tolerance,
                                 mesh_tolerance=mesh_tolerance,
                                 message=row.get("message", ""))  # fmt: skip
        files = row.get("files", {})
        result.actual_image = files.get("actual")
        result.diff_image = files.get("diff")
        result.seconds = row.get("seconds", result.seconds)
        results.append(result)
    return results
