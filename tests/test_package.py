"""The installable package: a wheel built from this tree holds ``edgedeform`` and nothing else
at the top, and works in a fresh virtual environment outside the repository."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import venv
import zipfile
from pathlib import Path

import pytest
from edgedeform.app.paths import REPO

# Only what the wheel is built from: the working files, not the caches and outputs beside them.
_NOT_SOURCES = shutil.ignore_patterns(
    ".git", ".venv", ".cache", "out", "build", "dist", "*.egg-info", "__pycache__", "*.pyc",
    ".pytest_cache", ".ruff_cache", ".hypothesis", "fuzz-out", "baselines",
)  # fmt: skip


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel of a copy of the repository (the build's ``build/`` stays out of the tree)."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"
    shutil.copytree(REPO, source, ignore=_NOT_SOURCES)
    # No build isolation: the build back-end (setuptools, wheel; ``.[dev]``) is installed, and
    # the test must not need a package index.
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(root / "dist"), str(source)],
        check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    (built,) = (root / "dist").glob("edgedeform-*.whl")
    return built


def test_the_wheel_holds_one_top_level_package(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        top_level = archive.read(next(n for n in names if n.endswith(".dist-info/top_level.txt")))
    tops = {name.split("/")[0] for name in names}
    info = {t for t in tops if t.endswith(".dist-info")}
    assert tops - info == {"edgedeform"}
    assert top_level.decode().split() == ["edgedeform"]
    # The sample meshes ship with it (``edgedeform demo``), and no test or tool does.
    assert {"edgedeform/sample_meshes/bar.ply", "edgedeform/core/deformer.py",
            "edgedeform/app/cli.py"} <= set(names)  # fmt: skip
    assert not any(n.startswith(("edgedeform/tests/", "edgedeform/tools/")) for n in names)


@pytest.fixture(scope="module")
def fresh_env(wheel, tmp_path_factory) -> Path:
    """A new virtual environment with the wheel installed; the dependencies are this
    interpreter's (a ``.pth`` line per site folder), so no package index is needed. Their
    folders hold no ``edgedeform`` (an editable install is a finder that only a processed
    ``.pth`` starts), so what is imported is the wheel's."""
    env = tmp_path_factory.mktemp("venv") / "env"
    venv.EnvBuilder(with_pip=False).create(env)
    python = env / "bin" / "python"
    purelib = Path(
        subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                       check=True, capture_output=True, text=True).stdout.strip()
    )  # fmt: skip
    site_dirs = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    site_dirs.append(sysconfig.get_path("purelib"))
    (purelib / "_dependencies.pth").write_text(
        "\n".join(dict.fromkeys(str(Path(p).resolve()) for p in site_dirs)) + "\n"
    )
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
         "--no-index", "-q", str(wheel)],
        check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    return env


def _run(env: Path, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """Run a command of the fresh environment, outside the repository, with no PYTHONPATH."""
    environment = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    environment["NUMBA_CACHE_DIR"] = str(cwd / "numba-cache")
    return subprocess.run(args, cwd=cwd, env=environment, capture_output=True, text=True,
                          timeout=600)  # fmt: skip


@pytest.mark.slow
def test_installed_wheel_imports_edgedeform_only(fresh_env, tmp_path):
    python = str(fresh_env / "bin" / "python")
    # A user's own folders named like ours do not shadow anything.
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "__init__.py").write_text("")
    found = _run(fresh_env, [python, "-c", textwrap.dedent("""
        import edgedeform, pathlib
        print(pathlib.Path(edgedeform.__file__).parent.parent.name, edgedeform.__version__)
        print(edgedeform.Deformer.__module__, edgedeform.deform.__module__)
    """)], tmp_path)  # fmt: skip
    assert found.returncode == 0, found.stderr
    assert found.stdout.split()[:2] == ["site-packages", "0.1.0"]
    assert found.stdout.split()[2:] == ["edgedeform.core.deformer", "edgedeform.core.api"]
    (tmp_path / "core" / "__init__.py").unlink()
    (tmp_path / "core").rmdir()
    for name in ("core", "app"):
        gone = _run(fresh_env, [python, "-c", f"import {name}"], tmp_path)
        assert gone.returncode == 1 and f"No module named '{name}'" in gone.stderr


@pytest.mark.slow
def test_the_readme_library_example_runs_from_the_wheel_on_a_new_mesh(fresh_env, tmp_path):
    from conftest import bumpy_sphere
    from edgedeform.core.output import write_mesh
    from test_readme import library_example_reach, readme_block

    language, text = readme_block("library")
    assert language == "python" and '"sample_meshes/bar.ply"' in text
    # A mesh the example was never written for: a long bumpy capsule, 2,562 points.
    capsule = bumpy_sphere(4, seed=7).scale((3.0, 1.0, 0.7), inplace=False)
    mesh = write_mesh(capsule, tmp_path / "capsule.ply")
    code = text.replace('"sample_meshes/bar.ply"', repr(str(mesh)))
    done = _run(fresh_env, [str(fresh_env / "bin" / "python"), "-c", code], tmp_path)
    assert done.returncode == 0, done.stderr
    assert library_example_reach(done.stdout) < 1e-3
    # Most of its handles are not key points: they are held and moved softly.
    import edgedeform
    import numpy as np

    d = edgedeform.Deformer(edgedeform.read_mesh(mesh), nodes=200)
    x = np.asarray(capsule.points)[:, 0]
    ends = np.flatnonzero((x < x.min() + 0.05 * np.ptp(x)) | (x > x.max() - 0.05 * np.ptp(x)))
    assert sum(not d.is_key_point(v) for v in ends) > 0.8 * len(ends) > 20


@pytest.mark.slow
def test_installed_wheel_runs_the_demo(fresh_env, tmp_path):
    done = _run(fresh_env, [str(fresh_env / "bin" / "edgedeform"), "demo"], tmp_path)
    assert done.returncode == 0, done.stderr
    for name in ("bar_session.json", "bar_deformed.ply", "bar_deformed.png"):
        assert (tmp_path / "out" / "demo" / name).stat().st_size > 0


# Python's own way to make a module absent: ``sys.modules[name] = None`` makes its import fail
# as if it were not installed (the real plain install, without the extras, in one process).
_WITHOUT = "import sys\nfor name in {names!r}: sys.modules[name] = None\n"


def _without(names: tuple[str, ...], code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _WITHOUT.format(names=names) + textwrap.dedent(code)],
        cwd=cwd, capture_output=True, text=True, timeout=600,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("blocked", "argv", "extra"),
    [
        (("PySide6",), ["gui"], "gui"),
        (("pyvistaqt",), ["gui", "mesh.ply"], "gui"),
        (("distributed",), ["deform", "--batch", "cases", "-o", "out"], "batch"),
        (("distributed",), ["check", "--batch", "cases"], "batch"),
    ],
)
def test_a_missing_extra_is_one_line_naming_it(tmp_path, blocked, argv, extra):
    (tmp_path / "cases").mkdir()
    done = _without(blocked, f"""
        from edgedeform.app.cli import main
        sys.exit(main({argv!r}))
    """, tmp_path)  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith("edgedeform: error: ")
    assert f"pip install 'edgedeform[{extra}]'" in done.stderr
    assert blocked[0] in done.stderr


@pytest.mark.slow
def test_scripting_and_the_demo_need_no_extra(tmp_path):
    done = _without(("PySide6", "pyvistaqt", "dask", "distributed"), """
        import edgedeform
        from edgedeform.app.cli import main
        status = main(["demo"])
        assert not {"PySide6", "dask", "distributed"} & {
            m.split(".")[0] for m, v in sys.modules.items() if v is not None}
        sys.exit(status)
    """, tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out" / "demo" / "bar_deformed.png").stat().st_size > 0
