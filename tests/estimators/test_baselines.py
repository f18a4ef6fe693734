"""The literature baselines (estimators.baselines): the generic battery, convergence where each
is meant to work, and `NotApplicable` where it is not."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

import estimators
import estimators.baselines  # noqa: F401  (registers the baselines)
from delay_env import DelayIdVectorEnv, load_scenario, scenario_to_dict
from estimators.base import NotApplicable, estimator_class
from estimators.checks import BATCH, CHECKS, STEPS, CheckCase, applicable_case, check_cases
from estimators.runner import run_batch

BASELINES = ["gradient", "adaptive_identifier", "multi_delay", "least_squares", "cross_correlation"]

#: x' = a x + b u(t - h): one input delay, everything else known
INPUT_DELAY = {
    "name": "input_delay",
    "dt": 0.01,
    "duration": 10.0,
    "params": {"a": -1.0, "b": 1.0, "h": 0.5},
    "terms": [{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "B": [["b"]]}],
    "input": {"kind": "smooth_random", "amplitude": 1.0, "omega_min": 0.5, "omega_max": 3.0},
    "initial": {"past": [0.0], "x0": [0.0]},
    "unknown": {"h": {"guess": 0.3, "min": 0.0, "max": 1.5}},
}

#: x' = a x + b u(t - 0.4): a pole and a gain, known delay
POLE_GAIN = {
    "name": "pole_gain",
    "dt": 0.01,
    "duration": 10.0,
    "params": {"a": -1.0, "b": 2.0, "h": 0.4},
    "terms": [{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "B": [["b"]]}],
    "input": {"kind": "smooth_random", "amplitude": 1.0, "omega_min": 0.3, "omega_max": 3.0},
    "initial": {"past": [0.0], "x0": [0.5]},
    "unknown": {
        "a": {"guess": -0.3, "min": -3.0, "max": 0.0},
        "b": {"guess": 1.0, "min": 0.0, "max": 4.0},
    },
}


def with_changes(base: dict, **changes) -> dict:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if key != "input" and isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


def short(name: str, duration: float):
    return dataclasses.replace(load_scenario(name), duration=duration)


def _record(sc, seed: int = 3) -> CheckCase:
    venv = DelayIdVectorEnv(BATCH, sc)
    obs, infos = venv.reset(seed=seed)
    models = list(infos["model"])
    action = np.stack([m["guess"] for m in models])
    observations = []
    for _ in range(STEPS):
        obs, _, _, _, _ = venv.step(action)
        observations.append({k: v.copy() for k, v in obs.items()})
    return CheckCase(sc, models, observations, seed)


@pytest.fixture(scope="module")
def cases():
    extra = load_scenario(
        with_changes(
            INPUT_DELAY,
            name="check_input_delay",
            duration=1.0,
            params={"b": 2.0, "h": 0.3},
            unknown={"h": {"guess": 0.2, "min": 0.0, "max": 0.6}},
        )
    )
    return check_cases() + [_record(extra)]


def _params():
    for name in BASELINES:
        for k, params in enumerate(estimator_class(name)._unit_test_params()):
            yield pytest.param(name, params, id=f"{name}-{k}")


@pytest.mark.parametrize("name,params", list(_params()))
def test_generic_battery(name, params, cases):
    est = estimators.make(name, **params)
    case = applicable_case(est, cases)
    assert case is not None, f"{name} applies to none of the check scenarios"
    for check in CHECKS:
        check(est, case)


def test_registered():
    assert set(BASELINES) <= set(estimators.available())


# -- convergence where each is meant to work ------------------------------------------------
def _assert_converged(batch, rel: float = 0.01):
    truth = batch.truths[-1]
    err = np.abs(batch.estimates[-1] - truth)
    assert (err <= rel * np.abs(truth) + 1e-9).all(), (batch.estimator, err, truth)
    assert np.isfinite(batch.t_converged()).all(), batch.t_converged()


def test_gradient_finds_a_single_input_delay():
    batch = run_batch(INPUT_DELAY, "gradient", 4)
    _assert_converged(batch)
    assert np.nanmax(batch.t_converged()) < 5.0


def test_adaptive_identifier_finds_a_pole_and_a_gain():
    batch = run_batch(POLE_GAIN, "adaptive_identifier", 3)
    _assert_converged(batch)
    fast = run_batch(POLE_GAIN, "adaptive_identifier", 3, params={"law": "least_squares"})
    _assert_converged(fast)
    assert np.nanmax(fast.t_converged()) < np.nanmin(batch.t_converged())


def test_multi_delay_finds_example1s_state_delay():
    batch = run_batch(short("example1", 3.0), "multi_delay", 1)
    _assert_converged(batch)


def test_least_squares_finds_example1s_state_delay():
    batch = run_batch(short("example1", 3.0), "least_squares", 1)
    _assert_converged(batch)
    assert abs(batch.estimates[-1, 0, 0] - 1.0) < 1e-6


def test_least_squares_fits_a_parameter_and_a_delay_without_xdot():
    d = scenario_to_dict(short("example3", 3.0))
    d["measurement"] = {"xdot": False}
    batch = run_batch(d, "least_squares", 1)
    _assert_converged(batch)


def test_cross_correlation_finds_an_input_delay_off_the_grid():
    sc = with_changes(
        INPUT_DELAY,
        params={"h": 0.537},
        input={"kind": "piecewise_constant", "amplitude": 1.0, "hold": 0.5},
    )
    batch = run_batch(sc, "cross_correlation", 3)
    _assert_converged(batch)


# -- not applicable -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name,scenario,reason",
    [
        ("gradient", "example1", "no input"),
        ("gradient", "example2", "single input delay"),
        ("cross_correlation", "example3", "no input"),
        (
            "gradient",
            with_changes(
                INPUT_DELAY, input={"kind": "piecewise_constant", "amplitude": 1.0, "hold": 0.5}
            ),
            "differentiable input",
        ),
        (
            "cross_correlation",
            with_changes(
                INPUT_DELAY,
                terms=[{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "A": [[0.5]], "B": [["b"]]}],
            ),
            "delays the state",
        ),
        ("adaptive_identifier", "example1", "unknown delays"),
        ("multi_delay", POLE_GAIN, "no unknown delay"),
        (
            "multi_delay",
            with_changes(
                POLE_GAIN,
                unknown={
                    "b": {"guess": 1.0, "min": 0.0, "max": 4.0},
                    "h": {"guess": 0.3, "min": 0.0, "max": 1.0},
                },
            ),
            "unknown",
        ),
    ],
)
def test_not_applicable_says_why(name, scenario, reason):
    sc = load_scenario(scenario)
    venv = DelayIdVectorEnv(1, dataclasses.replace(sc, duration=0.1))
    _, infos = venv.reset(seed=0)
    with pytest.raises(NotApplicable, match=reason):
        estimators.make(name).reset(list(infos["model"]))


@pytest.mark.parametrize(
    "name,params",
    [
        ("gradient", {"gain": -1.0}),
        ("adaptive_identifier", {"G": [[1.0]]}),
        ("adaptive_identifier", {"law": "newton"}),
        ("multi_delay", {"m": 1}),
        ("multi_delay", {"readout": "mean"}),
        ("least_squares", {"grid": 1}),
        ("cross_correlation", {"window": 0.0}),
    ],
)
def test_bad_parameters_are_refused_at_reset(name, params):
    venv = DelayIdVectorEnv(1, short("example1", 0.1))
    _, infos = venv.reset(seed=0)
    model = list(infos["model"])
    if name in ("gradient", "cross_correlation"):
        venv = DelayIdVectorEnv(1, dataclasses.replace(load_scenario(INPUT_DELAY), duration=0.1))
        _, infos = venv.reset(seed=0)
        model = list(infos["model"])
    if name == "adaptive_identifier":
        venv = DelayIdVectorEnv(1, dataclasses.replace(load_scenario(POLE_GAIN), duration=0.1))
        _, infos = venv.reset(seed=0)
        model = list(infos["model"])
    with pytest.raises(ValueError, match=name):
        estimators.make(name, **params).reset(model)
