"""What the single-env and the vector-env episode loggers share: settings, series, open episodes.

:class:`LoggerCore` checks the settings, builds the series' buffers from the first step and opens
each episode's files; :class:`OpenEpisodes` holds the buffers and the open episodes (not the
logger), so that they are finished when the logger is closed, garbage-collected, or at
interpreter exit.
"""

from __future__ import annotations

import atexit
import math
import os
import threading
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .buffers import SeriesBuffer, check_flush_every
from .failures import LogFailure
from .files import check_log_directory
from .metadata import (
    base_metadata,
    env_name,
    episode_stem,
    estimator_record,
    find_dt,
    json_safe,
    package_versions,
)
from .piped_file import in_copying_thread
from .recorder import EpisodeRecorder, check_formats
from .series import (
    TIME_SERIES,
    SeriesSpec,
    info_items,
    layout_to_json,
    make_spec,
    observation_items,
)

#: Default number of steps buffered between two writes.
DEFAULT_FLUSH_EVERY = 4096

TIME_SPEC = SeriesSpec(TIME_SERIES, (), "float64", ("time",))

# Loggers whose episodes are still open, closed at interpreter exit. This module imports rerun
# (through the recorder) before registering, so this hook runs before rerun's own shutdown.
_LIVE_EPISODE_SETS: weakref.WeakSet[OpenEpisodes] = weakref.WeakSet()


def _close_at_exit() -> None:
    for episodes in list(_LIVE_EPISODE_SETS):
        episodes.close_all("interpreter exit")


def close_garbage_collected(episodes: OpenEpisodes) -> None:
    """Finish ``episodes`` when their logger has been garbage-collected (its finaliser)."""
    if in_copying_thread():
        # A collection inside the thread that copies an .rrd into its file: finishing a file
        # here could wait for that very thread.
        threading.Thread(
            target=episodes.close_all, args=("garbage collected",), daemon=True
        ).start()
    else:
        episodes.close_all("garbage collected")


atexit.register(_close_at_exit)


def _series_labels(name: str, unknowns: Sequence[str] | None) -> tuple[str, ...] | None:
    if not unknowns:
        return None
    suffix = {"action": " estimate", "info/truth": " truth", "info/error": " error"}.get(name)
    return None if suffix is None else tuple(f"{unknown}{suffix}" for unknown in unknowns)


class OpenEpisode:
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


class OpenEpisodes:
    """What must be finished if the logger is closed, garbage-collected or the process exits.

    Holds the buffers and the open episodes but not the wrapper, so a finaliser can run it.
    """

    def __init__(self, num_envs: int | None) -> None:
        self.num_envs = num_envs
        self.buffers: list[SeriesBuffer] = []
        self.layout: tuple[SeriesSpec, ...] | None = None
        self.row = 0
        self.episodes: list[OpenEpisode | None] = [None] * (num_envs or 1)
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
                episode.recorder.begin((TIME_SPEC,), episode.meta)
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


class LoggerCore:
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
        self.flush_every = check_flush_every(flush_every)
        self.overwrite = bool(overwrite)
        self.estimator_name, self.estimator_params = estimator_record(estimator, estimator_params)
        self._name_override = name
        self._versions = package_versions()
        self._seed: Any = None
        self.files: list[Path] = []
        self.failures: list[LogFailure] = []
        self._open = OpenEpisodes(num_envs)
        _LIVE_EPISODE_SETS.add(self._open)
        self._finalizer = weakref.finalize(self, close_garbage_collected, self._open)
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

    def _open_episode(self, stem: str, meta: dict[str, Any]) -> OpenEpisode:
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
        return OpenEpisode(recorder, meta)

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
        open_episodes.buffers = [SeriesBuffer(spec, self.flush_every, batch) for spec in specs]
        open_episodes.layout = (TIME_SPEC, *specs)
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

    def _begin(self, episode: OpenEpisode, initial_observation: Any) -> None:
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
