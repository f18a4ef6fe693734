"""The shared-row fast path: an env whose arrays are slices of one row per step is found out at
the first step and logged with one copy per step, and logs exactly what the per-series path
logs, step by step; every logged array is checked each step, so a wrapper that replaces one, or
a step laid out otherwise, is logged as it returns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, RecordEpisodeStatistics, TimeLimit
from logging_toy_envs import SharedRowToyEnv, ToyDelayEnv, run_logged_episode

from logging_tools import EpisodeLogger, read_episode
from logging_tools.buffers import SharedRow, shared_base_offsets

SERIES = (
    "obs/t",
    "obs/x",
    "obs/u",
    "action",
    "reward",
    "info/truth",
    "info/residual",
    "info/error",
)


def expected_series(record: dict) -> dict[str, np.ndarray]:
    """What the env gave, stacked; an info entry missing at a step is NaN there."""
    expected = {f"obs/{key}": np.stack([o[key] for o in record["obs"]]) for key in ("t", "x", "u")}
    expected["action"] = np.stack(record["action"])
    expected["reward"] = np.asarray(record["reward"])
    for key, width in (("truth", 2), ("residual", 1), ("error", 2)):
        expected[f"info/{key}"] = np.stack(
            [info.get(key, np.full(width, np.nan)) for info in record["info"]]
        )
    return expected


def copied(mapping: dict) -> dict:
    return {
        key: np.array(value) if isinstance(value, np.ndarray) else value
        for key, value in mapping.items()
    }


def log_episode(env_class, directory, wrap=lambda env: env, **env_kwargs):
    """One logged episode of 50 steps and what the env returned at each step (copied then: an
    env may overwrite its arrays at the next step); ``wrap`` wraps the env before the logger."""
    env = EpisodeLogger(wrap(env_class(episode_steps=50, **env_kwargs)), directory, flush_every=16)
    original_step = env.step

    def step_and_copy(action):
        observation, reward, terminated, truncated, info = original_step(action)
        return copied(observation), reward, terminated, truncated, copied(info)

    env.step = step_and_copy
    record = run_logged_episode(env, seed=3)
    env.close()
    return env, record


def assert_logged(env, expected):
    for path in env.files:
        episode = read_episode(path)
        assert episode.num_steps == 50, path
        for name in SERIES:
            np.testing.assert_array_equal(
                episode.data[name], expected[name], err_msg=f"{path.name}: {name}"
            )


def test_a_row_per_step_takes_the_fast_path_and_logs_the_same_as_separate_arrays(tmp_path):
    shared, record = log_episode(SharedRowToyEnv, tmp_path / "shared")
    separate, separate_record = log_episode(ToyDelayEnv, tmp_path / "separate")
    assert shared._shared_row is not None and separate._shared_row is None
    expected = expected_series(record)
    for name, values in expected_series(separate_record).items():
        np.testing.assert_array_equal(expected[name], values, err_msg=name)  # the same episode
    assert_logged(shared, expected)
    assert_logged(separate, expected)


@pytest.mark.parametrize(
    "layouts",
    [
        ("row", "copies"),
        ("row", "mixed", "row", "wider", "row", "missing"),
        ("row", "row", "row", "wider", "wider", "missing", "copies", "row"),
        ("reused",),
        ("reused", "row", "copies"),
    ],
)
@pytest.mark.parametrize("env_class", [SharedRowToyEnv, "RowOnlyToyEnv"])
def test_steps_whose_arrays_do_not_share_the_row_are_logged_series_by_series(
    tmp_path, layouts, env_class
):
    env_class = globals()[env_class] if isinstance(env_class, str) else env_class
    env, record = log_episode(env_class, tmp_path, layouts=layouts)
    assert checked_keys(env) == ALL_KEYS
    assert env._plan_template.others == (env_class is SharedRowToyEnv)  # its scalar "diverged"
    assert_logged(env, expected_series(record))


def test_an_env_that_starts_with_separate_arrays_never_takes_the_fast_path(tmp_path):
    env, record = log_episode(SharedRowToyEnv, tmp_path, layouts=("copies", "row"))
    assert env._shared_row is None
    assert_logged(env, expected_series(record))


def test_what_qualifies_as_one_shared_row():
    row = np.empty((1, 12))
    flat = row[0]
    flat[:] = np.arange(12.0)
    base, offsets = shared_base_offsets([flat[3:5], flat[0:1], flat[8:12].reshape(2, 2)])
    assert base is row and offsets == [3, 0, 8]
    assert shared_base_offsets([]) is None
    assert shared_base_offsets([flat[0:2], flat[1:3]]) is None  # overlapping
    assert shared_base_offsets([flat[0:2], np.zeros(2)]) is None  # another base
    assert shared_base_offsets([flat[0:4:2]]) is None  # not contiguous
    assert shared_base_offsets([np.arange(12).reshape(1, 12)[0][:2]]) is None  # not float64
    assert shared_base_offsets([flat[0]]) is None  # a scalar, not a view
    assert shared_base_offsets([np.zeros((1, 200))[0][:2]]) is None  # mostly values not logged


class RowOnlyToyEnv(SharedRowToyEnv):
    """A :class:`SharedRowToyEnv` with no scalar in its info (no ``diverged``): every value it
    logs is in the row, so its steps take the leanest path."""

    def step(self, action):
        observation, reward, terminated, truncated, info = super().step(action)
        del info["diverged"]
        return observation, reward, terminated, truncated, info


class DoubledX(gym.ObservationWrapper):
    """From the third step on, every other step's ``x`` is replaced by a new array: what is
    logged must be this, not the value in the env's row."""

    def reset(self, **kwargs):
        self.steps = 0
        return super().reset(**kwargs)

    def step(self, action):
        self.steps += 1
        return super().step(action)

    def observation(self, observation):
        if getattr(self, "steps", 0) >= 3 and self.steps % 2:
            return {**observation, "x": 2.0 * observation["x"]}
        return observation


def pass_through_stack(env):
    return RecordEpisodeStatistics(
        TimeLimit(OrderEnforcing(PassiveEnvChecker(env)), max_episode_steps=1000)
    )


ALL_KEYS = ["t", "x", "u", "truth", "residual", "error"]


def checked_keys(logger):
    """The observation and info keys whose ``.base`` the fast path checks every step (the
    first observation array's first); None when the first step had no shared row."""
    shared = logger._shared_row
    if shared is None:
        return None
    return [shared.first_key, *shared.observation_keys, *shared.info_keys]


def log_counting_fast_steps(monkeypatch, env_class, directory, **kwargs):
    """:func:`log_episode`, with the number of steps that took the fast path and that did not."""
    taken = {"fast": 0, "series by series": 0}
    base_of = SharedRow.base_of

    def counting_base_of(self, observation, info):
        base = base_of(self, observation, info)
        taken["series by series" if base is None else "fast"] += 1
        return base

    monkeypatch.setattr(SharedRow, "base_of", counting_base_of)
    env, record = log_episode(env_class, directory, **kwargs)
    return env, record, taken


def test_behind_pass_through_wrappers_every_step_takes_the_fast_path(tmp_path, monkeypatch):
    env, record, taken = log_counting_fast_steps(
        monkeypatch, RowOnlyToyEnv, tmp_path, wrap=pass_through_stack
    )
    assert checked_keys(env) == ALL_KEYS and not env._plan_template.others
    assert taken == {"fast": 50, "series by series": 0}
    assert_logged(env, expected_series(record))


def test_a_wrapper_that_replaces_an_array_is_logged_as_it_returns(tmp_path, monkeypatch):
    env, record, taken = log_counting_fast_steps(
        monkeypatch, RowOnlyToyEnv, tmp_path, wrap=lambda env: pass_through_stack(DoubledX(env))
    )
    assert checked_keys(env) == ALL_KEYS
    assert taken == {"fast": 26, "series by series": 24}  # x doubled at steps 3, 5, ..., 49
    assert_logged(env, expected_series(record))  # the doubled x, which is not in the env's row


def test_each_episode_s_first_step_checks_the_places_in_the_row(tmp_path, monkeypatch):
    """An episode whose row has the first one's shape but other places is logged series by
    series: a fast step would copy each value into another series' slot."""
    env = EpisodeLogger(RowOnlyToyEnv(episode_steps=20), tmp_path, flush_every=16)
    run_logged_episode(env, seed=1)
    assert checked_keys(env) == ALL_KEYS
    env.env.layouts = ("reversed",)
    taken, base_of = [], SharedRow.base_of
    monkeypatch.setattr(
        SharedRow, "base_of", lambda self, *step: taken.append(1) or base_of(self, *step)
    )
    record = run_logged_episode(env, seed=2)
    env.close()
    assert env._plan is None and not taken  # no fast step was tried
    episode = read_episode(env.files[-1])
    for key in ("t", "x", "u"):
        np.testing.assert_array_equal(
            episode.data[f"obs/{key}"], np.stack([o[key] for o in record["obs"]]), err_msg=key
        )
    for key in ("truth", "residual", "error"):
        np.testing.assert_array_equal(
            episode.data[f"info/{key}"], np.stack([i[key] for i in record["info"]]), err_msg=key
        )
