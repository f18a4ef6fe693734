"""The compiled adaptive identifier of eqs. (12)-(13), shared by `adaptive_identifier` and
`multi_delay` (which runs it on a model with fictitious delays, eq. 14).

The unknowns theta enter the model linearly (matrix entries c * theta_c, kernel weights), so

    f(t, theta) = sum_i A_i(theta) x(t - h_i) + B_i(theta) u(t - h_i) + ...,
    J(t) = d f / d theta  (n, U),

both from `core.residual_and_jacobian` on the estimator's history of the observed x.

Two adaptation laws:

- ``GRADIENT``: (13) with constant gains, d theta_c/dt = Gamma_c J_c^T P Delta x.
- ``LEAST_SQUARES``: (13) with the time-varying gain matrix of recursive least squares on the
  swapped error. With phi' = G phi + J (n, U) and zeta' = G zeta + J theta_hat (n), the
  identifier's error obeys exactly Delta x + zeta = phi theta (series-parallel, f linear), so
  y = Delta x + zeta is a linear regression on phi; RLS with measurement weight dt,

      K = F phi^T (I / dt + phi F phi^T)^-1,  theta_hat += K (y - phi theta_hat),  F -= K phi F,

  the discrete form of d theta/dt = F phi^T (y - phi theta), dF/dt = -F phi^T phi F, remembers
  all past excitation (the gradient law forgets it).

Both discretise (12) and the filters the same way (trapezoidal on f and J, Euler on the G
term), so the swapping identity holds step by step.
"""

from __future__ import annotations

import numpy as np

from delay_env import core
from delay_env.core import D_P_, packed_dim, residual_and_jacobian
from delay_env.jit import kernel

from ._base import push_observation

__all__ = ["identifier_update", "model_rhs", "GRADIENT", "LEAST_SQUARES"]

_jit = kernel()
# the per-sub-env steps of `identifier_update`, inlined into its loop over the batch
_inline = kernel(inline="always")

GRADIENT, LEAST_SQUARES = 0, 1


@_jit
def model_rhs(t, k, hist, i, sig, pi, pf, theta, pv, zeros, f, J, work):
    """f(t_k, theta) (n,) and J = d f / d theta (n, U) on sub-env i's observed history."""
    n = f.shape[0]
    residual_and_jacobian(t, k, hist, i, sig, pi, pf, theta, zeros, pv, f, J, work)
    # with x' = 0 the residual is -f and its Jacobian -J
    for j in range(n):
        f[j] = -f[j]
        for c in range(J.shape[1]):
            J[j, c] = -J[j, c]


@_jit
def _project_groups(step, group, n_groups, F, law):
    """Remove from `step` its change of each group's sum: Euclidean for the gradient law, in
    the metric of F for least squares (step - F A^T (A F A^T)^-1 A step, A the group rows)."""
    U = step.shape[0]
    if law == GRADIENT:
        for g in range(n_groups):
            total = 0.0
            count = 0.0
            for c in range(U):
                if group[c] == g:
                    total += step[c]
                    count += 1.0
            for c in range(U):
                if group[c] == g:
                    step[c] -= total / count
        return
    AFA = np.zeros((n_groups, n_groups))
    As = np.zeros(n_groups)
    for c in range(U):
        if group[c] >= 0:
            As[group[c]] += step[c]
            for d in range(U):
                if group[d] >= 0:
                    AFA[group[c], group[d]] += F[c, d]
    lam = np.linalg.solve(AFA + 1e-300 * np.eye(n_groups), As)
    for c in range(U):
        acc = 0.0
        for d in range(U):
            if group[d] >= 0:
                acc += F[c, d] * lam[group[d]]
        step[c] -= acc


@_inline
def _advance_identifier(i, x, xhat, x_prev, f_prev, f, G, dt, dx_out):
    """Advance sub-env i's identifier state x_hat over one step and put Delta x = x - x_hat
    into dx_out[i]."""
    n = f.shape[0]
    # (12), trapezoidal on the grid, series-parallel (measured x in the delayed terms):
    # x_hat' = sum_i A_i x(t - h_i) + B_i u(t - h_i) - G (x - x_hat)
    for j in range(n):
        gdx = 0.0
        for col in range(n):
            gdx += G[j, col] * (x_prev[i, col] - xhat[i, col])
        xhat[i, j] += 0.5 * dt * (f_prev[i, j] + f[j]) - dt * gdx
    for j in range(n):
        dx_out[i, j] = x[i, j] - xhat[i, j]


@_inline
def _gradient_step(i, J, P, dx, gain, auto, scale, decay, group, n_groups, dt, Pdx, gscale, step):
    """The gradient law's step of sub-env i: fixed gains Gamma_c, or rate_c / s_c with s_c
    (scale[i, c]) a decaying peak of |J_c|^2, shared by the columns of a group."""
    n, U = J.shape
    for j in range(n):
        acc = 0.0
        for col in range(n):
            acc += P[j, col] * dx[i, col]
        Pdx[j] = acc
    for c in range(U):
        mag = 0.0
        for j in range(n):
            mag += J[j, c] * J[j, c]
        scale[i, c] = max(mag, scale[i, c] * decay)
    for g in range(n_groups):
        gscale[g] = 0.0
    for c in range(U):
        if group[c] >= 0:
            gscale[group[c]] = max(gscale[group[c]], scale[i, c])
    # (13): d theta_c/dt = Gamma_c J_c^T P Delta x  (F_i P Delta x x^T(t - h_i) entry-wise)
    for c in range(U):
        acc = 0.0
        for j in range(n):
            acc += J[j, c] * Pdx[j]
        if auto:
            s = gscale[group[c]] if group[c] >= 0 else scale[i, c]
            Gam = gain[c] / s if s > 0.0 else 0.0
        else:
            Gam = gain[c]
        step[c] = dt * Gam * acc


@_inline
def _advance_swapping_filters(i, J, J_prev, theta, G, phi, zeta, dt, Jbar, zeta_new):
    """Advance sub-env i's swapping filters phi (n, U) and zeta (n,) over one step (Euler on
    the G term, trapezoidal on J, as (12) is discretised)."""
    n, U = J.shape
    # phi' = G phi + J, zeta' = G zeta + J theta_hat
    for j in range(n):
        for c in range(U):
            Jbar[j, c] = 0.5 * (J_prev[i, j, c] + J[j, c])
    for j in range(n):
        zacc = 0.0
        for c in range(U):
            zacc += Jbar[j, c] * theta[i, c]
        gz = 0.0
        for col in range(n):
            gz += G[j, col] * zeta[i, col]
        zeta_new[j] = zeta[i, j] + dt * (gz + zacc)
    for j in range(n):
        zeta[i, j] = zeta_new[j]
    for c in range(U):
        for j in range(n):
            gp = 0.0
            for col in range(n):
                gp += G[j, col] * phi[i, col, c]
            Jbar[j, c] = phi[i, j, c] + dt * (gp + Jbar[j, c])
    for j in range(n):
        for c in range(U):
            phi[i, j, c] = Jbar[j, c]


@_inline
def _least_squares_step(i, dx, phi, zeta, theta, F, dt, eps, FphiT, S, K, step):
    """The recursive least-squares step of sub-env i on the swapped error (module docstring);
    leaves its gain K (U, n) and F phi^T (U, n) for `_update_covariance`."""
    n = eps.shape[0]
    U = step.shape[0]
    # eps = y - phi theta_hat,  y = Delta x + zeta
    for j in range(n):
        acc = dx[i, j] + zeta[i, j]
        for c in range(U):
            acc -= phi[i, j, c] * theta[i, c]
        eps[j] = acc
    # RLS with measurement weight dt: K = F phi^T (I/dt + phi F phi^T)^-1
    for c in range(U):
        for j in range(n):
            acc = 0.0
            for d in range(U):
                acc += F[i, c, d] * phi[i, j, d]
            FphiT[c, j] = acc
    for a in range(n):
        for b in range(n):
            acc = 0.0
            for c in range(U):
                acc += phi[i, a, c] * FphiT[c, b]
            S[a, b] = acc + (1.0 / dt if a == b else 0.0)
    Sinv = np.linalg.inv(S)
    for c in range(U):
        for j in range(n):
            acc = 0.0
            for col in range(n):
                acc += FphiT[c, col] * Sinv[col, j]
            K[c, j] = acc
    # theta_hat += K (y - phi theta_hat)
    for c in range(U):
        acc = 0.0
        for j in range(n):
            acc += K[c, j] * eps[j]
        step[c] = acc


@_inline
def _update_covariance(i, K, FphiT, F, F_cap, forget):
    """F <- (F - K phi F) / lambda for sub-env i, kept symmetric, its diagonal capped."""
    U, n = K.shape
    for c in range(U):
        for d in range(c, U):
            acc = F[i, c, d]
            for j in range(n):
                acc -= K[c, j] * FphiT[d, j]
            acc /= forget
            F[i, c, d] = acc
            F[i, d, c] = acc
    for c in range(U):
        if F[i, c, c] > F_cap[c]:
            r = F_cap[c] / F[i, c, c]
            for d in range(U):
                F[i, c, d] *= r
                F[i, d, c] *= r
            F[i, c, c] = F_cap[c]


@_inline
def _apply_step(i, x, f, J, step, low, high, theta, f_prev, J_prev, x_prev):
    """theta[i] += step projected onto [low, high]; f, J and x kept for the next step's
    trapezoid, f moved to the new theta."""
    n, U = J.shape
    for j in range(n):
        f_prev[i, j] = f[j]
        for c in range(U):
            J_prev[i, j, c] = J[j, c]
    for c in range(U):
        new = min(high[c], max(low[c], theta[i, c] + step[c]))
        # f is linear in theta: f(t_k, theta_k) = f(t_k, theta_k-1) + J (theta_k - theta_k-1)
        d = new - theta[i, c]
        if d != 0.0:
            for j in range(n):
                f_prev[i, j] += J[j, c] * d
        theta[i, c] = new
    for j in range(n):
        x_prev[i, j] = x[i, j]


@_jit
def identifier_update(
    x,
    xd,
    hist,
    kstep,
    sigs,
    pi,
    pf,
    law,
    theta,
    xhat,
    f_prev,
    J_prev,
    x_prev,
    G,
    P,
    gain,
    auto,
    scale,
    decay,
    phi,
    zeta,
    F,
    F_cap,
    forget,
    group,
    n_groups,
    project,
    low,
    high,
    work,
    dx_out,
):
    """One observation for every sub-env: push it, advance (12), adapt (13).

    x, xd : (N, n) observed x and x' (x' only serves the history's interpolation).
    law : GRADIENT or LEAST_SQUARES. theta : (N, U) estimates; xhat : (N, n) identifier state;
    f_prev : (N, n) f(t_k-1, theta_k-1); J_prev : (N, n, U); x_prev : (N, n) x(t_k-1);
    G, P : (n, n). Gradient law: gain (U,) Gamma (fixed) or the normalised rate, scale (N, U)
    a decaying peak of |J_c|^2. Least squares: phi (N, n, U), zeta (N, n), F (N, U, U), F_cap
    (U,) caps on diag F, forget = exp(-beta dt). group : (U,) -1, or the group of column c (the
    weights of one delay in eq. 14: they share one gain scale and, when `project`, keep their
    sum). dx_out : (N, n) gets Delta x = x - x_hat."""
    N, n = x.shape
    U = theta.shape[1]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, D_P_), 1))
    zeros = np.zeros(n)
    f = np.empty(n)
    J = np.empty((n, U))
    step = np.empty(U)
    gscale = np.zeros(max(n_groups, 1))
    Pdx = np.empty(n)
    Jbar = np.empty((n, U))
    S = np.empty((n, n))
    FphiT = np.empty((U, n))
    K = np.empty((U, n))
    eps = np.empty(n)
    for i in range(N):
        k, t = push_observation(hist, kstep, i, x[i], xd[i], pi, pf)
        model_rhs(t, k, hist, i, sigs[i], pi, pf, theta[i], pv, zeros, f, J, work[i])
        _advance_identifier(i, x, xhat, x_prev, f_prev, f, G, dt, dx_out)  # (12)
        if law == GRADIENT:
            _gradient_step(
                i, J, P, dx_out, gain, auto, scale, decay, group, n_groups, dt, Pdx, gscale, step
            )
        else:
            _advance_swapping_filters(i, J, J_prev, theta, G, phi, zeta, dt, Jbar, eps)
            _least_squares_step(i, dx_out, phi, zeta, theta, F, dt, eps, FphiT, S, K, step)
            _update_covariance(i, K, FphiT, F, F_cap, forget)
        # eq. (14) groups: the weights of one delay's fictitious terms keep their sum
        if project and n_groups > 0:
            _project_groups(step, group, n_groups, F[i], law)
        _apply_step(i, x, f, J, step, low, high, theta, f_prev, J_prev, x_prev)
