"""Independent reference solutions of delay equations, for checking `delay_env`'s core.

Nothing here imports `delay_env`: the references are computed by the method of steps with
scipy's DOP853 (an 8th-order adaptive Runge-Kutta method with a 7th-order dense output) at
tight tolerances, on intervals ("segments") between breaking points. On each segment every
delayed value x(t - d) lies in an earlier segment (segments are never longer than the shortest
delay), so it is read from that segment's dense output, and the initial function for negative
times. Splitting at the breaking points (where a derivative of x may jump) keeps the adaptive
solver on smooth pieces, so its error stays near 1e-12 (`test_core.py` checks it against a
run at a tighter tolerance).

Distributed delays are integrated on the dense output by Gauss-Legendre quadrature on each
piece between breaking points of the integrand (segment ends, s = 0, the weight's corners);
the integrand is smooth on each piece, so 20 nodes integrate it to rounding error.

Every helper takes plain numpy arrays and callables.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

__all__ = [
    "Solution",
    "constant_delay_breakpoints",
    "varying_delay_breakpoints",
    "solve_method_of_steps",
    "kernel_integral",
    "observed_order",
]

#: default tolerances of the reference solver
RTOL = 1e-13
ATOL = 1e-14

#: Gauss-Legendre nodes and weights on [-1, 1] for the kernel quadrature
GL_NODES, GL_WEIGHTS = np.polynomial.legendre.leggauss(20)


class Solution:
    """x(s) of a delay equation: the initial function for s < 0, dense output segments after.

    Parameters
    ----------
    past : callable
        ``past(s)`` -> x(s), shape (n,), for s < 0 (and the left limit at 0).
    x0 : array_like, shape (n,)
        x(0), which may differ from ``past(0)`` (a jump).
    """

    def __init__(self, past: Callable[[float], np.ndarray], x0: Sequence[float]):
        self.past = past
        self.x0 = np.asarray(x0, dtype=np.float64)
        self.n = self.x0.size
        self.starts: list[float] = []
        self.ends: list[float] = []
        self.pieces: list = []
        self._mid = 0.0

    @property
    def t_end(self) -> float:
        return self.ends[-1] if self.ends else 0.0

    def _segment_value(self, s: np.ndarray) -> np.ndarray:
        """x at times s in [0, t_end], shape (n, len(s))."""
        out = np.empty((self.n, s.size))
        if not self.starts:
            out[:] = self.x0[:, None]
            return out
        idx = np.searchsorted(np.asarray(self.ends), s, side="left")
        idx = np.minimum(idx, len(self.pieces) - 1)
        for j in np.unique(idx):
            sel = idx == j
            out[:, sel] = self.pieces[j](s[sel])
        return out

    def __call__(self, s) -> np.ndarray:
        """x(s); s scalar (result (n,)) or array (result (n, len(s))). At s = 0 the value x0."""
        ss = np.atleast_1d(np.asarray(s, dtype=np.float64))
        out = np.empty((self.n, ss.size))
        neg = ss < 0.0
        for a in np.flatnonzero(neg):
            out[:, a] = self.past(ss[a])
        if (~neg).any():
            if ss[~neg].max() > self.t_end + 1e-12:
                raise ValueError(f"x({ss[~neg].max()}) is beyond the solved span [0, {self.t_end}]")
            out[:, ~neg] = self._segment_value(ss[~neg])
        return out[:, 0] if np.ndim(s) == 0 else out

    def delayed(self, t: float, d: float) -> np.ndarray:
        """x(t - d) as the equation on the current segment sees it, shape (n,).

        At a delayed time within 1e-9 of 0 (where x may jump) the side is that of the current
        segment's midpoint's delayed time: left (the past) when it is negative, else x0. This is
        the one-sided limit the exact solution has on the open segment."""
        s = t - d
        if abs(s) <= 1e-9:
            return self.past(0.0) if self._mid - d < 0.0 else self.x0.copy()
        return self(s)


def constant_delay_breakpoints(delays: Sequence[float], t_end: float, extra=()) -> np.ndarray:
    """Breaking points of a DDE with constant state delays: every sum of the delays (with
    repetition) up to t_end, plus `extra` (e.g. the initial function's corners shifted), and
    0; then refined so that no segment is longer than the shortest positive delay."""
    delays = [d for d in delays if d > 0.0]
    points = {0.0, float(t_end)}
    if delays:
        counts = [int(math.floor(t_end / d)) + 1 for d in delays]
        for combo in itertools.product(*(range(c) for c in counts)):
            t = sum(k * d for k, d in zip(combo, delays, strict=True))
            if t < t_end:
                points.add(round(t, 12))
    points.update(float(e) for e in extra if 0.0 < e < t_end)
    pts = np.array(sorted(points))
    limit = min(delays) if delays else t_end
    refined = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        pieces = int(math.ceil((b - a) / limit - 1e-12))
        refined.extend(a + (b - a) * np.arange(1, pieces + 1) / pieces)
    return np.asarray(refined)


def varying_delay_breakpoints(h: Callable[[float], float], t_end: float) -> np.ndarray:
    """Breaking points of x' = f(x(t), x(t - h(t))) with |h'| < 1: xi_0 = 0 and
    xi_{k+1} - h(xi_{k+1}) = xi_k (the times whose delayed time is the previous breaking point;
    t - h(t) is strictly increasing, so each is the unique root, found by brentq)."""
    pts = [0.0]
    while pts[-1] < t_end:
        prev = pts[-1]

        def lag(t: float, prev: float = prev) -> float:
            return t - h(t) - prev

        hi = prev + 1.0
        while lag(hi) <= 0.0:
            hi += 1.0
        nxt = brentq(lag, prev, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        pts.append(min(nxt, t_end))
    return np.asarray(pts)


def solve_method_of_steps(
    rhs: Callable[[float, np.ndarray, Solution], np.ndarray],
    past: Callable[[float], np.ndarray],
    x0: Sequence[float],
    breakpoints: Sequence[float],
    *,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> Solution:
    """Solve x'(t) = rhs(t, x(t), sol) on [breakpoints[0], breakpoints[-1]] segment by segment.

    `rhs` reads delayed values through ``sol.delayed(t, d)`` or ``sol(s)`` (s in earlier
    segments only); each segment is one `scipy.integrate.solve_ivp` call (DOP853, dense output)
    started from the end of the previous one.
    """
    sol = Solution(past, x0)
    x = sol.x0.copy()
    bps = np.asarray(breakpoints, dtype=np.float64)
    for a, b in zip(bps[:-1], bps[1:], strict=True):
        if b <= a:
            continue
        sol._mid = 0.5 * (a + b)
        res = solve_ivp(
            lambda t, y: rhs(t, y, sol),
            (a, b),
            x,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            dense_output=True,
        )
        if not res.success:
            raise RuntimeError(f"reference solver failed on [{a}, {b}]: {res.message}")
        sol.starts.append(a)
        sol.ends.append(b)
        sol.pieces.append(res.sol)
        x = res.y[:, -1].copy()
    return sol


def kernel_integral(
    sol: Solution,
    t: float,
    lower: float,
    upper: float,
    weight: Callable[[np.ndarray], np.ndarray],
    corners: Sequence[float] = (),
    past_corners: Sequence[float] = (),
) -> np.ndarray:
    """int_lower^upper weight(xi) x(t - xi) dxi, shape (n,), by Gauss-Legendre on each smooth
    piece of the integrand (in s = t - xi: split at 0, at t - corner for the weight's corners,
    at the initial function's corners `past_corners` (times s < 0), and at the segments'
    ends). Needs t - lower <= the solved span."""
    cuts = {t - upper, t - lower}
    cuts.update(c for c in past_corners if t - upper < c < t - lower)
    cuts.update(t - c for c in corners if lower < c < upper)
    if t - upper < 0.0 < t - lower:
        cuts.add(0.0)
    cuts.update(e for e in sol.ends if t - upper < e < t - lower)
    cuts.update(e for e in sol.starts if t - upper < e < t - lower)
    edges = np.array(sorted(cuts))
    total = np.zeros(sol.n)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a <= 1e-15:
            continue
        s = 0.5 * (a + b) + 0.5 * (b - a) * GL_NODES
        vals = sol(s)  # (n, nodes)
        total += 0.5 * (b - a) * (vals * (weight(t - s) * GL_WEIGHTS)).sum(axis=1)
    return total


def observed_order(dts: Sequence[float], errors: Sequence[float]) -> float:
    """The slope of log(error) against log(dt), least squares: the observed order."""
    slope, _ = np.polyfit(np.log(np.asarray(dts)), np.log(np.asarray(errors)), 1)
    return float(slope)
