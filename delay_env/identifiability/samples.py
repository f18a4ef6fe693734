"""The analysed instants of a trajectory and the model's terms, sensitivity and size there.

The sampling of `check` (every ceil(steps / max_samples)-th step), the default window T_w, and
the per-sample quantities of the package docstring: S(t) D, s2(t) and s1(t).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..plant import Trajectory
from .terms import (
    _ranges,
    _rhs_along,
    _terms_along,
    _unknown_delays,
)
from .thresholds import (
    RELATIVE_TIME_SLACK,
    WINDOW_FRACTION,
    WINDOW_FRACTION_NO_DELAY,
    WINDOW_MAX_FRACTION,
    WINDOW_MIN_STEPS,
)


# =========================================================================================
# The analysed instants and what the model gives at them
# =========================================================================================
@dataclass(frozen=True)
class _Grid:
    """The analysed instants: every `step`-th step of the trajectory's dt grid.

    Attributes
    ----------
    steps : ndarray of int, shape (K,)
        Indices into the trajectory's grid.
    t : ndarray, shape (K,)
        Their times, seconds.
    step : int
    ds : float
        The time each sample stands for, seconds (step * dt).
    horizon : float
        The trajectory's end, seconds.
    truth : ndarray, shape (K, U)
        The true unknowns at the samples.
    eps : float
        The slack of time comparisons on the samples, seconds.
    """

    steps: np.ndarray
    t: np.ndarray
    step: int
    ds: float
    horizon: float
    truth: np.ndarray
    eps: float

    @property
    def K(self) -> int:
        return int(self.t.size)


def _sample_grid(trajectory: Trajectory, max_samples: int) -> _Grid:
    """At most `max_samples` instants, every ceil(steps / max_samples)-th step."""
    t_all = trajectory.t
    horizon = float(t_all[-1])
    step = max(1, math.ceil((t_all.size - 1) / max_samples))
    steps = np.arange(0, t_all.size, step, dtype=np.int64)
    return _Grid(
        steps=steps,
        t=t_all[steps],
        step=step,
        ds=step * trajectory.scenario.dt,
        horizon=horizon,
        truth=trajectory.truth[steps],
        eps=RELATIVE_TIME_SLACK * max(1.0, horizon),
    )


def _window_length(trajectory: Trajectory, horizon: float, window: float | None) -> float:
    """T_w: the given one (at most the horizon), or the default of `check`."""
    sc = trajectory.scenario
    if window is None:
        names = sc.unknown_names
        delay_names = _unknown_delays(sc)
        longest = max(
            (float(np.max(trajectory.truth[:, names.index(d)])) for d in delay_names), default=0.0
        )
        if delay_names:
            window = min(
                max(longest, horizon / WINDOW_FRACTION, WINDOW_MIN_STEPS * sc.dt),
                horizon / WINDOW_MAX_FRACTION,
            )
        else:
            window = max(horizon / WINDOW_FRACTION_NO_DELAY, WINDOW_MIN_STEPS * sc.dt)
    if not window > 0:
        raise ValueError(f"window must be > 0, got {window!r}")
    return float(min(window, horizon)) if horizon > 0 else float(window)


@dataclass(frozen=True)
class _ModelSizes:
    """The model along the samples: f (33), g (35), the sensitivity, and the terms' size.

    Attributes
    ----------
    f_d, g_d : ndarray, shape (r, K, n)
        f_j and g_j of the unknown delays.
    f_rhs : ndarray, shape (K, n)
        f(t, H) at the truth.
    SD : ndarray, shape (K, n, U)
        S(t) D, the sensitivity in units of the ranges.
    xdot : ndarray, shape (K, n)
    s2, s1 : ndarray, shape (K,)
        The size of the model's terms, squared 2-norms and 1-norms (package docstring).
    ranges : ndarray, shape (U,)
        R, the admissible ranges (D = diag(R)).
    """

    f_d: np.ndarray
    g_d: np.ndarray
    f_rhs: np.ndarray
    SD: np.ndarray
    xdot: np.ndarray
    s2: np.ndarray
    s1: np.ndarray
    ranges: np.ndarray


def _model_sizes(trajectory: Trajectory, grid: _Grid) -> _ModelSizes:
    """The terms, their size s2 (and s1), and the sensitivity S = dDelta/dtheta."""
    terms, f_d, g_d = _terms_along(trajectory, grid.t)
    f_rhs, jac = _rhs_along(trajectory, grid.steps, grid.truth)
    S = -jac  # (K, n, U); a delay's column is g (35)
    xdot = trajectory.xdot[grid.steps]
    rest = f_rhs - terms.sum(axis=0)  # kernels and forcing
    # s2(t) = ||x'||^2 + sum_i ||A_i x(t - d_i) + B_i u(t - d_i)||^2 + ||f_rest||^2
    s2 = (xdot**2).sum(1) + (terms**2).sum(axis=(0, 2)) + (rest**2).sum(1)
    s1 = np.abs(xdot).sum(1) + np.abs(terms).sum(axis=(0, 2)) + np.abs(rest).sum(1)
    R = _ranges(trajectory.scenario)
    return _ModelSizes(
        f_d=f_d,
        g_d=g_d,
        f_rhs=f_rhs,
        SD=S * R[None, None, :],
        xdot=xdot,
        s2=s2,
        s1=s1,
        ranges=R,
    )
