"""Delay identification as a Gymnasium environment (Drakunov, Perruquetti, Richard, Belkoura 2006).

The plant of a scenario file runs on; the agent's action is its current estimate of the unknowns
(delays, parameters, kernel weights); the reward is minus the normalised estimation error.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from . import core
from .plant import Plant, draw_guesses
from .scenario_types import Scenario

__all__ = [
    "DelayIdEnv",
    "action_space_for",
    "as_action",
    "make_model",
    "model_for",
    "observation_keys",
    "observation_space_for",
    "reset_mask",
    "resolve_scenario",
    "seed_generators",
]


def resolve_scenario(scenario) -> Scenario:
    """A `Scenario` from a Scenario, a built-in name, a path or a parsed dict."""
    if isinstance(scenario, Scenario):
        return scenario
    if scenario is None:
        raise ValueError(
            "scenario is required: a built-in name (e.g. 'example1'), a path to a .toml file, "
            "or a parsed dict"
        )
    from .scenario import load_scenario

    return load_scenario(scenario)


def observation_space_for(sc: Scenario) -> spaces.Dict:
    """The single observation space: t (1,), x (n,), xdot (n,) when measured, u and udot (p,)
    when p > 0, w (n,) with forcing; all float64."""
    n, p = sc.states, sc.inputs
    box = lambda size, low=-np.inf: spaces.Box(low, np.inf, (size,), np.float64)  # noqa: E731
    obs = {"t": box(1, 0.0), "x": box(n)}
    if sc.measurement.xdot:
        obs["xdot"] = box(n)
    if p > 0:
        obs["u"] = box(p)
        obs["udot"] = box(p)
    if sc.forcing is not None:
        obs["w"] = box(n)
    return spaces.Dict(obs)


def observation_keys(sc: Scenario, lay: core.OutputLayout) -> tuple[tuple[str, slice], ...]:
    """(key, column slice of the core's output row) of each observation entry, in the order
    of `observation_space_for`."""
    keys = [("t", lay.t), ("x", lay.x)]
    if sc.measurement.xdot:
        keys.append(("xdot", lay.xdot))
    if sc.inputs > 0:
        keys += [("u", lay.u), ("udot", lay.udot)]
    if sc.forcing is not None:
        keys.append(("w", lay.w))
    return tuple(keys)


def seed_generators(rngs: list, seed, mask: np.ndarray) -> None:
    """Seed the generators of the sub-envs of mask: an int s seeds sub-env i with s + i, a list
    gives each its own (Gymnasium's vector convention); None leaves them."""
    if seed is None:
        return
    count = len(rngs)
    seeds = (
        [int(seed) + i for i in range(count)] if isinstance(seed, (int, np.integer)) else list(seed)
    )
    if len(seeds) != count:
        raise ValueError(f"seed must be an int or a list of {count} ints")
    for i in np.flatnonzero(mask):
        rngs[i] = seeding.np_random(seeds[i])[0]


def action_space_for(sc: Scenario) -> spaces.Box:
    """A float64 Box of the unknowns in ``[unknown]`` order, bounds from the file."""
    low = np.array([u.low for u in sc.unknowns for _ in range(u.size)], dtype=np.float64)
    high = np.array([u.high for u in sc.unknowns for _ in range(u.size)], dtype=np.float64)
    return spaces.Box(low, high, (sc.action_size,), np.float64)


def make_model(sc: Scenario, plant: Plant, i: int, guess: np.ndarray, obs: dict) -> dict:
    """What an estimator may know at reset: never the unknowns' true values."""
    return model_for(sc, plant.signals[i], guess, obs)


def model_for(sc: Scenario, signal, guess: np.ndarray, obs: dict, **extra) -> dict:
    """The reset ``info["model"]`` of a sub-env of `sc` whose input is `signal`, first guess
    `guess` (U,) and first observation `obs`; `extra` entries are added (recorded data)."""
    space = action_space_for(sc)
    return {
        "scenario": sc.masked(),
        "unknowns": sc.unknown_names,
        "low": space.low.copy(),
        "high": space.high.copy(),
        "guess": guess.copy(),
        "dt": sc.dt,
        "duration": sc.duration,
        "initial": sc.initial,
        "input": signal,
        "measurement": sc.measurement,
        "h_max": sc.h_max,
        "initial_observation": {k: np.array(v, copy=True) for k, v in obs.items()},
        **extra,
    }


def parse_reset_options(options, sc: Scenario) -> dict:
    """Check ``reset(options=...)``: only ``{"guess": {name: value}}`` (plus Gymnasium's
    ``reset_mask`` for vector envs) is understood."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict, got {type(options).__name__}")
    unknown = set(options) - {"guess", "reset_mask"}
    if unknown:
        raise ValueError(f"options: unknown key(s) {sorted(unknown)}; expected 'guess'")
    guess = options.get("guess") or {}
    if not isinstance(guess, dict):
        raise ValueError("options['guess'] must be a dict name -> value")
    names = set(sc.unknown_names) | {u.name for u in sc.unknowns}
    for name, value in guess.items():
        if name not in names:
            raise ValueError(f"options['guess']: {name!r} is not an unknown ({sorted(names)})")
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value):
            raise ValueError(f"options['guess'][{name!r}] must be a finite number, got {value!r}")
        u = next(u for u in sc.unknowns if name in (u.name, *u.action_names))
        if not (u.low <= value <= u.high):
            raise ValueError(f"options['guess'][{name!r}] = {value} is outside [{u.low}, {u.high}]")
    return {"guess": guess, "reset_mask": options.get("reset_mask")}


def as_action(action, shape: tuple[int, ...], unknowns) -> np.ndarray:
    """`action` as a float64 array of `shape`; a complex, boolean or non-numeric action is
    refused like a NaN (nothing is dropped or cast silently)."""
    if type(action) is np.ndarray and action.dtype == np.float64:
        a = action
    else:
        raw = np.asarray(action)
        if raw.dtype.kind not in "fiu":
            raise ValueError(
                f"action must be real numbers (the estimates of {list(unknowns)}), "
                f"got an array of {raw.dtype}"
            )
        a = raw.astype(np.float64)
    if a.shape != shape:
        raise ValueError(
            f"action must have shape {shape} (unknowns {unknowns}), got shape {a.shape}"
        )
    return a


def reset_mask(opts: dict, num_envs: int) -> np.ndarray:
    """The sub-envs a vector env's reset starts: ``options["reset_mask"]`` (N,) or all."""
    mask = opts.get("reset_mask")
    mask = np.ones(num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if mask.shape != (num_envs,):
        raise ValueError(f"options['reset_mask'] must have shape ({num_envs},)")
    return mask


def action_error(sc: Scenario, code: float, column: int, value: float) -> ValueError:
    name = sc.unknown_names[column]
    if code == 1.0:
        return ValueError(f"action[{column}] ({name}) is {value}: an estimate must be finite")
    space = action_space_for(sc)
    low, high = space.low[column], space.high[column]
    return ValueError(
        f"action[{column}] ({name}) = {value} is outside its bounds [{low}, {high}]; "
        "the environment clips nothing"
    )


class DelayIdEnv(gym.Env):
    r"""On-line identification of the delays and parameters of a linear time-delay system.

    ## Description

    The plant of a scenario file (``docs/scenarios.md``) is simulated on the dt grid::

        x'(t) = sum_i A_i x(t - h_i(t)) + B_i u(t - h_i(t))                      (17), (22), (44)
              + sum_k int_lo^hi w_k(xi) [A_k x(t - xi) + B_k u(t - xi)] dxi       (18), (21)
              + W(t)                                                              (Remark 1)

    by classical RK4 on a two-sided cubic Hermite history (4th order, exact at the initial
    function's jump), or by explicit Euler. Some parameters are unknown; the agent (an
    estimator) must find them from the observed x, x' and u. This is the setting of
    Drakunov et al. (2006), sections 5-8.

    ## Action Space

    ``Box(low, high, (U,), float64)``: the current estimate of the unknowns in ``[unknown]``
    order (a kernel of grid K contributes K entries); bounds are the file's min and max. A NaN,
    an estimate outside the bounds, or a wrong shape raises ``ValueError``: nothing is clipped.

    ## Observation Space

    A ``Dict`` of float64 arrays:

    | key    | shape | meaning                                        | bounds       |
    |--------|-------|------------------------------------------------|--------------|
    | t      | (1,)  | simulation time, seconds                       | [0, inf)     |
    | x      | (n,)  | the state (plus Gaussian noise if configured)  | (-inf, inf)  |
    | xdot   | (n,)  | x'(t+) (only when ``[measurement] xdot``)      | (-inf, inf)  |
    | u      | (p,)  | the input u(t) (only when p > 0)               | (-inf, inf)  |
    | udot   | (p,)  | u'(t) (only when p > 0)                        | (-inf, inf)  |
    | w      | (n,)  | the known forcing W(t) (only with forcing)     | (-inf, inf)  |

    Every array of a step's observation and of its ``info`` (``truth``, ``residual``,
    ``error``) is a slice of one float64 row made for that step, at the same place every step
    (an episode logger sees that and copies the row alone).

    ## Rewards

    ``-dt * mean_k |a_k - truth_k(t)| / (max_k - min_k)``: the return is minus the integral of
    the normalised absolute error (IAE).

    ## Starting State

    x follows the scenario's initial function for t < 0 and starts at x0; the input is realised
    from the seed. ``info["model"]`` holds what an estimator may know (the scenario without the
    unknowns' true values, the initial function, dt, the unknowns' names, bounds and guesses,
    the realised input). Guesses come from the file, from ``options={"guess": {...}}``, or are
    drawn uniformly in [min, max].

    ## Episode End

    Truncation at ``duration``. Termination when the state diverges: non-finite or
    ``|x| > divergence_bound`` (1e8 by default), with ``info["diverged"] = True``.

    ## Arguments

    | argument         | type                      | default  | meaning                            |
    |------------------|---------------------------|----------|------------------------------------|
    | scenario         | str, Path, dict, Scenario | required | built-in name, file or parsed dict |
    | method           | str                       | "rk4"    | "rk4" or "euler"                   |
    | divergence_bound | float                     | 1e8      | |x| that ends an episode           |
    | render_mode      | str or None               | None     | "rgb_array" draws a figure         |

    >>> import gymnasium as gym, delay_env
    >>> env = gym.make("delay_env/Example1-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs["x"], info["model"]["unknowns"]
    (array([1.]), ('h',))
    >>> obs, reward, terminated, truncated, info = env.step(info["model"]["guess"])
    >>> round(float(obs["t"][0]), 3), info["truth"]
    (0.001, array([1.]))

    ## Vectorized environment

    ``gym.make_vec(id, num_envs=N)`` gives `DelayIdVectorEnv`, which steps the same compiled
    core for all N sub-envs at once; sub-env i reset with seed s behaves exactly as this env
    reset with seed s + i.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario=None,
        *,
        method: str = "rk4",
        divergence_bound: float = core.DIVERGENCE_BOUND,
        render_mode: str | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.scenario = sc = resolve_scenario(scenario)
        self.method = method
        self.divergence_bound = divergence_bound
        self.render_mode = render_mode
        self._plant = Plant(sc, 1, method=method, divergence_bound=divergence_bound)
        self._lay = lay = self._plant.layout
        self.observation_space = observation_space_for(sc)
        self.action_space = action_space_for(sc)
        self.unknowns = sc.unknown_names
        self._U = sc.action_size
        self._action_shape = (self._U,)
        self._obs_keys = observation_keys(sc, lay)
        self._n_steps = sc.n_steps
        self._rngs = None
        self._done = True
        self._trace = None

    # -- helpers -------------------------------------------------------------------------
    def _observation(self, row: np.ndarray) -> dict[str, np.ndarray]:
        return {key: row[sl] for key, sl in self._obs_keys}

    def log_metadata(self) -> dict[str, Any]:
        """Metadata for episode logs (JSON-serialisable)."""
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
        }

    # -- Gymnasium API -------------------------------------------------------------------
    def step(self, action):
        a = action
        if type(a) is not np.ndarray or a.dtype != np.float64 or a.shape != self._action_shape:
            a = as_action(action, self._action_shape, self.unknowns)
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        row = self._plant.step(a.reshape(1, self._U), self._rngs)[0]
        lay = self._lay
        if row[lay.code] != 0.0:
            col = int(row[lay.code_col])
            raise action_error(self.scenario, row[lay.code], col, float(a[col]))
        obs = self._observation(row)
        info = {"truth": row[lay.truth], "residual": row[lay.residual], "error": row[lay.error]}
        terminated = row[lay.diverged] != 0.0
        if terminated:
            info["diverged"] = True
        truncated = self._plant.kstep[0] >= self._n_steps
        self._done = terminated or truncated
        if self._trace is not None:
            self._trace.append(obs, a, info)
        return obs, float(row[lay.reward]), bool(terminated), bool(truncated), info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        opts = parse_reset_options(options, self.scenario)
        guess = draw_guesses(self.scenario, self.np_random, opts.get("guess"))
        self._rngs = [self.np_random]
        row = self._plant.reset(self._rngs)[0]
        obs = self._observation(row)
        self._done = False
        model = make_model(self.scenario, self._plant, 0, guess, obs)
        if self.render_mode == "rgb_array":
            from .render import Trace

            self._trace = Trace(self.scenario)
            self._trace.append(obs, guess, {"truth": row[self._lay.truth]})
        return obs, {"model": model}

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; use render_mode='rgb_array'")
            return None
        from .render import render_trace

        return render_trace(self._trace, self.scenario)

    def close(self):
        self._trace = None
