"""The multi-delay identifier of the paper's reference [24] (eq. 14): fictitious delays on a grid.

Drakunov et al. (2006), section 1.4: identify the matrices of an identifier with many fictitious
delays tau_j,

    x_hat'(t) = sum_j A_hat_j(t) x(t - tau_j) + B_hat_j(t) u(t - tau_j) - G Delta x(t),     (14)

adapted by (13); by identifiability the A_hat_j, B_hat_j vanish except where tau_j ~ h_i.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from delay_env.scenario_types import Entry, Param, Scenario, Term, Unknown

from ..base import NotApplicable, register, require_linear
from ._base import check_positive
from .adaptive_identifier import IdentifierBase

__all__ = ["MultiDelay", "fictitious_model"]

_READOUTS = ("centroid", "peak")


def _alpha_name(h: str, q: int) -> str:
    return f"_alpha_{h}_{q}"


def _folded(sc: Scenario, e: Entry, name: str, where: str) -> float:
    """A matrix entry's value when it is known and constant."""
    if e.param is None:
        return float(e.coefficient)
    prm = sc.param(e.param)
    if prm.kind != "constant":
        raise NotApplicable(
            f"{name}: {where} of a term with an unknown delay uses {e.param!r}, which is "
            f"{'unknown' if prm.kind == 'unknown' else 'time-varying'}; the fictitious terms "
            "A_hat_j = alpha_j A need that term's matrices known and constant"
        )
    return float(e.coefficient) * float(prm.value)


def _keep_rows(matrix, keep):
    """The rows of a term's matrix (None: none) whose index is in `keep`; the others zero."""
    if matrix is None:
        return None
    return tuple(
        row if j in keep else tuple(Entry(0.0) for _ in row) for j, row in enumerate(matrix)
    )


def fictitious_model(name: str, sc: Scenario, m: int, alpha_bound: float = 2.0):
    """The identifier's model of eq. (14) for a scenario with unknown delays.

    Every row of a term delayed by an unknown h is moved into m fictitious terms with the known
    delays tau_q = min_h + q (max_h - min_h) / (m - 1) and matrices alpha_{h,q} A_h,
    alpha_{h,q} B_h (A_h, B_h: the sum of those rows, known); the alpha are new unknowns,
    linear like every other unknown that remains. Returns the model scenario, the grid
    ``taus[h]`` (m,), the model columns ``cols[h]`` of each delay's weights, and the known
    magnitude ``norms[h]`` = ||[A_h, B_h]||.

    Raises
    ------
    NotApplicable
        When an unknown delay's term has unknown or time-varying entries, or an unknown delay is
        also a matrix entry.
    """
    require_linear(name, sc, "the fictitious terms of (14) split linear terms A_h x(t - h)")
    n, p = sc.states, sc.inputs
    delays = [u.name for u in sc.unknowns if u.kind == "param" and u.name in sc.delay_params()]
    if not delays:
        raise NotApplicable(
            f"{name}: the scenario has no unknown delay (eq. 14 estimates delays; use "
            "adaptive_identifier for parameters alone)"
        )
    A_h = {h: np.zeros((n, n)) for h in delays}
    B_h = {h: np.zeros((n, p)) for h in delays}
    rest: list[Term] = []
    for t_idx, term in enumerate(sc.terms):
        for matrix in (term.A, term.B):
            for row in matrix or ():
                hit = [e.param for e in row if e.param in delays]
                if hit:
                    raise NotApplicable(f"{name}: the delay {hit[0]!r} is also a matrix entry")
        moved = [j for j, d in enumerate(term.delay) if d in delays]
        if not moved:
            rest.append(term)
            continue
        for j in moved:
            h = term.delay[j]
            for label, matrix, target in (("A", term.A, A_h[h]), ("B", term.B, B_h[h])):
                if matrix is None:
                    continue
                for col, e in enumerate(matrix[j]):
                    if e.coefficient != 0.0:
                        where = f"terms[{t_idx}].{label}[{j}][{col}]"
                        target[j, col] += _folded(sc, e, name, where)
        keep = [j for j in range(n) if j not in moved]
        if keep:
            rest.append(
                dataclasses.replace(term, A=_keep_rows(term.A, keep), B=_keep_rows(term.B, keep))
            )
    for ker in sc.kernels:
        for matrix in (ker.A, ker.B):
            for row in matrix or ():
                if any(e.param in delays for e in row):
                    raise NotApplicable(f"{name}: an unknown delay is also a kernel entry")
    params = [prm for prm in sc.params if prm.name not in delays]
    unknowns: list[Unknown] = []
    taus: dict[str, np.ndarray] = {}
    cols: dict[str, np.ndarray] = {}
    norms: dict[str, float] = {}
    fict: list[Term] = []
    col = 0
    for u in sc.unknowns:
        if u.name in delays:
            h = u.name
            taus[h] = np.linspace(u.low, u.high, m)
            cols[h] = np.arange(col, col + m)
            norms[h] = float(np.linalg.norm(np.hstack([A_h[h], B_h[h]])))
            if norms[h] == 0.0:
                raise NotApplicable(f"{name}: the delay {h!r} multiplies nothing")
            for q in range(m):
                a_name = _alpha_name(h, q)
                params.append(Param(a_name, kind="unknown", value=float("nan")))
                unknowns.append(Unknown(a_name, -alpha_bound, alpha_bound, None))

                def entries(M, a=a_name):
                    return tuple(
                        tuple(Entry(float(v), a) if v != 0.0 else Entry(0.0) for v in row)
                        for row in M
                    )

                fict.append(
                    Term(
                        delay=(float(taus[h][q]),) * n,
                        A=entries(A_h[h]) if A_h[h].any() else None,
                        B=entries(B_h[h]) if p and B_h[h].any() else None,
                    )
                )
            col += m
        else:
            unknowns.append(u)
            col += u.size
    model = dataclasses.replace(
        sc, params=tuple(params), terms=tuple(rest + fict), unknowns=tuple(unknowns)
    )
    return model, taus, cols, norms


@register
class MultiDelay(IdentifierBase):
    r"""Fictitious-delay identifier of ref. [24] (eq. 14): weights on a delay grid, adapted by (13).

    Description
    -----------
    For each unknown delay h, on [min, max], m fictitious delays tau_q (evenly spaced, ends
    included) replace it. The paper's setting (section 5) is that the matrices of the delayed
    term are known, only the delay is not, so A_hat_q = alpha_q A_h, B_hat_q = alpha_q B_h with
    scalar weights; the model stays linear in all unknowns and the identifier (12)-(13) of
    `adaptive_identifier` adapts them (other unknown parameters alongside):

    $$\dot{\hat x} = \ldots + \sum_q \alpha_q [A_h x(t - \tau_q) + B_h u(t - \tau_q)] - G\Delta x
      \quad (14), \qquad \dot\alpha_q = \Gamma\, g_q^T P \Delta x \quad (13)$$

    with g_q = A_h x(t - tau_q) + B_h u(t - tau_q). The true model has sum_q alpha_q = 1 (one
    weight 1 at tau_q = h; for h between two grid points, linear-interpolation weights are the
    best fit of a smooth signal), so with ``constrain_sum`` the update is projected onto that
    plane (in the metric of the adaptation gain): it removes the direction in which all
    fictitious terms move together, which the data excite most and which says nothing about
    h. The weights start at the linear-interpolation weights of the guess (sum 1) and stay in
    [-2, 2].

    **Adaptation law** (``law``): the fictitious regressors x(t - tau_q) of neighbouring grid
    points are nearly collinear, and the constant-gain gradient law (13) converges only to the
    weights nearest to its start that fit the current data: on Example 1 it leaves the guess's
    weight in place. The default is therefore (13) with the least-squares gain matrix F(t)
    (``_identifier.py``), which remembers every past excitation (here the jump of x(t - tau_q)
    at t = tau_q tells the grid points apart). ``law="gradient"`` is the constant-gain law.

    **Readout** of the delay estimate from the weights:

    - ``"peak"`` (default): the argmax of |alpha_q|, refined as the centroid of |alpha_q| over
      it and its two neighbours: robust to spurious weights far from the peak.
    - ``"centroid"``: h_hat = sum_q tau_q |alpha_q| / sum_q |alpha_q|, the weighted centroid of
      |A_hat_q| over the whole grid; exact for interpolation weights, pulled towards the
      middle of the grid by spurious weights.

    **Identifiability**: the m fictitious regressors must be linearly independent over the
    data. A smooth input of K sines spans 2K dimensions, so with m > 2K (the smooth random
    input of Example 2 has K = 8, against m = 21) the weights are not unique and the estimate
    stays near the guess; a piecewise-constant input or a transient (Example 1's jump) is rich
    enough.

    **Cost** grows with m: each step evaluates m delayed terms per delay (linear in m) and the
    least-squares gain is m x m (quadratic); ``benchmarks/comparison.py`` measures the steps
    per second against m.

    Parameters
    ----------
    m : int
        Fictitious delays per unknown delay (>= 2). Default 21.
    readout : {"centroid", "peak"}
        How h_hat is read from the weights.
    constrain_sum : bool
        Keep the sum of each delay's weights at 1 (see above). Default True.
    G, Q, gain, rate, scale_memory, forgetting, prior
        As `adaptive_identifier`; the normalised gain of a delay's weights uses the largest
        sensitivity scale among them.
    law : {"least_squares", "gradient"}
        The adaptation gain of (13) (see above). Default "least_squares".

    Examples
    --------
    >>> import estimators
    >>> estimators.make("multi_delay", m=11).get_params()["m"]
    11
    """

    name = "multi_delay"

    def __init__(
        self,
        m: int = 21,
        readout: str = "peak",
        constrain_sum: bool = True,
        G: float | Sequence[Sequence[float]] = 10.0,
        Q: float | Sequence[Sequence[float]] = 1.0,
        gain: float | Sequence[float] | None = None,
        rate: float = 3.0,
        scale_memory: float | None = None,
        law: str = "least_squares",
        forgetting: float = 0.0,
        prior: float = 1e6,
    ):
        self.m = m
        self.readout = readout
        self.constrain_sum = constrain_sum
        self.G = G
        self.Q = Q
        self.gain = gain
        self.rate = rate
        self.scale_memory = scale_memory
        self.law = law
        self.forgetting = forgetting
        self.prior = prior

    @classmethod
    def _unit_test_params(cls) -> Iterable[dict[str, Any]]:
        yield {}
        yield {"m": 5, "readout": "centroid", "constrain_sum": False, "law": "gradient"}

    def _model(self, sc, models):
        check_positive(self.name, "m", self.m, integer=True)
        if self.m < 2:
            raise ValueError(f"{self.name}: m must be >= 2, got {self.m!r}")
        if self.readout not in _READOUTS:
            raise ValueError(
                f"{self.name}: readout must be one of {_READOUTS}, got {self.readout!r}"
            )
        if not isinstance(self.constrain_sum, (bool, np.bool_)):
            raise ValueError(f"{self.name}: constrain_sum must be true or false")
        model, taus, cols, _ = fictitious_model(self.name, sc, int(self.m))
        U_model = model.action_size
        group = np.full(U_model, -1, dtype=np.int64)
        names = list(taus)
        for g, h in enumerate(names):
            group[cols[h]] = g
        n_groups = len(names)
        N = len(models)
        theta0 = np.zeros((N, U_model))
        index = {name: c for c, name in enumerate(sc.unknown_names)}
        model_cols = []
        col = 0
        for u in sc.unknowns:
            model_cols.append(col)
            col += self.m if u.name in taus else u.size
        for i, mdl in enumerate(models):
            guess = np.asarray(mdl["guess"], dtype=np.float64)
            for c_u, u in enumerate(sc.unknowns):
                if u.name in taus:
                    tau = taus[u.name]
                    g = guess[index[u.name]]
                    q = int(np.clip(np.searchsorted(tau, g, side="right") - 1, 0, self.m - 2))
                    w = (g - tau[q]) / (tau[q + 1] - tau[q])
                    theta0[i, cols[u.name][q]] = 1.0 - w
                    theta0[i, cols[u.name][q + 1]] = w
                else:
                    start = index[u.action_names[0]]
                    first = model_cols[c_u]
                    theta0[i, first : first + u.size] = guess[start : start + u.size]
        low = np.array([u.low for u in model.unknowns for _ in range(u.size)], dtype=np.float64)
        high = np.array([u.high for u in model.unknowns for _ in range(u.size)], dtype=np.float64)
        # readout plan: per action column, ("delay", grid, model columns) or ("param", column)
        self._plan = []
        for c_u, u in enumerate(sc.unknowns):
            if u.name in taus:
                self._plan.append((taus[u.name], cols[u.name], u.low, u.high))
            else:
                for s in range(u.size):
                    self._plan.append((None, model_cols[c_u] + s, u.low, u.high))
        self._taus = taus
        return model, group, n_groups, bool(self.constrain_sum), theta0, low, high

    def _readout(self, theta: np.ndarray) -> np.ndarray:
        N = theta.shape[0]
        out = np.empty((N, len(self._plan)))
        for c, (tau, cols, lo, hi) in enumerate(self._plan):
            if tau is None:
                out[:, c] = theta[:, cols]
                continue
            w = np.abs(theta[:, cols])  # (N, m)
            if self.readout == "peak":
                q = np.argmax(w, axis=1)
                mask = np.abs(np.arange(w.shape[1])[None, :] - q[:, None]) <= 1
                w = np.where(mask, w, 0.0)
            total = w.sum(axis=1)
            # h_hat = sum_q tau_q |alpha_q| / sum_q |alpha_q|  (over the peak's three for "peak")
            safe = np.where(total > 0, total, 1.0)
            h = np.where(total > 0, (w * tau[None, :]).sum(axis=1) / safe, 0.5 * (lo + hi))
            out[:, c] = np.clip(h, lo, hi)
        return out

    @property
    def weights(self) -> dict[str, np.ndarray]:
        """The fictitious-term weights alpha_q per unknown delay, shape (N, m) each."""
        return {
            h: self._id_theta[:, cols].copy()
            for (_, cols, _, _), h in zip(
                [p for p in self._plan if p[0] is not None], self._taus, strict=True
            )
        }

    @property
    def grid(self) -> dict[str, np.ndarray]:
        """The fictitious delays tau_q per unknown delay, s, shape (m,) each."""
        return {h: t.copy() for h, t in self._taus.items()}
