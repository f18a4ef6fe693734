"""The nonlinear built-in scenarios against an independent solver, and their Jacobians.

For each of ``mackey_glass``, ``hutchinson`` and ``saturation`` the right-hand side is written
here again by hand in numpy (the parameter values read from the scenario, so the test follows
the file), solved by the method of steps of `reference_solutions` (scipy DOP853 at rtol 1e-13)
and compared with the simulation core, which compiles the file's ``rhs`` text:

- at dt = 1e-3 over the scenario's whole duration, within 1e-8 at every grid point (the
  references take about 2 s each, so every scenario runs in full);
- the observed order of RK4 on a span of four delays: 4, on grids that hold the breaking points
  (every dt divides the delay). The grids are coarser than dt = 1e-3: at dt <= 2e-3 the error
  is already at the reference's own floor (about 1e-12), where no slope can be read;
- the residual Delta(t, theta) = x'(t) - f(t, x, theta) (32) vanishes at the truth, and its
  sensitivity d Delta / d theta (35), from the core, matches central differences of Delta in
  theta, at the truth and 10 % away from it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import numpy as np
import pytest
from reference_solutions import (
    Solution,
    constant_delay_breakpoints,
    observed_order,
    solve_method_of_steps,
)

from delay_env import load_scenario, simulate
from delay_env.plant import Trajectory
from delay_env.signals import InputSignal

#: the grid of the full-duration comparison
DT = 1e-3
#: max |x_env - x_ref| allowed on it
FULL_TOLERANCE = 1e-8
#: the episode's input (the saturation plant's smooth random u)
SEED = 0

#: rhs(t, x, sol) of the reference solver, given the scenario's params and the realised input
ReferenceRhs = Callable[[float, np.ndarray, Solution], np.ndarray]


def mackey_glass_rhs(p: dict[str, float], signal: InputSignal) -> ReferenceRhs:
    def rhs(t: float, x: np.ndarray, sol: Solution) -> np.ndarray:
        y = sol.delayed(t, p["tau"])
        # x' = beta x(t - tau) / (1 + x(t - tau)^m) - gamma x
        return p["beta"] * y / (1.0 + y ** p["m"]) - p["gamma"] * x

    return rhs


def hutchinson_rhs(p: dict[str, float], signal: InputSignal) -> ReferenceRhs:
    def rhs(t: float, x: np.ndarray, sol: Solution) -> np.ndarray:
        y = sol.delayed(t, p["tau"])
        # x' = r x (1 - x(t - tau) / K)
        return p["r"] * x * (1.0 - y / p["K"])

    return rhs


def saturation_rhs(p: dict[str, float], signal: InputSignal) -> ReferenceRhs:
    def rhs(t: float, x: np.ndarray, sol: Solution) -> np.ndarray:
        # x' = a x + b tanh(u(t - h)), u the episode's realised input
        return p["a"] * x + p["b"] * np.tanh(signal.value(t - p["h"]))

    return rhs


@dataclasses.dataclass(frozen=True)
class Case:
    """A built-in nonlinear scenario and how it is checked.

    Attributes
    ----------
    rhs : callable
        Builds the hand-written right-hand side from the params and the realised input.
    delay : str
        The parameter that is the (constant) delay: the breaking points are its multiples.
    order_dts : tuple of float
        Grids of the order check, coarsest first; each divides the delay and the coarsest.
    """

    rhs: Callable[[dict[str, float], InputSignal], ReferenceRhs]
    delay: str
    order_dts: tuple[float, ...]


CASES = {
    "mackey_glass": Case(mackey_glass_rhs, "tau", (0.032, 0.016, 0.008, 0.004)),
    "hutchinson": Case(hutchinson_rhs, "tau", (0.08, 0.04, 0.02, 0.01)),
    "saturation": Case(saturation_rhs, "h", (0.05, 0.025, 0.0125, 0.00625)),
}


def constant_params(name: str) -> dict[str, float]:
    """The scenario's [params] as name -> value (all constants in these scenarios)."""
    params = load_scenario(name).params
    assert all(p.kind == "constant" for p in params), params
    return {p.name: p.value for p in params}


@functools.cache
def episode(name: str) -> tuple[Trajectory, Solution]:
    """The scenario simulated at dt = `DT` over its duration, and the reference solution of its
    hand-written right-hand side over the same span (with the same realised input)."""
    sc = dataclasses.replace(load_scenario(name), dt=DT)
    assert sc.n_steps == round(sc.duration / DT)
    tr = simulate(sc, seed=SEED)
    assert tr.t.size == sc.n_steps + 1
    case, p = CASES[name], constant_params(name)
    past = np.asarray(sc.initial.past_x[0], dtype=np.float64)
    assert not sc.initial.past_t, "a constant initial function"
    ref = solve_method_of_steps(
        case.rhs(p, tr.signal),
        lambda s: past,
        sc.initial.x0,
        constant_delay_breakpoints([p[case.delay]], sc.duration),
    )
    return tr, ref


def assert_same_input(a: InputSignal, b: InputSignal) -> None:
    """The reference was solved with `a`'s input; a trajectory compared with it must have it."""
    for field in ("const", "amplitude", "omega", "phase", "jump_t", "jump_v"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


# =========================================================================================
# against the independent solution
# =========================================================================================
@pytest.mark.parametrize("name", sorted(CASES))
def test_against_method_of_steps_over_the_whole_episode(name):
    """max_k |x(t_k) - x_ref(t_k)| <= 1e-8 at dt = 1e-3, every grid point of the scenario's
    duration (measured: about 1e-12 for all three)."""
    tr, ref = episode(name)
    assert tr.t[-1] == pytest.approx(load_scenario(name).duration)
    error = float(np.abs(tr.x - ref(tr.t).T).max())
    assert error <= FULL_TOLERANCE, error


@pytest.mark.parametrize("name", sorted(CASES))
def test_observed_order_is_four(name):
    """Errors against the reference at the times of the coarsest grid, on a span of four
    delays, for dt halving three times: the slope of log(error) against log(dt) is 4 within
    0.2 (measured 3.998-4.004), and every halving divides the error by 12 to 21 (about 16)."""
    sc, case = load_scenario(name), CASES[name]
    reference_tr, ref = episode(name)
    delay = constant_params(name)[case.delay]
    span = 4.0 * delay
    coarsest = case.order_dts[0]
    errors = []
    for dt in case.order_dts:
        stride = int(round(coarsest / dt))
        assert abs(stride * dt - coarsest) < 1e-12 and abs(delay / dt - round(delay / dt)) < 1e-9
        tr = simulate(dataclasses.replace(sc, dt=dt), seed=SEED, duration=span)
        assert tr.t.size == round(span / dt) + 1
        assert_same_input(tr.signal, reference_tr.signal)
        sel = np.arange(0, tr.t.size, stride)
        errors.append(float(np.abs(tr.x[sel] - ref(tr.t[sel]).T).max()))
    slope = observed_order(case.order_dts, errors)
    assert 3.8 <= slope <= 4.2, (errors, slope)
    ratios = [coarse / fine for coarse, fine in zip(errors[:-1], errors[1:], strict=True)]
    assert all(12.0 <= r <= 21.0 for r in ratios), (errors, ratios)


# =========================================================================================
# the residual and its sensitivity
# =========================================================================================
def probe_steps(name: str, delay_now: float) -> np.ndarray:
    """About 20 grid steps spread over the episode after its first h_max, none of whose times
    t or t - `delay_now` is within 5 dt of a breaking point (a multiple of the true delay,
    where a derivative of x jumps and differences would straddle the jump)."""
    sc, tr = load_scenario(name), episode(name)[0]
    true_delay = constant_params(name)[CASES[name].delay]
    times = np.linspace(sc.h_max, sc.duration, 22)[1:-1] + 0.0137
    steps = np.round(times / DT).astype(np.int64)
    for t in tr.t[steps]:
        for s in (t, t - delay_now):
            gap = abs(s / true_delay - round(s / true_delay)) * true_delay
            assert gap >= 5 * DT, (name, t, s)
    return steps


@pytest.mark.parametrize("scale", [1.0, 1.1])
@pytest.mark.parametrize("name", sorted(CASES))
def test_jacobian_matches_central_differences_of_the_residual(name, scale):
    """At theta = truth (where Delta vanishes, to 1e-12) and at 1.1 truth: the core's
    d Delta / d theta = -d f / d theta (35) matches (Delta(theta + eps e_c) -
    Delta(theta - eps e_c)) / (2 eps), eps = 1e-6 |theta_c|, within 1e-6 relative (measured:
    at most 3e-8)."""
    tr = episode(name)[0]
    sc = tr.scenario
    theta = scale * tr.truth[0]
    steps = probe_steps(name, theta[sc.unknown_names.index(CASES[name].delay)])
    if scale == 1.0:
        assert np.abs(tr.residual(theta, steps)).max() <= 1e-12
    _, df_dtheta = tr.rhs(theta, steps)
    for c in range(theta.size):
        eps = 1e-6 * abs(theta[c])
        e = np.zeros_like(theta)
        e[c] = eps
        differences = (tr.residual(theta + e, steps) - tr.residual(theta - e, steps)) / (2 * eps)
        np.testing.assert_allclose(
            -df_dtheta[:, :, c], differences, rtol=1e-6, atol=1e-9, err_msg=sc.unknown_names[c]
        )
