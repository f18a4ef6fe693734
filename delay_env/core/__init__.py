"""The one simulation core: history buffer, right-hand side, RK4/Euler steps, batched.

Everything here is a numba-compiled function over flat arrays, so that one call steps a whole
batch (leading axis N; the single environment is N = 1) and per-step Python overhead stays at a
few array constructions.

The plant (``docs/scenarios.md``)::

    x'(t) = sum_terms   A(t) x(t - d_j(t)) + B(t) u(t - d_j(t))            (17), (22), (44)
          + sum_kernels int_lo^hi w(xi) [A x(t - xi) + B u(t - xi)] dxi    (18), (21)
          + W(t)                                                          (Remark 1)

**History.** A ring buffer of M >= ceil(h_max/dt) + 4 grid points (a power of two), shaped
(M, N, 5, n) so that a batch step walks each ring point of all sub-envs contiguously, holds x,
the left and right derivatives of x (they differ where a delayed value jumps, e.g. Example 1's
initial jump seen at t = h), and the prefix integrals P0(t) = int_0^t x and
P1(t) = int_0^t s x(s) ds. Between grid points x is the two-sided cubic Hermite interpolant
(error O(dt^4)); kernels are integrated exactly on that interpolant through P0 and P1
(piecewise-linear weights), and on the input in closed form, so the quadrature keeps the
integrator's order at O(1) cost per kernel. For t <= 0 the initial function is used; x(0) may
jump from the past's value.

**Discontinuities.** A lookup at a delayed time s closer than `tol` to a jump (of x at 0 or of
the input) takes the side of the step's midpoint delayed time `s_ref`, so steps aligned with a
discontinuity keep RK4's order (Example 1 at dt | h).

**Batch step.** The sub-envs of a batch share the scenario and, in lockstep, the grid point:
everything that depends on the time alone (the parameter values, delayed times, Hermite
intervals and weights, entry values, A0 of the affine right-hand side) is computed once per
group of sub-envs at the same grid point, then each phase of the step (RK4's midpoint, its end,
the stored point, the observation) is one short loop over the sub-envs. A single env is a
group of one: it does the same arithmetic as a sub-env of any batch.

**Modules**, each importing only those above it:

- `decorators`: the kernels' compile options (`delay_env.jit.kernel`);
- `layout`: the offsets of the packed arrays (``IS_*``, ``FS_*``, ``D_*``), the history's
  fields (``H_*``), the output row, a sub-env's work row and the shared scratch;
- `packing`: `pack_plant`, a `Scenario` into the int array ``pi`` and the float array ``pf``;
- `history`: the ring buffer's lookups (cubic Hermite), the initial function or recorded past,
  the prefix integrals;
- `inputs`: the input u(t), its derivative and prefix integrals;
- `rhs`: the parameter values and the right-hand side f(t) with d f / d theta;
- `shared`: a batch step's lookups shared by the sub-envs at one grid point;
- `residual`: the switching function Delta = x' - f (32) and its sensitivity (35);
- `observe`: a step's output row, the check of the actions;
- `group_step`: the phases of one group's RK4/Euler step;
- `steppers`: `reset_envs`, `step_envs`, `step_envs_parallel`.

Every name is importable from `delay_env.core` itself.

**For kernels built on the core** (the estimators' update laws, the recorded-data env): the
packed plant is read through `packed_dim` (its ``D_*`` dimensions), `int_segment` and
`float_segment` (where an ``IS_*`` / ``FS_*`` segment starts; the segments' contents are listed
in `layout`), `term_segments`; the model through `param_values_at`, `plant_rhs`,
`residual_and_jacobian_at` / `residual_and_jacobian`, `history_value_at`, `history_prefix_at`,
`history_push_at`, `input_value_at` and `input_prefix_at`. Names with a leading underscore are
the core's own.
"""

from __future__ import annotations

from .history import (
    fill_past,
    history_fill,
    history_prefix,
    history_prefix_at,
    history_push,
    history_push_at,
    history_value,
    history_value_at,
)
from .inputs import input_prefix, input_prefix_at, input_value, input_value_at
from .layout import (
    D_E,
    D_FORC,
    D_KE,
    D_KJ,
    D_KS,
    D_KT,
    D_M,
    D_N,
    D_NPAST,
    D_P,
    D_P_,
    D_PASTW,
    D_Q,
    D_STEPS,
    D_T,
    D_U,
    D_UPAST,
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
    H_P0,
    H_P1,
    H_X,
    H_XDL,
    H_XDR,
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
    IS_P2COL,
    IS_PKIND,
    IS_PTOFF,
    IS_TDIDX,
    MAX_GROUPS,
    NFS,
    NIS,
    OutputLayout,
    float_segment,
    int_segment,
    output_columns,
    output_width,
    packed_dim,
    rhs_scratch,
    shared_sizes,
)
from .observe import batch_outcome, truth_values
from .packing import (
    history_length,
    history_rows,
    pack_plant,
    refresh_nonlinear,
    ring_length,
    ring_size,
    signal_width,
)
from .residual import (
    eval_at_times,
    residual_and_jacobian,
    residual_and_jacobian_at,
    residuals_of_actions,
)
from .rhs import (
    add_forcing,
    forcing_factor,
    param_values,
    param_values_at,
    plant_rhs,
    step_s_refs,
    substitute_theta,
    term_segments,
    work_row_size,
    work_size,
)
from .steppers import reset_envs, step_envs, step_envs_parallel

__all__ = [
    "DIVERGENCE_BOUND",
    "D_E",
    "D_FORC",
    "D_KE",
    "D_KJ",
    "D_KS",
    "D_KT",
    "D_M",
    "D_N",
    "D_NPAST",
    "D_P",
    "D_PASTW",
    "D_P_",
    "D_Q",
    "D_STEPS",
    "D_T",
    "D_U",
    "D_UPAST",
    "FS_EC",
    "FS_FAMP",
    "FS_FW",
    "FS_HIGH",
    "FS_INV_RANGE",
    "FS_KC",
    "FS_KHI",
    "FS_KLO",
    "FS_KW_V",
    "FS_KW_XI",
    "FS_LOW",
    "FS_PAST_T",
    "FS_PAST_X",
    "FS_PCOEF",
    "FS_PTAB_T",
    "FS_PTAB_V",
    "FS_SCAL",
    "FS_TDVAL",
    "FS_UPAST",
    "FS_X0",
    "H_P0",
    "H_P1",
    "H_X",
    "H_XDL",
    "H_XDR",
    "IS_COLKIND",
    "IS_COLREF",
    "IS_DIMS",
    "IS_ECOL",
    "IS_EIDX",
    "IS_EISB",
    "IS_EOFF",
    "IS_KCOL",
    "IS_KGRID",
    "IS_KIDX",
    "IS_KISB",
    "IS_KOFF",
    "IS_KTHETA",
    "IS_KWOFF",
    "IS_P2COL",
    "IS_PKIND",
    "IS_PTOFF",
    "IS_TDIDX",
    "MAX_GROUPS",
    "NFS",
    "NIS",
    "OutputLayout",
    "packed_dim",
    "float_segment",
    "int_segment",
    "add_forcing",
    "batch_outcome",
    "eval_at_times",
    "fill_past",
    "forcing_factor",
    "history_fill",
    "history_length",
    "history_prefix",
    "history_prefix_at",
    "history_push",
    "history_push_at",
    "history_rows",
    "history_value",
    "history_value_at",
    "input_prefix",
    "input_prefix_at",
    "input_value",
    "input_value_at",
    "output_columns",
    "output_width",
    "pack_plant",
    "refresh_nonlinear",
    "param_values",
    "param_values_at",
    "plant_rhs",
    "reset_envs",
    "residual_and_jacobian",
    "residual_and_jacobian_at",
    "residuals_of_actions",
    "rhs_scratch",
    "ring_length",
    "ring_size",
    "shared_sizes",
    "signal_width",
    "step_envs",
    "step_envs_parallel",
    "step_s_refs",
    "substitute_theta",
    "term_segments",
    "truth_values",
    "work_row_size",
    "work_size",
]
