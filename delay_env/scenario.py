"""Load and validate scenario files; write a `Scenario` back as a TOML-shaped dict.

A scenario is one TOML file that says everything about one identification task (the format is
``docs/scenarios.md``). `load_scenario` reads one from a built-in name, a path or an already-parsed
dict, checks all of it, and returns an immutable `Scenario` (``scenario_types.py``); a bad file
raises `ScenarioError`, and nothing else:

>>> from delay_env.scenario import load_scenario, scenario_to_dict
>>> s = load_scenario("example1")
>>> s.states, s.inputs, s.unknown_names
(1, 0, ('h',))
>>> load_scenario(scenario_to_dict(s)) == s
True

Sources
-------
- a built-in name: ``"example1"``, ``"example2"``, ``"example3"`` (see `list_builtin_scenarios`),
  also accepted as ``"builtin:example1"``. A built-in name wins over a file of the same name in
  the working directory; write ``"./example1"`` to mean the file.
- a path (``str`` or ``os.PathLike``), normally ending in ``.toml``. A string that is neither a
  built-in name nor an existing file is reported as a missing file when it looks like a path
  (it ends in ``.toml`` or contains a separator) and as an unknown built-in otherwise.
- a dict with the structure of the TOML file (tuples may stand for arrays; numbers may be any
  real number type, except ``bool``).
- a `Scenario`, returned unchanged.

`Scenario.origin` is ``"builtin:NAME"``, the path as given, or ``"<dict>"``; `Scenario.source`
is the file's text (empty for a dict). Neither takes part in ``==``.

Defaults and rules beyond ``docs/scenarios.md``
------------------------------------------
Top level
    ``name`` matches ``[A-Za-z0-9_.-]+``, is at most 128 characters and is not made of dots only
    (it becomes part of file names). ``description`` defaults to ``""``. ``dt`` must not exceed
    ``duration``. ``dt`` and ``duration`` may be left out (NaN): the file is then a *model*,
    fitted to data (``[data]``, `Scenario.is_model`), as is a file whose unknown has no value
    in ``[params]``. ``states`` (1 to 10,000) and ``inputs`` (0 to 10,000) are integers; when left
    out, n is the row count of the first ``A`` or ``B`` and p the column count of the first ``B``
    (0 when there is no ``B``). A scenario without any matrix must give ``states``. Giving
    ``inputs`` without any ``B`` is allowed (u is then observed but does not act on the plant).
    ``duration / dt`` must stay below 10^9 steps, and so must every span of history the scenario
    can need (a delay, a delay unknown's ``max``, a kernel's ``to``, the initial function's first
    time) divided by dt.
``[params]``
    Names are identifiers (``[A-Za-z_][A-Za-z0-9_]*``) and differ from every kernel name. A sine
    parameter needs ``mean``, ``amplitude`` and ``omega``; ``phase`` defaults to 0 (rad, omega in
    rad/s). A table needs ``t`` (strictly increasing) and ``value`` of the same length >= 1; it is
    linear between its points and constant outside them. Parameters nobody uses are allowed.
    A parameter used as a delay must stay >= 0 and change at a rate below 1 at all times
    (sine: ``mean - |amplitude| >= 0`` and ``|amplitude * omega| < 1``; table: every value >= 0
    and every segment's slope below 1 in magnitude).
``[[terms]]``
    ``delay`` is required (write ``0.0`` for the undelayed part) and cannot be ``"-name"``.
    A scalar delay is stored repeated n times (``Term.per_equation`` False); a list gives one
    delay per equation (model 44; ``per_equation`` True, even when n = 1). Matrix entries are a
    number, ``"name"`` or ``"-name"``; nothing else (no ``"2*a"``, no ``"+a"``). ``B`` needs
    p >= 1 columns.
``[[kernels]]``
    ``from`` defaults to 0, ``to`` is required; ``weight`` defaults to ``"uniform"``. A table
    weight has ``xi`` strictly increasing inside [from, to] and ``value`` of the same length
    >= 1 (any sign); it is linear between its points, constant from them to the ends of
    [from, to], zero outside. ``name``, when given, is an identifier, unique among kernels.
``[forcing]``
    ``amplitude`` ([n]) and ``omega`` are required, ``phase`` defaults to 0.
``[input]``
    When the table is there, ``kind`` is required; without it the input is ``zero``. Each kind
    accepts its own keys only, plus ``seed`` (an integer >= 0) and ``past`` ([p]). Defaults:
    ``step.at = 0``; ``multisine.phase = 0``; ``smooth_random``: ``amplitude = 1``,
    ``components = 8`` (at most 10,000), ``omega_min = 0.2``, ``omega_max = 2.0`` (rad/s,
    ``0 <= omega_min <= omega_max``, ``omega_max > 0``); ``piecewise_constant``:
    ``amplitude = 1``, ``hold = 1`` (seconds, at least dt: jumps fall on the dt grid). The random
    kinds' amplitudes are >= 0, one number for every channel or a list of p. ``multisine``'s
    ``amplitude``, ``omega`` and ``phase`` are each one list of K (the same for every channel) or
    p lists of K, with one K >= 1 for all three; they are stored as p rows of K.
``[initial]``
    ``past`` defaults to zeros. Its table form has ``t`` strictly increasing and ending at 0,
    ``x`` one row of n per ``t``; before the first sample the past is constant. ``x0`` defaults
    to the past's value at 0. After loading, `Scenario.initial` is never None.
``[measurement]``
    ``xdot`` (a bool) defaults to true, ``noise_std`` (>= 0) to 0.
``[unknown]``
    Optional: no unknowns is a pure simulation. Each line needs ``min < max``; ``guess`` is
    optional and must lie in [min, max]. A parameter unknown must be used by a term or a kernel;
    if it is a delay, ``min >= 0``. A kernel unknown names a named kernel and needs ``grid`` (an
    integer from 2 to 10,000); its ``guess`` is one number for all grid points. The truth must
    be reachable: every value the parameter takes (its whole range when it varies in time), or
    the kernel's weight on its grid, lies within [min, max]. Lines keep their file order: it is
    the order of the action vector.

All numbers must be finite; integers are accepted wherever a number is expected, ``bool`` never.
Nothing in a file is evaluated: a string is a name or ``"-name"``, or it is refused.

Errors
------
`ScenarioError` (a `ValueError`) carries `source` (the path, ``"builtin:NAME"`` or ``"<dict>"``),
`where` (the table and key, as ``terms[1].A`` or ``unknown.h.min``; empty for a file that cannot
be read or parsed) and `reason`; its message is the one line ``source: where: reason``, e.g.
``plant.toml: terms[1].A: row 0 has 3 entries, expected 2 (states)``. A missing file says
``no such file``; a TOML syntax error gives tomllib's line and column.

Writing
-------
`scenario_to_dict` gives the TOML-shaped dict of a `Scenario`, with every default written out,
such that ``load_scenario(scenario_to_dict(s)) == s``. A masked scenario (`Scenario.masked`)
converts too, with NaN where values are hidden; that dict does not load back.
"""

from __future__ import annotations

import difflib
import functools
import math
import numbers
import os
import re
import stat
import tomllib
import warnings
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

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

__all__ = [
    "ScenarioError",
    "ScenarioWarning",
    "list_builtin_scenarios",
    "load_scenario",
    "scenario_to_dict",
]

NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]+")
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
MAX_NAME_LENGTH = 128
MAX_STEPS = 10**9
MAX_SIZE = 10_000  # states, inputs, smooth_random components, kernel grid points
#: a scenario file larger than this is refused unread
MAX_FILE_BYTES = 16 << 20
#: arrays nested deeper than this are refused (a matrix is 2 deep)
MAX_DEPTH = 32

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

_BUILTIN_PREFIX = "builtin:"


class ScenarioWarning(UserWarning):
    """A scenario that loads but is likely not what was meant (one line, like the errors)."""


class ScenarioError(ValueError):
    """A scenario that cannot be loaded: one line naming the file, the table and the key.

    Parameters
    ----------
    source : str
        The file's path as given, ``"builtin:NAME"`` or ``"<dict>"``.
    where : str
        The table and key, e.g. ``"terms[1].A"``; empty when the file cannot be read or parsed.
    reason : str
        What is wrong, and what was expected.
    """

    def __init__(self, source: str, where: str, reason: str):
        self.source = _one_line(source)
        self.where = _one_line(where)
        self.reason = _one_line(reason)
        parts = [self.source, self.where, self.reason] if self.where else [self.source, self.reason]
        super().__init__(": ".join(parts))

    def __reduce__(self):
        return type(self), (self.source, self.where, self.reason)


def _one_line(text: str) -> str:
    return " ".join(str(text).splitlines())


# -- public API ------------------------------------------------------------------------------


def list_builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted (``example1`` ...)."""
    folder = resources.files(__package__).joinpath("scenarios")
    return sorted(f.name[: -len(".toml")] for f in folder.iterdir() if f.name.endswith(".toml"))


def load_scenario(scenario: str | os.PathLike | Mapping[str, Any] | Scenario) -> Scenario:
    """Read, validate and build a scenario.

    Parameters
    ----------
    scenario : str, os.PathLike, Mapping or Scenario
        A built-in name (``"example1"`` or ``"builtin:example1"``), the path of a TOML file,
        a dict with the file's structure, or a `Scenario` (returned as is).

    Returns
    -------
    Scenario
        Validated and immutable; `Scenario.initial` is always set.

    Raises
    ------
    ScenarioError
        For anything wrong with the scenario, the file or the name; the message names the
        source, the table and the key.
    TypeError
        When `scenario` is none of the accepted types.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, Mapping):
        return _Parser("<dict>").scenario(scenario)
    if isinstance(scenario, str):
        name = scenario.removeprefix(_BUILTIN_PREFIX)
        builtins = list_builtin_scenarios()
        if name in builtins:
            return _load_builtin(name)
        if scenario.startswith(_BUILTIN_PREFIX) or not _looks_like_path(scenario):
            raise ScenarioError(
                scenario,
                "",
                f"no built-in scenario of that name (built-ins: {', '.join(builtins)})",
            )
        return _load_file(scenario)
    if isinstance(scenario, os.PathLike):
        return _load_file(os.fspath(scenario))
    raise TypeError(
        "load_scenario expects a built-in name, a path, a dict or a Scenario, "
        f"got {type(scenario).__name__}"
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


# -- sources -----------------------------------------------------------------------------------


def _looks_like_path(text: str) -> bool:
    return text.endswith(".toml") or "/" in text or os.sep in text or Path(text).exists()


@functools.cache
def _load_builtin(name: str) -> Scenario:
    origin = _BUILTIN_PREFIX + name
    text = (
        resources.files(__package__)
        .joinpath("scenarios")
        .joinpath(f"{name}.toml")
        .read_text(encoding="utf-8")
    )
    return _parse_text(text, origin)


def _file_kind(mode: int) -> str:
    for test, kind in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "not a file"


def _load_file(path: str) -> Scenario:
    # what is not a regular file is refused before it is opened (a FIFO would block, a
    # device never end), and so is a file larger than MAX_FILE_BYTES
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(path, "", "no such file") from None
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read the file ({exc.strerror or exc})") from None
    except ValueError:  # a NUL character in the path
        raise ScenarioError(path, "", "not a valid path") from None
    if stat.S_ISDIR(info.st_mode):
        raise ScenarioError(path, "", "is a directory, not a scenario file")
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError(path, "", f"not a regular file ({_file_kind(info.st_mode)})")
    if info.st_size > MAX_FILE_BYTES:
        raise ScenarioError(
            path,
            "",
            f"{info.st_size} bytes is more than the "
            f"{MAX_FILE_BYTES >> 20} MiB a scenario file may have",
        )
    try:
        with open(path, "rb") as stream:
            raw = stream.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read the file ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(
            path, "", f"is more than the {MAX_FILE_BYTES >> 20} MiB a scenario file may have"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "", f"not UTF-8 text (byte {exc.start})") from None
    return _parse_text(text, path)


def _parse_text(text: str, origin: str) -> Scenario:
    too_deep = _deep_nesting(text)
    if too_deep is not None:
        line, key = too_deep
        raise ScenarioError(
            origin,
            key,
            f"arrays nested more than {MAX_DEPTH} deep "
            f"(line {line}); no key of a scenario takes that",
        )
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer too long to convert
        raise ScenarioError(origin, "", f"invalid TOML: {exc}") from None
    except RecursionError:  # nesting the scan above did not see (inline tables)
        raise ScenarioError(origin, "", "values nested too deep to read") from None
    return _Parser(origin).scenario(data, text)


def _deep_nesting(text: str) -> tuple[int, str] | None:
    """(line, key) where arrays open more than MAX_DEPTH deep, or None: found before the TOML
    parser, which would recurse once per level. Strings and comments are skipped."""
    depth, line, key, start = 0, 1, "", 0
    i, size = 0, len(text)
    while i < size:
        c = text[i]
        if c == "\n":
            line += 1
            if depth == 0:
                start = i + 1
        elif c == "#":
            while i < size and text[i] != "\n":
                i += 1
            continue
        elif c in "\"'":
            quote = text[i : i + 3] if text[i : i + 3] in ('"""', "'''") else c
            i += len(quote)
            while i < size and not text.startswith(quote, i):
                if text[i] == "\\" and quote[0] == '"':
                    i += 1
                elif text[i] == "\n":
                    line += 1
                i += 1
            i += len(quote)
            continue
        elif c == "=" and depth == 0:
            key = text[start:i].strip()
        elif c == "[":
            depth += 1
            if depth > MAX_DEPTH:
                return line, key
        elif c == "]":
            depth = max(depth - 1, 0)
        i += 1
    return None


# -- validation ----------------------------------------------------------------------------


def _join(where: str, key: Any) -> str:
    if not isinstance(key, str):
        return f"{where}[{key!r}]" if where else repr(key)
    if not IDENTIFIER.fullmatch(key):
        key = repr(key)
    return f"{where}.{key}" if where else key


def _show(value: Any) -> str:
    """A value for an error message: short, and never more than one line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "a table"
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        return "a very large integer"
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_array(value: Any) -> bool:
    return isinstance(value, (list, tuple))


class _Parser:
    """One validation pass over a parsed scenario; every check raises `ScenarioError`."""

    def __init__(self, source: str):
        self.source = source
        self.dt = 1.0
        self.params: dict[str, Param] = {}
        self.kernel_names: set[str] = set()
        self.used: set[str] = set()  # parameters some matrix entry or delay refers to
        self.hidden: set[str] = set()  # unknowns without a value in [params] (a model)
        self.delay_uses: dict[str, str] = {}  # parameter used as a delay -> where first
        # n and p once known, and what fixed them (for messages)
        self.n: int | None = None
        self.p: int | None = None
        self.n_from = self.p_from = ""

    def fail(self, where: str, reason: str) -> NoReturn:
        raise ScenarioError(self.source, where, reason)

    # -- primitives ---------------------------------------------------------------------------

    def table(
        self, value: Any, where: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()
    ) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(where, f"expected a table, got {_show(value)}")
        for key in value:
            if key not in allowed:
                hint = ""
                if isinstance(key, str):
                    close = difflib.get_close_matches(key, allowed, n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else ""
                self.fail(_join(where, key), f"unknown key{hint} (allowed: {', '.join(allowed)})")
        for key in required:
            if key not in value:
                self.fail(_join(where, key), "required key is missing")
        return value

    def number(
        self,
        value: Any,
        where: str,
        *,
        at_least: float | None = None,
        above: float | None = None,
        what: str = "a number",
    ) -> float:
        if not _is_number(value):
            self.fail(where, f"expected {what}, got {_show(value)}")
        try:
            x = float(value)
        except (OverflowError, ValueError, TypeError):
            self.fail(where, f"{_show(value)} is not a finite number")
        if not math.isfinite(x):
            self.fail(where, f"{_show(value)} is not a finite number")
        if at_least is not None and x < at_least:
            self.fail(where, f"{_show(value)} is below {_show(at_least)} (expected {what})")
        if above is not None and not x > above:
            self.fail(
                where, f"{_show(value)} must be greater than {_show(above)} (expected {what})"
            )
        return x

    def integer(self, value: Any, where: str, *, at_least: int, what: str) -> int:
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            self.fail(where, f"expected {what}, got {_show(value)}")
        if value < at_least:
            self.fail(where, f"{_show(value)} is below {at_least} (expected {what})")
        return int(value)

    def size(self, value: Any, where: str, *, at_least: int) -> int:
        """A count (states, inputs, components, grid points): an integer, at most `MAX_SIZE`."""
        what = f"an integer from {at_least} to {MAX_SIZE}"
        count = self.integer(value, where, at_least=at_least, what=what)
        if count > MAX_SIZE:
            self.fail(where, f"{_show(value)} is above {MAX_SIZE} (expected {what})")
        return count

    def history(self, where: str, seconds: float) -> None:
        """Refuse a delay whose history could not be held: more than `MAX_STEPS` steps of dt."""
        if seconds / self.dt > MAX_STEPS:
            self.fail(
                where, f"{_show(seconds)} s of history is more than {MAX_STEPS:.0e} steps of dt"
            )

    def string(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            self.fail(where, f"expected a string, got {_show(value)}")
        return value

    def array(self, value: Any, where: str, what: str) -> list | tuple:
        if not _is_array(value):
            self.fail(where, f"expected {what}, got {_show(value)}")
        return value

    def vector(
        self, value: Any, where: str, length: int, label: str, *, at_least: float | None = None
    ) -> tuple[float, ...]:
        items = self.array(value, where, f"a list of {length} numbers ({label})")
        if len(items) != length:
            self.fail(where, f"has {len(items)} entries, expected {length} ({label})")
        return tuple(
            self.number(v, f"{where}[{j}]", at_least=at_least) for j, v in enumerate(items)
        )

    def increasing(self, value: Any, where: str, label: str) -> tuple[float, ...]:
        items = self.array(value, where, f"a list of numbers ({label})")
        if not items:
            self.fail(where, f"is empty (expected at least one {label})")
        xs = tuple(self.number(v, f"{where}[{j}]") for j, v in enumerate(items))
        for j in range(1, len(xs)):
            if not xs[j] > xs[j - 1]:
                self.fail(
                    where,
                    f"must be strictly increasing: entry {j} ({_show(xs[j])}) "
                    f"is not above entry {j - 1} ({_show(xs[j - 1])})",
                )
        return xs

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
            self.fail("dt", f"{_show(dt)} is longer than duration ({_show(duration)})")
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
        if self.n is None:
            self.fail("states", "cannot infer the number of states (no A or B matrix): give states")
        if self.p is None:
            self.p = 0
        n, p = self.n, self.p
        for pname, use in self.delay_uses.items():
            self.check_delay_param(self.params[pname], use)

        forcing = self.forcing(top["forcing"], n) if "forcing" in top else None
        input_spec = self.input(top["input"], p) if "input" in top else InputSpec()
        initial = self.initial(top.get("initial", {}), n, given="initial" in top)
        measurement = self.measurement(top.get("measurement", {}))
        unknowns = self.unknowns(top.get("unknown", {}), kernels)
        data_spec = self.data(top["data"]) if "data" in top else None
        self.warn_short_delays(terms)
        return Scenario(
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
        )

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
                    where = _join("params", d)
                else:
                    value = d
                if 0.0 < value < self.dt:
                    warnings.warn(
                        ScenarioWarning(
                            f"{self.source}: {where}: the delay {_show(value)} s is shorter than "
                            f"dt = {_show(self.dt)} s; samples dt apart cannot resolve it"
                        ),
                        stacklevel=4,
                    )
                    return

    def name(self, value: Any) -> str:
        name = self.string(value, "name")
        if not NAME_PATTERN.fullmatch(name):
            self.fail(
                "name", f"{_show(name)} must consist of letters, digits, '_', '.' and '-' only"
            )
        if len(name) > MAX_NAME_LENGTH:
            self.fail("name", f"is {len(name)} characters long, at most {MAX_NAME_LENGTH} allowed")
        if set(name) == {"."}:
            self.fail("name", f"{_show(name)} must not consist of dots only")
        return name

    def tables(self, value: Any, where: str) -> list | tuple:
        items = self.array(value, where, f"an array of tables ([[{where}]])")
        for i, item in enumerate(items):
            if not isinstance(item, Mapping):
                self.fail(f"{where}[{i}]", f"expected a table, got {_show(item)}")
        return items

    # -- [params] ------------------------------------------------------------------------------

    def collect_kernel_names(self, value: Any) -> set[str]:
        names: set[str] = set()
        if not _is_array(value):
            return names  # reported when the kernels are parsed
        for i, item in enumerate(value):
            if isinstance(item, Mapping) and "name" in item:
                where = f"kernels[{i}].name"
                name = self.string(item["name"], where)
                if not IDENTIFIER.fullmatch(name):
                    self.fail(where, f"{_show(name)} is not an identifier ([A-Za-z_][A-Za-z0-9_]*)")
                if name in names:
                    self.fail(where, f"{_show(name)} names another kernel too")
                names.add(name)
        return names

    def parse_params(self, value: Any) -> dict[str, Param]:
        if not isinstance(value, Mapping):
            self.fail("params", f"expected a table, got {_show(value)}")
        params: dict[str, Param] = {}
        for name, raw in value.items():
            where = _join("params", name)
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
        if _is_number(raw):
            return Param(name, value=self.number(raw, where))
        forms = "a number, a {mean, amplitude, omega, phase} table or a {t, value} table"
        if not isinstance(raw, Mapping):
            self.fail(where, f"expected {forms}, got {_show(raw)}")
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
        where = _join("params", param.name)
        role = f"used as a delay ({use})"
        if param.kind == "unknown":
            return  # no value: its bounds are checked with the unknown
        if param.kind == "constant":
            if param.value < 0:
                self.fail(where, f"{role} but its value {_show(param.value)} is negative")
        elif param.kind == "sine":
            low = param.mean - abs(param.amplitude)
            if low < 0:
                self.fail(where, f"{role} but it goes negative (mean - |amplitude| = {_show(low)})")
            rate = abs(param.amplitude * param.omega)
            if not rate < 1.0:
                self.fail(
                    where,
                    f"{role} but its rate |amplitude * omega| = {_show(rate)} is not below 1 "
                    "(a delay must change slower than time)",
                )
        else:
            low = min(param.values)
            if low < 0:
                self.fail(
                    where, f"{role} but it goes negative (its smallest value is {_show(low)})"
                )
            for k in range(1, len(param.t)):
                slope = (param.values[k] - param.values[k - 1]) / (param.t[k] - param.t[k - 1])
                if not abs(slope) < 1.0:
                    self.fail(
                        where,
                        f"{role} but its rate between t = {_show(param.t[k - 1])} and "
                        f"t = {_show(param.t[k])} is {_show(slope)}, not below 1 in magnitude "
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
            if not _is_array(row):
                self.fail(where, f"row {i} is {_show(row)}, expected a list of entries")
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
        if _is_number(value):
            return Entry(self.number(value, where))
        if isinstance(value, str):
            negative = value.startswith("-")
            name = value[1:] if negative else value
            if IDENTIFIER.fullmatch(name):
                self.reference(name, where, at)
                return Entry(-1.0 if negative else 1.0, name)
        self.fail(where, f"{at}: {_show(value)} is not a number, a parameter name or '-name'")

    def reference(self, name: str, where: str, at: str) -> None:
        if name not in self.params:
            defined = ", ".join(self.params) or "none"
            self.fail(where, f"{at}: {name!r} is not a defined parameter (defined: {defined})")
        self.used.add(name)

    def delay_ref(self, value: Any, where: str) -> Ref:
        if _is_number(value):
            delay = self.number(value, where, at_least=0.0, what="a delay >= 0 (seconds)")
            self.history(where, delay)
            return delay
        if isinstance(value, str):
            if not IDENTIFIER.fullmatch(value):
                self.fail(where, f"{_show(value)} is not a number >= 0 or a parameter name")
            self.reference(value, where, "delay")
            self.delay_uses.setdefault(value, where)
            return value
        self.fail(
            where,
            f"expected a number >= 0, a parameter name or a list of n of those, got {_show(value)}",
        )

    def delays(self, value: Any, where: str) -> tuple[tuple[Ref, ...], bool]:
        if _is_array(value):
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
                    f"points must lie within [from, to] = [{_show(lower)}, {_show(upper)}]",
                )
            values = self.vector(weight["value"], f"{wwhere}.value", len(xi), "one per xi")
            uniform = False
        else:
            self.fail(wwhere, f'expected "uniform" or a {{xi, value}} table, got {_show(weight)}')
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
            self.fail("input", f"expected a table, got {_show(value)}")
        if "kind" not in value:
            self.fail("input.kind", f"required key is missing (one of {', '.join(INPUT_KEYS)})")
        kind = value["kind"]
        if not isinstance(kind, str) or kind not in INPUT_KEYS:
            self.fail(
                "input.kind", f"{_show(kind)} is not an input kind (one of {', '.join(INPUT_KEYS)})"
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
        if _is_number(value):
            return (self.number(value, "input.amplitude", at_least=0.0, what="a number >= 0"),) * p
        if not _is_array(value):
            self.fail(
                "input.amplitude", f"expected a number >= 0 or a list of {p}, got {_show(value)}"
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
        if items and all(_is_array(row) for row in items):
            if len(items) != p:
                self.fail(where, f"has {len(items)} rows, expected {p} (inputs) or one flat list")
            rows = items
        elif all(not _is_array(v) for v in items):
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
                self.fail("initial.past.t", f"must end at 0, ends at {_show(past_t[-1])}")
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
        elif _is_array(past):
            past_t, past_x = (), (self.vector(past, "initial.past", n, "states"),)
        else:
            self.fail(
                "initial.past",
                f"expected a list of {n} numbers or a {{t, x}} table, got {_show(past)}",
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
            self.fail("measurement.xdot", f"expected true or false, got {_show(xdot)}")
        noise = self.number(
            value.get("noise_std", 0.0), "measurement.noise_std", at_least=0.0, what="a number >= 0"
        )
        return Measurement(xdot=xdot, noise_std=noise)

    # -- [data] --------------------------------------------------------------------------------

    def data(self, value: Any) -> DataSpec:
        self.table(value, "data", DATA_KEYS, required=("file",))
        file = self.string(value["file"], "data.file")
        if not file or "\0" in file:
            self.fail("data.file", f"{_show(file)} is not a file name")
        if (
            not os.path.isabs(file)
            and self.source not in ("<dict>",)
            and not self.source.startswith(_BUILTIN_PREFIX)
        ):
            file = os.path.join(os.path.dirname(self.source), file)
        columns = value.get("columns", {})
        if not isinstance(columns, Mapping):
            self.fail("data.columns", f'expected a table role = "column", got {_show(columns)}')
        pairs = []
        for role, column in columns.items():
            where = _join("data.columns", role)
            if not isinstance(role, str) or not COLUMN_ROLE.fullmatch(role):
                self.fail(where, "not a column role (t, x0.., xdot0.., u0.., udot0.., truth_NAME)")
            pairs.append((role, self.string(column, where)))
        dt = None
        if "dt" in value:
            dt = self.number(value["dt"], "data.dt", above=0.0, what="a number > 0 (seconds)")
        hold = value.get("hold", "auto")
        if not (isinstance(hold, bool) or hold == "auto"):
            self.fail("data.hold", f'expected "auto", true or false, got {_show(hold)}')
        gap = self.number(value.get("gap", 1.5), "data.gap", above=1.0, what="a number > 1 (steps)")
        return DataSpec(file=file, columns=tuple(pairs), dt=dt, hold=hold, gap=gap)

    # -- [unknown] -----------------------------------------------------------------------------

    def unknowns(self, value: Any, kernels: tuple[Kernel, ...]) -> tuple[Unknown, ...]:
        if not isinstance(value, Mapping):
            self.fail("unknown", f"expected a table, got {_show(value)}")
        by_name = {k.name: k for k in kernels if k.name is not None}
        out = []
        for name, raw in value.items():
            where = _join("unknown", name)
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
            self.fail(f"{where}.min", f"{_show(low)} is not below max ({_show(high)})")
        guess = None
        if "guess" in raw:
            guess = self.number(raw["guess"], f"{where}.guess")
            if not low <= guess <= high:
                self.fail(
                    f"{where}.guess",
                    f"{_show(guess)} is outside [min, max] = [{_show(low)}, {_show(high)}]",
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
                f"parameter {param.name} is used by no term or kernel, so it cannot be identified",
            )
        if param.name in self.delay_uses:
            if low < 0:
                self.fail(f"{where}.min", f"{_show(low)} is negative, but {param.name} is a delay")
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
            shown = (
                _show(truth[0])
                if truth[0] == truth[1]
                else f"[{_show(truth[0])}, {_show(truth[1])}]"
            )
            self.fail(
                where,
                f"the true value {shown} (params.{param.name}) is outside "
                f"[min, max] = [{_show(low)}, {_show(high)}]",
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
                    f"the kernel's true weight at grid point {q} ({_show(w)}) is "
                    f"outside [min, max] = [{_show(low)}, {_show(high)}]",
                )
        return Unknown(kernel.name, low, high, guess, kind="kernel", grid=grid)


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
