"""The generated right-hand sides' plain Python functions under ``NUMBA_DISABLE_JIT=1``.

With the JIT off there are no machine-code addresses: `delay_env.compiled_rhs` registers each
generated function here under a stand-in address (its ``id``), and `delay_env.core.nonlinear`
calls it through the same address slot of the packed plant. A registry of its own, so that the
core does not import the code generator (sympy) to find it.
"""

from __future__ import annotations

#: stand-in address -> the generated module's plain function
PYTHON_CALLBACKS: dict[int, object] = {}
