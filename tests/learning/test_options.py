"""One learner interface: ``salnet.learn(method=...)`` takes every method, and the option classes
of :mod:`salnet.learning.options` (checked by :mod:`salnet.checks`) give one rule per setting for
every learner."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tabular import random_tabular

import salnet
from salnet.checks import check_discount, check_fixed_reward, check_positive_int
from salnet.learning import LEARNERS, Demonstration, learn, learn_mce_irl
from salnet.learning.options import OptimizerOptions, PriorOptions


@pytest.fixture
def small():
    T, phi, edges, mu0 = random_tabular(np.random.default_rng(3), 4, 2, 2)
    mdp = salnet.StructuredMDP(T, phi, edges, mu0, 0.9)
    return mdp, Demonstration.full(mdp, np.array([0, 1, 1, 0]))


def test_learn_accepts_every_method_and_mce_irl_is_learn_mce_irl(small):
    mdp, demo = small
    assert set(LEARNERS) == {"sal", "maxent", "amn", "logreg", "mce_irl"}
    for method in LEARNERS:
        model = learn(mdp, demo, method=method, max_iter=30, check_separable=False)
        assert model.method == method and torch.isfinite(model.theta).all()
    a = learn(mdp, demo, method="mce_irl", l2=0.1, max_iter=30)
    b = learn_mce_irl(mdp, demo, l2=0.1, max_iter=30)
    torch.testing.assert_close(a.theta, b.theta, rtol=0, atol=0)  # the same computation


def test_mce_irl_refuses_options_it_does_not_have(small):
    mdp, demo = small
    with pytest.raises(ValueError, match="policy_set.*do not apply"):
        learn(mdp, demo, method="mce_irl", policy_set="all")


@pytest.mark.parametrize("method", LEARNERS)
@pytest.mark.parametrize(
    "bad",
    [
        {"l2": True},
        {"l2": -1.0},
        {"l2": float("nan")},
        {"max_iter": 0},
        {"max_iter": True},
        {"tol_grad": float("inf")},
    ],
)
def test_one_rule_for_every_learner(small, method, bad):
    mdp, demo = small
    key = next(iter(bad))
    with pytest.raises(ValueError, match=f"^{key}: expected"):
        learn(mdp, demo, method=method, **bad)


def test_demonstrations_are_checked_once_for_every_learner(small):
    mdp, _ = small
    for method in LEARNERS:
        with pytest.raises(ValueError, match="at least one Demonstration"):
            learn(mdp, [], method=method)
        with pytest.raises(TypeError, match=r"demonstrations\[0\]: expected a Demonstration"):
            learn(mdp, [np.zeros(4)], method=method)


def test_option_checks():
    assert check_positive_int("n", 3.0) == 3 and check_positive_int("n", 0, minimum=0) == 0
    for bad in (0, -2, 1.5, "3", None, True):
        with pytest.raises(ValueError, match="n: expected an integer >= 1"):
            check_positive_int("n", bad)
    assert check_discount("gamma", 0.95) == 0.95
    assert check_discount("gamma", 1.0, allow_one=True) == 1.0
    for bad in (1.0, -0.1, float("nan"), "0.9"):
        with pytest.raises(ValueError, match=r"gamma: expected a number in \[0, 1\)"):
            check_discount("gamma", bad)
    assert check_fixed_reward({0: 1}, 2) == {0: 1.0}
    with pytest.raises(ValueError, match=r"index 2 outside \[0, 2\)"):
        check_fixed_reward({2: 1.0}, 2)
    with pytest.raises(ValueError, match=r"fixed_reward\[0\]: expected a finite number"):
        check_fixed_reward({0: float("nan")})
    assert OptimizerOptions(max_iter=5.0).max_iter == 5
    assert PriorOptions(l2=0).l2 == 0.0
