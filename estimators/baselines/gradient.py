"""The normalised-gradient delay estimator of the paper's reference [7], eqs. (15)-(16).

Drakunov et al. (2006), section 1.4: a single delay between a known signal u(t) and its delayed
copy v(t) = u(t - h), both known, with 0 < alpha <= |u'(t)| <= beta:

    dh/dt = -P u'(t - h_hat) [u(t - h) - u(t - h_hat)] / (1 + P u'(t - h_hat)^2)     (15)
    dP/dt = -P^2 u'(t - h_hat)^2 / (1 + P u'(t - h_hat)^2),  P(0) = P_0 > 0            (16)

In a plant, v comes from the model (``_structure.py``): v(t) - u(t - h_hat) = B_h^+ Delta.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from delay_env import core
from delay_env.core import D_P_, input_value, packed_dim, residual_and_jacobian
from delay_env.jit import kernel

from ..base import NotApplicable, register
from ._base import BaselineEstimator, check_positive, push_observation
from ._structure import input_delay_structure

__all__ = ["GradientDelay"]

_jit = kernel()

#: P never exceeds this multiple of P_0 (forgetting while u' = 0 would wind it up)
P_CAP = 1e6


@_jit
def gradient_update(
    x,
    xd,
    hist,
    kstep,
    sigs,
    pi,
    pf,
    theta,
    P,
    P_max,
    Bpinv,
    gain,
    forgetting,
    low,
    high,
    work,
    err_out,
):
    """One observation for every sub-env: push it, then one Euler step of (15)-(16).

    x, xd : (N, n) observed x and x'; theta : (N, 1) delay estimates (updated in place);
    P : (N,) adaptation gains (updated); P_max : (N,) their caps; Bpinv : (p, n) = B_h^+;
    err_out : (N,) gets |v(t) - u(t - h_hat)|."""
    N, n = x.shape
    p = Bpinv.shape[0]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(packed_dim(pi, D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, 1))
    u = np.empty(p)
    du = np.empty(p)
    for i in range(N):
        k, t = push_observation(hist, kstep, i, x[i], xd[i], pi, pf)
        residual_and_jacobian(
            t, k, hist, i, sigs[i], pi, pf, theta[i], xd[i], pv, delta, jac, work[i]
        )
        h = theta[i, 0]
        s = t - h
        input_value(sigs[i], s, s + 1.0, pi, pf, u, du)
        # (32): e = v(t) - u(t - h_hat) = B_h^+ Delta(t, h_hat)
        phi_e = 0.0
        phi2 = 0.0
        e2 = 0.0
        for m in range(p):
            e = 0.0
            for j in range(n):
                e += Bpinv[m, j] * delta[j]
            phi_e += du[m] * e
            phi2 += du[m] * du[m]
            e2 += e * e
        err_out[i] = np.sqrt(e2)
        Pi = P[i]
        denom = 1.0 + Pi * phi2
        # (15): dh/dt = -gamma P u'(t - h)^T [u(t - h) - u(t - h_hat)] / (1 + P |u'(t - h)|^2)
        hdot = -gain * Pi * phi_e / denom
        # (16), with forgetting: dP/dt = gamma [lambda P - P^2 |u'|^2 / (1 + P |u'|^2)]
        Pdot = gain * (forgetting * Pi - Pi * Pi * phi2 / denom)
        theta[i, 0] = min(high[0], max(low[0], h + dt * hdot))
        P[i] = min(P_max[i], max(1e-300, Pi + dt * Pdot))


@register
class GradientDelay(BaselineEstimator):
    r"""Normalised-gradient single-delay estimator of ref. [7] (eqs. 15-16), for an input delay.

    Description
    -----------
    The estimate follows a continuous-time recursive least-squares law on the delay:

    $$\dot{\hat h} = -\gamma \frac{P\, \dot u(t-\hat h)^T [v(t) - u(t-\hat h)]}
      {1 + P |\dot u(t-\hat h)|^2} \quad (15), \qquad
      \dot P = \gamma \Big[\lambda P - \frac{P^2 |\dot u(t-\hat h)|^2}{1 + P|\dot u(t-\hat h)|^2}
      \Big] \quad (16)$$

    where v(t) = u(t - h) is reconstructed from the observation as
    v = u(t - h_hat) + B_h^+ Delta(t, h_hat) for a plant x' = (known terms) + B_h u(t - h)
    (``_structure.py`` says exactly which scenarios qualify; any other raises `NotApplicable`
    at reset). Both laws are integrated by explicit Euler at the env's dt, h_hat is kept in its
    [min, max] and P in (0, 1e6 P_0].

    Two readings of the printed equations, both stated here:

    - (15)-(16) as printed equate d/dt of a time with a time, so a rate gamma (1/s) is implicit;
      ``gain`` makes it explicit (gamma = 1/s is the printed law).
    - (16) is printed with a plus sign, which makes P grow like e^t; it is the continuous form of
      the recursive least-squares update P <- P - P^2 phi^2 / (1 + P phi^2), so it is used with
      the minus sign, plus exponential forgetting lambda so that P does not vanish and a varying
      delay stays tracked (lambda = 0: pure least squares, the rate decays like 1/t). At the
      forgetting equilibrium the delay error decays at about gamma * lambda per second.

    The scheme needs a differentiable input with u' not identically zero (ref. [7] asks for
    0 < alpha <= |u'|): an input that is piecewise constant has u' = 0 almost everywhere and is
    refused. It is local: it converges when |h_hat(0) - h| is well below the input's shortest
    half-period.

    Parameters
    ----------
    gain : float
        gamma, the rate of (15)-(16), 1/s. Default 2.
    forgetting : float
        lambda of (16), the forgetting rate, 1/s (>= 0). Default 1.
    p0 : float, optional
        P(0) > 0, in s^2 per (unit of u)^2. None: 100 / mean |u'(t)|^2 over the episode, from the
        known input (the normalised gain P |u'|^2 / (1 + P |u'|^2) starts near 1).

    Examples
    --------
    >>> import estimators
    >>> est = estimators.make("gradient", gain=2.0)
    >>> est.get_params()
    {'gain': 2.0, 'forgetting': 1.0, 'p0': None}
    """

    name = "gradient"

    def __init__(self, gain: float = 2.0, forgetting: float = 1.0, p0: float | None = None):
        self.gain = gain
        self.forgetting = forgetting
        self.p0 = p0

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        yield {}
        yield {"gain": 5.0, "forgetting": 0.0, "p0": 10.0}

    def _reset_impl(self, models, rng):
        check_positive(self.name, "gain", self.gain)
        check_positive(self.name, "forgetting", self.forgetting, allow_zero=True)
        if self.p0 is not None:
            check_positive(self.name, "p0", self.p0)
        sc = models[0]["scenario"]
        self._require_unknowns(self.name, sc)
        self._Bpinv = np.ascontiguousarray(input_delay_structure(self.name, sc))
        span = np.linspace(0.0, float(models[0]["duration"]), 4001)
        power = []
        for m in models:
            du = np.asarray(m["input"].derivative(span)).reshape(span.size, -1)
            power.append(float(np.mean(np.sum(du * du, axis=1))))
        if min(power) <= 0.0:
            raise NotApplicable(
                f"{self.name}: needs a differentiable input with u' != 0 (ref. [7]: "
                "0 < alpha <= |u'|); this input's derivative is zero almost everywhere"
            )
        self._setup(models)
        N = len(models)
        if self.p0 is None:
            self._P = np.array([100.0 / pw for pw in power])
        else:
            self._P = np.full(N, float(self.p0))
        self._P_max = P_CAP * self._P
        self._err = np.full(N, np.nan)
        return self._theta.copy()

    def _update_impl(self, obs):
        x, xd = self._observed(obs)
        gradient_update(
            x,
            xd,
            self._hist,
            self._kstep,
            self._sigs,
            self._pi,
            self._pf,
            self._theta,
            self._P,
            self._P_max,
            self._Bpinv,
            float(self.gain),
            float(self.forgetting),
            self._low,
            self._high,
            self._work,
            self._err,
        )
        return self._theta.copy()

    @property
    def prediction_error(self) -> np.ndarray:
        """|v(t) - u(t - h_hat)| at the last observation, shape (N,)."""
        return self._err.copy()
