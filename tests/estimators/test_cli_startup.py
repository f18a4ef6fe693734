"""``delay-id --help``, ``delay-id list`` and a bad argument answer without importing the heavy
libraries (numba, scipy, sympy, pandas, matplotlib, rerun): what they import, not how long it
takes. And the list of built-in estimators read from the source agrees with the registry."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numba", "scipy", "sympy", "pandas", "matplotlib", "rerun", "pyarrow", "ray")
#: not heavy, but a quarter of a second together: the parser and ``list`` do without them too
STARTUP = ("gymnasium", "numpy")

#: runs ``delay-id ARGV...`` in this process and prints the heavy modules it imported
PROBE = f"""
import contextlib, io, json, sys
from estimators.cli import main
out, err = io.StringIO(), io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    try:
        code = main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
heavy = sorted(m for m in {HEAVY + STARTUP!r} if m in sys.modules)
print(json.dumps({{"code": code, "heavy": heavy, "out": out.getvalue(), "err": err.getvalue()}}))
"""


def _python(code: str, timeout: float = 600) -> str:
    """What ``python -c code`` prints (it must succeed)."""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _probe(*argv: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize(
    "argv, code",
    [
        (["--help"], 0),
        (["run", "--help"], 0),
        (["compare", "--help"], 0),
        (["show-code", "--help"], 0),
        (["list"], 0),
        (["nosuch"], 2),
        (["run", "example1", "--seed", "-1"], 2),
        (["compare", "example1"], 2),
    ],
)
def test_help_list_and_bad_arguments_import_nothing_heavy(argv, code):
    result = _probe(*argv)
    assert result["code"] == code, result["err"]
    assert result["heavy"] == [], f"delay-id {' '.join(argv)} imported {result['heavy']}"
    assert result["out"] or result["err"]


def test_the_packages_import_nothing_heavy():
    out = _python(
        "import sys, delay_env, estimators, logging_tools, estimators.cli, logging_tools.cli; "
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))",
        timeout=120,
    )
    assert out.strip() == "[]"


def test_the_lazy_names_are_the_modules_names():
    import delay_env
    import estimators
    import logging_tools

    for package in (delay_env, estimators, logging_tools):
        for name in package.__all__:
            assert getattr(package, name) is not None, f"{package.__name__}.{name}"
        assert set(package.__all__) <= set(dir(package))
    from estimators import AlgorithmA, fit
    from estimators.fit import fit as fit_itself
    from estimators.sliding_mode import AlgorithmA as itself

    assert AlgorithmA is itself and fit is fit_itself
    with pytest.raises(AttributeError):
        estimators.no_such_name  # noqa: B018


def test_the_catalogue_is_the_registry():
    """``delay-id list`` reads names and summaries from the source; they are the registry's."""
    from estimators import base
    from estimators.cli import catalogue

    assert catalogue.BUILTIN_MODULES == base.BUILTIN_MODULES
    registry = {}
    for name in base.available():
        doc = (base.estimator_class(name).__doc__ or "").strip().splitlines()
        registry[name] = doc[0] if doc else ""
    assert catalogue.builtin_estimators() == registry


def test_the_scenario_catalogue_is_the_loader_s():
    from delay_env import list_builtin_scenarios, load_scenario
    from estimators.cli import catalogue

    loaded = {}
    for name in list_builtin_scenarios():
        scenario = load_scenario(name)
        loaded[name] = (scenario.unknown_names, scenario.description)
    assert catalogue.builtin_scenarios() == loaded


@pytest.mark.parametrize("first, second", [("gymnasium", "delay_env"), ("delay_env", "gymnasium")])
def test_gym_make_after_a_lazy_import(first, second):
    """The ids are registered whichever of gymnasium and delay_env is imported first."""
    out = _python(
        f"import {first}, {second}\n"
        "import gymnasium as gym\n"
        "env = gym.make('delay_env/DelayID-v0', scenario='example1')\n"
        "venv = gym.make_vec('delay_env/Example1-v0', num_envs=2)\n"
        "print(type(env.unwrapped).__name__, type(venv).__name__)"
    )
    assert out.split() == ["DelayIdEnv", "DelayIdVectorEnv"]


def test_a_simulated_env_imports_no_file_reader_or_code_generator():
    """An env of a simulated linear scenario (make, reset, a step; single and vector) imports
    neither pandas (the recorded-data readers) nor sympy (the nonlinear code generator): each
    costs about a second before the first step."""
    out = _python(
        "import sys, numpy as np, gymnasium as gym, delay_env\n"
        "env = gym.make('delay_env/DelayID-v0', scenario='example1')\n"
        "env.reset(seed=0); env.step(np.array([1.0]))\n"
        "venv = gym.make_vec('delay_env/Example2-v0', num_envs=2)\n"
        "venv.reset(seed=0); venv.step(np.tile([1.8, 2.7], (2, 1)))\n"
        "print(sorted(m for m in ('sympy', 'pandas') if m in sys.modules))"
    )
    assert out.strip() == "[]"
