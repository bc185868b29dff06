"""Training on noised copies: the block-diagonal union is exact, collapse is detected."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch
from tabular import random_tabular

from salnet import StructuredMDP
from salnet.learning import Demonstration, learn
from salnet.learning.planned_copies import disjoint_union, learn_noised, noised_training_set
from salnet.model.likelihood import PolicyNeighbourhood


def _mdp(rng, phi=None, horizon=None, S=5, A=3, K=2):
    T, phi0, edges, mu0 = random_tabular(rng, S, A, K)
    phi = phi0 if phi is None else phi
    return StructuredMDP(T, phi, edges, mu0, 0.9, horizon=horizon), (T, edges, mu0)


@pytest.mark.parametrize("horizon", [None, 3])
def test_union_likelihood_is_the_sum_of_the_copies(rng, horizon):
    base, (T, edges, mu0) = _mdp(rng, horizon=horizon)
    copies = [
        StructuredMDP(T, rng.normal(size=(5, 3, 2)), edges, mu0, 0.9, horizon=horizon)
        for _ in range(2)
    ]
    expert = rng.integers(0, 3, size=5)
    demo = Demonstration.from_trajectories(base, [[(0, expert[0]), (3, expert[3])]])
    it = iter(copies)
    union, demos = noised_training_set(base, demo, lambda g: next(it), copies=2)
    assert union.num_states == 15 and len(demos) == 3
    theta, lam = torch.as_tensor(rng.normal(size=2)), torch.tensor([0.6], dtype=torch.float64)
    total = sum(
        PolicyNeighbourhood(union, d.policy, "one_state", states=d.states)(
            union.features @ theta, union.edge_features @ lam
        )
        for d in demos
    )
    separate = sum(
        PolicyNeighbourhood(m, demo.policy, "one_state", states=demo.states)(
            m.features @ theta, m.edge_features @ lam
        )
        for m in [base, *copies]
    )
    assert float(total) == pytest.approx(float(separate), abs=1e-9)
    _, blocks = disjoint_union([base, *copies])
    np.testing.assert_array_equal(blocks[2], np.arange(10, 15))


def test_identical_copies_equal_a_weaker_prior(rng):
    """K identical copies plus the clean MDP: (K + 1) log P + l2/2 |x|^2, the clean fit with
    l2 / (K + 1)."""
    mdp, _ = _mdp(rng)
    expert = rng.integers(0, 3, size=5)
    demo = Demonstration.full(mdp, expert)
    model = learn_noised(
        mdp, demo, lambda g: mdp, copies=2, l2=0.3, check_separable=False, tol_grad=1e-10
    )
    ref = learn(mdp, demo, l2=0.1, check_separable=False, tol_grad=1e-10)
    torch.testing.assert_close(model.theta, ref.theta, atol=1e-6, rtol=0)
    torch.testing.assert_close(model.lam, ref.lam, atol=1e-6, rtol=0)
    assert not model.noised["collapsed"]


def test_collapse_is_detected_and_reported(rng, caplog):
    """Copies whose features are unrelated to the expert pull the reward towards 0."""
    T, phi, edges, mu0 = random_tabular(rng, 6, 3, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    R = phi @ np.array([3.0, -2.0])
    V = np.zeros(6)
    for _ in range(1000):
        V = (R + 0.9 * T @ V).max(1)
    expert = (R + 0.9 * T @ V).argmax(1)
    demo = Demonstration.full(mdp, expert)

    def unrelated(g):
        return StructuredMDP(T, g.normal(size=phi.shape), edges, mu0, 0.9)

    with caplog.at_level(logging.WARNING, logger="salnet.learning.planned_copies"):
        model = learn_noised(mdp, demo, unrelated, copies=30, l2=1e-2, check_separable=False)
    rep = model.noised
    assert rep["collapsed"] and rep["range_ratio"] < 0.1
    assert "collapsed" in caplog.text
    with torch.no_grad():
        r = model.reward_of(mdp)
    assert float(r.max() - r.min()) == pytest.approx(rep["reward_range"])


def test_copies_are_validated(rng):
    mdp, _ = _mdp(rng)
    other, _ = _mdp(rng, S=4)
    demo = Demonstration.full(mdp, np.zeros(5, dtype=np.int64))
    with pytest.raises(ValueError, match="make_copy"):
        noised_training_set(mdp, demo, lambda g: other)
    with pytest.raises(ValueError, match="copies"):
        noised_training_set(mdp, demo, lambda g: mdp, copies=0)
    with pytest.raises(ValueError, match="collapse_ratio"):
        learn_noised(mdp, demo, lambda g: mdp, collapse_ratio=2.0)
    h3, _ = _mdp(rng, horizon=3)
    with pytest.raises(ValueError, match="expected"):
        disjoint_union([mdp, h3])
