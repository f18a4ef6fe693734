"""What every baseline shares: its own copy of the plant model, fed with what it observes.

A baseline never simulates the plant. It keeps a history buffer of the observed x and x' (the
ring buffer of `delay_env.core`, so x(t - h) and x'(t - h) are the same two-sided cubic Hermite
lookups the plant uses), the realised input rows of the reset model, and the masked scenario
packed by `core.pack_plant`. The model right-hand side f(t, theta) and its sensitivity
d f / d theta are then `core.residual_and_jacobian` on that buffer: the same code as the plant.

Without a measured x' a baseline that needs one uses the backward difference
(x(t_k) - x(t_k-1)) / dt (a lag of dt / 2, a noise gain of sqrt(2) / dt).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from delay_env import core
from delay_env.jit import kernel
from delay_env.recorded import fill_recorded_pasts, recorded_past_points
from delay_env.resources import history_cause, require_memory
from delay_env.scenario_types import Scenario
from delay_env.signals import pack_signals, signal_capacity

from ..base import Estimator, NotApplicable, check_finite

__all__ = ["BaselineEstimator", "push_observation", "check_positive"]

_jit = kernel()


@_jit
def push_observation(hist, kstep, i, x, xd, pi, pf):
    """Store the observation of sub-env i as its next grid point; returns (k, t_k)."""
    k = kstep[i] + 1
    kstep[i] = k
    core.history_push(hist, i, k, x, xd, xd, pi, pf)
    return k, k * pf[core.float_segment(pi, core.FS_SCAL)]


def check_positive(
    name: str, label: str, value: Any, *, integer: bool = False, allow_zero: bool = False
) -> None:
    """Raise ValueError naming the estimator and the parameter unless value > 0 (>= 0)."""
    ok_type = (
        isinstance(value, (int, np.integer))
        if integer
        else isinstance(value, (int, float, np.integer, np.floating))
    )
    if (
        isinstance(value, bool)
        or not ok_type
        or not math.isfinite(float(value))
        or (value < 0 if allow_zero else value <= 0)
    ):
        kind = "an integer" if integer else "a number"
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: {label} must be {kind} {bound}, got {value!r}")


class BaselineEstimator(Estimator):
    """Common episode machinery of the baselines (see the module docstring).

    After `_setup` the instance holds, for N sub-envs:

    ``_hist`` (M, N, 5, n) history rings, ``_kstep`` (N,) last grid point, ``_sigs`` (N, width)
    packed inputs, ``_pi``, ``_pf`` the packed model, ``_work`` (N, W) scratch rows, ``_theta``
    (N, U) estimates, ``_low``, ``_high`` (U,) bounds.
    """

    def _setup(
        self,
        models: list[dict],
        scenario: Scenario | None = None,
        *,
        extra_history: float = 0.0,
        work_extra: int = 0,
    ) -> None:
        """Pack `scenario` (default: the models' masked scenario) and start the histories.

        Parameters
        ----------
        extra_history : float
            Seconds of history kept beyond the longest delay (a fitting window), s.
        work_extra : int
            Extra scratch floats per sub-env.
        """
        observed: Scenario = models[0]["scenario"]
        sc = observed if scenario is None else scenario
        N, n, p = len(models), sc.states, sc.inputs
        self._dt = dt = float(models[0]["dt"])
        capacity = signal_capacity(sc, [m["input"] for m in models])
        M = int(math.ceil((sc.h_max + extra_history) / dt)) + 8
        W = recorded_past_points(models)
        require_memory(
            8.0 * N * 5 * n * (core.ring_size(M) + W + 1),
            f"{self.name}'s history of {core.ring_size(M):.3g} grid points for {N} "
            f"sub-env{'s' if N != 1 else ''}",
            sc.origin,
            history_cause(sc),
        )
        self._pi, self._pf = core.pack_plant(sc, **capacity._asdict(), history=M, past_points=W)
        self._packed_scenario = sc  # what `Estimator.__setstate__` refreshes the addresses from
        self._M = core.ring_length(self._pi)
        self._hist = np.zeros((core.history_rows(self._pi), N, 5, n))
        fill_recorded_pasts(self._hist, models, self._pi, self._pf)
        self._kstep = np.zeros(N, dtype=np.int64)
        self._sigs = pack_signals([m["input"] for m in models], capacity, p)
        self._work = np.zeros((N, core.work_size(sc) + len(sc.terms) * n + n + 16 + work_extra))
        self._low = np.asarray(models[0]["low"], dtype=np.float64)
        self._high = np.asarray(models[0]["high"], dtype=np.float64)
        self._theta = np.array([m["guess"] for m in models], dtype=np.float64).reshape(
            N, observed.action_size
        )
        self._measured_xdot = bool(observed.measurement.xdot)
        x0 = np.array([m["initial"].x0 for m in models], dtype=np.float64).reshape(N, n)
        if self._measured_xdot:
            xd0 = np.array([m["initial_observation"]["xdot"] for m in models], dtype=np.float64)
        else:
            xd0 = np.zeros((N, n))
        self._x_prev = x0.copy()
        for i in range(N):
            core.history_push(self._hist, i, 0, x0[i], xd0[i], xd0[i], self._pi, self._pf)

    def _observed(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """x (N, n) and x' (N, n) of a checked batched observation (nothing changes on a NaN)."""
        for key, value in obs.items():
            check_finite(self.name, key, value)
        x = obs["x"]
        if self._measured_xdot:
            xd = obs["xdot"]
        else:
            # backward difference: x'(t_k) ~ (x(t_k) - x(t_k-1)) / dt
            xd = (x - self._x_prev) / self._dt
        self._x_prev = x.copy()
        return np.ascontiguousarray(x), np.ascontiguousarray(xd)

    @staticmethod
    def _require_unknowns(name: str, sc: Scenario) -> None:
        if not sc.unknowns:
            raise NotApplicable(f"{name}: the scenario has no unknowns to estimate")
