"""The import structure of the installed namespace: no module-level import cycle, and the JAX
trainer without the torch stack.

The graph is built from the source with :mod:`ast`, in the installed layout (the
``package-dir`` mapping of pyproject.toml: agents/ is ``uuv_marl.agents``, ...). An edge is a
module-level import of another module of the namespace: imports inside functions run when
called (the optional, heavy dependencies live there), and those under ``if TYPE_CHECKING:``
never run.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parents[1]


def package_dirs() -> dict[str, Path]:
    """{package name: its folder} of pyproject.toml's ``tool.setuptools.package-dir``."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    mapping = data["tool"]["setuptools"]["package-dir"]
    return {name: ROOT / folder for name, folder in mapping.items()}


def modules() -> dict[str, Path]:
    """{dotted module name: file} of every module of the installed namespace."""
    out: dict[str, Path] = {}
    for package, folder in package_dirs().items():
        for path in sorted(folder.rglob("*.py")):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((package, *parts))] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_run(tree: ast.Module, functions: bool = False
                ) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements that run when the module is imported: at module level, in
    module-level ``if`` / ``try`` / ``with`` blocks and class bodies; not under ``if
    TYPE_CHECKING:``; those in functions (run when called) with ``functions``."""
    todo: list[ast.stmt] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                todo += node.body
            todo += node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody
            for handler in node.handlers:
                todo += handler.body
        elif isinstance(node, (ast.With, ast.ClassDef)):
            todo += node.body
        elif functions and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            todo += node.body
        elif isinstance(node, (ast.For, ast.While)):
            todo += node.body + node.orelse


def module_level_imports(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    return imports_run(tree)


def all_imports(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    """Those that run at import time or inside a function when called."""
    return imports_run(tree, functions=True)


def import_graph(imports: Callable[[ast.Module], Iterator[ast.Import | ast.ImportFrom]]
                 = module_level_imports) -> dict[str, set[str]]:
    """{module: the namespace modules it imports} (``imports``: which statements count; at
    module level by default)."""
    mods = modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[:len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                # ``from pkg import mod`` imports the module pkg.mod, else a name of pkg
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                         for a in node.names]
            for target in names:
                while target and target not in mods:  # ``import a.b.c`` of a non-module c
                    target = target.rpartition(".")[0]
                if target and target != name:
                    targets.add(target)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_the_layout() -> None:
    graph = import_graph()
    assert "uuv_marl.agents.jax_train" in graph and "uuv_marl.scripts.bench" in graph
    assert "uuv_marl.baselines.controllers" in graph
    assert "uuv_marl.agents.runs" in graph["uuv_marl.agents.jax_train"]
    assert "uuv_marl.agents.train" not in graph["uuv_marl.agents.jax_train"]
    # a function-level import is no edge: evaluate loads the JAX policy only when asked
    assert "uuv_marl.agents.jax_policy" not in graph["uuv_marl.agents.evaluate"]


def test_a_cycle_is_found() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_level_import_cycle() -> None:
    found = cycles(import_graph())
    assert found == [], "module-level import cycles: " + "; ".join(" <-> ".join(c)
                                                                  for c in found)


def test_the_trainers_do_not_import_each_other_even_lazily() -> None:
    """Counting the imports inside functions too, no cycle runs through agents/ or scripts/
    (the evaluation does not reach back into a trainer)."""
    layer = ("uuv_marl.agents.", "uuv_marl.scripts.")
    found = [c for c in cycles(import_graph(all_imports)) if any(m.startswith(layer) for m in c)]
    assert found == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_jax_trainer_imports_neither_torch_nor_sb3() -> None:
    code = ("import sys, uuv_marl.agents.jax_train; "
            "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
