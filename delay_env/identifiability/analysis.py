"""The trajectory analysis: sensitivity Gram windows, Lemma 1's M, the c1 grid, and `check`.

Drakunov, Perruquetti, Richard and Belkoura (2006), sections 1.2 and 4; the definitions (G_w,
M_w, c1_w, singular spans, identifiable_from) are in the package docstring. Everything is
evaluated at `max_samples` instants of one simulated episode; window sums are differences of
prefix sums over those instants.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..plant import Trajectory, simulate
from ..scenario import load_scenario
from ..scenario_types import Scenario
from .c1 import _c1_grid, _C1Grid
from .conditions import input_richness, jump_vectors, rank_condition
from .gram import (
    _eig_stats,
    _EigStats,
    _gram_sums,
    _GramSums,
    _greedy_rows,
    _identifiable_from,
    _lemma1_sums,
    _Lemma1Sums,
    _report_spans,
    _singular_spans,
    _time,
)
from .report import IdentifiabilityReport, InputRichness, RankCondition, WindowStats
from .samples import _Grid, _model_sizes, _ModelSizes, _sample_grid, _window_length
from .terms import (
    _param_series,
)
from .thresholds import (
    MAX_SAMPLES,
    MAX_STEPS,
    RADII,
    RCOND,
    TOL,
)
from .verdict import Evidence, judge


# =========================================================================================
# Entry points
# =========================================================================================
def check(
    scenario: Scenario | str | dict,
    *,
    seed: int | None = 0,
    duration: float | None = None,
    window: float | None = None,
    tol: float = TOL,
    rcond: float = RCOND,
    radii: Sequence[float] = RADII,
    max_samples: int = MAX_SAMPLES,
    max_steps: int = MAX_STEPS,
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
        sqrt(lambda_min / lambda_max) >= rcond (package docstring).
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
    max_samples: int = MAX_SAMPLES,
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
    radii = tuple(float(r) for r in radii)
    if not radii or min(radii) <= 0:
        raise ValueError(f"radii must be positive fractions of the ranges, got {radii!r}")
    grid = _sample_grid(trajectory, max_samples)
    window = _window_length(trajectory, grid.horizon, window)
    common = {
        "scenario": sc.name,
        "seed": seed,
        "horizon": grid.horizon,
        "window": window,
        "samples": grid.K,
        "sample_step": grid.step,
        "thresholds": {"tol": tol, "rcond": rcond, "radii": radii},
    }
    notes: list[str] = []
    if grid.horizon < sc.duration - 0.5 * sc.dt:  # half a step: the episode was cut short
        notes.append(f"analysed the first {grid.horizon:g} s of the {sc.duration:g} s episode")
    if sc.action_size == 0:
        return _nothing_to_identify(common, notes)
    return _analyse(trajectory, grid, window, tol, rcond, radii, common, notes)


def _analyse(
    trajectory: Trajectory,
    grid: _Grid,
    window: float,
    tol: float,
    rcond: float,
    radii: tuple[float, ...],
    common: dict,
    notes: list[str],
) -> IdentifiabilityReport:
    """The analysis of a scenario with unknowns; `common` holds the report's fields that do
    not depend on it, `notes` its notes so far."""
    sc = trajectory.scenario
    sizes = _model_sizes(trajectory, grid)
    gram = _gram_sums(trajectory, grid, sizes, min(radii))
    lemma1 = _lemma1_sums(trajectory, grid, sizes)
    identifiable_from = _identifiable_from(grid, gram, tol, rcond)
    singular_spans, h0_singular_spans = _singular_spans(grid, window, gram, lemma1, tol, rcond)
    spans, i0, i1 = _report_spans(grid, window)
    gram_eig = _eig_stats(gram.C[i1] - gram.C[i0], gram.c[i1] - gram.c[i0], tol, rcond)
    h0_eig = None
    if lemma1 is not None:
        h0_eig = _eig_stats(lemma1.C[i1] - lemma1.C[i0], lemma1.c[i1] - lemma1.c[i0], tol, rcond)
    c1_grid = _c1_grid(trajectory, grid, sizes, radii, gram.impulse_at)
    windows = _report_windows(spans, i0, i1, gram_eig, h0_eig, lemma1, grid, sizes, c1_grid)
    c1, c1n = c1_grid.over(0, grid.K)
    G_all = gram_eig.G[-1]
    lmin_all, cond_all = float(gram_eig.lmin[-1]), float(gram_eig.cond[-1])
    names = sc.unknown_names
    sensitivity, sensitivity_smooth = _sensitivities(names, gram, G_all)
    rank_result, richness = _conditions(trajectory, grid.horizon, notes)
    verdict = judge(
        Evidence(
            trajectory=trajectory,
            horizon=grid.horizon,
            t0=float(grid.t[0]),
            ds=grid.ds,
            tol=tol,
            s2=sizes.s2,
            xdot=sizes.xdot,
            gram_all=G_all,
            gram_min_eig=lmin_all,
            informative=bool(gram_eig.informative[-1]),
            any_window_informative=bool(np.any(gram_eig.informative)),
            any_h0_informative=None if h0_eig is None else bool(np.any(h0_eig.informative)),
            identifiable_from=identifiable_from,
            c1=c1,
            sensitivity=sensitivity,
            sensitivity_smooth=sensitivity_smooth,
            impulses=gram.impulse_count,
            rank_condition=rank_result,
            input_richness=richness,
        )
    )
    return IdentifiabilityReport(
        **common,
        unknowns=names,
        identifiable=verdict.identifiable,
        reasons=verdict.reasons,
        notes=notes + verdict.notes,
        identifiable_from=identifiable_from,
        gram_min_eig=lmin_all,
        gram_cond=cond_all,
        sensitivity=sensitivity,
        sensitivity_smooth=sensitivity_smooth,
        impulses=gram.impulse_count,
        c1=c1,
        c1_normalized=c1n,
        h0_min_eig=None if h0_eig is None else float(h0_eig.lmin[-1]),
        windows=windows,
        singular_spans=singular_spans,
        h0_singular_spans=h0_singular_spans,
        rank_condition=rank_result,
        input_richness=richness,
        lemma1_reason=(
            "the rhs is nonlinear (model 23); Lemma 1 is stated for linear terms"
            if sc.rhs
            else "no unknown delay"
        ),
    )


def _sensitivities(
    names: Sequence[str], gram: _GramSums, G_all: np.ndarray
) -> tuple[dict[str, float], dict[str, float]]:
    """Per unknown, sqrt(G_kk) over the whole horizon, with and without the jump impulses."""
    total_s2 = gram.c[-1]
    G_smooth = gram.smooth / total_s2 if total_s2 > 0 else np.zeros_like(gram.smooth)
    sensitivity = {name: math.sqrt(max(float(G_all[k, k]), 0.0)) for k, name in enumerate(names)}
    sensitivity_smooth = {
        name: math.sqrt(max(float(G_smooth[k, k]), 0.0)) for k, name in enumerate(names)
    }
    return sensitivity, sensitivity_smooth


def _nothing_to_identify(common: dict, notes: list[str]) -> IdentifiabilityReport:
    """The report of a scenario without unknowns."""
    return IdentifiabilityReport(
        **common,
        unknowns=(),
        identifiable=True,
        reasons=[],
        notes=notes + ["the scenario has no unknowns: nothing to identify"],
        identifiable_from=0.0,
        gram_min_eig=math.nan,
        gram_cond=math.nan,
        sensitivity={},
        sensitivity_smooth={},
        impulses={},
        c1=math.nan,
        c1_normalized=math.nan,
        h0_min_eig=None,
        windows=[],
        singular_spans=[],
        h0_singular_spans=None,
        rank_condition=None,
        input_richness=None,
    )


def _conditions(
    trajectory: Trajectory, horizon: float, notes: list[str]
) -> tuple[RankCondition | None, InputRichness | None]:
    """Conditions (6) and (9)-(10), with what they say appended to `notes`."""
    sc = trajectory.scenario
    try:
        rank_result, rank_note = rank_condition(sc)
    except ImportError:
        rank_result, rank_note = None, "rank condition (6) not checked: sympy is not installed"
    notes.append(rank_note)
    richness = None
    if sc.inputs > 0:
        js, Uj = jump_vectors(trajectory.signal, -sc.h_max, horizon)
        if js.size:
            richness = input_richness(Uj, times=js)
            notes.append(
                f"input richness (9)-(10): the {js.size} jumps of u on [-{sc.h_max:g}, "
                f"{horizon:g}] span {richness.rank} of the q = {sc.inputs} input directions "
                f"({'satisfied' if richness.satisfied else 'fails'})"
            )
    return rank_result, richness


# =========================================================================================
# The report windows
# =========================================================================================
def _report_windows(
    spans: list,
    i0: np.ndarray,
    i1: np.ndarray,
    gram_eig: _EigStats,
    h0_eig: _EigStats | None,
    lemma1: _Lemma1Sums | None,
    grid: _Grid,
    sizes: _ModelSizes,
    c1_grid: _C1Grid,
) -> list[WindowStats]:
    """The `WindowStats` of every report window (the last span, the whole horizon, excluded)."""
    windows = []
    for w, (a, b) in enumerate(spans[:-1]):
        c1w, c1nw = c1_grid.over(i0[w], i1[w])
        h0_times = h0_det = h0_mcond = None
        if lemma1 is not None:
            h0_times, h0_det, h0_mcond = _h0_choice(lemma1, grid, sizes, i0[w], i1[w])
        windows.append(
            WindowStats(
                t_start=a,
                t_end=b,
                gram_min_eig=float(gram_eig.lmin[w]),
                gram_cond=float(gram_eig.cond[w]),
                informative=bool(gram_eig.informative[w]),
                h0_min_eig=None if h0_eig is None else float(h0_eig.lmin[w]),
                h0_cond=None if h0_eig is None else float(h0_eig.cond[w]),
                h0_informative=None if h0_eig is None else bool(h0_eig.informative[w]),
                h0_times=h0_times,
                h0_det=h0_det,
                h0_matrix_cond=h0_mcond,
                c1=c1w,
                c1_normalized=c1nw,
            )
        )
    return windows


def _h0_choice(lemma1: _Lemma1Sums, grid: _Grid, sizes: _ModelSizes, j0: int, j1: int):
    """r instants of a best-conditioned H0 in the samples [j0, j1), with |det| and cond of the
    normalised H0 there; (None, None, None) when M_w = 0."""
    block = lemma1.h0[j0:j1]
    sel = _greedy_rows(block, block.shape[1])
    if not sel:
        return None, None, None
    scale = math.sqrt(float(np.mean(sizes.s2[j0:j1] ** 2)))
    rows = block[sel] / scale
    times = tuple(_time(v) for v in grid.t[j0:j1][sel])
    return times, float(abs(np.linalg.det(rows))), float(np.linalg.cond(rows))
