"""The native batched environment: N sub-envs of one scenario stepped by one compiled call."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import core
from .env import (
    action_error,
    action_space_for,
    as_action,
    make_model,
    observation_keys,
    observation_space_for,
    parse_reset_options,
    reset_mask,
    resolve_scenario,
    seed_generators,
)
from .plant import Plant, draw_guesses

__all__ = ["DelayIdVectorEnv"]


class DelayIdVectorEnv(VectorEnv):
    """N copies of `DelayIdEnv` as one native `gymnasium.vector.VectorEnv`.

    Same spaces (batched on axis 0), rewards, termination and truncation as `DelayIdEnv`;
    the dynamics are the same compiled core, looped over the batch. Autoreset is
    ``AutoresetMode.NEXT_STEP``: the step after a sub-env ends resets it (its action is
    ignored) and returns its first observation, with its new model in ``infos["model"]``.

    Seeding: ``reset(seed=s)`` seeds sub-env i with s + i (a list seeds each one), so sub-env i
    behaves exactly as ``DelayIdEnv.reset(seed=s + i)``.

    Infos: ``truth`` (N, U), ``residual`` (N, n), ``error`` (N, U) at every step; ``diverged``
    (N,) bool with its mask ``_diverged``; ``model`` (N,) object array with mask ``_model`` at
    reset and autoreset.

    Parameters
    ----------
    num_envs : int
    scenario, method, divergence_bound : as `DelayIdEnv`
    render_mode : None
        Rendering is per single env; a vector env renders nothing.
    parallel : bool
        Step the sub-envs on numba's threads (see `Plant`); off by default.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario=None,
        *,
        method: str = "rk4",
        divergence_bound: float = core.DIVERGENCE_BOUND,
        render_mode: str | None = None,
        parallel: bool = False,
    ):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("DelayIdVectorEnv does not render; use DelayIdEnv(render_mode=...)")
        self.scenario = sc = resolve_scenario(scenario)
        self.num_envs = int(num_envs)
        self.method = method
        self.render_mode = None
        self._plant = Plant(
            sc, self.num_envs, method=method, divergence_bound=divergence_bound, parallel=parallel
        )
        self._lay = lay = self._plant.layout
        self.single_observation_space = observation_space_for(sc)
        self.single_action_space = action_space_for(sc)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.unknowns = sc.unknown_names
        self._obs_keys = observation_keys(sc, lay)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._any_reset_due = True
        self._action_shape = (self.num_envs, sc.action_size)
        self._guess: dict = {}
        self.models: list[dict | None] = [None] * self.num_envs
        self._last_rows = np.full((self.num_envs, lay.width), np.nan)
        self._started = False

    def log_metadata(self) -> dict[str, Any]:
        sc = self.scenario
        return {
            "scenario": sc.name,
            "scenario_origin": sc.origin,
            "scenario_source": sc.source,
            "description": sc.description,
            "unknowns": list(sc.unknown_names),
            "dt": sc.dt,
            "duration": sc.duration,
            "method": self.method,
            "num_envs": self.num_envs,
        }

    def _observation(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {key: rows[:, sl] for key, sl in self._obs_keys}

    def _reset_rows(self, mask: np.ndarray, rows: np.ndarray, infos: dict) -> None:
        """Reset the sub-envs of mask into rows; their models go into infos."""
        guesses = {
            i: draw_guesses(self.scenario, self._rngs[i], self._guess) for i in np.flatnonzero(mask)
        }
        new = self._plant.reset(self._rngs, mask)
        rows[mask] = new[mask]
        models = np.full(self.num_envs, None, dtype=object)
        for i, guess in guesses.items():
            obs = {key: rows[i, sl] for key, sl in self._obs_keys}
            self.models[i] = models[i] = make_model(self.scenario, self._plant, i, guess, obs)
        infos["model"] = models
        infos["_model"] = mask.copy()
        self._needs_reset[mask] = False
        self._any_reset_due = bool(self._needs_reset.any())

    def reset(self, *, seed=None, options: dict | None = None):
        opts = parse_reset_options(options, self.scenario)
        mask = reset_mask(opts, self.num_envs)
        seed_generators(self._rngs, seed, mask)
        self._guess = opts.get("guess", {})
        # sub-envs outside the mask keep their last observation (as Gymnasium's SyncVectorEnv)
        rows = self._last_rows.copy()
        infos: dict = {}
        self._reset_rows(mask, rows, infos)
        self._last_rows = rows
        self._started = True
        return self._observation(rows), infos

    def step(self, actions):
        if (
            type(actions) is not np.ndarray
            or actions.dtype != np.float64
            or actions.shape != self._action_shape
        ):
            actions = as_action(actions, self._action_shape, self.unknowns)
        if not self._started:  # as gymnasium's own vector envs
            raise RuntimeError("step() called before reset(): call reset() first")
        lay = self._lay
        to_reset = self._needs_reset
        stepping = ~to_reset
        plant = self._plant
        rows = plant.step(actions, self._rngs, stepping)
        rewards, terminations, truncations, done, bad, any_terminated, any_done = (
            core.batch_outcome(rows, stepping, plant.kstep, plant.n_steps)
        )
        if bad >= 0:  # nothing was stepped
            col = int(rows[bad, lay.code_col])
            err = action_error(self.scenario, rows[bad, lay.code], col, float(actions[bad, col]))
            raise ValueError(f"sub-env {bad}: {err}")
        infos: dict = {}
        if self._any_reset_due:
            self._reset_rows(to_reset.copy(), rows, infos)
        infos["truth"] = rows[:, lay.truth]
        infos["residual"] = rows[:, lay.residual]
        infos["error"] = rows[:, lay.error]
        if any_terminated:
            infos["diverged"] = terminations.copy()
            infos["_diverged"] = terminations.copy()
        self._needs_reset = done
        self._any_reset_due = any_done
        self._last_rows = rows
        return self._observation(rows), rewards, terminations, truncations, infos

    def close_extras(self, **kwargs):
        self._plant = None
