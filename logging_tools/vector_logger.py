"""The vector-env episode logger: every sub-env's episodes of a native vector env, one file pair
per episode.

:class:`VectorEpisodeLogger` copies each batch step into column buffers of ``flush_every`` batch
rows (:mod:`logging_tools.buffers`) and, like the single-env
:class:`~logging_tools.EpisodeLogger`, writes them as columns every ``flush_every`` steps and
when a sub-env's episode ends (:mod:`logging_tools.logger_core`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from .errors import LoggingError
from .logger_core import DEFAULT_FLUSH_EVERY, LoggerCore
from .metadata import env_log_metadata, json_safe, unknown_names
from .series import is_numeric


def _autoreset_mode_is_next_step(venv: Any) -> bool:
    mode = (getattr(venv, "metadata", None) or {}).get(
        "autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP
    )
    return mode == gym.vector.AutoresetMode.NEXT_STEP or str(
        getattr(mode, "value", mode)
    ).lower() in ("next_step", "nextstep")


class VectorEpisodeLogger(gym.vector.VectorWrapper, LoggerCore):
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
