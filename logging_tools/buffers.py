"""Column buffers of the episode loggers: ``flush_every`` preallocated float64 rows per series.

A step's arrays are copied into row ``k`` of their series' buffers; every ``flush_every`` steps
(and at the end of an episode) the rows are written to the files as columns. When every
observation and info array of a step is a slice of one float64 row (delay_env's envs return
their output like that), the buffers of those series are slices of one buffer of whole rows,
:class:`SharedRow`, and the step is one copy of the row: see :func:`share_row`.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from .errors import LoggingError
from .series import SeriesSpec

#: Largest ``flush_every``: each buffered row also holds a numpy view (about 100 bytes per row
#: and series) that makes the per-step copy twice as fast; beyond this, memory grows for no speed.
MAX_FLUSH_EVERY = 65536

#: The shared-row fast path copies the whole base array every step: it is used only when the
#: base holds at most this many values that are not logged.
MAX_UNLOGGED_BASE_VALUES = 64


def check_flush_every(flush_every: Any) -> int:
    """``flush_every`` as an int from 1 to :data:`MAX_FLUSH_EVERY`, else :class:`LoggingError`."""
    if (
        isinstance(flush_every, bool)
        or not isinstance(flush_every, (int, np.integer))
        or not 1 <= flush_every <= MAX_FLUSH_EVERY
    ):
        raise LoggingError(
            f"flush_every must be an integer from 1 to {MAX_FLUSH_EVERY}, got {flush_every!r}"
        )
    return int(flush_every)


class SeriesBuffer:
    """Preallocated rows for one series.

    Attributes
    ----------
    spec : SeriesSpec
    values : numpy.ndarray, shape (capacity, *batch, *spec.shape)
        float64 storage.
    rows : list of numpy.ndarray, numpy.ndarray or None
        ``values[i]`` as views (filled with ``rows[i][...] = value``, which is about twice as
        fast as ``values[i] = value``), made on first use; ``values`` itself for a series
        kept in a shared row (see :meth:`use_storage`); None for a scalar series of a single
        env.
    """

    def __init__(self, spec: SeriesSpec, capacity: int, batch: tuple[int, ...]) -> None:
        self.spec = spec
        self.values = np.full((capacity, *batch, *spec.shape), np.nan)

    @property
    def scalar(self) -> bool:
        """Whether this is a scalar series of a single env (one float per row, no ``rows``)."""
        return self.values.ndim == 1

    @functools.cached_property
    def rows(self) -> list[np.ndarray] | np.ndarray | None:
        # About 0.1 ms per 1000 rows: made when first needed, then a plain attribute.
        return None if self.scalar else list(self.values)

    def use_storage(self, values: np.ndarray) -> None:
        """Keep the rows in ``values`` (a view of shape (capacity, *spec.shape)) from now on.

        Such a series is filled row by row only on the steps that miss the shared-row fast
        path, so ``rows`` is ``values`` itself (no views made).
        """
        self.values = values
        self.__dict__["rows"] = values


def shared_base_offsets(arrays: Sequence[Any]) -> tuple[np.ndarray, list[int]] | None:
    """The one array that every array of ``arrays`` is a slice of, and their places in it.

    Parameters
    ----------
    arrays : sequence
        One step's observation and info arrays.

    Returns
    -------
    (base, offsets) or None
        ``base`` is the common ``.base`` of every array: a C-contiguous float64 ndarray holding
        at most :data:`MAX_UNLOGGED_BASE_VALUES` values that are not in ``arrays``. ``offsets[i]``
        is the flat index in ``base`` of the first value of ``arrays[i]``, which is a
        C-contiguous float64 array of at least one dimension, so that ``arrays[i]`` equals
        ``base.reshape(-1)[offsets[i] : offsets[i] + arrays[i].size]``. The slices are disjoint.
        None when the arrays are not laid out like that.
    """
    if not arrays:
        return None
    base = getattr(arrays[0], "base", None)
    if type(base) is not np.ndarray or base.dtype != np.float64 or not base.flags.c_contiguous:
        return None
    base_address = base.__array_interface__["data"][0]
    offsets = []
    for array in arrays:
        if (
            type(array) is not np.ndarray
            or array.base is not base
            or array.dtype != base.dtype
            or array.ndim == 0
            or not array.flags.c_contiguous
        ):
            return None
        offset, remainder = divmod(
            array.__array_interface__["data"][0] - base_address, base.itemsize
        )
        if remainder or offset < 0 or offset + array.size > base.size:
            return None
        offsets.append(offset)
    spans = sorted(
        (offset, offset + array.size) for offset, array in zip(offsets, arrays, strict=True)
    )
    if any(next_start < end for (_, end), (next_start, _) in itertools.pairwise(spans)):
        return None  # overlapping slices could not each keep their own slot
    if base.size - sum(array.size for array in arrays) > MAX_UNLOGGED_BASE_VALUES:
        return None
    return base, offsets


class SharedRow(NamedTuple):
    """The buffer of whole rows that the array series of a single env share (see
    :func:`share_row`), and how a step is recognised as having that layout.

    Attributes
    ----------
    rows : list of numpy.ndarray, each of shape ``base_shape``
        Row views of the buffer, one per buffered step.
    first_key : str
        The observation key whose ``.base`` is taken as the step's row.
    observation_keys : tuple of str
        The other observation keys, whose arrays must be views of the same row.
    info_keys : tuple of str
        The info keys whose arrays must be views of the same row.
    base_shape, base_strides : tuple of int
        Shape and strides of the row of the first step.
    offsets : tuple of int
        Flat index in the row of each array's first value (observation keys, then info keys).
    """

    rows: list[np.ndarray]
    first_key: str
    observation_keys: tuple[str, ...]
    info_keys: tuple[str, ...]
    base_shape: tuple[int, ...]
    base_strides: tuple[int, ...]
    offsets: tuple[int, ...]

    def base_of(self, observation: Mapping[str, Any], info: Mapping[str, Any]) -> Any:
        """The row that every logged array of this step is a view of, or None.

        About 50 ns per array: each array's ``.base`` must be the first array's (a wrapper that
        replaced an array, or a step laid out otherwise, fails this), and that base must have
        the first step's shape and strides. Where each array starts in it is checked once per
        episode (:meth:`fits`): an env that slices its output row the same way every step, as
        any does that builds its row per step, keeps the places.
        """
        try:
            base = observation[self.first_key].base
            if base.shape != self.base_shape or base.strides != self.base_strides:
                return None
            for key in self.observation_keys:
                if observation[key].base is not base:
                    return None
            for key in self.info_keys:
                if info[key].base is not base:
                    return None
        except Exception:  # not views of one array (a missing key, a float, ...)
            return None
        return base

    def fits(self, observation: Mapping[str, Any], info: Mapping[str, Any]) -> bool:
        """Whether this step's arrays are views of one row at this layout's places (exact)."""
        try:
            arrays = [observation[self.first_key]]
            arrays += [observation[key] for key in self.observation_keys]
            arrays += [info[key] for key in self.info_keys]
        except KeyError:
            return False
        found = shared_base_offsets(arrays)
        return (
            found is not None
            and found[0].shape == self.base_shape
            and found[0].strides == self.base_strides
            and tuple(found[1]) == self.offsets
        )


def share_row(
    observation_targets: Sequence[tuple[SeriesBuffer, str, np.ndarray]],
    info_targets: Sequence[tuple[SeriesBuffer, str, np.ndarray]],
    capacity: int,
) -> SharedRow | None:
    """Put the buffers of these series in one buffer of whole rows if their arrays share one.

    Parameters
    ----------
    observation_targets, info_targets : sequence of (SeriesBuffer, str, numpy.ndarray)
        The array series of a single env's first step: each buffer, its key, and the array
        of that step.
    capacity : int
        Rows per buffer (``flush_every``).

    Returns
    -------
    SharedRow or None
        When the arrays are slices of one row (see :func:`shared_base_offsets`, with at least
        one observation array), each buffer's storage becomes its slice of the returned
        buffer of rows; else None and the buffers are left alone.
    """
    targets = [*observation_targets, *info_targets]
    found = shared_base_offsets([array for _, _, array in targets]) if observation_targets else None
    if found is None:
        return None
    base, offsets = found
    storage = np.full((capacity, *base.shape), np.nan)
    flat = storage.reshape(capacity, base.size)
    for (buffer, _, array), offset in zip(targets, offsets, strict=True):
        buffer.use_storage(flat[:, offset : offset + array.size].reshape(capacity, *array.shape))
    keys = [key for _, key, _ in targets]
    observation_count = len(observation_targets)
    return SharedRow(
        rows=list(storage),
        first_key=keys[0],
        observation_keys=tuple(keys[1:observation_count]),
        info_keys=tuple(keys[observation_count:]),
        base_shape=base.shape,
        base_strides=base.strides,
        offsets=tuple(offsets),
    )
