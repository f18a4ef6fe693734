"""The built-in estimators' names and summaries, read from their source files.

Importing an estimator module compiles nothing but does import numba (its kernels are
decorated at import), which costs a second or more: ``delay-id --help`` and ``delay-id list``
read the names and first docstring lines from the source instead. The registry
(`estimators.base.available`) stays the authority: ``tests/estimators/test_cli_startup.py``
checks that both agree.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
from pathlib import Path

__all__ = ["builtin_estimators", "estimator_names"]

#: the modules whose ``@register`` classes are the built-in estimators (as `estimators.base`)
BUILTIN_MODULES = ("estimators.sliding_mode", "estimators.baselines")


def _source_files(module: str) -> list[Path]:
    """The module's file, or every file of a package, without importing it."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return []
    origin = Path(spec.origin)
    if spec.submodule_search_locations:
        return sorted(origin.parent.glob("*.py"))
    return [origin]


def _registered(tree: ast.Module):
    """(name, summary) of every class decorated with ``register`` that sets ``name = "..."``."""
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        if not any(isinstance(d, ast.Name) and d.id == "register" for d in node.decorator_list):
            continue
        for stmt in node.body:
            if (
                isinstance(stmt, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "name" for t in stmt.targets)
                and isinstance(stmt.value, ast.Constant)
            ):
                doc = (ast.get_docstring(node, clean=False) or "").strip().splitlines()
                yield str(stmt.value.value), doc[0] if doc else ""


@functools.cache
def builtin_estimators() -> dict[str, str]:
    """Name -> first line of the class docstring, of every built-in estimator, sorted by name."""
    found: dict[str, str] = {}
    for module in BUILTIN_MODULES:
        for path in _source_files(module):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            found.update(_registered(tree))
    return dict(sorted(found.items()))


def estimator_names() -> list[str]:
    """The built-in estimators' names, sorted (as `estimators.available` lists them)."""
    return list(builtin_estimators())
