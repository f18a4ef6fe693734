"""The local identifiability constant c1 (section 4) on a grid of H' around the truth.

c1_w = sup_{H'} ||H' - H||_1 / mean_{t in w} ||Delta(t, H')||_1, with the sup over
H' = clip(H + rho D v) (package docstring); the jumps of delayed signals are counted exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..plant import Trajectory
from .samples import _Grid, _ModelSizes
from .terms import (
    _bounds,
    _rhs_along,
)
from .thresholds import (
    DELTA_FLOOR,
    DIRECTIONS_SEED,
    FULL_GRID_MAX_UNKNOWNS,
    RANDOM_SIGNS_PER_UNKNOWN,
)


# =========================================================================================
# The local identifiability constant c1 on a grid around the truth
# =========================================================================================
def _directions(U: int, rng: np.random.Generator) -> np.ndarray:
    """Perturbation directions v for the c1 grid, shape (count, U)."""
    if U <= FULL_GRID_MAX_UNKNOWNS:
        grid = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * U, indexing="ij")).reshape(U, -1).T
        return grid[np.any(grid != 0, axis=1)]
    eye = np.eye(U)
    signs = rng.choice([-1.0, 1.0], size=(RANDOM_SIGNS_PER_UNKNOWN * U, U))
    return np.vstack([eye, -eye, signs])


@dataclass(frozen=True)
class _C1Grid:
    """Prefix sums over the samples, one row per grid point H' of the c1 grid.

    Attributes
    ----------
    delta : ndarray, shape (P, K + 1)
        Of ||Delta(t, H')||_1.
    dist_raw, dist_normed : ndarray, shape (P, K + 1)
        Of ||H' - H||_1 and ||D^-1 (H' - H)||_1.
    size : ndarray, shape (K + 1,)
        Of s1, the terms' size in 1-norms.
    """

    delta: np.ndarray
    dist_raw: np.ndarray
    dist_normed: np.ndarray
    size: np.ndarray

    def over(self, j0: int, j1: int) -> tuple[float, float]:
        """c1_w and the normalised c1~_w over the samples [j0, j1) (NaN without a grid)."""
        if not self.delta.shape[0] or j1 <= j0:
            return math.nan, math.nan
        a = self.delta[:, j1] - self.delta[:, j0]  # sum over the window of ||Delta(t, H')||_1
        size = self.size[j1] - self.size[j0]
        if np.any(a <= DELTA_FLOOR * size):
            return math.inf, math.inf
        # c1_w = ||H' - H||_1 / mean_w ||Delta(t, H')||_1 (section 4), sup over the grid
        with np.errstate(over="ignore", divide="ignore"):  # a denormal Delta: c1 = inf
            raw = np.max((self.dist_raw[:, j1] - self.dist_raw[:, j0]) / a)
            normed = np.max(
                (self.dist_normed[:, j1] - self.dist_normed[:, j0]) / a * size / (j1 - j0)
            )
        return float(raw), float(normed)


def _prefix(rows: list, K: int) -> np.ndarray:
    """Prefix sums along the samples of rows of length K, shape (len(rows), K + 1)."""
    arr = np.asarray(rows, dtype=np.float64).reshape(len(rows), K)
    return np.concatenate([np.zeros((len(rows), 1)), np.cumsum(arr, axis=1)], axis=1)


def _c1_grid(
    trajectory: Trajectory,
    grid: _Grid,
    sizes: _ModelSizes,
    radii: tuple[float, ...],
    impulse_at: list,
) -> _C1Grid:
    """H' = clip(H + rho D v) for rho in `radii` and v in `_directions`, and their sums."""
    low, high = _bounds(trajectory.scenario)
    R = sizes.ranges
    delta_rows, raw_rows, normed_rows = [], [], []
    directions = _directions(
        trajectory.scenario.action_size, np.random.default_rng(DIRECTIONS_SEED)
    )
    for radius in radii:
        for v in directions:
            theta = np.clip(grid.truth + radius * R * v, low, high)
            dtheta = theta - grid.truth
            if not np.any(dtheta):
                continue
            delta_rows.append(_delta_norm(trajectory, grid, sizes, theta, dtheta, impulse_at))
            raw_rows.append(np.abs(dtheta).sum(1))  # ||H' - H||_1
            normed_rows.append(np.abs(dtheta / R).sum(1))  # ||D^-1 (H' - H)||_1
    return _C1Grid(
        delta=_prefix(delta_rows, grid.K),
        dist_raw=_prefix(raw_rows, grid.K),
        dist_normed=_prefix(normed_rows, grid.K),
        size=np.concatenate([[0.0], np.cumsum(sizes.s1)]),
    )


def _delta_norm(
    trajectory: Trajectory,
    grid: _Grid,
    sizes: _ModelSizes,
    theta: np.ndarray,
    dtheta: np.ndarray,
    impulse_at: list,
) -> np.ndarray:
    """||Delta(t, H')||_1 at the samples, shape (K,), for H' = theta (K, U)."""
    f_pert, _ = _rhs_along(trajectory, grid.steps, theta)
    # ||Delta(t, H') - Delta(t, H)||_1 = ||f(t, H) - f(t, H')||_1, i.e. ||Delta(t, H')||_1
    # when the model represents the plant exactly (Delta(t, H) = 0)
    a_k = np.abs(sizes.f_rhs - f_pert).sum(1)
    if not impulse_at:
        return a_k
    # a jump of a delayed signal makes Delta(t, H') ~ v on [tau, tau + dh_j/(1 - h'))
    # (narrower than the samples, possibly): count its exact 1-norm content there
    t, eps = grid.t, grid.eps
    inside = np.zeros(grid.K, dtype=bool)
    extra = np.zeros(grid.K)
    for k, tau, j, v, rate in impulse_at:
        if dtheta[k, j] == 0.0:
            continue
        lo, hi = sorted((tau, tau + dtheta[k, j] / rate))
        inside |= (t >= lo - eps) & (t < hi - eps)
        extra[k] += float(np.abs(v).sum()) * (hi - lo) / grid.ds
    return np.where(inside, 0.0, a_k) + extra
