"""Packing: a `Scenario` flattened into the core's ``(pi, pf)`` arrays (Python, run once per env).

The segments and their order are in `delay_env.core.layout`; `pack_plant` fills each of them
from one part of the scenario (parameters, discrete terms, kernels, action columns, signals,
scalars, sizes).
"""

from __future__ import annotations

import math

import numpy as np

from ..scenario_types import Entry, Scenario
from .layout import (
    D_M,
    D_PASTW,
    DIVERGENCE_BOUND,
    FS_EC,
    FS_FAMP,
    FS_FW,
    FS_HIGH,
    FS_INV_RANGE,
    FS_KC,
    FS_KHI,
    FS_KLO,
    FS_KW_V,
    FS_KW_XI,
    FS_LOW,
    FS_PAST_T,
    FS_PAST_X,
    FS_PCOEF,
    FS_PTAB_T,
    FS_PTAB_V,
    FS_SCAL,
    FS_TDVAL,
    FS_UPAST,
    FS_X0,
    IS_COLKIND,
    IS_COLREF,
    IS_DIMS,
    IS_ECOL,
    IS_EIDX,
    IS_EISB,
    IS_EOFF,
    IS_KCOL,
    IS_KGRID,
    IS_KIDX,
    IS_KISB,
    IS_KOFF,
    IS_KTHETA,
    IS_KWOFF,
    IS_NL,
    IS_P2COL,
    IS_PKIND,
    IS_PTOFF,
    IS_TDIDX,
    NFS,
    NIS,
    NL_ADDR_DELAY,
    NL_ADDR_RHS,
    NL_L,
    NL_LOOKUPS,
    NL_ON,
    NL_P,
    NL_SCRATCH,
    rhs_scratch,
)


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


def kernel_points(scenario: Scenario) -> int:
    """K of `rhs_scratch`: the most breakpoints of a kernel's weight (or grid points of an
    unknown kernel), at least 2."""
    longest = 2
    for ker in scenario.kernels:
        longest = max(longest, len(ker.weight_xi))
    for u in scenario.unknowns:
        if u.kind == "kernel":
            longest = max(longest, u.grid)
    return longest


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
    param_index = {prm.name: k for k, prm in enumerate(scenario.params)}
    ints, floats = _Segments(NIS, np.int64), _Segments(NFS, np.float64)
    _pack_params(scenario, ints, floats)
    entries = _pack_terms(scenario, param_index, ints, floats)
    kernel_entries = _pack_kernels(scenario, param_index, ints, floats)
    columns = _pack_actions(scenario, param_index, ints, floats)
    _pack_signals(scenario, floats)
    _pack_scalars(scenario, divergence_bound, floats)
    _pack_nonlinear(scenario, ints)
    dims = [
        scenario.states,
        scenario.inputs,
        len(scenario.terms),
        len(scenario.kernels),
        len(scenario.params),
        columns,
        ring_size(history or history_length(scenario)),
        sines,
        jumps,
        int(scenario.forcing is not None),
        int(scenario.input.past is not None),
        len(scenario.initial.past_t),
        entries,
        kernel_entries,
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


def _pack_params(scenario: Scenario, ints: _Segments, floats: _Segments) -> None:
    """The parameters: kind, coefficients (constant, sine) and tables (`IS_PKIND`,
    `FS_PCOEF`, `FS_PTAB_T`, `FS_PTAB_V`, `IS_PTOFF`)."""
    params = scenario.params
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


def _rows_of_entries(owner, n: int, param_index: dict[str, int]):
    """The entries of ``owner.A`` and ``owner.B`` (a term or a kernel) row by row: (offsets
    after each row, columns, is-B flags, coefficients, param indices)."""
    entries = _entry_list(owner.A, n, 0, param_index) + _entry_list(owner.B, n, 1, param_index)
    ends, cols, isb, coefs, idxs = [], [], [], [], []
    for j in range(n):
        for row, col, is_b, c, idx in entries:
            if row == j:
                cols.append(col), isb.append(is_b), coefs.append(c), idxs.append(idx)
        ends.append(len(cols))
    return ends, cols, isb, coefs, idxs


def _pack_terms(
    scenario: Scenario, param_index: dict[str, int], ints: _Segments, floats: _Segments
) -> int:
    """The discrete terms: delays (a parameter's index or a number) and entries grouped by
    (term, row); returns E, the number of entries."""
    n = scenario.states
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
        ends, cols, isb, coefs, idxs = _rows_of_entries(term, n, param_index)
        eoff.extend(len(ecol) + end for end in ends)
        ecol += cols
        eisb += isb
        ec += coefs
        eidx += idxs
    ints.set(IS_TDIDX, tdidx)
    floats.set(FS_TDVAL, tdval)
    ints.set(IS_EOFF, eoff)
    ints.set(IS_ECOL, ecol)
    ints.set(IS_EISB, eisb)
    ints.set(IS_EIDX, eidx)
    floats.set(FS_EC, ec)
    return len(ecol)


def _pack_kernels(
    scenario: Scenario, param_index: dict[str, int], ints: _Segments, floats: _Segments
) -> int:
    """The distributed-delay kernels: bounds, weight tables and entries grouped by (kernel,
    row); returns KE, the number of their entries."""
    n = scenario.states
    koff, kcol, kisb, kc, kidx = [0], [], [], [], []
    kw_xi, kw_v, kw_off = [], [], [0]
    for ker in scenario.kernels:
        ends, cols, isb, coefs, idxs = _rows_of_entries(ker, n, param_index)
        koff.extend(len(kcol) + end for end in ends)
        kcol += cols
        kisb += isb
        kc += coefs
        kidx += idxs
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
    return len(kcol)


def _pack_actions(
    scenario: Scenario, param_index: dict[str, int], ints: _Segments, floats: _Segments
) -> int:
    """The action columns: what each estimates (a parameter or a kernel's grid point) and its
    bounds; returns U, the number of columns."""
    Q = len(scenario.kernels)
    kgrid = np.zeros(Q, dtype=np.int64)
    ktheta = np.full(Q, -1, dtype=np.int64)
    p2col = np.full(len(scenario.params), -1, dtype=np.int64)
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
    floats.set(FS_INV_RANGE, [1.0 / (b - a) for a, b in zip(low, high, strict=True)])
    return len(colkind)


def _pack_signals(scenario: Scenario, floats: _Segments) -> None:
    """The known signals: the forcing W(t) (Remark 1), the initial function and x(0), the
    input's past value."""
    n, p = scenario.states, scenario.inputs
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


def _pack_scalars(scenario: Scenario, divergence_bound: float, floats: _Segments) -> None:
    """`FS_SCAL`: dt, tol, noise std, divergence bound, 1/dt, tol/dt, dt/U (precomputed:
    divisions are slow in the kernels)."""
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


def _pack_nonlinear(scenario: Scenario, ints: _Segments) -> None:
    """The ``IS_NL`` segment: the generated right-hand side's addresses (compiled here, once
    per structure and process) and its lookups (`delay_env.core.nonlinear`)."""
    model = scenario.nonlinear
    if model is None:
        ints.set(IS_NL, [0] * NL_LOOKUPS)
        return
    from ..nonlinear import compile_nonlinear

    compiled = compile_nonlinear(model)
    slots = [0] * NL_LOOKUPS
    slots[NL_ON] = 1
    slots[NL_L] = len(model.lookups)
    slots[NL_P] = len(scenario.params)
    slots[NL_ADDR_DELAY] = compiled.delay_address
    slots[NL_ADDR_RHS] = compiled.rhs_address
    slots[NL_SCRATCH] = rhs_scratch(scenario.states, scenario.inputs, kernel_points(scenario))
    kinds = [0 if kind == "x" else 1 for kind, _, _ in model.lookups]
    entries = [entry for _, entry, _ in model.lookups]
    ints.set(IS_NL, slots + kinds + entries)


def refresh_nonlinear(pi: np.ndarray, scenario: Scenario) -> None:
    """Write this process's addresses of the generated code into packed arrays made in another
    process (an unpickled env): machine-code addresses are only valid where they were taken."""
    model = scenario.nonlinear
    if model is None:
        return
    from ..nonlinear import compile_nonlinear

    compiled = compile_nonlinear(model)
    nl = int(pi[IS_NL])
    pi[nl + NL_ADDR_DELAY] = compiled.delay_address
    pi[nl + NL_ADDR_RHS] = compiled.rhs_address
