"""The single-env episode logger: a Gymnasium wrapper that streams each step to the files.

Per step, :class:`EpisodeLogger` copies the step's arrays into preallocated column buffers
(:mod:`logging_tools.buffers`) at the places its :class:`StepPlan` says; every ``flush_every``
steps, at the end of an episode, on ``close()``, on an exception and at interpreter exit the
buffered rows are written as columns to every file (:mod:`logging_tools.logger_core`).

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

import os
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from .buffers import SeriesBuffer, SharedRow, share_row
from .errors import LoggingError
from .logger_core import DEFAULT_FLUSH_EVERY, LoggerCore, OpenEpisodes
from .metadata import env_log_metadata, json_safe, unknown_names
from .series import is_numeric

_NAN = float("nan")


class StepPlan(NamedTuple):
    """Where each value of a step goes while an episode is under way (made at its first step).

    Attributes
    ----------
    open_episodes : OpenEpisodes
        The buffers and the open episode.
    flush_every : int
        Rows buffered between two writes.
    shared_row : SharedRow or None
        The fast path: the buffer of whole rows that the array series share, when this
        episode's first step returned its arrays as slices of one row (see
        :func:`~logging_tools.buffers.share_row`); else None. A step whose arrays are not views
        of one such row has them copied one by one into the same slots.
    observation_rows, info_rows : list of (rows, str)
        The row views of each array series of a ``Dict`` observation and of the info, and its
        key (an info key missing at a step is logged as NaN).
    action_rows : list of numpy.ndarray or None
        Row views of the action buffer; None for a scalar action.
    action_values, reward_values : numpy.ndarray, shape (flush_every, ...)
        The action and reward buffers.
    others : bool
        Whether a step has values that none of the above takes (rare): the scalars of a
        ``Dict`` observation or of the info, a plain array observation, a scalar action.
    observation_scalars, info_scalars : list of (numpy.ndarray, str)
        The buffer (shape (flush_every,)) of each scalar series and its key.
    plain_observation : numpy.ndarray or None
        The buffer of an observation that is one array rather than a ``Dict``.
    """

    open_episodes: OpenEpisodes
    flush_every: int
    shared_row: SharedRow | None
    observation_rows: list[tuple[Any, str]]
    info_rows: list[tuple[Any, str]]
    action_rows: Any
    action_values: np.ndarray
    reward_values: np.ndarray
    others: bool
    observation_scalars: list[tuple[np.ndarray, str]]
    info_scalars: list[tuple[np.ndarray, str]]
    plain_observation: np.ndarray | None


def _array_targets(targets: Sequence[tuple[SeriesBuffer, str]]) -> list[tuple[Any, str]]:
    return [(buffer.rows, key) for buffer, key in targets if not buffer.scalar]


def _scalar_targets(targets: Sequence[tuple[SeriesBuffer, str]]) -> list[tuple[np.ndarray, str]]:
    return [(buffer.values, key) for buffer, key in targets if buffer.scalar]


class EpisodeLogger(gym.Wrapper, LoggerCore):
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
        Steps buffered between two writes (K), at most
        :data:`~logging_tools.buffers.MAX_FLUSH_EVERY`. Memory is K rows per series (8 bytes per
        value plus about 100 per row; series kept in a shared row hold K copies of that row, see
        :func:`~logging_tools.buffers.share_row`), whatever the episode's length; a process
        killed mid-episode loses at most the last K steps.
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
        self._info_targets: list[tuple[SeriesBuffer, str]] = []
        # Made at the first step of the first episode (with the buffers): the shared row, if
        # that step had one, and the plan every episode starts from.
        self._shared_row: SharedRow | None = None
        self._plan_template: StepPlan | None = None
        self._plan: StepPlan | None = None  # the open episode's, from its first step on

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
        self._plan = None
        self._initial_observation = observation
        return observation, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step the env and buffer the step; write every ``flush_every`` steps and at the end."""
        try:
            result = self.env.step(action)
        except BaseException:
            self._open.close_all("exception in step")
            raise
        plan = self._plan
        if plan is None:  # outside an episode (passed through), or its first step
            plan = self._start_episode(action, result)
            if plan is None:
                return result
        observation, reward, terminated, truncated, info = result
        open_episodes = plan.open_episodes
        row = open_episodes.row
        try:
            shared_row = plan.shared_row
            base = None if shared_row is None else shared_row.base_of(observation, info)
            if base is not None:  # every array is a view of this row: one copy
                shared_row.rows[row][...] = base
            else:
                for rows, key in plan.observation_rows:
                    rows[row][...] = observation[key]
                for rows, key in plan.info_rows:
                    rows[row][...] = info.get(key, _NAN)
            action_rows = plan.action_rows
            if action_rows is not None:
                action_rows[row][...] = action
            plan.reward_values[row] = reward
            if plan.others:
                for values, key in plan.observation_scalars:
                    values[row] = observation[key]
                for values, key in plan.info_scalars:
                    values[row] = info.get(key, _NAN)
                if plan.plain_observation is not None:
                    plan.plain_observation[row] = observation
                if action_rows is None:
                    plan.action_values[row] = action
        except Exception as error:
            self._fail(row, error)
        row += 1
        open_episodes.row = row
        if row == plan.flush_every or terminated or truncated:
            self._after_step(row, terminated, truncated, info)
        return result

    def _start_episode(
        self, action: Any, result: tuple[Any, Any, bool, bool, dict[str, Any]]
    ) -> StepPlan | None:
        """At the first step of an episode: describe the series and find the shared row (first
        episode only), start the files and make the episode's plan. None outside an episode."""
        open_episodes = self._open
        episode = open_episodes.episodes[0]
        if episode is None:
            return None
        observation, reward, _, _, info = result
        try:
            if open_episodes.layout is None:
                self._build_buffers(
                    observation, action, reward, info, self._unknowns, batched=False
                )
                self._shared_row = self._share_row(observation, info)
                self._plan_template = self._make_plan()
            self._begin(episode, self._initial_observation)
            shared_row = self._shared_row
            if shared_row is not None and not shared_row.fits(observation, info):
                shared_row = None  # laid out otherwise this episode: copied series by series
            self._plan = self._plan_template._replace(shared_row=shared_row)
        except Exception as error:
            self._fail(0, error)
        return self._plan

    def _share_row(self, observation: Any, info: Mapping[str, Any]) -> SharedRow | None:
        """The shared row of the first step's arrays, if they are slices of one (see
        :func:`~logging_tools.buffers.share_row`); its buffers then become slices of it."""
        if not self._observation_is_dict:
            return None
        return share_row(
            [
                (buffer, key, observation[key])
                for buffer, key in self._observation_targets
                if not buffer.scalar
            ],
            [(buffer, key, info[key]) for buffer, key in self._info_targets if not buffer.scalar],
            self.flush_every,
        )

    def _make_plan(self) -> StepPlan:
        """The plan of every episode's steps, with no shared row, from the buffers."""
        is_dict = self._observation_is_dict
        observation_targets = self._observation_targets if is_dict else []
        observation_scalars = _scalar_targets(observation_targets)
        info_scalars = _scalar_targets(self._info_targets)
        plain_observation = None if is_dict else self._observation_targets[0][0].values
        action = self._action_buffer
        return StepPlan(
            open_episodes=self._open,
            flush_every=self.flush_every,
            shared_row=None,
            observation_rows=_array_targets(observation_targets),
            info_rows=_array_targets(self._info_targets),
            action_rows=None if action.scalar else action.rows,
            action_values=action.values,
            reward_values=self._reward_buffer.values,
            others=bool(observation_scalars or info_scalars or plain_observation is not None)
            or action.scalar,
            observation_scalars=observation_scalars,
            info_scalars=info_scalars,
            plain_observation=plain_observation,
        )

    def _fail(self, row: int, error: Exception) -> None:
        episode = self._open.episodes[0]
        name = episode.meta["name"] if episode is not None else "the episode"
        steps = episode.steps_done if episode is not None else 0
        self._plan = None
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
            self._plan = None
            open_episodes.finish(
                None, "episode end", terminated=bool(terminated), truncated=bool(truncated)
            )
            open_episodes.row = 0

    def close(self) -> None:
        """Finish the open episode's files, then close the env."""
        try:
            self._open.close_all("close")
        finally:
            self.env.close()
