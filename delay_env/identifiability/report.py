"""The results of the identifiability analysis and their rendering (JSON dict, readable text).

`IdentifiabilityReport` is what `check` returns; `WindowStats`, `RankCondition` and
`InputRichness` are its parts. Infinite and NaN numbers become JSON null.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from .thresholds import RADII, RCOND, TOL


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
        (package docstring); cond is inf when lambda_min = 0.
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
    #: why Lemma 1 was not evaluated (when h0_singular_spans is None)
    lemma1_reason: str = "no unknown delay"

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
        return "\n".join(
            [
                *self._header_lines(),
                "",
                *self._gram_lines(),
                "",
                *self._lemma1_lines(),
                "",
                *self._c1_lines(),
                "",
                *self._condition_lines(),
                "",
                *self._window_lines(),
            ]
        )

    def _header_lines(self) -> list[str]:
        """The scenario, what was analysed, the verdict with its reasons, and the notes."""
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
        return lines

    def _gram_lines(self) -> list[str]:
        """The sensitivity Gram matrix: its definition, thresholds and values."""
        tol = self.thresholds.get("tol", TOL)
        rcond = self.thresholds.get("rcond", RCOND)
        whole = f"lambda_min = {_fmt(self.gram_min_eig)}, cond = {_fmt(self.gram_cond)}"
        return [
            "Sensitivity Gram matrix G = [sum (S D)^T (S D) + jump impulses] / sum s2, "
            "S = dDelta/dtheta (g of eq. 35 for a delay),",
            "  D = diag(ranges), s2 = size of the model's terms; sqrt(lambda_min) = relative "
            "change of Delta for a full-range",
            f"  move in the least visible direction. Informative: sqrt(lambda_min) >= {tol:g} and "
            f"sqrt(lambda_min/lambda_max) >= {rcond:g}.",
            f"  whole horizon: {whole}",
            "  per unknown, sqrt(G_kk): "
            + ", ".join(self._sensitivity_text(k, v) for k, v in self.sensitivity.items()),
            "  identifiable_from (cumulative G informative from then on): "
            + ("never" if self.identifiable_from is None else f"{self.identifiable_from:.4g} s"),
            "  singular spans (no information in a whole window there): "
            + (_spans(self.singular_spans) or "none"),
        ]

    def _sensitivity_text(self, name: str, value: float) -> str:
        """sqrt(G_kk) of one unknown, with what g alone gives and its jumps when it has any."""
        jumps = self.impulses.get(name)
        if not jumps:
            return f"{name} {_fmt(value)}"
        smooth = _fmt(self.sensitivity_smooth[name])
        return f"{name} {_fmt(value)} ({smooth} from g, {jumps} jump{'s' * (jumps != 1)})"

    def _lemma1_lines(self) -> list[str]:
        """Lemma 1's matrix M over the unknown delays."""
        lines = [
            "Lemma 1 (section 4): H0_ij = <f_j(t_i), g_j(t_i)> over the unknown delays; M = "
            "normalised Gram of its rows",
        ]
        if self.h0_singular_spans is None:
            lines.append(f"  not applicable: {self.lemma1_reason}")
        else:
            lines += [
                f"  whole horizon: lambda_min(M) = {_fmt(self.h0_min_eig)}",
                "  singular spans: " + (_spans(self.h0_singular_spans) or "none"),
            ]
        return lines

    def _c1_lines(self) -> list[str]:
        """The local identifiability constant c1 and its grid."""
        radii = ", ".join(f"{100 * r:g}" for r in self.thresholds.get("radii", RADII))
        return [
            "Local identifiability constant c1 (section 4): "
            f"||H' - H||_1 <= c1 mean||Delta(t, H')||_1 for H' on a grid at {radii} % "
            "of the ranges",
            f"  whole horizon: c1 = {_fmt(self.c1)} (units of the unknowns per unit of x'), "
            f"normalised c1~ = {_fmt(self.c1_normalized)} (ranges per relative Delta)",
        ]

    def _condition_lines(self) -> list[str]:
        """The rank condition (6) and the input richness (9)-(10)."""
        lines = [
            "Rank condition (6), weak controllability over R[nabla], commensurate delays "
            "(model 5):",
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
        return lines

    def _window_lines(self) -> list[str]:
        """The table of the report windows."""
        lines = [
            "windows:   t_start    t_end  lambda_min(G)    cond(G) ok  lambda_min(M)          c1"
            "         c1~",
        ]
        for w in self.windows:
            lines.append(
                f"         {w.t_start:8.3f} {w.t_end:8.3f} {_fmt(w.gram_min_eig):>14} "
                f"{_fmt(w.gram_cond):>10} {'y' if w.informative else 'n':>2} "
                f"{_fmt(w.h0_min_eig):>14} {_fmt(w.c1):>11} {_fmt(w.c1_normalized):>11}"
            )
        return lines


def _fmt(value: float | None) -> str:
    """A number in a table or sentence: 3 significant digits, '-' for None."""
    if value is None:
        return "-"
    if math.isinf(value):
        return "inf"
    if math.isnan(value):
        return "nan"
    return f"{value:.3g}"


def _spans(spans: Sequence[tuple[float, float]]) -> str:
    """Time spans as '[a, b], [c, d]'."""
    return ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in spans)
