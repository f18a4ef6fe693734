"""The verdict of the identifiability analysis in words: why not, and the caveats.

`judge` turns the numbers of `analyse_trajectory` (the `Evidence`) into the report's verdict,
its reasons (empty when identifiable) and its notes, citing the equations of Drakunov,
Perruquetti, Richard and Belkoura (2006) that explain each case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..plant import Trajectory
from .report import InputRichness, RankCondition
from .terms import _past_at_zero, _unknown_delays
from .thresholds import DIRECTION_SHOWN, ONSET_SAMPLES, PAST_INPUT_SAMPLES, WEAK_FACTOR


@dataclass(frozen=True)
class Evidence:
    """What the verdict rests on: the trajectory and the analysis' numbers over its horizon.

    Attributes
    ----------
    trajectory : Trajectory
        The analysed episode (true values).
    horizon, t0, ds : float
        The analysed span's end, its first sample and the time a sample stands for, seconds.
    tol : float
        The threshold on sqrt(lambda_min).
    s2 : ndarray, shape (K,)
        The terms' size at the samples.
    xdot : ndarray, shape (K, n)
        x' at the samples.
    gram_all : ndarray, shape (U, U)
        The normalised sensitivity Gram matrix over the whole horizon.
    gram_min_eig : float
        Its lambda_min.
    informative : bool
        Whether it passes the thresholds.
    any_window_informative : bool
        Whether any report window's G_w does.
    any_h0_informative : bool or None
        Whether any report window's M_w does (None without unknown delays).
    identifiable_from : float or None
    c1 : float
        Over the whole horizon.
    sensitivity, sensitivity_smooth : dict of str to float
        sqrt(G_kk) per unknown, with and without the jump impulses.
    impulses : dict of str to int
        Per unknown delay, the jumps of its delayed signals.
    rank_condition : RankCondition or None
    input_richness : InputRichness or None
    """

    trajectory: Trajectory
    horizon: float
    t0: float
    ds: float
    tol: float
    s2: np.ndarray
    xdot: np.ndarray
    gram_all: np.ndarray
    gram_min_eig: float
    informative: bool
    any_window_informative: bool
    any_h0_informative: bool | None
    identifiable_from: float | None
    c1: float
    sensitivity: dict[str, float]
    sensitivity_smooth: dict[str, float]
    impulses: dict[str, int]
    rank_condition: RankCondition | None
    input_richness: InputRichness | None

    @property
    def names(self) -> tuple[str, ...]:
        """The unknowns, action order."""
        return self.trajectory.scenario.unknown_names

    @property
    def delay_names(self) -> list[str]:
        """The unknown delays, action order."""
        return _unknown_delays(self.trajectory.scenario)

    def true_value(self, name: str) -> float:
        """The unknown's true value at t = 0."""
        return float(self.trajectory.truth[0, self.names.index(name)])

    def shortest(self, name: str) -> float:
        """The unknown's smallest true value over the episode."""
        return float(np.min(self.trajectory.truth[:, self.names.index(name)]))


@dataclass
class Verdict:
    """Identifiable or not, why not (plain language), and caveats that do not change it."""

    identifiable: bool
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def judge(ev: Evidence) -> Verdict:
    """The verdict: G over the whole horizon informative, from some instant on, and c1 finite;
    and no unknown delay shorter than the step."""
    identifiable = bool(
        ev.informative and ev.identifiable_from is not None and math.isfinite(ev.c1)
    )
    verdict = Verdict(identifiable)
    if not identifiable:
        _explain_failure(ev, verdict)
    else:
        _add_identifiable_notes(ev, verdict)
    jump_only = [
        d for d in ev.delay_names if ev.sensitivity_smooth[d] < ev.tol and ev.impulses[d] > 0
    ]
    if jump_only:
        verdict.notes.append(
            f"g (35) vanishes between the jumps for {', '.join(jump_only)}: the information "
            "comes from the jumps of the delayed signals (section 1.2); an estimator driven by "
            "g (Algorithm A, eq. 36) only gets it at those instants, and Lemma 1 (which assumes "
            "continuously differentiable signals) does not see it"
        )
    short = _shorter_than_the_step(ev)
    if short is not None:
        verdict.identifiable = False
        verdict.reasons.insert(0, short)
    return verdict


def _shorter_than_the_step(ev: Evidence) -> str | None:
    """The reason when an unknown delay is shorter than dt: samples dt apart cannot resolve it,
    whatever the Gram matrix says."""
    dt = ev.trajectory.scenario.dt
    short = [(d, ev.shortest(d)) for d in ev.delay_names]
    short = [(d, v) for d, v in short if 0.0 < v < dt]
    if not short:
        return None
    what = ", ".join(f"{d} = {v:g} s" for d, v in short)
    return (
        f"the delay{'s' * (len(short) > 1)} {what} {'are' if len(short) > 1 else 'is'}"
        f" shorter than the step dt = {dt:g} s: samples dt apart cannot resolve "
        "it (make dt at most the shortest delay)"
    )


# =========================================================================================
# Not identifiable: why
# =========================================================================================
def _explain_failure(ev: Evidence, verdict: Verdict) -> None:
    """The reasons of a negative verdict, from the most to the least specific."""
    explained = _trivial_trajectory(ev, verdict.reasons)
    if not ev.informative:
        verdict.reasons.extend(_insensitive(ev, explained))
    elif not math.isfinite(ev.c1):
        verdict.reasons.append(
            "Delta vanishes over the whole episode for some H' != H near the truth "
            "(c1 = inf): another value of the unknowns explains the data as well"
        )
    if not ev.any_window_informative:
        verdict.reasons.append(
            "the sensitivity Gram matrix (eq. 35) is singular over the whole episode"
        )
    if ev.any_h0_informative is False:
        verdict.reasons.append("H0 (Lemma 1) is singular over the whole episode")
    sc = ev.trajectory.scenario
    rc = ev.rank_condition
    true_delays = [ev.true_value(d) for d in ev.delay_names]
    r = len(ev.delay_names)
    if rc is not None and rc.satisfied and r == sc.action_size and len(set(true_delays)) == r:
        # Definition 1 identifies all of r, A_i, B_i, h_i: with known matrices, the delays
        verdict.notes.append(
            "the rank condition (6) holds, so a sufficiently rich input (section 1.2, e.g. "
            "piecewise constant) would make the delays identifiable: this input and initial "
            "function are not rich enough"
        )


def _trivial_trajectory(ev: Evidence, reasons: list[str]) -> list[str]:
    """A state at 0 without input, or an equilibrium under a constant input: appends the
    reason and returns the unknowns it explains."""
    sc = ev.trajectory.scenario
    p = sc.inputs
    names, delay_names = ev.names, ev.delay_names
    facts = _SignalFacts.of(ev)
    if facts.state_zero and facts.input_zero:
        what = ", ".join(names)
        reasons.append(
            f"the state stays at 0 and there is no input: Delta does not depend on {what} (x ≡ 0)"
            if p == 0
            else "the state stays at 0 and the input is identically 0: Delta does not depend "
            f"on {what} (x ≡ 0, u ≡ 0)"
        )
        return list(names)
    if facts.at_rest and facts.past_constant and facts.input_constant and delay_names:
        reasons.append(
            (
                "constant input at equilibrium: "
                if p > 0
                else "the state rests at an equilibrium without input: "
            )
            + "x' ≡ 0 and every delayed value x(t - h), u(t - h) equals the current one, so "
            f"Delta does not depend on the delays {', '.join(delay_names)} (g ≡ 0, eq. 35)"
        )
        return list(delay_names)
    return []


@dataclass(frozen=True)
class _SignalFacts:
    """Whether the episode's signals are trivial: zero, at rest, or constant."""

    state_zero: bool
    input_zero: bool
    at_rest: bool
    past_constant: bool
    input_constant: bool

    @classmethod
    def of(cls, ev: Evidence) -> _SignalFacts:
        trajectory = ev.trajectory
        sc = trajectory.scenario
        p = sc.inputs
        u_past = (
            trajectory.signal.value(np.linspace(-sc.h_max, 0.0, PAST_INPUT_SAMPLES))
            if p > 0
            else np.zeros((1, 0))
        )
        rms_terms = math.sqrt(float(np.mean(ev.s2)))
        rms_xdot = math.sqrt(float(np.mean((ev.xdot**2).sum(1))))
        return cls(
            state_zero=not np.any(trajectory.x) and not np.any(np.asarray(sc.initial.past_x)),
            input_zero=p == 0 or (not np.any(trajectory.u) and not np.any(u_past)),
            at_rest=rms_terms > 0 and rms_xdot <= ev.tol * rms_terms,
            past_constant=len(set(sc.initial.past_x)) == 1
            and not np.any(np.asarray(sc.initial.x0) - _past_at_zero(sc)),
            input_constant=p == 0
            or (
                not np.any(trajectory.udot)
                and ev.input_richness is None
                and not np.any(u_past - u_past[:1])
                and not np.any(trajectory.u - u_past[:1])
            ),
        )


def _insensitive(ev: Evidence, explained: list[str]) -> list[str]:
    """Why G over the whole horizon is singular: the unknowns Delta does not depend on (not
    already `explained`), or the combination of them it cannot tell apart."""
    sc = ev.trajectory.scenario
    names, delay_names = ev.names, ev.delay_names
    reasons = []
    zero = [name for name in names if ev.sensitivity[name] < ev.tol]
    late = [
        d
        for d in delay_names
        if d in zero
        and d not in explained
        and ev.shortest(d) >= ev.horizon
        and len(set(sc.initial.past_x)) == 1
    ]
    if late:
        reasons.append(
            f"the episode ({ev.horizon:g} s) ends before t = {', '.join(late)}: the delayed "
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
        reasons.append(_collinear(ev))
    return reasons


def _collinear(ev: Evidence) -> str:
    """The least visible direction of G (its eigenvector of lambda_min), in words."""
    names = ev.names
    _, vec = np.linalg.eigh(ev.gram_all)
    v = vec[:, 0] / np.abs(vec[:, 0]).max()
    big = [k for k in np.argsort(-np.abs(v)) if abs(v[k]) >= DIRECTION_SHOWN]
    combo = " ".join(f"{v[k]:+.2f}·{names[k]}" for k in big)
    return (
        f"the effects of {', '.join(names[k] for k in big)} on Delta cannot be told "
        "apart over the whole episode: the sensitivity Gram matrix is singular "
        f"along {combo} (in units of the ranges)"
    )


# =========================================================================================
# Identifiable: the caveats
# =========================================================================================
def _add_identifiable_notes(ev: Evidence, verdict: Verdict) -> None:
    """When the data start to determine the unknowns, how weakly, and Lemma 1's view."""
    sc = ev.trajectory.scenario
    start = ev.identifiable_from
    if start is not None and start > ev.t0:
        longest = max((ev.true_value(d) for d in ev.delay_names), default=0.0)
        why = (
            ": until t = h the delayed state x(t - h) is the constant initial function, "
            "so g = 0 (35)"
            if len(set(sc.initial.past_x)) == 1
            and ev.delay_names
            and start <= longest + ONSET_SAMPLES * ev.ds
            else ""
        )
        verdict.notes.append(
            f"before t = {start:.4g} s the data do not determine the unknowns yet{why}"
        )
    if math.sqrt(ev.gram_min_eig) < WEAK_FACTOR * ev.tol:
        verdict.notes.append(
            f"weakly identifiable: the least visible direction moves Delta by only "
            f"{math.sqrt(ev.gram_min_eig):.2g} of the terms' size; expect slow convergence and "
            "sensitivity to noise"
        )
    if ev.any_h0_informative is False:
        verdict.notes.append(
            "Lemma 1's sufficient condition (H0 nonsingular) is not met anywhere, but the "
            "sensitivity Gram matrix shows local identifiability"
        )
