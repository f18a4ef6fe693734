"""Per-episode metadata: what ran, with which settings, on which package versions.

Everything here is read from the env (``env.spec``, an optional ``env.unwrapped.log_metadata()``
hook, a ``dt`` attribute), from the estimator given to the logger and from the installed
packages. Nothing depends on the wall clock, so the same seed gives the same metadata.

The metadata hook: if ``env.unwrapped`` has a method ``log_metadata()`` returning a
JSON-serialisable dict, it is stored under ``env_metadata``; its ``scenario``,
``scenario_source`` (the scenario file's text), ``unknowns`` and ``dt`` entries are also used
directly (file names, MCAP attachment, plot labels, time axis).
"""

from __future__ import annotations

import functools
import importlib.metadata
import inspect
import math
import platform
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: Distributions whose versions go into every episode's metadata.
VERSIONED_PACKAGES = (
    "delay-id",
    "gymnasium",
    "numpy",
    "rerun-sdk",
    "mcap",
    "zstandard",
    "protobuf",
)


def json_safe(value: Any, *, depth: int = 0) -> Any:
    """A JSON-serialisable copy of ``value``.

    numpy arrays and scalars become lists and numbers, tuples and sets lists, paths strings,
    non-finite floats the strings ``"nan"``, ``"inf"``, ``"-inf"``; anything else its ``repr``.
    """
    if depth > 20:
        return repr(value)
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else repr(number)
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist(), depth=depth + 1)
    if isinstance(value, Mapping):
        return {str(key): json_safe(item, depth=depth + 1) for key, item in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        items = sorted(value, key=repr) if isinstance(value, (set, frozenset)) else value
        return [json_safe(item, depth=depth + 1) for item in items]
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def file_name_part(text: Any) -> str:
    """``text`` as a lowercase file-name fragment: letters, digits, ``_`` and ``-`` only."""
    cleaned = re.sub(r"[^a-z0-9_-]+", "_", str(text).lower()).strip("_")
    return cleaned or "unnamed"


def env_log_metadata(env: Any) -> dict[str, Any] | list[dict[str, Any]]:
    """The result of ``env.unwrapped.log_metadata()``, or ``{}`` when the env has no such hook.

    A vector env may return one dict for all sub-envs or a list with one dict per sub-env.
    """
    hook = getattr(getattr(env, "unwrapped", env), "log_metadata", None)
    if not callable(hook):
        return {}
    result = hook()
    if isinstance(result, Mapping):
        return json_safe(result)
    if isinstance(result, (list, tuple)):
        return [json_safe(item) if isinstance(item, Mapping) else {} for item in result]
    return {}


def spec_record(env: Any) -> tuple[str | None, dict[str, Any]]:
    """The env id and the keyword arguments it was made with (``env.spec``)."""
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", None), "spec", None)
    if spec is None:
        return None, {}
    return getattr(spec, "id", None), json_safe(dict(getattr(spec, "kwargs", {}) or {}))


def env_name(env: Any, env_metadata: Mapping[str, Any]) -> str:
    """Name used in file names: the scenario, else the env id, else the env's class name.

    ``delay_env/Example1-v0`` gives ``example1``.
    """
    if env_metadata.get("scenario"):
        return file_name_part(env_metadata["scenario"])
    env_id, _ = spec_record(env)
    if env_id:
        base = env_id.rsplit("/", 1)[-1].rsplit(":", 1)[-1]
        return file_name_part(re.sub(r"-v\d+$", "", base))
    return file_name_part(type(getattr(env, "unwrapped", env)).__name__)


def find_dt(env: Any, env_metadata: Mapping[str, Any]) -> float | None:
    """The env's time step in seconds: the hook's ``dt``, an attribute ``dt`` or ``tau`` of the
    unwrapped env, or a ``dt`` keyword in ``env.spec``; None when none is found."""
    candidates = [env_metadata.get("dt")]
    unwrapped = getattr(env, "unwrapped", env)
    candidates += [getattr(unwrapped, name, None) for name in ("dt", "tau")]
    candidates.append(spec_record(env)[1].get("dt"))
    for candidate in candidates:
        if isinstance(candidate, (int, float, np.number)) and not isinstance(candidate, bool):
            value = float(candidate)
            if math.isfinite(value) and value > 0:
                return value
    return None


def unknown_names(env: Any, env_metadata: Mapping[str, Any]) -> list[str] | None:
    """Names of the unknowns in action order (hook's ``unknowns`` or ``env.unwrapped.unknowns``)."""
    names = env_metadata.get("unknowns")
    if names is None:
        names = getattr(getattr(env, "unwrapped", env), "unknowns", None)
    if names is None or isinstance(names, str):
        return None
    try:
        return [str(getattr(name, "name", name)) for name in names]
    except TypeError:
        return None


def estimator_record(
    estimator: Any, estimator_params: Mapping[str, Any] | None
) -> tuple[str | None, dict[str, Any]]:
    """The estimator's name and parameters.

    Parameters
    ----------
    estimator : str or object or None
        A name, or an estimator object (its ``name`` attribute, else its class name).
    estimator_params : mapping, optional
        Parameters to record; when omitted for an estimator object, its ``get_params()`` or, failing
        that, the attributes named like its ``__init__`` arguments.
    """
    if estimator is None:
        return None, json_safe(dict(estimator_params or {}))
    if isinstance(estimator, str):
        return estimator, json_safe(dict(estimator_params or {}))
    name = getattr(estimator, "name", None)
    if not isinstance(name, str):
        name = type(estimator).__name__
    if estimator_params is not None:
        return name, json_safe(dict(estimator_params))
    get_params = getattr(estimator, "get_params", None)
    if callable(get_params):
        try:
            return name, json_safe(dict(get_params()))
        except TypeError:
            pass
    try:
        signature = inspect.signature(type(estimator).__init__)
    except (TypeError, ValueError):
        return name, {}
    params = {
        parameter: getattr(estimator, parameter)
        for parameter in signature.parameters
        if parameter != "self" and hasattr(estimator, parameter)
    }
    return name, json_safe(params)


@functools.cache
def _installed_versions() -> tuple[tuple[str, str], ...]:
    versions = [("python", platform.python_version())]
    for package in VERSIONED_PACKAGES:
        try:
            versions.append((package, importlib.metadata.version(package)))
        except importlib.metadata.PackageNotFoundError:
            versions.append((package, "not installed"))
    return tuple(versions)


def package_versions() -> dict[str, str]:
    """Versions of Python and of :data:`VERSIONED_PACKAGES` (``"not installed"`` when absent)."""
    return dict(_installed_versions())


def episode_stem(
    name: str, estimator: str | None, seed: Any, episode_index: int, env_index: int | None = None
) -> str:
    """File stem of an episode: ``example1__algorithm_a__seed7__ep0`` (``__env3`` before ``__ep``
    for sub-env 3 of a vector env)."""
    parts = [file_name_part(name)]
    if estimator:
        parts.append(file_name_part(estimator))
    parts.append(f"seed{file_name_part(seed)}" if seed is not None else "noseed")
    if env_index is not None:
        parts.append(f"env{env_index}")
    parts.append(f"ep{episode_index}")
    return "__".join(parts)


def base_metadata(
    env: Any,
    env_metadata: Mapping[str, Any],
    *,
    estimator: str | None,
    estimator_params: Mapping[str, Any],
    versions: Mapping[str, str],
) -> dict[str, Any]:
    """The metadata shared by every episode of one logger (before seed, index and series)."""
    env_id, env_kwargs = spec_record(env)
    scenario_source = env_metadata.get("scenario_source")
    scenario_argument = env_kwargs.get("scenario")
    if (
        not scenario_source
        and isinstance(scenario_argument, str)
        and scenario_argument.endswith(".toml")
    ):
        try:
            scenario_source = Path(scenario_argument).read_text()
        except OSError:
            scenario_source = None
    return {
        "format": "delay-id episode log",
        "format_version": 1,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "env_metadata": dict(env_metadata),
        "scenario": env_metadata.get("scenario"),
        "scenario_source": scenario_source,
        "unknowns": unknown_names(env, env_metadata),
        "estimator": estimator,
        "estimator_params": dict(estimator_params),
        "versions": dict(versions),
    }
