"""An input delay from the peak of the cross-correlation of u with the delayed input v.

The classical signal-processing estimator (Knapp and Carter's generalised cross-correlation
without a pre-filter): h is where the correlation of v(t) = u(t - h) with u(t - tau) peaks.
v is reconstructed from the plant's observation as in `gradient` (``_structure.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from delay_env import core
from delay_env.core import D_P_, input_value, packed_dim, residual_and_jacobian
from delay_env.jit import kernel

from ..base import register
from ._base import BaselineEstimator, check_positive, push_observation
from ._structure import input_delay_structure

__all__ = ["CrossCorrelation"]

_jit = kernel()


@_jit
def correlation_update(
    x,
    xd,
    u_obs,
    hist,
    kstep,
    sigs,
    pi,
    pf,
    theta,
    Bpinv,
    uring,
    lag0,
    S_lag,
    S_v,
    decay,
    warm,
    low,
    high,
    work,
    rho_out,
):
    """One observation for every sub-env: push it, update the correlation sums, re-read the peak.

    u_obs : (N, p) observed u(t_k); uring : (N, L, p) u at the last L grid points (index
    k mod L); lag0 : first lag of the grid (tau_j = (lag0 + j) dt); S_lag : (N, G, p, 3) the
    forgetting sums of u(t - tau_j) v, u(t - tau_j), u(t - tau_j)^2; S_v : (N, p + 1, 2) those
    of v and v^2 per channel, and the total weight in S_v[:, p, 0]; rho_out : (N, G)."""
    N, n = x.shape
    p = Bpinv.shape[0]
    L = uring.shape[1]
    G = S_lag.shape[1]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, 1))
    uh = np.empty(p)
    duh = np.empty(p)
    v = np.empty(p)
    for i in range(N):
        k, t = push_observation(hist, kstep, i, x[i], xd[i], pi, pf)
        for m in range(p):
            uring[i, k % L, m] = u_obs[i, m]
        residual_and_jacobian(
            t, k, hist, i, sigs[i], pi, pf, theta[i], xd[i], pv, delta, jac, work[i]
        )
        s = t - theta[i, 0]
        input_value(sigs[i], s, s + 1.0, pi, pf, uh, duh)
        # (32): v(t) = u(t - h) = u(t - h_hat) + B_h^+ Delta(t, h_hat)
        for m in range(p):
            acc = uh[m]
            for j in range(n):
                acc += Bpinv[m, j] * delta[j]
            v[m] = acc
        # forgetting sums: S <- lambda S + (new sample)
        S_v[i, p, 0] = decay * S_v[i, p, 0] + 1.0
        for m in range(p):
            S_v[i, m, 0] = decay * S_v[i, m, 0] + v[m]
            S_v[i, m, 1] = decay * S_v[i, m, 1] + v[m] * v[m]
        for j in range(G):
            idx = (k - lag0 - j) % L
            for m in range(p):
                ul = uring[i, idx, m]
                S_lag[i, j, m, 0] = decay * S_lag[i, j, m, 0] + ul * v[m]
                S_lag[i, j, m, 1] = decay * S_lag[i, j, m, 1] + ul
                S_lag[i, j, m, 2] = decay * S_lag[i, j, m, 2] + ul * ul
        W = S_v[i, p, 0]
        if W < warm:
            continue
        # rho(tau_j) = cov(v, u(. - tau_j)) / sqrt(var v var u(. - tau_j))   (Pearson)
        var_v = 0.0
        for m in range(p):
            mv = S_v[i, m, 0] / W
            var_v += S_v[i, m, 1] / W - mv * mv
        best = -1
        best_rho = -2.0
        for j in range(G):
            cov = 0.0
            var_u = 0.0
            for m in range(p):
                mu = S_lag[i, j, m, 1] / W
                cov += S_lag[i, j, m, 0] / W - mu * S_v[i, m, 0] / W
                var_u += S_lag[i, j, m, 2] / W - mu * mu
            den = var_u * var_v
            r = cov / math.sqrt(den) if den > 0.0 else 0.0
            rho_out[i, j] = r
            if r > best_rho:
                best_rho = r
                best = j
        if best < 0 or best_rho <= 0.0:
            continue
        # sub-sample peak: the vertex of the parabola through the three points around it
        shift = 0.0
        if 0 < best < G - 1:
            r0 = rho_out[i, best - 1]
            r1 = rho_out[i, best]
            r2 = rho_out[i, best + 1]
            curv = r0 - 2.0 * r1 + r2
            if curv < 0.0:
                shift = 0.5 * (r0 - r2) / curv
                shift = max(-0.5, min(0.5, shift))
        h = (lag0 + best + shift) * dt
        theta[i, 0] = min(high[0], max(low[0], h))


@register
class CrossCorrelation(BaselineEstimator):
    r"""Input delay from the peak of the normalised cross-correlation of u and v = u(t - h).

    Description
    -----------
    With v(t) = u(t - h) reconstructed from the observation (v = u(t - h_hat) + B_h^+ Delta,
    eq. 32, for a plant x' = (known terms) + B_h u(t - h); ``_structure.py``), the estimate is

    $$\hat h(t) = \arg\max_{\tau \in [\min, \max]} \rho_t(\tau), \qquad
      \rho_t(\tau) = \frac{\mathrm{cov}_t(v, u(\cdot - \tau))}
      {\sqrt{\mathrm{var}_t(v)\, \mathrm{var}_t(u(\cdot - \tau))}}$$

    the Pearson correlation over an exponentially weighted past (time constant ``window``),
    on the lags tau_j = j dt of the env's grid, refined below the sample by the vertex of the
    parabola through the peak and its two neighbours. rho = 1 exactly at tau = h for a
    noise-free v, whatever the input's spectrum; a smooth input gives a broad peak (its width is
    about one over the input's bandwidth) whose top is still at h. Unlike `gradient` it also
    works with a piecewise-constant input (u' = 0 between jumps) and it is global over
    [min, max]; it is the cost of one multiply-add per lag and step (G = (max - min) / dt lags).

    The sums are updated at every step, O(G p); the estimate holds its guess until the
    accumulated weight reaches ``warmup`` seconds of data.

    Parameters
    ----------
    window : float
        Time constant of the exponential forgetting of the correlation sums, s. Default 10.
    warmup : float
        Seconds of data before the first estimate replaces the guess, s. Default 1.

    Examples
    --------
    >>> import estimators
    >>> estimators.make("cross_correlation", window=5.0)
    CrossCorrelation(window=5.0, warmup=1.0)
    """

    name = "cross_correlation"

    def __init__(self, window: float = 10.0, warmup: float = 1.0):
        self.window = window
        self.warmup = warmup

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        yield {}
        yield {"window": 2.0, "warmup": 0.1}

    def _reset_impl(self, models, rng):
        check_positive(self.name, "window", self.window)
        check_positive(self.name, "warmup", self.warmup, allow_zero=True)
        sc = models[0]["scenario"]
        self._require_unknowns(self.name, sc)
        self._Bpinv = np.ascontiguousarray(input_delay_structure(self.name, sc))
        self._setup(models)
        dt, N, p = self._dt, len(models), sc.inputs
        lo, hi = float(self._low[0]), float(self._high[0])
        self._lag0 = lag0 = int(math.ceil(lo / dt - 1e-9))
        last = int(math.floor(hi / dt + 1e-9))
        G = max(last - lag0 + 1, 1)
        L = lag0 + G + 1
        self._uring = np.zeros((N, L, p))
        past = -dt * np.arange(L)
        for i, m in enumerate(models):
            values = np.asarray(m["input"].value(past)).reshape(L, p)
            # u(-l dt) at ring index (-l) mod L
            self._uring[i, (-np.arange(L)) % L] = values
        self._S_lag = np.zeros((N, G, p, 3))
        self._S_v = np.zeros((N, p + 1, 2))
        self._decay = math.exp(-dt / float(self.window))
        # accumulated weight after T seconds: (1 - decay^(T/dt)) / (1 - decay)
        steps = float(self.warmup) / dt
        self._warm = (1.0 - self._decay**steps) / (1.0 - self._decay) if steps > 0 else 0.0
        self._rho = np.zeros((N, G))
        return self._theta.copy()

    def _update_impl(self, obs):
        x, xd = self._observed(obs)
        u = np.ascontiguousarray(obs["u"])
        correlation_update(
            x,
            xd,
            u,
            self._hist,
            self._kstep,
            self._sigs,
            self._pi,
            self._pf,
            self._theta,
            self._Bpinv,
            self._uring,
            self._lag0,
            self._S_lag,
            self._S_v,
            self._decay,
            self._warm,
            self._low,
            self._high,
            self._work,
            self._rho,
        )
        return self._theta.copy()

    @property
    def lags(self) -> np.ndarray:
        """The lags tau_j of the correlation, s, shape (G,)."""
        return (self._lag0 + np.arange(self._rho.shape[1])) * self._dt

    @property
    def correlation(self) -> np.ndarray:
        """rho(tau_j) at the last observation, shape (N, G)."""
        return self._rho.copy()
