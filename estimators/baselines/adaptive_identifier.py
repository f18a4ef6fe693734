"""The adaptive identifier of the paper's reference [38] (eqs. 11-13), for unknown matrix entries
with known delays.

Drakunov et al. (2006), section 1.3: for the model (11), x' = sum_i A_i x(t - h_i) + B_i u(t - h_i)
with unknown A_i, B_i and known h_i, the identifier

    x_hat'(t) = sum_i A_hat_i(t) x(t - h_i) + B_hat_i(t) u(t - h_i) - G Delta x(t)      (12)
    A_hat_i' = F_i P Delta x(t) x^T(t - h_i),  B_hat_i' = Phi_i P Delta x(t) u^T(t - h_i)  (13)

with Delta x = x - x_hat, G Hurwitz and G^T P + P G = -Q.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from delay_env.scenario_types import Scenario

from ..base import NotApplicable, register
from ._base import BaselineEstimator, check_positive
from ._identifier import GRADIENT, LEAST_SQUARES, identifier_update, model_rhs

__all__ = ["AdaptiveIdentifier"]

_LAWS = {"gradient": GRADIENT, "least_squares": LEAST_SQUARES}


def _square(name: str, label: str, value, n: int) -> np.ndarray:
    """A scalar s as s I, or an (n, n) matrix, checked finite."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        check_positive(name, label, float(arr))
        return float(arr) * np.eye(n)
    if arr.shape != (n, n) or not np.isfinite(arr).all():
        raise ValueError(f"{name}: {label} must be a number or an {n}x{n} matrix, got {value!r}")
    return arr.copy()


class IdentifierBase(BaselineEstimator):
    """Machinery of (12)-(13) on a model linear in its unknowns (see `AdaptiveIdentifier`)."""

    def _model(self, sc: Scenario, models: list[dict]):
        """What the identifier runs on: (model scenario, group (U',) of each model unknown or
        -1, number of groups, whether groups keep their sum, initial unknowns (N, U'), their
        lower and upper bounds (U',))."""
        raise NotImplementedError

    def _readout(self, theta: np.ndarray) -> np.ndarray:
        """The action (N, U) from the identifier's unknowns."""
        return theta.copy()

    def _start(
        self,
        models,
        model_sc: Scenario,
        group: np.ndarray,
        n_groups: int,
        project: bool,
        theta0: np.ndarray,
        low: np.ndarray,
        high: np.ndarray,
    ) -> None:
        n = model_sc.states
        G = self.G
        G = -float(G) * np.eye(n) if np.ndim(G) == 0 else _square(self.name, "G", G, n)
        if np.ndim(self.G) == 0:
            check_positive(self.name, "G", self.G)
        if np.max(np.linalg.eigvals(G).real) >= 0.0:
            raise ValueError(f"{self.name}: G must be Hurwitz (eigenvalues with real part < 0)")
        Q = _square(self.name, "Q", self.Q, n)
        if not np.allclose(Q, Q.T) or np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))) <= 0.0:
            raise ValueError(f"{self.name}: Q must be symmetric positive definite")
        from scipy.linalg import solve_continuous_lyapunov

        # G^T P + P G = -Q
        P = solve_continuous_lyapunov(G.T, -Q)
        P = 0.5 * (P + P.T)
        U = model_sc.action_size
        if self.gain is None:
            rate = self.rate
            check_positive(self.name, "rate", rate)
            # quasi-steady Delta x = -G^-1 J theta_err: the rate of (13) is Gamma |J|^2 ||P G^-1||
            kappa = 1.0 / np.linalg.norm(P @ np.linalg.inv(G), 2)
            self._gain = np.full(U, float(rate) * kappa)
            self._auto = True
        else:
            g = np.atleast_1d(np.asarray(self.gain, dtype=np.float64))
            if g.size not in (1, U) or not np.isfinite(g).all() or (g < 0).any():
                raise ValueError(
                    f"{self.name}: gain must be one value or {U} values >= 0, got {self.gain!r}"
                )
            self._gain = np.broadcast_to(g, (U,)).copy()
            self._auto = False
        if self.law not in _LAWS:
            raise ValueError(f"{self.name}: law must be one of {sorted(_LAWS)}, got {self.law!r}")
        check_positive(self.name, "forgetting", self.forgetting, allow_zero=True)
        check_positive(self.name, "prior", self.prior)
        if self.scale_memory is not None:
            check_positive(self.name, "scale_memory", self.scale_memory)
        memory = self.scale_memory or max(1.0, model_sc.h_max)
        self._G, self._P = np.ascontiguousarray(G), np.ascontiguousarray(P)
        self._decay = math.exp(-self._dt / memory)
        self._group = np.asarray(group, dtype=np.int64)
        self._n_groups = int(n_groups)
        self._project = bool(project)
        self._id_low, self._id_high = low, high
        N = len(models)
        self._id_theta = np.ascontiguousarray(theta0, dtype=np.float64).reshape(N, U)
        self._scale = np.zeros((N, U))
        self._law = _LAWS[self.law]
        # least squares: F(0) = prior * diag((max - min)^2), the cap of diag F
        F0 = float(self.prior) * (high - low) ** 2
        self._F_cap = F0.copy()
        self._F = np.repeat(np.diag(F0)[None], N, axis=0)
        self._phi = np.zeros((N, n, U))
        self._zeta = np.zeros((N, n))
        self._J_prev = np.zeros((N, n, U))
        self._forget = math.exp(-float(self.forgetting) * self._dt)
        self._xhat = np.array([m["initial"].x0 for m in models], dtype=np.float64).reshape(N, n)
        self._xlast = self._xhat.copy()
        self._f_prev = np.zeros((N, n))
        self._dx = np.zeros((N, n))
        pv = np.empty(max(len(model_sc.params), 1))
        for i in range(N):
            model_rhs(
                0.0,
                0,
                self._hist,
                i,
                self._sigs[i],
                self._pi,
                self._pf,
                self._id_theta[i],
                pv,
                np.zeros(n),
                self._f_prev[i],
                self._J_prev[i],
                self._work[i],
            )

    def _reset_impl(self, models, rng):
        sc: Scenario = models[0]["scenario"]
        self._require_unknowns(self.name, sc)
        model_sc, group, n_groups, project, theta0, low, high = self._model(sc, models)
        self._setup(models, model_sc)
        self._start(models, model_sc, group, n_groups, project, theta0, low, high)
        self._theta = self._readout(self._id_theta)
        return self._theta.copy()

    def _update_impl(self, obs):
        x, xd = self._observed(obs)
        identifier_update(
            x,
            xd,
            self._hist,
            self._kstep,
            self._sigs,
            self._pi,
            self._pf,
            self._law,
            self._id_theta,
            self._xhat,
            self._f_prev,
            self._J_prev,
            self._xlast,
            self._G,
            self._P,
            self._gain,
            self._auto,
            self._scale,
            self._decay,
            self._phi,
            self._zeta,
            self._F,
            self._F_cap,
            self._forget,
            self._group,
            self._n_groups,
            self._project,
            self._id_low,
            self._id_high,
            self._work,
            self._dx,
        )
        self._theta = self._readout(self._id_theta)
        return self._theta.copy()

    @property
    def state_error(self) -> np.ndarray:
        """Delta x = x - x_hat at the last observation, shape (N, n)."""
        return self._dx.copy()


@register
class AdaptiveIdentifier(IdentifierBase):
    r"""Adaptive identifier of ref. [38] (eqs. 12-13) for unknown matrix entries, known delays.

    Description
    -----------
    The unknowns theta are parameters that enter the matrices A_i, B_i (or kernel weights):
    f(t, theta) is linear in them, with J(t) = d f / d theta (n x U) from the shared core. The
    matrix law (13) restricted to that structure (F_i acting entry-wise) is

    $$\dot{\hat x} = f(t, \hat\theta) - G\,\Delta x \quad (12), \qquad
      \dot{\hat\theta}_c = \Gamma_c\, J_c(t)^T P\, \Delta x \quad (13), \qquad
      G^T P + P G = -Q$$

    with Delta x = x - x_hat. The delayed terms use the measured x(t - h_i) (the series-parallel
    identifier: the Lyapunov argument of [38], V = Delta x^T P Delta x + theta_err^T Gamma^-1
    theta_err, V' = -Delta x^T Q Delta x, needs it; the paper's (12) prints x_hat(t - h_i),
    which coincides as Delta x -> 0). (12) is integrated by the trapezoidal rule on the
    observation grid, (13) by Euler; estimates are kept in their [min, max].

    Gains (``law="gradient"``, the paper's 13): ``gain`` fixes Gamma_c. Left at None,
    Gamma_c = rate / (s_c ||P G^-1||), with s_c(t) a slowly decaying peak of |J_c(t)|^2: in
    the quasi-steady regime Delta x = -G^-1 J theta_err, so no estimate error decays faster
    than ``rate`` per second whatever the units.

    ``law="least_squares"``: (13) with the time-varying gain matrix of recursive least squares
    on the swapped error (``_identifier.py``): y = Delta x + zeta = phi theta with the filtered
    regressor phi' = G phi + J, F(0) = ``prior`` diag((max - min)^2), exponential
    ``forgetting``. It remembers all past excitation and converges much faster.

    Needs no x'. Unknown delays raise `NotApplicable` (use `multi_delay`, the sliding-mode
    algorithms or `least_squares`).

    Parameters
    ----------
    G : float or (n, n) array
        The Hurwitz observer matrix of (12), 1/s. A number g > 0 stands for G = -g I.
        Default 10.
    Q : float or (n, n) array
        The positive definite right-hand side of the Lyapunov equation (dimensionless); a
        number q stands for q I. Default 1.
    gain : float or sequence of float, optional
        Gamma_c of (13), one value or one per unknown, in (unit of theta)^2 per (unit of x)^2
        per second. None: normalised (``rate``).
    rate : float
        With ``gain=None``: the largest decay rate of an estimate error, 1/s. Default 3. Keep
        it well below the observer rate (G's eigenvalues).
    scale_memory : float, optional
        Seconds over which the sensitivity scale s_c decays. None: max(1, h_max).
    law : {"gradient", "least_squares"}
        Constant gains (the paper's 13) or the least-squares gain matrix. Default "gradient".
    forgetting : float
        Forgetting rate of the least-squares gain, 1/s (>= 0). Default 0.
    prior : float
        F(0) / (max - min)^2 of the least-squares gain, per (unit of x)^2 per second: the
        larger, the less the guess weighs against the data. Default 1e6.

    Examples
    --------
    >>> import estimators
    >>> est = estimators.make("adaptive_identifier", G=5.0, rate=0.5)
    >>> est.G, est.rate, est.law
    (5.0, 0.5, 'gradient')
    """

    name = "adaptive_identifier"

    def __init__(
        self,
        G: float | Sequence[Sequence[float]] = 10.0,
        Q: float | Sequence[Sequence[float]] = 1.0,
        gain: float | Sequence[float] | None = None,
        rate: float = 3.0,
        scale_memory: float | None = None,
        law: str = "gradient",
        forgetting: float = 0.0,
        prior: float = 1e6,
    ):
        self.G = G
        self.Q = Q
        self.gain = gain
        self.rate = rate
        self.scale_memory = scale_memory
        self.law = law
        self.forgetting = forgetting
        self.prior = prior

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        yield {}
        yield {"G": 5.0, "gain": 2.0}

    def _model(self, sc, models):
        delays = sc.delay_params()
        bad = [u.name for u in sc.unknowns if u.kind == "param" and u.name in delays]
        if bad:
            raise NotApplicable(
                f"{self.name}: identifies matrix parameters with known delays (ref. [38]); "
                f"{bad} are unknown delays (use multi_delay, eq. 14)"
            )
        U = sc.action_size
        theta0 = np.array([m["guess"] for m in models], dtype=np.float64)
        low = np.asarray(models[0]["low"], dtype=np.float64)
        high = np.asarray(models[0]["high"], dtype=np.float64)
        return sc, np.full(U, -1, dtype=np.int64), 0, False, theta0, low, high
