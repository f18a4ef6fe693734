"""Measured samples on a uniform time grid: :class:`Recording`, made by :func:`load_recording`.

The rule, from the rows of a :class:`~delay_env.data_files.RawTable` to the grid:

1. A row is *complete* when every needed column (``x0..``, ``u0..``, and ``xdot*``/``udot*`` when
   the file has all of them) is finite. An incomplete row keeps its time stamp (it still tells
   the sampling rate) but carries no sample.
2. The grid step ``dt`` is the one given, else the median interval between consecutive rows (all
   rows). When the rows are on a grid (rule 3) its step is made exact: the span over the number
   of median steps it holds, rounded to 12 significant digits when the rows stay on the grid.
   The grid is ``t_j = j dt`` from the first row, ``j = 0..J``, ``J = floor(time[-1] / dt + 1e-9)``.
3. If every row's time stamp lies within ``1e-6 dt`` of a grid point and no two rows fall on the
   same point, the values are used exactly as given, bit for bit (``resampled = False``); the
   grid ends at the last row's point, and points without a complete row are missing.
4. Otherwise (``resampled = True``) each grid point is interpolated from the complete samples
   around it: a point within ``1e-9 dt`` of a complete sample takes it; else if the complete
   samples ``a`` (last before) and ``b`` (first after) are at most ``gap dt`` apart, the value is
   the cubic through the four complete samples of their *run* nearest the point (``a - 1``,
   ``a``, ``b``, ``b + 1``, shifted to stay inside the run; a run is complete samples whose
   consecutive intervals are all at most ``gap dt``; a run of 3 gives a parabola, of 2 a straight
   line); else the point is missing (a gap). Held input channels take the value of ``a``
   (zero-order hold).
   Derivative columns are interpolated like ``x``, ``truth_*`` columns linearly between their
   own finite samples with the same gap rule.
5. ``hold="auto"``: an input channel is held (piecewise constant) when at least 80% of the
   differences between consecutive complete samples are exactly zero and it changes at least
   once; ``True``/``False`` hold every channel or none.
6. A recording needs at least 2 complete grid points.
7. ``noise``: per state, ``median(|d3 - median(d3)|) / 0.6745 / sqrt(20)`` with ``d3`` the third
   differences over runs of at least 4 consecutive complete grid points (white noise of standard
   deviation s gives third differences of standard deviation ``sqrt(20) s``); 0.0 without such a
   run.
8. ``gap`` must be more than 1, ``dt`` when given finite and positive.

``jitter`` is the standard deviation of the intervals between consecutive rows (intervals longer
than ``gap dt`` excluded) divided by ``dt``; 0.0 when the rows are on the grid (rule 3).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .data_files import DataError, RawTable, read_table

#: How close (in steps) a time stamp must be to a grid point for the file to count as on the grid.
ON_GRID_TOLERANCE = 1e-6
#: How close (in steps) a sample must be to a grid point to be taken as it is.
SAME_TIME_TOLERANCE = 1e-9
#: Fraction of zero differences from which an input channel counts as piecewise constant.
HOLD_ZERO_FRACTION = 0.8


@dataclass(frozen=True, eq=False)
class Recording:
    """Samples of a plant on a uniform grid ``t = k dt``, ``k = 0..S-1``, with a missing mask.

    Attributes
    ----------
    source : str
        The file, as given.
    dt : float
        Grid step, seconds.
    x : numpy.ndarray, shape (S, n)
        States; NaN rows where ``missing``.
    xdot : numpy.ndarray, shape (S, n), or None
        State derivatives, when the file has all of ``xdot0..``.
    u : numpy.ndarray, shape (S, p)
        Inputs (shape (S, 0) without inputs).
    udot : numpy.ndarray, shape (S, p), or None
        Input derivatives, when the file has all of ``udot0..``.
    truth : dict of str to numpy.ndarray, shape (S,)
        Unknown name to its true value, from ``truth_<name>`` columns.
    missing : numpy.ndarray of bool, shape (S,)
        Grid points with no complete sample.
    hold : numpy.ndarray of bool, shape (p,)
        Input channels treated as piecewise constant (zero-order hold).
    rows : int
        Data rows in the file.
    resampled : bool
        Whether values were interpolated because time stamps are off the grid.
    jitter : float
        Standard deviation of the intervals between rows (gaps excluded) over ``dt``.
    t0 : float
        The first time stamp in seconds of the file's clock.
    start : str
        The first time stamp as the file writes it.
    noise : numpy.ndarray, shape (n,)
        Estimated standard deviation of the measurement noise on each state.
    meta : dict
        What the file says about itself.
    """

    source: str
    dt: float
    x: np.ndarray
    xdot: np.ndarray | None
    u: np.ndarray
    udot: np.ndarray | None
    truth: dict[str, np.ndarray]
    missing: np.ndarray
    hold: np.ndarray
    rows: int
    resampled: bool
    jitter: float
    t0: float
    start: str
    noise: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def samples(self) -> int:
        """Number of grid points S."""
        return int(self.x.shape[0])

    @property
    def states(self) -> int:
        """Number of states n."""
        return int(self.x.shape[1])

    @property
    def inputs(self) -> int:
        """Number of inputs p."""
        return int(self.u.shape[1])

    @property
    def t(self) -> np.ndarray:
        """Grid times ``k dt`` from the first row, shape (S,)."""
        return np.arange(self.samples) * self.dt

    @property
    def duration(self) -> float:
        """``(S - 1) dt``, seconds."""
        return (self.samples - 1) * self.dt

    @property
    def missing_count(self) -> int:
        """Number of missing grid points."""
        return int(self.missing.sum())


def load_recording(
    path: str | os.PathLike[str],
    *,
    states: int,
    inputs: int,
    unknowns: Sequence[str] = (),
    columns: Mapping[str, str] | None = None,
    dt: float | None = None,
    hold: str | bool = "auto",
    gap: float = 1.5,
) -> Recording:
    """Read a data file and put its samples on a uniform grid (see the module's rule).

    Parameters
    ----------
    path : str or os.PathLike
        A data file (see :func:`delay_env.data_files.read_table`).
    states, inputs : int
        n (at least 1) and p (at least 0): the file needs ``x0..x{n-1}`` and ``u0..u{p-1}``.
    unknowns : sequence of str
        Unknown names whose ``truth_<name>`` columns are read when present.
    columns : mapping of str to str, optional
        Role to the file's column name.
    dt : float, optional
        Grid step; the median interval between rows when left out.
    hold : {"auto", True, False}
        Which input channels are piecewise constant.
    gap : float
        Intervals longer than ``gap dt`` between complete samples are gaps (not interpolated).

    Returns
    -------
    Recording

    Raises
    ------
    DataError
        For a bad file or option.
    """
    source = os.fspath(path)
    _check_options(source, dt, hold, gap)
    n, p = _check_sizes(states, inputs)
    needed = [f"x{k}" for k in range(n)] + [f"u{k}" for k in range(p)]
    optional = [f"xdot{k}" for k in range(n)] + [f"udot{k}" for k in range(p)]
    optional += [f"truth_{name}" for name in unknowns]
    table = read_table(path, needed=needed, optional=optional, columns=columns)
    return resample(table, states=n, inputs=p, unknowns=unknowns, dt=dt, hold=hold, gap=gap)


def resample(
    table: RawTable,
    *,
    states: int,
    inputs: int,
    unknowns: Sequence[str] = (),
    dt: float | None = None,
    hold: str | bool = "auto",
    gap: float = 1.5,
) -> Recording:
    """Put the rows of ``table`` on a uniform grid (see the module's rule).

    Parameters are those of :func:`load_recording`.

    Returns
    -------
    Recording
    """
    source = table.source
    _check_options(source, dt, hold, gap)
    n, p = _check_sizes(states, inputs)
    blocks = {"x": _block(table, "x", n, needed=True), "u": _block(table, "u", p, needed=True)}
    blocks["xdot"] = _block(table, "xdot", n, needed=False)
    blocks["udot"] = _block(table, "udot", p, needed=False) if p else None
    present = [name for name in ("x", "u", "xdot", "udot") if blocks[name] is not None]
    values = np.hstack([blocks[name] for name in present])  # (K, m)
    time = table.time
    complete = np.isfinite(values).all(axis=1)
    if len(time) < 2:
        reason = (
            f"too few complete samples (the file has {len(time)} data row; at least 2 are needed)"
        )
        raise DataError(source, "", reason)
    step, index = _grid_step(time, dt)
    on_grid = index is not None

    held = _held_channels(values[complete][:, n : n + p], hold)
    held_columns = np.zeros(values.shape[1], bool)
    held_columns[n : n + p] = held
    truth = {}
    if on_grid:
        points = index.astype(np.int64)
        size = int(points[-1]) + 1
        grid, missing = _place(points[complete], values[complete], size)
        for name, column in _truth_columns(table, unknowns).items():
            finite = np.isfinite(column)
            truth[name] = _place(points[finite], column[finite, None], size)[0][:, 0]
    else:
        size = int(math.floor(time[-1] / step + SAME_TIME_TOLERANCE)) + 1
        grid_time = np.arange(size) * step
        grid, missing = _interpolate(
            time[complete], values[complete], grid_time, step, gap, held_columns
        )
        for name, column in _truth_columns(table, unknowns).items():
            finite = np.isfinite(column)
            truth[name] = _interpolate(
                time[finite], column[finite, None], grid_time, step, gap, None
            )[0][:, 0]
    complete_points = int(size - missing.sum())
    if complete_points < 2:
        reason = (
            f"too few complete samples ({complete_points} complete grid points of {size}; "
            "at least 2 are needed)"
        )
        raise DataError(source, "", reason)
    parts, offset = {}, 0
    for name in present:
        width = blocks[name].shape[1]
        parts[name] = grid[:, offset : offset + width]
        offset += width
    return Recording(
        source=source,
        dt=step,
        x=parts["x"],
        xdot=parts.get("xdot"),
        u=parts["u"],
        udot=parts.get("udot"),
        truth=truth,
        missing=missing,
        hold=held,
        rows=len(time),
        resampled=not on_grid,
        jitter=0.0 if on_grid else _jitter(time, step, gap),
        t0=table.t0,
        start=table.start,
        noise=_noise(parts["x"], missing),
        meta=table.meta,
    )


def _check_options(source: str, dt: float | None, hold: str | bool, gap: float) -> None:
    if dt is not None and (not _is_number(dt) or not math.isfinite(dt) or dt <= 0):
        raise DataError(
            source, "dt", f"the grid step must be a finite number of seconds above 0, got {dt!r}"
        )
    if not _is_number(gap) or not gap > 1:
        raise DataError(source, "gap", f"must be a number of steps above 1, got {gap!r}")
    if not (isinstance(hold, (bool, np.bool_)) or (isinstance(hold, str) and hold == "auto")):
        raise DataError(source, "hold", f"must be 'auto', true or false, got {hold!r}")


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _check_sizes(states: int, inputs: int) -> tuple[int, int]:
    for name, value, least in (("states", states, 1), ("inputs", inputs, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise ValueError(f"{name} must be an integer of at least {least}, got {value!r}")
    return int(states), int(inputs)


def _grid_step(time: np.ndarray, dt: float | None) -> tuple[float, np.ndarray | None]:
    """The grid step, and each row's grid index (K,) if all rows are on the grid (rule 3), or None.

    Without ``dt`` the step is the median interval, but rows on a grid get the grid's own step:
    the span over its number of median steps (exact even where the intervals between large time
    stamps are not), rounded to 12 significant digits when that still fits (stamps written as
    0.01, 0.02, ... give 0.01, not 0.010000000000000009).
    """
    if dt is not None:
        candidates = [float(dt)]
    else:
        median = float(np.median(np.diff(time)))
        spanned = float(time[-1] / np.rint(time[-1] / median))
        candidates = list(dict.fromkeys([float(f"{spanned:.12g}"), spanned, median]))
    for step in candidates:
        index = np.rint(time / step)
        if np.all(np.abs(time - index * step) <= ON_GRID_TOLERANCE * step) and np.all(
            np.diff(index) > 0
        ):
            return step, index
    return candidates[-1], None


def _block(table: RawTable, prefix: str, width: int, *, needed: bool) -> np.ndarray | None:
    """Columns ``prefix0..`` as (K, width); None when an optional block is not all in the file."""
    roles = [f"{prefix}{k}" for k in range(width)]
    absent = [role for role in roles if role not in table.columns]
    if absent and not needed:
        return None
    if absent:
        reason = f"missing (the model needs it; columns in the file: {', '.join(table.available)})"
        raise DataError(table.source, f"column {absent[0]}", reason)
    return (
        np.column_stack([table.columns[role] for role in roles])
        if roles
        else np.zeros((len(table.time), 0))
    )


def _truth_columns(table: RawTable, unknowns: Sequence[str]) -> dict[str, np.ndarray]:
    return {
        name: table.columns[f"truth_{name}"]
        for name in unknowns
        if f"truth_{name}" in table.columns
    }


def _held_channels(inputs: np.ndarray, hold: str | bool) -> np.ndarray:
    """Which input columns of ``inputs`` (complete samples, (C, p)) are piecewise constant, (p,)."""
    if not isinstance(hold, str):
        return np.full(inputs.shape[1], bool(hold))
    changes = np.diff(inputs, axis=0)
    if len(changes) == 0:
        return np.zeros(inputs.shape[1], bool)
    zero_fraction = np.mean(changes == 0, axis=0)
    return (zero_fraction >= HOLD_ZERO_FRACTION) & np.any(changes != 0, axis=0)


def _place(points: np.ndarray, values: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Values (C, m) put at grid points (C,) of a NaN grid (size, m), and the missing mask
    (size,)."""
    grid = np.full((size, values.shape[1]), np.nan)
    grid[points] = values
    missing = np.ones(size, bool)
    missing[points] = False
    return grid, missing


def _interpolate(
    sample_time: np.ndarray,
    values: np.ndarray,
    grid_time: np.ndarray,
    step: float,
    gap: float,
    held: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Samples (C,), (C, m) onto the grid (S,) by rule 4: the grid (S, m) and the missing mask (S,).

    ``held`` (m,) marks the zero-order-hold columns; None interpolates every column linearly.
    """
    size, count = len(grid_time), len(sample_time)
    grid = np.full((size, values.shape[1]), np.nan)
    if count == 0:
        return grid, np.ones(size, bool)
    tolerance = SAME_TIME_TOLERANCE * step
    before = np.searchsorted(sample_time, grid_time + tolerance, side="right") - 1  # sample a
    after = before + 1  # sample b
    safe_before, safe_after = np.clip(before, 0, count - 1), np.clip(after, 0, count - 1)
    exact = (before >= 0) & (np.abs(sample_time[safe_before] - grid_time) <= tolerance)
    bridged = (
        ~exact
        & (before >= 0)
        & (after < count)
        & (sample_time[safe_after] - sample_time[safe_before] <= gap * step)
    )
    grid[exact] = values[before[exact]]
    if held is None:
        start, stop = before[bridged], after[bridged]
        weight = (grid_time[bridged] - sample_time[start]) / (
            sample_time[stop] - sample_time[start]
        )
        grid[bridged] = values[start] + weight[:, None] * (values[stop] - values[start])
        return grid, ~(exact | bridged)
    run_of_sample = np.concatenate([[0], np.cumsum(np.diff(sample_time) > gap * step)])
    run_starts = np.searchsorted(run_of_sample, np.arange(run_of_sample[-1] + 2))
    points = np.flatnonzero(bridged)
    run = run_of_sample[before[points]]
    grid[points] = _local_cubic(
        sample_time, values, grid_time[points], before[points], run_starts[run], run_starts[run + 1]
    )
    if held.any():
        grid[np.ix_(bridged, held)] = values[np.ix_(before[bridged], held)]
    return grid, ~(exact | bridged)


def _local_cubic(
    sample_time: np.ndarray,
    values: np.ndarray,
    at: np.ndarray,
    before: np.ndarray,
    run_first: np.ndarray,
    run_stop: np.ndarray,
) -> np.ndarray:
    """The cubic through the four samples of its run nearest each time, (P, m).

    ``at`` (P,) lies between samples ``before`` and ``before + 1`` of the run
    ``run_first:run_stop`` (P,); the window ``before - 1 .. before + 2`` is shifted to fit inside
    the run, and shrinks to a parabola for a run of 3 samples and a straight line for 2.
    """
    result = np.empty((len(at), values.shape[1]))
    size = np.minimum(run_stop - run_first, 4)
    for width in (2, 3, 4):
        chosen = np.flatnonzero(size == width)
        if chosen.size == 0:
            continue
        start = np.clip(before[chosen] - 1, run_first[chosen], run_stop[chosen] - width)
        window = start[:, None] + np.arange(width)  # (Q, width)
        knots, t = sample_time[window], at[chosen, None]
        weights = np.ones((chosen.size, width))
        for i in range(width):  # Lagrange basis polynomials
            for j in range(width):
                if i != j:
                    weights[:, i] *= (t[:, 0] - knots[:, j]) / (knots[:, i] - knots[:, j])
        result[chosen] = np.einsum("qw,qwm->qm", weights, values[window])
    return result


def _jitter(time: np.ndarray, step: float, gap: float) -> float:
    intervals = np.diff(time)
    kept = intervals[intervals <= gap * step]
    return float(np.std(kept) / step) if kept.size else 0.0


def _noise(x: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Per state, the robust standard deviation of third differences over complete runs, /
    sqrt(20); (n,)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], (~missing).astype(np.int8), [0]])))
    runs = [
        (start, stop)
        for start, stop in zip(edges[::2], edges[1::2], strict=True)
        if stop - start >= 4
    ]
    if not runs:
        return np.zeros(x.shape[1])
    third = np.concatenate([np.diff(x[start:stop], 3, axis=0) for start, stop in runs])  # (D, n)
    spread = np.median(np.abs(third - np.median(third, axis=0)), axis=0)
    return spread / 0.6745 / math.sqrt(20.0)
