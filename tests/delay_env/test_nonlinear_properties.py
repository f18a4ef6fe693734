"""Properties of generated right-hand sides (``rhs``, model (23)) over random parameter values.

Four fixed structures (templates) are drawn with random parameter values, delays, initial
functions, inputs and guesses. Values are run-time arguments of the generated code, so however
many examples hypothesis draws, each template compiles once: the registry of compiled code
(`delay_env.compiled_rhs._COMPILED`, keyed by structure) gains one entry per template.

- ``mackey_glass``: x0' = b x0(t - tau) / (1 + x0(t - tau)^m) - g x0, a table initial
  function, x0 jumping at 0 or not;
- ``coupled``: x0' = -a x0 + c x1(t - (h + e sin(w t))), x1' = -k x1 + d tanh(x0(t - h)), a
  delay that varies in time (|e w| < 1) next to a constant one;
- ``saturation``: x0' = a x0 + b tanh(u0(t - h)), a smooth random input behind the delay;
- ``linear``: x0' = a0 x0 + a1 x0(t - h) + b u0(t - g), written both as ``rhs`` and as
  ``[[terms]]`` (the generated path against the interpreted linear core).

Each plant stays bounded for every drawn value: Mackey-Glass stays in (0, x_max] (x' >= -g x,
x' <= b - g x), the coupled plant's tanh and decay bound x1 and then x0, the saturation's
tanh bounds its forcing (a <= 0.5 over 2 s grows at most e), the linear plant has
a0 < -|a1|.

Where the delay of a state is constant it is drawn on the dt grid, and so are the initial
function's corners: the breaking points (where a derivative of x jumps) are then grid points,
and RK4 keeps its order. Off the grid, the step that straddles a breaking point costs the order
(`test_core.py`'s documented limit: a kink of f costs O(dt^2) locally, about 2e-8 here; a jump
of x at 0 costs O(dt)). The time-varying delay's breaking points cannot be put on the grid, so
the coupled plant starts x1 at its equilibrium: x1 is then C^1 everywhere and f0 sees x1's
first breaking point (x1'' jumps at h) only as a jump of its second derivative, an O(dt^3)
local error.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_solutions import Solution, constant_delay_breakpoints, solve_method_of_steps
from scipy.optimize import brentq

from delay_env import compiled_rhs, load_scenario, simulate
from delay_env.plant import Trajectory
from delay_env.signals import InputSignal

#: the grid of every episode
DT = 1e-3
#: every episode's length
DURATION = 2.0
#: max |x_env - x_ref| over the grid (see `test_the_env_matches_the_method_of_steps`)
REFERENCE_TOLERANCE = 1e-9
#: the Jacobian against central differences (see `test_the_jacobian_matches_central_...`)
JACOBIAN_RTOL, JACOBIAN_ATOL = 1e-6, 1e-9
#: the generated path against the linear core (see `test_linear_rhs_equals_the_terms`)
LINEAR_TOLERANCE = 1e-12
#: propagations of a breaking point through the delays the coupled reference splits at
BREAKPOINT_DEPTH = 5
#: ... and that the Jacobian's probes keep away from (x' and x'' may jump there)
PROBE_DEPTH = 2
#: no delayed time of a Jacobian probe lies within this of a jump of x' or x'
PROBE_MARGIN = 5 * DT


def _floats(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


def _grid_times(low: float, high: float) -> st.SearchStrategy[float]:
    """Times k dt in [low, high] (k an integer): breaking points they make fall on the grid."""
    return st.integers(round(low / DT), round(high / DT)).map(lambda k: k * DT)


def _unknown(draw, value: float, spread: float = 0.5) -> dict[str, float]:
    """Bounds (1 -+ spread) value and a guess drawn between them."""
    low, high = sorted((value * (1.0 - spread), value * (1.0 + spread)))
    return {"guess": draw(_floats(low, high)), "min": low, "max": high}


def _signed(draw, low: float, high: float) -> float:
    """A value of magnitude in [low, high]: away from 0, where a plant may sit at rest (x = 0
    for all t, which any right-hand side odd in x matches) and relative steps vanish."""
    return draw(st.sampled_from((-1.0, 1.0))) * draw(_floats(low, high))


@st.composite
def _table_past(draw, low: float, high: float) -> dict:
    """A piecewise-linear initial function: 2 to 4 samples on the grid of [-1.5, 0], 0.1 to
    0.5 s apart (a steeper past, e.g. a slope of 500 over one step, makes x(t - tau)'s higher
    derivatives large enough for RK4's own O(dt^4) error to reach 4e-9)."""
    gaps = draw(st.lists(st.integers(100, 500), min_size=1, max_size=3))
    steps, times = 0, [0.0]
    for gap in gaps:
        steps += gap
        times.insert(0, -steps * DT)
    return {"t": times, "x": [[draw(_floats(low, high))] for _ in times]}


def _episode(name: str, params: dict, rhs: list[str], **keys) -> dict:
    return {"name": name, "dt": DT, "duration": DURATION, "params": params, "rhs": rhs, **keys}


# =========================================================================================
# the templates: scenario dicts, hand-written references, where x' jumps
# =========================================================================================
MACKEY_GLASS_RHS = ["b * x0(t - tau) / (1 + x0(t - tau)**m) - g * x0"]


@st.composite
def mackey_glass_scenarios(draw) -> dict:
    params = {
        "b": draw(_floats(0.5, 3.0)),
        "g": draw(_floats(0.2, 2.0)),
        "m": draw(_floats(2.0, 10.0)),
        "tau": draw(_grid_times(0.2, 1.2)),
    }
    past = draw(_table_past(0.1, 2.0))
    x0 = draw(_floats(0.1, 2.0)) if draw(st.booleans()) else past["x"][-1][0]
    unknown = {name: _unknown(draw, params[name]) for name in ("b", "g", "m", "tau")}
    return _episode(
        "mg_template", params, MACKEY_GLASS_RHS, initial={"past": past, "x0": [x0]}, unknown=unknown
    )


def mackey_glass_reference(d: dict, signal: InputSignal) -> Solution:
    p, past_t, past_x = d["params"], *_table(d)

    def rhs(t: float, x: np.ndarray, sol: Solution) -> np.ndarray:
        y = sol.delayed(t, p["tau"])
        # (23): x' = b x(t - tau) / (1 + x(t - tau)^m) - g x
        return p["b"] * y / (1.0 + y ** p["m"]) - p["g"] * x

    reached = [
        c + k * p["tau"]
        for c in past_t[:-1]
        for k in range(1, math.ceil((DURATION - c) / p["tau"]) + 1)
    ]
    return solve_method_of_steps(
        rhs,
        lambda s: np.array([np.interp(s, past_t, past_x)]),
        d["initial"]["x0"],
        constant_delay_breakpoints([p["tau"]], DURATION, reached),
    )


def _table(d: dict) -> tuple[np.ndarray, np.ndarray]:
    """The table initial function's times and its (one state's) values."""
    past = d["initial"]["past"]
    return np.asarray(past["t"]), np.asarray(past["x"])[:, 0]


def mackey_glass_lags(p: dict) -> list[Callable[[float], float]]:
    return [lambda t: p["tau"]]


COUPLED_RHS = [
    "-a * x0 + c * x1(t - (h + e * sin(w * t)))",
    "-k * x1 + d * tanh(x0(t - h))",
]


@st.composite
def coupled_scenarios(draw) -> dict:
    w = draw(_floats(0.5, 4.0))
    e = draw(_floats(0.02, min(0.2, 0.7 / w)))  # |e w| <= 0.7: rate below 1 at 1.2 e too
    h = draw(_grid_times(max(0.3, 1.5 * e + 0.1), 0.8))  # 0.8 h - 1.2 e > 0 at the bounds
    params = {
        "a": draw(_floats(0.5, 2.0)),
        "c": _signed(draw, 0.3, 1.5),
        "d": _signed(draw, 0.3, 1.5),
        "e": e,
        "h": h,
        "k": draw(_floats(0.5, 2.0)),
        "w": w,
    }
    x0 = _signed(draw, 0.2, 2.0)  # x0 = 0 would start at the equilibrium x = 0
    x1 = params["d"] * math.tanh(x0) / params["k"]  # x1' = 0 on [0, h]: x1 is C^1
    unknown = {name: _unknown(draw, params[name]) for name in ("a", "c")}
    unknown.update({name: _unknown(draw, params[name], 0.2) for name in ("e", "h")})
    return _episode(
        "coupled_template", params, COUPLED_RHS, initial={"past": [x0, x1]}, unknown=unknown
    )


def coupled_lags(p: dict) -> list[Callable[[float], float]]:
    return [lambda t: p["h"] + p["e"] * math.sin(p["w"] * t), lambda t: p["h"]]


def coupled_reference(d: dict, signal: InputSignal) -> Solution:
    p = d["params"]
    varying, constant = coupled_lags(p)

    def rhs(t: float, x: np.ndarray, sol: Solution) -> np.ndarray:
        y1 = sol.delayed(t, varying(t))[1]
        y0 = sol.delayed(t, constant(t))[0]
        # (23): x0' = -a x0 + c x1(t - (h + e sin(w t))), x1' = -k x1 + d tanh(x0(t - h))
        return np.array([-p["a"] * x[0] + p["c"] * y1, -p["k"] * x[1] + p["d"] * math.tanh(y0)])

    past = np.asarray(d["initial"]["past"], dtype=np.float64)
    # past BREAKPOINT_DEPTH passages the solution is smooth enough for DOP853 to step over
    breaking = propagated_breakpoints([0.0], [varying, constant], BREAKPOINT_DEPTH)
    breakpoints = refined_segments(breaking, p["h"] - p["e"])
    return solve_method_of_steps(rhs, lambda s: past, past, breakpoints)


def propagated_breakpoints(
    seeds: list[float], lags: list[Callable[[float], float]], depth: int
) -> set[float]:
    """`seeds` and the times their breaking points reach through the delays `lags`, up to
    `depth` passages, before the episode's end.

    A breaking point xi is followed, for each delay d(t) (rate below 1, so t - d(t) increases),
    by the time t whose delayed time is xi: the root of t - d(t) = xi. Each passage raises the
    order of the jumping derivative by one (a jump of x' at xi is a kink of x(t - d) there)."""
    points, frontier = set(seeds), set(seeds)
    for _ in range(depth):
        frontier = {round(_next_breakpoint(xi, lag), 13) for xi in frontier for lag in lags}
        frontier = {xi for xi in frontier if xi < DURATION}
        points |= frontier
    return points


def refined_segments(points: set[float], shortest: float) -> np.ndarray:
    """0, the `points` in (0, duration) and the duration, with pieces added so that no segment
    is longer than the `shortest` delay (the method of steps reads every delayed value from an
    earlier segment)."""
    edges = sorted({0.0, DURATION} | {xi for xi in points if 0.0 < xi < DURATION})
    refined = [edges[0]]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        pieces = math.ceil((b - a) / shortest - 1e-12)
        refined.extend(a + (b - a) * np.arange(1, pieces + 1) / pieces)
    return np.asarray(refined)


def _next_breakpoint(xi: float, lag: Callable[[float], float]) -> float:
    high = xi + 1.0
    while high - lag(high) <= xi:
        high += 1.0
    return brentq(lambda t: t - lag(t) - xi, xi, high, xtol=1e-15, rtol=4 * np.finfo(float).eps)


SATURATION_RHS = ["a * x0 + b * tanh(u0(t - h))"]


@st.composite
def saturation_scenarios(draw) -> dict:
    params = {
        "a": draw(_floats(-2.0, 0.5)),
        "b": _signed(draw, 0.5, 3.0),
        "h": draw(_floats(0.05, 1.0)),  # any value: u is smooth, x's past is never read
    }
    if abs(params["a"]) < 0.05:
        params["a"] = 0.05  # a relative 10 % step of a stays a step
    signal = {
        "kind": "smooth_random",
        "amplitude": draw(_floats(1.0, 6.0)),
        "components": draw(st.integers(2, 8)),
        "omega_min": 0.3,
        "omega_max": 3.0,
    }
    initial = {"past": [draw(_floats(-1.0, 1.0))], "x0": [draw(_floats(-2.0, 2.0))]}
    unknown = {name: _unknown(draw, params[name]) for name in ("a", "b", "h")}
    return _episode(
        "saturation_template",
        params,
        SATURATION_RHS,
        inputs=1,
        input=signal,
        initial=initial,
        unknown=unknown,
    )


def saturation_reference(d: dict, signal: InputSignal) -> Solution:
    p = d["params"]

    def rhs(t: float, x: np.ndarray, sol: Solution) -> np.ndarray:
        # (23): x' = a x + b tanh(u(t - h)), u the episode's realised input
        return p["a"] * x + p["b"] * np.tanh(signal.value(t - p["h"]))

    past = np.asarray(d["initial"]["past"], dtype=np.float64)
    return solve_method_of_steps(
        rhs, lambda s: past, d["initial"]["x0"], constant_delay_breakpoints([], DURATION)
    )


def saturation_lags(p: dict) -> list[Callable[[float], float]]:
    return []  # no delayed state: u is smooth everywhere


LINEAR_RHS = ["a0 * x0 + a1 * x0(t - h) + b * u0(t - g)"]
LINEAR_TERMS = [
    {"delay": 0.0, "A": [["a0"]]},
    {"delay": "h", "A": [["a1"]]},
    {"delay": "g", "B": [["b"]]},
]


@st.composite
def linear_scenarios(draw) -> dict:
    a0 = draw(_floats(-3.0, -1.0))
    params = {
        "a0": a0,
        "a1": _signed(draw, 0.1, 0.8 * abs(a0)),
        "b": _signed(draw, 0.3, 2.0),
        "g": draw(_floats(0.05, 1.0)),
        "h": draw(_floats(0.1, 1.0)),  # off the grid too: both paths take the same steps
    }
    sines = 2
    signal = {
        "kind": "multisine",
        "amplitude": [_signed(draw, 0.2, 2.0) for _ in range(sines)],
        "omega": [draw(_floats(0.3, 4.0)) for _ in range(sines)],
        "phase": [draw(_floats(0.0, 2 * math.pi)) for _ in range(sines)],
    }
    past = draw(_table_past(-1.0, 1.0))
    initial = {"past": past, "x0": [_signed(draw, 0.2, 1.0)]}
    unknown = {name: _unknown(draw, params[name]) for name in ("a1", "b", "g", "h")}
    return _episode(
        "linear_template",
        params,
        LINEAR_RHS,
        inputs=1,
        input=signal,
        initial=initial,
        unknown=unknown,
    )


def linear_lags(p: dict) -> list[Callable[[float], float]]:
    return [lambda t: p["h"]]


@dataclass(frozen=True)
class Template:
    """A fixed structure drawn with random values.

    Attributes
    ----------
    scenarios : SearchStrategy of dict
        Scenario dicts of this structure (a fresh dict per example).
    reference : callable or None
        ``reference(d, signal)``: the method of steps' solution of the hand-written right-hand
        side, with the episode's realised input; None for the linear template (checked
        against the linear core instead).
    lags : callable
        ``lags(params)``: the delays d(t) of the delayed states (for the Jacobian's probes).
    examples : int
        Examples per property (the reference costs about 0.2 to 1.5 s each).
    """

    scenarios: st.SearchStrategy[dict]
    reference: Callable[[dict, InputSignal], Solution] | None
    lags: Callable[[dict], list[Callable[[float], float]]]
    examples: int


TEMPLATES = {
    "mackey_glass": Template(
        mackey_glass_scenarios(), mackey_glass_reference, mackey_glass_lags, 10
    ),
    "coupled": Template(coupled_scenarios(), coupled_reference, coupled_lags, 5),
    "saturation": Template(saturation_scenarios(), saturation_reference, saturation_lags, 10),
    "linear": Template(linear_scenarios(), None, linear_lags, 10),
}
WITH_REFERENCE = [name for name, template in TEMPLATES.items() if template.reference]


# =========================================================================================
# helpers of the properties
# =========================================================================================
def structure_key(d: dict) -> str:
    return load_scenario(d).nonlinear.structure.key


def assert_one_structure(keys: set[str], before: set[str]) -> None:
    """Every example had the same structure, it is compiled, and nothing else was compiled
    while the examples ran (``before``: the registry's keys before them)."""
    assert len(keys) == 1, keys
    registry = set(compiled_rhs._COMPILED)
    assert keys <= registry, (keys, registry)
    assert registry - before <= keys, registry - before


def low_order_breakpoints(d: dict, lags: list[Callable[[float], float]]) -> np.ndarray:
    """Where x' or x'' may jump: 0 and the table initial function's corners (x' jumps there,
    x too at 0 when x0 differs from the past), and where they reach through the true delays
    `lags` once or twice (a kink of x(t - d), so a jump of x'' or, after a jump of x, of x')."""
    past = d["initial"]["past"]
    corners = past["t"][:-1] if isinstance(past, dict) else []
    return np.asarray(sorted(propagated_breakpoints([0.0, *corners], lags, PROBE_DEPTH)))


def probe_steps(tr: Trajectory, lags: list[Callable[[float], float]], jumps) -> np.ndarray:
    """About 20 grid steps spread over the episode, none of whose delayed times t - d(t) lies
    within `PROBE_MARGIN` of the `jumps` of x' or x'' (`low_order_breakpoints`).

    Near a jump of x' the sensitivity to a delay, -x'(t - d), jumps too and differences in the
    delay straddle it; in a step that holds a jump of x'', the history's cubic has a third
    derivative of about the jump / dt (5e3 measured), and a plain central difference's
    truncation error (eps^2 / 6 times that third derivative) reached 1e-7."""
    steps = np.arange(13, tr.t.size, 97)
    keep = [
        k
        for k in steps
        if all(np.abs(tr.t[k] - lag(tr.t[k]) - jumps).min() > PROBE_MARGIN for lag in lags)
    ]
    assert len(keep) >= 10, keep  # the jumps are few and isolated: most steps stay
    return np.asarray(keep, dtype=np.int64)


def extrapolated_difference(
    tr: Trajectory, theta: np.ndarray, c: int, steps: np.ndarray
) -> np.ndarray:
    """d f / d theta_c at `steps` by central differences, Richardson-extrapolated:
    (4 D(eps / 2) - D(eps)) / 3, D(eps) = (f(theta + eps e_c) - f(theta - eps e_c)) / (2 eps),
    eps = 1e-5 max(|theta_c|, 1). Shape (len(steps), n).

    The eps^2 term of D's error goes: what is left is O(eps^4) and the rounding, about
    1e-16 |f| / eps. (A plain D at eps = 1e-5 was 1.3e-8 off where x' = -5 makes
    d^3 f / d tau^3 large; at eps = 6e-8, for |h| = 0.06, its rounding was 8e-9.)"""
    eps = 1e-5 * max(abs(theta[c]), 1.0)

    def central(width: float) -> np.ndarray:
        step = np.zeros_like(theta)
        step[c] = width
        return (tr.rhs(theta + step, steps)[0] - tr.rhs(theta - step, steps)[0]) / (2 * width)

    return (4.0 * central(eps / 2) - central(eps)) / 3.0


def with_theta(d: dict, names: list[str], theta: np.ndarray) -> dict:
    """`d`'s params with the unknowns set to theta."""
    return dict(d["params"], **dict(zip(names, theta.tolist(), strict=True)))


# =========================================================================================
# the properties
# =========================================================================================
@pytest.mark.parametrize("name", WITH_REFERENCE)
def test_the_env_matches_the_method_of_steps(name):
    """max_k |x(t_k) - x_ref(t_k)| <= 1e-9 at every grid point of a 2 s episode, dt = 1e-3,
    x_ref the method of steps (DOP853 at rtol 1e-13, split at the breaking points) of the
    right-hand side written here by hand.

    Tolerance: on smooth pieces RK4's error at dt = 1e-3 is about 1e-12 (the built-in
    scenarios', `test_nonlinear_accuracy.py`), the reference's own about the same; fast
    Mackey-Glass plants (m near 10) and the coupled plant's O(dt^3) steps over its off-grid
    breaking points (module docstring) add some. Measured over 80, 80 and 30 examples:
    median 3e-13 to 8e-13, at most 1.4e-10 (Mackey-Glass), 2e-12 (saturation, coupled). An off-grid
    kink (2e-8), a past with a slope of 500 (4e-9) or a wrong sign fails.
    """
    template = TEMPLATES[name]
    before, keys = set(compiled_rhs._COMPILED), set()

    @settings(max_examples=template.examples, deadline=None)
    @given(d=template.scenarios, seed=st.integers(0, 2**31 - 1))
    def check(d, seed):
        tr = simulate(load_scenario(d), seed=seed)
        keys.add(tr.scenario.nonlinear.structure.key)
        assert tr.t[-1] == pytest.approx(DURATION) and tr.t.size == round(DURATION / DT) + 1
        ref = template.reference(d, tr.signal)
        error = float(np.abs(tr.x - ref(tr.t).T).max())
        assert np.isfinite(tr.x).all() and error <= REFERENCE_TOLERANCE, error

    check()
    assert_one_structure(keys, before)


@pytest.mark.parametrize("name", sorted(TEMPLATES))
def test_the_jacobian_matches_central_differences(name):
    """At theta = truth (where the residual x' - f (32) vanishes, to 1e-12), at 1.1 truth and
    at the drawn guess: the core's d f / d theta (35) matches central differences of f in
    theta_c (`extrapolated_difference`), for every unknown (delays included), within 1e-6
    relative and 1e-9 absolute, at about 20 probes (`probe_steps`).

    Tolerance: the differences' error is O(eps^4) plus rounding, about 1e-16 |f| / eps
    (1e-11 |f|); the history's Hermite interpolant is C^1, so a difference across a grid
    point stays smooth; the probes' delayed times keep away from the jumps of x' and x''.
    Measured over 100 examples per template: at most 6e-8 relative, 4 % of the allowed
    difference; a wrong sign of one column fails.
    """
    template = TEMPLATES[name]
    before, keys = set(compiled_rhs._COMPILED), set()

    @settings(max_examples=template.examples, deadline=None)
    @given(d=template.scenarios, seed=st.integers(0, 2**31 - 1))
    def check(d, seed):
        tr = simulate(load_scenario(d), seed=seed)
        sc = tr.scenario
        keys.add(sc.nonlinear.structure.key)
        names = list(sc.unknown_names)
        truth = tr.truth[0]
        guess = np.array([d["unknown"][n]["guess"] for n in names])
        jumps = low_order_breakpoints(d, template.lags(d["params"]))
        for theta in (truth, 1.1 * truth, guess):
            lags = template.lags(with_theta(d, names, theta))
            steps = probe_steps(tr, lags, jumps)
            if theta is truth:
                assert np.abs(tr.residual(theta, steps)).max() <= 1e-12
            _, df_dtheta = tr.rhs(theta, steps)
            for c, unknown in enumerate(names):
                np.testing.assert_allclose(
                    df_dtheta[:, :, c],
                    extrapolated_difference(tr, theta, c, steps),
                    rtol=JACOBIAN_RTOL,
                    atol=JACOBIAN_ATOL,
                    err_msg=unknown,
                )

    check()
    assert_one_structure(keys, before)


def as_terms(d: dict) -> dict:
    """The linear template's dict with its ``rhs`` written as ``[[terms]]``."""
    out = copy.deepcopy(d)
    out.pop("rhs")
    out["name"] = d["name"] + "_terms"
    out["terms"] = copy.deepcopy(LINEAR_TERMS)
    return out


def test_linear_rhs_equals_the_terms():
    """The linear template as ``rhs`` (generated code, nonlinear lookups) and as ``[[terms]]``
    (the interpreted linear core): x and x' agree within 1e-12 at every grid point, f and
    d f / d theta at 20 steps at the truth, 1.1 truth and the guess within 1e-12 and 1e-11.

    Tolerance: both integrate the same equations with the same steps and the same history
    lookups, so they differ only by the order of floating-point operations (measured over
    60 examples: x within 2e-16, d f / d theta within 2e-14); the delays are drawn off the
    grid too, where the sides of the interpolation matter."""
    before, keys = set(compiled_rhs._COMPILED), set()

    @settings(max_examples=TEMPLATES["linear"].examples, deadline=None)
    @given(d=TEMPLATES["linear"].scenarios, seed=st.integers(0, 2**31 - 1))
    def check(d, seed):
        generated = simulate(load_scenario(d), seed=seed)
        interpreted = simulate(load_scenario(as_terms(d)), seed=seed)
        keys.add(generated.scenario.nonlinear.structure.key)
        assert interpreted.scenario.nonlinear is None
        tol = LINEAR_TOLERANCE
        np.testing.assert_allclose(generated.x, interpreted.x, rtol=0, atol=tol)
        np.testing.assert_allclose(generated.xdot, interpreted.xdot, rtol=0, atol=tol)
        steps = np.arange(0, generated.t.size, 97)
        names = generated.scenario.unknown_names
        guess = np.array([d["unknown"][n]["guess"] for n in names])
        truth = generated.truth[0]
        for theta in (truth, 1.1 * truth, guess):
            f_gen, jac_gen = generated.rhs(theta, steps)
            f_int, jac_int = interpreted.rhs(theta, steps)
            np.testing.assert_allclose(f_gen, f_int, rtol=0, atol=tol)
            np.testing.assert_allclose(jac_gen, jac_int, rtol=0, atol=10 * tol)

    check()
    assert_one_structure(keys, before)


def test_each_template_is_one_structure():
    """Over examples of every template, one structure key per template and as many distinct
    keys as templates: no drawn value (a delay, an exponent, a table initial function, an
    input) enters the key, and no two templates share one."""
    seen: dict[str, set[str]] = {name: set() for name in TEMPLATES}

    @settings(max_examples=3, deadline=None)
    @given(dicts=st.tuples(*(template.scenarios for template in TEMPLATES.values())))
    def check(dicts):
        for name, d in zip(TEMPLATES, dicts, strict=True):
            seen[name].add(structure_key(d))

    check()
    assert all(len(keys) == 1 for keys in seen.values()), seen
    assert len(set().union(*seen.values())) == len(TEMPLATES), seen
