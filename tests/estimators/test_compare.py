"""compare(): the table's shape, local processes and Ray giving the same rows, not-applicable
cells, the output files, and the ``delay-id compare`` / ``delay-id figures`` pieces."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json

import numpy as np
import pandas as pd
import pytest

from delay_env import load_scenario
from estimators.cli import UsageError
from estimators.cli.commands_compare import add_compare_parser
from estimators.cli.commands_figures import add_figures_parser
from estimators.compare import COLUMNS, TIMING_COLUMNS, build_cells, compare
from estimators.figures import FIGURES

INPUT_DELAY = {
    "name": "input_delay",
    "dt": 0.01,
    "duration": 2.0,
    "params": {"a": -1.0, "b": 1.0, "h": 0.5},
    "terms": [{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "B": [["b"]]}],
    "input": {"kind": "smooth_random", "amplitude": 1.0, "omega_min": 0.5, "omega_max": 3.0},
    "initial": {"past": [0.0], "x0": [0.0]},
    "unknown": {"h": {"guess": 0.3, "min": 0.0, "max": 1.5}},
}


def example1(duration: float = 1.0):
    return dataclasses.replace(load_scenario("example1"), duration=duration)


SMALL = dict(
    scenarios=[example1(), INPUT_DELAY],
    estimators=["algorithm_a", "gradient", "least_squares"],
    seeds=2,
    grid={"measurement.noise_std": [0.0, 0.01]},
    progress=False,
)


@pytest.fixture(scope="module")
def small_table():
    return compare(**SMALL)


def _stable(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=list(TIMING_COLUMNS)).reset_index(drop=True)


def test_one_row_per_estimator_scenario_and_seed(small_table):
    t = small_table
    assert len(t) == 2 * 2 * 3 * 2
    keys = t[["scenario", "overrides", "estimator", "seed"]]
    assert not keys.duplicated().any()
    assert set(COLUMNS) <= set(t.columns)
    assert {"final_error_h", "abs_error_h", "estimate_h", "truth_h"} <= set(t.columns)
    assert set(t["seed"]) == {0, 1}
    assert t["params"].map(json.loads).map(lambda d: d == {}).all()
    assert set(t["overrides"].map(lambda s: json.loads(s)["measurement.noise_std"])) == {0.0, 0.01}


def test_not_applicable_cells_are_marked(small_table):
    t = small_table
    na = t[(t["scenario"] == "example1") & (t["estimator"] == "gradient")]
    assert len(na) == 4
    assert (~na["applicable"]).all() and (na["status"] == "not applicable").all()
    assert na["reason"].str.contains("no input").all()
    assert na["final_error"].isna().all()
    ok = t[t["applicable"]]
    assert (ok["status"] == "ok").all()
    assert np.isfinite(ok["final_error"]).all() and np.isfinite(ok["iae"]).all()


def test_metrics_are_the_batch_metrics(small_table):
    t = small_table
    g = t[
        (t["scenario"] == "input_delay")
        & (t["estimator"] == "gradient")
        & (t["overrides"] == '{"measurement.noise_std": 0.0}')
    ]
    assert (g["final_error"] == g["final_error_h"]).all()
    np.testing.assert_allclose(g["abs_error_h"], np.abs(g["estimate_h"] - g["truth_h"]))
    np.testing.assert_allclose(g["final_error_h"], g["abs_error_h"] / 1.5)
    assert (g["steps_per_second"] > 0).all()


def test_worker_processes_give_identical_rows(small_table):
    local = compare(**SMALL, workers=2)
    pd.testing.assert_frame_equal(_stable(local), _stable(small_table))


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_ray_gives_identical_rows(small_table):
    on_ray = compare(**SMALL, ray="local")
    pd.testing.assert_frame_equal(_stable(on_ray), _stable(small_table))


def test_estimator_grid_collapses_for_estimators_without_the_parameter():
    t = compare(
        [example1(0.5)],
        ["algorithm_a", "least_squares"],
        [3],
        grid={"rate": [0.5, 1.0], "method": ["euler"]},
        progress=False,
    )
    a = t[t["estimator"] == "algorithm_a"]
    assert sorted(a["params"].map(lambda s: json.loads(s)["rate"])) == [0.5, 1.0]
    assert len(t[t["estimator"] == "least_squares"]) == 1
    assert (t["overrides"] == '{"method": "euler"}').all()


def test_outputs(tmp_path):
    out = tmp_path / "res"
    t = compare([example1(0.5)], ["algorithm_a", "adaptive_identifier"], 2, out=out, progress=False)
    for name in ("results.csv", "results.parquet", "summary.md"):
        assert (out / name).is_file()
    back = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(back, t)
    csv = pd.read_csv(out / "results.csv")
    assert len(csv) == len(t)
    summary = (out / "summary.md").read_text()
    assert "## example1" in summary and "not applicable" in summary and "[" in summary
    for png in ("example1_estimates.png", "example1_errors.png"):
        assert (out / "plots" / png).read_bytes()[:4] == b"\x89PNG"


def test_log_dir_gets_one_file_pair_per_episode(tmp_path):
    compare([example1(0.05)], ["algorithm_a"], 2, log_dir=tmp_path / "logs", progress=False)
    files = sorted(p.suffix for p in (tmp_path / "logs").rglob("*") if p.is_file())
    assert files.count(".rrd") == 2 and files.count(".mcap") == 2


def test_bad_keys_are_refused_before_running():
    with pytest.raises(ValueError, match="gian"):
        build_cells(["example1"], ["algorithm_a"], 1, grid={"gian": [1.0]})
    with pytest.raises(ValueError, match="noise_std"):
        build_cells(["example1"], ["algorithm_a"], 1, grid={"measurement.noise_std": [-1.0]})
    with pytest.raises(ValueError, match="unknown estimator"):
        build_cells(["example1"], ["nope"], 1)


# -- command line ----------------------------------------------------------------------------
def _cli(argv):
    parser = argparse.ArgumentParser(prog="delay-id")
    sub = parser.add_subparsers(dest="command")
    add_compare_parser(sub)
    add_figures_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_compare_json(tmp_path, capsys):
    path = tmp_path / "input_delay.toml"
    path.write_text(
        'name = "input_delay"\ndt = 0.01\nduration = 1.0\n[params]\na = -1.0\nb = 1.0\nh = 0.5\n'
        '[[terms]]\ndelay = 0.0\nA = [["a"]]\n[[terms]]\ndelay = "h"\nB = [["b"]]\n'
        '[input]\nkind = "smooth_random"\namplitude = 1.0\n[initial]\npast = [0.0]\nx0 = [0.0]\n'
        "[unknown]\nh = { guess = 0.3, min = 0.0, max = 1.5 }\n"
    )
    code = _cli(
        [
            "compare",
            str(path),
            "--estimator",
            "gradient",
            "cross_correlation",
            "--seeds",
            "2",
            "--set",
            "gradient.gain=4",
            "--grid",
            "window=2,5",
            "--out",
            str(tmp_path / "out"),
            "--json",
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["rows"] == 2 + 2 * 2
    labels = {r["label"] for r in result["summary"]}
    assert labels == {"gradient gain=4", "cross_correlation window=2", "cross_correlation window=5"}
    assert (tmp_path / "out" / "results.parquet").is_file()


@pytest.mark.parametrize(
    "argv,where",
    [
        (["compare", "example1", "--estimator", "nope", "--out", "X"], "--estimator nope"),
        (
            ["compare", "example1", "--estimator", "algorithm_a", "--seeds", "0", "--out", "X"],
            "--seeds 0",
        ),
        (
            ["compare", "example1", "--estimator", "algorithm_a", "--set", "gain", "--out", "X"],
            "--set 'gain'",
        ),
        (
            ["compare", "example1", "--estimator", "algorithm_a", "--set", "gian=1", "--out", "X"],
            "--set gian=1",
        ),
        (
            ["compare", "example1", "--estimator", "algorithm_a", "--grid", "gain=", "--out", "X"],
            "--grid gain=",
        ),
        (["compare", "missing.toml", "--estimator", "algorithm_a", "--out", "X"], "missing.toml"),
        (
            [
                "compare",
                "example1",
                "--estimator",
                "algorithm_a",
                "--set",
                "algorithm_a.nope=1",
                "--out",
                "X",
            ],
            "algorithm_a has no parameter",
        ),
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, where, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and where in err, err
    assert not (tmp_path / "X").exists()


def test_usage_error_is_a_value_error():
    assert issubclass(UsageError, ValueError)


def test_figures(tmp_path, capsys):
    assert _cli(["figures", "--out", str(tmp_path / "figs")]) == 0
    written = capsys.readouterr().out.split()
    pngs = sorted((tmp_path / "figs").glob("*.png"))
    assert [p.stem for p in pngs] == sorted(stem for _, stem, _ in FIGURES)
    assert sum(w.endswith(".png") for w in written) == len(FIGURES) == 10
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert _cli(["figures", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err
