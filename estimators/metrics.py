"""Quality metrics of an estimate trajectory, shared by ``delay-id run`` and `compare`.

All take arrays with time on axis 0 and, optionally, a batch axis: ``estimates`` and ``truths``
of shape (S, U) or (S, N, U), ``times`` of shape (S,).
"""

from __future__ import annotations

import numpy as np

__all__ = ["tolerance", "t_converged", "final_error", "iae", "chattering"]


def tolerance(truth: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """tol_k = max(0.01 |truth_k|, 0.001 (max_k - min_k)), broadcast over truth's shape."""
    return np.maximum(0.01 * np.abs(truth), 0.001 * (np.asarray(high) - np.asarray(low)))


def t_converged(times, estimates, truths, low, high) -> np.ndarray | float | None:
    """The first time after which every unknown stays within its tolerance to the end.

    Returns a float (None when never) for (S, U) input, or an (N,) float array (NaN when
    never) for (S, N, U) input."""
    est = np.asarray(estimates, dtype=np.float64)
    tru = np.asarray(truths, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    inside = (np.abs(est - tru) <= tolerance(tru, low, high)).all(axis=-1)  # (S,) or (S, N)
    single = inside.ndim == 1
    inside = inside[:, None] if single else inside
    S = inside.shape[0]
    # index of the last step outside; converged from the step after it
    outside = ~inside
    any_out = outside.any(axis=0)
    last_out = S - 1 - np.argmax(outside[::-1], axis=0)
    first_ok = np.where(any_out, last_out + 1, 0)
    result = np.where(first_ok < S, t[np.minimum(first_ok, S - 1)], np.nan)
    if single:
        return None if np.isnan(result[0]) else float(result[0])
    return result


def final_error(estimates, truths) -> np.ndarray:
    """|estimate - truth| at the last step, shape (U,) or (N, U)."""
    return np.abs(np.asarray(estimates)[-1] - np.asarray(truths)[-1])


def iae(times, estimates, truths, low, high) -> np.ndarray:
    """Integral of the mean normalised absolute error (minus the env's return), () or (N,)."""
    err = np.abs(np.asarray(estimates) - np.asarray(truths)) / (np.asarray(high) - np.asarray(low))
    dt = np.diff(np.asarray(times), prepend=0.0)
    shape = (-1,) + (1,) * (err.ndim - 2)
    return (err.mean(axis=-1) * dt.reshape(shape)).sum(axis=0)


def chattering(estimates, fraction: float = 0.2) -> np.ndarray:
    """Standard deviation of each estimate over the last `fraction` of the episode."""
    est = np.asarray(estimates)
    start = int(np.floor((1.0 - fraction) * est.shape[0]))
    return est[start:].std(axis=0)
