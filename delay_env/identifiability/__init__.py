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

Modules
-------
`report` holds the results and their rendering, `conditions` the rank condition (6) and the
input richness (9)-(10), `terms` the model's terms f_j, g_j along a trajectory, `samples`,
`gram` and `c1` the trajectory analysis, `verdict` its verdict in words, and `analysis` the
entry points `check` and `analyse_trajectory`; `thresholds` names every threshold.
"""

from __future__ import annotations

from .analysis import analyse_trajectory, check
from .conditions import (
    commensurate_base,
    input_richness,
    jump_vectors,
    rank_condition,
    weak_controllability,
)
from .report import IdentifiabilityReport, InputRichness, RankCondition, WindowStats
from .terms import lemma1_matrix, sensitivity_gram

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
