"""Exceptions raised by the episode loggers, the readers and the ``delay-logs`` command line.

Every error that ``logging_tools`` raises on purpose is a :class:`LoggingError`, so callers can
catch one class. The subclasses also derive from the matching built-in ``OSError`` so code that
already handles ``FileNotFoundError`` or ``PermissionError`` keeps working.
"""

from __future__ import annotations


class LoggingError(Exception):
    """Base class of every error raised on purpose by ``logging_tools``.

    The message is one line that says what went wrong and where (the file or directory).
    """


class LogDirectoryError(LoggingError, OSError):
    """The log directory cannot be created or written to."""


class LogFileNotFoundError(LoggingError, FileNotFoundError):
    """A log file that was asked for does not exist."""


class NotALogFileError(LoggingError, ValueError):
    """A file exists but is neither an ``.rrd`` nor an ``.mcap`` episode log."""


class IncompleteLogError(LoggingError):
    """A log file was not finished (its writer was killed); ``delay-logs recover`` repairs it."""


class LogFileExistsError(LoggingError, FileExistsError):
    """A log file already exists and the logger was told neither to overwrite nor to pick a new name."""
