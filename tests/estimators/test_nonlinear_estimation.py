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
