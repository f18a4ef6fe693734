"""The built-in estimators and scenarios, read from their files without importing them.

Importing an estimator module compiles nothing but does import numba (its kernels are
decorated at import), which costs a second or more: ``delay-id --help`` and ``delay-id list``
read the names and first docstring lines from the source text instead. The registry
(`estimators.base.available`) stays the authority: ``tests/estimators/test_cli_startup.py``
checks that both agree. The built-in scenarios are read from the TOML files `delay_env` ships
(`delay_env.list_builtin_scenarios` is the authority; importing `delay_env` imports gymnasium
and numpy, a quarter of a second), also checked there.
"""

from __future__ import annotations

import functools
import importlib.util
import re
import tomllib
from pathlib import Path

__all__ = ["builtin_estimators", "builtin_scenarios", "estimator_names"]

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


#: a registered class: its decorator line, its ``class`` line and its body (up to the next line
#: that is not indented)
_REGISTERED = re.compile(r"^@register[ \t]*\n(class \w+.*?)(?=^\S)", re.MULTILINE | re.DOTALL)
_DOC = re.compile(r'^class [^\n]*:[ \t]*\n[ \t]+(?:r?"""|\'\'\')[ \t]*(.*?)[ \t]*$', re.MULTILINE)
_NAME = re.compile(r'^    name = "([^"]+)"', re.MULTILINE)


def _registered(source: str):
    """(name, summary) of every class decorated with ``@register`` that sets ``name = "..."``
    (a scan of the text: parsing every file with `ast` took a tenth of a second)."""
    for match in _REGISTERED.finditer(source + "\n#"):
        body = match.group(1)
        name = _NAME.search(body)
        if name is None:
            continue
        doc = _DOC.match(body)
        summary = doc.group(1) if doc else ""
        yield name.group(1), summary.removesuffix('"""').removesuffix("'''").rstrip()


@functools.cache
def builtin_estimators() -> dict[str, str]:
    """Name -> first line of the class docstring, of every built-in estimator, sorted by name."""
    found: dict[str, str] = {}
    for module in BUILTIN_MODULES:
        for path in _source_files(module):
            found.update(_registered(path.read_text(encoding="utf-8")))
    return dict(sorted(found.items()))


def estimator_names() -> list[str]:
    """The built-in estimators' names, sorted (as `estimators.available` lists them)."""
    return list(builtin_estimators())


@functools.cache
def builtin_scenarios() -> dict[str, tuple[tuple[str, ...], str]]:
    """Name -> (unknowns in file order, description) of every scenario shipped with `delay_env`,
    sorted by name: the files of its ``scenarios`` folder, found without importing it."""
    spec = importlib.util.find_spec("delay_env")
    if spec is None or not spec.submodule_search_locations:
        return {}
    folder = Path(next(iter(spec.submodule_search_locations))) / "scenarios"
    found = {}
    for path in sorted(folder.glob("*.toml")):
        with path.open("rb") as stream:
            data = tomllib.load(stream)
        unknowns = tuple(data.get("unknown", {}))
        found[path.stem] = (unknowns, str(data.get("description", "")))
    return found
