"""The paper's examples (section 8) and the capabilities of sections 5-7 as tests.

Every test runs the real environment and the real estimator through `run_batch` (one vector env
for all seeds) and checks the estimate against the truth the env reports.
"""

from __future__ import annotations

import numpy as np
import pytest

import estimators
from delay_env import load_scenario, scenario_to_dict, simulate
from estimators.runner import run_batch


def _variant(name, **changes):
    d = scenario_to_dict(load_scenario(name))
    d.update(changes)
    d["name"] = f"{name}_variant"
    return load_scenario(d)


# -- Example 1 (eqs. 62-63) -------------------------------------------------------------------
@pytest.mark.parametrize("guess", [0.8, 1.2])
def test_example1_paper_gain_reaches_1e3_by_t5(guess):
    """Figs. 3-4: from h(0) = 0.8 and 1.2 with L = 0.3 and the paper's explicit Euler with sign,
    |h - 1| <= 1e-3 at t = 5 and from then on (the chattering stays inside)."""
    b = run_batch(
        "example1",
        "algorithm_a",
        [0],
        params={"gain": 0.3, "discretization": "explicit"},
        guess={"h": guess},
    )
    after = b.times >= 5.0
    err = np.abs(b.estimates[after, 0, 0] - 1.0)
    assert err.max() <= 1e-3, err.max()


@pytest.mark.parametrize("guess", [0.8, 1.2])
def test_example1_implicit_is_exact_without_chattering(guess):
    """The implicit discretisation converges in finitely many steps: the final error is at
    round-off level (<= 1e-6), where the explicit law chatters with amplitude ~ L |g| dt."""
    imp = run_batch("example1", "algorithm_a", [0], params={"gain": 0.3}, guess={"h": guess})
    exp = run_batch(
        "example1",
        "algorithm_a",
        [0],
        params={"gain": 0.3, "discretization": "explicit"},
        guess={"h": guess},
    )
    last = imp.times >= 5.0
    implicit_err = np.abs(imp.estimates[last, 0, 0] - 1.0).max()
    explicit_amp = np.ptp(exp.estimates[last, 0, 0])
    assert implicit_err <= 1e-6, implicit_err
    # the explicit step is L |g| dt with g = a1 x'(t - h): chattering of that order, not less
    traj = simulate(load_scenario("example1"))
    g_max = 1.0 * np.abs(traj.xdot[(traj.t >= 4.0) & (traj.t <= 9.0)]).max()
    assert 1e-6 < explicit_amp <= 2 * 0.3 * g_max * 1e-3, (explicit_amp, g_max)
    assert implicit_err < explicit_amp / 100


def test_example1_default_gains_converge_from_every_guess():
    """Normalised default gains: from guesses across the admissible range (0.3 .. 1.7)."""
    for guess in (0.3, 0.6, 1.4, 1.7):
        b = run_batch("example1", "algorithm_a", [0], guess={"h": guess})
        assert abs(b.estimates[-1, 0, 0] - 1.0) <= 1e-6, (guess, b.estimates[-1, 0, 0])


# -- Example 2 (eqs. 64-66) -------------------------------------------------------------------
@pytest.mark.parametrize("discretization", ["implicit", "explicit"])
def test_example2_both_delays_within_one_percent(discretization):
    """Figs. 5-6: h1 = 2 and h2 = 3 from the smooth random input, several seeds."""
    b = run_batch("example2", "algorithm_a", [0, 1, 2], params={"discretization": discretization})
    rel = np.abs(b.estimates[-1] - b.truths[-1]) / b.truths[-1]
    assert rel.max() <= 0.01, rel
    if discretization == "implicit":
        assert rel.max() <= 1e-6, rel


# -- Example 3 (eqs. 72-73) -------------------------------------------------------------------
def test_example3_parameter_and_delay_from_zero():
    """Figs. 11-12: a and h jointly from a(0) = h(0) = 0 (the projection lets h leave 0)."""
    b = run_batch("example3", "algorithm_a", [0])
    rel = np.abs(b.estimates[-1, 0] - b.truths[-1, 0]) / np.abs(b.truths[-1, 0])
    assert rel.max() <= 0.01, rel
    assert rel.max() <= 1e-6, rel  # implicit: exact


def test_example3_explicit_law_within_one_percent():
    b = run_batch("example3", "algorithm_a", [0], params={"discretization": "explicit"})
    rel = np.abs(b.estimates[-1, 0] - b.truths[-1, 0]) / np.abs(b.truths[-1, 0])
    assert rel.max() <= 0.01, rel


def test_the_paper_st_function_would_freeze_example3():
    """st(h) = 0 at h = 0 (26) would stop h at its initial 0; the projection does not: h moves
    off the bound within the first second."""
    b = run_batch("example3", "algorithm_a", [0])
    moved = b.times[np.argmax(b.estimates[:, 0, 1] > 0.05)]
    assert 0 < moved < 1.0


# -- Algorithm B (eqs. 44-49): per-equation delays ----------------------------------------
PER_EQUATION = {
    "name": "per_equation",
    "dt": 0.002,
    "duration": 10.0,
    "params": {"h1": 0.7, "h2": 1.3},
    "terms": [
        {"delay": 0.0, "A": [[-1.0, 0.0], [0.0, -1.0]]},
        {"delay": ["h1", "h2"], "A": [[0.0, 1.0], [-1.0, 0.0]], "B": [[1.0], [0.5]]},
    ],
    "input": {"kind": "smooth_random", "amplitude": 1.0},
    "initial": {"past": [0.0, 0.0], "x0": [1.0, 0.0]},
    "unknown": {
        "h1": {"guess": 0.5, "min": 0.0, "max": 2.0},
        "h2": {"guess": 1.5, "min": 0.0, "max": 2.0},
    },
}


@pytest.mark.parametrize("name", ["algorithm_b", "algorithm_a"])
def test_per_equation_delays(name):
    b = run_batch(PER_EQUATION, name, [0, 1])
    assert np.abs(b.estimates[-1] - b.truths[-1]).max() <= 1e-6


# -- Algorithm C (eqs. 55-57): derivative-free ------------------------------------------
def test_algorithm_c_needs_no_derivative():
    """Example 1 and 2 with x' not measured: the integral form still converges."""
    for name, tol in (("example1", 1e-5), ("example2", 1e-3)):
        sc = _variant(name, measurement={"xdot": False})
        b = run_batch(sc, "algorithm_c", [0])
        rel = np.abs(b.estimates[-1, 0] - b.truths[-1, 0]) / b.truths[-1, 0]
        assert rel.max() <= tol, (name, rel)


def test_algorithm_c_on_example1_with_xdot():
    b = run_batch("example1", "algorithm_c", [0])
    assert abs(b.estimates[-1, 0, 0] - 1.0) <= 1e-5


# -- without x': derivative sources for A and B ----------------------------------------------
@pytest.mark.parametrize("differentiator", ["central", "difference", "levant"])
def test_algorithm_a_without_xdot(differentiator):
    sc = _variant("example1", measurement={"xdot": False})
    b = run_batch(sc, "algorithm_a", [0], params={"differentiator": differentiator})
    assert abs(b.estimates[-1, 0, 0] - 1.0) <= 0.01
    if differentiator == "central":  # second order and no lag: no delay bias
        assert abs(b.estimates[-1, 0, 0] - 1.0) <= 1e-6


# -- section 6: time-varying delays ----------------------------------------------------------
def test_time_varying_delay_is_tracked():
    """h(t) = 1 + 0.2 sin(0.5 t) on an input delay: the estimate follows within 1% after the
    first second, with the same algorithm (section 6, Theorem 5)."""
    sc = {
        "name": "varying",
        "dt": 0.002,
        "duration": 15.0,
        "params": {"a": -1.0, "b": 1.0, "h": {"mean": 1.0, "amplitude": 0.2, "omega": 0.5}},
        "terms": [{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "B": [["b"]]}],
        "input": {"kind": "smooth_random", "amplitude": 1.0, "omega_min": 0.5, "omega_max": 3.0},
        "initial": {"past": [0.0], "x0": [0.0]},
        "unknown": {"h": {"guess": 0.8, "min": 0.0, "max": 2.0}},
    }
    b = run_batch(sc, "algorithm_a", [0, 1])
    after = b.times >= 2.0
    rel = np.abs(b.estimates[after] - b.truths[after]) / b.truths[after]
    assert rel.max() <= 0.01, rel.max()
    assert np.ptp(b.truths[after, 0, 0]) > 0.3  # the truth did move


# -- Remark 1: a known forcing ----------------------------------------------------------------
def test_known_forcing_is_accounted_for():
    sc = _variant("example1", forcing={"amplitude": [0.5], "omega": 2.0})
    b = run_batch(sc, "algorithm_a", [0])
    assert abs(b.estimates[-1, 0, 0] - 1.0) <= 1e-6


# -- section 7: distributed delays ------------------------------------------------------------
def test_distributed_kernel_weights():
    """An unknown kernel weight on a 3-point grid (piecewise linear, so the truth is exactly
    representable): the weights converge."""
    sc = {
        "name": "kernel",
        "dt": 0.005,
        "duration": 20.0,
        "params": {"a": -1.0},
        "terms": [{"delay": 0.0, "A": [["a"]], "B": [[1.0]]}],
        "kernels": [
            {
                "name": "w",
                "from": 0.0,
                "to": 1.0,
                "weight": {"xi": [0.0, 0.5, 1.0], "value": [0.0, 1.0, 0.5]},
                "A": [[0.5]],
            }
        ],
        "input": {"kind": "smooth_random", "amplitude": 1.0},
        "initial": {"past": [0.5], "x0": [0.5]},
        "unknown": {"w": {"grid": 3, "min": -1.0, "max": 2.0, "guess": 0.2}},
    }
    b = run_batch(sc, "distributed", [0, 1])
    assert np.abs(b.estimates[-1] - b.truths[-1]).max() <= 1e-4, b.estimates[-1]


# -- bad models are refused at reset ----------------------------------------------------------
def test_kernel_unknown_is_refused_by_algorithm_a_at_reset():
    import gymnasium as gym

    env = gym.make(
        "delay_env/DelayID-v0",
        scenario={
            "name": "k",
            "dt": 0.01,
            "duration": 1.0,
            "params": {"a": -1.0},
            "terms": [{"delay": 0.0, "A": [["a"]]}],
            "kernels": [{"name": "w", "from": 0.0, "to": 0.5, "A": [[1.0]]}],
            "initial": {"past": [1.0]},
            "unknown": {"w": {"grid": 3, "min": 0.0, "max": 2.0}},
        },
    )
    _, info = env.reset(seed=0)
    for name in ("algorithm_a", "algorithm_b", "algorithm_c"):
        with pytest.raises(estimators.NotApplicable, match="distributed"):
            estimators.make(name).reset(info["model"])
    estimators.make("distributed").reset(info["model"])


def test_bad_parameters_are_refused_at_reset():
    _, info = __import__("gymnasium").make("delay_env/Example1-v0").reset(seed=0)
    for params in (
        {"discretization": "magic"},
        {"gain": -1.0},
        {"rate": 0.0},
        {"gain": [0.1, 0.2]},
        {"window": -1.0},
        {"differentiator": "x"},
    ):
        with pytest.raises(ValueError):
            estimators.make("algorithm_a", **params).reset(info["model"])
