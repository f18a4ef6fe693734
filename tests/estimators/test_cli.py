"""The ``delay-id`` command line: outputs, JSON contract, logs, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from estimators.cli import main, parse_value


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_run_json_contract(capsys):
    code, out, err = _run(capsys, "run", "example1", "--estimator", "algorithm_a", "--json")
    assert code == 0, err
    result = json.loads(out)
    for key in (
        "scenario",
        "estimator",
        "seed",
        "unknowns",
        "truth",
        "estimate",
        "abs_error",
        "t_converged",
        "files",
    ):
        assert key in result
    assert result["scenario"] == "example1" and result["unknowns"] == ["h"]
    assert result["truth"] == [1.0]
    assert abs(result["estimate"][0] - 1.0) < 1e-6
    assert result["abs_error"][0] == pytest.approx(abs(result["estimate"][0] - 1.0))
    assert 0.8 < result["t_converged"] < 5.0
    assert result["files"] == []


def test_run_set_and_guess(capsys):
    code, out, err = _run(
        capsys,
        "run",
        "example1",
        "--set",
        "gain=0.3",
        "--set",
        "discretization=explicit",
        "--guess",
        "h=1.2",
        "--json",
    )
    assert code == 0, err
    result = json.loads(out)
    assert result["params"]["gain"] == 0.3 and result["params"]["discretization"] == "explicit"
    assert abs(result["estimate"][0] - 1.0) < 1e-3


def test_run_writes_logs(tmp_path, capsys):
    code, out, err = _run(capsys, "run", "example1", "--log-dir", str(tmp_path), "--json")
    assert code == 0, err
    files = json.loads(out)["files"]
    assert sorted(Path(f).suffix for f in files) == [".mcap", ".rrd"]
    assert all(Path(f).exists() and Path(f).parent == tmp_path for f in files)


def test_t_converged_follows_the_design_definition(capsys):
    """t_converged: the first time after which every unknown stays within
    max(0.01 |truth|, 0.001 (max - min)) of its truth (recomputed here from a run)."""
    import numpy as np

    from estimators.runner import run_batch

    b = run_batch(
        "example1", "algorithm_a", [0], params={"gain": 0.3, "discretization": "explicit"}
    )
    tol = max(0.01 * 1.0, 0.001 * 2.0)
    inside = np.abs(b.estimates[:, 0, 0] - 1.0) <= tol
    last_out = np.flatnonzero(~inside)[-1]
    assert b.t_converged()[0] == pytest.approx(b.times[last_out + 1])


@pytest.mark.parametrize(
    "argv, what",
    [
        (["run", "nope"], "nope"),
        (["run", "missing.toml"], "missing.toml"),
        (["run", "example1", "--estimator", "nope"], "nope"),
        (["run", "example1", "--set", "gian=1"], "gian"),
        (["run", "example1", "--set", "novalue"], "novalue"),
        (["run", "example1", "--guess", "q=1"], "q"),
        (["run", "example1", "--guess", "h=9"], "h"),
        (["run", "example1", "--set", "gain=-1"], "gain"),
        (["check", "nope"], "nope"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, what):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert what in lines[0]


def test_malformed_scenario_file(tmp_path, capsys):
    bad = tmp_path / "plant.toml"
    bad.write_text(
        'name = "p"\ndt = 0.01\nduration = 1.0\n[[terms]]\ndelay = 0.0\nA = [[1, 2, 3]]\n'
    )
    code, out, err = _run(capsys, "run", str(bad))
    assert code == 2
    assert "plant.toml" in err and "terms[0].A" in err


def test_unwritable_log_dir(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, out, err = _run(capsys, "run", "example1", "--log-dir", str(blocker / "sub"))
    assert code == 2
    assert str(blocker) in err


def test_list_names_scenarios_and_estimators(capsys):
    code, out, err = _run(capsys, "list")
    assert code == 0
    for name in (
        "example1",
        "example2",
        "example3",
        "algorithm_a",
        "algorithm_b",
        "algorithm_c",
        "distributed",
    ):
        assert name in out


def test_check_json(capsys):
    code, out, err = _run(capsys, "check", "example1", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["identifiable"] is True and report["reasons"] == []


def test_run_warns_before_a_non_identifiable_scenario(tmp_path, capsys):
    flat = tmp_path / "flat.toml"
    flat.write_text(
        'name = "flat"\ndt = 0.01\nduration = 2.0\n[params]\na = -1.0\nh = 0.5\n'
        '[[terms]]\ndelay = 0.0\nA = [["a"]]\n[[terms]]\ndelay = "h"\nA = [[0.5]]\n'
        "[initial]\npast = [0.0]\nx0 = [0.0]\n"
        "[unknown]\nh = { guess = 0.4, min = 0.0, max = 1.0 }\n"
    )
    code, out, err = _run(capsys, "run", str(flat))
    assert code == 0
    assert "may not be identifiable" in err


def test_demo_writes_runs_and_says_how_to_open(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "estimators.cli", "demo"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    runs = sorted((tmp_path / "runs").iterdir())
    assert {p.suffix for p in runs} == {".rrd", ".mcap"}
    assert "delay-logs view" in proc.stdout and "Foxglove" in proc.stdout
    assert "converged" in proc.stdout


def test_values_are_data_not_code():
    assert parse_value("0.3") == 0.3 and parse_value("3") == 3
    assert parse_value("true") is True and parse_value("none") is None
    assert parse_value("0.1,0.2") == [0.1, 0.2]
    assert parse_value("__import__('os')") == "__import__('os')"
