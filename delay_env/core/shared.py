"""A batch step's lookups: what sub-envs at the same grid point share is computed once.

A sub-env's step depends on the scenario's structure, the time and its own history; the
parameter values, delayed times, Hermite intervals and weights, entry values and A0 depend on
the grid point k alone (the plant runs on the truths). `_shared_lookups` computes those once
per group of sub-envs, then `_env_rhs` runs a short loop per sub-env. Every sub-env does the same
arithmetic, in the same order, whatever its group: a sub-env of a batch equals a single env
step for step.
"""

from __future__ import annotations

from .decorators import _hot_inline
from .history import _hermite_interval, _past_value
from .inputs import input_value_at
from .layout import (
    _L_HERMITE,
    _L_K0,
    _L_NONE,
    _L_NOW,
    _L_PAST,
    D_E,
    D_FORC,
    D_M,
    D_N,
    D_P,
    D_Q,
    D_T,
    FS_FAMP,
    FS_SCAL,
    H_X,
    H_XDL,
    H_XDR,
    IS_ECOL,
    IS_EISB,
    IS_EOFF,
    _slot_offsets,
    float_segment,
    int_segment,
    packed_dim,
)
from .rhs import _kernels_rhs, forcing_factor, term_segments


@_hot_inline
def _shared_lookups(t, k, pi, pf, G, pvo, sro, go, GI, gio):
    """The part of the right-hand side at time t that every sub-env at grid point k shares.

    The model (module docstring: (17), (22), (44), the kernels (18)/(21), W(t)) is linear in
    the state, so with the delayed values fixed by t it is affine in the stage state xs:
    f(t, xs) = F + A0 xs, A0 holding the entries of the terms whose delay is zero or less. An
    RK4 step evaluates F and A0 at its midpoint and its end instead of f four times.

    Written into one slot of G and GI (`_slot_offsets`): per (term, row) r the delayed time s, how
    x(s) is found (the stage state, the initial function, k = 0's extrapolation or a Hermite
    interval and its weights, as in `history_value_at`), the entries' values, A0 and the
    forcing factor sin(omega t + phase). G[pvo:] holds pv at t, G[sro:] the srefs."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    M = packed_dim(pi, D_M)
    sc = float_segment(pi, FS_SCAL)
    dt, tol = pf[sc], pf[sc + 1]
    (s_o, sx_o, w_o, past_o, val_o, a0_o, sw_o, mode_o, a_o, b_o, hasb_o, xval_o, xent_o) = (
        _slot_offsets(n, max(T * n, 1), max(packed_dim(pi, D_E), 1), go, gio)
    )
    tdidx0, tdval0, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    for c in range(n * n):
        G[a0_o + c] = 0.0
    count = 0
    for r in range(T * n):
        e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
        if e_lo == e_hi:
            GI[mode_o + r] = _L_NONE
            continue
        j = r % n
        didx = pi[tdidx0 + r]
        d = G[pvo + didx] if didx >= 0 else pf[tdval0 + r]
        s = t - d
        s_ref = G[sro + r]
        G[s_o + r] = s
        now = d <= 0.0  # x(t - d) is the stage state itself: its entries go into A0
        has_input = 0
        for e in range(e_lo, e_hi):
            idx = pi[eidx0 + e]
            c = pf[ec0 + e]
            val = c * G[pvo + idx] if idx >= 0 else c
            G[val_o + e] = val
            if pi[eisb0 + e] == 1:
                has_input = 1
            elif now:
                G[a0_o + j * n + pi[ecol0 + e]] += val
        GI[hasb_o + r] = has_input
        if now:
            GI[mode_o + r] = _L_NOW
        elif s < -tol or (s <= tol and s_ref < 0.0):
            GI[mode_o + r] = _L_PAST
            _past_value(min(s, 0.0), pi, pf, G, past_o + 2 * n * r)
        else:
            sx = max(s, 0.0)
            G[sx_o + r] = sx
            if k == 0:
                GI[mode_o + r] = _L_K0
            else:
                GI[mode_o + r] = _L_HERMITE
                jj, tau = _hermite_interval(k, sx, s_ref, pf[sc + 4], pf[sc + 5], M)
                GI[a_o + r] = jj & (M - 1)
                GI[b_o + r] = (jj + 1) & (M - 1)
                t2 = tau * tau
                t3 = t2 * tau
                G[w_o + 4 * r] = 2 * t3 - 3 * t2 + 1
                G[w_o + 4 * r + 1] = (t3 - 2 * t2 + tau) * dt
                G[w_o + 4 * r + 2] = -2 * t3 + 3 * t2
                G[w_o + 4 * r + 3] = (t3 - t2) * dt
        if not now:
            for e in range(e_lo, e_hi):
                if pi[eisb0 + e] == 0:
                    GI[xent_o + 1 + 3 * count] = j
                    GI[xent_o + 2 + 3 * count] = r
                    GI[xent_o + 3 + 3 * count] = pi[ecol0 + e]
                    G[xval_o + count] = G[val_o + e]
                    count += 1
    GI[xent_o] = count
    if packed_dim(pi, D_FORC) == 1:
        G[sw_o] = forcing_factor(t, pi, pf)


@_hot_inline
def _shared_delayed(hist, i, col, mode, a, b, h00, h10, h01, h11, G, past, sx):
    """Component col of x(s) for sub-env i from shared lookups (`_shared_lookups`): the
    Hermite interpolant on [t_a, t_b], the initial function (G[past:]) or k = 0's
    extrapolation with the clamped s = G[sx] (as `history_value_at`)."""
    if mode == _L_HERMITE:
        return (
            h00 * hist[a, i, H_X, col]
            + h10 * hist[a, i, H_XDR, col]
            + h01 * hist[b, i, H_X, col]
            + h11 * hist[b, i, H_XDL, col]
        )
    if mode == _L_PAST:
        return G[past + col]
    return hist[0, i, H_X, col] + G[sx] * hist[0, i, H_XDR, col]


@_hot_inline
def _rhs_constants(pi, go, gio):
    """What `_env_rhs` reads of the scenario and of the slot go, gio, read once per phase."""
    n = packed_dim(pi, D_N)
    T = packed_dim(pi, D_T)
    return (
        n,
        packed_dim(pi, D_P),
        T,
        packed_dim(pi, D_Q) > 0,
        packed_dim(pi, D_FORC) == 1,
        float_segment(pi, FS_FAMP),
        int_segment(pi, IS_EOFF),
        int_segment(pi, IS_ECOL),
        int_segment(pi, IS_EISB),
    ) + _slot_offsets(n, max(T * n, 1), max(packed_dim(pi, D_E), 1), go, gio)


@_hot_inline
def _env_rhs(t, i, k, hist, sig, so, pi, pf, G, sro, GI, work, fo, wo, jac0, pvo, ec):
    """F = work[fo:fo+n] of the affine right-hand side at time t for sub-env i at grid point
    k, from the shared lookups of that time (`_shared_lookups`): the sum of the model's terms
    over its own history and input, in the order `plant_rhs` sums them (A0 is shared); ec
    is `_rhs_constants` of the slot."""
    (
        n,
        p,
        T,
        kernels,
        forcing,
        fa0,
        eoff0,
        ecol0,
        eisb0,
        s_o,
        sx_o,
        w_o,
        past_o,
        val_o,
        a0_o,
        sw_o,
        mode_o,
        a_o,
        b_o,
        hasb_o,
        xval_o,
        xent_o,
    ) = ec
    ud = wo + 2 * n
    for j in range(n):
        if p == 0:  # no input: the flat list of delayed-state entries
            break
        acc = 0.0
        for term in range(T):
            r = term * n + j
            mode = GI[mode_o + r]
            if mode == _L_NONE:
                continue
            if p > 0 and GI[hasb_o + r] == 1:
                input_value_at(sig, so, G[s_o + r], G[sro + r], pi, pf, work, ud, False)
            a = GI[a_o + r]
            b = GI[b_o + r]
            h00 = G[w_o + 4 * r]
            h10 = G[w_o + 4 * r + 1]
            h01 = G[w_o + 4 * r + 2]
            h11 = G[w_o + 4 * r + 3]
            for e in range(pi[eoff0 + r], pi[eoff0 + r + 1]):
                col = pi[ecol0 + e]
                val = G[val_o + e]
                if pi[eisb0 + e] == 1:
                    acc += val * work[ud + col]
                elif mode != _L_NOW:
                    acc += val * _shared_delayed(
                        hist,
                        i,
                        col,
                        mode,
                        a,
                        b,
                        h00,
                        h10,
                        h01,
                        h11,
                        G,
                        past_o + 2 * n * r,
                        sx_o + r,
                    )
        work[fo + j] = acc
    if p == 0:
        for j in range(n):
            work[fo + j] = 0.0
        for q in range(GI[xent_o]):
            j = GI[xent_o + 1 + 3 * q]
            r = GI[xent_o + 2 + 3 * q]
            col = GI[xent_o + 3 + 3 * q]
            w = w_o + 4 * r
            work[fo + j] += G[xval_o + q] * _shared_delayed(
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
    if kernels:
        _kernels_rhs(
            t,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            G,
            pvo,
            G,
            0,
            False,
            work,
            fo,
            jac0,
            False,
            work,
            wo + 2 * (n + p),
        )
    if forcing:
        sw = G[sw_o]
        for j in range(n):
            work[fo + j] += pf[fa0 + j] * sw


@_hot_inline
def _own_lookup(t, k, d, pi, pf, work, o, lc):
    """How sub-env x(t - d) is found, for a delay d of its own (an estimate), right limits
    (s_ref = t + 1): work[o] the mode (`_shared_lookups`' modes), work[o+1:o+3] the Hermite
    interval's ring slots, work[o+3:o+7] its weights (work[o+3] the clamped s at k = 0),
    work[o+7:o+7+2n] the initial function's values; as `history_value_at` decides. lc:
    (M, dt, tol, 1/dt, tol/dt) of the scenario."""
    M, dt, tol, inv_dt, tol_u = lc
    s = t - d
    s_ref = t + 1.0
    if d <= 0.0:
        work[o] = _L_NOW
    elif s < -tol or (s <= tol and s_ref < 0.0):
        work[o] = _L_PAST
        _past_value(min(s, 0.0), pi, pf, work, o + 7)
    else:
        sx = max(s, 0.0)
        if k == 0:
            work[o] = _L_K0
            work[o + 3] = sx
        else:
            work[o] = _L_HERMITE
            jj, tau = _hermite_interval(k, sx, s_ref, inv_dt, tol_u, M)
            work[o + 1] = jj & (M - 1)
            work[o + 2] = (jj + 1) & (M - 1)
            t2 = tau * tau
            t3 = t2 * tau
            work[o + 3] = 2 * t3 - 3 * t2 + 1
            work[o + 4] = (t3 - 2 * t2 + tau) * dt
            work[o + 5] = -2 * t3 + 3 * t2
            work[o + 6] = (t3 - t2) * dt
