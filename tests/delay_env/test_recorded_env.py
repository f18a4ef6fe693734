"""The recorded-data environment: the `DelayID-v0` contract stepping through a file's samples.

Data come from `recorded_cases` (an independent solver, sampled as an instrument would); the
core's sampled input and recorded past are checked against exact functions.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env
from recorded_cases import CASES
from scipy.integrate import quad

import delay_env
from delay_env import DataError, RecordedEnv, RecordedVectorEnv, ScenarioError, core, load_scenario
from delay_env.recorded import find_segments, past_steps
from delay_env.signals import pack_signals, sampled_input, signal_capacity

ADVISORY = ("symmetric and normalized", "infinity", "-infinity", "too high", "too low")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A model of the one-state case, and its data at ts = 0.01 (x and u only)."""
    folder = tmp_path_factory.mktemp("recorded")
    case = CASES["state_input"]
    model = case.write_model(folder / "model.toml")
    data = case.write_csv(folder / "run.csv", ts=0.01)
    return {"model": model, "data": str(data), "folder": folder, "case": case}


# -- the core's sampled input and recorded past ------------------------------------------
def test_sampled_input_is_the_cubic_spline_and_integrates_exactly():
    """A smooth sampled input: u and u' of the Hermite through the spline's slopes (4th order
    in the step) and its prefix integrals exact on that interpolant (checked by quadrature of
    the numpy evaluation, and against sin)."""
    sc = load_scenario(CASES["state_input"].model_table)
    dt = 0.01
    t0 = -0.5
    grid = t0 + dt * np.arange(200)
    signal = sampled_input(t0, dt, np.sin(1.3 * grid)[:, None])
    capacity = signal_capacity(sc, [signal])
    pi, pf = core.pack_plant(dataclass_with_dt(sc, dt), **capacity._asdict())
    row = pack_signals([signal], capacity, 1)[0]
    u, du, p0, p1 = (np.empty(1) for _ in range(4))
    for s in np.linspace(-0.45, 1.45, 41):
        core.input_value(row, s, s + 1.0, pi, pf, u, du)
        assert abs(u[0] - np.sin(1.3 * s)) < 1e-9 and abs(du[0] - 1.3 * np.cos(1.3 * s)) < 1e-7
        assert u[0] == pytest.approx(signal.value(s)[0], abs=1e-15)
        core.input_prefix(row, s, pi, pf, p0, p1)
        exact0 = piecewise_integral(lambda r: signal.value(r)[:, 0], s, dt, t0)
        exact1 = piecewise_integral(lambda r: r * signal.value(r)[:, 0], s, dt, t0)
        assert abs(p0[0] - exact0) < 1e-14 and abs(p1[0] - exact1) < 1e-14


def piecewise_integral(g, s, dt, t0):
    """int_0^s g by Gauss-Legendre (4 nodes: exact for the degree <= 7 pieces) on each interval
    between the samples t0 + k dt."""
    nodes, weights = np.polynomial.legendre.leggauss(4)
    lo, hi = sorted((0.0, s))
    cuts = t0 + dt * np.arange(math.ceil((lo - t0) / dt), math.floor((hi - t0) / dt) + 1)
    edges = np.unique(np.concatenate([[lo, hi], cuts[(cuts > lo) & (cuts < hi)]]))
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        r = 0.5 * (a + b) + 0.5 * (b - a) * nodes
        total += 0.5 * (b - a) * float(np.dot(weights, g(r)))
    return total if s >= 0 else -total


def test_held_input_is_right_continuous_and_integrates_its_levels():
    sc = load_scenario(CASES["fopdt_delay"].model_table)
    signal = sampled_input(0.0, 0.1, np.array([[0.0], [1.0], [1.0], [3.0]]), hold=[True])
    capacity = signal_capacity(sc, [signal])
    pi, pf = core.pack_plant(dataclass_with_dt(sc, 0.1), **capacity._asdict())
    row = pack_signals([signal], capacity, 1)[0]
    u, du, p0, p1 = (np.empty(1) for _ in range(4))
    for s, level, integral in (
        (0.05, 0.0, 0.0),
        (0.1, 1.0, 0.0),
        (0.15, 1.0, 0.05),
        (0.3, 3.0, 0.2),
        (0.5, 3.0, 0.8),
        (-1.0, 0.0, 0.0),
    ):
        core.input_value(row, s, s + 1.0, pi, pf, u, du)
        core.input_prefix(row, s, pi, pf, p0, p1)
        assert u[0] == level and du[0] == 0.0 and p0[0] == pytest.approx(integral, abs=1e-15)
    # just before a sample, taken from the left: the previous level
    core.input_value(row, 0.3, 0.2, pi, pf, u, du)
    assert u[0] == 1.0


def test_recorded_past_is_hermite_data_with_exact_prefix_integrals():
    """x on [-W dt, 0] from the stored samples: the cubic Hermite through values and slopes
    (so a cubic is exact) and its prefix integrals from 0."""
    sc = dataclass_with_dt(load_scenario(CASES["state_input"].model_table), 0.05)
    W = 20
    pi, pf = core.pack_plant(sc, sines=0, jumps=0, past_points=W)
    hist = np.zeros((core.history_rows(pi), 1, 5, 1))
    tj = 0.05 * np.arange(-W, 1)
    cubic = lambda t: 0.3 * t**3 - t**2 + 0.5 * t + 2.0  # noqa: E731
    slope = lambda t: 0.9 * t**2 - 2.0 * t + 0.5  # noqa: E731
    core.fill_past(hist, 0, cubic(tj)[:, None], slope(tj)[:, None], pi, pf)
    x, dx, p0, p1 = (np.empty(1) for _ in range(4))
    for s in np.linspace(-0.99, -1e-3, 17):
        core.history_value(hist, 0, 0, s, s + 1.0, pi, pf, x, dx)
        assert x[0] == pytest.approx(cubic(s), abs=1e-13)
        assert dx[0] == pytest.approx(slope(s), abs=1e-12)
        core.history_prefix(hist, 0, 0, s, pi, pf, p0, p1)
        assert p0[0] == pytest.approx(quad(cubic, 0.0, s)[0], abs=1e-13)
        assert p1[0] == pytest.approx(quad(lambda r: r * cubic(r), 0.0, s)[0], abs=1e-13)


def dataclass_with_dt(sc, dt):
    import dataclasses

    return dataclasses.replace(sc, dt=dt, duration=10.0)


# -- the environment ------------------------------------------------------------------------
def test_check_env_passes_and_make_works(files):
    env = gym.make("delay_env/Recorded-v0", scenario=files["model"], data=files["data"])
    assert isinstance(env.unwrapped, RecordedEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVISORY)]
    assert not unexpected, unexpected
    venv = gym.make_vec(
        "delay_env/Recorded-v0", num_envs=3, scenario=files["model"], data=files["data"]
    )
    assert isinstance(venv, RecordedVectorEnv)
    obs, infos = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    guesses = np.stack([m["guess"] for m in infos["model"]])
    assert len({tuple(g) for g in guesses}) == 3  # the seeds draw three guesses


def test_each_observation_is_the_files_sample(files):
    """On an exact grid the observations are the file's numbers, bit for bit, from the first
    sample after the recorded past (the longest delay the bounds allow) to the last."""
    table = pd.read_csv(files["data"])
    env = RecordedEnv(files["model"], files["data"])
    obs, info = env.reset(seed=1)
    model = info["model"]
    W = past_steps(env.model, 0.01)
    assert model["t_offset"] == pytest.approx(W * 0.01) and model["past"].points == W
    np.testing.assert_array_equal(model["past"].values[:, 0], table["x0"].to_numpy()[: W + 1])
    assert "xdot" not in obs and env.observation_space.contains(obs)
    k, done, estimate = 0, False, model["guess"]
    while not done:
        row = table.iloc[W + k]
        assert obs["x"][0] == row["x0"] and obs["u"][0] == row["u0"]
        assert obs["t"][0] == pytest.approx(k * 0.01)
        obs, reward, terminated, truncated, info = env.step(estimate)
        assert not terminated and "truth" not in info and reward <= 0.0
        done = truncated
        k += 1
    assert W + k == len(table) - 1


def test_the_switching_function_at_the_truth_is_small(files):
    """info["residual"] is Delta (32) at the action: near zero at the true delays, not at
    others (the data and the model agree)."""
    truth = np.array([1.23, 0.67])
    env = RecordedEnv(files["model"], files["data"])
    env.reset(seed=0)
    at_truth, elsewhere = [], []
    for _ in range(600):
        _, _, _, _, info = env.step(truth)
        at_truth.append(abs(info["residual"][0]))
    env.reset(seed=0)
    for _ in range(600):
        _, _, _, _, info = env.step(np.array([1.0, 0.5]))
        elsewhere.append(abs(info["residual"][0]))
    assert np.median(at_truth) < 1e-5 and np.median(elsewhere) > 1e-2


def test_truth_columns_give_truth_error_and_the_error_reward(files, tmp_path):
    table = pd.read_csv(files["data"])
    table["truth_h1"], table["truth_h2"] = 1.23, 0.67
    path = tmp_path / "with_truth.csv"
    table.to_csv(path, index=False, float_format="%.17g")
    env = RecordedEnv(files["model"], path)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([1.0, 0.67]))
    np.testing.assert_allclose(info["truth"], [1.23, 0.67])
    np.testing.assert_allclose(info["error"], [1.0 - 1.23, 0.0], atol=1e-15)
    span = np.array([1.6 - 0.9, 1.0 - 0.4])
    assert reward == pytest.approx(-0.01 * np.mean(np.abs(info["error"]) / span))


def test_a_gap_splits_the_data_into_episodes(files, tmp_path):
    """Missing rows make a gap: two stretches, each with its own recorded past; reset steps
    them in turn, and the missing grid points are counted."""
    table = pd.read_csv(files["data"])
    gap = slice(1200, 1250)
    kept = table.drop(index=range(gap.start, gap.stop))
    path = tmp_path / "gap.csv"
    kept.to_csv(path, index=False, float_format="%.17g")
    env = RecordedEnv(files["model"], path)
    assert env.recording.missing_count == 50
    segments = env.segments
    W = past_steps(env.model, 0.01)
    assert [(s.window, s.start, s.stop) for s in segments] == [
        (0, W, gap.start),
        (gap.stop, gap.stop + W, len(table)),
    ]
    lengths = []
    for expected in (0, 1, 0):
        obs, info = env.reset(seed=0)
        assert info["model"]["segment"] == expected and info["model"]["segments"] == 2
        steps, done = 0, False
        while not done:
            *_, truncated, _ = env.step(info["model"]["guess"])
            done, steps = truncated, steps + 1
        lengths.append(steps)
    assert lengths == [s.steps for s in segments] + [segments[0].steps]
    obs, info = env.reset(options={"segment": 1})
    assert obs["x"][0] == table["x0"].iloc[gap.stop + W]


def test_several_files_step_together_and_autoreset(files, tmp_path):
    short = tmp_path / "short.csv"
    pd.read_csv(files["data"]).iloc[:700].to_csv(short, index=False, float_format="%.17g")
    venv = RecordedVectorEnv(2, files["model"], [files["data"], str(short)])
    obs, infos = venv.reset(seed=3)
    steps = [venv._play.episode(f, 0).steps for f in range(2)]
    ended = None
    for k in range(1, steps[1] + 2):
        obs, rewards, term, trunc, infos = venv.step(np.array([[1.2, 0.7]] * 2))
        if trunc[1]:
            ended = k
    assert ended == steps[1]
    # the step after its end restarted the short file's (only) stretch
    assert "model" in infos and infos["_model"][1] and not infos["_model"][0]
    W = past_steps(venv.model, 0.01)
    assert obs["x"][1, 0] == pd.read_csv(short)["x0"].iloc[W]


def test_bad_actions_and_models_are_refused(files):
    env = RecordedEnv(files["model"], files["data"])
    env.reset(seed=0)
    for bad, text in (
        (np.array([np.nan, 0.5]), "finite"),
        (np.array([2.0, 0.5]), "outside"),
        (np.zeros(3), "shape"),
    ):
        with pytest.raises(ValueError, match=text):
            env.step(bad)
    with pytest.raises(ScenarioError) as info:
        gym.make("delay_env/DelayID-v0", scenario=files["model"])
    assert "cannot be simulated" in str(info.value) and info.value.where == "dt"
    # DelayID-v0 with data is the recorded environment
    env = gym.make("delay_env/DelayID-v0", scenario=files["model"], data=files["data"])
    assert isinstance(env.unwrapped, RecordedEnv)


def test_data_too_short_for_the_delays_is_one_clear_error(files, tmp_path):
    path = tmp_path / "short.csv"
    pd.read_csv(files["data"]).iloc[:100].to_csv(path, index=False)
    with pytest.raises(DataError) as info:
        RecordedEnv(files["model"], path)
    assert "longest delay" in str(info.value) and len(str(info.value).splitlines()) == 1


def test_a_model_with_initial_starts_at_the_first_sample(files):
    """``[initial]`` says what the plant did before the data: no recorded past is taken."""
    case = files["case"]
    text = case.model + "\n[initial]\npast = [0.0]\nx0 = [0.0]\n"
    model = load_scenario(text_to_dict(text))
    rec = delay_env.recording.load_recording(files["data"], states=1, inputs=1)
    segments, unused = find_segments(rec, model)
    assert segments[0].start == 0 and segments[0].past_points == 0 and unused == 0


def text_to_dict(text):
    import tomllib

    return tomllib.loads(text)


def test_the_model_s_time_varying_parts_are_read_on_the_data_axis(files):
    """A sine parameter of the model is shifted by the episode's offset on the data's axis."""
    import dataclasses

    from delay_env.recorded import bind

    model = load_scenario(files["model"])
    model = dataclasses.replace(
        model,
        params=model.params
        + (delay_env.scenario_types.Param("w", kind="sine", mean=1.0, amplitude=0.1, omega=2.0),),
    )
    rec = delay_env.recording.load_recording(files["data"], states=1, inputs=1)
    segment = find_segments(rec, model)[0][0]
    ep = bind(model, rec, segment)
    w = ep.scenario.param("w")
    assert math.isclose(w.phase, 2.0 * ep.t_offset)
