"""The README's recorded-data example (`examples/plant.toml`, `examples/run1.csv`): the data are
what the independent solver gives, and the one command there finds the delays."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from recorded_cases import CASES

from estimators.cli import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TRUTH = {"h1": 1.23, "h2": 0.67}


def test_the_example_data_are_the_independent_solution():
    """run1.csv is the `state_input` case at 0.01 s with noise 1e-3 of x's RMS (seed 0),
    written to 6 significant digits; the model is the case's structure."""
    case = CASES["state_input"]
    expected = case.columns(0.01, noise=1e-3, seed=0)
    table = pd.read_csv(EXAMPLES / "run1.csv")
    assert list(table.columns) == list(expected)
    for name, values in expected.items():
        np.testing.assert_allclose(
            table[name].to_numpy(), values, rtol=5e-6, atol=1e-9, err_msg=name
        )
    assert case.truth == TRUTH


def test_the_readme_command_finds_the_delays(tmp_path, capsys):
    code = main(
        [
            "fit",
            str(EXAMPLES / "run1.csv"),
            "--model",
            str(EXAMPLES / "plant.toml"),
            "--log-dir",
            str(tmp_path),
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["estimator"] == "algorithm_c" and out["samples"] == 3001 and out["missing"] == 0
    assert out["unknowns"] == list(TRUTH)
    for name, estimate, stderr in zip(out["unknowns"], out["estimate"], out["stderr"], strict=True):
        truth = TRUTH[name]
        assert abs(estimate - truth) < 0.005 * truth, (name, estimate)
        assert abs(estimate - truth) < 3 * stderr, (name, estimate, stderr)
    assert out["identifiable"] is True
