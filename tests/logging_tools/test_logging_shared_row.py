"""The shared-row fast path: an env whose arrays are slices of one row per step is logged with one
copy per step, and logs exactly what the per-series path logs, step by step; an env that declares
that layout (``ROW_VIEWS``) has fewer arrays checked, but only behind pass-through wrappers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, RecordEpisodeStatistics, TimeLimit
from logging_toy_envs import SharedRowToyEnv, ToyDelayEnv, run_logged_episode

from logging_tools import EpisodeLogger, read_episode
from logging_tools.wrappers import ROW_VIEWS, declares_row_views, shared_base_offsets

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
    assert shared._uses_shared_row and not separate._uses_shared_row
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
    assert env._uses_shared_row
    assert (env._hot_row_plan is None) == (
        env_class is SharedRowToyEnv
    )  # scalars: the general path
    assert_logged(env, expected_series(record))


def test_an_env_that_starts_with_separate_arrays_never_takes_the_fast_path(tmp_path):
    env, record = log_episode(SharedRowToyEnv, tmp_path, layouts=("copies", "row"))
    assert not env._uses_shared_row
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


class DeclaredRowToyEnv(RowOnlyToyEnv):
    """A :class:`RowOnlyToyEnv` of one layout, ``"row"``, that declares it (``ROW_VIEWS``)."""

    metadata = {**SharedRowToyEnv.metadata, ROW_VIEWS: True}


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


def checked_keys(logger):
    """The observation and info keys whose ``.base`` the fast path checks every step, after the
    first observation array's; None when the fast path does not apply."""
    plan = logger._hot_row_plan
    if plan is None:
        return None
    return [] if plan[5] is None else [*plan[5], *plan[6]]


def test_the_declaration_is_seen_through_pass_through_wrappers_only():
    declared = DeclaredRowToyEnv()
    assert declares_row_views(declared) and declares_row_views(pass_through_stack(declared))
    assert not declares_row_views(SharedRowToyEnv())
    assert not declares_row_views(DoubledX(declared))
    assert not declares_row_views(pass_through_stack(DoubledX(declared)))

    class CountingTimeLimit(TimeLimit):  # a subclass may change what passes
        pass

    assert not declares_row_views(CountingTimeLimit(declared, max_episode_steps=10))
    undeclared = DeclaredRowToyEnv()
    undeclared.metadata = {ROW_VIEWS: "yes"}  # only True declares
    assert not declares_row_views(undeclared)


def test_a_declared_env_has_one_array_checked_per_step_and_is_logged_the_same(tmp_path):
    env, record = log_episode(DeclaredRowToyEnv, tmp_path / "declared", wrap=pass_through_stack)
    assert env._uses_shared_row and checked_keys(env) == []
    assert_logged(env, expected_series(record))
    undeclared, _ = log_episode(RowOnlyToyEnv, tmp_path / "undeclared", wrap=pass_through_stack)
    assert checked_keys(undeclared) == ["x", "u", "truth", "residual", "error"]


def test_a_wrapper_that_replaces_an_array_of_a_declared_env_is_logged_as_it_returns(tmp_path):
    env, record = log_episode(
        DeclaredRowToyEnv, tmp_path, wrap=lambda env: pass_through_stack(DoubledX(env))
    )
    assert checked_keys(env) == ["x", "u", "truth", "residual", "error"]
    assert_logged(env, expected_series(record))  # the doubled x, which is not in the env's row
