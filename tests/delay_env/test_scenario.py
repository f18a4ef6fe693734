"""Tests of the scenario loader (``delay_env/scenario.py``) and the built-in scenarios."""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import pickle
import tomllib
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import valid_scenario_dicts  # this folder's (pytest puts it on sys.path)

import delay_env
from delay_env.scenario import (
    ScenarioError,
    list_builtin_scenarios,
    load_scenario,
    scenario_to_dict,
)
from delay_env.scenario_types import (
    Entry,
    Forcing,
    Initial,
    InputSpec,
    Measurement,
    Param,
    Unknown,
)

# The example of docs/scenarios.md, verbatim.
EXAMPLE1_DOC = """
name = "example1"
description = "x'(t) = a0 x(t) + a1 x(t - h); Drakunov et al. 2006, Example 1"
dt = 0.001
duration = 10.0

[params]
a0 = -0.5
a1 = 1.0
h = 1.0

[[terms]]
delay = 0.0
A = [["a0"]]

[[terms]]
delay = "h"
A = [["a1"]]

[initial]
past = [0.0]
x0 = [1.0]

[unknown]
h = { guess = 0.8, min = 0.0, max = 2.0 }
"""

# A valid scenario that touches every table; the error tests break one key of it at a time.
BASE = """
name = "plant"
dt = 0.01
duration = 5.0
states = 2
inputs = 1

[params]
a = -1.0
b = 0.5
h = 1.0
v = { mean = 1.0, amplitude = 0.2, omega = 0.5 }

[[terms]]
delay = 0.0
A = [["a", 0.0], [0.0, "a"]]

[[terms]]
delay = "h"
A = [[0.0, "b"], ["-b", 0.0]]
B = [[1.0], [0.0]]

[[terms]]
delay = ["v", 0.5]
A = [[0.1, 0.0], [0.0, 0.1]]

[[kernels]]
name = "k"
from = 0.0
to = 1.0
weight = { xi = [0.0, 1.0], value = [1.0, 0.5] }
A = [[0.1, 0.0], [0.0, 0.1]]

[forcing]
amplitude = [0.1, 0.0]
omega = 1.0

[input]
kind = "step"
value = [1.0]
at = 0.5

[initial]
past = [0.0, 0.0]
x0 = [1.0, 0.0]

[measurement]
xdot = true
noise_std = 0.0

[unknown]
h = { guess = 0.8, min = 0.0, max = 2.0 }
k = { grid = 3, min = 0.0, max = 2.0 }
"""


def base() -> dict:
    return tomllib.loads(BASE)


def minimal(**extra) -> dict:
    """x' = -x, plus `extra` top-level keys."""
    d = {"name": "m", "dt": 0.01, "duration": 1.0, "terms": [{"delay": 0.0, "A": [[-1.0]]}]}
    d.update(extra)
    return d


def write(tmp_path: Path, text: str, name: str = "plant.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def error_of(scenario) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(scenario)
    return info.value


def leaves(value):
    """Every value nested in a dict or list."""
    if isinstance(value, dict):
        for v in value.values():
            yield from leaves(v)
    elif isinstance(value, list):
        for v in value:
            yield from leaves(v)
    else:
        yield value


# -- built-in scenarios ------------------------------------------------------------------------


def test_builtins_are_listed():
    assert list_builtin_scenarios() == [
        "example1",
        "example2",
        "example3",
        "hutchinson",
        "mackey_glass",
        "saturation",
    ]


@pytest.mark.parametrize("name", ["hutchinson", "mackey_glass", "saturation"])
def test_nonlinear_builtin_round_trips(name):
    s = load_scenario(name)
    assert s.rhs and s.nonlinear is not None
    assert "(23)" in s.description
    assert scenario_to_dict(s)["rhs"] == list(s.rhs)
    assert load_scenario(scenario_to_dict(s)) == s


@pytest.mark.parametrize("name", ["example1", "example2", "example3"])
def test_builtin_loads_and_round_trips(name):
    s = load_scenario(name)
    assert s.name == name
    assert s.origin == f"builtin:{name}"
    assert f'name = "{name}"' in s.source
    assert s.initial is not None
    assert "Drakunov" in s.description and "Example" in s.description
    assert load_scenario(scenario_to_dict(s)) == s
    assert load_scenario(f"builtin:{name}") == s


def test_example1_is_the_documented_example():
    s = load_scenario("example1")
    assert s == load_scenario(tomllib.loads(EXAMPLE1_DOC))
    assert (s.dt, s.duration, s.states, s.inputs) == (0.001, 10.0, 1, 0)
    assert s.params == (Param("a0", value=-0.5), Param("a1", value=1.0), Param("h", value=1.0))
    undelayed, delayed = s.terms
    assert undelayed.delay == (0.0,) and undelayed.A == ((Entry(1.0, "a0"),),)
    assert delayed.delay == ("h",) and delayed.A == ((Entry(1.0, "a1"),),)
    assert delayed.B is None and not delayed.per_equation
    assert s.initial == Initial(past_x=((0.0,),), x0=(1.0,))
    assert s.unknowns == (Unknown("h", 0.0, 2.0, 0.8),)
    assert s.input == InputSpec() and s.measurement == Measurement() and s.forcing is None


def test_example2_structure():
    s = load_scenario("example2")
    assert (s.dt, s.duration, s.states, s.inputs) == (0.005, 30.0, 1, 1)
    values = {p.name: p.value for p in s.params}
    assert values == {"a": -0.1, "b": 1.0, "h1": 2.0, "h2": 3.0}
    x_term, u_term = s.terms
    assert x_term.delay == ("h1",) and x_term.A == ((Entry(1.0, "a"),),) and x_term.B is None
    assert u_term.delay == ("h2",) and u_term.B == ((Entry(1.0, "b"),),) and u_term.A is None
    assert s.input.kind == "smooth_random" and s.input.amplitude == (1.0,)
    assert s.input.components == 8 and s.input.seed is None
    assert s.initial == Initial(past_x=((1.0,),), x0=(1.0,))
    assert s.unknowns == (Unknown("h1", 0.0, 4.0, 1.8), Unknown("h2", 0.0, 5.0, 2.7))


def test_example3_structure():
    s = load_scenario("example3")
    assert (s.dt, s.duration, s.states, s.inputs) == (0.001, 10.0, 2, 0)
    undelayed, delayed = s.terms
    a = Entry(1.0, "a")
    assert undelayed.delay == (0.0, 0.0)
    assert undelayed.A == ((a, Entry(0.0)), (Entry(0.0), a))
    assert delayed.delay == ("h", "h")
    assert delayed.A == ((Entry(0.0), Entry(1.0)), (Entry(-1.0), Entry(0.0)))
    assert s.unknowns == (Unknown("a", -3.0, 1.0, 0.0), Unknown("h", 0.0, 2.0, 0.0))
    # a non-constant history exciting both states, continuous at 0
    past = s.initial.past_x
    assert s.initial.past_t[0] == -2.0 and s.initial.past_t[-1] == 0.0
    assert len(set(past)) > 2 and all(any(row[j] != 0 for row in past) for j in range(2))
    assert s.initial.x0 == past[-1]


def test_builtin_file_loads_by_path():
    path = resources.files("delay_env").joinpath("scenarios").joinpath("example2.toml")
    s = load_scenario(Path(str(path)))
    assert s == load_scenario("example2")
    assert s.origin == str(path)


# -- the forms of the format -------------------------------------------------------------------


def test_base_scenario_parses_every_table():
    s = load_scenario(base())
    assert s.origin == "<dict>" and s.source == ""
    assert s.states == 2 and s.inputs == 1
    assert s.param("v") == Param("v", kind="sine", mean=1.0, amplitude=0.2, omega=0.5, phase=0.0)
    assert s.terms[1].A[1][0] == Entry(-1.0, "b")
    assert s.terms[2].delay == ("v", 0.5) and s.terms[2].per_equation
    assert s.forcing == Forcing((0.1, 0.0), omega=1.0, phase=0.0)
    assert s.input == InputSpec(kind="step", value=(1.0,), at=0.5)
    assert s.unknown_names == ("h", "k[0]", "k[1]", "k[2]")
    assert s.unknowns[1] == Unknown("k", 0.0, 2.0, None, kind="kernel", grid=3)
    assert load_scenario(scenario_to_dict(s)) == s


def test_states_and_inputs_are_inferred():
    d = base()
    del d["states"], d["inputs"]
    s = load_scenario(d)
    assert (s.states, s.inputs) == (2, 1)
    assert load_scenario(minimal()).inputs == 0


def test_inputs_without_b_are_allowed_when_given():
    s = load_scenario(minimal(inputs=2, input={"kind": "constant", "value": [1, 2]}))
    assert s.inputs == 2 and s.input.value == (1.0, 2.0)


def test_states_without_matrices():
    s = load_scenario({"name": "w", "dt": 0.1, "duration": 1, "states": 2,
                       "forcing": {"amplitude": [1, 1], "omega": 1}})  # fmt: skip
    assert s.states == 2 and s.terms == () and s.initial.x0 == (0.0, 0.0)


@pytest.mark.parametrize(
    "value, expected",
    [
        (2, Param("q", value=2.0)),
        (
            {"mean": 1, "amplitude": 0.5, "omega": 2},
            Param("q", "sine", mean=1, amplitude=0.5, omega=2),
        ),
        (
            {"mean": 1, "amplitude": 0.5, "omega": 2, "phase": 0.3},
            Param("q", "sine", mean=1, amplitude=0.5, omega=2, phase=0.3),
        ),
        (
            {"t": [0, 5, 10], "value": [1, 1.4, 1.2]},
            Param("q", "table", t=(0, 5, 10), values=(1, 1.4, 1.2)),
        ),
        ({"t": [3], "value": [7]}, Param("q", "table", t=(3.0,), values=(7.0,))),
    ],
)  # fmt: skip
def test_param_forms(value, expected):
    d = minimal(params={"q": value})
    d["terms"][0]["A"] = [["q"]]
    s = load_scenario(d)
    assert s.param("q") == expected
    assert isinstance(s.param("q").value, float)


@pytest.mark.parametrize(
    "delay",
    [
        0.5,
        {"mean": 1.0, "amplitude": 0.5, "omega": 1.9},  # rate 0.95 < 1, never below 0.5
        {"mean": 0.5, "amplitude": 0.5, "omega": 1.0},  # touches 0
        {"t": [0, 1, 3], "value": [1.0, 1.9, 0.0]},  # slopes 0.9 and -0.95
    ],
)
def test_time_varying_delays_within_the_rules_are_accepted(delay):
    d = minimal(params={"h": delay})
    d["terms"].append({"delay": "h", "A": [[0.5]]})
    s = load_scenario(d)
    assert s.delay_params() == {"h"}


def test_per_equation_and_scalar_delays():
    d = minimal(params={"h": 1.0})
    d["terms"] = [
        {"delay": 0.0, "A": [[-1, 0], [0, -1]]},
        {"delay": "h", "A": [[0, 1], [1, 0]]},
        {"delay": [0.5, "h"], "A": [[0.1, 0], [0, 0.1]]},
    ]
    s = load_scenario(d)
    assert s.terms[1].delay == ("h", "h") and not s.terms[1].per_equation
    assert s.terms[2].delay == (0.5, "h") and s.terms[2].per_equation
    one = load_scenario(minimal(terms=[{"delay": [0.25], "A": [[-1]]}]))
    assert one.terms[0].per_equation and one.terms[0].delay == (0.25,)
    assert load_scenario(scenario_to_dict(s)) == s


def test_kernels_uniform_and_table():
    d = minimal()
    d["kernels"] = [
        {"name": "ku", "from": 0.5, "to": 1.5, "A": [[0.2]]},
        {"to": 2.0, "weight": {"xi": [0.5, 1.5], "value": [1.0, 0.0]}, "A": [[0.1]]},
        {"name": "kb", "to": 1.0, "weight": "uniform", "B": [[1.0]]},
    ]
    s = load_scenario(d)
    uniform, table, input_kernel = s.kernels
    assert uniform.uniform and (uniform.lower, uniform.upper) == (0.5, 1.5)
    assert uniform.weight_xi == (0.5, 1.5) and uniform.weight_value == (1.0, 1.0)
    assert uniform.weight(1.0) == 1.0 and uniform.weight(0.2) == 0.0
    assert table.name is None and not table.uniform and table.lower == 0.0
    assert table.weight(1.0) == pytest.approx(0.5) and table.weight(0.2) == 1.0
    assert input_kernel.B == ((Entry(1.0),),) and s.inputs == 1
    assert s.h_max == 2.0
    assert load_scenario(scenario_to_dict(s)) == s


def test_forcing():
    s = load_scenario(minimal(forcing={"amplitude": [0.5], "omega": 2.0, "phase": 1.0}))
    assert s.forcing == Forcing((0.5,), 2.0, 1.0)
    assert load_scenario(minimal(forcing={"amplitude": [0.5], "omega": 2})).forcing.phase == 0.0


INPUTS = [
    ({"kind": "zero"}, InputSpec()),
    ({"kind": "constant", "value": [1, -1]}, InputSpec("constant", value=(1.0, -1.0))),
    ({"kind": "step", "value": [1, 2], "at": 2}, InputSpec("step", value=(1.0, 2.0), at=2.0)),
    ({"kind": "step", "value": [1, 2]}, InputSpec("step", value=(1.0, 2.0), at=0.0)),
    (
        {"kind": "multisine", "amplitude": [1, 0.5], "omega": [1, 3]},
        InputSpec(
            "multisine",
            sine_amplitude=((1.0, 0.5), (1.0, 0.5)),
            sine_omega=((1.0, 3.0), (1.0, 3.0)),
            sine_phase=((0.0, 0.0), (0.0, 0.0)),
        ),
    ),
    (
        {"kind": "multisine", "amplitude": [[1], [2]], "omega": [3], "phase": [[0.1], [0.2]]},
        InputSpec(
            "multisine",
            sine_amplitude=((1.0,), (2.0,)),
            sine_omega=((3.0,), (3.0,)),
            sine_phase=((0.1,), (0.2,)),
        ),
    ),
    ({"kind": "smooth_random"}, InputSpec("smooth_random", amplitude=(1.0, 1.0))),
    (
        {"kind": "smooth_random", "amplitude": [1, 2], "components": 4, "omega_min": 0.3,
         "omega_max": 2.5, "seed": 7},
        InputSpec("smooth_random", amplitude=(1.0, 2.0), components=4, omega_min=0.3,
                  omega_max=2.5, seed=7),
    ),
    ({"kind": "piecewise_constant", "amplitude": 0.5, "hold": 0.2},
     InputSpec("piecewise_constant", amplitude=(0.5, 0.5), hold=0.2)),
    ({"kind": "piecewise_constant"}, InputSpec("piecewise_constant", amplitude=(1.0, 1.0))),
    ({"kind": "zero", "past": [1, 2], "seed": 0}, InputSpec(past=(1.0, 2.0), seed=0)),
]  # fmt: skip


@pytest.mark.parametrize("table, expected", INPUTS, ids=lambda v: getattr(v, "kind", None))
def test_input_kinds(table, expected):
    d = minimal(inputs=2, input=table)
    s = load_scenario(d)
    assert s.input == expected
    assert load_scenario(scenario_to_dict(s)) == s


def test_input_defaults_to_zero_without_a_table():
    s = load_scenario(minimal(terms=[{"delay": 0, "A": [[-1]], "B": [[1, 1]]}]))
    assert s.inputs == 2 and s.input == InputSpec(kind="zero")


def test_initial_defaults_and_table():
    s = load_scenario(minimal())
    assert s.initial == Initial(past_x=((0.0,),), x0=(0.0,))
    s = load_scenario(minimal(initial={"past": {"t": [-1, -0.5, 0], "x": [[1], [2], [3]]}}))
    assert s.initial.past_t == (-1.0, -0.5, 0.0) and s.initial.past_x == ((1.0,), (2.0,), (3.0,))
    assert s.initial.x0 == (3.0,)
    s = load_scenario(minimal(initial={"past": [2.0], "x0": [5.0]}))
    assert s.initial == Initial(past_x=((2.0,),), x0=(5.0,))
    assert load_scenario(minimal(initial={"x0": [5]})).initial.past_x == ((0.0,),)


def test_measurement():
    assert load_scenario(minimal()).measurement == Measurement(xdot=True, noise_std=0.0)
    s = load_scenario(minimal(measurement={"xdot": False, "noise_std": 0.01}))
    assert s.measurement == Measurement(False, 0.01)


def test_unknowns_keep_file_order_and_may_be_absent():
    d = base()
    d["unknown"] = {"k": {"grid": 2, "min": -1, "max": 2, "guess": 0.5}, "a": {"min": -2, "max": 0},
                    "h": {"min": 0, "max": 3}, "v": {"min": 0.5, "max": 1.5}}  # fmt: skip
    s = load_scenario(d)
    assert [u.name for u in s.unknowns] == ["k", "a", "h", "v"]
    assert s.unknowns[0] == Unknown("k", -1.0, 2.0, 0.5, kind="kernel", grid=2)
    assert s.unknowns[1].guess is None
    assert s.action_size == 5
    del d["unknown"]
    assert load_scenario(d).unknowns == ()


def test_dict_accepts_tuples_and_integers():
    d = {"name": "t", "dt": 1, "duration": 10, "terms": ({"delay": 0, "A": ((-1,),)},)}
    s = load_scenario(d)
    assert s.dt == 1.0 and isinstance(s.dt, float) and s.terms[0].A == ((Entry(-1.0),),)


def test_a_scenario_is_returned_as_is():
    s = load_scenario("example1")
    assert load_scenario(s) is s


# -- immutability, equality, writing -----------------------------------------------------------


def test_scenario_is_immutable_hashable_and_picklable():
    s = load_scenario(base())
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.dt = 0.1
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.terms[0].delay = (1.0, 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.initial.x0 = (0.0, 0.0)
    assert hash(s) == hash(load_scenario(base()))
    assert len({s, load_scenario(base()), load_scenario("example1")}) == 2
    assert pickle.loads(pickle.dumps(s)) == s


def test_equality_ignores_source_and_origin(tmp_path):
    s = load_scenario(write(tmp_path, EXAMPLE1_DOC))
    assert s.origin == str(tmp_path / "plant.toml") and s.source == EXAMPLE1_DOC
    assert s == load_scenario("example1") == load_scenario(tomllib.loads(EXAMPLE1_DOC))


def test_to_dict_is_plain_toml_data():
    d = scenario_to_dict(load_scenario(base()))
    assert all(isinstance(v, (str, float, int, bool)) for v in leaves(d))
    assert d["input"] == {"kind": "step", "value": [1.0], "at": 0.5}
    assert d["terms"][2]["delay"] == ["v", 0.5]
    d["dt"] = 0.02  # a fresh dict: editing it is safe
    assert load_scenario(d).dt == 0.02


def test_to_dict_of_a_masked_scenario_hides_the_truth():
    masked = load_scenario(base()).masked()
    d = scenario_to_dict(masked)
    # a hidden parameter has no value to write (a model's unknown); a hidden kernel weight NaN
    assert "h" not in d["params"] and all(math.isnan(v) for v in d["kernels"][0]["weight"]["value"])
    assert d["params"]["a"] == -1.0
    assert error_of(d).where.startswith("kernels[0].weight.value")


def test_a_model_leaves_dt_duration_and_the_truth_to_the_data():
    """dt, duration and an unknown's value may be left out: a model of the plant's structure,
    which loads, writes back, and is refused for simulation with the reason."""
    d = base()
    for key in ("dt", "duration"):
        del d[key]
    del d["params"]["h"]
    model = load_scenario(d)
    assert math.isnan(model.dt) and math.isnan(model.duration) and model.is_model
    assert model.param("h").kind == "unknown"
    assert model.missing_for_simulation == ["dt", "duration", "params.h"]
    assert load_scenario(scenario_to_dict(model)) == model
    with pytest.raises(ScenarioError) as info:
        delay_env.DelayIdEnv(model)
    assert info.value.where == "dt" and "fit it to data" in str(info.value)
    assert len(str(info.value).splitlines()) == 1


def test_the_data_table_is_checked_and_resolved_next_to_the_model(tmp_path):
    path = write(tmp_path, EXAMPLE1_DOC + '\n[data]\nfile = "run1.csv"\n')
    assert load_scenario(path).data.file == str(tmp_path / "run1.csv")
    d = base()
    d["data"] = {"file": "run1.csv", "columns": {"t": "Time", "x0": "temp"}, "hold": True}
    spec = load_scenario(d).data
    assert spec.file == "run1.csv" and dict(spec.columns) == {"t": "Time", "x0": "temp"}
    assert spec.hold is True and spec.gap == 1.5 and spec.dt is None
    for edit, where in (
        ({"file": 3}, "data.file"),
        ({}, "data.file"),
        ({"file": "a.csv", "columns": {"y0": "temp"}}, "data.columns.y0"),
        ({"file": "a.csv", "hold": "sometimes"}, "data.hold"),
        ({"file": "a.csv", "gap": 1.0}, "data.gap"),
        ({"file": "a.csv", "dt": -1.0}, "data.dt"),
        ({"file": "a.csv", "sep": ";"}, "data.sep"),
    ):
        assert error_of({**base(), "data": edit}).where == where, edit


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_scenario_dicts())
def test_round_trip_of_generated_scenarios(d):
    s = load_scenario(d)
    out = scenario_to_dict(s)
    assert load_scenario(out) == s
    assert all(v is not None for v in leaves(out))
    assert s.initial is not None and len(s.initial.x0) == s.states


@settings(max_examples=30, deadline=None)
@given(valid_scenario_dicts(max_states=2, max_inputs=1, stable=True))
def test_stable_strategy_keeps_rows_dominated(d):
    s = load_scenario(d)
    undelayed = [t for t in s.terms if t.delay == (0.0,) * s.states and t.A is not None][0]

    def size(e: Entry) -> float:
        return abs(e.coefficient) * (s.param(e.param).max_abs if e.param else 1.0)

    for i in range(s.states):
        assert undelayed.A[i][i] == Entry(-2.0)
        total = sum(size(e) for j, e in enumerate(undelayed.A[i]) if j != i)
        total += sum(size(e) for t in s.terms if t is not undelayed and t.A for e in t.A[i])
        total += sum(
            size(e) * (k.upper - k.lower) * max(abs(w) for w in k.weight_value)
            for k in s.kernels if k.A for e in k.A[i]
        )  # fmt: skip
        assert total <= 1.5 + 1e-9


# -- errors: one test per class, each naming file, table and key -------------------------------


def test_error_message_names_file_table_and_key(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(
        tmp_path,
        BASE.replace('A = [[0.0, "b"], ["-b", 0.0]]', 'A = [[0.0, "b", 1.0], ["-b", 0.0]]'),
    )
    err = error_of("plant.toml")
    assert str(err) == "plant.toml: terms[1].A: row 0 has 3 entries, expected 2 (states)"
    assert (err.source, err.where) == ("plant.toml", "terms[1].A")
    assert err.reason == "row 0 has 3 entries, expected 2 (states)"


def test_error_for_a_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    err = error_of(path)
    assert str(err) == f"{path}: no such file" and err.where == ""
    assert error_of("missing/plant.toml").source == "missing/plant.toml"


def test_error_for_a_directory_and_non_utf8(tmp_path):
    assert "directory" in str(error_of(tmp_path))
    path = tmp_path / "bin.toml"
    path.write_bytes(b'name = "\xff"\n')
    assert "UTF-8" in str(error_of(path))


def test_error_for_an_integer_too_long_for_python(tmp_path):
    path = write(tmp_path, "name = 'x'\ndt = " + "1" * 5000 + "\nduration = 1\n")
    assert str(error_of(path)).startswith(f"{path}: invalid TOML: ")
    assert error_of("bad\x00name.toml").reason == "not a valid path"


def test_error_for_toml_syntax(tmp_path):
    path = write(tmp_path, 'name = "x"\ndt = 0.1\nduration = = 3\n')
    err = error_of(path)
    assert str(err).startswith(f"{path}: invalid TOML: ")
    assert "line 3" in str(err) and "column" in str(err)


def test_error_for_an_unknown_builtin():
    err = error_of("example4")
    assert (
        str(err) == "example4: no built-in scenario of that name (built-ins: example1, example2, "
        "example3, hutchinson, mackey_glass, saturation)"
    )
    assert "built-ins: example1" in str(error_of("builtin:plant"))


def test_wrong_argument_type():
    with pytest.raises(TypeError):
        load_scenario(42)


def test_scenario_error_is_a_picklable_value_error():
    err = error_of(minimal(dt=-1))
    assert isinstance(err, ValueError)
    again = pickle.loads(pickle.dumps(err))
    assert (again.source, again.where, again.reason, str(again)) == (
        err.source, err.where, err.reason, str(err))  # fmt: skip


def _set(path: str, value):
    """An edit of `base()` that sets the key at `path` (dots and [i])."""

    def edit(d):
        keys = path.replace("[", ".").replace("]", "").split(".")
        target = d
        for key in keys[:-1]:
            target = target[int(key)] if isinstance(target, list) else target[key]
        last = keys[-1]
        if isinstance(target, list):
            target[int(last)] = value
        elif value is DELETE:
            del target[last]
        else:
            target[last] = value

    return edit


DELETE = object()

# (edit of base(), the error's where, a piece of its reason)
ERRORS = [
    # required keys, unknown keys, types
    (_set("name", DELETE), "name", "required key is missing"),
    (_set("duraton", 3.0), "duraton", "did you mean 'duration'"),
    (_set("unknowns", {}), "unknowns", "did you mean 'unknown'"),
    (_set("terms[0].dealy", 1.0), "terms[0].dealy", "did you mean 'delay'"),
    (_set("measurement.noise", 1.0), "measurement.noise", "unknown key"),
    (_set("dt", True), "dt", "expected a number > 0 (seconds), got true"),
    (_set("dt", "0.1"), "dt", "expected a number"),
    (_set("states", 2.0), "states", "expected an integer"),
    (_set("states", True), "states", "expected an integer"),
    (_set("states", 20_000), "states", "above 10000"),
    (_set("terms", {"delay": 0}), "terms", "expected an array of tables ([[terms]])"),
    (_set("description", 3), "description", "expected a string"),
    # numbers
    (_set("dt", -0.1), "dt", "must be greater than 0"),
    (_set("duration", 0), "duration", "must be greater than 0"),
    (_set("dt", 10.0), "dt", "longer than duration"),
    (_set("dt", math.nan), "dt", "not a finite number"),
    (_set("duration", math.inf), "duration", "not a finite number"),
    (_set("duration", 10**400), "duration", "not a finite number"),
    (_set("dt", 1e-12), "duration", "steps"),
    # name
    (_set("name", "my plant"), "name", "letters, digits"),
    (_set("name", ".."), "name", "dots only"),
    (_set("name", 3), "name", "expected a string"),
    # params
    (_set("params.2a", 1.0), "params.'2a'", "identifier"),
    (_set("params.h", "fast"), "params.h",
     "expected a number, a {mean, amplitude, omega, phase} table or a {t, value} table"),
    (_set("params.h", {"mean": 1, "t": [0]}), "params.h", "expected a number, a {mean, amplitude"),
    (_set("params.h", {"mean": 1, "amplitude": 0.1}), "params.h.omega", "required key is missing"),
    (_set("params.v.phse", 0.1), "params.v.phse", "did you mean 'phase'"),
    (_set("params.h", {"t": [0, 0], "value": [1, 1]}), "params.h.t", "strictly increasing"),
    (_set("params.h", {"t": [0, 1], "value": [1]}), "params.h.value", "has 1 entries, expected 2"),
    (_set("params.k", 1.0), "params.k", "also the name of a kernel"),
    # matrices
    (_set("terms[0].A", [["a", 0.0]]), "terms[0].A", "has 1 rows, expected 2 (states)"),
    (_set("terms[1].B", [[1.0, 2.0], [0.0, 0.0]]), "terms[1].B",
     "row 0 has 2 entries, expected 1 (inputs)"),
    (_set("terms[0].A", []), "terms[0].A", "is empty"),
    (_set("terms[0].A", [1.0, 2.0]), "terms[0].A", "row 0 is 1.0"),
    (_set("terms[0].A[0]", ["a", "c"]), "terms[0].A",
     "row 0, column 1: 'c' is not a defined parameter"),
    (_set("terms[0].A[0]", ["a", "2*a"]), "terms[0].A",
     "'2*a' is not a number, a parameter name or '-name'"),
    (_set("terms[0].A[0]", ["a", True]), "terms[0].A", "row 0, column 1: true is not a number"),
    (_set("terms[1].A", DELETE), "terms[1].B", None),  # still valid: B alone; checked below
    (_set("terms[2].A", DELETE), "terms[2]", "a term needs A or B"),
    (_set("inputs", 0), "terms[1].B", "no inputs"),
    # delays
    (_set("terms[1].delay", -1.0), "terms[1].delay", "below 0.0"),
    (_set("terms[1].delay", "-h"), "terms[1].delay",
     "'-h' is not a number >= 0 or a parameter name"),
    (_set("terms[1].delay", "g"), "terms[1].delay", "'g' is not a defined parameter"),
    (_set("terms[1].delay", [1.0, 1.0, 1.0]), "terms[1].delay", "has 3 entries, expected 2"),
    (_set("terms[1].delay", DELETE), "terms[1].delay", "required key is missing"),
    (_set("params.h", -0.5), "params.h",
     "used as a delay (terms[1].delay) but its value -0.5 is negative"),
    (_set("params.v", {"mean": 1, "amplitude": 0.5, "omega": 2}), "params.v",
     "|amplitude * omega| = 1.0 is not below 1"),
    (_set("params.v", {"mean": 0.1, "amplitude": 0.5, "omega": 0.1}), "params.v", "goes negative"),
    (_set("params.h", {"t": [0, 1, 2], "value": [1, 1.5, 3]}), "params.h",
     "between t = 1.0 and t = 2.0 is 1.5"),
    (_set("params.h", {"t": [0, 10], "value": [1, -1]}), "params.h", "goes negative"),
    # kernels
    (_set("kernels[0].to", 0.0), "kernels[0].to", "must be greater than 0.0"),
    (_set("kernels[0].from", -1.0), "kernels[0].from", "below 0.0"),
    (_set("kernels[0].weight", "triangle"), "kernels[0].weight",
     'expected "uniform" or a {xi, value} table'),
    (_set("kernels[0].weight.xi", [0.0, 2.0]), "kernels[0].weight.xi",
     "within [from, to] = [0.0, 1.0]"),
    (_set("kernels[0].weight.value", [1.0]), "kernels[0].weight.value",
     "has 1 entries, expected 2"),
    (_set("kernels[0].name", "two words"), "kernels[0].name", "not an identifier"),
    (_set("kernels[0].A", DELETE), "kernels[0]", "a kernel needs A or B"),
    # forcing
    (_set("forcing.amplitude", [0.1]), "forcing.amplitude", "has 1 entries, expected 2 (states)"),
    (_set("forcing.omega", DELETE), "forcing.omega", "required key is missing"),
    # input
    (_set("input.kind", "sine"), "input.kind", "'sine' is not an input kind"),
    (_set("input.kind", DELETE), "input.kind", "required key is missing"),
    (_set("input.hold", 1.0), "input.hold", "unknown key (allowed: kind, seed, past, value, at)"),
    (_set("input.value", [1.0, 2.0]), "input.value", "has 2 entries, expected 1 (inputs)"),
    (_set("input.seed", -1), "input.seed", "below 0"),
    (_set("input.seed", 1.5), "input.seed", "expected an integer"),
    (_set("input.past", [1.0, 2.0]), "input.past", "expected 1 (inputs)"),
    (_set("input", {"kind": "multisine", "amplitude": [1, 2], "omega": [1]}), "input.omega",
     "expected 2 (as input.amplitude)"),
    (_set("input", {"kind": "multisine", "amplitude": [[1], [2]], "omega": [1]}), "input.amplitude",
     "has 2 rows, expected 1"),
    (_set("input", {"kind": "multisine", "amplitude": [1, [2]], "omega": [1]}), "input.amplitude",
     "mixes numbers and lists"),
    (_set("input", {"kind": "multisine", "omega": [1]}), "input.amplitude",
     "required key is missing"),
    (_set("input", {"kind": "smooth_random", "amplitude": -1}), "input.amplitude", "below 0.0"),
    (_set("input", {"kind": "smooth_random", "components": 0}), "input.components", "below 1"),
    (_set("input", {"kind": "smooth_random", "omega_min": 2, "omega_max": 1}), "input.omega_max",
     "below 2"),
    (_set("input", {"kind": "piecewise_constant", "hold": 0.001}), "input.hold",
     "expected a time >= dt"),
    # initial
    (_set("initial.past", [0.0]), "initial.past", "has 1 entries, expected 2 (states)"),
    (_set("initial.past", "zero"), "initial.past",
     "expected a list of 2 numbers or a {t, x} table"),
    (_set("initial.past", {"t": [-1, -0.5], "x": [[0, 0], [1, 1]]}), "initial.past.t",
     "must end at 0"),
    (_set("initial.past", {"t": [-1, 0], "x": [[0, 0]]}), "initial.past.x",
     "has 1 rows, expected 2"),
    (_set("initial.past", {"t": [-1, 0], "x": [[0, 0], [1]]}), "initial.past.x[1]",
     "expected 2 (states)"),
    (_set("initial.x0", [1.0]), "initial.x0", "has 1 entries, expected 2 (states)"),
    # measurement
    (_set("measurement.xdot", 1), "measurement.xdot", "expected true or false, got 1"),
    (_set("measurement.noise_std", -0.1), "measurement.noise_std", "below 0.0"),
    # unknown
    (_set("unknown.g", {"min": 0, "max": 1}), "unknown.g",
     "not a parameter (a, b, h, v) or a named kernel (k)"),
    (_set("unknown.h.min", 3.0), "unknown.h.min", "3.0 is not below max (2.0)"),
    (_set("unknown.h.guess", 2.5), "unknown.h.guess", "outside [min, max] = [0.0, 2.0]"),
    (_set("unknown.h.max", DELETE), "unknown.h.max", "required key is missing"),
    (_set("unknown.h.grid", 3), "unknown.h.grid", "only a kernel takes grid"),
    (_set("unknown.h.min", -1.0), "unknown.h.min", "negative, but h is a delay"),
    (_set("unknown.h.max", 0.9), "unknown.h", "the true value 1.0 (params.h) is outside"),
    (_set("unknown.v", {"min": 0.9, "max": 2}), "unknown.v",
     "the true value [0.8, 1.2] (params.v) is outside"),
    (_set("unknown.k.grid", 1), "unknown.k.grid", "below 2"),
    (_set("unknown.k.grid", DELETE), "unknown.k.grid", "required key is missing"),
    (_set("unknown.k.max", 0.7), "unknown.k", "true weight at grid point 0 (1.0)"),
    (_set("unknown.k.guess", [0.1, 0.2, 0.3]), "unknown.k.guess", "expected a number"),
    (_set("params.unused", 1.0), None, None),  # unused parameters are fine ...
    (_set("unknown.unused", {"min": 0, "max": 1}), "unknown.unused", None),  # ... unless unknown
]  # fmt: skip


@pytest.mark.parametrize("edit, where, reason", ERRORS)
def test_error_classes(edit, where, reason):
    d = base()
    if where == "unknown.unused":
        d["params"]["unused"] = 1.0
        reason = "used by no term, kernel or rhs"
    edit(d)
    if reason is None:
        load_scenario(d)  # still valid
        return
    err = error_of(d)
    assert err.source == "<dict>" and err.where == where
    assert reason in err.reason, err.reason
    assert str(err) == f"<dict>: {where}: {err.reason}" and "\n" not in str(err)


def test_error_for_unnamed_kernel_unknown():
    d = base()
    del d["kernels"][0]["name"]
    err = error_of(d)
    assert err.where == "unknown.k" and "named kernel" in err.reason


def test_duplicate_kernel_names():
    d = base()
    d["kernels"].append(dict(d["kernels"][0]))
    assert error_of(d).where == "kernels[1].name"


def test_a_file_is_data_never_code(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(a))
    injected = "__import__('os').system('x')"
    path = write(tmp_path, BASE.replace('name = "plant"', f'name = "{injected}"'))
    err = error_of(path)
    assert err.where == "name" and injected in err.reason
    d = base()
    d["terms"][0]["A"][0][1] = injected
    assert error_of(d).where == "terms[0].A"
    d = base()
    d["params"]["h"] = injected
    assert error_of(d).where == "params.h"
    d = base()
    d["description"] = injected
    assert load_scenario(d).description == injected  # free text stays text
    assert calls == []


# -- property: any broken scenario raises ScenarioError naming the broken key -------------------


def _zeros(n: int) -> list[list[float]]:
    return [[0.0] * n for _ in range(n)]


def _delete_required(d, draw, s):
    # (dt and duration may be left out: the file is then a model, fitted to data)
    del d["name"]
    return "name"


def _unknown_top_key(d, draw, s):
    key = draw(st.sampled_from(["bogus_key", "duraton", "unknowns", "param", "kernel"]))
    d[key] = 1.0
    return key


def _unknown_nested_key(d, draw, s):
    tables = [(t, f"terms[{i}]") for i, t in enumerate(d["terms"])]
    tables += [(k, f"kernels[{i}]") for i, k in enumerate(d.get("kernels", []))]
    tables += [(d[key], key) for key in ("forcing", "input", "initial", "measurement") if key in d]
    tables += [(line, f"unknown.{name}") for name, line in d.get("unknown", {}).items()]
    tables += [
        (v, f"params.{name}") for name, v in d.get("params", {}).items() if isinstance(v, dict)
    ]
    table, label = draw(st.sampled_from(tables))
    table["bogus_key"] = 0.0
    return f"{label}.bogus_key"


def _wrong_type(d, draw, s):
    key, value, expected = draw(st.sampled_from([
        ("dt", True, "dt"), ("dt", "fast", "dt"), ("duration", [1.0], "duration"),
        ("duration", None, "duration"), ("name", 5, "name"), ("states", 1.5, "states"),
        ("states", True, "states"), ("inputs", "two", "inputs"), ("terms", {"delay": 0.0}, "terms"),
        ("params", [1.0], "params"), ("description", 3, "description"),
        ("measurement", {"xdot": 1}, "measurement.xdot"),
        ("measurement", {"noise_std": "small"}, "measurement.noise_std"),
        ("initial", [0.0], "initial"), ("unknown", [1], "unknown"), ("forcing", 1.0, "forcing"),
        ("kernels", "uniform", "kernels"), ("input", "zero", "input"),
    ]))  # fmt: skip
    d[key] = value
    return expected


def _matrix_shape(d, draw, s):
    i = draw(st.sampled_from([i for i, t in enumerate(d["terms"]) if "A" in t]))
    rows = d["terms"][i]["A"]
    how = draw(st.sampled_from(["extra entry", "missing entry", "missing row", "extra row"]))
    if how == "extra entry":
        rows[draw(st.integers(0, len(rows) - 1))].append(0.0)
    elif how == "missing entry":
        rows[draw(st.integers(0, len(rows) - 1))].pop()
    elif how == "missing row":
        rows.pop()
    else:
        rows.append(list(rows[0]))
    return f"terms[{i}].A"


def _bad_number(d, draw, s):
    key = draw(st.sampled_from(["dt", "duration"]))
    d[key] = draw(st.sampled_from([0.0, -1.0, -0.001, -5, math.inf, -math.inf, math.nan, 10**400]))
    return key


def _undefined_parameter(d, draw, s):
    d["terms"][0]["A"][0][0] = draw(st.sampled_from(["undefined_p", "-undefined_p"]))
    return "undefined_p"


def _expression_entry(d, draw, s):
    d["terms"][0]["A"][0][0] = draw(
        st.sampled_from(["2*a", "__import__('os')", "+c0", "c0 + 1", "", "--c0", "-", None, []])
    )
    return "terms[0].A"


def _bad_delay_param(d, draw, s):
    value = draw(
        st.sampled_from([
            {"mean": 2.0, "amplitude": 1.0, "omega": 1.5},  # rate 1.5
            {"mean": 2.0, "amplitude": 1.0, "omega": 1.0},  # rate exactly 1
            {"mean": 0.5, "amplitude": 1.0, "omega": 0.1},  # negative
            {"t": [0.0, 1.0], "value": [0.0, 2.0]},  # slope 2
            {"t": [0.0], "value": [-1.0]},  # negative
            -1.0,
        ])
    )  # fmt: skip
    d.setdefault("params", {})["bad_h"] = value
    d["terms"].append(
        {"delay": draw(st.sampled_from(["bad_h", ["bad_h"] * s.states])), "A": _zeros(s.states)}
    )
    return "bad_h"


def _bad_delay_value(d, draw, s):
    value = draw(st.sampled_from([-1.0, "-h_x", [0.0] * (s.states + 1), True, "h 0", {"x": 1}]))
    d["terms"].append({"delay": value, "A": _zeros(s.states)})
    return f"terms[{len(d['terms']) - 1}].delay"


def _bad_name(d, draw, s):
    d["name"] = draw(
        st.sampled_from(["__import__('os').system('x')", "a b", "", "..", "x/y", "ü", "a" * 200])
    )
    return "name"


def _bad_unknown(d, draw, s):
    lines = d.get("unknown", {})
    if not lines or draw(st.booleans()):
        d.setdefault("unknown", {})["nope_q"] = {"min": 0.0, "max": 1.0}
        return "nope_q"
    name = draw(st.sampled_from(list(lines)))
    line = lines[name]
    how = draw(st.sampled_from(["swap", "guess", "missing", "far", "grid"]))
    if how == "swap":
        line["min"], line["max"] = line["max"], line["min"]
        return f"unknown.{name}.min"
    if how == "guess":
        line["guess"] = line["max"] + 1.0
        return f"unknown.{name}.guess"
    if how == "missing":
        key = draw(st.sampled_from(["min", "max"]))
        del line[key]
        return f"unknown.{name}.{key}"
    if how == "grid":
        line["grid"] = 1 if "grid" in line else 3
        return f"unknown.{name}.grid"
    line.pop("guess", None)
    line["min"], line["max"] = 100.0, 101.0
    return f"unknown.{name}"


def _bad_forcing_or_initial(d, draw, s):
    n = s.states
    key, value = draw(st.sampled_from([
        ("forcing.amplitude", {"amplitude": [0.0] * (n + 1), "omega": 1.0}),
        ("forcing.omega", {"amplitude": [0.0] * n}),
        ("initial.past", {"past": [0.0] * (n + 1)}),
        ("initial.x0", {"x0": [0.0] * (n + 1)}),
        ("initial.past.t", {"past": {"t": [-1.0, -0.5], "x": [[0.0] * n] * 2}}),
        ("initial.past.x", {"past": {"t": [-1.0, 0.0], "x": [[0.0] * n]}}),
    ]))  # fmt: skip
    d[key.split(".")[0]] = value
    return key


def _bad_kernel(d, draw, s):
    zeros = _zeros(s.states)
    j = len(d.get("kernels", []))
    kernel, where = draw(st.sampled_from([
        ({"from": 1.0, "to": 0.5, "A": zeros}, "to"),
        ({"to": 1.0, "weight": {"xi": [0.0, 2.0], "value": [1.0, 1.0]}, "A": zeros}, "weight.xi"),
        ({"to": 1.0, "weight": {"xi": [0.0, 0.5], "value": [1.0]}, "A": zeros}, "weight.value"),
        ({"to": 1.0, "weight": "triangle", "A": zeros}, "weight"),
        ({"to": 1.0, "A": zeros, "delay": 1.0}, "delay"),
        ({"to": 1.0, "name": "1k", "A": zeros}, "name"),
        ({"to": 1.0}, ""),
    ]))  # fmt: skip
    d.setdefault("kernels", []).append(kernel)
    return f"kernels[{j}].{where}" if where else f"kernels[{j}]"


def _bad_input(d, draw, s):
    p = s.inputs
    if p == 0:
        d["input"] = {"kind": draw(st.sampled_from(["constant", "smooth_random", "step"]))}
        return "input.kind"
    key, value = draw(st.sampled_from([
        ("input.kind", {"kind": "sine"}),
        ("input.kind", {"value": [0.0] * p}),
        ("input.hold", {"kind": "constant", "value": [0.0] * p, "hold": 1.0}),
        ("input.value", {"kind": "constant", "value": [0.0] * (p + 1)}),
        ("input.value", {"kind": "step"}),
        ("input.seed", {"kind": "smooth_random", "seed": -1}),
        ("input.seed", {"kind": "smooth_random", "seed": True}),
        ("input.past", {"kind": "zero", "past": [0.0] * (p + 1)}),
        ("input.omega", {"kind": "multisine", "amplitude": [1.0, 2.0], "omega": [1.0]}),
        ("input.hold", {"kind": "piecewise_constant", "hold": 0.0}),
        ("input.amplitude", {"kind": "piecewise_constant", "amplitude": [1.0] * (p + 1)}),
        ("input.components", {"kind": "smooth_random", "components": 2.5}),
    ]))  # fmt: skip
    d["input"] = value
    return key


def _bad_param(d, draw, s):
    name, value, expected = draw(st.sampled_from([
        ("1bad", 1.0, "1bad"),
        ("bad-name", 1.0, "bad-name"),
        ("form_p", "fast", "form_p"),
        ("form_p", [1.0], "form_p"),
        ("form_p", {"mean": 1.0}, "form_p"),
        ("form_p", {"t": [0.0, 0.0], "value": [1.0, 1.0]}, "form_p"),
        ("form_p", {"mean": 1.0, "t": [0.0]}, "form_p"),
        ("form_p", {}, "form_p"),
        ("form_p", True, "form_p"),
        ("form_p", math.nan, "form_p"),
    ]))  # fmt: skip
    d.setdefault("params", {})[name] = value
    return expected


def _kernel_named_like_a_param(d, draw, s):
    if not d.get("params"):
        return None
    name = draw(st.sampled_from(list(d["params"])))
    d.setdefault("kernels", []).append({"name": name, "to": 1.0, "A": _zeros(s.states)})
    return name


MUTATIONS = [
    _delete_required, _unknown_top_key, _unknown_nested_key, _wrong_type, _matrix_shape,
    _bad_number, _undefined_parameter, _expression_entry, _bad_delay_param, _bad_delay_value,
    _bad_name, _bad_unknown, _bad_forcing_or_initial, _bad_kernel, _bad_input, _bad_param,
    _kernel_named_like_a_param,
]  # fmt: skip


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_scenario_dicts(), st.sampled_from(MUTATIONS), st.data())
def test_broken_scenarios_raise_scenario_error_naming_the_key(d, mutation, data):
    s = load_scenario(d)
    broken = copy.deepcopy(d)
    expected = mutation(broken, data.draw, s) or _delete_required(broken, data.draw, s)
    with pytest.raises(ScenarioError) as info:
        load_scenario(broken)
    message = str(info.value)
    assert expected in message, (mutation.__name__, message)
    assert message.startswith("<dict>: ") and "\n" not in message


JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.just(10**5000),
    st.floats(),
    st.text(max_size=8),
    st.lists(st.one_of(st.floats(), st.text(max_size=3), st.none()), max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


def _containers(value, out):
    if isinstance(value, (dict, list)):
        out.append(value)
        for v in value.values() if isinstance(value, dict) else value:
            _containers(v, out)
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_scenario_dicts(), st.data())
def test_junk_anywhere_gives_a_scenario_or_a_scenario_error(d, data):
    for _ in range(data.draw(st.integers(1, 3))):
        container = data.draw(st.sampled_from(_containers(d, [])))
        junk = data.draw(JUNK)
        if isinstance(container, dict):
            key = data.draw(
                st.one_of(st.sampled_from(list(container) or ["x"]), st.text(max_size=4))
            )
            container[key] = junk
        elif container:
            container[data.draw(st.integers(0, len(container) - 1))] = junk
        else:
            container.append(junk)
    try:
        s = load_scenario(d)
    except ScenarioError as err:
        assert "\n" not in str(err)
    else:
        assert load_scenario(scenario_to_dict(s)) == s


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["example1", "example2", "example3"]), st.data())
def test_damaged_files_give_a_scenario_or_a_scenario_error(tmp_path_factory, name, data):
    text = load_scenario(name).source
    start = data.draw(st.integers(0, len(text)))
    stop = data.draw(st.integers(start, min(len(text), start + 20)))
    damaged = text[:start] + data.draw(st.text(max_size=5)) + text[stop:]
    path = tmp_path_factory.getbasetemp() / "damaged.toml"
    path.write_text(damaged, encoding="utf-8")
    try:
        load_scenario(path)
    except ScenarioError as err:
        assert err.source == str(path) and "\n" not in str(err)
