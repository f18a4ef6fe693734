"""The simulation core's accuracy, shown against exact and independent solutions.

- Example 1 against its exact solution (``reference/example1_exact.json``): the error at
  dt = 1e-3, and the observed orders of RK4 (4) and Euler (1).
- Systems the exact formula does not cover, against the method-of-steps references of
  `reference_solutions` (scipy DOP853 at rtol 1e-13): delays off the dt grid, a time-varying
  delay, distributed delays (uniform and piecewise-linear weights, on the state, on a table
  initial function and on the input), a known forcing W(t), per-equation delays (model 44),
  time-varying coefficients and Example 3's table initial function. Each is compared at grid
  times with a tolerance matched to RK4's O(dt^4), and the error is shown to shrink about 16
  times when dt halves.
- The residual Delta and its Jacobian (eq. 35, 59-60) at the truth and against differences.

The off-grid systems start with x, x', x'' and x''' continuous at t = 0 (a constant initial
function at an equilibrium of the unforced plant, and an input whose value and first two
derivatives vanish at the delayed time -h2): a jump of a low derivative at t = 0 reappears at
t = h, which is off the grid there, and costs any fixed-step method its order on the step that
straddles it (`test_offgrid_jump_costs_the_order_but_stays_bounded` shows that limit). The
on-grid systems keep Example 1's jump of x at 0.
"""

from __future__ import annotations

import copy
import functools
import itertools
import json
import math
from pathlib import Path

import gymnasium as gym
import mpmath
import numpy as np
import pytest
from reference_solutions import (
    constant_delay_breakpoints,
    kernel_integral,
    observed_order,
    solve_method_of_steps,
    varying_delay_breakpoints,
)

import delay_env
from delay_env import load_scenario, scenario_to_dict, simulate

DATA = Path(__file__).parents[1] / "data" / "example1_exact.json"


# =========================================================================================
# helpers
# =========================================================================================
def load_exact() -> dict[float, float]:
    """t -> x(t) of Example 1 from the repository's copy of the reference (20 digits)."""
    data = json.loads(DATA.read_text(encoding="utf-8"))
    return {float(v["t"]): float(v["x"]) for v in data["values"]}


def with_changes(scenario: str | dict, **top) -> dict:
    """The TOML-shaped dict of a scenario with top-level keys (dt, duration, ...) replaced."""
    d = (
        scenario_to_dict(load_scenario(scenario))
        if isinstance(scenario, str)
        else copy.deepcopy(scenario)
    )
    d.update(top)
    return d


def grid_errors(scenario: dict, ref, dts, *, every: float, t_end: float, method="rk4"):
    """max_k |x(t_k) - ref(t_k)| over the grid times that are multiples of `every`, per dt."""
    errors = []
    for dt in dts:
        tr = simulate(load_scenario(with_changes(scenario, dt=dt, duration=t_end)), method=method)
        stride = int(round(every / dt))
        assert abs(stride * dt - every) < 1e-12, "compare only at times on every grid"
        sel = np.arange(0, tr.t.size, stride)
        assert np.allclose(tr.t[sel], np.arange(sel.size) * every, atol=1e-12)
        x_ref = ref(tr.t[sel]).T
        errors.append(float(np.abs(tr.x[sel] - x_ref).max()))
    return errors


# =========================================================================================
# Example 1 against its exact solution
# =========================================================================================
def test_reference_values_follow_their_formula():
    """The reference's values are its own formula (the inverse Laplace transform of
    1/(s - a0 - a1 e^{-sh}), a finite sum for t < infinity), recomputed here with mpmath at
    40 digits: the data file is what it says it is."""
    mpmath.mp.dps = 40
    a0, a1, h = mpmath.mpf("-0.5"), mpmath.mpf(1), mpmath.mpf(1)
    for t, x in load_exact().items():
        tt = mpmath.mpf(t)
        exact = sum(
            a1**k * (tt - k * h) ** k * mpmath.exp(a0 * (tt - k * h)) / mpmath.factorial(k)
            for k in range(int(math.floor(t / 1.0)) + 1)
        )
        assert abs(float(exact) - x) <= 1e-15 * max(1.0, abs(x))


def test_example1_at_dt_1e3_simulate():
    """`simulate` on the built-in example1 (dt = 1e-3, RK4): |x(t) - exact| <= 1e-9 at every
    tabulated time, t = 10 included."""
    exact = load_exact()
    tr = simulate(load_scenario("example1"))
    assert tr.t[-1] == pytest.approx(10.0)
    for t, x in exact.items():
        k = int(round(t / 1e-3))
        assert abs(tr.x[k, 0] - x) <= 1e-9, (t, tr.x[k, 0], x)


def test_example1_at_dt_1e3_env():
    """Through ``gym.make("delay_env/Example1-v0")``, holding the guess for 10,000 steps, the
    observed x(10) is within 1e-9 of the exact value."""
    exact = load_exact()[10.0]
    env = gym.make("delay_env/Example1-v0")
    obs, info = env.reset(seed=0)
    guess = info["model"]["guess"]
    truncated = False
    steps = 0
    while not truncated:
        obs, _, terminated, truncated, _ = env.step(guess)
        assert not terminated
        steps += 1
    assert steps == 10_000
    assert obs["t"][0] == pytest.approx(10.0)
    assert abs(obs["x"][0] - exact) <= 1e-9
    env.close()


@pytest.mark.parametrize("method, order", [("rk4", 4.0), ("euler", 1.0)])
def test_example1_observed_order(method, order):
    """Errors at dt = 0.1, 0.05, 0.02, 0.01 against the exact solution, taken at the integer
    times t = 1..10 (on every grid); the slope of log(max error) against log(dt) is the
    order: 4 for RK4, 1 for Euler (within 0.15)."""
    exact = load_exact()
    dts = [0.1, 0.05, 0.02, 0.01]
    errors = []
    for dt in dts:
        tr = simulate(load_scenario(with_changes("example1", dt=dt)), method=method)
        errs = [abs(tr.x[int(round(t / dt)), 0] - exact[float(t)]) for t in range(1, 11)]
        errors.append(max(errs))
    slope = observed_order(dts, errors)
    assert abs(slope - order) <= 0.15, (errors, slope)
    assert all(a > b for a, b in itertools.pairwise(errors)), errors


def test_example1_history_between_grid_points():
    """`Trajectory.at` between grid points (the two-sided cubic Hermite history) matches the
    exact solution at off-grid times to O(dt^4): at dt = 0.01 within 1e-8, the initial
    function (0) for t < 0 and x0 = 1 at t = 0."""
    mpmath.mp.dps = 30

    def exact(t):
        return float(
            sum(
                mpmath.mpf(t - k) ** k * mpmath.exp(-0.5 * mpmath.mpf(t - k)) / mpmath.factorial(k)
                for k in range(int(math.floor(t)) + 1)
            )
        )

    tr = simulate(load_scenario(with_changes("example1", dt=0.01, duration=4.0)))
    ts = np.array([0.0033, 0.5071, 0.9987, 1.0041, 1.777, 2.3333, 3.9001])
    x, _ = tr.at(ts)
    for t, v in zip(ts, x[:, 0], strict=True):
        assert abs(v - exact(t)) <= 1e-8, (t, v, exact(t))
    xp, dxp = tr.at([-0.5, -0.001])
    assert np.all(xp == 0.0) and np.all(dxp == 0.0)
    assert tr.at(0.0)[0][0, 0] == 1.0


# =========================================================================================
# independent references: off-grid delays
# =========================================================================================
# two states, a state delay and an input delay off the dt grid
H1, H2 = 0.737, 1.313
A0 = np.array([[-1.0, 0.4], [-0.3, -0.8]])
A1 = np.array([[1.0, -0.2], [0.3, 0.3]])  # (A0 + A1) c = 0: the past c is an equilibrium
B = np.array([[1.0], [0.5]])
C = np.array([1.0, 0.0])
OMEGA = np.array([1.1, 2.3, 0.7])
# u(t) = sum a_k sin(omega_k (t + H2)): odd about t = -H2 and sum a_k omega_k = 0, so u, u'
# and u'' vanish at t = -H2 and x is C^3 at t = 0
AMP = np.array([1.0, 0.5, -(1.0 * 1.1 + 0.5 * 2.3) / 0.7])


def offgrid_dict() -> dict:
    return {
        "name": "offgrid",
        "dt": 0.01,
        "duration": 8.0,
        "params": {"h1": H1, "h2": H2},
        "terms": [
            {"delay": 0.0, "A": A0.tolist()},
            {"delay": "h1", "A": A1.tolist()},
            {"delay": "h2", "B": B.tolist()},
        ],
        "input": {
            "kind": "multisine",
            "amplitude": AMP.tolist(),
            "omega": OMEGA.tolist(),
            "phase": (OMEGA * H2).tolist(),
        },
        "initial": {"past": C.tolist(), "x0": C.tolist()},
    }


def offgrid_u(t):
    return np.array([np.sum(AMP * np.sin(OMEGA * (t + H2)))])


@functools.cache
def offgrid_reference(rtol=1e-13, atol=1e-14):
    """x' = A0 x + A1 x(t - 0.737) + B u(t - 1.313) by the method of steps: DOP853 on the
    segments [k h1, (k+1) h1], x(t - h1) from the previous segment's dense output, u in
    closed form."""

    def rhs(t, x, sol):
        return A0 @ x + A1 @ sol.delayed(t, H1) + B @ offgrid_u(t - H2)

    return solve_method_of_steps(
        rhs, lambda s: C, C, constant_delay_breakpoints([H1], 8.0), rtol=rtol, atol=atol
    )


def test_reference_solver_is_converged():
    """The reference at rtol 1e-13 agrees with one at rtol 3e-14 to 1e-11: its own error is far
    below the errors measured against it."""
    a, b = offgrid_reference(), offgrid_reference(3e-14, 1e-15)
    ts = np.linspace(0.0, 8.0, 401)
    assert np.abs(a(ts) - b(ts)).max() <= 1e-11
    # and it solves the equation it claims to: x' - f small along the dense output
    t = 5.4321
    x = a(t)
    eps = 1e-5
    xdot = (a(t + eps) - a(t - eps)) / (2 * eps)
    f = A0 @ x + A1 @ a(t - H1) + B @ offgrid_u(t - H2)
    assert np.abs(xdot - f).max() <= 1e-8


def test_offgrid_delays_against_method_of_steps():
    """State delay 0.737 and input delay 1.313 at dt = 0.01 (neither on the grid): the error
    at every grid time up to t = 8 is below dt^4 = 1e-8 times max|x|; each halving of dt from
    0.04 divides it by about 16 (12 to 21); and u observed on the grid is the multisine."""
    ref = offgrid_reference()
    errors = grid_errors(offgrid_dict(), ref, [0.04, 0.02, 0.01], every=0.04, t_end=8.0)
    scale = np.abs(ref(np.linspace(0, 8, 801))).max()
    assert errors[-1] <= 1e-8 * scale, errors
    for coarse, fine in itertools.pairwise(errors):
        assert 12.0 <= coarse / fine <= 21.0, errors
    tr = simulate(load_scenario(offgrid_dict()))
    u = np.array([offgrid_u(t) for t in tr.t])
    np.testing.assert_allclose(tr.u, u, rtol=0, atol=1e-13)


def test_offgrid_history_between_grid_points():
    """`Trajectory.at` at times between grid points (including delayed times a delay off the
    grid produces) matches the reference to O(dt^4)."""
    ref = offgrid_reference()
    tr = simulate(load_scenario(offgrid_dict()))
    ts = np.array([0.737, 1.313, 2.0503, 3.7777, 6.2631, 7.9949])
    x, dx = tr.at(ts)
    np.testing.assert_allclose(x, ref(ts).T, rtol=0, atol=1e-8)
    eps = 1e-6
    dref = (ref(ts + eps) - ref(ts - eps)).T / (2 * eps)
    np.testing.assert_allclose(dx, dref, rtol=0, atol=1e-6)


def test_offgrid_jump_costs_the_order_but_stays_bounded():
    """The documented limit: when x jumps at 0 (past (0.5, -0.5), x0 = (1, 0)) and the delay
    0.737 is off the grid, the step that straddles t = 0.737 integrates a jump of
    A1 x(t - 0.737) with RK4's Simpson weights (1/6, 4/6, 1/6), an O(dt) error whose constant
    depends on where in the step the jump falls. The error is then first order: below 0.2 dt
    at dt = 0.04 ... 0.005 (reference: the method of steps, which splits at 0.737 exactly)."""
    d = offgrid_dict()
    d["initial"] = {"past": [0.5, -0.5], "x0": [1.0, 0.0]}

    def rhs(t, x, sol):
        return A0 @ x + A1 @ sol.delayed(t, H1) + B @ offgrid_u(t - H2)

    ref = solve_method_of_steps(
        rhs, lambda s: np.array([0.5, -0.5]), [1.0, 0.0], constant_delay_breakpoints([H1], 8.0)
    )
    dts = [0.04, 0.02, 0.01, 0.005]
    errors = grid_errors(d, ref, dts, every=0.04, t_end=8.0)
    for dt, e in zip(dts, errors, strict=True):
        assert e <= 0.2 * dt, (dt, e)
    assert errors[-1] < errors[0] / 4


# =========================================================================================
# time-varying delay
# =========================================================================================
HV = dict(mean=0.8, amplitude=0.3, omega=1.1, phase=0.4)  # |h'| <= 0.33 < 1
OMEGA_V = np.array([1.3, 2.1])
AMP_V = np.array([1.0, -1.3 / 2.1])  # u, u', u'' vanish at t = 0


def h_of_t(t):
    return HV["mean"] + HV["amplitude"] * math.sin(HV["omega"] * t + HV["phase"])


def varying_dict() -> dict:
    return {
        "name": "varying",
        "dt": 0.01,
        "duration": 8.0,
        "params": {"h": dict(HV)},
        "terms": [
            {"delay": 0.0, "A": A0.tolist(), "B": B.tolist()},
            {"delay": "h", "A": A1.tolist()},
        ],
        "input": {"kind": "multisine", "amplitude": AMP_V.tolist(), "omega": OMEGA_V.tolist()},
        "initial": {"past": C.tolist(), "x0": C.tolist()},
    }


@functools.cache
def varying_reference():
    """x' = A0 x + A1 x(t - h(t)) + B u(t), h(t) = 0.8 + 0.3 sin(1.1 t + 0.4), by the method of
    steps on segments [xi_k, xi_k+1] with xi_k+1 - h(xi_k+1) = xi_k (brentq): on each segment
    the delayed time t - h(t) lies in the previous one, read from its dense output; DOP853 at
    rtol 1e-13."""

    def rhs(t, x, sol):
        u = np.array([np.sum(AMP_V * np.sin(OMEGA_V * t))])
        return A0 @ x + B @ u + A1 @ sol.delayed(t, h_of_t(t))

    return solve_method_of_steps(rhs, lambda s: C, C, varying_delay_breakpoints(h_of_t, 8.0))


def test_time_varying_delay_against_method_of_steps():
    """A sine delay (rate up to 0.33): error at dt = 0.01 below 1e-8 max|x|, and about 16 times
    smaller per halving of dt; info["truth"] is h(t)."""
    ref = varying_reference()
    d = varying_dict()
    errors = grid_errors(d, ref, [0.04, 0.02, 0.01], every=0.04, t_end=8.0)
    scale = np.abs(ref(np.linspace(0, 8, 801))).max()
    assert errors[-1] <= 1e-8 * scale, errors
    for coarse, fine in itertools.pairwise(errors):
        assert 12.0 <= coarse / fine <= 21.0, errors
    d["unknown"] = {"h": {"min": 0.0, "max": 2.0}}
    tr = simulate(load_scenario(d))
    np.testing.assert_allclose(tr.truth[:, 0], [h_of_t(t) for t in tr.t], rtol=0, atol=1e-14)


# =========================================================================================
# distributed delays
# =========================================================================================
K_UNIFORM = 0.8


def uniform_kernel_dict() -> dict:
    """x' = -x + k int_0^1 x(t - xi) dxi, x = 0.5 for t < 0, x(0) = 1."""
    return {
        "name": "kernel_uniform",
        "dt": 0.01,
        "duration": 6.0,
        "terms": [{"delay": 0.0, "A": [[-1.0]]}],
        "kernels": [{"from": 0.0, "to": 1.0, "weight": "uniform", "A": [[K_UNIFORM]]}],
        "initial": {"past": [0.5], "x0": [1.0]},
    }


@functools.cache
def uniform_kernel_reference():
    """The augmented DDE: with Y(t) = int_{t-1}^t x(s) ds, x' = -x + k Y and Y' = x(t) - x(t-1),
    Y(0) = int_{-1}^0 0.5 = 0.5; solved by the method of steps (segments of length 1, x(t - 1)
    from the previous segment's dense output, the past's 0.5 on the first), DOP853 at 1e-13.
    Only x is returned."""

    def past(s):
        return np.array([0.5, 0.5 * (s + 1.0)])  # Y before 0 is never read; x's past is 0.5

    def rhs(t, z, sol):
        x_lag = sol.delayed(t, 1.0)[0]
        return np.array([-z[0] + K_UNIFORM * z[1], z[0] - x_lag])

    full = solve_method_of_steps(rhs, past, [1.0, 0.5], constant_delay_breakpoints([1.0], 6.0))
    return lambda s: full(s)[:1]


PW_XI, PW_VALUE = [0.2, 0.6, 1.0], [0.5, 1.5, 0.25]
AK = np.array([[0.6, -0.4], [0.3, 0.5]])
#: a table initial function for the kernel test: linear pieces, corners on every grid used
PAST_T = [-1.0, -0.6, -0.3, 0.0]
PAST_X = [[0.0, 0.2], [1.0, -0.5], [0.4, 0.4], [0.5, -0.5]]


def pw_weight(xi):
    return np.interp(xi, PW_XI, PW_VALUE)


def pw_kernel_dict(table_past: bool = False) -> dict:
    """Two states, int_0.2^1 w(xi) AK x(t - xi) dxi with w piecewise linear through
    (0.2, 0.5), (0.6, 1.5), (1.0, 0.25); x jumps at 0; the past constant or a table."""
    past = {"t": PAST_T, "x": PAST_X} if table_past else [0.5, -0.5]
    return {
        "name": "kernel_pw",
        "dt": 0.01,
        "duration": 5.0,
        "terms": [{"delay": 0.0, "A": A0.tolist()}],
        "kernels": [
            {"from": 0.2, "to": 1.0, "weight": {"xi": PW_XI, "value": PW_VALUE}, "A": AK.tolist()}
        ],
        "initial": {"past": past, "x0": [1.0, 0.0]},
    }


@functools.cache
def pw_kernel_reference(table_past: bool = False):
    """Method of steps on segments of length 0.2 (= the kernel's lower end, so x(t - xi) for
    xi >= 0.2 lies in earlier segments); the kernel term integrated by Gauss-Legendre on the
    dense output (and the initial function), split at s = 0, the segment ends, the weight's
    corner and the table's corners; DOP853 at 1e-13."""
    px = np.array(PAST_X)

    def past(s):
        if table_past:
            return np.array([np.interp(s, PAST_T, px[:, j]) for j in range(2)])
        return np.array([0.5, -0.5])

    def rhs(t, x, sol):
        y = kernel_integral(
            sol, t, 0.2, 1.0, pw_weight, corners=PW_XI, past_corners=PAST_T if table_past else ()
        )
        return A0 @ x + AK @ y

    return solve_method_of_steps(rhs, past, [1.0, 0.0], constant_delay_breakpoints([0.2], 5.0))


@pytest.mark.parametrize("case", ["uniform", "piecewise_linear", "piecewise_linear_table_past"])
def test_kernel_against_independent_solution(case):
    """Distributed delays: at dt = 0.01 the error is below 1e-8 (RK4's O(dt^4)); the observed
    order over dt = 0.1, 0.05, 0.02, 0.01 is 4 within 0.3. With a table past the kernel also
    integrates the initial function's linear pieces (exactly, in the core)."""
    if case == "uniform":
        d, ref, t_end = uniform_kernel_dict(), uniform_kernel_reference(), 6.0
    else:
        table = case.endswith("table_past")
        d, ref, t_end = pw_kernel_dict(table), pw_kernel_reference(table), 5.0
    dts = [0.1, 0.05, 0.02, 0.01]
    errors = grid_errors(d, ref, dts, every=0.1, t_end=t_end)
    assert errors[-1] <= 1e-8, errors
    slope = observed_order(dts, errors)
    assert abs(slope - 4.0) <= 0.3, (errors, slope)


def test_kernel_reference_quadrature_against_closed_form():
    """The reference's kernel quadrature on a known function: int_0.2^1 w(xi) e^{-(t - xi)}
    dxi for a dense-output stand-in equal to e^{-s} (exact integral by mpmath)."""

    class Fake:
        n = 1
        starts, ends = [0.0], [3.0]

        def __call__(self, s):
            return np.exp(-np.atleast_1d(s))[None, :]

    mpmath.mp.dps = 30
    t = 1.7
    f = lambda xi: mpmath.mpf(float(pw_weight(float(xi)))) * mpmath.exp(-(t - xi))  # noqa: E731
    exact = float(mpmath.quad(f, [0.2, 0.6, 1.0]))
    got = kernel_integral(Fake(), t, 0.2, 1.0, pw_weight, corners=PW_XI)[0]
    assert abs(got - exact) <= 1e-14


# =========================================================================================
# forcing and per-equation delays
# =========================================================================================
FA, FW, FP = np.array([0.5, -1.0]), 2.0, 0.3
HF = 0.6


def forcing_dict() -> dict:
    """x' = A0 x + A1 x(t - 0.6) + W(t), W(t) = (0.5, -1) sin(2 t + 0.3); x jumps at 0."""
    return {
        "name": "forcing",
        "dt": 0.01,
        "duration": 6.0,
        "terms": [{"delay": 0.0, "A": A0.tolist()}, {"delay": HF, "A": A1.tolist()}],
        "forcing": {"amplitude": FA.tolist(), "omega": FW, "phase": FP},
        "initial": {"past": [0.5, -0.5], "x0": [1.0, 0.0]},
    }


@functools.cache
def forcing_reference():
    """Method of steps on segments of length 0.6, the jump of x at 0 seen as the past (left)
    on the first segment and x0 from the second; DOP853 at rtol 1e-13."""

    def rhs(t, x, sol):
        return A0 @ x + A1 @ sol.delayed(t, HF) + FA * math.sin(FW * t + FP)

    return solve_method_of_steps(
        rhs, lambda s: np.array([0.5, -0.5]), [1.0, 0.0], constant_delay_breakpoints([HF], 6.0)
    )


H44 = (0.52, 0.88)  # on every grid compared: x jumps at 0


def model44_dict() -> dict:
    """Model (44): equation j uses its own delay, x_j' = (A0 x)_j + (A1 x(t - h_j))_j."""
    return {
        "name": "model44",
        "dt": 0.01,
        "duration": 6.0,
        "params": {"ha": H44[0], "hb": H44[1]},
        "terms": [{"delay": 0.0, "A": A0.tolist()}, {"delay": ["ha", "hb"], "A": A1.tolist()}],
        "initial": {"past": [0.5, -0.5], "x0": [1.0, 0.0]},
    }


@functools.cache
def model44_reference():
    """Method of steps with breaking points at every sum of 0.52 and 0.88, segments at most
    0.52 long; row j of A1 multiplies x(t - h_j) read from earlier segments; DOP853 at 1e-13."""

    def rhs(t, x, sol):
        xa, xb = sol.delayed(t, H44[0]), sol.delayed(t, H44[1])
        return A0 @ x + np.array([A1[0] @ xa, A1[1] @ xb])

    return solve_method_of_steps(
        rhs, lambda s: np.array([0.5, -0.5]), [1.0, 0.0], constant_delay_breakpoints(H44, 6.0)
    )


@pytest.mark.parametrize("case", ["forcing", "model44"])
def test_forcing_and_per_equation_delays(case):
    """Against the method-of-steps references: below 1e-8 at dt = 0.01, and about 16 times
    smaller per halving of dt from 0.04 (12 to 21)."""
    d, ref = (
        (forcing_dict(), forcing_reference())
        if case == "forcing"
        else (model44_dict(), model44_reference())
    )
    errors = grid_errors(d, ref, [0.04, 0.02, 0.01], every=0.04, t_end=6.0)
    assert errors[-1] <= 1e-8, errors
    for coarse, fine in itertools.pairwise(errors):
        assert 12.0 <= coarse / fine <= 21.0, errors


def test_forcing_is_observed():
    """With forcing the observation carries w = W(t) at the grid times, and Trajectory.w too."""
    env = delay_env.DelayIdEnv(forcing_dict())
    obs, _ = env.reset(seed=1)
    assert "w" in obs
    for _ in range(37):
        obs, *_ = env.step(np.zeros(0))
        t = obs["t"][0]
        np.testing.assert_allclose(obs["w"], FA * math.sin(FW * t + FP), rtol=0, atol=1e-15)
    tr = simulate(load_scenario(forcing_dict()))
    np.testing.assert_allclose(tr.w, FA[None] * np.sin(FW * tr.t[:, None] + FP), atol=1e-15)


def test_model44_differs_from_a_common_delay():
    """Per-equation delays really act per equation: the solution differs from the one where
    both equations use 0.52 (a wiring mistake would make them equal)."""
    d = model44_dict()
    same = copy.deepcopy(d)
    same["params"]["hb"] = H44[0]
    a = simulate(load_scenario(d)).x
    b = simulate(load_scenario(same)).x
    assert np.abs(a - b).max() > 1e-2


# =========================================================================================
# residual and its sensitivity
# =========================================================================================
def test_residual_vanishes_at_the_truth_and_jacobian_matches_differences():
    """Delta(t, theta*) = x'(t) - f(t, theta*) is zero at the truth (to rounding), and the
    core's d f / d theta matches central differences of f in theta (eq. 35)."""
    d = scenario_to_dict(load_scenario("example3"))
    tr = simulate(load_scenario(d))
    steps = np.arange(1500, 9000, 500)
    truth = tr.truth[0]
    assert np.abs(tr.residual(truth, steps)).max() <= 1e-12
    theta = np.array([-0.7, 1.23])
    f, jac = tr.rhs(theta, steps)
    for c in range(theta.size):
        e = np.zeros_like(theta)
        e[c] = 1e-6
        fp, _ = tr.rhs(theta + e, steps)
        fm, _ = tr.rhs(theta - e, steps)
        np.testing.assert_allclose(jac[:, :, c], (fp - fm) / 2e-6, rtol=1e-5, atol=1e-7)


# =========================================================================================
# more of the format against independent solutions
# =========================================================================================
def test_example3_table_past_against_method_of_steps():
    """Example 3 (two states, delay 1, an initial function that is a table: a square traced
    in 2 s, linear between samples): against the method of steps with breaking points at
    every half second (the table's corners, shifted by the delay), at dt = 0.0125 within 1e-8,
    and about 16 times better per halving of dt from 0.05 (grids that hold the corners: a
    corner between grid points would cost the order, as any jump does)."""
    sc = load_scenario("example3")
    ts_past = np.array(sc.initial.past_t)
    xs_past = np.array(sc.initial.past_x)

    def past(s):
        return np.array([np.interp(s, ts_past, xs_past[:, j]) for j in range(2)])

    A_0 = np.array([[-1.0, 0.0], [0.0, -1.0]])
    A_h = np.array([[0.0, 1.0], [-1.0, 0.0]])

    def rhs(t, x, sol):
        return A_0 @ x + A_h @ sol.delayed(t, 1.0)

    ref = solve_method_of_steps(rhs, past, [1.0, 0.0], constant_delay_breakpoints([0.5], 6.0))
    d = scenario_to_dict(sc)
    errors = grid_errors(d, ref, [0.05, 0.025, 0.0125], every=0.05, t_end=6.0)
    assert errors[-1] <= 1e-8, errors
    for coarse, fine in itertools.pairwise(errors):
        assert 12.0 <= coarse / fine <= 21.0, errors


KERNEL_INPUTS = {
    "multisine": {
        "kind": "multisine",
        "amplitude": [1.0, 0.4],
        "omega": [1.3, 3.1],
        "phase": [0.2, -1.0],
    },
    "piecewise_constant": {"kind": "piecewise_constant", "amplitude": 1.0, "hold": 0.3},
    "step_with_past": {"kind": "step", "value": [2.0], "at": 0.35, "past": [-1.0]},
    "multisine_with_past": {
        "kind": "multisine",
        "amplitude": [1.0],
        "omega": [2.0],
        "phase": [0.5],
        "past": [0.3],
    },
}


@pytest.mark.parametrize("name", sorted(KERNEL_INPUTS))
def test_kernel_of_the_input_against_quadrature(name):
    """x' = int_0.1^0.9 w(xi) 1.5 u(t - xi) dxi (a kernel on the input only, w piecewise
    linear): the core integrates the input in closed form, so x'(t_k) (stored at every grid
    point) equals the integral by scipy quad, split at the weight's corner and the input's
    jumps (at 0 with ``past``), to 1e-12, whatever dt."""
    xi_w, v_w = [0.1, 0.4, 0.9], [1.0, -0.5, 2.0]
    d = {
        "name": "kernel_input",
        "dt": 0.01,
        "duration": 3.0,
        "states": 1,
        "inputs": 1,
        "kernels": [{"from": 0.1, "to": 0.9, "weight": {"xi": xi_w, "value": v_w}, "B": [[1.5]]}],
        "input": KERNEL_INPUTS[name],
    }
    tr = simulate(load_scenario(d), seed=2)
    sig = tr.signal
    jumps = [float(j) for j in sig.jump_t.ravel() if np.isfinite(j)]
    if sig.past is not None:
        jumps.append(0.0)
    from scipy.integrate import quad

    for k in range(0, tr.t.size, 13):
        t = tr.t[k]
        cuts = sorted({t - x for x in xi_w} | {j for j in jumps if t - 0.9 < j < t - 0.1})
        total = 0.0
        for a, b in itertools.pairwise(cuts):
            total += quad(
                lambda s, t=t: np.interp(t - s, xi_w, v_w) * 1.5 * sig.value(s)[0],
                a,
                b,
                epsabs=1e-14,
                epsrel=1e-13,
                limit=200,
            )[0]
        assert abs(tr.xdot[k, 0] - total) <= 1e-12, (t, tr.xdot[k, 0], total)


@pytest.mark.parametrize(
    "omega",
    [
        1.0,
        1e-5,
        1e-9,
        1e-200,
        0.0,
    ],
)
def test_kernel_of_a_slow_sine_input(omega):
    """x' = int_0^1 xi u(t - xi) dxi with u = sin(omega t + 0.5): x'(t_k) equals the integral
    by scipy quad to 1e-12 for every omega, slow sines (a valid multisine, or a smooth_random
    draw with omega_min = 0) included."""
    from scipy.integrate import quad

    d = {
        "name": "slow_sine",
        "dt": 0.01,
        "duration": 1.0,
        "states": 1,
        "inputs": 1,
        "kernels": [
            {
                "from": 0.0,
                "to": 1.0,
                "weight": {"xi": [0.0, 1.0], "value": [0.0, 1.0]},
                "B": [[1.0]],
            }
        ],
        "input": {"kind": "multisine", "amplitude": [1.0], "omega": [omega], "phase": [0.5]},
    }
    tr = simulate(load_scenario(d))
    for k in (0, 37, 50, 100):
        t = tr.t[k]
        exact = quad(
            lambda s, t=t: (t - s) * math.sin(omega * s + 0.5),
            t - 1.0,
            t,
            epsabs=1e-14,
            epsrel=1e-12,
        )[0]
        assert abs(tr.xdot[k, 0] - exact) <= 1e-12, (t, tr.xdot[k, 0], exact)


def test_time_varying_coefficients_against_method_of_steps():
    """Matrix entries from a table parameter (piecewise linear in t) and a sine parameter,
    one written "-name": x' = [[-a(t), 0.5], [0.3, -1]] x + [[0, 0], [b(t), 0]] x(t - 0.6),
    a a table through (0, 1), (2, 2), (4, 0.5), b = 0.5 + 0.4 sin(1.7 t); against the method
    of steps (breaking points also at the table's corners 2 and 4)."""

    def a_of(t):
        return float(np.interp(t, [0, 2, 4], [1.0, 2.0, 0.5]))

    def b_of(t):
        return 0.5 + 0.4 * math.sin(1.7 * t)

    d = {
        "name": "coef",
        "dt": 0.01,
        "duration": 6.0,
        "params": {
            "a": {"t": [0.0, 2.0, 4.0], "value": [1.0, 2.0, 0.5]},
            "b": {"mean": 0.5, "amplitude": 0.4, "omega": 1.7},
        },
        "terms": [
            {"delay": 0.0, "A": [["-a", 0.5], [0.3, -1.0]]},
            {"delay": 0.6, "A": [[0.0, 0.0], ["b", 0.0]]},
        ],
        "initial": {"past": [0.5, -0.5], "x0": [1.0, 0.0]},
    }

    def rhs(t, x, sol):
        xd = sol.delayed(t, 0.6)
        return np.array([-a_of(t) * x[0] + 0.5 * x[1], 0.3 * x[0] - x[1] + b_of(t) * xd[0]])

    ref = solve_method_of_steps(
        rhs,
        lambda s: np.array([0.5, -0.5]),
        [1.0, 0.0],
        constant_delay_breakpoints([0.6], 6.0, extra=[2.0, 4.0]),
    )
    errors = grid_errors(d, ref, [0.04, 0.02, 0.01], every=0.04, t_end=6.0)
    assert errors[-1] <= 1e-8, errors
    # the table's kinks sit on the grid, so the order survives them
    for coarse, fine in itertools.pairwise(errors):
        assert 12.0 <= coarse / fine <= 21.0, errors


def test_unknown_kernel_truth_residual_and_jacobian():
    """A kernel unknown on a grid of 3 points: info truth is the weight at those points; the
    residual vanishes at the truth (the weight is linear between the grid points, so the
    hat-function expansion of (59)-(60) is exact); d f / d w_g matches central differences."""
    d = {
        "name": "kernel_grid",
        "dt": 0.01,
        "duration": 3.0,
        "terms": [{"delay": 0.0, "A": [[-1.0]]}],
        "kernels": [
            {
                "name": "k",
                "from": 0.0,
                "to": 1.0,
                "weight": {"xi": [0.0, 0.5, 1.0], "value": [0.2, 1.0, 0.4]},
                "A": [[0.5]],
            }
        ],
        "initial": {"past": [1.0]},
        "unknown": {"k": {"grid": 3, "min": -2.0, "max": 2.0}},
    }
    sc = load_scenario(d)
    assert sc.unknown_names == ("k[0]", "k[1]", "k[2]")
    tr = simulate(sc)
    np.testing.assert_array_equal(tr.truth[0], [0.2, 1.0, 0.4])
    steps = np.arange(10, 300, 7)
    assert np.abs(tr.residual(tr.truth[0], steps)).max() <= 1e-11
    theta = np.array([0.1, 0.5, -0.3])
    f, jac = tr.rhs(theta, steps)
    for c in range(3):
        e = np.zeros(3)
        e[c] = 1e-6
        fd = (tr.rhs(theta + e, steps)[0] - tr.rhs(theta - e, steps)[0]) / 2e-6
        np.testing.assert_allclose(jac[:, :, c], fd, rtol=1e-6, atol=1e-9)


def test_observed_xdot_is_the_right_derivative_at_a_delayed_jump():
    """Example 1: x(t - 1) jumps at t = 1 (from the past 0 to x0 = 1), so x'(1-) and x'(1+)
    differ by a1 = 1; the observed xdot at t = 1 is x'(1+) = a0 x(1) + a1 x(0) = -0.5 x(1) + 1,
    and just before it the left formula -0.5 x(t) holds."""
    env = gym.make("delay_env/Example1-v0")
    env.reset(seed=0)
    for _ in range(999):
        obs, *_ = env.step(np.array([1.0]))
    assert obs["xdot"][0] == pytest.approx(-0.5 * obs["x"][0], abs=1e-12)
    obs, *_ = env.step(np.array([1.0]))
    assert obs["t"][0] == pytest.approx(1.0)
    assert obs["xdot"][0] == pytest.approx(-0.5 * obs["x"][0] + 1.0, abs=1e-12)
