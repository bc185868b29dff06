"""solve(): the optimal expert against brute-force enumeration of every policy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from tabular import random_tabular

from salnet import StructuredMDP, exact_expected_return
from salnet.envs import gridworld as gw
from salnet.model.solve import greedy_actions, solve


def _masked_mdp(rng, S=4, A=3, horizon=None, gamma=0.9):
    T, phi, e, mu = random_tabular(rng, S, A, 2, sparse=True)
    mask = np.ones((S, A), bool)
    mask[1, 0] = mask[2, A - 1] = False
    return StructuredMDP(T, phi, e, mu, gamma, action_mask=mask, horizon=horizon), T, mask


def test_discounted_solution_dominates_every_deterministic_policy(rng):
    mdp, T, mask = _masked_mdp(rng)
    R = rng.normal(size=mask.shape)
    sol = solve(mdp, R)
    best = np.full(4, -np.inf)
    for pi in itertools.product(*[np.nonzero(m)[0] for m in mask]):
        pi = np.array(pi)
        V = np.linalg.solve(np.eye(4) - 0.9 * T[np.arange(4), pi], R[np.arange(4), pi])
        best = np.maximum(best, V)
    np.testing.assert_allclose(sol.values.numpy(), best, rtol=1e-10)
    pi = sol.policy.numpy()
    V = np.linalg.solve(np.eye(4) - 0.9 * T[np.arange(4), pi], R[np.arange(4), pi])
    np.testing.assert_allclose(V, best, rtol=1e-10)
    np.testing.assert_array_equal(sol.policy.numpy(), greedy_actions(mdp, sol.q).numpy())


def test_finite_horizon_matches_every_markov_policy_from_every_start(rng):
    H = 2
    mdp, _, mask = _masked_mdp(rng, S=3, A=2, horizon=H, gamma=1.0)
    R = rng.normal(size=(3, 2))
    sol = solve(mdp, R)
    assert sol.policy.shape == (H, 3) and sol.values.shape == (H + 1, 3)
    r = mdp.pair_vector(R)
    choices = [np.nonzero(m)[0] for m in mask]
    for s in range(3):
        start = np.eye(3)[s]
        best = max(
            exact_expected_return(mdp, np.array([p0, p1]), r, start)
            for p0 in itertools.product(*choices)
            for p1 in itertools.product(*choices)
        )
        assert float(sol.values[0, s]) == pytest.approx(best, rel=1e-12)
        assert exact_expected_return(mdp, sol.policy, r, start) == pytest.approx(best, rel=1e-12)


def test_gridworld_expert_equals_the_independent_value_iteration():
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    sol = solve(mdp, gw.state_reward(layout), discount=0.95)
    np.testing.assert_array_equal(sol.policy.numpy(), gw.expert_policy(layout))
    q = gw.optimal_q(
        gw.transition_matrix(layout.height, layout.width), gw.state_reward(layout), 0.95
    )
    np.testing.assert_allclose(mdp.to_dense(sol.q).numpy(), q, rtol=1e-9, atol=1e-9)


def test_bad_options_are_named(rng):
    mdp, _, _ = _masked_mdp(rng)
    with pytest.raises(ValueError, match="reward: expected one value per"):
        solve(mdp, np.zeros(5))
    with pytest.raises(ValueError, match="needs a finite horizon"):
        solve(mdp, np.zeros(4), discount=1.0)
    with pytest.raises(ValueError, match="horizon: expected an integer"):
        solve(mdp, np.zeros(4), horizon=0)
    with pytest.raises(ValueError, match="discount"):
        solve(mdp, np.zeros(4), discount="x")
    with pytest.raises(ValueError, match="tie_rtol"):
        solve(mdp, np.zeros(4), tie_rtol=-1)
    with pytest.raises(
        ValueError, match=r"reward: the value of pair 0 \(state 0, action 0\) is nan"
    ):
        solve(mdp, torch.full((4,), float("nan")))
