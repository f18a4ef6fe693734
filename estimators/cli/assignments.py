"""The command line's ``key=value`` assignments (``--set``, ``--guess``, ``--grid``) and the
``--columns`` list: text to data, never evaluated as code."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .usage import UsageError

__all__ = ["assignment_pairs", "parse_assignments", "parse_columns", "parse_value"]


def parse_value(text: str) -> Any:
    """A command-line value as data (never evaluated as code): a number, true/false/none, a
    comma-separated list of numbers, or else the string itself."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    if "," in text:
        return [parse_value(part) for part in text.split(",")]
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def assignment_pairs(items: Sequence[str] | None, flag: str) -> list[tuple[str, str]]:
    """``["key=value", ...]`` to ``[(key, value text), ...]`` in order; a malformed item is a
    `UsageError` naming `flag` and the item."""
    out = []
    for item in items or []:
        if "=" not in item:
            raise UsageError(f"{flag} {item!r}: expected key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise UsageError(f"{flag} {item!r}: empty key")
        out.append((key, value))
    return out


def parse_assignments(items: Sequence[str] | None, flag: str) -> dict[str, Any]:
    """``["key=value", ...]`` to a dict of parsed values (`parse_value`); a malformed item is a
    `UsageError` naming it."""
    return {key: parse_value(value) for key, value in assignment_pairs(items, flag)}


def parse_columns(text: str | None) -> dict[str, str]:
    """``"t=TimeStamp,x0=temperature"`` to ``{"t": "TimeStamp", "x0": "temperature"}`` (the
    file's names are kept as text); a malformed item is a `UsageError` naming it."""
    out: dict[str, str] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        role, sep, name = item.partition("=")
        if not sep or not role.strip() or not name.strip():
            raise UsageError(f"--columns {item!r}: expected role=column (e.g. t=TimeStamp)")
        out[role.strip()] = name.strip()
    return out
