"""Tests of `delay_env.identifiability`: Lemma 1, the sensitivity Gram matrix, c1, the rank
condition (6), the input richness (9)-(10) and the verdict of `check` (section 1.1, 1.2, 4)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from strategies import valid_scenario_dicts  # this folder's (pytest puts it on sys.path)

from delay_env import load_scenario, simulate
from delay_env.identifiability import (
    IdentifiabilityReport,
    analyse_trajectory,
    check,
    commensurate_base,
    input_richness,
    jump_vectors,
    lemma1_matrix,
    rank_condition,
    sensitivity_gram,
    weak_controllability,
)


def scalar_plant(
    name, *, past=0.0, x0=0.0, input_=None, delay_on="A", unknown=None, dt=0.01, duration=5.0
):
    """x'(t) = a x(t) + 0.5 x(t - h) [+ b u(t - h)], a = -1, h = 1, as a scenario dict."""
    terms = [{"delay": 0.0, "A": [["a"]]}]
    delayed = {"delay": "h"}
    if "A" in delay_on:
        delayed["A"] = [[0.5]]
    if "B" in delay_on:
        delayed["B"] = [["b"]]
    terms.append(delayed)
    data = {
        "name": name,
        "dt": dt,
        "duration": duration,
        "params": {"a": -1.0, "h": 1.0, "b": 1.0},
        "terms": terms,
        "initial": {"past": [past], "x0": [x0]},
        "unknown": unknown or {"h": {"guess": 0.8, "min": 0.0, "max": 2.0}},
    }
    if input_ is not None:
        data["input"] = input_
    return data


def example1_dict(scale=1.0):
    return {
        "name": "example1_scaled",
        "dt": 0.001,
        "duration": 10.0,
        "params": {"a0": -0.5, "a1": 1.0, "h": 1.0},
        "terms": [{"delay": 0.0, "A": [["a0"]]}, {"delay": "h", "A": [["a1"]]}],
        "initial": {"past": [0.0], "x0": [scale]},
        "unknown": {"h": {"guess": 0.8, "min": 0.0, "max": 2.0}},
    }


@pytest.fixture(scope="module")
def example1():
    return simulate(load_scenario("example1"))


@pytest.fixture(scope="module")
def example1_report():
    return check("example1")


# ---------------------------------------------------------------------------------------
# The paper's examples
# ---------------------------------------------------------------------------------------
def test_example1_is_identifiable_once_t_exceeds_h(example1_report):
    rep = example1_report
    assert isinstance(rep, IdentifiabilityReport)
    assert rep.identifiable and rep.reasons == []
    spacing = rep.sample_step * 0.001
    # before t = h, x(t - h) is the constant initial function 0: g = 0 and f_h = 0
    assert 1.0 - 1e-12 <= rep.identifiable_from <= 1.0 + spacing + 1e-12
    assert len(rep.singular_spans) == 1
    start, end = rep.singular_spans[0]
    assert start == 0.0 and 1.0 - 2 * spacing <= end < 1.0
    assert rep.h0_singular_spans == rep.singular_spans
    assert np.isfinite(rep.c1) and rep.c1 > 0


def test_example1_windows_before_h_are_singular(example1):
    rep = analyse_trajectory(example1, window=0.4)
    before = [w for w in rep.windows if w.t_end < 1.0 - 1e-9]
    after = [w for w in rep.windows if w.t_start >= 1.0 - 1e-9]
    assert before and after
    for w in before:
        assert not w.informative and w.gram_min_eig == 0.0 and w.gram_cond == np.inf
        assert not w.h0_informative and w.h0_times is None
        assert w.c1 == np.inf  # Delta(t, h') = 0 for every h' near h
    for w in after:
        assert w.informative and w.h0_informative and np.isfinite(w.c1)


def test_example1_sensitivity_and_lemma1_vanish_before_h(example1):
    # (35): g = a1 x'(t - h) = 0 for t < h, so the Gram matrix of S = dDelta/dh is 0 there
    assert sensitivity_gram(example1, 0.0, 0.99)[0, 0] == 0.0
    assert sensitivity_gram(example1, 0.0, 2.0)[0, 0] > 0.0
    assert lemma1_matrix(example1, [0.5])[0, 0] == 0.0
    # H0(t) = <a1 x(t - h), a1 x'(t - h)> with a1 = 1
    x, dx = example1.at(0.5)
    assert lemma1_matrix(example1, [1.5])[0, 0] == pytest.approx(x[0, 0] * dx[0, 0], rel=1e-12)


@pytest.mark.parametrize("name", ["example2", "example3"])
def test_examples_2_and_3_are_identifiable(name):
    rep = check(name)
    assert rep.identifiable, rep.reasons
    assert rep.reasons == []
    assert rep.identifiable_from is not None
    assert all(np.isfinite(w.c1) for w in rep.windows if w.t_start >= rep.identifiable_from)


def test_example2_waits_for_the_state_delay():
    # x(t - h1) is the constant initial function 1 until t = h1 = 2: g_1 = a x'(t - h1) = 0
    rep = check("example2")
    assert 2.0 <= rep.identifiable_from <= 2.0 + 2 * rep.sample_step * 0.005
    assert rep.rank_condition is not None and rep.rank_condition.satisfied
    assert rep.rank_condition.base_delay == pytest.approx(1.0)
    assert rep.input_richness is None  # a smooth input has no jumps


def test_example3_from_the_start():
    rep = check("example3")
    assert rep.identifiable_from == 0.0 and rep.singular_spans == []
    assert rep.rank_condition is None  # no input


def test_lemma1_matrix_of_example2():
    tr = simulate(load_scenario("example2"), seed=3)
    a, b, h1, h2 = -0.1, 1.0, 2.0, 3.0
    times = np.array([4.0, 7.5])
    x, dx = tr.at(times - h1)
    u, du = tr.signal.value(times - h2), tr.signal.derivative(times - h2)
    expected = np.column_stack([a * a * x[:, 0] * dx[:, 0], b * b * u[:, 0] * du[:, 0]])
    np.testing.assert_allclose(lemma1_matrix(tr, times), expected, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError):
        lemma1_matrix(tr, [4.0])


def test_numbers_are_scale_invariant(example1_report):
    # a linear plant: x0 = 1000 scales x by 1000; relative thresholds see the same numbers
    big = check(example1_dict(scale=1000.0))
    ref = example1_report
    assert big.identifiable and big.identifiable_from == ref.identifiable_from
    assert big.gram_min_eig == pytest.approx(ref.gram_min_eig, rel=1e-9)
    assert big.c1_normalized == pytest.approx(ref.c1_normalized, rel=1e-9)
    assert big.c1 == pytest.approx(ref.c1 / 1000.0, rel=1e-9)
    assert big.singular_spans == ref.singular_spans


# ---------------------------------------------------------------------------------------
# Degenerate scenarios
# ---------------------------------------------------------------------------------------
def test_zero_state_without_input_is_not_identifiable():
    rep = check(scalar_plant("zero"))
    assert not rep.identifiable
    assert "x ≡ 0" in rep.reasons[0] and "no input" in rep.reasons[0]
    assert any("H0" in r for r in rep.reasons)
    assert rep.identifiable_from is None and rep.c1 == np.inf
    assert rep.singular_spans == [(0.0, rep.horizon)]
    assert all(not w.informative for w in rep.windows)
    out = json.loads(json.dumps(rep.to_dict(), allow_nan=False))
    assert out["identifiable"] is False and out["reasons"] == rep.reasons
    assert out["c1"] is None  # infinite


def test_constant_input_at_equilibrium_is_not_identifiable():
    # x* = b u / -(a + 0.5) = 2 for u = 1: x' = 0 and the delayed values equal the current ones
    data = scalar_plant(
        "rest", past=2.0, x0=2.0, delay_on="AB", input_={"kind": "constant", "value": [1.0]}
    )
    rep = check(data)
    assert not rep.identifiable
    assert "equilibrium" in rep.reasons[0] and "constant input" in rep.reasons[0]
    assert rep.sensitivity["h"] < 1e-12 and rep.c1 == np.inf
    # ... with the parameter a unknown as well, h alone still blocks
    data["unknown"] = {"h": {"min": 0.0, "max": 2.0}, "a": {"min": -3.0, "max": 0.0}}
    rep2 = check(data)
    assert not rep2.identifiable and "equilibrium" in rep2.reasons[0]
    assert rep2.sensitivity["a"] > 0.1  # a multiplies x = 2 != 0


def test_equilibrium_without_input_is_not_identifiable():
    # x' = -0.5 x + 0.5 x(t - h): every constant is an equilibrium
    data = scalar_plant("rest0", past=1.0, x0=1.0)
    data["params"]["a"] = -0.5
    rep = check(data)
    assert not rep.identifiable and "equilibrium" in rep.reasons[0]


def test_leaving_the_equilibrium_makes_it_identifiable():
    off = check(
        scalar_plant(
            "off", past=2.0, x0=3.0, delay_on="AB", input_={"kind": "constant", "value": [1.0]}
        )
    )
    assert off.identifiable and off.identifiable_from == pytest.approx(1.0)
    jumps = check(
        scalar_plant(
            "jumps",
            past=2.0,
            x0=2.0,
            delay_on="AB",
            input_={"kind": "piecewise_constant", "amplitude": 1.0, "hold": 1.0},
        )
    )
    assert jumps.identifiable
    assert jumps.input_richness is not None and jumps.input_richness.satisfied


def test_delayed_step_is_identified_through_its_jump():
    # x' = -x + u(t - h): g = u'(t - h) = 0 everywhere, the only information is the jump
    data = scalar_plant("step", delay_on="B", input_={"kind": "step", "value": [1.0], "at": 0.5})
    rep = check(data)
    assert rep.identifiable
    assert rep.sensitivity_smooth["h"] == 0.0 and rep.impulses["h"] == 1
    assert rep.identifiable_from == pytest.approx(1.5)  # at + h
    assert any("jumps" in note for note in rep.notes)


def test_collinear_unknowns_are_not_identifiable():
    data = {
        "name": "collinear",
        "dt": 0.01,
        "duration": 10.0,
        "params": {"b": 1.0, "c": 0.5},
        "terms": [
            {"delay": 0.0, "A": [[-1.0]]},
            {"delay": 1.0, "B": [["b"]]},
            {"delay": 1.0, "B": [["c"]]},
        ],
        "input": {"kind": "smooth_random", "amplitude": 1.0},
        "unknown": {"b": {"min": 0.0, "max": 2.0}, "c": {"min": 0.0, "max": 2.0}},
    }
    rep = check(data)
    assert not rep.identifiable
    assert "cannot be told apart" in rep.reasons[0]
    assert not any("rank condition (6) holds" in note for note in rep.notes)


def test_c1_of_a_linear_parameter_is_exact():
    # x' = a x + u: Delta(t, a') = (a - a') x(t), so c1_w = 1 / mean_w |x|
    data = {
        "name": "lin",
        "dt": 0.01,
        "duration": 5.0,
        "params": {"a": -1.0},
        "terms": [{"delay": 0.0, "A": [["a"]], "B": [[1.0]]}],
        "input": {"kind": "multisine", "amplitude": [1.0], "omega": [1.3]},
        "initial": {"past": [1.0], "x0": [1.0]},
        "unknown": {"a": {"min": -3.0, "max": 1.0}},
    }
    tr = simulate(load_scenario(data))
    rep = analyse_trajectory(tr, max_samples=10_000)
    assert rep.sample_step == 1
    assert rep.c1 == pytest.approx(1.0 / np.mean(np.abs(tr.x[:, 0])), rel=1e-9)
    assert rep.identifiable and rep.h0_singular_spans is None  # no unknown delay


def test_masked_scenario_is_refused():
    with pytest.raises(ValueError, match="truth"):
        check(load_scenario("example1").masked())


# ---------------------------------------------------------------------------------------
# Rank condition (6)
# ---------------------------------------------------------------------------------------
def test_rank_condition_fails_without_coupling():
    # A(nabla) = 0, B = [1, 0]^T: x2 is never reached
    rc = weak_controllability([[[0, 0], [0, 0]]], [[[1], [0]]])
    assert rc.rank == 1 and rc.n == 2 and not rc.satisfied and rc.minor is None


def test_rank_condition_passes_for_a_delayed_chain():
    # x1' = u, x2' = x1(t - h): [B, A B] = [[1, 0], [0, nabla]] has rank 2 over R[nabla]
    # although it drops to 1 at nabla = 0 (weak, not strong, controllability)
    rc = weak_controllability([[[0, 0], [0, 0]], [[0, 0], [1, 0]]], [[[1], [0]]])
    assert rc.satisfied and rc.rank == 2 and rc.minor == "nabla"


def test_rank_condition_is_exact_in_decimals():
    # [B, AB] = [[0.2, 0.14], [0.6, 0.42]]: singular in decimal arithmetic, not in binary floats
    rc = weak_controllability([[[0.1, 0.2], [0.3, 0.6]]], [[[0.2], [0.6]]])
    assert rc.rank == 1


def test_rank_condition_of_scenarios():
    chain = {
        "name": "chain",
        "dt": 0.01,
        "duration": 3.0,
        "params": {"h": 1.5},
        "terms": [
            {"delay": 0.0, "A": [[-1.0, 0.0], [0.0, -1.0]]},
            {"delay": 0.5, "B": [[1.0], [0.0]]},
            {"delay": "h", "A": [[0.0, 0.0], [1.0, 0.0]]},
        ],
        "input": {"kind": "smooth_random"},
        "unknown": {"h": {"min": 0.0, "max": 3.0}},
    }
    rc, note = rank_condition(chain)
    assert rc.satisfied and rc.base_delay == pytest.approx(0.5) and rc.multiples == (0, 1, 3)
    assert "satisfied" in note
    cut = dict(chain, terms=chain["terms"][:2] + [{"delay": "h", "A": [[0.0, 0.0], [0.0, 1.0]]}])
    rc, note = rank_condition(cut)
    assert not rc.satisfied and rc.rank == 1 and "fails" in note
    odd = dict(chain, params={"h": 2**0.5})
    rc, note = rank_condition(odd)
    assert rc is None and "not commensurate" in note
    rc, note = rank_condition("example1")
    assert rc is None and "no input" in note


def test_commensurate_base():
    assert commensurate_base([0.0, 0.5, 1.5]) == (0.5, (0, 1, 3))
    h, m = commensurate_base([0.3, 0.7])
    assert h == pytest.approx(0.1) and m == (3, 7)
    assert commensurate_base([1.0, 2**0.5]) is None
    assert commensurate_base([0.0]) == (0.0, (0,))
    # a subnormal delay: the ratio overflows to inf; not commensurate, no crash
    assert commensurate_base([1.0, 5e-324]) is None


# ---------------------------------------------------------------------------------------
# Input richness (9)-(10)
# ---------------------------------------------------------------------------------------
def test_jump_vectors_that_span_and_that_do_not():
    assert not input_richness([[1.0, 0.0], [2.0, 0.0], [-1.0, 0.0]]).satisfied
    ok = input_richness([[1.0, 0.0], [0.5, 1.0]])
    assert ok.satisfied and ok.rank == 2 and ok.q == 2
    assert not input_richness([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 0.0]]).satisfied
    # k = 1: U_l(D) = [u'] + [u] D; one point gives one polynomial column
    assert input_richness([[[1.0, 0.0], [0.0, 1.0]]]).rank == 1
    assert input_richness([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [1.0, 0.0]]]).satisfied


def test_jump_vectors_of_a_step():
    data = scalar_plant("step2", delay_on="B", input_={"kind": "step", "value": [2.0], "at": 0.3})
    tr = simulate(load_scenario(data))
    times, U = jump_vectors(tr.signal, -2.0, 5.0)
    np.testing.assert_allclose(times, [0.3])
    np.testing.assert_allclose(U, [[2.0]])


@pytest.mark.parametrize("amplitude, spans", [([1.0, 1.0], True), ([1.0, 0.0], False)])
def test_input_richness_of_a_piecewise_constant_input(amplitude, spans):
    data = {
        "name": "pwc",
        "dt": 0.01,
        "duration": 6.0,
        "params": {"h": 0.5},
        "terms": [
            {"delay": 0.0, "A": [[-1.0, 0.0], [1.0, -1.0]]},
            {"delay": "h", "B": [[1.0, 0.0], [0.0, 1.0]]},
        ],
        "input": {"kind": "piecewise_constant", "amplitude": amplitude, "hold": 1.0},
        "unknown": {"h": {"min": 0.0, "max": 2.0}},
    }
    rep = check(data)
    assert rep.input_richness is not None and rep.input_richness.q == 2
    assert rep.input_richness.satisfied is spans
    assert rep.identifiable  # one delay: the jumps of the first channel suffice


# ---------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------
def test_report_serialises_and_formats(example1_report):
    out = json.loads(json.dumps(example1_report.to_dict(), allow_nan=False))
    assert out["identifiable"] is True and out["reasons"] == []
    assert out["unknowns"] == ["h"] and out["identifiable_from"] == pytest.approx(1.0)
    assert len(out["windows"]) == len(example1_report.windows)
    text = example1_report.format()
    assert "VERDICT: identifiable" in text and "Lemma 1" in text and "c1" in text
    assert "(6)" in text and "(9)-(10)" in text
    bad = check(scalar_plant("zero"))
    assert "NOT identifiable" in bad.format() and bad.reasons[0] in bad.format()


def test_lemma1_can_vanish_while_the_delay_is_identifiable():
    # y' = J y(t - h), J a rotation, h = 2 pi, on the circle y = (cos t, -sin t): ||f_h|| = 1,
    # so H0 = <f_h, g_h> = (1/2) d||f_h||^2/dt = 0, while g_h = J y'(t - h) != 0
    h = 2 * np.pi
    ts = np.linspace(-h, 0.0, 1001)
    data = {
        "name": "circle",
        "dt": 0.01,
        "duration": 12.0,
        "params": {"h": h},
        "terms": [{"delay": "h", "A": [[0.0, 1.0], [-1.0, 0.0]]}],
        "initial": {
            "past": {"t": ts.tolist(), "x": [[np.cos(s), -np.sin(s)] for s in ts]},
            "x0": [1.0, 0.0],
        },
        "unknown": {"h": {"min": 5.0, "max": 7.0}},
    }
    rep = check(data, window=2.0)
    assert rep.identifiable
    late = [w for w in rep.windows if w.t_start >= h + 0.5]
    assert late
    for w in late:
        assert w.informative and np.isfinite(w.c1)
        assert not w.h0_informative and w.h0_min_eig < 1e-9


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(valid_scenario_dicts())
def test_check_runs_on_any_valid_scenario(data):
    rep = check(data)
    assert rep.identifiable == (rep.reasons == [])
    assert rep.identifiable_from is None or 0.0 <= rep.identifiable_from <= rep.horizon
    assert all(0.0 <= a < b <= rep.horizon for a, b in rep.singular_spans)
    json.dumps(rep.to_dict(), allow_nan=False)
    assert rep.format()


@pytest.mark.parametrize("name", ["example2", "example3"])
def test_term_evaluation_agrees_with_the_core(name):
    # f_j, g_j (33), (35) are evaluated here from Trajectory.at and the input; the core's
    # d f / d h_j = -g_j (Trajectory.rhs) and f = sum of the terms must agree with them
    from delay_env.identifiability.terms import _terms_along, _unknown_delays

    tr = simulate(load_scenario(name), seed=1)
    steps = np.arange(0, tr.t.size, 37)
    terms, _, g = _terms_along(tr, tr.t[steps])
    f, jac = tr.rhs(tr.truth[0], steps)
    np.testing.assert_allclose(terms.sum(axis=0), f, rtol=1e-12, atol=1e-12)
    names = tr.scenario.unknown_names
    for j, d in enumerate(_unknown_delays(tr.scenario)):
        np.testing.assert_allclose(g[j], -jac[:, :, names.index(d)], rtol=1e-12, atol=1e-12)
