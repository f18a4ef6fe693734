"""Write failures that a logger survives: a record per file whose writing stopped.

A full disk or an I/O error while an episode file is written is not a reason to stop the run
that is being logged: the logger stops writing that file, keeps what reached it (``delay-logs
recover`` finishes it) and records a :class:`LogFailure` in its ``failures`` list.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class LogFailure:
    """One episode file whose writing stopped on an operating-system error.

    Attributes
    ----------
    path : pathlib.Path
        The file; it holds what was written before the error.
    format : str
        ``"rrd"`` or ``"mcap"``.
    error : str
        What the operating system said, e.g. ``"No space left on device"``.
    """

    path: Path
    format: str
    error: str

    @property
    def message(self) -> str:
        """One line: ``cannot write runs/x__seed0__ep0.mcap: No space left on device``."""
        return f"cannot write {self.path}: {self.error}"

    @classmethod
    def from_error(cls, path: Path, file_format: str, error: OSError) -> LogFailure:
        """The failure of ``path`` with the text of ``error`` (without its errno prefix)."""
        return cls(Path(path), file_format, error.strerror or str(error) or type(error).__name__)
