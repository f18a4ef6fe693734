"""The thresholds and resolutions of the identifiability analysis, in one place.

Every threshold is relative (the package docstring, "Scale"): none depends on the units of x, u
or the unknowns.
"""

from __future__ import annotations

#: default relative threshold on sqrt(lambda_min) of the normalised Gram matrices
TOL = 1e-4
#: default threshold on sqrt(lambda_min / lambda_max)
RCOND = 1e-6
#: default perturbation radii for c1, fractions of each unknown's range
RADII = (0.01, 0.02, 0.05)
#: a change of Delta below this fraction of the terms' size counts as none (c1 = inf); the
#: simulation's interpolation and rounding errors are far smaller (about 1e-12)
DELTA_FLOOR = 1e-9

#: default cap on the analysed instants of an episode
MAX_SAMPLES = 2000
#: default cap on the simulated steps of an episode
MAX_STEPS = 20_000

#: slack when comparing times on the dt grid, seconds (absolute)
TIME_SLACK = 1e-12
#: slack when locating window ends and impulses on the samples, relative to max(1, horizon)
RELATIVE_TIME_SLACK = 1e-9
#: decimals kept of a grid time (k * dt) to drop floating-point noise
TIME_DECIMALS = 10

#: default window T_w with unknown delays: at least horizon / this, at most horizon / ...
WINDOW_FRACTION = 20
#: ... this
WINDOW_MAX_FRACTION = 2
#: the default window without unknown delays: horizon / this
WINDOW_FRACTION_NO_DELAY = 10
#: and every default window is at least this many steps dt
WINDOW_MIN_STEPS = 10

#: the c1 grid takes every sign vector {-1, 0, 1}^U up to this many unknowns ...
FULL_GRID_MAX_UNKNOWNS = 4
#: ... and beyond it the 2U coordinate directions plus this many random sign vectors per unknown
RANDOM_SIGNS_PER_UNKNOWN = 4
#: seed of those random sign vectors (the grid is the same on every run)
DIRECTIONS_SEED = 0

#: instants at which the input's past u on [-h_max, 0] is compared with its present
PAST_INPUT_SAMPLES = 65
#: components of the least visible direction below this fraction of its largest are not named
DIRECTION_SHOWN = 0.1
#: identifiable, but sqrt(lambda_min) below this multiple of tol: "weakly identifiable"
WEAK_FACTOR = 100
#: identifiable_from within this many samples of the longest delay is explained by t = h
ONSET_SAMPLES = 2

#: relative tolerance of commensurate delays (d_i = m_i h) and of the rank tests
RATIONAL_TOL = 1e-9
#: largest multiple m_i of the base delay (the degree in nabla) that the rank condition takes
MAX_MULTIPLE = 100
#: evaluation points D of the generic rank of [U_0(D), ..., U_L(D)] for k > 0 (irrational-ish
#: values, so that no polynomial entry vanishes at all of them by accident)
RICHNESS_POINTS = (0.0, 0.7390851, -1.6180339, 2.7182818, -0.3183099)
#: singular values below this fraction of the largest count as zero in the richness rank
RANK_RTOL = 1e-9
#: decimals of an impulse's time that identify it (two jumps closer than this coincide)
IMPULSE_DECIMALS = 12
