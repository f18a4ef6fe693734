"""Delay estimators as pluggable policies: the action is the current estimate.

The sliding-mode observers of Drakunov, Perruquetti, Richard and Belkoura (2006), Algorithms A,
B and C, their variable-delay and distributed-delay forms and joint parameter estimation, and
the baselines the paper cites. ``make(name, **params)`` builds one; ``available()`` lists them.

    >>> import gymnasium as gym, delay_env, estimators
    >>> env = gym.make("delay_env/Example1-v0")
    >>> obs, info = env.reset(seed=0)
    >>> est = estimators.make("algorithm_a")
    >>> estimate = est.reset(info["model"])
    >>> obs, reward, terminated, truncated, info = env.step(estimate)
    >>> estimate = est(obs)
"""

from . import baselines  # noqa: E402, F401  (registers the literature's estimators)
from .base import Estimator, NotApplicable, ObservationError, available, make, register
from .fit import FitResult, fit, fit_batch
from .sliding_mode import AlgorithmA, AlgorithmB, AlgorithmC, DistributedDelay, SlidingModeEstimator

__all__ = [
    "Estimator",
    "NotApplicable",
    "ObservationError",
    "available",
    "make",
    "register",
    "AlgorithmA",
    "AlgorithmB",
    "AlgorithmC",
    "DistributedDelay",
    "SlidingModeEstimator",
    "FitResult",
    "fit",
    "fit_batch",
]
