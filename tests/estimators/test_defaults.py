"""The sliding-mode estimators' DEFAULT parameters work: no gain, no rate, nothing given.

Each case runs one estimator built with ``estimators.make(name)`` (or the parameters named in
the case) on one scenario family of ``benchmarks/scenarios/`` (the families of
``benchmarks/estimator_quality.py``) for a few seeds at once, with the episode cut short, and
asks that every seed converge (t_converged, the first time after which every unknown stays
within max(1% of its truth, 0.1% of its range) to the end, exists and comes before a
deadline) and that the final relative error |estimate - truth| / |truth| be small. Deadlines
and bounds leave room over what was measured (1.5 to 3 times; least for the time-varying
delay, whose tracking is lost while u' ~ 0 and regained late in some seeds).

Where the defaults fail the test is a strict xfail whose reason is the diagnosis; a companion
test shows the parameters (or the estimator) that work. When the defaults are fixed the xfail
turns into an XPASS, which fails the run until the mark is removed.

The ``family_*`` files belong to the comparison benchmark; a case whose file is missing is
skipped. The last tests run ``delay-id run EXAMPLE --estimator algorithm_a --json`` on the
paper's three built-in examples.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import estimators
from delay_env import load_scenario
from estimators import cli
from estimators.runner import run_batch

SCENARIOS = Path(__file__).resolve().parents[2] / "benchmarks" / "scenarios"

#: seeds per case (0..SEEDS-1)
SEEDS = 4


def family(name: str):
    path = SCENARIOS / f"{name}.toml"
    if not path.exists():
        pytest.skip(f"{path.name} is not in benchmarks/scenarios/")
    return load_scenario(path)


def run_case(name: str, estimator: str, duration: float | None, params=None, seeds=SEEDS):
    sc = family(name)
    if duration is not None:
        sc = dataclasses.replace(sc, duration=min(duration, sc.duration))
    batch = run_batch(sc, estimator, seeds, params=params or {})
    t = batch.t_converged()
    truth = batch.truths[-1]
    error = (batch.final_error() / np.abs(truth)).max(axis=1)
    return t, error


def assert_converges(t, error, deadline: float, bound: float) -> None:
    assert np.isfinite(t).all(), f"some seeds never converged: t_converged = {t}"
    assert (t <= deadline).all(), f"converged after the {deadline} s deadline: {t}"
    assert (error <= bound).all(), f"final relative errors {error} above {bound:g}"


# (family, estimator, episode seconds or None for the file's, deadline s, final error bound)
CONVERGES = [
    ("quality_example1", "algorithm_a", 5.0, 3.0, 1e-6),
    ("quality_example2", "algorithm_a", 15.0, 8.0, 1e-6),
    ("quality_example3", "algorithm_a", 4.0, 2.0, 1e-6),
    ("family_input_delay", "algorithm_a", 5.0, 2.0, 1e-6),
    ("family_state_delay_2states", "algorithm_a", 5.0, 2.0, 1e-6),
    ("family_3states", "algorithm_a", 5.0, 3.0, 1e-6),
    ("family_state_input_2states", "algorithm_a", 5.0, 2.0, 1e-6),
    ("family_off_grid", "algorithm_a", 10.0, 4.0, 1e-6),
    # tracking h(t): the estimate loses it while u' ~ 0 (no excitation) and catches up after
    ("family_time_varying", "algorithm_a", None, 19.0, 1e-3),
    ("family_joint", "algorithm_a", 12.0, 10.0, 1e-6),
    ("family_parameters", "algorithm_a", 5.0, 2.0, 1e-6),
    ("quality_noisy_xdot", "algorithm_a", 5.0, 2.0, 5e-3),
    ("family_no_xdot", "algorithm_a", 10.0, 4.0, 3e-3),
    ("quality_distributed", "distributed", 10.0, 8.0, 1e-6),
]


@pytest.mark.parametrize(
    "name, estimator, duration, deadline, bound",
    CONVERGES,
    ids=[f"{c[0]}-{c[1]}" for c in CONVERGES],
)
def test_defaults_converge(name, estimator, duration, deadline, bound):
    t, error = run_case(name, estimator, duration)
    assert_converges(t, error, deadline, bound)


# -- where the defaults fail: strict xfails with the diagnosis, and what works instead --------


NOISY_CASES = {
    # name: (episode seconds, seeds, deadline s, what the reason says)
    "quality_no_xdot_noisy": (
        None,
        4,
        8.0,
        dict(
            std="4e-4",
            rel="1e-3",
            xdot_std="0.057",
            xdot_rel="11%",
            chatter="0.0017",
            late="median t_converged 0.77 s over 20 seeds, but seeds 2 and 3 only settle at 6.5 "
            "and 14.7 s of 15 s",
            working="20 of 20 seeds by 2.8 s (median 1.2 s)",
        ),
    ),
    "family_no_xdot_noisy": (
        8.0,
        5,
        4.0,
        dict(
            std="0.002",
            rel="0.6%",
            xdot_std="0.28",
            xdot_rel="54%",
            chatter="0.0034",
            late="19 of 20 seeds end inside, but the 20-seed median t_converged is 14.6 s of 15 s",
            working="20 of 20 seeds, median t_converged 1.6 s (seeds 0-4 by 3.0 s in 8 s episodes)",
        ),
    ),
}


def test_defaults_piecewise_constant_input_refused():
    """Algorithm A's sensitivity g = B u'(t - h) (35) vanishes between the jumps of a
    piecewise-constant input: A and B refuse such input delays at reset and name
    algorithm_c, which converges (next test)."""
    for name in ("algorithm_a", "algorithm_b"):
        with pytest.raises(estimators.NotApplicable, match="algorithm_c"):
            run_case("family_input_delay_steps", name, 1.0)


def test_piecewise_constant_input_algorithm_c():
    t, error = run_case("family_input_delay_steps", "algorithm_c", 8.0)
    # h = 81.37 steps of dt = 0.01 s; the jumps resolve it to about 0.002 s (final error 2.5e-3)
    assert_converges(t, error, 2.0, 5e-3)


@pytest.mark.parametrize("name", list(NOISY_CASES))
def test_defaults_no_xdot_noisy(name):
    """x' differentiated from noisy x: the default rate drops to 0.3 of its noise-free value
    (the central difference turns the noise into x' noise of 11% and 54% of the RMS of x' in
    these families), and the estimate converges and stays."""
    duration, seeds, deadline, _ = NOISY_CASES[name]
    t, error = run_case(name, "algorithm_a", duration, seeds=seeds)
    assert_converges(t, error, deadline, 1e-2)


@pytest.mark.parametrize("name", list(NOISY_CASES))
def test_no_xdot_noisy_slower_rate(name):
    duration, seeds, deadline, _ = NOISY_CASES[name]
    t, error = run_case(name, "algorithm_a", duration, params={"rate": 0.3}, seeds=seeds)
    assert_converges(t, error, deadline, 1e-2)


# -- the command line on the paper's built-in examples -----------------------------------------


@pytest.mark.parametrize(
    "example, deadline", [("example1", 3.0), ("example2", 6.0), ("example3", 4.0)]
)
def test_cli_run_converges(example, deadline, capsys):
    code = cli.main(["run", example, "--estimator", "algorithm_a", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    result = json.loads(out)
    assert result["scenario"] == example and result["estimator"] == "algorithm_a"
    assert result["t_converged"] is not None, result
    assert result["t_converged"] <= deadline, result
    truth = np.abs(np.asarray(result["truth"]))
    scale = np.where(truth > 0, truth, 1.0)
    assert (np.asarray(result["abs_error"]) / scale <= 1e-6).all(), result


# -- the quality families of this benchmark: documented, guesses from the seed, identifiable ---

QUALITY_FILES = sorted(p.name for p in SCENARIOS.glob("quality_*.toml"))


@pytest.mark.parametrize("filename", QUALITY_FILES)
def test_quality_family_file(filename):
    from delay_env.identifiability import check

    sc = load_scenario(SCENARIOS / filename)
    assert sc.name == Path(filename).stem
    assert len(sc.description) > 80
    assert all(u.guess is None for u in sc.unknowns), "guesses must come from the seed"
    report = check(sc, seed=0)
    assert report.identifiable, report.reasons
