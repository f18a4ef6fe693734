"""Known signals: every input kind of ``docs/scenarios.md``, time-varying parameters, and the
compiled core's view of them.

Each input kind is checked against its formula (written out here from ``docs/scenarios.md``, not
taken from the implementation), its derivative against central differences, its determinism
from the seed, ``past``, and the kind's own promise (``smooth_random`` bounded by its amplitude,
``piecewise_constant`` jumping on the dt grid). The core's input (the observed u, u' and the
delayed u inside the plant) is compared with the Python `InputSignal` it was packed from.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import delay_env
from delay_env import load_scenario, simulate
from delay_env.signals import param_rate, param_value, realise_input

P = 2  # input channels in these tests
DT = 0.01
H = 1.0  # the input delay of the test plants (h_max)


def scenario_dict(input_table: dict, *, duration: float = 5.0, dt: float = DT) -> dict:
    """x' = -x + B u(t - 1) with two inputs, and the given [input] table."""
    return {
        "name": "signals",
        "dt": dt,
        "duration": duration,
        "params": {"h": H},
        "terms": [{"delay": 0.0, "A": [[-1.0]]}, {"delay": "h", "B": [[1.0, -0.5]]}],
        "input": input_table,
    }


INPUTS = {
    "zero": {"kind": "zero"},
    "constant": {"kind": "constant", "value": [0.7, -1.2]},
    "step": {"kind": "step", "value": [1.5, -0.25], "at": 0.73},
    "multisine": {
        "kind": "multisine",
        "amplitude": [[1.0, 0.3], [0.5, -0.2]],
        "omega": [[1.1, 3.7], [0.4, 2.9]],
        "phase": [[0.0, 0.5], [1.0, -2.0]],
    },
    "smooth_random": {
        "kind": "smooth_random",
        "amplitude": [1.0, 2.5],
        "components": 6,
        "omega_min": 0.3,
        "omega_max": 2.2,
    },
    "piecewise_constant": {"kind": "piecewise_constant", "amplitude": [1.0, 0.4], "hold": 0.37},
}


def realise(name_or_table, seed=0, *, duration=5.0, dt=DT):
    table = INPUTS[name_or_table] if isinstance(name_or_table, str) else name_or_table
    sc = load_scenario(scenario_dict(table, duration=duration, dt=dt))
    rng = np.random.default_rng(seed)
    sig = realise_input(sc.input, sc.inputs, rng, t_start=-sc.h_max, t_end=sc.duration, dt=sc.dt)
    return sc, sig


def expected(name: str, sig, t: np.ndarray):
    """u(t) and u'(t), shape (len(t), p), from docs/scenarios.md's definition of each kind (the
    random kinds' drawn constants read from the realised signal)."""
    tt = t[:, None]
    if name == "zero":
        return np.zeros((t.size, P)), np.zeros((t.size, P))
    if name == "constant":
        v = np.array(INPUTS["constant"]["value"])
        return np.broadcast_to(v, (t.size, P)), np.zeros((t.size, P))
    if name == "step":
        v = np.array(INPUTS["step"]["value"])
        return np.where(tt >= INPUTS["step"]["at"], v, 0.0), np.zeros((t.size, P))
    if name in ("multisine", "smooth_random"):
        if name == "multisine":
            a, w, ph = (np.array(INPUTS["multisine"][k]) for k in ("amplitude", "omega", "phase"))
        else:
            a, w, ph = sig.amplitude, sig.omega, sig.phase
        arg = w[None] * t[:, None, None] + ph[None]
        return (a[None] * np.sin(arg)).sum(-1), (a[None] * w[None] * np.cos(arg)).sum(-1)
    if name == "piecewise_constant":
        u = np.zeros((t.size, P))
        for m in range(P):
            for tj, v in zip(sig.jump_t[m], sig.jump_v[m], strict=True):
                if np.isfinite(tj):
                    u[t >= tj, m] = v
        return u, np.zeros((t.size, P))
    raise AssertionError(name)


def away_from_jumps(sig, t, margin):
    """Times farther than `margin` from every jump (finite differences straddle none)."""
    jumps = sig.jump_t[np.isfinite(sig.jump_t)]
    if jumps.size == 0:
        return t
    d = np.abs(t[:, None] - jumps[None, :]).min(axis=1)
    return t[d > margin]


# =========================================================================================
# every kind: formula and finite differences
# =========================================================================================
@pytest.mark.parametrize("name", sorted(INPUTS))
def test_value_and_derivative_follow_the_formula(name):
    """value(t) and derivative(t) on [-h_max, duration] (negative times included) equal the
    kind's formula; scalar t gives shape (p,), an array (T, p)."""
    sc, sig = realise(name, seed=11)
    t = np.linspace(-sc.h_max, sc.duration, 1237)
    u, du = expected(name, sig, t)
    np.testing.assert_allclose(sig.value(t), u, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sig.derivative(t), du, rtol=0, atol=1e-13)
    assert sig.value(0.3).shape == (P,) and sig.derivative(0.3).shape == (P,)
    assert sig.value(t).shape == (t.size, P)


@pytest.mark.parametrize("name", sorted(INPUTS))
def test_derivative_matches_finite_differences(name):
    """derivative(t) = (u(t + e) - u(t - e)) / 2e (e = 1e-5) to 1e-8 away from the jumps."""
    sc, sig = realise(name, seed=5)
    eps = 1e-5
    t = away_from_jumps(sig, np.linspace(-sc.h_max, sc.duration, 997), 2 * eps)
    fd = (sig.value(t + eps) - sig.value(t - eps)) / (2 * eps)
    np.testing.assert_allclose(sig.derivative(t), fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", ["smooth_random", "piecewise_constant"])
def test_random_kinds_are_deterministic_from_the_seed(name):
    """The same generator seed gives the same signal bit for bit; another seed another one;
    ``[input] seed`` fixes the signal whatever the episode's generator."""
    _, a = realise(name, seed=42)
    _, b = realise(name, seed=42)
    _, c = realise(name, seed=43)
    t = np.linspace(-1.0, 5.0, 501)
    assert np.array_equal(a.value(t), b.value(t))
    assert np.array_equal(a.derivative(t), b.derivative(t))
    assert not np.array_equal(a.value(t), c.value(t))
    fixed = dict(INPUTS[name], seed=1234)
    _, d = realise(fixed, seed=1)
    _, e = realise(fixed, seed=2)
    assert np.array_equal(d.value(t), e.value(t))


@pytest.mark.parametrize("name", sorted(INPUTS))
def test_past_makes_the_input_constant_before_zero(name):
    """With ``past`` u(t) = past and u'(t) = 0 for every t < 0; from t = 0 on the kind's
    formula is unchanged."""
    table = dict(INPUTS[name], past=[0.25, -3.0])
    sc, sig = realise(table, seed=7)
    _, plain = realise(name, seed=7)
    t_neg = np.linspace(-sc.h_max, -1e-9, 301)
    np.testing.assert_array_equal(sig.value(t_neg), np.broadcast_to([0.25, -3.0], (301, P)))
    np.testing.assert_array_equal(sig.derivative(t_neg), np.zeros((301, P)))
    t_pos = np.linspace(0.0, sc.duration, 301)
    np.testing.assert_array_equal(sig.value(t_pos), plain.value(t_pos))
    np.testing.assert_array_equal(sig.derivative(t_pos), plain.derivative(t_pos))


def test_smooth_random_bounded_by_amplitude():
    """|u_m(t)| <= amplitude_m for 40 seeds on a fine grid of [-h_max, duration]; the drawn
    frequencies lie in [omega_min, omega_max], the weights are positive and sum to the
    amplitude (so the bound holds for every t, not only on the grid)."""
    amp = np.array(INPUTS["smooth_random"]["amplitude"])
    t = np.linspace(-H, 5.0, 6001)
    for seed in range(40):
        _, sig = realise("smooth_random", seed=seed)
        assert np.all(np.abs(sig.value(t)) <= amp[None] * (1 + 1e-12))
        assert sig.omega.shape == (P, 6)
        assert np.all((sig.omega >= 0.3) & (sig.omega <= 2.2))
        assert np.all(sig.amplitude > 0)
        np.testing.assert_allclose(np.abs(sig.amplitude).sum(axis=1), amp, rtol=1e-14)


def test_piecewise_constant_jumps_on_the_dt_grid():
    """Jump times are multiples of dt (so the integrator's steps never straddle one), levels
    lie in [-amplitude, amplitude], the gaps between jumps are hold * [0.5, 1.5] up to the
    rounding to the grid, they go on to the episode's end, and u' = 0 everywhere."""
    amp = np.array(INPUTS["piecewise_constant"]["amplitude"])
    hold = INPUTS["piecewise_constant"]["hold"]
    for dt in (0.01, 0.005, 0.02):
        for seed in range(10):
            sc, sig = realise("piecewise_constant", seed=seed, dt=dt)
            for m in range(P):
                tj = sig.jump_t[m][np.isfinite(sig.jump_t[m])]
                k = tj / dt
                assert np.all(np.abs(k - np.round(k)) <= 1e-9)
                # exactly the grid times the core computes, k * dt
                assert np.array_equal(tj, np.round(k) * dt)
                assert np.all(np.abs(sig.jump_v[m][: tj.size]) <= amp[m])
                gaps = np.diff(tj)
                assert np.all(gaps >= 0.5 * hold - dt - 1e-12)
                assert np.all(gaps <= 1.5 * hold + dt + 1e-12)
                assert sc.duration - tj[-1] <= 1.5 * hold + dt
            t = np.linspace(-sc.h_max, sc.duration, 1001)
            assert np.all(sig.derivative(t) == 0.0)


def test_piecewise_constant_levels_cover_the_whole_history():
    """The docstring promises random levels "from before -h_max to the episode's end": the
    first jump must be at or before -h_max, so every u(t) with t >= -h_max is a drawn level."""
    for seed in range(50):
        sc, sig = realise("piecewise_constant", seed=seed)
        assert np.all(sig.jump_t[:, 0] <= -sc.h_max), (seed, sig.jump_t[:, 0])


def test_step_at_zero_by_default():
    """``step`` without ``at`` jumps at 0 (u(0) is already the new value)."""
    sc, sig = realise({"kind": "step", "value": [2.0, -1.0]})
    assert np.array_equal(sig.value(np.array([-1e-9, 0.0, 1.0])), [[0, 0], [2, -1], [2, -1]])


# =========================================================================================
# the compiled core sees the same input
# =========================================================================================
@pytest.mark.parametrize("name", sorted(INPUTS))
def test_observed_input_is_the_realised_signal(name):
    """The env's observed u and u' (evaluated in the compiled core from the packed signal) equal
    the `InputSignal` handed over in ``info["model"]["input"]`` at every grid time, bit for bit
    up to rounding; a jump at a grid time is observed from its right (the new level)."""
    env = delay_env.DelayIdEnv(scenario_dict(INPUTS[name], duration=3.0))
    obs, info = env.reset(seed=3)
    sig = info["model"]["input"]
    ts, us, dus = [obs["t"][0]], [obs["u"]], [obs["udot"]]
    done = False
    while not done:
        obs, _, term, trunc, _ = env.step(np.zeros(0))
        done = term or trunc
        ts.append(obs["t"][0]), us.append(obs["u"]), dus.append(obs["udot"])
    ts = np.array(ts)
    np.testing.assert_allclose(np.array(us), sig.value(ts), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.array(dus), sig.derivative(ts), rtol=0, atol=1e-13)


@pytest.mark.parametrize("with_past", [False, True])
def test_core_integrates_a_delayed_piecewise_constant_input_exactly(with_past):
    """x' = u1(t - 1) (B = [1, 0]) with a piecewise-constant input whose jumps lie on the grid:
    every RK4 step sees a constant integrand, so x(t_k) is the exact integral
    int_0^t_k u1(s - 1) ds (computed here piece by piece from the signal) to rounding. With
    ``past`` the delayed input is the constant past for t < 1."""
    table = dict(INPUTS["piecewise_constant"])
    if with_past:
        table["past"] = [0.6, 0.0]
    d = scenario_dict(table, duration=4.0)
    d["terms"] = [{"delay": "h", "B": [[1.0, 0.0]]}]
    tr = simulate(load_scenario(d), seed=9)
    sig = tr.signal

    def integral(t_end):
        # int_{-1}^{t_end - 1} u1, exactly: u1 is constant between its jumps (and before 0
        # with past)
        lo, hi = -H, t_end - H
        cuts = [lo, hi] + [tj for tj in sig.jump_t[0] if lo < tj < hi]
        if with_past and lo < 0.0 < hi:
            cuts.append(0.0)
        cuts = sorted(cuts)
        return sum((b - a) * sig.value(0.5 * (a + b))[0] for a, b in itertools.pairwise(cuts))

    exact = np.array([integral(t) for t in tr.t[::7]])
    np.testing.assert_allclose(tr.x[::7, 0], exact, rtol=0, atol=1e-12)
    if with_past:
        early = tr.t <= 1.0
        np.testing.assert_allclose(tr.x[early, 0], 0.6 * tr.t[early], rtol=0, atol=1e-13)


def test_core_integrates_a_delayed_multisine_to_fourth_order():
    """x' = u1(t - 1) for the multisine: x(t) = int_{-1}^{t-1} u1 in closed form
    (sum a/w (cos(w s + phi) evaluated)); RK4 (Simpson on this integrand) errs O(dt^4)."""
    a, w, ph = (np.array(INPUTS["multisine"][k])[0] for k in ("amplitude", "omega", "phase"))
    d = scenario_dict(INPUTS["multisine"], duration=4.0)
    d["terms"] = [{"delay": "h", "B": [[1.0, 0.0]]}]

    def exact(t):
        lo, hi = -H, t - H
        return np.sum(a / w * (np.cos(w * lo + ph) - np.cos(w * hi + ph)))

    errs = []
    for dt in (0.02, 0.01):
        d["dt"] = dt
        tr = simulate(load_scenario(d))
        errs.append(np.abs(tr.x[:, 0] - [exact(t) for t in tr.t]).max())
    assert errs[1] <= 1e-8
    assert 12.0 <= errs[0] / errs[1] <= 21.0, errs


# =========================================================================================
# time-varying parameters
# =========================================================================================
def test_param_value_and_rate():
    """A sine parameter is mean + amplitude sin(omega t + phase) with rate amplitude omega
    cos(...); a table is linear between its points and constant outside them, its rate the
    slope of the segment to the right (0 outside); both rates match central differences."""
    d = scenario_dict({"kind": "zero"})
    d["params"] = {
        "h": {"mean": 1.0, "amplitude": 0.3, "omega": 2.0, "phase": 0.5},
        "g": {"t": [0.0, 1.0, 3.0], "value": [1.0, 1.4, 0.4]},
    }
    d["terms"] = [{"delay": "h", "A": [["g"]]}]
    sc = load_scenario(d)
    h, g = sc.param("h"), sc.param("g")
    for t in np.linspace(-1.0, 4.0, 53):
        assert param_value(h, t) == pytest.approx(1.0 + 0.3 * math.sin(2.0 * t + 0.5), abs=1e-15)
        assert param_rate(h, t) == pytest.approx(0.6 * math.cos(2.0 * t + 0.5), abs=1e-15)
        assert param_value(g, t) == pytest.approx(float(np.interp(t, [0, 1, 3], [1, 1.4, 0.4])))
        eps = 1e-6
        for prm in (h, g):
            fd = (param_value(prm, t + eps) - param_value(prm, t - eps)) / (2 * eps)
            if prm is g and min(abs(t - 0.0), abs(t - 1.0), abs(t - 3.0)) < 2 * eps:
                continue
            assert param_rate(prm, t) == pytest.approx(fd, abs=1e-7)
    assert param_rate(g, 0.0) == pytest.approx(0.4)  # right derivative at a breakpoint
    assert param_rate(g, 3.5) == 0.0 and param_rate(g, -0.5) == 0.0
