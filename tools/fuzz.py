"""Structure-aware mutational fuzzer of edgedeform's intake and sessions.

    python tools/fuzz.py --seconds 60 [--out fuzz-out] [--seed 0] [--cli-every 2000]

Seeds: the small valid files in ``tests/fuzz_seeds/`` (STL ASCII and binary, PLY ASCII and
binary, OBJ, VTK ASCII and binary, VTP, OFF, a session). Each input is a seed changed by one to
four mutations that know the formats: numbers replaced by boundary values (-1, 0, 2^31, 2^32,
2^63, 1e308, nan, ...), lines deleted, duplicated or swapped, keywords changed, bytes flipped,
inserted or cut, the file truncated; JSON values replaced by other types.

Sessions as files (issue 21): one session input in ``SPECIAL_RATE`` is not a file of bytes
but a special path — a FIFO, a link to ``/dev/zero``, a folder, a sparse file over the size
limit, a link loop, a link to a FIFO — and session values may name a FIFO or a device as the
mesh (``fifo.ply``, ``zero.ply`` in the scratch folder) or give a key twice. Each campaign also
runs ``edgedeform deform`` once on every special path (``_special_cli``).

Targets: ``read_mesh`` + ``prepare_mesh`` (mesh files), ``load_session`` then ``read_mesh`` of
its mesh (sessions, landmarks and regions included) and ``read_landmarks`` (Slicer
``.mrk.json`` and ``.fcsv``, CSV), in a worker process; every ``--cli-every``-th input also
goes through ``edgedeform graph`` (meshes), ``edgedeform deform`` (sessions) or ``edgedeform
warp`` (landmarks) in its own process; every ``--output-every``-th mesh that reads is also
written in every output format and read back (a write is a file or one OutputError, no
temporary file stays, the points and the point data the format keeps come back).
Findings:

* traceback — any exception other than ``EdgeDeformError`` (or a CLI exit other than 0 / 2, or
  more than one line on stderr);
* crash — the worker or the CLI died by a signal;
* hang — one input took more than ``--timeout`` seconds of CPU time in the worker, or the
  worker stopped reporting for ten times that (stuck in native code).

Batches (``--batches N``, after the inputs; ``--seconds 0`` for batches only): N whole runs of
``deform --batch`` / ``check --batch`` on random folders (sessions on the seed mesh, some
mutated, with awkward names: ``mesh``, ``a.actual``; check baselines and references beside them)
with random options (output folder = the input folder or its mesh, bad or unreachable
``--scheduler`` values, the threads engine, odd ``--timeout`` / ``--jobs``). A finding: an exit
status other than 0, 1, 2; a traceback or any stderr line but progress and one ``edgedeform:
error:``/``warning:`` line; a run past ``--batch-timeout``; an input file changed; a temporary
file left. Saved as ``OUT/batch-<signature>.json`` (command and files).

Each finding is saved as ``OUT/finding-<signature>.<ext>`` with the input that caused it (one
per distinct signature). The worker writes each input to a scratch file (in /dev/shm where it
can) before running it, so the parent knows which input killed it. ``OUT/summary.json`` counts
the inputs. Exit status 1 if anything was found.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import random
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SEEDS = REPO / "tests" / "fuzz_seeds"
INTERESTING = [b"-1", b"0", b"1", b"-3", b"2", b"3", b"255", b"256", b"65535", b"2147483647",
               b"2147483648", b"4294967295", b"4294967296", b"9223372036854775807",
               b"9223372036854775808", b"18446744073709551616", b"1e12", b"1e308", b"1e400",
               b"-1e308", b"1e-300", b"nan", b"NaN", b"inf", b"-inf", b"0.5", b"-0", b"1e-45",
               b"3.7", b"99999999999999999999999"]  # fmt: skip
KEYWORDS = [b"solid", b"endsolid", b"facet", b"endloop", b"vertex", b"element", b"property",
            b"list", b"end_header", b"face", b"POINTS", b"POLYGONS", b"POINT_DATA", b"NORMALS",
            b"SCALARS", b"LOOKUP_TABLE", b"FIELD", b"OFF", b"f", b"v", b"vn", b"vt", b"\\",
            b"NumberOfPoints", b"NumberOfPolys", b'format="ascii"', b"<DataArray", b"</Piece>",
            b"binary_big_endian", b"uchar", b"double", b"OFFSETS", b"CONNECTIVITY"]  # fmt: skip
NUMBER = re.compile(rb"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")
JSON_VALUES = [None, True, False, 0, -1, 1.5, 3.7, 1e150, -1e308, "", "x", [], {}, [1, 2],
               "\u0000", 2**63, -5, 1e-300, 10**9, "../../../dev/zero", "/dev/zero",
               "fifo.ply", "zero.ply", "loop.ply"]  # fmt: skip
# Session paths that are not regular files (``special_session``), and how often one is tried.
SPECIAL_KINDS = ("fifo", "device", "folder", "too-big", "loop", "link-to-fifo")
SPECIAL_RATE = 0.01


# -- mutations --------------------------------------------------------------------------------


def _numbers(data: bytes, rng: random.Random) -> bytes:
    spans = [m.span() for m in NUMBER.finditer(data[:200_000])]
    if not spans:
        return data
    for _ in range(rng.randint(1, 3)):
        a, b = rng.choice(spans)
        data = data[:a] + rng.choice(INTERESTING) + data[b:]
        spans = [m.span() for m in NUMBER.finditer(data[:200_000])] or [(0, 0)]
    return data


def _lines(data: bytes, rng: random.Random) -> bytes:
    lines = data.split(b"\n")
    if len(lines) < 2:
        return data
    i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
    op = rng.randrange(5)
    if op == 0:
        del lines[i]
    elif op == 1:
        lines.insert(i, lines[j])
    elif op == 2:
        lines[i], lines[j] = lines[j], lines[i]
    elif op == 3:
        lines[i] = lines[i][: rng.randrange(len(lines[i]) + 1)]
    else:
        lines[i] = b"  " + lines[i] + rng.choice([b" \\", b" #", b"\r", b" 7"])
    return b"\n".join(lines)


def _keyword(data: bytes, rng: random.Random) -> bytes:
    word = rng.choice(KEYWORDS)
    at = data.find(word, rng.randrange(max(len(data), 1)))
    if at < 0:
        at = data.find(word)
    if at < 0:
        return data[: rng.randrange(len(data) + 1)] + word + b" " + data
    if rng.random() < 0.5:
        return data[:at] + rng.choice(KEYWORDS) + data[at + len(word) :]
    return data[:at] + data[at + len(word) :]


def _bytes(data: bytes, rng: random.Random) -> bytes:
    data = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        op = rng.randrange(4)
        at = rng.randrange(len(data) + 1)
        if op == 0 and data:
            data[min(at, len(data) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1:
            data[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 2:
            del data[at : at + rng.randint(1, 16)]
        elif op == 3 and len(data) >= 4:
            data[at : at + 4] = rng.choice([b"\xff\xff\xff\xff", b"\x00\x00\x00\x80",
                                            b"\x00\x00\xc0\x7f", b"\x00\x00\x00\x00"])  # fmt: skip
    return bytes(data)


def _truncate(data: bytes, rng: random.Random) -> bytes:
    return data[: rng.randrange(len(data) + 1)]


def _json(data: bytes, rng: random.Random) -> bytes:
    try:
        document = json.loads(data)
    except (ValueError, RecursionError):
        return _bytes(data, rng)

    def paths(node, prefix=()):
        yield prefix
        if isinstance(node, dict):
            for key, value in node.items():
                yield from paths(value, (*prefix, key))
        elif isinstance(node, list):
            for index, value in enumerate(node):
                yield from paths(value, (*prefix, index))

    for _ in range(rng.randint(1, 3)):
        where = rng.choice(list(paths(document)))
        if not where:
            continue
        parent = document
        for key in where[:-1]:
            parent = parent[key]
        op = rng.randrange(4)
        if op == 0 and isinstance(parent, dict):
            del parent[where[-1]]
        elif op == 1 and isinstance(parent, dict):
            parent[rng.choice(["fixd", "solver", "graph", "moved", "extra"])] = copy.deepcopy(
                rng.choice(JSON_VALUES))
        else:
            parent[where[-1]] = copy.deepcopy(rng.choice(JSON_VALUES))  # no shared (cyclic) parts
    text = json.dumps(document)
    if rng.random() < 0.1:
        text = _duplicate_key(text, rng)
    return text.encode() if rng.random() < 0.9 else b"\xef\xbb\xbf" + text.encode()


def _duplicate_key(text: str, rng: random.Random) -> str:
    """A ``"key": value`` of the text given a second time in its object (JSON keeps the last)."""
    keys = [m.start() for m in re.finditer(r'"[^"\\]*": ', text)]
    if not keys:
        return text
    at = rng.choice(keys)
    end = text.index(": ", at)
    value = rng.choice(JSON_VALUES)
    return f"{text[:at]}{text[at:end]}: {json.dumps(value)}, {text[at:]}"


def special_session(folder: Path, kind: str) -> Path:
    """``folder/special.json`` made into a path of ``kind`` (``SPECIAL_KINDS``)."""
    path = folder / "special.json"
    if path.is_symlink() or path.is_file() or path.is_fifo():
        path.unlink()
    elif path.is_dir():
        path.rmdir()
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "device":
        path.symlink_to("/dev/zero")
    elif kind == "folder":
        path.mkdir()
    elif kind == "too-big":
        with open(path, "wb") as stream:  # sparse: no disk used
            stream.truncate((64 << 20) + 1)
    elif kind == "loop":
        path.symlink_to(path)
    else:
        pipe = folder / "pipe"
        if not pipe.is_fifo():
            os.mkfifo(pipe)
        path.symlink_to(pipe)
    return path


def special_meshes(folder: Path) -> None:
    """The non-files a mutated session may name as its mesh: a FIFO, a device, a link loop."""
    for name, make in (("fifo.ply", os.mkfifo), ("zero.ply", lambda p: p.symlink_to("/dev/zero")),
                       ("loop.ply", lambda p: p.symlink_to(p))):  # fmt: skip
        if not os.path.lexists(folder / name):
            make(folder / name)


def mutate(data: bytes, suffix: str, rng: random.Random) -> bytes:
    """One to four structure-aware mutations of ``data`` (a file with extension ``suffix``)."""
    ops = [_numbers, _numbers, _lines, _keyword, _bytes, _truncate]
    if suffix == ".json":
        ops = [_json, _json, _json, _numbers, _bytes]
    for _ in range(rng.randint(1, 4)):
        data = rng.choice(ops)(data, rng)
    return data[:1_000_000]


LANDMARK_ENDINGS = (".mrk.json", ".fcsv", ".csv")


def ending(path: Path) -> str:
    """The file's format ending: ``.mrk.json`` for Slicer markups, else its suffix."""
    return ".mrk.json" if path.name.endswith(".mrk.json") else path.suffix


# -- the worker: runs inputs in process ---------------------------------------------------------


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang


def _signature(exc: BaseException, prefix: str = "") -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    last = frames[-1] if frames else None
    where = f"{Path(last.filename).name}:{last.lineno}" if last else "?"
    return f"{prefix}{type(exc).__name__} at {where}"


OUTPUT_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".vtp", ".vtk")
IN_PROCESS = (".ply", ".obj", ".stl", ".off")  # read back here; VTK/VTP need a child each


def round_trip(mesh, folder: Path, rng: random.Random) -> str | None:
    """Write a mesh that was read into every output format and read each back (issue 21):
    every write either succeeds or is one OutputError, leaves no temporary file, and the file
    read back has the mesh's points and the point data the format keeps."""
    import numpy as np
    from edgedeform.core.errors import EdgeDeformError
    from edgedeform.core.intake import read_mesh
    from edgedeform.core.mesh_bytes import check_point_data_fits
    from edgedeform.core.output import TEMP_PREFIX, write_mesh

    for suffix in OUTPUT_SUFFIXES:
        target = folder / f"round{suffix}"
        try:
            write_mesh(mesh, target)
        except EdgeDeformError as exc:
            if "\n" in str(exc):
                return f"output {suffix}: multi-line error"
            continue
        except Hang:
            raise
        except BaseException as exc:  # noqa: BLE001
            return _signature(exc, f"output {suffix}: ")
        if any(p.name.startswith(TEMP_PREFIX) for p in folder.iterdir()):
            return f"output {suffix}: temporary file left"
        if suffix not in IN_PROCESS and rng.random() > 0.02:
            continue
        try:
            back = read_mesh(target)
        except EdgeDeformError as exc:
            return f"output {suffix}: not readable back ({str(exc).split(':')[-1][:40]})"
        except Hang:
            raise
        except BaseException as exc:  # noqa: BLE001
            return _signature(exc, f"output {suffix} read back: ")
        if back.n_points != mesh.n_points and suffix not in (".stl", ".obj"):
            return f"output {suffix}: {back.n_points} points back of {mesh.n_points}"
        if suffix in (".ply", ".vtp", ".vtk"):
            check_point_data_fits(mesh, target)  # it was written: so nothing was dropped
            for name in mesh.point_data.keys():
                if name not in back.point_data:
                    return f"output {suffix}: point data lost"
                a = np.asarray(mesh.point_data[name], dtype=np.float64)
                b = np.asarray(back.point_data[name], dtype=np.float64)
                if name != "Normals" and (a.shape != b.shape or not np.array_equal(
                        a, b, equal_nan=True)) and suffix != ".ply":  # fmt: skip
                    return f"output {suffix}: point data changed"
    return None


def run_one(path: Path, outputs: bool = False, rng: random.Random | None = None) -> str | None:
    """Run one input; None when it was read or refused with an EdgeDeformError, else the
    traceback's signature. With ``outputs``, a mesh that was read also goes through every
    output format (:func:`round_trip`)."""
    from edgedeform.core.errors import EdgeDeformError
    from edgedeform.core.intake import prepare_mesh, read_mesh
    from edgedeform.core.landmarks import read_landmarks
    from edgedeform.core.session import load_session

    try:
        if ending(path) in LANDMARK_ENDINGS:
            read_landmarks(path)
        elif path.suffix == ".json":
            session = load_session(path)
            read_mesh(session.mesh)  # as build_deformer does first: a FIFO here must not hang
        else:
            mesh = read_mesh(path)
            prepare_mesh(mesh, source=str(path))
            if outputs:
                folder = path.parent / "outputs"
                folder.mkdir(exist_ok=True)
                return round_trip(mesh, folder, rng or random.Random(0))
    except EdgeDeformError as exc:
        if "\n" in str(exc):
            return "multi-line error"
        return None
    except Hang:
        raise
    except BaseException as exc:  # noqa: BLE001 (anything else is a finding)
        return _signature(exc)
    return None


def worker(out: Path, seed: int, timeout: float, weights: dict, output_every: int = 0) -> None:
    """Mutate and run inputs until killed; print one JSON line per finding and a count line
    every 200 inputs (the parent reads them)."""
    import resource

    memory = 4 << 30
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    # The hang alarm counts this process's CPU time, not wall time: on a loaded machine a
    # slow input is not a hang. (VTK/VTP reads run in a child with its own time limit.)
    signal.signal(signal.SIGPROF, _alarm)
    rng = random.Random(seed)
    seeds = sorted(SEEDS.iterdir())
    corpus = [(p, p.read_bytes()) for p in seeds]
    choices = [weights.get(ending(p), 1.0) for p, _ in corpus]
    count = 0
    per_format: dict[str, int] = {}
    for path, _ in corpus:  # the mesh the sessions name
        if path.suffix != ".json":
            (out / path.name).write_bytes(path.read_bytes())
    special_meshes(out)
    while True:
        source, data = rng.choices(corpus, weights=choices)[0]
        mutated = mutate(data, source.suffix, rng)
        current = out / f"current{ending(source)}"
        target, label = current, ending(source)
        if source.suffix == ".json" and rng.random() < SPECIAL_RATE:
            kind = rng.choice(SPECIAL_KINDS)
            mutated = json.dumps({"special": kind}).encode()  # what a finding saves
            target, label = special_session(out, kind), f".json:{kind}"
        current.write_bytes(mutated)
        signal.setitimer(signal.ITIMER_PROF, timeout)
        try:
            finding = run_one(target, bool(output_every) and count % output_every == 0, rng)
        except Hang:
            finding = "hang"
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
        count += 1
        per_format[label] = per_format.get(label, 0) + 1
        if finding:
            print(json.dumps({"finding": finding, "suffix": ending(source),
                              "data": mutated.hex()}), flush=True)  # fmt: skip
        if count % 200 == 0:
            print(json.dumps({"count": count, "formats": per_format}), flush=True)


# -- the parent: restarts the worker, keeps findings, runs the CLI now and then ---------------


def _save(out: Path, kind: str, suffix: str, data: bytes, seen: dict) -> None:
    signature = hashlib.sha1(kind.encode()).hexdigest()[:10]
    if signature in seen:
        return
    seen[signature] = kind
    (out / f"finding-{signature}{suffix}").write_bytes(data)
    print(f"fuzz: FOUND {kind} ({out / f'finding-{signature}{suffix}'})", flush=True)


def _cli(path: Path, scratch: Path, timeout: float) -> str | None:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    if ending(path) in LANDMARK_ENDINGS:
        args = ["warp", str(scratch / "mesh.ply"), "--from", str(path), "--to", str(path),
                "--nodes", "4", "-o", str(scratch / "cli_out.ply")]  # fmt: skip
    elif path.suffix == ".json":
        args = ["deform", str(path), "-o", str(scratch / "cli_out.ply")]
    else:
        args = ["graph", str(path), "--nodes", "4", "-o", str(scratch / "cli_out.vtp")]
    def cpu_limit() -> None:  # a hang is CPU time spent, not wall time on a loaded machine
        import resource

        resource.setrlimit(resource.RLIMIT_CPU, (int(timeout), int(timeout) + 5))

    try:
        done = subprocess.run([sys.executable, "-m", "edgedeform.app.cli", *args],
                              capture_output=True, text=True, timeout=timeout * 20, env=env,
                              cwd=scratch, preexec_fn=cpu_limit)  # fmt: skip
    except subprocess.TimeoutExpired:
        return "cli hang (wall clock)"
    if done.returncode == -signal.SIGXCPU:
        return "cli hang (CPU time)"
    if done.returncode < 0:
        return f"cli crash {signal.Signals(-done.returncode).name}"
    if done.returncode not in (0, 2) or "Traceback" in done.stderr:
        tail = done.stderr.strip().splitlines()[-1:] or ["?"]
        return f"cli exit {done.returncode}: {tail[0][:80]}"
    if done.returncode == 2 and len(done.stderr.strip().splitlines()) != 1:
        return "cli multi-line error"
    return None


def _special_cli(scratch: Path, timeout: float) -> dict[str, str]:
    """``edgedeform deform`` on every special session path, and on sessions naming a FIFO, a
    device and a link loop as their mesh: {kind: finding} for those that did not end in one
    line with exit 2 (within ``timeout``)."""
    folder = scratch / "special"
    folder.mkdir(exist_ok=True)
    special_meshes(folder)
    findings = {}
    for kind in SPECIAL_KINDS:
        finding = _cli(special_session(folder, kind), folder, timeout)
        if finding:
            findings[f"special session {kind}: {finding}"] = kind
    for mesh in ("fifo.ply", "zero.ply", "loop.ply"):
        session = folder / f"names_{mesh}.json"
        session.write_text(json.dumps({"edgedeform_session": 2, "mesh": mesh, "nodes": 4}))
        finding = _cli(session, folder, timeout)
        if finding:
            findings[f"session naming {mesh}: {finding}"] = mesh
    return findings
# -- batches: whole ``deform --batch`` / ``check --batch`` runs ----------------------------------

BAD_ADDRESSES = ["tcp://", "tcp://127.0.0.1:0", "tcp://127.0.0.1:1", "tcp://[::1", "tls://x:1",
                 "tcp://localhost:99999", "inproc://x", "tcp://a b:1", "127.0.0.1:8786",
                 "tcp://\u00e9:1", "tls://127.0.0.1:1", "ws://127.0.0.1:1", "tcp://:1"]  # fmt: skip
BATCH_NAMES = ["a", "b", "mesh", "a.actual", "a.diff", "mesh.ref", "z z", "\u00e9"]
PROGRESS = re.compile(r"^(deform|check) \[[#.]+\] ")


def _batch_folder(folder: Path, rng: random.Random) -> None:
    """Sessions on the seed mesh (some mutated), the mesh itself (sometimes mutated), and now
    and then a check baseline or reference beside a session."""
    session = (SEEDS / "session.json").read_bytes()
    mesh = (SEEDS / "mesh.ply").read_bytes()
    folder.mkdir()
    (folder / "mesh.ply").write_bytes(mesh if rng.random() < 0.8 else mutate(mesh, ".ply", rng))
    for name in rng.sample(BATCH_NAMES, rng.randint(1, 3)):
        data = session if rng.random() < 0.6 else mutate(session, ".json", rng)
        (folder / f"{name}.json").write_bytes(data)
        if rng.random() < 0.3:
            (folder / f"{name}.png").write_bytes(b"\x89PNG\r\n\x1a\n" + rng.randbytes(40))
        if rng.random() < 0.2:
            (folder / f"{name}.ref.ply").write_bytes(mesh)


def _batch_command(folder: Path, scratch: Path, rng: random.Random) -> list[str]:
    kind = rng.choice(["deform", "check"])
    args = [kind, "--batch", str(folder)]
    if kind == "deform":
        target = rng.choice([scratch / "out", folder, folder / "new", folder / "mesh.ply"])
        args += ["-o", str(target)] + (["--screenshot"] if rng.random() < 0.5 else [])
    elif rng.random() < 0.5:
        args += ["--diff-dir", str(rng.choice([folder, scratch / "diffs"]))]
    engine = rng.random()
    if engine < 0.45:
        address = rng.choice(BAD_ADDRESSES)
        if rng.random() < 0.3:
            address = mutate(address.encode(), ".txt", rng).decode("utf-8", "replace")
        args += ["--scheduler", address.replace("\0", "")]
    elif engine < 0.6:
        args += ["--engine", "threads", "--jobs", "1"]
    else:
        args += ["--jobs", "1"]
    if rng.random() < 0.3:
        args += ["--timeout", rng.choice(["0", "-1", "nan", "1e308", "0.001", "30"])]
    if rng.random() < 0.1:
        args += ["--jobs", rng.choice(["0", "-3", "99999999999", "x"])]
    return args


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


def run_batch_case(folder: Path, scratch: Path, args: list[str], timeout: float) -> str | None:
    """One batch run; None when it ended as the rules say, else the finding's kind: an exit
    status other than 0/1/2, a traceback or any stderr line that is neither progress nor one
    ``edgedeform: error:`` / ``warning:`` line, a run past ``timeout`` s, an input changed or
    a temporary file left behind."""
    before = _snapshot(folder)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    try:
        done = subprocess.run([sys.executable, "-m", "edgedeform.app.cli", *args],
                              capture_output=True, text=True, errors="replace", env=env,
                              timeout=timeout, cwd=scratch, start_new_session=True)  # fmt: skip
    except subprocess.TimeoutExpired:
        return "batch hang"
    if done.returncode < 0:
        return f"batch crash {signal.Signals(-done.returncode).name}"
    if done.returncode not in (0, 1, 2):
        return f"batch exit {done.returncode}"
    lines = [line for line in done.stderr.splitlines()
             if line.strip() and not PROGRESS.match(line)]  # fmt: skip
    if "Traceback" in done.stderr or any(
            not line.startswith(("edgedeform: error: ", "edgedeform: warning: "))
            for line in lines):  # fmt: skip
        return "batch stderr: " + next((line for line in reversed(lines)), "?")[:60]
    if sum(line.startswith("edgedeform: error: ") for line in lines) > 1:
        return "batch multi-line error"
    after = _snapshot(folder)
    if any(after.get(name) != data for name, data in before.items()):
        return "batch changed an input"
    if any(p.name.startswith(".edgedeform") for p in [*folder.rglob("*"), *scratch.rglob("*")]):
        return "batch left a temporary file"
    return None


def batch_campaign(args, scratch: Path) -> dict[str, str]:
    """``args.batches`` whole batches of random folders and options; findings saved as
    ``OUT/batch-<signature>.json`` (the command and every file of the folder, hex)."""
    rng = random.Random(args.seed)
    seen: dict[str, str] = {}
    for number in range(args.batches):
        work = scratch / f"batch{number}"
        work.mkdir()
        folder = work / "cases"
        _batch_folder(folder, rng)
        command = _batch_command(folder, work, rng)
        files = {name: data.hex() for name, data in _snapshot(folder).items()}
        finding = run_batch_case(folder, work, command, args.batch_timeout)
        print(f"fuzz: batch {number + 1}/{args.batches}: {finding or 'ok'}", flush=True)
        if finding:
            signature = hashlib.sha1(finding.encode()).hexdigest()[:10]
            if signature not in seen:
                seen[signature] = finding
                (args.out / f"batch-{signature}.json").write_text(json.dumps(
                    {"finding": finding, "command": command, "files": files}, indent=1))
        shutil.rmtree(work, ignore_errors=True)
    return seen


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=float(os.environ.get("FUZZ_SECONDS", 60)))
    parser.add_argument("--out", type=Path, default=REPO / "fuzz-out")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--inputs", type=int, default=int(os.environ.get("FUZZ_INPUTS", 0)),
                        help="stop after this many inputs (0: run for --seconds)")
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds an input may take")
    parser.add_argument("--cli-every", type=int, default=2000, help="also run the CLI on every "
                        "N-th input (0: never)")  # fmt: skip
    parser.add_argument("--output-every", type=int, default=10, help="also write every N-th "
                        "input that reads into every output format and read it back (0: never)")
    parser.add_argument("--native-weight", type=float, default=0.005,
                        help="relative weight of the .vtk/.vtp seeds (each read is a process)")
    parser.add_argument("--batches", type=int, default=0,
                        help="then run this many whole batches (deform/check --batch) of random "
                        "folders and options")  # fmt: skip
    parser.add_argument("--batch-timeout", type=float, default=300.0,
                        help="seconds a batch may take before it counts as a hang")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    # The worker writes every input to a file: in memory (/dev/shm) where there is one.
    shm = Path("/dev/shm")
    scratch = Path(tempfile.mkdtemp(prefix="edgedeform-fuzz-",
                                    dir=shm if shm.is_dir() and os.access(shm, os.W_OK) else None))
    signal.signal(signal.SIGTERM, lambda number, frame: sys.exit(143))  # clean up on SIGTERM
    try:
        status = _campaign(args, scratch) if args.seconds > 0 else 0
        if args.batches:
            batches = batch_campaign(args, scratch)
            summary = json.loads((args.out / "summary.json").read_text()) if (
                args.out / "summary.json").is_file() else {}  # fmt: skip
            summary.update(batches=args.batches, batch_findings=sorted(batches.values()))
            (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
            print(f"fuzz: {args.batches} batches, {len(batches)} findings", flush=True)
            status = max(status, 1 if batches else 0)
        return status
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _summary(args, total, cli_runs, seen, started, restarts, formats, final=False) -> float:
    """Write OUT/summary.json (every 30 s while running, and at the end); the elapsed time."""
    elapsed = time.monotonic() - started
    summary = {"inputs": total, "per_format": dict(sorted(formats.items())),
               "cli_runs": cli_runs, "findings": len(seen), "kinds": sorted(seen.values()),
               "seconds": round(elapsed, 1), "worker_restarts": restarts, "seed": args.seed,
               "finished": final}  # fmt: skip
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return elapsed


def _campaign(args, scratch: Path) -> int:
    weights = {".vtk": args.native_weight, ".vtp": args.native_weight}
    started = time.monotonic()
    deadline = started + args.seconds
    total, restarts, seen, cli_runs = 0, 0, {}, 0
    formats: dict[str, int] = {}
    last_summary = time.monotonic()
    seed = args.seed
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for kind, what in _special_cli(scratch, args.timeout * 3).items():
        _save(args.out, kind, ".json", json.dumps({"special": what}).encode(), seen)
    cli_runs += len(SPECIAL_KINDS) + 3
    while time.monotonic() < deadline:
        child = subprocess.Popen(
            [sys.executable, __file__, "--worker", str(scratch), str(seed), str(args.timeout),
             json.dumps(weights), str(args.output_every)], stdout=subprocess.PIPE, env=env,
        )  # fmt: skip
        seed += 1
        done_formats = dict(formats)
        last_beat = time.monotonic()
        since_count = 0
        killed_stuck = False
        try:
            buffer = b""
            while time.monotonic() < deadline and child.poll() is None:
                ready, _, _ = select.select([child.stdout], [], [], 0.05)
                if ready:
                    buffer += os.read(child.stdout.fileno(), 1 << 20)
                *lines, buffer = buffer.split(b"\n")
                for line in lines:
                    message = json.loads(line)
                    if "count" in message:
                        total += message["count"] - since_count
                        if args.inputs and total >= args.inputs:
                            deadline = time.monotonic()
                        since_count = message["count"]
                        for suffix, n in message["formats"].items():
                            formats[suffix] = done_formats.get(suffix, 0) + n
                        last_beat = time.monotonic()
                        if time.monotonic() - last_summary > 30:
                            last_summary = time.monotonic()
                            _summary(args, total, cli_runs, seen, started, restarts, formats)
                        if (args.cli_every and total // args.cli_every > cli_runs
                                and time.monotonic() < deadline):  # fmt: skip
                            cli_runs += 1
                            current = next(scratch.glob("current.*"), None)
                            if current is not None:
                                copy = scratch / f"cli_input{ending(current)}"
                                copy.write_bytes(current.read_bytes())
                                finding = _cli(copy, scratch, args.timeout * 3)
                                if finding:
                                    _save(args.out, finding, ending(copy), copy.read_bytes(),
                                          seen)  # fmt: skip
                    else:
                        _save(args.out, message["finding"], message["suffix"],
                              bytes.fromhex(message["data"]), seen)  # fmt: skip
                if time.monotonic() - last_beat > args.timeout * 10:
                    child.kill()  # stuck past the in-process alarm: a hang in native code
                    killed_stuck = True
        except BaseException:
            child.kill()
            raise
        if child.poll() is None:
            child.kill()
            child.wait()
        elif child.returncode != 0:
            restarts += 1
            current = next(scratch.glob("current.*"), None)
            kind = (f"crash {signal.Signals(-child.returncode).name}" if child.returncode < 0
                    else f"worker exit {child.returncode}")  # fmt: skip
            kind = "hang (native)" if killed_stuck else kind
            if current is not None:
                _save(args.out, kind, ending(current), current.read_bytes(), seen)
    elapsed = _summary(args, total, cli_runs, seen, started, restarts, formats, final=True)
    print(f"fuzz: {total} mutated inputs, {cli_runs} CLI runs, {len(seen)} findings "
          f"in {elapsed:.0f} s", flush=True)
    return 1 if seen else 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        sys.path.insert(0, str(REPO))
        worker(Path(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), json.loads(sys.argv[5]),
               int(sys.argv[6]) if len(sys.argv) > 6 else 0)
    else:
        raise SystemExit(main())
