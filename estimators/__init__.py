"""Delay estimators as pluggable policies: the action is the current estimate.

The sliding-mode observers of Drakunov, Perruquetti, Richard and Belkoura (2006), Algorithms A,
B and C, their variable-delay and distributed-delay forms and joint parameter estimation, and
the baselines the paper cites. ``make(name, **params)`` builds one; ``available()`` lists them.

    >>> import gymnasium as gym, delay_env, estimators
    >>> env = gym.make("delay_env/Example1-v0")
    >>> obs, info = env.reset(seed=0)
    >>> est = estimators.make("algorithm_a")
    >>> estimate = est.reset(info["model"])
    >>> obs, reward, terminated, truncated, info = env.step(estimate)
    >>> estimate = est(obs)
"""

import importlib
import importlib.util
import sys
import types

#: public name -> the module that defines it (imported on first use: PEP 562)
_LAZY = {
    "Estimator": ".base",
    "NotApplicable": ".base",
    "ObservationError": ".base",
    "available": ".base",
    "make": ".base",
    "register": ".base",
    "AlgorithmA": ".sliding_mode",
    "AlgorithmB": ".sliding_mode",
    "AlgorithmC": ".sliding_mode",
    "DistributedDelay": ".sliding_mode",
    "SlidingModeEstimator": ".sliding_mode",
    "FitResult": ".fit",
    "fit": ".fit",
    "fit_batch": ".fit",
}

__all__ = list(_LAZY)


class _Package(types.ModuleType):
    """The package's module: ``estimators.fit`` stays the function `fit.fit` when the submodule
    of the same name is imported (the import system binds a submodule on its package), as it
    was when this package imported its names eagerly."""

    def __setattr__(self, name: str, value) -> None:
        if _LAZY.get(name) == f".{name}" and isinstance(value, types.ModuleType):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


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
