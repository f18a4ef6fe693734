"""A windowed prediction-error fit of all unknowns over a delay grid: the offline reference.

What a user of MATLAB's ``delayest`` / ``procest`` would do with the data seen so far: every
``refit_every`` seconds, minimise the equation error of the model over a past window,

    theta_hat = argmin_theta  sum_k || x'(t_k) - f(t_k, theta) ||^2,   t_k in [t - window, t],

globally over a grid of the delays (the model is linear in every other unknown, so each grid
point is a linear least-squares problem), then locally by Gauss-Newton
(`scipy.optimize.least_squares`, trust-region reflective within the bounds) from the best grid
point. f and d f / d theta are `core.residual_and_jacobian` on the estimator's history buffer:
the model is the same code as the plant.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from delay_env import core
from delay_env.core import D_P_, packed_dim, residual_and_jacobian
from delay_env.jit import kernel

from ..base import register
from ._base import BaselineEstimator, check_positive, push_observation

__all__ = ["LeastSquares"]

_jit = kernel()

#: largest product grid over several delays (points per delay shrink to fit)
MAX_GRID = 2000


@_jit
def push_all(x, xd, hist, kstep, pi, pf):
    """Store one observation of every sub-env in its history."""
    for i in range(x.shape[0]):
        push_observation(hist, kstep, i, x[i], xd[i], pi, pf)


@_jit
def window_targets(hist, i, ks, q, measured, pi, pf, out):
    """x'(t_k) at the samples ks (K,): the stored measurement, or, without one, the centred
    least-squares slope of x over [t_k - q dt, t_k + q dt] (Savitzky-Golay, first derivative)."""
    M = packed_dim(pi, core.D_M)
    n = hist.shape[3]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    norm = 0.0
    for lag in range(1, q + 1):
        norm += 2.0 * lag * lag
    for a in range(ks.shape[0]):
        k = ks[a]
        for j in range(n):
            if measured or q == 0:
                out[a, j] = hist[k % M, i, core.H_XDR, j]
            else:
                acc = 0.0
                for lag in range(1, q + 1):
                    ahead = hist[(k + lag) % M, i, core.H_X, j]
                    acc += lag * (ahead - hist[(k - lag) % M, i, core.H_X, j])
                out[a, j] = acc / (dt * norm)


@_jit
def window_residuals(hist, i, sig, pi, pf, theta, ks, targets, r, Jr, work):
    """r (K n,) = Delta(t_k, theta) stacked over the samples, Jr (K n, U) = d r / d theta."""
    n = targets.shape[1]
    U = theta.shape[0]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, U))
    for a in range(ks.shape[0]):
        k = ks[a]
        # (32): Delta(t_k, theta) = x'(t_k) - f(t_k, theta)
        residual_and_jacobian(
            k * dt, k, hist, i, sig, pi, pf, theta, targets[a], pv, delta, jac, work
        )
        for j in range(n):
            r[a * n + j] = delta[j]
            for c in range(U):
                Jr[a * n + j, c] = jac[j, c]


@_jit
def grid_search(
    hist, i, sig, pi, pf, theta0, ks, targets, dcols, grids, sizes, lcols, low, high, work, best
):
    """The best point of the delay grid, each with its linear least-squares fit of the other
    unknowns; returns the sum of squares and writes the point into best (U,).

    dcols (D,) delay columns, grids (D, G) their grid values (sizes (D,) used), lcols (L,)
    linear columns. For fixed delays Delta(theta) = Delta_0 + D (theta_lin - theta0_lin)
    exactly, so the fit solves (D^T D) step = -D^T Delta_0, kept within the bounds."""
    n = targets.shape[1]
    U = theta0.shape[0]
    D = dcols.shape[0]
    L = lcols.shape[0]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, U))
    theta = theta0.copy()
    idx = np.zeros(max(D, 1), dtype=np.int64)
    A = np.empty((max(L, 1), max(L, 1)))
    b = np.empty(max(L, 1))
    step = np.empty(max(L, 1))
    best_sse = np.inf
    total = 1
    for d in range(D):
        total *= sizes[d]
    for combo in range(total):
        rem = combo
        for d in range(D):
            idx[d] = rem % sizes[d]
            rem //= sizes[d]
            theta[dcols[d]] = grids[d, idx[d]]
        for a in range(L):
            b[a] = 0.0
            for c in range(L):
                A[a, c] = 0.0
        c0 = 0.0
        for s in range(ks.shape[0]):
            k = ks[s]
            residual_and_jacobian(
                k * dt, k, hist, i, sig, pi, pf, theta, targets[s], pv, delta, jac, work
            )
            for j in range(n):
                c0 += delta[j] * delta[j]
                for a in range(L):
                    ja = jac[j, lcols[a]]
                    b[a] += ja * delta[j]
                    for c in range(L):
                        A[a, c] += ja * jac[j, lcols[c]]
        sse = c0
        if L > 0:
            tr = 0.0
            for a in range(L):
                tr += A[a, a]
            for a in range(L):
                A[a, a] += 1e-12 * tr + 1e-300
            # linear least squares: (D^T D) step = -D^T Delta_0
            sol = np.linalg.solve(A[:L, :L], -b[:L])
            for a in range(L):
                c = lcols[a]
                v = min(high[c], max(low[c], theta0[c] + sol[a]))
                step[a] = v - theta0[c]
            # sum of squares at the clipped step: c0 + 2 step^T b + step^T A step
            sse = c0
            for a in range(L):
                sse += 2.0 * step[a] * b[a]
                for c in range(L):
                    sse += step[a] * (A[a, c] - (1e-12 * tr + 1e-300 if a == c else 0.0)) * step[c]
        if sse < best_sse:
            best_sse = sse
            for c in range(U):
                best[c] = theta[c]
            for a in range(L):
                best[lcols[a]] = theta0[lcols[a]] + step[a]
    return best_sse


@register
class LeastSquares(BaselineEstimator):
    r"""Windowed prediction-error fit on a delay grid, refined by Gauss-Newton (offline reference).

    Description
    -----------
    Every ``refit_every`` seconds, on ``samples`` evenly spaced grid points t_k of the last
    ``window`` seconds,

    $$\hat\theta = \arg\min_{\theta \in [\min, \max]} \sum_k \| \dot x(t_k) - f(t_k, \theta) \|^2,
      \qquad f(t, \theta) = \sum_i A_i x(t - h_i) + B_i u(t - h_i) + \ldots \quad (17)$$

    i.e. the squared switching function (32) summed over the window. The unknown delays are
    searched on a grid over their [min, max] (``grid`` points each; with D delays the product
    grid is capped at 2000 points, ``grid`` shrinking to floor(2000^(1/D))); at every point
    the model is linear in the other unknowns (matrix entries, kernel weights) and those are
    solved exactly by linear least squares. With several delays the first fit searches their
    product grid; later fits, which start near an optimum, sweep each delay's grid twice with
    the others held (coordinate search: D * grid points instead of grid^D). From the best point
    `scipy.optimize.least_squares` (trust-region reflective, bounds, at most ``iterations``
    evaluations) refines all unknowns together with the exact Jacobian of the core (the
    delays' column is g = A x'(t - h) + B u'(t - h), eq. 35). Between refits the estimate is
    held; before the first one it is the guess.

    Without a measured x' the target is the centred Savitzky-Golay slope of x over
    +-``smoothing`` seconds (the fit is offline over the past, so the centred window is
    available; the last ``smoothing`` seconds are left out).

    Cost: one fit is (grid points + iterations) x samples evaluations of f; the per-step cost is
    a history push. It is a batch method: it does not track a delay varying faster than the
    window.

    Parameters
    ----------
    window : float
        Length of the fitted past, s. Default 10.
    refit_every : float
        Seconds between fits. Default 1.
    grid : int
        Grid points per unknown delay (>= 2). Default 41.
    samples : int
        Residual samples per fit (>= 1; fewer if the window holds fewer steps). Default 300.
    iterations : int
        Largest number of Gauss-Newton evaluations per fit (0: grid and linear fit only).
        Default 30.
    smoothing : float
        Half-width of the Savitzky-Golay derivative when x' is not measured, s. Default 0.02.

    Examples
    --------
    >>> import estimators
    >>> estimators.make("least_squares", window=5.0).get_params()["window"]
    5.0
    """

    name = "least_squares"

    def __init__(
        self,
        window: float = 10.0,
        refit_every: float = 1.0,
        grid: int = 41,
        samples: int = 300,
        iterations: int = 30,
        smoothing: float = 0.02,
    ):
        self.window = window
        self.refit_every = refit_every
        self.grid = grid
        self.samples = samples
        self.iterations = iterations
        self.smoothing = smoothing

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        yield {"refit_every": 0.2, "samples": 50}
        yield {"window": 0.3, "refit_every": 0.1, "grid": 5, "samples": 20, "iterations": 0}

    def _reset_impl(self, models, rng):
        check_positive(self.name, "window", self.window)
        check_positive(self.name, "refit_every", self.refit_every)
        check_positive(self.name, "grid", self.grid, integer=True)
        if self.grid < 2:
            raise ValueError(f"{self.name}: grid must be >= 2, got {self.grid!r}")
        check_positive(self.name, "samples", self.samples, integer=True)
        check_positive(self.name, "iterations", self.iterations, integer=True, allow_zero=True)
        check_positive(self.name, "smoothing", self.smoothing)
        sc = models[0]["scenario"]
        self._require_unknowns(self.name, sc)
        self._setup(models, extra_history=float(self.window) + 4 * float(self.smoothing))
        dt = self._dt
        delays = sc.delay_params()
        cols = {name: c for c, name in enumerate(sc.unknown_names)}
        dcols = [cols[u.name] for u in sc.unknowns if u.kind == "param" and u.name in delays]
        self._dcols = np.asarray(dcols, dtype=np.int64)
        self._lcols = np.asarray(
            [c for c in range(sc.action_size) if c not in dcols], dtype=np.int64
        )
        D = len(dcols)
        G = (
            int(self.grid)
            if D <= 1
            else max(2, min(int(self.grid), int(math.floor(MAX_GRID ** (1.0 / D)))))
        )
        self._grids = np.zeros((max(D, 1), G))
        for d, c in enumerate(dcols):
            self._grids[d] = np.linspace(self._low[c], self._high[c], G)
        self._sizes = np.full(max(D, 1), G, dtype=np.int64)[:D]
        G1 = int(self.grid)
        self._line_grids = np.zeros((max(D, 1), G1))
        for d, c in enumerate(dcols):
            self._line_grids[d] = np.linspace(self._low[c], self._high[c], G1)
        self._line_sizes = np.array([G1], dtype=np.int64)
        self._fitted = np.zeros(len(models), dtype=bool)
        self._refit_steps = max(1, int(round(float(self.refit_every) / dt)))
        self._window_steps = max(1, int(round(float(self.window) / dt)))
        self._q = 0 if self._measured_xdot else max(1, int(round(float(self.smoothing) / dt)))
        self._cost = np.full(len(models), np.nan)
        return self._theta.copy()

    def _update_impl(self, obs):
        x, xd = self._observed(obs)
        push_all(x, xd, self._hist, self._kstep, self._pi, self._pf)
        k_now = int(self._kstep[0])
        if k_now % self._refit_steps == 0:
            for i in range(self._theta.shape[0]):
                self._fit(i, k_now)
        return self._theta.copy()

    def _fit(self, i: int, k_now: int) -> None:
        q = self._q
        k_hi = k_now - q
        k_lo = max(1, q, k_now - self._window_steps)
        U = self._theta.shape[1]
        count = k_hi - k_lo + 1
        if count < 1 or count * self._hist.shape[3] < U:
            return
        K = min(int(self.samples), count)
        ks = np.unique(np.round(np.linspace(k_lo, k_hi, K)).astype(np.int64))
        n = self._hist.shape[3]
        targets = np.empty((ks.size, n))
        window_targets(self._hist, i, ks, q, self._measured_xdot, self._pi, self._pf, targets)
        best = self._theta[i].copy()
        D = self._dcols.size
        if D <= 1 or not self._fitted[i]:
            # the product grid over all delays
            sse = grid_search(
                self._hist,
                i,
                self._sigs[i],
                self._pi,
                self._pf,
                best.copy(),
                ks,
                targets,
                self._dcols,
                self._grids,
                self._sizes,
                self._lcols,
                self._low,
                self._high,
                self._work[i],
                best,
            )
        else:
            # later fits: two sweeps of one-delay grids, the others at the current estimate
            sse = np.inf
            for _ in range(2):
                for d in range(D):
                    sse = grid_search(
                        self._hist,
                        i,
                        self._sigs[i],
                        self._pi,
                        self._pf,
                        best.copy(),
                        ks,
                        targets,
                        self._dcols[d : d + 1],
                        self._line_grids[d : d + 1],
                        self._line_sizes,
                        self._lcols,
                        self._low,
                        self._high,
                        self._work[i],
                        best,
                    )
        self._fitted[i] = True
        if self.iterations > 0:
            best, sse = self._refine(i, ks, targets, best, sse)
        self._theta[i] = np.clip(best, self._low, self._high)
        self._cost[i] = sse

    def _refine(self, i, ks, targets, start, sse):
        from scipy.optimize import least_squares

        n = targets.shape[1]
        U = start.size
        r = np.empty(ks.size * n)
        Jr = np.empty((ks.size * n, U))
        cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def evaluate(theta):
            key = theta.tobytes()
            if key not in cache:
                window_residuals(
                    self._hist,
                    i,
                    self._sigs[i],
                    self._pi,
                    self._pf,
                    np.ascontiguousarray(theta, dtype=np.float64),
                    ks,
                    targets,
                    r,
                    Jr,
                    self._work[i],
                )
                cache.clear()
                cache[key] = (r.copy(), Jr.copy())
            return cache[key]

        span = self._high - self._low
        x0 = np.clip(start, self._low, self._high)
        result = least_squares(
            lambda th: evaluate(th)[0],
            x0,
            jac=lambda th: evaluate(th)[1],
            bounds=(self._low, self._high),
            x_scale=span,
            method="trf",
            max_nfev=int(self.iterations),
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
        )
        refined = 2.0 * float(result.cost)
        if np.isfinite(refined) and refined <= sse:
            return result.x, refined
        return start, sse

    @property
    def cost(self) -> np.ndarray:
        """The window's sum of squared residuals at the last fit, shape (N,)."""
        return self._cost.copy()
