"""The model's terms along a trajectory: f_j (33), g_j (35), the sensitivity S, the jumps.

Drakunov, Perruquetti, Richard and Belkoura (2006), section 4. Delta(t, H') = x'(t) - f(t, H')
is the switching function (32), f_i(t, h) = A_i x(t - h) + B_i u(t - h) (33) and
g_i(t, h) = A_i x'(t - h) + B_i u'(t - h) (35), all evaluated at the true values along one
simulated episode (`delay_env.plant.simulate`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..plant import Trajectory
from ..scenario_types import Entry, Ref, Scenario
from ..signals import param_rate, param_value
from .conditions import jump_vectors
from .thresholds import IMPULSE_DECIMALS, TIME_SLACK


def _param_series(scenario: Scenario, name: str, t: np.ndarray) -> np.ndarray:
    """The true value of parameter `name` at times t (K,)."""
    p = scenario.param(name)
    if p.kind == "unknown":
        raise ValueError(
            f"parameter {name} is hidden (a masked scenario): identifiability needs the truth"
        )
    if p.kind == "constant":
        return np.full(t.shape, float(p.value))
    return np.array([param_value(p, float(s)) for s in t])


def _entry_series(scenario: Scenario, entry: Entry, t: np.ndarray, cache: dict) -> np.ndarray:
    if entry.param is None:
        return np.full(t.shape, float(entry.coefficient))
    if entry.param not in cache:
        cache[entry.param] = _param_series(scenario, entry.param, t)
    return entry.coefficient * cache[entry.param]


def _delay_series(scenario: Scenario, ref: Ref, t: np.ndarray, cache: dict) -> np.ndarray:
    if isinstance(ref, str):
        if ref not in cache:
            cache[ref] = _param_series(scenario, ref, t)
        return cache[ref]
    return np.full(t.shape, float(ref))


def _unknown_delays(scenario: Scenario) -> list[str]:
    """Names of the unknown parameters used as delays, in action order."""
    delays = scenario.delay_params()
    return [u.name for u in scenario.unknowns if u.kind == "param" and u.name in delays]


def _terms_along(trajectory: Trajectory, t: np.ndarray):
    """Per-term values and per-unknown-delay f_j (33), g_j (35) at times t (K,) <= t_end.

    Returns
    -------
    terms : ndarray, shape (T, K, n)
        A_i x(t - d_i) + B_i u(t - d_i) for each ``[[terms]]`` entry (rows use their own delay).
    f, g : ndarray, shape (r, K, n)
        For the unknown delays (action order): the sum over the terms and rows using delay j.
    """
    sc = trajectory.scenario
    n, p = sc.states, sc.inputs
    K = t.size
    names = _unknown_delays(sc)
    index = {name: j for j, name in enumerate(names)}
    terms = np.zeros((len(sc.terms), K, n))
    f = np.zeros((len(names), K, n))
    g = np.zeros((len(names), K, n))
    pcache: dict = {}
    dcache: dict = {}
    lookups: dict = {}
    signal = trajectory.signal if p > 0 else None
    for i, term in enumerate(sc.terms):
        for j in range(n):
            rowA = term.A[j] if term.A is not None else ()
            rowB = term.B[j] if term.B is not None else ()
            if not any(e.coefficient != 0.0 for e in (*rowA, *rowB)):
                continue
            ref = term.delay[j]
            if ref not in lookups:
                d = _delay_series(sc, ref, t, dcache)
                s = t - d
                xd, dxd = trajectory.at(s)
                if p > 0:
                    ud = np.atleast_2d(signal.value(s)).reshape(K, p)
                    dud = np.atleast_2d(signal.derivative(s)).reshape(K, p)
                else:
                    ud = dud = np.zeros((K, 0))
                lookups[ref] = (xd, dxd, ud, dud)
            xd, dxd, ud, dud = lookups[ref]
            val = np.zeros(K)
            dval = np.zeros(K)
            for c, e in enumerate(rowA):
                if e.coefficient != 0.0:
                    a = _entry_series(sc, e, t, pcache)
                    val += a * xd[:, c]
                    dval += a * dxd[:, c]
            for c, e in enumerate(rowB):
                if e.coefficient != 0.0:
                    b = _entry_series(sc, e, t, pcache)
                    val += b * ud[:, c]
                    dval += b * dud[:, c]
            terms[i, :, j] = val
            if isinstance(ref, str) and ref in index:
                # (33) f_j = A_j x(t - h_j) + B_j u(t - h_j); (35) g_j = A_j x' + B_j u'
                f[index[ref], :, j] += val
                g[index[ref], :, j] += dval
    return terms, f, g


def _rhs_along(trajectory: Trajectory, steps: np.ndarray, theta: np.ndarray):
    """f and df/dtheta at grid steps for theta rows (K, U) (one call when theta is constant)."""
    if theta.shape[0] == 0 or np.all(theta == theta[0]):
        return trajectory.rhs(theta[0] if theta.shape[0] else None, steps)
    sc = trajectory.scenario
    f = np.empty((steps.size, sc.states))
    jac = np.empty((steps.size, sc.states, sc.action_size))
    for a, k in enumerate(steps):
        f[a : a + 1], jac[a : a + 1] = trajectory.rhs(theta[a], [k])
    return f, jac


def _ranges(scenario: Scenario) -> np.ndarray:
    """R_k = max_k - min_k per action entry, shape (U,)."""
    out = []
    for u in scenario.unknowns:
        width = float(u.high - u.low)
        out += [width if width > 0 else 1.0] * u.size
    return np.asarray(out, dtype=np.float64)


def _bounds(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    low = np.asarray([u.low for u in scenario.unknowns for _ in range(u.size)], dtype=np.float64)
    high = np.asarray([u.high for u in scenario.unknowns for _ in range(u.size)], dtype=np.float64)
    return low, high


def _past_at_zero(scenario: Scenario) -> np.ndarray:
    """The initial function's value at 0 (x(0-)), shape (n,)."""
    return np.asarray(scenario.initial.past_x[-1], dtype=np.float64)


def _impulses(trajectory: Trajectory, t_end: float):
    """The Dirac impulses of dDelta/dh_j that no sample sees (section 1.2).

    Where a delayed signal jumps, at s (x at s = 0 when x(0) differs from the initial function,
    u at its jumps), x(t - h_j) and u(t - h_j) jump at the time tau with tau - h_j(tau) = s, and
    dDelta/dh_j contains v delta(t - tau) / (1 - dh_j/dt), v = A_j [x(s+0) - x(s-0)] +
    B_j [u(s+0) - u(s-0)] (rows using delay j).

    Returns
    -------
    list of (tau, j, v, rate)
        tau in [0, t_end]; j the action column; v shape (n,); rate = 1 - dh_j/dt at tau.
    """
    sc = trajectory.scenario
    names = sc.unknown_names
    delays = _unknown_delays(sc)
    if not delays:
        return []
    jumps = _signal_jumps(trajectory, t_end)
    if not jumps:
        return []
    grid = trajectory.t
    out: dict = {}
    for name in delays:
        par = sc.param(name)
        phi = grid - _param_series(sc, name, grid)  # t - h(t), increasing (|dh/dt| < 1)
        for s, dx, du in jumps:
            if par.kind == "constant":
                tau = s + float(par.value)
            else:
                if s < phi[0] or s > phi[-1]:
                    continue
                tau = float(np.interp(s, phi, grid))
            if tau < -TIME_SLACK or tau > t_end + TIME_SLACK:
                continue
            v = _jump_vector(sc, name, max(tau, 0.0), dx, du)
            if np.any(v):
                key = (round(tau, IMPULSE_DECIMALS), names.index(name))
                rate = 1.0 - param_rate(par, tau)
                prev = out.get(key)
                out[key] = (tau, names.index(name), v + (prev[2] if prev else 0.0), rate)
    return sorted(out.values(), key=lambda item: (item[0], item[1]))


def _signal_jumps(trajectory: Trajectory, t_end: float) -> list:
    """The jumps of the signals that the delays shift: x at 0 (x(0) against the initial
    function) and u at its jumps on [-h_max, t_end].

    Returns
    -------
    list of (s, dx, du)
        s the instant, dx shape (n,) and du shape (p,) the jumps of x and u there.
    """
    sc = trajectory.scenario
    n, p = sc.states, sc.inputs
    jumps = []
    dx0 = np.asarray(sc.initial.x0, dtype=np.float64) - _past_at_zero(sc)
    if np.any(dx0):
        jumps.append((0.0, dx0, np.zeros(p)))
    if p > 0:
        js, Uj = jump_vectors(trajectory.signal, -sc.h_max, t_end)
        for s, du in zip(js, Uj, strict=True):
            jumps.append((float(s), np.zeros(n), du))
    return jumps


def _jump_vector(sc: Scenario, name: str, tau: float, dx: np.ndarray, du: np.ndarray) -> np.ndarray:
    """v = A_j [x(s+0) - x(s-0)] + B_j [u(s+0) - u(s-0)] over the rows using delay `name`,
    with the matrix entries at time tau; shape (n,)."""
    at = np.array([tau])
    pcache: dict = {}
    v = np.zeros(sc.states)
    for term in sc.terms:
        for row in range(sc.states):
            if term.delay[row] != name:
                continue
            for c, e in enumerate(term.A[row] if term.A is not None else ()):
                if e.coefficient != 0.0 and dx[c] != 0.0:
                    v[row] += _entry_series(sc, e, at, pcache)[0] * dx[c]
            for c, e in enumerate(term.B[row] if term.B is not None else ()):
                if e.coefficient != 0.0 and du[c] != 0.0:
                    v[row] += _entry_series(sc, e, at, pcache)[0] * du[c]
    return v


# =========================================================================================
# Public building blocks
# =========================================================================================
def lemma1_matrix(trajectory: Trajectory, times: Sequence[float]) -> np.ndarray:
    """Lemma 1's H0(t_1, ..., t_r) for the scenario's r unknown delays, in the paper's units.

    H0_ij = <A_j x(t_i - h_j) + B_j u(t_i - h_j), A_j x'(t_i - h_j) + B_j u'(t_i - h_j)>,
    with the true delays; a delay used by several terms (or rows) sums their contributions.

    Parameters
    ----------
    trajectory : Trajectory
    times : sequence of float, length r
        0 <= t_1 < ... < t_r <= the trajectory's end.

    Returns
    -------
    ndarray, shape (r, r)
        Row i at t_i, column j for delay j (action order among the unknown delays).
    """
    t = np.asarray(times, dtype=np.float64)
    r = len(_unknown_delays(trajectory.scenario))
    if t.shape != (r,):
        raise ValueError(f"need {r} times (one per unknown delay), got shape {t.shape}")
    _, f, g = _terms_along(trajectory, t)
    return np.einsum("jkn,jkn->kj", f, g)


def sensitivity_gram(
    trajectory: Trajectory, t_start: float = 0.0, t_end: float | None = None
) -> np.ndarray:
    """G = sum_k S(t_k)^T S(t_k) over the grid instants in [t_start, t_end], paper's units.

    S(t) = dDelta/dtheta = -df/dtheta (n, U) at the truth (for a delay, its column is g of eq.
    35). Unnormalised: its entries carry the units of the unknowns and of x'; `check` reports
    the normalised form (package docstring).

    Returns
    -------
    ndarray, shape (U, U)
    """
    t = trajectory.t
    t_end = t[-1] if t_end is None else t_end
    steps = np.flatnonzero((t >= t_start - TIME_SLACK) & (t <= t_end + TIME_SLACK))
    _, jac = _rhs_along(trajectory, steps, trajectory.truth[steps])
    S = -jac
    return np.einsum("kni,knj->ij", S, S)
