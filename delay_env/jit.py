"""How the project's numba kernels are compiled: one specialisation per argument type.

`kernel(**options)` is ``numba.njit(cache=True, nogil=True, **options)`` with one change. When a
compiled function calls another with a constant (``plant_rhs(..., 0, True, ...)``), numba types
the constant as a literal (``Literal[int](0)``, ``Literal[bool](True)``) and compiles the callee
once per combination of constant *values*: the core's right-hand side was compiled seven times
and its kernel term eight, and the first run compiled for twice as long as it needs to. A kernel
made here types every argument of such a call by its plain type (``int64``, ``bool``), so each
callee compiles once per combination of argument types. The constants still reach LLVM, which
inlines the callee and folds them as before.

The hook is numba's `Dispatcher.get_call_template`, the method through which a caller's type
inference asks the callee for a signature; `tests/delay_env/test_jit.py` fails if a numba release
stops calling it (a literal specialisation would appear again).

**Cache freshness.** numba's on-disk cache of a function is dropped when the function's own
source file changes, not when a function it calls (and inlines) changes in another file. The
simulation core is a package of several modules whose kernels inline each other, and every
kernel of the project calls into it, so a kernel made here is also keyed by a digest of the
core package's sources (`core_sources_digest`): an edit anywhere in `delay_env.core`
recompiles every cached kernel instead of leaving stale machine code behind.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba as nb
from numba.core import types


def kernel(**options: Any) -> Callable:
    """A decorator: `numba.njit` (cached, without the GIL) whose callers never specialise it on
    constant values. ``options`` go to `numba.njit` (``inline``, ``parallel``, ``_nrt`` ...)."""
    jit = nb.njit(cache=True, nogil=True, **options)

    def decorate(fn: Callable) -> Callable:
        compiled = jit(fn)
        if nb.config.DISABLE_JIT:  # NUMBA_DISABLE_JIT=1: the plain function, for debugging
            return compiled
        return keyed_by_core_sources(typed_by_type(compiled))

    return decorate


#: the simulation core's sources: every kernel inlines some of them
CORE_SOURCES = Path(__file__).resolve().parent / "core"


@functools.cache
def core_sources_digest() -> str:
    """SHA-256 of the core package's sources (`CORE_SOURCES`, its ``*.py`` in name order)."""
    digest = hashlib.sha256()
    for path in sorted(CORE_SOURCES.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def keyed_by_core_sources(dispatcher):
    """Make ``dispatcher``'s on-disk cache stale when any source of the core changes, not only
    its own file (numba's index keeps the stamp it was written with and drops the entries
    when it differs)."""
    cache_file = dispatcher._cache._cache_file
    cache_file._source_stamp = (cache_file._source_stamp, core_sources_digest())
    return dispatcher


def typed_by_type(dispatcher):
    """Make calls to ``dispatcher`` from compiled code compile it for the arguments' plain types
    (literals widened with `numba.core.types.unliteral`)."""
    by_value = dispatcher.get_call_template

    def get_call_template(args, kws):
        return by_value(
            tuple(types.unliteral(a) for a in args), {k: types.unliteral(v) for k, v in kws.items()}
        )

    dispatcher.get_call_template = get_call_template
    return dispatcher


def literal_specialisations(dispatchers) -> list[str]:
    """The compiled signatures among ``dispatchers`` that hold a literal type (none is expected
    for kernels made by `kernel`)."""
    found = []
    for d in dispatchers:
        for sig in d.signatures:
            if any(isinstance(a, types.Literal) for a in sig):
                found.append(f"{d.py_func.__qualname__}{sig}")
    return found
