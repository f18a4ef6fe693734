"""Where everything is in the core's flat arrays: the packed plant, the history, the output row,
a sub-env's work row and the scratch a group of sub-envs shares.

**Packed plant.** `pack_plant` turns a `Scenario` into an int array ``pi`` and a float array
``pf``. ``pi[:NIS]`` holds the offsets (into ``pi``) of the int segments ``IS_*``,
``pi[NIS:NIS+NFS]`` the offsets (into ``pf``) of the float segments ``FS_*``::

    pi = [offsets of IS_0 ... IS_18 | offsets of FS_0 ... FS_19 | IS_DIMS | IS_PKIND | ...]
    pf = [FS_SCAL | FS_PCOEF | ... | FS_INV_RANGE]

so segment ``seg`` of ``pi`` starts at ``int_segment(pi, seg) == pi[seg]`` and segment ``seg``
of ``pf`` at ``float_segment(pi, seg) == pi[NIS + seg]``. The segment ``IS_DIMS`` holds the
sizes, read with ``packed_dim(pi, D_*)``. Sizes in the comments: n states, p inputs, T discrete
terms, Q kernels, P parameters, U action columns, E and KE entries of the terms and of the
kernels.

**History.** ``hist`` is (rows, N, 5, n): ring point first, then sub-env, then the field
``H_X`` (x), ``H_XDL`` and ``H_XDR`` (left and right derivatives), ``H_P0`` and ``H_P1`` (the
prefix integrals int_0^t x and int_0^t s x(s) ds), then the state component.
"""

from __future__ import annotations

from .decorators import _hot, _hot_inline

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
IS_NL = 18  # the generated nonlinear right-hand side: NL_* slots, then kind and entry per lookup
NIS = 19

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

# slots of the IS_NL segment (`delay_env.core.nonlinear`)
(
    NL_ON,  # 1 when the scenario has an `rhs`
    NL_L,  # L, its delayed values (lookups)
    NL_P,  # P, the parameters (columns of its d f / d p scratch)
    NL_ADDR_DELAY,  # address of the generated ``delay(l, t, pv)``
    NL_ADDR_RHS,  # address of the generated ``rhs(t, x, y, yd, pv, f, gj, want_jac)``
    NL_SCRATCH,  # offset of its scratch after the right-hand side's own (`rhs_scratch`)
    NL_LOOKUPS,  # first of L kinds (0 state, 1 input), then L entries (component indices)
) = range(7)

# history fields
H_X, H_XDL, H_XDR, H_P0, H_P1 = range(5)

#: default bound on |x| beyond which an episode ends as diverged
DIVERGENCE_BOUND = 1e8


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
    E = max(packed_dim(pi, D_E), 1)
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
    n = packed_dim(pi, D_N)
    Tn = max(packed_dim(pi, D_T) * n, 1)
    E = max(packed_dim(pi, D_E), 1)
    slot = Tn * (6 + 2 * n) + 2 * E + n * n + 1
    islot = 4 * Tn + 1 + 3 * E
    pvo = 0
    sro = max(packed_dim(pi, D_P_), 1)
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
        go_mid + 3 * slot + max(packed_dim(pi, D_U), 1),
        3 * islot,
    )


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


@_hot
def output_columns(pi):
    """Columns of a step's output row (`output_width` for packed arrays)."""
    n = packed_dim(pi, D_N)
    U = packed_dim(pi, D_U)
    return 1 + 3 * n + 2 * packed_dim(pi, D_P) + U + n + U + 4


@_hot
def rhs_scratch(n, p, K):
    """Floats of scratch `plant_rhs` needs after its offset (K: largest kernel breakpoints)."""
    w = n + p
    return 2 * w + 5 * w + max(K, 2) * w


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


@_hot_inline
def int_segment(pi, seg):
    """Where the int segment ``seg`` (an ``IS_*``) of the packed plant starts in ``pi``."""
    return pi[seg]


@_hot_inline
def float_segment(pi, seg):
    """Where the float segment ``seg`` (an ``FS_*``) of the packed plant starts in ``pf``."""
    return pi[NIS + seg]


@_hot_inline
def packed_dim(pi, slot):
    """The packed plant's dimension ``slot`` (a ``D_*``: n, p, U, the number of terms ...)."""
    return pi[pi[IS_DIMS] + slot]
