"""How the core's kernels are compiled (`delay_env.jit.kernel` with the core's options).

``_jit`` is for entry points called from Python, ``_hot`` for helpers on the step's hot path
(no reference counting), ``_hot_inline`` for those that numba inlines into their callers.
Inlining (``inline="always"``) works across the core's modules: numba inlines at the IR level,
whatever module the callee lives in.
"""

from __future__ import annotations

from ..jit import kernel

_jit = kernel(fastmath=False)
# Hot helpers run without numba's reference counting: a call to a compiled function would
# otherwise increment and decrement the count of each of its array arguments (atomic operations
# that cost more than the arithmetic). They allocate nothing, so they need none.
_hot = kernel(fastmath=False, _nrt=False)
_hot_inline = kernel(fastmath=False, _nrt=False, inline="always")

# Hot-path convention: a vector argument is a 1-D buffer and an offset (``buf, off``), never a
# slice. Every array view costs an atomic reference-count increment and decrement in numba's
# runtime, which dominated the step when the kernels sliced their scratch space.
