"""The history: x on the ring buffer and before 0, its lookups and its prefix integrals.

Between grid points x is the two-sided cubic Hermite interpolant through the stored values and
slopes (error O(dt^4)); P0(t) = int_0^t x and P1(t) = int_0^t s x(s) ds are exact on it. For
t <= 0 the scenario's initial function (piecewise linear) is used, or a sub-env's recorded past
(`fill_past`). A lookup at a delayed time closer than `tol` to a jump takes the side of s_ref.
"""

from __future__ import annotations

import math

import numpy as np

from .decorators import _hot, _hot_inline, _jit
from .layout import (
    D_M,
    D_N,
    D_NPAST,
    D_PASTW,
    FS_PAST_T,
    FS_PAST_X,
    FS_SCAL,
    H_P0,
    H_P1,
    H_X,
    H_XDL,
    H_XDR,
    IS_DIMS,
    NIS,
    float_segment,
    packed_dim,
)
from .packing import ring_length

# reciprocals as constants: a multiplication costs a fraction of a division
_TWELFTH = 1.0 / 12.0
_TWENTIETH = 1.0 / 20.0
_THIRTIETH = 1.0 / 30.0


def fill_past(
    hist: np.ndarray, i: int, values: np.ndarray, slopes: np.ndarray, pi: np.ndarray, pf: np.ndarray
) -> None:
    """Store sub-env i's recorded past x(t_j), x'(t_j) at t_j = j dt, j = -W ... 0.

    Parameters
    ----------
    hist : ndarray, shape (history_rows(pi), N, 5, n)
    values, slopes : ndarray, shape (W + 1, n)
        x and x' at the W + 1 points, oldest first. Between them x is the cubic Hermite through
        values and slopes (as on the ring); its prefix integrals from 0 are stored too.
    """
    M = ring_length(pi)
    W = int(pi[pi[IS_DIMS] + D_PASTW])
    dt = float(pf[pi[NIS + FS_SCAL]])
    values = np.asarray(values, dtype=np.float64)
    slopes = np.asarray(slopes, dtype=np.float64)
    if W <= 0 or values.shape != (W + 1, hist.shape[3]) or slopes.shape != values.shape:
        raise ValueError(f"the recorded past needs {W + 1} points of {hist.shape[3]} states")
    rows = hist[M : M + W + 1, i]
    rows[:, H_X] = values
    rows[:, H_XDL] = slopes
    rows[:, H_XDR] = slopes
    # integrals over [t_j, t_j+1] of the cubic Hermite, accumulated from 0 backwards
    tj = dt * np.arange(-W, 0)[:, None]
    xa, xb = values[:-1], values[1:]
    ma, mb = slopes[:-1] * dt, slopes[1:] * dt
    i0 = dt * (0.5 * xa + ma * _TWELFTH + 0.5 * xb - mb * _TWELFTH)
    i1 = tj * i0 + dt * dt * (0.15 * xa + ma * _THIRTIETH + 0.35 * xb - mb * _TWENTIETH)
    zero = np.zeros((1, values.shape[1]))
    rows[:, H_P0] = -np.concatenate([np.cumsum(i0[::-1], axis=0)[::-1], zero])
    rows[:, H_P1] = -np.concatenate([np.cumsum(i1[::-1], axis=0)[::-1], zero])


# --- initial function ----------------------------------------------------------------
@_hot_inline
def _past_value(s, pi, pf, out, o):
    """x(s) at out[o:o+n] and x'(s) at out[o+n:o+2n] on the initial function (s <= 0)."""
    n = packed_dim(pi, D_N)
    npast = packed_dim(pi, D_NPAST)
    pt0 = float_segment(pi, FS_PAST_T)
    px0 = float_segment(pi, FS_PAST_X)
    if npast == 0 or s <= pf[pt0]:
        for comp in range(n):
            out[o + comp] = pf[px0 + comp]
            out[o + n + comp] = 0.0
        return
    m = 0
    while m < npast - 2 and pf[pt0 + m + 1] < s:
        m += 1
    ta, tb = pf[pt0 + m], pf[pt0 + m + 1]
    w = (s - ta) / (tb - ta)
    for comp in range(n):
        xa, xb = pf[px0 + m * n + comp], pf[px0 + (m + 1) * n + comp]
        out[o + comp] = (1.0 - w) * xa + w * xb
        out[o + n + comp] = (xb - xa) / (tb - ta)


@_hot
def _past_prefix(s, pi, pf, out, o0, o1):
    """int_0^s x at out[o0:] and int_0^s r x(r) dr at out[o1:] for s <= 0 (linear pieces)."""
    n = packed_dim(pi, D_N)
    npast = packed_dim(pi, D_NPAST)
    pt0 = float_segment(pi, FS_PAST_T)
    px0 = float_segment(pi, FS_PAST_X)
    if npast == 0:
        for comp in range(n):
            c = pf[px0 + comp]
            out[o0 + comp] = c * s
            out[o1 + comp] = 0.5 * c * s * s
        return
    for comp in range(n):
        out[o0 + comp] = 0.0
        out[o1 + comp] = 0.0
    # walk the pieces from 0 down to s; integral_0^s = -integral_s^0
    for m in range(npast - 1, 0, -1):
        ta, tb = pf[pt0 + m - 1], pf[pt0 + m]
        lo = max(ta, s)
        if lo >= tb:
            continue
        for comp in range(n):
            xa, xb = pf[px0 + (m - 1) * n + comp], pf[px0 + m * n + comp]
            slope = (xb - xa) / (tb - ta)
            ca = xa - slope * ta  # x(r) = ca + slope r
            out[o0 + comp] -= ca * (tb - lo) + 0.5 * slope * (tb * tb - lo * lo)
            out[o1 + comp] -= 0.5 * ca * (tb * tb - lo * lo) + slope * (tb**3 - lo**3) / 3.0
    first = pf[pt0]
    if s < first:
        for comp in range(n):
            c = pf[px0 + comp]
            out[o0 + comp] -= c * (first - s)
            out[o1 + comp] -= 0.5 * c * (first * first - s * s)


# --- recorded past ---------------------------------------------------------------------
# Fitted to recorded data, a sub-env's x on [-W dt, 0] is its own recorded samples, stored
# after the ring at rows M ... M + W (`fill_past`), cubic Hermite between them as on the ring;
# before -W dt the first of them is held.
@_hot_inline
def _recorded_past_interval(s, W, inv_dt):
    """(j, tau) of s <= 0 in the recorded past: the interval [t_j, t_j+1], -W <= j <= -1."""
    u = s * inv_dt
    if u <= -W:
        return -W, 0.0
    j = int(math.floor(u))
    if j > -1:
        j = -1
    return j, u - j


@_hot_inline
def _recorded_past_value(hist, i, s, W, M, dt, inv_dt, n, out, o, derivative):
    """x(s), x'(s) for s <= 0 from sub-env i's recorded past (see `fill_past`)."""
    if s * inv_dt <= -W:
        a = M
        for comp in range(n):
            out[o + comp] = hist[a, i, H_X, comp]
            if derivative:
                out[o + n + comp] = 0.0
        return
    j, tau = _recorded_past_interval(s, W, inv_dt)
    _hermite_value(hist, i, M + W + j, M + W + j + 1, tau, dt, inv_dt, n, out, o, derivative)


@_hot
def _recorded_past_prefix(hist, i, s, W, M, dt, inv_dt, n, out, o0, o1):
    """P0(s) = int_0^s x and P1(s) = int_0^s r x(r) dr for s < 0 from the recorded past."""
    if s * inv_dt <= -W:
        a = M
        t_a = -W * dt
        for comp in range(n):
            c = hist[a, i, H_X, comp]
            out[o0 + comp] = hist[a, i, H_P0, comp] + c * (s - t_a)
            out[o1 + comp] = hist[a, i, H_P1, comp] + 0.5 * c * (s * s - t_a * t_a)
        return
    j, tau = _recorded_past_interval(s, W, inv_dt)
    _hermite_prefix(hist, i, M + W + j, M + W + j + 1, tau, j * dt, dt, n, out, o0, o1)


# --- the cubic Hermite between two stored points --------------------------------------------
@_hot_inline
def _hermite_value(hist, i, a, b, tau, dt, inv_dt, n, out, o, derivative):
    """x and (if `derivative`) x' at tau in [0, 1] of the interval between history rows a and
    b: the cubic Hermite through x and the right slope at a, x and the left slope at b."""
    t2 = tau * tau
    t3 = t2 * tau
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = (t3 - 2 * t2 + tau) * dt
    h01 = -2 * t3 + 3 * t2
    h11 = (t3 - t2) * dt
    for comp in range(n):
        out[o + comp] = (
            h00 * hist[a, i, H_X, comp]
            + h10 * hist[a, i, H_XDR, comp]
            + h01 * hist[b, i, H_X, comp]
            + h11 * hist[b, i, H_XDL, comp]
        )
    if derivative:
        d00 = (6 * t2 - 6 * tau) * inv_dt
        d10 = 3 * t2 - 4 * tau + 1
        d11 = 3 * t2 - 2 * tau
        for comp in range(n):
            out[o + n + comp] = (
                d00 * (hist[a, i, H_X, comp] - hist[b, i, H_X, comp])
                + d10 * hist[a, i, H_XDR, comp]
                + d11 * hist[b, i, H_XDL, comp]
            )


@_hot_inline
def _hermite_prefix(hist, i, a, b, tau, tj, dt, n, out, o0, o1):
    """P0 and P1 at tau of the interval [t_j, t_j + dt] between history rows a and b: row a's
    stored prefix integrals plus the exact integrals of the cubic Hermite from t_j."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    t5 = t4 * tau
    # antiderivatives of the Hermite basis on [0, tau] ...
    g00 = 0.5 * t4 - t3 + tau
    g10 = 0.25 * t4 - 2.0 * t3 / 3.0 + 0.5 * t2
    g01 = -0.5 * t4 + t3
    g11 = 0.25 * t4 - t3 / 3.0
    # ... and of tau times the basis
    m00 = 0.4 * t5 - 0.75 * t4 + 0.5 * t2
    m10 = 0.2 * t5 - 0.5 * t4 + t3 / 3.0
    m01 = -0.4 * t5 + 0.75 * t4
    m11 = 0.2 * t5 - 0.25 * t4
    for comp in range(n):
        xa = hist[a, i, H_X, comp]
        xb = hist[b, i, H_X, comp]
        ma = hist[a, i, H_XDR, comp] * dt
        mb = hist[b, i, H_XDL, comp] * dt
        i0 = dt * (g00 * xa + g10 * ma + g01 * xb + g11 * mb)
        i1 = tj * i0 + dt * dt * (m00 * xa + m10 * ma + m01 * xb + m11 * mb)
        out[o0 + comp] = hist[a, i, H_P0, comp] + i0
        out[o1 + comp] = hist[a, i, H_P1, comp] + i1


# --- history buffer --------------------------------------------------------------------
@_hot_inline
def _hermite_interval(k, s, s_ref, inv_dt, tol_u, M):
    """(j, tau): the grid interval [t_j, t_j+1] used for time s (tau may exceed 1 beyond t_k);
    inv_dt = 1/dt, tol_u = tol/dt (precomputed: divisions are slow)."""
    u = s * inv_dt
    j = int(math.floor(u))
    frac = u - j
    if frac > 1.0 - tol_u:
        j += 1
        frac = 0.0
    if frac < tol_u and s_ref < s and j >= 1:
        j -= 1  # the left interval at a grid point (left derivative)
    if j > k - 1:
        j = k - 1
    if j < k - M + 1:
        j = k - M + 1
    if j < 0:
        j = 0
    return j, u - j


@_hot_inline
def history_value_at(hist, i, k, s, s_ref, pi, pf, out, o, derivative=True):
    """x(s) at out[o:o+n] and x'(s) at out[o+n:o+2n] for sub-env i whose last grid point is k
    (x'(s) only if `derivative`).

    The initial function for s < 0; at |s| < tol the side of `s_ref` decides between the past
    (left) and x(0) (right); beyond t_k the last interval's cubic is extended."""
    n = packed_dim(pi, D_N)
    M = packed_dim(pi, D_M)
    sc = float_segment(pi, FS_SCAL)
    dt, tol = pf[sc], pf[sc + 1]
    if s < -tol or (s <= tol and s_ref < 0.0):
        W = packed_dim(pi, D_PASTW)
        if W > 0:
            _recorded_past_value(hist, i, min(s, 0.0), W, M, dt, pf[sc + 4], n, out, o, derivative)
        else:
            _past_value(min(s, 0.0), pi, pf, out, o)
        return
    if s < 0.0:
        s = 0.0
    if k == 0:
        for comp in range(n):
            x0 = hist[0, i, H_X, comp]
            d0 = hist[0, i, H_XDR, comp]
            out[o + comp] = x0 + s * d0
            out[o + n + comp] = d0
        return
    j, tau = _hermite_interval(k, s, s_ref, pf[sc + 4], pf[sc + 5], M)
    _hermite_value(
        hist, i, j & (M - 1), (j + 1) & (M - 1), tau, dt, pf[sc + 4], n, out, o, derivative
    )


@_jit
def history_value(hist, i, k, s, s_ref, pi, pf, xout, dxout):
    """x(s) and x'(s) into two (n,) arrays (see `history_value_at`)."""
    n = packed_dim(pi, D_N)
    tmp = np.empty(2 * n)
    history_value_at(hist, i, k, s, s_ref, pi, pf, tmp, 0)
    for comp in range(n):
        xout[comp] = tmp[comp]
        dxout[comp] = tmp[n + comp]


@_hot
def history_prefix_at(hist, i, k, s, pi, pf, out, o0, o1):
    """P0(s) = int_0^s x at out[o0:] and P1(s) = int_0^s r x(r) dr at out[o1:], exact on the
    Hermite interpolant."""
    n = packed_dim(pi, D_N)
    M = packed_dim(pi, D_M)
    sc = float_segment(pi, FS_SCAL)
    dt = pf[sc]
    if s < 0.0:
        W = packed_dim(pi, D_PASTW)
        if W > 0:
            _recorded_past_prefix(hist, i, s, W, M, dt, pf[sc + 4], n, out, o0, o1)
        else:
            _past_prefix(s, pi, pf, out, o0, o1)
        return
    if k == 0:
        for comp in range(n):
            x0 = hist[0, i, H_X, comp]
            d0 = hist[0, i, H_XDR, comp]
            out[o0 + comp] = x0 * s + 0.5 * d0 * s * s
            out[o1 + comp] = 0.5 * x0 * s * s + d0 * s * s * s / 3.0
        return
    j, tau = _hermite_interval(k, s, s + 1.0, pf[sc + 4], pf[sc + 5], M)
    _hermite_prefix(hist, i, j & (M - 1), (j + 1) & (M - 1), tau, j * dt, dt, n, out, o0, o1)


@_jit
def history_prefix(hist, i, k, s, pi, pf, p0, p1):
    """P0(s) and P1(s) into two (n,) arrays (see `history_prefix_at`)."""
    n = packed_dim(pi, D_N)
    tmp = np.empty(2 * n)
    history_prefix_at(hist, i, k, s, pi, pf, tmp, 0, n)
    for comp in range(n):
        p0[comp] = tmp[comp]
        p1[comp] = tmp[n + comp]


@_hot_inline
def _history_push_inline(hist, i, k, xs, xo, dls, dlo, drs, dro, pi, pf):
    """Store grid point k (time k*dt): x = xs[xo:], left and right derivatives dls[dlo:],
    drs[dro:]; k >= 1 extends the prefix integrals over [t_k-1, t_k] exactly (cubic Hermite)."""
    _history_push_sized(
        hist,
        i,
        k,
        xs,
        xo,
        dls,
        dlo,
        drs,
        dro,
        packed_dim(pi, D_N),
        packed_dim(pi, D_M),
        pf[float_segment(pi, FS_SCAL)],
    )


@_hot_inline
def _history_push_sized(hist, i, k, xs, xo, dls, dlo, drs, dro, n, M, dt):
    """`_history_push_inline` with the sizes given (n, the ring length M, dt)."""
    b = k & (M - 1)
    if k == 0:
        for comp in range(n):
            hist[b, i, H_X, comp] = xs[xo + comp]
            hist[b, i, H_XDL, comp] = dls[dlo + comp]
            hist[b, i, H_XDR, comp] = drs[dro + comp]
            hist[b, i, H_P0, comp] = 0.0
            hist[b, i, H_P1, comp] = 0.0
        return
    a = (k - 1) & (M - 1)
    ta = (k - 1) * dt
    for comp in range(n):
        xa = hist[a, i, H_X, comp]
        ma = hist[a, i, H_XDR, comp] * dt
        x1 = xs[xo + comp]
        mb = dls[dlo + comp] * dt
        i0 = dt * (0.5 * xa + ma * _TWELFTH + 0.5 * x1 - mb * _TWELFTH)
        i1 = ta * i0 + dt * dt * (0.15 * xa + ma * _THIRTIETH + 0.35 * x1 - mb * _TWENTIETH)
        hist[b, i, H_P0, comp] = hist[a, i, H_P0, comp] + i0
        hist[b, i, H_P1, comp] = hist[a, i, H_P1, comp] + i1
        hist[b, i, H_X, comp] = x1
        hist[b, i, H_XDL, comp] = dls[dlo + comp]
        hist[b, i, H_XDR, comp] = drs[dro + comp]


@_hot
def history_push_at(hist, i, k, xs, xo, dls, dlo, drs, dro, pi, pf):
    """`_history_push_inline` as a call: callers with reference counting (NRT) pay none for it,
    where an inlined body would count references to its array arguments."""
    _history_push_inline(hist, i, k, xs, xo, dls, dlo, drs, dro, pi, pf)


@_hot
def history_push(hist, i, k, x, dxl, dxr, pi, pf):
    """Store grid point k with value x (n,) and left/right derivatives dxl, dxr (n,)."""
    history_push_at(hist, i, k, x, 0, dxl, 0, dxr, 0, pi, pf)


@_jit
def history_fill(hist, i, xs, slopes, pi, pf):
    """Store a whole recorded trajectory as sub-env i's grid points 0 ... S: x = xs[k] and
    x'(t_k-) = x'(t_k+) = slopes[k] (both (S+1, n)); the history must hold S + 1 points."""
    for k in range(xs.shape[0]):
        history_push(hist, i, k, xs[k], slopes[k], slopes[k], pi, pf)
