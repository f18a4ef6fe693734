"""The code generated for a scenario's nonlinear right-hand side (``rhs``), for reading.

A scenario with ``rhs = [...]`` (model (23), ``docs/scenarios.md``) is simulated by a Python
module generated from its expressions (`delay_env.codegen`) and compiled once per structure by
numba (`delay_env.compiled_rhs`). `generated_code` gives that module's text, and
`generated_code_path` the file of it in the cache: what ``delay-id show-code`` prints.

>>> from delay_env import generated_code
>>> source = generated_code("mackey_glass")
>>> "def rhs(t, x, y, yd, pv, f, gj, want_jac):" in source
True
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["NothingGenerated", "generated_code", "generated_code_path"]


class NothingGenerated(ValueError):
    """The scenario has no ``rhs``: its right-hand side is linear and no code is generated."""


def _nonlinear_model(scenario):
    """The parsed ``rhs`` of `scenario` (`delay_env.nonlinear.NonlinearModel`), or
    `NothingGenerated` for a scenario without one."""
    from .scenario import load_scenario

    sc = load_scenario(scenario)
    if not sc.rhs:
        # a file is named by its path (as the loader's errors are), a built-in by its name
        label = sc.origin if sc.origin and not sc.origin.startswith(("builtin:", "<")) else sc.name
        raise NothingGenerated(
            f"{label}: has no rhs: its right-hand side is the linear terms, computed by the "
            "core's compiled kernels; nothing is generated"
        )
    return sc.nonlinear


def generated_code(scenario) -> str:
    """The text of the module generated for the ``rhs`` of `scenario`.

    It is the module the simulation compiles and caches (`generated_code_path`): the readable
    equations as comments at the top, then ``delay(lookup, t, pv)`` (the delays) and
    ``rhs(t, x, y, yd, pv, f, gj, want_jac)`` (f of model (23) and its derivatives in the
    parameters, (35)). Generating it takes sympy, not numba, and compiles nothing.

    Parameters
    ----------
    scenario : Scenario, str, os.PathLike or dict
        A scenario, a built-in name, a path to a TOML file or a parsed dict
        (`delay_env.load_scenario`).

    Returns
    -------
    str
        The module's source.

    Raises
    ------
    NothingGenerated
        A `ValueError`: the scenario has no ``rhs`` (its linear terms are computed by the core's
        compiled kernels).
    ScenarioError
        The scenario cannot be loaded.
    """
    from .codegen import generate_source

    model = _nonlinear_model(scenario)
    return generate_source(model.structure, model.readable())


def generated_code_path(scenario) -> Path:
    """The cached file of the module generated for the ``rhs`` of `scenario`, written and
    compiled first if this structure was never compiled on this machine (a second or two).

    The directory is ``$DELAY_ID_CACHE_DIR/generated`` when that variable is set, else
    ``$XDG_CACHE_HOME/delay-id/generated`` or ``~/.cache/delay-id/generated``
    (`delay_env.compiled_rhs.cache_dir`). Takes and raises what `generated_code` does.
    """
    from .nonlinear import compile_nonlinear

    return compile_nonlinear(_nonlinear_model(scenario)).path
