"""Typed values of a parsed TOML table, checked one by one: each failure is one `ScenarioError`.

`ValueReader` knows numbers, integers, sizes, strings, arrays, vectors and increasing sequences,
and how to name the key that holds them (``terms[1].A``); `ScenarioParser` builds on it.
"""

from __future__ import annotations

import difflib
import math
import numbers
import re
from collections.abc import Mapping
from typing import Any, NoReturn

from .scenario_errors import ScenarioError

#: How a built-in scenario's source is named (``builtin:example1``).
BUILTIN_PREFIX = "builtin:"
#: A name of a parameter or a kernel.
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: Most steps of dt a run or a span of history may take.
MAX_STEPS = 10**9
#: Largest count: states, inputs, smooth_random components, kernel grid points.
MAX_SIZE = 10_000


def join_key(where: str, key: Any) -> str:
    if not isinstance(key, str):
        return f"{where}[{key!r}]" if where else repr(key)
    if not IDENTIFIER.fullmatch(key):
        key = repr(key)
    return f"{where}.{key}" if where else key


def shown(value: Any) -> str:
    """A value for an error message: short, and never more than one line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "a table"
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        return "a very large integer"
    return text if len(text) <= 60 else text[:57] + "..."


def is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_array(value: Any) -> bool:
    return isinstance(value, (list, tuple))


class ValueReader:
    """Reads typed values out of the tables of one source; every check raises `ScenarioError`."""

    def __init__(self, source: str):
        self.source = source
        self.dt = 1.0  # the scenario's step once known (for `history`)

    def fail(self, where: str, reason: str) -> NoReturn:
        raise ScenarioError(self.source, where, reason)

    def table(
        self, value: Any, where: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()
    ) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(where, f"expected a table, got {shown(value)}")
        for key in value:
            if key not in allowed:
                hint = ""
                if isinstance(key, str):
                    close = difflib.get_close_matches(key, allowed, n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else ""
                self.fail(
                    join_key(where, key), f"unknown key{hint} (allowed: {', '.join(allowed)})"
                )
        for key in required:
            if key not in value:
                self.fail(join_key(where, key), "required key is missing")
        return value

    def number(
        self,
        value: Any,
        where: str,
        *,
        at_least: float | None = None,
        above: float | None = None,
        what: str = "a number",
    ) -> float:
        if not is_number(value):
            self.fail(where, f"expected {what}, got {shown(value)}")
        try:
            x = float(value)
        except (OverflowError, ValueError, TypeError):
            self.fail(where, f"{shown(value)} is not a finite number")
        if not math.isfinite(x):
            self.fail(where, f"{shown(value)} is not a finite number")
        if at_least is not None and x < at_least:
            self.fail(where, f"{shown(value)} is below {shown(at_least)} (expected {what})")
        if above is not None and not x > above:
            self.fail(
                where,
                f"{shown(value)} must be greater than {shown(above)} (expected {what})",
            )
        return x

    def integer(self, value: Any, where: str, *, at_least: int, what: str) -> int:
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            self.fail(where, f"expected {what}, got {shown(value)}")
        if value < at_least:
            self.fail(where, f"{shown(value)} is below {at_least} (expected {what})")
        return int(value)

    def size(self, value: Any, where: str, *, at_least: int) -> int:
        """A count (states, inputs, components, grid points): an integer, at most `MAX_SIZE`."""
        what = f"an integer from {at_least} to {MAX_SIZE}"
        count = self.integer(value, where, at_least=at_least, what=what)
        if count > MAX_SIZE:
            self.fail(where, f"{shown(value)} is above {MAX_SIZE} (expected {what})")
        return count

    def history(self, where: str, seconds: float) -> None:
        """Refuse a delay whose history could not be held: more than `MAX_STEPS` steps of dt."""
        if seconds / self.dt > MAX_STEPS:
            self.fail(
                where,
                f"{shown(seconds)} s of history is more than {MAX_STEPS:.0e} steps of dt",
            )

    def string(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            self.fail(where, f"expected a string, got {shown(value)}")
        return value

    def array(self, value: Any, where: str, what: str) -> list | tuple:
        if not is_array(value):
            self.fail(where, f"expected {what}, got {shown(value)}")
        return value

    def vector(
        self, value: Any, where: str, length: int, label: str, *, at_least: float | None = None
    ) -> tuple[float, ...]:
        items = self.array(value, where, f"a list of {length} numbers ({label})")
        if len(items) != length:
            self.fail(where, f"has {len(items)} entries, expected {length} ({label})")
        return tuple(
            self.number(v, f"{where}[{j}]", at_least=at_least) for j, v in enumerate(items)
        )

    def increasing(self, value: Any, where: str, label: str) -> tuple[float, ...]:
        items = self.array(value, where, f"a list of numbers ({label})")
        if not items:
            self.fail(where, f"is empty (expected at least one {label})")
        xs = tuple(self.number(v, f"{where}[{j}]") for j, v in enumerate(items))
        for j in range(1, len(xs)):
            if not xs[j] > xs[j - 1]:
                self.fail(
                    where,
                    f"must be strictly increasing: entry {j} ({shown(xs[j])}) "
                    f"is not above entry {j - 1} ({shown(xs[j - 1])})",
                )
        return xs
