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

import copy
import inspect
from typing import Any, ClassVar, Iterable

import numpy as np

__all__ = ["Estimator", "NotApplicable", "register", "make", "available", "ObservationError"]

_REGISTRY: dict[str, type["Estimator"]] = {}


class NotApplicable(ValueError):
    """The estimator cannot handle this model (said at reset, with the reason)."""


class ObservationError(ValueError):
    """An observation is malformed: a NaN, a missing key or a wrong shape."""


def register(cls: type["Estimator"]) -> type["Estimator"]:
    """Class decorator: make `cls` available under ``cls.name``."""
    if not getattr(cls, "name", None):
        raise TypeError(f"{cls.__name__} needs a class attribute `name`")
    _REGISTRY[cls.name] = cls
    return cls


def available() -> list[str]:
    """Names of the registered estimators, sorted."""
    return sorted(_REGISTRY)


def estimator_class(name: str) -> type["Estimator"]:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown estimator {name!r}; available: {', '.join(available())}"
        ) from None


def make(name: str, **params: Any) -> "Estimator":
    """Build a registered estimator by name with the given parameters."""
    cls = estimator_class(name)
    valid = cls._param_names()
    bad = [k for k in params if k not in valid]
    if bad:
        raise ValueError(
            f"{name}: unknown parameter(s) {', '.join(bad)}; its parameters are: "
            f"{', '.join(valid) or '(none)'}"
        )
    return cls(**params)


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

    def clone(self, **overrides: Any) -> "Estimator":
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
