"""The first run on a machine compiles the simulation core and the estimators' kernels (numba,
cached on disk afterwards): say so before it starts, show that the process is alive while it
lasts, and say how long it took, instead of minutes of silence.

numba compiles on one core. The kernels of a run are compiled in separate processes, one per
core (`compile_in_parallel`), each writing what it compiled to the shared on-disk cache; the
run then loads them from there.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import TextIO

__all__ = ["COLD_COMPILE", "is_cold", "ensure_compiled", "compile_in_parallel"]

#: what the first run costs, measured with an empty cache on a 2-core machine (README)
COLD_COMPILE = "about 2 1/2 minutes on 2 cores"
#: seconds between two "still compiling" lines
HEARTBEAT = 30.0


def _dispatchers():
    from delay_env import core

    from . import _sliding_kernels as kern

    return (core.reset_envs, core.step_envs, core.batch_outcome, kern.sliding_mode_update)


def is_cold() -> bool:
    """Whether some kernel a run needs is not in numba's cache yet (or its source changed
    since it was cached). When the cache cannot be inspected, False (say nothing)."""
    try:
        return any(not d._cache._cache_file._load_index() for d in _dispatchers())
    except Exception:  # numba's cache layout is not its public API
        return False


def _heartbeat(stop: threading.Event, stream: TextIO, start: float) -> None:
    while not stop.wait(HEARTBEAT):
        print(
            f"  ... still compiling ({time.perf_counter() - start:.0f} s)", file=stream, flush=True
        )


def ensure_compiled(stream: TextIO | None = None) -> float | None:
    """Compile (or load) the kernels of a run now, with a notice when they are not cached:
    one line before, one every `HEARTBEAT` seconds, one after. Returns the seconds it took when
    it compiled, else None."""
    if not is_cold():
        return None
    stream = stream or sys.stderr
    print(
        f"compiling the simulation core and the estimators for this machine, once "
        f"({COLD_COMPILE}; later runs load them from the cache) ...",
        file=stream,
        flush=True,
    )
    start = time.perf_counter()
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(stop, stream, start), daemon=True)
    beat.start()
    try:
        compile_in_parallel()
    finally:
        stop.set()
        beat.join()
    seconds = time.perf_counter() - start
    print(f"compiled in {seconds:.0f} s", file=stream, flush=True)
    return seconds


def _compile() -> None:
    """One step of Example 1 through the env and Algorithm A: every kernel a run calls."""
    _example1_with_algorithm_a(step=True)


def _example1_with_algorithm_a(step: bool) -> None:
    """Example 1's env reset, Algorithm A reset and updated on the observation after one env
    step (`step`) or on the reset's own."""
    from delay_env import DelayIdEnv

    from .base import make

    env = DelayIdEnv("example1")
    obs, info = env.reset(seed=0)
    est = make("algorithm_a")
    estimate = est.reset(info["model"])
    if step:
        obs, *_ = env.step(estimate)
    est(obs)


def _compile_step() -> None:
    """The core's step (`delay_env.core.step_envs`) for Example 1's plant, compiled for the
    signature an env calls it with, without running it."""
    import numba as nb
    import numpy as np

    from delay_env import core, load_scenario
    from delay_env.plant import Plant

    plant = Plant(load_scenario("example1"), 1)
    theta = np.zeros((1, plant.scenario.action_size))
    core.step_envs.compile(tuple(nb.typeof(a) for a in plant.step_arguments(theta)))


def _compile_reset_and_update() -> None:
    """An env's reset and Algorithm A's update on the observation it returns."""
    _example1_with_algorithm_a(step=False)


#: what the processes of `compile_in_parallel` compile, one job each (together: `_compile`)
JOBS = (_compile_step, _compile_reset_and_update)


def compile_in_parallel(jobs=JOBS) -> None:
    """Compile `jobs` in as many processes at once as there are cores, then `_compile` here (it
    loads what they cached and compiles what is left). Where processes cannot be started, it all
    compiles here; an error in a job is raised here."""
    workers = min(len(jobs), os.cpu_count() or 1)
    if workers > 1:
        spawn = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked numba state
        try:
            with ProcessPoolExecutor(workers, mp_context=spawn) as pool:
                for done in [pool.submit(job) for job in jobs]:
                    done.result()
        except (OSError, BrokenProcessPool):
            pass  # no processes here (a sandbox, a killed worker): the compile below does it all
    _compile()
