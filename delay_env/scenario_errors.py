"""Errors and warnings of scenario files: one line naming the file, the table and the key."""

from __future__ import annotations


class ScenarioWarning(UserWarning):
    """A scenario that loads but is likely not what was meant (one line, like the errors)."""


class ScenarioError(ValueError):
    """A scenario that cannot be loaded: one line naming the file, the table and the key.

    Parameters
    ----------
    source : str
        The file's path as given, ``"builtin:NAME"`` or ``"<dict>"``.
    where : str
        The table and key, e.g. ``"terms[1].A"``; empty when the file cannot be read or parsed.
    reason : str
        What is wrong, and what was expected.
    """

    def __init__(self, source: str, where: str, reason: str):
        self.source = _one_line(source)
        self.where = _one_line(where)
        self.reason = _one_line(reason)
        parts = [self.source, self.where, self.reason] if self.where else [self.source, self.reason]
        super().__init__(": ".join(parts))

    def __reduce__(self):
        return type(self), (self.source, self.where, self.reason)


def _one_line(text: str) -> str:
    return " ".join(str(text).splitlines())
