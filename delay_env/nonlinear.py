"""A scenario's nonlinear right-hand side (``rhs``): its parsed expressions, their delayed values,
the bounds of their delays, and the compiled code (`compile_nonlinear`).

The model (23) of the paper, x'(t) = f(t, x(t), x(t - h), u(t - h)), is written in a scenario as
one expression per state (`delay_env.expressions`); it is added to the linear ``[[terms]]`` and
``[[kernels]]``. The expressions are parsed once per distinct text (`nonlinear_model` is cached).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from .expressions import evaluate, lookups, params_used, parse_expression, to_text
from .structure import Structure, index_params

__all__ = [
    "NonlinearModel",
    "nonlinear_model",
    "compile_nonlinear",
    "DELAY_SAMPLES",
]

#: times at which a delay that is an expression is evaluated for its bound and its rate
DELAY_SAMPLES = 2001


@dataclass(frozen=True)
class NonlinearModel:
    """The parsed ``rhs`` of a scenario.

    Attributes
    ----------
    texts : tuple of str
        The expressions as written, one per state.
    trees : tuple
        Their parsed trees (`delay_env.expressions`).
    lookups : tuple
        The distinct delayed values ``(kind, entry, delay tree)`` of all of them, in order.
    structure : Structure
        What the generated code depends on (parameters by index).
    """

    texts: tuple[str, ...]
    trees: tuple
    lookups: tuple
    structure: Structure

    @property
    def params(self) -> tuple[str, ...]:
        """The parameters the expressions use, delays included, in order of appearance."""
        seen: dict[str, None] = {}
        for tree in self.trees:
            for name in params_used(tree):
                seen[name] = None
        return tuple(seen)

    def delay_params(self) -> set[str]:
        """Parameters that appear in a delay."""
        return {name for lk in self.lookups for name in params_used(lk[2])}

    def readable(self) -> tuple[str, ...]:
        """The equations in canonical form, for messages and the generated code's comments."""
        return tuple(f"x{j}' = {to_text(tree)}" for j, tree in enumerate(self.trees))


@functools.lru_cache(maxsize=256)
def nonlinear_model(
    texts: tuple[str, ...], states: int, inputs: int, params: tuple[str, ...]
) -> NonlinearModel:
    """Parse `texts` (one per state) for a scenario with these sizes and parameter names.

    Raises `delay_env.expressions.ExpressionError` with ``index`` set to the offending
    expression's position in `texts`."""
    trees = []
    for index, text in enumerate(texts):
        try:
            trees.append(parse_expression(text, states=states, inputs=inputs, params=params))
        except ValueError as exc:
            exc.index = index
            raise
    found: dict[tuple, None] = {}
    for tree in trees:
        for lk in lookups(tree):
            found[lk] = None
    position = {name: k for k, name in enumerate(params)}
    structure = Structure(
        states=states,
        inputs=inputs,
        params=len(params),
        trees=tuple(index_params(tree, position) for tree in trees),
        lookups=tuple(index_params(lk, position) for lk in found),
    )
    return NonlinearModel(
        texts=tuple(texts), trees=tuple(trees), lookups=tuple(found), structure=structure
    )


def compile_nonlinear(model: NonlinearModel):
    """The compiled code of `model` (`delay_env.compiled_rhs.compile_structure`)."""
    from .compiled_rhs import compile_structure

    return compile_structure(model.structure, model.readable())


def delay_samples(scenario, delay_tree, *, with_unknown_bounds: bool = True) -> np.ndarray:
    """d(t) of a delay tree at `DELAY_SAMPLES` times of [0, duration], one row per combination
    of the unknowns it uses at their bounds (and truth), parameters at their values at t."""
    names = params_used(delay_tree)
    unknown = {u.name: u for u in scenario.unknowns if u.kind == "param"}
    choices = []
    for name in names:
        values = []
        prm = scenario.param(name)
        if name in unknown and with_unknown_bounds:
            values += [unknown[name].low, unknown[name].high]
        if not (prm.kind == "unknown" or math.isnan(prm.value)) or prm.is_time_varying:
            values.append(None)  # its value at t
        choices.append(values or [None])
    duration = scenario.duration if math.isfinite(scenario.duration) else 0.0
    times = np.linspace(0.0, duration, DELAY_SAMPLES)
    rows = []
    for combo in itertools.product(*choices):
        row = np.empty(times.size)
        for m, t in enumerate(times):
            values = {
                name: (scenario.param(name).value_at(t) if v is None else v)
                for name, v in zip(names, combo, strict=True)
            }
            row[m] = evaluate(delay_tree, t=t, x=(), u=(), params=values, delayed=None)
        rows.append(row)
    return np.asarray(rows)


@functools.lru_cache(maxsize=512)
def nonlinear_delay_bound(scenario, delay_tree) -> float:
    """The largest value a delay of the ``rhs`` takes over the episode, the unknowns' bounds
    included: a number, a parameter's bound (`Scenario.delay_bound`), or the largest of an
    expression's `delay_samples`."""
    if delay_tree[0] == "num":
        return float(delay_tree[1])
    if delay_tree[0] == "param":
        return scenario.delay_bound(delay_tree[1])
    samples = delay_samples(scenario, delay_tree)
    return float(np.nanmax(samples)) if np.isfinite(samples).any() else 0.0


def delay_problem(scenario, delay_tree) -> str | None:
    """Why a delay expression of the ``rhs`` is not allowed, or None: it goes negative, is not
    finite, or changes at a rate of 1 or more (|d delay / dt| < 1, as every delay), checked at
    `DELAY_SAMPLES` times and at the unknowns' bounds."""
    if delay_tree[0] in ("num", "param"):
        return None  # checked as a number or with the parameter
    samples = delay_samples(scenario, delay_tree)
    if samples.size == 0:
        return None
    times = np.linspace(0.0, scenario.duration, samples.shape[1])
    bad = ~np.isfinite(samples)
    if bad.any():
        m = int(np.argmax(bad.any(axis=0)))
        return f"is not finite at t = {times[m]:.6g}"
    low = samples.min(axis=0)
    if low.min() < 0.0:
        m = int(np.argmin(low))
        return f"goes negative ({low[m]:.6g} at t = {times[m]:.6g})"
    if samples.shape[1] > 1:
        rates = np.abs(np.diff(samples, axis=1)) / np.diff(times)
        worst = rates.max(axis=0)
        m = int(np.argmax(worst))
        if not worst[m] < 1.0:
            return (
                f"changes at rate {worst[m]:.6g} near t = {times[m]:.6g}; a delay must change "
                "slower than time (rate below 1)"
            )
    return None
