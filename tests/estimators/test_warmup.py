"""The cold-cache compile in parallel processes (`estimators.warmup.compile_in_parallel`)."""

from __future__ import annotations

import functools
import os

import numba as nb
import numpy as np
import pytest

from delay_env import DelayIdEnv, core
from delay_env.plant import Plant
from estimators import warmup


def test_the_step_job_compiles_the_signature_an_env_steps_with():
    """`_compile_step` compiles `step_envs` without running it, for the argument types of
    `Plant.step_arguments`: an env's step then needs no other signature (else the parallel
    compile would be done twice)."""
    env = DelayIdEnv("example1")
    env.reset(seed=0)
    env.step(np.array([1.0]))
    plant = Plant(env.scenario, 1)
    theta = np.zeros((1, env.scenario.action_size))
    wanted = tuple(nb.typeof(a) for a in plant.step_arguments(theta))
    assert list(core.step_envs.signatures) == [wanted]


@pytest.fixture
def compiled_here(monkeypatch):
    calls = []
    monkeypatch.setattr(warmup, "_compile", lambda: calls.append(os.getpid()))
    return calls


def test_jobs_run_in_other_processes_then_the_rest_here(compiled_here):
    warmup.compile_in_parallel((os.getpid, os.getpid))
    assert compiled_here == [os.getpid()]


def test_an_error_in_a_job_is_raised_here(compiled_here):
    with pytest.raises(ValueError, match="invalid literal"):
        warmup.compile_in_parallel((functools.partial(int, "x"), os.getpid))


def test_a_worker_that_dies_leaves_the_compile_to_this_process(compiled_here):
    warmup.compile_in_parallel((functools.partial(os._exit, 3), os.getpid))
    assert compiled_here == [os.getpid()]


def test_without_processes_it_all_compiles_here(compiled_here, monkeypatch):
    def no_processes(*args, **kwargs):
        raise OSError("no semaphores here")

    monkeypatch.setattr(warmup, "ProcessPoolExecutor", no_processes)
    warmup.compile_in_parallel()
    assert compiled_here == [os.getpid()]
