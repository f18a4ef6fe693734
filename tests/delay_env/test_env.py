"""`DelayIdEnv` as a Gymnasium environment: registration, API conformance, seeding, errors,
divergence, reward, rendering and memory.

The environment contract is the README's (Using it) and the env's docstring. Every check
drives the env through its public API (``gym.make`` or the class) and compares with what the
contract says, computed independently where there is something to compute.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import quad

import delay_env
from delay_env import DelayIdEnv, load_scenario, scenario_to_dict

#: check_env's advice about unbounded or unnormalised Boxes: true of this env by design
#: (states are unbounded reals; the action is a delay in seconds), so not a failure
ADVISORY = ("symmetric and normalized", "infinity")


def builtin_dict(name: str, **changes) -> dict:
    d = scenario_to_dict(load_scenario(name))
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(d.get(key), dict):
            d[key].update(value)
        else:
            d[key] = value
    return d


def noisy_dict(**changes) -> dict:
    """example2 (smooth random input) with measurement noise."""
    return builtin_dict("example2", measurement={"noise_std": 0.05}, **changes)


def blowup_dict() -> dict:
    """x' = 3 x(t) + 5 x(t - 0.1): exponential growth at about 5.6/s, past |x| = 1e8 near 3.2 s."""
    return {
        "name": "blowup",
        "dt": 0.01,
        "duration": 20.0,
        "params": {"h": 0.1},
        "terms": [{"delay": 0.0, "A": [[3.0]]}, {"delay": "h", "A": [[5.0]]}],
        "initial": {"past": [1.0]},
        "unknown": {"h": {"guess": 0.1, "min": 0.0, "max": 1.0}},
    }


def env_kwargs(env_id: str) -> dict:
    return {} if delay_env.ENV_IDS[env_id] else {"scenario": "example1"}


def run(env, actions, seed):
    """Reset with `seed` and step through `actions`; everything returned, copied."""
    obs, info = env.reset(seed=seed)
    trace = [({k: v.copy() for k, v in obs.items()}, None, None, None, info["model"]["guess"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        trace.append(
            (
                {k: v.copy() for k, v in obs.items()},
                r,
                (term, trunc),
                {k: np.array(v, copy=True) for k, v in info.items()},
                None,
            )
        )
        if term or trunc:
            break
    return trace


def assert_traces_equal(a, b):
    assert len(a) == len(b)
    for (oa, ra, da, ia, ga), (ob, rb, db, ib, gb) in zip(a, b, strict=True):
        assert oa.keys() == ob.keys()
        for key in oa:
            assert np.array_equal(oa[key], ob[key], equal_nan=True), key
        assert ra == rb and da == db
        if ia is not None:
            assert ia.keys() == ib.keys()
            for key in ia:
                assert np.array_equal(ia[key], ib[key], equal_nan=True), key
        if ga is not None:
            assert np.array_equal(ga, gb)


def random_actions(env, count, seed=0):
    """`count` actions drawn uniformly inside the action space (a generator of our own)."""
    rng = np.random.default_rng(seed)
    space = env.action_space
    return [rng.uniform(space.low, space.high) for _ in range(count)]


# =========================================================================================
# registration and API conformance
# =========================================================================================
def test_registered_ids():
    """The four ids of the contract are registered, each with a vector entry point."""
    assert set(delay_env.ENV_IDS) == {
        "delay_env/Example1-v0",
        "delay_env/Example2-v0",
        "delay_env/Example3-v0",
        "delay_env/DelayID-v0",
    }
    for env_id in delay_env.ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.vector_entry_point is not None


@pytest.mark.parametrize("env_id", sorted(delay_env.ENV_IDS))
def test_check_env(env_id):
    """gymnasium's env checker passes on every id; the only warnings allowed are its advice
    about unbounded / unnormalised Boxes."""
    env = gym.make(env_id, **env_kwargs(env_id)).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVISORY)]
    assert not unexpected, unexpected
    env.close()


def test_check_env_with_rendering():
    env = gym.make("delay_env/Example3-v0", render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env)


def test_make_in_a_fresh_interpreter_without_importing_the_package():
    """``gym.make("delay_env:delay_env/Example1-v0")`` imports and registers the package by
    itself (a fresh subprocess, delay_env not imported before)."""
    code = textwrap.dedent(
        """
        import sys
        import gymnasium as gym
        assert "delay_env" not in sys.modules
        env = gym.make("delay_env:delay_env/Example1-v0")
        obs, info = env.reset(seed=0)
        obs, r, term, trunc, info = env.step(info["model"]["guess"])
        assert "delay_env" in sys.modules
        print(type(env.unwrapped).__name__, obs["t"][0])
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["DelayIdEnv", "0.001"]


def test_delayid_accepts_name_path_and_dict(tmp_path):
    """DelayID-v0 takes a built-in name, a TOML path or a parsed dict; all three give the same
    episode."""
    builtin = Path(delay_env.__file__).parent / "scenarios" / "example1.toml"
    path = tmp_path / "mine.toml"
    path.write_text(builtin.read_text(encoding="utf-8"), encoding="utf-8")
    actions = [np.array([0.8])] * 50
    traces = [
        run(gym.make("delay_env/DelayID-v0", scenario=s), actions, seed=3)
        for s in ("example1", str(path), builtin_dict("example1"))
    ]
    assert_traces_equal(traces[0], traces[1])
    assert_traces_equal(traces[0], traces[2])


def test_spaces_observation_and_info():
    """Dict observation of float64 arrays with the documented keys and shapes; a float64 Box
    action with the file's bounds in [unknown] order; reset info's model has no truth; step
    info has truth, residual, error; ``unwrapped.unknowns`` names the action entries."""
    env = gym.make("delay_env/Example2-v0")
    obs, info = env.reset(seed=0)
    assert set(obs) == {"t", "x", "xdot", "u", "udot"}
    assert all(v.dtype == np.float64 for v in obs.values())
    assert obs["t"].shape == (1,) and obs["x"].shape == (1,) and obs["u"].shape == (1,)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.unknowns == ("h1", "h2")
    assert env.action_space.dtype == np.float64
    np.testing.assert_array_equal(env.action_space.low, [0.0, 0.0])
    np.testing.assert_array_equal(env.action_space.high, [4.0, 5.0])
    model = info["model"]
    assert model["unknowns"] == ("h1", "h2")
    np.testing.assert_array_equal(model["guess"], [1.8, 2.7])
    assert model["dt"] == 0.005
    hidden = {p.name: p for p in model["scenario"].params}
    assert hidden["h1"].kind == "unknown" and math.isnan(hidden["h1"].value)
    assert hidden["a"].value == -0.1  # known parameters stay
    obs, reward, term, trunc, info = env.step(np.array([1.8, 2.7]))
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(info["truth"], [2.0, 3.0])
    np.testing.assert_allclose(info["error"], [0.2, 0.3], rtol=1e-12)
    assert info["residual"].shape == (1,)
    assert isinstance(reward, float) and term is False and trunc is False


def test_measurement_without_xdot_and_without_inputs():
    """``[measurement] xdot = false`` drops xdot from the observation; p = 0 has no u, udot."""
    env = DelayIdEnv(builtin_dict("example1", measurement={"xdot": False}))
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"t", "x"}
    assert env.observation_space.contains(obs)


def test_reset_guess_option():
    """``reset(options={"guess": {...}})`` overrides the guess; a bad option is a ValueError."""
    env = gym.make("delay_env/Example2-v0")
    _, info = env.reset(seed=0, options={"guess": {"h2": 4.5}})
    np.testing.assert_array_equal(info["model"]["guess"], [1.8, 4.5])
    for bad in (
        {"guess": {"nope": 1.0}},
        {"guess": {"h1": 9.0}},
        {"guess": {"h1": math.nan}},
        {"other": 1},
        "guess",
    ):
        with pytest.raises(ValueError):
            env.reset(seed=0, options=bad)


def test_random_guess_is_drawn_in_bounds_from_the_seed():
    """An [unknown] line without guess: the guess is uniform in [min, max] from the seed."""
    d = builtin_dict("example1")
    del d["unknown"]["h"]["guess"]
    env = DelayIdEnv(d)
    guesses = [env.reset(seed=s)[1]["model"]["guess"][0] for s in range(20)]
    assert all(0.0 <= g <= 2.0 for g in guesses) and len(set(guesses)) == 20
    assert env.reset(seed=7)[1]["model"]["guess"][0] == guesses[7]


# =========================================================================================
# seeding
# =========================================================================================
@pytest.mark.parametrize("scenario", ["example2", "noisy"])
def test_same_seed_same_episode_bit_for_bit(scenario):
    """Two envs reset with the same seed give identical observations, rewards and infos over
    200 steps of the same (varying) actions; another seed gives another episode (example2's
    input and the noise are drawn from the seed)."""
    d = noisy_dict() if scenario == "noisy" else "example2"
    env_a = gym.make("delay_env/DelayID-v0", scenario=d)
    env_b = gym.make("delay_env/DelayID-v0", scenario=d)
    actions = random_actions(env_a, 200)
    a = run(env_a, actions, seed=123)
    b = run(env_b, actions, seed=123)
    assert len(a) == 201
    assert_traces_equal(a, b)
    # the same env reset again with that seed: the same again
    assert_traces_equal(a, run(env_a, actions, seed=123))
    c = run(env_b, actions, seed=124)
    assert not np.array_equal(a[-1][0]["x"], c[-1][0]["x"])


# =========================================================================================
# bad input
# =========================================================================================
def test_unknown_env_id():
    """An unknown id is gymnasium's own error, naming what is missing."""
    with pytest.raises(gym.error.Error, match="Nope"):
        gym.make("delay_env/Nope-v0")


def test_unknown_kwarg_and_missing_scenario():
    """An unknown keyword is a TypeError naming it; DelayID-v0 without ``scenario`` and an
    unknown built-in are ValueErrors that say what is expected."""
    with pytest.raises(TypeError, match="foo"):
        gym.make("delay_env/Example1-v0", foo=1)
    with pytest.raises(ValueError, match="scenario"):
        gym.make("delay_env/DelayID-v0")
    with pytest.raises(ValueError, match="example1"):
        gym.make("delay_env/DelayID-v0", scenario="no_such_builtin")
    with pytest.raises(ValueError, match="method"):
        gym.make("delay_env/Example1-v0", method="midpoint")
    with pytest.raises(ValueError, match="render_mode"):
        DelayIdEnv("example1", render_mode="human")  # gym.make would wrap it in HumanRendering


BAD_ACTIONS = {
    "nan": np.array([math.nan, 3.0]),
    "inf": np.array([1.0, math.inf]),
    "shape_short": np.array([1.0]),
    "shape_2d": np.array([[1.0, 3.0]]),
    "scalar": np.float64(1.0),
    "below": np.array([-0.5, 3.0]),
    "above": np.array([1.0, 5.5]),
    "text": np.array(["a", "b"]),
}


@pytest.mark.parametrize("kind", sorted(BAD_ACTIONS))
def test_bad_action_is_one_clear_error_and_changes_nothing(kind):
    """A NaN, infinite, wrongly shaped, out-of-bounds or non-numeric action raises one
    ValueError that names the problem, and the env is as before: the next valid steps give
    exactly what they give without the bad call."""
    env_a = gym.make("delay_env/Example2-v0")
    env_b = gym.make("delay_env/Example2-v0")
    actions = random_actions(env_a, 30)
    ref = run(env_b, actions, seed=9)
    env_a.reset(seed=9)
    got = []
    for k, a in enumerate(actions):
        if k == 17:
            with pytest.raises(ValueError) as err:
                env_a.step(BAD_ACTIONS[kind])
            message = str(err.value)
            assert "\n" not in message
            if kind in ("nan", "inf"):
                assert "finite" in message
            elif kind.startswith("shape") or kind == "scalar":
                assert "shape" in message
            elif kind in ("below", "above"):
                assert "bounds" in message and ("h1" if kind == "below" else "h2") in message
        obs, r, term, trunc, info = env_a.step(a)
        got.append(
            (
                {k2: v.copy() for k2, v in obs.items()},
                r,
                (term, trunc),
                {k2: np.array(v, copy=True) for k2, v in info.items()},
                None,
            )
        )
    assert_traces_equal(got, ref[1:])


def test_action_at_the_bounds_is_accepted():
    env = gym.make("delay_env/Example2-v0")
    env.reset(seed=0)
    env.step(env.action_space.low.copy())
    env.step(env.action_space.high.copy())


def test_bad_action_with_noise_changes_nothing():
    """With measurement noise, a rejected action must leave the noise stream alone too, also
    on the step where a new block of noise is due (step 1024 of the episode)."""
    d = noisy_dict()
    env_a, env_b = DelayIdEnv(d), DelayIdEnv(d)
    guess = env_b.reset(seed=5)[1]["model"]["guess"]
    env_a.reset(seed=5)
    for k in range(1030):
        if k == 1023:
            with pytest.raises(ValueError):
                env_a.step(np.array([math.nan, 1.0]))
        oa = env_a.step(guess)[0]
        ob = env_b.step(guess)[0]
        assert np.array_equal(oa["x"], ob["x"]), k


def test_step_after_the_end_and_before_reset():
    """Stepping a finished episode raises RuntimeError (the class), or gymnasium's
    ResetNeeded before the first reset (through gym.make)."""
    env = DelayIdEnv(builtin_dict("example1", duration=0.01))
    with pytest.raises(RuntimeError):
        env.step(np.array([1.0]))
    env.reset(seed=0)
    for _ in range(9):
        assert env.step(np.array([1.0]))[3] is False
    *_, trunc, _ = env.step(np.array([1.0]))
    assert trunc is True
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([1.0]))
    env.reset()
    env.step(np.array([1.0]))  # a new episode runs again
    with pytest.raises(gym.error.ResetNeeded):
        gym.make("delay_env/Example1-v0").step(np.array([1.0]))


def test_divergence_terminates_cleanly():
    """x' = 3x + 5x(t - 0.1) blows up: the episode ends with terminated=True and
    info["diverged"] True, the observation still finite and beyond the bound 1e8 (no NaN, no
    exception); the growth agrees with the characteristic root s = 3 + 5 e^{-0.1 s}."""
    env = gym.make("delay_env/DelayID-v0", scenario=blowup_dict())
    obs, _ = env.reset(seed=0)
    xs = []
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(np.array([0.1]))
        xs.append(obs["x"][0])
        if term or trunc:
            break
    assert term is True and trunc is False
    assert info["diverged"] is True
    assert np.isfinite(obs["x"]).all() and np.isfinite(r)
    assert abs(obs["x"][0]) > 1e8 and abs(xs[-2]) <= 1e8
    from scipy.optimize import brentq

    s = brentq(lambda s: s - 3 - 5 * math.exp(-0.1 * s), 0, 20)
    rate = math.log(xs[-1] / xs[-101]) / 1.0  # over the last second
    assert rate == pytest.approx(s, rel=1e-3)
    with pytest.raises(RuntimeError):
        env.step(np.array([0.1]))


def test_divergence_bound_is_an_argument():
    env = gym.make("delay_env/DelayID-v0", scenario=blowup_dict(), divergence_bound=10.0)
    env.reset(seed=0)
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(np.array([0.1]))
        if term:
            break
    assert term and info["diverged"] and 10.0 < obs["x"][0] < 100.0


# =========================================================================================
# reward
# =========================================================================================
def reward_dict() -> dict:
    """Example 1 with a sine delay h(t) = 1 + 0.2 sin(0.5 t) and a0 both unknown."""
    d = builtin_dict("example1", duration=5.0, dt=0.01)
    d["params"]["h"] = {"mean": 1.0, "amplitude": 0.2, "omega": 0.5, "phase": 0.0}
    d["unknown"] = {
        "h": {"guess": 0.8, "min": 0.0, "max": 2.0},
        "a0": {"guess": 0.0, "min": -2.0, "max": 2.0},
    }
    return d


def test_return_is_minus_the_integral_of_the_normalised_error():
    """The return equals -sum_k dt * mean_c error_c(t_k+1) / (max_c - min_c), computed here
    from info["error"]; info["error"] is |action - truth| with the truth h(t) itself; and the
    return is within the Riemann-sum bound T dt max|h'| / (2 (max - min)) of minus the exact
    integral of the normalised error of the held (piecewise-constant) action (scipy quad)."""
    d = reward_dict()
    env = gym.make("delay_env/DelayID-v0", scenario=d)
    obs, info = env.reset(seed=0)
    dt, span = 0.01, np.array([2.0, 4.0])
    rng = np.random.default_rng(1)
    total, iae_from_info = 0.0, 0.0
    held, t0s = [], []
    done = False
    while not done:
        t0 = obs["t"][0]
        a = np.array([1.0 + 0.5 * math.sin(3 * t0), -0.5]) + rng.uniform(-0.05, 0.05, 2)
        obs, r, term, trunc, info = env.step(a)
        done = term or trunc
        t1 = obs["t"][0]
        h = 1.0 + 0.2 * math.sin(0.5 * t1)
        np.testing.assert_allclose(info["truth"], [h, -0.5], rtol=0, atol=1e-15)
        np.testing.assert_allclose(info["error"], np.abs(a - [h, -0.5]), rtol=0, atol=1e-15)
        total += r
        iae_from_info += dt * np.mean(info["error"] / span)
        held.append(a), t0s.append(t0)
    assert len(held) == 500
    assert total == pytest.approx(-iae_from_info, rel=1e-12)
    exact = 0.0
    for a, t0 in zip(held, t0s, strict=True):
        e_h = quad(
            lambda t, a=a: abs(a[0] - 1.0 - 0.2 * math.sin(0.5 * t)), t0, t0 + dt, epsabs=1e-14
        )[0]
        exact += 0.5 * (e_h / 2.0 + dt * abs(a[1] + 0.5) / 4.0)
    bound = 5.0 * dt * 0.1 / (2 * 2.0) / 2  # only h varies; mean over two unknowns
    assert abs(total + exact) <= bound * 1.01
    assert total < 0


def test_perfect_estimate_gets_zero_reward():
    env = gym.make("delay_env/Example1-v0")
    env.reset(seed=0)
    for _ in range(10):
        _, r, *_ = env.step(np.array([1.0]))
        assert r == 0.0


# =========================================================================================
# rendering and memory
# =========================================================================================
def test_render_rgb_array():
    """``render_mode="rgb_array"`` returns an (H, W, 3) uint8 image that shows something."""
    env = gym.make("delay_env/Example1-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(300):
        env.step(np.array([0.9]))
    img = env.render()
    assert isinstance(img, np.ndarray) and img.dtype == np.uint8
    assert img.ndim == 3 and img.shape[2] == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 0
    env.close()


def test_render_without_mode_returns_none():
    env = DelayIdEnv("example1")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None


@pytest.mark.parametrize("name", ["example1", "example2", "example3"])
def test_history_is_bounded_by_the_longest_delay_not_the_duration(name):
    """The history ring holds O(h_max/dt) points: its length is the same for a 10 s and a
    10,000 s episode, and below 2 (h_max/dt + 4) (the power of two above h_max/dt + 4)."""
    lengths = []
    for duration in (10.0, 10_000.0):
        env = gym.make("delay_env/DelayID-v0", scenario=builtin_dict(name, duration=duration))
        lengths.append(env.unwrapped._plant.hist.shape[0])
        sc = env.unwrapped.scenario
    assert lengths[0] == lengths[1]
    assert sc.h_max / sc.dt + 4 <= lengths[0] < 2 * (sc.h_max / sc.dt + 4)


def test_long_episode_wraps_the_ring_and_stays_correct():
    """Example 1 at dt = 0.01 with its 256-point ring, run 50 s (about 20 ring lengths):
    x(t) keeps matching a reference that keeps the whole trajectory (`simulate`)."""
    d = builtin_dict("example1", dt=0.01, duration=50.0)
    env = DelayIdEnv(d)
    env.reset(seed=0)
    xs = [env.step(np.array([1.0]))[0]["x"][0] for _ in range(5000)]
    tr = delay_env.simulate(load_scenario(d))
    np.testing.assert_array_equal(np.array(xs), tr.x[1:, 0])
    assert env._plant.hist.shape[0] < 300


def test_an_episode_logger_copies_the_env_s_row_alone_and_a_subclass_s_arrays_as_returned(
    tmp_path, monkeypatch
):
    """The logger finds at the first step that every array is a slice of one row and copies the
    row alone each step, through ``gym.make``'s wrappers; a subclass that replaces ``x`` by a new
    array at every even step is logged with its ``x`` there, not the row's."""
    from logging_tools import EpisodeLogger, read_episode
    from logging_tools.buffers import SharedRow

    class Rescaled(DelayIdEnv):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            if self._plant.kstep[0] % 2 == 0:
                obs = {**obs, "x": 2.0 * obs["x"]}
            return obs, reward, terminated, truncated, info

    fast_steps = []  # per step, whether every array was a view of the step's row
    base_of = SharedRow.base_of

    def recording_base_of(self, observation, info):
        base = base_of(self, observation, info)
        fast_steps.append(base is not None)
        return base

    monkeypatch.setattr(SharedRow, "base_of", recording_base_of)
    scenario = builtin_dict("example1", duration=0.05)
    for env, doubled in (
        (gym.make("delay_env/DelayID-v0", scenario=scenario), False),
        (Rescaled(scenario), True),
    ):
        fast_steps.clear()
        logger = EpisodeLogger(env, tmp_path / str(doubled), ("mcap",), flush_every=16)
        obs, info = logger.reset(seed=0)
        xs = []
        for _ in range(50):
            obs, _, terminated, truncated, info = logger.step(info.get("truth", np.ones(1)))
            xs.append(obs["x"].copy())
        logger.close()
        assert terminated or truncated
        assert logger._shared_row is not None
        assert fast_steps == [not doubled or step % 2 == 1 for step in range(1, 51)]
        logged = read_episode(logger.files[0]).data["obs/x"]
        np.testing.assert_array_equal(logged, np.stack(xs))  # what step returned
