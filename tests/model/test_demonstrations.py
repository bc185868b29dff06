"""Demonstrations as users have them: Gymnasium episodes, imitation trajectories, noisy experts."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from tabular import random_tabular

import salnet
from salnet import Demonstration, StructuredMDP
from salnet.learning import learn_mce_irl, soft_value_iteration


@pytest.fixture
def path_mdp():
    """A path 0 - 1 - 2 - 3 with 3 actions everywhere, uniform transitions."""
    S, A = 4, 3
    return StructuredMDP(
        np.full((S, A, S), 1 / S),
        np.zeros((S, A, 1)),
        [[0, 1], [1, 2], [2, 3]],
        np.ones(S) / S,
        0.9,
    )


def test_the_public_names_are_one_class_and_the_old_shim_is_gone():
    import importlib

    from salnet.model.demonstrations import Demonstration as new

    assert new is salnet.Demonstration is salnet.learning.Demonstration
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("salnet.learning.demonstrations")


def test_noisy_single_trajectory_is_reduced_by_majority_vote(path_mdp):
    # state 0: actions 1, 1, 0 -> 1; state 2: actions 2, 0 -> tie, lowest index 0; state 3 once
    traj = [(0, 1), (2, 2), (0, 1), (3, 1), (2, 0), (0, 0)]
    demo = Demonstration.from_trajectories(path_mdp, [traj])
    np.testing.assert_array_equal(demo.states, [0, 2, 3])
    np.testing.assert_array_equal(demo.counts, [[1, 2, 0], [1, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(demo.policy, [1, 1, 0, 1])  # state 1: nearest is 0 (BFS order)
    assert demo.episodes == 1 and demo.steps.shape == (6, 3)
    with pytest.raises(ValueError, match=r"state 0 is demonstrated with actions \[0, 1\]"):
        Demonstration.from_trajectories(path_mdp, [traj], reduce="unanimous")
    with pytest.raises(ValueError, match="reduce: expected one of"):
        Demonstration.from_trajectories(path_mdp, [traj], reduce="vote")


def test_gymnasium_style_episodes_and_trajectory_objects_agree(path_mdp):
    obs, acts = [0, 2, 0, 3], [1, 2, 1]  # T + 1 observations, T actions
    rows = Demonstration.from_trajectories(path_mdp, [list(zip(obs, acts, strict=False))])
    variants = [
        Demonstration.from_episodes(path_mdp, [(obs, acts)]),
        Demonstration.from_episodes(path_mdp, [(np.array(obs)[:, None], np.array(acts))]),
        Demonstration.from_trajectories(
            path_mdp, [{"observations": obs, "actions": acts, "infos": [{}] * 3, "terminal": True}]
        ),
        Demonstration.from_trajectories(path_mdp, [{"obs": obs[:3], "acts": acts}]),
        Demonstration.from_trajectories(
            path_mdp,
            [SimpleNamespace(obs=np.array(obs), acts=np.array(acts), infos=None, terminal=False)],
        ),
        Demonstration.from_episodes(
            path_mdp, [(np.eye(4)[obs], acts)], state_of=lambda o: int(np.argmax(o))
        ),
    ]
    for v in variants:
        np.testing.assert_array_equal(v.policy, rows.policy)
        np.testing.assert_array_equal(v.counts, rows.counts)
        np.testing.assert_array_equal(v.steps, rows.steps)


def test_imitation_trajectory_objects():
    types = pytest.importorskip("imitation.data.types")
    S, A = 3, 2
    mdp = StructuredMDP(np.full((S, A, S), 1 / S), np.zeros((S, A, 1)), [], np.ones(S) / S, 0.9)
    trajs = [
        types.Trajectory(obs=np.array([0, 1, 2]), acts=np.array([1, 0]), infos=None, terminal=True),
        types.Trajectory(obs=np.array([0, 2]), acts=np.array([0]), infos=None, terminal=False),
    ]
    demo = Demonstration.from_trajectories(mdp, trajs)
    np.testing.assert_array_equal(demo.counts, [[1, 1], [1, 0]])
    np.testing.assert_array_equal(demo.policy[[0, 1]], [0, 0])  # state 0 tie -> action 0
    assert demo.episodes == 2


def test_bad_episodes_name_the_problem(path_mdp):
    with pytest.raises(ValueError, match=r"trajectories\[0\]: 5 observations for 3 actions"):
        Demonstration.from_episodes(path_mdp, [([0, 1, 2, 3, 0], [0, 0, 0])])
    with pytest.raises(ValueError, match="pass state_of"):
        Demonstration.from_episodes(path_mdp, [(np.eye(4)[[0, 1]], [0])])
    with pytest.raises(ValueError, match="needs 'observations'"):
        Demonstration.from_trajectories(path_mdp, [{"obs": [0, 1]}])
    with pytest.raises(ValueError, match="state_of applies to observations"):
        Demonstration.from_trajectories(path_mdp, [[(0, 1)]], state_of=int)
    with pytest.raises(
        ValueError, match="episodes\\[0\\]: expected an \\(observations, actions\\)"
    ):
        Demonstration.from_episodes(path_mdp, [5])
    with pytest.raises(ValueError, match="no \\(state, action\\) pair"):
        Demonstration.from_episodes(path_mdp, [([0], [])])
    with pytest.raises(TypeError, match="trajectories: expected an iterable"):
        Demonstration.from_trajectories(path_mdp, 3)


def test_empirical_weights_by_hand(path_mdp):
    demo = Demonstration.from_trajectories(path_mdp, [[(0, 1), (2, 2), (0, 1)], [(0, 1)]])
    pairs, w = demo.empirical_weights(path_mdp, 0.5)
    p01, p22 = path_mdp.pair_index([0, 2], [1, 2]).tolist()
    got = dict(zip(pairs.tolist(), w.tolist(), strict=False))
    assert got == pytest.approx({p01: (1 + 0.25 + 1) / 2, p22: 0.5 / 2})
    pairs, w = demo.empirical_weights(path_mdp, 0.5, horizon=2)
    assert w.shape == (2, 2)
    got = {p: w[:, i].tolist() for i, p in enumerate(pairs.tolist())}
    assert got == {p01: [1.0, 0.0], p22: [0.0, 0.25]}  # the step at t = 2 lies beyond H
    with pytest.raises(ValueError, match="needs observed trajectories"):
        Demonstration.full(path_mdp, [0, 0, 0, 0]).empirical_weights(path_mdp, 0.5)


def test_mce_irl_empirical_weighting_maximises_the_count_likelihood(rng):
    T, phi, e, mu = random_tabular(rng, 4, 2, 2)
    mdp = StructuredMDP(T, phi, e, mu, 0.8)
    noisy = [[(0, 1), (1, 0), (0, 1), (2, 1), (0, 0), (3, 1), (1, 1), (1, 0)]]
    demo = Demonstration.from_trajectories(mdp, noisy)
    model = learn_mce_irl(mdp, demo, l2=0.1, state_weighting="empirical")
    pairs, w = demo.empirical_weights(mdp, 0.8)
    phi_t = mdp.features

    def objective(theta):  # the exact log-likelihood of the observed actions, by definition
        _, _, log_pi = soft_value_iteration(mdp, phi_t @ theta)
        return float((w * log_pi[pairs]).sum() - 0.05 * (theta**2).sum())

    theta = model.theta.detach()
    best = objective(theta)
    for d in torch.eye(2, dtype=torch.float64):
        for h in (1e-3, -1e-3):
            assert objective(theta + h * d) < best
    reduced = learn_mce_irl(mdp, demo, l2=0.1)  # occupancy of the majority policy instead
    assert not torch.allclose(reduced.theta, model.theta, atol=1e-3)
    with pytest.raises(ValueError, match="state_weighting: expected"):
        learn_mce_irl(mdp, demo, state_weighting="visits")
