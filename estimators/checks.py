"""A generic battery every registered estimator passes (river's ``yield_checks`` pattern).

``yield_checks(estimator)`` yields check functions ``check(estimator, case)``; a `CheckCase` is a
short episode of a scenario the estimator applies to, with recorded observations and models,
single and batched. A new estimator gets every check by being registered; parameter sets come
from its class's ``_unit_test_params()``.
"""

from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from delay_env import DelayIdVectorEnv, load_scenario
from delay_env.scenario_types import Scenario

from .base import Estimator, NotApplicable, ObservationError

__all__ = ["CheckCase", "check_cases", "yield_checks"]

#: sub-envs of the batched checks
BATCH = 3
#: steps of every check episode
STEPS = 60


@dataclass(eq=False)
class CheckCase:
    """Recorded observations of a short episode, batched (N = BATCH) and as singles."""

    scenario: Scenario
    models: list[dict]
    observations: list[dict[str, np.ndarray]]  # per step, batched arrays (N, ...)
    seed: int

    def single_models(self) -> list[dict]:
        return self.models

    def single_obs(self, step: int, i: int) -> dict[str, np.ndarray]:
        return {k: v[i].copy() for k, v in self.observations[step].items()}


def _check_scenarios() -> list[Scenario]:
    kernel = {
        "name": "check_kernel",
        "dt": 0.01,
        "duration": 1.0,
        "params": {"a": -1.0},
        "terms": [{"delay": 0.0, "A": [["a"]]}],
        "kernels": [{"name": "w", "from": 0.0, "to": 0.5, "weight": "uniform", "A": [[0.8]]}],
        "initial": {"past": [1.0], "x0": [1.0]},
        "unknown": {"w": {"grid": 3, "min": 0.0, "max": 2.0, "guess": 0.5}},
    }
    joint = {
        "name": "check_joint",
        "dt": 0.01,
        "duration": 1.0,
        "params": {"a": -1.0, "b": 2.0, "h": 0.3},
        "terms": [{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "B": [["b"]]}],
        "input": {"kind": "smooth_random", "amplitude": 1.0},
        "initial": {"past": [0.0], "x0": [0.5]},
        "unknown": {
            "a": {"min": -3.0, "max": 0.0},
            "b": {"min": 0.0, "max": 4.0},
            "h": {"min": 0.0, "max": 0.6},
        },
    }
    input_delay = {
        "name": "check_input_delay",
        "dt": 0.01,
        "duration": 1.0,
        "params": {"a": -1.0, "b": 2.0, "h": 0.3},
        "terms": [{"delay": 0.0, "A": [["a"]]}, {"delay": "h", "B": [["b"]]}],
        "input": {"kind": "smooth_random", "amplitude": 1.0},
        "initial": {"past": [0.0], "x0": [0.5]},
        "unknown": {"h": {"min": 0.0, "max": 0.6}},
    }
    short = lambda name: dataclasses.replace(load_scenario(name), duration=1.0)  # noqa: E731
    return [
        short("example1"),
        short("example2"),
        load_scenario(joint),
        load_scenario(input_delay),
        load_scenario(kernel),
    ]


def check_cases(seed: int = 3) -> list[CheckCase]:
    """One recorded case per check scenario (N = BATCH sub-envs, seeds seed..seed+N-1)."""
    cases = []
    for sc in _check_scenarios():
        venv = DelayIdVectorEnv(BATCH, sc)
        obs, infos = venv.reset(seed=seed)
        models = list(infos["model"])
        observations = []
        action = np.stack([m["guess"] for m in models])
        for _ in range(STEPS):
            obs, _, _, _, _ = venv.step(action)
            observations.append({k: v.copy() for k, v in obs.items()})
        cases.append(CheckCase(sc, models, observations, seed))
    return cases


class _GuardedModel(dict):
    """A model that fails loudly if an estimator looks for the truth in it."""

    def __getitem__(self, key):
        if "truth" in str(key) or "true" in str(key):
            raise AssertionError(f"estimator read {key!r} from the model")
        return super().__getitem__(key)

    def get(self, key, default=None):
        if "truth" in str(key) or "true" in str(key):
            raise AssertionError(f"estimator read {key!r} from the model")
        return super().get(key, default)


def _run_single(est: Estimator, case: CheckCase, i: int) -> np.ndarray:
    out = [est.reset(_GuardedModel(case.models[i]), seed=case.seed)]
    for k in range(len(case.observations)):
        out.append(est(case.single_obs(k, i)))
    return np.array(out)


def _run_batch(est: Estimator, case: CheckCase) -> np.ndarray:
    out = [est.reset([_GuardedModel(m) for m in case.models], seed=case.seed)]
    for obs in case.observations:
        out.append(est({k: v.copy() for k, v in obs.items()}))
    return np.array(out)


# -- the checks ----------------------------------------------------------------------------
def check_shapes_single(est: Estimator, case: CheckCase) -> None:
    U = case.scenario.action_size
    traj = _run_single(est.clone(), case, 0)
    assert traj.shape == (STEPS + 1, U), traj.shape
    assert traj.dtype == np.float64
    assert np.isfinite(traj).all(), "estimates must be finite"
    low, high = case.models[0]["low"], case.models[0]["high"]
    assert (traj >= low - 1e-12).all() and (traj <= high + 1e-12).all(), "estimate out of bounds"


def check_shapes_batch(est: Estimator, case: CheckCase) -> None:
    traj = _run_batch(est.clone(), case)
    assert traj.shape == (STEPS + 1, BATCH, case.scenario.action_size), traj.shape
    assert np.isfinite(traj).all()


def check_batch_equals_singles(est: Estimator, case: CheckCase) -> None:
    batch = _run_batch(est.clone(), case)
    for i in range(BATCH):
        single = _run_single(est.clone(), case, i)
        np.testing.assert_allclose(
            batch[:, i],
            single,
            rtol=0,
            atol=1e-12,
            err_msg=f"sub-env {i} of a batch differs from a single run",
        )


def check_clone_and_repr(est: Estimator, case: CheckCase) -> None:
    twin = est.clone()
    assert type(twin) is type(est)
    assert twin is not est
    assert repr(twin) == repr(est)
    assert twin.get_params() == est.get_params()
    rebuilt = type(est)(**est.get_params())
    assert repr(rebuilt) == repr(est)
    for name in est.get_params():
        assert hasattr(est, name), f"__init__ argument {name} not stored under its own name"


def check_seeding(est: Estimator, case: CheckCase) -> None:
    a = _run_batch(est.clone(), case)
    b = _run_batch(est.clone(), case)
    np.testing.assert_array_equal(a, b, err_msg="same seed, different estimates")


def check_pickling(est: Estimator, case: CheckCase) -> None:
    e = est.clone()
    e.reset([_GuardedModel(m) for m in case.models], seed=case.seed)
    half = len(case.observations) // 2
    for obs in case.observations[:half]:
        e(obs)
    twin = pickle.loads(pickle.dumps(e))
    for obs in case.observations[half:]:
        np.testing.assert_array_equal(e(obs), twin(obs), err_msg="pickled copy diverged")
    pickle.loads(pickle.dumps(est.clone()))


def check_nan_observation(est: Estimator, case: CheckCase) -> None:
    e = est.clone()
    e.reset([_GuardedModel(m) for m in case.models], seed=case.seed)
    first = e(case.observations[0])
    bad = {k: v.copy() for k, v in case.observations[1].items()}
    bad["x"][1, 0] = np.nan
    try:
        e(bad)
    except ObservationError:
        pass
    else:
        raise AssertionError("a NaN observation must raise ObservationError")
    wrong = {k: v[:, :0] if k == "x" else v for k, v in case.observations[1].items()}
    try:
        e(wrong)
    except ObservationError:
        pass
    else:
        raise AssertionError("a wrongly shaped observation must raise ObservationError")
    # the bad calls changed nothing: continuing equals a run without them
    ref = est.clone()
    ref.reset([_GuardedModel(m) for m in case.models], seed=case.seed)
    np.testing.assert_array_equal(ref(case.observations[0]), first)
    np.testing.assert_array_equal(ref(case.observations[1]), e(case.observations[1]))


def check_never_reads_truth(est: Estimator, case: CheckCase) -> None:
    model = case.models[0]
    sc = model["scenario"]
    hidden = {u.name for u in sc.unknowns}
    for p in sc.params:
        if p.name in hidden:
            assert p.kind == "unknown" and np.isnan(p.value), "the model leaks a true value"
    # the guarded model raises if the estimator asks for a truth; outputs stay finite although
    # the hidden values are NaN in the model
    traj = _run_single(est.clone(), case, 0)
    assert np.isfinite(traj).all()


CHECKS: tuple[Callable[[Estimator, CheckCase], None], ...] = (
    check_shapes_single,
    check_shapes_batch,
    check_batch_equals_singles,
    check_clone_and_repr,
    check_seeding,
    check_pickling,
    check_nan_observation,
    check_never_reads_truth,
)


def applicable_case(est: Estimator, cases: list[CheckCase]) -> CheckCase | None:
    """The first case whose scenario `est` accepts (NotApplicable skips a case)."""
    for case in cases:
        try:
            est.clone().reset(case.models[0], seed=case.seed)
        except NotApplicable:
            continue
        return case
    return None


def yield_checks(est: Estimator) -> Iterator[Callable[[Estimator, CheckCase], None]]:
    """Every generic check, to run as ``check(est, case)``."""
    yield from CHECKS
