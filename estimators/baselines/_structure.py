"""The single-input-delay structure the signal-processing baselines need.

`gradient` (eqs. 15-16, ref. [7]) and `cross_correlation` both estimate one delay h between u
and its delayed copy v(t) = u(t - h). In a plant they see v through the model: they accept a
scenario of the form

    x'(t) = (known terms) + B_h u(t - h)

where h is the only unknown, every term delayed by h in some equation has no x entries there
(only B entries), those B entries are numbers or known constant parameters, the summed B_h
(n x p) has full column rank p, and h appears in no matrix. Then

    v(t) = B_h^+ (x'(t) - known terms) = u(t - h_hat) + B_h^+ Delta(t, h_hat),    (32)

with B_h^+ = (B_h^T B_h)^{-1} B_h^T and Delta the paper's switching function at any h_hat, so v
comes from `core.residual_and_jacobian` on the estimator's history (no second copy of the
model). Anything else raises `NotApplicable` with the reason.
"""

from __future__ import annotations

import numpy as np

from delay_env.scenario_types import Scenario

from ..base import NotApplicable, require_linear

__all__ = ["input_delay_structure"]


def _entry_value(sc: Scenario, entry, name: str, where: str) -> float:
    if entry.param is None:
        return float(entry.coefficient)
    prm = sc.param(entry.param)
    if prm.kind != "constant":
        raise NotApplicable(
            f"{name}: {where} uses parameter {entry.param!r}, which is "
            f"{'unknown' if prm.kind == 'unknown' else 'time-varying'}; the input gain B_h of "
            "the delayed input must be known and constant"
        )
    return float(entry.coefficient) * float(prm.value)


def input_delay_structure(name: str, sc: Scenario) -> np.ndarray:
    """B_h^+ (p, n) for a scenario x' = (known terms) + B_h u(t - h) with h the only unknown.

    Raises
    ------
    NotApplicable
        With the reason, for any other structure (see the module docstring).
    """
    require_linear(name, sc, "needs the linear structure x' = (known terms) + B_h u(t - h)")
    if sc.inputs < 1:
        raise NotApplicable(f"{name}: estimates an input delay; the scenario has no input u")
    if len(sc.unknowns) != 1 or sc.unknowns[0].kind != "param":
        raise NotApplicable(
            f"{name}: estimates a single input delay with every other parameter known "
            f"(ref. [7]); the unknowns are {list(sc.unknown_names)}"
        )
    h = sc.unknowns[0].name
    if h not in sc.delay_params():
        raise NotApplicable(f"{name}: the unknown {h!r} is not a delay")
    n, p = sc.states, sc.inputs
    B_h = np.zeros((n, p))
    for t_idx, term in enumerate(sc.terms):
        for matrix in (term.A, term.B):
            for row in matrix or ():
                if any(e.param == h for e in row):
                    raise NotApplicable(f"{name}: the delay {h!r} is also a matrix entry")
        for j, d in enumerate(term.delay):
            if d != h:
                continue
            where = f"terms[{t_idx}]"
            if term.A is not None and any(e.coefficient != 0.0 for e in term.A[j]):
                raise NotApplicable(
                    f"{name}: {where} delays the state x by {h!r} in equation {j}; only an "
                    "input delay (B entries alone) can be reconstructed as v(t) = u(t - h)"
                )
            if term.B is not None:
                for col, e in enumerate(term.B[j]):
                    if e.coefficient != 0.0:
                        B_h[j, col] += _entry_value(sc, e, name, f"{where}.B[{j}][{col}]")
    for ker in sc.kernels:
        for matrix in (ker.A, ker.B):
            for row in matrix or ():
                if any(e.param == h for e in row):
                    raise NotApplicable(f"{name}: the delay {h!r} is also a kernel entry")
    if np.linalg.matrix_rank(B_h) < p:
        raise NotApplicable(
            f"{name}: the input gain B_h of u(t - {h}) has rank {np.linalg.matrix_rank(B_h)} "
            f"< p = {p}; v(t) = u(t - h) cannot be reconstructed"
        )
    return np.linalg.pinv(B_h)
