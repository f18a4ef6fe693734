"""Run an estimator on a scenario: one vector env, one batched estimator, any number of seeds.

The loop is the policy loop of the design::

    obs, info = env.reset(seed=s)
    estimate = est.reset(info["model"], seed=s)
    while not done:
        obs, reward, terminated, truncated, info = env.step(estimate)
        estimate = est(obs)

`run_batch` records, for every step k = 1..S, the time t_k, the estimate est(obs_k) made from
the observation at t_k, the truth at t_k, the residual the env reports and the reward.
"""

from __future__ import annotations

import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from delay_env import DelayIdVectorEnv
from delay_env.env import action_space_for, resolve_scenario
from delay_env.resources import require_memory
from delay_env.scenario_types import Scenario

from . import metrics
from .base import Estimator, make

__all__ = ["EpisodeBatch", "run_batch"]


@dataclass(eq=False)
class EpisodeBatch:
    """The record of N episodes run together.

    Attributes
    ----------
    times : ndarray, shape (S,)
    estimates, truths : ndarray, shape (S, N, U)
    residuals : ndarray, shape (S, N, n)
        The env's Delta(t_k, estimate held over the step).
    rewards : ndarray, shape (S, N)
    diverged : ndarray, shape (N,) of bool
    estimator_seconds : float
        Wall time spent inside the estimator.
    """

    scenario: Scenario
    estimator: str
    params: dict[str, Any]
    seeds: list[int]
    unknowns: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    times: np.ndarray
    estimates: np.ndarray
    truths: np.ndarray
    residuals: np.ndarray
    rewards: np.ndarray
    diverged: np.ndarray
    estimator_seconds: float
    files: list[str] = field(default_factory=list)
    #: one line per log file that could not be written (a full disk, ...); the run is complete
    log_errors: list[str] = field(default_factory=list)

    @property
    def num_envs(self) -> int:
        return len(self.seeds)

    def t_converged(self) -> np.ndarray:
        """Per episode (N,), NaN when never (see `metrics.t_converged`)."""
        return metrics.t_converged(self.times, self.estimates, self.truths, self.low, self.high)

    def final_error(self) -> np.ndarray:
        """(N, U) absolute errors at the end."""
        return metrics.final_error(self.estimates, self.truths)

    def iae(self) -> np.ndarray:
        return metrics.iae(self.times, self.estimates, self.truths, self.low, self.high)

    def chattering(self) -> np.ndarray:
        """(N, U) std of the estimate over the last 20% of the episode."""
        return metrics.chattering(self.estimates)

    @property
    def steps_per_second(self) -> float:
        """Estimator throughput in sub-env steps per second."""
        total = self.times.size * self.num_envs
        return total / self.estimator_seconds if self.estimator_seconds > 0 else float("inf")


def run_batch(
    scenario,
    estimator: Estimator | str,
    seeds: Sequence[int] | int = (0,),
    *,
    params: dict[str, Any] | None = None,
    guess: dict[str, float] | None = None,
    method: str = "rk4",
    log_dir=None,
    log_formats: Sequence[str] = ("rrd", "mcap"),
    progress: bool = False,
) -> EpisodeBatch:
    """Run `estimator` on `scenario` for every seed at once (one vector env, one estimator).

    Parameters
    ----------
    scenario : Scenario, str, path or dict
    estimator : Estimator or str
        An estimator, or a registered name built with `params`.
    seeds : int or sequence of int
        An int n means seeds 0..n-1.
    guess : dict, optional
        Initial guesses overriding the file's (``reset(options={"guess": ...})``).
    log_dir : path, optional
        Write one .rrd and one .mcap file per episode there.
    progress : bool
        Show a progress bar.
    """
    sc = resolve_scenario(scenario)
    est = make(estimator, **(params or {})) if isinstance(estimator, str) else estimator
    seeds = list(range(seeds)) if isinstance(seeds, (int, np.integer)) else [int(s) for s in seeds]
    N = len(seeds)
    S = sc.n_steps
    _require_record_memory(sc, N)
    venv = DelayIdVectorEnv(N, sc, method=method)
    logger = None
    if log_dir is not None:
        logger = venv = _episode_logger(venv, log_dir, log_formats, est)
    record = _Record.empty(S, N, sc.action_size, sc.states)
    obs, infos = venv.reset(seed=seeds, options={"guess": guess} if guess else None)
    clock = _time.perf_counter
    t0 = clock()
    action = est.reset(list(infos["model"]), seed=seeds[0])
    spent = clock() - t0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=S, desc=f"{sc.name} / {est.name}", unit="step", leave=False)
    spent = _run_episodes(venv, est, obs, action, sc.dt, record, bar, spent)
    if bar is not None:
        bar.close()
    files, log_errors = _close_logger(logger)
    space = action_space_for(sc)
    return EpisodeBatch(
        scenario=sc,
        estimator=est.name,
        params=est.get_params(),
        seeds=seeds,
        unknowns=sc.unknown_names,
        low=space.low.copy(),
        high=space.high.copy(),
        times=record.times,
        estimates=record.estimates,
        truths=record.truths,
        residuals=record.residuals,
        rewards=record.rewards,
        diverged=record.diverged,
        estimator_seconds=spent,
        files=files,
        log_errors=log_errors,
    )


@dataclass(eq=False)
class _Record:
    """The arrays `run_batch` fills step by step (shapes as `EpisodeBatch`)."""

    times: np.ndarray
    estimates: np.ndarray
    truths: np.ndarray
    residuals: np.ndarray
    rewards: np.ndarray
    diverged: np.ndarray

    @classmethod
    def empty(cls, S: int, N: int, U: int, n: int) -> _Record:
        return cls(
            times=np.empty(S),
            estimates=np.empty((S, N, U)),
            truths=np.empty((S, N, U)),
            residuals=np.empty((S, N, n)),
            rewards=np.empty((S, N)),
            diverged=np.zeros(N, dtype=bool),
        )

    def store(self, k: int, dt: float, action, infos, rewards) -> None:
        """Step k: the estimate made from the observation at t_k = (k + 1) dt."""
        self.times[k] = (k + 1) * dt
        self.estimates[k] = action
        self.truths[k] = infos["truth"]
        self.residuals[k] = infos["residual"]
        self.rewards[k] = rewards

    def hold_after(self, k: int, dt: float, action) -> None:
        """Every sub-env diverged at step k: the rest of the record holds the last estimate."""
        S = self.times.size
        self.times[k + 1 :] = np.arange(k + 2, S + 1) * dt
        self.estimates[k + 1 :] = action
        self.truths[k + 1 :] = self.truths[k]
        self.residuals[k + 1 :] = np.nan
        self.rewards[k + 1 :] = 0.0


def _run_episodes(venv, est, obs, action, dt: float, record: _Record, bar, spent: float) -> float:
    """The policy loop to the end of the episode (or until every sub-env diverged), each step
    stored in `record`. Returns `spent` plus the seconds spent in the estimator."""
    clock = _time.perf_counter
    S, N = record.rewards.shape
    alive = np.ones(N, dtype=bool)
    last_action = action
    last_obs = {key: value.copy() for key, value in obs.items()}
    for k in range(S):
        obs, reward, terminated, truncated, infos = venv.step(action)
        # a diverged sub-env is frozen: the estimator keeps seeing its last finite observation
        dead = ~alive | terminated
        if dead.any():
            obs = {
                key: np.where(dead.reshape(-1, *[1] * (v.ndim - 1)), last_obs[key], v)
                for key, v in obs.items()
            }
            record.diverged |= terminated
            alive &= ~terminated
        last_obs = obs
        t0 = clock()
        action = est(obs)
        spent += clock() - t0
        action = np.where(alive[:, None], action, last_action)
        last_action = action
        record.store(k, dt, action, infos, np.where(alive | terminated, reward, 0.0))
        if bar is not None:
            bar.update(1)
        if not alive.any():
            record.hold_after(k, dt, action)
            break
    return spent


def _require_record_memory(sc: Scenario, N: int) -> None:
    """Raise before the record of N episodes is allocated when it does not fit in memory."""
    U, n, S = sc.action_size, sc.states, sc.n_steps
    require_memory(
        8.0 * S * N * (3 * U + n + 1),
        f"the record of {S:.3g} steps x {N} seed{'s' if N != 1 else ''} "
        f"({sc.duration:g} s at dt = {sc.dt:g} s)",
        sc.origin,
        "duration and dt",
    )


def _episode_logger(venv, log_dir, log_formats: Sequence[str], est: Estimator):
    """`venv` wrapped in a logger writing one file per episode and format into `log_dir`."""
    from logging_tools import VectorEpisodeLogger

    return VectorEpisodeLogger(
        venv,
        log_dir,
        formats=tuple(log_formats),
        estimator=est.name,
        estimator_params=est.get_params(),
    )


def _close_logger(logger) -> tuple[list[str], list[str]]:
    """Close the logger (None: there is none): (the files written, one line per failure)."""
    if logger is None:
        return [], []
    logger.close()
    files = [str(f) for f in getattr(logger, "files", [])]
    log_errors = [f.message for f in getattr(logger, "failures", [])]
    return files, log_errors
