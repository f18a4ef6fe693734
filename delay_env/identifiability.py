"""Identifiability: can the unknowns (delays and parameters) of a scenario be found at all?

Drakunov, Perruquetti, Richard and Belkoura (2006), sections 1.1, 1.2 and 4. Everything here is
evaluated along one simulated episode (`delay_env.plant.simulate`, true noise-free values) of
the scenario, except the rank condition (6), which is a property of the model alone.

Definitions
-----------
Let theta (U,) be the unknowns in action order, H = theta the truth, r of them delays.
Delta(t, H') = x'(t) - f(t, H') is the switching function (32), f_i(t, h) = A_i x(t - h) +
B_i u(t - h) (33) and g_i(t, h) = A_i x'(t - h) + B_i u'(t - h) (35).

Scale. Every threshold is relative: multiplying x and u by a constant, or changing the unit of
an unknown, changes no number below except the raw c1, and every sum is a time integral divided
by a time integral, so dt and the window length do not set the scale. Each unknown k is measured in
units of its admissible range R_k = max_k - min_k (``D = diag(R)``); every signal quantity is
divided by the size of the model's terms at the same instants,

    s2(t) = ||x'(t)||^2 + sum_i ||A_i x(t - d_i) + B_i u(t - d_i)||^2 + ||f_rest(t)||^2,

one summand per ``[[terms]]`` entry, f_rest the kernels and the forcing (s1 likewise with
1-norms). s2 > 0 at an equilibrium with x != 0 (the terms are not zero, only their sum).

**Sensitivity Gram matrix** (local, linearised identifiability of all unknowns jointly).
S(t) = dDelta/dtheta (n, U) = -df/dtheta, taken from `Trajectory.rhs`; a delay's column is
g (35), so Delta(t, H') ~ S(t) (H' - H) near the truth. Over a window w (samples t_k, each
standing for ds seconds)

    G_w = [ sum_k (S(t_k) D)^T (S(t_k) D) ds + sum_{tau_e in w} R_j ||v_e||^2 / (2 rho) e_j e_j^T ]
          / sum_k s2(t_k) ds                                         (U, U), dimensionless.

The second sum is what samples cannot see: where a delayed signal jumps (x at 0 when x(0)
differs from the initial function, as in Example 1; u at its jumps, the "sufficiently
discontinuous" input of section 1.2), dDelta/dh_j holds a Dirac impulse v_e delta(t - tau_e),
v_e = A_j [x(s+0) - x(s-0)] + B_j [u(s+0) - u(s-0)] at tau_e = s + h_j. It is counted at the
resolution of the c1 grid, rho = min(`radii`): the central difference of Delta over
h_j +- rho R_j is v_e / (2 rho) on an interval of 2 rho R_j (divided by 1 - dh_j/dt for a
time-varying delay). Without it a piecewise-constant input would make every input delay look
unidentifiable, since g = B u'(t - h) = 0 between the jumps.

sqrt(lambda_min(G_w)) is the RMS change of Delta, relative to the RMS size of the terms, that a
move of the unknowns by their full range in the least visible direction produces (to first
order). w is *informative* when sqrt(lambda_min) >= `tol` (default 1e-4) and
sqrt(lambda_min / lambda_max) >= `rcond` (default 1e-6); reported are lambda_min(G_w) and
cond(G_w) = lambda_max / lambda_min.

**Lemma 1** (section 4). For the r unknown delays, H0(t_1, ..., t_r) (r, r) with
H0_ij = <f_j(t_i), g_j(t_i)> (f_j, g_j summed over the terms that use delay j, row by row for
per-equation delays, model 44). Some choice t_1 < ... < t_r in a window makes H0 nonsingular iff
the rows h0(t) = [<f_1, g_1>, ..., <f_r, g_r>](t) stacked over the window have rank r, i.e. iff

    M_w = sum_{t in w} (h0(t) D_r)^T (h0(t) D_r) / sum_{t in w} s2(t)^2      (r, r)

is nonsingular; the same thresholds apply to sqrt(lambda_min(M_w)). Per window the report also
gives the r instants of a best-conditioned choice (greedy pivoting on the stacked rows) and
|det| and cond of the normalised H0 there. H0 is reported as the paper's own test, but the
verdict rests on the sensitivity Gram matrix: <f_j, g_j> = (1/2) d||f_j||^2/dt vanishes
wherever ||f_j|| is stationary even when g_j does not (a rotation: y' = J y(t - h) on a circle
has H0 = 0 while h is identifiable), and Lemma 1 assumes continuously differentiable x and u,
so it does not see jumps.

**Local identifiability constant** (the Identifiability Assumptions of section 4):
||H' - H||_1 <= c1 ||Delta(t, H')||_1 for H' near H. Pointwise in t this fails at every
zero of Delta, so it is taken over windows, with the time average of ||Delta||_1:

    c1_w = sup_{H'} ||H' - H||_1 / mean_{t in w} ||Delta(t, H')||_1          (paper's units)
    c1~_w = sup_{H'} ||D^-1 (H' - H)||_1 / (sum_w ||Delta(t, H')||_1 / sum_w s1(t))  (normalised)

sup over a grid: H' = clip(H + rho D v) for rho in `radii` (default 1, 2 and 5 % of each
range) and v in {-1, 0, 1}^U minus 0 (U <= 4; else the 2U coordinate directions and 4U random
sign vectors). ||Delta(t, H')||_1 is taken as ||Delta(t, H') - Delta(t, H)||_1 (the same when
the model represents the plant exactly; an unknown kernel's grid may not), and across a jump of
a delayed signal, where Delta(t, H') ~ v_e on [tau_e, tau_e + (h'_j - h_j)/(1 - dh_j/dt)),
possibly narrower than the samples, that interval's exact content ||v_e||_1 |h'_j - h_j| is
counted. Infinite (JSON null) when for some H' != H the time average of ||Delta||_1 stays below
1e-9 of the terms' size: another value of the unknowns explains the data as well.

**Singular spans**: the union of the trailing windows [t - T_w, t] (clipped at 0) whose G_w is
not informative: stretches of at least a window (or from the start) where the data do not move
Delta in some direction of the unknowns, so no estimator driven by Delta can learn there.
`h0_singular_spans` likewise with M_w. **identifiable_from**: the first instant t after which
the cumulative G over [0, t] stays informative (Example 1: t = h, where x(t - h) leaves the
constant initial function). **identifiable**: G over the whole analysed horizon is informative
and c1 over it is finite. Spans, windows and identifiable_from have the resolution of the
analysed instants (every ceil(steps / `max_samples`)-th step).

**Rank condition (6)** for commensurate delays (model 5): rank [B(nabla), A(nabla) B(nabla),
..., A^{n-1}(nabla) B(nabla)] = n over R[nabla] (7) (weak controllability), decided exactly with
sympy over the fraction field Q(nabla) (the generic rank). **Input richness (9)-(10)**: for the
jumps s_l of the input, U_l(D) = sum_i [u^{(k-i)}(s_l + 0) - u^{(k-i)}(s_l - 0)] D^i, and
rank [U_0, ..., U_L] = q (for a piecewise-constant input, k = 0: U_l is the jump vector). Both
are reported, not used in the verdict: (6) concerns identification under arbitrary initial
conditions of the whole model (Definition 1), while a scenario fixes its initial function.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from .plant import Trajectory, simulate
from .scenario import load_scenario
from .scenario_types import Entry, Ref, Scenario
from .signals import InputSignal, param_rate, param_value

__all__ = [
    "IdentifiabilityReport",
    "InputRichness",
    "RankCondition",
    "WindowStats",
    "analyse_trajectory",
    "check",
    "commensurate_base",
    "input_richness",
    "jump_vectors",
    "lemma1_matrix",
    "rank_condition",
    "sensitivity_gram",
    "weak_controllability",
]

#: default relative threshold on sqrt(lambda_min) of the normalised Gram matrices
TOL = 1e-4
#: default threshold on sqrt(lambda_min / lambda_max)
RCOND = 1e-6
#: default perturbation radii for c1, fractions of each unknown's range
RADII = (0.01, 0.02, 0.05)
#: a change of Delta below this fraction of the terms' size counts as none (c1 = inf); the
#: simulation's interpolation and rounding errors are far smaller (about 1e-12)
DELTA_FLOOR = 1e-9


# =========================================================================================
# Result types
# =========================================================================================
def _num(value: float | None) -> float | None:
    """A float for JSON: None for None, inf and NaN."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class WindowStats:
    """The identifiability numbers of one window [t_start, t_end] of the episode.

    Attributes
    ----------
    t_start, t_end : float
        The window, seconds.
    gram_min_eig, gram_cond : float
        lambda_min(G_w) and lambda_max / lambda_min of the normalised sensitivity Gram matrix
        (module docstring); cond is inf when lambda_min = 0.
    informative : bool
        Whether G_w passes the thresholds.
    h0_min_eig, h0_cond : float or None
        The same for Lemma 1's M_w; None without unknown delays.
    h0_informative : bool or None
        Whether M_w passes the thresholds (some r instants of the window make H0 nonsingular).
    h0_times : tuple of float or None
        r instants of a best-conditioned H0(t_1, ..., t_r) in the window (None if M_w = 0).
    h0_det, h0_matrix_cond : float or None
        |det| and condition number of the normalised H0 at `h0_times`.
    c1, c1_normalized : float
        The local identifiability constant over the window (inf: Delta vanishes for some
        H' != H of the grid).
    """

    t_start: float
    t_end: float
    gram_min_eig: float
    gram_cond: float
    informative: bool
    h0_min_eig: float | None
    h0_cond: float | None
    h0_informative: bool | None
    h0_times: tuple[float, ...] | None
    h0_det: float | None
    h0_matrix_cond: float | None
    c1: float
    c1_normalized: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "t_start": self.t_start,
            "t_end": self.t_end,
            "gram_min_eig": _num(self.gram_min_eig),
            "gram_cond": _num(self.gram_cond),
            "informative": self.informative,
            "h0_min_eig": _num(self.h0_min_eig),
            "h0_cond": _num(self.h0_cond),
            "h0_informative": self.h0_informative,
            "h0_times": None if self.h0_times is None else list(self.h0_times),
            "h0_det": _num(self.h0_det),
            "h0_matrix_cond": _num(self.h0_matrix_cond),
            "c1": _num(self.c1),
            "c1_normalized": _num(self.c1_normalized),
        }


@dataclass(frozen=True)
class RankCondition:
    """Condition (6): rank [B, AB, ..., A^{n-1} B](nabla) = n over R[nabla] (weak controllability).

    Attributes
    ----------
    rank, n : int
        The generic rank (over the fraction field R(nabla)) and the number of states.
    satisfied : bool
        rank == n.
    base_delay : float or None
        The base delay h of model (5) (None when built from matrices, or all delays are 0).
    multiples : tuple of int
        The multiples i of h present in the model (powers of nabla).
    matrix : str
        [B(nabla), ..., A^{n-1}(nabla) B(nabla)] as sympy prints it.
    minor : str or None
        A nonzero n x n minor (a polynomial in nabla) when satisfied.
    """

    rank: int
    n: int
    satisfied: bool
    base_delay: float | None
    multiples: tuple[int, ...]
    matrix: str
    minor: str | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "rank": self.rank,
            "n": self.n,
            "satisfied": self.satisfied,
            "base_delay": self.base_delay,
            "multiples": list(self.multiples),
            "matrix": self.matrix,
            "minor": self.minor,
        }


@dataclass(frozen=True)
class InputRichness:
    """Condition (9)-(10): rank [U_0(D), ..., U_L(D)] = q.

    Attributes
    ----------
    rank, q : int
        The (generic) rank and the number of input channels.
    satisfied : bool
        rank == q.
    k : int
        The derivative order used in (10) (0: jumps of u itself).
    jump_times : tuple of float
        The points s_l of the singular support (8), when known.
    singular_values : tuple of float
        Of [U_0, ..., U_L] (k = 0) or of its value at the best evaluation point (k > 0).
    """

    rank: int
    q: int
    satisfied: bool
    k: int
    jump_times: tuple[float, ...]
    singular_values: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "rank": self.rank,
            "q": self.q,
            "satisfied": self.satisfied,
            "k": self.k,
            "jump_times": list(self.jump_times),
            "singular_values": [float(v) for v in self.singular_values],
        }


@dataclass
class IdentifiabilityReport:
    """What `check` found. `to_dict` is JSON-serialisable (inf and NaN become null).

    Attributes
    ----------
    scenario : str
    seed : int or None
    unknowns : tuple of str
        Action order.
    horizon : float
        The analysed span [0, horizon], seconds.
    window : float
        T_w, the window length, seconds.
    samples, sample_step : int
        Instants analysed, every `sample_step`-th step of the dt grid.
    identifiable : bool
    reasons : list of str
        Empty when identifiable; else why not, in plain language.
    notes : list of str
        Caveats that do not change the verdict.
    identifiable_from : float or None
        First instant after which the cumulative sensitivity Gram matrix stays informative.
    gram_min_eig, gram_cond : float
        Of the normalised sensitivity Gram matrix over the whole horizon.
    sensitivity : dict of str to float
        Per unknown, sqrt(G_kk) over the whole horizon: the RMS change of Delta relative to
        the terms' size when that unknown alone moves by its full range.
    sensitivity_smooth : dict of str to float
        The same without the jump impulses: what g (35) alone carries.
    impulses : dict of str to int
        Per unknown delay, the jumps of its delayed signals inside the horizon.
    c1, c1_normalized : float
        The local identifiability constant over the whole horizon.
    h0_min_eig : float or None
        lambda_min of Lemma 1's M over the whole horizon (None without unknown delays).
    windows : list of WindowStats
        Windows of length `window`, stride window / 2.
    singular_spans, h0_singular_spans : list of (float, float)
        Where the sensitivity Gram matrix (resp. Lemma 1's M) of every trailing window is
        singular; h0_singular_spans is None without unknown delays.
    rank_condition : RankCondition or None
        None when not applicable (no input, kernels, time-varying or non-commensurate delays).
    input_richness : InputRichness or None
        None when the input has no jumps (or there is no input).
    thresholds : dict
        tol, rcond, radii used.
    """

    scenario: str
    seed: int | None
    unknowns: tuple[str, ...]
    horizon: float
    window: float
    samples: int
    sample_step: int
    identifiable: bool
    reasons: list[str]
    notes: list[str]
    identifiable_from: float | None
    gram_min_eig: float
    gram_cond: float
    sensitivity: dict[str, float]
    sensitivity_smooth: dict[str, float]
    impulses: dict[str, int]
    c1: float
    c1_normalized: float
    h0_min_eig: float | None
    windows: list[WindowStats]
    singular_spans: list[tuple[float, float]]
    h0_singular_spans: list[tuple[float, float]] | None
    rank_condition: RankCondition | None
    input_richness: InputRichness | None
    thresholds: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (``json.dumps`` works; infinite values are null)."""
        return {
            "scenario": self.scenario,
            "seed": self.seed,
            "unknowns": list(self.unknowns),
            "identifiable": self.identifiable,
            "reasons": list(self.reasons),
            "notes": list(self.notes),
            "identifiable_from": _num(self.identifiable_from),
            "horizon": self.horizon,
            "window": self.window,
            "samples": self.samples,
            "gram_min_eig": _num(self.gram_min_eig),
            "gram_cond": _num(self.gram_cond),
            "sensitivity": {k: _num(v) for k, v in self.sensitivity.items()},
            "sensitivity_smooth": {k: _num(v) for k, v in self.sensitivity_smooth.items()},
            "impulses": dict(self.impulses),
            "c1": _num(self.c1),
            "c1_normalized": _num(self.c1_normalized),
            "h0_min_eig": _num(self.h0_min_eig),
            "singular_spans": [[a, b] for a, b in self.singular_spans],
            "h0_singular_spans": None
            if self.h0_singular_spans is None
            else [[a, b] for a, b in self.h0_singular_spans],
            "rank_condition": None
            if self.rank_condition is None
            else self.rank_condition.to_dict(),
            "input_richness": None
            if self.input_richness is None
            else self.input_richness.to_dict(),
            "windows": [w.to_dict() for w in self.windows],
            "thresholds": {
                k: list(v) if isinstance(v, tuple) else v for k, v in self.thresholds.items()
            },
        }

    def format(self) -> str:
        """A readable report: the verdict, the numbers, and what each one means."""
        tol = self.thresholds.get("tol", TOL)
        rcond = self.thresholds.get("rcond", RCOND)
        lines = [
            f"Identifiability of scenario {self.scenario!r} (seed {self.seed}): "
            f"unknowns {', '.join(self.unknowns) or '(none)'}",
            f"analysed [0, {self.horizon:g}] s at {self.samples} instants "
            f"(every {self.sample_step} steps), windows of {self.window:g} s",
            "",
        ]
        if self.identifiable:
            when = (
                ""
                if self.identifiable_from is None
                else f" from t = {self.identifiable_from:.4g} s"
            )
            lines.append(f"VERDICT: identifiable{when}")
        else:
            lines.append("VERDICT: NOT identifiable")
            lines += [f"  - {r}" for r in self.reasons]
        if self.notes:
            lines.append("notes:")
            lines += [f"  - {r}" for r in self.notes]
        lines += [
            "",
            "Sensitivity Gram matrix G = [sum (S D)^T (S D) + jump impulses] / sum s2, "
            "S = dDelta/dtheta (g of eq. 35 for a delay),",
            "  D = diag(ranges), s2 = size of the model's terms; sqrt(lambda_min) = relative change "
            "of Delta for a full-range",
            f"  move in the least visible direction. Informative: sqrt(lambda_min) >= {tol:g} and "
            f"sqrt(lambda_min/lambda_max) >= {rcond:g}.",
            f"  whole horizon: lambda_min = {_fmt(self.gram_min_eig)}, cond = {_fmt(self.gram_cond)}",
            "  per unknown, sqrt(G_kk): "
            + ", ".join(
                f"{k} {_fmt(v)}"
                + (
                    f" ({_fmt(self.sensitivity_smooth[k])} from g, {self.impulses[k]} "
                    f"jump{'s' * (self.impulses[k] != 1)})"
                    if self.impulses.get(k)
                    else ""
                )
                for k, v in self.sensitivity.items()
            ),
            "  identifiable_from (cumulative G informative from then on): "
            + ("never" if self.identifiable_from is None else f"{self.identifiable_from:.4g} s"),
            "  singular spans (no information in a whole window there): "
            + (_spans(self.singular_spans) or "none"),
            "",
            "Lemma 1 (section 4): H0_ij = <f_j(t_i), g_j(t_i)> over the unknown delays; M = "
            "normalised Gram of its rows",
        ]
        if self.h0_singular_spans is None:
            lines.append("  not applicable: no unknown delay")
        else:
            lines += [
                f"  whole horizon: lambda_min(M) = {_fmt(self.h0_min_eig)}",
                "  singular spans: " + (_spans(self.h0_singular_spans) or "none"),
            ]
        lines += [
            "",
            "Local identifiability constant c1 (section 4): ||H' - H||_1 <= c1 mean||Delta(t, H')||_1 "
            f"for H' on a grid at {', '.join(f'{100 * r:g}' for r in self.thresholds.get('radii', RADII))} % "
            "of the ranges",
            f"  whole horizon: c1 = {_fmt(self.c1)} (units of the unknowns per unit of x'), "
            f"normalised c1~ = {_fmt(self.c1_normalized)} (ranges per relative Delta)",
            "",
            "Rank condition (6), weak controllability over R[nabla], commensurate delays (model 5):",
        ]
        rc = self.rank_condition
        if rc is None:
            lines.append("  not applicable (see notes)")
        else:
            base = "" if rc.base_delay is None else f", base delay h = {rc.base_delay:g}"
            lines.append(
                f"  rank {rc.rank} of n = {rc.n}: {'satisfied' if rc.satisfied else 'FAILS'}"
                f"{base}, multiples {list(rc.multiples)}"
            )
            lines.append(f"  [B, AB, ...](nabla) = {rc.matrix}")
            if rc.minor is not None:
                lines.append(f"  a nonzero n x n minor: {rc.minor}")
        lines.append("Input richness (9)-(10), jumps of u (k = 0):")
        ir = self.input_richness
        if ir is None:
            lines.append("  not applicable: the input has no jumps")
        else:
            lines.append(
                f"  rank [U_0 ... U_L] = {ir.rank} of q = {ir.q} over {len(ir.jump_times)} jumps: "
                f"{'satisfied' if ir.satisfied else 'FAILS'}"
            )
        lines += [
            "",
            "windows:   t_start    t_end  lambda_min(G)    cond(G) ok  lambda_min(M)          c1"
            "         c1~",
        ]
        for w in self.windows:
            lines.append(
                f"         {w.t_start:8.3f} {w.t_end:8.3f} {_fmt(w.gram_min_eig):>14} "
                f"{_fmt(w.gram_cond):>10} {'y' if w.informative else 'n':>2} "
                f"{_fmt(w.h0_min_eig):>14} {_fmt(w.c1):>11} {_fmt(w.c1_normalized):>11}"
            )
        return "\n".join(lines)


def _fmt(value: float | None) -> str:
    if value is None:
        return "-"
    if math.isinf(value):
        return "inf"
    if math.isnan(value):
        return "nan"
    return f"{value:.3g}"


def _spans(spans: Sequence[tuple[float, float]]) -> str:
    return ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in spans)


# =========================================================================================
# Evaluating the model's terms along a trajectory
# =========================================================================================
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
    n, p = sc.states, sc.inputs
    names = sc.unknown_names
    delays = _unknown_delays(sc)
    if not delays:
        return []
    jumps = []  # (s, dx (n,), du (p,))
    dx0 = np.asarray(sc.initial.x0, dtype=np.float64) - _past_at_zero(sc)
    if np.any(dx0):
        jumps.append((0.0, dx0, np.zeros(p)))
    if p > 0:
        js, Uj = jump_vectors(trajectory.signal, -sc.h_max, t_end)
        for s, du in zip(js, Uj):
            jumps.append((float(s), np.zeros(n), du))
    if not jumps:
        return []
    grid = trajectory.t
    out: dict = {}
    pcache: dict = {}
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
            if tau < -1e-12 or tau > t_end + 1e-12:
                continue
            at = np.array([max(tau, 0.0)])
            v = np.zeros(n)
            for term in sc.terms:
                for row in range(n):
                    if term.delay[row] != name:
                        continue
                    for c, e in enumerate(term.A[row] if term.A is not None else ()):
                        if e.coefficient != 0.0 and dx[c] != 0.0:
                            v[row] += _entry_series(sc, e, at, pcache)[0] * dx[c]
                    for c, e in enumerate(term.B[row] if term.B is not None else ()):
                        if e.coefficient != 0.0 and du[c] != 0.0:
                            v[row] += _entry_series(sc, e, at, pcache)[0] * du[c]
            pcache.clear()
            if np.any(v):
                key = (round(tau, 12), names.index(name))
                rate = 1.0 - param_rate(par, tau)
                prev = out.get(key)
                out[key] = (tau, names.index(name), v + (prev[2] if prev else 0.0), rate)
    return sorted(out.values(), key=lambda item: (item[0], item[1]))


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
    the normalised form (module docstring).

    Returns
    -------
    ndarray, shape (U, U)
    """
    t = trajectory.t
    t_end = t[-1] if t_end is None else t_end
    steps = np.flatnonzero((t >= t_start - 1e-12) & (t <= t_end + 1e-12))
    _, jac = _rhs_along(trajectory, steps, trajectory.truth[steps])
    S = -jac
    return np.einsum("kni,knj->ij", S, S)


def _exact(value):
    """A sympy number for a matrix entry: floats through their shortest decimal repr."""
    import sympy

    if isinstance(value, sympy.Basic):
        return value
    if isinstance(value, (int, np.integer)):
        return sympy.Integer(int(value))
    return sympy.Rational(repr(float(value)))


def weak_controllability(
    A: Sequence, B: Sequence, *, base_delay: float | None = None, symbol: str = "nabla"
) -> RankCondition:
    """Decide the rank condition (6) exactly: rank [B, AB, ..., A^{n-1} B](nabla) = n over R[nabla].

    A(nabla) = sum_i A_i nabla^i and B(nabla) = sum_i B_i nabla^i (7), nabla the shift by the
    base delay h (model 5). The rank over the ring equals the rank over its fraction field
    R(nabla) (the generic rank), computed with sympy's exact domain matrices over Q(nabla);
    float entries are read through their shortest decimal form (0.1 is 1/10).

    Parameters
    ----------
    A : sequence of array_like, each shape (n, n)
        A_0, ..., A_r (A_i multiplies nabla^i).
    B : sequence of array_like, each shape (n, p)
        B_0, ..., B_r' (any length; may be empty or have p = 0 columns: then the rank is 0).
    base_delay : float, optional
        Recorded in the result.

    Returns
    -------
    RankCondition

    Examples
    --------
    >>> weak_controllability([[[0, 0], [0, 0]]], [[[1], [0]]]).satisfied
    False
    >>> weak_controllability([[[0, 0], [0, 0]], [[0, 0], [1, 0]]], [[[1], [0]]]).rank
    2
    """
    import sympy
    from sympy.polys.matrices import DomainMatrix

    nabla = sympy.Symbol(symbol)
    A_list = [
        sympy.Matrix([[_exact(v) for v in row] for row in np.asarray(a, dtype=object).tolist()])
        for a in A
    ]
    if not A_list:
        raise ValueError("A needs at least A_0")
    n = A_list[0].shape[0]
    for i, a in enumerate(A_list):
        if a.shape != (n, n):
            raise ValueError(f"A[{i}] has shape {a.shape}, expected ({n}, {n})")
    B_rows = []
    for b in B:
        arr = np.asarray(b, dtype=object)
        if arr.ndim != 2 or arr.shape[0] != n:
            raise ValueError(f"every B_i must have shape ({n}, p), got {arr.shape}")
        B_rows.append(arr)
    p = B_rows[0].shape[1] if B_rows else 0
    if any(b.shape[1] != p for b in B_rows):
        raise ValueError("all B_i must have the same number of columns")
    A_nabla = sympy.zeros(n, n)
    for i, a in enumerate(A_list):
        A_nabla += a * nabla**i
    B_nabla = sympy.zeros(n, p)
    for i, b in enumerate(B_rows):
        if p:
            B_nabla += sympy.Matrix([[_exact(v) for v in row] for row in b.tolist()]) * nabla**i
    multiples = tuple(i for i, a in enumerate(A_list) if any(v != 0 for v in a)) + tuple(
        i for i, b in enumerate(B_rows) if p and any(v != 0 for v in b.ravel())
    )
    multiples = tuple(sorted(set(multiples)))
    if p == 0:
        return RankCondition(0, n, False, base_delay, multiples, "[] (no input)", None)
    # (6): [B(nabla), A(nabla) B(nabla), ..., A^{n-1}(nabla) B(nabla)]
    blocks = [B_nabla]
    for _ in range(n - 1):
        blocks.append((A_nabla * blocks[-1]).expand())
    C = sympy.Matrix.hstack(*blocks)
    dm = DomainMatrix.from_Matrix(C).to_field()
    rank = int(dm.rank())
    minor = None
    if rank == n:
        _, pivots = dm.rref()
        sub = DomainMatrix.from_Matrix(C.extract(list(range(n)), list(pivots[:n])))
        minor = str(sympy.factor(sub.to_Matrix().det()))
    return RankCondition(rank, n, rank == n, base_delay, multiples, str(C.tolist()), minor)


def commensurate_base(
    delays: Sequence[float], *, tol: float = 1e-9, max_multiple: int = 100
) -> tuple[float, tuple[int, ...]] | None:
    """The base delay h with every delay an integer multiple of it (model 5), or None.

    The ratios d_i / d_min are approximated by fractions with denominators up to `max_multiple`
    (continued fractions); they must match within `tol` (relative), and every multiple must stay
    <= `max_multiple` (else the delays count as not commensurate: the polynomials in nabla
    would be of impractical degree). h is then the least-squares fit of d_i = m_i h.

    Parameters
    ----------
    delays : sequence of float
        >= 0; zeros have multiple 0.

    Returns
    -------
    (h, multiples) or None
        h is None-free: when every delay is 0, h = 0.0 and all multiples are 0.
    """
    d = np.asarray(delays, dtype=np.float64)
    if np.any(d < 0) or not np.all(np.isfinite(d)):
        raise ValueError("delays must be finite and >= 0")
    positive = d[d > 0]
    if positive.size == 0:
        return 0.0, tuple(0 for _ in d)
    d_min = float(positive.min())
    denominators = []
    for v in positive:
        ratio = float(v) / d_min
        if not ratio <= max_multiple + 0.5:  # also inf, when d_min is subnormal
            return None
        frac = Fraction(ratio).limit_denominator(max_multiple)
        if abs(ratio - float(frac)) > tol * max(1.0, ratio):
            return None
        denominators.append(frac.denominator)
    lcm = 1
    for q in denominators:
        lcm = lcm * q // math.gcd(lcm, q)
    h = d_min / lcm
    ratio = d / h
    if not np.all(np.isfinite(ratio)) or ratio.max() > max_multiple + 0.5:
        return None
    m = np.rint(ratio).astype(np.int64)
    pos = m > 0
    h = float(np.dot(d[pos], m[pos]) / np.dot(m[pos], m[pos]))
    if np.any(np.abs(d - m * h) > tol * np.maximum(1.0, d)):
        return None
    return h, tuple(int(v) for v in m)


def rank_condition(
    scenario: Scenario | str | dict, *, tol: float = 1e-9, max_multiple: int = 100
) -> tuple[RankCondition | None, str]:
    """Condition (6) for a scenario whose delays are constant and commensurate.

    Every delay (numeric, a known parameter, or an unknown one at its true value) must be
    constant in time; they are written as multiples of a base delay h by `commensurate_base`,
    and row j of a term with per-equation delays (model 44) goes to the power of its own delay.

    Returns
    -------
    (RankCondition or None, str)
        None with the reason when (6) does not apply: no input (p = 0: identifiability can then
        only come from the initial function), distributed delays (section 1.1 gives conditions
        1-2 for them), time-varying delays or matrix entries, or delays that are not
        commensurate; the string says which, or summarises the result.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if sc.inputs == 0:
        return None, (
            "rank condition (6) not applicable: no input (p = 0); identifiability can only "
            "come from the initial function"
        )
    if sc.kernels:
        return None, (
            "rank condition (6) not applicable: distributed delays (model 18/21); section 1.1's "
            "conditions 1-2 cover them"
        )

    def constant(ref) -> float | None:
        if isinstance(ref, str):
            p = sc.param(ref)
            return float(p.value) if p.kind == "constant" else None
        return float(ref)

    rows = []  # (delay value, term, row)
    for term in sc.terms:
        for e in [e for m in (term.A or ()) for e in m] + [e for m in (term.B or ()) for e in m]:
            if e.param is not None and constant(e.param) is None:
                return None, (
                    f"rank condition (6) not applicable: the matrix entry {e.param} varies in time"
                )
        for j, ref in enumerate(term.delay):
            d = constant(ref)
            if d is None:
                return None, f"rank condition (6) not applicable: the delay {ref} varies in time"
            rows.append((d, term, j))
    if not rows:
        return None, "rank condition (6) not applicable: the model has no terms"
    base = commensurate_base([r[0] for r in rows], tol=tol, max_multiple=max_multiple)
    if base is None:
        shown = ", ".join(f"{v:g}" for v in sorted({r[0] for r in rows}))
        return None, (
            f"rank condition (6) not applicable: the delays {shown} are not commensurate "
            f"(no base delay with multiples <= {max_multiple} within a relative {tol:g})"
        )
    h, mult = base
    n, p = sc.states, sc.inputs
    top = max(mult)
    A = [[[0.0] * n for _ in range(n)] for _ in range(top + 1)]
    B = [[[0.0] * p for _ in range(n)] for _ in range(top + 1)]

    def value(e: Entry) -> float:
        return e.coefficient * (1.0 if e.param is None else constant(e.param))

    for (d, term, j), m in zip(rows, mult):
        if term.A is not None:
            for c, e in enumerate(term.A[j]):
                A[m][j][c] += value(e)
        if term.B is not None:
            for c, e in enumerate(term.B[j]):
                B[m][j][c] += value(e)
    result = weak_controllability(A, B, base_delay=h if h > 0 else None)
    verdict = "satisfied" if result.satisfied else "fails"
    return result, (
        f"rank condition (6) {verdict}: rank {result.rank} of n = {n} over R[nabla], "
        f"base delay h = {h:g}"
    )


def jump_vectors(signal: InputSignal, t_start: float, t_end: float):
    """The jumps of a realised input on [t_start, t_end]: the points s_l of (8) and the jump
    vectors u(s_l + 0) - u(s_l - 0) of (10) with k = 0.

    Parameters
    ----------
    signal : InputSignal
        A realised input (``Trajectory.signal``). Its piecewise-constant part jumps at
        ``jump_t``; with ``past`` set, u jumps at 0 from ``past`` to u(0) and the jumps before 0
        are hidden. Sines are continuous.
    t_start, t_end : float
        The span, seconds (the trajectory on [0, T] depends on u on [-h_max, T]).

    Returns
    -------
    times : ndarray, shape (L+1,)
    U : ndarray, shape (L+1, p)
    """
    p = signal.channels
    times: set[float] = set()
    for m in range(p):
        for tj in signal.jump_t[m]:
            if (
                math.isfinite(tj)
                and t_start <= tj <= t_end
                and not (signal.past is not None and tj < 0)
            ):
                times.add(float(tj))
    if signal.past is not None and t_start <= 0.0 <= t_end:
        times.add(0.0)
    ts = np.asarray(sorted(times), dtype=np.float64)
    U = np.zeros((ts.size, p))
    for a, s in enumerate(ts):
        if s == 0.0 and signal.past is not None:
            U[a] = np.asarray(signal.value(0.0)) - signal.past
            continue
        for m in range(p):
            idx = np.flatnonzero(signal.jump_t[m] == s)
            if idx.size:
                q = int(idx[0])
                prev = signal.jump_v[m, q - 1] if q > 0 else 0.0
                U[a, m] = signal.jump_v[m, q] - prev
    keep = np.any(U != 0.0, axis=1)
    return ts[keep], U[keep]


def input_richness(jumps, *, times: Sequence[float] = (), rtol: float = 1e-9) -> InputRichness:
    """Condition (9): rank [U_0(D), ..., U_L(D)] = q, U_l(D) from (10).

    Parameters
    ----------
    jumps : array_like, shape (L+1, q) or (L+1, k+1, q)
        Shape (L+1, q): the jump vectors u(s_l + 0) - u(s_l - 0) (k = 0, piecewise-constant
        input). Shape (L+1, k+1, q): ``jumps[l, m]`` is the jump of u^{(m)} at s_l, and
        U_l(D) = sum_{i=0..k} jumps[l, k - i] D^i.
    times : sequence of float, optional
        The s_l, recorded in the result.
    rtol : float
        Singular values below rtol * the largest count as zero (scale-invariant). For k > 0 the
        generic rank over R[D] is the largest rank at a few fixed evaluation points D.

    Returns
    -------
    InputRichness
    """
    J = np.asarray(jumps, dtype=np.float64)
    if J.ndim == 2:
        J = J[:, None, :]
    if J.ndim != 3:
        raise ValueError(f"jumps must have shape (L+1, q) or (L+1, k+1, q), got {np.shape(jumps)}")
    L1, k1, q = J.shape
    k = k1 - 1
    points = (0.0,) if k == 0 else (0.0, 0.7390851, -1.6180339, 2.7182818, -0.3183099)
    best_rank, best_sv = 0, np.zeros(0)
    for D in points:
        # (10): U_l(D) = sum_i [u^{(k-i)}(s_l+0) - u^{(k-i)}(s_l-0)] D^i
        Ul = sum(J[:, k - i, :] * D**i for i in range(k + 1))  # (L+1, q)
        sv = np.linalg.svd(Ul.T, compute_uv=False) if L1 else np.zeros(0)
        rank = int(np.sum(sv > rtol * sv.max())) if sv.size and sv.max() > 0 else 0
        if rank > best_rank or best_sv.size == 0:
            best_rank, best_sv = rank, sv
    return InputRichness(
        best_rank,
        q,
        best_rank == q,
        k,
        tuple(float(s) for s in times),
        tuple(float(s) for s in best_sv),
    )


# =========================================================================================
# The analysis
# =========================================================================================
def _eig_stats(num: np.ndarray, den: np.ndarray, tol: float, rcond: float):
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
    informative = (lmax > 0) & (lmin >= tol**2) & (lmin >= rcond**2 * lmax)
    return G, lmin, cond, informative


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
    return round(float(value), 10)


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


def _directions(U: int, rng: np.random.Generator) -> np.ndarray:
    """Perturbation directions v for the c1 grid, shape (count, U)."""
    if U <= 4:
        grid = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * U, indexing="ij")).reshape(U, -1).T
        return grid[np.any(grid != 0, axis=1)]
    eye = np.eye(U)
    return np.vstack([eye, -eye, rng.choice([-1.0, 1.0], size=(4 * U, U))])


def check(
    scenario: Scenario | str | dict,
    *,
    seed: int | None = 0,
    duration: float | None = None,
    window: float | None = None,
    tol: float = TOL,
    rcond: float = RCOND,
    radii: Sequence[float] = RADII,
    max_samples: int = 2000,
    max_steps: int = 20_000,
) -> IdentifiabilityReport:
    """Can the unknowns of this scenario be found at all? Simulate one episode and analyse it.

    Parameters
    ----------
    scenario : Scenario, str or dict
        Anything `load_scenario` takes. Needs the true values (not a masked scenario).
    seed : int, optional
        The episode seed (it draws a random input exactly as ``env.reset(seed=seed)``).
    duration : float, optional
        Horizon to analyse, seconds (default the scenario's), capped at ``max_steps * dt``.
    window : float, optional
        T_w, seconds. Default: max(longest true unknown delay, horizon / 20, 10 dt), at most
        horizon / 2 (horizon / 10 without unknown delays).
    tol, rcond : float
        A normalised Gram matrix is informative when sqrt(lambda_min) >= tol and
        sqrt(lambda_min / lambda_max) >= rcond (module docstring).
    radii : sequence of float
        Perturbation radii of the c1 grid, fractions of each unknown's range.
    max_samples : int
        At most this many analysed instants (every ceil((steps+1)/max_samples)-th grid step).
    max_steps : int
        At most this many simulated steps.

    Returns
    -------
    IdentifiabilityReport
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    for u in sc.unknowns:  # a masked scenario (an estimator's view) has no truth to analyse
        if u.kind == "param":
            _param_series(sc, u.name, np.zeros(1))
        elif not all(math.isfinite(v) for v in sc.kernel(u.name).weight_value):
            raise ValueError(
                f"kernel {u.name} is hidden (a masked scenario): identifiability needs the truth"
            )
    horizon = sc.duration if duration is None else float(duration)
    if not horizon > 0:
        raise ValueError(f"duration must be > 0, got {duration!r}")
    horizon = min(horizon, max_steps * sc.dt)
    trajectory = simulate(sc, seed=seed, duration=horizon)
    return analyse_trajectory(
        trajectory,
        seed=seed,
        window=window,
        tol=tol,
        rcond=rcond,
        radii=radii,
        max_samples=max_samples,
    )


def analyse_trajectory(
    trajectory: Trajectory,
    *,
    seed: int | None = None,
    window: float | None = None,
    tol: float = TOL,
    rcond: float = RCOND,
    radii: Sequence[float] = RADII,
    max_samples: int = 2000,
) -> IdentifiabilityReport:
    """`check` on an already simulated trajectory.

    Parameters
    ----------
    trajectory : Trajectory
        From `delay_env.simulate` (true values); the whole of it is analysed.
    seed : int, optional
        Only recorded in the report.
    window, tol, rcond, radii, max_samples
        As in `check`.

    Returns
    -------
    IdentifiabilityReport
    """
    sc = trajectory.scenario
    p, U = sc.inputs, sc.action_size
    names = sc.unknown_names
    t_all = trajectory.t
    horizon = float(t_all[-1])
    radii = tuple(float(r) for r in radii)
    if not radii or min(radii) <= 0:
        raise ValueError(f"radii must be positive fractions of the ranges, got {radii!r}")
    thresholds = {"tol": tol, "rcond": rcond, "radii": radii}
    step = max(1, math.ceil((t_all.size - 1) / max_samples))
    steps = np.arange(0, t_all.size, step, dtype=np.int64)
    t = t_all[steps]
    K = t.size
    ds = step * sc.dt  # the time each sample stands for
    delay_names = _unknown_delays(sc)
    r = len(delay_names)
    truth = trajectory.truth[steps]
    if window is None:
        longest = max(
            (float(np.max(trajectory.truth[:, names.index(d)])) for d in delay_names), default=0.0
        )
        if r:
            window = min(max(longest, horizon / 20, 10 * sc.dt), horizon / 2)
        else:
            window = max(horizon / 10, 10 * sc.dt)
    if not window > 0:
        raise ValueError(f"window must be > 0, got {window!r}")
    window = float(min(window, horizon)) if horizon > 0 else float(window)
    notes: list[str] = []
    if horizon < sc.duration - 0.5 * sc.dt:
        notes.append(f"analysed the first {horizon:g} s of the {sc.duration:g} s episode")

    if U == 0:
        return IdentifiabilityReport(
            sc.name,
            seed,
            (),
            horizon,
            window,
            K,
            step,
            True,
            [],
            notes + ["the scenario has no unknowns: nothing to identify"],
            0.0,
            math.nan,
            math.nan,
            {},
            {},
            {},
            math.nan,
            math.nan,
            None,
            [],
            [],
            None,
            None,
            None,
            thresholds,
        )

    # ---- the terms, their size s2, and the sensitivity S = dDelta/dtheta ---------------
    terms, f_d, g_d = _terms_along(trajectory, t)
    f_rhs, jac = _rhs_along(trajectory, steps, truth)
    S = -jac  # (K, n, U); a delay's column is g (35)
    xdot = trajectory.xdot[steps]
    rest = f_rhs - terms.sum(axis=0)  # kernels and forcing
    s2 = (xdot**2).sum(1) + (terms**2).sum(axis=(0, 2)) + (rest**2).sum(1)
    s1 = np.abs(xdot).sum(1) + np.abs(terms).sum(axis=(0, 2)) + np.abs(rest).sum(1)
    R = _ranges(sc)
    SD = S * R[None, None, :]
    # G_w numerator: sum_k (S D)^T (S D) ds, plus the impulses at their first sample
    per = np.einsum("kni,knj->kij", SD, SD) * ds
    smooth = per.copy()
    rho = min(radii)
    impulses = _impulses(trajectory, horizon)
    impulse_count = {name: 0 for name in delay_names}
    impulse_at = []  # (sample, tau, j, v, rate)
    for tau, j, v, rate in impulses:
        k = int(np.searchsorted(t, tau - 1e-9 * max(1.0, horizon), side="left"))
        if k >= K:
            continue
        impulse_at.append((k, tau, j, v, rate))
        # a Dirac impulse v delta(t - tau)/(1 - h'), counted at the resolution rho R_j of the
        # c1 grid: the central difference over +-rho R_j is v / (2 rho) on 2 rho R_j / (1 - h')
        per[k, j, j] += float(v @ v) * R[j] / (2.0 * rho * rate)
        impulse_count[names[j]] += 1
    C = np.concatenate([np.zeros((1, U, U)), np.cumsum(per, axis=0)])
    c = np.concatenate([[0.0], np.cumsum(s2 * ds)])
    ends = np.arange(1, K + 1)

    # Lemma 1 rows h0(t) D_r (K, r) and their normalised Gram M_w
    if r:
        Rr = R[[names.index(d) for d in delay_names]]
        h0 = np.einsum("jkn,jkn->kj", f_d, g_d) * Rr[None, :]
        CH = np.concatenate([np.zeros((1, r, r)), np.cumsum(np.einsum("ki,kj->kij", h0, h0), 0)])
        cH = np.concatenate([[0.0], np.cumsum(s2**2)])

    # ---- cumulative Gram over [0, t]: identifiable_from --------------------------------
    _, _, _, ok_cum = _eig_stats(C[ends], c[ends], tol, rcond)
    identifiable_from = None
    if ok_cum[-1]:
        bad = np.flatnonzero(~ok_cum)
        identifiable_from = _time(t[0] if bad.size == 0 else t[bad[-1] + 1])

    # ---- trailing windows [t - T_w, t]: singular spans ---------------------------------
    eps = 1e-9 * max(1.0, horizon)
    begin = np.searchsorted(t, t - window - eps, side="left")
    _, _, _, ok_trail = _eig_stats(C[ends] - C[begin], c[ends] - c[begin], tol, rcond)
    singular_spans = _spans_from_windows(t, begin, ~ok_trail)
    h0_singular_spans = None
    if r:
        _, _, _, okH_trail = _eig_stats(CH[ends] - CH[begin], cH[ends] - cH[begin], tol, rcond)
        h0_singular_spans = _spans_from_windows(t, begin, ~okH_trail)

    # ---- report windows (stride T_w / 2), and the whole horizon last -------------------
    starts = list(np.arange(0.0, max(horizon - window, 0.0) + eps, window / 2))
    if starts[-1] + window < horizon - eps:
        starts.append(horizon - window)
    spans = [(_time(a), _time(min(a + window, horizon))) for a in starts] + [(0.0, horizon)]
    i0 = np.array([np.searchsorted(t, a - eps, side="left") for a, _ in spans])
    i1 = np.array([np.searchsorted(t, b + eps, side="right") for _, b in spans])
    Gw, lmin_w, cond_w, ok_w = _eig_stats(C[i1] - C[i0], c[i1] - c[i0], tol, rcond)
    if r:
        _, lminH_w, condH_w, okH_w = _eig_stats(CH[i1] - CH[i0], cH[i1] - cH[i0], tol, rcond)

    # ---- c1 on a grid around the truth -------------------------------------------------
    low, high = _bounds(sc)
    a_rows, dr_rows, dn_rows = [], [], []
    directions = _directions(U, np.random.default_rng(0))
    for radius in radii:
        for v in directions:
            theta = np.clip(truth + radius * R * v, low, high)
            dtheta = theta - truth
            if not np.any(dtheta):
                continue
            f_pert, _ = _rhs_along(trajectory, steps, theta)
            # ||Delta(t, H') - Delta(t, H)||_1 = ||f(t, H) - f(t, H')||_1, i.e. ||Delta(t, H')||_1
            # when the model represents the plant exactly (Delta(t, H) = 0)
            a_k = np.abs(f_rhs - f_pert).sum(1)
            if impulse_at:
                # a jump of a delayed signal makes Delta(t, H') ~ v on [tau, tau + dh_j/(1 - h'))
                # (narrower than the samples, possibly): count its exact 1-norm content there
                inside = np.zeros(K, dtype=bool)
                extra = np.zeros(K)
                for k, tau, j, v, rate in impulse_at:
                    if dtheta[k, j] == 0.0:
                        continue
                    lo, hi = sorted((tau, tau + dtheta[k, j] / rate))
                    inside |= (t >= lo - eps) & (t < hi - eps)
                    extra[k] += float(np.abs(v).sum()) * (hi - lo) / ds
                a_k = np.where(inside, 0.0, a_k) + extra
            a_rows.append(a_k)
            dr_rows.append(np.abs(dtheta).sum(1))  # ||H' - H||_1
            dn_rows.append(np.abs(dtheta / R).sum(1))  # ||D^-1 (H' - H)||_1

    def prefix(rows):
        arr = np.asarray(rows, dtype=np.float64).reshape(len(rows), K)
        return np.concatenate([np.zeros((len(rows), 1)), np.cumsum(arr, axis=1)], axis=1)

    A1, Dr, Dn = prefix(a_rows), prefix(dr_rows), prefix(dn_rows)
    cs1 = np.concatenate([[0.0], np.cumsum(s1)])

    def c1_over(j0: int, j1: int) -> tuple[float, float]:
        if not a_rows or j1 <= j0:
            return math.nan, math.nan
        a = A1[:, j1] - A1[:, j0]  # sum over the window of ||Delta(t, H')||_1
        floor = DELTA_FLOOR * (cs1[j1] - cs1[j0])
        if np.any(a <= floor):
            return math.inf, math.inf
        # c1_w = ||H' - H||_1 / mean_w ||Delta(t, H')||_1 (section 4), sup over the grid
        with np.errstate(over="ignore", divide="ignore"):  # a denormal Delta: c1 = inf
            raw = np.max((Dr[:, j1] - Dr[:, j0]) / a)
            normed = np.max((Dn[:, j1] - Dn[:, j0]) / a * (cs1[j1] - cs1[j0]) / (j1 - j0))
        return float(raw), float(normed)

    windows = []
    for w, (a, b) in enumerate(spans[:-1]):
        c1w, c1nw = c1_over(i0[w], i1[w])
        h0_times = h0_det = h0_mcond = None
        if r:
            block = h0[i0[w] : i1[w]]
            sel = _greedy_rows(block, r)
            if sel:
                scale = math.sqrt(float(np.mean(s2[i0[w] : i1[w]] ** 2)))
                rows = block[sel] / scale
                h0_times = tuple(_time(v) for v in t[i0[w] : i1[w]][sel])
                h0_det = float(abs(np.linalg.det(rows)))
                h0_mcond = float(np.linalg.cond(rows))
        windows.append(
            WindowStats(
                a,
                b,
                float(lmin_w[w]),
                float(cond_w[w]),
                bool(ok_w[w]),
                float(lminH_w[w]) if r else None,
                float(condH_w[w]) if r else None,
                bool(okH_w[w]) if r else None,
                h0_times,
                h0_det,
                h0_mcond,
                c1w,
                c1nw,
            )
        )
    c1, c1n = c1_over(0, K)
    G_all, lmin_all, cond_all, ok_all = Gw[-1], float(lmin_w[-1]), float(cond_w[-1]), bool(ok_w[-1])
    total_s2 = c[-1]
    G_smooth = smooth.sum(0) / total_s2 if total_s2 > 0 else np.zeros((U, U))
    sensitivity = {name: math.sqrt(max(float(G_all[k, k]), 0.0)) for k, name in enumerate(names)}
    sensitivity_smooth = {
        name: math.sqrt(max(float(G_smooth[k, k]), 0.0)) for k, name in enumerate(names)
    }
    h0_min_all = float(lminH_w[-1]) if r else None

    # ---- conditions (6) and (9)-(10) ---------------------------------------------------
    try:
        rank_result, rank_note = rank_condition(sc)
    except ImportError:
        rank_result, rank_note = None, "rank condition (6) not checked: sympy is not installed"
    notes.append(rank_note)
    richness = None
    if p > 0:
        js, Uj = jump_vectors(trajectory.signal, -sc.h_max, horizon)
        if js.size:
            richness = input_richness(Uj, times=js)
            notes.append(
                f"input richness (9)-(10): the {js.size} jumps of u on [-{sc.h_max:g}, "
                f"{horizon:g}] span {richness.rank} of the q = {p} input directions "
                f"({'satisfied' if richness.satisfied else 'fails'})"
            )

    # ---- verdict -----------------------------------------------------------------------
    identifiable = bool(ok_all and identifiable_from is not None and math.isfinite(c1))
    reasons: list[str] = []
    u_past = trajectory.signal.value(np.linspace(-sc.h_max, 0.0, 65)) if p > 0 else np.zeros((1, 0))
    state_zero = not np.any(trajectory.x) and not np.any(np.asarray(sc.initial.past_x))
    input_zero = p == 0 or (not np.any(trajectory.u) and not np.any(u_past))
    rms_terms = math.sqrt(float(np.mean(s2)))
    at_rest = rms_terms > 0 and math.sqrt(float(np.mean((xdot**2).sum(1)))) <= tol * rms_terms
    past_constant = len(set(sc.initial.past_x)) == 1 and not np.any(
        np.asarray(sc.initial.x0) - _past_at_zero(sc)
    )
    input_constant = p == 0 or (
        not np.any(trajectory.udot)
        and richness is None
        and not np.any(u_past - u_past[:1])
        and not np.any(trajectory.u - u_past[:1])
    )
    true_delays = [float(truth[0, names.index(d)]) for d in delay_names]
    if not identifiable:
        explained: list[str] = []
        if state_zero and input_zero:
            what = ", ".join(names)
            reasons.append(
                f"the state stays at 0 and there is no input: Delta does not depend on {what} "
                "(x ≡ 0)"
                if p == 0
                else "the state stays at 0 and the input is identically 0: Delta does not depend on "
                f"{what} (x ≡ 0, u ≡ 0)"
            )
            explained = list(names)
        elif at_rest and past_constant and input_constant and delay_names:
            reasons.append(
                (
                    "constant input at equilibrium: "
                    if p > 0
                    else "the state rests at an equilibrium without input: "
                )
                + "x' ≡ 0 and every delayed value x(t - h), u(t - h) equals the current one, so "
                f"Delta does not depend on the delays {', '.join(delay_names)} (g ≡ 0, eq. 35)"
            )
            explained = list(delay_names)
        if not ok_all:
            zero = [name for name in names if sensitivity[name] < tol]
            late = [
                d
                for d in delay_names
                if d in zero
                and d not in explained
                and float(np.min(trajectory.truth[:, names.index(d)])) >= horizon
                and len(set(sc.initial.past_x)) == 1
            ]
            if late:
                reasons.append(
                    f"the episode ({horizon:g} s) ends before t = {', '.join(late)}: the delayed "
                    "state never leaves the constant initial function, so Delta does not depend "
                    "on " + ", ".join(late)
                )
            zero_delays = [d for d in zero if d in delay_names and d not in explained + late]
            if zero_delays:
                what = ", ".join(zero_delays)
                reasons.append(
                    f"Delta does not depend on the delay{'s' * (len(zero_delays) > 1)} {what} over "
                    "the whole episode: g = A x'(t - h) + B u'(t - h) (35) vanishes along the "
                    "trajectory and no delayed signal jumps"
                )
            zero_other = [k for k in zero if k not in delay_names and k not in explained]
            if zero_other:
                reasons.append(
                    f"Delta does not depend on {', '.join(zero_other)} over the whole episode: "
                    "the signals they multiply vanish along the trajectory"
                )
            if not zero:
                _, vec = np.linalg.eigh(G_all)
                v = vec[:, 0] / np.abs(vec[:, 0]).max()
                big = [k for k in np.argsort(-np.abs(v)) if abs(v[k]) >= 0.1]
                combo = " ".join(f"{v[k]:+.2f}·{names[k]}" for k in big)
                reasons.append(
                    f"the effects of {', '.join(names[k] for k in big)} on Delta cannot be told "
                    "apart over the whole episode: the sensitivity Gram matrix is singular "
                    f"along {combo} (in units of the ranges)"
                )
        elif not math.isfinite(c1):
            reasons.append(
                "Delta vanishes over the whole episode for some H' != H near the truth "
                "(c1 = inf): another value of the unknowns explains the data as well"
            )
        if not np.any(ok_w):
            reasons.append(
                "the sensitivity Gram matrix (eq. 35) is singular over the whole episode"
            )
        if r and not np.any(okH_w):
            reasons.append("H0 (Lemma 1) is singular over the whole episode")
        if (
            rank_result is not None
            and rank_result.satisfied
            and r == U
            and len(set(true_delays)) == r
        ):
            # Definition 1 identifies all of r, A_i, B_i, h_i: with known matrices, the delays
            notes.append(
                "the rank condition (6) holds, so a sufficiently rich input (section 1.2, e.g. "
                "piecewise constant) would make the delays identifiable: this input and initial "
                "function are not rich enough"
            )
    else:
        if identifiable_from is not None and identifiable_from > t[0]:
            longest = max(true_delays, default=0.0)
            why = (
                ": until t = h the delayed state x(t - h) is the constant initial function, "
                "so g = 0 (35)"
                if len(set(sc.initial.past_x)) == 1
                and delay_names
                and identifiable_from <= longest + 2 * ds
                else ""
            )
            notes.append(
                f"before t = {identifiable_from:.4g} s the data do not determine the unknowns "
                f"yet{why}"
            )
        if math.sqrt(lmin_all) < 100 * tol:
            notes.append(
                f"weakly identifiable: the least visible direction moves Delta by only "
                f"{math.sqrt(lmin_all):.2g} of the terms' size; expect slow convergence and "
                "sensitivity to noise"
            )
        if r and not np.any(okH_w):
            notes.append(
                "Lemma 1's sufficient condition (H0 nonsingular) is not met anywhere, but the "
                "sensitivity Gram matrix shows local identifiability"
            )
    jump_only = [d for d in delay_names if sensitivity_smooth[d] < tol and impulse_count[d] > 0]
    if jump_only:
        notes.append(
            f"g (35) vanishes between the jumps for {', '.join(jump_only)}: the information "
            "comes from the jumps of the delayed signals (section 1.2); an estimator driven by "
            "g (Algorithm A, eq. 36) only gets it at those instants, and Lemma 1 (which assumes "
            "continuously differentiable signals) does not see it"
        )
    # a delay shorter than the step: samples dt apart cannot resolve it, whatever the Gram says
    short = [(d, float(np.min(trajectory.truth[:, names.index(d)]))) for d in delay_names]
    short = [(d, v) for d, v in short if 0.0 < v < sc.dt]
    if short:
        identifiable = False
        what = ", ".join(f"{d} = {v:g} s" for d, v in short)
        reasons.insert(
            0,
            f"the delay{'s' * (len(short) > 1)} {what} {'are' if len(short) > 1 else 'is'}"
            f" shorter than the step dt = {sc.dt:g} s: samples dt apart cannot resolve "
            "it (make dt at most the shortest delay)",
        )
    return IdentifiabilityReport(
        sc.name,
        seed,
        names,
        horizon,
        window,
        K,
        step,
        identifiable,
        reasons,
        notes,
        identifiable_from,
        lmin_all,
        cond_all,
        sensitivity,
        sensitivity_smooth,
        impulse_count,
        c1,
        c1n,
        h0_min_all,
        windows,
        singular_spans,
        h0_singular_spans,
        rank_result,
        richness,
        thresholds,
    )
