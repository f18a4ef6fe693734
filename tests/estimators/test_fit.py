"""Fitting models to recorded data: ``estimators.fit`` and ``delay-id fit``.

No inverse crime: every data file here comes from `recorded_cases` (an independent solver or an
exact solution, sampled every ts seconds, with noise where it says), except the round trip,
which refits the project's own episode log by definition.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from recorded_cases import CASES

import estimators
from estimators.cli import main
from estimators.fit import default_estimator


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fit")
    files = {}
    for name in ("state_input", "fopdt_joint"):
        case = CASES[name]
        files[name] = (
            case.write_model(folder / f"{name}.toml"),
            str(case.write_csv(folder / f"{name}.csv", ts=0.01)),
        )
    return folder, files


def test_fit_finds_the_delays_of_independent_data(data):
    """Noise-free data from DOP853 sampled at 0.01 s: both default-capable estimators find the
    delays to a small fraction of the step, with small standard errors that cover the truth."""
    _, files = data
    model, csv = files["state_input"]
    truth = np.array([1.23, 0.67])
    for name in ("algorithm_a", "algorithm_c"):
        result = estimators.fit(csv, model, name, analyse=False)
        assert np.all(np.abs(result.estimate - truth) < 2e-3), (name, result.estimate)
        assert result.t_converged is not None and result.t_converged < 15.0
        assert result.missing == 0 and result.segments == 1 and result.samples == 3001
        assert np.all(np.abs(result.estimate - truth) < 3 * result.stderr + 1e-3)


def test_the_step_test_needs_the_integral_form(data):
    """A piecewise-constant input (held): the default is Algorithm C, and it finds pole, gain
    and dead time of the first-order plant jointly from the exact step responses."""
    _, files = data
    model, csv = files["fopdt_joint"]
    result = estimators.fit(csv, model, analyse=False)
    assert result.estimator == "algorithm_c"
    np.testing.assert_allclose(result.estimate, [-0.5, 0.75, 0.83], rtol=0.02)


def test_default_estimator_follows_the_data():
    from delay_env import load_scenario
    from delay_env.recording import Recording

    model = load_scenario(CASES["state_input"].model_table)

    def recording(xdot, hold):
        S = 4
        return Recording(
            source="x",
            dt=0.1,
            x=np.zeros((S, 1)),
            xdot=xdot,
            u=np.zeros((S, 1)),
            udot=None,
            truth={},
            missing=np.zeros(S, bool),
            hold=np.array([hold]),
            rows=S,
            resampled=False,
            jitter=0.0,
            t0=0.0,
            start="0",
            noise=np.zeros(1),
            meta={},
        )

    assert default_estimator(model, recording(None, False)) == "algorithm_c"
    assert default_estimator(model, recording(np.zeros((4, 1)), True)) == "algorithm_c"
    assert default_estimator(model, recording(np.zeros((4, 1)), False)) == "algorithm_a"


def test_formats_read_the_same_samples_and_give_the_same_fit(data, tmp_path):
    """CSV, Parquet and npz of the same samples: identical estimates, bit for bit."""
    _, files = data
    model, csv = files["state_input"]
    table = pd.read_csv(csv)
    parquet = tmp_path / "run.parquet"
    table.to_parquet(parquet)
    npz = tmp_path / "run.npz"
    np.savez(npz, **{c: table[c].to_numpy() for c in table.columns})
    results = [estimators.fit(f, model, "algorithm_a", analyse=False) for f in (csv, parquet, npz)]
    for other in results[1:]:
        np.testing.assert_array_equal(other.estimates, results[0].estimates)


def test_jittered_time_stamps_are_resampled_and_still_fit(data, tmp_path):
    """Time stamps off by up to 3 % of the step: resampled onto the median step, said so,
    and the estimate is as good as on the exact grid."""
    case = CASES["state_input"]
    path = tmp_path / "jitter.csv"
    case.write_csv(path, ts=0.01, jitter=0.03, seed=4)
    _, files = data
    result = estimators.fit(path, files["state_input"][0], "algorithm_a", analyse=False)
    assert result.resampled and 0.005 < result.jitter < 0.03
    assert result.dt == pytest.approx(0.01, rel=1e-3)
    np.testing.assert_allclose(result.estimate, [1.23, 0.67], atol=5e-3)


def test_a_gap_holds_the_estimate_and_the_fit_goes_on(data, tmp_path, capsys):
    """Missing rows and NaN cells: the summary counts them, the estimate is held over the gap
    (no estimate is made there) and the next stretch starts from it."""
    _, files = data
    model, csv = files["state_input"]
    table = pd.read_csv(csv)
    table.loc[1500:1519, "x0"] = np.nan  # 20 NaN cells
    table = table.drop(index=range(1520, 1560))  # and 40 missing rows
    path = tmp_path / "gap.csv"
    table.to_csv(path, index=False, float_format="%.17g")
    code, out, err = _run(
        capsys,
        "fit",
        path,
        "--model",
        model,
        "--estimator",
        "algorithm_a",
        "--json",
        "--log-dir",
        tmp_path / "logs",
    )
    assert code == 0, err
    result = json.loads(out)
    assert result["missing"] == 60 and result["segments"] == 2
    np.testing.assert_allclose(result["estimate"], [1.23, 0.67], atol=2e-3)
    fit = estimators.fit(path, model, "algorithm_a", analyse=False)
    W = 161  # the recorded past of the next stretch: ceil(h_max / dt) + 1 = ceil(1.6 / 0.01) + 1
    hold = fit.estimates[1499 : 1560 + W + 1]  # the gap, then that recorded past
    assert np.all(hold == hold[0]) and np.all(np.isfinite(hold))
    assert np.any(fit.estimates[1560 + W + 1 : 1560 + W + 20] != hold[0])  # and it goes on
    logs = [f for f in result["files"] if f.endswith(".mcap")]
    assert len(logs) == 2  # one episode per stretch


def test_the_json_and_human_outputs(data, capsys, tmp_path):
    _, files = data
    model, csv = files["state_input"]
    code, out, err = _run(capsys, "fit", csv, "--model", model, "--json", "--log-dir", tmp_path)
    assert code == 0, err
    result = json.loads(out)
    for key in (
        "data",
        "model",
        "estimator",
        "unknowns",
        "estimate",
        "stderr",
        "t_converged",
        "samples",
        "missing",
        "files",
    ):
        assert key in result
    assert result["estimator"] == "algorithm_c" and result["unknowns"] == ["h1", "h2"]
    assert result["truth"] is None and result["identifiable"] is True
    suffixes = sorted(Path(f).suffix for f in result["files"])
    assert suffixes == [".mcap", ".png", ".rrd"] and all(Path(f).exists() for f in result["files"])
    code, out, err = _run(capsys, "fit", csv, "--model", model, "--log-dir", tmp_path)
    assert code == 0, err
    assert "stderr" in out and "settled" in out and "identifiable" in out and ".png" in out


def test_a_model_with_its_data_works_wherever_a_scenario_does(data, capsys, tmp_path):
    folder, files = data
    case = CASES["state_input"]
    model = case.write_model(
        tmp_path / "with_data.toml", data=f'[data]\nfile = "{Path(files["state_input"][1]).name}"'
    )
    # the data file next to the model
    Path(tmp_path / Path(files["state_input"][1]).name).write_bytes(
        Path(files["state_input"][1]).read_bytes()
    )
    code, out, err = _run(capsys, "run", model, "--json", "--log-dir", tmp_path / "logs")
    assert code == 0, err
    assert np.allclose(json.loads(out)["estimate"], [1.23, 0.67], atol=2e-3)
    code, out, err = _run(capsys, "check", model, "--json")
    assert code == 0, err
    assert json.loads(out)["identifiable"] is True
    code, out, err = _run(
        capsys,
        "compare",
        model,
        "--estimator",
        "algorithm_a",
        "algorithm_c",
        "--seeds",
        2,
        "--out",
        tmp_path / "cmp",
        "--json",
    )
    assert code == 0, err
    table = pd.read_csv(tmp_path / "cmp" / "results.csv")
    assert set(table["status"]) == {"ok"} and len(table) == 4
    assert np.allclose(table["estimate_h1"], 1.23, atol=2e-3)


def test_round_trip_of_an_episode_log(tmp_path, capsys):
    """An episode's .mcap (and .rrd), fitted with its own scenario, gives the run's on-line
    estimate again."""
    import tomllib

    text = Path(__file__).parents[2].joinpath("delay_env", "scenarios", "example1.toml").read_text()
    scenario = tmp_path / "example1_short.toml"
    scenario.write_text(text.replace("duration = 10.0", "duration = 4.0"))
    assert tomllib.loads(scenario.read_text())["duration"] == 4.0
    code, out, err = _run(
        capsys,
        "run",
        scenario,
        "--estimator",
        "algorithm_a",
        "--json",
        "--log-dir",
        tmp_path / "run",
    )
    assert code == 0, err
    run = json.loads(out)
    assert abs(run["estimate"][0] - 1.0) < 1e-6
    for log in run["files"]:
        code, out, err = _run(
            capsys,
            "fit",
            log,
            "--model",
            scenario,
            "--estimator",
            "algorithm_a",
            "--json",
            "--log-dir",
            tmp_path / "fit",
        )
        assert code == 0, err
        refit = json.loads(out)
        assert abs(refit["final"][0] - run["estimate"][0]) < 1e-6, log
        assert refit["truth"] == [1.0]


BAD = [
    ("not_numeric.csv", "t,x0,u0\n0,1,0\n0.01,abc,0\n", "line 3, column x0"),
    ("backwards.csv", "t,x0,u0\n0,1,0\n0.02,1,0\n0.01,1,0\n", "time goes backwards"),
    ("repeats.csv", "t,x0,u0\n0,1,0\n0.01,1,0\n0.01,1,0\n", "time repeats"),
    ("missing.csv", "t,x0\n0,1\n0.01,1\n", "column u0"),
    ("empty.csv", "", "empty"),
    ("header.csv", "t,x0,u0\n", "no data rows"),
    ("table.json", '{"t": [0, 1]}', "not a table"),
]


@pytest.mark.parametrize("name, text, where", BAD, ids=[b[0] for b in BAD])
def test_bad_data_exits_2_with_one_line(data, tmp_path, capsys, name, text, where):
    _, files = data
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    code, out, err = _run(capsys, "fit", path, "--model", files["state_input"][0])
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and where in lines[0], err


def test_bad_data_from_a_real_shell(data, tmp_path):
    _, files = data
    path = tmp_path / "bad.csv"
    path.write_text("t,x0,u0\n0,1,0\n0.01,1,x\n", encoding="utf-8")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "estimators.cli",
            "fit",
            str(path),
            "--model",
            files["state_input"][0],
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "line 3, column u0" in proc.stderr


def test_bad_options_exit_2(data, capsys):
    _, files = data
    model, csv = files["state_input"]
    for argv, text in (
        (["fit", csv, "--model", model, "--columns", "t"], "--columns"),
        (["fit", csv, "--model", model, "--columns", "t=nope"], "nope"),
        (["fit", "--model", model], "DATA"),
        (["fit", csv, "--model", model, "--estimator", "gradient"], "gradient"),
    ):
        code, out, err = _run(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1 and text in err, (argv, err)


def test_the_standard_errors_cover_the_truth():
    """Over 50 noise seeds of one case (x with noise of 1 % of its RMS, sampled every 0.01 s,
    no x'), the truth lies within 3 standard errors of the estimate in at least 90 % of the
    fits (and the standard errors are not inflated: the errors are not all far inside)."""
    case = CASES["state_input"]
    truth = np.array([case.truth["h1"], case.truth["h2"]])
    from delay_env import load_scenario
    from delay_env.data_files import RawTable
    from delay_env.recording import resample

    model = load_scenario(case.model_table)
    recordings = []
    for seed in range(50):
        t, x, u = case.samples(0.01, noise=1e-2, seed=seed)
        table = RawTable(
            source=f"seed{seed}",
            time=t,
            columns={"x0": x[:, 0], "u0": u[:, 0]},
            start="0",
            t0=0.0,
            row_label="row",
            first_row=1,
            meta={},
            available=("t", "x0", "u0"),
        )
        recordings.append(resample(table, states=1, inputs=1))
    # the 50 files in one batch (one vector env, one estimator)
    results = estimators.fit_batch(recordings, model, "algorithm_a", analyse=False)
    assert [r.data for r in results] == [f"seed{seed}" for seed in range(50)]
    inside, ratios = [], []
    for result in results:
        z = np.abs(result.estimate - truth) / result.stderr
        inside.append(bool(np.all(z <= 3.0)))
        ratios.append(z)
    assert np.mean(inside) >= 0.9, np.mean(inside)
    assert np.median(np.concatenate(ratios)) > 0.2, "standard errors far too large"
