"""Properties of the simulation over random valid scenarios (hypothesis).

The scenarios come from `strategies.valid_scenario_dicts` (every form of the file format; with
``stable=True`` each plant is delay-independently stable, so its state stays bounded). For
each: the env never raises on valid actions, everything it returns stays finite, the same
seed repeats the episode bit for bit, a batch of two equals two single envs, and the history
ring is sized by the longest delay, not the episode.
"""

from __future__ import annotations

import copy

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import valid_scenario_dicts  # this folder's (pytest puts it on sys.path)

from delay_env import DelayIdEnv, DelayIdVectorEnv, load_scenario
from logging_tools.buffers import shared_base_offsets

#: steps per example: "a few hundred" (episodes are at most 3 s, so often all of it)
MAX_STEPS = 300

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])


def random_action(env, rng):
    space = env.action_space
    return rng.uniform(space.low, space.high) if space.shape[0] else np.zeros(0)


@settings(max_examples=120, **SETTINGS)
@given(
    d=valid_scenario_dicts(max_states=3, max_inputs=2, stable=True), seed=st.integers(0, 2**31 - 1)
)
def test_stable_scenarios_run_and_stay_finite(d, seed):
    """A few hundred steps of random in-bounds actions: no exception, no divergence, every
    observation, reward and info entry finite (the residual and error once an action was
    given), the time advancing by dt, and the observation inside its space."""
    env = DelayIdEnv(d)
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    assert all(np.isfinite(v).all() for v in obs.values())
    guess = info["model"]["guess"]
    assert env.action_space.contains(guess) or guess.size == 0
    rng = np.random.default_rng(seed)
    dt = env.scenario.dt
    for k in range(min(MAX_STEPS, env.scenario.n_steps)):
        obs, reward, term, trunc, info = env.step(random_action(env, rng))
        assert not term, "a stable plant diverged"
        assert np.isfinite(reward)
        assert all(np.isfinite(v).all() for v in obs.values()), obs
        if env.action_space.shape[0]:
            for key in ("truth", "residual", "error"):
                assert np.isfinite(info[key]).all(), (key, info[key])
        assert abs(obs["t"][0] - (k + 1) * dt) <= 1e-9 * max(1.0, (k + 1) * dt)
        if trunc:
            break
    assert np.abs(obs["x"]).max() < 1e6


@settings(max_examples=40, **SETTINGS)
@given(
    d=valid_scenario_dicts(max_states=3, max_inputs=2, stable=True), seed=st.integers(0, 2**31 - 1)
)
def test_same_seed_same_episode_and_batch_equals_singles(d, seed):
    """Reset twice with one seed: identical episodes. A vector env of two sub-envs reset with
    `seed` equals single envs reset with seed and seed + 1, step for step (within the first
    episode)."""
    steps = min(100, load_scenario(d).n_steps)
    rng = np.random.default_rng(seed)
    env = DelayIdEnv(d)
    actions = [np.stack([random_action(env, rng) for _ in range(2)]) for _ in range(steps)]

    def single(i, s):
        obs, _ = env.reset(seed=s)
        out = [obs]
        for a in actions:
            out.append(env.step(a[i])[0])
        return out

    first, again, second = single(0, seed), single(0, seed), single(1, seed + 1)
    for a, b in zip(first, again, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    venv = DelayIdVectorEnv(2, d)
    obs, _ = venv.reset(seed=seed)
    rows = [obs]
    for a in actions:
        rows.append(venv.step(a)[0])
    for k, row in enumerate(rows):
        for key in row:
            assert np.array_equal(row[key][0], first[k][key]), (k, key)
            assert np.array_equal(row[key][1], second[k][key]), (k, key)


@settings(max_examples=60, **SETTINGS)
@given(d=valid_scenario_dicts(max_states=3, max_inputs=2, stable=True))
def test_history_length_depends_on_h_max_not_duration(d):
    """The ring holds ceil(h_max / dt) + 4 points rounded up to a power of two, whatever the
    duration."""
    longer = copy.deepcopy(d)
    longer["duration"] = d["duration"] * 1000
    a, b = DelayIdEnv(d), DelayIdEnv(longer)
    sc = a.scenario
    assert a._plant.hist.shape[0] == b._plant.hist.shape[0]
    needed = np.ceil(sc.h_max / sc.dt) + 4
    assert needed <= a._plant.hist.shape[0] < 2 * needed


def _places(
    arrays: dict[str, np.ndarray], base: np.ndarray
) -> dict[str, tuple[int, tuple[int, ...]]]:
    start = base.__array_interface__["data"][0]
    return {
        key: (array.__array_interface__["data"][0] - start, array.shape)
        for key, array in arrays.items()
    }


@settings(max_examples=40, **SETTINGS)
@given(d=valid_scenario_dicts(max_states=3, max_inputs=2, stable=True), seed=st.integers(0, 2**16))
def test_every_step_returns_views_of_one_fresh_row_at_the_same_places(d, seed):
    """Each step's observation and info arrays are slices of one new row, each at the same
    place every step: what an episode logger checks to copy the row alone."""
    env = DelayIdEnv(d)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    bases, first_places = [], None
    for _ in range(min(40, env.scenario.n_steps)):
        obs, _, terminated, truncated, info = env.step(random_action(env, rng))
        arrays = {
            **{f"obs/{k}": v for k, v in obs.items()},
            **{f"info/{k}": info[k] for k in ("truth", "residual", "error")},
        }
        base = arrays["obs/t"].base
        assert all(array.base is base for array in arrays.values())
        assert all(base is not earlier for earlier in bases)  # made for this step
        places = _places(arrays, base)
        assert places == (first_places or places)
        assert shared_base_offsets(list(arrays.values()))[0] is base  # what the logger finds
        first_places, bases = places, [*bases, base]
        if terminated or truncated:
            break
