"""The import graph of delay_env, estimators and logging_tools has no cycle: neither among the
imports a module runs when it is imported, nor once the imports deferred into functions (the
lazy ones) are counted too.

``python tests/test_import_graph.py`` prints the graph's size and every cycle found.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("delay_env", "estimators", "logging_tools")


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the packages (``pkg/__init__.py`` is ``pkg``)."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _target(node: ast.ImportFrom, here: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = here.split(".") if is_package else here.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def import_graph(deferred: bool) -> dict[str, set[str]]:
    """Module -> the project's modules it imports: at import time only, or (`deferred`) also
    inside functions. ``from pkg import name`` counts as ``pkg.name`` when that is a module."""
    modules = _modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        nodes = ast.walk(tree) if deferred else _import_time_nodes(tree)
        for node in nodes:
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _target(node, name, is_package)
                targets = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                    for a in node.names
                ]
            else:
                continue
            graph[name].update(t for t in targets if t in modules and t != name)
    return graph


def _import_time_nodes(tree: ast.Module):
    """The statements run when the module is imported: its body, and inside its ``if`` and
    ``try`` blocks (not functions, and not ``if TYPE_CHECKING:``)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.If):
            if not (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"):
                stack += node.body + node.orelse
        elif isinstance(node, ast.Try):
            stack += node.body + node.orelse + node.finalbody
            for handler in node.handlers:
                stack += handler.body


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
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

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_cycle_at_import_time():
    assert cycles(import_graph(deferred=False)) == []


def test_no_cycle_with_the_deferred_imports():
    assert cycles(import_graph(deferred=True)) == []


if __name__ == "__main__":
    for deferred in (False, True):
        graph = import_graph(deferred)
        edges = sum(len(v) for v in graph.values())
        what = "with deferred imports" if deferred else "at import time"
        found = cycles(graph)
        print(f"{what}: {len(graph)} modules, {edges} edges, {len(found)} cycles")
        for component in found:
            print("  cycle:", " <-> ".join(component))
