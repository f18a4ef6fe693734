"""The generic battery (estimators.checks) on every registered estimator and parameter set."""

import pytest

import estimators
from estimators.base import estimator_class
from estimators.checks import CHECKS, applicable_case, check_cases


@pytest.fixture(scope="module")
def cases():
    return check_cases()


def _params():
    for name in estimators.available():
        for k, params in enumerate(estimator_class(name)._unit_test_params()):
            yield pytest.param(name, params, id=f"{name}-{k}")


@pytest.mark.parametrize("name,params", list(_params()))
@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
def test_generic(name, params, check, cases):
    est = estimators.make(name, **params)
    case = applicable_case(est, cases)
    assert case is not None, f"{name} applies to none of the check scenarios"
    check(est, case)


def test_registry_lists_the_papers_estimators():
    names = set(estimators.available())
    assert {"algorithm_a", "algorithm_b", "algorithm_c", "distributed"} <= names


def test_make_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="unknown estimator 'nope'"):
        estimators.make("nope")
    with pytest.raises(ValueError, match="unknown parameter"):
        estimators.make("algorithm_a", gian=0.3)
