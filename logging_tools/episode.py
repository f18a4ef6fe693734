"""Reading an episode back: :func:`read_episode` gives the same :class:`Episode` from either format.

The format is recognised from the file's first bytes, not its name. A file that its writer never
finished (a killed process) is refused unless ``allow_incomplete=True``; ``delay-logs recover``
turns it into a finished file.

What makes a file one of ours (anything else of either format is refused with
:class:`~logging_tools.errors.NotALogFileError`, ``not an episode log of this project (it holds
topics: /foo)``):

- an MCAP file holds the ``delay_id.episode`` metadata record or a channel of the
  ``delay_id.Series`` schema (what :class:`~logging_tools.EpisodeLogger` writes first, at the
  first step), or holds no channel at all and its header names our writer (library
  ``delay-id logging_tools``: an episode whose process died before its first step);
- an ``.rrd`` file holds the ``/meta`` entity with the ``episode_json`` component, or what
  ``rerun mcap convert`` makes of one of our MCAP files (``delay_id.Series:message`` columns, or
  the ``delay_id.episode`` record), or holds nothing but ``Scalars`` series on the ``step``
  timeline (and rerun's own ``/__...`` entities) and its recording's application id is
  ``delay_id`` (an episode whose metadata did not reach the file).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .columns import RawColumns
from .errors import (
    IncompleteLogError,
    LogFileNotFoundError,
    LoggingError,
    NotALogFileError,
    file_error,
)
from .mcap_reader import read_mcap_columns
from .mcap_schema import MCAP_MAGIC
from .rerun_adapter import RRD_MAGIC, read_rrd_columns
from .series import layout_from_json


@dataclass
class Episode:
    """One logged episode.

    Attributes
    ----------
    time : numpy.ndarray, shape (steps,)
        Simulation time in seconds of each step.
    data : dict of str to numpy.ndarray
        Series name (``obs/x``, ``obs/u``, ..., ``action``, ``reward``, ``info/truth``,
        ``info/residual``, ...) to its values, steps on axis 0: shape ``(steps, *shape)``.
    meta : dict
        Episode metadata (env id and kwargs, scenario and its source, estimator and parameters,
        seed, versions, ``series`` layout, ``end`` record, ...).
    path : pathlib.Path or None
        The file it was read from.
    complete : bool
        Whether the file was finished by its writer.
    steps : numpy.ndarray of int64, shape (steps,)
        Step indices (1 for the first step).
    """

    time: np.ndarray
    data: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    complete: bool = True
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def num_steps(self) -> int:
        """Number of logged steps."""
        return int(len(self.time))


def detect_format(path: str | os.PathLike[str]) -> str:
    """``"rrd"`` or ``"mcap"`` from the file's first bytes.

    Raises
    ------
    LogFileNotFoundError
        When there is no such file.
    NotALogFileError
        When it is neither format.
    """
    file_path = Path(path)
    if not file_path.exists():
        raise file_error(
            LogFileNotFoundError, file_path, "no such file", f"no such file: {file_path}"
        )
    if file_path.is_dir():
        reason = "a directory, not a log file"
        raise file_error(NotALogFileError, file_path, reason, f"{file_path} is {reason}")
    try:
        with open(file_path, "rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
    except OSError as error:
        text = error.strerror or str(error)
        raise file_error(
            LoggingError, file_path, f"cannot be read: {text}", f"cannot read {file_path}: {text}"
        ) from error
    if not head:
        reason = "empty (its writer stopped before writing anything)"
        raise file_error(NotALogFileError, file_path, reason, f"{file_path} is {reason}")
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(RRD_MAGIC):
        return "rrd"
    reason = "not an .rrd or .mcap log file"
    raise file_error(NotALogFileError, file_path, reason, f"{file_path} is {reason}")


def read_columns(path: str | os.PathLike[str], *, salvage: bool = False) -> tuple[str, RawColumns]:
    """The format and the flattened columns of a log file (finished or not).

    Parameters
    ----------
    path : str or os.PathLike
    salvage : bool, default False
        Read around damaged parts instead of raising (what was skipped is in
        ``RawColumns.damaged``); for ``delay-logs recover``.

    Raises
    ------
    LogFileNotFoundError, NotALogFileError
        For a missing file, one that cannot be decoded, or one that is not one of ours.
    """
    file_format = detect_format(path)
    reader = read_mcap_columns if file_format == "mcap" else read_rrd_columns
    try:
        columns = reader(Path(path), salvage=salvage)
    except LoggingError:
        raise
    except (ValueError, RuntimeError, OSError, KeyError, struct.error) as error:
        reason = f"cannot be decoded as an episode log: {error}"
        raise file_error(NotALogFileError, path, reason) from error
    end = columns.meta.get("end")
    declared = end.get("steps") if isinstance(end, dict) else None
    if (
        not salvage
        and columns.complete
        and isinstance(declared, int)
        and declared != len(columns.steps)
    ):
        # A part that the reader skipped without noticing (an MCAP record of unknown kind, ...).
        reason = (
            f"cannot be decoded as an episode log: its end record says {declared} steps, "
            f"{len(columns.steps)} "
            "were read (a damaged part?); `delay-logs recover` reads around it"
        )
        raise file_error(NotALogFileError, path, reason)
    return file_format, columns


def episode_from_columns(columns: RawColumns, path: Path | None = None) -> Episode:
    """Restore each series' shape and dtype from the metadata's ``series`` layout."""
    layout = {spec.name: spec for spec in layout_from_json(columns.meta.get("series", {}))}
    count = len(columns.steps)
    data = {}
    for name, values in columns.values.items():
        spec = layout.get(name)
        if spec is None:
            data[name] = values
            continue
        shaped = (
            values.reshape((count, *spec.shape)) if values.size == count * spec.width else values
        )
        data[name] = spec.restore_dtype(shaped)
    return Episode(
        time=columns.time,
        data=data,
        meta=columns.meta,
        path=path,
        complete=columns.complete,
        steps=columns.steps,
    )


def read_episode(path: str | os.PathLike[str], *, allow_incomplete: bool = False) -> Episode:
    """Read an episode log written by :class:`~logging_tools.EpisodeLogger` (either format).

    Parameters
    ----------
    path : str or os.PathLike
        An ``.rrd`` or ``.mcap`` file; also an ``.rrd`` made by ``rerun mcap convert`` of one of
        our ``.mcap`` files.
    allow_incomplete : bool, default False
        Read a file that was never finished (every step that reached it) instead of raising.

    Returns
    -------
    Episode

    Raises
    ------
    LogFileNotFoundError, NotALogFileError
        For a missing file or one that is not an episode log.
    IncompleteLogError
        For an unfinished file, unless ``allow_incomplete``.
    """
    _, columns = read_columns(path)
    if not columns.complete and not allow_incomplete:
        raise IncompleteLogError(
            f"{path} was not finished by its writer; `delay-logs recover {path}` repairs it"
        )
    return episode_from_columns(columns, Path(path))
