"""The checks of a scenario's tables: each value against the rules of ``docs/scenarios.md``.

`ScenarioParser` walks a TOML-shaped dict, table by table, and builds the immutable `Scenario`;
the first value that breaks a rule raises `ScenarioError` naming the table and the key.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from collections.abc import Mapping
from typing import Any

from .expressions import ExpressionError, is_reserved, lookups, to_text
from .nonlinear import delay_problem, nonlinear_model
from .scenario_errors import ScenarioWarning
from .scenario_types import (
    DataSpec,
    Entry,
    Forcing,
    Initial,
    InputSpec,
    Kernel,
    Matrix,
    Measurement,
    Param,
    Ref,
    Scenario,
    Term,
    Unknown,
)
from .scenario_values import (
    BUILTIN_PREFIX,
    IDENTIFIER,
    MAX_STEPS,
    ValueReader,
    is_array,
    is_number,
    join_key,
    shown,
)

NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]+")
MAX_NAME_LENGTH = 128

TOP_KEYS = (
    "name",
    "description",
    "dt",
    "duration",
    "states",
    "inputs",
    "params",
    "terms",
    "kernels",
    "rhs",
    "forcing",
    "input",
    "initial",
    "measurement",
    "unknown",
    "data",
)
SINE_KEYS = ("mean", "amplitude", "omega", "phase")
TABLE_KEYS = ("t", "value")
TERM_KEYS = ("delay", "A", "B")
KERNEL_KEYS = ("name", "from", "to", "weight", "A", "B")
FORCING_KEYS = ("amplitude", "omega", "phase")
INPUT_COMMON_KEYS = ("kind", "seed", "past")
INPUT_KEYS = {
    "zero": (),
    "constant": ("value",),
    "step": ("value", "at"),
    "multisine": ("amplitude", "omega", "phase"),
    "smooth_random": ("amplitude", "components", "omega_min", "omega_max"),
    "piecewise_constant": ("amplitude", "hold"),
}
INITIAL_KEYS = ("past", "x0")
MEASUREMENT_KEYS = ("xdot", "noise_std")
UNKNOWN_PARAM_KEYS = ("guess", "min", "max")
UNKNOWN_KERNEL_KEYS = ("grid", "min", "max", "guess")
DATA_KEYS = ("file", "columns", "dt", "hold", "gap")
#: roles of data columns (``[data] columns`` keys)
COLUMN_ROLE = re.compile(r"t|(x|xdot|u|udot)(0|[1-9][0-9]*)|truth_[A-Za-z_][A-Za-z0-9_]*")


class ScenarioParser(ValueReader):
    """One validation pass over a parsed scenario; every check raises `ScenarioError`."""

    def __init__(self, source: str):
        super().__init__(source)
        self.params: dict[str, Param] = {}
        self.kernel_names: set[str] = set()
        self.used: set[str] = set()  # parameters some matrix entry or delay refers to
        self.hidden: set[str] = set()  # unknowns without a value in [params] (a model)
        self.delay_uses: dict[str, str] = {}  # parameter used as a delay -> where first
        # n and p once known, and what fixed them (for messages)
        self.n: int | None = None
        self.p: int | None = None
        self.n_from = self.p_from = ""

    # -- the scenario --------------------------------------------------------------------------

    def scenario(self, data: Any, text: str = "") -> Scenario:
        top = self.table(data, "", TOP_KEYS, required=("name",))
        name = self.name(top["name"])
        description = self.string(top.get("description", ""), "description")
        # a model fitted to data may leave dt and duration to the data (NaN here)
        dt = duration = math.nan
        if "dt" in top:
            dt = self.number(top["dt"], "dt", above=0.0, what="a number > 0 (seconds)")
        if "duration" in top:
            duration = self.number(
                top["duration"], "duration", above=0.0, what="a number > 0 (seconds)"
            )
        if dt > duration:
            self.fail("dt", f"{shown(dt)} is longer than duration ({shown(duration)})")
        if duration / dt > MAX_STEPS:
            self.fail("duration", f"duration / dt is more than {MAX_STEPS:.0e} steps")
        self.dt = dt

        self.kernel_names = self.collect_kernel_names(top.get("kernels", []))
        self.params = self.parse_params(top.get("params", {}))
        self.add_hidden_unknowns(top.get("unknown", {}))
        if "states" in top:
            self.n = self.size(top["states"], "states", at_least=1)
            self.n_from = "states"
        if "inputs" in top:
            self.p = self.size(top["inputs"], "inputs", at_least=0)
            self.p_from = "inputs"

        terms = tuple(
            self.term(item, f"terms[{i}]")
            for i, item in enumerate(self.tables(top.get("terms", []), "terms"))
        )
        kernels = tuple(
            self.kernel(item, f"kernels[{i}]")
            for i, item in enumerate(self.tables(top.get("kernels", []), "kernels"))
        )
        rhs = self.rhs_texts(top["rhs"]) if "rhs" in top else ()
        if self.n is None:
            self.fail(
                "states",
                "cannot infer the number of states (no A or B matrix, no rhs): give states",
            )
        if self.p is None:
            self.p = 0
        n, p = self.n, self.p
        model = self.nonlinear(rhs, n, p) if rhs else None
        for pname, use in self.delay_uses.items():
            self.check_delay_param(self.params[pname], use)

        forcing = self.forcing(top["forcing"], n) if "forcing" in top else None
        input_spec = self.input(top["input"], p) if "input" in top else InputSpec()
        initial = self.initial(top.get("initial", {}), n, given="initial" in top)
        measurement = self.measurement(top.get("measurement", {}))
        unknowns = self.unknowns(top.get("unknown", {}), kernels)
        data_spec = self.data(top["data"]) if "data" in top else None
        self.warn_short_delays(terms)
        scenario = Scenario(
            name=name,
            dt=dt,
            duration=duration,
            states=n,
            inputs=p,
            params=tuple(self.params.values()),
            terms=terms,
            kernels=kernels,
            forcing=forcing,
            input=input_spec,
            initial=initial,
            measurement=measurement,
            unknowns=unknowns,
            description=description,
            data=data_spec,
            source=text,
            origin=self.source,
            rhs=rhs,
        )
        if model is not None:
            self.check_nonlinear_delays(scenario, model)
        return scenario

    # -- the nonlinear right-hand side (model (23)) ------------------------------------------

    def rhs_texts(self, value: Any) -> tuple[str, ...]:
        """``rhs``: a list of expression strings, one per state (fixes n when still open)."""
        items = self.array(value, "rhs", "a list of expression strings, one per state")
        texts = tuple(self.string(item, f"rhs[{j}]") for j, item in enumerate(items))
        if not texts:
            self.fail("rhs", "is empty (expected one expression per state)")
        if self.n is None:
            self.n, self.n_from = len(texts), "rhs"
        elif len(texts) != self.n:
            self.fail(
                "rhs",
                f"has {len(texts)} expressions, expected {self.n} (one per state, {self.n_from})",
            )
        return texts

    def nonlinear(self, texts: tuple[str, ...], n: int, p: int):
        """The parsed ``rhs``; its delays that are a parameter are checked as delays."""
        for pname in self.params:
            if is_reserved(pname):
                self.fail(
                    join_key("params", pname),
                    "is a reserved name in rhs expressions (t, x0, x1 ..., u0 ..., and the "
                    "function names); rename the parameter",
                )
        try:
            model = nonlinear_model(texts, n, p, tuple(self.params))
        except ExpressionError as exc:
            error = exc
        else:
            error = None
        if error is not None:
            self.fail(f"rhs[{error.index}]", str(error))
        self.used.update(model.params)
        for j, tree in enumerate(model.trees):
            for _, _, delay in lookups(tree):
                if delay[0] == "param":
                    self.delay_uses.setdefault(delay[1], f"rhs[{j}]")
        return model

    def check_nonlinear_delays(self, scenario: Scenario, model) -> None:
        """Refuse a delay expression of the ``rhs`` that goes negative or changes too fast."""
        for j, tree in enumerate(model.trees):
            for lookup in lookups(tree):
                problem = delay_problem(scenario, lookup[2])
                if problem:
                    shown_lookup = to_text(("delayed", *lookup))
                    self.fail(f"rhs[{j}]", f"the delay of {shown_lookup} {problem}")
        if math.isfinite(scenario.dt):
            self.history("rhs", scenario.h_max)

    def warn_short_delays(self, terms: tuple[Term, ...]) -> None:
        """Warn (`ScenarioWarning`) about a delay longer than 0 but shorter than dt: the
        simulation reads it from the current step's own interpolant (less accurate) and no
        estimator can resolve it from samples dt apart (``delay-id check`` says so)."""
        for i, term in enumerate(terms):
            for j, d in enumerate(term.delay):
                where = f"terms[{i}].delay" + (f"[{j}]" if term.per_equation else "")
                if isinstance(d, str):
                    p = self.params[d]
                    if p.kind == "unknown":
                        continue
                    value = (
                        p.value
                        if p.kind == "constant"
                        else (p.mean - abs(p.amplitude) if p.kind == "sine" else min(p.values))
                    )
                    where = join_key("params", d)
                else:
                    value = d
                if 0.0 < value < self.dt:
                    warnings.warn(
                        ScenarioWarning(
                            f"{self.source}: {where}: the delay {shown(value)} s is shorter than "
                            f"dt = {shown(self.dt)} s; samples dt apart cannot resolve it"
                        ),
                        stacklevel=4,
                    )
                    return

    def name(self, value: Any) -> str:
        name = self.string(value, "name")
        if not NAME_PATTERN.fullmatch(name):
            self.fail(
                "name", f"{shown(name)} must consist of letters, digits, '_', '.' and '-' only"
            )
        if len(name) > MAX_NAME_LENGTH:
            self.fail("name", f"is {len(name)} characters long, at most {MAX_NAME_LENGTH} allowed")
        if set(name) == {"."}:
            self.fail("name", f"{shown(name)} must not consist of dots only")
        return name

    def tables(self, value: Any, where: str) -> list | tuple:
        items = self.array(value, where, f"an array of tables ([[{where}]])")
        for i, item in enumerate(items):
            if not isinstance(item, Mapping):
                self.fail(f"{where}[{i}]", f"expected a table, got {shown(item)}")
        return items

    # -- [params] ------------------------------------------------------------------------------

    def collect_kernel_names(self, value: Any) -> set[str]:
        names: set[str] = set()
        if not is_array(value):
            return names  # reported when the kernels are parsed
        for i, item in enumerate(value):
            if isinstance(item, Mapping) and "name" in item:
                where = f"kernels[{i}].name"
                name = self.string(item["name"], where)
                if not IDENTIFIER.fullmatch(name):
                    self.fail(where, f"{shown(name)} is not an identifier ([A-Za-z_][A-Za-z0-9_]*)")
                if name in names:
                    self.fail(where, f"{shown(name)} names another kernel too")
                names.add(name)
        return names

    def parse_params(self, value: Any) -> dict[str, Param]:
        if not isinstance(value, Mapping):
            self.fail("params", f"expected a table, got {shown(value)}")
        params: dict[str, Param] = {}
        for name, raw in value.items():
            where = join_key("params", name)
            if not isinstance(name, str) or not IDENTIFIER.fullmatch(name):
                self.fail(where, "a parameter name must be an identifier ([A-Za-z_][A-Za-z0-9_]*)")
            if name in self.kernel_names:
                self.fail(where, f"{name!r} is also the name of a kernel")
            params[name] = self.param(name, raw, where)
        return params

    def add_hidden_unknowns(self, value: Any) -> None:
        """An unknown of a model needs no value in ``[params]`` (there is no truth): it becomes
        a parameter of kind ``"unknown"``."""
        if not isinstance(value, Mapping):
            return  # reported when the unknowns are parsed
        for name in value:
            if (
                isinstance(name, str)
                and IDENTIFIER.fullmatch(name)
                and name not in self.params
                and name not in self.kernel_names
            ):
                self.params[name] = Param(name, kind="unknown", value=math.nan)
                self.hidden.add(name)

    def param(self, name: str, raw: Any, where: str) -> Param:
        if is_number(raw):
            return Param(name, value=self.number(raw, where))
        forms = "a number, a {mean, amplitude, omega, phase} table or a {t, value} table"
        if not isinstance(raw, Mapping):
            self.fail(where, f"expected {forms}, got {shown(raw)}")
        keys = set(raw)
        is_sine, is_table = bool(keys & set(SINE_KEYS)), bool(keys & set(TABLE_KEYS))
        if is_sine == is_table:
            found = ", ".join(str(k) for k in raw) or "none"
            self.fail(where, f"expected {forms} (keys given: {found})")
        if is_sine:
            self.table(raw, where, SINE_KEYS, required=("mean", "amplitude", "omega"))
            return Param(
                name,
                kind="sine",
                mean=self.number(raw["mean"], f"{where}.mean"),
                amplitude=self.number(raw["amplitude"], f"{where}.amplitude"),
                omega=self.number(raw["omega"], f"{where}.omega"),
                phase=self.number(raw.get("phase", 0.0), f"{where}.phase"),
            )
        self.table(raw, where, TABLE_KEYS, required=TABLE_KEYS)
        t = self.increasing(raw["t"], f"{where}.t", "time")
        values = self.vector(raw["value"], f"{where}.value", len(t), f"one per entry of {where}.t")
        return Param(name, kind="table", t=t, values=values)

    def check_delay_param(self, param: Param, use: str) -> None:
        where = join_key("params", param.name)
        role = f"used as a delay ({use})"
        if param.kind == "unknown":
            return  # no value: its bounds are checked with the unknown
        if param.kind == "constant":
            if param.value < 0:
                self.fail(where, f"{role} but its value {shown(param.value)} is negative")
        elif param.kind == "sine":
            low = param.mean - abs(param.amplitude)
            if low < 0:
                self.fail(where, f"{role} but it goes negative (mean - |amplitude| = {shown(low)})")
            rate = abs(param.amplitude * param.omega)
            if not rate < 1.0:
                self.fail(
                    where,
                    f"{role} but its rate |amplitude * omega| = {shown(rate)} is not below 1 "
                    "(a delay must change slower than time)",
                )
        else:
            low = min(param.values)
            if low < 0:
                self.fail(
                    where, f"{role} but it goes negative (its smallest value is {shown(low)})"
                )
            for k in range(1, len(param.t)):
                slope = (param.values[k] - param.values[k - 1]) / (param.t[k] - param.t[k - 1])
                if not abs(slope) < 1.0:
                    self.fail(
                        where,
                        f"{role} but its rate between t = {shown(param.t[k - 1])} and "
                        f"t = {shown(param.t[k])} is {shown(slope)}, not below 1 in magnitude "
                        "(a delay must change slower than time)",
                    )
        self.history(where, param.max_value)

    # -- matrices, delays, terms, kernels ------------------------------------------------------

    def matrix(self, value: Any, where: str, which: str) -> Matrix:
        """An A (n x n) or B (n x p) matrix; infers n and p on first sight."""
        rows = self.array(value, where, "a matrix (a list of rows)")
        if not rows:
            self.fail(where, "is empty (expected a list of rows)")
        for i, row in enumerate(rows):
            if not is_array(row):
                self.fail(where, f"row {i} is {shown(row)}, expected a list of entries")
        if self.n is None:
            self.n, self.n_from = len(rows), f"states, as in {where}"
        if len(rows) != self.n:
            self.fail(where, f"has {len(rows)} rows, expected {self.n} ({self.n_from})")
        if which == "A":
            cols, label = self.n, self.n_from
        else:
            if self.p is None:
                self.p, self.p_from = len(rows[0]), f"inputs, as in {where}"
            if self.p == 0:
                self.fail(
                    where,
                    "the scenario has no inputs (p = 0); leave B out or give inputs >= 1"
                    if self.p_from == "inputs"
                    else "row 0 is empty; a B matrix needs at least one column (one per input)",
                )
            cols, label = self.p, self.p_from
        for i, row in enumerate(rows):
            if len(row) != cols:
                self.fail(where, f"row {i} has {len(row)} entries, expected {cols} ({label})")
        return tuple(
            tuple(self.entry(v, where, f"row {i}, column {j}") for j, v in enumerate(row))
            for i, row in enumerate(rows)
        )

    def entry(self, value: Any, where: str, at: str) -> Entry:
        if is_number(value):
            return Entry(self.number(value, where))
        if isinstance(value, str):
            negative = value.startswith("-")
            name = value[1:] if negative else value
            if IDENTIFIER.fullmatch(name):
                self.reference(name, where, at)
                return Entry(-1.0 if negative else 1.0, name)
        self.fail(where, f"{at}: {shown(value)} is not a number, a parameter name or '-name'")

    def reference(self, name: str, where: str, at: str) -> None:
        if name not in self.params:
            defined = ", ".join(self.params) or "none"
            self.fail(where, f"{at}: {name!r} is not a defined parameter (defined: {defined})")
        self.used.add(name)

    def delay_ref(self, value: Any, where: str) -> Ref:
        if is_number(value):
            delay = self.number(value, where, at_least=0.0, what="a delay >= 0 (seconds)")
            self.history(where, delay)
            return delay
        if isinstance(value, str):
            if not IDENTIFIER.fullmatch(value):
                self.fail(where, f"{shown(value)} is not a number >= 0 or a parameter name")
            self.reference(value, where, "delay")
            self.delay_uses.setdefault(value, where)
            return value
        self.fail(
            where,
            f"expected a number >= 0, a parameter name or a list of n of those, got {shown(value)}",
        )

    def delays(self, value: Any, where: str) -> tuple[tuple[Ref, ...], bool]:
        if is_array(value):
            if len(value) != self.n:
                self.fail(
                    where,
                    f"has {len(value)} entries, expected {self.n} "
                    f"(one per equation; {self.n_from})",
                )
            return tuple(self.delay_ref(v, f"{where}[{j}]") for j, v in enumerate(value)), True
        return (self.delay_ref(value, where),) * self.n, False

    def matrices(self, item: Mapping, where: str, what: str) -> tuple[Matrix | None, Matrix | None]:
        if "A" not in item and "B" not in item:
            self.fail(where, f"{what} needs A or B (or both)")
        a = self.matrix(item["A"], f"{where}.A", "A") if "A" in item else None
        b = self.matrix(item["B"], f"{where}.B", "B") if "B" in item else None
        return a, b

    def term(self, item: Mapping, where: str) -> Term:
        self.table(item, where, TERM_KEYS, required=("delay",))
        a, b = self.matrices(item, where, "a term")
        delay, per_equation = self.delays(item["delay"], f"{where}.delay")
        return Term(delay=delay, A=a, B=b, per_equation=per_equation)

    def kernel(self, item: Mapping, where: str) -> Kernel:
        self.table(item, where, KERNEL_KEYS, required=("to",))
        name = item.get("name")  # checked by collect_kernel_names
        lower = self.number(
            item.get("from", 0.0), f"{where}.from", at_least=0.0, what="a number >= 0"
        )
        upper = self.number(item["to"], f"{where}.to", above=lower, what="a number above from")
        self.history(f"{where}.to", upper)
        a, b = self.matrices(item, where, "a kernel")
        weight = item.get("weight", "uniform")
        wwhere = f"{where}.weight"
        if isinstance(weight, str) and weight == "uniform":
            xi, values, uniform = (lower, upper), (1.0, 1.0), True
        elif isinstance(weight, Mapping):
            self.table(weight, wwhere, ("xi", "value"), required=("xi", "value"))
            xi = self.increasing(weight["xi"], f"{wwhere}.xi", "point")
            if xi[0] < lower or xi[-1] > upper:
                self.fail(
                    f"{wwhere}.xi",
                    f"points must lie within [from, to] = [{shown(lower)}, {shown(upper)}]",
                )
            values = self.vector(weight["value"], f"{wwhere}.value", len(xi), "one per xi")
            uniform = False
        else:
            self.fail(wwhere, f'expected "uniform" or a {{xi, value}} table, got {shown(weight)}')
        return Kernel(name, lower, upper, xi, values, uniform, A=a, B=b)

    # -- [forcing], [input], [initial], [measurement] ------------------------------------------

    def forcing(self, value: Any, n: int) -> Forcing:
        self.table(value, "forcing", FORCING_KEYS, required=("amplitude", "omega"))
        return Forcing(
            amplitude=self.vector(value["amplitude"], "forcing.amplitude", n, "states"),
            omega=self.number(value["omega"], "forcing.omega"),
            phase=self.number(value.get("phase", 0.0), "forcing.phase"),
        )

    def input(self, value: Any, p: int) -> InputSpec:
        if not isinstance(value, Mapping):
            self.fail("input", f"expected a table, got {shown(value)}")
        if "kind" not in value:
            self.fail("input.kind", f"required key is missing (one of {', '.join(INPUT_KEYS)})")
        kind = value["kind"]
        if not isinstance(kind, str) or kind not in INPUT_KEYS:
            self.fail(
                "input.kind",
                f"{shown(kind)} is not an input kind (one of {', '.join(INPUT_KEYS)})",
            )
        if p == 0 and kind != "zero":
            self.fail(
                "input.kind",
                f"{kind!r} needs inputs, but the scenario has none "
                "(p = 0: no B matrix and no inputs)",
            )
        self.table(value, "input", INPUT_COMMON_KEYS + INPUT_KEYS[kind])
        fields: dict[str, Any] = {"kind": kind}
        if "seed" in value:
            fields["seed"] = self.integer(
                value["seed"], "input.seed", at_least=0, what="an integer >= 0"
            )
        if "past" in value:
            fields["past"] = self.vector(value["past"], "input.past", p, "inputs")
        if kind in ("constant", "step"):
            if "value" not in value:
                self.fail("input.value", f"required key is missing (a list of {p} numbers)")
            fields["value"] = self.vector(value["value"], "input.value", p, "inputs")
            if kind == "step":
                fields["at"] = self.number(value.get("at", 0.0), "input.at")
        elif kind == "multisine":
            fields.update(self.multisine(value, p))
        elif kind in ("smooth_random", "piecewise_constant"):
            fields["amplitude"] = self.amplitudes(value.get("amplitude", 1.0), p)
            if kind == "smooth_random":
                fields["components"] = self.size(
                    value.get("components", 8), "input.components", at_least=1
                )
                low = self.number(
                    value.get("omega_min", 0.2),
                    "input.omega_min",
                    at_least=0.0,
                    what="a number >= 0 (rad/s)",
                )
                high = self.number(
                    value.get("omega_max", 2.0),
                    "input.omega_max",
                    at_least=low,
                    what="a number >= omega_min (rad/s)",
                )
                if high == 0.0:
                    self.fail("input.omega_max", "must be greater than 0 (rad/s)")
                fields.update(omega_min=low, omega_max=high)
            else:
                fields["hold"] = self.number(
                    value.get("hold", 1.0), "input.hold", at_least=self.dt, what="a time >= dt"
                )
        return InputSpec(**fields)

    def amplitudes(self, value: Any, p: int) -> tuple[float, ...]:
        if is_number(value):
            return (self.number(value, "input.amplitude", at_least=0.0, what="a number >= 0"),) * p
        if not is_array(value):
            self.fail(
                "input.amplitude",
                f"expected a number >= 0 or a list of {p}, got {shown(value)}",
            )
        return self.vector(value, "input.amplitude", p, "inputs", at_least=0.0)

    def multisine(self, value: Mapping, p: int) -> dict[str, Any]:
        if "amplitude" not in value or "omega" not in value:
            missing = "amplitude" if "amplitude" not in value else "omega"
            self.fail(f"input.{missing}", "required key is missing (a list of K or p lists of K)")
        shape: dict[str, Any] = {}
        out = {}
        for key in ("amplitude", "omega", "phase"):
            if key == "phase" and key not in value:
                out["sine_phase"] = tuple(tuple(0.0 for _ in row) for row in out["sine_amplitude"])
                continue
            out[f"sine_{key}"] = self.sine_rows(value[key], f"input.{key}", p, shape)
        return out

    def sine_rows(
        self, value: Any, where: str, p: int, shape: dict
    ) -> tuple[tuple[float, ...], ...]:
        """One list of K (every channel) or p lists of K, as p rows of K."""
        what = f"a list of K numbers or {p} lists of K"
        items = self.array(value, where, what)
        if items and all(is_array(row) for row in items):
            if len(items) != p:
                self.fail(where, f"has {len(items)} rows, expected {p} (inputs) or one flat list")
            rows = items
        elif all(not is_array(v) for v in items):
            rows = [items] * p
        else:
            self.fail(where, f"mixes numbers and lists (expected {what})")
        if "K" not in shape:
            if not rows[0]:
                self.fail(where, "is empty (expected at least one sine)")
            shape["K"], shape["from"] = len(rows[0]), where
        out = []
        for i, row in enumerate(rows):
            if len(row) != shape["K"]:
                self.fail(
                    where,
                    f"row {i} has {len(row)} entries, expected {shape['K']} (as {shape['from']})",
                )
            out.append(tuple(self.number(v, f"{where}[{j}]") for j, v in enumerate(row)))
        return tuple(out)

    def initial(self, value: Any, n: int, given: bool = True) -> Initial:
        self.table(value, "initial", INITIAL_KEYS)
        past = value.get("past", [0.0] * n)
        if isinstance(past, Mapping):
            self.table(past, "initial.past", ("t", "x"), required=("t", "x"))
            past_t = self.increasing(past["t"], "initial.past.t", "time")
            if past_t[-1] != 0.0:
                self.fail("initial.past.t", f"must end at 0, ends at {shown(past_t[-1])}")
            self.history("initial.past.t", -past_t[0])
            rows = self.array(past["x"], "initial.past.x", f"a list of {len(past_t)} rows")
            if len(rows) != len(past_t):
                self.fail(
                    "initial.past.x",
                    f"has {len(rows)} rows, expected {len(past_t)} "
                    "(one per entry of initial.past.t)",
                )
            past_x = tuple(
                self.vector(row, f"initial.past.x[{k}]", n, "states") for k, row in enumerate(rows)
            )
        elif is_array(past):
            past_t, past_x = (), (self.vector(past, "initial.past", n, "states"),)
        else:
            self.fail(
                "initial.past",
                f"expected a list of {n} numbers or a {{t, x}} table, got {shown(past)}",
            )
        if "x0" in value:
            x0 = self.vector(value["x0"], "initial.x0", n, "states")
        else:
            x0 = past_x[-1]
        return Initial(past_x=past_x, x0=x0, past_t=past_t, given=given)

    def measurement(self, value: Any) -> Measurement:
        self.table(value, "measurement", MEASUREMENT_KEYS)
        xdot = value.get("xdot", True)
        if not isinstance(xdot, bool):
            self.fail("measurement.xdot", f"expected true or false, got {shown(xdot)}")
        noise = self.number(
            value.get("noise_std", 0.0), "measurement.noise_std", at_least=0.0, what="a number >= 0"
        )
        return Measurement(xdot=xdot, noise_std=noise)

    # -- [data] --------------------------------------------------------------------------------

    def data(self, value: Any) -> DataSpec:
        self.table(value, "data", DATA_KEYS, required=("file",))
        file = self.string(value["file"], "data.file")
        if not file or "\0" in file:
            self.fail("data.file", f"{shown(file)} is not a file name")
        if (
            not os.path.isabs(file)
            and self.source not in ("<dict>",)
            and not self.source.startswith(BUILTIN_PREFIX)
        ):
            file = os.path.join(os.path.dirname(self.source), file)
        columns = value.get("columns", {})
        if not isinstance(columns, Mapping):
            self.fail("data.columns", f'expected a table role = "column", got {shown(columns)}')
        pairs = []
        for role, column in columns.items():
            where = join_key("data.columns", role)
            if not isinstance(role, str) or not COLUMN_ROLE.fullmatch(role):
                self.fail(where, "not a column role (t, x0.., xdot0.., u0.., udot0.., truth_NAME)")
            pairs.append((role, self.string(column, where)))
        dt = None
        if "dt" in value:
            dt = self.number(value["dt"], "data.dt", above=0.0, what="a number > 0 (seconds)")
        hold = value.get("hold", "auto")
        if not (isinstance(hold, bool) or hold == "auto"):
            self.fail("data.hold", f'expected "auto", true or false, got {shown(hold)}')
        gap = self.number(value.get("gap", 1.5), "data.gap", above=1.0, what="a number > 1 (steps)")
        return DataSpec(file=file, columns=tuple(pairs), dt=dt, hold=hold, gap=gap)

    # -- [unknown] -----------------------------------------------------------------------------

    def unknowns(self, value: Any, kernels: tuple[Kernel, ...]) -> tuple[Unknown, ...]:
        if not isinstance(value, Mapping):
            self.fail("unknown", f"expected a table, got {shown(value)}")
        by_name = {k.name: k for k in kernels if k.name is not None}
        out = []
        for name, raw in value.items():
            where = join_key("unknown", name)
            if name in self.params and not (name in self.hidden and name not in self.used):
                out.append(self.unknown_param(self.params[name], raw, where))
            elif name in by_name:
                out.append(self.unknown_kernel(by_name[name], raw, where))
            else:
                # (a model's unknown needs no value in [params], but some term must use it)
                params = ", ".join(p for p in self.params if p not in self.hidden) or "none"
                named = ", ".join(by_name) or "none"
                self.fail(where, f"not a parameter ({params}) or a named kernel ({named})")
        return tuple(out)

    def bounds(self, raw: Mapping, where: str) -> tuple[float, float, float | None]:
        low = self.number(raw["min"], f"{where}.min")
        high = self.number(raw["max"], f"{where}.max")
        if not low < high:
            self.fail(f"{where}.min", f"{shown(low)} is not below max ({shown(high)})")
        guess = None
        if "guess" in raw:
            guess = self.number(raw["guess"], f"{where}.guess")
            if not low <= guess <= high:
                self.fail(
                    f"{where}.guess",
                    f"{shown(guess)} is outside [min, max] = [{shown(low)}, {shown(high)}]",
                )
        return low, high, guess

    def unknown_param(self, param: Param, raw: Any, where: str) -> Unknown:
        if isinstance(raw, Mapping) and "grid" in raw:
            self.fail(f"{where}.grid", f"only a kernel takes grid, and {param.name} is a parameter")
        self.table(raw, where, UNKNOWN_PARAM_KEYS, required=("min", "max"))
        low, high, guess = self.bounds(raw, where)
        if param.name not in self.used:
            self.fail(
                where,
                f"parameter {param.name} is used by no term, kernel or rhs, so it cannot be "
                "identified",
            )
        if param.name in self.delay_uses:
            if low < 0:
                self.fail(f"{where}.min", f"{shown(low)} is negative, but {param.name} is a delay")
            self.history(f"{where}.max", high)
        if param.kind == "unknown":
            return Unknown(param.name, low, high, guess)  # a model: no truth to check
        if param.kind == "constant":
            truth = (param.value, param.value)
        elif param.kind == "sine":
            truth = (param.mean - abs(param.amplitude), param.mean + abs(param.amplitude))
        else:
            truth = (min(param.values), max(param.values))
        if truth[0] < low or truth[1] > high:
            truth_text = (
                shown(truth[0])
                if truth[0] == truth[1]
                else f"[{shown(truth[0])}, {shown(truth[1])}]"
            )
            self.fail(
                where,
                f"the true value {truth_text} (params.{param.name}) is outside "
                f"[min, max] = [{shown(low)}, {shown(high)}]",
            )
        return Unknown(param.name, low, high, guess)

    def unknown_kernel(self, kernel: Kernel, raw: Any, where: str) -> Unknown:
        self.table(raw, where, UNKNOWN_KERNEL_KEYS, required=("grid", "min", "max"))
        grid = self.size(raw["grid"], f"{where}.grid", at_least=2)
        low, high, guess = self.bounds(raw, where)
        span = kernel.upper - kernel.lower
        for q in range(grid):
            w = kernel.weight(kernel.lower + span * q / (grid - 1))
            if not low <= w <= high:
                self.fail(
                    where,
                    f"the kernel's true weight at grid point {q} ({shown(w)}) is "
                    f"outside [min, max] = [{shown(low)}, {shown(high)}]",
                )
        return Unknown(kernel.name, low, high, guess, kind="kernel", grid=grid)
