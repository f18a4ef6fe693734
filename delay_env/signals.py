"""Known signals of a scenario: the input u(t), time-varying parameters and the forcing W(t).

Every signal is defined for all t, negative t included, with its exact derivative and exact
antiderivatives (the distributed-delay quadrature and Algorithm C integrate them in closed form).
An input is realised once per episode from the episode's random generator into an `InputSignal`:

    u_m(t) = c_m + sum_k a_mk sin(omega_mk t + phi_mk) + level_m(t)

where level_m is piecewise constant: 0 before its first jump, then the value of the last jump at or
before t. Every input kind of ``SCENARIOS.md`` is this one form:

- ``zero``: nothing; ``constant``: c; ``step``: one jump at ``at``;
- ``multisine``: the given sines;
- ``smooth_random``: ``components`` sines with omega uniform in [omega_min, omega_max], phase
  uniform in [0, 2 pi) and positive weights summing to 1, scaled by ``amplitude`` (so |u| <= amplitude);
- ``piecewise_constant``: jumps every ``hold`` seconds on average (intervals uniform in
  [0.5, 1.5]·hold, rounded to the dt grid so the integrator keeps its order), levels uniform in
  [-amplitude, amplitude], from before ``-h_max`` to the episode's end.

``past`` replaces u by a constant for t < 0 (a jump at 0 when it differs). The realised signal is
plain data (numpy arrays): picklable, handed to estimators in the reset ``model``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario_types import InputSpec, Param

__all__ = ["InputSignal", "realise_input", "param_value", "param_rate"]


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
    """

    const: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    jump_t: np.ndarray
    jump_v: np.ndarray
    past: np.ndarray | None = None

    @property
    def channels(self) -> int:
        return self.const.shape[0]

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
        if self.past is not None:
            u = np.where(ts[:, None] < 0.0, self.past[None], u)
        return u[0] if np.ndim(t) == 0 else u

    def derivative(self, t) -> np.ndarray:
        """du/dt (t); 0 between jumps of the piecewise-constant part and for t < 0 with `past`."""
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        arg = self.omega[None] * ts[:, None, None] + self.phase[None]
        du = (self.amplitude[None] * self.omega[None] * np.cos(arg)).sum(-1)
        if self.past is not None:
            du = np.where(ts[:, None] < 0.0, 0.0, du)
        return du[0] if np.ndim(t) == 0 else du

    def pack(self, sines: int, jumps: int) -> np.ndarray:
        """Flat float64 row for the simulation core: const, amplitude, omega, phase, jump_t, jump_v,
        padded to `sines` sines and `jumps` jumps per channel."""
        p = self.channels
        parts = [self.const]
        for arr, fill in ((self.amplitude, 0.0), (self.omega, 0.0), (self.phase, 0.0)):
            padded = np.full((p, sines), fill)
            padded[:, : arr.shape[1]] = arr
            parts.append(padded.ravel())
        for arr, fill in ((self.jump_t, np.inf), (self.jump_v, 0.0)):
            padded = np.full((p, jumps), fill)
            padded[:, : arr.shape[1]] = arr
            parts.append(padded.ravel())
        return np.concatenate(parts) if p else np.zeros(0)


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
