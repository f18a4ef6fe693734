"""Recorded data the project did not make: plants solved by an independent method, sampled as an
instrument would, with noise where asked.

Nothing here imports the project. Each `Case` is a plant with known delays and parameters, the
model file a user would write for it (its structure only: the unknowns have no value), and a
generator of samples: the plant is solved from t = 0 (scipy's DOP853 by the method of steps at
rtol 1e-12, `reference_solutions`, or the exact solution of a first-order plant with a
piecewise-constant input), the recording starts `start` seconds later (so it begins in the
middle of a run, not at a breaking point), and x is sampled every `ts` seconds (optionally
with jittered time stamps) with Gaussian noise of `noise` times its RMS. u is sampled as a
controller would log it: exactly.

    case = CASES["state_input"]
    t, x, u = case.samples(ts=0.01, noise=1e-3, seed=0)
    case.write_csv(path, ts=0.01)

Cases:

- ``state_input``: x' = -x + 0.5 x(t - h1) + u(t - h2), h1 = 1.23, h2 = 0.67, a smooth multisine u;
  unknowns h1, h2 (one state, a state and an input delay).
- ``two_states``: x1' = -x1 + x2(t - h1), x2' = -2 x2 + u(t - h2), h1 = 0.81, h2 = 0.47;
  unknowns h1, h2.
- ``fopdt_delay``: a first-order plant with dead time, T x' = -x + K u(t - L), T = 2 s,
  K = 1.5, L = 0.83 s, in a step test: u piecewise constant, its steps on the 0.1 s grid;
  unknown L.
- ``fopdt_joint``: the same data as x' = a x + b u(t - L) with a = -1/T, b = K/T and L all unknown.
- ``mackey_glass``: x' = 2 x(t - tau) / (1 + x(t - tau)^10) - x, tau = 0.837, on its limit
  cycle; unknown tau (a nonlinear ``rhs``, model 23).
- ``saturation``: x' = -x + b tanh(u(t - h)), b = 2, h = 0.47, a multisine u large enough to
  saturate; unknowns b and h (nonlinear).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from reference_solutions import constant_delay_breakpoints, solve_method_of_steps

__all__ = ["CASES", "Case"]

#: the reference solver's tolerances for the recorded cases
RTOL = 1e-12
ATOL = 1e-13


def _multisine(amplitudes, omegas, phases):
    a, w, ph = (np.asarray(v, dtype=np.float64) for v in (amplitudes, omegas, phases))

    def u(t):
        t = np.asarray(t, dtype=np.float64)
        return (a * np.sin(np.multiply.outer(t, w) + ph)).sum(axis=-1)

    return u


@dataclass(frozen=True)
class Case:
    """A plant with known truth, the model of its structure, and its samples.

    Attributes
    ----------
    name : str
    model : str
        The model file's text (TOML).
    truth : dict
        The unknowns' true values.
    solve : callable
        ``solve(t_end)`` -> ``(x(t) for an array t of times in [0, t_end] -> (len(t), n),
        u(t) -> (len(t), p))``.
    start, duration : float
        The recording spans [start, start + duration] of the plant's time, seconds.
    """

    name: str
    model: str
    truth: dict[str, float]
    solve: Callable
    start: float = 5.0
    duration: float = 30.0
    description: str = ""
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def _solution(self):
        key = "solution"
        if key not in self._cache:
            self._cache[key] = self.solve(self.start + self.duration + 1.0)  # room for jitter
        return self._cache[key]

    def samples(self, ts: float, noise: float = 0.0, seed: int = 0, jitter: float = 0.0):
        """(t (K,), x (K, n), u (K, p)) sampled every ts seconds over the recording, time from
        its start; noise: Gaussian noise on x of `noise` times each state's RMS; jitter: the
        time stamps off by a uniform random fraction of +-jitter ts (the values are taken at
        the stamps: a clock that samples late or early)."""
        x_of, u_of = self._solution()
        K = int(math.floor(self.duration / ts + 1e-9)) + 1
        t = ts * np.arange(K)
        rng = np.random.default_rng(seed)
        if jitter:
            t = t + jitter * ts * rng.uniform(-1.0, 1.0, size=K)
            t[0] = 0.0
        x = x_of(self.start + t)
        u = u_of(self.start + t)
        if noise:
            rms = np.sqrt(np.mean(x**2, axis=0))
            x = x + noise * rms * rng.standard_normal(x.shape)
        return t, x, u

    def columns(self, ts: float, **kwargs) -> dict[str, np.ndarray]:
        """The samples as named columns t, x0.., u0.."""
        t, x, u = self.samples(ts, **kwargs)
        out = {"t": t}
        out.update({f"x{j}": x[:, j] for j in range(x.shape[1])})
        out.update({f"u{m}": u[:, m] for m in range(u.shape[1])})
        return out

    def write_csv(self, path, ts: float, **kwargs):
        """Write the samples as a CSV file (full float64 precision)."""
        import pandas as pd

        pd.DataFrame(self.columns(ts, **kwargs)).to_csv(path, index=False, float_format="%.17g")
        return path

    @property
    def model_table(self) -> dict:
        """The model file parsed (what ``load_scenario`` takes as a dict)."""
        import tomllib

        return tomllib.loads(self.model)

    def write_model(self, path, **extra) -> str:
        """Write the model file; `extra` lines are appended (e.g. a ``[data]`` table)."""
        text = self.model + "".join(f"\n{v}\n" for v in extra.values())
        with open(path, "w", encoding="utf-8") as stream:
            stream.write(text)
        return str(path)


# -- state_input --------------------------------------------------------------------------
_U1 = _multisine([1.0, 0.5, 0.3], [0.5, 1.3, 2.1], [0.0, 1.0, 2.0])


def _solve_state_input(t_end: float, h1: float = 1.23, h2: float = 0.67):
    def rhs(t, y, sol):
        return -y + 0.5 * sol.delayed(t, h1) + _U1(t - h2)

    past = lambda s: np.array([0.5])  # noqa: E731
    sol = solve_method_of_steps(
        rhs, past, [0.5], constant_delay_breakpoints([h1], t_end), rtol=RTOL, atol=ATOL
    )
    return (lambda t: sol(np.asarray(t)).T), (lambda t: _U1(np.asarray(t))[:, None])


_MODEL_STATE_INPUT = """name = "state_input"
description = "x' = -x + 0.5 x(t - h1) + u(t - h2)"

[[terms]]
delay = 0.0
A = [[-1.0]]

[[terms]]
delay = "h1"
A = [[0.5]]

[[terms]]
delay = "h2"
B = [[1.0]]

[unknown]
h1 = { min = 0.9, max = 1.6 }
h2 = { min = 0.4, max = 1.0 }
"""


# -- two_states ---------------------------------------------------------------------------
_U2 = _multisine([1.0, 0.6, 0.4], [0.4, 1.1, 2.3], [0.3, 0.0, 1.5])


def _solve_two_states(t_end: float, h1: float = 0.81, h2: float = 0.47):
    def rhs(t, y, sol):
        delayed = sol.delayed(t, h1)
        return np.array([-y[0] + delayed[1], -2.0 * y[1] + _U2(t - h2)])

    past = lambda s: np.array([0.2, -0.1])  # noqa: E731
    sol = solve_method_of_steps(
        rhs, past, [0.2, -0.1], constant_delay_breakpoints([h1], t_end), rtol=RTOL, atol=ATOL
    )
    return (lambda t: sol(np.asarray(t)).T), (lambda t: _U2(np.asarray(t))[:, None])


_MODEL_TWO_STATES = """name = "two_states"
description = "x1' = -x1 + x2(t - h1), x2' = -2 x2 + u(t - h2)"

[[terms]]
delay = 0.0
A = [[-1.0, 0.0], [0.0, -2.0]]

[[terms]]
delay = "h1"
A = [[0.0, 1.0], [0.0, 0.0]]

[[terms]]
delay = "h2"
B = [[0.0], [1.0]]

[unknown]
h1 = { min = 0.5, max = 1.2 }
h2 = { min = 0.3, max = 0.7 }
"""


# -- fopdt ---------------------------------------------------------------------------------
#: the step test: (time, level) of u's steps (0 before the first), on the 0.1 s grid
_STEPS = ((1.0, 1.0), (7.0, -0.5), (13.0, 0.8), (19.0, 0.2), (25.0, -1.0), (31.0, 0.6))


def _level(t: np.ndarray) -> np.ndarray:
    out = np.zeros_like(t)
    for at, v in _STEPS:
        out = np.where(t >= at - 1e-12, v, out)
    return out


def _solve_fopdt(t_end: float, T: float = 2.0, K: float = 1.5, L: float = 0.83):
    """The exact solution of T x' = -x + K u(t - L), x = 0 before the first step."""
    a, b = -1.0 / T, K / T

    def x_of(t):
        t = np.asarray(t, dtype=np.float64)
        x = np.zeros_like(t)
        prev = 0.0
        for at, v in _STEPS:
            # each step adds the response of x' = a x + b (v - prev) H(t - at - L)
            s = t - at - L
            x = x + np.where(
                s > 0.0, (b / -a) * (v - prev) * (1.0 - np.exp(a * np.maximum(s, 0.0))), 0.0
            )
            prev = v
        return x[:, None]

    return x_of, (lambda t: _level(np.asarray(t, dtype=np.float64))[:, None])


_MODEL_FOPDT_DELAY = """name = "fopdt_delay"
description = "T x' = -x + K u(t - L), T = 2 s, K = 1.5 known; the dead time L unknown"

[params]
a = -0.5
b = 0.75

[[terms]]
delay = 0.0
A = [["a"]]

[[terms]]
delay = "L"
B = [["b"]]

[unknown]
L = { min = 0.5, max = 1.2 }
"""

_MODEL_FOPDT_JOINT = """name = "fopdt_joint"
description = "x' = a x + b u(t - L): pole, gain and dead time unknown"

[[terms]]
delay = 0.0
A = [["a"]]

[[terms]]
delay = "L"
B = [["b"]]

[unknown]
a = { min = -1.0, max = -0.25 }
b = { min = 0.4, max = 1.2 }
L = { min = 0.5, max = 1.2 }
"""


# -- mackey_glass (nonlinear, model 23) -----------------------------------------------------
def _solve_mackey_glass(t_end: float, tau: float = 0.837, beta: float = 2.0, m: float = 10.0):
    def rhs(t, y, sol):
        delayed = sol.delayed(t, tau)
        return beta * delayed / (1.0 + delayed**m) - y

    past = lambda s: np.array([0.5])  # noqa: E731
    sol = solve_method_of_steps(
        rhs, past, [0.5], constant_delay_breakpoints([tau], t_end), rtol=RTOL, atol=ATOL
    )
    return (lambda t: sol(np.asarray(t)).T), (lambda t: np.zeros((np.size(t), 0)))


_MODEL_MACKEY_GLASS = """name = "mackey_glass_model"
description = "x' = 2 x(t - tau) / (1 + x(t - tau)^10) - x"
rhs = ["2 * x0(t - tau) / (1 + x0(t - tau)**10) - x0"]

[unknown]
tau = { min = 0.4, max = 1.5 }
"""


# -- saturation (nonlinear, model 23) -------------------------------------------------------
_U3 = _multisine([3.0, 1.5, 0.9], [0.5, 1.3, 2.1], [0.0, 1.0, 2.0])


def _solve_saturation(t_end: float, b: float = 2.0, h: float = 0.47):
    def rhs(t, y, sol):
        return -y + b * np.tanh(_U3(t - h))

    past = lambda s: np.array([0.0])  # noqa: E731
    sol = solve_method_of_steps(
        rhs, past, [0.0], constant_delay_breakpoints([h], t_end), rtol=RTOL, atol=ATOL
    )
    return (lambda t: sol(np.asarray(t)).T), (lambda t: _U3(np.asarray(t))[:, None])


_MODEL_SATURATION = """name = "saturation_model"
description = "x' = -x + b tanh(u(t - h))"
inputs = 1
rhs = ["-x0 + b * tanh(u0(t - h))"]

[unknown]
b = { min = 0.5, max = 4.0 }
h = { min = 0.0, max = 1.0 }
"""


CASES: dict[str, Case] = {
    case.name: case
    for case in (
        Case(
            "state_input",
            _MODEL_STATE_INPUT,
            {"h1": 1.23, "h2": 0.67},
            _solve_state_input,
            description="one state, a state and an input delay",
        ),
        Case(
            "two_states",
            _MODEL_TWO_STATES,
            {"h1": 0.81, "h2": 0.47},
            _solve_two_states,
            description="two states, a state and an input delay",
        ),
        Case(
            "fopdt_delay",
            _MODEL_FOPDT_DELAY,
            {"L": 0.83},
            _solve_fopdt,
            start=0.0,
            duration=36.0,
            description="first order plus dead time, step test, L unknown",
        ),
        Case(
            "fopdt_joint",
            _MODEL_FOPDT_JOINT,
            {"a": -0.5, "b": 0.75, "L": 0.83},
            _solve_fopdt,
            start=0.0,
            duration=36.0,
            description="first order plus dead time, step test, a, b and L unknown",
        ),
        Case(
            "mackey_glass",
            _MODEL_MACKEY_GLASS,
            {"tau": 0.837},
            _solve_mackey_glass,
            description="Mackey-Glass on its limit cycle, the delay unknown (nonlinear)",
        ),
        Case(
            "saturation",
            _MODEL_SATURATION,
            {"b": 2.0, "h": 0.47},
            _solve_saturation,
            description="a first-order plant behind a saturating delayed input (nonlinear)",
        ),
    )
}
