"""Gram matrices over windows: the sensitivity Gram G_w and Lemma 1's M_w.

Prefix sums over the samples make every window sum a difference; from them come the report
windows, the singular spans and identifiable_from (package docstring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..plant import Trajectory
from .samples import _Grid, _ModelSizes
from .terms import (
    _impulses,
    _unknown_delays,
)
from .thresholds import (
    TIME_DECIMALS,
)


# =========================================================================================
# Gram matrices over windows
# =========================================================================================
@dataclass(frozen=True)
class _GramSums:
    """Prefix sums of the sensitivity Gram matrix's numerator and denominator.

    Attributes
    ----------
    C : ndarray, shape (K + 1, U, U)
        C[k] = sum over the first k samples of (S D)^T (S D) ds plus the impulses.
    c : ndarray, shape (K + 1,)
        c[k] = sum over the first k samples of s2 ds.
    smooth : ndarray, shape (U, U)
        The numerator over the whole horizon without the impulses.
    impulse_at : list of (sample, tau, j, v, rate)
        The impulses inside the horizon, at their first sample.
    impulse_count : dict of str to int
        Per unknown delay, its impulses.
    """

    C: np.ndarray
    c: np.ndarray
    smooth: np.ndarray
    impulse_at: list
    impulse_count: dict[str, int]


def _gram_sums(trajectory: Trajectory, grid: _Grid, sizes: _ModelSizes, rho: float) -> _GramSums:
    """G_w's numerator sum_k (S D)^T (S D) ds, plus the impulses at their first sample."""
    sc = trajectory.scenario
    names = sc.unknown_names
    U = sc.action_size
    R = sizes.ranges
    # G_w = [sum_k (S D)^T (S D) ds + sum_e R_j ||v_e||^2 / (2 rho) e_j e_j^T] / sum_k s2 ds
    per = np.einsum("kni,knj->kij", sizes.SD, sizes.SD) * grid.ds
    smooth = per.sum(0)
    impulse_count = {name: 0 for name in _unknown_delays(sc)}
    impulse_at = []  # (sample, tau, j, v, rate)
    for tau, j, v, rate in _impulses(trajectory, grid.horizon):
        k = int(np.searchsorted(grid.t, tau - grid.eps, side="left"))
        if k >= grid.K:
            continue
        impulse_at.append((k, tau, j, v, rate))
        # a Dirac impulse v delta(t - tau)/(1 - h'), counted at the resolution rho R_j of the
        # c1 grid: the central difference over +-rho R_j is v / (2 rho) on 2 rho R_j / (1 - h')
        per[k, j, j] += float(v @ v) * R[j] / (2.0 * rho * rate)
        impulse_count[names[j]] += 1
    return _GramSums(
        C=np.concatenate([np.zeros((1, U, U)), np.cumsum(per, axis=0)]),
        c=np.concatenate([[0.0], np.cumsum(sizes.s2 * grid.ds)]),
        smooth=smooth,
        impulse_at=impulse_at,
        impulse_count=impulse_count,
    )


@dataclass(frozen=True)
class _Lemma1Sums:
    """Lemma 1's rows h0(t) D_r and the prefix sums of their normalised Gram M_w.

    Attributes
    ----------
    h0 : ndarray, shape (K, r)
    C : ndarray, shape (K + 1, r, r)
        Prefix sums of (h0 D_r)^T (h0 D_r).
    c : ndarray, shape (K + 1,)
        Prefix sums of s2^2.
    """

    h0: np.ndarray
    C: np.ndarray
    c: np.ndarray


def _lemma1_sums(trajectory: Trajectory, grid: _Grid, sizes: _ModelSizes) -> _Lemma1Sums | None:
    """h0(t) = [<f_1, g_1>, ..., <f_r, g_r>](t) D_r and its sums; None without unknown delays."""
    sc = trajectory.scenario
    names = sc.unknown_names
    delay_names = _unknown_delays(sc)
    r = len(delay_names)
    if not r or sc.rhs:  # Lemma 1's f_j, g_j (33), (35) are sums of linear terms
        return None
    Rr = sizes.ranges[[names.index(d) for d in delay_names]]
    # H0_ij = <f_j(t_i), g_j(t_i)> (Lemma 1), in units of the ranges
    h0 = np.einsum("jkn,jkn->kj", sizes.f_d, sizes.g_d) * Rr[None, :]
    return _Lemma1Sums(
        h0=h0,
        C=np.concatenate([np.zeros((1, r, r)), np.cumsum(np.einsum("ki,kj->kij", h0, h0), 0)]),
        c=np.concatenate([[0.0], np.cumsum(sizes.s2**2)]),
    )


def _identifiable_from(grid: _Grid, gram: _GramSums, tol: float, rcond: float) -> float | None:
    """The first instant after which the cumulative G over [0, t] stays informative."""
    ends = np.arange(1, grid.K + 1)
    ok_cum = _eig_stats(gram.C[ends], gram.c[ends], tol, rcond).informative
    if not ok_cum[-1]:
        return None
    bad = np.flatnonzero(~ok_cum)
    return _time(grid.t[0] if bad.size == 0 else grid.t[bad[-1] + 1])


def _singular_spans(
    grid: _Grid,
    window: float,
    gram: _GramSums,
    lemma1: _Lemma1Sums | None,
    tol: float,
    rcond: float,
) -> tuple[list[tuple[float, float]], list[tuple[float, float]] | None]:
    """The union of the trailing windows [t - T_w, t] whose G_w (and M_w) is not informative."""
    t = grid.t
    ends = np.arange(1, grid.K + 1)
    begin = np.searchsorted(t, t - window - grid.eps, side="left")
    ok_trail = _eig_stats(gram.C[ends] - gram.C[begin], gram.c[ends] - gram.c[begin], tol, rcond)
    singular_spans = _spans_from_windows(t, begin, ~ok_trail.informative)
    if lemma1 is None:
        return singular_spans, None
    okH_trail = _eig_stats(
        lemma1.C[ends] - lemma1.C[begin], lemma1.c[ends] - lemma1.c[begin], tol, rcond
    )
    return singular_spans, _spans_from_windows(t, begin, ~okH_trail.informative)


def _report_spans(grid: _Grid, window: float):
    """The report windows (stride T_w / 2), and the whole horizon last.

    Returns
    -------
    spans : list of (float, float)
    i0, i1 : ndarray of int
        The samples [i0, i1) inside each span.
    """
    horizon, eps, t = grid.horizon, grid.eps, grid.t
    starts = list(np.arange(0.0, max(horizon - window, 0.0) + eps, window / 2))
    if starts[-1] + window < horizon - eps:
        starts.append(horizon - window)
    spans = [(_time(a), _time(min(a + window, horizon))) for a in starts] + [(0.0, horizon)]
    i0 = np.array([np.searchsorted(t, a - eps, side="left") for a, _ in spans])
    i1 = np.array([np.searchsorted(t, b + eps, side="right") for _, b in spans])
    return spans, i0, i1


@dataclass(frozen=True)
class _EigStats:
    """The normalised Gram matrices of W windows and their spectra.

    Attributes
    ----------
    G : ndarray, shape (W, m, m)
    lmin, cond : ndarray, shape (W,)
        lambda_min and lambda_max / lambda_min (inf when lambda_min = 0).
    informative : ndarray of bool, shape (W,)
    """

    G: np.ndarray
    lmin: np.ndarray
    cond: np.ndarray
    informative: np.ndarray


def _eig_stats(num: np.ndarray, den: np.ndarray, tol: float, rcond: float) -> _EigStats:
    """lambda_min, cond and informative flags of G = num / den; num (W, m, m), den (W,)."""
    W, m = num.shape[0], num.shape[-1]
    G = np.zeros_like(num)
    ok = den > 0
    G[ok] = num[ok] / den[ok, None, None]
    G = 0.5 * (G + np.swapaxes(G, 1, 2))
    lam = np.linalg.eigvalsh(G) if W else np.zeros((0, m))
    lmin = np.maximum(lam[:, 0], 0.0)
    lmax = np.maximum(lam[:, -1], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(lmin > 0, lmax / np.where(lmin > 0, lmin, 1.0), np.inf)
    # informative: sqrt(lambda_min) >= tol and sqrt(lambda_min / lambda_max) >= rcond
    informative = (lmax > 0) & (lmin >= tol**2) & (lmin >= rcond**2 * lmax)
    return _EigStats(G=G, lmin=lmin, cond=cond, informative=informative)


def _spans_from_windows(t: np.ndarray, begin: np.ndarray, bad: np.ndarray):
    """Union of the sample ranges [begin[e], e] over the ends e with bad[e], as time spans."""
    K = t.size
    mark = np.zeros(K + 1, dtype=np.int64)
    np.add.at(mark, begin[bad], 1)
    np.add.at(mark, np.flatnonzero(bad) + 1, -1)
    covered = np.cumsum(mark[:K]) > 0
    spans = []
    k = 0
    while k < K:
        if covered[k]:
            j = k
            while j + 1 < K and covered[j + 1]:
                j += 1
            if j > k:  # a window of one instant says nothing
                spans.append((_time(t[k]), _time(t[j])))
            k = j + 1
        else:
            k += 1
    return spans


def _time(value: float) -> float:
    """A grid time without the last bits of floating-point noise (k * dt)."""
    return round(float(value), TIME_DECIMALS)


def _greedy_rows(R: np.ndarray, r: int) -> list[int]:
    """r row indices of R (K, r) chosen by greedy pivoting (largest residual norm first)."""
    X = R.copy()
    chosen: list[int] = []
    for _ in range(r):
        norms = np.einsum("ki,ki->k", X, X)
        norms[chosen] = -1.0
        k = int(np.argmax(norms))
        if norms[k] <= 0:
            return []
        chosen.append(k)
        v = X[k] / math.sqrt(norms[k])
        X = X - np.outer(X @ v, v)
    return sorted(chosen)
