"""Algorithm A identifies the delays and parameters of the nonlinear built-in scenarios (model
(23)) with its default parameters, from guesses 25 % below and 25 % above the truth, for 20
seeds at once (one vector env; the seeds draw the random input where there is one).

The plant and the estimator share the generated right-hand side, so these runs show the update
law converging on a nonlinear model; the estimate's accuracy on data the estimator did not make
(an independent solver's solution) is `test_nonlinear_recorded`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from delay_env import load_scenario
from estimators.runner import run_batch

SEEDS = 20

# (scenario, episode seconds, deadline s); measured t_converged: 0.8 s, 2.2 s and 1.0 s
CASES = [("mackey_glass", 8.0, 4.0), ("hutchinson", 12.0, 6.0), ("saturation", 8.0, 4.0)]


@pytest.mark.parametrize("factor", [0.75, 1.25])
@pytest.mark.parametrize(("name", "duration", "deadline"), CASES)
def test_algorithm_a_converges_on_nonlinear_plants(name, duration, deadline, factor):
    sc = load_scenario(name)
    sc = dataclasses.replace(sc, duration=duration)
    truth = {p.name: p.value for p in sc.params}
    guess = {u.name: factor * truth[u.name] for u in sc.unknowns}
    batch = run_batch(sc, "algorithm_a", SEEDS, guess=guess)
    assert not batch.diverged.any()
    t = batch.t_converged()
    assert np.isfinite(t).all() and (t <= deadline).all(), f"t_converged = {t}"
    error = batch.final_error() / np.abs(batch.truths[-1])
    assert (error <= 1e-6).all(), f"final relative errors {error.max(axis=0)}"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The nonlinear cases of `recorded_cases` (DOP853 by the method of steps) as files."""
    from recorded_cases import CASES

    folder = tmp_path_factory.mktemp("nonlinear_data")
    files = {}
    for name in ("mackey_glass", "saturation"):
        case = CASES[name]
        for noise in (0.0, 1e-3):
            csv = case.write_csv(folder / f"{name}_{noise:g}.csv", ts=0.01, noise=noise, seed=1)
            files[name, noise] = (case, case.write_model(folder / f"{name}.toml"), str(csv))
    return files


# (case, noise of x relative to its RMS, absolute tolerance on every unknown)
RECORDED = [
    ("mackey_glass", 0.0, 2e-3),
    ("saturation", 0.0, 2e-3),
    ("mackey_glass", 1e-3, 1e-2),
    ("saturation", 1e-3, 1e-2),
]


@pytest.mark.parametrize(("name", "noise", "tolerance"), RECORDED)
def test_algorithm_a_fits_independent_nonlinear_data(recorded, name, noise, tolerance):
    """No inverse crime: the data come from an independent solver sampled every 0.01 s (x only,
    noisy where asked; x' is differentiated by the estimator), the plant's truth off the model's
    grid (tau = 0.837, h = 0.47)."""
    import estimators

    case, model, csv = recorded[name, noise]
    result = estimators.fit(csv, model, "algorithm_a", analyse=False)
    truth = np.array([case.truth[u] for u in result.unknowns])
    error = np.abs(result.estimate - truth)
    assert (error < tolerance).all(), (result.unknowns, result.estimate, truth)
    assert result.t_converged is not None


@pytest.mark.parametrize("name", ["algorithm_a", "least_squares"])
def test_an_estimator_pickled_mid_episode_goes_on_in_another_process(tmp_path, name):
    """The estimator's packed model holds machine-code addresses of the generated right-hand
    side, valid only in the process that took them: unpickling must refresh them (else the next
    update calls a stale address)."""
    import subprocess
    import sys

    dump = tmp_path / "episode.pkl"
    make = (
        "import pickle, numpy as np, gymnasium as gym, delay_env, estimators\n"
        "env = gym.make('delay_env/DelayID-v0', scenario='hutchinson').unwrapped\n"
        "obs, info = env.reset(seed=2)\n"
        f"est = estimators.make({name!r}); a = est.reset(info['model'])\n"
        "for _ in range(300):\n"
        "    obs, *_ = env.step(a); a = est(obs)\n"
        f"pickle.dump((env, est, a), open({str(dump)!r}, 'wb'))\n"
        "obs, *_ = env.step(a); print(repr(est(obs).tolist()))\n"
    )
    load = (
        "import pickle, delay_env, estimators\n"
        f"env, est, a = pickle.load(open({str(dump)!r}, 'rb'))\n"
        "obs, *_ = env.step(a); print(repr(est(obs).tolist()))\n"
    )
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
        for code in (make, load)
    ]
    for run in runs:
        assert run.returncode == 0, run.stderr[-2000:]
    assert runs[1].stdout == runs[0].stdout
