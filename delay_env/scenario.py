"""Load a scenario: from a built-in name, a TOML file or a parsed dict, checked in full.

A scenario is one TOML file that says everything about one identification task; its format,
defaults and rules are ``docs/scenarios.md``. `load_scenario` reads a built-in name, a path or an
already-parsed dict, checks all of it (`ScenarioParser`) and returns an immutable `Scenario`
(``scenario_types.py``); a bad file raises `ScenarioError`, one line naming the file, the table
and the key, and nothing else. `scenario_to_dict` (``scenario_writer.py``) writes a `Scenario`
back:

>>> from delay_env.scenario import load_scenario, scenario_to_dict
>>> s = load_scenario("example1")
>>> s.states, s.inputs, s.unknown_names
(1, 0, ('h',))
>>> load_scenario(scenario_to_dict(s)) == s
True

Before the TOML parser sees a file, it must be a regular file of at most `MAX_FILE_BYTES` with
arrays nested at most `MAX_DEPTH` deep (a deeper file would exhaust the parser's stack).
"""

from __future__ import annotations

import functools
import os
import stat
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from .scenario_errors import ScenarioError, ScenarioWarning
from .scenario_parser import ScenarioParser
from .scenario_types import Scenario
from .scenario_values import BUILTIN_PREFIX
from .scenario_writer import scenario_to_dict

__all__ = [
    "ScenarioError",
    "ScenarioWarning",
    "list_builtin_scenarios",
    "load_scenario",
    "scenario_to_dict",
]

#: a scenario file larger than this is refused unread
MAX_FILE_BYTES = 16 << 20
#: arrays nested deeper than this are refused (a matrix is 2 deep)
MAX_DEPTH = 32


# -- public API ------------------------------------------------------------------------------


def list_builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted (``example1`` ...)."""
    folder = resources.files(__package__).joinpath("scenarios")
    return sorted(f.name[: -len(".toml")] for f in folder.iterdir() if f.name.endswith(".toml"))


def load_scenario(scenario: str | os.PathLike | Mapping[str, Any] | Scenario) -> Scenario:
    """Read, validate and build a scenario.

    Parameters
    ----------
    scenario : str, os.PathLike, Mapping or Scenario
        A built-in name (``"example1"`` or ``"builtin:example1"``), the path of a TOML file,
        a dict with the file's structure, or a `Scenario` (returned as is).

    Returns
    -------
    Scenario
        Validated and immutable; `Scenario.initial` is always set.

    Raises
    ------
    ScenarioError
        For anything wrong with the scenario, the file or the name; the message names the
        source, the table and the key.
    TypeError
        When `scenario` is none of the accepted types.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, Mapping):
        return ScenarioParser("<dict>").scenario(scenario)
    if isinstance(scenario, str):
        name = scenario.removeprefix(BUILTIN_PREFIX)
        builtins = list_builtin_scenarios()
        if name in builtins:
            return _load_builtin(name)
        if scenario.startswith(BUILTIN_PREFIX) or not _looks_like_path(scenario):
            raise ScenarioError(
                scenario,
                "",
                f"no built-in scenario of that name (built-ins: {', '.join(builtins)})",
            )
        return _load_file(scenario)
    if isinstance(scenario, os.PathLike):
        return _load_file(os.fspath(scenario))
    raise TypeError(
        "load_scenario expects a built-in name, a path, a dict or a Scenario, "
        f"got {type(scenario).__name__}"
    )


# -- sources -----------------------------------------------------------------------------------


def _looks_like_path(text: str) -> bool:
    return text.endswith(".toml") or "/" in text or os.sep in text or Path(text).exists()


@functools.cache
def _load_builtin(name: str) -> Scenario:
    origin = BUILTIN_PREFIX + name
    text = (
        resources.files(__package__)
        .joinpath("scenarios")
        .joinpath(f"{name}.toml")
        .read_text(encoding="utf-8")
    )
    return _parse_text(text, origin)


def _file_kind(mode: int) -> str:
    for test, kind in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "not a file"


def _load_file(path: str) -> Scenario:
    # what is not a regular file is refused before it is opened (a FIFO would block, a
    # device never end), and so is a file larger than MAX_FILE_BYTES
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(path, "", "no such file") from None
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read the file ({exc.strerror or exc})") from None
    except ValueError:  # a NUL character in the path
        raise ScenarioError(path, "", "not a valid path") from None
    if stat.S_ISDIR(info.st_mode):
        raise ScenarioError(path, "", "is a directory, not a scenario file")
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError(path, "", f"not a regular file ({_file_kind(info.st_mode)})")
    if info.st_size > MAX_FILE_BYTES:
        raise ScenarioError(
            path,
            "",
            f"{info.st_size} bytes is more than the "
            f"{MAX_FILE_BYTES >> 20} MiB a scenario file may have",
        )
    try:
        with open(path, "rb") as stream:
            raw = stream.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read the file ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(
            path, "", f"is more than the {MAX_FILE_BYTES >> 20} MiB a scenario file may have"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "", f"not UTF-8 text (byte {exc.start})") from None
    return _parse_text(text, path)


def _parse_text(text: str, origin: str) -> Scenario:
    too_deep = _deep_nesting(text)
    if too_deep is not None:
        line, key = too_deep
        raise ScenarioError(
            origin,
            key,
            f"arrays nested more than {MAX_DEPTH} deep "
            f"(line {line}); no key of a scenario takes that",
        )
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer too long to convert
        raise ScenarioError(origin, "", f"invalid TOML: {exc}") from None
    except RecursionError:  # nesting the scan above did not see (inline tables)
        raise ScenarioError(origin, "", "values nested too deep to read") from None
    return ScenarioParser(origin).scenario(data, text)


def _deep_nesting(text: str) -> tuple[int, str] | None:
    """(line, key) where arrays open more than MAX_DEPTH deep, or None: found before the TOML
    parser, which would recurse once per level. Strings and comments are skipped."""
    depth, line, key, start = 0, 1, "", 0
    i, size = 0, len(text)
    while i < size:
        c = text[i]
        if c == "\n":
            line += 1
            if depth == 0:
                start = i + 1
        elif c == "#":
            while i < size and text[i] != "\n":
                i += 1
            continue
        elif c in "\"'":
            quote = text[i : i + 3] if text[i : i + 3] in ('"""', "'''") else c
            i += len(quote)
            while i < size and not text.startswith(quote, i):
                if text[i] == "\\" and quote[0] == '"':
                    i += 1
                elif text[i] == "\n":
                    line += 1
                i += 1
            i += len(quote)
            continue
        elif c == "=" and depth == 0:
            key = text[start:i].strip()
        elif c == "[":
            depth += 1
            if depth > MAX_DEPTH:
                return line, key
        elif c == "]":
            depth = max(depth - 1, 0)
        i += 1
    return None


# -- validation ----------------------------------------------------------------------------
