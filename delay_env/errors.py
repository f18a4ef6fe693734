"""The one-line errors of the files a user gives: ``source: where: reason``, each on one line."""

from __future__ import annotations

from typing import Any


def one_line(text: Any) -> str:
    """`text` with its line breaks (of any kind) turned into spaces."""
    return " ".join(part for part in str(text).splitlines() if part)


class SourceError(ValueError):
    """Something wrong in a file (or what stands for one), said in one line.

    The message is ``source: where: reason``, the empty parts left out.

    Parameters
    ----------
    source : str
        The file as given, or what stands for it (``"builtin:NAME"``, ``"<dict>"``).
    where : str
        The place in it (a table and key, a line and column), or ``""`` for the whole of it.
    reason : str
        What is wrong, and what was expected.
    """

    def __init__(self, source: str, where: str, reason: str) -> None:
        self.source = one_line(source)
        self.where = one_line(where)
        self.reason = one_line(reason)
        super().__init__(": ".join(part for part in (self.source, self.where, self.reason) if part))

    def __reduce__(self):
        return type(self), (self.source, self.where, self.reason)
