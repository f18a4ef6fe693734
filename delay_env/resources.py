"""The memory budget: what would not fit is refused before anything is allocated.

A history holds every grid point of the longest delay a scenario allows (h_max / dt points per
sub-env and state), a stored trajectory every step of it, a batch of runs every estimate of every
step. A scenario, batch or run whose arrays would need more than the budget is refused with one
line (`ScenarioError`) that says how much it would need and which keys of the file cause it,
instead of dying in the allocation.

The budget is ``DELAY_ID_MEMORY_BUDGET`` (bytes, or with a unit: ``512M``, ``16G``) when the
environment sets it, else half of the machine's physical memory (8 GiB where that is unknown).
"""

from __future__ import annotations

import math
import os

from .scenario_types import Scenario

__all__ = ["MEMORY_VARIABLE", "memory_budget", "require_memory", "history_cause", "format_bytes"]

#: the environment variable that overrides the budget
MEMORY_VARIABLE = "DELAY_ID_MEMORY_BUDGET"
#: the budget where the machine's memory is unknown
FALLBACK_BUDGET = 8 << 30

_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def memory_budget() -> int:
    """The budget in bytes (module docstring).

    Raises
    ------
    ValueError
        When ``DELAY_ID_MEMORY_BUDGET`` is set to something that is not a size.
    """
    text = os.environ.get(MEMORY_VARIABLE, "").strip()
    if text:
        number, unit = text.rstrip("bBiI"), ""
        if number and number[-1].lower() in _UNITS:
            number, unit = number[:-1], number[-1].lower()
        try:
            value = float(number) * _UNITS[unit]
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{MEMORY_VARIABLE}={text!r} is not a size (bytes, or 512M, 16G, ...)")
        return int(value)
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")) // 2
    except (AttributeError, OSError, ValueError):
        return FALLBACK_BUDGET


def format_bytes(count: float) -> str:
    """``43.0 GiB``, ``512 MiB``, ``3 KiB``."""
    for unit, size in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if count >= size:
            return f"{count / size:.3g} {unit}"
    return f"{int(count)} bytes"


def require_memory(nbytes: float, what: str, source: str, where: str) -> None:
    """Raise `ScenarioError` (source, where) when `what` would need more than the budget."""
    budget = memory_budget()
    if nbytes > budget:
        from .scenario import ScenarioError

        raise ScenarioError(
            source,
            where,
            f"{what} would need {format_bytes(nbytes)}, more than the memory budget of "
            f"{format_bytes(budget)} ({MEMORY_VARIABLE} sets it)",
        )


def history_cause(sc: Scenario) -> str:
    """The keys that set the history's length h_max / dt: the longest delay's key and dt."""
    best, key = -1.0, "dt"
    for i, term in enumerate(sc.terms):
        for j, d in enumerate(term.delay):
            value = sc.delay_bound(d)
            if value > best:
                best = value
                if isinstance(d, str):
                    unknown = any(u.name == d for u in sc.unknowns)
                    key = f"unknown.{d}.max" if unknown else f"params.{d}"
                else:
                    key = f"terms[{i}].delay" + (f"[{j}]" if term.per_equation else "")
    for q, ker in enumerate(sc.kernels):
        if ker.upper > best:
            best, key = ker.upper, f"kernels[{q}].to"
    if sc.initial is not None and sc.initial.past_t and -sc.initial.past_t[0] > best:
        key = "initial.past.t"
    return f"{key} and dt" if key != "dt" else key
