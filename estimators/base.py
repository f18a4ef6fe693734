"""The estimator interface: a policy whose action is its current estimate of the unknowns.

Contract for implementers (numbered, as scipy's ``OdeSolver``):

1. ``__init__`` stores every argument under its own name and does nothing else, so `repr`,
   `clone` and `get_params` come from the signature (river's convention).
2. ``_reset_impl(models, rng)`` gets one model per sub-env (the ``info["model"]`` of the env's
   reset: never the truth) and returns the first estimates, shape (N, U). A model the estimator
   cannot handle raises `NotApplicable` here, never mid-episode.
3. ``_update_impl(obs)`` gets a batched observation (dict of arrays with leading axis N,
   already checked for NaN and shape) and returns the next estimates, shape (N, U).
4. Randomness comes only from the ``rng`` handed to ``_reset_impl``.

The public `reset` and `__call__` do the bookkeeping: they accept a single env's observation or a
vector env's batch and return the same layout.
"""

from __future__ import annotations

import collections.abc
import copy
import inspect
import math
import types
import typing
from collections.abc import Iterable
from typing import Any, ClassVar

import numpy as np

__all__ = [
    "Estimator",
    "NotApplicable",
    "ObservationError",
    "available",
    "check_params",
    "make",
    "register",
]

_REGISTRY: dict[str, type[Estimator]] = {}

#: the modules whose ``@register`` classes are the built-in estimators, imported (by name) the
#: first time the registry is read, so that ``import estimators`` stays cheap
BUILTIN_MODULES = ("estimators.sliding_mode", "estimators.baselines")


class NotApplicable(ValueError):
    """The estimator cannot handle this model (said at reset, with the reason)."""


def require_linear(name: str, scenario, law: str) -> None:
    """Raise `NotApplicable` when `scenario` has a nonlinear ``rhs`` (model (23)); `law` says
    what of the linear model the estimator relies on."""
    if scenario.rhs:
        raise NotApplicable(
            f"{name}: {law}; this scenario's rhs is nonlinear (model 23): use algorithm_a, "
            "algorithm_b, least_squares or adaptive_identifier"
        )


class ObservationError(ValueError):
    """An observation is malformed: a NaN, a missing key or a wrong shape."""


def register(cls: type[Estimator]) -> type[Estimator]:
    """Class decorator: make `cls` available under ``cls.name``."""
    if not getattr(cls, "name", None):
        raise TypeError(f"{cls.__name__} needs a class attribute `name`")
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtins() -> None:
    """Register the built-in estimators (their modules import numba: only when asked)."""
    import importlib

    for module in BUILTIN_MODULES:
        importlib.import_module(module)


def available() -> list[str]:
    """Names of the registered estimators, sorted."""
    _load_builtins()
    return sorted(_REGISTRY)


def estimator_class(name: str) -> type[Estimator]:
    _load_builtins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown estimator {name!r}; available: {', '.join(available())}"
        ) from None


def make(name: str, **params: Any) -> Estimator:
    """Build a registered estimator by name with the given parameters.

    Raises
    ------
    ValueError
        For an unknown estimator or parameter, or a value of the wrong kind (`check_params`).
    """
    cls = estimator_class(name)
    check_params(cls, params)
    return cls(**params)


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _matches(value: Any, hint: Any) -> bool:
    """Whether `value` is of the kind the annotation `hint` says (the hints of an estimator's
    ``__init__``: float, int, str, bool, None, Sequence[...] and unions of those)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is float:
        return _is_real(value) and math.isfinite(float(value))
    if hint is int:
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if hint is bool:
        return isinstance(value, (bool, np.bool_))
    if hint is str:
        return isinstance(value, str)
    if origin in (collections.abc.Sequence, list, tuple):
        (item,) = typing.get_args(hint) or (Any,)
        return (
            isinstance(value, (list, tuple, np.ndarray))
            and not isinstance(value, str)
            and all(_matches(v, item) for v in value)
        )
    return True  # anything else is the estimator's own check


def _describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        parts = [_describe(h) for h in typing.get_args(hint)]
        return ", ".join(parts[:-1]) + " or " + parts[-1] if len(parts) > 1 else parts[0]
    if origin in (collections.abc.Sequence, list, tuple):
        (item,) = typing.get_args(hint) or (Any,)
        inner = _describe(item)
        if inner.startswith("a list of "):
            return "a list of lists of " + inner[len("a list of ") :]
        for article in ("a ", "an "):
            if inner.startswith(article):
                return "a list of " + inner[len(article) :] + "s"
        return "a list of " + inner
    return {
        float: "a finite number",
        int: "an integer",
        bool: "true or false",
        str: "a string",
        type(None): "none",
    }.get(hint, str(hint))


def check_params(cls: type[Estimator], params: dict[str, Any]) -> None:
    """Refuse a parameter the estimator does not have, or a value of the wrong kind for its
    ``__init__`` annotation (a string where a number is expected, true for a number, ...);
    ranges are the estimator's own check at reset.

    Raises
    ------
    ValueError
        Naming the estimator, the parameter, what is allowed and the value.
    """
    valid = cls._param_names()
    bad = [k for k in params if k not in valid]
    if bad:
        raise ValueError(
            f"{cls.name}: unknown parameter(s) {', '.join(bad)}; its parameters are: "
            f"{', '.join(valid) or '(none)'}"
        )
    hints = typing.get_type_hints(cls.__init__)
    for key, value in params.items():
        hint = hints.get(key)
        if hint is not None and not _matches(value, hint):
            raise ValueError(f"{cls.name}: {key} must be {_describe(hint)}, got {value!r}")


class Estimator:
    """Base class of all estimators (see the module docstring for the contract)."""

    #: registry name
    name: ClassVar[str] = ""

    # -- parameters ----------------------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self) -> dict[str, Any]:
        """The constructor arguments of this estimator, by name."""
        return {name: getattr(self, name) for name in self._param_names()}

    def clone(self, **overrides: Any) -> Estimator:
        """A fresh estimator with the same parameters (and `overrides`), no episode state."""
        params = copy.deepcopy(self.get_params())
        params.update(overrides)
        return type(self)(**params)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        """Parameter sets the generic checks run this estimator with."""
        yield {}

    def __setstate__(self, state: dict) -> None:
        # unpickled mid-episode (sent to another process): the packed model holds machine-code
        # addresses of the generated right-hand side, valid only where they were taken
        self.__dict__.update(state)
        packed = state.get("_packed_scenario")
        if packed is not None:
            from delay_env import core

            core.refresh_nonlinear(self._pi, packed)

    # -- episode -------------------------------------------------------------------------
    def reset(self, model, seed: int | None = None) -> np.ndarray:
        """Start an episode: `model` is one env's ``info["model"]`` or a list (or object
        array) of N of them for a vector env. Returns the first estimate, shape (U,) or (N, U)."""
        batched = not isinstance(model, dict)
        models = list(model) if batched else [model]
        if not models or not all(isinstance(m, dict) for m in models):
            raise TypeError("model must be an env's info['model'] dict or a list of them")
        names = {tuple(m["unknowns"]) for m in models}
        if len(names) != 1:
            raise NotApplicable("the models of a batch must share their unknowns")
        self._batched = batched
        self._n_envs = len(models)
        self._unknowns = tuple(models[0]["unknowns"])
        self._obs_shapes = {
            key: np.shape(value) for key, value in models[0]["initial_observation"].items()
        }
        rng = np.random.default_rng(seed)
        theta = np.asarray(self._reset_impl(models, rng), dtype=np.float64)
        return theta.copy() if batched else theta[0].copy()

    def __call__(self, obs) -> np.ndarray:
        """Take one observation (single or batched) and return the next estimate."""
        if not hasattr(self, "_batched"):
            raise RuntimeError(f"{self.name}: call reset(model) before the first observation")
        batch = {}
        for key, shape in self._obs_shapes.items():
            if key not in obs:
                raise ObservationError(f"{self.name}: observation has no {key!r} entry")
            value = obs[key]
            if type(value) is not np.ndarray or value.dtype != np.float64:
                value = np.asarray(value, dtype=np.float64)
            want = (self._n_envs, *shape) if self._batched else shape
            if value.shape != want:
                raise ObservationError(
                    f"{self.name}: observation {key!r} has shape {value.shape}, expected {want}"
                )
            batch[key] = value if self._batched else value.reshape(1, *shape)
        theta = self._update_impl(batch)
        return theta if self._batched else theta[0]

    # -- to implement --------------------------------------------------------------------
    def _reset_impl(self, models: list[dict], rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def _update_impl(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError


def check_finite(name: str, key: str, value: np.ndarray) -> None:
    """Raise `ObservationError` naming the entry when `value` holds a NaN or an infinity."""
    if not np.isfinite(value).all():
        bad = np.argwhere(~np.isfinite(value))[0]
        raise ObservationError(
            f"{name}: observation {key!r} is not finite at index {tuple(int(b) for b in bad)}; "
            "an estimator never takes a NaN"
        )
