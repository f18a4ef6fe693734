"""Standard errors of a fitted estimate, as prediction-error methods give them.

The equation error is the switching function integrated over a short span of m samples,

    e_k(theta) = x(t_k) - x(t_k-m) - int_{t_k-m}^{t_k} f(xi, theta) dxi
               = Delta~(t_k, theta) - Delta~(t_k-m, theta),

Algorithm C's Delta~ of (55) taken between two instants (exact integrals of the data's
interpolants, so no derivative of noisy x is taken, and the jumps of a piecewise-constant input,
which the samples of (32) never see, are in it). For a model whose integrals do not factor
(kernels, time-varying coefficients or delays) it is the switching function (32) itself,
e_k = x'(t_k) - f(t_k, theta), with x' observed or from the data's centred smoothing fit.

Near the estimate theta^ the error is linear in the unknowns, e_k(theta) ~ r_k + S_k (theta -
theta^), with r_k the residual and S_k = d e_k / d theta (n, U) its sensitivity. The estimate
that makes the errors small over the samples k of the converged part is, to first order, the
least-squares solution weighted by the inverse covariance Sigma of the residuals; its covariance
is the sandwich

    A = sum_k S_k^T Sigma^-1 S_k,                  z_k = S_k^T Sigma^-1 r_k,
    B = sum_|l|<=L w_l sum_k z_k z_(k+l)^T,          w_l = 1 - |l| / (L + 1),
    Cov(theta^) = A^-1 B A^-1,     stderr_c = sqrt(Cov_cc),

A the sensitivity Gram matrix of the residual, B the Newey-West estimate of the scores'
variance. Neighbouring residuals are correlated: the spans of m samples overlap, and the noise
on x enters both x(t) and x(t - h), so B sums products up to the lag L = m + h_max / dt (at
least the Newey-West rule 4 (K / 100)^(2/9)) with Bartlett weights. With independent residuals
B = A and Cov = A^-1, the textbook formula. Sigma = sum_k r_k r_k^T / (K - U).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from delay_env.recorded import RecordedEpisode, episode_trajectory
from delay_env.scenario_types import Scenario

from . import _sliding_kernels as kern

__all__ = ["StandardErrors", "integrable", "standard_errors"]


class StandardErrors:
    """Result of `standard_errors`.

    Attributes
    ----------
    stderr : ndarray, shape (U,)
        Standard error of each unknown (inf where the data do not determine it).
    covariance : ndarray, shape (U, U)
    residual_std : ndarray, shape (n,)
        RMS of the residual over the samples used.
    samples : int
        Samples used.
    lag : int
        L, the longest lag of the score products summed.
    form : str
        ``"integral"`` or ``"derivative"``: the equation error used (module docstring).
    """

    def __init__(self, stderr, covariance, residual_std, samples, lag, form):
        self.stderr = stderr
        self.covariance = covariance
        self.residual_std = residual_std
        self.samples = samples
        self.lag = lag
        self.form = form


def integrable(sc: Scenario) -> bool:
    """Whether the model's equation error integrates exactly (Algorithm C's form): no kernels,
    no time-varying coefficient or delay."""
    return not sc.kernels and not any(p.is_time_varying for p in sc.params)


def _bartlett(z: np.ndarray, lag: int) -> np.ndarray:
    """sum_|l|<=L w_l sum_k z_k z_(k+l)^T for scores z (K, U), Bartlett weights."""
    B = z.T @ z
    for ell in range(1, min(lag, z.shape[0] - 1) + 1):
        c = z[:-ell].T @ z[ell:]
        B += (1.0 - ell / (lag + 1.0)) * (c + c.T)
    return B


def _errors(ep: RecordedEpisode, theta: np.ndarray, steps: np.ndarray, span: int, form: str):
    """(r (K, n), S (K, n, U)) of the episode's samples `steps` at theta."""
    trajectory = episode_trajectory(ep, theta)
    if form == "derivative":
        f, jac = trajectory.rhs(theta, steps)
        return ep.xdot_estimate[steps] - f, -jac  # (32) and d Delta / d theta
    steps = steps[steps >= span]
    both = np.concatenate([steps, steps - span]).astype(np.int64)
    n, U = ep.scenario.states, theta.size
    value = np.empty((both.size, n))
    jac = np.empty((both.size, n, U))
    lk = trajectory.lookup
    p = ep.scenario.inputs
    work = np.zeros(8 * (n + p) + 16)
    kern.integral_residuals_along(
        both, lk.hist, lk.sig, lk.pi, lk.pf, theta, np.ascontiguousarray(ep.x[0]), value, jac, work
    )
    K = steps.size
    # (55) between t_k - m and t_k: the equation error integrated over the span
    return value[:K] - value[K:], jac[:K] - jac[K:]


def standard_errors(
    parts: Sequence[tuple[RecordedEpisode, np.ndarray]],
    theta: np.ndarray,
    *,
    span: int = 2,
) -> StandardErrors:
    """Standard errors of `theta` (U,) from the samples `parts`: (episode, grid steps (K,)).

    Parameters
    ----------
    parts : sequence of (RecordedEpisode, ndarray of int)
        The converged part of each episode: its steps k.
    theta : ndarray, shape (U,)
    span : int
        m, the samples each equation error integrates over (at least 1); the derivative form
        takes its window as the differentiator's.
    """
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    U = theta.size
    if not parts:
        raise ValueError("no samples to take standard errors over")
    sc = parts[0][0].scenario
    form = "integral" if integrable(sc) else "derivative"
    span = max(1, int(span))
    residuals, sensitivities = [], []
    for ep, steps in parts:
        r, S = _errors(ep, theta, np.asarray(steps, dtype=np.int64), span, form)
        if r.shape[0]:
            residuals.append(r)
            sensitivities.append(S)
    if not residuals:
        raise ValueError("no samples to take standard errors over")
    K = sum(r.shape[0] for r in residuals)
    n = residuals[0].shape[1]
    r_all = np.concatenate(residuals)
    sigma = (r_all.T @ r_all) / max(K - U, 1)
    scale = np.trace(sigma) / n if n else 0.0
    sigma = sigma + (1e-12 * scale + 1e-300) * np.eye(n)
    sigma_inv = np.linalg.inv(sigma)
    lag = max(
        span + int(math.ceil(sc.h_max / sc.dt)), int(math.floor(4.0 * (K / 100.0) ** (2.0 / 9.0)))
    )
    A = np.zeros((U, U))
    B = np.zeros((U, U))
    for r, S in zip(residuals, sensitivities, strict=True):
        A += np.einsum("kni,nm,kmj->ij", S, sigma_inv, S)
        z = np.einsum("kni,nm,km->ki", S, sigma_inv, r)
        B += _bartlett(z, lag)
    try:
        if not np.all(np.isfinite(A)) or np.linalg.cond(A) > 1e14:
            raise np.linalg.LinAlgError
        A_inv = np.linalg.inv(A)
        cov = A_inv @ B @ A_inv
        stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        cov = np.full((U, U), np.inf)
        stderr = np.full(U, np.inf)
    residual_std = np.sqrt(np.mean(r_all**2, axis=0))
    return StandardErrors(stderr, cov, residual_std, K, lag, form)
