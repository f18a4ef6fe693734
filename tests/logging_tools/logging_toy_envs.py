"""Small Gymnasium envs shaped like the project's delay envs, for testing ``logging_tools`` alone.

``ToyDelayEnv``: a ``Dict`` observation of float64 arrays ``t`` (1,), ``x`` (2,), ``u`` (1,),
a ``Box`` action of two unknowns, and per-step info ``truth`` (2,), ``residual`` (1,), ``error``
(2,), ``diverged`` (bool) plus a non-numeric entry. ``ToyDelayVectorEnv``: the same as a native
vector env with the ``NEXT_STEP`` autoreset, sub-env ``i`` running ``episode_steps + 3 i`` steps.
Both are deterministic given the seed and provide the ``log_metadata()`` hook.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

SCENARIO_SOURCE = (
    '[plant]\nname = "toy"\nA = [[0.0, 1.0], [-1.0, -0.5]]\n\n[unknown.h]\ntrue = 0.7\n'
)
UNKNOWNS = ["h", "k"]
TRUTH = np.array([0.7, 1.3])


class ToyDelayEnv(gym.Env):
    """A toy plant: ``x' = A x + b u + noise``, ``u = sin t``; reward minus the estimate's error."""

    metadata = {"render_modes": []}

    def __init__(self, dt: float = 0.01, episode_steps: int = 50) -> None:
        self.dt = dt
        self.episode_steps = episode_steps
        self.unknowns = list(UNKNOWNS)
        self.observation_space = gym.spaces.Dict(
            {
                "t": gym.spaces.Box(0.0, np.inf, (1,), np.float64),
                "x": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
                "u": gym.spaces.Box(-1.0, 1.0, (1,), np.float64),
            }
        )
        self.action_space = gym.spaces.Box(0.0, 5.0, (2,), np.float64)
        self._a = np.array([[0.0, 1.0], [-1.0, -0.5]])

    def log_metadata(self) -> dict:
        return {
            "scenario": "toy",
            "scenario_source": SCENARIO_SOURCE,
            "unknowns": self.unknowns,
            "dt": self.dt,
        }

    def _observation(self) -> dict:
        return {"t": np.array([self._t]), "x": self._x.copy(), "u": np.array([np.sin(self._t)])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0.0
        self._k = 0
        self._x = self.np_random.normal(size=2)
        return self._observation(), {"model": {"dt": self.dt}}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        u = np.sin(self._t)
        self._x = (
            self._x
            + self.dt * (self._a @ self._x + np.array([0.0, u]))
            + 1e-3 * self.np_random.normal(size=2)
        )
        self._k += 1
        self._t = self._k * self.dt
        error = action - TRUTH
        info = {
            "truth": TRUTH.copy(),
            "residual": np.array([self._x[0] - action[0] * u]),
            "error": error,
            "diverged": False,
            "note": "not numeric",
        }
        return (
            self._observation(),
            -float(np.abs(error).sum()),
            False,
            self._k >= self.episode_steps,
            info,
        )


class FailingToyEnv(ToyDelayEnv):
    """Raises in ``step`` number ``fail_at``."""

    def __init__(self, fail_at: int = 30, **kwargs) -> None:
        super().__init__(**kwargs)
        self.fail_at = fail_at

    def step(self, action):
        if self._k + 1 == self.fail_at:
            raise RuntimeError("the plant blew up")
        return super().step(action)


class ToyDelayVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of :class:`ToyDelayEnv` stepped together, ``NEXT_STEP`` autoreset."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 3, dt: float = 0.01, episode_steps: int = 20) -> None:
        self.num_envs = num_envs
        self.dt = dt
        self.unknowns = list(UNKNOWNS)
        self.lengths = np.array([episode_steps + 3 * i for i in range(num_envs)])
        self.single_observation_space = ToyDelayEnv().observation_space
        self.single_action_space = gym.spaces.Box(0.0, 5.0, (2,), np.float64)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)

    def log_metadata(self) -> dict:
        return {
            "scenario": "toy",
            "scenario_source": SCENARIO_SOURCE,
            "unknowns": self.unknowns,
            "dt": self.dt,
        }

    def _observation(self) -> dict:
        return {"t": self._t[:, None].copy(), "x": self._x.copy(), "u": np.sin(self._t)[:, None]}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._rng = np.random.default_rng(seed)
        self._k = np.zeros(self.num_envs, np.int64)
        self._t = np.zeros(self.num_envs)
        self._x = self._rng.normal(size=(self.num_envs, 2))
        self._autoreset = np.zeros(self.num_envs, bool)
        return self._observation(), {}

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float64)
        u = np.sin(self._t)
        stepping = ~self._autoreset
        self._x[stepping] += self.dt * (-self._x[stepping] + u[stepping, None])
        self._k[stepping] += 1
        self._t = self._k * self.dt
        # NEXT_STEP autoreset: the sub-envs that ended last step are reset now, action ignored.
        self._k[self._autoreset] = 0
        self._t[self._autoreset] = 0.0
        self._x[self._autoreset] = self._rng.normal(size=(int(self._autoreset.sum()), 2))
        rewards = np.where(self._autoreset, 0.0, -np.abs(actions - TRUTH).sum(axis=1))
        truncations = (self._k >= self.lengths) & stepping
        terminations = np.zeros(self.num_envs, bool)
        infos = {
            "truth": np.tile(TRUTH, (self.num_envs, 1)),
            "residual": (self._x[:, 0] - actions[:, 0] * u)[:, None],
            "error": actions - TRUTH,
        }
        self._autoreset = truncations | terminations
        return self._observation(), rewards, terminations, truncations, infos


def register_toy_env() -> str:
    """Register :class:`ToyDelayEnv` as ``logging_toy/ToyDelay-v0`` (once) and return the id."""
    env_id = "logging_toy/ToyDelay-v0"
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=ToyDelayEnv, kwargs={"dt": 0.01, "episode_steps": 50})
    return env_id


REPOSITORY_ROOT = Path(__file__).resolve().parents[2]


def constant_policy(step_index: int) -> np.ndarray:
    """A deterministic 'estimate' that moves towards the truth, shape (2,)."""
    return TRUTH + 0.5 * np.exp(-0.05 * step_index) * np.array([1.0, -1.0])


def run_logged_episode(env, seed: int, max_steps: int = 10_000) -> dict:
    """Run one episode and return what the env gave, stacked: the expected log content."""
    observation, _ = env.reset(seed=seed)
    record = {"obs": [], "action": [], "reward": [], "info": [], "initial": observation}
    for step_index in range(max_steps):
        action = constant_policy(step_index)
        observation, reward, terminated, truncated, info = env.step(action)
        record["obs"].append(observation)
        record["action"].append(action)
        record["reward"].append(reward)
        record["info"].append(info)
        if terminated or truncated:
            break
    return record


class SharedRowToyEnv(ToyDelayEnv):
    """:class:`ToyDelayEnv` returning its arrays as slices of one fresh float64 row, like delay_env.

    Parameters
    ----------
    layouts : sequence of str
        How each step lays out its arrays, cycled over the steps: ``"row"`` (every observation
        and info array a slice of one new (1, 11) row that also holds two values not logged),
        ``"copies"`` (separate arrays), ``"mixed"`` (a row, but ``x`` a separate array),
        ``"wider"`` (a (1, 14) row with every entry three places further on), ``"missing"``
        (a row without ``info["residual"]``), ``"reused"`` (the same row object every such
        step, overwritten: an env with one output buffer), ``"reversed"`` (a (1, 11) row with
        the entries in the opposite order: the same shape, other places).
    """

    ROW_KEYS = (
        ("obs", "t"),
        ("obs", "x"),
        ("obs", "u"),
        ("info", "truth"),
        ("info", "residual"),
        ("info", "error"),
    )

    def __init__(self, layouts=("row",), **kwargs) -> None:
        super().__init__(**kwargs)
        self.layouts = tuple(layouts)

    def step(self, action):
        observation, reward, terminated, truncated, info = super().step(action)
        layout = self.layouts[(self._k - 1) % len(self.layouts)]
        if layout == "copies":
            return observation, reward, terminated, truncated, info
        shift = 3 if layout == "wider" else 0
        if layout == "reused":
            self._reused_row = row = getattr(self, "_reused_row", None)
            if row is None:
                self._reused_row = row = np.empty((1, 11))
        else:
            row = np.empty((1, 11 + shift))
        flat = row[0]
        flat[:] = -1.0  # the values that are not logged
        position = shift
        parts = {"obs": observation, "info": info}
        keys = self.ROW_KEYS[::-1] if layout == "reversed" else self.ROW_KEYS
        for part, key in keys:
            size = parts[part][key].size
            flat[position : position + size] = parts[part][key]
            parts[part][key] = flat[position : position + size]
            position += size
        if layout == "mixed":
            observation["x"] = observation["x"].copy()
        if layout == "missing":
            del info["residual"]
        return observation, reward, terminated, truncated, info
