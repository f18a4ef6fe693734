"""One batch step of the sub-envs at the same grid point, in four phases (RK4's midpoint, its end,
the stored point, the observation), each computing its shared lookups once and then looping
over the sub-envs (`_step_group`).
"""

from __future__ import annotations

from .decorators import _hot, _hot_inline
from .history import _history_push_inline, _history_push_sized
from .layout import (
    D_E,
    D_KJ,
    D_M,
    D_P,
    D_P_,
    D_Q,
    D_T,
    D_U,
    FS_SCAL,
    H_X,
    H_XDR,
    IS_EOFF,
    IS_P2COL,
    IS_TDIDX,
    _row_layout,
    _shared_layout,
    _slot_offsets,
    float_segment,
    int_segment,
    packed_dim,
)
from .nonlinear import has_nonlinear, nonlinear_apply, nonlinear_lookups
from .observe import _observe, _observe_constants, truth_values
from .residual import _observe_residual, _residual_constants, _residual_entries
from .rhs import _affine_apply, _needs_two_sided, param_values_at, plant_rhs, step_s_refs
from .shared import _env_rhs, _own_lookup, _rhs_constants, _shared_lookups

#: 1/6 as a constant: a multiplication costs a fraction of a division
_SIXTH = 1.0 / 6.0


@_hot_inline
def _group_offsets(pi, pf, k):
    """What the phases of `_step_group` share: sizes, offsets in G, GI and a work row, the
    step's start time and ring slot."""
    (n, Tn, E, pvo, sro, sro_obs, go_mid, gio_mid, go_end, gio_end, go_obs, gio_obs, _, _) = (
        _shared_layout(pi)
    )
    p = packed_dim(pi, D_P)
    P = packed_dim(pi, D_P_)
    M = packed_dim(pi, D_M)
    dt = pf[float_segment(pi, FS_SCAL)]
    pvr, _, sr2r, k1r, xsr, x1r, dxlr, dxrr, _, _, ownr, rhsr = _row_layout(
        n, p, P, packed_dim(pi, D_T)
    )
    return (
        n,
        p,
        dt,
        k * dt,
        k & (M - 1),
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        _slot_offsets(n, Tn, E, go_mid, gio_mid)[5],
        _slot_offsets(n, Tn, E, go_end, gio_end)[5],
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        rhsr + n + n * n,
        ownr,
    )


@_hot_inline
def _stage(ctx, t, a0, fo, xso, out, nonlinear, lookup):
    """work[out:out+n] = f(t, xs) at the stage state xs = work[xso:xso+n] of a sub-env: the
    affine linear part F + A0 xs (F at work[fo:], A0 at G[a0:]) and, when `nonlinear`, the
    generated part (23) at the true parameter values G[pvo:], its delayed values looked up at t
    when `lookup` (else those of the stage before, at the same t). ctx: `_sub_env_context`."""
    i, k, n, hist, sigs, sw, pi, pf, G, pvo, work, wo, jac0 = ctx
    _affine_apply(work, fo, G, a0, n, xso, out)
    if nonlinear:
        if lookup:
            nonlinear_lookups(t, hist, i, k, sigs, i * sw, pi, pf, G, pvo, False, work, wo)
        nonlinear_apply(t, work, xso, pi, G, pvo, work, out, jac0, False, work, wo)


@_hot_inline
def _midpoint_sub_env(
    i, k, c, ec, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI, nonlinear
):
    """Phase 1 for sub-env i: k1 from the history, then (RK4) F at the midpoint, k2 and k3.
    c: (n, dt, tn, bk, pvo, sro, a0, k1r, xsr, rhsr, wr) of `_group_offsets`. Called with a
    constant `nonlinear`: once inlined, the linear core's loop holds no call to the generated
    code."""
    n, dt, tn, bk, pvo, sro, a0_mid, k1r, xsr, rhsr, wr = c
    base = i * row
    k1 = base + k1r
    for comp in range(n):
        work[k1 + comp] = hist[bk, i, H_XDR, comp]
    if method == 0:
        # classical RK4 on the dense history
        fo = base + rhsr
        xso = base + xsr
        t = tn + 0.5 * dt
        _env_rhs(
            t, i, k, hist, sigs, i * sw, pi, pf, G, sro, GI, work, fo, base + wr, jac0, pvo, ec
        )
        ctx = (i, k, n, hist, sigs, sw, pi, pf, G, pvo, work, base + wr, jac0)
        for comp in range(n):
            work[xso + comp] = hist[bk, i, H_X, comp] + 0.5 * dt * work[k1 + comp]
        _stage(ctx, t, a0_mid, fo, xso, k1 + n, nonlinear, True)
        for comp in range(n):
            work[xso + comp] = hist[bk, i, H_X, comp] + 0.5 * dt * work[k1 + n + comp]
        _stage(ctx, t, a0_mid, fo, xso, k1 + 2 * n, nonlinear, False)  # k2's lookups


@_hot
def _group_midpoint(
    lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI
):
    """Phase 1 of `_step_group`: pv and the delayed times deciding sides (s_ref) at the
    midpoint, the lookups there, RK4's k1, k2 and k3 (`_midpoint_sub_env`)."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    param_values_at(tn + 0.5 * dt, pi, pf, theta, 0, False, G, pvo)
    step_s_refs(tn + 0.5 * dt, pi, pf, G, pvo, G, sro)
    if method == 0:
        _shared_lookups(tn + 0.5 * dt, k, pi, pf, G, pvo, sro, go_mid, GI, gio_mid)
    ec = _rhs_constants(pi, go_mid, gio_mid)
    c = (n, dt, tn, bk, pvo, sro, a0_mid, k1r, xsr, rhsr, wr)
    if has_nonlinear(pi):
        for i in range(lo, hi):
            if gid[i] == g:
                _midpoint_sub_env(
                    i, k, c, ec, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI, True
                )
    else:
        for i in range(lo, hi):
            if gid[i] == g:
                _midpoint_sub_env(
                    i, k, c, ec, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI, False
                )


@_hot_inline
def _end_sub_env(i, k, c, ec, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI, nonlinear):
    """Phase 2 for sub-env i: F at the end of the step, k4, x_k+1 and its left derivative.
    c: (n, dt, tn, bk, pvo, sro, a0, k1r, xsr, x1r, dxlr, rhsr, wr) of `_group_offsets`; a
    constant `nonlinear` as in `_midpoint_sub_env`."""
    n, dt, tn, bk, pvo, sro, a0_end, k1r, xsr, x1r, dxlr, rhsr, wr = c
    base = i * row
    k1 = base + k1r
    fo = base + rhsr
    xso = base + xsr
    x1 = base + x1r
    t = tn + dt
    _env_rhs(t, i, k, hist, sigs, i * sw, pi, pf, G, sro, GI, work, fo, base + wr, jac0, pvo, ec)
    ctx = (i, k, n, hist, sigs, sw, pi, pf, G, pvo, work, base + wr, jac0)
    if method == 0:
        for comp in range(n):
            work[xso + comp] = hist[bk, i, H_X, comp] + dt * work[k1 + 2 * n + comp]
        _stage(ctx, t, a0_end, fo, xso, k1 + 3 * n, nonlinear, True)
        for comp in range(n):
            work[x1 + comp] = hist[bk, i, H_X, comp] + dt * _SIXTH * (
                work[k1 + comp]
                + 2.0 * work[k1 + n + comp]
                + 2.0 * work[k1 + 2 * n + comp]
                + work[k1 + 3 * n + comp]
            )
    else:
        for comp in range(n):
            work[x1 + comp] = hist[bk, i, H_X, comp] + dt * work[k1 + comp]
    # x'(t_k+1-) at x_k+1: RK4's k4 looked up the same delayed values
    _stage(ctx, t, a0_end, fo, x1, base + dxlr, nonlinear, method != 0)


@_hot
def _group_end(lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI):
    """Phase 2: pv and the lookups at the end of the step, k4, x_k+1, its left derivative
    (`_end_sub_env`)."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    param_values_at(tn + dt, pi, pf, theta, 0, False, G, pvo)
    _shared_lookups(tn + dt, k, pi, pf, G, pvo, sro, go_end, GI, gio_end)
    ec = _rhs_constants(pi, go_end, gio_end)
    c = (n, dt, tn, bk, pvo, sro, a0_end, k1r, xsr, x1r, dxlr, rhsr, wr)
    if has_nonlinear(pi):
        for i in range(lo, hi):
            if gid[i] == g:
                _end_sub_env(
                    i, k, c, ec, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI, True
                )
    else:
        for i in range(lo, hi):
            if gid[i] == g:
                _end_sub_env(
                    i, k, c, ec, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI, False
                )


@_hot
def _group_store(lo, hi, gid, g, k, theta, hist, kstep, sigs, sw, pi, pf, work, row, jac0, G):
    """Phase 3: the right derivative at t_k+1 (two-sided where a delayed value jumps) and the
    new grid point stored."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    M = packed_dim(pi, D_M)
    jumps = p * packed_dim(pi, D_KJ) > 0  # input jumps are a sub-env's own: check each
    two_sided = _needs_two_sided(tn + dt, pi, pf, G, pvo, sigs, 0) if not jumps else False
    for i in range(lo, hi):
        if gid[i] != g:
            continue
        base = i * row
        x1 = base + x1r
        dxl = base + dxlr
        dxr = base + dxrr
        if two_sided or (jumps and _needs_two_sided(tn + dt, pi, pf, G, pvo, sigs, i * sw)):
            pv = base + pvr
            param_values_at(tn + 1.5 * dt, pi, pf, theta, 0, False, work, pv)
            step_s_refs(tn + 1.5 * dt, pi, pf, work, pv, work, base + sr2r)
            param_values_at(tn + dt, pi, pf, theta, 0, False, work, pv)
            # lookups up to t_k+1 are interpolations once the point is stored
            _history_push_inline(hist, i, k + 1, work, x1, work, dxl, work, dxl, pi, pf)
            plant_rhs(
                tn + dt,
                work,
                x1,
                hist,
                i,
                k + 1,
                sigs,
                i * sw,
                pi,
                pf,
                work,
                pv,
                theta,
                0,
                False,
                work,
                base + sr2r,
                work,
                dxr,
                jac0,
                False,
                work,
                base + rhsr,
            )
        else:
            for comp in range(n):
                work[dxr + comp] = work[dxl + comp]
        _history_push_sized(hist, i, k + 1, work, x1, work, dxl, work, dxr, n, M, dt)
        kstep[i] = k + 1


@_hot
def _group_observe(
    lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, noise, block, work, row, out, jac0, G, GI
):
    """Phase 4: the observations at t_k+1 = (k + 1) dt; G[pvo:] holds the true parameter
    values there (from phase 2)."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    U = packed_dim(pi, D_U)
    t = (k + 1) * dt
    for r in range(max(packed_dim(pi, D_T) * n, 1)):
        G[sro_obs + r] = t + 1.0  # right limits, as the observed x'(t)
    _shared_lookups(t, k + 1, pi, pf, G, pvo, sro_obs, go_obs, GI, gio_obs)
    # the lookups at estimated delays, one tight loop over the sub-envs before the rest
    tdidx0 = int_segment(pi, IS_TDIDX)
    eoff0 = int_segment(pi, IS_EOFF)
    p2c0 = int_segment(pi, IS_P2COL)
    span = 7 + 2 * n
    sc = float_segment(pi, FS_SCAL)
    lc = (packed_dim(pi, D_M), dt, pf[sc + 1], pf[sc + 4], pf[sc + 5])
    for r in range(packed_dim(pi, D_T) * n):
        didx = pi[tdidx0 + r]
        if pi[eoff0 + r] == pi[eoff0 + r + 1] or didx < 0 or pi[p2c0 + didx] < 0:
            continue
        c = pi[p2c0 + didx]
        for i in range(lo, hi):
            if gid[i] == g:
                _own_lookup(t, k + 1, theta[i * U + c], pi, pf, work, i * row + ownr + r * span, lc)
    if p == 0 and packed_dim(pi, D_Q) == 0:
        _residual_entries(pi, pf, G, GI, go_obs, gio_obs)
    truth_o = _shared_layout(pi)[-2] - max(U, 1)
    truth_values(pi, pf, G, pvo, G, truth_o)
    sw_obs = _slot_offsets(
        n, max(packed_dim(pi, D_T) * n, 1), max(packed_dim(pi, D_E), 1), go_obs, gio_obs
    )[6]
    nrow = 2 * n
    noise_row = ((k + 1) % block) * nrow
    uor = _row_layout(n, p, packed_dim(pi, D_P_), packed_dim(pi, D_T))[9]
    oc = _observe_constants(pi, pf)
    rc = _residual_constants(pi, pf, go_obs, gio_obs)
    for i in range(lo, hi):
        if gid[i] != g:
            continue
        _observe(
            i,
            k + 1,
            hist,
            sigs,
            i * sw,
            pi,
            pf,
            noise,
            i * block * nrow + noise_row,
            out,
            work,
            i * row + uor,
            G[sw_obs],
            G,
            truth_o,
            oc,
        )
        if U > 0:
            _observe_residual(
                i,
                k + 1,
                hist,
                sigs,
                i * sw,
                pi,
                pf,
                out,
                theta,
                i * U,
                work,
                i * row,
                jac0,
                G,
                pvo,
                GI,
                go_obs,
                gio_obs,
                rc,
            )


# inlined into `_step_batch`, as it is into the entry points (steppers: compile time)
@_hot_inline
def _step_group(
    lo,
    hi,
    gid,
    g,
    k,
    theta,
    hist,
    kstep,
    sigs,
    sw,
    pi,
    pf,
    noise,
    block,
    method,
    work,
    row,
    out,
    jac0,
    G,
    GI,
):
    """Step by dt the sub-envs lo <= i < hi with gid[i] == g, all at grid point k: each phase
    computes its shared lookups once, then loops over the sub-envs."""
    _group_midpoint(
        lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI
    )
    _group_end(lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI)
    _group_store(lo, hi, gid, g, k, theta, hist, kstep, sigs, sw, pi, pf, work, row, jac0, G)
    _group_observe(
        lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, noise, block, work, row, out, jac0, G, GI
    )
