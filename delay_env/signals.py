"""Known signals of a scenario: the input u(t), time-varying parameters and the forcing W(t).

Every signal is defined for all t, negative t included, with its exact derivative and exact
antiderivatives (the distributed-delay quadrature and Algorithm C integrate them in closed form).
An input is realised once per episode from the episode's random generator into an `InputSignal`:

    u_m(t) = c_m + sum_k a_mk sin(omega_mk t + phi_mk) + level_m(t)

where level_m is piecewise constant: 0 before its first jump, then the value of the last jump at or
before t. Every input kind of ``docs/scenarios.md`` is this one form:

- ``zero``: nothing; ``constant``: c; ``step``: one jump at ``at``;
- ``multisine``: the given sines;
- ``smooth_random``: ``components`` sines with omega uniform in [omega_min, omega_max], phase
  uniform in [0, 2 pi) and positive weights summing to 1, scaled by ``amplitude``
  (so |u| <= amplitude);
- ``piecewise_constant``: jumps every ``hold`` seconds on average (intervals uniform in
  [0.5, 1.5]·hold, rounded to the dt grid so the integrator keeps its order), levels uniform in
  [-amplitude, amplitude], from before ``-h_max`` to the episode's end.

``past`` replaces u by a constant for t < 0 (a jump at 0 when it differs). The realised signal is
plain data (numpy arrays): picklable, handed to estimators in the reset ``model``.

A recorded input (`sampled_input`) adds a sampled part on a uniform grid t_k = t0 + k ts: per
channel either the cubic Hermite through the samples and their slopes (a smooth input: the
measured u' or the slopes of the cubic spline through the samples, so the interpolant is that
spline), or each sample held until the next (a zero-order hold, as a digital controller applies
its output; u' = 0 between samples). Beyond the samples it is constant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .scenario_types import InputSpec, Param

if TYPE_CHECKING:
    from .scenario_types import Scenario

__all__ = [
    "InputSignal",
    "SignalCapacity",
    "pack_signals",
    "param_rate",
    "param_value",
    "realise_input",
    "sampled_input",
    "signal_capacity",
]


@dataclass(frozen=True, eq=False)
class InputSignal:
    """A realised input u(t) with p channels.

    Attributes
    ----------
    const : ndarray, shape (p,)
    amplitude, omega, phase : ndarray, shape (p, K)
        The sines (K may be 0).
    jump_t, jump_v : ndarray, shape (p, J)
        Jump times (increasing, padded with +inf) and the level from each jump on.
    past : ndarray, shape (p,) or None
        u for t < 0 when given.
    table_t0, table_dt : float
        Time of the first sample of the sampled part and the samples' step (seconds).
    table_value, table_slope : ndarray, shape (p, K)
        The samples (K may be 0: no sampled part) and u' at them (0 where held).
    table_hold : ndarray of bool, shape (p,)
        Channels held from each sample to the next (zero-order hold) instead of interpolated.
    """

    const: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    jump_t: np.ndarray
    jump_v: np.ndarray
    past: np.ndarray | None = None
    table_t0: float = 0.0
    table_dt: float = 1.0
    table_value: np.ndarray | None = None
    table_slope: np.ndarray | None = None
    table_hold: np.ndarray | None = None

    @property
    def channels(self) -> int:
        return self.const.shape[0]

    @property
    def table_points(self) -> int:
        """K, the samples per channel of the sampled part (0 without one)."""
        return 0 if self.table_value is None else int(self.table_value.shape[1])

    def _table(self, t: np.ndarray, derivative: bool) -> np.ndarray:
        # the sampled part at times t, shape (len(t), p)
        out = np.zeros((t.shape[0], self.channels))
        K = self.table_points
        if K == 0:
            return out
        u = (t - self.table_t0) / self.table_dt
        for m in range(self.channels):
            values, slopes = self.table_value[m], self.table_slope[m]
            if self.table_hold[m]:
                if not derivative:
                    idx = np.clip(np.floor(u + 1e-7).astype(np.int64), 0, K - 1)
                    out[:, m] = values[idx]
                continue
            if K == 1:
                out[:, m] = 0.0 if derivative else values[0]
                continue
            j = np.clip(np.floor(u).astype(np.int64), 0, K - 2)
            tau = u - j
            inside = (u > 0.0) & (u < K - 1)
            xa, xb = values[j], values[j + 1]
            ma, mb = slopes[j] * self.table_dt, slopes[j + 1] * self.table_dt
            t2, t3 = tau * tau, tau * tau * tau
            if derivative:
                v = (
                    (6 * t2 - 6 * tau) * (xa - xb) / self.table_dt
                    + (3 * t2 - 4 * tau + 1) * slopes[j]
                    + (3 * t2 - 2 * tau) * slopes[j + 1]
                )
                out[:, m] = np.where(inside, v, 0.0)
            else:
                v = (
                    (2 * t3 - 3 * t2 + 1) * xa
                    + (t3 - 2 * t2 + tau) * ma
                    + (-2 * t3 + 3 * t2) * xb
                    + (t3 - t2) * mb
                )
                out[:, m] = np.where(inside, v, np.where(u <= 0.0, values[0], values[-1]))
        return out

    def _level(self, t: np.ndarray) -> np.ndarray:
        # level at times t, shape (len(t), p)
        out = np.zeros((t.shape[0], self.channels))
        for m in range(self.channels):
            idx = np.searchsorted(self.jump_t[m], t, side="right") - 1
            ok = idx >= 0
            out[ok, m] = self.jump_v[m, idx[ok]]
        return out

    def value(self, t) -> np.ndarray:
        """u(t); t scalar or shape (T,), result shape (p,) or (T, p)."""
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        arg = self.omega[None] * ts[:, None, None] + self.phase[None]
        u = self.const[None] + (self.amplitude[None] * np.sin(arg)).sum(-1) + self._level(ts)
        u = u + self._table(ts, derivative=False)
        if self.past is not None:
            u = np.where(ts[:, None] < 0.0, self.past[None], u)
        return u[0] if np.ndim(t) == 0 else u

    def derivative(self, t) -> np.ndarray:
        """du/dt (t); 0 between jumps of the piecewise-constant part and for t < 0 with `past`."""
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        arg = self.omega[None] * ts[:, None, None] + self.phase[None]
        du = (self.amplitude[None] * self.omega[None] * np.cos(arg)).sum(-1)
        du = du + self._table(ts, derivative=True)
        if self.past is not None:
            du = np.where(ts[:, None] < 0.0, 0.0, du)
        return du[0] if np.ndim(t) == 0 else du

    def pack(self, sines: int, jumps: int, table: int = 0) -> np.ndarray:
        """Flat float64 row for the simulation core: const, amplitude, omega, phase, jump_t, jump_v,
        padded to `sines` sines and `jumps` jumps per channel, then (when `table` > 0) the
        sampled part padded to `table` samples (`delay_env.core.signal_width`)."""
        p = self.channels
        if not p:
            return np.zeros(0)
        parts = [self.const]
        for arr, fill in ((self.amplitude, 0.0), (self.omega, 0.0), (self.phase, 0.0)):
            padded = np.full((p, sines), fill)
            padded[:, : arr.shape[1]] = arr
            parts.append(padded.ravel())
        for arr, fill in ((self.jump_t, np.inf), (self.jump_v, 0.0)):
            padded = np.full((p, jumps), fill)
            padded[:, : arr.shape[1]] = arr
            parts.append(padded.ravel())
        if table > 0:
            parts.append(self._pack_table(table))
        return np.concatenate(parts)

    def _pack_table(self, table: int) -> np.ndarray:
        """t0, ts, 1/ts, then per channel: mode (0 none, 1 Hermite, 2 held), count, and the
        values, slopes and prefix integrals int_0^t_k u and int_0^t_k r u(r) dr (`table`
        floats each)."""
        p, K = self.channels, self.table_points
        if K > table:
            raise ValueError(f"the sampled input has {K} samples, more than the {table} packed")
        ts = self.table_dt
        head = np.array([self.table_t0, ts, 1.0 / ts])
        blocks = np.zeros((p, 2 + 4 * table))
        if K:
            p0, p1 = self._table_prefix_at_samples()
            for m in range(p):
                blocks[m, 0] = 2.0 if self.table_hold[m] else 1.0
                blocks[m, 1] = K
                blocks[m, 2 : 2 + K] = self.table_value[m]
                blocks[m, 2 + table : 2 + table + K] = (
                    0.0 if self.table_hold[m] else self.table_slope[m]
                )
                blocks[m, 2 + 2 * table : 2 + 2 * table + K] = p0[m]
                blocks[m, 2 + 3 * table : 2 + 3 * table + K] = p1[m]
        return np.concatenate([head, blocks.ravel()])

    def _table_prefix_at_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """int_0^t_k u and int_0^t_k r u(r) dr of the sampled part at its samples, (p, K) each,
        exact on the interpolant (cubic Hermite or held values)."""
        K, ts, t0 = self.table_points, self.table_dt, self.table_t0
        tk = t0 + ts * np.arange(K)
        v, d = self.table_value, self.table_slope * ts
        hold = self.table_hold[:, None]
        # integrals over [t_k, t_k+1]: the cubic Hermite's, or the held value's
        i0 = np.where(
            hold,
            ts * v[:, :-1],
            ts * (0.5 * v[:, :-1] + d[:, :-1] / 12 + 0.5 * v[:, 1:] - d[:, 1:] / 12),
        )
        i1_hermite = tk[:-1] * i0 + ts * ts * (
            0.15 * v[:, :-1] + d[:, :-1] / 30 + 0.35 * v[:, 1:] - d[:, 1:] / 20
        )
        i1 = np.where(hold, 0.5 * v[:, :-1] * (tk[1:] ** 2 - tk[:-1] ** 2), i1_hermite)
        c0 = np.concatenate([np.zeros((self.channels, 1)), np.cumsum(i0, axis=1)], axis=1)
        c1 = np.concatenate([np.zeros((self.channels, 1)), np.cumsum(i1, axis=1)], axis=1)
        # from t0 to 0, with the interpolant's constant extension beyond the samples
        z0, z1 = self._table_integral_to(0.0, c0, c1)
        return c0 - z0[:, None], c1 - z1[:, None]

    def _table_integral_to(self, s: float, c0: np.ndarray, c1: np.ndarray):
        """int_t0^s u and int_t0^s r u(r) dr of the sampled part, (p,) each, given its
        integrals from t0 at the samples c0, c1 (p, K)."""
        K, ts, t0 = self.table_points, self.table_dt, self.table_t0
        last = t0 + (K - 1) * ts
        v, d = self.table_value, self.table_slope * ts
        if K == 1 or s <= t0:
            return v[:, 0] * (s - t0), 0.5 * v[:, 0] * (s * s - t0 * t0)
        if s >= last:
            return (
                c0[:, -1] + v[:, -1] * (s - last),
                c1[:, -1] + 0.5 * v[:, -1] * (s * s - last * last),
            )
        j = min(int(np.floor((s - t0) / ts)), K - 2)
        tj = t0 + j * ts
        tau = (s - tj) / ts
        t2, t3, t4, t5 = tau**2, tau**3, tau**4, tau**5
        xa, xb, ma, mb = v[:, j], v[:, j + 1], d[:, j], d[:, j + 1]
        i0 = ts * (
            (0.5 * t4 - t3 + tau) * xa
            + (0.25 * t4 - 2 * t3 / 3 + 0.5 * t2) * ma
            + (-0.5 * t4 + t3) * xb
            + (0.25 * t4 - t3 / 3) * mb
        )
        i1 = tj * i0 + ts * ts * (
            (0.4 * t5 - 0.75 * t4 + 0.5 * t2) * xa
            + (0.2 * t5 - 0.5 * t4 + t3 / 3) * ma
            + (-0.4 * t5 + 0.75 * t4) * xb
            + (0.2 * t5 - 0.25 * t4) * mb
        )
        hold = self.table_hold
        i0 = np.where(hold, xa * (s - tj), i0)
        i1 = np.where(hold, 0.5 * xa * (s * s - tj * tj), i1)
        return c0[:, j] + i0, c1[:, j] + i1


class SignalCapacity(NamedTuple):
    """Room per input channel in packed input rows: sines, jumps and samples."""

    sines: int
    jumps: int
    table: int = 0


def input_capacity(scenario: Scenario) -> tuple[int, int]:
    """(sines, jumps) per channel that any realisation of the scenario's input fits in."""
    spec = scenario.input
    if spec.kind == "multisine":
        return max((len(r) for r in spec.sine_amplitude), default=0), 0
    if spec.kind == "smooth_random":
        return int(spec.components), 0
    if spec.kind == "step":
        return 0, 1
    if spec.kind == "piecewise_constant":
        span = scenario.duration + scenario.h_max
        return 0, int(math.ceil(span / (0.5 * spec.hold))) + 6
    return 0, 0


def signal_capacity(
    scenario: Scenario, signals: Sequence[InputSignal | None] = ()
) -> SignalCapacity:
    """The capacity that the scenario's input and each of `signals` fit in."""
    sines, jumps = input_capacity(scenario)
    table = 0
    for sig in signals:
        if sig is None:
            continue
        sines = max(sines, sig.amplitude.shape[1])
        jumps = max(jumps, sig.jump_t.shape[1])
        table = max(table, sig.table_points)
    return SignalCapacity(sines, jumps, table)


def pack_signals(
    signals: Sequence[InputSignal], capacity: SignalCapacity, inputs: int
) -> np.ndarray:
    """The packed input rows of `signals` for the core, shape (N, max(width, 1))."""
    from .core import signal_width

    width = signal_width(inputs, *capacity)
    rows = np.zeros((len(signals), max(width, 1)))
    if width:
        for i, sig in enumerate(signals):
            rows[i, :width] = sig.pack(*capacity)
    return rows


def sampled_input(
    t0: float,
    dt: float,
    values: np.ndarray,
    *,
    slopes: np.ndarray | None = None,
    hold: np.ndarray | Sequence[bool] | None = None,
    past: np.ndarray | None = None,
) -> InputSignal:
    """A recorded input: samples on the grid t_k = t0 + k dt.

    Parameters
    ----------
    t0, dt : float
        Time of the first sample and the step, seconds.
    values : ndarray, shape (K, p)
        The samples (finite).
    slopes : ndarray, shape (K, p), optional
        u' at the samples (measured); by default the slopes of the not-a-knot cubic spline
        through the samples (so the Hermite interpolant is that spline: 4th order).
    hold : array of bool, shape (p,), optional
        Channels held from each sample to the next (zero-order hold); default none.
    past : ndarray, shape (p,), optional
        u for t < 0 (otherwise the first sample is held before t0).
    """
    values = np.asarray(values, dtype=np.float64)
    K, p = values.shape
    hold = np.zeros(p, dtype=bool) if hold is None else np.asarray(hold, dtype=bool).reshape(p)
    if slopes is None:
        slopes = np.zeros((K, p))
        if K >= 2:
            from scipy.interpolate import CubicSpline

            times = t0 + dt * np.arange(K)
            bc = "not-a-knot" if K >= 4 else "natural"
            for m in np.flatnonzero(~hold):
                slopes[:, m] = CubicSpline(times, values[:, m], bc_type=bc)(times, 1)
    slopes = np.where(hold[None, :], 0.0, np.asarray(slopes, dtype=np.float64))
    empty = np.zeros((p, 0))
    return InputSignal(
        np.zeros(p),
        empty,
        empty,
        empty,
        empty,
        empty,
        None if past is None else np.asarray(past, dtype=np.float64).reshape(p),
        table_t0=float(t0),
        table_dt=float(dt),
        table_value=values.T.copy(),
        table_slope=slopes.T.copy(),
        table_hold=hold,
    )


def _per_channel(values: tuple[float, ...], p: int) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    return np.broadcast_to(arr, (p,)).copy() if arr.size in (1, p) else arr


def realise_input(
    spec: InputSpec,
    inputs: int,
    rng: np.random.Generator,
    *,
    t_start: float,
    t_end: float,
    dt: float,
) -> InputSignal:
    """Draw the episode's input from its spec.

    Parameters
    ----------
    spec : InputSpec
    inputs : int
        p, the number of channels.
    rng : numpy.random.Generator
        The episode's generator; unused when ``spec.seed`` is set (then the input is fixed).
    t_start, t_end : float
        The span the random piecewise-constant input must cover (``-h_max`` to ``duration``).
    dt : float
        The grid its jumps are rounded to.
    """
    p = inputs
    if spec.seed is not None:
        rng = np.random.default_rng(spec.seed)
    const = np.zeros(p)
    amplitude = omega = phase = np.zeros((p, 0))
    jump_t = jump_v = np.zeros((p, 0))
    kind = spec.kind
    if kind == "constant":
        const = _per_channel(spec.value, p)
    elif kind == "step":
        jump_t = np.full((p, 1), float(spec.at))
        jump_v = _per_channel(spec.value, p)[:, None]
    elif kind == "multisine":
        amplitude = np.asarray(spec.sine_amplitude, dtype=np.float64).reshape(p, -1)
        omega = np.asarray(spec.sine_omega, dtype=np.float64).reshape(p, -1)
        phase = np.asarray(spec.sine_phase, dtype=np.float64).reshape(p, -1)
    elif kind == "smooth_random":
        K = int(spec.components)
        scale = _per_channel(spec.amplitude, p)
        omega = rng.uniform(spec.omega_min, spec.omega_max, size=(p, K))
        phase = rng.uniform(0.0, 2.0 * np.pi, size=(p, K))
        weights = rng.uniform(0.5, 1.0, size=(p, K))
        amplitude = scale[:, None] * weights / weights.sum(axis=1, keepdims=True)
    elif kind == "piecewise_constant":
        scale = _per_channel(spec.amplitude, p)
        hold = float(spec.hold)
        count = int(np.ceil((t_end - t_start) / (0.5 * hold))) + 6
        times, levels = [], []
        for m in range(p):
            gaps = rng.uniform(0.5 * hold, 1.5 * hold, size=count)
            # the first jump falls at or before t_start - 0.5 hold: a random level everywhere
            t = t_start - 2.0 * hold + np.cumsum(gaps)
            t = t[t <= t_end + hold]
            t = np.unique(np.round(t / dt) * dt)
            times.append(t)
            levels.append(rng.uniform(-scale[m], scale[m], size=t.shape[0]))
        width = max((len(t) for t in times), default=0)
        jump_t = np.full((p, width), np.inf)
        jump_v = np.zeros((p, width))
        for m in range(p):
            jump_t[m, : len(times[m])] = times[m]
            jump_v[m, : len(levels[m])] = levels[m]
    elif kind != "zero":
        raise ValueError(f"unknown input kind {kind!r}")
    past = None if spec.past is None else np.asarray(spec.past, dtype=np.float64).reshape(p)
    return InputSignal(const, amplitude, omega, phase, jump_t, jump_v, past)


def param_value(param: Param, t: float) -> float:
    """The parameter's value at time t (NaN when hidden)."""
    if param.kind == "constant":
        return float(param.value)
    if param.kind == "sine":
        return float(param.mean + param.amplitude * np.sin(param.omega * t + param.phase))
    if param.kind == "table":
        return float(np.interp(t, param.t, param.values))
    return float("nan")


def param_rate(param: Param, t: float) -> float:
    """d param / dt at time t (the right derivative at a table's breakpoints)."""
    if param.kind == "sine":
        return float(param.amplitude * param.omega * np.cos(param.omega * t + param.phase))
    if param.kind == "table" and len(param.t) > 1:
        ts = np.asarray(param.t)
        k = int(np.searchsorted(ts, t, side="right")) - 1
        if 0 <= k < len(ts) - 1:
            return float((param.values[k + 1] - param.values[k]) / (ts[k + 1] - ts[k]))
    return 0.0
