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
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb
from numba.core import types


def kernel(**options: Any) -> Callable:
    """A decorator: `numba.njit` (cached, without the GIL) whose callers never specialise it on
    constant values. ``options`` go to `numba.njit` (``inline``, ``parallel``, ``_nrt`` ...)."""
    jit = nb.njit(cache=True, nogil=True, **options)

    def decorate(fn: Callable) -> Callable:
        return typed_by_type(jit(fn))

    return decorate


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
