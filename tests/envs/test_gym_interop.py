"""Interop both ways (issue 15, item 4): seals / imitation / stable-baselines3 accept salnet's
exports, and salnet accepts theirs, each checked against the other library's own computation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import salnet

gym = pytest.importorskip("gymnasium")
seals = pytest.importorskip("seals")
from seals.base_envs import ExposePOMDPStateWrapper

from salnet.envs.gym import (
    SoftTabularPolicy,
    TabularPolicy,
    from_gymnasium,
    from_seals,
    rollout,
    to_seals,
)
from salnet.learning.mce_irl import mce_occupancy, soft_value_iteration
from salnet.model.likelihood import occupancy


def _needs_imitation() -> None:
    """imitation (and stable-baselines3, which it depends on) are optional: skip without them."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("imitation")


def _agree(exact: float, mean: float, stderr: float, sigmas: float = 4.0) -> None:
    assert abs(exact - mean) <= sigmas * stderr + 1e-9, (exact, mean, stderr)


def _same_task(a, b) -> None:
    """Transitions, valid actions, rewards, start distribution and horizon are equal."""
    assert torch.equal(a.mdp.pair_state, b.mdp.pair_state)
    assert torch.equal(a.mdp.pair_action, b.mdp.pair_action)
    np.testing.assert_allclose(
        a.mdp.dense_transitions().numpy(), b.mdp.dense_transitions().numpy(), atol=1e-15
    )
    np.testing.assert_allclose(a.reward.numpy(), b.reward.numpy(), atol=1e-15)
    np.testing.assert_allclose(a.mdp.initial.numpy(), b.mdp.initial.numpy(), atol=1e-15)
    assert a.episode_steps == b.episode_steps


@pytest.fixture(scope="module")
def lake():
    return from_gymnasium(gym.make("FrozenLake-v1", is_slippery=True))


# ---------------------------------------------------------------------------- to_seals / from_seals
def test_to_seals_round_trips_frozenlake_and_every_row_is_a_distribution(lake):
    env = to_seals(lake)
    np.testing.assert_allclose(env.transition_matrix.sum(-1), 1.0, atol=1e-12)
    # the terminal state (16) and the holes: every action now plays the kept action's row
    np.testing.assert_array_equal(env.transition_matrix[16, 3], np.eye(17)[16])
    assert env.reward_matrix.shape == (17, 4)  # FrozenLake's reward depends on the action
    back = from_seals(env)
    _same_task(lake, back)
    assert back.terminal is None  # the terminal state is an ordinary absorbing state in seals


def test_to_seals_round_trips_a_seals_cliffworld():
    env = gym.make("seals/CliffWorld7x4-v0")
    u = env.unwrapped
    task = from_seals(env)
    out = to_seals(task)
    np.testing.assert_array_equal(out.transition_matrix, u.transition_matrix)
    np.testing.assert_array_equal(out.reward_matrix, u.reward_matrix)  # (S,) stays (S,)
    np.testing.assert_array_equal(out.initial_state_dist, u.initial_state_dist)
    np.testing.assert_array_equal(out.observation_matrix, u.observation_matrix)
    assert out.horizon == u.horizon
    _same_task(task, from_seals(out))


def test_seals_own_step_plays_to_seals_output_at_salnets_exact_return(lake):
    """Random actions everywhere, the terminal state's invalid ones included: seals' ``step``
    must accept them (no all-zero rows) and give salnet's exact return of the same policy."""
    gen = np.random.default_rng(0)
    actions = gen.integers(0, 4, size=17)
    env = ExposePOMDPStateWrapper(to_seals(lake))
    stats = rollout(env, TabularPolicy(actions), episodes=1500, seed=0, max_steps=100)
    exact = lake.expected_return(actions[:16])  # the terminal state plays its only action
    _agree(exact, stats.mean, stats.stderr)
    assert exact > 0  # the random policy does reach the goal sometimes


def test_imitation_occupancy_of_to_seals_equals_salnets(lake):
    _needs_imitation()
    from imitation.algorithms import mce_irl

    env = to_seals(lake)
    H = env.horizon  # 100, the TimeLimit
    soft = lake.as_soft_policy(lake.reward, horizon=H, discount=1.0)
    D, _ = mce_irl.mce_occupancy_measures(env, pi=soft.probs)
    _, _, log_pi = soft_value_iteration(lake.mdp, lake.reward, discount=1.0, horizon=H)
    ours = mce_occupancy(lake.mdp, log_pi, discount=1.0).numpy()
    per_state = np.bincount(lake.mdp.pair_state.numpy(), weights=ours, minlength=17)
    np.testing.assert_allclose(D[:H].sum(0), per_state, atol=1e-10)


def test_soft_policy_equals_imitations_soft_bellman_backup():
    _needs_imitation()
    from imitation.algorithms import mce_irl

    env = gym.make("seals/CliffWorld7x4-v0").unwrapped
    task = from_seals(env)
    _, _, pi = mce_irl.mce_partition_fh(env)  # imitation's own, on seals' own model
    soft = task.as_soft_policy(task.reward, horizon=env.horizon, discount=1.0)
    assert soft.probs.shape == (env.horizon, 28, 4)
    np.testing.assert_allclose(soft.probs, pi, atol=1e-12)
    # stationary, discounted (the MDP's gamma), temperature: rows normalised, tau -> 0 greedy
    stat = task.as_soft_policy(task.reward)
    assert stat.probs.shape == (28, 4)
    np.testing.assert_allclose(stat.probs.sum(1), 1.0)
    cold = task.as_soft_policy(task.reward, temperature=1e-3)
    greedy = salnet.solve(task.mdp, task.reward).policy.numpy()
    q = salnet.solve(task.mdp, task.reward).q
    gap = np.sort(task.mdp.to_dense(q, fill=-np.inf).numpy(), 1)
    clear = gap[:, -1] - gap[:, -2] > 1e-2  # states with a unique best action
    np.testing.assert_array_equal(cold.probs.argmax(1)[clear], greedy[clear])
    with pytest.raises(ValueError, match="temperature"):
        task.as_soft_policy(task.reward, temperature=0.0)


def test_imitation_mceirl_trains_on_to_seals_output(lake):
    _needs_imitation()
    from imitation.algorithms import mce_irl
    from imitation.rewards import reward_nets

    env = to_seals(lake)
    expert = salnet.solve(lake.mdp, lake.reward).policy
    pi = np.zeros((env.horizon, 17, 4))
    pi[:, np.arange(17), lake.full_policy(expert).numpy()] = 1.0
    _, Dcum = mce_irl.mce_occupancy_measures(env, pi=pi)
    net = reward_nets.BasicRewardNet(
        env.observation_space, env.action_space, hid_sizes=[], use_action=False
    )
    algo = mce_irl.MCEIRL(Dcum, env, net, rng=np.random.default_rng(0), log_interval=None)
    om = algo.train(max_iter=5)  # the state occupancy under its learned reward
    assert om.shape == (17,) and np.all(np.isfinite(om))
    np.testing.assert_allclose(algo.policy.pi.sum(-1), 1.0)


def test_learned_model_exports_a_soft_policy_that_sb3_evaluates(lake):
    _needs_imitation()
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    expert = salnet.solve(lake.mdp, lake.reward).policy
    model = salnet.learn(lake.mdp, salnet.Demonstration.full(lake.mdp, expert), method="maxent")
    soft = lake.as_soft_policy(model)
    assert isinstance(soft, SoftTabularPolicy) and soft.probs.shape == (17, 4)
    # exact undiscounted return of the stochastic policy over 100 steps, from salnet's forward pass
    log_pi = torch.log(torch.as_tensor(soft.probs))[lake.mdp.pair_state, lake.mdp.pair_action]
    exact = float(mce_occupancy(lake.mdp, log_pi.repeat(100, 1), discount=1.0) @ lake.reward)
    venv = DummyVecEnv([lambda: gym.make("FrozenLake-v1", is_slippery=True)] * 2)
    venv.seed(0)
    rewards, _ = evaluate_policy(
        soft,
        venv,
        n_eval_episodes=1000,
        deterministic=False,
        warn=False,
        return_episode_rewards=True,
    )
    _agree(exact, np.mean(rewards), np.std(rewards, ddof=1) / np.sqrt(len(rewards)))
    stats = rollout(gym.make("FrozenLake-v1", is_slippery=True), soft, episodes=500, seed=1)
    _agree(exact, stats.mean, stats.stderr)
    with pytest.raises(ValueError, match="sums to"):
        SoftTabularPolicy(np.array([[0.5, 0.4]]))


# --------------------------------------------------------------------------- TabularPolicy protocol
def test_tabular_policy_is_evaluated_by_sb3_and_recorded_by_imitation(lake):
    _needs_imitation()
    from imitation.data import rollout as il_rollout
    from imitation.data.wrappers import RolloutInfoWrapper
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    expert = salnet.solve(lake.mdp, lake.reward).policy
    policy = lake.policy(expert)
    exact = lake.expected_return(policy)
    venv = DummyVecEnv([lambda: gym.make("FrozenLake-v1", is_slippery=True)] * 3)
    venv.seed(0)
    rewards, _ = evaluate_policy(
        policy, venv, n_eval_episodes=1500, warn=False, return_episode_rewards=True
    )
    _agree(exact, np.mean(rewards), np.std(rewards, ddof=1) / np.sqrt(len(rewards)))
    # imitation's generate_trajectories with the policy object itself (its callable form)
    venv = DummyVecEnv([lambda: RolloutInfoWrapper(gym.make("FrozenLake-v1"))] * 2)
    venv.seed(1)
    trajs = il_rollout.generate_trajectories(
        policy, venv, il_rollout.make_sample_until(min_episodes=600), rng=np.random.default_rng(0)
    )
    returns = np.array([t.rews.sum() for t in trajs])
    _agree(exact, returns.mean(), returns.std(ddof=1) / np.sqrt(len(returns)))
    assert all(np.array_equal(t.acts, expert.numpy()[t.obs[:-1]]) for t in trajs)
    # salnet's own form is unchanged: (obs, t) -> int
    assert policy.predict(0, 3) == int(expert[0]) and policy.predict(0) == int(expert[0])
    acts, state = policy.predict(np.array([0, 14]), state=None, episode_start=np.array([1, 1]))
    np.testing.assert_array_equal(acts, expert.numpy()[[0, 14]])
    np.testing.assert_array_equal(state[0], [1, 1])
    with pytest.raises(ValueError, match="state indices"):
        policy.predict(np.array([0.5]), state=None)
    with pytest.raises(ValueError, match="state: 1 time steps for 2"):
        policy.predict(np.array([0, 1]), state=(np.array([0]),))


# ---------------------------------------------------------------------------- demonstrations
@pytest.fixture(scope="module")
def lake_trajectories(lake):
    _needs_imitation()
    from imitation.data import rollout as il_rollout
    from imitation.data.wrappers import RolloutInfoWrapper
    from stable_baselines3.common.vec_env import DummyVecEnv

    expert = salnet.solve(lake.mdp, lake.reward).policy.numpy()
    gen = np.random.default_rng(3)
    noisy = np.where(gen.random(17) < 0.3, gen.integers(0, 4, 17), expert)  # a second expert
    venv = DummyVecEnv([lambda: RolloutInfoWrapper(gym.make("FrozenLake-v1"))] * 2)
    venv.seed(0)
    trajs = []
    for actions in (expert, noisy):
        trajs += il_rollout.generate_trajectories(
            TabularPolicy(actions),
            venv,
            il_rollout.make_sample_until(min_episodes=15),
            rng=np.random.default_rng(0),
        )
    return trajs


def test_imitation_transitions_become_the_demonstration_of_their_trajectories(
    lake, lake_trajectories
):
    _needs_imitation()
    from imitation.data import rollout as il_rollout
    from imitation.data import types

    ref = salnet.Demonstration.from_trajectories(lake.mdp, lake_trajectories)
    trans = il_rollout.flatten_trajectories(lake_trajectories)
    for demo in (
        salnet.Demonstration.from_transitions(lake.mdp, trans),
        salnet.Demonstration.from_trajectories(lake.mdp, trans),  # routed, not iterated
    ):
        np.testing.assert_array_equal(demo.policy, ref.policy)
        np.testing.assert_array_equal(demo.counts, ref.counts)
        np.testing.assert_array_equal(demo.steps, ref.steps)  # time steps from the dones
        assert demo.episodes == ref.episodes == len(lake_trajectories)
        for a, b in zip(
            demo.empirical_weights(lake.mdp, 0.95),
            ref.empirical_weights(lake.mdp, 0.95),
            strict=False,
        ):
            torch.testing.assert_close(a, b)
    minimal = types.TransitionsMinimal(obs=trans.obs, acts=trans.acts, infos=trans.infos)
    demo = salnet.Demonstration.from_transitions(lake.mdp, minimal)
    np.testing.assert_array_equal(demo.counts, ref.counts)
    assert demo.steps is None and demo.episodes == 0
    with pytest.raises(ValueError, match="transitions without dones"):
        demo.empirical_weights(lake.mdp, 0.95)
    # a lone Trajectory is one trajectory
    one = salnet.Demonstration.from_trajectories(lake.mdp, lake_trajectories[0])
    assert one.episodes == 1


def test_malformed_transitions_name_the_field(lake):
    cases = [
        ({"obs": [0, 1]}, r"transitions\.acts: missing"),
        ({"obs": [0, 1], "acts": [0]}, r"transitions\.obs: 2 observations for 1 actions"),
        ({"obs": [0, 1], "acts": [0, 1], "dones": [True]}, r"transitions\.dones: expected \(2,\)"),
        ({"obs": [0.5, 1], "acts": [0, 1]}, r"transitions\.obs"),
        ({"obs": [[0, 1]], "acts": [0]}, r"transitions\.obs: expected a \(T,\)"),
        ({"obs": [5], "acts": [3]}, r"transitions"),  # hole 5 has one action left
    ]
    for value, match in cases:
        with pytest.raises(ValueError, match=match):
            salnet.Demonstration.from_transitions(lake.mdp, value)
    with pytest.raises(ValueError, match="from_occupancy"):
        salnet.Demonstration.from_trajectories(lake.mdp, np.full((17, 4), 0.1))


def test_occupancy_demonstrations_recover_the_expert_and_weight_mce_irl(lake):
    _needs_imitation()
    from imitation.algorithms import mce_irl

    mdp = lake.mdp
    expert = salnet.solve(mdp, lake.reward).policy.numpy()
    d = occupancy(mdp, mdp.policy_pairs(expert)).numpy()  # salnet's exact discounted occupancy
    reached = np.flatnonzero(d > 0)
    sa = np.zeros((17, 4))
    sa[np.arange(17), expert] = d
    # state-action: majority by mass (a 30% second action does not change the choice)
    mix = 0.7 * sa + 0.3 * np.roll(sa, 1, axis=1) * (mdp.action_mask().numpy())
    mix[16, 0] = d[16]  # the terminal state's mass stays on its only action
    for occ in (sa, mix):
        demo = salnet.Demonstration.from_occupancy(mdp, occ)
        np.testing.assert_array_equal(demo.states, reached)
        np.testing.assert_array_equal(demo.policy[reached], expert[reached])
    # imitation's own (S,) state occupancy on to_seals: the actions from the flow equations
    env = to_seals(lake)
    pi = np.zeros((env.horizon, 17, 4))
    pi[:, np.arange(17), lake.full_policy(expert).numpy()] = 1.0
    _, Dcum = mce_irl.mce_occupancy_measures(env, pi=pi)
    for state_occ, gamma in ((Dcum, 1.0), (d, None)):
        demo = salnet.Demonstration.from_occupancy(mdp, state_occ, discount=gamma)
        np.testing.assert_array_equal(demo.policy[demo.states], expert[demo.states])
        assert set(reached) <= set(demo.states)
    # the occupancy weights are what MCE IRL uses: the same fit as the full expert's own
    full = salnet.learn_mce_irl(mdp, salnet.Demonstration.full(mdp, expert), max_iter=30)
    from_occ = salnet.learn_mce_irl(
        mdp, salnet.Demonstration.from_occupancy(mdp, sa), state_weighting="empirical", max_iter=30
    )
    torch.testing.assert_close(from_occ.theta, full.theta, atol=1e-6, rtol=1e-6)


def test_malformed_occupancies_name_the_field(lake):
    mdp = lake.mdp
    bad_action = np.zeros((17, 4))
    bad_action[16, 0] = 1.0
    bad_action[0, 0] = 1.0
    ok = bad_action.copy()
    ok[16, 2] = 1.0  # the terminal state's other actions are that one: moved, not refused
    assert salnet.Demonstration.from_occupancy(mdp, ok).weights[-1].tolist() == [2, 0, 0, 0]
    cases = [
        (np.zeros((17, 3)), r"occupancy: expected shape \(17, 4\) .* or \(17,\)"),
        (-np.ones(17), "occupancy: expected finite masses >= 0"),
        (np.zeros((17, 4)), "occupancy: no state has mass"),
        ("abc", "occupancy: expected a numeric"),
    ]
    for value, match in cases:
        with pytest.raises(ValueError, match=match):
            salnet.Demonstration.from_occupancy(mdp, value)
    with pytest.raises(ValueError, match="horizon"):
        salnet.Demonstration.from_occupancy(mdp, ok).empirical_weights(mdp, 1.0, horizon=5)


def test_readme_interop_example_runs(tmp_path):
    _needs_imitation()
    import runpy

    from test_readme_gym import readme_block

    code = readme_block("gym-interop")
    assert len(code.strip().splitlines()) < 20
    script = tmp_path / "readme_interop.py"
    script.write_text(code)
    ns = runpy.run_path(str(script))
    _same_task(ns["task"], ns["back"])
    assert ns["mean"] == pytest.approx(0.73, abs=0.15)  # the expert's exact return: 0.730
    assert ns["soft"].probs.shape == (17, 4) and len(ns["demo"].states) > 5


@settings(max_examples=40, deadline=None)
@given(
    S=st.integers(1, 5),
    A=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
    horizon=st.one_of(st.none(), st.integers(1, 30)),
)
def test_to_seals_round_trips_random_mdps(S, A, seed, horizon):
    """Random dense MDPs whose states have all actions valid or only action 0."""
    from salnet.envs.gym import BridgedMDP
    from salnet.model.mdp import StructuredMDP

    gen = np.random.default_rng(seed)
    T = gen.dirichlet(np.ones(S), size=(S, A))
    mask = np.ones((S, A), bool)
    mask[gen.random(S) < 0.4, 1:] = False
    mu0 = gen.dirichlet(np.ones(S))
    mdp = StructuredMDP(T, np.ones((S, A, 1)), np.zeros((0, 2)), mu0, 0.9, action_mask=mask)
    task = BridgedMDP(mdp, torch.as_tensor(gen.normal(size=mdp.num_pairs)), None, horizon, ("c",))
    env = to_seals(task)
    np.testing.assert_allclose(env.transition_matrix.sum(-1), 1.0)
    _same_task(task, from_seals(env))
