"""The nonlinear part of the right-hand side: the scenario's ``rhs`` expressions, compiled per
structure (`delay_env.compiled_rhs`) and called here through their machine-code addresses.

The model (23) of the paper::

    x'(t) = [linear terms, kernels, W(t)] + f(t, x(t), y_1, ..., y_L, p(t)),
    y_l = z_l(t - d_l(t, p)),   z_l a state or input entry,

is evaluated by `nonlinear_add`: it finds each delayed value y_l (and its derivative when the
sensitivity is wanted) in the history or the input, exactly as the linear terms do, then calls
the generated ``rhs``. Its sensitivity to the parameters comes from the generated code too, the
chain rule through the delays included (35, generalised)::

    d f / d p_k = (d f / d p_k)|_y - sum_l (d f / d y_l) z_l'(t - d_l) (d d_l / d p_k)

The generated functions are C callbacks (``numba.cfunc``): the core is compiled once for every
scenario, and a new structure costs only the compilation of its own few lines. Their addresses
travel in the packed int array (``IS_NL``), so they are valid in the process that packed it.
"""

from __future__ import annotations

import numba as nb
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from ..callbacks import PYTHON_CALLBACKS
from .decorators import _hot, _hot_inline
from .history import history_value_at
from .inputs import input_value_at
from .layout import (
    D_N,
    D_P,
    D_U,
    FS_SCAL,
    IS_NL,
    IS_P2COL,
    NL_ADDR_DELAY,
    NL_ADDR_RHS,
    NL_L,
    NL_LOOKUPS,
    NL_ON,
    NL_P,
    NL_SCRATCH,
    float_segment,
    int_segment,
    packed_dim,
)

if nb.config.DISABLE_JIT:  # plain Python for debugging: views instead of pointers

    def _ptr(arr, off):
        return arr[off:]

    def _call_delay(addr, lookup, t, pv):
        return PYTHON_CALLBACKS[addr](lookup, t, pv)

    def _call_rhs(addr, t, x, y, yd, pv, f, gj, want_jac):
        PYTHON_CALLBACKS[addr](t, x, y, yd, pv, f, gj, want_jac)

else:

    @intrinsic
    def _ptr(typingctx, arr, off):
        """The address of arr[off] (a 1-D float64 array) as a ``double *``."""
        sig = types.CPointer(types.float64)(arr, off)

        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            return builder.gep(data, [args[1]])

        return sig, codegen

    @intrinsic
    def _call_delay(typingctx, addr, lookup, t, pv):
        """``delay(lookup, t, pv)`` of the generated code at address `addr`: d_l(t, p)."""
        sig = types.float64(addr, lookup, t, pv)

        def codegen(context, builder, signature, args):
            dbl = ir.DoubleType()
            fnty = ir.FunctionType(dbl, [ir.IntType(64), dbl, dbl.as_pointer()])
            fn = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(fn, list(args[1:]))

        return sig, codegen

    @intrinsic
    def _call_rhs(typingctx, addr, t, x, y, yd, pv, f, gj, want_jac):
        """``rhs(t, x, y, yd, pv, f, gj, want_jac)`` of the generated code at address `addr`."""
        sig = types.void(addr, t, x, y, yd, pv, f, gj, want_jac)

        def codegen(context, builder, signature, args):
            dbl = ir.DoubleType()
            ptr = dbl.as_pointer()
            fnty = ir.FunctionType(
                ir.VoidType(), [dbl, ptr, ptr, ptr, ptr, ptr, ptr, ir.IntType(64)]
            )
            fn = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(fn, list(args[1:]))
            return context.get_dummy_value()

        return sig, codegen


@_hot_inline
def has_nonlinear(pi):
    """Whether the scenario has an ``rhs`` (the generated part of the right-hand side)."""
    return pi[int_segment(pi, IS_NL) + NL_ON] == 1


def nonlinear_scratch(states: int, inputs: int, lookups: int, params: int) -> int:
    """Floats of scratch `nonlinear_add` needs: y, y' and the delays (L each), d f / d p (n P)
    and one lookup's x(s), x'(s) or u(s), u'(s)."""
    return 3 * lookups + states * params + 2 * max(states, inputs, 1)


@_hot_inline
def _scratch_offsets(pi, wo):
    """Where y, y', the delays d, d f / d p and a lookup's values start in the scratch."""
    nl = int_segment(pi, IS_NL)
    L = pi[nl + NL_L]
    yo = wo + pi[nl + NL_SCRATCH]
    ydo = yo + L
    do = ydo + L
    gjo = do + L
    return nl, L, yo, ydo, do, gjo, gjo + packed_dim(pi, D_N) * pi[nl + NL_P]


@_hot
def nonlinear_lookups(t, hist, i, k, sig, so, pi, pf, pv, pvo, want_jac, work, wo):
    """The delayed values y_l = z_l(t - d_l) of the generated part at time t, their derivatives
    (when `want_jac`) and delays, into the scratch work[wo:] (`nonlinear_scratch` floats from
    its NL_SCRATCH offset); p = pv[pvo:]. They depend on t, the history and the input alone, not
    on the stage state, so RK4's stages at one time share them (`nonlinear_apply`).

    Sub-env i's history ends at grid point k (t in [k dt, (k + 1) dt]); a delayed value takes
    the side of s + (k + 1/2) dt - t at a discontinuity, the step's midpoint delayed time for a
    constant delay, as the linear terms' s_ref."""
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    nl, L, yo, ydo, do, _, tmp = _scratch_offsets(pi, wo)
    shift = (k + 0.5) * pf[float_segment(pi, FS_SCAL)] - t
    addr_delay = pi[nl + NL_ADDR_DELAY]
    for lk in range(L):
        d = _call_delay(addr_delay, lk, t, _ptr(pv, pvo))
        s = t - d
        comp = pi[nl + NL_LOOKUPS + L + lk]
        work[do + lk] = d
        if pi[nl + NL_LOOKUPS + lk] == 0:
            history_value_at(hist, i, k, s, s + shift, pi, pf, work, tmp, want_jac)
            work[yo + lk] = work[tmp + comp]  # d <= 0: the stage state's, in `nonlinear_apply`
            work[ydo + lk] = work[tmp + n + comp] if want_jac else 0.0
        else:
            input_value_at(sig, so, s, s + shift, pi, pf, work, tmp, want_jac)
            work[yo + lk] = work[tmp + comp]
            work[ydo + lk] = work[tmp + p + comp] if want_jac else 0.0


@_hot
def nonlinear_apply(t, xs, xo, pi, pv, pvo, f, fo, jac, want_jac, work, wo):
    """f[fo:fo+n] += the generated f(t, x, y, p) (23) at the stage state x = xs[xo:xo+n], the
    delayed values y of `nonlinear_lookups` at t (a state's delayed value with a delay <= 0 is
    the stage state's own); jac (n, U) += its d f / d theta when `want_jac` (the lookups then
    made with it)."""
    n = packed_dim(pi, D_N)
    nl, L, yo, ydo, do, gjo, _ = _scratch_offsets(pi, wo)
    for lk in range(L):
        if pi[nl + NL_LOOKUPS + lk] == 0 and work[do + lk] <= 0.0:
            work[yo + lk] = xs[xo + pi[nl + NL_LOOKUPS + L + lk]]
    _call_rhs(
        pi[nl + NL_ADDR_RHS],
        t,
        _ptr(xs, xo),
        _ptr(work, yo),
        _ptr(work, ydo),
        _ptr(pv, pvo),
        _ptr(f, fo),
        _ptr(work, gjo),
        1 if want_jac else 0,
    )
    if want_jac:
        U = packed_dim(pi, D_U)
        P = pi[nl + NL_P]
        p2c0 = int_segment(pi, IS_P2COL)
        for kp in range(P):
            c = pi[p2c0 + kp]
            if c < 0 or c >= U:
                continue
            for j in range(n):
                jac[j, c] += work[gjo + j * P + kp]


@_hot
def nonlinear_add(t, xs, xo, hist, i, k, sig, so, pi, pf, pv, pvo, f, fo, jac, want_jac, work, wo):
    """`nonlinear_lookups` at t, then `nonlinear_apply` at the stage state xs[xo:xo+n]: f += the
    generated part, jac += its d f / d theta when `want_jac`. work[wo:] is the right-hand side's
    scratch (`rhs_scratch`)."""
    nonlinear_lookups(t, hist, i, k, sig, so, pi, pf, pv, pvo, want_jac, work, wo)
    nonlinear_apply(t, xs, xo, pi, pv, pvo, f, fo, jac, want_jac, work, wo)


@_hot_inline
def nonlinear_delays_near(t, tol, pi, pv, pvo, sig, so, jt0, jumps):
    """Whether some delayed value of the generated part lies within tol of a jump at time t:
    x's at 0, or one of the input's `jumps` jump times sig[jt0:] (then x'(t-) != x'(t+))."""
    nl = int_segment(pi, IS_NL)
    L = pi[nl + NL_L]
    for lk in range(L):
        s = t - _call_delay(pi[nl + NL_ADDR_DELAY], lk, t, _ptr(pv, pvo))
        if abs(s) <= tol:
            return True
        if pi[nl + NL_LOOKUPS + lk] == 1:
            for c in range(jumps):
                if abs(sig[jt0 + c] - s) <= tol:
                    return True
    return False
