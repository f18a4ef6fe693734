"""Gymnasium environments for on-line delay identification in time-delay systems.

The plants of Drakunov, Perruquetti, Richard and Belkoura, "Delay identification in time-delay
systems using variable structure observers" (Annual Reviews in Control 30(2), 2006): discrete
(17), per-equation (44), time-varying (22) and distributed (18, 21) delays with a known forcing
(Remark 1), described by scenario files (``docs/scenarios.md``).

Importing the package registers ``delay_env/Example1-v0``, ``delay_env/Example2-v0``,
``delay_env/Example3-v0``, ``delay_env/DelayID-v0`` (kwarg ``scenario=``) and
``delay_env/Recorded-v0`` (kwargs ``scenario=`` a model, ``data=`` a data file: measured
samples instead of a simulation); each has a ``vector_entry_point``, so
``gym.make_vec(id, num_envs=N)`` gives the native batched env.
"""

from __future__ import annotations

import importlib
import importlib.util

from .registration import ENV_IDS, RECORDED_ENV_ID, register_envs

#: public name -> the module that defines it (imported on first use: PEP 562)
_LAZY = {
    "DataError": ".data_files",
    "DelayIdEnv": ".env",
    "DelayIdVectorEnv": ".vector_env",
    "InputSignal": ".signals",
    "RecordedEnv": ".recorded_env",
    "RecordedVectorEnv": ".recorded_env",
    "Recording": ".recording",
    "load_recording": ".recording",
    "Plant": ".plant",
    "Scenario": ".scenario_types",
    "ScenarioError": ".scenario",
    "Trajectory": ".plant",
    "generated_code": ".show_code",
    "list_builtin_scenarios": ".scenario",
    "load_scenario": ".scenario",
    "scenario_to_dict": ".scenario",
    "simulate": ".plant",
}

__all__ = [*_LAZY, "ENV_IDS", "RECORDED_ENV_ID", "register_envs"]

__version__ = "0.1.0"


# the ids resolve without importing the environments (their entry points are "module:name")
register_envs()


def __getattr__(name: str):
    """The public names (and the submodules), imported when first used: PEP 562."""
    module = _LAZY.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module, __name__), name)
    elif importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module(f".{name}", __name__)  # as eager imports left it
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
