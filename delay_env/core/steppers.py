"""The core's entry points: reset and step a batch of sub-envs (RK4 or Euler), on one core or
spread over all of them (`step_envs_parallel`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..jit import kernel
from .decorators import _hot_inline, _jit
from .group_step import _step_group
from .history import history_push_at
from .layout import (
    D_FORC,
    D_N,
    D_P,
    D_P_,
    D_T,
    D_U,
    FS_SCAL,
    FS_X0,
    H_X,
    H_XDL,
    H_XDR,
    MAX_GROUPS,
    _row_layout,
    _shared_layout,
    float_segment,
    output_columns,
    packed_dim,
    shared_sizes,
)
from .observe import _checked_output, _observe, _observe_constants, truth_values
from .rhs import forcing_factor, param_values_at, plant_rhs, step_s_refs


@_jit
def reset_envs(mask, hist, kstep, sigs, pi, pf, noise, work_all):
    """Reset the sub-envs where mask is true: grid point 0 holds x0 and x'(0+).

    Returns the (N, width) output rows; rows of other sub-envs are NaN."""
    N = mask.shape[0]
    n = packed_dim(pi, D_N)
    p = packed_dim(pi, D_P)
    U = packed_dim(pi, D_U)
    T = packed_dim(pi, D_T)
    P = packed_dim(pi, D_P_)
    out = np.full((N, output_columns(pi)), np.nan)
    dt = pf[float_segment(pi, FS_SCAL)]
    x0_0 = float_segment(pi, FS_X0)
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
        for comp in range(n):
            work[xso + comp] = pf[x0_0 + comp]
            hist[0, i, H_X, comp] = pf[x0_0 + comp]
            hist[0, i, H_XDR, comp] = 0.0
            hist[0, i, H_XDL, comp] = 0.0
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
        forcing = forcing_factor(0.0, pi, pf) if packed_dim(pi, D_FORC) == 1 else 0.0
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


# inlined into the entry points: numba links a separately compiled callee's code into each caller
# and LLVM optimises it again there, so a compiled level between the entry point and the phases
# cost that whole tree once more (two levels: 41 % of `step_envs`' compile)
@_hot_inline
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
