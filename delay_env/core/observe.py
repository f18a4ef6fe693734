"""A step's output row: the observation, the truth, the divergence flag (`OutputLayout`), and the
check of the actions before a step (`_validate`, `batch_outcome`).
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import kernel
from .decorators import _hot_inline, _jit
from .inputs import input_value_at
from .layout import (
    D_FORC,
    D_M,
    D_N,
    D_P,
    D_U,
    FS_FAMP,
    FS_HIGH,
    FS_KHI,
    FS_KLO,
    FS_KW_V,
    FS_KW_XI,
    FS_LOW,
    FS_SCAL,
    H_X,
    H_XDR,
    IS_COLKIND,
    IS_COLREF,
    IS_KGRID,
    IS_KTHETA,
    IS_KWOFF,
    float_segment,
    int_segment,
    output_columns,
    packed_dim,
)


@_hot_inline
def truth_values(pi, pf, pv, pvo, dst, do):
    """dst[do:do+U] = the truth of each action column: its parameter's value in pv[pvo:] (the
    values at the time of interest), or the true kernel weight at its grid point."""
    U = packed_dim(pi, D_U)
    ck0 = int_segment(pi, IS_COLKIND)
    cr0 = int_segment(pi, IS_COLREF)
    kth0 = int_segment(pi, IS_KTHETA)
    kgrid0 = int_segment(pi, IS_KGRID)
    lo0 = float_segment(pi, FS_KLO)
    hi0 = float_segment(pi, FS_KHI)
    kwoff0 = int_segment(pi, IS_KWOFF)
    kxi0 = float_segment(pi, FS_KW_XI)
    kv0 = float_segment(pi, FS_KW_V)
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
    sc = float_segment(pi, FS_SCAL)
    return (
        packed_dim(pi, D_N),
        packed_dim(pi, D_P),
        packed_dim(pi, D_U),
        packed_dim(pi, D_FORC) == 1,
        float_segment(pi, FS_FAMP),
        pf[sc],
        pf[sc + 2],
        pf[sc + 3],
        packed_dim(pi, D_M),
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
    for comp in range(n):
        out[i, o + comp] = hist[b, i, H_X, comp] + noise_std * noise[no + comp]
        out[i, o + n + comp] = hist[b, i, H_XDR, comp] + noise_std * noise[no + n + comp]
    o += 2 * n
    if p > 0:
        input_value_at(sig, so, t, t + 1.0, pi, pf, work, uo)
        for m in range(p):
            out[i, o + m] = work[uo + m]
            out[i, o + p + m] = work[uo + p + m]
    o += 2 * p
    if forcing:
        for comp in range(n):
            out[i, o + comp] = pf[fa0 + comp] * sw
    else:
        for comp in range(n):
            out[i, o + comp] = 0.0
    o += n
    for c in range(U):
        out[i, o + c] = truth[to + c]
    o += U
    for comp in range(n):
        out[i, o + comp] = math.nan
    o += n
    for c in range(U):
        out[i, o + c] = math.nan
    o += U
    out[i, o] = 0.0
    diverged = 0.0
    for comp in range(n):
        v = hist[b, i, H_X, comp]
        if not (abs(v) <= bound):
            diverged = 1.0
    out[i, o + 1] = diverged
    out[i, o + 2] = 0.0
    out[i, o + 3] = -1.0


@_jit
def _validate(mask, theta, pi, pf, out):
    """Mark the first bad action of each sub-env in out (code 1: not finite, 2: out of
    bounds); True when any is bad."""
    N = mask.shape[0]
    U = packed_dim(pi, D_U)
    code_col = out.shape[1] - 2
    low0 = float_segment(pi, FS_LOW)
    high0 = float_segment(pi, FS_HIGH)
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
