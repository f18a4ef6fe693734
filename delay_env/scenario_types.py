"""The validated, immutable form of a scenario file (``docs/scenarios.md``).

`delay_env.scenario.load_scenario` turns a TOML file, a built-in name or a parsed dict into a
`Scenario`; everything downstream (signals, the simulation core, the environments, the
estimators) reads only these types. Every container is a tuple, every class a frozen dataclass,
so a `Scenario` is hashable, picklable and cannot be changed after validation.

Matrices are tuples of rows of `Entry`; a matrix entry is ``coefficient * param`` when it refers
to a parameter (``"a"`` gives ``Entry(1.0, "a")``, ``"-a"`` gives ``Entry(-1.0, "a")``) and the
plain ``coefficient`` otherwise (``2.5`` gives ``Entry(2.5, None)``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

#: A number or the name of a parameter of ``[params]``.
Ref = float | str


@dataclass(frozen=True)
class Entry:
    """One matrix entry: ``coefficient * params[param]``, or ``coefficient`` when `param` is
    None."""

    coefficient: float
    param: str | None = None


Matrix = tuple[tuple[Entry, ...], ...]


@dataclass(frozen=True)
class Param:
    """A named scalar of ``[params]``.

    kind ``"constant"``: `value`. kind ``"sine"``: ``mean + amplitude*sin(omega*t + phase)``.
    kind ``"table"``: piecewise linear through (`t`, `values`), constant outside the table.
    kind ``"unknown"``: the value is hidden (an estimator's view of an unknown; see
    `Scenario.masked`).
    """

    name: str
    kind: str = "constant"
    value: float = 0.0
    mean: float = 0.0
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0
    t: tuple[float, ...] = ()
    values: tuple[float, ...] = ()

    @property
    def is_time_varying(self) -> bool:
        return (self.kind == "sine" and self.amplitude != 0.0) or (
            self.kind == "table" and len(set(self.values)) > 1
        )

    @property
    def max_abs(self) -> float:
        """The largest |value| over all t (NaN for an unknown)."""
        if self.kind == "constant":
            return abs(self.value)
        if self.kind == "sine":
            return abs(self.mean) + abs(self.amplitude)
        if self.kind == "table":
            return max(abs(v) for v in self.values)
        return math.nan

    def value_at(self, t: float) -> float:
        """The value at time t (NaN for an unknown)."""
        if self.kind == "sine":
            return self.mean + self.amplitude * math.sin(self.omega * t + self.phase)
        if self.kind == "table":
            return float(np.interp(t, self.t, self.values))
        return self.value

    @property
    def max_value(self) -> float:
        if self.kind == "constant":
            return self.value
        if self.kind == "sine":
            return self.mean + abs(self.amplitude)
        if self.kind == "table":
            return max(self.values)
        return math.nan


@dataclass(frozen=True)
class Term:
    """One ``[[terms]]`` entry: ``A x(t - delay_j) + B u(t - delay_j)`` in equation j.

    `delay` always has n entries (a scalar delay in the file is repeated); `per_equation` says
    whether the file gave a list (model 44).
    """

    delay: tuple[Ref, ...]
    A: Matrix | None = None
    B: Matrix | None = None
    per_equation: bool = False


@dataclass(frozen=True)
class Kernel:
    """One ``[[kernels]]`` entry: ``integral_lower^upper w(xi) [A x(t - xi) + B u(t - xi)] dxi``.

    The weight is piecewise linear through (`weight_xi`, `weight_value`), zero outside
    [lower, upper]; ``"uniform"`` is stored as ``weight_xi=(lower, upper)``,
    ``weight_value=(1.0, 1.0)`` with `uniform` True.
    """

    name: str | None
    lower: float
    upper: float
    weight_xi: tuple[float, ...]
    weight_value: tuple[float, ...]
    uniform: bool = True
    A: Matrix | None = None
    B: Matrix | None = None

    def weight(self, xi: float) -> float:
        if xi < self.lower or xi > self.upper:
            return 0.0
        xs, vs = self.weight_xi, self.weight_value
        if xi <= xs[0]:
            return vs[0]
        for k in range(1, len(xs)):
            if xi <= xs[k]:
                w = (xi - xs[k - 1]) / (xs[k] - xs[k - 1])
                return (1.0 - w) * vs[k - 1] + w * vs[k]
        return vs[-1]


@dataclass(frozen=True)
class Forcing:
    """The known term ``W(t) = amplitude * sin(omega*t + phase)`` (Remark 1), amplitude shape
    (n,)."""

    amplitude: tuple[float, ...]
    omega: float = 0.0
    phase: float = 0.0


@dataclass(frozen=True)
class InputSpec:
    """The ``[input]`` table, normalised.

    Fields used per kind: ``constant`` and ``step``: `value` (p,), ``step`` also `at`;
    ``multisine``: `sine_amplitude`, `sine_omega`, `sine_phase`, each p rows of K;
    ``smooth_random``: `amplitude` (p,), `components`, `omega_min`, `omega_max`;
    ``piecewise_constant``: `amplitude` (p,), `hold`. `seed` fixes the random ones; `past` (p,)
    makes u constant for t < 0.
    """

    kind: str = "zero"
    value: tuple[float, ...] = ()
    at: float = 0.0
    sine_amplitude: tuple[tuple[float, ...], ...] = ()
    sine_omega: tuple[tuple[float, ...], ...] = ()
    sine_phase: tuple[tuple[float, ...], ...] = ()
    amplitude: tuple[float, ...] = ()
    components: int = 8
    omega_min: float = 0.2
    omega_max: float = 2.0
    hold: float = 1.0
    seed: int | None = None
    past: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Initial:
    """x for t <= 0: `past_x` is one row (a constant) when `past_t` is empty, else samples at
    `past_t` (increasing, last one 0), linear between and constant before the first; `x0` is
    x(0), which may differ from the past's value at 0. `given` is False when the file left
    ``[initial]`` out (the default: zeros); fitted to data, a model then takes the data's
    first window as its initial function (`delay_env.recorded`)."""

    past_x: tuple[tuple[float, ...], ...]
    x0: tuple[float, ...]
    past_t: tuple[float, ...] = ()
    #: whether the file gave ``[initial]`` (not part of ``==``: the same initial function)
    given: bool = field(default=True, compare=False)


@dataclass(frozen=True)
class DataSpec:
    """The ``[data]`` table of a model: the recorded samples it is fitted to.

    `file` is resolved against the model file's folder; `columns` maps a role (``t``, ``x0``,
    ``u0``, ...) to the file's column name; `dt` is the grid the samples are resampled onto
    (None: their median step); `hold` says whether inputs are held between samples
    (``"auto"``, True or False); `gap` is the longest interval, in steps, that is interpolated
    across rather than counted as missing."""

    file: str
    columns: tuple[tuple[str, str], ...] = ()
    dt: float | None = None
    hold: str | bool = "auto"
    gap: float = 1.5


@dataclass(frozen=True)
class Measurement:
    xdot: bool = True
    noise_std: float = 0.0


@dataclass(frozen=True)
class Unknown:
    """One ``[unknown]`` line. kind ``"param"`` (one action entry) or ``"kernel"`` (`grid`
    entries: the kernel's weight at `grid` evenly spaced points of [lower, upper])."""

    name: str
    low: float
    high: float
    guess: float | None = None
    kind: str = "param"
    grid: int = 1

    @property
    def size(self) -> int:
        return self.grid if self.kind == "kernel" else 1

    @property
    def action_names(self) -> tuple[str, ...]:
        if self.kind == "kernel":
            return tuple(f"{self.name}[{q}]" for q in range(self.grid))
        return (self.name,)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (``docs/scenarios.md``). Immutable; build it with `load_scenario`."""

    name: str
    dt: float
    duration: float
    states: int
    inputs: int
    params: tuple[Param, ...] = ()
    terms: tuple[Term, ...] = ()
    kernels: tuple[Kernel, ...] = ()
    forcing: Forcing | None = None
    input: InputSpec = field(default_factory=InputSpec)
    initial: Initial | None = None
    measurement: Measurement = field(default_factory=Measurement)
    unknowns: tuple[Unknown, ...] = ()
    description: str = ""
    #: the nonlinear part of the right-hand side, one expression per state (model (23))
    rhs: tuple[str, ...] = ()
    #: the recorded samples a model is fitted to (``[data]``), or None
    data: DataSpec | None = None
    #: the file's text (empty when built from a dict); kept for logs
    source: str = field(default="", compare=False)
    #: where the file came from ("builtin:example1", a path, or "<dict>")
    origin: str = field(default="<dict>", compare=False)

    # -- lookups -------------------------------------------------------------------------
    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def kernel(self, name: str) -> Kernel:
        for k in self.kernels:
            if k.name == name:
                return k
        raise KeyError(name)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    @property
    def unknown_names(self) -> tuple[str, ...]:
        """Names of the action's entries, in order (a kernel of grid K gives K names)."""
        return tuple(name for u in self.unknowns for name in u.action_names)

    @property
    def action_size(self) -> int:
        return sum(u.size for u in self.unknowns)

    @property
    def n_steps(self) -> int:
        """Steps per episode: the env truncates after this many."""
        return max(1, int(round(self.duration / self.dt)))

    @property
    def missing_for_simulation(self) -> list[str]:
        """What a simulation of this scenario lacks (empty: it can be simulated): ``dt``,
        ``duration`` or the true value of an unknown. A model of the plant's structure alone
        (no truth) can only be fitted to data."""
        missing = [key for key in ("dt", "duration") if not math.isfinite(getattr(self, key))]
        hidden = {u.name for u in self.unknowns if u.kind == "param"}
        missing += [
            f"params.{p.name}" for p in self.params if p.kind == "unknown" and p.name in hidden
        ]
        return missing

    @property
    def is_model(self) -> bool:
        """Whether this is a model to fit to data only (see `missing_for_simulation`)."""
        return bool(self.missing_for_simulation)

    @property
    def nonlinear(self):
        """The parsed `rhs` (`delay_env.nonlinear.NonlinearModel`), None without one."""
        if not self.rhs:
            return None
        from .nonlinear import nonlinear_model

        return nonlinear_model(self.rhs, self.states, self.inputs, self.param_names)

    def delay_params(self) -> set[str]:
        """Names of the parameters used as a delay somewhere."""
        names = {d for term in self.terms for d in term.delay if isinstance(d, str)}
        if self.rhs:
            names |= self.nonlinear.delay_params()
        return names

    def delay_bound(self, ref: Ref, *, with_unknown_bounds: bool = True) -> float:
        """The largest value a delay reference takes over the episode (an unknown's max bound
        included when `with_unknown_bounds`)."""
        if isinstance(ref, str):
            value = self.param(ref).max_value
            if with_unknown_bounds:
                for u in self.unknowns:
                    if u.name == ref:
                        value = u.high if math.isnan(value) else max(value, u.high)
            return value
        return float(ref)

    @property
    def h_max(self) -> float:
        """The longest delay the plant or an estimate can reach: what the history must hold."""
        h = 0.0
        for term in self.terms:
            for d in term.delay:
                h = max(h, self.delay_bound(d))
        for k in self.kernels:
            h = max(h, k.upper)
        if self.rhs:
            from .nonlinear import nonlinear_delay_bound

            for lookup in self.nonlinear.lookups:
                h = max(h, nonlinear_delay_bound(self, lookup[2]))
        if self.initial is not None and self.initial.past_t:
            h = max(h, -self.initial.past_t[0])
        return h

    def masked(self) -> Scenario:
        """This scenario with the unknowns' true values removed: what an estimator may know.

        Unknown parameters become ``Param(name, kind="unknown", value=nan)``; an unknown
        kernel's weight becomes NaN on its points."""
        hidden = {u.name for u in self.unknowns}
        params = tuple(
            Param(p.name, kind="unknown", value=math.nan) if p.name in hidden else p
            for p in self.params
        )
        kernels = tuple(
            dataclasses.replace(k, weight_value=tuple(math.nan for _ in k.weight_value))
            if k.name in hidden
            else k
            for k in self.kernels
        )
        return dataclasses.replace(self, params=params, kernels=kernels, source="")
