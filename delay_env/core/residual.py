"""The switching function Delta(t, theta) = x'(t) - f(t, theta) (32) and its sensitivity
d Delta / d theta = -d f / d theta (35): inside a batch step (the diagnostics of the estimate,
on the shared lookups) and on a stored history (the estimators' and `Trajectory`'s).
"""

from __future__ import annotations

import numpy as np

from .decorators import _hot, _hot_inline, _jit
from .inputs import input_value_at
from .layout import (
    _L_NOW,
    D_E,
    D_FORC,
    D_M,
    D_N,
    D_P,
    D_P_,
    D_Q,
    D_T,
    D_U,
    FS_FAMP,
    FS_INV_RANGE,
    FS_SCAL,
    H_X,
    H_XDR,
    IS_P2COL,
    _residual_entry_offsets,
    _row_layout,
    _slot_offsets,
    float_segment,
    int_segment,
    packed_dim,
)
from .nonlinear import has_nonlinear, nonlinear_add
from .rhs import (
    _affine_apply,
    _kernels_rhs,
    param_values_at,
    plant_rhs,
    substitute_theta,
    term_segments,
)
from .shared import _shared_delayed


@_hot_inline
def _residual_entries(pi, pf, G, GI, go, gio):
    """The residual's model entries as a flat list (inputless scenarios without kernels): per
    entry (row j, column, kind, (term, row) r, action column of its coefficient or -1) in GI,
    (value with the true parameters, coefficient) in G; kind 0: delayed state at a delay
    every sub-env shares (the lookups of slot go, gio), 1: the state itself (A0), 2: at a
    delay of the sub-env's own (`_own_lookup`)."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    resf, resi = _residual_entry_offsets(pi)
    val_o = _slot_offsets(n, max(T * n, 1), max(packed_dim(pi, D_E), 1), go, gio)[4]
    mode_o = gio
    tdidx0, _, eoff0, ecol0, _, eidx0, ec0 = term_segments(pi)
    p2c0 = int_segment(pi, IS_P2COL)
    count = 0
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        own = didx >= 0 and pi[p2c0 + didx] >= 0
        kind = 2 if own else (1 if GI[mode_o + r] == _L_NOW else 0)
        for e in range(pi[eoff0 + r], pi[eoff0 + r + 1]):
            idx = pi[eidx0 + e]
            q = resi + 1 + 5 * count
            GI[q] = r % n
            GI[q + 1] = pi[ecol0 + e]
            GI[q + 2] = kind
            GI[q + 3] = r
            GI[q + 4] = pi[p2c0 + idx] if idx >= 0 else -1
            G[resf + 2 * count] = G[val_o + e]
            G[resf + 2 * count + 1] = pf[ec0 + e]
            count += 1
    GI[resi] = count


@_hot_inline
def _env_residual_entries(i, hist, pi, pf, th, tho, work, fo, ao, owno, G, GI, rc):
    """F at work[fo:] and A0 at work[ao:] of the residual for sub-env i from the flat entry
    list (`_residual_entries`): the sum `_env_residual_rhs` computes, in the same order; rc
    is `_residual_constants`."""
    n = rc[0]
    (sx_o, w_o, past_o, sw_o, mode_o, a_o, b_o, resf, resi, forcing, fa0) = rc[17:28]
    span = 7 + 2 * n
    for j in range(n):
        work[fo + j] = 0.0
        for comp in range(n):
            work[ao + j * n + comp] = 0.0
    for q in range(GI[resi]):
        qi = resi + 1 + 5 * q
        j = GI[qi]
        col = GI[qi + 1]
        kind = GI[qi + 2]
        r = GI[qi + 3]
        pc = GI[qi + 4]
        val = G[resf + 2 * q] if pc < 0 else G[resf + 2 * q + 1] * th[tho + pc]
        if kind == 0:
            w = w_o + 4 * r
            work[fo + j] += val * _shared_delayed(
                hist,
                i,
                col,
                GI[mode_o + r],
                GI[a_o + r],
                GI[b_o + r],
                G[w],
                G[w + 1],
                G[w + 2],
                G[w + 3],
                G,
                past_o + 2 * n * r,
                sx_o + r,
            )
        elif kind == 1:
            work[ao + j * n + col] += val
        else:
            o = owno + r * span
            mode = int(work[o])
            if mode == _L_NOW:
                work[ao + j * n + col] += val
            else:
                work[fo + j] += val * _shared_delayed(
                    hist,
                    i,
                    col,
                    mode,
                    int(work[o + 1]),
                    int(work[o + 2]),
                    work[o + 3],
                    work[o + 4],
                    work[o + 5],
                    work[o + 6],
                    work,
                    o + 7,
                    o + 3,
                )
    if forcing:
        sw = G[sw_o]
        for j in range(n):
            work[fo + j] += pf[fa0 + j] * sw


@_hot_inline
def _residual_constants(pi, pf, go, gio):
    """What `_observe_residual` and `_env_residual_entries` read of the scenario and of the
    shared layout (slot go, gio), read once per batch."""
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    U = packed_dim(pi, D_U)
    P = packed_dim(pi, D_P_)
    T = packed_dim(pi, D_T)
    pvr, _, _, _, xsr, _, _, _, fr, _, ownr, rhsr = _row_layout(n, p, P, T)
    sc = float_segment(pi, FS_SCAL)
    (s_o, sx_o, w_o, past_o, _, _, sw_o, mode_o, a_o, b_o, _, _, _) = _slot_offsets(
        n, max(T * n, 1), max(packed_dim(pi, D_E), 1), go, gio
    )
    resf, resi = _residual_entry_offsets(pi)
    truth0 = 1 + 3 * n + 2 * p
    return (
        n,
        p,
        U,
        P,
        p == 0 and packed_dim(pi, D_Q) == 0 and not has_nonlinear(pi),
        packed_dim(pi, D_M),
        pf[sc],
        pf[sc + 6],
        float_segment(pi, FS_INV_RANGE),
        pvr,
        xsr,
        fr,
        ownr,
        rhsr,
        truth0,
        truth0 + U,
        truth0 + U + n,
        sx_o,
        w_o,
        past_o,
        sw_o,
        mode_o,
        a_o,
        b_o,
        resf,
        resi,
        packed_dim(pi, D_FORC) == 1,
        float_segment(pi, FS_FAMP),
        has_nonlinear(pi),
    )


@_hot_inline
def _observe_residual(
    i, k, hist, sig, so, pi, pf, out, th, tho, work, base, jac0, pv, pvs, GI, go, gio, rc
):
    """The diagnostics in out[i] of the estimate th[tho:tho+U] held over the last step: the
    residual at grid point k, the error and the reward (after `_observe`).

    pv[pvs:pvs+P] are the true parameter values at t_k (`param_values_at`), copied into the
    row's pv slot and th substituted in them (with an input or kernels; otherwise the flat
    entry list of `_residual_entries` is used). pv is also the G of the lookups shared at t_k
    (slot go, gio of `_shared_lookups`, s_ref = t + 1); rc is `_residual_constants`."""
    (
        n,
        p,
        U,
        P,
        flat,
        M,
        dt,
        dt_per_u,
        inv_range0,
        pvo,
        xso,
        fo,
        owno,
        rhso,
        truth0,
        res0,
        err0,
    ) = rc[:17]
    pvo += base
    xso += base
    fo += base
    rhso += base
    t = k * dt
    b = k & (M - 1)
    # residual: Delta(t, theta) = x'(t) - f(t, x, theta)          (32), Remark 1
    for comp in range(n):
        work[xso + comp] = hist[b, i, H_X, comp]
    if flat:
        _env_residual_entries(
            i, hist, pi, pf, th, tho, work, rhso, rhso + n, base + owno, pv, GI, rc
        )
    else:
        for c in range(P):
            work[pvo + c] = pv[pvs + c]
        substitute_theta(pi, th, tho, work, pvo)
        _env_residual_rhs(
            t,
            i,
            k,
            hist,
            sig,
            so,
            pi,
            pf,
            th,
            tho,
            work,
            pvo,
            rhso,
            rhso + n,
            rhso + n + n * n,
            pv,
            go,
            GI,
            gio,
            jac0,
            base + owno,
        )
    _affine_apply(work, rhso, work, rhso + n, n, xso, fo)
    if rc[28]:  # model (23): the generated part, at the estimate
        nonlinear_add(
            t,
            work,
            xso,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            work,
            pvo,
            work,
            fo,
            jac0,
            False,
            work,
            rhso + n + n * n,
        )
    for comp in range(n):
        out[i, res0 + comp] = hist[b, i, H_XDR, comp] - work[fo + comp]
    total = 0.0
    for c in range(U):
        e = abs(th[tho + c] - out[i, truth0 + c])
        out[i, err0 + c] = e
        total += e * pf[inv_range0 + c]
    # reward: minus the normalised absolute error, integrated: the return is -IAE
    out[i, err0 + U] = -dt_per_u * total  # dt / U (0 without unknowns)


@_hot_inline
def _env_residual_rhs(
    t, i, k, hist, sig, so, pi, pf, th, tho, work, pvo, fo, ao, wo, G, go, GI, gio, jac0, owno
):
    """f(t, x, theta) = F + A0 x of the residual for sub-env i at grid point k, right limits:
    F at work[fo:], A0 at work[ao:] (row-major), pv with theta substituted at work[pvo:].

    The model's sum as in `_env_rhs`; a (term, row) r whose delay is estimated takes its
    lookup from work[owno + r * (7 + 2n):] (`_own_lookup`), the others the lookups shared at
    t with s_ref = t + 1 (`_shared_lookups` slot at go, gio)."""
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    T = packed_dim(pi, D_T)
    (s_o, sx_o, w_o, past_o, _, _, sw_o, mode_o, a_o, b_o, _, _, _) = _slot_offsets(
        n, max(T * n, 1), max(packed_dim(pi, D_E), 1), go, gio
    )
    tdidx0, _, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    p2c0 = int_segment(pi, IS_P2COL)
    ud = wo + 2 * n
    span = 7 + 2 * n
    for j in range(n):
        for comp in range(n):
            work[ao + j * n + comp] = 0.0
        acc = 0.0  # F_j, kept in a register (work is one array: stores would alias loads)
        for term in range(T):
            r = term * n + j
            e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
            if e_lo == e_hi:
                continue
            didx = pi[tdidx0 + r]
            if didx >= 0 and pi[p2c0 + didx] >= 0:  # an estimated delay: this sub-env's own
                o = owno + r * span
                s = t - work[pvo + didx]
                mode = int(work[o])
                a = int(work[o + 1])
                b = int(work[o + 2])
                h00, h10, h01, h11 = work[o + 3], work[o + 4], work[o + 5], work[o + 6]
                lookups, past, sx = work, o + 7, o + 3
            else:
                s = G[s_o + r]
                mode = GI[mode_o + r]
                a = GI[a_o + r]
                b = GI[b_o + r]
                h00 = G[w_o + 4 * r]
                h10 = G[w_o + 4 * r + 1]
                h01 = G[w_o + 4 * r + 2]
                h11 = G[w_o + 4 * r + 3]
                lookups, past, sx = G, past_o + 2 * n * r, sx_o + r
            if p > 0:
                input_value_at(sig, so, s, t + 1.0, pi, pf, work, ud, False)
            for e in range(e_lo, e_hi):
                col = pi[ecol0 + e]
                idx = pi[eidx0 + e]
                c = pf[ec0 + e]
                val = c * work[pvo + idx] if idx >= 0 else c
                if pi[eisb0 + e] == 1:
                    acc += val * work[ud + col]
                elif mode == _L_NOW:
                    work[ao + j * n + col] += val
                else:
                    acc += val * _shared_delayed(
                        hist, i, col, mode, a, b, h00, h10, h01, h11, lookups, past, sx
                    )
        work[fo + j] = acc
    if packed_dim(pi, D_Q) > 0:
        _kernels_rhs(
            t,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            work,
            pvo,
            th,
            tho,
            True,
            work,
            fo,
            jac0,
            False,
            work,
            wo + 2 * (n + p),
        )
    if packed_dim(pi, D_FORC) == 1:
        fa0 = float_segment(pi, FS_FAMP)
        sw = G[sw_o]
        for j in range(n):
            work[fo + j] += pf[fa0 + j] * sw


@_hot
def residual_and_jacobian_at(
    t, k, hist, i, sig, so, pi, pf, th, tho, xd, xdo, pv, delta, jac, work, wo
):
    """Delta(t, theta) = x'(t) - f(t, theta) (32) and d Delta / d theta = -d f / d theta (35).

    Evaluated at grid point k (t = k dt) of sub-env i's history, theta = th[tho:tho+U], the
    packed input sig[so:], compared with the derivative xd[xdo:xdo+n] (observed or
    differentiated); pv (P,) scratch; delta (n,) and jac (n, U) outputs; work[wo:] scratch of
    ``T*n + 2n + work_size`` floats. Lookups take right limits at discontinuities, like the
    observed x'(t)."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    U = packed_dim(pi, D_U)
    M = packed_dim(pi, D_M)
    param_values_at(t, pi, pf, th, tho, True, pv, 0)
    sro = wo
    fo = wo + max(T * n, 1)
    xso = fo + n
    rhso = xso + n
    for r in range(T * n):
        work[sro + r] = t + 1.0
    b = k & (M - 1)
    for comp in range(n):
        work[xso + comp] = hist[b, i, H_X, comp]
    plant_rhs(
        t,
        work,
        xso,
        hist,
        i,
        k,
        sig,
        so,
        pi,
        pf,
        pv,
        0,
        th,
        tho,
        True,
        work,
        sro,
        work,
        fo,
        jac,
        True,
        work,
        rhso,
    )
    for comp in range(n):
        delta[comp] = xd[xdo + comp] - work[fo + comp]
        for c in range(U):
            jac[comp, c] = -jac[comp, c]


@_hot
def residual_and_jacobian(t, k, hist, i, sig, pi, pf, theta, xdot, pv, delta, jac, work):
    """`residual_and_jacobian_at` with sig (width,), theta (U,), xdot (n,) and work whole."""
    residual_and_jacobian_at(
        t, k, hist, i, sig, 0, pi, pf, theta, 0, xdot, 0, pv, delta, jac, work, 0
    )


@_jit
def eval_at_times(ks, hist, sig, pi, pf, theta, last, out_f, out_jac, work):
    """f(t_k, theta) (len(ks), n) and d f/d theta (len(ks), n, U) along a stored trajectory of
    sub-env 0 whose last grid point is `last` (the history must hold the whole trajectory)."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    P = packed_dim(pi, D_P_)
    M = packed_dim(pi, D_M)
    U = packed_dim(pi, D_U)
    dt = pf[float_segment(pi, FS_SCAL)]
    pv = np.empty(max(P, 1))
    sro = 0
    fo = max(T * n, 1)
    xso = fo + n
    wo = xso + n
    jac = np.empty((n, max(U, 1)))
    for a in range(ks.shape[0]):
        k = ks[a]
        t = k * dt
        param_values_at(t, pi, pf, theta, 0, True, pv, 0)
        for r in range(T * n):
            work[sro + r] = t + 1.0
        b = k & (M - 1)
        for comp in range(n):
            work[xso + comp] = hist[b, 0, H_X, comp]
        plant_rhs(
            t,
            work,
            xso,
            hist,
            0,
            last,
            sig,
            0,
            pi,
            pf,
            pv,
            0,
            theta,
            0,
            True,
            work,
            sro,
            work,
            fo,
            jac,
            True,
            work,
            wo,
        )
        for comp in range(n):
            out_f[a, comp] = work[fo + comp]
            for c in range(U):
                out_jac[a, comp, c] = jac[comp, c]


@_jit
def residuals_of_actions(k, hist, i, sig, pi, pf, thetas, xdot, out, work):
    """Delta(t_k, theta_a) (32) for each row theta_a of thetas (A, U) along sub-env i's stored
    history, compared with the derivative xdot (n,); out (A, n), work scratch of
    ``T*n + 2n + work_size`` floats. A recorded environment's switching function at the
    actions of the sub-envs that step through the same data."""
    n = packed_dim(pi, D_N)
    U = packed_dim(pi, D_U)
    dt = pf[float_segment(pi, FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, max(U, 1)))
    for a in range(thetas.shape[0]):
        residual_and_jacobian_at(
            k * dt, k, hist, i, sig, 0, pi, pf, thetas[a], 0, xdot, 0, pv, delta, jac, work, 0
        )
        for comp in range(n):
            out[a, comp] = delta[comp]
