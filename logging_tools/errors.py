"""Exceptions raised by the episode loggers, the readers and the ``delay-logs`` command line.

Every error that ``logging_tools`` raises on purpose is a :class:`LoggingError`, so callers can
catch one class. The subclasses also derive from the matching built-in ``OSError`` so code that
already handles ``FileNotFoundError`` or ``PermissionError`` keeps working.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar


class LoggingError(Exception):
    """Base class of every error raised on purpose by ``logging_tools``.

    The message is one line that says what went wrong and where (the file or directory).

    Attributes
    ----------
    reason : str or None
        For an error about one file (see :func:`file_error`), what is wrong without the file's
        name; None otherwise.
    """

    reason: str | None = None


class LogDirectoryError(LoggingError, OSError):
    """The log directory cannot be created or written to."""


class LogFileNotFoundError(LoggingError, FileNotFoundError):
    """A log file that was asked for does not exist."""


class NotALogFileError(LoggingError, ValueError):
    """A file exists but is not an episode log of ours: neither ``.rrd`` nor MCAP, one that
    cannot be decoded, or one written by another program (see :mod:`logging_tools.episode`)."""


class IncompleteLogError(LoggingError):
    """A log file was not finished (its writer was killed); ``delay-logs recover`` repairs it."""


class LogFileExistsError(LoggingError, FileExistsError):
    """A log file already exists and the logger was told neither to overwrite nor to pick a new
    name."""


_E = TypeVar("_E", bound=LoggingError)


def file_error(error_class: type[_E], path: object, reason: str, message: str | None = None) -> _E:
    """An error about one file whose ``reason`` says what is wrong without naming the file.

    Parameters
    ----------
    error_class : type
        A :class:`LoggingError` subclass.
    path : path-like
        The file.
    reason : str
        What is wrong, e.g. ``"no such file"``; ``delay-logs verify`` prints it after the name.
    message : str, optional
        The whole message (default: ``"{path} {reason}"``).
    """
    error = error_class(message if message is not None else f"{path} {reason}")
    error.reason = reason
    return error


def foreign_file_error(path: object, kind: str, names: Sequence[str]) -> NotALogFileError:
    """The error for a readable file that is not one of our logs: ``kind`` is what it holds
    (``"topics"`` of an MCAP file, ``"entities"`` of an ``.rrd``), ``names`` their names."""
    holds = f"it holds {kind}: {', '.join(names)}" if names else f"it holds no {kind}"
    reason = f"not an episode log of this project ({holds})"
    return file_error(NotALogFileError, path, reason, f"{path} is {reason}")
