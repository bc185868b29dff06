"""Gymnasium / seals bridge: the built MDPs against the environments' own env.step rollouts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import salnet

gym = pytest.importorskip("gymnasium")
from salnet.envs.gym import (
    TabularPolicy,
    from_gymnasium,
    from_seals,
    grid_graph,
    rollout,
    to_seals,
)


def _agree(exact: float, stats, sigmas: float = 4.0) -> None:
    assert abs(exact - stats.mean) <= sigmas * stats.stderr + 1e-9, (
        exact,
        stats.mean,
        stats.stderr,
    )


def test_frozenlake_slippery_exact_returns_equal_env_rollouts(rng):
    env = gym.make("FrozenLake-v1", is_slippery=True)
    b = from_gymnasium(env)
    assert b.mdp.num_states == 17 and b.terminal == 16 and b.episode_steps == 100
    expert = salnet.solve(b.mdp, b.reward).policy
    random_policy = rng.integers(0, 4, size=16)
    for seed, policy in [(0, expert), (1, random_policy)]:
        exact = b.expected_return(policy)
        stats = rollout(env, b.policy(policy), episodes=2000, seed=seed)
        _agree(exact, stats)
    assert 0.7 < b.expected_return(expert) < 0.8  # the known optimum of 4x4 slippery is ~0.74


def test_frozenlake_model_by_hand():
    b = from_gymnasium(gym.make("FrozenLake-v1", is_slippery=True))
    T = b.mdp.dense_transitions().numpy()
    R = b.mdp.to_dense(b.reward).numpy()
    # state 14 (bottom row, left of the goal), RIGHT: goal w.p. 1/3, up to 10, down stays at 14
    assert R[14, 2] == pytest.approx(1 / 3)
    np.testing.assert_allclose(T[14, 2, [10, 14, 16]], [1 / 3, 1 / 3, 1 / 3])
    # holes (5, 7, 11, 12) and the goal end the episode: entering them goes to the terminal
    assert T[4, 1, 16] == pytest.approx(1 / 3)  # from 4 DOWN may slip right into hole 5
    assert T[16, 0, 16] == 1 and b.mdp.num_valid_actions[16] == 1 and R[16, 0] == 0
    # outcome features explain the true reward linearly
    np.testing.assert_allclose(b.mdp.features.numpy() @ b.true_weights, b.reward.numpy())
    assert len(b.feature_names) == 3
    # holes and the goal: every action is equivalent, so one action is kept and their 12 grid
    # edges (of 24) are removed; returns are those of the unreduced bridge
    np.testing.assert_array_equal(np.flatnonzero(b.reduced), [5, 7, 11, 12, 15])
    assert b.mdp.num_valid_actions[[5, 7, 11, 12, 15]].tolist() == [1] * 5
    assert b.mdp.edges.shape == (12, 2)
    assert not np.isin(b.mdp.edges.numpy(), [5, 7, 11, 12, 15]).any()


def test_reducing_equivalent_actions_keeps_every_return(rng):
    env = gym.make("FrozenLake-v1", is_slippery=True, map_name="8x8")
    full = from_gymnasium(env, reduce_equivalent=False)
    red = from_gymnasium(env)
    assert full.mdp.edges.shape[0] == 112 and red.mdp.num_pairs == 257 - 3 * 11
    for _ in range(5):
        policy = rng.integers(0, 4, size=64)  # any action, also at the reduced states
        assert red.expected_return(policy) == pytest.approx(full.expected_return(policy), abs=1e-12)
    # the user's own MDP: a state whose two actions are equal is found, others are not
    T = np.zeros((3, 2, 3))
    T[0, 0, 1] = T[0, 1, 2] = T[1, :, 2] = T[2, :, 2] = 1.0
    phi = np.ones((3, 2, 1))
    mdp = salnet.StructuredMDP(T, phi, [[0, 1], [1, 2]], [1, 0, 0], 0.9)
    np.testing.assert_array_equal(mdp.equivalent_action_states(), [False, True, True])
    small, kept = mdp.without_equivalent_actions()
    assert small.num_valid_actions.tolist() == [2, 1, 1] and kept.tolist() == [0, 1, 2, 4]
    assert small.num_edges == 0


def test_cliffwalking_exact_returns_equal_env_rollouts(rng):
    env = gym.make("CliffWalking-v0")
    b = from_gymnasium(env)
    expert = salnet.solve(b.mdp, b.reward).policy
    assert b.expected_return(expert, horizon=100) == pytest.approx(
        -13.0
    )  # 13 steps along the cliff
    for seed, policy in [(0, expert), (1, rng.integers(0, 4, size=48))]:
        exact = b.expected_return(policy, horizon=60)
        _agree(exact, rollout(env, b.policy(policy), episodes=50, seed=seed, max_steps=60))
    assert b.mdp.num_edges == 4 * 11 + 3 * 12
    with pytest.raises(ValueError, match="no TimeLimit"):
        rollout(env, b.policy(expert), episodes=1, seed=0)


def test_taxi_rollouts_and_wall_aware_grid():
    env = gym.make("Taxi-v3")
    b = from_gymnasium(env)
    u = env.unwrapped
    edges = {tuple(e) for e in grid_graph(env).tolist()}
    s, t = u.encode(0, 1, 2, 3), u.encode(0, 2, 2, 3)  # a wall separates columns 1 and 2 in row 0
    assert (min(s, t), max(s, t)) not in edges
    s, t = u.encode(0, 2, 2, 3), u.encode(0, 3, 2, 3)
    assert (min(s, t), max(s, t)) in edges
    plan = salnet.make_planner("greedy").plan(
        b.mdp, b.reward, torch.zeros(b.mdp.num_edges), horizon=30
    )
    exact = b.expected_return(plan.policy)  # plan for 30 steps, replay its last step after
    _agree(exact, rollout(env, b.policy(plan.policy), episodes=500, seed=3))


def test_feature_options_and_errors():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    b = from_gymnasium(env, features="state", graph=None)
    assert b.mdp.num_features == 16 and b.mdp.num_edges == 0 and b.true_weights is None
    f = from_gymnasium(env, features=lambda s, a: [s == 15, a == 2])
    assert f.mdp.num_features == 2 and float(f.mdp.features[f.mdp.pair_index([15], [2])].sum()) == 2
    with pytest.raises(ValueError, match="features: expected 'outcome'"):
        from_gymnasium(env, features="bogus")
    with pytest.raises(ValueError, match=r"features: expected an array of shape \(16, 4, K\)"):
        from_gymnasium(env, features=np.zeros((16, 3, 2)))
    with pytest.raises(ValueError, match="graph: expected 'auto'"):
        from_gymnasium(env, graph="ring")
    with pytest.raises(TypeError, match="tabular model env.unwrapped.P"):
        from_gymnasium(gym.make("CartPole-v1"))

    class NoGrid:
        P = env.unwrapped.P
        observation_space = env.unwrapped.observation_space
        action_space = env.unwrapped.action_space
        initial_state_distrib = env.unwrapped.initial_state_distrib

    assert from_gymnasium(NoGrid()).mdp.num_edges == 0
    with pytest.raises(ValueError, match="graph: 'grid' needs a grid-shaped environment"):
        from_gymnasium(NoGrid(), graph="grid")
    with pytest.raises(ValueError, match=r"obs: expected state indices in \[0, 17\)"):
        b.policy(np.zeros(16, dtype=np.int64)).predict(np.array([0.5]))
    with pytest.raises(ValueError, match="actions: expected integer actions"):
        TabularPolicy(np.zeros(3))
    with pytest.raises(ValueError, match="episodes"):
        rollout(env, b.policy(np.zeros(16, dtype=np.int64)), episodes=0, seed=0)


def test_tabular_policy_steps_and_batches():
    pol = TabularPolicy(np.array([[0, 1, 2], [2, 1, 0]]))
    assert pol.predict(0, 0) == 0 and pol.predict(0, 1) == 2 and pol.predict(0, 99) == 2
    np.testing.assert_array_equal(pol.predict(np.array([0, 1, 2])), [0, 1, 2])


def test_seals_tabular_model_round_trips_and_matches_its_rollouts():
    pytest.importorskip("seals")
    from seals.base_envs import ExposePOMDPStateWrapper

    env = gym.make("seals/Random-v0")
    u = env.unwrapped
    b = from_seals(env)
    back = to_seals(b)
    np.testing.assert_allclose(back.transition_matrix, u.transition_matrix, atol=1e-15)
    np.testing.assert_allclose(back.reward_matrix, u.reward_matrix)  # a state reward stays (S,)
    np.testing.assert_allclose(back.initial_state_dist, u.initial_state_dist)
    np.testing.assert_array_equal(back.observation_matrix, u.observation_matrix)
    assert back.horizon == u.horizon == b.episode_steps
    again = from_seals(back)
    assert torch.equal(again.reward, b.reward) and torch.equal(again.mdp.features, b.mdp.features)
    # finite-horizon optimum over the environment's own episode length, checked by env.step
    sol = salnet.solve(b.mdp, b.reward, horizon=u.horizon, discount=1.0)
    stats = rollout(
        ExposePOMDPStateWrapper(u),
        TabularPolicy(sol.policy),
        episodes=1000,
        seed=0,
        max_steps=u.horizon,
    )
    _agree(b.expected_return(sol.policy), stats)
    mu0 = b.mdp.initial.numpy()
    assert b.expected_return(sol.policy) == pytest.approx(float(mu0 @ sol.values[0].numpy()))
    with pytest.raises(TypeError, match="seals tabular model"):
        from_seals(gym.make("FrozenLake-v1"))


def test_noisy_epsilon_greedy_episode_from_env_step_is_accepted_and_reduced():
    env = gym.make("FrozenLake-v1", is_slippery=True)
    b = from_gymnasium(env)
    expert = salnet.solve(b.mdp, b.reward).policy.numpy()
    gen = np.random.default_rng(0)
    obs_list, acts = [], []
    obs, _ = env.reset(seed=0)
    for _ in range(200):  # one long epsilon-greedy stream of episodes, recorded as one trajectory
        a = int(gen.integers(4)) if gen.random() < 0.3 else int(expert[obs])
        obs_list.append(obs)
        acts.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset()
    demo = salnet.Demonstration.from_episodes(b.mdp, [(obs_list, acts)])
    counts = np.zeros((17, 4), int)
    np.add.at(counts, (obs_list, acts), 1)
    assert (counts > 0).sum(1).max() > 1  # the data really is noisy
    np.testing.assert_array_equal(demo.counts, counts[demo.states])
    np.testing.assert_array_equal(demo.policy[demo.states], counts[demo.states].argmax(1))
    agree = (demo.policy[demo.states] == expert[demo.states]).mean()
    assert agree >= 0.8  # majority vote recovers the expert at most visited states


def test_imitation_rollouts_of_a_salnet_policy_become_a_demonstration():
    pytest.importorskip("imitation")
    from imitation.data import rollout as il_rollout
    from imitation.data.wrappers import RolloutInfoWrapper
    from stable_baselines3.common.vec_env import DummyVecEnv

    b = from_gymnasium(gym.make("FrozenLake-v1", is_slippery=True))
    expert = salnet.solve(b.mdp, b.reward).policy.numpy()
    venv = DummyVecEnv([lambda: RolloutInfoWrapper(gym.make("FrozenLake-v1"))] * 2)
    venv.seed(0)
    trajs = il_rollout.generate_trajectories(
        b.policy(expert).as_imitation_policy(),
        venv,
        il_rollout.make_sample_until(min_episodes=10),
        rng=np.random.default_rng(0),
    )
    demo = salnet.Demonstration.from_trajectories(b.mdp, trajs)
    assert demo.episodes == len(trajs) >= 10
    np.testing.assert_array_equal(demo.policy[demo.states], expert[demo.states])
    # the recurrent state counts time steps per environment and restarts with each episode
    plan = TabularPolicy(np.array([[1, 1], [0, 0]])).as_imitation_policy()
    acts, state = plan(np.array([0, 1]), None, np.array([False, False]))
    np.testing.assert_array_equal(acts, [1, 1])
    acts, state = plan(np.array([0, 1]), state, np.array([False, True]))
    np.testing.assert_array_equal(acts, [0, 1])
    np.testing.assert_array_equal(state[0], [2, 1])


def _fake_env(P, n_states, n_actions, initial=None):
    from types import SimpleNamespace

    return SimpleNamespace(
        P=P,
        observation_space=SimpleNamespace(n=n_states),
        action_space=SimpleNamespace(n=n_actions),
        initial_state_distrib=np.full(n_states, 1 / n_states) if initial is None else initial,
    )


def test_malformed_tabular_models_are_named():
    good = {0: {0: [(1.0, 1, 0.0, False)]}, 1: {0: [(1.0, 1, 1.0, True)]}}
    assert from_gymnasium(_fake_env(good, 2, 1)).mdp.num_states == 3
    cases = [
        ({0: {0: [(1.0, 5, 0.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}, "next state 5"),
        ({0: {0: [(1.0, 1, 0.0)]}, 1: {0: [(1.0, 1, 0.0, True)]}}, r"env.P\[0\]\[0\]: expected"),
        ({0: {0: [(0.5, 1, 0.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}, "sums to 0.5"),
        ({0: {0: [(1.0, 1, float("nan"), False)]}, 1: {0: [(1.0, 1, 0, True)]}}, "reward"),
        ({0: {}, 1: {0: [(1.0, 1, 0.0, True)]}}, r"no entry for state 0, action 0"),
        ({0: {0: [("a", 1, 0.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}, r"env.P\[0\]\[0\]"),
        # an infinite next state (int(inf) overflows; found by the fuzz test below)
        ({0: {0: [(1.0, float("inf"), 0.0, False)]}, 1: {0: [(1.0, 1, 0, True)]}}, "numbers"),
    ]
    for P, match in cases:
        with pytest.raises(ValueError, match=match):
            from_gymnasium(_fake_env(P, 2, 1))


_entries = st.lists(
    st.tuples(
        st.one_of(st.floats(allow_nan=True), st.integers(-1, 2), st.none(), st.text(max_size=1)),
        st.one_of(st.integers(-2, 4), st.floats(allow_nan=True), st.none()),
        st.one_of(st.floats(allow_nan=True), st.integers(-3, 3), st.text(max_size=1)),
        st.one_of(st.booleans(), st.none(), st.integers(0, 1)),
    ),
    max_size=3,
)


@settings(max_examples=200, deadline=None)
@given(
    P=st.dictionaries(
        st.integers(-1, 3), st.dictionaries(st.integers(-1, 2), _entries, max_size=3), max_size=4
    ),
    n_states=st.integers(0, 3),
    n_actions=st.integers(0, 2),
)
def test_fuzzed_tabular_models_fail_cleanly(P, n_states, n_actions):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            from_gymnasium(_fake_env(P, n_states, n_actions, initial=np.ones(max(n_states, 1))))
        except (ValueError, TypeError) as exc:
            assert str(exc).strip()
