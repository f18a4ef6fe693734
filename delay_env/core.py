"""The one simulation core: history buffer, right-hand side, RK4/Euler steps, batched.

Everything here is a numba-compiled function over flat arrays, so that one call steps a whole
batch (leading axis N; the single environment is N = 1) and per-step Python overhead stays at a
few array constructions.

The plant (``SCENARIOS.md``)::

    x'(t) = sum_terms   A(t) x(t - d_j(t)) + B(t) u(t - d_j(t))            (17), (22), (44)
          + sum_kernels int_lo^hi w(xi) [A x(t - xi) + B u(t - xi)] dxi    (18), (21)
          + W(t)                                                          (Remark 1)

**History.** A ring buffer of M = ceil(h_max/dt) + 4 grid points per sub-env holds x, the left
and right derivatives of x (they differ where a delayed value jumps, e.g. Example 1's initial
jump seen at t = h), and the prefix integrals P0(t) = int_0^t x and P1(t) = int_0^t s x(s) ds.
Between grid points x is the two-sided cubic Hermite interpolant (error O(dt^4)); kernels are
integrated exactly on that interpolant through P0 and P1 (piecewise-linear weights), and on the
input in closed form, so the quadrature keeps the integrator's order at O(1) cost per kernel.
For t <= 0 the initial function is used; x(0) may jump from the past's value.

**Discontinuities.** A lookup at a delayed time s closer than `tol` to a jump (of x at 0 or of
the input) takes the side of the step's midpoint delayed time `s_ref`, so steps aligned with a
discontinuity keep RK4's order (Example 1 at dt | h).

**Layout.** `pack_plant` turns a `Scenario` into an int array `pi` and a float array `pf`;
``pi[:NIS]`` holds the offsets of the int segments, ``pi[NIS:NIS+NFS]`` those of the float
segments (names ``IS_*``, ``FS_*`` below).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .scenario_types import Entry, Scenario

# --- int segments ------------------------------------------------------------------------
IS_DIMS = 0  # n, p, T, Q, P, U, M, KS, KJ, has_forcing, has_upast, n_past, E, KE, n_steps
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
FS_SCAL = 0  # dt, tol, noise_std, divergence_bound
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
NFS = 19

# dims slots
D_N, D_P, D_T, D_Q, D_P_, D_U, D_M, D_KS, D_KJ, D_FORC, D_UPAST, D_NPAST, D_E, D_KE, D_STEPS = range(15)

# history fields
H_X, H_XDL, H_XDR, H_P0, H_P1 = range(5)

#: default bound on |x| beyond which an episode ends as diverged
DIVERGENCE_BOUND = 1e8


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
    """M, the ring buffer's length in grid points: O(h_max/dt), never O(duration/dt)."""
    return int(math.ceil(scenario.h_max / scenario.dt)) + 4


def pack_plant(
    scenario: Scenario,
    *,
    sines: int,
    jumps: int,
    divergence_bound: float = DIVERGENCE_BOUND,
    history: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Flatten a scenario into the core's ``(pi, pf)`` arrays.

    Parameters
    ----------
    scenario : Scenario
        Hidden (``kind="unknown"``) parameters are allowed: they must come from ``theta``.
    sines, jumps : int
        Sines and jumps per input channel in the packed input rows (`InputSignal.pack`).
    divergence_bound : float
        |x| beyond which a sub-env is reported diverged.
    history : int, optional
        Ring length M in grid points (default `history_length`); a whole trajectory when
        larger than the episode.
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
    unknown_kernels = {u.name for u in scenario.unknowns if u.kind == "kernel"}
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
    floats.set(FS_SCAL, [dt, 1e-7 * dt, scenario.measurement.noise_std, divergence_bound])
    dims = [
        n, p, T, Q, len(params), len(colkind), history or history_length(scenario), sines, jumps,
        int(scenario.forcing is not None), int(upast is not None),
        len(init.past_t), len(ecol), len(kcol), scenario.n_steps,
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
_jit = nb.njit(cache=True, nogil=True, fastmath=False)


@_jit
def _iseg(pi, seg):
    return pi[seg]


@_jit
def _fseg(pi, seg):
    return pi[NIS + seg]


@_jit
def _dim(pi, slot):
    return pi[pi[IS_DIMS] + slot]


@_jit
def param_values(t, pi, pf, theta, use_theta, pv):
    """pv[k] = value of parameter k at time t; action columns override when use_theta."""
    P = _dim(pi, D_P_)
    kind0 = _iseg(pi, IS_PKIND)
    coef0 = _fseg(pi, FS_PCOEF)
    toff0 = _iseg(pi, IS_PTOFF)
    tt0 = _fseg(pi, FS_PTAB_T)
    tv0 = _fseg(pi, FS_PTAB_V)
    for k in range(P):
        kind = pi[kind0 + k]
        if kind == 0 or kind == 3:
            pv[k] = pf[coef0 + 4 * k]
        elif kind == 1:
            c = coef0 + 4 * k
            pv[k] = pf[c] + pf[c + 1] * math.sin(pf[c + 2] * t + pf[c + 3])
        else:
            a, b = pi[toff0 + k], pi[toff0 + k + 1]
            if t <= pf[tt0 + a]:
                pv[k] = pf[tv0 + a]
            elif t >= pf[tt0 + b - 1]:
                pv[k] = pf[tv0 + b - 1]
            else:
                m = a
                while pf[tt0 + m + 1] < t:
                    m += 1
                w = (t - pf[tt0 + m]) / (pf[tt0 + m + 1] - pf[tt0 + m])
                pv[k] = (1.0 - w) * pf[tv0 + m] + w * pf[tv0 + m + 1]
    if use_theta:
        U = _dim(pi, D_U)
        ck0 = _iseg(pi, IS_COLKIND)
        cr0 = _iseg(pi, IS_COLREF)
        for c in range(U):
            if pi[ck0 + c] == 0:
                pv[pi[cr0 + c]] = theta[c]


# --- initial function ----------------------------------------------------------------
@_jit
def _past_value(s, pi, pf, xout, dxout):
    n = _dim(pi, D_N)
    npast = _dim(pi, D_NPAST)
    pt0 = _fseg(pi, FS_PAST_T)
    px0 = _fseg(pi, FS_PAST_X)
    if npast == 0:
        for l in range(n):
            xout[l] = pf[px0 + l]
            dxout[l] = 0.0
        return
    if s <= pf[pt0]:
        for l in range(n):
            xout[l] = pf[px0 + l]
            dxout[l] = 0.0
        return
    m = 0
    while m < npast - 2 and pf[pt0 + m + 1] < s:
        m += 1
    ta, tb = pf[pt0 + m], pf[pt0 + m + 1]
    w = (s - ta) / (tb - ta)
    for l in range(n):
        xa, xb = pf[px0 + m * n + l], pf[px0 + (m + 1) * n + l]
        xout[l] = (1.0 - w) * xa + w * xb
        dxout[l] = (xb - xa) / (tb - ta)


@_jit
def _past_prefix(s, pi, pf, p0, p1):
    """int_0^s x and int_0^s r x(r) dr for s <= 0 on the initial function (linear pieces)."""
    n = _dim(pi, D_N)
    npast = _dim(pi, D_NPAST)
    pt0 = _fseg(pi, FS_PAST_T)
    px0 = _fseg(pi, FS_PAST_X)
    for l in range(n):
        p0[l] = 0.0
        p1[l] = 0.0
    if npast == 0:
        for l in range(n):
            c = pf[px0 + l]
            p0[l] = c * s
            p1[l] = 0.5 * c * s * s
        return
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
            i0 = ca * (tb - lo) + 0.5 * slope * (tb * tb - lo * lo)
            i1 = 0.5 * ca * (tb * tb - lo * lo) + slope * (tb ** 3 - lo ** 3) / 3.0
            p0[l] -= i0
            p1[l] -= i1
    first = pf[pt0]
    if s < first:
        for l in range(n):
            c = pf[px0 + l]
            p0[l] -= c * (first - s)
            p1[l] -= 0.5 * c * (first * first - s * s)


# --- history buffer --------------------------------------------------------------------
@_jit
def _hermite_interval(hist, i, k, s, s_ref, dt, tol, M):
    """(j, tau): the grid interval [t_j, t_j+1] used for time s (tau may exceed 1 beyond t_k)."""
    u = s / dt
    j = int(math.floor(u))
    frac = u - j
    if frac > 1.0 - tol / dt:
        j += 1
        frac = 0.0
    if frac < tol / dt and s_ref < s and j >= 1:
        j -= 1  # the left interval at a grid point (left derivative)
    if j > k - 1:
        j = k - 1
    if j < k - M + 1:
        j = k - M + 1
    if j < 0:
        j = 0
    return j, u - j


@_jit
def history_value(hist, i, k, s, s_ref, pi, pf, xout, dxout):
    """x(s) and x'(s) of sub-env i whose last grid point is k; s <= t_k + dt.

    The initial function for s < 0; at |s| < tol the side of `s_ref` decides between the past
    (left) and x(0) (right)."""
    n = _dim(pi, D_N)
    M = _dim(pi, D_M)
    sc = _fseg(pi, FS_SCAL)
    dt, tol = pf[sc], pf[sc + 1]
    if s < -tol or (s <= tol and s_ref < 0.0):
        _past_value(min(s, 0.0), pi, pf, xout, dxout)
        return
    if s < 0.0:
        s = 0.0
    if k == 0:
        for l in range(n):
            x0 = hist[i, 0, H_X, l]
            d0 = hist[i, 0, H_XDR, l]
            xout[l] = x0 + s * d0
            dxout[l] = d0
        return
    j, tau = _hermite_interval(hist, i, k, s, s_ref, dt, tol, M)
    a = j % M
    b = (j + 1) % M
    t2 = tau * tau
    t3 = t2 * tau
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = t3 - 2 * t2 + tau
    h01 = -2 * t3 + 3 * t2
    h11 = t3 - t2
    d00 = (6 * t2 - 6 * tau) / dt
    d10 = 3 * t2 - 4 * tau + 1
    d01 = (-6 * t2 + 6 * tau) / dt
    d11 = 3 * t2 - 2 * tau
    for l in range(n):
        xa = hist[i, a, H_X, l]
        xb = hist[i, b, H_X, l]
        ma = hist[i, a, H_XDR, l]
        mb = hist[i, b, H_XDL, l]
        xout[l] = h00 * xa + h10 * dt * ma + h01 * xb + h11 * dt * mb
        dxout[l] = d00 * xa + d10 * ma + d01 * xb + d11 * mb


@_jit
def history_prefix(hist, i, k, s, pi, pf, p0, p1):
    """P0(s) = int_0^s x and P1(s) = int_0^s r x(r) dr, exact on the Hermite interpolant."""
    n = _dim(pi, D_N)
    M = _dim(pi, D_M)
    sc = _fseg(pi, FS_SCAL)
    dt, tol = pf[sc], pf[sc + 1]
    if s < 0.0:
        _past_prefix(s, pi, pf, p0, p1)
        return
    if k == 0:
        for l in range(n):
            x0 = hist[i, 0, H_X, l]
            d0 = hist[i, 0, H_XDR, l]
            p0[l] = x0 * s + 0.5 * d0 * s * s
            p1[l] = 0.5 * x0 * s * s + d0 * s * s * s / 3.0
        return
    j, tau = _hermite_interval(hist, i, k, s, s + 1.0, dt, tol, M)
    a = j % M
    b = (j + 1) % M
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    t5 = t4 * tau
    # antiderivatives of the Hermite basis on [0, tau]
    g00 = 0.5 * t4 - t3 + tau
    g10 = 0.25 * t4 - 2.0 * t3 / 3.0 + 0.5 * t2
    g01 = -0.5 * t4 + t3
    g11 = 0.25 * t4 - t3 / 3.0
    # ... and of tau times the basis
    m00 = 0.4 * t5 - 0.75 * t4 + 0.5 * t2
    m10 = 0.2 * t5 - 0.5 * t4 + t3 / 3.0
    m01 = -0.4 * t5 + 0.75 * t4
    m11 = 0.2 * t5 - 0.25 * t4
    tj = j * dt
    for l in range(n):
        xa = hist[i, a, H_X, l]
        xb = hist[i, b, H_X, l]
        ma = hist[i, a, H_XDR, l] * dt
        mb = hist[i, b, H_XDL, l] * dt
        i0 = dt * (g00 * xa + g10 * ma + g01 * xb + g11 * mb)
        i1 = tj * i0 + dt * dt * (m00 * xa + m10 * ma + m01 * xb + m11 * mb)
        p0[l] = hist[i, a, H_P0, l] + i0
        p1[l] = hist[i, a, H_P1, l] + i1


@_jit
def history_push(hist, i, k, x, dxl, dxr, pi, pf):
    """Store grid point k (time k*dt) with value x and left/right derivatives; k >= 1 extends
    the prefix integrals over [t_k-1, t_k] exactly (cubic Hermite)."""
    n = _dim(pi, D_N)
    M = _dim(pi, D_M)
    dt = pf[_fseg(pi, FS_SCAL)]
    b = k % M
    if k == 0:
        for l in range(n):
            hist[i, b, H_X, l] = x[l]
            hist[i, b, H_XDL, l] = dxl[l]
            hist[i, b, H_XDR, l] = dxr[l]
            hist[i, b, H_P0, l] = 0.0
            hist[i, b, H_P1, l] = 0.0
        return
    a = (k - 1) % M
    ta = (k - 1) * dt
    for l in range(n):
        xa = hist[i, a, H_X, l]
        ma = hist[i, a, H_XDR, l] * dt
        mb = dxl[l] * dt
        i0 = dt * (0.5 * xa + ma / 12.0 + 0.5 * x[l] - mb / 12.0)
        i1 = ta * i0 + dt * dt * (0.15 * xa + ma / 30.0 + 0.35 * x[l] - mb / 20.0)
        hist[i, b, H_P0, l] = hist[i, a, H_P0, l] + i0
        hist[i, b, H_P1, l] = hist[i, a, H_P1, l] + i1
        hist[i, b, H_X, l] = x[l]
        hist[i, b, H_XDL, l] = dxl[l]
        hist[i, b, H_XDR, l] = dxr[l]


# --- input u(t) ------------------------------------------------------------------------
@_jit
def input_value(sig, s, s_ref, pi, pf, uout, duout):
    """u(s), u'(s) from a packed input row; at a jump closer than tol, the side of s_ref."""
    p = _dim(pi, D_P)
    KS = _dim(pi, D_KS)
    KJ = _dim(pi, D_KJ)
    tol = pf[_fseg(pi, FS_SCAL) + 1]
    if _dim(pi, D_UPAST) == 1 and (s < -tol or (s <= tol and s_ref < 0.0)):
        up0 = _fseg(pi, FS_UPAST)
        for m in range(p):
            uout[m] = pf[up0 + m]
            duout[m] = 0.0
        return
    amp0 = p
    om0 = p + p * KS
    ph0 = p + 2 * p * KS
    jt0 = p + 3 * p * KS
    jv0 = jt0 + p * KJ
    for m in range(p):
        u = sig[m]
        du = 0.0
        for c in range(KS):
            a = sig[amp0 + m * KS + c]
            if a != 0.0:
                w = sig[om0 + m * KS + c]
                arg = w * s + sig[ph0 + m * KS + c]
                u += a * math.sin(arg)
                du += a * w * math.cos(arg)
        level = 0.0
        for c in range(KJ):
            tj = sig[jt0 + m * KJ + c]
            if tj < s - tol or (tj <= s + tol and s_ref > tj):
                level = sig[jv0 + m * KJ + c]
            else:
                break
        uout[m] = u + level
        duout[m] = du


@_jit
def input_prefix(sig, s, pi, pf, p0, p1):
    """U0(s) = int_0^s u and U1(s) = int_0^s r u(r) dr, in closed form."""
    p = _dim(pi, D_P)
    KS = _dim(pi, D_KS)
    KJ = _dim(pi, D_KJ)
    has_past = _dim(pi, D_UPAST) == 1
    amp0 = p
    om0 = p + p * KS
    ph0 = p + 2 * p * KS
    jt0 = p + 3 * p * KS
    jv0 = jt0 + p * KJ
    for m in range(p):
        if has_past and s < 0.0:
            c = pf[_fseg(pi, FS_UPAST) + m]
            p0[m] = c * s
            p1[m] = 0.5 * c * s * s
            continue
        c = sig[m]
        i0 = c * s
        i1 = 0.5 * c * s * s
        for q in range(KS):
            a = sig[amp0 + m * KS + q]
            if a == 0.0:
                continue
            w = sig[om0 + m * KS + q]
            ph = sig[ph0 + m * KS + q]
            if w == 0.0:
                i0 += a * math.sin(ph) * s
                i1 += 0.5 * a * math.sin(ph) * s * s
            else:
                # int_0^s sin(w r + ph) dr and int_0^s r sin(w r + ph) dr
                i0 += a * (math.cos(ph) - math.cos(w * s + ph)) / w
                i1 += a * (
                    (-s * math.cos(w * s + ph)) / w
                    + (math.sin(w * s + ph) - math.sin(ph)) / (w * w)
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
            g_0 = 0.5 * (0.0 - tq * tq) if 0.0 > tq else 0.0
            i1 += dv * (g_s - g_0)
        p0[m] = i0
        p1[m] = i1


# --- the right-hand side ---------------------------------------------------------------
@_jit
def plant_rhs(
    t, xs, hist, i, k, sig, pi, pf, pv, theta, use_theta, s_refs, f, jac, want_jac, work
):
    """f = right-hand side at time t, stage state xs (n,); jac = d f / d theta (n, U).

    Parameters
    ----------
    pv : (P,) parameter values at t (from `param_values`).
    s_refs : (T*n,) midpoint delayed times deciding sides at discontinuities.
    work : scratch, at least 4*(n+p) + 4*(n+p)*(L+1) floats (L: largest kernel breakpoint count).
    """
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    T = _dim(pi, D_T)
    Q = _dim(pi, D_Q)
    U = _dim(pi, D_U)
    for j in range(n):
        f[j] = 0.0
    if want_jac:
        for j in range(n):
            for c in range(U):
                jac[j, c] = 0.0
    xd = work[0:n]
    dxd = work[n : 2 * n]
    ud = work[2 * n : 2 * n + p]
    dud = work[2 * n + p : 2 * n + 2 * p]
    tdidx0 = _iseg(pi, IS_TDIDX)
    tdval0 = _fseg(pi, FS_TDVAL)
    eoff0 = _iseg(pi, IS_EOFF)
    ecol0 = _iseg(pi, IS_ECOL)
    eisb0 = _iseg(pi, IS_EISB)
    eidx0 = _iseg(pi, IS_EIDX)
    ec0 = _fseg(pi, FS_EC)
    p2c0 = _iseg(pi, IS_P2COL)
    for term in range(T):
        for j in range(n):
            r = term * n + j
            e_lo, e_hi = pi[eoff0 + r], pi[eoff0 + r + 1]
            if e_lo == e_hi:
                continue
            didx = pi[tdidx0 + r]
            d = pv[didx] if didx >= 0 else pf[tdval0 + r]
            s = t - d
            if d <= 0.0 and didx < 0:
                for l in range(n):
                    xd[l] = xs[l]
                    dxd[l] = 0.0
            else:
                history_value(hist, i, k, s, s_refs[r], pi, pf, xd, dxd)
                if d <= 0.0:
                    for l in range(n):
                        xd[l] = xs[l]
            if p > 0:
                input_value(sig, s, s_refs[r], pi, pf, ud, dud)
            g = 0.0
            for e in range(e_lo, e_hi):
                col = pi[ecol0 + e]
                idx = pi[eidx0 + e]
                c = pf[ec0 + e]
                val = c * pv[idx] if idx >= 0 else c
                if pi[eisb0 + e] == 1:
                    y, dy = ud[col], dud[col]
                else:
                    y, dy = xd[col], dxd[col]
                f[j] += val * y
                g += val * dy
                if want_jac and idx >= 0:
                    colp = pi[p2c0 + idx]
                    if colp >= 0:
                        jac[j, colp] += c * y
            if want_jac and didx >= 0:
                cold = pi[p2c0 + didx]
                if cold >= 0:
                    # (35): d f / d h = -g, g = A x'(t - h) + B u'(t - h)
                    jac[j, cold] -= g
    if Q > 0:
        _kernels_rhs(t, hist, i, k, sig, pi, pf, pv, theta, use_theta, f, jac, want_jac, work)
    if _dim(pi, D_FORC) == 1:
        fa0 = _fseg(pi, FS_FAMP)
        fw0 = _fseg(pi, FS_FW)
        sw = math.sin(pf[fw0] * t + pf[fw0 + 1])
        for j in range(n):
            f[j] += pf[fa0 + j] * sw


@_jit
def _kernels_rhs(t, hist, i, k, sig, pi, pf, pv, theta, use_theta, f, jac, want_jac, work):
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    Q = _dim(pi, D_Q)
    w = n + p
    base = 2 * n + 2 * p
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
    y_int = work[base : base + w]  # int w(xi) y(t - xi) dxi, y = (x, u)
    pa = work[base + w : base + 3 * w]  # P0, P1 at the piece's left breakpoint (delay xi_a)
    pb = work[base + 3 * w : base + 5 * w]
    hat = work[base + 5 * w :]  # per grid point: int phi_g y   (K * w)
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
            y_int[c] = 0.0
        if K > 0 and want_jac:
            for c in range(K * w):
                hat[c] = 0.0
        for b in range(L):
            if grid:
                xi_b = lo + (hi - lo) * b / (K - 1)
                w_b = theta[pi[kth0 + q] + b]
            else:
                xi_b = pf[kxi0 + pi[kwoff0 + q] + b]
                w_b = pf[kv0 + pi[kwoff0 + q] + b]
            sb = t - xi_b
            history_prefix(hist, i, k, sb, pi, pf, pb[0:n], pb[w : w + n])
            if p > 0:
                input_prefix(sig, sb, pi, pf, pb[n:w], pb[w + n : 2 * w])
            if b > 0:
                length = xi_b - xi_a
                if length > 0.0:
                    for c in range(w):
                        d0 = pa[c] - pb[c]  # int over s in [t - xi_b, t - xi_a] of y
                        d1 = pa[w + c] - pb[w + c]  # ... of s y(s)
                        # xi = t - s; rising hat (xi - xi_a)/length, falling = 1 - rising
                        rise = ((t - xi_a) * d0 - d1) / length
                        fall = d0 - rise
                        y_int[c] += w_a * fall + w_b * rise
                        if grid and want_jac:
                            hat[(b - 1) * w + c] += fall
                            hat[b * w + c] += rise
            for c in range(2 * w):
                pa[c] = pb[c]
            xi_a = xi_b
            w_a = w_b
        for j in range(n):
            r = q * n + j
            for e in range(pi[koff0 + r], pi[koff0 + r + 1]):
                col = pi[kcol0 + e]
                idx = pi[kidx0 + e]
                c = pf[kc0 + e]
                val = c * pv[idx] if idx >= 0 else c
                yc = col + n if pi[kisb0 + e] == 1 else col
                f[j] += val * y_int[yc]
                if want_jac:
                    if idx >= 0:
                        colp = pi[p2c0 + idx]
                        if colp >= 0:
                            jac[j, colp] += c * y_int[yc]
                    if grid:
                        # (59)-(60): d f / d w_g = int phi_g(xi) [A x + B u](t - xi) dxi
                        for g in range(K):
                            jac[j, pi[kth0 + q] + g] += val * hat[g * w + yc]


@_jit
def step_s_refs(t_mid, pi, pf, pv, s_refs):
    """s_refs[term*n + j] = t_mid - delay_j(t_mid): the delayed time at a step's midpoint."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    tdidx0 = _iseg(pi, IS_TDIDX)
    tdval0 = _fseg(pi, FS_TDVAL)
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        d = pv[didx] if didx >= 0 else pf[tdval0 + r]
        s_refs[r] = t_mid - d


@_jit
def _needs_two_sided(t, pi, pf, pv, sig):
    """Whether some delayed value may jump at time t (then x'(t-) != x'(t+))."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    p = _dim(pi, D_P)
    KS = _dim(pi, D_KS)
    KJ = _dim(pi, D_KJ)
    tol = pf[_fseg(pi, FS_SCAL) + 1]
    tdidx0 = _iseg(pi, IS_TDIDX)
    tdval0 = _fseg(pi, FS_TDVAL)
    jt0 = p + 3 * p * KS
    for r in range(T * n):
        didx = pi[tdidx0 + r]
        d = pv[didx] if didx >= 0 else pf[tdval0 + r]
        s = t - d
        if abs(s) <= tol:
            return True
        for c in range(p * KJ):
            if abs(sig[jt0 + c] - s) <= tol:
                return True
    return False


def work_size(scenario: Scenario) -> int:
    """Scratch floats `plant_rhs` needs for this scenario."""
    n, p = scenario.states, scenario.inputs
    w = n + p
    longest = 2
    for ker in scenario.kernels:
        longest = max(longest, len(ker.weight_xi))
    for u in scenario.unknowns:
        if u.kind == "kernel":
            longest = max(longest, u.grid)
    return 2 * w + 5 * w + longest * w + 8


# --- reset and step ----------------------------------------------------------------------
@_jit
def _observe(i, k, hist, sig, pi, pf, pv, noise, out, theta_prev, has_action, work):
    """Fill out[i] with the observation at grid point k and the diagnostics of theta_prev."""
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    U = _dim(pi, D_U)
    sc = _fseg(pi, FS_SCAL)
    dt = pf[sc]
    noise_std = pf[sc + 2]
    t = k * dt
    M = _dim(pi, D_M)
    b = k % M
    o = 0
    out[i, o] = t
    o += 1
    for l in range(n):
        out[i, o + l] = hist[i, b, H_X, l] + noise_std * noise[l]
        out[i, o + n + l] = hist[i, b, H_XDR, l] + noise_std * noise[n + l]
    o += 2 * n
    if p > 0:
        input_value(sig, t, t + 1.0, pi, pf, work[0:p], work[p : 2 * p])
        for m in range(p):
            out[i, o + m] = work[m]
            out[i, o + p + m] = work[p + m]
    o += 2 * p
    if _dim(pi, D_FORC) == 1:
        fa0 = _fseg(pi, FS_FAMP)
        fw0 = _fseg(pi, FS_FW)
        sw = math.sin(pf[fw0] * t + pf[fw0 + 1])
        for l in range(n):
            out[i, o + l] = pf[fa0 + l] * sw
    else:
        for l in range(n):
            out[i, o + l] = 0.0
    o += n
    # truth now
    param_values(t, pi, pf, theta_prev, False, pv)
    ck0 = _iseg(pi, IS_COLKIND)
    cr0 = _iseg(pi, IS_COLREF)
    kth0 = _iseg(pi, IS_KTHETA)
    kgrid0 = _iseg(pi, IS_KGRID)
    lo0 = _fseg(pi, FS_KLO)
    hi0 = _fseg(pi, FS_KHI)
    kwoff0 = _iseg(pi, IS_KWOFF)
    kxi0 = _fseg(pi, FS_KW_XI)
    kv0 = _fseg(pi, FS_KW_V)
    low0 = _fseg(pi, FS_LOW)
    high0 = _fseg(pi, FS_HIGH)
    truth0 = o
    for c in range(U):
        if pi[ck0 + c] == 0:
            out[i, o + c] = pv[pi[cr0 + c]]
        else:
            q = pi[cr0 + c]
            K = pi[kgrid0 + q]
            g = c - pi[kth0 + q]
            xi = pf[lo0 + q] + (pf[hi0 + q] - pf[lo0 + q]) * g / (K - 1)
            a, bb = pi[kwoff0 + q], pi[kwoff0 + q + 1]
            val = 0.0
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
            out[i, o + c] = val
    o += U
    res0 = o
    o += n
    err0 = o
    o += U
    if not has_action:
        for l in range(n):
            out[i, res0 + l] = math.nan
        for c in range(U):
            out[i, err0 + c] = math.nan
        out[i, o] = 0.0
    else:
        # residual: Delta(t, theta) = x'(t) - f(t, x, theta)          (32), Remark 1
        param_values(t, pi, pf, theta_prev, True, pv)
        T = _dim(pi, D_T)
        s_refs = work[2 * p : 2 * p + T * n]
        for r in range(T * n):
            s_refs[r] = t + 1.0  # right limits, as the observed x'(t)
        f = work[2 * p + T * n : 2 * p + T * n + n]
        wk = work[2 * p + T * n + n :]
        xs = hist[i, b, H_X, :]
        plant_rhs(t, xs, hist, i, k, sig, pi, pf, pv, theta_prev, True, s_refs, f,
                  np.empty((0, 0)), False, wk)
        for l in range(n):
            out[i, res0 + l] = hist[i, b, H_XDR, l] - f[l]
        total = 0.0
        for c in range(U):
            e = abs(theta_prev[c] - out[i, truth0 + c])
            out[i, err0 + c] = e
            total += e / (pf[high0 + c] - pf[low0 + c])
        # reward: minus the normalised absolute error, integrated: the return is -IAE
        out[i, o] = -dt * total / U if U > 0 else 0.0
    diverged = 0.0
    bound = pf[sc + 3]
    for l in range(n):
        v = hist[i, b, H_X, l]
        if not (abs(v) <= bound):
            diverged = 1.0
    out[i, o + 1] = diverged
    out[i, o + 2] = 0.0
    out[i, o + 3] = -1.0


@_jit
def reset_envs(mask, hist, kstep, sigs, pi, pf, noise, work_all):
    """Reset the sub-envs where mask is true: grid point 0 holds x0 and x'(0+).

    Returns the (N, width) output rows; rows of other sub-envs are left as NaN."""
    N = mask.shape[0]
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    U = _dim(pi, D_U)
    T = _dim(pi, D_T)
    P = _dim(pi, D_P_)
    width = 1 + 3 * n + 2 * p + U + n + U + 4
    out = np.full((N, width), np.nan)
    dt = pf[_fseg(pi, FS_SCAL)]
    x0_0 = _fseg(pi, FS_X0)
    pv = np.empty(max(P, 1))
    theta = np.zeros(max(U, 1))
    s_refs = np.empty(max(T * n, 1))
    for i in range(N):
        if not mask[i]:
            continue
        work = work_all[i]
        kstep[i] = 0
        x0 = np.empty(n)
        for l in range(n):
            x0[l] = pf[x0_0 + l]
        for l in range(n):
            hist[i, 0, H_X, l] = x0[l]
            hist[i, 0, H_XDR, l] = 0.0
            hist[i, 0, H_XDL, l] = 0.0
        param_values(0.5 * dt, pi, pf, theta, False, pv)
        step_s_refs(0.5 * dt, pi, pf, pv, s_refs)
        param_values(0.0, pi, pf, theta, False, pv)
        f = np.empty(n)
        plant_rhs(0.0, x0, hist, i, 0, sigs[i], pi, pf, pv, theta, False, s_refs, f,
                  np.empty((0, 0)), False, work)
        # k = 0 lookups extrapolate with x'(0+); store it before evaluating anything else
        history_push(hist, i, 0, x0, f, f, pi, pf)
        _observe(i, 0, hist, sigs[i], pi, pf, pv, noise[i, 0], out, theta, False, work)
    return out


@_jit
def step_envs(mask, theta, hist, kstep, sigs, pi, pf, noise, method, work_all):
    """Advance the sub-envs where mask is true by one dt; theta (N, U) is the estimate each
    holds over the step (checked: finite and within bounds, else nothing is changed).

    method 0: classical RK4; 1: explicit Euler. Returns the (N, width) output rows."""
    N = mask.shape[0]
    n = _dim(pi, D_N)
    p = _dim(pi, D_P)
    U = _dim(pi, D_U)
    T = _dim(pi, D_T)
    P = _dim(pi, D_P_)
    M = _dim(pi, D_M)
    width = 1 + 3 * n + 2 * p + U + n + U + 4
    out = np.full((N, width), np.nan)
    code_col = width - 2
    low0 = _fseg(pi, FS_LOW)
    high0 = _fseg(pi, FS_HIGH)
    # validate every action before touching any state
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
    if bad:
        return out
    dt = pf[_fseg(pi, FS_SCAL)]
    pv = np.empty(max(P, 1))
    none = np.zeros(max(U, 1))
    s_refs = np.empty(max(T * n, 1))
    s_refs2 = np.empty(max(T * n, 1))
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xs = np.empty(n)
    x1 = np.empty(n)
    dxl = np.empty(n)
    dxr = np.empty(n)
    jac0 = np.empty((0, 0))
    for i in range(N):
        if not mask[i]:
            continue
        work = work_all[i]
        sig = sigs[i]
        k = kstep[i]
        tn = k * dt
        b = k % M
        param_values(tn + 0.5 * dt, pi, pf, none, False, pv)
        step_s_refs(tn + 0.5 * dt, pi, pf, pv, s_refs)
        for l in range(n):
            k1[l] = hist[i, b, H_XDR, l]
        if method == 0:
            # classical RK4 on the dense history
            for l in range(n):
                xs[l] = hist[i, b, H_X, l] + 0.5 * dt * k1[l]
            plant_rhs(tn + 0.5 * dt, xs, hist, i, k, sig, pi, pf, pv, none, False, s_refs, k2,
                      jac0, False, work)
            for l in range(n):
                xs[l] = hist[i, b, H_X, l] + 0.5 * dt * k2[l]
            plant_rhs(tn + 0.5 * dt, xs, hist, i, k, sig, pi, pf, pv, none, False, s_refs, k3,
                      jac0, False, work)
            for l in range(n):
                xs[l] = hist[i, b, H_X, l] + dt * k3[l]
            param_values(tn + dt, pi, pf, none, False, pv)
            plant_rhs(tn + dt, xs, hist, i, k, sig, pi, pf, pv, none, False, s_refs, k4,
                      jac0, False, work)
            for l in range(n):
                x1[l] = hist[i, b, H_X, l] + dt / 6.0 * (k1[l] + 2.0 * k2[l] + 2.0 * k3[l] + k4[l])
        else:
            for l in range(n):
                x1[l] = hist[i, b, H_X, l] + dt * k1[l]
            param_values(tn + dt, pi, pf, none, False, pv)
        # derivatives at the new grid point: left (this step's sides), right (the next step's)
        plant_rhs(tn + dt, x1, hist, i, k, sig, pi, pf, pv, none, False, s_refs, dxl,
                  jac0, False, work)
        if _needs_two_sided(tn + dt, pi, pf, pv, sig):
            param_values(tn + 1.5 * dt, pi, pf, none, False, pv)
            step_s_refs(tn + 1.5 * dt, pi, pf, pv, s_refs2)
            param_values(tn + dt, pi, pf, none, False, pv)
            # lookups up to t_k+1 are interpolations once the point is stored
            history_push(hist, i, k + 1, x1, dxl, dxl, pi, pf)
            plant_rhs(tn + dt, x1, hist, i, k + 1, sig, pi, pf, pv, none, False, s_refs2, dxr,
                      jac0, False, work)
        else:
            for l in range(n):
                dxr[l] = dxl[l]
        history_push(hist, i, k + 1, x1, dxl, dxr, pi, pf)
        kstep[i] = k + 1
        _observe(i, k + 1, hist, sig, pi, pf, pv, noise[i, (k + 1) % noise.shape[1]], out,
                 theta[i], U > 0, work)
    return out


@_jit
def residual_and_jacobian(t, k, hist, i, sig, pi, pf, theta, xdot, pv, delta, jac, work):
    """Delta(t, theta) = x'(t) - f(t, theta) (32) and d Delta / d theta = -d f / d theta (35).

    Evaluated at grid point k (t = k dt) of sub-env i's history; `xdot` (n,) is the derivative
    to compare with (observed or differentiated), delta (n,), jac (n, U). Lookups take right
    limits at discontinuities, like the observed x'(t)."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    U = _dim(pi, D_U)
    M = _dim(pi, D_M)
    param_values(t, pi, pf, theta, True, pv)
    s_refs = work[0 : max(T * n, 1)]
    for r in range(T * n):
        s_refs[r] = t + 1.0
    f = work[max(T * n, 1) : max(T * n, 1) + n]
    wk = work[max(T * n, 1) + n :]
    xs = hist[i, k % M, H_X, :]
    plant_rhs(t, xs, hist, i, k, sig, pi, pf, pv, theta, True, s_refs, f, jac, True, wk)
    for l in range(n):
        delta[l] = xdot[l] - f[l]
        for c in range(U):
            jac[l, c] = -jac[l, c]


@_jit
def eval_at_times(ks, hist, sig, pi, pf, theta, last, out_f, out_jac, work):
    """f(t_k, theta) (len(ks), n) and d f/d theta (len(ks), n, U) along a stored trajectory of
    sub-env 0 whose last grid point is `last` (the history must hold the whole trajectory)."""
    n = _dim(pi, D_N)
    T = _dim(pi, D_T)
    P = _dim(pi, D_P_)
    M = _dim(pi, D_M)
    dt = pf[_fseg(pi, FS_SCAL)]
    pv = np.empty(max(P, 1))
    s_refs = np.empty(max(T * n, 1))
    for a in range(ks.shape[0]):
        k = ks[a]
        t = k * dt
        param_values(t, pi, pf, theta, True, pv)
        for r in range(T * n):
            s_refs[r] = t + 1.0
        xs = hist[0, k % M, H_X, :]
        plant_rhs(t, xs, hist, 0, last, sig, pi, pf, pv, theta, True, s_refs, out_f[a],
                  out_jac[a], True, work)
