"""Layering: core/ imports no Qt nor the app layer, no import circle runs through core/, and no
module of core/ or app/ imports another module's private names."""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys

import edgedeform.core as core
from edgedeform.app.paths import REPO


def test_core_imports_no_gui_or_app_module():
    modules = [f"edgedeform.core.{m.name}" for m in pkgutil.iter_modules(core.__path__)]
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('PySide6', 'pyvistaqt', 'PyQt5', 'PyQt6') or m.startswith('edgedeform.app'))\n"
        "print(' '.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True
    )
    assert len(modules) >= 8
    assert result.stdout.strip() == ""


def _sources(*folders: str) -> dict[str, ast.Module]:
    """{dotted module name: its syntax tree} of every module under the folders."""
    trees = {}
    for folder in folders:
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            tree.is_package = path.name == "__init__.py"
            trees[".".join(("edgedeform", *parts))] = tree
    return trees


def _imports(name: str, tree: ast.Module) -> list[tuple[str, list[str], int]]:
    """(module, names imported from it, line) of every import statement of a module,
    at any depth (an import inside a function counts: it still ties the two modules)."""
    package = name if tree.is_package else name.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:  # relative: resolve against this module's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, module] if module else base)
            found.append((module, [alias.name for alias in node.names], node.lineno))
    return found


def test_no_module_imports_a_private_name_of_another():
    trees = _sources("core", "app")
    offences = []
    for name, tree in trees.items():
        imported = {}
        for module, names, line in _imports(name, tree):
            for item in names:
                if item.startswith("_") and not item.startswith("__"):
                    offences.append(f"{name}:{line} imports {item} from {module}")
                imported[item] = module
            if not names and module.startswith("edgedeform"):
                imported[module.rsplit(".", 1)[-1]] = module
        # ``module._name`` through an imported module counts as well.
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.attr.startswith("_") and not node.attr.startswith("__")
                    and imported.get(node.value.id, "").startswith("edgedeform")):  # fmt: skip
                offences.append(f"{name}:{node.lineno} uses {node.value.id}.{node.attr}")
    assert len(trees) > 60
    assert offences == []


def test_core_has_no_import_circle():
    trees = _sources("core")
    names = set(trees)
    graph = {name: set() for name in names}
    for name, tree in trees.items():
        for module, items, _ in _imports(name, tree):
            # ``from edgedeform.core.collapse import simplify`` ties to the package; ``from
            # edgedeform.core import options`` to the submodule.
            targets = [f"{module}.{item}" for item in items if f"{module}.{item}" in names]
            targets = targets or ([module] if module in names else [])
            graph[name].update(t for t in targets if t != name)
    # A package's __init__ re-exports its submodules: an edge into it is an edge into them, but
    # a submodule that imports its own package's siblings through it is not a circle unless a
    # sibling imports it back; Tarjan's strongly connected components over the module graph.
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert graph["edgedeform.core.graph"] >= {"edgedeform.core.sampling"}  # the test sees edges
    assert circles == []
