"""Hypothesis strategies for scenario dicts (the TOML structure of ``docs/scenarios.md``).

`valid_scenario_dicts` draws dicts that `delay_env.scenario.load_scenario` accepts, covering every
form of the format: constant, sine and table parameters (as coefficients and as delays), scalar
and per-equation delays, kernels with uniform and table weights, forcing, every input kind, both
forms of the initial function, measurement settings and unknowns (parameters and kernel grids).
Other tests (simulation properties) reuse it, so it keeps its episodes short (duration <= 3 s,
dt >= 0.001 s) and, with ``stable=True``, its plants bounded.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import strategies as st

__all__ = ["valid_scenario_dicts"]

INPUT_KINDS = ("zero", "constant", "step", "multisine", "smooth_random", "piecewise_constant")


def valid_scenario_dicts(
    max_states: int = 3, max_inputs: int = 2, stable: bool = True
) -> st.SearchStrategy[dict[str, Any]]:
    """Scenario dicts that load without error.

    Parameters
    ----------
    max_states : int
        Largest n drawn (n >= 1).
    max_inputs : int
        Largest p drawn (p >= 0).
    stable : bool
        When True, every plant is delay-independently stable: the undelayed term is
        ``A0 = -2 I`` plus off-diagonal entries, and in each row the off-diagonal entries of A0,
        the delayed terms' A entries and the kernels' integrated A entries sum to at most 1.5 in
        magnitude (each at most 0.3; time-varying coefficients included), so
        ``mu_inf(A0) + ||A_delayed||_inf < 0``. When False, coefficients are drawn in [-3, 3].

    Returns
    -------
    hypothesis.strategies.SearchStrategy of dict
        A fresh dict per example (safe to mutate).
    """
    if max_states < 1 or max_inputs < 0:
        raise ValueError("max_states must be >= 1 and max_inputs >= 0")
    return _scenarios(max_states, max_inputs, stable)


def _chance(draw, probability: float) -> bool:
    """True with about the given probability (hypothesis's integers lean towards their ends)."""
    return draw(st.sampled_from(range(20))) < round(20 * probability)


def _floats(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


def _times(draw, count: int, *, end_at_zero: bool = False) -> list[float]:
    """`count` strictly increasing times; the last is 0 when `end_at_zero`."""
    gaps = [draw(_floats(0.1, 1.0)) for _ in range(count - 1)]
    if end_at_zero:
        t = [0.0]
        for gap in reversed(gaps):
            t.insert(0, t[0] - gap)
        return t
    t = [draw(_floats(-1.0, 3.0))]
    for gap in gaps:
        t.append(t[-1] + gap)
    return t


@st.composite
def _coefficient_param(draw, bound: float) -> Any:
    """A matrix coefficient whose magnitude never exceeds `bound`."""
    form = draw(st.sampled_from(("constant", "sine", "table")))
    if form == "constant":
        return draw(_floats(-bound, bound))
    if form == "sine":
        table = {
            "mean": draw(_floats(-bound / 2, bound / 2)),
            "amplitude": draw(_floats(0.0, bound / 2)),
            "omega": draw(_floats(0.0, 3.0)),
        }
        if draw(st.booleans()):
            table["phase"] = draw(_floats(-math.pi, math.pi))
        return table
    count = draw(st.integers(1, 4))
    return {"t": _times(draw, count), "value": [draw(_floats(-bound, bound)) for _ in range(count)]}


@st.composite
def _delay_param(draw) -> Any:
    """A delay: >= 0 at all times, changing at a rate of at most 0.9."""
    form = draw(st.sampled_from(("constant", "sine", "table")))
    if form == "constant":
        return draw(_floats(0.0, 3.0))
    if form == "sine":
        mean = draw(_floats(0.5, 3.0))
        omega = draw(_floats(0.1, 2.0))
        table = {
            "mean": mean,
            "amplitude": draw(_floats(0.0, min(mean, 0.9 / omega))),
            "omega": omega,
        }
        if draw(st.booleans()):
            table["phase"] = draw(_floats(-math.pi, math.pi))
        return table
    count = draw(st.integers(1, 4))
    t = _times(draw, count)
    values = [draw(_floats(0.0, 3.0))]
    for k in range(1, count):
        step = draw(_floats(-0.9, 0.9)) * (t[k] - t[k - 1])
        values.append(max(0.0, values[-1] + step))
    return {"t": t, "value": values}


def _truth_range(value: Any) -> tuple[float, float]:
    """The smallest and largest value a parameter takes, computed as the loader does."""
    if isinstance(value, dict) and "mean" in value:
        return value["mean"] - abs(value["amplitude"]), value["mean"] + abs(value["amplitude"])
    if isinstance(value, dict):
        return min(value["value"]), max(value["value"])
    return value, value


class _Draw:
    """The state of one drawn scenario: its sizes, bounds and which parameters it uses."""

    def __init__(self, draw, n: int, p: int, bound: float, coefficients: list[str]):
        self.draw, self.n, self.p, self.bound = draw, n, p, bound
        self.coefficients = coefficients
        self.used: set[str] = set()

    def entry(self, bound: float, *, refs: bool = True) -> Any:
        """A matrix entry: a number in [-bound, bound], ``"c"`` or ``"-c"``."""
        if refs and self.coefficients and _chance(self.draw, 0.3):
            name = self.draw(st.sampled_from(self.coefficients))
            self.used.add(name)
            return self.draw(st.sampled_from((name, "-" + name)))
        return self.draw(_floats(-bound, bound))

    def matrix(self, cols: int, bound: float, *, refs: bool = True) -> list[list[Any]]:
        return [[self.entry(bound, refs=refs) for _ in range(cols)] for _ in range(self.n)]

    def a_and_b(self, item: dict[str, Any], a_bound: float, *, refs: bool = True) -> None:
        """Give `item` an A, a B or both (A when there are no inputs)."""
        which = "A" if self.p == 0 else self.draw(st.sampled_from(("A", "B", "AB")))
        if "A" in which:
            item["A"] = self.matrix(self.n, a_bound, refs=refs)
        if "B" in which:
            item["B"] = self.matrix(self.p, max(1.0, self.bound), refs=refs)


@st.composite
def _scenarios(draw, max_states: int, max_inputs: int, stable: bool) -> dict[str, Any]:
    n = draw(st.integers(1, max_states))
    p = draw(st.integers(0, max_inputs))
    n_delayed = draw(st.integers(0, 2))
    n_kernels = draw(st.integers(0, 1))
    if stable:
        terms_per_row = (n - 1) + n * (n_delayed + n_kernels)
        bound = min(0.3, 1.5 / terms_per_row) if terms_per_row else 0.3
    else:
        bound = 3.0

    out: dict[str, Any] = {
        "name": draw(st.from_regex(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,15}", fullmatch=True)),
        "dt": draw(st.sampled_from((0.001, 0.005, 0.01, 0.02, 0.05))),
        "duration": draw(st.sampled_from((0.1, 0.5, 1.0, 3.0, 2))),
    }
    if draw(st.booleans()):
        out["description"] = draw(st.text(max_size=30))

    params: dict[str, Any] = {}
    coefficients = [f"c{k}" for k in range(draw(st.sampled_from((0, 1, 2, 2))))]
    for name in coefficients:
        params[name] = draw(_coefficient_param(bound))
    delay_names = [f"h{k}" for k in range(draw(st.integers(0, 2)))]
    for name in delay_names:
        params[name] = draw(_delay_param())
    state = _Draw(draw, n, p, bound, coefficients)
    delays_used: set[str] = set()

    def delay() -> Any:
        options = [_floats(0.0, 3.0)]
        if delay_names:
            options.append(st.sampled_from(delay_names))
        one = st.one_of(*options)
        value = draw(st.one_of(one, st.lists(one, min_size=n, max_size=n)))
        delays_used.update(
            v for v in (value if isinstance(value, list) else [value]) if isinstance(v, str)
        )
        return value

    # the undelayed part: -2 I plus small off-diagonal entries when stable
    a0 = [
        [
            draw(st.sampled_from((-2, -2.0))) if i == j and stable else state.entry(bound)
            for j in range(n)
        ]
        for i in range(n)
    ]
    terms: list[dict[str, Any]] = [{"delay": draw(st.sampled_from((0, 0.0))), "A": a0}]
    if p and draw(st.booleans()):
        terms[0]["B"] = state.matrix(p, 1.0)
    for _ in range(n_delayed):
        term: dict[str, Any] = {"delay": delay()}
        state.a_and_b(term, bound)
        terms.append(term)
    out["terms"] = terms

    kernels = []
    for k in range(n_kernels):
        lower = draw(_floats(0.0, 1.0))
        width = draw(_floats(0.1, 2.0))
        upper = lower + width
        kernel: dict[str, Any] = {"to": upper}
        if lower or draw(st.booleans()):
            kernel["from"] = lower
        if draw(st.booleans()):
            kernel["name"] = f"k{k}"
        if draw(st.booleans()):
            count = draw(st.integers(1, 4))
            xi = [lower + (upper - lower) * j / count for j in range(count)]
            if count > 1 and draw(st.booleans()):
                xi[-1] = upper
            kernel["weight"] = {"xi": xi, "value": [draw(_floats(0.0, 1.0)) for _ in xi]}
        elif draw(st.booleans()):
            kernel["weight"] = "uniform"
        # with |weight| <= 1, the integral of |entry| is at most bound
        state.a_and_b(kernel, bound / max(1.0, upper - lower), refs=upper - lower <= 1.0)
        kernels.append(kernel)
    if kernels:
        out["kernels"] = kernels
    if params:
        out["params"] = params

    has_b = any("B" in item for item in terms + kernels)
    if (p and not has_b) or draw(st.booleans()):
        out["inputs"] = p
    if draw(st.booleans()):
        out["states"] = n

    if _chance(draw, 0.25):
        forcing: dict[str, Any] = {
            "amplitude": [draw(_floats(-1.0, 1.0)) for _ in range(n)],
            "omega": draw(_floats(0.0, 3.0)),
        }
        if draw(st.booleans()):
            forcing["phase"] = draw(_floats(-math.pi, math.pi))
        out["forcing"] = forcing

    if p and _chance(draw, 0.8):
        out["input"] = draw(_input(p, out["dt"]))
    elif not p and _chance(draw, 0.25):
        out["input"] = {"kind": "zero"}

    if draw(st.booleans()):
        out["initial"] = draw(_initial(n))
    if draw(st.booleans()):
        measurement: dict[str, Any] = {}
        if draw(st.booleans()):
            measurement["xdot"] = draw(st.booleans())
        if draw(st.booleans()):
            measurement["noise_std"] = draw(_floats(0.0, 0.1))
        out["measurement"] = measurement

    candidates = sorted(state.used | delays_used)
    candidates += [k["name"] for k in kernels if "name" in k]
    chosen = [name for name in draw(st.permutations(candidates)) if _chance(draw, 0.8)]
    if chosen:
        out["unknown"] = {
            name: _unknown(draw, params.get(name), name in delays_used) for name in chosen
        }
    return out


def _unknown(draw, value: Any, is_delay: bool) -> dict[str, Any]:
    """An [unknown] line whose bounds hold the truth; `value` None means a kernel."""
    if value is None:
        line: dict[str, Any] = {"grid": draw(st.integers(2, 5))}
        low, high = 0.0, 1.0  # kernel weights are drawn in [0, 1]
    else:
        line = {}
        low, high = _truth_range(value)
    low -= draw(_floats(0.1, 1.0))
    high += draw(_floats(0.1, 1.0))
    if is_delay:
        low = max(0.0, low)
    line.update({"min": low, "max": high})
    if draw(st.booleans()):
        line["guess"] = draw(_floats(low, high))
    return line


@st.composite
def _input(draw, p: int, dt: float) -> dict[str, Any]:
    kind = draw(st.sampled_from(INPUT_KINDS))
    table: dict[str, Any] = {"kind": kind}

    def vector(low: float, high: float) -> list[float]:
        return [draw(_floats(low, high)) for _ in range(p)]

    def amplitude() -> Any:
        return draw(_floats(0.0, 2.0)) if draw(st.booleans()) else vector(0.0, 2.0)

    if kind in ("constant", "step"):
        table["value"] = vector(-1.0, 1.0)
        if kind == "step" and draw(st.booleans()):
            table["at"] = draw(_floats(-1.0, 3.0))
    elif kind == "multisine":
        count = draw(st.integers(1, 3))
        for key, low, high in (("amplitude", -1.0, 1.0), ("omega", 0.0, 5.0), ("phase", -3.0, 3.0)):
            if key == "phase" and draw(st.booleans()):
                continue
            if draw(st.booleans()):
                table[key] = [draw(_floats(low, high)) for _ in range(count)]
            else:
                table[key] = [[draw(_floats(low, high)) for _ in range(count)] for _ in range(p)]
    elif kind == "smooth_random":
        if draw(st.booleans()):
            table["amplitude"] = amplitude()
        if draw(st.booleans()):
            table["components"] = draw(st.integers(1, 10))
        if draw(st.booleans()):
            low = draw(_floats(0.0, 1.0))
            table["omega_min"] = low
            table["omega_max"] = low + draw(_floats(0.1, 2.0))
    elif kind == "piecewise_constant":
        if draw(st.booleans()):
            table["amplitude"] = amplitude()
        if draw(st.booleans()):
            table["hold"] = draw(_floats(max(dt, 0.05), 2.0))
    if draw(st.booleans()):
        table["seed"] = draw(st.integers(0, 2**32 - 1))
    if draw(st.booleans()):
        table["past"] = vector(-1.0, 1.0)
    return table


@st.composite
def _initial(draw, n: int) -> dict[str, Any]:
    table: dict[str, Any] = {}
    form = draw(st.sampled_from(("none", "constant", "table")))
    if form == "constant":
        table["past"] = [draw(_floats(-1.0, 1.0)) for _ in range(n)]
    elif form == "table":
        count = draw(st.integers(1, 4))
        table["past"] = {
            "t": _times(draw, count, end_at_zero=True),
            "x": [[draw(_floats(-1.0, 1.0)) for _ in range(n)] for _ in range(count)],
        }
    if draw(st.booleans()):
        table["x0"] = [draw(_floats(-1.0, 1.0)) for _ in range(n)]
    return table
