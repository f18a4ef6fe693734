"""The whole suite's set-up: a cold numba cache is filled once, before the tests start.

Without it every pytest-xdist worker compiles the same kernels at the start of its first test
(minutes each, on every core at once); here they compile once, in one process per core
(`estimators.warmup.compile_in_parallel`), and the workers load them from the cache.
"""

from __future__ import annotations

import sys


def pytest_configure(config):
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has done it
        return
    from estimators import warmup

    warmup.ensure_compiled(sys.__stderr__)
