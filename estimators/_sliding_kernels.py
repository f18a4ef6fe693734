"""Compiled update laws of the sliding-mode estimators, batched over sub-envs (axis 0).

They reuse `delay_env.core`'s history buffer, right-hand side and input functions: the
estimator's model of the plant is the same code as the plant, fed with what it observes.
"""

from __future__ import annotations

import math

import numpy as np

from delay_env import core
from delay_env.core import (
    D_N,
    D_P,
    D_T,
    D_U,
    FS_FAMP,
    FS_FW,
    IS_P2COL,
    float_segment,
    history_prefix_at,
    history_push_at,
    history_value_at,
    input_prefix_at,
    input_value_at,
    int_segment,
    packed_dim,
    param_values_at,
    residual_and_jacobian_at,
    term_segments,
)
from delay_env.jit import kernel

_jit = kernel()
_jit_inline = kernel(inline="always")
# no reference counting in the per-sub-env helpers (see `delay_env.core`)
_hot = kernel(_nrt=False)
# the per-sub-env steps of `sliding_mode_update`, inlined into its loop over the batch
_hot_inline = kernel(_nrt=False, inline="always")

LAW_A, LAW_B, LAW_C = 0, 1, 2
EXPLICIT, IMPLICIT, SATURATED = 0, 1, 2


@_hot
def integral_residual(t, k, hist, i, sig, so, pi, pf, th, tho, x0, pv, delta, jac, work, wo):
    """Algorithm C's switching function and its sensitivity, derivative-free.

    (55): Delta~(t) = x(t) - x(0) - sum_i int_0^t f_i(xi, h_i) dxi - int_0^t W
    (57): d Delta~ / d h_i = f~_i = A_i [x(t - h_i) - x(-h_i)] + B_i [u(t - h_i) - u(-h_i)]
    and d Delta~ / d a = -c int_0^t y(xi - h) dxi for an entry c*a of A or B.
    The integrals are prefix sums of the history (O(1) per step). theta = th[tho:tho+U], the
    packed input sig[so:], x0 (n,) the known x(0), scratch work[wo:] of 8 (n + p) floats."""
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    T = packed_dim(pi, D_T)
    U = packed_dim(pi, D_U)
    param_values_at(t, pi, pf, th, tho, True, pv, 0)
    M = packed_dim(pi, core.D_M)
    tdidx0, tdval0, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    p2c0 = int_segment(pi, IS_P2COL)
    w = n + p
    ps0 = wo  # P0 at t - d (x then u) at work[ps0:], P1 at work[ps1:]
    ps1 = wo + w
    pm0 = wo + 2 * w  # P0, P1 at -d
    pm1 = wo + 3 * w
    ys = wo + 4 * w  # x(t - d), x'(t - d), then u, u'
    ym = wo + 6 * w  # ... at -d
    b = k % M
    for j in range(n):
        delta[j] = hist[b, i, 0, j] - x0[j]
        for c in range(U):
            jac[j, c] = 0.0
    for term in range(T):
        for j in range(n):
            r = term * n + j
            e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
            if e_lo == e_hi:
                continue
            didx = pi[tdidx0 + r]
            d = pv[didx] if didx >= 0 else pf[tdval0 + r]
            s = t - d
            history_prefix_at(hist, i, k, s, pi, pf, work, ps0, ps1)
            history_value_at(hist, i, k, s, s + 1.0, pi, pf, work, ys)
            # values at -d <= 0 come from the initial function and x(0) (the ring buffer no
            # longer holds t = 0 once it has wrapped)
            if d > 0.0:
                history_prefix_at(hist, i, k, -d, pi, pf, work, pm0, pm1)
                history_value_at(hist, i, k, -d, -d + 1.0, pi, pf, work, ym)
            else:
                for state in range(n):
                    work[pm0 + state] = 0.0
                    work[pm1 + state] = 0.0
                    work[ym + state] = x0[state]
                    work[ym + n + state] = 0.0
            if p > 0:
                input_prefix_at(sig, so, s, pi, pf, work, ps0 + n, ps1 + n)
                input_prefix_at(sig, so, -d, pi, pf, work, pm0 + n, pm1 + n)
                input_value_at(sig, so, s, s + 1.0, pi, pf, work, ys + 2 * n)
                input_value_at(sig, so, -d, -d + 1.0, pi, pf, work, ym + 2 * n)
            ftilde = 0.0
            for e in range(e_lo, e_hi):
                col = pi[ecol0 + e]
                is_b = pi[eisb0 + e] == 1
                yc = col + n if is_b else col  # index among (x, u) prefix sums
                vc = 2 * n + col if is_b else col  # index among (x, x', u, u') values
                idx = pi[eidx0 + e]
                c = pf[ec0 + e]
                val = c * pv[idx] if idx >= 0 else c
                integral = work[ps0 + yc] - work[pm0 + yc]  # int_0^t y(xi - d) dxi
                delta[j] -= val * integral
                ftilde += val * (work[ys + vc] - work[ym + vc])
                if idx >= 0:
                    colp = pi[p2c0 + idx]
                    if colp >= 0:
                        jac[j, colp] -= c * integral
            if didx >= 0:
                cold = pi[p2c0 + didx]
                if cold >= 0:
                    jac[j, cold] += ftilde  # (57)
    if packed_dim(pi, core.D_FORC) == 1:
        fa0 = float_segment(pi, FS_FAMP)
        fw0 = float_segment(pi, FS_FW)
        om, ph = pf[fw0], pf[fw0 + 1]
        wint = (math.cos(ph) - math.cos(om * t + ph)) / om if om != 0.0 else math.sin(ph) * t
        for j in range(n):
            delta[j] -= pf[fa0 + j] * wint


@_hot
def _switch(value, disc, eps):
    """sign(value) (25), or its boundary-layer saturation sat(value / eps)."""
    if disc == SATURATED:
        v = value / eps
        return max(-1.0, min(1.0, v))
    if value > 0.0:
        return 1.0
    if value < 0.0:
        return -1.0
    return 0.0


@_hot
def _rates(jac, gain, auto, gscale, i, decay, U, n_rows, rate_out):
    """Per-unknown rate bound r_c = L_c sum_j |d Delta_j / d theta_c| (the explicit step's
    largest speed). With automatic gains L_c = gain_c / gscale_c, where gscale_c is a decaying
    peak of sum_j |d Delta_j / d theta_c| (row i of gscale): the estimate then moves at most
    gain_c per second."""
    for c in range(U):
        mag = 0.0
        for j in range(n_rows):
            mag += abs(jac[j, c])
        if auto:
            gscale[i, c] = max(mag, gscale[i, c] * decay)
            L = gain[c] / gscale[i, c] if gscale[i, c] > 0.0 else 0.0
        else:
            L = gain[c]
        rate_out[c] = L * mag


@_hot
def _solve_in_place(mat, rhs, n):
    """Solve mat y = rhs (n x n, symmetric positive definite here) by Gaussian elimination
    with partial pivoting; y overwrites rhs and mat is destroyed. No allocation: the systems
    are tiny (n rows of the stacked switching function) and solved for every sub-env."""
    for col in range(n):
        piv = col
        best = abs(mat[col, col])
        for r in range(col + 1, n):
            if abs(mat[r, col]) > best:
                best = abs(mat[r, col])
                piv = r
        if piv != col:
            for c in range(n):
                mat[col, c], mat[piv, c] = mat[piv, c], mat[col, c]
            rhs[col], rhs[piv] = rhs[piv], rhs[col]
        d = mat[col, col]
        if d == 0.0:
            rhs[col] = 0.0
            continue
        for r in range(col + 1, n):
            f = mat[r, col] / d
            if f != 0.0:
                for c in range(col, n):
                    mat[r, c] -= f * mat[col, c]
                rhs[r] -= f * rhs[col]
    for col in range(n - 1, -1, -1):
        acc = rhs[col]
        for c in range(col + 1, n):
            acc -= mat[col, c] * rhs[c]
        d = mat[col, col]
        rhs[col] = acc / d if d != 0.0 else 0.0


@_hot
def _implicit_step(delta, jac, rows, rate, dt, U, step_out, mat, rhs):
    """Implicit sign step: the step zeroing the linearised Delta, weighted by the gains, when
    it fits in the explicit step's box [-dt r_c, dt r_c]; else clipped to that box.

    delta (n,), jac (n, U) = d Delta / d theta, rows: list of equations used (mask (n,))."""
    n = delta.shape[0]
    # solve (J R J^T + lambda I) y = Delta, step = -R J^T y   (least-norm, gain-weighted)
    trace = 0.0
    for a in range(n):
        for b in range(n):
            acc = 0.0
            if rows[a] and rows[b]:
                for c in range(U):
                    acc += jac[a, c] * rate[c] * jac[b, c]
            mat[a, b] = acc
        trace += mat[a, a]
    lam = 1e-12 * trace + 1e-300
    for a in range(n):
        if rows[a]:
            mat[a, a] += lam
            rhs[a] = delta[a]
        else:
            for b in range(n):
                mat[a, b] = 0.0
            mat[a, a] = 1.0
            rhs[a] = 0.0
    _solve_in_place(mat, rhs, n)
    for c in range(U):
        acc = 0.0
        for a in range(n):
            acc += jac[a, c] * rhs[a]
        s = -rate[c] * acc
        bound = dt * rate[c]
        step_out[c] = max(-bound, min(bound, s))


@_hot
def centred_derivative(hist, i, k, q, coef_d, coef_s, edge_d, edge_s, n, M, dt, buf):
    """The centred smoothing differentiator of half-width q (the paper's footnote 5).

    Once x_k is stored, the local polynomial fit (Savitzky-Golay) over x_k-2q ... x_k gives x
    and x' at the centre t_k-q, which replace the provisional values stored there; at k = 2q
    the points 0 ... q-1 get the fit's values at their own places (one-sided, from x_0 ...
    x_2q). Then the prefix integrals from the first changed point to k are recomputed.

    coef_d, coef_s (2q+1,): the fit's x' (per second) and x at the centre as weights of the
    window's samples, oldest first; edge_d, edge_s (q, 2q+1): the same at points 0 ... q-1;
    buf scratch of 2 (q + 1) n floats. Returns the first grid point that changed."""
    lo = k - 2 * q
    edges = k == 2 * q
    for j in range(n):
        xd = 0.0
        xs = 0.0
        for a in range(2 * q + 1):
            v = hist[(lo + a) % M, i, 0, j]
            xd += coef_d[a] * v
            xs += coef_s[a] * v
        buf[j] = xs
        buf[n + j] = xd
        if edges:
            for m in range(q):
                xd = 0.0
                xs = 0.0
                for a in range(2 * q + 1):
                    v = hist[a % M, i, 0, j]
                    xd += edge_d[m, a] * v
                    xs += edge_s[m, a] * v
                buf[2 * n * (m + 1) + j] = xs
                buf[2 * n * (m + 1) + n + j] = xd
    c = (k - q) % M
    for j in range(n):
        hist[c, i, 0, j] = buf[j]
        hist[c, i, 1, j] = buf[n + j]
        hist[c, i, 2, j] = buf[n + j]
        if edges:
            for m in range(q):
                hist[m % M, i, 0, j] = buf[2 * n * (m + 1) + j]
                hist[m % M, i, 1, j] = buf[2 * n * (m + 1) + n + j]
                hist[m % M, i, 2, j] = buf[2 * n * (m + 1) + n + j]
    first = 0 if edges else k - q
    for r in range(max(first, 1), k + 1):
        a = (r - 1) % M
        b = r % M
        ta = (r - 1) * dt
        for j in range(n):
            xa = hist[a, i, 0, j]
            ma = hist[a, i, 2, j] * dt
            xb = hist[b, i, 0, j]
            mb = hist[b, i, 1, j] * dt
            # exact integrals of the cubic Hermite over [t_r-1, t_r], as `core.history_push`
            i0 = dt * (0.5 * xa + ma / 12.0 + 0.5 * xb - mb / 12.0)
            i1 = ta * i0 + dt * dt * (0.15 * xa + ma / 30.0 + 0.35 * xb - mb / 20.0)
            hist[b, i, 3, j] = hist[a, i, 3, j] + i0
            hist[b, i, 4, j] = hist[a, i, 4, j] + i1
    return first


@_hot_inline
def _first_nonfinite(x_obs, xd_obs):
    """The first sub-env whose observed x or x' is not finite, or -1."""
    for i in range(x_obs.shape[0]):
        for j in range(x_obs.shape[1]):
            if not (math.isfinite(x_obs[i, j]) and math.isfinite(xd_obs[i, j])):
                return i
    return -1


@_hot_inline
def _push_observation(x_obs, xd_obs, i, k, hist, wflat, xo, pi, pf):
    """Copy sub-env i's observation to wflat[xo:] (x, then x') and push it into the history as
    step k."""
    n = x_obs.shape[1]
    for j in range(n):
        wflat[xo + j] = x_obs[i, j]
        wflat[xo + n + j] = xd_obs[i, j]
    history_push_at(hist, i, k, wflat, xo, wflat, xo + n, wflat, xo + n, pi, pf)


@_hot_inline
def _filtered_row(value, jac, r, est, eo, ebar, gbar, i, alpha, first):
    """The residual filter on row r of the linearisation Delta(theta) ~ e + G theta at the
    estimate est[eo:eo+U]: e = value - G theta and G = jac[r] are averaged into ebar[i, r] and
    gbar[i, r] (the first step starts them), jac[r] gets the averaged G. Returns the filtered
    Delta, ebar + gbar theta."""
    U = jac.shape[1]
    e = value
    for c in range(U):
        e -= jac[r, c] * est[eo + c]
    # ebar <- (1 - alpha) ebar + alpha e, gbar likewise
    ebar[i, r] = e if first else (1.0 - alpha) * ebar[i, r] + alpha * e
    filtered = ebar[i, r]
    for c in range(U):
        g = jac[r, c]
        gbar[i, r, c] = g if first else (1.0 - alpha) * gbar[i, r, c] + alpha * g
        jac[r, c] = gbar[i, r, c]
        filtered += gbar[i, r, c] * est[eo + c]
    return filtered


@_hot_inline
def _project_step(theta, i, step, low, high):
    """theta[i] += step, projected onto [low, high]."""
    for c in range(theta.shape[1]):
        # projection onto [low, high] replaces st(h) of (26): a bound can be left inward
        theta[i, c] = min(high[c], max(low[c], theta[i, c] + step[c]))


@_hot_inline
def _row_estimates(theta, theta_rows, row_cols, i, j, th):
    """Equation j's view of the unknowns (th, (U,)): its own copies h_ij (49) where it keeps
    them, the shared estimate elsewhere."""
    for c in range(theta.shape[1]):
        th[c] = theta_rows[i, j, c] if row_cols[j, c] else theta[i, c]


@_hot_inline
def _keep_only_row(jac, rows, j):
    """Use equation j alone: the mask `rows` and the sensitivity `jac` of every other row
    cleared."""
    for a in range(jac.shape[0]):
        rows[a] = a == j
        if a != j:
            for c in range(jac.shape[1]):
                jac[a, c] = 0.0


@_hot_inline
def _row_sign_step(jac, j, delta_j, rate, disc, eps_j, dt, step):
    """Algorithm B's explicit (or saturated) step of equation j's copies."""
    sw_j = _switch(delta_j, disc, eps_j)
    for c in range(jac.shape[1]):
        L = rate[c] / (abs(jac[j, c]) if jac[j, c] != 0.0 else 1.0)
        # (49): d h_ij / dt = -L_i g_ij sign(Delta_j)
        step[c] = -dt * L * jac[j, c] * sw_j


@_hot_inline
def _apply_row_step(theta_rows, row_cols, i, j, step, low, high, shared_step):
    """Move equation j's copies h_ij by `step` (projected onto [low, high]); the columns it
    keeps no copy of add their step to `shared_step`."""
    for c in range(step.shape[0]):
        if row_cols[j, c]:
            v = theta_rows[i, j, c] + step[c]
            theta_rows[i, j, c] = min(high[c], max(low[c], v))
        else:
            shared_step[c] += step[c]


@_hot_inline
def _merge_row_copies(theta, theta_rows, row_cols, i, shared_step, low, high):
    """Algorithm B's reported estimate: the mean of the copies h_ij over the equations that
    keep one; a column without copies moves by the sum of the equations' steps."""
    n = row_cols.shape[0]
    for c in range(theta.shape[1]):
        count = 0
        total = 0.0
        for j in range(n):
            if row_cols[j, c]:
                count += 1
                total += theta_rows[i, j, c]
        if count > 0:
            theta[i, c] = total / count
        else:
            theta[i, c] = min(high[c], max(low[c], theta[i, c] + shared_step[c]))


@_hot_inline
def _switching_function_at(k, i, model, est, eo, at, pv, delta, jac):
    """Delta (n,) of (32) at grid step k of sub-env i's history, with the observed x' there,
    and its sensitivity jac (n, U) at the estimate est[eo:eo+U] ((35) for a delay)."""
    hist, sflat, pi, pf, dt, wflat, _ = model
    xo, so, wo = at
    n = delta.shape[0]
    M = packed_dim(pi, core.D_M)
    for a in range(n):
        wflat[xo + n + a] = hist[k % M, i, 2, a]  # the observed x' at t_k
    # (32): Delta = x' - sum_i [A_i x(t - h_i) + B_i u(t - h_i)] - W;  (35): g_i = d Delta / d h_i
    residual_and_jacobian_at(
        k * dt, k, hist, i, sflat, so, pi, pf, est, eo, wflat, xo + n, pv, delta, jac, wflat, wo
    )


@_hot_inline
def _algorithm_b_update(i, k, kb, model, estimates, gains, stepping, smoothing, at, scratch):
    """Algorithm B on sub-env i at grid step kb: each equation j moves its own copies h_ij of
    the delays by its own scalar Delta_j, then the estimate is their mean (45)-(49). The
    arguments are grouped as in `sliding_mode_update`."""
    dt = model[4]
    theta, _, theta_rows, row_cols, delta_out = estimates
    gain, auto, gscale, decay = gains
    _, disc, eps, low, high = stepping
    alpha, ebar, gbar = smoothing
    pv, delta, jac, rows, rate, step, mat, rhs, th, shared_step = scratch
    n = delta.shape[0]
    U = step.shape[0]
    for c in range(U):
        step[c] = 0.0
        shared_step[c] = 0.0
    for j in range(n):
        _row_estimates(theta, theta_rows, row_cols, i, j, th)
        # (45): Delta_j(t, h_1j, ...), equation j's switching function at its own copies
        _switching_function_at(kb, i, model, th, 0, at, pv, delta, jac)
        delta_out[i, j] = delta[j]
        _keep_only_row(jac, rows, j)
        if alpha < 1.0:
            delta[j] = _filtered_row(delta[j], jac, j, th, 0, ebar, gbar, i, alpha, k == 1)
            delta_out[i, j] = delta[j]
        _rates(jac, gain, auto, gscale, i, decay, U, n, rate)
        if disc == IMPLICIT:
            _implicit_step(delta, jac, rows, rate, dt, U, step, mat, rhs)
        else:
            _row_sign_step(jac, j, delta[j], rate, disc, eps[j], dt, step)
        _apply_row_step(theta_rows, row_cols, i, j, step, low, high, shared_step)
    _merge_row_copies(theta, theta_rows, row_cols, i, shared_step, low, high)
    for a in range(n):
        rows[a] = True


@_hot_inline
def _stacked_switching_function(i, k0, model, tflat, law, at, scratch, stacked):
    """The switching function of sub-env i at `samples` grid points spread over the window,
    all at the current theta: rows m*n..m*n+n-1 of stacked = (delta_s, jac_s, rows_s, ...)
    hold Delta(t_k0 - m*spacing*dt) and its sensitivity; rows before the first step are
    masked out of rows_s (the first sample never is)."""
    hist, sflat, pi, pf, dt, wflat, x0 = model
    wo = at[2]
    so = at[1]
    pv, delta, jac = scratch[0], scratch[1], scratch[2]
    spacing, delta_s, jac_s, rows_s = stacked[0], stacked[1], stacked[2], stacked[3]
    n = delta.shape[0]
    U = jac.shape[1]
    samples = delta_s.shape[0] // n
    for m in range(samples):
        km = k0 - m * spacing
        for a in range(n):
            r = m * n + a
            rows_s[r] = km >= 1 or m == 0
            delta_s[r] = 0.0
            for c in range(U):
                jac_s[r, c] = 0.0
        if m > 0 and km < 1:
            continue
        tm = km * dt
        if law == LAW_C:
            # (55), (57): the integral form and its sensitivity
            integral_residual(
                tm, km, hist, i, sflat, so, pi, pf, tflat, i * U, x0[i], pv, delta, jac, wflat, wo
            )
        else:
            _switching_function_at(km, i, model, tflat, i * U, at, pv, delta, jac)
        for a in range(n):
            delta_s[m * n + a] = delta[a]
            for c in range(U):
                jac_s[m * n + a, c] = jac[a, c]


@_hot_inline
def _sign_gradient_step(jac_s, delta_s, rate, disc, eps, n, dt, step):
    """The explicit (or saturated) step of Algorithms A and C on the stacked Delta (rows of
    n equations each, eps (n,) their boundary layers)."""
    for c in range(jac_s.shape[1]):
        mag = 0.0
        total = 0.0
        for r in range(delta_s.shape[0]):
            mag += abs(jac_s[r, c])
            total += jac_s[r, c] * _switch(delta_s[r], disc, eps[r % n])
        L = rate[c] / mag if mag > 0.0 else 0.0
        # (36) / (56): d theta_c / dt = -L_c < d Delta / d theta_c, sign(Delta) >
        step[c] = -dt * L * total


@_hot_inline
def _algorithm_a_c_update(
    i, k, k0, model, estimates, gains, stepping, smoothing, at, scratch, stacked
):
    """Algorithm A (36) or C (56) on sub-env i, its switching function stacked at the grid
    steps k0, k0 - spacing, ... (`_stacked_switching_function`). The arguments are grouped as
    in `sliding_mode_update`."""
    theta, tflat, _, _, delta_out = estimates
    gain, auto, gscale, decay = gains
    law, disc, eps, low, high = stepping
    alpha, ebar, gbar = smoothing
    rate, step = scratch[4], scratch[5]
    _, delta_s, jac_s, rows_s, mat_s, rhs_s = stacked
    dt = model[4]
    n = delta_out.shape[1]
    U = theta.shape[1]
    _stacked_switching_function(i, k0, model, tflat, law, at, scratch, stacked)
    if alpha < 1.0:
        first = k == 1
        for r in range(delta_s.shape[0]):
            delta_s[r] = _filtered_row(
                delta_s[r], jac_s, r, tflat, i * U, ebar, gbar, i, alpha, first
            )
    for j in range(n):
        delta_out[i, j] = delta_s[j]
    _rates(jac_s, gain, auto, gscale, i, decay, U, delta_s.shape[0], rate)
    if disc == IMPLICIT:
        _implicit_step(delta_s, jac_s, rows_s, rate, dt, U, step, mat_s, rhs_s)
    else:
        _sign_gradient_step(jac_s, delta_s, rate, disc, eps, n, dt, step)
    _project_step(theta, i, step, low, high)


@_jit_inline
def _law_buffers(n, U, n_params, samples, spacing):
    """The scratch of `sliding_mode_update`: the per-equation buffers (Algorithm B's, and
    those of each sample of the stacked switching function), then the stacked ones, after
    the spacing of the stacked samples (grid steps)."""
    scratch = (
        np.empty(max(n_params, 1)),  # pv: the parameter values
        np.empty(n),  # delta
        np.empty((n, U)),  # jac
        np.ones(n, dtype=np.bool_),  # rows: the equations used
        np.empty(U),  # rate
        np.empty(U),  # step
        np.empty((n, n)),  # mat
        np.empty(n),  # rhs
        np.empty(U),  # th: the estimates one equation of Algorithm B sees
        np.empty(U),  # Algorithm B's step of the columns without per-equation copies
    )
    m = samples * n
    stacked = (
        spacing,
        np.empty(m),  # delta_s
        np.empty((m, U)),  # jac_s
        np.ones(m, dtype=np.bool_),  # rows_s
        np.empty((m, m)),  # mat_s
        np.empty(m),  # rhs_s
    )
    return scratch, stacked


# inlined into the entry point: a separately compiled level would have LLVM optimise the whole
# update once more in `sliding_mode_update` (`delay_env.core.steppers`: compile time)
@_hot_inline
def _update_sub_envs(
    x_obs,
    xd_obs,
    kstep,
    work_row,
    sig_row,
    model,
    estimates,
    gains,
    stepping,
    smoothing,
    differentiator,
    scratch,
    stacked,
):
    """The loop of `sliding_mode_update` over the sub-envs (its arguments grouped as there).
    Compiled without reference counting: the law steps inlined here take their arrays out of
    the tuples for free."""
    hist, _, pi, pf, dt, wflat, _ = model
    law = stepping[0]
    q, coef_d, coef_s, edge_d, edge_s, fit = differentiator
    N, n = x_obs.shape
    M = packed_dim(pi, core.D_M)
    for i in range(N):
        k = kstep[i] + 1
        kstep[i] = k
        xo = i * work_row  # the observation x, x' at work[xo:], work[xo + n:]
        # then sub-env i's input and the scratch of the residual evaluations at work[xo + 2n:]
        at = (xo, i * sig_row, xo + 2 * n)
        _push_observation(x_obs, xd_obs, i, k, hist, wflat, xo, pi, pf)
        if q > 0:
            if k < 2 * q:
                continue  # the centred fit needs x_0 ... x_2q: hold the estimate
            # (31): x and x' known at t - tau, tau = q dt; the switching function is evaluated
            # there (the shifted system of the paper's footnote 5): no lag, so no delay bias
            centred_derivative(hist, i, k, q, coef_d, coef_s, edge_d, edge_s, n, M, dt, fit)
        if law == LAW_B:
            # (45)-(49): each equation j with its own copies h_ij of the delays
            _algorithm_b_update(
                i, k, k - q, model, estimates, gains, stepping, smoothing, at, scratch
            )
        else:
            _algorithm_a_c_update(
                i, k, k - q, model, estimates, gains, stepping, smoothing, at, scratch, stacked
            )


@_jit
def sliding_mode_update(
    x_obs,
    xd_obs,
    hist,
    kstep,
    sigs,
    pi,
    pf,
    theta,
    theta_rows,
    gain,
    auto,
    gscale,
    decay,
    law,
    disc,
    eps,
    low,
    high,
    row_cols,
    x0,
    dt,
    work,
    delta_out,
    samples,
    spacing,
    alpha,
    ebar,
    gbar,
    q,
    coef_d,
    coef_s,
    edge_d,
    edge_s,
):
    """One observation for every sub-env: push it into the history, then update theta.

    x_obs, xd_obs : (N, n) observed x and x' (x' from a differentiator when not measured).
    theta : (N, U) estimates, updated in place and projected onto [low, high].
    theta_rows : (N, n, U) Algorithm B's per-equation copies (49) of the delay estimates.
    gain : (U,) L (auto: the largest speed per second); gscale (N, U): sensitivity scale.
    law : LAW_A (36), LAW_B (49), LAW_C (56); disc: EXPLICIT, IMPLICIT or SATURATED.
    row_cols : (n, U) 1 where Algorithm B keeps a per-equation copy of column c in row j.
    samples, spacing : the switching function is stacked at `samples` grid points `spacing`
        steps apart (samples = 1: the paper's instantaneous Delta; Algorithm B always uses 1).
    alpha, ebar (N, samples*n), gbar (N, samples*n, U): the residual filter. Each step's
        linearisation Delta(theta) ~ e + G theta (e = Delta(theta_k) - G theta_k) is averaged,
        ebar <- (1 - alpha) ebar + alpha e, gbar likewise, and the law uses ebar + gbar theta and
        gbar: measurement noise averages out without the lag a filter on x would add.
        alpha = 1: no filter.
    x0 : (N, n) each sub-env's known x(0) (Algorithm C's x(0) of (55)).
    q, coef_d, coef_s, edge_d, edge_s : x' is not measured and comes from the centred smoothing
        differentiator of half-width q (`centred_derivative`; q = 0: x' is measured or not
        needed). xd_obs then holds a provisional one-sided difference, replaced at t_k-q by the
        centred fit once x_k is known, and the switching function is evaluated at t_k-q: the
        shifted system (31) of the paper's footnote 5. The first 2q steps hold the estimate.
    Returns -1, or the first sub-env whose observation is not finite (nothing then changes).
    """
    bad = _first_nonfinite(x_obs, xd_obs)
    if bad >= 0:
        return bad
    N, n = x_obs.shape
    U = theta.shape[1]
    scratch, stacked = _law_buffers(n, U, packed_dim(pi, core.D_P_), samples, spacing)
    # flat buffers and offsets: no array views per sub-env; the tuples group the arguments of
    # the law steps
    wflat = work.reshape(-1)
    model = (hist, sigs.reshape(-1), pi, pf, dt, wflat, x0)
    estimates = (theta, theta.reshape(-1), theta_rows, row_cols, delta_out)
    gains = (gain, auto, gscale, decay)
    stepping = (law, disc, eps, low, high)
    smoothing = (alpha, ebar, gbar)
    differentiator = (q, coef_d, coef_s, edge_d, edge_s, np.empty(2 * (q + 1) * n))
    _update_sub_envs(
        x_obs,
        xd_obs,
        kstep,
        work.shape[1],
        sigs.shape[1],
        model,
        estimates,
        gains,
        stepping,
        smoothing,
        differentiator,
        scratch,
        stacked,
    )
    return -1


@_jit
def levant_differentiator(x_obs, z, C, dt, out):
    """Levant's robust exact differentiator (first order), explicit Euler, batched.

        z0' = -1.5 C^(1/2) |z0 - x|^(1/2) sign(z0 - x) + z1,    z1' = -1.1 C sign(z0 - x)

    z (N, n, 2) holds (z0, z1); out (N, n) gets z1 ~ x'. C (N, n) bounds |x''|."""
    N, n = x_obs.shape
    for i in range(N):
        for j in range(n):
            e = z[i, j, 0] - x_obs[i, j]
            s = 1.0 if e > 0 else (-1.0 if e < 0 else 0.0)
            c = C[i, j]
            v = -1.5 * math.sqrt(c * abs(e)) * s + z[i, j, 1]
            z[i, j, 0] += dt * v
            z[i, j, 1] += -dt * 1.1 * c * s
            out[i, j] = z[i, j, 1]


@_jit
def integral_residuals_along(ks, hist, sig, pi, pf, theta, x0, out, out_jac, work):
    """Algorithm C's switching function (55) and its sensitivity (57) at the grid steps ks (K,)
    of a stored trajectory of sub-env 0 (the history holds all of it): out (K, n) = Delta~,
    out_jac (K, n, U) = d Delta~ / d theta, theta (U,), x0 (n,) its x(0); work scratch of
    8 (n + p) floats. Differences of two steps are the equation error integrated over the
    span between them (`estimators.uncertainty`)."""
    n = out.shape[1]
    U = theta.shape[0]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, core.D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, max(U, 1)))
    for a in range(ks.shape[0]):
        k = ks[a]
        integral_residual(k * dt, k, hist, 0, sig, 0, pi, pf, theta, 0, x0, pv, delta, jac, work, 0)
        for j in range(n):
            out[a, j] = delta[j]
            for c in range(U):
                out_jac[a, j, c] = jac[j, c]
