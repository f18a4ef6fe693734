"""The series of one episode log: which arrays are logged, their per-step shapes and labels.

A *series* is one named array that gets one row per ``step()``: ``obs/<key>`` for every entry of
a ``Dict`` observation (``obs`` for a plain array observation), ``action``, ``reward`` and
``info/<key>`` for every numeric entry of the step's ``info``. Both file formats store the same
series under the same names, and :func:`logging_tools.read_episode` returns them under these
names, steps on axis 0.

Values are stored as float64 whatever their dtype (bool and int info entries included); the
original dtype is recorded in the layout so a reader can cast back.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Name of the series holding simulation time in seconds (one float per step).
TIME_SERIES = "time"

#: Dtype kinds treated as numeric: bool, signed and unsigned int, float.
_NUMERIC_KINDS = "biuf"


@dataclass(frozen=True)
class SeriesSpec:
    """One logged series.

    Parameters
    ----------
    name : str
        Slash-separated name, e.g. ``"obs/x"``, ``"action"``, ``"info/truth"``.
    shape : tuple of int
        Shape of one step's value; ``()`` for a scalar such as the reward.
    dtype : str
        Name of the value's original numpy dtype (values are stored as float64).
    labels : tuple of str
        One label per flattened component (``width`` of them), used for legends and plots.
    """

    name: str
    shape: tuple[int, ...]
    dtype: str
    labels: tuple[str, ...]

    @property
    def width(self) -> int:
        """Number of float64 values per step (``prod(shape)``, 1 for a scalar)."""
        return int(math.prod(self.shape))

    def to_json(self) -> dict[str, Any]:
        """JSON-serialisable form, stored in the episode metadata under ``series``."""
        return {"shape": list(self.shape), "dtype": self.dtype, "labels": list(self.labels)}

    @classmethod
    def from_json(cls, name: str, record: Mapping[str, Any]) -> SeriesSpec:
        """Inverse of :meth:`to_json`."""
        shape = tuple(int(n) for n in record.get("shape", ()))
        labels = tuple(str(label) for label in record.get("labels", ()))
        return cls(name=name, shape=shape, dtype=str(record.get("dtype", "float64")), labels=labels)

    def restore_dtype(self, values: np.ndarray) -> np.ndarray:
        """Cast stored float64 values, shape (steps, *shape), back to the original dtype.

        NaN (a value missing at some step) keeps the float dtype.
        """
        kind = np.dtype(self.dtype).kind
        if kind == "f":
            return values.astype(self.dtype, copy=False)
        if np.isnan(values).any():
            return values
        if kind == "b":
            return values != 0
        return values.astype(self.dtype)


def is_numeric(value: Any) -> bool:
    """Whether ``value`` is a numeric scalar or a numeric numpy array (bool, int or float)."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in _NUMERIC_KINDS
    if isinstance(value, (bool, int, float, np.bool_, np.number)):
        return np.asarray(value).dtype.kind in _NUMERIC_KINDS
    return False


def default_labels(name: str, shape: tuple[int, ...]) -> tuple[str, ...]:
    """Labels ``x[0]``, ``x[1]``, ... from the last part of the series name.

    Parameters
    ----------
    name : str
        Series name such as ``"obs/x"``.
    shape : tuple of int
        Per-step shape.

    Returns
    -------
    tuple of str, length ``prod(shape)``
    """
    base = name.rsplit("/", 1)[-1]
    if shape == ():
        return (base,)
    return tuple(f"{base}[{','.join(str(i) for i in index)}]" for index in np.ndindex(*shape))


def make_spec(
    name: str, value: Any, *, batched: bool, labels: tuple[str, ...] | None = None
) -> SeriesSpec:
    """Describe the series ``name`` from one step's value.

    Parameters
    ----------
    name : str
        Series name.
    value : array_like
        One step's value; shape ``shape`` for a single env, ``(num_envs, *shape)`` if ``batched``.
    batched : bool
        Whether axis 0 of ``value`` is the vector env's batch axis (dropped from the shape).
    labels : tuple of str, optional
        Component labels; ignored unless there is exactly one per component.
    """
    array = np.asarray(value)
    shape = tuple(array.shape[1:] if batched else array.shape)
    width = int(math.prod(shape))
    if labels is None or len(labels) != width:
        labels = default_labels(name, shape)
    return SeriesSpec(name=name, shape=shape, dtype=array.dtype.name, labels=tuple(labels))


def layout_to_json(layout: tuple[SeriesSpec, ...]) -> dict[str, Any]:
    """The layout as ``{name: spec.to_json()}`` (insertion ordered)."""
    return {spec.name: spec.to_json() for spec in layout}


def layout_from_json(record: Mapping[str, Any]) -> tuple[SeriesSpec, ...]:
    """Inverse of :func:`layout_to_json`."""
    return tuple(SeriesSpec.from_json(name, value) for name, value in record.items())


def observation_items(observation: Any) -> list[tuple[str, Any]]:
    """The observation's arrays as ``(series name, value)`` pairs.

    A ``Dict`` observation gives one ``obs/<key>`` per numeric entry (non-numeric and nested
    entries are left out); any other numeric array gives the single series ``obs``.
    """
    if isinstance(observation, Mapping):
        return [(f"obs/{key}", value) for key, value in observation.items() if is_numeric(value)]
    if is_numeric(observation):
        return [("obs", observation)]
    return []


def info_items(info: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """The info dict's numeric entries as ``(series name, value)`` pairs.

    Keys starting with an underscore (the vector envs' masks) and non-numeric values are left out.
    """
    return [
        (f"info/{key}", value)
        for key, value in info.items()
        if isinstance(key, str) and not key.startswith("_") and is_numeric(value)
    ]


def nan_like(spec: SeriesSpec, num_envs: int | None = None) -> np.ndarray:
    """A NaN value for a missing entry: shape ``spec.shape`` or ``(num_envs, *spec.shape)``."""
    shape = spec.shape if num_envs is None else (num_envs, *spec.shape)
    return np.full(shape, np.nan)
