"""The input u(t) of a packed input row: its values, derivatives and prefix integrals, in closed
form (constant, sines, jumps, and a recorded input's sampled part).
"""

from __future__ import annotations

import math

import numpy as np

from .decorators import _hot, _hot_inline, _jit
from .layout import D_KJ, D_KS, D_KT, D_P, D_UPAST, FS_SCAL, FS_UPAST, float_segment, packed_dim

# --- input u(t) ------------------------------------------------------------------------
# A packed input row (`InputSignal.pack`, `signal_width`) holds, per channel, a constant, sines
# and jumps of a piecewise-constant level; a recorded input adds a sampled part on a uniform
# grid t_k = t0 + k ts (k < count): a cubic Hermite through values and slopes (mode 1), or
# the value held from each sample to the next (mode 2, a zero-order hold), constant beyond its
# ends, with its prefix integrals at the samples so that lookups and integrals are O(1).


@_hot_inline
def _table_offsets(so, p, KS, KJ, KT, m):
    """(start of the sampled part, start of channel m's block) in a packed input row."""
    tb = so + p * (1 + 3 * KS + 2 * KJ)
    return tb, tb + 3 + m * (2 + 4 * KT)


@_hot_inline
def _table_value(sig, cb, KT, s, s_ref, t0, ts, inv_ts, tol_u):
    """(u(s), u'(s)) of the sampled channel whose block starts at sig[cb]; tol_u is the
    tolerance in units of ts."""
    mode = sig[cb]
    count = int(sig[cb + 1])
    v0 = cb + 2
    d0 = v0 + KT
    u = (s - t0) * inv_ts
    if mode == 2.0:
        # zero-order hold, right-continuous: the latest sample at or before s; at a sample
        # closer than tol, the side of s_ref
        idx = int(math.floor(u + tol_u))
        if s_ref < s and u + tol_u - idx < 2.0 * tol_u:
            idx -= 1
        idx = min(max(idx, 0), count - 1)
        return sig[v0 + idx], 0.0
    if count == 1 or u <= 0.0:
        return sig[v0], 0.0
    if u >= count - 1:
        return sig[v0 + count - 1], 0.0
    j = min(int(math.floor(u)), count - 2)
    tau = u - j
    t2 = tau * tau
    t3 = t2 * tau
    xa, xb = sig[v0 + j], sig[v0 + j + 1]
    ma, mb = sig[d0 + j] * ts, sig[d0 + j + 1] * ts
    value = (
        (2 * t3 - 3 * t2 + 1) * xa
        + (t3 - 2 * t2 + tau) * ma
        + (-2 * t3 + 3 * t2) * xb
        + (t3 - t2) * mb
    )
    slope = (
        (6 * t2 - 6 * tau) * (xa - xb) * inv_ts
        + (3 * t2 - 4 * tau + 1) * sig[d0 + j]
        + (3 * t2 - 2 * tau) * sig[d0 + j + 1]
    )
    return value, slope


@_hot_inline
def _table_prefix(sig, cb, KT, s, t0, ts, inv_ts):
    """(int_0^s u, int_0^s r u(r) dr) of the sampled channel whose block starts at sig[cb],
    exact on its interpolant (the prefix integrals at the samples are stored from 0)."""
    mode = sig[cb]
    count = int(sig[cb + 1])
    v0 = cb + 2
    d0 = v0 + KT
    p0 = d0 + KT
    p1 = p0 + KT
    last = t0 + (count - 1) * ts
    if count == 1 or s <= t0:
        c = sig[v0]
        return sig[p0] + c * (s - t0), sig[p1] + 0.5 * c * (s * s - t0 * t0)
    if s >= last:
        c = sig[v0 + count - 1]
        return (
            sig[p0 + count - 1] + c * (s - last),
            sig[p1 + count - 1] + 0.5 * c * (s * s - last * last),
        )
    j = int(math.floor((s - t0) * inv_ts))
    if j > count - 2:
        j = count - 2
    tj = t0 + j * ts
    if mode == 2.0:
        c = sig[v0 + j]
        return sig[p0 + j] + c * (s - tj), sig[p1 + j] + 0.5 * c * (s * s - tj * tj)
    tau = (s - tj) * inv_ts
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    t5 = t4 * tau
    xa, xb = sig[v0 + j], sig[v0 + j + 1]
    ma, mb = sig[d0 + j] * ts, sig[d0 + j + 1] * ts
    # antiderivatives of the Hermite basis on [0, tau], and of tau times the basis
    i0 = ts * (
        (0.5 * t4 - t3 + tau) * xa
        + (0.25 * t4 - 2.0 * t3 / 3.0 + 0.5 * t2) * ma
        + (-0.5 * t4 + t3) * xb
        + (0.25 * t4 - t3 / 3.0) * mb
    )
    i1 = tj * i0 + ts * ts * (
        (0.4 * t5 - 0.75 * t4 + 0.5 * t2) * xa
        + (0.2 * t5 - 0.5 * t4 + t3 / 3.0) * ma
        + (-0.4 * t5 + 0.75 * t4) * xb
        + (0.2 * t5 - 0.25 * t4) * mb
    )
    return sig[p0 + j] + i0, sig[p1 + j] + i1


@_hot_inline
def input_value_at(sig, so, s, s_ref, pi, pf, out, o, derivative=True):
    """u(s) at out[o:o+p] and u'(s) at out[o+p:o+2p] (only if `derivative`) from the packed
    input sig[so:]; at a jump closer than tol, the side of s_ref."""
    p = packed_dim(pi, D_P)
    KS = packed_dim(pi, D_KS)
    KJ = packed_dim(pi, D_KJ)
    KT = packed_dim(pi, D_KT)
    tol = pf[float_segment(pi, FS_SCAL) + 1]
    if packed_dim(pi, D_UPAST) == 1 and (s < -tol or (s <= tol and s_ref < 0.0)):
        up0 = float_segment(pi, FS_UPAST)
        for m in range(p):
            out[o + m] = pf[up0 + m]
            out[o + p + m] = 0.0
        return
    amp0 = so + p
    om0 = so + p + p * KS
    ph0 = so + p + 2 * p * KS
    jt0 = so + p + 3 * p * KS
    jv0 = jt0 + p * KJ
    for m in range(p):
        u = sig[so + m]
        du = 0.0
        for c in range(KS):
            a = sig[amp0 + m * KS + c]
            if a != 0.0:
                w = sig[om0 + m * KS + c]
                arg = w * s + sig[ph0 + m * KS + c]
                u += a * math.sin(arg)
                if derivative:
                    du += a * w * math.cos(arg)
        level = 0.0
        for c in range(KJ):
            tj = sig[jt0 + m * KJ + c]
            if tj < s - tol or (tj <= s + tol and s_ref > tj):
                level = sig[jv0 + m * KJ + c]
            else:
                break
        if KT > 0:
            tb, cb = _table_offsets(so, p, KS, KJ, KT, m)
            if sig[cb] != 0.0:
                ts, inv_ts = sig[tb + 1], sig[tb + 2]
                tv, td = _table_value(sig, cb, KT, s, s_ref, sig[tb], ts, inv_ts, tol * inv_ts)
                u += tv
                du += td
        out[o + m] = u + level
        if derivative:
            out[o + p + m] = du


@_jit
def input_value(sig, s, s_ref, pi, pf, uout, duout):
    """u(s) and u'(s) into two (p,) arrays (see `input_value_at`)."""
    p = packed_dim(pi, D_P)
    tmp = np.empty(2 * p)
    input_value_at(sig, 0, s, s_ref, pi, pf, tmp, 0)
    for m in range(p):
        uout[m] = tmp[m]
        duout[m] = tmp[p + m]


@_hot
def input_prefix_at(sig, so, s, pi, pf, out, o0, o1):
    """U0(s) = int_0^s u at out[o0:] and U1(s) = int_0^s r u(r) dr at out[o1:], closed form."""
    p = packed_dim(pi, D_P)
    KS = packed_dim(pi, D_KS)
    KJ = packed_dim(pi, D_KJ)
    KT = packed_dim(pi, D_KT)
    has_past = packed_dim(pi, D_UPAST) == 1
    amp0 = so + p
    om0 = so + p + p * KS
    ph0 = so + p + 2 * p * KS
    jt0 = so + p + 3 * p * KS
    jv0 = jt0 + p * KJ
    for m in range(p):
        if has_past and s < 0.0:
            c = pf[float_segment(pi, FS_UPAST) + m]
            out[o0 + m] = c * s
            out[o1 + m] = 0.5 * c * s * s
            continue
        c = sig[so + m]
        i0 = c * s
        i1 = 0.5 * c * s * s
        for q in range(KS):
            a = sig[amp0 + m * KS + q]
            if a == 0.0:
                continue
            w = sig[om0 + m * KS + q]
            ph = sig[ph0 + m * KS + q]
            ws = w * s
            if abs(ws) < 0.05:
                # slow sines: the Taylor series of sin(w r + ph) integrated term by term,
                # int_0^s r^j sin(w r + ph) dr = sum_e w^e sin(ph + e pi/2) s^(e+j+1) / (e! (e+j+1))
                term = 1.0  # (w s)^e / e!
                for e in range(10):
                    se = math.sin(ph + 0.5 * math.pi * e)
                    i0 += a * se * term * s / (e + 1)
                    i1 += a * se * term * s * s / (e + 2)
                    term *= ws / (e + 1)
            else:
                # int_0^s sin(w r + ph) dr and int_0^s r sin(w r + ph) dr
                half = 0.5 * ws
                i0 += a * 2.0 * math.sin(half) * math.sin(half + ph) / w
                i1 += a * (
                    (-s * math.cos(ws + ph)) / w
                    + 2.0 * math.sin(half) * math.cos(half + ph) / (w * w)
                )
        prev = 0.0
        lo = -math.inf if not has_past else 0.0
        for q in range(KJ):
            tj = sig[jt0 + m * KJ + q]
            if tj == math.inf:
                break
            v = sig[jv0 + m * KJ + q]
            dv = v - prev
            prev = v
            tq = max(tj, lo)
            # int_0^s H(r - tq) dr = max(s - tq, 0) - max(-tq, 0)
            i0 += dv * (max(s - tq, 0.0) - max(-tq, 0.0))
            g_s = 0.5 * (s * s - tq * tq) if s > tq else 0.0
            g_0 = -0.5 * tq * tq if 0.0 > tq else 0.0
            i1 += dv * (g_s - g_0)
        if KT > 0:
            tb, cb = _table_offsets(so, p, KS, KJ, KT, m)
            if sig[cb] != 0.0:
                q0, q1 = _table_prefix(sig, cb, KT, s, sig[tb], sig[tb + 1], sig[tb + 2])
                i0 += q0
                i1 += q1
        out[o0 + m] = i0
        out[o1 + m] = i1


@_jit
def input_prefix(sig, s, pi, pf, p0, p1):
    """U0(s) and U1(s) into two (p,) arrays (see `input_prefix_at`)."""
    p = packed_dim(pi, D_P)
    tmp = np.empty(2 * p)
    input_prefix_at(sig, 0, s, pi, pf, tmp, 0, p)
    for m in range(p):
        p0[m] = tmp[m]
        p1[m] = tmp[p + m]
