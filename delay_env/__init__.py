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
import sys
import types

#: public name -> the module that defines it (imported on first use: PEP 562)
_LAZY = {
    "ENV_IDS": ".registration",
    "RECORDED_ENV_ID": ".registration",
    "register_envs": ".registration",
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
    "list_builtin_scenarios": ".scenario",
    "load_scenario": ".scenario",
    "scenario_to_dict": ".scenario",
    "simulate": ".plant",
}

__all__ = list(_LAZY)

__version__ = "0.1.0"


class _RegisterAfterGymnasium:
    """A one-shot import hook: when gymnasium is imported (after this package), register the
    environments as soon as it is, so ``import delay_env`` costs no gymnasium (nor numpy)."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)  # the real one (this hook is gone)
        if spec is not None and spec.loader is not None:
            exec_gymnasium = spec.loader.exec_module

            def exec_module(module):
                exec_gymnasium(module)
                registration = sys.modules.get(f"{__name__}.registration")
                if registration is None or hasattr(registration, "register_envs"):
                    _register_envs()
                # else registration.py is importing gymnasium: `_Package` registers when done

            spec.loader.exec_module = exec_module  # this spec's own loader object
        return spec


class _Package(types.ModuleType):
    """The package's module: registers the environments when ``delay_env.registration`` has
    been imported first (the import system binds a submodule on its package when it is done)."""

    def __setattr__(self, name: str, value) -> None:
        super().__setattr__(name, value)
        if name == "registration" and "gymnasium" in sys.modules:
            value.register_envs()


def _register_envs() -> None:
    from .registration import register_envs

    register_envs()


sys.modules[__name__].__class__ = _Package

# The ids resolve without importing the environments (their entry points are "module:name"):
# registered now when gymnasium is there, else the moment it is imported.
if "gymnasium" in sys.modules:
    _register_envs()
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())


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
