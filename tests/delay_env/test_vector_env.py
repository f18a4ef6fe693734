"""`DelayIdVectorEnv`: ``gym.make_vec`` gives the native batched env, and sub-env i of a vector
env reset with seed s is, step for step and bit for bit, the single `DelayIdEnv` reset with
seed s + i -- through NEXT_STEP autoresets at truncation and at divergence, with random inputs
and with measurement noise.

The single envs are the reference: the contract says the vector env is N of them.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import delay_env
from delay_env import DelayIdEnv, DelayIdVectorEnv, load_scenario, scenario_to_dict


def example2_dict(duration: float, noise_std: float = 0.0) -> dict:
    d = scenario_to_dict(load_scenario("example2"))
    d["duration"] = duration
    d["measurement"]["noise_std"] = noise_std
    return d


def blowup_dict(duration: float = 4.0) -> dict:
    """x' = 3 x + 5 x(t - 0.1): diverges (|x| > 1e8) near t = 3.2 s."""
    return {
        "name": "blowup",
        "dt": 0.01,
        "duration": duration,
        "params": {"h": 0.1},
        "terms": [{"delay": 0.0, "A": [[3.0]]}, {"delay": "h", "A": [[5.0]]}],
        "initial": {"past": [1.0]},
        "input": {"kind": "zero"},
        "unknown": {"h": {"min": 0.0, "max": 1.0}},  # guess drawn from the seed
    }


def mixed_blowup_dict() -> dict:
    """Diverges or not depending on the sub-env's input: x' = 0.2 x + u(t), u piecewise
    constant, drawn from the seed; with the bound at 1.5 some sub-envs end early."""
    return {
        "name": "mixed",
        "dt": 0.01,
        "duration": 3.0,
        "terms": [{"delay": 0.0, "A": [[0.2]], "B": [[1.0]]}],
        "input": {"kind": "piecewise_constant", "amplitude": 1.0, "hold": 0.5},
        "initial": {"past": [0.0]},
    }


def actions_for(space, rng):
    return rng.uniform(space.low, space.high)


def compare_with_singles(scenario, num_envs, seed, steps, *, divergence_bound=None):
    """Step a vector env and num_envs single envs side by side and assert they agree exactly;
    returns how many autoresets happened."""
    kwargs = {} if divergence_bound is None else {"divergence_bound": divergence_bound}
    venv = gym.make_vec("delay_env/DelayID-v0", num_envs=num_envs, scenario=scenario, **kwargs)
    assert isinstance(venv, DelayIdVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    singles = [DelayIdEnv(scenario, **kwargs) for _ in range(num_envs)]
    obs, infos = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        o, info = env.reset(seed=seed + i)
        for key in o:
            assert np.array_equal(obs[key][i], o[key]), key
        assert infos["_model"][i]
        assert np.array_equal(infos["model"][i]["guess"], info["model"]["guess"])
    rng = np.random.default_rng(seed)
    done = np.zeros(num_envs, dtype=bool)
    autoresets = 0
    for _ in range(steps):
        actions = np.stack([actions_for(env.action_space, rng) for env in singles])
        obs, rewards, terms, truncs, infos = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                # NEXT_STEP: this step resets sub-env i (its action ignored)
                o, info = env.reset()
                autoresets += 1
                assert infos["_model"][i]
                assert np.array_equal(infos["model"][i]["guess"], info["model"]["guess"])
                t = np.linspace(-1.0, 1.0, 7)
                assert np.array_equal(
                    infos["model"][i]["input"].value(t), info["model"]["input"].value(t)
                )
                r, term, trunc = 0.0, False, False
                assert np.isnan(infos["error"][i]).all()
            else:
                o, r, term, trunc, info = env.step(actions[i])
                if "_model" in infos:
                    assert not infos["_model"][i]
                for key in ("truth", "residual", "error"):
                    assert np.array_equal(infos[key][i], info[key], equal_nan=True), key
                assert bool(infos.get("diverged", np.zeros(num_envs, bool))[i]) == bool(
                    info.get("diverged", False)
                )
            for key in o:
                assert np.array_equal(obs[key][i], o[key]), key
            assert rewards[i] == r
            assert terms[i] == term and truncs[i] == trunc
            done[i] = term or trunc
    venv.close()
    return autoresets


# =========================================================================================
def test_make_vec_gives_the_native_vector_env():
    """gym.make_vec on every id (DelayID-v0 with a scenario) gives `DelayIdVectorEnv` with
    the single spaces batched on axis 0."""
    for env_id, builtin in delay_env.ENV_IDS.items():
        kwargs = {} if builtin else {"scenario": "example3"}
        venv = gym.make_vec(env_id, num_envs=5, **kwargs)
        assert isinstance(venv, DelayIdVectorEnv) and venv.num_envs == 5
        single = gym.make(env_id, **kwargs)
        assert venv.single_observation_space == single.observation_space
        assert venv.single_action_space == single.action_space
        obs, infos = venv.reset(seed=0)
        assert venv.observation_space.contains(obs)
        assert all(v.shape[0] == 5 for v in obs.values())
        actions = venv.action_space.sample()
        obs, rewards, terms, truncs, infos = venv.step(actions)
        assert rewards.shape == (5,) and terms.dtype == bool and truncs.dtype == bool
        assert infos["truth"].shape == (5, single.action_space.shape[0])
        venv.close()


@pytest.mark.parametrize("noise_std", [0.0, 0.05], ids=["random_input", "noisy"])
def test_vector_equals_single_envs_with_autoreset(noise_std):
    """example2 (a smooth random input drawn per sub-env from its seed), 0.2 s episodes
    (40 steps): 4 sub-envs against 4 single envs reset with seeds 7 + i, 130 steps of random
    actions, three NEXT_STEP autoresets each; with noise the noise streams agree too."""
    autoresets = compare_with_singles(example2_dict(0.2, noise_std), 4, 7, 130)
    assert autoresets == 4 * 3


def test_vector_equals_single_envs_long_noisy_episode():
    """Across a refill of the noise block (1,024 steps): 2 sub-envs, 1,100 steps."""
    compare_with_singles(example2_dict(10.0, 0.05), 2, 3, 1100)


def test_vector_equals_single_envs_through_divergence():
    """Sub-envs that diverge end with terminated (and infos["diverged"]) on the same step as
    their single envs, are reset on the next step, and go on matching; others run to
    truncation."""
    autoresets = compare_with_singles(mixed_blowup_dict(), 6, 11, 700, divergence_bound=1.5)
    assert autoresets >= 6


def test_diverged_infos_and_masks():
    venv = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario=blowup_dict())
    venv.reset(seed=0)
    actions = np.full((3, 1), 0.1)
    for _ in range(400):
        obs, rewards, terms, truncs, infos = venv.step(actions)
        if terms.any():
            break
    assert terms.all() and not truncs.any()
    assert infos["diverged"].all() and infos["_diverged"].all()
    assert np.isfinite(obs["x"]).all()
    obs, rewards, terms, truncs, infos = venv.step(actions)
    assert np.all(obs["t"] == 0.0) and np.all(rewards == 0.0) and infos["_model"].all()


def test_vector_seeding():
    """reset(seed=s) twice gives the same batch; a list of seeds seeds each sub-env."""
    d = example2_dict(1.0)
    a = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario=d)
    b = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario=d)
    oa, _ = a.reset(seed=[5, 6, 7])
    ob, _ = b.reset(seed=5)
    acts = np.tile([1.8, 2.7], (3, 1))
    for _ in range(50):
        oa = a.step(acts)[0]
        ob = b.step(acts)[0]
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    assert not np.array_equal(oa["x"][0], oa["x"][1])
    with pytest.raises(ValueError):
        a.reset(seed=[1, 2])


def bad_actions(bad, good):
    wrong = good.copy()
    if bad == "nan":
        wrong[2, 0] = math.nan
    elif bad == "below":
        wrong[1, 1] = -1.0
    elif bad == "first":
        wrong[0, 0] = math.inf
    else:
        wrong = good[:2]
    return wrong


@pytest.mark.parametrize("bad", ["nan", "below", "first", "shape"])
def test_vector_bad_action_changes_nothing(bad):
    """One bad row (NaN in sub-env 2, out of bounds in 1, inf in 0) or a wrong shape: a
    ValueError, and no sub-env moves: the next valid steps equal those of a vector env that
    never saw the bad call."""
    d = example2_dict(1.0)
    a = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario=d)
    b = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario=d)
    a.reset(seed=1)
    b.reset(seed=1)
    good = np.tile([1.8, 2.7], (3, 1))
    for _ in range(20):
        a.step(good), b.step(good)
    with pytest.raises(ValueError):
        a.step(bad_actions(bad, good))
    for _ in range(10):
        ra, rb = a.step(good), b.step(good)
        assert all(np.array_equal(ra[0][k], rb[0][k]) for k in ra[0])
        assert np.array_equal(ra[1], rb[1])


def test_vector_bad_action_with_noise_changes_nothing():
    """With noise, a rejected action on the step where a new noise block is due (step 1,024)
    leaves the noise streams alone: the next steps equal a vector env that never saw it."""
    d = example2_dict(10.0, 0.05)
    a = gym.make_vec("delay_env/DelayID-v0", num_envs=2, scenario=d)
    b = gym.make_vec("delay_env/DelayID-v0", num_envs=2, scenario=d)
    a.reset(seed=4)
    b.reset(seed=4)
    good = np.tile([1.8, 2.7], (2, 1))
    for _ in range(1023):
        a.step(good), b.step(good)
    wrong = good.copy()
    wrong[0, 1] = math.nan
    with pytest.raises(ValueError):
        a.step(wrong)
    for _ in range(5):
        oa, ob = a.step(good)[0], b.step(good)[0]
        assert np.array_equal(oa["x"], ob["x"]) and np.array_equal(oa["xdot"], ob["xdot"])


@pytest.mark.parametrize(
    "bad, names",
    [
        ("first", "sub-env 0: action.0. .h1. is inf"),
        pytest.param("nan", "sub-env 2: action.0. .h1. is nan"),
        pytest.param("below", "sub-env 1: action.1. .h2. = -1.0 is outside"),
        ("shape", "shape"),
    ],
)
def test_vector_bad_action_message_names_the_sub_env(bad, names):
    venv = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario=example2_dict(1.0))
    venv.reset(seed=1)
    with pytest.raises(ValueError, match=names):
        venv.step(bad_actions(bad, np.tile([1.8, 2.7], (3, 1))))


def test_num_envs_and_render_checked():
    with pytest.raises(ValueError):
        DelayIdVectorEnv(0, "example1")
    with pytest.raises(ValueError):
        DelayIdVectorEnv(2, "example1", render_mode="rgb_array")


@pytest.mark.parametrize("name", ["example1", "example2", "example3"])
def test_sub_envs_at_different_grid_points_step_as_single_plants(name):
    """The batch step groups sub-envs by grid point (`delay_env.core`, "Batch step"); sub-envs
    held back for different numbers of steps sit at 7 distinct grid points (more than
    `core.MAX_GROUPS`, so some are stepped alone) and each still gives, bit for bit, the rows
    of a plant of its own stepped as often with the same estimates."""
    from gymnasium.utils import seeding

    from delay_env import core
    from delay_env.plant import Plant

    sc = load_scenario(name)
    N = 7
    assert N > core.MAX_GROUPS
    batch = Plant(sc, N)
    batch_rngs = [seeding.np_random(10 + i)[0] for i in range(N)]
    singles = [Plant(sc, 1) for _ in range(N)]
    single_rngs = [[seeding.np_random(10 + i)[0]] for i in range(N)]
    rows = batch.reset(batch_rngs)
    for i in range(N):
        np.testing.assert_array_equal(singles[i].reset(single_rngs[i])[0], rows[i])
    low = np.array([u.low for u in sc.unknowns for _ in range(u.size)])
    high = np.array([u.high for u in sc.unknowns for _ in range(u.size)])
    rng = np.random.default_rng(0)
    for step in range(60):
        mask = np.arange(N) <= step  # sub-env i starts at step i: 7 grid points apart
        theta = low + (high - low) * rng.random((N, sc.action_size))
        rows = batch.step(theta, batch_rngs, mask)
        assert len(set(batch.kstep[mask].tolist())) == min(step + 1, N)
        for i in np.flatnonzero(mask):
            own = singles[i].step(theta[i : i + 1], single_rngs[i])[0]
            np.testing.assert_array_equal(own, rows[i])
        assert np.isnan(rows[~mask]).all()
