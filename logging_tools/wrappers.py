"""Gymnasium wrappers that stream every episode into one ``.rrd`` and one ``.mcap`` file.

:class:`EpisodeLogger` wraps a single env, :class:`VectorEpisodeLogger` a native
``gymnasium.vector.VectorEnv`` with the ``NEXT_STEP`` autoreset. Per step they copy the step's
arrays into preallocated numpy buffers of ``flush_every`` rows (a few hundred nanoseconds per
array; one copy in all when the env returns every array as a slice of one row, see
``EpisodeLogger._share_base_row``); every ``flush_every`` steps, at the end of an episode, on
``close()``, on an exception and at interpreter exit the buffered rows are written as columns to
every file. Memory is bounded by the buffers whatever the episode's length.

What is logged, per step: simulation time and step index, every observation array
(``obs/<key>``), the action (``action``: the estimate), the reward and every numeric entry of
``info`` (``info/<key>``: truth, residual, error, ...). Per episode: env id and kwargs, the env's
``log_metadata()`` (scenario name and file text, unknowns, dt), the estimator's name and
parameters, the seed, the episode index, package versions, the reset observation, and at the end
the step count, return and how the episode ended.

Time is simulation time: the observation's ``t`` entry when there is one, else the step index
times a ``dt`` found on the env (see :func:`logging_tools.metadata.find_dt`), else the step
index. Step ``k`` is the state after ``k`` calls to ``step()``.

Info keys that first appear after the first step of an episode (such as ``diverged`` at the
end) are not series; the last step's numeric info is kept in the metadata (``end.final_info``).
"""

from __future__ import annotations

import atexit
import functools
import itertools
import math
import os
import threading
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, RecordEpisodeStatistics, TimeLimit

from .errors import LoggingError
from .failures import LogFailure
from .files import check_log_directory
from .metadata import (
    base_metadata,
    env_log_metadata,
    env_name,
    episode_stem,
    estimator_record,
    find_dt,
    json_safe,
    package_versions,
    unknown_names,
)
from .piped_file import in_copying_thread
from .recorder import EpisodeRecorder, check_formats
from .series import (
    TIME_SERIES,
    SeriesSpec,
    info_items,
    is_numeric,
    layout_to_json,
    make_spec,
    observation_items,
)

#: Default number of steps buffered between two writes.
DEFAULT_FLUSH_EVERY = 4096

#: ``env.metadata`` key by which an env declares, with the value True, that every array of each
#: step's observation and info dicts is a view of one float64 row made for that step, each array
#: at the same place of the row every step. The shared-row fast path (see
#: ``EpisodeLogger._share_base_row``) then checks one array per step instead of all of them.
ROW_VIEWS = "row_views"

#: Wrappers that hand a step's observation and info dicts on without replacing their arrays.
PASS_THROUGH_WRAPPERS = (OrderEnforcing, PassiveEnvChecker, RecordEpisodeStatistics, TimeLimit)

_TIME_SPEC = SeriesSpec(TIME_SERIES, (), "float64", ("time",))
_NAN = float("nan")

# Loggers whose episodes are still open, closed at interpreter exit. This module imports rerun
# (through the recorder) before registering, so this hook runs before rerun's own shutdown.
_LIVE_EPISODE_SETS: weakref.WeakSet[_OpenEpisodes] = weakref.WeakSet()


def _close_at_exit() -> None:
    for episodes in list(_LIVE_EPISODE_SETS):
        episodes.close_all("interpreter exit")


def _close_garbage_collected(episodes: _OpenEpisodes) -> None:
    if in_copying_thread():
        # A collection inside the thread that copies an .rrd into its file: finishing a file
        # here could wait for that very thread.
        threading.Thread(
            target=episodes.close_all, args=("garbage collected",), daemon=True
        ).start()
    else:
        episodes.close_all("garbage collected")


atexit.register(_close_at_exit)


#: Largest ``flush_every``: each buffered row also holds a numpy view (about 100 bytes per row
#: and series) that makes the per-step copy twice as fast; beyond this, memory grows for no speed.
MAX_FLUSH_EVERY = 65536


def _check_flush_every(flush_every: Any) -> int:
    if (
        isinstance(flush_every, bool)
        or not isinstance(flush_every, (int, np.integer))
        or not 1 <= flush_every <= MAX_FLUSH_EVERY
    ):
        raise LoggingError(
            f"flush_every must be an integer from 1 to {MAX_FLUSH_EVERY}, got {flush_every!r}"
        )
    return int(flush_every)


def _series_labels(name: str, unknowns: Sequence[str] | None) -> tuple[str, ...] | None:
    if not unknowns:
        return None
    suffix = {"action": " estimate", "info/truth": " truth", "info/error": " error"}.get(name)
    return None if suffix is None else tuple(f"{unknown}{suffix}" for unknown in unknowns)


class _SeriesBuffer:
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

    @property
    def made_rows(self) -> list[np.ndarray] | np.ndarray | None:
        """``rows`` if it has been made (or set by :meth:`use_storage`), else None."""
        return self.__dict__.get("rows")

    def use_storage(self, values: np.ndarray) -> None:
        """Keep the rows in ``values`` (a view of shape (capacity, *spec.shape)) from now on.

        Such a series is filled row by row only on the steps that miss the shared-row fast
        path, so ``rows`` is ``values`` itself (no views made).
        """
        self.values = values
        self.__dict__["rows"] = values


#: The shared-row fast path copies the whole base array every step: it is used only when the
#: base holds at most this many values that are not logged.
MAX_UNLOGGED_BASE_VALUES = 64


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
    spans = sorted((offset, offset + array.size) for offset, array in zip(offsets, arrays))
    if any(next_start < end for (_, end), (next_start, _) in itertools.pairwise(spans)):
        return None  # overlapping slices could not each keep their own slot
    if base.size - sum(array.size for array in arrays) > MAX_UNLOGGED_BASE_VALUES:
        return None
    return base, offsets


def declares_row_views(env: gym.Env) -> bool:
    """Whether what ``env.step`` returns keeps the layout declared by :data:`ROW_VIEWS`.

    True when the innermost env declares it and every wrapper around it is one of
    :data:`PASS_THROUGH_WRAPPERS` (exactly: a subclass may do anything).
    """
    while isinstance(env, gym.Wrapper):
        if type(env) not in PASS_THROUGH_WRAPPERS:
            return False
        env = env.env
    metadata = getattr(env, "metadata", None)
    return isinstance(metadata, Mapping) and metadata.get(ROW_VIEWS) is True


def _views_of(
    base: np.ndarray,
    observation: Mapping[str, Any],
    keys: Sequence[str],
    info: Mapping[str, Any],
    info_keys: Sequence[str],
) -> bool:
    """Whether ``observation[key]`` for each of ``keys`` and ``info[key]`` for each of
    ``info_keys`` are views of ``base`` (raises on a missing key or a value without ``.base``)."""
    for key in keys:
        if observation[key].base is not base:
            return False
    for key in info_keys:
        if info[key].base is not base:
            return False
    return True


class _Episode:
    """The files and bookkeeping of one open episode (of a single env or of one sub-env)."""

    def __init__(self, recorder: EpisodeRecorder, meta: dict[str, Any]) -> None:
        self.recorder = recorder
        self.meta = meta
        self.steps_done = 0
        self.reward_sum = 0.0
        self.last_time: float | None = None
        self.final_info: dict[str, Any] = {}
        self.first_row = 0  # vector envs: this sub-env's first buffered row

    def write(
        self,
        time: np.ndarray,
        columns: list[tuple[str, np.ndarray]],
        reward: np.ndarray,
        *,
        wait: bool = True,
    ) -> None:
        count = len(time)
        if count == 0:
            return
        steps = np.arange(self.steps_done + 1, self.steps_done + 1 + count, dtype=np.int64)
        self.recorder.write_block(time, steps, columns, wait=wait)
        self.steps_done += count
        block_sum = float(reward.sum())
        if math.isnan(block_sum):  # NaN rewards are skipped (nansum is slow on a cold cache)
            block_sum = float(np.nansum(reward))
        self.reward_sum += block_sum
        self.last_time = float(time[-1])

    def finish(self, reason: str, *, terminated: bool = False, truncated: bool = False) -> None:
        end = {
            "steps": self.steps_done,
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "return": self.reward_sum,
            "final_time": self.last_time,
            "closed_by": reason,
            "final_info": self.final_info,
        }
        self.meta["end"] = json_safe(end)
        self.recorder.finish(self.meta, self.meta["end"])


class _OpenEpisodes:
    """What must be finished if the logger is closed, garbage-collected or the process exits.

    Holds the buffers and the open episodes but not the wrapper, so a finaliser can run it.
    """

    def __init__(self, num_envs: int | None) -> None:
        self.num_envs = num_envs
        self.buffers: list[_SeriesBuffer] = []
        self.layout: tuple[SeriesSpec, ...] | None = None
        self.row = 0
        self.episodes: list[_Episode | None] = [None] * (num_envs or 1)
        self.time_index: int | None = None  # buffer holding obs/t
        self.dt: float | None = None
        self.reward_index = 0

    def time_of(self, rows: slice, env_index: int | None, steps_done: int) -> np.ndarray:
        """Simulation time of the buffered ``rows``, shape (k,)."""
        if self.time_index is not None:
            buffer = self.buffers[self.time_index]
            values = buffer.values[rows]
            values = values if env_index is None else values[:, env_index]
            return np.ascontiguousarray(values.reshape(len(values), buffer.spec.width)[:, 0])
        count = len(range(*rows.indices(len(self.buffers[0].values))))
        steps = np.arange(steps_done + 1, steps_done + 1 + count, dtype=np.float64)
        return steps * self.dt if self.dt is not None else steps

    def write_rows(self, env_index: int | None, stop: int, *, wait: bool = True) -> None:
        """Write the buffered rows ``[first_row, stop)`` of one episode to its files."""
        episode = self.episodes[env_index or 0]
        if episode is None or not self.buffers or episode.first_row >= stop:
            return
        rows = slice(episode.first_row, stop)
        time = self.time_of(rows, env_index, episode.steps_done)
        count = len(time)
        columns = []
        for buffer in self.buffers:
            values = buffer.values[rows]
            if env_index is not None:
                values = values[:, env_index]
            columns.append((buffer.spec.name, values.reshape(count, buffer.spec.width)))
        reward = columns[self.reward_index][1]
        episode.write(time, columns, reward, wait=wait)
        episode.first_row = stop

    def finish(self, env_index: int | None, reason: str, **flags: bool) -> None:
        """Write what is buffered for one episode and finish its files."""
        slot = env_index or 0
        episode = self.episodes[slot]
        if episode is None:
            return
        try:
            if episode.recorder.begun:
                self.write_rows(env_index, self.row, wait=False)  # finishing flushes everything
            else:
                episode.recorder.begin((_TIME_SPEC,), episode.meta)
        finally:
            self.episodes[slot] = None
            episode.finish(reason, **flags)

    def close_all(self, reason: str) -> None:
        """Finish every open episode (errors are collected and the first one re-raised)."""
        first_error: BaseException | None = None
        for index in range(len(self.episodes)):
            try:
                self.finish(None if self.num_envs is None else index, reason)
            except BaseException as error:  # keep closing the others
                first_error = first_error or error
        if first_error is not None:
            raise first_error


class _LoggerCore:
    """Settings and metadata shared by the single-env and the vector-env logger."""

    def _setup(
        self,
        env: Any,
        log_dir: str | os.PathLike[str],
        formats: Sequence[str],
        estimator: Any,
        estimator_params: Mapping[str, Any] | None,
        flush_every: int,
        overwrite: bool,
        name: str | None,
        num_envs: int | None,
    ) -> None:
        self.log_dir = check_log_directory(log_dir)
        self.formats = check_formats(formats)
        self.flush_every = _check_flush_every(flush_every)
        self.overwrite = bool(overwrite)
        self.estimator_name, self.estimator_params = estimator_record(estimator, estimator_params)
        self._name_override = name
        self._versions = package_versions()
        self._seed: Any = None
        self.files: list[Path] = []
        self.failures: list[LogFailure] = []
        self._open = _OpenEpisodes(num_envs)
        _LIVE_EPISODE_SETS.add(self._open)
        self._finalizer = weakref.finalize(self, _close_garbage_collected, self._open)
        self._finalizer.atexit = False  # _close_at_exit handles the exit, before rerun shuts down

    def _episode_meta(
        self,
        env: Any,
        env_metadata: Mapping[str, Any],
        episode_index: int,
        env_index: int | None,
        seed: Any,
    ) -> tuple[str, dict[str, Any]]:
        name = self._name_override or env_name(env, env_metadata)
        stem = episode_stem(name, self.estimator_name, seed, episode_index, env_index)
        meta = base_metadata(
            env,
            env_metadata,
            estimator=self.estimator_name,
            estimator_params=self.estimator_params,
            versions=self._versions,
        )
        dt = find_dt(env, env_metadata)
        meta.update(
            {
                "seed": json_safe(seed),
                "episode_index": episode_index,
                "env_index": env_index,
                "dt": dt,
                "flush_every": self.flush_every,
            }
        )
        return stem, meta

    def _open_episode(self, stem: str, meta: dict[str, Any]) -> _Episode:
        recorder = EpisodeRecorder(
            self.log_dir,
            stem,
            self.formats,
            overwrite=self.overwrite,
            flush_every=self.flush_every,
            on_failure=self.failures.append,
        )
        self.files.extend(recorder.paths.values())
        meta["name"] = recorder.stem
        return _Episode(recorder, meta)

    def _build_buffers(
        self,
        observation: Any,
        action: Any,
        reward: Any,
        info: Mapping[str, Any],
        unknowns: Sequence[str] | None,
        batched: bool,
    ) -> None:
        """Describe the series from the first step and allocate their buffers."""
        open_episodes = self._open
        batch = (open_episodes.num_envs,) if batched else ()
        items = observation_items(observation)
        specs = [make_spec(name, value, batched=batched) for name, value in items]
        specs.append(
            make_spec("action", action, batched=batched, labels=_series_labels("action", unknowns))
        )
        specs.append(make_spec("reward", reward, batched=batched))
        self._info_keys = []
        for name, value in info_items(info):
            specs.append(
                make_spec(name, value, batched=batched, labels=_series_labels(name, unknowns))
            )
            self._info_keys.append(name[len("info/") :])
        open_episodes.buffers = [_SeriesBuffer(spec, self.flush_every, batch) for spec in specs]
        open_episodes.layout = (_TIME_SPEC, *specs)
        names = [spec.name for spec in specs]
        open_episodes.reward_index = names.index("reward")
        time_spec = specs[names.index("obs/t")] if "obs/t" in names else None
        open_episodes.time_index = (
            names.index("obs/t") if time_spec is not None and time_spec.width >= 1 else None
        )
        buffers = open_episodes.buffers
        self._observation_is_dict = isinstance(observation, Mapping)
        self._observation_targets = [
            (buffers[index], name[len("obs/") :] if self._observation_is_dict else None)
            for index, (name, _) in enumerate(items)
        ]
        self._action_buffer = buffers[len(items)]
        self._reward_buffer = buffers[len(items) + 1]
        self._info_targets = [
            (buffers[len(items) + 2 + index], key) for index, key in enumerate(self._info_keys)
        ]

    def _time_source(self) -> str:
        if self._open.time_index is not None:
            return "obs/t"
        return "dt" if self._open.dt is not None else "step"

    def _begin(self, episode: _Episode, initial_observation: Any) -> None:
        meta = episode.meta
        meta["time_source"] = self._time_source()
        meta["series"] = layout_to_json(self._open.layout)
        meta["initial_observation"] = json_safe(
            {
                name[len("obs/") :] if name != "obs" else "obs": value
                for name, value in observation_items(initial_observation)
            }
        )
        episode.recorder.begin(self._open.layout, meta)


class _ScalarRows:
    """Stands in for the row views of a scalar action: assignments to its rows are dropped."""

    class _Sink:
        def __setitem__(self, key: Any, value: Any) -> None:
            pass

    _sink = _Sink()

    def __getitem__(self, row: int) -> _Sink:
        return self._sink


def _copy_step(targets, row: int, source: Any, whole: bool) -> None:
    """Copy one step's arrays into row ``row`` of their buffers (used off the hot path)."""
    for buffer, key in targets:
        if whole:
            value = source
        else:
            value = source.get(key, _NAN) if isinstance(source, Mapping) else source[key]
        rows = buffer.made_rows
        if rows is not None:
            rows[row][...] = value
        else:
            buffer.values[row] = value


class EpisodeLogger(gym.Wrapper, _LoggerCore):
    """Log every episode of ``env`` to one ``.rrd`` and one ``.mcap`` file per episode.

    Parameters
    ----------
    env : gymnasium.Env
        Any env with numeric array observations (a ``Dict`` of arrays or one array), a numeric
        action and numeric ``info`` entries to log.
    log_dir : str or os.PathLike
        Directory for the files; created if missing. It is checked at construction: a directory
        that cannot be written raises :class:`~logging_tools.LoggingError` naming it.
    formats : sequence of {"rrd", "mcap"}, default ("rrd", "mcap")
        Formats to write.
    estimator : str or object, optional
        The estimator whose estimates are the actions: its name goes into the file names and the
        metadata, with its parameters.
    estimator_params : mapping, optional
        The estimator's parameters (default: read from the estimator object, if one is given).
    flush_every : int, default 4096
        Steps buffered between two writes (K), at most :data:`MAX_FLUSH_EVERY`. Memory is K rows
        per series (8 bytes per value plus about 100 per row; series kept in a shared row hold
        K copies of that row, see ``_share_base_row``), whatever the episode's length; a
        process killed mid-episode loses at most the last K steps.
    overwrite : bool, default False
        Replace existing files of the same name. Otherwise an existing file is never touched: the
        episode takes the next free suffix (``stem-1.rrd``, ``stem-2.rrd``, ...).
    name : str, optional
        Replaces the env or scenario name in the file names.

    Attributes
    ----------
    files : list of pathlib.Path
        Every file this logger has created, in order.
    failures : list of LogFailure
        Every file whose writing stopped on an ``OSError``, in order (see Notes).

    Notes
    -----
    Files are named ``{scenario or env}__{estimator}__seed{seed}__ep{index}.{rrd,mcap}``, e.g.
    ``example1__algorithm_a__seed7__ep0.rrd``; the seed is the last one passed to ``reset`` and
    the index counts this logger's episodes. They are created at ``reset`` (with ``O_EXCL``, so
    two processes never write the same file) and finished when the episode terminates or is
    truncated, at the next ``reset``, on ``close()``, when ``step`` raises, when the logger is
    garbage-collected and at interpreter exit.

    A file that cannot be written (a full disk, an I/O error, a quota: any ``OSError`` while
    writing a block or finishing the episode) does not stop the run: the logger stops writing
    that file for the rest of the episode, leaves what reached it on disk (``delay-logs recover``
    turns it into a finished file), appends a :class:`~logging_tools.LogFailure` to
    ``failures`` and goes on; the other format's file is still written and finished. ``step``,
    ``reset`` and ``close`` raise nothing and print nothing for such a failure: check
    ``failures`` (each one's ``message`` is one line naming the file and the error). The next
    episode tries again with new files. Only a failure to create the files at ``reset`` (an
    unwritable directory) raises :class:`~logging_tools.LoggingError`, as do errors that are
    not ``OSError``.

    Examples
    --------
    >>> import gymnasium as gym, tempfile
    >>> from logging_tools import EpisodeLogger, read_episode
    >>> env = EpisodeLogger(gym.make("Pendulum-v1", max_episode_steps=5), tempfile.mkdtemp())
    >>> _ = env.reset(seed=7)
    >>> for _ in range(5):
    ...     _ = env.step(env.action_space.sample())
    >>> env.close()
    >>> episode = read_episode(env.files[0])
    >>> episode.data["obs"].shape, episode.meta["seed"]
    ((5, 3), 7)
    """

    def __init__(
        self,
        env: gym.Env,
        log_dir: str | os.PathLike[str],
        formats: Sequence[str] = ("rrd", "mcap"),
        *,
        estimator: Any = None,
        estimator_params: Mapping[str, Any] | None = None,
        flush_every: int = DEFAULT_FLUSH_EVERY,
        overwrite: bool = False,
        name: str | None = None,
    ) -> None:
        gym.Wrapper.__init__(self, env)
        self._setup(
            env, log_dir, formats, estimator, estimator_params, flush_every, overwrite, name, None
        )
        self._episode_count = 0
        self._initial_observation: Any = None
        self._unknowns: list[str] | None = None
        self._info_targets: list[tuple[_SeriesBuffer, str]] = []
        # The targets of a step while an episode is under way: of any step (_plan), and of the
        # shared-row fast path when it applies (_row_plan); the _hot_* ones once made.
        self._plan: tuple | None = None
        self._hot_plan: tuple | None = None
        self._row_plan: tuple | None = None
        self._hot_row_plan: tuple | None = None
        self._uses_shared_row = False  # whether steps may take the shared-row fast path

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Finish the open episode (if any), reset the env and open the next episode's files."""
        self._open.close_all("reset")
        observation, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._seed = seed
        env_metadata = env_log_metadata(self.env)
        if not isinstance(env_metadata, Mapping):
            env_metadata = env_metadata[0] if env_metadata else {}
        stem, meta = self._episode_meta(
            self.env, env_metadata, self._episode_count, None, self._seed
        )
        self._open.dt = meta["dt"]
        self._unknowns = unknown_names(self.env, env_metadata)
        self._episode_count += 1
        self._open.episodes[0] = self._open_episode(stem, meta)
        self._open.row = 0
        self._plan = self._row_plan = None
        self._initial_observation = observation
        return observation, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step the env and buffer the step; write every ``flush_every`` steps and at the end."""
        try:
            result = self.env.step(action)
        except BaseException:
            self._open.close_all("exception in step")
            raise
        plan = self._row_plan
        if plan is None:
            return self._step_general(action, result)
        # The hot path of an env whose arrays are views of one row (see _share_base_row), with no
        # scalar to log: a copy of the row, of the action and of the reward.
        observation, reward, terminated, truncated, info = result
        (
            open_episodes,
            base_rows,
            action_rows,
            reward_values,
            first_key,
            other_keys,
            info_keys,
            base_shape,
            base_strides,
            flush_every,
        ) = plan
        try:
            base = observation[first_key].base
            shared = base.shape == base_shape and base.strides == base_strides
            if shared and other_keys is not None:  # None: no other array to check (ROW_VIEWS)
                shared = _views_of(base, observation, other_keys, info, info_keys)
        except Exception:  # not views of one array (a missing key, a float, ...)
            shared = False
        if not shared:
            return self._step_general(action, result, row_checked=True)
        row = open_episodes.row
        try:
            base_rows[row][...] = base
            action_rows[row][...] = action
            reward_values[row] = reward
        except Exception as error:
            self._fail(row, error)
        row += 1
        open_episodes.row = row
        if row == flush_every or terminated or truncated:
            self._after_step(row, terminated, truncated, info)
        return result

    def _step_general(
        self,
        action: Any,
        result: tuple[Any, Any, bool, bool, dict[str, Any]],
        *,
        row_checked: bool = False,
    ) -> tuple:
        """Buffer a step that :meth:`step`'s fast path does not take: one view assignment per
        array (see _SeriesBuffer), or the shared row when the step has scalars to log too.
        ``row_checked``: the fast path found the step's arrays not to be views of one row."""
        plan = self._plan
        if plan is None:  # no open episode, or its first step
            return self._first_step(action, result)
        observation, reward, terminated, truncated, info = result
        open_episodes = self._open
        row = open_episodes.row
        (
            observation_rows,
            action_rows,
            reward_values,
            info_rows,
            scalars,
            flush_every,
            base_rows,
            first_key,
            other_keys,
            info_keys,
            base_shape,
            base_strides,
        ) = plan
        try:
            shared = False
            if base_rows is not None and not row_checked:
                try:
                    base = observation[first_key].base
                    shared = (
                        base.shape == base_shape
                        and base.strides == base_strides
                        and _views_of(base, observation, other_keys, info, info_keys)
                    )
                except Exception:  # not views of one array (a missing key, a float, ...)
                    shared = False
            if shared:
                base_rows[row][...] = base
            else:
                for rows, key in observation_rows:
                    rows[row][...] = observation[key]
                for rows, key in info_rows:
                    rows[row][...] = info.get(key, _NAN)
            action_rows[row][...] = action
            reward_values[row] = reward
            if scalars:
                self._copy_scalars(row, observation, action, info)
        except Exception as error:
            self._fail(row, error)
        row += 1
        open_episodes.row = row
        if row == flush_every or terminated or truncated:
            self._after_step(row, terminated, truncated, info)
        return result

    def _first_step(
        self, action: Any, result: tuple[Any, Any, bool, bool, dict[str, Any]]
    ) -> tuple:
        """A step outside an episode (passed through) or the first of one (starts the files)."""
        if self._open.episodes[0] is None:
            return result
        observation, reward, terminated, truncated, info = result
        try:
            self._begin_single(observation, action, reward, info)
            _copy_step(self._observation_targets, 0, observation, not self._observation_is_dict)
            _copy_step([(self._action_buffer, None)], 0, action, True)
            _copy_step([(self._reward_buffer, None)], 0, reward, True)
            _copy_step(self._info_targets, 0, info, False)
        except Exception as error:
            self._fail(0, error)
        self._open.row = 1
        if self.flush_every == 1 or terminated or truncated:
            self._after_step(1, terminated, truncated, info)
        return result

    def _copy_scalars(
        self, row: int, observation: Any, action: Any, info: Mapping[str, Any]
    ) -> None:
        """The step's values that are not arrays of a Dict observation (rare: scalars, plain arrays)."""
        if self._observation_is_dict:
            for values, key in self._observation_scalars:
                values[row] = observation[key]
        else:
            _copy_step(self._observation_targets, row, observation, True)
        if self._action_buffer.scalar:
            self._action_buffer.values[row] = action
        for values, key in self._info_scalars:
            values[row] = info.get(key, _NAN)

    def _fail(self, row: int, error: Exception) -> None:
        episode = self._open.episodes[0]
        name = episode.meta["name"] if episode is not None else "the episode"
        steps = episode.steps_done if episode is not None else 0
        self._plan = self._row_plan = None
        self._open.close_all("exception in logger")
        raise LoggingError(f"step {steps + row + 1} of {name} cannot be logged: {error}") from error

    def _after_step(
        self, row: int, terminated: bool, truncated: bool, info: Mapping[str, Any]
    ) -> None:
        """Write a full buffer; finish the episode at its end."""
        open_episodes = self._open
        episode = open_episodes.episodes[0]
        if row == self.flush_every:
            open_episodes.write_rows(None, row)
            episode.first_row = 0
            open_episodes.row = 0
        if terminated or truncated:
            episode.final_info = json_safe(
                {key: value for key, value in info.items() if is_numeric(value)}
            )
            self._plan = self._row_plan = None
            open_episodes.finish(
                None, "episode end", terminated=bool(terminated), truncated=bool(truncated)
            )
            open_episodes.row = 0

    def _begin_single(
        self, observation: Any, action: Any, reward: Any, info: Mapping[str, Any]
    ) -> None:
        """First step of an episode: describe the series (first episode only), start the files."""
        if self._open.layout is None:
            self._build_buffers(observation, action, reward, info, self._unknowns, batched=False)
            shared_plan = self._share_base_row(observation, info)
            self._uses_shared_row = shared_plan[0] is not None
            targets = self._observation_targets
            dict_rows = [(buffer.rows, key) for buffer, key in targets if not buffer.scalar]
            self._observation_rows = dict_rows if self._observation_is_dict else []
            self._observation_scalars = [
                (buffer.values, key) for buffer, key in targets if buffer.scalar
            ]
            # A scalar action goes through _copy_scalars; its stand-in row list drops assignments.
            action_rows = _ScalarRows() if self._action_buffer.scalar else self._action_buffer.rows
            info_rows = [
                (buffer.rows, key) for buffer, key in self._info_targets if not buffer.scalar
            ]
            self._info_scalars = [
                (buffer.values, key) for buffer, key in self._info_targets if buffer.scalar
            ]
            has_scalars = bool(
                self._observation_scalars
                or not self._observation_is_dict
                or self._action_buffer.scalar
                or self._info_scalars
            )
            self._hot_plan = (
                self._observation_rows,
                action_rows,
                self._reward_buffer.values,
                info_rows,
                has_scalars,
                self.flush_every,
                *shared_plan,
            )
            base_rows, first_key, other_keys, info_keys, base_shape, base_strides = shared_plan
            if base_rows is not None and not has_scalars:
                unchecked = not other_keys and not info_keys  # the env declares ROW_VIEWS, say
                self._hot_row_plan = (
                    self._open,
                    base_rows,
                    action_rows,
                    self._reward_buffer.values,
                    first_key,
                    None if unchecked else other_keys,
                    None if unchecked else info_keys,
                    base_shape,
                    base_strides,
                    self.flush_every,
                )
        self._begin(self._open.episodes[0], self._initial_observation)
        self._plan = self._hot_plan
        self._row_plan = self._hot_row_plan

    def _share_base_row(self, observation: Any, info: Mapping[str, Any]) -> tuple:
        """Set up the shared-row fast path if the first step's arrays are views of one row.

        Some envs (delay_env's among them) return every observation and info array as a slice
        of one fresh float64 row per step. Then the buffers of those series become slices of
        one buffer of whole rows, and a step is one copy of the row instead of one per series;
        a step whose arrays are not views of one such row fills the same slots series by series.
        See :func:`shared_base_offsets` for what qualifies.

        The hot path checks each step that every logged array's ``.base`` is one object with
        the first step's base shape and strides. It does not look at where each array starts
        in it: an env that returns views of bases of the same shape and strides is assumed to
        put each entry at the same place every step (true of any env that slices its output
        row the same way every step, false only of one that moves entries around inside it).
        An env that declares :data:`ROW_VIEWS`, behind none but :data:`PASS_THROUGH_WRAPPERS`,
        has only its first observation array checked (see :func:`declares_row_views`): about
        50 ns per step for each array that is not checked.

        Returns
        -------
        tuple
            ``(base_rows, first_key, other_keys, info_keys, base_shape, base_strides)``: the
            row views of the shared buffer, the observation key whose ``.base`` is the step's
            base, the other observation keys and the info keys to check; all None when the
            fast path does not apply.
        """
        if not self._observation_is_dict:
            return (None,) * 6
        targets = [
            (buffer, observation[key], key)
            for buffer, key in self._observation_targets
            if not buffer.scalar
        ]
        observation_count = len(targets)
        targets += [
            (buffer, info[key], key) for buffer, key in self._info_targets if not buffer.scalar
        ]
        found = (
            shared_base_offsets([array for _, array, _ in targets]) if observation_count else None
        )
        if found is None:
            return (None,) * 6
        base, offsets = found
        storage = np.full((self.flush_every, *base.shape), np.nan)
        flat = storage.reshape(self.flush_every, base.size)
        for (buffer, array, _), offset in zip(targets, offsets):
            buffer.use_storage(
                flat[:, offset : offset + array.size].reshape(self.flush_every, *array.shape)
            )
        keys = [key for _, _, key in targets]
        declared = declares_row_views(self.env)
        return (
            list(storage),
            keys[0],
            [] if declared else keys[1:observation_count],
            [] if declared else keys[observation_count:],
            base.shape,
            base.strides,
        )

    def close(self) -> None:
        """Finish the open episode's files, then close the env."""
        try:
            self._open.close_all("close")
        finally:
            self.env.close()


def _autoreset_mode_is_next_step(venv: Any) -> bool:
    mode = (getattr(venv, "metadata", None) or {}).get(
        "autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP
    )
    return mode == gym.vector.AutoresetMode.NEXT_STEP or str(
        getattr(mode, "value", mode)
    ).lower() in ("next_step", "nextstep")


class VectorEpisodeLogger(gym.vector.VectorWrapper, _LoggerCore):
    """Log every sub-env's episodes of a native vector env, one file pair per episode.

    Parameters
    ----------
    venv : gymnasium.vector.VectorEnv
        A vector env whose ``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP`` (the
        default): the step after a sub-env's episode ends is a reset step for that sub-env, its
        action ignored and its observation the first of a new episode, which gets new files.
    log_dir, formats, estimator, estimator_params, flush_every, overwrite, name
        As for :class:`EpisodeLogger`. The buffers hold ``flush_every`` batch rows.

    Attributes
    ----------
    files : list of pathlib.Path
        Every file this logger has created, in order.
    failures : list of LogFailure
        Every file whose writing stopped on an ``OSError``, as for :class:`EpisodeLogger`.

    Notes
    -----
    Files are named like :class:`EpisodeLogger`'s with the sub-env index before the episode
    index, which counts that sub-env's episodes: ``example1__algorithm_a__seed7__env3__ep1.rrd``.
    The seed in the name is sub-env ``i``'s entry when ``reset`` got a list of seeds, else the
    single seed passed to ``reset`` (Gymnasium's vector envs then seed sub-env ``i`` with
    ``seed + i``); ``meta["env_index"]`` says which sub-env an episode ran in.
    Info masks (keys starting with ``_``) are not logged.
    """

    def __init__(
        self,
        venv: gym.vector.VectorEnv,
        log_dir: str | os.PathLike[str],
        formats: Sequence[str] = ("rrd", "mcap"),
        *,
        estimator: Any = None,
        estimator_params: Mapping[str, Any] | None = None,
        flush_every: int = DEFAULT_FLUSH_EVERY,
        overwrite: bool = False,
        name: str | None = None,
    ) -> None:
        if not _autoreset_mode_is_next_step(venv):
            mode = venv.metadata.get("autoreset_mode")
            raise LoggingError(
                f"VectorEpisodeLogger needs the NEXT_STEP autoreset mode, the env has {mode!r}"
            )
        gym.vector.VectorWrapper.__init__(self, venv)
        self._setup(
            venv,
            log_dir,
            formats,
            estimator,
            estimator_params,
            flush_every,
            overwrite,
            name,
            venv.num_envs,
        )
        self._episode_counts = [0] * venv.num_envs
        self._resetting = np.zeros(venv.num_envs, bool)
        self._any_resetting = False
        self._unknowns: list[str] | None = None
        self._pending_initial: dict[int, Any] = {}

    def _sub_metadata(self, env_index: int) -> Mapping[str, Any]:
        env_metadata = env_log_metadata(self.env)
        if isinstance(env_metadata, Mapping):
            return env_metadata
        return env_metadata[env_index] if env_index < len(env_metadata) else {}

    def _open_sub_episode(self, env_index: int, initial_observation: Any) -> None:
        env_metadata = self._sub_metadata(env_index)
        seed = (
            self._seed[env_index]
            if isinstance(self._seed, (list, tuple, np.ndarray))
            else self._seed
        )
        stem, meta = self._episode_meta(
            self.env, env_metadata, self._episode_counts[env_index], env_index, seed
        )
        self._open.dt = meta["dt"]
        self._unknowns = unknown_names(self.env, env_metadata)
        self._episode_counts[env_index] += 1
        episode = self._open_episode(stem, meta)
        episode.first_row = self._open.row
        self._open.episodes[env_index] = episode
        if self._open.layout is not None:
            self._begin(episode, initial_observation)
        else:
            self._pending_initial[env_index] = initial_observation

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Finish every open episode, reset all sub-envs and open their episodes' files."""
        self._open.close_all("reset")
        observations, infos = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._seed = seed
        self._open.row = 0
        self._resetting[:] = False
        self._any_resetting = False
        for env_index in range(self.num_envs):
            self._open_sub_episode(env_index, _sub_observation(observations, env_index))
        return observations, infos

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step every sub-env and buffer the batch; start and finish sub-env episodes."""
        open_episodes = self._open
        try:
            observations, rewards, terminations, truncations, infos = self.env.step(actions)
        except BaseException:
            open_episodes.close_all("exception in step")
            raise
        row = open_episodes.row
        try:
            if open_episodes.layout is None:
                self._build_buffers(
                    observations, actions, rewards, infos, self._unknowns, batched=True
                )
                for env_index, initial in self._pending_initial.items():
                    episode = open_episodes.episodes[env_index]
                    if episode is not None:
                        self._begin(episode, initial)
                self._pending_initial.clear()
            if self._observation_is_dict:
                for buffer, key in self._observation_targets:
                    buffer.rows[row][...] = observations[key]
            else:
                self._observation_targets[0][0].rows[row][...] = observations
            self._action_buffer.rows[row][...] = actions
            self._reward_buffer.rows[row][...] = rewards
            for buffer, key in self._info_targets:
                buffer.rows[row][...] = infos.get(key, np.nan)
        except Exception as error:
            open_episodes.close_all("exception in logger")
            raise LoggingError(f"a step of {self.env} cannot be logged: {error}") from error
        row += 1
        open_episodes.row = row
        if self._any_resetting:
            # This step reset those sub-envs: its row is their new episode's initial observation.
            for env_index in np.flatnonzero(self._resetting):
                self._open_sub_episode(
                    int(env_index), _sub_observation(observations, int(env_index))
                )
            self._resetting[:] = False
            self._any_resetting = False
        if terminations.any() or truncations.any():
            done = np.logical_or(terminations, truncations)
            for env_index in np.flatnonzero(done):
                env_index = int(env_index)
                episode = open_episodes.episodes[env_index]
                if episode is None:
                    continue
                episode.final_info = json_safe(
                    {
                        key: _sub_value(value, env_index)
                        for key, value in infos.items()
                        if not key.startswith("_") and is_numeric(value)
                    }
                )
                open_episodes.finish(
                    env_index,
                    "episode end",
                    terminated=bool(terminations[env_index]),
                    truncated=bool(truncations[env_index]),
                )
            self._resetting[:] = done
            self._any_resetting = True
        if row == self.flush_every:
            for env_index, episode in enumerate(open_episodes.episodes):
                if episode is not None:
                    open_episodes.write_rows(env_index, row)
                    episode.first_row = 0
            open_episodes.row = 0
        return observations, rewards, terminations, truncations, infos

    def close(self, **kwargs: Any) -> None:
        """Finish every open episode's files, then close the vector env."""
        try:
            self._open.close_all("close")
        finally:
            self.env.close(**kwargs)


def _sub_observation(observations: Any, env_index: int) -> Any:
    if isinstance(observations, Mapping):
        return {key: _sub_value(value, env_index) for key, value in observations.items()}
    return _sub_value(observations, env_index)


def _sub_value(value: Any, env_index: int) -> Any:
    array = np.asarray(value)
    return array[env_index] if array.ndim >= 1 else array
