"""Kernels compile once per argument type, not once per constant value (`delay_env.jit`)."""

import importlib

import numba as nb
import pytest
from numba.core.dispatcher import Dispatcher

from delay_env.jit import literal_specialisations, typed_by_type

KERNEL_MODULES = (
    "delay_env.core.group_step",
    "delay_env.core.history",
    "delay_env.core.inputs",
    "delay_env.core.layout",
    "delay_env.core.observe",
    "delay_env.core.residual",
    "delay_env.core.rhs",
    "delay_env.core.shared",
    "delay_env.core.steppers",
    "delay_env.recorded_env",
    "estimators._sliding_kernels",
    "estimators.baselines._base",
    "estimators.baselines._identifier",
    "estimators.baselines.cross_correlation",
    "estimators.baselines.gradient",
    "estimators.baselines.least_squares",
)


def _callee(a, k, flag):
    return a + k if flag else a - k


def _pair(wrap):
    callee = wrap(nb.njit(_callee))

    @nb.njit
    def caller(a):
        return callee(a, 0, True) + callee(a, 1, False) + callee(a, 2, True)

    assert caller(1.0) == (1.0 + 0) + (1.0 - 1) + (1.0 + 2)
    return callee


def test_numba_still_specialises_plain_callees_on_constants():
    """The reason for `delay_env.jit`: without it, three calls compile three callees."""
    callee = _pair(lambda d: d)
    assert len(callee.signatures) == 3
    assert len(literal_specialisations([callee])) == 3


def test_a_kernel_compiles_once_for_every_constant():
    """If a numba release stops asking `get_call_template`, this fails (literals return)."""
    callee = _pair(typed_by_type)
    assert literal_specialisations([callee]) == []
    assert len(callee.signatures) == 1


@pytest.mark.parametrize("name", KERNEL_MODULES)
def test_every_kernel_of_the_project_is_made_by_kernel(name):
    module = importlib.import_module(name)
    plain = [
        attr
        for attr, obj in vars(module).items()
        if isinstance(obj, Dispatcher)
        and obj.__module__ == name
        and "get_call_template" not in vars(obj)
    ]
    assert plain == [], f"{name}: compiled with numba.njit directly: {plain}"


def test_a_kernel_cache_is_keyed_by_the_core_sources():
    """An edit in one module of the core makes the cached kernels of all of them stale: each
    kernel's cache stamp holds the digest of the core's sources (numba alone checks only the
    kernel's own file, so a caller would keep an inlined copy of an edited callee)."""
    from delay_env.core import history, steppers
    from delay_env.jit import core_sources_digest

    for dispatcher in (steppers.step_envs, steppers.step_envs_parallel, history.history_value):
        own, digest = dispatcher._cache._cache_file._source_stamp
        assert digest == core_sources_digest()
        assert own != digest


def test_the_kernels_run_as_plain_python_under_numba_disable_jit():
    """``NUMBA_DISABLE_JIT=1`` (the README's way to debug the core) runs an env and an estimator
    as plain Python: the same observations as the compiled kernels, to rounding."""
    import json
    import os
    import subprocess
    import sys

    script = (
        "import json, gymnasium as gym, delay_env, estimators\n"
        "env = gym.make('delay_env/Example1-v0'); obs, info = env.reset(seed=0)\n"
        "est = estimators.make('algorithm_a'); a = est.reset(info['model'])\n"
        "for _ in range(50):\n"
        "    obs, *_ = env.step(a); a = est(obs)\n"
        "print(json.dumps([float(obs['x'][0]), float(a[0])]))\n"
    )
    runs = []
    for disable in ("1", "0"):
        env = {**os.environ, "NUMBA_DISABLE_JIT": disable}
        proc = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=600, env=env
        )
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads(proc.stdout))
    assert runs[0] == pytest.approx(runs[1], rel=1e-12, abs=1e-14)
