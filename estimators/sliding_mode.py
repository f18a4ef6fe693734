"""The variable-structure (sliding-mode) delay observers of Drakunov et al. (2006).

All of them drive the paper's switching function to zero by a sign-gradient on the unknowns
theta (delays, matrix parameters, kernel weights):

    Delta(t, theta) = x'(t) - sum_i [A_i x(t - h_i) + B_i u(t - h_i)] - W(t)        (32), Remark 1
    d theta_c / dt  = -L_c < d Delta / d theta_c, sign(Delta) >                        (36)

with d Delta / d h_i = g_i = A_i x'(t - h_i) + B_i u'(t - h_i) (35) for a delay and
d Delta / d a = -x_l(t - h) for an entry a of A (Example 3's law, docs/estimators.md).

- `AlgorithmA` (36): the vector sign of Delta, for delays and parameters.
- `AlgorithmB` (45)-(49): one copy h_ij of each delay per equation j, each driven by its own
  scalar Delta_j; the estimate reported is the mean over the equations the delay appears in.
- `AlgorithmC` (55)-(57): the integral, derivative-free form, with the integrals kept as
  prefix sums (O(1) per step).
- `DistributedDelay` (59)-(60): unknown kernel weights on a grid, with d Delta / d w_g =
  -int phi_g(xi) [A x(t - xi) + B u(t - xi)] dxi (the L2 term of (59); phi_g the hat of point g).

All track time-varying delays unchanged (section 6) and take the known forcing (Remark 1).

**Projection.** The paper's st(h) of (26) stops an estimate at 0 for good; here every estimate
is projected onto its [min, max] instead, so an estimate on a bound moves inward again.

**Discretisation** (parameter ``discretization``):

- ``"explicit"``: the paper's Euler with sign; it chatters with amplitude about L |g| dt.
- ``"implicit"`` (default): in the spirit of Acary and Brogliato's implicit sliding modes, the
  step solves the linearised Delta(t, theta + step) = 0 (least-norm, weighted by the gains) when
  that step fits in the explicit step's box |step_c| <= dt L_c sum_j |d Delta_j/d theta_c|, and is
  clipped to that box otherwise. In one dimension this is exactly the implicit Euler step of the
  set-valued sign: no numerical chattering, exact convergence in finitely many steps.
- ``"saturated"``: sign replaced by sat(Delta / boundary_layer).

**Gains.** ``gain`` is L of (36): one value or one per unknown, in the unknown's unit per unit of
<g, sign Delta>. Left at None, the gains are normalised by the signals' scale:
L_c = rate * (max_c - min_c) / G_c(t), with G_c(t) a slowly decaying peak (time constant
``scale_memory`` seconds, default max(5 s, 2 h_max)) of sum_j |d Delta_j / d theta_c|. Then no
estimate moves faster than ``rate`` times its range per second, whatever the units or the size
of x, and it moves at that speed where the data are most informative. The default rate is
min(1, n/U)^2 per second for n equations and U unknowns.

**Without x'.** When the scenario does not measure x', Algorithms A and B use a derivative
source (``differentiator``): ``"savgol"`` (default: a centred Savitzky-Golay fit over a window
of 2 tau, which knows x' at t - tau, not at t; the laws then run on the shifted system (31) of
the paper's footnote 5: the switching function is evaluated at t - tau), ``"central"`` (the
same with tau = dt, the central difference), ``"difference"`` (backward difference,
first-order low-pass with time constant ``filter_time``) or ``"levant"`` (Levant's robust exact
differentiator, with ``levant_c`` bounding |x''|). Algorithm C needs none for its law, but a
centred one's slopes still shape its interpolant of x between the samples (the delayed values
at delays off the grid), so it takes ``"savgol"`` and ``"central"`` too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from delay_env import core
from delay_env.recorded import fill_recorded_pasts, recorded_past_points
from delay_env.resources import history_cause, require_memory
from delay_env.scenario_types import Scenario
from delay_env.signals import InputSignal, pack_signals, signal_capacity

from . import _sliding_kernels as kern
from .base import Estimator, NotApplicable, ObservationError, register, require_linear

__all__ = ["SlidingModeEstimator", "AlgorithmA", "AlgorithmB", "AlgorithmC", "DistributedDelay"]

_DISCRETIZATIONS = {
    "explicit": kern.EXPLICIT,
    "implicit": kern.IMPLICIT,
    "saturated": kern.SATURATED,
}
_DIFFERENTIATORS = ("savgol", "central", "difference", "levant")
#: centred differentiators: the switching function is evaluated at t - tau (31)
_CENTRED = ("savgol", "central")
#: the Savitzky-Golay half-width, samples, when the model states noise and suggests no window:
#: a short fit, since the residual filter averages the linearised switching function anyway
NOISY_SAVGOL_HALF_WIDTH = 2
#: without noise: the quartic through 5 samples, the fourth-order centred difference
#: (x_k-4 - 8 x_k-3 + 8 x_k-1 - x_k) / (12 dt) at t_k-2
EXACT_SAVGOL_HALF_WIDTH, EXACT_SAVGOL_ORDER = 2, 4
#: the residual filter's time constant, seconds, on noisy measurements the model says
#: nothing about
NOISY_RESIDUAL_FILTER = 0.1


def centred_coefficients(q: int, order: int, dt: float):
    """The weights of the centred Savitzky-Golay fit of half-width q and polynomial `order`
    over x_k-2q ... x_k: x' (per second) and x at the centre, shape (2q+1,) each, and at the
    points 0 ... q-1 of a window starting at 0 (one-sided), shape (q, 2q+1) each. Weights
    below 1e-12 of the largest are rounded to 0 (q = 1, order 2 is then exactly the central
    difference (x_k - x_k-2) / (2 dt))."""
    from scipy.signal import savgol_coeffs

    width = 2 * q + 1
    order = min(order, width - 1)

    def weights(deriv, pos):
        c = savgol_coeffs(width, order, deriv=deriv, delta=dt, pos=pos, use="dot")
        return np.where(np.abs(c) < 1e-12 * np.abs(c).max(), 0.0, c)

    coef_d, coef_s = weights(1, q), weights(0, q)
    edge_d = np.array([weights(1, m) for m in range(q)]).reshape(q, width)
    edge_s = np.array([weights(0, m) for m in range(q)]).reshape(q, width)
    return coef_d, coef_s, edge_d, edge_s


class SlidingModeEstimator(Estimator):
    """Common machinery of the sliding-mode observers (see the module docstring).

    Parameters
    ----------
    gain : float or sequence of float, optional
        L of (36) (one value or one per unknown, in the unknown's unit per unit of
        <d Delta/d theta, sign Delta> per second). None: normalised gains (``rate``).
    rate : float, optional
        With ``gain=None``: the largest speed of an estimate, as a fraction of its range
        (max - min) per second. None: min(1, n/U)^2 per second for n equations and U unknowns
        (with more unknowns than equations the instantaneous Delta cannot pin them down and
        the estimate must average over the signals' variation, so it moves slower), times 0.3
        when x' is differentiated from noisy x. With noisy measurements in general a smaller
        rate trades speed for less jitter.
    discretization : {"implicit", "explicit", "saturated"}
    boundary_layer : float, optional
        Width of sat(Delta / boundary_layer) for ``"saturated"``, in the unit of x'. None:
        1e-3 times the scale of x'(0).
    scale_memory : float, optional
        Seconds over which the sensitivity scale of the normalised gains decays. None:
        max(5 s, 2 h_max): slow enough that an estimate stops moving when the excitation
        dies out (then only noise would drive it).
    differentiator : {"savgol", "central", "difference", "levant"}
        Derivative source when x' is not observed (Algorithm C uses only the centred ones, for
        its interpolant's slopes). ``"savgol"``
        (default): the centred Savitzky-Golay fit over ``savgol_window`` seconds, x and x' at
        the window's centre t - tau (tau half the window), with the switching function
        evaluated there: the shifted system (31) of the paper's footnote 5, no lag and so no
        delay bias, at the price of estimates tau late. ``"central"``: the same with the
        shortest window, (x_k+1 - x_k-1) / (2 dt), tau = dt. ``"difference"`` (backward
        difference, low-pass ``filter_time``: lags, which biases delays), or ``"levant"``.
    filter_time : float
        Low-pass time constant of ``"difference"``, seconds (0: none).
    levant_c : float, optional
        Bound on |x''| for ``"levant"`` (None: 10 times the scale of x'(0), at least 1).
    window : float, optional
        Seconds over which the switching function is stacked when there are more unknowns U
        than equations n: Delta is evaluated, at the current estimate, at ceil(U/n) times
        spread over the last `window` seconds, so the sliding surface pins every unknown
        down. None: max(1 s, h_max / 2) when U > n, else 0 (the paper's instantaneous Delta).
        0 always uses the instantaneous Delta. Algorithm B uses its per-equation Delta_j.
    residual_filter : float, optional
        Time constant, seconds, of the average of the linearised switching function
        (Delta(theta) ~ e + G theta, e and G averaged exponentially): measurement noise
        averages out, and unlike a filter on x it adds no lag (no delay bias). None: 0 for
        noise-free measurements, else what the model suggests (recorded data: 0.5 s, since a
        fit's unknowns are constant) or `NOISY_RESIDUAL_FILTER`. 0: off.
    savgol_window : float, optional
        Seconds spanned by the ``"savgol"`` fit (2 tau; rounded to an odd number of samples,
        at least 3). None: the window the model suggests (recorded noisy data: chosen from
        their noise level), else 2 `NOISY_SAVGOL_HALF_WIDTH` dt with measurement noise and 4 dt
        without (the fourth-order centred difference).
    savgol_order : int, optional
        Degree of the ``"savgol"`` polynomial. None: 4 without measurement noise (over 5
        samples: exact for quartics, error O(dt^4)), else 2 (smoother; the derivative's error
        grows as tau^2 times the third derivative of x).
    """

    #: the law used by the compiled update
    _law = kern.LAW_A
    #: which unknowns this estimator accepts
    _accepts_kernels = False
    _accepts_params = True
    _needs_xdot = True

    def __init__(
        self,
        gain: float | Sequence[float] | None = None,
        rate: float | None = None,
        discretization: str = "implicit",
        boundary_layer: float | None = None,
        scale_memory: float | None = None,
        differentiator: str = "savgol",
        filter_time: float = 0.0,
        levant_c: float | None = None,
        window: float | None = None,
        residual_filter: float | None = None,
        savgol_window: float | None = None,
        savgol_order: int | None = None,
    ):
        self.gain = gain
        self.rate = rate
        self.discretization = discretization
        self.boundary_layer = boundary_layer
        self.scale_memory = scale_memory
        self.differentiator = differentiator
        self.filter_time = filter_time
        self.levant_c = levant_c
        self.window = window
        self.residual_filter = residual_filter
        self.savgol_window = savgol_window
        self.savgol_order = savgol_order

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        yield {}
        yield {"discretization": "explicit", "gain": 0.3}
        yield {"discretization": "saturated", "rate": 0.1}

    # -- checks --------------------------------------------------------------------------
    def _check_params(self, U: int) -> None:
        if self.discretization not in _DISCRETIZATIONS:
            raise ValueError(
                f"{self.name}: discretization must be one of {sorted(_DISCRETIZATIONS)}, "
                f"got {self.discretization!r}"
            )
        if self.differentiator not in _DIFFERENTIATORS:
            raise ValueError(
                f"{self.name}: differentiator must be one of {_DIFFERENTIATORS}, "
                f"got {self.differentiator!r}"
            )
        if self.rate is not None and not (isinstance(self.rate, (int, float)) and self.rate > 0):
            raise ValueError(f"{self.name}: rate must be > 0 (per second), got {self.rate!r}")
        if self.gain is not None:
            g = np.atleast_1d(np.asarray(self.gain, dtype=np.float64))
            if g.size not in (1, U) or not np.all(np.isfinite(g)) or np.any(g < 0):
                raise ValueError(
                    f"{self.name}: gain must be one value or {U} values >= 0, got {self.gain!r}"
                )
        if self.residual_filter is not None and not (self.residual_filter >= 0):
            raise ValueError(
                f"{self.name}: residual_filter must be >= 0 seconds, got {self.residual_filter!r}"
            )
        if self.window is not None and not (self.window >= 0):
            raise ValueError(f"{self.name}: window must be >= 0 seconds, got {self.window!r}")
        for label in ("boundary_layer", "scale_memory", "levant_c"):
            v = getattr(self, label)
            if v is not None and not (v > 0):
                raise ValueError(f"{self.name}: {label} must be > 0, got {v!r}")
        if self.filter_time < 0:
            raise ValueError(f"{self.name}: filter_time must be >= 0, got {self.filter_time!r}")
        if self.savgol_window is not None and not (
            isinstance(self.savgol_window, (int, float)) and self.savgol_window > 0
        ):
            raise ValueError(
                f"{self.name}: savgol_window must be > 0 seconds, got {self.savgol_window!r}"
            )
        if self.savgol_order is not None and (
            isinstance(self.savgol_order, bool)
            or not isinstance(self.savgol_order, int)
            or self.savgol_order < 1
        ):
            raise ValueError(
                f"{self.name}: savgol_order must be an integer >= 1, got {self.savgol_order!r}"
            )

    def _savgol(self, models, sc: Scenario, dt: float) -> tuple[int, int]:
        """(q, degree) of the centred differentiator: its half-width in samples (0: none in
        use) and the degree of its polynomial."""
        # (Algorithm C takes no x', but the centred fit's slopes shape its interpolant of x
        # between the samples: x(t - h) at a delay off the grid)
        if sc.measurement.xdot or self.differentiator not in _CENTRED:
            return 0, 0
        if self.differentiator == "central":
            return 1, 2
        noisy = sc.measurement.noise_std > 0
        order = self.savgol_order or (2 if noisy else EXACT_SAVGOL_ORDER)
        window = self.savgol_window
        if window is None:
            window = models[0].get("derivative_window")
        if window is None:
            return (NOISY_SAVGOL_HALF_WIDTH if noisy else EXACT_SAVGOL_HALF_WIDTH), order
        return max(1, int(round(0.5 * window / dt))), order

    def _check_model(self, sc: Scenario, signal: InputSignal | None = None) -> None:
        """Raise NotApplicable with the reason when this law cannot handle the scenario
        (`signal`: the realised input of the reset model)."""
        if not sc.unknowns:
            raise NotApplicable(f"{self.name}: the scenario has no unknowns to estimate")
        held = signal is not None and signal.table_points > 0 and bool(np.any(signal.table_hold))
        if self._needs_xdot and (sc.input.kind in ("step", "piecewise_constant") or held):
            blind = self._input_only_delays(sc)
            if blind:
                what = "held (piecewise-constant)" if held else sc.input.kind
                raise NotApplicable(
                    f"{self.name}: the delays {blind} act on the input only, and a "
                    f"{what} input has u' = 0 between its jumps, so their "
                    "sensitivity g = B u'(t - h) (35) vanishes and the estimate cannot move; "
                    "use algorithm_c (the integral form sees the jumps)"
                )
        kinds = {u.kind for u in sc.unknowns}
        if "kernel" in kinds and not self._accepts_kernels:
            raise NotApplicable(
                f"{self.name}: unknown kernel weights need the distributed-delay estimator "
                "('distributed', eqs. 59-60)"
            )
        if not self._accepts_params:
            delays = sc.delay_params()
            others = [u.name for u in sc.unknowns if u.kind == "param" and u.name not in delays]
            if others:
                raise NotApplicable(f"{self.name}: estimates delays only; {others} are not delays")

    @staticmethod
    def _input_only_delays(sc: Scenario) -> list[str]:
        """Unknown delays that multiply only B entries (no x(t - h) term)."""
        unknown = {u.name for u in sc.unknowns}
        on_state, on_input = set(), set()
        for term in sc.terms:
            for j, d in enumerate(term.delay):
                if not isinstance(d, str) or d not in unknown:
                    continue
                if term.A is not None and any(e.coefficient != 0 for e in term.A[j]):
                    on_state.add(d)
                if term.B is not None and any(e.coefficient != 0 for e in term.B[j]):
                    on_input.add(d)
        return sorted(on_input - on_state)

    # -- episode -------------------------------------------------------------------------
    def _reset_impl(self, models, rng):
        sc: Scenario = models[0]["scenario"]
        U = sc.action_size
        self._check_params(U)
        self._check_model(sc, models[0]["input"])
        N = len(models)
        n, p = sc.states, sc.inputs
        self._scenario = sc
        self._dt = dt = float(models[0]["dt"])
        capacity = signal_capacity(sc, [m["input"] for m in models])
        samples = max(1, -(-U // n))
        window = (
            self.window if self.window is not None else (max(1.0, sc.h_max / 2) if U > n else 0.0)
        )
        if samples == 1 or window <= 0.0 or self._law == kern.LAW_B:
            samples, window = 1, 0.0
        self._samples = samples
        self._spacing = max(1, int(round(window / ((samples - 1) * dt)))) if samples > 1 else 1
        q, order = self._savgol(models, sc, dt)
        M = core.history_length(sc) + (samples - 1) * self._spacing + 2 * q
        W = recorded_past_points(models)
        require_memory(
            8.0 * N * 5 * n * (core.ring_size(M) + W + 1),
            f"{self.name}'s history of {core.ring_size(M):.3g} grid points for {N} "
            f"sub-env{'s' if N != 1 else ''}",
            sc.origin,
            history_cause(sc),
        )
        self._pi, self._pf = core.pack_plant(sc, **capacity._asdict(), history=M, past_points=W)
        self._packed_scenario = sc  # what `Estimator.__setstate__` refreshes the addresses from
        self._hist = np.zeros((core.history_rows(self._pi), N, 5, n))
        fill_recorded_pasts(self._hist, models, self._pi, self._pf)
        self._kstep = np.zeros(N, dtype=np.int64)
        self._sigs = pack_signals([m["input"] for m in models], capacity, p)
        self._work = np.zeros(
            (N, core.work_size(sc) + 8 * (n + p) + len(sc.terms) * n + 4 * n + 16)
        )
        self._theta = np.array([m["guess"] for m in models], dtype=np.float64).reshape(N, U)
        self._low = np.asarray(models[0]["low"], dtype=np.float64)
        self._high = np.asarray(models[0]["high"], dtype=np.float64)
        if self.gain is None:
            rate = self.rate
            if rate is None:
                rate = min(1.0, n / U) ** 2
                if sc.measurement.noise_std > 0 and not sc.measurement.xdot and self._needs_xdot:
                    rate *= 0.3  # x' differentiated from noisy x: much noisier than x

            self._gain = rate * (self._high - self._low)
            self._auto = True
        else:
            self._gain = np.broadcast_to(np.asarray(self.gain, dtype=np.float64), (U,)).copy()
            self._auto = False
        self._gscale = np.zeros((N, U))
        memory = self.scale_memory or max(5.0, 2.0 * sc.h_max)
        self._decay = math.exp(-dt / memory)
        self._disc = _DISCRETIZATIONS[self.discretization]
        self._measured_xdot = bool(sc.measurement.xdot)
        obs0 = [m["initial_observation"] for m in models]
        x0 = np.array([m["initial"].x0 for m in models], dtype=np.float64).reshape(N, n)
        self._x0 = x0
        xd0 = (
            np.array([o["xdot"] for o in obs0], dtype=np.float64)
            if self._measured_xdot
            else np.zeros((N, n))
        )
        scale = np.maximum(np.abs(xd0).max(axis=0), 1e-9)
        self._eps = self.boundary_layer * np.ones(n) if self.boundary_layer else 1e-3 * scale
        # derivative source
        self._xd_prev = xd0.copy()
        self._x_prev = x0.copy()
        if not self._measured_xdot and self._needs_xdot and self.differentiator == "levant":
            self._z = np.zeros((N, n, 2))
            self._z[:, :, 0] = x0
            c = self.levant_c or max(1.0, 10.0 * float(np.abs(xd0).max()))
            self._levant_c = np.full((N, n), c)
        # grid point 0: the known x(0) and x'(0+)
        for i in range(N):
            core.history_push(self._hist, i, 0, x0[i], xd0[i], xd0[i], self._pi, self._pf)
        self._theta_rows = np.repeat(self._theta[:, None, :], n, axis=1)
        self._row_cols = self._per_equation_columns(sc)
        self._delta = np.full((N, n), np.nan)
        tau = self.residual_filter
        if tau is None:
            tau = models[0].get("residual_filter") if sc.measurement.noise_std > 0 else 0.0
        if tau is None:
            tau = NOISY_RESIDUAL_FILTER
        self._alpha = dt / (tau + dt)
        self._q = q
        self._coefficients = (
            centred_coefficients(q, order, dt)
            if q
            else (np.zeros(1), np.zeros(1), np.zeros((1, 1)), np.zeros((1, 1)))
        )
        self._ebar = np.zeros((N, samples * n))
        self._gbar = np.zeros((N, samples * n, U))
        return self._theta.copy()

    def _per_equation_columns(self, sc: Scenario) -> np.ndarray:
        return np.zeros((sc.states, sc.action_size), dtype=np.bool_)

    def _derivative(self, x: np.ndarray) -> np.ndarray:
        """x' when it is not measured: filtered backward difference or Levant's differentiator."""
        if self.differentiator == "levant":
            out = np.empty_like(x)
            kern.levant_differentiator(x, self._z, self._levant_c, self._dt, out)
            return out
        raw = (x - self._x_prev) / self._dt
        self._x_prev = x.copy()
        if self.differentiator == "difference" and self.filter_time > 0:
            alpha = self._dt / (self.filter_time + self._dt)
            raw = self._xd_prev + alpha * (raw - self._xd_prev)
        self._xd_prev = raw
        return raw

    def _update_impl(self, obs):
        x = obs["x"]
        if self._measured_xdot:
            xd = obs["xdot"]
        elif self._needs_xdot or self._q > 0:
            if not np.isfinite(x).all():
                raise ObservationError(f"{self.name}: observation 'x' is not finite")
            xd = self._derivative(x)
        else:
            xd = np.zeros_like(x)
        bad = kern.sliding_mode_update(
            x,
            xd,
            self._hist,
            self._kstep,
            self._sigs,
            self._pi,
            self._pf,
            self._theta,
            self._theta_rows,
            self._gain,
            self._auto,
            self._gscale,
            self._decay,
            self._law,
            self._disc,
            self._eps,
            self._low,
            self._high,
            self._row_cols,
            self._x0,
            self._dt,
            self._work,
            self._delta,
            self._samples,
            self._spacing,
            self._alpha,
            self._ebar,
            self._gbar,
            self._q,
            *self._coefficients,
        )
        if bad >= 0:
            key = "x" if not np.isfinite(x[bad]).all() else "xdot"
            raise ObservationError(
                f"{self.name}: observation {key!r} of sub-env {bad} is not finite; "
                "an estimator never takes a NaN"
            )
        return self._theta.copy()

    @property
    def residual(self) -> np.ndarray:
        """The switching function at the last observation, shape (N, n) (Delta~ for C)."""
        return self._delta.copy()


@register
class AlgorithmA(SlidingModeEstimator):
    """Algorithm A (eqs. 32-36): d h_i/dt = -L_i <g_i(t, h_i), sign(Delta)>, projected.

    Parameters and the gain rule: see `SlidingModeEstimator`. Also estimates matrix parameters
    jointly with the delays by the same principle (Example 3).

    Examples
    --------
    >>> import gymnasium as gym, delay_env, estimators
    >>> env = gym.make("delay_env/Example1-v0")
    >>> obs, info = env.reset(seed=0)
    >>> est = estimators.make("algorithm_a", gain=0.3)
    >>> h = est.reset(info["model"])
    >>> for _ in range(5000):
    ...     obs, r, term, trunc, info = env.step(h)
    ...     h = est(obs)
    >>> round(float(h[0]), 3)
    1.0
    """

    name = "algorithm_a"
    _law = kern.LAW_A


@register
class AlgorithmB(SlidingModeEstimator):
    """Algorithm B (eqs. 44-49): per-equation delays h_ij, d h_ij/dt = -L_i g_ij sign(Delta_j).

    Each delay has one copy per equation it appears in, driven by that equation's Delta_j alone
    (45); the reported estimate is their mean. Parameters: see `SlidingModeEstimator`.
    """

    name = "algorithm_b"
    _law = kern.LAW_B

    def _per_equation_columns(self, sc: Scenario) -> np.ndarray:
        cols = np.zeros((sc.states, sc.action_size), dtype=np.bool_)
        index = {name: c for c, name in enumerate(sc.unknown_names)}
        for term in sc.terms:
            for j, d in enumerate(term.delay):
                has_row = any(
                    e.coefficient != 0.0
                    for matrix in (term.A, term.B)
                    if matrix is not None
                    for e in matrix[j]
                )
                if isinstance(d, str) and d in index and has_row:
                    cols[j, index[d]] = True
        return cols


@register
class AlgorithmC(SlidingModeEstimator):
    """Algorithm C (eqs. 55-57): the integral, derivative-free form.

        Delta~(t) = x(t) - x(0) - sum_i int_0^t f_i(xi, h_i) dxi,   (55)
        d h_i/dt  = -L_i < f~_i(t, h_i), sign(Delta~) >,             (56)
        f~_i      = f_i(t, h_i) - f_i(0, h_i)                         (57)

    Needs no x'; the integrals are prefix sums of the history, O(1) per step. Parameters: see
    `SlidingModeEstimator`. Coefficients must be constant in time (their integrals would not
    factor), and kernels are not supported.
    """

    name = "algorithm_c"
    _law = kern.LAW_C
    _needs_xdot = False

    def _check_model(self, sc: Scenario, signal: InputSignal | None = None) -> None:
        super()._check_model(sc, signal)
        require_linear(
            self.name, sc, "the integrals of (55)-(57) are taken in closed form over linear terms"
        )
        if sc.kernels:
            raise NotApplicable(f"{self.name}: distributed delays (kernels) are not supported")
        varying = [p.name for p in sc.params if p.kind in ("sine", "table") and p.is_time_varying]
        delays = sc.delay_params()
        coef = [name for name in varying if name not in delays]
        if coef:
            raise NotApplicable(
                f"{self.name}: time-varying coefficients {coef} do not factor out of the "
                "integrals of (55)"
            )


@register
class DistributedDelay(SlidingModeEstimator):
    """The distributed-delay estimator of section 7 (eqs. 59-60) on a grid of kernel weights.

        Delta = x'(t) - int_0^h [d mu(xi) x(t - xi) + d nu(xi) u(t - xi)]        (60)
        d w_g/dt = L_g < int phi_g(xi) [A x(t - xi) + B u(t - xi)] dxi, sign(Delta) >

    the L2 term of (59) with the test function phi_g, the hat function of grid point g (the
    weight is piecewise linear between the points). Delays and parameters, when unknown too,
    follow (36). Parameters: see `SlidingModeEstimator`.
    """

    name = "distributed"
    _accepts_kernels = True

    def _check_model(self, sc: Scenario, signal: InputSignal | None = None) -> None:
        super()._check_model(sc, signal)
        if not any(u.kind == "kernel" for u in sc.unknowns):
            raise NotApplicable(f"{self.name}: the scenario has no unknown kernel")
