"""The right-hand side of the plant, one sub-env at one time::

    x'(t) = sum_terms   A(t) x(t - d_j(t)) + B(t) u(t - d_j(t))            (17), (22), (44)
          + sum_kernels int_lo^hi w(xi) [A x(t - xi) + B u(t - xi)] dxi    (18), (21)
          + W(t)                                                          (Remark 1)

with the parameter values at t (`param_values_at`), its sensitivity d f / d theta (35), and the
scratch sizes it needs (`work_size`, `work_row_size`).
"""

from __future__ import annotations

import math

from ..scenario_types import Scenario
from .decorators import _hot, _hot_inline, _jit
from .history import history_prefix_at, history_value_at
from .inputs import input_prefix_at, input_value_at
from .layout import (
    D_FORC,
    D_KJ,
    D_KS,
    D_N,
    D_P,
    D_P_,
    D_Q,
    D_T,
    D_U,
    FS_EC,
    FS_FAMP,
    FS_FW,
    FS_KC,
    FS_KHI,
    FS_KLO,
    FS_KW_V,
    FS_KW_XI,
    FS_PCOEF,
    FS_PTAB_T,
    FS_PTAB_V,
    FS_SCAL,
    FS_TDVAL,
    IS_COLKIND,
    IS_COLREF,
    IS_ECOL,
    IS_EIDX,
    IS_EISB,
    IS_EOFF,
    IS_KCOL,
    IS_KGRID,
    IS_KIDX,
    IS_KISB,
    IS_KOFF,
    IS_KTHETA,
    IS_KWOFF,
    IS_P2COL,
    IS_PKIND,
    IS_PTOFF,
    IS_TDIDX,
    _row_layout,
    float_segment,
    int_segment,
    packed_dim,
    rhs_scratch,
)
from .nonlinear import has_nonlinear, nonlinear_add, nonlinear_delays_near, nonlinear_scratch
from .packing import kernel_points


@_hot_inline
def param_values_at(t, pi, pf, th, tho, use_theta, pv, pvo):
    """pv[pvo + k] = value of parameter k at time t; th[tho + c] overrides the parameter of
    action column c when use_theta."""
    P = packed_dim(pi, D_P_)
    kind0 = int_segment(pi, IS_PKIND)
    coef0 = float_segment(pi, FS_PCOEF)
    toff0 = int_segment(pi, IS_PTOFF)
    tt0 = float_segment(pi, FS_PTAB_T)
    tv0 = float_segment(pi, FS_PTAB_V)
    for k in range(P):
        kind = pi[kind0 + k]
        if kind == 0 or kind == 3:
            pv[pvo + k] = pf[coef0 + 4 * k]
        elif kind == 1:
            c = coef0 + 4 * k
            pv[pvo + k] = pf[c] + pf[c + 1] * math.sin(pf[c + 2] * t + pf[c + 3])
        else:
            a, b = pi[toff0 + k], pi[toff0 + k + 1]
            if t <= pf[tt0 + a]:
                pv[pvo + k] = pf[tv0 + a]
            elif t >= pf[tt0 + b - 1]:
                pv[pvo + k] = pf[tv0 + b - 1]
            else:
                m = a
                while pf[tt0 + m + 1] < t:
                    m += 1
                w = (t - pf[tt0 + m]) / (pf[tt0 + m + 1] - pf[tt0 + m])
                pv[pvo + k] = (1.0 - w) * pf[tv0 + m] + w * pf[tv0 + m + 1]
    if use_theta:
        substitute_theta(pi, th, tho, pv, pvo)


@_hot_inline
def substitute_theta(pi, th, tho, pv, pvo):
    """pv[pvo + k] = th[tho + c] for each action column c that estimates parameter k."""
    U = packed_dim(pi, D_U)
    ck0 = int_segment(pi, IS_COLKIND)
    cr0 = int_segment(pi, IS_COLREF)
    for c in range(U):
        if pi[ck0 + c] == 0:
            pv[pvo + pi[cr0 + c]] = th[tho + c]


@_jit
def param_values(t, pi, pf, theta, use_theta, pv):
    """pv[k] = value of parameter k at time t; theta (U,) overrides the unknowns when use_theta."""
    param_values_at(t, pi, pf, theta, 0, use_theta, pv, 0)


# --- the right-hand side ---------------------------------------------------------------
@_hot_inline
def term_segments(pi):
    """Offsets of the discrete terms' segments in `pi` and `pf`: (delay param index, numeric
    delay, entry offsets, entry column, entry is B, entry param index, entry coefficient)."""
    return (
        int_segment(pi, IS_TDIDX),
        float_segment(pi, FS_TDVAL),
        int_segment(pi, IS_EOFF),
        int_segment(pi, IS_ECOL),
        int_segment(pi, IS_EISB),
        int_segment(pi, IS_EIDX),
        float_segment(pi, FS_EC),
    )


@_hot_inline
def forcing_factor(t, pi, pf):
    """sin(omega t + phase): W(t) = amplitude * this (Remark 1); call when the scenario has a
    forcing."""
    fw0 = float_segment(pi, FS_FW)
    return math.sin(pf[fw0] * t + pf[fw0 + 1])


@_hot_inline
def add_forcing(t, pi, pf, f, fo):
    """f[fo:fo+n] += W(t), the known forcing (Remark 1), when the scenario has one."""
    if packed_dim(pi, D_FORC) == 1:
        n = packed_dim(pi, D_N)
        fa0 = float_segment(pi, FS_FAMP)
        sw = forcing_factor(t, pi, pf)
        for j in range(n):
            f[fo + j] += pf[fa0 + j] * sw


@_hot
def plant_rhs(
    t,
    xs,
    xo,
    hist,
    i,
    k,
    sig,
    so,
    pi,
    pf,
    pv,
    pvo,
    th,
    tho,
    use_theta,
    srefs,
    sro,
    f,
    fo,
    jac,
    want_jac,
    work,
    wo,
):
    """f[fo:fo+n] = right-hand side at time t and stage state xs[xo:xo+n];
    jac = d f / d theta (n, U) when want_jac.

    pv[pvo:] are the parameter values at t (from `param_values_at`, theta substituted when
    use_theta); srefs[sro:] the midpoint delayed time of each (term, row), deciding sides at
    discontinuities; work[wo:] scratch of `rhs_scratch` floats."""
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    T = packed_dim(pi, D_T)
    Q = packed_dim(pi, D_Q)
    U = packed_dim(pi, D_U)
    for j in range(n):
        f[fo + j] = 0.0
    if want_jac:
        for j in range(n):
            for c in range(U):
                jac[j, c] = 0.0
    xd = wo  # x(t - d) at work[xd:xd+n], x'(t - d) at work[xd+n:xd+2n]
    ud = wo + 2 * n  # u(t - d), u'(t - d)
    tdidx0, tdval0, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    p2c0 = int_segment(pi, IS_P2COL)
    for j in range(n):
        acc = f[fo + j]  # kept in a register: f, pv and work may be one array
        for term in range(T):
            r = term * n + j
            e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
            if e_lo == e_hi:
                continue
            didx = pi[tdidx0 + r]
            d = pv[pvo + didx] if didx >= 0 else pf[tdval0 + r]
            s = t - d
            need_dy = want_jac and didx >= 0  # x'(t - d), u'(t - d) only for d f / d h
            if d <= 0.0 and didx < 0:
                for comp in range(n):
                    work[xd + comp] = xs[xo + comp]
                    work[xd + n + comp] = 0.0
            else:
                history_value_at(hist, i, k, s, srefs[sro + r], pi, pf, work, xd, need_dy)
                if d <= 0.0:
                    for comp in range(n):
                        work[xd + comp] = xs[xo + comp]
            if p > 0:
                input_value_at(sig, so, s, srefs[sro + r], pi, pf, work, ud, need_dy)
            g = 0.0
            for e in range(e_lo, e_hi):
                col = pi[ecol0 + e]
                idx = pi[eidx0 + e]
                c = pf[ec0 + e]
                val = c * pv[pvo + idx] if idx >= 0 else c
                if pi[eisb0 + e] == 1:
                    y = work[ud + col]
                    if need_dy:
                        g += val * work[ud + p + col]
                else:
                    y = work[xd + col]
                    if need_dy:
                        g += val * work[xd + n + col]
                acc += val * y
                if want_jac and idx >= 0:
                    colp = pi[p2c0 + idx]
                    if colp >= 0:
                        jac[j, colp] += c * y
            if need_dy:
                cold = pi[p2c0 + didx]
                if cold >= 0:
                    # (35): d f / d h = -g, g = A x'(t - h) + B u'(t - h)
                    jac[j, cold] -= g
        f[fo + j] = acc
    if Q > 0:
        _kernels_rhs(
            t,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            pv,
            pvo,
            th,
            tho,
            use_theta,
            f,
            fo,
            jac,
            want_jac,
            work,
            wo + 2 * (n + p),
        )
    add_forcing(t, pi, pf, f, fo)
    if has_nonlinear(pi):  # model (23): the generated part
        nonlinear_add(
            t, xs, xo, hist, i, k, sig, so, pi, pf, pv, pvo, f, fo, jac, want_jac, work, wo
        )


@_hot_inline
def _affine_apply(work, fo, A, ao, n, xo, out):
    """work[out:out+n] = F + A0 work[xo:xo+n]: F at work[fo:], A0 (n, n) row-major at A[ao:]
    (a sub-env's own, or shared by a group in G)."""
    for j in range(n):
        acc = work[fo + j]
        for comp in range(n):
            acc += A[ao + j * n + comp] * work[xo + comp]
        work[out + j] = acc


@_hot
def _kernels_rhs(
    t, hist, i, k, sig, so, pi, pf, pv, pvo, th, tho, use_theta, f, fo, jac, want_jac, work, wo
):
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    Q = packed_dim(pi, D_Q)
    w = n + p
    lo0 = float_segment(pi, FS_KLO)
    hi0 = float_segment(pi, FS_KHI)
    kwoff0 = int_segment(pi, IS_KWOFF)
    kxi0 = float_segment(pi, FS_KW_XI)
    kv0 = float_segment(pi, FS_KW_V)
    kgrid0 = int_segment(pi, IS_KGRID)
    kth0 = int_segment(pi, IS_KTHETA)
    koff0 = int_segment(pi, IS_KOFF)
    kcol0 = int_segment(pi, IS_KCOL)
    kisb0 = int_segment(pi, IS_KISB)
    kidx0 = int_segment(pi, IS_KIDX)
    kc0 = float_segment(pi, FS_KC)
    p2c0 = int_segment(pi, IS_P2COL)
    y_int = wo  # int w(xi) y(t - xi) dxi, y = (x, u): w floats
    pa = wo + w  # P0 then P1 (x then u) at the piece's left breakpoint: 2w floats
    pb = wo + 3 * w  # ... at its right breakpoint
    hat = wo + 5 * w  # per grid point g: int phi_g y  (K * w)
    xi_a = 0.0
    w_a = 0.0
    for q in range(Q):
        K = pi[kgrid0 + q]
        grid = K > 0 and use_theta
        if grid:
            L = K
        else:
            L = pi[kwoff0 + q + 1] - pi[kwoff0 + q]
        lo, hi = pf[lo0 + q], pf[hi0 + q]
        for c in range(w):
            work[y_int + c] = 0.0
        if K > 0 and want_jac:
            for c in range(K * w):
                work[hat + c] = 0.0
        for b in range(L):
            if grid:
                xi_b = lo + (hi - lo) * b / (K - 1)
                w_b = th[tho + pi[kth0 + q] + b]
            else:
                xi_b = pf[kxi0 + pi[kwoff0 + q] + b]
                w_b = pf[kv0 + pi[kwoff0 + q] + b]
            sb = t - xi_b
            history_prefix_at(hist, i, k, sb, pi, pf, work, pb, pb + w)
            if p > 0:
                input_prefix_at(sig, so, sb, pi, pf, work, pb + n, pb + w + n)
            if b > 0:
                length = xi_b - xi_a
                if length > 0.0:
                    for c in range(w):
                        d0 = work[pa + c] - work[pb + c]  # int over s in [t-xi_b, t-xi_a] of y
                        d1 = work[pa + w + c] - work[pb + w + c]  # ... of s y(s)
                        # xi = t - s; rising hat (xi - xi_a)/length, falling = 1 - rising
                        rise = ((t - xi_a) * d0 - d1) / length
                        fall = d0 - rise
                        work[y_int + c] += w_a * fall + w_b * rise
                        if grid and want_jac:
                            work[hat + (b - 1) * w + c] += fall
                            work[hat + b * w + c] += rise
            for c in range(2 * w):
                work[pa + c] = work[pb + c]
            xi_a = xi_b
            w_a = w_b
        for j in range(n):
            r = q * n + j
            for e in range(pi[koff0 + r], pi[koff0 + r + 1]):
                col = pi[kcol0 + e]
                idx = pi[kidx0 + e]
                c = pf[kc0 + e]
                val = c * pv[pvo + idx] if idx >= 0 else c
                yc = col + n if pi[kisb0 + e] == 1 else col
                f[fo + j] += val * work[y_int + yc]
                if want_jac:
                    if idx >= 0:
                        colp = pi[p2c0 + idx]
                        if colp >= 0:
                            jac[j, colp] += c * work[y_int + yc]
                    if grid:
                        # (59)-(60): d f / d w_g = int phi_g(xi) [A x + B u](t - xi) dxi
                        for g in range(K):
                            jac[j, pi[kth0 + q] + g] += val * work[hat + g * w + yc]


@_hot_inline
def step_s_refs(t_mid, pi, pf, pv, pvo, srefs, sro):
    """srefs[sro + term*n + j] = t_mid - delay_j(t_mid): a step's midpoint delayed times."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    tdidx0 = int_segment(pi, IS_TDIDX)
    tdval0 = float_segment(pi, FS_TDVAL)
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        d = pv[pvo + didx] if didx >= 0 else pf[tdval0 + r]
        srefs[sro + r] = t_mid - d


@_hot
def _needs_two_sided(t, pi, pf, pv, pvo, sig, so):
    """Whether some delayed value may jump at time t (then x'(t-) != x'(t+))."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    p = packed_dim(pi, D_P)
    KS = packed_dim(pi, D_KS)
    KJ = packed_dim(pi, D_KJ)
    tol = pf[float_segment(pi, FS_SCAL) + 1]
    tdidx0 = int_segment(pi, IS_TDIDX)
    tdval0 = float_segment(pi, FS_TDVAL)
    jt0 = so + p + 3 * p * KS
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        d = pv[pvo + didx] if didx >= 0 else pf[tdval0 + r]
        s = t - d
        if abs(s) <= tol:
            return True
        for c in range(p * KJ):
            if abs(sig[jt0 + c] - s) <= tol:
                return True
    if has_nonlinear(pi):
        return nonlinear_delays_near(t, tol, pi, pv, pvo, sig, so, jt0, p * KJ)
    return False


def work_size(scenario: Scenario) -> int:
    """Scratch floats `plant_rhs` needs for this scenario (`rhs_scratch`)."""
    n = scenario.states
    nonlinear = scenario.nonlinear
    extra = (
        0
        if nonlinear is None
        else nonlinear_scratch(n, scenario.inputs, len(nonlinear.lookups), len(scenario.params))
    )
    # + F and A0 of the affine right-hand side (`_shared_lookups`) ahead of the scratch
    return int(rhs_scratch(n, scenario.inputs, kernel_points(scenario))) + extra + n + n * n + 8


def work_row_size(scenario: Scenario) -> int:
    """Length of a sub-env's work row for `reset_envs` and `step_envs`."""
    n, p, T = scenario.states, scenario.inputs, len(scenario.terms)
    rhs = _row_layout(n, p, len(scenario.params), T)[-1]
    return int(rhs) + work_size(scenario)
