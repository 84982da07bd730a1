"""The alternative that tools/fuzz.py was measured against: atheris (coverage-guided libFuzzer).

    pip install atheris            # not a project dependency: only for this comparison
    python tools/fuzz_atheris.py --seconds 60 --out DIR

Each input's format is sniffed from its bytes (``ply`` -> PLY, ``solid``/binary -> STL, ``OFF``
-> OFF, ``{`` -> session, else OBJ) and run through the same target as tools/fuzz.py
(``read_mesh`` + ``prepare_mesh`` or ``load_session``); the corpus starts from
tests/fuzz_seeds. VTK/VTP are left out (each read is a process: too slow for libFuzzer).
Distinct findings (exception type and line) are written to ``DIR/atheris.json`` with the
number of inputs run; the run does not stop at the first one.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))


def sniff(data: bytes) -> str:
    head = data.lstrip()[:5].lower()
    if head.startswith(b"ply"):
        return ".ply"
    if head.startswith(b"{"):
        return ".json"
    if head.startswith(b"off") or b"OFF" in data[:20]:
        return ".off"
    if head.startswith(b"solid") or (len(data) >= 84 and b"\0" in data[:84]):
        return ".stl"
    return ".obj"


def main() -> int:
    import atheris

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=60)
    parser.add_argument("--out", type=Path, required=True)
    args, rest = parser.parse_known_args()
    args.out.mkdir(parents=True, exist_ok=True)
    import edgedeform.core.errors  # noqa: F401
    import numpy  # noqa: F401  (imported first: only edgedeform's modules are instrumented;
    import pyvista  # noqa: F401  instrumenting numpy and pyvista takes minutes)

    with atheris.instrument_imports(include=["edgedeform", "fuzz"]):
        import edgedeform.core.intake  # noqa: F401
        import edgedeform.core.session  # noqa: F401
        import fuzz  # the shared target, run_one
    scratch = Path(tempfile.mkdtemp(prefix="edgedeform-atheris-", dir="/dev/shm"))
    corpus = Path(tempfile.mkdtemp(prefix="edgedeform-atheris-corpus-"))
    for seed in (REPO / "tests" / "fuzz_seeds").iterdir():
        if seed.suffix not in (".vtk", ".vtp"):
            shutil.copy(seed, corpus / seed.name)
            if seed.suffix != ".json":
                shutil.copy(seed, scratch / seed.name)  # the mesh the session names
    findings: dict[str, int] = {}
    state = {"inputs": 0, "started": time.monotonic()}

    def one_input(data: bytes) -> None:
        state["inputs"] += 1
        path = scratch / f"current{sniff(data)}"
        path.write_bytes(data)
        finding = fuzz.run_one(path)
        if finding:
            if finding not in findings:
                shutil.copy(path, args.out / f"atheris-{len(findings)}{path.suffix}")
            findings[finding] = findings.get(finding, 0) + 1
        if state["inputs"] % 500 == 0:
            (args.out / "atheris.json").write_text(json.dumps(
                {"inputs": state["inputs"], "seconds": time.monotonic() - state["started"],
                 "findings": findings}, indent=2))  # fmt: skip

    atheris.Setup([sys.argv[0], f"-max_total_time={args.seconds}", "-max_len=20000",
                   str(corpus), *rest], one_input)  # fmt: skip
    try:
        atheris.Fuzz()
    finally:
        (args.out / "atheris.json").write_text(json.dumps(
            {"inputs": state["inputs"], "seconds": time.monotonic() - state["started"],
             "findings": findings}, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
