"""Columns of an episode as the file formats store them: flattened float64 values per series.

Both readers (``rerun_adapter.read_rrd_columns`` and ``mcap_reader.read_mcap_columns``) return a
:class:`RawColumns`; :func:`logging_tools.read_episode` then restores each series' shape and
dtype from the metadata.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class RawColumns:
    """Columns read back from a log file, before shapes and dtypes are restored.

    Attributes
    ----------
    steps : numpy.ndarray of int64, shape (steps,)
        Step indices, strictly increasing.
    time : numpy.ndarray, shape (steps,)
        Simulation time in seconds.
    values : dict of str to numpy.ndarray of shape (steps, width)
        Flattened float64 values per series.
    meta : dict
        Episode metadata.
    complete : bool
        Whether the file was finished by its writer.
    damaged : tuple of DamagedPart
        The parts that a salvaging read skipped (always empty otherwise: damage raises).
    step_times : (numpy.ndarray, numpy.ndarray) or None
        From a salvaging read: the steps (int64) and times of every step whose time was read,
        also of steps that another series lost (so a report can say when they were).
    """

    steps: np.ndarray
    time: np.ndarray
    values: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    complete: bool = True
    damaged: tuple[DamagedPart, ...] = ()
    step_times: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class DamagedPart:
    """A part of a log file that cannot be read (see ``delay-logs recover``).

    Attributes
    ----------
    offset : int
        Byte offset of the part in the file.
    what : str
        What it is: ``"chunk"`` (MCAP), ``"message"`` (``.rrd``), ``"record"``.
    error : str
        Why it cannot be read.
    start_time, end_time : float or None
        Simulation time of its first and last step, when the part says so (an MCAP chunk's
        header does).
    steps_within : (int, int) or None
        Steps that its own steps lie within, from the readable parts around it (``.rrd``).
    time_within : (float, float) or None
        Simulation times that its own steps lie strictly between, from the parts around it
        (an MCAP record whose header is damaged).
    to_end : bool
        Nothing after it could be read: the rest of the file is lost.
    """

    offset: int
    what: str
    error: str
    start_time: float | None = None
    end_time: float | None = None
    steps_within: tuple[int, int] | None = None
    time_within: tuple[float, float] | None = None
    to_end: bool = False

    @property
    def place(self) -> str:
        """``damaged chunk at byte 123456``."""
        return f"damaged {self.what} at byte {self.offset}"


def align_series(
    per_series: Mapping[str, tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Keep the steps that every series has, sorted, each once.

    A killed writer may have sent some series of its last block and not others; only the steps
    present everywhere are kept.

    Parameters
    ----------
    per_series : mapping of str to (steps of shape (m,), values of shape (m, width))

    Returns
    -------
    steps : numpy.ndarray of int64, shape (steps,)
    values : dict of str to numpy.ndarray of shape (steps, width)
    """
    common: np.ndarray | None = None
    unique: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, (steps, values) in per_series.items():
        steps_unique, first = np.unique(steps, return_index=True)
        unique[name] = (steps_unique, values[first])
        common = (
            steps_unique
            if common is None
            else np.intersect1d(common, steps_unique, assume_unique=True)
        )
    if common is None:
        return np.zeros(0, np.int64), {}
    aligned = {
        name: values[np.searchsorted(steps_unique, common)]
        for name, (steps_unique, values) in unique.items()
    }
    return common.astype(np.int64), aligned


#: Largest nanosecond count written (about 146 years): keeps every time well inside int64.
MAX_NANOSECONDS = 2**62


def seconds_to_nanoseconds(seconds: np.ndarray) -> np.ndarray:
    """Simulation seconds, shape (k,), to int64 nanoseconds.

    NaN, infinities and negative times become 0; times beyond :data:`MAX_NANOSECONDS` are
    clipped to it. Called once per block, when the caches are cold: few numpy calls.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        nanoseconds = np.multiply(seconds, 1e9)
        nanoseconds[np.isinf(nanoseconds) & np.isinf(seconds)] = 0.0
        np.rint(nanoseconds, out=nanoseconds)
        np.fmax(nanoseconds, 0.0, out=nanoseconds)  # fmax: NaN becomes 0 too
        np.fmin(nanoseconds, MAX_NANOSECONDS, out=nanoseconds)
    return nanoseconds.astype(np.int64)
