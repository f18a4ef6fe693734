"""A native vector env with the NEXT_STEP autoreset: one file pair per sub-env episode."""

from __future__ import annotations

import numpy as np
import pytest
from logging_toy_envs import ToyDelayVectorEnv

from logging_tools import LoggingError, VectorEpisodeLogger, read_episode
from logging_tools.rerun_adapter import verify_rrd

NUM_ENVS = 3


def run_vector(log_dir, steps: int, flush_every: int = 8):
    """Step the logged vector env ``steps`` times; return the logger and the expected episodes.

    Expected: per sub-env, the list of its episodes, each a dict of stacked step values (the
    reset steps that NEXT_STEP autoreset inserts are not episode steps).
    """
    venv = VectorEpisodeLogger(
        ToyDelayVectorEnv(NUM_ENVS, episode_steps=10), log_dir, flush_every=flush_every
    )
    observations, _ = venv.reset(seed=3)
    episodes = [
        [{"t": [], "x": [], "action": [], "reward": [], "truth": []}] for _ in range(NUM_ENVS)
    ]
    resetting = np.zeros(NUM_ENVS, bool)
    for step_index in range(steps):
        actions = (
            np.tile([0.5 + 0.01 * step_index, 1.0], (NUM_ENVS, 1)) + np.arange(NUM_ENVS)[:, None]
        )
        observations, rewards, terminations, truncations, infos = venv.step(actions)
        for env_index in range(NUM_ENVS):
            if resetting[env_index]:
                episodes[env_index].append({key: [] for key in episodes[env_index][0]})
                continue
            current = episodes[env_index][-1]
            current["t"].append(observations["t"][env_index, 0])
            current["x"].append(observations["x"][env_index])
            current["action"].append(actions[env_index])
            current["reward"].append(rewards[env_index])
            current["truth"].append(infos["truth"][env_index])
        resetting = terminations | truncations
    venv.close()
    return venv, episodes


def test_vector_env_writes_one_file_pair_per_episode_with_the_right_content(tmp_path):
    steps = 40  # sub-env lengths 10, 13, 16: 4, 3 and 3 episodes (the last ones cut by close)
    venv, expected = run_vector(tmp_path, steps)
    rrd_files = [path for path in venv.files if path.suffix == ".rrd"]
    mcap_files = [path for path in venv.files if path.suffix == ".mcap"]
    assert len(rrd_files) == len(mcap_files) == sum(len(episodes) for episodes in expected)
    for env_index in range(NUM_ENVS):
        for episode_index, values in enumerate(expected[env_index]):
            for suffix in (".rrd", ".mcap"):
                path = tmp_path / f"toy__seed3__env{env_index}__ep{episode_index}{suffix}"
                episode = read_episode(path)
                assert episode.meta["env_index"] == env_index
                assert episode.meta["episode_index"] == episode_index
                np.testing.assert_array_equal(episode.time, values["t"])
                np.testing.assert_array_equal(
                    episode.data["obs/x"], np.asarray(values["x"]).reshape(-1, 2)
                )
                np.testing.assert_array_equal(
                    episode.data["action"], np.asarray(values["action"]).reshape(-1, 2)
                )
                np.testing.assert_array_equal(episode.data["reward"], values["reward"])
                np.testing.assert_array_equal(
                    episode.data["info/truth"], np.asarray(values["truth"]).reshape(-1, 2)
                )
                np.testing.assert_array_equal(episode.steps, np.arange(1, len(values["t"]) + 1))
    ok, message = verify_rrd(*rrd_files)
    assert ok, message
    # a sub-env's first episode ran to truncation; its autoreset episode starts at t = dt again
    first, second = (
        read_episode(tmp_path / "toy__seed3__env0__ep0.rrd"),
        read_episode(tmp_path / "toy__seed3__env0__ep1.rrd"),
    )
    assert first.meta["end"]["truncated"] and first.num_steps == 10
    assert second.time[0] == pytest.approx(0.01)
    assert second.meta["initial_observation"]["t"] == [0.0]


def test_vector_env_other_autoreset_modes_are_refused(tmp_path):
    import gymnasium as gym

    env = ToyDelayVectorEnv(2)
    env.metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    with pytest.raises(LoggingError, match="NEXT_STEP"):
        VectorEpisodeLogger(env, tmp_path)
