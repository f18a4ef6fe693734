"""The algebraic conditions: the rank condition (6) and the input richness (9)-(10).

Drakunov, Perruquetti, Richard and Belkoura (2006), sections 1.1 and 1.2. **Rank condition (6)**
for commensurate delays (model 5): rank [B(nabla), A(nabla) B(nabla), ..., A^{n-1}(nabla)
B(nabla)] = n over R[nabla] (7) (weak controllability), decided exactly with sympy over the
fraction field Q(nabla) (the generic rank). **Input richness (9)-(10)**: for the jumps s_l of
the input, U_l(D) = sum_i [u^{(k-i)}(s_l + 0) - u^{(k-i)}(s_l - 0)] D^i, and rank [U_0, ...,
U_L] = q (for a piecewise-constant input, k = 0: U_l is the jump vector).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from ..scenario import load_scenario
from ..scenario_types import Entry, Scenario
from ..signals import InputSignal
from .report import InputRichness, RankCondition
from .thresholds import MAX_MULTIPLE, RANK_RTOL, RATIONAL_TOL, RICHNESS_POINTS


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
    A_list, B_rows = _checked_coefficients(A, B)
    n = A_list[0].shape[0]
    p = B_rows[0].shape[1] if B_rows else 0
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
        return RankCondition(
            rank=0,
            n=n,
            satisfied=False,
            base_delay=base_delay,
            multiples=multiples,
            matrix="[] (no input)",
            minor=None,
        )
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
    return RankCondition(
        rank=rank,
        n=n,
        satisfied=rank == n,
        base_delay=base_delay,
        multiples=multiples,
        matrix=str(C.tolist()),
        minor=minor,
    )


def _checked_coefficients(A: Sequence, B: Sequence) -> tuple[list, list]:
    """A_i as exact sympy matrices (n, n) and B_i as object arrays (n, p), shapes checked."""
    import sympy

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
    return A_list, B_rows


def commensurate_base(
    delays: Sequence[float], *, tol: float = RATIONAL_TOL, max_multiple: int = MAX_MULTIPLE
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
    scenario: Scenario | str | dict, *, tol: float = RATIONAL_TOL, max_multiple: int = MAX_MULTIPLE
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
    if sc.rhs:
        return None, (
            "rank condition (6) not applicable: the right-hand side is nonlinear (rhs, model 23)"
        )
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

    rows = []  # (delay value, term, row)
    for term in sc.terms:
        for e in [e for m in (term.A or ()) for e in m] + [e for m in (term.B or ()) for e in m]:
            if e.param is not None and _constant(sc, e.param) is None:
                return None, (
                    f"rank condition (6) not applicable: the matrix entry {e.param} varies in time"
                )
        for j, ref in enumerate(term.delay):
            d = _constant(sc, ref)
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
    A, B = _coefficient_matrices(sc, rows, mult)
    result = weak_controllability(A, B, base_delay=h if h > 0 else None)
    verdict = "satisfied" if result.satisfied else "fails"
    return result, (
        f"rank condition (6) {verdict}: rank {result.rank} of n = {sc.states} over R[nabla], "
        f"base delay h = {h:g}"
    )


def _constant(sc: Scenario, ref) -> float | None:
    """The value of a delay or matrix entry `ref` (a number or a parameter name), or None when
    it is a parameter that varies in time."""
    if isinstance(ref, str):
        p = sc.param(ref)
        return float(p.value) if p.kind == "constant" else None
    return float(ref)


def _coefficient_matrices(sc: Scenario, rows: list, mult: Sequence[int]) -> tuple[list, list]:
    """A_m and B_m of (7), the coefficients of nabla^m, from the terms' rows and multiples.

    Parameters
    ----------
    rows : list of (float, Term, int)
        Per term and row j: its delay (constant), the term and j.
    mult : sequence of int
        The multiple m of the base delay per entry of `rows`.

    Returns
    -------
    A : list, shape (max(mult) + 1, n, n)
    B : list, shape (max(mult) + 1, n, p)
    """
    n, p = sc.states, sc.inputs
    top = max(mult)
    A = [[[0.0] * n for _ in range(n)] for _ in range(top + 1)]
    B = [[[0.0] * p for _ in range(n)] for _ in range(top + 1)]

    def value(e: Entry) -> float:
        return e.coefficient * (1.0 if e.param is None else _constant(sc, e.param))

    for (_, term, j), m in zip(rows, mult, strict=True):
        if term.A is not None:
            for c, e in enumerate(term.A[j]):
                A[m][j][c] += value(e)
        if term.B is not None:
            for c, e in enumerate(term.B[j]):
                B[m][j][c] += value(e)
    return A, B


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


def input_richness(jumps, *, times: Sequence[float] = (), rtol: float = RANK_RTOL) -> InputRichness:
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
    points = (0.0,) if k == 0 else RICHNESS_POINTS
    best_rank, best_sv = 0, np.zeros(0)
    for D in points:
        # (10): U_l(D) = sum_i [u^{(k-i)}(s_l+0) - u^{(k-i)}(s_l-0)] D^i
        Ul = sum(J[:, k - i, :] * D**i for i in range(k + 1))  # (L+1, q)
        sv = np.linalg.svd(Ul.T, compute_uv=False) if L1 else np.zeros(0)
        rank = int(np.sum(sv > rtol * sv.max())) if sv.size and sv.max() > 0 else 0
        if rank > best_rank or best_sv.size == 0:
            best_rank, best_sv = rank, sv
    return InputRichness(
        rank=best_rank,
        q=q,
        satisfied=best_rank == q,
        k=k,
        jump_times=tuple(float(s) for s in times),
        singular_values=tuple(float(s) for s in best_sv),
    )
