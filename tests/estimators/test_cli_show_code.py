"""``delay-id show-code``: the generated module of a nonlinear scenario is readable Python whose
plain functions compute f of model (23) and its sensitivities (35) as derived by hand; a
scenario without ``rhs`` or a missing file is one line and exit code 2."""

from __future__ import annotations

import ast
import importlib.util
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delay_env import generated_code, load_scenario
from estimators.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _import_file(path: Path):
    """The module of a generated file, imported under a name of its own (not the cache's)."""
    spec = importlib.util.spec_from_file_location(f"shown_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_code_is_python_with_the_equation_as_a_comment(capsys):
    code, out, err = _run(capsys, "show-code", "mackey_glass")
    assert code == 0, err
    tree = ast.parse(out)
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert {"delay", "rhs"} <= functions
    comments = [line for line in out.splitlines() if line.startswith("#")]
    assert "# x0' = beta * x0(t - tau) / (1 + x0(t - tau) ** m) - gamma * x0" in comments
    assert out == generated_code("mackey_glass") == generated_code(load_scenario("mackey_glass"))


def test_the_plain_functions_agree_with_the_derivatives_by_hand(capsys):
    code, out, err = _run(capsys, "show-code", "mackey_glass", "--path")
    assert code == 0, err
    path = Path(out.strip())
    assert path.is_file() and path.read_text() == generated_code("mackey_glass")
    module = _import_file(path)

    sc = load_scenario("mackey_glass")
    names = sc.param_names
    values = {"beta": 2.0, "gamma": 1.0, "m": 10.0, "tau": 0.8}
    pv = np.array([values[name] for name in names])
    beta, gamma, m, tau = (values[name] for name in ("beta", "gamma", "m", "tau"))
    t, x_now, y, yd = 3.0, 0.7, 0.9, -0.4  # x(t), y = x(t - tau), yd = x'(t - tau)

    f = np.zeros(1)
    gj = np.zeros(len(names))
    module.rhs(t, np.array([x_now]), np.array([y]), np.array([yd]), pv, f, gj, 1)
    assert module.delay(0, t, pv) == tau

    # f = beta y / (1 + y^m) - gamma x
    assert f[0] == pytest.approx(beta * y / (1 + y**m) - gamma * x_now, rel=1e-14)
    # d f / d y = beta (1 + y^m - m y^m) / (1 + y^m)^2, and y moves with tau: dy/dtau = -yd
    df_dy = beta * (1 + y**m - m * y**m) / (1 + y**m) ** 2
    by_hand = {
        "beta": y / (1 + y**m),
        "gamma": -x_now,
        "m": -beta * y * y**m * math.log(y) / (1 + y**m) ** 2,
        "tau": -df_dy * yd,
    }
    for k, name in enumerate(names):
        assert gj[k] == pytest.approx(by_hand[name], rel=1e-12, abs=1e-15), name


def test_without_want_jac_only_f_is_written(capsys):
    code, out, _ = _run(capsys, "show-code", "mackey_glass", "--path")
    assert code == 0
    module = _import_file(Path(out.strip()))
    f, gj = np.full(1, 1.0), np.full(4, np.nan)
    module.rhs(0.0, np.ones(1), np.ones(1), np.ones(1), np.ones(4), f, gj, 0)
    assert f[0] == pytest.approx(1.0 + 1.0 / 2.0 - 1.0)  # f is added to what is there
    assert np.isnan(gj).all()


@pytest.mark.parametrize(
    "argv, what",
    [
        (["show-code", "example1"], "example1: has no rhs"),
        (["show-code", "nosuch_dir/plant.toml"], "plant.toml"),
        (["show-code", "example1", "--path"], "example1: has no rhs"),
    ],
)
def test_errors_are_one_line_and_exit_2(capsys, argv, what):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert out == ""
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("delay-id show-code: ") and what in lines[0]


def test_generated_code_refuses_a_linear_scenario_with_a_value_error():
    with pytest.raises(ValueError, match="nothing is generated"):
        generated_code("example1")


def test_the_cache_directory_is_delay_id_cache_dir(tmp_path):
    env = {**os.environ, "DELAY_ID_CACHE_DIR": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-m", "estimators.cli", "show-code", "saturation", "--path"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    path = Path(proc.stdout.strip())
    assert path.parent == tmp_path / "generated" and path.is_file()
