"""Property tests: any layout of observation and info arrays, any block size, round-trips
exactly."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from logging_tools import EpisodeLogger, read_episode

shapes = st.lists(st.integers(1, 3), min_size=0, max_size=2).map(tuple)


class RandomLayoutEnv(gym.Env):
    """Observation and info arrays of the given shapes and dtypes, filled from the seed."""

    def __init__(self, observation_shapes, info_specs, action_size, steps):
        self.observation_shapes = observation_shapes
        self.info_specs = info_specs
        self.steps = steps
        self.observation_space = gym.spaces.Dict(
            {
                key: gym.spaces.Box(-np.inf, np.inf, shape, np.float64)
                for key, shape in observation_shapes.items()
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_size,), np.float64)

    def _observation(self):
        return {
            key: self.np_random.normal(size=shape) for key, shape in self.observation_shapes.items()
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._k = 0
        return self._observation(), {}

    def step(self, action):
        self._k += 1
        info = {}
        for key, (shape, dtype) in self.info_specs.items():
            values = self.np_random.normal(size=shape) * 10
            info[key] = values.astype(dtype) if dtype != "bool" else values > 0
        return (
            self._observation(),
            float(self.np_random.normal()),
            False,
            self._k >= self.steps,
            info,
        )


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    observation_shapes=st.dictionaries(
        st.sampled_from(["t", "x", "u", "w"]), shapes, min_size=1, max_size=3
    ),
    info_specs=st.dictionaries(
        st.sampled_from(["truth", "residual", "error", "count"]),
        st.tuples(shapes, st.sampled_from(["float64", "float32", "int64", "bool"])),
        max_size=3,
    ),
    action_size=st.integers(1, 3),
    steps=st.integers(1, 40),
    flush_every=st.integers(1, 17),
    seed=st.integers(0, 2**16),
)
def test_any_layout_round_trips(
    tmp_path_factory, observation_shapes, info_specs, action_size, steps, flush_every, seed
):
    directory = tmp_path_factory.mktemp("property")
    env = EpisodeLogger(
        RandomLayoutEnv(observation_shapes, info_specs, action_size, steps),
        directory,
        flush_every=flush_every,
    )
    observation, _ = env.reset(seed=seed)
    expected = {f"obs/{key}": [] for key in observation}
    expected.update({"action": [], "reward": []})
    expected.update({f"info/{key}": [] for key in info_specs})
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        action = rng.uniform(-1, 1, action_size)
        observation, reward, _, _, info = env.step(action)
        for key, value in observation.items():
            expected[f"obs/{key}"].append(value)
        expected["action"].append(action)
        expected["reward"].append(reward)
        for key, value in info.items():
            expected[f"info/{key}"].append(value)
    env.close()
    for path in env.files:
        episode = read_episode(path)
        assert episode.num_steps == steps
        assert set(episode.data) == set(expected)
        for name, values in expected.items():
            stacked = np.asarray(values)
            np.testing.assert_array_equal(
                episode.data[name], stacked, err_msg=f"{path.suffix} {name}"
            )
            assert episode.data[name].dtype == stacked.dtype, (path.suffix, name)
