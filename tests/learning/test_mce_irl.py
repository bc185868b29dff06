"""Maximum causal entropy IRL: soft value iteration, visitation, gradient, moment matching,
recovery."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tabular import random_tabular

from salnet import StructuredMDP
from salnet.envs import gridworld as gw
from salnet.learning import Demonstration
from salnet.learning.mce_irl import learn_mce_irl, mce_occupancy, soft_value_iteration
from salnet.model.likelihood import occupancy


# ---------------------------------------------------------------------------- numpy ground truth
def brute_soft_vi(T, R, mask, gamma, iters=3000):
    """Dense-loop soft value iteration: Q[s, a] (-inf where invalid), V[s], pi[s, a]."""
    S, A, _ = T.shape
    V = np.zeros(S)
    Q = np.full((S, A), -np.inf)
    for _ in range(iters):
        for s in range(S):
            for a in range(A):
                if mask[s, a]:
                    Q[s, a] = R[s, a] + gamma * sum(T[s, a, t] * V[t] for t in range(S))
        V = np.array(
            [np.log(sum(np.exp(Q[s, a]) for a in range(A) if mask[s, a])) for s in range(S)]
        )
    pi = np.where(mask, np.exp(Q - V[:, None]), 0.0)
    return Q, V, pi


def soft_feature_expectation(T, phi, mu0, pi, gamma):
    """sum_{s,a} D(s, a) phi(s, a) for a stochastic policy pi[s, a] (dense solve)."""
    P = np.einsum("sa,sat->st", pi, T)
    d = np.linalg.solve(np.eye(len(mu0)) - gamma * P.T, mu0)
    return np.einsum("s,sa,sak->k", d, pi, phi)


def expert_feature_expectation(T, phi, mu0, policy, gamma):
    S = len(mu0)
    P = T[np.arange(S), policy]
    d = np.linalg.solve(np.eye(S) - gamma * P.T, mu0)
    return d @ phi[np.arange(S), policy], d


def numpy_gradient(T, phi, mask, mu0, policy, gamma, theta, l2):
    """grad of the causal log-likelihood minus prior: F^E - F^soft - l2 theta."""
    _, _, pi = brute_soft_vi(T, phi @ theta, mask, gamma, iters=600)
    f_e, _ = expert_feature_expectation(T, phi, mu0, policy, gamma)
    return f_e - soft_feature_expectation(T, phi, mu0, pi, gamma) - l2 * theta


def mce_objective(mdp, policy, theta, l2):
    """The learner's loss, rebuilt from the public pieces: -sum_s w(s) log pi(pi^E(s)|s) + prior."""
    pairs = mdp.policy_pairs(policy)
    w = occupancy(mdp, pairs)
    _, _, log_pi = soft_value_iteration(mdp, mdp.features @ theta)
    return -(w * log_pi[pairs]).sum() + 0.5 * l2 * theta.pow(2).sum()


@pytest.fixture
def tiny(rng):
    """5 states, 3 actions, K = 2; state 2 has only action 0, state 4 lacks action 0."""
    S, A, K = 5, 3, 2
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    mask = np.ones((S, A), bool)
    mask[2, 1:] = False
    mask[4, 0] = False
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9, action_mask=mask)
    policy = np.array([rng.choice(np.flatnonzero(mask[s])) for s in range(S)])
    return T, phi, mask, mu0, mdp, policy


# ---------------------------------------------------------------------------- soft value iteration
def test_soft_value_iteration_matches_dense_loops_with_a_restricted_action_set(tiny):
    T, phi, mask, _, mdp, _ = tiny
    theta = np.array([0.7, -1.3])
    Q, V, log_pi = soft_value_iteration(mdp, mdp.features @ torch.tensor(theta))
    Qb, Vb, pib = brute_soft_vi(T, phi @ theta, mask, 0.9)
    ps, pa = mdp.pair_state.numpy(), mdp.pair_action.numpy()
    np.testing.assert_allclose(V.numpy(), Vb, atol=1e-9)
    np.testing.assert_allclose(Q.numpy(), Qb[ps, pa], atol=1e-9)
    np.testing.assert_allclose(np.exp(log_pi.numpy()), pib[ps, pa], atol=1e-9)
    assert np.exp(log_pi.numpy())[ps == 2] == pytest.approx([1.0])  # single valid action
    # the fixed point itself: V = logsumexp over valid actions of R + gamma T V
    r = (mdp.features @ torch.tensor(theta)).numpy()
    backup = r + 0.9 * mdp.expected_next(V).numpy()
    np.testing.assert_allclose(backup, Q.numpy(), atol=1e-9)


def test_finite_horizon_soft_value_iteration_is_the_time_indexed_recursion(tiny):
    T, phi, mask, mu0, _, _ = tiny
    mdp = StructuredMDP(T, phi, [], mu0, 1.0, action_mask=mask, horizon=3)
    R = phi @ np.array([0.3, 0.8])
    Q, V, log_pi = soft_value_iteration(
        mdp, mdp.features @ torch.tensor([0.3, 0.8], dtype=torch.float64)
    )
    assert Q.shape == (3, mdp.num_pairs) and V.shape == (3, 5)
    ps, pa = mdp.pair_state.numpy(), mdp.pair_action.numpy()
    Vt = np.zeros(5)
    for t in (2, 1, 0):
        Qt = np.where(mask, R + T @ Vt, -np.inf)
        Vt = np.log(np.exp(Qt).sum(1))
        np.testing.assert_allclose(Q[t].numpy(), Qt[ps, pa], atol=1e-12)
        np.testing.assert_allclose(V[t].numpy(), Vt, atol=1e-12)
    D = mce_occupancy(mdp, log_pi)
    assert float(D.sum()) == pytest.approx(3.0)  # occupancy sums to the horizon (gamma = 1)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), gamma=st.floats(0.0, 0.97))
def test_soft_policy_is_normalised_and_visitation_sums_to_the_effective_horizon(seed, gamma):
    rng = np.random.default_rng(seed)
    T, phi, edges, mu0 = random_tabular(rng, 4, 3, 2, sparse=True)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    _, _, log_pi = soft_value_iteration(mdp, torch.as_tensor(rng.normal(size=mdp.num_pairs) * 3))
    sums = torch.zeros(4, dtype=torch.float64).index_add(0, mdp.pair_state, log_pi.exp())
    np.testing.assert_allclose(sums.numpy(), 1.0, atol=1e-12)
    assert float(mce_occupancy(mdp, log_pi).sum()) == pytest.approx(1 / (1 - gamma), rel=1e-9)


# ---------------------------------------------------------------------------- gradient
def test_gradient_equals_finite_differences_and_feature_expectation_difference(tiny):
    T, phi, mask, mu0, mdp, policy = tiny
    l2 = 0.3
    theta = torch.tensor([0.4, -0.9], dtype=torch.float64, requires_grad=True)
    loss = mce_objective(mdp, policy, theta, l2)
    (grad,) = torch.autograd.grad(loss, theta)
    h = 1e-5
    fd = []
    for k in range(2):
        e = torch.zeros(2, dtype=torch.float64)
        e[k] = h
        with torch.no_grad():
            fd.append(
                float(
                    mce_objective(mdp, policy, theta + e, l2)
                    - mce_objective(mdp, policy, theta - e, l2)
                )
                / (2 * h)
            )
    np.testing.assert_allclose(grad.numpy(), fd, rtol=1e-6, atol=1e-8)
    # minimising the loss: its gradient is -(F^E - F^soft - l2 theta), computed with numpy
    expected = numpy_gradient(T, phi, mask, mu0, policy, 0.9, theta.detach().numpy(), l2)
    np.testing.assert_allclose(-grad.numpy(), expected, atol=1e-8)


def test_finite_horizon_optimum_is_stationary_for_time_indexed_moments(tiny):
    T, phi, mask, mu0, _, policy = tiny
    mdp = StructuredMDP(T, phi, [], mu0, 0.95, action_mask=mask, horizon=4)
    demo = Demonstration.full(mdp, policy)
    model = learn_mce_irl(mdp, demo, l2=0.1, tol_grad=1e-10)
    assert model.result.converged
    # stationarity against the independent moment-matching gradient of the finite-horizon problem
    theta = model.theta.numpy()
    S = 5
    R = phi @ theta
    Vt, pis = np.zeros(S), []
    for _ in range(4):
        Qt = np.where(mask, R + 0.95 * T @ Vt, -np.inf)
        Vt = np.log(np.exp(Qt).sum(1))
        pis.append(np.exp(Qt - Vt[:, None]))
    pis = pis[::-1]
    f_soft, f_e, d_soft, d_e = np.zeros(2), np.zeros(2), mu0.copy(), mu0.copy()
    for t in range(4):
        f_soft += 0.95**t * np.einsum("s,sa,sak->k", d_soft, pis[t], phi)
        f_e += 0.95**t * d_e @ phi[np.arange(S), policy]
        d_soft = np.einsum("s,sa,sat->t", d_soft, pis[t], T)
        d_e = T[np.arange(S), policy].T @ d_e
    np.testing.assert_allclose(f_e - f_soft - 0.1 * theta, 0.0, atol=1e-6)


# ---------------------------------------------------------------------------- learner
def test_moment_matching_at_the_unregularised_optimum(rng):
    S, A, K = 6, 3, 2
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    policy = rng.integers(0, A, size=S)  # random: not soft-optimal, so the MLE exists
    model = learn_mce_irl(mdp, Demonstration.full(mdp, policy), l2=0.0, tol_grad=1e-10)
    assert model.method == "mce_irl" and model.edge is None and model.result is not None
    theta = model.theta.numpy()
    _, _, pi = brute_soft_vi(T, phi @ theta, np.ones((S, A), bool), 0.9, iters=600)
    f_e, _ = expert_feature_expectation(T, phi, mu0, policy, 0.9)
    f_soft = soft_feature_expectation(T, phi, mu0, pi, 0.9)
    np.testing.assert_allclose(f_soft, f_e, atol=1e-7 * max(1.0, np.abs(f_e).max()))
    # the library's own visitation agrees
    _, _, log_pi = soft_value_iteration(mdp, model.reward_of(mdp).detach())
    D = mce_occupancy(mdp, log_pi)
    np.testing.assert_allclose((D @ mdp.features).numpy(), f_e, atol=1e-6)


def test_regularised_optimum_and_fixed_coordinates_are_stationary(tiny):
    T, phi, mask, mu0, mdp, policy = tiny
    demo = Demonstration.full(mdp, policy)
    model = learn_mce_irl(mdp, demo, l2=0.5, tol_grad=1e-10)
    theta = model.theta.numpy()
    np.testing.assert_allclose(
        numpy_gradient(T, phi, mask, mu0, policy, 0.9, theta, 0.5), 0.0, atol=1e-6
    )
    pinned = learn_mce_irl(mdp, demo, l2=0.5, fixed_reward={0: 2.0}, tol_grad=1e-10)
    th = pinned.theta.numpy()
    assert th[0] == 2.0
    g = numpy_gradient(T, phi, mask, mu0, policy, 0.9, th, 0.5)
    g[0] += 0.5 * th[0]  # the fixed coordinate is outside the prior
    assert abs(g[1]) < 1e-6  # stationary in the free coordinate only


def test_recovery_on_the_shipped_training_gridworld():
    """The greedy policy of the learned reward agrees with the expert on 99.2 % of the 250
    states."""
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    expert = gw.expert_policy(layout)
    model = learn_mce_irl(mdp, Demonstration.full(mdp, expert), l2=1e-2)
    assert model.result.converged
    theta = model.theta.numpy()
    assert theta[0] > 0 > theta[1]
    T = gw.transition_matrix(layout.height, layout.width)
    learned = gw.greedy_actions(gw.optimal_q(T, gw.state_features(layout) @ theta, mdp.discount))
    agreement = float(np.mean(learned == expert))
    assert agreement >= 0.9, agreement


# ---------------------------------------------------------------------------- bad inputs
def test_bad_inputs_raise_clear_value_errors(tiny):
    _, _, _, _, mdp, policy = tiny
    demo = Demonstration.full(mdp, policy)
    with pytest.raises(ValueError, match="l2: expected a finite number >= 0"):
        learn_mce_irl(mdp, demo, l2=-1.0)
    with pytest.raises(ValueError, match="at least one Demonstration"):
        learn_mce_irl(mdp, [])
    with pytest.raises(TypeError, match="expected a Demonstration"):
        learn_mce_irl(mdp, [policy])
    with pytest.raises(ValueError, match="no demonstrated states"):
        learn_mce_irl(mdp, Demonstration(policy, np.zeros(0, np.int64)))
    with pytest.raises(ValueError, match="fixed: index 7"):
        learn_mce_irl(mdp, demo, fixed_reward={7: 1.0})
    with pytest.raises(ValueError, match=r"reward: expected shape \(12,\)"):
        soft_value_iteration(mdp, torch.zeros(15, dtype=torch.float64))
    with pytest.raises(ValueError, match="NaN or inf"):
        soft_value_iteration(mdp, torch.full((12,), float("nan"), dtype=torch.float64))
    with pytest.raises(
        ValueError, match=r"discount \(without a horizon\): expected a number in \[0, 1\)"
    ):
        soft_value_iteration(mdp, torch.zeros(12, dtype=torch.float64), discount=1.0)
    with pytest.raises(ValueError, match="tol: expected a positive number"):
        soft_value_iteration(mdp, torch.zeros(12, dtype=torch.float64), tol=0.0)
    with pytest.raises(ValueError, match="sum to"):
        mce_occupancy(mdp, torch.zeros(12, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"log_policy: expected shape \(12,\)"):
        mce_occupancy(mdp, torch.zeros(3, dtype=torch.float64))


# ---------------------------------------------------------------------------- scale (issue 10.6)
FROZEN_LAKE_8X8 = [
    "SFFFFFFF",
    "FFFFFFFF",
    "FFFHFFFF",
    "FFFFFHFF",
    "FFFHFFFF",
    "FHHFFFHF",
    "FHFFHFHF",
    "FFFHFFFG",
]


def frozen_lake_transitions(rows: list[str]) -> np.ndarray:
    """Slippery FrozenLake T[s, a, s'] (gymnasium's rules: 1/3 intended, 1/3 each side; holes
    and the goal absorbing), actions left, down, right, up."""
    n, m = len(rows), len(rows[0])
    cells = "".join(rows)
    moves = [(0, -1), (1, 0), (0, 1), (-1, 0)]
    T = np.zeros((n * m, 4, n * m))
    for s in range(n * m):
        r, c = divmod(s, m)
        for a in range(4):
            if cells[s] in "HG":
                T[s, a, s] = 1.0
                continue
            for b in ((a - 1) % 4, a, (a + 1) % 4):
                rr, cc = min(max(r + moves[b][0], 0), n - 1), min(max(c + moves[b][1], 0), m - 1)
                T[s, a, rr * m + cc] += 1.0 / 3.0
    return T


def test_hand_built_frozen_lake_matches_gymnasium():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True).unwrapped
    T = np.zeros((64, 4, 64))
    for s in range(64):
        for a in range(4):
            for p, s2, _, _ in env.P[s][a]:
                T[s, a, s2] += p
    assert ["".join(ch.decode() for ch in row) for row in env.desc] == FROZEN_LAKE_8X8
    np.testing.assert_allclose(T, frozen_lake_transitions(FROZEN_LAKE_8X8), atol=1e-15)


def test_unregularised_mce_irl_on_frozen_lake_8x8_reaches_moment_matching():
    """l2 = 0 with values ~1e4 (issue 10.6: the absolute tolerance crashed at ~1e3)."""
    T = frozen_lake_transitions(FROZEN_LAKE_8X8)
    cells = "".join(FROZEN_LAKE_8X8)
    feats = np.stack([[ch == "G" for ch in cells], [ch == "H" for ch in cells]], -1).astype(float)
    phi = np.repeat(feats[:, None, :], 4, 1)
    mu0 = np.zeros(64)
    mu0[0] = 1.0
    gamma = 0.99
    mdp = StructuredMDP(T, phi, np.zeros((0, 2), np.int64), mu0, gamma)
    V = np.zeros(64)  # expert: optimal for goal +1, hole -1 (plain value iteration)
    for _ in range(5000):
        Q = phi @ np.array([1.0, -1.0]) + gamma * T @ V
        V = Q.max(1)
    policy = Q.argmax(1)
    model = learn_mce_irl(mdp, Demonstration.full(mdp, policy), l2=0.0)
    assert model.result.converged
    theta = model.theta.numpy()
    R = phi @ theta
    Vs = np.zeros(64)  # independent vectorised soft value iteration to convergence
    for _ in range(20000):
        Qs = R + gamma * T @ Vs
        m = Qs.max(1)
        Vs = m + np.log(np.exp(Qs - m[:, None]).sum(1))
    assert np.abs(Vs).max() > 1e3  # the regime that used to fail
    pi = np.exp(Qs - Vs[:, None])
    f_e, _ = expert_feature_expectation(T, phi, mu0, policy, gamma)
    f_soft = soft_feature_expectation(T, phi, mu0, pi, gamma)
    np.testing.assert_allclose(f_soft, f_e, rtol=1e-5, atol=1e-7)
