"""Objectworld (Levine et al. 2011): generator, features, true reward, EVD."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from salnet.envs import objectworld as ow
from salnet.model.solve import solve


def test_world_is_seeded_and_valid():
    a, b = ow.make_world(8, 3, 6, seed=4), ow.make_world(8, 3, 6, seed=4)
    assert np.array_equal(a.objects, b.objects)
    cells = a.objects[:, 0] * 8 + a.objects[:, 1]
    assert len(np.unique(cells)) == 6 and a.objects[:, 2:].max() < 3
    with pytest.raises(ValueError, match="num_objects: 70 exceeds the 64 cells"):
        ow.make_world(8, 2, 70, seed=0)
    with pytest.raises(ValueError, match="wind"):
        ow.make_world(8, 2, 3, wind=1.5, seed=0)
    with pytest.raises(ValueError, match="exactly one of seed and rng"):
        ow.make_world(8, 2, 3)


def test_features_and_reward_by_hand():
    # 5x5, objects: (0, 0) inner 0 outer 0; (4, 4) inner 1 outer 1
    world = ow.ObjectWorld(5, 2, np.array([[0, 0, 0, 0], [4, 4, 1, 1]]), 0.0)
    cont = ow.world_features(world, "continuous")
    assert cont.shape == (25, 4)
    assert cont[0].tolist() == [0.0, np.hypot(4, 4), 0.0, np.hypot(4, 4)]
    disc = ow.world_features(world, "discrete")
    assert disc.shape == (25, 2 * 2 * 5) and set(np.unique(disc)) <= {0.0, 1.0}
    # state 7 = (1, 2): distance to (0,0) is sqrt(5) ~ 2.24 -> within d >= 3 of inner colour 0
    assert disc[7, :5].tolist() == [0, 0, 1, 1, 1]
    r = ow.world_reward(world).reshape(5, 5)
    # near outer 0 (d <= 3) and outer 1 (d <= 2): (2, 2) has d = 2.83 and 2.83: -1
    assert r[0, 0] == -1 and r[4, 4] == 0 and r[2, 2] == -1
    world2 = ow.ObjectWorld(5, 2, np.array([[2, 1, 0, 0], [2, 3, 1, 1]]), 0.0)
    assert ow.world_reward(world2).reshape(5, 5)[2, 2] == 1


def test_mdp_transitions_wind_and_evd():
    world = ow.make_world(6, 2, 5, wind=0.3, seed=1)
    mdp = ow.make_mdp(world)
    assert (mdp.num_states, mdp.num_actions, mdp.num_features) == (36, 5, 2 * 2 * 6)
    T = mdp.policy_matrix(mdp.policy_pairs(np.zeros(36, dtype=int))).numpy()  # stay
    np.testing.assert_allclose(T.sum(1), 1.0)
    assert T[14, 14] == pytest.approx(0.7 + 0.3 / 5)
    truth = torch.as_tensor(ow.world_reward(world))[mdp.pair_state]
    assert ow.expected_value_difference(world, mdp, truth) == pytest.approx(0.0, abs=1e-12)
    assert ow.expected_value_difference(world, mdp, -truth) > 0.1
    pi = ow.expert_policy(world, mdp)
    assert np.array_equal(pi, solve(mdp, truth).policy.numpy())
