"""The one simulation core: history buffer, right-hand side, RK4/Euler steps, batched.

Everything here is a numba-compiled function over flat arrays, so that one call steps a whole
batch (leading axis N; the single environment is N = 1) and per-step Python overhead stays at a
few array constructions.

The plant (``docs/scenarios.md``)::

    x'(t) = sum_terms   A(t) x(t - d_j(t)) + B(t) u(t - d_j(t))            (17), (22), (44)
          + sum_kernels int_lo^hi w(xi) [A x(t - xi) + B u(t - xi)] dxi    (18), (21)
          + W(t)                                                          (Remark 1)

**History.** A ring buffer of M >= ceil(h_max/dt) + 4 grid points (a power of two), shaped
(M, N, 5, n) so that a batch step walks each ring point of all sub-envs contiguously, holds x, the left
and right derivatives of x (they differ where a delayed value jumps, e.g. Example 1's initial
jump seen at t = h), and the prefix integrals P0(t) = int_0^t x and P1(t) = int_0^t s x(s) ds.
Between grid points x is the two-sided cubic Hermite interpolant (error O(dt^4)); kernels are
integrated exactly on that interpolant through P0 and P1 (piecewise-linear weights), and on the
input in closed form, so the quadrature keeps the integrator's order at O(1) cost per kernel.
For t <= 0 the initial function is used; x(0) may jump from the past's value.

**Discontinuities.** A lookup at a delayed time s closer than `tol` to a jump (of x at 0 or of
the input) takes the side of the step's midpoint delayed time `s_ref`, so steps aligned with a
discontinuity keep RK4's order (Example 1 at dt | h).

**Batch step.** The sub-envs of a batch share the scenario and, in lockstep, the grid point:
everything that depends on the time alone (the parameter values, delayed times, Hermite
intervals and weights, entry values, A0 of the affine right-hand side) is computed once per
group of sub-envs at the same grid point, then each phase of the step (RK4's midpoint, its end,
the stored point, the observation) is one short loop over the sub-envs. A single env is a
group of one: it does the same arithmetic as a sub-env of any batch.

**Layout.** `pack_plant` turns a `Scenario` into an int array `pi` and a float array `pf`;
``pi[:NIS]`` holds the offsets of the int segments, ``pi[NIS:NIS+NFS]`` those of the float
segments (names ``IS_*``, ``FS_*`` below).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .jit import kernel
from .scenario_types import Entry, Scenario

# --- int segments ------------------------------------------------------------------------
IS_DIMS = 0  # n, p, T, Q, P, U, M, KS, KJ, has_forcing, has_upast, n_past, E, KE, n_steps, KT, W
IS_PKIND = 1  # (P,) 0 constant, 1 sine, 2 table, 3 unknown
IS_PTOFF = 2  # (P+1,) table offsets into FS_PTAB_*
IS_TDIDX = 3  # (T*n,) delay param index, -1 for a number
IS_EOFF = 4  # (T*n+1,) entry offsets per (term, row)
IS_ECOL = 5  # (E,) column (state or input index)
IS_EISB = 6  # (E,) 1 for a B entry
IS_EIDX = 7  # (E,) param index, -1 for a number
IS_KOFF = 8  # (Q*n+1,) kernel entry offsets per (kernel, row)
IS_KCOL = 9
IS_KISB = 10
IS_KIDX = 11
IS_KWOFF = 12  # (Q+1,) weight-table offsets into FS_KW_*
IS_KGRID = 13  # (Q,) grid size K when the kernel is unknown, else 0
IS_KTHETA = 14  # (Q,) first action column of an unknown kernel
IS_P2COL = 15  # (P,) action column of a param, -1 when known
IS_COLKIND = 16  # (U,) 0 param, 1 kernel point
IS_COLREF = 17  # (U,) param index or kernel index
NIS = 18

# --- float segments ----------------------------------------------------------------------
FS_SCAL = 0  # dt, tol, noise_std, divergence_bound, 1/dt, tol/dt, dt/U
FS_PCOEF = 1  # (P*4,) constant: value; sine: mean, amplitude, omega, phase
FS_PTAB_T = 2
FS_PTAB_V = 3
FS_TDVAL = 4  # (T*n,) numeric delays
FS_EC = 5  # (E,) coefficients
FS_KC = 6  # (KE,)
FS_KLO = 7
FS_KHI = 8
FS_KW_XI = 9
FS_KW_V = 10
FS_FAMP = 11  # (n,)
FS_FW = 12  # omega, phase
FS_PAST_T = 13
FS_PAST_X = 14  # (n_past*n,)
FS_X0 = 15
FS_UPAST = 16
FS_LOW = 17  # (U,)
FS_HIGH = 18  # (U,)
FS_INV_RANGE = 19  # (U,) 1 / (high - low)
NFS = 20

# dims slots
(
    D_N,
    D_P,
    D_T,
    D_Q,
    D_P_,
    D_U,
    D_M,
    D_KS,
    D_KJ,
    D_FORC,
    D_UPAST,
    D_NPAST,
    D_E,
    D_KE,
    D_STEPS,
    D_KT,
    D_PASTW,
) = range(17)

# history fields
H_X, H_XDL, H_XDR, H_P0, H_P1 = range(5)

#: default bound on |x| beyond which an episode ends as diverged
DIVERGENCE_BOUND = 1e8

# reciprocals as constants: a multiplication costs a fraction of a division
_SIXTH = 1.0 / 6.0
_TWELFTH = 1.0 / 12.0
_TWENTIETH = 1.0 / 20.0
_THIRTIETH = 1.0 / 30.0


# =========================================================================================
# Packing (Python)
# =========================================================================================
class _Segments:
    def __init__(self, count: int, dtype):
        self.parts = [np.zeros(0, dtype=dtype) for _ in range(count)]
        self.dtype = dtype

    def set(self, seg: int, values) -> None:
        self.parts[seg] = np.asarray(values, dtype=self.dtype).ravel()

    def offsets(self, base: int) -> list[int]:
        out, pos = [], base
        for part in self.parts:
            out.append(pos)
            pos += part.size
        return out


def _entry_list(matrix, rows: int, is_b: int, param_index: dict[str, int]):
    """Non-zero entries of a matrix, grouped by row: [(row, col, is_b, coef, param_idx)]."""
    out = []
    if matrix is None:
        return out
    for j in range(rows):
        for col, entry in enumerate(matrix[j]):
            assert isinstance(entry, Entry)
            if entry.coefficient == 0.0:
                continue
            idx = -1 if entry.param is None else param_index[entry.param]
            out.append((j, col, is_b, float(entry.coefficient), idx))
    return out


def history_length(scenario: Scenario) -> int:
    """Grid points the ring buffer must hold: O(h_max/dt), never O(duration/dt)."""
    return int(math.ceil(scenario.h_max / scenario.dt)) + 4


def ring_size(points: int) -> int:
    """M, the ring's length for at least `points` grid points: the next power of two, so that
    the ring index k mod M is the bit mask k & (M - 1) (k >= 0)."""
    return 1 << max(int(points) - 1, 1).bit_length()


def ring_length(pi: np.ndarray) -> int:
    """M of packed plant arrays (`pack_plant`): the history ring's length."""
    return int(pi[pi[IS_DIMS] + D_M])


def history_rows(pi: np.ndarray) -> int:
    """The history's first axis for packed plant arrays: the ring's M points, then, with a
    recorded past of W > 0 steps (`pack_plant`'s ``past_points``), its W + 1 points at
    t = -W dt ... 0 (`fill_past`)."""
    W = int(pi[pi[IS_DIMS] + D_PASTW])
    return ring_length(pi) + (W + 1 if W > 0 else 0)


def fill_past(
    hist: np.ndarray, i: int, values: np.ndarray, slopes: np.ndarray, pi: np.ndarray, pf: np.ndarray
) -> None:
    """Store sub-env i's recorded past x(t_j), x'(t_j) at t_j = j dt, j = -W ... 0.

    Parameters
    ----------
    hist : ndarray, shape (history_rows(pi), N, 5, n)
    values, slopes : ndarray, shape (W + 1, n)
        x and x' at the W + 1 points, oldest first. Between them x is the cubic Hermite through
        values and slopes (as on the ring); its prefix integrals from 0 are stored too.
    """
    M = ring_length(pi)
    W = int(pi[pi[IS_DIMS] + D_PASTW])
    dt = float(pf[pi[NIS + FS_SCAL]])
    values = np.asarray(values, dtype=np.float64)
    slopes = np.asarray(slopes, dtype=np.float64)
    if W <= 0 or values.shape != (W + 1, hist.shape[3]) or slopes.shape != values.shape:
        raise ValueError(f"the recorded past needs {W + 1} points of {hist.shape[3]} states")
    rows = hist[M : M + W + 1, i]
    rows[:, H_X] = values
    rows[:, H_XDL] = slopes
    rows[:, H_XDR] = slopes
    # integrals over [t_j, t_j+1] of the cubic Hermite, accumulated from 0 backwards
    tj = dt * np.arange(-W, 0)[:, None]
    xa, xb = values[:-1], values[1:]
    ma, mb = slopes[:-1] * dt, slopes[1:] * dt
    i0 = dt * (0.5 * xa + ma * _TWELFTH + 0.5 * xb - mb * _TWELFTH)
    i1 = tj * i0 + dt * dt * (0.15 * xa + ma * _THIRTIETH + 0.35 * xb - mb * _TWENTIETH)
    zero = np.zeros((1, values.shape[1]))
    rows[:, H_P0] = -np.concatenate([np.cumsum(i0[::-1], axis=0)[::-1], zero])
    rows[:, H_P1] = -np.concatenate([np.cumsum(i1[::-1], axis=0)[::-1], zero])


def signal_width(p: int, sines: int, jumps: int, table: int = 0) -> int:
    """Floats of one packed input row (`InputSignal.pack`): per channel the constant, `sines`
    sines (amplitude, omega, phase) and `jumps` jumps (time, level); then, when `table` > 0,
    the sampled part: t0, its step and 1/step, and per channel (mode, count) and `table`
    values, slopes and prefix integrals P0 and P1 (see `input_value_at`)."""
    width = p * (1 + 3 * sines + 2 * jumps)
    if table > 0 and p > 0:
        width += 3 + p * (2 + 4 * table)
    return width


def pack_plant(
    scenario: Scenario,
    *,
    sines: int,
    jumps: int,
    table: int = 0,
    divergence_bound: float = DIVERGENCE_BOUND,
    history: int | None = None,
    past_points: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Flatten a scenario into the core's ``(pi, pf)`` arrays.

    Parameters
    ----------
    scenario : Scenario
        Hidden (``kind="unknown"``) parameters are allowed: they must come from ``theta``.
    sines, jumps, table : int
        Sines, jumps and sampled points per input channel in the packed input rows
        (`InputSignal.pack`, `signal_width`).
    divergence_bound : float
        |x| beyond which a sub-env is reported diverged.
    history : int, optional
        Grid points the ring must hold (default `history_length`); a whole trajectory when
        larger than the episode. The ring's length M is `ring_size` of it: allocate the
        history as ``(history_rows(pi), N, 5, n)`` (ring point first: a batch step reads and
        writes each ring point of all sub-envs contiguously).
    past_points : int
        W > 0: x on [-W dt, 0] is each sub-env's recorded past (`fill_past`), not the
        scenario's initial function (that holds before -W dt only). An estimator's view of
        recorded data; the simulation never uses it.
    """
    n, p = scenario.states, scenario.inputs
    params = scenario.params
    param_index = {prm.name: k for k, prm in enumerate(params)}
    ints, floats = _Segments(NIS, np.int64), _Segments(NFS, np.float64)

    kinds = {"constant": 0, "sine": 1, "table": 2, "unknown": 3}
    ints.set(IS_PKIND, [kinds[prm.kind] for prm in params])
    coef = np.zeros((len(params), 4))
    tab_t, tab_v, tab_off = [], [], [0]
    for k, prm in enumerate(params):
        if prm.kind == "constant":
            coef[k, 0] = prm.value
        elif prm.kind == "sine":
            coef[k] = (prm.mean, prm.amplitude, prm.omega, prm.phase)
        elif prm.kind == "table":
            tab_t.extend(prm.t)
            tab_v.extend(prm.values)
        elif prm.kind == "unknown":
            coef[k, 0] = math.nan
        tab_off.append(len(tab_t))
    floats.set(FS_PCOEF, coef)
    floats.set(FS_PTAB_T, tab_t)
    floats.set(FS_PTAB_V, tab_v)
    ints.set(IS_PTOFF, tab_off)

    # discrete terms, entries grouped by (term, row)
    T = len(scenario.terms)
    tdidx = np.full((T, n), -1, dtype=np.int64)
    tdval = np.zeros((T, n))
    eoff, ecol, eisb, ec, eidx = [0], [], [], [], []
    for k, term in enumerate(scenario.terms):
        for j, d in enumerate(term.delay):
            if isinstance(d, str):
                tdidx[k, j] = param_index[d]
            else:
                tdval[k, j] = float(d)
        entries = _entry_list(term.A, n, 0, param_index) + _entry_list(term.B, n, 1, param_index)
        for j in range(n):
            for row, col, is_b, c, idx in entries:
                if row == j:
                    ecol.append(col), eisb.append(is_b), ec.append(c), eidx.append(idx)
            eoff.append(len(ecol))
    ints.set(IS_TDIDX, tdidx)
    floats.set(FS_TDVAL, tdval)
    ints.set(IS_EOFF, eoff)
    ints.set(IS_ECOL, ecol)
    ints.set(IS_EISB, eisb)
    ints.set(IS_EIDX, eidx)
    floats.set(FS_EC, ec)

    # kernels
    Q = len(scenario.kernels)
    koff, kcol, kisb, kc, kidx = [0], [], [], [], []
    kw_xi, kw_v, kw_off = [], [], [0]
    kgrid = np.zeros(Q, dtype=np.int64)
    ktheta = np.full(Q, -1, dtype=np.int64)
    for q, ker in enumerate(scenario.kernels):
        entries = _entry_list(ker.A, n, 0, param_index) + _entry_list(ker.B, n, 1, param_index)
        for j in range(n):
            for row, col, is_b, c, idx in entries:
                if row == j:
                    kcol.append(col), kisb.append(is_b), kc.append(c), kidx.append(idx)
            koff.append(len(kcol))
        kw_xi.extend(ker.weight_xi)
        kw_v.extend(ker.weight_value)
        kw_off.append(len(kw_xi))
    floats.set(FS_KLO, [ker.lower for ker in scenario.kernels])
    floats.set(FS_KHI, [ker.upper for ker in scenario.kernels])
    ints.set(IS_KOFF, koff)
    ints.set(IS_KCOL, kcol)
    ints.set(IS_KISB, kisb)
    ints.set(IS_KIDX, kidx)
    floats.set(FS_KC, kc)
    floats.set(FS_KW_XI, kw_xi)
    floats.set(FS_KW_V, kw_v)
    ints.set(IS_KWOFF, kw_off)

    # action columns
    p2col = np.full(len(params), -1, dtype=np.int64)
    colkind, colref, low, high = [], [], [], []
    for u in scenario.unknowns:
        if u.kind == "kernel":
            q = [ker.name for ker in scenario.kernels].index(u.name)
            kgrid[q] = u.grid
            ktheta[q] = len(colkind)
            for _ in range(u.grid):
                colkind.append(1), colref.append(q), low.append(u.low), high.append(u.high)
        else:
            p2col[param_index[u.name]] = len(colkind)
            colkind.append(0), colref.append(param_index[u.name])
            low.append(u.low), high.append(u.high)
    ints.set(IS_KGRID, kgrid)
    ints.set(IS_KTHETA, ktheta)
    ints.set(IS_P2COL, p2col)
    ints.set(IS_COLKIND, colkind)
    ints.set(IS_COLREF, colref)
    floats.set(FS_LOW, low)
    floats.set(FS_HIGH, high)
    floats.set(FS_INV_RANGE, [1.0 / (b - a) for a, b in zip(low, high)])

    # forcing, initial function, input past
    if scenario.forcing is not None:
        floats.set(FS_FAMP, scenario.forcing.amplitude)
        floats.set(FS_FW, [scenario.forcing.omega, scenario.forcing.phase])
    else:
        floats.set(FS_FAMP, np.zeros(n))
        floats.set(FS_FW, [0.0, 0.0])
    init = scenario.initial
    past_t = init.past_t if init.past_t else (0.0,)
    floats.set(FS_PAST_T, past_t)
    floats.set(FS_PAST_X, np.asarray(init.past_x, dtype=np.float64).reshape(len(past_t), n))
    floats.set(FS_X0, init.x0)
    upast = scenario.input.past
    floats.set(FS_UPAST, np.zeros(p) if upast is None else upast)

    dt = scenario.dt
    tol = 1e-7 * dt
    U = scenario.action_size
    floats.set(
        FS_SCAL,
        [
            dt,
            tol,
            scenario.measurement.noise_std,
            divergence_bound,
            1.0 / dt,
            tol / dt,
            dt / U if U else 0.0,
        ],
    )
    dims = [
        n,
        p,
        T,
        Q,
        len(params),
        len(colkind),
        ring_size(history or history_length(scenario)),
        sines,
        jumps,
        int(scenario.forcing is not None),
        int(upast is not None),
        len(init.past_t),
        len(ecol),
        len(kcol),
        scenario.n_steps,
        table,
        past_points,
    ]
    ints.set(IS_DIMS, dims)

    int_offsets = ints.offsets(NIS + NFS)
    float_offsets = floats.offsets(0)
    pi = np.concatenate([np.asarray(int_offsets + float_offsets, dtype=np.int64)] + ints.parts)
    pf = np.concatenate(floats.parts) if any(x.size for x in floats.parts) else np.zeros(1)
    return pi, pf


def output_width(n: int, p: int, U: int) -> int:
    """Columns of a step's output row (see `OUT_*` slices in `OutputLayout`)."""
    return 1 + 3 * n + 2 * p + U + n + U + 4


class OutputLayout:
    """Column slices of the core's per-step output row: t, x, xdot, u, udot, w, truth,
    residual, error, reward, diverged, action error code, action error column."""

    def __init__(self, n: int, p: int, U: int):
        pos = 0

        def take(size):
            nonlocal pos
            s = slice(pos, pos + size)
            pos += size
            return s

        self.t = take(1)
        self.x = take(n)
        self.xdot = take(n)
        self.u = take(p)
        self.udot = take(p)
        self.w = take(n)
        self.truth = take(U)
        self.residual = take(n)
        self.error = take(U)
        self.reward = pos
        self.diverged = pos + 1
        self.code = pos + 2
        self.code_col = pos + 3
        self.width = pos + 4
        assert self.width == output_width(n, p, U)


# =========================================================================================
# Compiled kernels
# =========================================================================================
_jit = kernel(fastmath=False)
# Hot helpers run without numba's reference counting: a call to a compiled function would
# otherwise increment and decrement the count of each of its array arguments (atomic operations
# that cost more than the arithmetic). They allocate nothing, so they need none.
_hot = kernel(fastmath=False, _nrt=False)
_hot_inline = kernel(fastmath=False, _nrt=False, inline="always")

# Hot-path convention: a vector argument is a 1-D buffer and an offset (``buf, off``), never a
# slice. Every array view costs an atomic reference-count increment and decrement in numba's
# runtime, which dominated the step when the kernels sliced their scratch space.


@_hot_inline
def _iseg(pi, seg):
    return pi[seg]


@_hot_inline
def _fseg(pi, seg):
    return pi[NIS + seg]


@_hot_inline
def _dim(pi, slot):
    return pi[pi[IS_DIMS] + slot]


@_hot_inline
def param_values_at(t, pi, pf, th, tho, use_theta, pv, pvo):
    """pv[pvo + k] = value of parameter k at time t; th[tho + c] overrides the parameter of
    action column c when use_theta."""
    P = _dim(pi, D_P_)
    kind0 = _iseg(pi, IS_PKIND)
    coef0 = _fseg(pi, FS_PCOEF)
    toff0 = _iseg(pi, IS_PTOFF)
    tt0 = _fseg(pi, FS_PTAB_T)
    tv0 = _fseg(pi, FS_PTAB_V)
    for k in range(P):
        kind = pi[kind0 + k]
        if kind == 0 or kind == 3:
            pv[pvo + k] = pf[coef0 + 4 * k]
        elif kind == 1:
            c = coef0 + 4 * k
            pv[pvo + k] = pf[c] + pf[c + 1] * math.sin(pf[c + 2] * t + pf[c + 3])
        else:
            a, b = pi[toff0 + k], pi[toff0 + k + 1]
            if t <= pf[tt0 + a]:
                pv[pvo + k] = pf[tv0 + a]
            elif t >= pf[tt0 + b - 1]:
                pv[pvo + k] = pf[tv0 + b - 1]
            else:
                m = a
                while pf[tt0 + m + 1] < t:
                    m += 1
                w = (t - pf[tt0 + m]) / (pf[tt0 + m + 1] - pf[tt0 + m])
                pv[pvo + k] = (1.0 - w) * pf[tv0 + m] + w * pf[tv0 + m + 1]
    if use_theta:
        substitute_theta(pi, th, tho, pv, pvo)


@_hot_inline
def substitute_theta(pi, th, tho, pv, pvo):
    """pv[pvo + k] = th[tho + c] for each action column c that estimates parameter k."""
    U = _dim(pi, D_U)
    ck0 = _iseg(pi, IS_COLKIND)
    cr0 = _iseg(pi, IS_COLREF)
    for c in range(U):
        if pi[ck0 + c] == 0:
            pv[pvo + pi[cr0 + c]] = th[tho + c]


@_jit
def param_values(t, pi, pf, theta, use_theta, pv):
    """pv[k] = value of parameter k at time t; theta (U,) overrides the unknowns when use_theta."""
    param_values_at(t, pi, pf, theta, 0, use_theta, pv, 0)


# --- initial function ----------------------------------------------------------------
@_hot_inline
def _past_value(s, pi, pf, out, o):
    """x(s) at out[o:o+n] and x'(s) at out[o+n:o+2n] on the initial function (s <= 0)."""
    n = _dim(pi, D_N)
    npast = _dim(pi, D_NPAST)
    pt0 = _fseg(pi, FS_PAST_T)
    px0 = _fseg(pi, FS_PAST_X)
    if npast == 0 or s <= pf[pt0]:
        for l in range(n):
            out[o + l] = pf[px0 + l]
            out[o + n + l] = 0.0
        return
    m = 0
    while m < npast - 2 and pf[pt0 + m + 1] < s:
        m += 1
    ta, tb = pf[pt0 + m], pf[pt0 + m + 1]
    w = (s - ta) / (tb - ta)
    for l in range(n):
        xa, xb = pf[px0 + m * n + l], pf[px0 + (m + 1) * n + l]
        out[o + l] = (1.0 - w) * xa + w * xb
        out[o + n + l] = (xb - xa) / (tb - ta)


@_hot
def _past_prefix(s, pi, pf, out, o0, o1):
    """int_0^s x at out[o0:] and int_0^s r x(r) dr at out[o1:] for s <= 0 (linear pieces)."""
    n = _dim(pi, D_N)
    npast = _dim(pi, D_NPAST)
    pt0 = _fseg(pi, FS_PAST_T)
    px0 = _fseg(pi, FS_PAST_X)
    if npast == 0:
        for l in range(n):
            c = pf[px0 + l]
            out[o0 + l] = c * s
            out[o1 + l] = 0.5 * c * s * s
        return
    for l in range(n):
        out[o0 + l] = 0.0
        out[o1 + l] = 0.0
    # walk the pieces from 0 down to s; integral_0^s = -integral_s^0
    for m in range(npast - 1, 0, -1):
        ta, tb = pf[pt0 + m - 1], pf[pt0 + m]
        lo = max(ta, s)
        if lo >= tb:
            continue
        for l in range(n):
            xa, xb = pf[px0 + (m - 1) * n + l], pf[px0 + m * n + l]
            slope = (xb - xa) / (tb - ta)
            ca = xa - slope * ta  # x(r) = ca + slope r
            out[o0 + l] -= ca * (tb - lo) + 0.5 * slope * (tb * tb - lo * lo)
            out[o1 + l] -= 0.5 * ca * (tb * tb - lo * lo) + slope * (tb**3 - lo**3) / 3.0
    first = pf[pt0]
    if s < first:
        for l in range(n):
            c = pf[px0 + l]
            out[o0 + l] -= c * (first - s)
            out[o1 + l] -= 0.5 * c * (first * first - s * s)


# --- recorded past ---------------------------------------------------------------------
# Fitted to recorded data, a sub-env's x on [-W dt, 0] is its own recorded samples, stored
# after the ring at rows M ... M + W (`fill_past`), cubic Hermite between them as on the ring;
# before -W dt the first of them is held.
@_hot_inline
def _recorded_past_interval(s, W, inv_dt):
    """(j, tau) of s <= 0 in the recorded past: the interval [t_j, t_j+1], -W <= j <= -1."""
    u = s * inv_dt
    if u <= -W:
        return -W, 0.0
    j = int(math.floor(u))
    if j > -1:
        j = -1
    return j, u - j


@_hot_inline
def _recorded_past_value(hist, i, s, W, M, dt, inv_dt, n, out, o, derivative):
    """x(s), x'(s) for s <= 0 from sub-env i's recorded past (see `fill_past`)."""
    if s * inv_dt <= -W:
        a = M
        for l in range(n):
            out[o + l] = hist[a, i, H_X, l]
            if derivative:
                out[o + n + l] = 0.0
        return
    j, tau = _recorded_past_interval(s, W, inv_dt)
    _hermite_value(hist, i, M + W + j, M + W + j + 1, tau, dt, inv_dt, n, out, o, derivative)


@_hot
def _recorded_past_prefix(hist, i, s, W, M, dt, inv_dt, n, out, o0, o1):
    """P0(s) = int_0^s x and P1(s) = int_0^s r x(r) dr for s < 0 from the recorded past."""
    if s * inv_dt <= -W:
        a = M
        t_a = -W * dt
        for l in range(n):
            c = hist[a, i, H_X, l]
            out[o0 + l] = hist[a, i, H_P0, l] + c * (s - t_a)
            out[o1 + l] = hist[a, i, H_P1, l] + 0.5 * c * (s * s - t_a * t_a)
        return
    j, tau = _recorded_past_interval(s, W, inv_dt)
    _hermite_prefix(hist, i, M + W + j, M + W + j + 1, tau, j * dt, dt, n, out, o0, o1)


# --- the cubic Hermite between two stored points --------------------------------------------
@_hot_inline
def _hermite_value(hist, i, a, b, tau, dt, inv_dt, n, out, o, derivative):
    """x and (if `derivative`) x' at tau in [0, 1] of the interval between history rows a and
    b: the cubic Hermite through x and the right slope at a, x and the left slope at b."""
    t2 = tau * tau
    t3 = t2 * tau
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = (t3 - 2 * t2 + tau) * dt
    h01 = -2 * t3 + 3 * t2
    h11 = (t3 - t2) * dt
    for l in range(n):
        out[o + l] = (
            h00 * hist[a, i, H_X, l]
            + h10 * hist[a, i, H_XDR, l]
            + h01 * hist[b, i, H_X, l]
            + h11 * hist[b, i, H_XDL, l]
        )
    if derivative:
        d00 = (6 * t2 - 6 * tau) * inv_dt
        d10 = 3 * t2 - 4 * tau + 1
        d11 = 3 * t2 - 2 * tau
        for l in range(n):
            out[o + n + l] = (
                d00 * (hist[a, i, H_X, l] - hist[b, i, H_X, l])
                + d10 * hist[a, i, H_XDR, l]
                + d11 * hist[b, i, H_XDL, l]
            )


@_hot_inline
def _hermite_prefix(hist, i, a, b, tau, tj, dt, n, out, o0, o1):
    """P0 and P1 at tau of the interval [t_j, t_j + dt] between history rows a and b: row a's
    stored prefix integrals plus the exact integrals of the cubic Hermite from t_j."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    t5 = t4 * tau
    # antiderivatives of the Hermite basis on [0, tau] ...
    g00 = 0.5 * t4 - t3 + tau
    g10 = 0.25 * t4 - 2.0 * t3 / 3.0 + 0.5 * t2
    g01 = -0.5 * t4 + t3
    g11 = 0.25 * t4 - t3 / 3.0
    # ... and of tau times the basis
    m00 = 0.4 * t5 - 0.75 * t4 + 0.5 * t2
    m10 = 0.2 * t5 - 0.5 * t4 + t3 / 3.0
    m01 = -0.4 * t5 + 0.75 * t4
    m11 = 0.2 * t5 - 0.25 * t4
    for l in range(n):
        xa = hist[a, i, H_X, l]
        xb = hist[b, i, H_X, l]
        ma = hist[a, i, H_XDR, l] * dt
        mb = hist[b, i, H_XDL, l] * dt
        i0 = dt * (g00 * xa + g10 * ma + g01 * xb + g11 * mb)
        i1 = tj * i0 + dt * dt * (m00 * xa + m10 * ma + m01 * xb + m11 * mb)
        out[o0 + l] = hist[a, i, H_P0, l] + i0
        out[o1 + l] = hist[a, i, H_P1, l] + i1


# --- history buffer --------------------------------------------------------------------
@_hot_inline
def _hermite_interval(k, s, s_ref, inv_dt, tol_u, M):
    """(j, tau): the grid interval [t_j, t_j+1] used for time s (tau may exceed 1 beyond t_k);
    inv_dt = 1/dt, tol_u = tol/dt (precomputed: divisions are slow)."""
    u = s * inv_dt
    j = int(math.floor(u))
    frac = u - j
    if frac > 1.0 - tol_u:
        j += 1
        frac = 0.0
    if frac < tol_u and s_ref < s and j >= 1:
        j -= 1  # the left interval at a grid point (left derivative)
    if j > k - 1:
        j = k - 1
    if j < k - M + 1:
        j = k - M + 1
    if j < 0:
        j = 0
    return j, u - j


@_hot_inline
def history_value_at(hist, i, k, s, s_ref, pi, pf, out, o, derivative=True):
    """x(s) at out[o:o+n] and x'(s) at out[o+n:o+2n] for sub-env i whose last grid point is k
    (x'(s) only if `derivative`).

    The initial function for s < 0; at |s| < tol the side of `s_ref` decides between the past
    (left) and x(0) (right); beyond t_k the last interval's cubic is extended."""
    n = _dim(pi, D_N)
    M = _dim(pi, D_M)
    sc = _fseg(pi, FS_SCAL)
    dt, tol = pf[sc], pf[sc + 1]
    if s < -tol or (s <= tol and s_ref < 0.0):
        W = _dim(pi, D_PASTW)
        if W > 0:
            _recorded_past_value(hist, i, min(s, 0.0), W, M, dt, pf[sc + 4], n, out, o, derivative)
        else:
            _past_value(min(s, 0.0), pi, pf, out, o)
        return
    if s < 0.0:
        s = 0.0
    if k == 0:
        for l in range(n):
            x0 = hist[0, i, H_X, l]
            d0 = hist[0, i, H_XDR, l]
            out[o + l] = x0 + s * d0
            out[o + n + l] = d0
        return
    j, tau = _hermite_interval(k, s, s_ref, pf[sc + 4], pf[sc + 5], M)
    _hermite_value(
        hist, i, j & (M - 1), (j + 1) & (M - 1), tau, dt, pf[sc + 4], n, out, o, derivative
    )


@_jit
def history_value(hist, i, k, s, s_ref, pi, pf, xout, dxout):
    """x(s) and x'(s) into two (n,) arrays (see `history_value_at`)."""
    n = _dim(pi, D_N)
    tmp = np.empty(2 * n)
    history_value_at(hist, i, k, s, s_ref, pi, pf, tmp, 0)
    for l in range(n):
        xout[l] = tmp[l]
        dxout[l] = tmp[n + l]


@_hot
def history_prefix_at(hist, i, k, s, pi, pf, out, o0, o1):
    """P0(s) = int_0^s x at out[o0:] and P1(s) = int_0^s r x(r) dr at out[o1:], exact on the
    Hermite interpolant."""
    n = _dim(pi, D_N)
    M = _dim(pi, D_M)
    sc = _fseg(pi, FS_SCAL)
    dt = pf[sc]
    if s < 0.0:
        W = _dim(pi, D_PASTW)
        if W > 0:
            _recorded_past_prefix(hist, i, s, W, M, dt, pf[sc + 4], n, out, o0, o1)
        else:
            _past_prefix(s, pi, pf, out, o0, o1)
        return
    if k == 0:
        for l in range(n):
            x0 = hist[0, i, H_X, l]
            d0 = hist[0, i, H_XDR, l]
            out[o0 + l] = x0 * s + 0.5 * d0 * s * s
            out[o1 + l] = 0.5 * x0 * s * s + d0 * s * s * s / 3.0
        return
    j, tau = _hermite_interval(k, s, s + 1.0, pf[sc + 4], pf[sc + 5], M)
    _hermite_prefix(hist, i, j & (M - 1), (j + 1) & (M - 1), tau, j * dt, dt, n, out, o0, o1)


@_jit
def history_prefix(hist, i, k, s, pi, pf, p0, p1):
    """P0(s) and P1(s) into two (n,) arrays (see `history_prefix_at`)."""
    n = _dim(pi, D_N)
    tmp = np.empty(2 * n)
    history_prefix_at(hist, i, k, s, pi, pf, tmp, 0, n)
    for l in range(n):
        p0[l] = tmp[l]
        p1[l] = tmp[n + l]


@_hot_inline
def _history_push_inline(hist, i, k, xs, xo, dls, dlo, drs, dro, pi, pf):
    """Store grid point k (time k*dt): x = xs[xo:], left and right derivatives dls[dlo:],
    drs[dro:]; k >= 1 extends the prefix integrals over [t_k-1, t_k] exactly (cubic Hermite)."""
    _history_push_sized(
        hist, i, k, xs, xo, dls, dlo, drs, dro, _dim(pi, D_N), _dim(pi, D_M), pf[_fseg(pi, FS_SCAL)]
    )


@_hot_inline
def _history_push_sized(hist, i, k, xs, xo, dls, dlo, drs, dro, n, M, dt):
    """`_history_push_inline` with the sizes given (n, the ring length M, dt)."""
    b = k & (M - 1)
    if k == 0:
        for l in range(n):
            hist[b, i, H_X, l] = xs[xo + l]
            hist[b, i, H_XDL, l] = dls[dlo + l]
            hist[b, i, H_XDR, l] = drs[dro + l]
            hist[b, i, H_P0, l] = 0.0
            hist[b, i, H_P1, l] = 0.0
        return
    a = (k - 1) & (M - 1)
    ta = (k - 1) * dt
    for l in range(n):
        xa = hist[a, i, H_X, l]
        ma = hist[a, i, H_XDR, l] * dt
        x1 = xs[xo + l]
        mb = dls[dlo + l] * dt
        i0 = dt * (0.5 * xa + ma * _TWELFTH + 0.5 * x1 - mb * _TWELFTH)
        i1 = ta * i0 + dt * dt * (0.15 * xa + ma * _THIRTIETH + 0.35 * x1 - mb * _TWENTIETH)
        hist[b, i, H_P0, l] = hist[a, i, H_P0, l] + i0
        hist[b, i, H_P1, l] = hist[a, i, H_P1, l] + i1
        hist[b, i, H_X, l] = x1
        hist[b, i, H_XDL, l] = dls[dlo + l]
        hist[b, i, H_XDR, l] = drs[dro + l]


@_hot
def history_push_at(hist, i, k, xs, xo, dls, dlo, drs, dro, pi, pf):
    """`_history_push_inline` as a call: callers with reference counting (NRT) pay none for it,
    where an inlined body would count references to its array arguments."""
    _history_push_inline(hist, i, k, xs, xo, dls, dlo, drs, dro, pi, pf)


@_hot
def history_push(hist, i, k, x, dxl, dxr, pi, pf):
    """Store grid point k with value x (n,) and left/right derivatives dxl, dxr (n,)."""
    history_push_at(hist, i, k, x, 0, dxl, 0, dxr, 0, pi, pf)


# --- input u(t) ------------------------------------------------------------------------
# A packed input row (`InputSignal.pack`, `signal_width`) holds, per channel, a constant, sines
# and jumps of a piecewise-constant level; a recorded input adds a sampled part on a uniform
# grid t_k = t0 + k ts (k < count): a cubic Hermite through values and slopes (mode 1), or
# the value held from each sample to the next (mode 2, a zero-order hold), constant beyond its
# ends, with its prefix integrals at the samples so that lookups and integrals are O(1).


@_hot_inline
def _table_offsets(so, p, KS, KJ, KT, m):
    """(start of the sampled part, start of channel m's block) in a packed input row."""
    tb = so + p * (1 + 3 * KS + 2 * KJ)
    return tb, tb + 3 + m * (2 + 4 * KT)


@_hot_inline
def _table_value(sig, cb, KT, s, s_ref, t0, ts, inv_ts, tol_u):
    """(u(s), u'(s)) of the sampled channel whose block starts at sig[cb]; tol_u is the
    tolerance in units of ts."""
    mode = sig[cb]
    count = int(sig[cb + 1])
    v0 = cb + 2
    d0 = v0 + KT
    u = (s - t0) * inv_ts
    if mode == 2.0:
        # zero-order hold, right-continuous: the latest sample at or before s; at a sample
        # closer than tol, the side of s_ref
        idx = int(math.floor(u + tol_u))
        if s_ref < s and u + tol_u - idx < 2.0 * tol_u:
            idx -= 1
        idx = min(max(idx, 0), count - 1)
        return sig[v0 + idx], 0.0
    if count == 1 or u <= 0.0:
        return sig[v0], 0.0
    if u >= count - 1:
        return sig[v0 + count - 1], 0.0
    j = min(int(math.floor(u)), count - 2)
    tau = u - j
    t2 = tau * tau
    t3 = t2 * tau
    xa, xb = sig[v0 + j], sig[v0 + j + 1]
    ma, mb = sig[d0 + j] * ts, sig[d0 + j + 1] * ts
    value = (
        (2 * t3 - 3 * t2 + 1) * xa
        + (t3 - 2 * t2 + tau) * ma
        + (-2 * t3 + 3 * t2) * xb
        + (t3 - t2) * mb
    )
    slope = (
        (6 * t2 - 6 * tau) * (xa - xb) * inv_ts
        + (3 * t2 - 4 * tau + 1) * sig[d0 + j]
        + (3 * t2 - 2 * tau) * sig[d0 + j + 1]
    )
    return value, slope


@_hot_inline
def _table_prefix(sig, cb, KT, s, t0, ts, inv_ts):
    """(int_0^s u, int_0^s r u(r) dr) of the sampled channel whose block starts at sig[cb],
    exact on its interpolant (the prefix integrals at the samples are stored from 0)."""
    mode = sig[cb]
    count = int(sig[cb + 1])
    v0 = cb + 2
    d0 = v0 + KT
    p0 = d0 + KT
    p1 = p0 + KT
    last = t0 + (count - 1) * ts
    if count == 1 or s <= t0:
        c = sig[v0]
        return sig[p0] + c * (s - t0), sig[p1] + 0.5 * c * (s * s - t0 * t0)
    if s >= last:
        c = sig[v0 + count - 1]
        return (
            sig[p0 + count - 1] + c * (s - last),
            sig[p1 + count - 1] + 0.5 * c * (s * s - last * last),
        )
    j = int(math.floor((s - t0) * inv_ts))
    if j > count - 2:
        j = count - 2
    tj = t0 + j * ts
    if mode == 2.0:
        c = sig[v0 + j]
        return sig[p0 + j] + c * (s - tj), sig[p1 + j] + 0.5 * c * (s * s - tj * tj)
    tau = (s - tj) * inv_ts
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    t5 = t4 * tau
    xa, xb = sig[v0 + j], sig[v0 + j + 1]
    ma, mb = sig[d0 + j] * ts, sig[d0 + j + 1] * ts
    # antiderivatives of the Hermite basis on [0, tau], and of tau times the basis
    i0 = ts * (
        (0.5 * t4 - t3 + tau) * xa
        + (0.25 * t4 - 2.0 * t3 / 3.0 + 0.5 * t2) * ma
        + (-0.5 * t4 + t3) * xb
        + (0.25 * t4 - t3 / 3.0) * mb
    )
    i1 = tj * i0 + ts * ts * (
        (0.4 * t5 - 0.75 * t4 + 0.5 * t2) * xa
        + (0.2 * t5 - 0.5 * t4 + t3 / 3.0) * ma
        + (-0.4 * t5 + 0.75 * t4) * xb
        + (0.2 * t5 - 0.25 * t4) * mb
    )
    return sig[p0 + j] + i0, sig[p1 + j] + i1


@_hot_inline
def input_value_at(sig, so, s, s_ref, pi, pf, out, o, derivative=True):
    """u(s) at out[o:o+p] and u'(s) at out[o+p:o+2p] (only if `derivative`) from the packed
    input sig[so:]; at a jump closer than tol, the side of s_ref."""
    p = _dim(pi, D_P)
    KS = _dim(pi, D_KS)
    KJ = _dim(pi, D_KJ)
    KT = _dim(pi, D_KT)
    tol = pf[_fseg(pi, FS_SCAL) + 1]
    if _dim(pi, D_UPAST) == 1 and (s < -tol or (s <= tol and s_ref < 0.0)):
        up0 = _fseg(pi, FS_UPAST)
        for m in range(p):
            out[o + m] = pf[up0 + m]
            out[o + p + m] = 0.0
        return
    amp0 = so + p
    om0 = so + p + p * KS
    ph0 = so + p + 2 * p * KS
    jt0 = so + p + 3 * p * KS
    jv0 = jt0 + p * KJ
    for m in range(p):
        u = sig[so + m]
        du = 0.0
        for c in range(KS):
            a = sig[amp0 + m * KS + c]
            if a != 0.0:
                w = sig[om0 + m * KS + c]
                arg = w * s + sig[ph0 + m * KS + c]
                u += a * math.sin(arg)
                if derivative:
                    du += a * w * math.cos(arg)
        level = 0.0
        for c in range(KJ):
            tj = sig[jt0 + m * KJ + c]
            if tj < s - tol or (tj <= s + tol and s_ref > tj):
                level = sig[jv0 + m * KJ + c]
            else:
                break
        if KT > 0:
            tb, cb = _table_offsets(so, p, KS, KJ, KT, m)
            if sig[cb] != 0.0:
                ts, inv_ts = sig[tb + 1], sig[tb + 2]
                tv, td = _table_value(sig, cb, KT, s, s_ref, sig[tb], ts, inv_ts, tol * inv_ts)
                u += tv
                du += td
        out[o + m] = u + level
        if derivative:
            out[o + p + m] = du


@_jit
def input_value(sig, s, s_ref, pi, pf, uout, duout):
    """u(s) and u'(s) into two (p,) arrays (see `input_value_at`)."""
    p = _dim(pi, D_P)
    tmp = np.empty(2 * p)
    input_value_at(sig, 0, s, s_ref, pi, pf, tmp, 0)
    for m in range(p):
        uout[m] = tmp[m]
        duout[m] = tmp[p + m]


@_hot
def input_prefix_at(sig, so, s, pi, pf, out, o0, o1):
    """U0(s) = int_0^s u at out[o0:] and U1(s) = int_0^s r u(r) dr at out[o1:], closed form."""
    p = _dim(pi, D_P)
    KS = _dim(pi, D_KS)
    KJ = _dim(pi, D_KJ)
    KT = _dim(pi, D_KT)
    has_past = _dim(pi, D_UPAST) == 1
    amp0 = so + p
    om0 = so + p + p * KS
    ph0 = so + p + 2 * p * KS
    jt0 = so + p + 3 * p * KS
    jv0 = jt0 + p * KJ
    for m in range(p):
        if has_past and s < 0.0:
            c = pf[_fseg(pi, FS_UPAST) + m]
            out[o0 + m] = c * s
            out[o1 + m] = 0.5 * c * s * s
            continue
        c = sig[so + m]
        i0 = c * s
        i1 = 0.5 * c * s * s
        for q in range(KS):
            a = sig[amp0 + m * KS + q]
            if a == 0.0:
                continue
            w = sig[om0 + m * KS + q]
            ph = sig[ph0 + m * KS + q]
            ws = w * s
            if abs(ws) < 0.05:
                # slow sines: the Taylor series of sin(w r + ph) integrated term by term,
                # int_0^s r^j sin(w r + ph) dr = sum_e w^e sin(ph + e pi/2) s^(e+j+1) / (e! (e+j+1))
                term = 1.0  # (w s)^e / e!
                for e in range(10):
                    se = math.sin(ph + 0.5 * math.pi * e)
                    i0 += a * se * term * s / (e + 1)
                    i1 += a * se * term * s * s / (e + 2)
                    term *= ws / (e + 1)
            else:
                # int_0^s sin(w r + ph) dr and int_0^s r sin(w r + ph) dr
                half = 0.5 * ws
                i0 += a * 2.0 * math.sin(half) * math.sin(half + ph) / w
                i1 += a * (
                    (-s * math.cos(ws + ph)) / w
                    + 2.0 * math.sin(half) * math.cos(half + ph) / (w * w)
                )
        prev = 0.0
        lo = -math.inf if not has_past else 0.0
        for q in range(KJ):
            tj = sig[jt0 + m * KJ + q]
            if tj == math.inf:
                break
            v = sig[jv0 + m * KJ + q]
            dv = v - prev
            prev = v
            tq = max(tj, lo)
            # int_0^s H(r - tq) dr = max(s - tq, 0) - max(-tq, 0)
            i0 += dv * (max(s - tq, 0.0) - max(-tq, 0.0))
            g_s = 0.5 * (s * s - tq * tq) if s > tq else 0.0
            g_0 = -0.5 * tq * tq if 0.0 > tq else 0.0
            i1 += dv * (g_s - g_0)
        if KT > 0:
            tb, cb = _table_offsets(so, p, KS, KJ, KT, m)
            if sig[cb] != 0.0:
                q0, q1 = _table_prefix(sig, cb, KT, s, sig[tb], sig[tb + 1], sig[tb + 2])
                i0 += q0
                i1 += q1
        out[o0 + m] = i0
        out[o1 + m] = i1


@_jit
def input_prefix(sig, s, pi, pf, p0, p1):
    """U0(s) and U1(s) into two (p,) arrays (see `input_prefix_at`)."""
    p = _dim(pi, D_P)
    tmp = np.empty(2 * p)
    input_prefix_at(sig, 0, s, pi, pf, tmp, 0, p)
    for m in range(p):
        p0[m] = tmp[m]
        p1[m] = tmp[p + m]


# --- the right-hand side ---------------------------------------------------------------
@_hot_inline
def term_segments(pi):
    """Offsets of the discrete terms' segments in `pi` and `pf`: (delay param index, numeric
    delay, entry offsets, entry column, entry is B, entry param index, entry coefficient)."""
    return (
        _iseg(pi, IS_TDIDX),
        _fseg(pi, FS_TDVAL),
        _iseg(pi, IS_EOFF),
        _iseg(pi, IS_ECOL),
        _iseg(pi, IS_EISB),
        _iseg(pi, IS_EIDX),
        _fseg(pi, FS_EC),
    )


@_hot_inline
def forcing_factor(t, pi, pf):
    """sin(omega t + phase): W(t) = amplitude * this (Remark 1); call when the scenario has a
    forcing."""
    fw0 = _fseg(pi, FS_FW)
    return math.sin(pf[fw0] * t + pf[fw0 + 1])


@_hot_inline
def add_forcing(t, pi, pf, f, fo):
    """f[fo:fo+n] += W(t), the known forcing (Remark 1), when the scenario has one."""
    if _dim(pi, D_FORC) == 1:
        n = _dim(pi, D_N)
        fa0 = _fseg(pi, FS_FAMP)
        sw = forcing_factor(t, pi, pf)
        for j in range(n):
            f[fo + j] += pf[fa0 + j] * sw


@_hot
def rhs_scratch(n, p, K):
    """Floats of scratch `plant_rhs` needs after its offset (K: largest kernel breakpoints)."""
    w = n + p
    return 2 * w + 5 * w + max(K, 2) * w


@_hot
def plant_rhs(
    t,
    xs,
    xo,
    hist,
    i,
    k,
    sig,
    so,
    pi,
    pf,
    pv,
    pvo,
    th,
    tho,
    use_theta,
    srefs,
    sro,
    f,
    fo,
    jac,
    want_jac,
    work,
    wo,
):
    """f[fo:fo+n] = right-hand side at time t and stage state xs[xo:xo+n];
    jac = d f / d theta (n, U) when want_jac.

    pv[pvo:] are the parameter values at t (from `param_values_at`, theta substituted when
    use_theta); srefs[sro:] the midpoint delayed time of each (term, row), deciding sides at
    discontinuities; work[wo:] scratch of `rhs_scratch` floats."""
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    T = _dim(pi, D_T)
    Q = _dim(pi, D_Q)
    U = _dim(pi, D_U)
    for j in range(n):
        f[fo + j] = 0.0
    if want_jac:
        for j in range(n):
            for c in range(U):
                jac[j, c] = 0.0
    xd = wo  # x(t - d) at work[xd:xd+n], x'(t - d) at work[xd+n:xd+2n]
    ud = wo + 2 * n  # u(t - d), u'(t - d)
    tdidx0, tdval0, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    p2c0 = _iseg(pi, IS_P2COL)
    for j in range(n):
        acc = f[fo + j]  # kept in a register: f, pv and work may be one array
        for term in range(T):
            r = term * n + j
            e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
            if e_lo == e_hi:
                continue
            didx = pi[tdidx0 + r]
            d = pv[pvo + didx] if didx >= 0 else pf[tdval0 + r]
            s = t - d
            need_dy = want_jac and didx >= 0  # x'(t - d), u'(t - d) only for d f / d h
            if d <= 0.0 and didx < 0:
                for l in range(n):
                    work[xd + l] = xs[xo + l]
                    work[xd + n + l] = 0.0
            else:
                history_value_at(hist, i, k, s, srefs[sro + r], pi, pf, work, xd, need_dy)
                if d <= 0.0:
                    for l in range(n):
                        work[xd + l] = xs[xo + l]
            if p > 0:
                input_value_at(sig, so, s, srefs[sro + r], pi, pf, work, ud, need_dy)
            g = 0.0
            for e in range(e_lo, e_hi):
                col = pi[ecol0 + e]
                idx = pi[eidx0 + e]
                c = pf[ec0 + e]
                val = c * pv[pvo + idx] if idx >= 0 else c
                if pi[eisb0 + e] == 1:
                    y = work[ud + col]
                    if need_dy:
                        g += val * work[ud + p + col]
                else:
                    y = work[xd + col]
                    if need_dy:
                        g += val * work[xd + n + col]
                acc += val * y
                if want_jac and idx >= 0:
                    colp = pi[p2c0 + idx]
                    if colp >= 0:
                        jac[j, colp] += c * y
            if need_dy:
                cold = pi[p2c0 + didx]
                if cold >= 0:
                    # (35): d f / d h = -g, g = A x'(t - h) + B u'(t - h)
                    jac[j, cold] -= g
        f[fo + j] = acc
    if Q > 0:
        _kernels_rhs(
            t,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            pv,
            pvo,
            th,
            tho,
            use_theta,
            f,
            fo,
            jac,
            want_jac,
            work,
            wo + 2 * (n + p),
        )
    add_forcing(t, pi, pf, f, fo)


@_hot_inline
def _affine_apply(work, fo, A, ao, n, xo, out):
    """work[out:out+n] = F + A0 work[xo:xo+n]: F at work[fo:], A0 (n, n) row-major at A[ao:]
    (a sub-env's own, or shared by a group in G)."""
    for j in range(n):
        acc = work[fo + j]
        for l in range(n):
            acc += A[ao + j * n + l] * work[xo + l]
        work[out + j] = acc


@_hot
def _kernels_rhs(
    t, hist, i, k, sig, so, pi, pf, pv, pvo, th, tho, use_theta, f, fo, jac, want_jac, work, wo
):
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    Q = _dim(pi, D_Q)
    w = n + p
    lo0 = _fseg(pi, FS_KLO)
    hi0 = _fseg(pi, FS_KHI)
    kwoff0 = _iseg(pi, IS_KWOFF)
    kxi0 = _fseg(pi, FS_KW_XI)
    kv0 = _fseg(pi, FS_KW_V)
    kgrid0 = _iseg(pi, IS_KGRID)
    kth0 = _iseg(pi, IS_KTHETA)
    koff0 = _iseg(pi, IS_KOFF)
    kcol0 = _iseg(pi, IS_KCOL)
    kisb0 = _iseg(pi, IS_KISB)
    kidx0 = _iseg(pi, IS_KIDX)
    kc0 = _fseg(pi, FS_KC)
    p2c0 = _iseg(pi, IS_P2COL)
    y_int = wo  # int w(xi) y(t - xi) dxi, y = (x, u): w floats
    pa = wo + w  # P0 then P1 (x then u) at the piece's left breakpoint: 2w floats
    pb = wo + 3 * w  # ... at its right breakpoint
    hat = wo + 5 * w  # per grid point g: int phi_g y  (K * w)
    xi_a = 0.0
    w_a = 0.0
    for q in range(Q):
        K = pi[kgrid0 + q]
        grid = K > 0 and use_theta
        if grid:
            L = K
        else:
            L = pi[kwoff0 + q + 1] - pi[kwoff0 + q]
        lo, hi = pf[lo0 + q], pf[hi0 + q]
        for c in range(w):
            work[y_int + c] = 0.0
        if K > 0 and want_jac:
            for c in range(K * w):
                work[hat + c] = 0.0
        for b in range(L):
            if grid:
                xi_b = lo + (hi - lo) * b / (K - 1)
                w_b = th[tho + pi[kth0 + q] + b]
            else:
                xi_b = pf[kxi0 + pi[kwoff0 + q] + b]
                w_b = pf[kv0 + pi[kwoff0 + q] + b]
            sb = t - xi_b
            history_prefix_at(hist, i, k, sb, pi, pf, work, pb, pb + w)
            if p > 0:
                input_prefix_at(sig, so, sb, pi, pf, work, pb + n, pb + w + n)
            if b > 0:
                length = xi_b - xi_a
                if length > 0.0:
                    for c in range(w):
                        d0 = work[pa + c] - work[pb + c]  # int over s in [t-xi_b, t-xi_a] of y
                        d1 = work[pa + w + c] - work[pb + w + c]  # ... of s y(s)
                        # xi = t - s; rising hat (xi - xi_a)/length, falling = 1 - rising
                        rise = ((t - xi_a) * d0 - d1) / length
                        fall = d0 - rise
                        work[y_int + c] += w_a * fall + w_b * rise
                        if grid and want_jac:
                            work[hat + (b - 1) * w + c] += fall
                            work[hat + b * w + c] += rise
            for c in range(2 * w):
                work[pa + c] = work[pb + c]
            xi_a = xi_b
            w_a = w_b
        for j in range(n):
            r = q * n + j
            for e in range(pi[koff0 + r], pi[koff0 + r + 1]):
                col = pi[kcol0 + e]
                idx = pi[kidx0 + e]
                c = pf[kc0 + e]
                val = c * pv[pvo + idx] if idx >= 0 else c
                yc = col + n if pi[kisb0 + e] == 1 else col
                f[fo + j] += val * work[y_int + yc]
                if want_jac:
                    if idx >= 0:
                        colp = pi[p2c0 + idx]
                        if colp >= 0:
                            jac[j, colp] += c * work[y_int + yc]
                    if grid:
                        # (59)-(60): d f / d w_g = int phi_g(xi) [A x + B u](t - xi) dxi
                        for g in range(K):
                            jac[j, pi[kth0 + q] + g] += val * work[hat + g * w + yc]


@_hot_inline
def step_s_refs(t_mid, pi, pf, pv, pvo, srefs, sro):
    """srefs[sro + term*n + j] = t_mid - delay_j(t_mid): a step's midpoint delayed times."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    tdidx0 = _iseg(pi, IS_TDIDX)
    tdval0 = _fseg(pi, FS_TDVAL)
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        d = pv[pvo + didx] if didx >= 0 else pf[tdval0 + r]
        srefs[sro + r] = t_mid - d


@_hot
def _needs_two_sided(t, pi, pf, pv, pvo, sig, so):
    """Whether some delayed value may jump at time t (then x'(t-) != x'(t+))."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    p = _dim(pi, D_P)
    KS = _dim(pi, D_KS)
    KJ = _dim(pi, D_KJ)
    tol = pf[_fseg(pi, FS_SCAL) + 1]
    tdidx0 = _iseg(pi, IS_TDIDX)
    tdval0 = _fseg(pi, FS_TDVAL)
    jt0 = so + p + 3 * p * KS
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        d = pv[pvo + didx] if didx >= 0 else pf[tdval0 + r]
        s = t - d
        if abs(s) <= tol:
            return True
        for c in range(p * KJ):
            if abs(sig[jt0 + c] - s) <= tol:
                return True
    return False


def work_size(scenario: Scenario) -> int:
    """Scratch floats `plant_rhs` needs for this scenario (`rhs_scratch`)."""
    longest = 2
    for ker in scenario.kernels:
        longest = max(longest, len(ker.weight_xi))
    for u in scenario.unknowns:
        if u.kind == "kernel":
            longest = max(longest, u.grid)
    n = scenario.states
    # + F and A0 of the affine right-hand side (`_shared_lookups`) ahead of the scratch
    return int(rhs_scratch(n, scenario.inputs, longest)) + n + n * n + 8


@_hot
def _row_layout(n, p, P, T):
    """Offsets in a sub-env's work row: pv, srefs, srefs2, k1..k4, xs, x1, dxl, dxr, f, u, the
    residual's own lookups (`_own_lookup`, 7 + 2n per (term, row)), rhs."""
    pv = 0
    sr = pv + max(P, 1)
    sr2 = sr + max(T * n, 1)
    k1 = sr2 + max(T * n, 1)
    xs = k1 + 4 * n
    x1 = xs + n
    dxl = x1 + n
    dxr = dxl + n
    f = dxr + n
    uo = f + n
    own = uo + 2 * p
    rhs = own + max(T * n, 1) * (7 + 2 * n)
    return pv, sr, sr2, k1, xs, x1, dxl, dxr, f, uo, own, rhs


def work_row_size(scenario: Scenario) -> int:
    """Length of a sub-env's work row for `reset_envs` and `step_envs`."""
    n, p, T = scenario.states, scenario.inputs, len(scenario.terms)
    rhs = _row_layout(n, p, len(scenario.params), T)[-1]
    return int(rhs) + work_size(scenario)


# --- reset and step ----------------------------------------------------------------------
@_hot_inline
def truth_values(pi, pf, pv, pvo, dst, do):
    """dst[do:do+U] = the truth of each action column: its parameter's value in pv[pvo:] (the
    values at the time of interest), or the true kernel weight at its grid point."""
    U = _dim(pi, D_U)
    ck0 = _iseg(pi, IS_COLKIND)
    cr0 = _iseg(pi, IS_COLREF)
    kth0 = _iseg(pi, IS_KTHETA)
    kgrid0 = _iseg(pi, IS_KGRID)
    lo0 = _fseg(pi, FS_KLO)
    hi0 = _fseg(pi, FS_KHI)
    kwoff0 = _iseg(pi, IS_KWOFF)
    kxi0 = _fseg(pi, FS_KW_XI)
    kv0 = _fseg(pi, FS_KW_V)
    for c in range(U):
        if pi[ck0 + c] == 0:
            dst[do + c] = pv[pvo + pi[cr0 + c]]
        else:
            q = pi[cr0 + c]
            K = pi[kgrid0 + q]
            g = c - pi[kth0 + q]
            xi = pf[lo0 + q] + (pf[hi0 + q] - pf[lo0 + q]) * g / (K - 1)
            a, bb = pi[kwoff0 + q], pi[kwoff0 + q + 1]
            if xi <= pf[kxi0 + a]:
                val = pf[kv0 + a]
            elif xi >= pf[kxi0 + bb - 1]:
                val = pf[kv0 + bb - 1]
            else:
                m = a
                while pf[kxi0 + m + 1] < xi:
                    m += 1
                wgt = (xi - pf[kxi0 + m]) / (pf[kxi0 + m + 1] - pf[kxi0 + m])
                val = (1.0 - wgt) * pf[kv0 + m] + wgt * pf[kv0 + m + 1]
            dst[do + c] = val


@_hot_inline
def _observe_constants(pi, pf):
    """What `_observe` reads of the scenario, read once per batch: (n, p, U, has forcing,
    forcing amplitudes' offset, dt, noise std, divergence bound, ring length)."""
    sc = _fseg(pi, FS_SCAL)
    return (
        _dim(pi, D_N),
        _dim(pi, D_P),
        _dim(pi, D_U),
        _dim(pi, D_FORC) == 1,
        _fseg(pi, FS_FAMP),
        pf[sc],
        pf[sc + 2],
        pf[sc + 3],
        _dim(pi, D_M),
    )


@_hot_inline
def _observe(i, k, hist, sig, so, pi, pf, noise, no, out, work, uo, sw, truth, to, oc):
    """Fill out[i] with the observation at grid point k, the truth (truth[to:to+U]) and the
    divergence flag, with no residual yet (NaN; error NaN, reward 0: `_observe_residual`
    fills them in); noise[no:no+2n] is this step's standard noise, sw the forcing factor
    sin(omega t + phase) at t_k, work[uo:uo+2p] scratch for the input; oc is
    `_observe_constants`."""
    n, p, U, forcing, fa0, dt, noise_std, bound, M = oc
    t = k * dt
    b = k & (M - 1)
    out[i, 0] = t
    o = 1
    for l in range(n):
        out[i, o + l] = hist[b, i, H_X, l] + noise_std * noise[no + l]
        out[i, o + n + l] = hist[b, i, H_XDR, l] + noise_std * noise[no + n + l]
    o += 2 * n
    if p > 0:
        input_value_at(sig, so, t, t + 1.0, pi, pf, work, uo)
        for m in range(p):
            out[i, o + m] = work[uo + m]
            out[i, o + p + m] = work[uo + p + m]
    o += 2 * p
    if forcing:
        for l in range(n):
            out[i, o + l] = pf[fa0 + l] * sw
    else:
        for l in range(n):
            out[i, o + l] = 0.0
    o += n
    for c in range(U):
        out[i, o + c] = truth[to + c]
    o += U
    for l in range(n):
        out[i, o + l] = math.nan
    o += n
    for c in range(U):
        out[i, o + c] = math.nan
    o += U
    out[i, o] = 0.0
    diverged = 0.0
    for l in range(n):
        v = hist[b, i, H_X, l]
        if not (abs(v) <= bound):
            diverged = 1.0
    out[i, o + 1] = diverged
    out[i, o + 2] = 0.0
    out[i, o + 3] = -1.0


@_hot_inline
def _residual_entries(pi, pf, G, GI, go, gio):
    """The residual's model entries as a flat list (inputless scenarios without kernels): per
    entry (row j, column, kind, (term, row) r, action column of its coefficient or -1) in GI,
    (value with the true parameters, coefficient) in G; kind 0: delayed state at a delay
    every sub-env shares (the lookups of slot go, gio), 1: the state itself (A0), 2: at a
    delay of the sub-env's own (`_own_lookup`)."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    resf, resi = _residual_entry_offsets(pi)
    val_o = _slot_offsets(n, max(T * n, 1), max(_dim(pi, D_E), 1), go, gio)[4]
    mode_o = gio
    tdidx0, _, eoff0, ecol0, _, eidx0, ec0 = term_segments(pi)
    p2c0 = _iseg(pi, IS_P2COL)
    count = 0
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        own = didx >= 0 and pi[p2c0 + didx] >= 0
        kind = 2 if own else (1 if GI[mode_o + r] == _L_NOW else 0)
        for e in range(pi[eoff0 + r], pi[eoff0 + r + 1]):
            idx = pi[eidx0 + e]
            q = resi + 1 + 5 * count
            GI[q] = r % n
            GI[q + 1] = pi[ecol0 + e]
            GI[q + 2] = kind
            GI[q + 3] = r
            GI[q + 4] = pi[p2c0 + idx] if idx >= 0 else -1
            G[resf + 2 * count] = G[val_o + e]
            G[resf + 2 * count + 1] = pf[ec0 + e]
            count += 1
    GI[resi] = count


@_hot_inline
def _env_residual_entries(i, hist, pi, pf, th, tho, work, fo, ao, owno, G, GI, rc):
    """F at work[fo:] and A0 at work[ao:] of the residual for sub-env i from the flat entry
    list (`_residual_entries`): the sum `_env_residual_rhs` computes, in the same order; rc
    is `_residual_constants`."""
    n = rc[0]
    (sx_o, w_o, past_o, sw_o, mode_o, a_o, b_o, resf, resi, forcing, fa0) = rc[17:]
    span = 7 + 2 * n
    for j in range(n):
        work[fo + j] = 0.0
        for l in range(n):
            work[ao + j * n + l] = 0.0
    for q in range(GI[resi]):
        qi = resi + 1 + 5 * q
        j = GI[qi]
        col = GI[qi + 1]
        kind = GI[qi + 2]
        r = GI[qi + 3]
        pc = GI[qi + 4]
        val = G[resf + 2 * q] if pc < 0 else G[resf + 2 * q + 1] * th[tho + pc]
        if kind == 0:
            w = w_o + 4 * r
            work[fo + j] += val * _shared_delayed(
                hist,
                i,
                col,
                GI[mode_o + r],
                GI[a_o + r],
                GI[b_o + r],
                G[w],
                G[w + 1],
                G[w + 2],
                G[w + 3],
                G,
                past_o + 2 * n * r,
                sx_o + r,
            )
        elif kind == 1:
            work[ao + j * n + col] += val
        else:
            o = owno + r * span
            mode = int(work[o])
            if mode == _L_NOW:
                work[ao + j * n + col] += val
            else:
                work[fo + j] += val * _shared_delayed(
                    hist,
                    i,
                    col,
                    mode,
                    int(work[o + 1]),
                    int(work[o + 2]),
                    work[o + 3],
                    work[o + 4],
                    work[o + 5],
                    work[o + 6],
                    work,
                    o + 7,
                    o + 3,
                )
    if forcing:
        sw = G[sw_o]
        for j in range(n):
            work[fo + j] += pf[fa0 + j] * sw


@_hot_inline
def _residual_constants(pi, pf, go, gio):
    """What `_observe_residual` and `_env_residual_entries` read of the scenario and of the
    shared layout (slot go, gio), read once per batch."""
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    U = _dim(pi, D_U)
    P = _dim(pi, D_P_)
    T = _dim(pi, D_T)
    pvr, _, _, _, xsr, _, _, _, fr, _, ownr, rhsr = _row_layout(n, p, P, T)
    sc = _fseg(pi, FS_SCAL)
    (s_o, sx_o, w_o, past_o, _, _, sw_o, mode_o, a_o, b_o, _, _, _) = _slot_offsets(
        n, max(T * n, 1), max(_dim(pi, D_E), 1), go, gio
    )
    resf, resi = _residual_entry_offsets(pi)
    truth0 = 1 + 3 * n + 2 * p
    return (
        n,
        p,
        U,
        P,
        p == 0 and _dim(pi, D_Q) == 0,
        _dim(pi, D_M),
        pf[sc],
        pf[sc + 6],
        _fseg(pi, FS_INV_RANGE),
        pvr,
        xsr,
        fr,
        ownr,
        rhsr,
        truth0,
        truth0 + U,
        truth0 + U + n,
        sx_o,
        w_o,
        past_o,
        sw_o,
        mode_o,
        a_o,
        b_o,
        resf,
        resi,
        _dim(pi, D_FORC) == 1,
        _fseg(pi, FS_FAMP),
    )


@_hot_inline
def _observe_residual(
    i, k, hist, sig, so, pi, pf, out, th, tho, work, base, jac0, pv, pvs, GI, go, gio, rc
):
    """The diagnostics in out[i] of the estimate th[tho:tho+U] held over the last step: the
    residual at grid point k, the error and the reward (after `_observe`).

    pv[pvs:pvs+P] are the true parameter values at t_k (`param_values_at`), copied into the
    row's pv slot and th substituted in them (with an input or kernels; otherwise the flat
    entry list of `_residual_entries` is used). pv is also the G of the lookups shared at t_k
    (slot go, gio of `_shared_lookups`, s_ref = t + 1); rc is `_residual_constants`."""
    (
        n,
        p,
        U,
        P,
        flat,
        M,
        dt,
        dt_per_u,
        inv_range0,
        pvo,
        xso,
        fo,
        owno,
        rhso,
        truth0,
        res0,
        err0,
    ) = rc[:17]
    pvo += base
    xso += base
    fo += base
    rhso += base
    t = k * dt
    b = k & (M - 1)
    # residual: Delta(t, theta) = x'(t) - f(t, x, theta)          (32), Remark 1
    for l in range(n):
        work[xso + l] = hist[b, i, H_X, l]
    if flat:
        _env_residual_entries(
            i, hist, pi, pf, th, tho, work, rhso, rhso + n, base + owno, pv, GI, rc
        )
    else:
        for c in range(P):
            work[pvo + c] = pv[pvs + c]
        substitute_theta(pi, th, tho, work, pvo)
        _env_residual_rhs(
            t,
            i,
            k,
            hist,
            sig,
            so,
            pi,
            pf,
            th,
            tho,
            work,
            pvo,
            rhso,
            rhso + n,
            rhso + n + n * n,
            pv,
            go,
            GI,
            gio,
            jac0,
            base + owno,
        )
    _affine_apply(work, rhso, work, rhso + n, n, xso, fo)
    for l in range(n):
        out[i, res0 + l] = hist[b, i, H_XDR, l] - work[fo + l]
    total = 0.0
    for c in range(U):
        e = abs(th[tho + c] - out[i, truth0 + c])
        out[i, err0 + c] = e
        total += e * pf[inv_range0 + c]
    # reward: minus the normalised absolute error, integrated: the return is -IAE
    out[i, err0 + U] = -dt_per_u * total  # dt / U (0 without unknowns)


@_jit
def reset_envs(mask, hist, kstep, sigs, pi, pf, noise, work_all):
    """Reset the sub-envs where mask is true: grid point 0 holds x0 and x'(0+).

    Returns the (N, width) output rows; rows of other sub-envs are NaN."""
    N = mask.shape[0]
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    U = _dim(pi, D_U)
    T = _dim(pi, D_T)
    P = _dim(pi, D_P_)
    out = np.full((N, output_columns(pi)), np.nan)
    dt = pf[_fseg(pi, FS_SCAL)]
    x0_0 = _fseg(pi, FS_X0)
    pvo, sro, _, _, xso, _, _, _, fo, uo, _, rhso = _row_layout(n, p, P, T)
    theta = np.zeros(max(U, 1))
    jac0 = np.empty((1, 1))
    flat_sigs = sigs.reshape(-1)
    flat_noise = noise.reshape(-1)
    sw = sigs.shape[1]
    nrow = noise.shape[1] * noise.shape[2]
    for i in range(N):
        if not mask[i]:
            continue
        work = work_all[i]
        kstep[i] = 0
        for l in range(n):
            work[xso + l] = pf[x0_0 + l]
            hist[0, i, H_X, l] = pf[x0_0 + l]
            hist[0, i, H_XDR, l] = 0.0
            hist[0, i, H_XDL, l] = 0.0
        param_values_at(0.5 * dt, pi, pf, theta, 0, False, work, pvo)
        step_s_refs(0.5 * dt, pi, pf, work, pvo, work, sro)
        param_values_at(0.0, pi, pf, theta, 0, False, work, pvo)
        plant_rhs(
            0.0,
            work,
            xso,
            hist,
            i,
            0,
            flat_sigs,
            i * sw,
            pi,
            pf,
            work,
            pvo,
            theta,
            0,
            False,
            work,
            sro,
            work,
            fo,
            jac0,
            False,
            work,
            rhso,
        )
        # k = 0 lookups extrapolate with x'(0+); store it before evaluating anything else
        history_push_at(hist, i, 0, work, xso, work, fo, work, fo, pi, pf)
        truth_values(pi, pf, work, pvo, work, rhso)
        forcing = forcing_factor(0.0, pi, pf) if _dim(pi, D_FORC) == 1 else 0.0
        _observe(
            i,
            0,
            hist,
            flat_sigs,
            i * sw,
            pi,
            pf,
            flat_noise,
            i * nrow,
            out,
            work,
            uo,
            forcing,
            work,
            rhso,
            _observe_constants(pi, pf),
        )
    return out


# --- a batch step: what sub-envs at the same grid point share is computed once ----------
# A sub-env's step depends on the scenario's structure, the time and its own history; the
# parameter values, delayed times, Hermite intervals and weights, entry values and A0 depend
# on the grid point k alone (the plant runs on the truths). `_step_batch` groups the sub-envs
# by k (all of them, in lockstep), computes those once per group (`_shared_lookups`) and then
# runs a short loop per sub-env (`_env_rhs`). Every sub-env does the same arithmetic, in the
# same order, whatever its group: a sub-env of a batch equals a single env step for step.

# how x(t - d) is found for a (term, row) of `_shared_lookups`
_L_NONE, _L_NOW, _L_PAST, _L_K0, _L_HERMITE = range(5)

#: groups of distinct grid points per batch step; further sub-envs are stepped one by one
MAX_GROUPS = 4


@_hot_inline
def _slot_offsets(n, Tn, E, go, gio):
    """Offsets of one evaluation time's shared lookups in G (float) and GI (int): delayed
    times s, clamped s (k = 0), Hermite weights (4 per r), past values (2n per r), entry
    values, A0 (n*n), the forcing factor; mode, interval ends a, b, has-input flag per r;
    then the delayed-state entries as a flat list: their values in G, their count and
    (row j, r, column) in GI."""
    s_o = go
    sx_o = s_o + Tn
    w_o = sx_o + Tn
    past_o = w_o + 4 * Tn
    val_o = past_o + 2 * n * Tn
    a0_o = val_o + E
    sw_o = a0_o + n * n
    return (
        s_o,
        sx_o,
        w_o,
        past_o,
        val_o,
        a0_o,
        sw_o,
        gio,
        gio + Tn,
        gio + 2 * Tn,
        gio + 3 * Tn,
        sw_o + 1,
        gio + 4 * Tn,
    )


@_hot
def shared_sizes(pi):
    """(floats, ints) of the shared scratch `_step_batch` needs (`_shared_layout`, then the
    residual's entry list of `_residual_entries`)."""
    resf, resi = _residual_entry_offsets(pi)
    E = max(_dim(pi, D_E), 1)
    return resf + 2 * E, resi + 1 + 5 * E


@_hot_inline
def _residual_entry_offsets(pi):
    """Where `_residual_entries` writes in G and GI: after the shared layout and the groups."""
    layout = _shared_layout(pi)
    return layout[-2], layout[-1] + MAX_GROUPS


@_hot_inline
def _shared_layout(pi):
    """Offsets in G and GI: (n, Tn, E, pv, the midpoint srefs, the observation's srefs
    (t + 1), the slots (float, int) of the midpoint, the end and the observation, the size of
    G (its last U floats the truth at the observation), the groups' grid points in GI)."""
    n = _dim(pi, D_N)
    Tn = max(_dim(pi, D_T) * n, 1)
    E = max(_dim(pi, D_E), 1)
    slot = Tn * (6 + 2 * n) + 2 * E + n * n + 1
    islot = 4 * Tn + 1 + 3 * E
    pvo = 0
    sro = max(_dim(pi, D_P_), 1)
    sro_obs = sro + Tn
    go_mid = sro_obs + Tn
    return (
        n,
        Tn,
        E,
        pvo,
        sro,
        sro_obs,
        go_mid,
        0,
        go_mid + slot,
        islot,
        go_mid + 2 * slot,
        2 * islot,
        go_mid + 3 * slot + max(_dim(pi, D_U), 1),
        3 * islot,
    )


@_hot_inline
def _shared_lookups(t, k, pi, pf, G, pvo, sro, go, GI, gio):
    """The part of the right-hand side at time t that every sub-env at grid point k shares.

    The model (module docstring: (17), (22), (44), the kernels (18)/(21), W(t)) is linear in
    the state, so with the delayed values fixed by t it is affine in the stage state xs:
    f(t, xs) = F + A0 xs, A0 holding the entries of the terms whose delay is zero or less. An
    RK4 step evaluates F and A0 at its midpoint and its end instead of f four times.

    Written into one slot of G and GI (`_slot_offsets`): per (term, row) r the delayed time s, how
    x(s) is found (the stage state, the initial function, k = 0's extrapolation or a Hermite
    interval and its weights, as in `history_value_at`), the entries' values, A0 and the
    forcing factor sin(omega t + phase). G[pvo:] holds pv at t, G[sro:] the srefs."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    M = _dim(pi, D_M)
    sc = _fseg(pi, FS_SCAL)
    dt, tol = pf[sc], pf[sc + 1]
    (s_o, sx_o, w_o, past_o, val_o, a0_o, sw_o, mode_o, a_o, b_o, hasb_o, xval_o, xent_o) = (
        _slot_offsets(n, max(T * n, 1), max(_dim(pi, D_E), 1), go, gio)
    )
    tdidx0, tdval0, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    for c in range(n * n):
        G[a0_o + c] = 0.0
    count = 0
    for r in range(T * n):
        e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
        if e_lo == e_hi:
            GI[mode_o + r] = _L_NONE
            continue
        j = r % n
        didx = pi[tdidx0 + r]
        d = G[pvo + didx] if didx >= 0 else pf[tdval0 + r]
        s = t - d
        s_ref = G[sro + r]
        G[s_o + r] = s
        now = d <= 0.0  # x(t - d) is the stage state itself: its entries go into A0
        has_input = 0
        for e in range(e_lo, e_hi):
            idx = pi[eidx0 + e]
            c = pf[ec0 + e]
            val = c * G[pvo + idx] if idx >= 0 else c
            G[val_o + e] = val
            if pi[eisb0 + e] == 1:
                has_input = 1
            elif now:
                G[a0_o + j * n + pi[ecol0 + e]] += val
        GI[hasb_o + r] = has_input
        if now:
            GI[mode_o + r] = _L_NOW
        elif s < -tol or (s <= tol and s_ref < 0.0):
            GI[mode_o + r] = _L_PAST
            _past_value(min(s, 0.0), pi, pf, G, past_o + 2 * n * r)
        else:
            sx = max(s, 0.0)
            G[sx_o + r] = sx
            if k == 0:
                GI[mode_o + r] = _L_K0
            else:
                GI[mode_o + r] = _L_HERMITE
                jj, tau = _hermite_interval(k, sx, s_ref, pf[sc + 4], pf[sc + 5], M)
                GI[a_o + r] = jj & (M - 1)
                GI[b_o + r] = (jj + 1) & (M - 1)
                t2 = tau * tau
                t3 = t2 * tau
                G[w_o + 4 * r] = 2 * t3 - 3 * t2 + 1
                G[w_o + 4 * r + 1] = (t3 - 2 * t2 + tau) * dt
                G[w_o + 4 * r + 2] = -2 * t3 + 3 * t2
                G[w_o + 4 * r + 3] = (t3 - t2) * dt
        if not now:
            for e in range(e_lo, e_hi):
                if pi[eisb0 + e] == 0:
                    GI[xent_o + 1 + 3 * count] = j
                    GI[xent_o + 2 + 3 * count] = r
                    GI[xent_o + 3 + 3 * count] = pi[ecol0 + e]
                    G[xval_o + count] = G[val_o + e]
                    count += 1
    GI[xent_o] = count
    if _dim(pi, D_FORC) == 1:
        G[sw_o] = forcing_factor(t, pi, pf)


@_hot_inline
def _shared_delayed(hist, i, col, mode, a, b, h00, h10, h01, h11, G, past, sx):
    """Component col of x(s) for sub-env i from shared lookups (`_shared_lookups`): the
    Hermite interpolant on [t_a, t_b], the initial function (G[past:]) or k = 0's
    extrapolation with the clamped s = G[sx] (as `history_value_at`)."""
    if mode == _L_HERMITE:
        return (
            h00 * hist[a, i, H_X, col]
            + h10 * hist[a, i, H_XDR, col]
            + h01 * hist[b, i, H_X, col]
            + h11 * hist[b, i, H_XDL, col]
        )
    if mode == _L_PAST:
        return G[past + col]
    return hist[0, i, H_X, col] + G[sx] * hist[0, i, H_XDR, col]


@_hot_inline
def _rhs_constants(pi, go, gio):
    """What `_env_rhs` reads of the scenario and of the slot go, gio, read once per phase."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    return (
        n,
        _dim(pi, D_P),
        T,
        _dim(pi, D_Q) > 0,
        _dim(pi, D_FORC) == 1,
        _fseg(pi, FS_FAMP),
        _iseg(pi, IS_EOFF),
        _iseg(pi, IS_ECOL),
        _iseg(pi, IS_EISB),
    ) + _slot_offsets(n, max(T * n, 1), max(_dim(pi, D_E), 1), go, gio)


@_hot_inline
def _env_rhs(t, i, k, hist, sig, so, pi, pf, G, sro, GI, work, fo, wo, jac0, pvo, ec):
    """F = work[fo:fo+n] of the affine right-hand side at time t for sub-env i at grid point
    k, from the shared lookups of that time (`_shared_lookups`): the sum of the model's terms
    over its own history and input, in the order `plant_rhs` sums them (A0 is shared); ec
    is `_rhs_constants` of the slot."""
    (
        n,
        p,
        T,
        kernels,
        forcing,
        fa0,
        eoff0,
        ecol0,
        eisb0,
        s_o,
        sx_o,
        w_o,
        past_o,
        val_o,
        a0_o,
        sw_o,
        mode_o,
        a_o,
        b_o,
        hasb_o,
        xval_o,
        xent_o,
    ) = ec
    ud = wo + 2 * n
    for j in range(n):
        if p == 0:  # no input: the flat list of delayed-state entries
            break
        acc = 0.0
        for term in range(T):
            r = term * n + j
            mode = GI[mode_o + r]
            if mode == _L_NONE:
                continue
            if p > 0 and GI[hasb_o + r] == 1:
                input_value_at(sig, so, G[s_o + r], G[sro + r], pi, pf, work, ud, False)
            a = GI[a_o + r]
            b = GI[b_o + r]
            h00 = G[w_o + 4 * r]
            h10 = G[w_o + 4 * r + 1]
            h01 = G[w_o + 4 * r + 2]
            h11 = G[w_o + 4 * r + 3]
            for e in range(pi[eoff0 + r], pi[eoff0 + r + 1]):
                col = pi[ecol0 + e]
                val = G[val_o + e]
                if pi[eisb0 + e] == 1:
                    acc += val * work[ud + col]
                elif mode != _L_NOW:
                    acc += val * _shared_delayed(
                        hist,
                        i,
                        col,
                        mode,
                        a,
                        b,
                        h00,
                        h10,
                        h01,
                        h11,
                        G,
                        past_o + 2 * n * r,
                        sx_o + r,
                    )
        work[fo + j] = acc
    if p == 0:
        for j in range(n):
            work[fo + j] = 0.0
        for q in range(GI[xent_o]):
            j = GI[xent_o + 1 + 3 * q]
            r = GI[xent_o + 2 + 3 * q]
            col = GI[xent_o + 3 + 3 * q]
            w = w_o + 4 * r
            work[fo + j] += G[xval_o + q] * _shared_delayed(
                hist,
                i,
                col,
                GI[mode_o + r],
                GI[a_o + r],
                GI[b_o + r],
                G[w],
                G[w + 1],
                G[w + 2],
                G[w + 3],
                G,
                past_o + 2 * n * r,
                sx_o + r,
            )
    if kernels:
        _kernels_rhs(
            t,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            G,
            pvo,
            G,
            0,
            False,
            work,
            fo,
            jac0,
            False,
            work,
            wo + 2 * (n + p),
        )
    if forcing:
        sw = G[sw_o]
        for j in range(n):
            work[fo + j] += pf[fa0 + j] * sw


@_hot_inline
def _own_lookup(t, k, d, pi, pf, work, o, lc):
    """How sub-env x(t - d) is found, for a delay d of its own (an estimate), right limits
    (s_ref = t + 1): work[o] the mode (`_shared_lookups`' modes), work[o+1:o+3] the Hermite
    interval's ring slots, work[o+3:o+7] its weights (work[o+3] the clamped s at k = 0),
    work[o+7:o+7+2n] the initial function's values; as `history_value_at` decides. lc:
    (M, dt, tol, 1/dt, tol/dt) of the scenario."""
    M, dt, tol, inv_dt, tol_u = lc
    s = t - d
    s_ref = t + 1.0
    if d <= 0.0:
        work[o] = _L_NOW
    elif s < -tol or (s <= tol and s_ref < 0.0):
        work[o] = _L_PAST
        _past_value(min(s, 0.0), pi, pf, work, o + 7)
    else:
        sx = max(s, 0.0)
        if k == 0:
            work[o] = _L_K0
            work[o + 3] = sx
        else:
            work[o] = _L_HERMITE
            jj, tau = _hermite_interval(k, sx, s_ref, inv_dt, tol_u, M)
            work[o + 1] = jj & (M - 1)
            work[o + 2] = (jj + 1) & (M - 1)
            t2 = tau * tau
            t3 = t2 * tau
            work[o + 3] = 2 * t3 - 3 * t2 + 1
            work[o + 4] = (t3 - 2 * t2 + tau) * dt
            work[o + 5] = -2 * t3 + 3 * t2
            work[o + 6] = (t3 - t2) * dt


@_hot_inline
def _env_residual_rhs(
    t, i, k, hist, sig, so, pi, pf, th, tho, work, pvo, fo, ao, wo, G, go, GI, gio, jac0, owno
):
    """f(t, x, theta) = F + A0 x of the residual for sub-env i at grid point k, right limits:
    F at work[fo:], A0 at work[ao:] (row-major), pv with theta substituted at work[pvo:].

    The model's sum as in `_env_rhs`; a (term, row) r whose delay is estimated takes its
    lookup from work[owno + r * (7 + 2n):] (`_own_lookup`), the others the lookups shared at
    t with s_ref = t + 1 (`_shared_lookups` slot at go, gio)."""
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    T = _dim(pi, D_T)
    (s_o, sx_o, w_o, past_o, _, _, sw_o, mode_o, a_o, b_o, _, _, _) = _slot_offsets(
        n, max(T * n, 1), max(_dim(pi, D_E), 1), go, gio
    )
    tdidx0, _, eoff0, ecol0, eisb0, eidx0, ec0 = term_segments(pi)
    p2c0 = _iseg(pi, IS_P2COL)
    ud = wo + 2 * n
    span = 7 + 2 * n
    for j in range(n):
        for l in range(n):
            work[ao + j * n + l] = 0.0
        acc = 0.0  # F_j, kept in a register (work is one array: stores would alias loads)
        for term in range(T):
            r = term * n + j
            e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
            if e_lo == e_hi:
                continue
            didx = pi[tdidx0 + r]
            if didx >= 0 and pi[p2c0 + didx] >= 0:  # an estimated delay: this sub-env's own
                o = owno + r * span
                s = t - work[pvo + didx]
                mode = int(work[o])
                a = int(work[o + 1])
                b = int(work[o + 2])
                h00, h10, h01, h11 = work[o + 3], work[o + 4], work[o + 5], work[o + 6]
                lookups, past, sx = work, o + 7, o + 3
            else:
                s = G[s_o + r]
                mode = GI[mode_o + r]
                a = GI[a_o + r]
                b = GI[b_o + r]
                h00 = G[w_o + 4 * r]
                h10 = G[w_o + 4 * r + 1]
                h01 = G[w_o + 4 * r + 2]
                h11 = G[w_o + 4 * r + 3]
                lookups, past, sx = G, past_o + 2 * n * r, sx_o + r
            if p > 0:
                input_value_at(sig, so, s, t + 1.0, pi, pf, work, ud, False)
            for e in range(e_lo, e_hi):
                col = pi[ecol0 + e]
                idx = pi[eidx0 + e]
                c = pf[ec0 + e]
                val = c * work[pvo + idx] if idx >= 0 else c
                if pi[eisb0 + e] == 1:
                    acc += val * work[ud + col]
                elif mode == _L_NOW:
                    work[ao + j * n + col] += val
                else:
                    acc += val * _shared_delayed(
                        hist, i, col, mode, a, b, h00, h10, h01, h11, lookups, past, sx
                    )
        work[fo + j] = acc
    if _dim(pi, D_Q) > 0:
        _kernels_rhs(
            t,
            hist,
            i,
            k,
            sig,
            so,
            pi,
            pf,
            work,
            pvo,
            th,
            tho,
            True,
            work,
            fo,
            jac0,
            False,
            work,
            wo + 2 * (n + p),
        )
    if _dim(pi, D_FORC) == 1:
        fa0 = _fseg(pi, FS_FAMP)
        sw = G[sw_o]
        for j in range(n):
            work[fo + j] += pf[fa0 + j] * sw


@_hot_inline
def _group_offsets(pi, pf, k):
    """What the phases of `_step_group` share: sizes, offsets in G, GI and a work row, the
    step's start time and ring slot."""
    (n, Tn, E, pvo, sro, sro_obs, go_mid, gio_mid, go_end, gio_end, go_obs, gio_obs, _, _) = (
        _shared_layout(pi)
    )
    p = _dim(pi, D_P)
    P = _dim(pi, D_P_)
    M = _dim(pi, D_M)
    dt = pf[_fseg(pi, FS_SCAL)]
    pvr, _, sr2r, k1r, xsr, x1r, dxlr, dxrr, _, _, ownr, rhsr = _row_layout(n, p, P, _dim(pi, D_T))
    return (
        n,
        p,
        dt,
        k * dt,
        k & (M - 1),
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        _slot_offsets(n, Tn, E, go_mid, gio_mid)[5],
        _slot_offsets(n, Tn, E, go_end, gio_end)[5],
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        rhsr + n + n * n,
        ownr,
    )


@_hot
def _group_midpoint(
    lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI
):
    """Phase 1 of `_step_group`: pv and the delayed times deciding sides (s_ref) at the
    midpoint, the lookups there, RK4's k1, k2 and k3."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    param_values_at(tn + 0.5 * dt, pi, pf, theta, 0, False, G, pvo)
    step_s_refs(tn + 0.5 * dt, pi, pf, G, pvo, G, sro)
    if method == 0:
        _shared_lookups(tn + 0.5 * dt, k, pi, pf, G, pvo, sro, go_mid, GI, gio_mid)
    ec = _rhs_constants(pi, go_mid, gio_mid)
    for i in range(lo, hi):
        if gid[i] != g:
            continue
        base = i * row
        k1 = base + k1r
        for l in range(n):
            work[k1 + l] = hist[bk, i, H_XDR, l]
        if method == 0:
            # classical RK4 on the dense history
            fo = base + rhsr
            xso = base + xsr
            _env_rhs(
                tn + 0.5 * dt,
                i,
                k,
                hist,
                sigs,
                i * sw,
                pi,
                pf,
                G,
                sro,
                GI,
                work,
                fo,
                base + wr,
                jac0,
                pvo,
                ec,
            )
            for l in range(n):
                work[xso + l] = hist[bk, i, H_X, l] + 0.5 * dt * work[k1 + l]
            _affine_apply(work, fo, G, a0_mid, n, xso, k1 + n)
            for l in range(n):
                work[xso + l] = hist[bk, i, H_X, l] + 0.5 * dt * work[k1 + n + l]
            _affine_apply(work, fo, G, a0_mid, n, xso, k1 + 2 * n)


@_hot
def _group_end(lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI):
    """Phase 2: pv and the lookups at the end of the step, k4, x_k+1, its left derivative."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    param_values_at(tn + dt, pi, pf, theta, 0, False, G, pvo)
    _shared_lookups(tn + dt, k, pi, pf, G, pvo, sro, go_end, GI, gio_end)
    ec = _rhs_constants(pi, go_end, gio_end)
    for i in range(lo, hi):
        if gid[i] != g:
            continue
        base = i * row
        k1 = base + k1r
        fo = base + rhsr
        xso = base + xsr
        x1 = base + x1r
        _env_rhs(
            tn + dt,
            i,
            k,
            hist,
            sigs,
            i * sw,
            pi,
            pf,
            G,
            sro,
            GI,
            work,
            fo,
            base + wr,
            jac0,
            pvo,
            ec,
        )
        if method == 0:
            for l in range(n):
                work[xso + l] = hist[bk, i, H_X, l] + dt * work[k1 + 2 * n + l]
            _affine_apply(work, fo, G, a0_end, n, xso, k1 + 3 * n)
            for l in range(n):
                work[x1 + l] = hist[bk, i, H_X, l] + dt * _SIXTH * (
                    work[k1 + l]
                    + 2.0 * work[k1 + n + l]
                    + 2.0 * work[k1 + 2 * n + l]
                    + work[k1 + 3 * n + l]
                )
        else:
            for l in range(n):
                work[x1 + l] = hist[bk, i, H_X, l] + dt * work[k1 + l]
        _affine_apply(work, fo, G, a0_end, n, x1, base + dxlr)


@_hot
def _group_store(lo, hi, gid, g, k, theta, hist, kstep, sigs, sw, pi, pf, work, row, jac0, G):
    """Phase 3: the right derivative at t_k+1 (two-sided where a delayed value jumps) and the
    new grid point stored."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    M = _dim(pi, D_M)
    jumps = p * _dim(pi, D_KJ) > 0  # input jumps are a sub-env's own: check each
    two_sided = _needs_two_sided(tn + dt, pi, pf, G, pvo, sigs, 0) if not jumps else False
    for i in range(lo, hi):
        if gid[i] != g:
            continue
        base = i * row
        x1 = base + x1r
        dxl = base + dxlr
        dxr = base + dxrr
        if two_sided or (jumps and _needs_two_sided(tn + dt, pi, pf, G, pvo, sigs, i * sw)):
            pv = base + pvr
            param_values_at(tn + 1.5 * dt, pi, pf, theta, 0, False, work, pv)
            step_s_refs(tn + 1.5 * dt, pi, pf, work, pv, work, base + sr2r)
            param_values_at(tn + dt, pi, pf, theta, 0, False, work, pv)
            # lookups up to t_k+1 are interpolations once the point is stored
            _history_push_inline(hist, i, k + 1, work, x1, work, dxl, work, dxl, pi, pf)
            plant_rhs(
                tn + dt,
                work,
                x1,
                hist,
                i,
                k + 1,
                sigs,
                i * sw,
                pi,
                pf,
                work,
                pv,
                theta,
                0,
                False,
                work,
                base + sr2r,
                work,
                dxr,
                jac0,
                False,
                work,
                base + rhsr,
            )
        else:
            for l in range(n):
                work[dxr + l] = work[dxl + l]
        _history_push_sized(hist, i, k + 1, work, x1, work, dxl, work, dxr, n, M, dt)
        kstep[i] = k + 1


@_hot
def _group_observe(
    lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, noise, block, work, row, out, jac0, G, GI
):
    """Phase 4: the observations at t_k+1 = (k + 1) dt; G[pvo:] holds the true parameter
    values there (from phase 2)."""
    (
        n,
        p,
        dt,
        tn,
        bk,
        pvo,
        sro,
        sro_obs,
        go_mid,
        gio_mid,
        go_end,
        gio_end,
        go_obs,
        gio_obs,
        a0_mid,
        a0_end,
        pvr,
        sr2r,
        k1r,
        xsr,
        x1r,
        dxlr,
        dxrr,
        rhsr,
        wr,
        ownr,
    ) = _group_offsets(pi, pf, k)
    U = _dim(pi, D_U)
    t = (k + 1) * dt
    for r in range(max(_dim(pi, D_T) * n, 1)):
        G[sro_obs + r] = t + 1.0  # right limits, as the observed x'(t)
    _shared_lookups(t, k + 1, pi, pf, G, pvo, sro_obs, go_obs, GI, gio_obs)
    # the lookups at estimated delays, one tight loop over the sub-envs before the rest
    tdidx0 = _iseg(pi, IS_TDIDX)
    eoff0 = _iseg(pi, IS_EOFF)
    p2c0 = _iseg(pi, IS_P2COL)
    span = 7 + 2 * n
    sc = _fseg(pi, FS_SCAL)
    lc = (_dim(pi, D_M), dt, pf[sc + 1], pf[sc + 4], pf[sc + 5])
    for r in range(_dim(pi, D_T) * n):
        didx = pi[tdidx0 + r]
        if pi[eoff0 + r] == pi[eoff0 + r + 1] or didx < 0 or pi[p2c0 + didx] < 0:
            continue
        c = pi[p2c0 + didx]
        for i in range(lo, hi):
            if gid[i] == g:
                _own_lookup(t, k + 1, theta[i * U + c], pi, pf, work, i * row + ownr + r * span, lc)
    if p == 0 and _dim(pi, D_Q) == 0:
        _residual_entries(pi, pf, G, GI, go_obs, gio_obs)
    truth_o = _shared_layout(pi)[-2] - max(U, 1)
    truth_values(pi, pf, G, pvo, G, truth_o)
    sw_obs = _slot_offsets(n, max(_dim(pi, D_T) * n, 1), max(_dim(pi, D_E), 1), go_obs, gio_obs)[6]
    nrow = 2 * n
    noise_row = ((k + 1) % block) * nrow
    uor = _row_layout(n, p, _dim(pi, D_P_), _dim(pi, D_T))[9]
    oc = _observe_constants(pi, pf)
    rc = _residual_constants(pi, pf, go_obs, gio_obs)
    for i in range(lo, hi):
        if gid[i] != g:
            continue
        _observe(
            i,
            k + 1,
            hist,
            sigs,
            i * sw,
            pi,
            pf,
            noise,
            i * block * nrow + noise_row,
            out,
            work,
            i * row + uor,
            G[sw_obs],
            G,
            truth_o,
            oc,
        )
        if U > 0:
            _observe_residual(
                i,
                k + 1,
                hist,
                sigs,
                i * sw,
                pi,
                pf,
                out,
                theta,
                i * U,
                work,
                i * row,
                jac0,
                G,
                pvo,
                GI,
                go_obs,
                gio_obs,
                rc,
            )


@_hot
def _step_group(
    lo,
    hi,
    gid,
    g,
    k,
    theta,
    hist,
    kstep,
    sigs,
    sw,
    pi,
    pf,
    noise,
    block,
    method,
    work,
    row,
    out,
    jac0,
    G,
    GI,
):
    """Step by dt the sub-envs lo <= i < hi with gid[i] == g, all at grid point k: each phase
    computes its shared lookups once, then loops over the sub-envs."""
    _group_midpoint(
        lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI
    )
    _group_end(lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, method, work, row, jac0, G, GI)
    _group_store(lo, hi, gid, g, k, theta, hist, kstep, sigs, sw, pi, pf, work, row, jac0, G)
    _group_observe(
        lo, hi, gid, g, k, theta, hist, sigs, sw, pi, pf, noise, block, work, row, out, jac0, G, GI
    )


@_hot
def _step_batch(
    lo,
    hi,
    mask,
    theta,
    hist,
    kstep,
    sigs,
    sw,
    pi,
    pf,
    noise,
    block,
    method,
    work,
    row,
    out,
    jac0,
    gid,
    G,
    GI,
):
    """Step the sub-envs lo <= i < hi where mask is true by dt (RK4, or Euler for method 1),
    grouped by grid point (`_step_group`): up to MAX_GROUPS distinct grid points share their
    lookups, a sub-env at any further one is stepped alone (the same arithmetic)."""
    ko = _shared_layout(pi)[-1]
    used = 0
    alone = False
    width = out.shape[1]
    for i in range(lo, hi):
        if not mask[i]:
            gid[i] = -1
            for c in range(width):
                out[i, c] = math.nan
            continue
        k = kstep[i]
        g = 0
        while g < used and GI[ko + g] != k:
            g += 1
        if g == used:
            if used < MAX_GROUPS:
                GI[ko + used] = k
                used += 1
            else:
                g = -2
                alone = True
        gid[i] = g
    for g in range(used):
        _step_group(
            lo,
            hi,
            gid,
            g,
            GI[ko + g],
            theta,
            hist,
            kstep,
            sigs,
            sw,
            pi,
            pf,
            noise,
            block,
            method,
            work,
            row,
            out,
            jac0,
            G,
            GI,
        )
    if alone:
        for i in range(lo, hi):
            if gid[i] == -2:
                gid[i] = MAX_GROUPS
                _step_group(
                    i,
                    i + 1,
                    gid,
                    MAX_GROUPS,
                    kstep[i],
                    theta,
                    hist,
                    kstep,
                    sigs,
                    sw,
                    pi,
                    pf,
                    noise,
                    block,
                    method,
                    work,
                    row,
                    out,
                    jac0,
                    G,
                    GI,
                )


@_hot
def output_columns(pi):
    """Columns of a step's output row (`output_width` for packed arrays)."""
    n = _dim(pi, D_N)
    U = _dim(pi, D_U)
    return 1 + 3 * n + 2 * _dim(pi, D_P) + U + n + U + 4


@_jit
def _validate(mask, theta, pi, pf, out):
    """Mark the first bad action of each sub-env in out (code 1: not finite, 2: out of
    bounds); True when any is bad."""
    N = mask.shape[0]
    U = _dim(pi, D_U)
    code_col = out.shape[1] - 2
    low0 = _fseg(pi, FS_LOW)
    high0 = _fseg(pi, FS_HIGH)
    bad = False
    for i in range(N):
        if not mask[i]:
            continue
        for c in range(U):
            v = theta[i, c]
            if not math.isfinite(v):
                out[i, code_col] = 1.0
                out[i, code_col + 1] = c
                bad = True
                break
            lo, hi = pf[low0 + c], pf[high0 + c]
            slack = 1e-9 * (hi - lo)
            if v < lo - slack or v > hi + slack:
                out[i, code_col] = 2.0
                out[i, code_col + 1] = c
                bad = True
                break
    return bad


@_jit
def batch_outcome(out, stepping, kstep, n_steps):
    """What a vector step returns besides the rows, in one pass over the batch output.

    out (N, width) are the rows of `step_envs`, stepping (N,) bool the sub-envs that stepped,
    kstep (N,) their grid points, n_steps the episode's length. Returns (rewards (N,),
    terminations (N,) bool, truncations (N,) bool, done (N,) bool, first_bad, any_terminated,
    any_done): rewards are 0 where a sub-env did not step; done = terminated or truncated
    (reset next step); first_bad the first sub-env whose action was refused (-1 if none)."""
    N = out.shape[0]
    w = out.shape[1]
    rewards = np.zeros(N)
    terminations = np.zeros(N, dtype=np.bool_)
    truncations = np.zeros(N, dtype=np.bool_)
    done = np.zeros(N, dtype=np.bool_)
    first_bad = -1
    any_terminated = False
    any_done = False
    for i in range(N):
        if out[i, w - 2] > 0.0 and first_bad < 0:
            first_bad = i
        if stepping[i]:
            rewards[i] = out[i, w - 4]
            terminations[i] = out[i, w - 3] != 0.0
            truncations[i] = kstep[i] >= n_steps
            done[i] = terminations[i] or truncations[i]
            any_terminated = any_terminated or terminations[i]
            any_done = any_done or done[i]
    return rewards, terminations, truncations, done, first_bad, any_terminated, any_done


@kernel(fastmath=False, inline="always")
def _checked_output(mask, theta, pi, pf):
    """(out, refused): the (N, width) output rows, uninitialised, and whether an action is
    refused; then out is NaN but for the code columns `_validate` sets."""
    out = np.empty((mask.shape[0], output_columns(pi)))
    if _validate(mask, theta, pi, pf, out):
        out[:] = np.nan
        _validate(mask, theta, pi, pf, out)
        return out, True
    return out, False


@_jit
def step_envs(mask, theta, hist, kstep, sigs, pi, pf, noise, method, work_all, G, GI):
    """Advance the sub-envs where mask is true by one dt; theta (N, U) is the estimate each
    holds over the step (checked: finite and within bounds, else nothing is changed).

    method 0: classical RK4; 1: explicit Euler. G, GI are scratch of `shared_sizes` (float;
    int64, followed by N ints for the sub-envs' groups). Returns the (N, width) output rows
    (NaN where mask is false)."""
    out, refused = _checked_output(mask, theta, pi, pf)
    if refused:
        return out
    jac0 = np.empty((1, 1))
    N = mask.shape[0]
    _step_batch(
        0,
        N,
        mask,
        theta.reshape(-1),
        hist,
        kstep,
        sigs.reshape(-1),
        sigs.shape[1],
        pi,
        pf,
        noise.reshape(-1),
        noise.shape[1],
        method,
        work_all.reshape(-1),
        work_all.shape[1],
        out,
        jac0,
        GI[GI.shape[0] - N :],
        G,
        GI,
    )
    return out


@kernel(parallel=True)
def step_envs_parallel(mask, theta, hist, kstep, sigs, pi, pf, noise, method, work_all, G0, GI0):
    """`step_envs` with the sub-envs spread over the cores (large batches); it allocates its
    own scratch per block (G0 and GI0 are not used)."""
    N = mask.shape[0]
    out, refused = _checked_output(mask, theta, pi, pf)
    if refused:
        return out
    jac0 = np.empty((1, 1))
    work = work_all.reshape(-1)
    row = work_all.shape[1]
    flat_theta = theta.reshape(-1)
    flat_sigs = sigs.reshape(-1)
    flat_noise = noise.reshape(-1)
    chunks = min(N, 64)  # contiguous blocks of sub-envs, more blocks than threads
    floats, ints = shared_sizes(pi)
    G = np.empty((chunks, floats))
    GI = np.zeros((chunks, ints), dtype=np.int64)
    gid = np.empty(N, dtype=np.int64)
    for c in nb.prange(chunks):
        _step_batch(
            c * N // chunks,
            (c + 1) * N // chunks,
            mask,
            flat_theta,
            hist,
            kstep,
            flat_sigs,
            sigs.shape[1],
            pi,
            pf,
            flat_noise,
            noise.shape[1],
            method,
            work,
            row,
            out,
            jac0,
            gid,
            G[c],
            GI[c],
        )
    return out


@_hot
def residual_and_jacobian_at(
    t, k, hist, i, sig, so, pi, pf, th, tho, xd, xdo, pv, delta, jac, work, wo
):
    """Delta(t, theta) = x'(t) - f(t, theta) (32) and d Delta / d theta = -d f / d theta (35).

    Evaluated at grid point k (t = k dt) of sub-env i's history, theta = th[tho:tho+U], the
    packed input sig[so:], compared with the derivative xd[xdo:xdo+n] (observed or
    differentiated); pv (P,) scratch; delta (n,) and jac (n, U) outputs; work[wo:] scratch of
    ``T*n + 2n + work_size`` floats. Lookups take right limits at discontinuities, like the
    observed x'(t)."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    U = _dim(pi, D_U)
    M = _dim(pi, D_M)
    param_values_at(t, pi, pf, th, tho, True, pv, 0)
    sro = wo
    fo = wo + max(T * n, 1)
    xso = fo + n
    rhso = xso + n
    for r in range(T * n):
        work[sro + r] = t + 1.0
    b = k & (M - 1)
    for l in range(n):
        work[xso + l] = hist[b, i, H_X, l]
    plant_rhs(
        t,
        work,
        xso,
        hist,
        i,
        k,
        sig,
        so,
        pi,
        pf,
        pv,
        0,
        th,
        tho,
        True,
        work,
        sro,
        work,
        fo,
        jac,
        True,
        work,
        rhso,
    )
    for l in range(n):
        delta[l] = xd[xdo + l] - work[fo + l]
        for c in range(U):
            jac[l, c] = -jac[l, c]


@_hot
def residual_and_jacobian(t, k, hist, i, sig, pi, pf, theta, xdot, pv, delta, jac, work):
    """`residual_and_jacobian_at` with sig (width,), theta (U,), xdot (n,) and work whole."""
    residual_and_jacobian_at(
        t, k, hist, i, sig, 0, pi, pf, theta, 0, xdot, 0, pv, delta, jac, work, 0
    )


@_jit
def eval_at_times(ks, hist, sig, pi, pf, theta, last, out_f, out_jac, work):
    """f(t_k, theta) (len(ks), n) and d f/d theta (len(ks), n, U) along a stored trajectory of
    sub-env 0 whose last grid point is `last` (the history must hold the whole trajectory)."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    P = _dim(pi, D_P_)
    M = _dim(pi, D_M)
    U = _dim(pi, D_U)
    dt = pf[_fseg(pi, FS_SCAL)]
    pv = np.empty(max(P, 1))
    sro = 0
    fo = max(T * n, 1)
    xso = fo + n
    wo = xso + n
    jac = np.empty((n, max(U, 1)))
    for a in range(ks.shape[0]):
        k = ks[a]
        t = k * dt
        param_values_at(t, pi, pf, theta, 0, True, pv, 0)
        for r in range(T * n):
            work[sro + r] = t + 1.0
        b = k & (M - 1)
        for l in range(n):
            work[xso + l] = hist[b, 0, H_X, l]
        plant_rhs(
            t,
            work,
            xso,
            hist,
            0,
            last,
            sig,
            0,
            pi,
            pf,
            pv,
            0,
            theta,
            0,
            True,
            work,
            sro,
            work,
            fo,
            jac,
            True,
            work,
            wo,
        )
        for l in range(n):
            out_f[a, l] = work[fo + l]
            for c in range(U):
                out_jac[a, l, c] = jac[l, c]


@_jit
def residuals_of_actions(k, hist, i, sig, pi, pf, thetas, xdot, out, work):
    """Delta(t_k, theta_a) (32) for each row theta_a of thetas (A, U) along sub-env i's stored
    history, compared with the derivative xdot (n,); out (A, n), work scratch of
    ``T*n + 2n + work_size`` floats. A recorded environment's switching function at the
    actions of the sub-envs that step through the same data."""
    n = _dim(pi, D_N)
    U = _dim(pi, D_U)
    dt = pf[_fseg(pi, FS_SCAL)]
    pv = np.empty(max(_dim(pi, D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, max(U, 1)))
    for a in range(thetas.shape[0]):
        residual_and_jacobian_at(
            k * dt, k, hist, i, sig, 0, pi, pf, thetas[a], 0, xdot, 0, pv, delta, jac, work, 0
        )
        for l in range(n):
            out[a, l] = delta[l]


@_jit
def history_fill(hist, i, xs, slopes, pi, pf):
    """Store a whole recorded trajectory as sub-env i's grid points 0 ... S: x = xs[k] and
    x'(t_k-) = x'(t_k+) = slopes[k] (both (S+1, n)); the history must hold S + 1 points."""
    for k in range(xs.shape[0]):
        history_push(hist, i, k, xs[k], slopes[k], slopes[k], pi, pf)
