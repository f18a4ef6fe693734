"""The one-line errors of data files, and the words they are made of (cells, roles, sizes)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .errors import SourceError, one_line


class DataError(SourceError):
    """A data file that cannot be used, with a one-line message ``source: where: reason``.

    Parameters
    ----------
    source : str
        The file, as given.
    where : str
        The place in it (``"line 14, column x0"``, ``"columns"``), or ``""`` for the whole file.
    reason : str
        What is wrong.
    """


def quote_cell(cell: Any, limit: int = 40) -> str:
    text = one_line(cell).strip()
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def describe_role(role: str, name: str) -> str:
    return role if role == name else f"{name} ({role})"


def column_listing(names: Sequence[str], limit: int = 30) -> str:
    shown = ", ".join(names[:limit])
    more = f", ... ({len(names)} in all)" if len(names) > limit else ""
    return f"columns in the file: {shown}{more}" if names else "the file has no columns"


def format_size(size: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if size >= scale:
            return f"{size / scale:.1f} {unit}"
    return f"{size} bytes"


def format_cap(size: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if size >= scale and size % scale == 0:
            return f"{size // scale} {unit}"
    return f"{size} bytes"
