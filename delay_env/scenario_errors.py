"""Errors and warnings of scenario files: one line naming the file, the table and the key."""

from __future__ import annotations

from .errors import SourceError


class ScenarioWarning(UserWarning):
    """A scenario that loads but is likely not what was meant (one line, like the errors)."""


class ScenarioError(SourceError):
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
