"""A `Scenario` back as a TOML-shaped dict: ``load_scenario(scenario_to_dict(s)) == s``.

A masked scenario (`Scenario.masked`) converts too, with NaN where values are hidden; that dict
does not load back.
"""

from __future__ import annotations

import math
from typing import Any

from .scenario_types import (
    DataSpec,
    Entry,
    Initial,
    InputSpec,
    Kernel,
    Matrix,
    Param,
    Scenario,
    Term,
    Unknown,
)


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The TOML-shaped dict of a scenario, every default written out.

    ``load_scenario(scenario_to_dict(s)) == s`` for every loaded `s`. Values are plain Python
    (dicts, lists, str, float, int, bool); there is no None (TOML has no null): absent optional
    values are left out.

    Parameters
    ----------
    scenario : Scenario

    Raises
    ------
    ValueError
        When the scenario holds something the file format cannot say (a matrix entry
        ``2.5 * a`` built by hand).
    """
    s = scenario
    out: dict[str, Any] = {"name": s.name}
    if s.description:
        out["description"] = s.description
    out.update(
        {key: getattr(s, key) for key in ("dt", "duration") if math.isfinite(getattr(s, key))}
    )
    out.update(states=s.states, inputs=s.inputs)
    # a hidden parameter (a model's unknown, or a masked scenario's) has no value to write
    params = {p.name: _param_to_toml(p) for p in s.params if p.kind != "unknown"}
    if params:
        out["params"] = params
    if s.terms:
        out["terms"] = [_term_to_toml(term) for term in s.terms]
    if s.kernels:
        out["kernels"] = [_kernel_to_toml(k) for k in s.kernels]
    if s.rhs:
        out["rhs"] = list(s.rhs)
    if s.forcing is not None:
        f = s.forcing
        out["forcing"] = {"amplitude": list(f.amplitude), "omega": f.omega, "phase": f.phase}
    if s.input.kind != "recorded":  # a model bound to data takes u from the data
        out["input"] = _input_to_toml(s.input)
    if s.initial is not None and s.initial.given:
        out["initial"] = _initial_to_toml(s.initial)
    out["measurement"] = {"xdot": s.measurement.xdot, "noise_std": s.measurement.noise_std}
    if s.unknowns:
        out["unknown"] = {u.name: _unknown_to_toml(u) for u in s.unknowns}
    if s.data is not None:
        out["data"] = _data_to_toml(s.data)
    return out


# -- writing -------------------------------------------------------------------------------


def _param_to_toml(p: Param) -> Any:
    if p.kind == "constant":
        return p.value
    if p.kind == "sine":
        return {"mean": p.mean, "amplitude": p.amplitude, "omega": p.omega, "phase": p.phase}
    if p.kind == "table":
        return {"t": list(p.t), "value": list(p.values)}
    return math.nan  # hidden (a masked scenario)


def _entry_to_toml(e: Entry) -> float | str:
    if e.param is None:
        return e.coefficient
    if e.coefficient == 1.0:
        return e.param
    if e.coefficient == -1.0:
        return "-" + e.param
    raise ValueError(f"matrix entry {e.coefficient!r} * {e.param} has no form in a scenario file")


def _matrix_to_toml(m: Matrix) -> list[list[float | str]]:
    return [[_entry_to_toml(e) for e in row] for row in m]


def _with_matrices(out: dict[str, Any], item: Term | Kernel) -> dict[str, Any]:
    if item.A is not None:
        out["A"] = _matrix_to_toml(item.A)
    if item.B is not None:
        out["B"] = _matrix_to_toml(item.B)
    return out


def _term_to_toml(term: Term) -> dict[str, Any]:
    delay = list(term.delay) if term.per_equation else term.delay[0]
    return _with_matrices({"delay": delay}, term)


def _kernel_to_toml(k: Kernel) -> dict[str, Any]:
    out: dict[str, Any] = {} if k.name is None else {"name": k.name}
    out.update({"from": k.lower, "to": k.upper})
    if k.uniform and k.weight_value == (1.0, 1.0):
        out["weight"] = "uniform"
    else:
        out["weight"] = {"xi": list(k.weight_xi), "value": list(k.weight_value)}
    return _with_matrices(out, k)


def _input_to_toml(spec: InputSpec) -> dict[str, Any]:
    out: dict[str, Any] = {"kind": spec.kind}
    if spec.kind in ("constant", "step"):
        out["value"] = list(spec.value)
        if spec.kind == "step":
            out["at"] = spec.at
    elif spec.kind == "multisine":
        out["amplitude"] = [list(row) for row in spec.sine_amplitude]
        out["omega"] = [list(row) for row in spec.sine_omega]
        out["phase"] = [list(row) for row in spec.sine_phase]
    elif spec.kind == "smooth_random":
        out.update(
            amplitude=list(spec.amplitude),
            components=spec.components,
            omega_min=spec.omega_min,
            omega_max=spec.omega_max,
        )
    elif spec.kind == "piecewise_constant":
        out.update(amplitude=list(spec.amplitude), hold=spec.hold)
    if spec.seed is not None:
        out["seed"] = spec.seed
    if spec.past is not None:
        out["past"] = list(spec.past)
    return out


def _initial_to_toml(initial: Initial) -> dict[str, Any]:
    if initial.past_t:
        past: Any = {"t": list(initial.past_t), "x": [list(row) for row in initial.past_x]}
    else:
        past = list(initial.past_x[0])
    return {"past": past, "x0": list(initial.x0)}


def _data_to_toml(spec: DataSpec) -> dict[str, Any]:
    out: dict[str, Any] = {"file": spec.file}
    if spec.columns:
        out["columns"] = dict(spec.columns)
    if spec.dt is not None:
        out["dt"] = spec.dt
    out.update(hold=spec.hold, gap=spec.gap)
    return out


def _unknown_to_toml(u: Unknown) -> dict[str, Any]:
    out: dict[str, Any] = {"grid": u.grid} if u.kind == "kernel" else {}
    if u.guess is not None:
        out["guess"] = u.guess
    out.update({"min": u.low, "max": u.high})
    return out
