"""The examples in the docstrings (numpydoc "Examples" sections) run as written.

Every module of the installed package ``edgedeform`` is imported by its package name and its
doctests run (``doctest``'s own finder and runner): part of ``make test``, and a failure shows
the example, what it gave and what was expected.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import edgedeform
import pytest

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _modules() -> list[str]:
    names = ["edgedeform"]
    for info in pkgutil.walk_packages(edgedeform.__path__, "edgedeform."):
        names.append(info.name)
    return sorted(names)


def _with_examples() -> list[str]:
    """Modules whose source holds an example (reading the source imports nothing: the GUI's
    modules need Qt only when they have examples to run)."""
    found = []
    for name in _modules():
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin and spec.origin.endswith(".py"):
            with open(spec.origin, encoding="utf-8") as stream:
                if ">>> " in stream.read():
                    found.append(name)
    return found


MODULES = _with_examples()


def test_the_public_functions_have_examples():
    # The library's front door: each of these documents itself with a run example.
    assert {"edgedeform", "edgedeform.core.api", "edgedeform.core.deformer",
            "edgedeform.core.intake", "edgedeform.core.options"} <= set(MODULES)  # fmt: skip


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    tests = [t for t in finder.find(module, name) if t.examples]
    assert tests, f"{name} has no example that doctest finds"
    for test in tests:
        runner.run(test)
    failed, attempted = runner.summarize(verbose=False)
    assert failed == 0, f"{failed} of {attempted} examples of {name} failed"
