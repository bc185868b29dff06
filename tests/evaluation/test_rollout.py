"""Tests of salnet.evaluation.rollout: Monte Carlo against exact expectations and enumeration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from salnet.evaluation import exact_expected_return, rollout, simulate
from salnet.model.mdp import StructuredMDP


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(4242)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def random_mdp(rng, S=6, A=3, sparsity=0.5):
    T = rng.random((S, A, S)) * (rng.random((S, A, S)) < sparsity)
    T[np.arange(S), :, rng.integers(S, size=S)] += 0.1  # every row non-empty
    T /= T.sum(-1, keepdims=True)
    mask = rng.random((S, A)) < 0.7
    mask[np.arange(S), rng.integers(A, size=S)] = True
    mdp = StructuredMDP(
        T, rng.normal(size=(S, A, 2)), np.zeros((0, 2)), np.full(S, 1 / S), 0.9, action_mask=mask
    )
    return mdp, T, mask


def random_policy(rng, mask, H):
    S = mask.shape[0]
    return np.array([[rng.choice(np.flatnonzero(mask[s])) for s in range(S)] for _ in range(H)])


def leaky_state_mdp() -> StructuredMDP:
    """State 0 (reward 1) stays w.p. 0.5 else falls into absorbing state 1 (reward 0)."""
    T = np.array([[[0.5, 0.5]], [[0.0, 1.0]]])
    phi = np.array([[[1.0]], [[0.0]]])
    return StructuredMDP(T, phi, np.zeros((0, 2)), [1.0, 0.0], 0.9)


def test_hand_solved_leaky_state():
    mdp = leaky_state_mdp()
    r = mdp.features[:, 0]
    policy = torch.zeros(3, 2, dtype=torch.long)
    # E = 1 + 0.5 + 0.25; discounted by 0.5: 1 + 0.5 * 0.5 + 0.25 * 0.25
    assert exact_expected_return(mdp, policy, r) == 1.75
    assert exact_expected_return(mdp, policy, r, discount=0.5) == 1.3125
    res = simulate(mdp, policy, r, num_trials=40000, generator=gen(0))
    assert abs(res.mean - 1.75) < 4 * res.stderr
    # the return counts the steps spent in state 0: 1, 2, 3 w.p. 0.5, 0.25, 0.25
    assert set(res.returns.unique().tolist()) <= {1.0, 2.0, 3.0}
    freq = torch.bincount(res.returns.long(), minlength=4)[1:].double() / 40000
    np.testing.assert_allclose(freq.numpy(), [0.5, 0.25, 0.25], atol=0.01)


def test_exact_return_matches_trajectory_enumeration(rng):
    mdp, T, mask = random_mdp(rng, S=4, A=2)
    H, gamma = 3, 0.7
    policy = random_policy(rng, mask, H)
    R = np.zeros(mask.shape)
    R[mdp.pair_state.numpy(), mdp.pair_action.numpy()] = rng.normal(size=mdp.num_pairs)
    r = torch.as_tensor(R[mdp.pair_state.numpy(), mdp.pair_action.numpy()])
    start = rng.dirichlet(np.ones(4))
    total = 0.0
    for traj in itertools.product(range(4), repeat=H):
        p = start[traj[0]]
        ret = 0.0
        for t, s in enumerate(traj):
            a = policy[t, s]
            ret += gamma**t * R[s, a]
            if t + 1 < H:
                p *= T[s, a, traj[t + 1]]
        total += p * ret
    got = exact_expected_return(mdp, policy, r, start, discount=gamma)
    assert got == pytest.approx(total, abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_monte_carlo_within_four_standard_errors(seed):
    rng = np.random.default_rng(seed)
    mdp, _, mask = random_mdp(rng, S=8, A=3)
    policy = random_policy(rng, mask, 12)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    start = torch.as_tensor(rng.dirichlet(np.ones(8)))
    for gamma in (1.0, 0.8):
        exact = exact_expected_return(mdp, policy, r, start, discount=gamma)
        res = simulate(
            mdp, policy, r, num_trials=20000, generator=gen(seed), start=start, discount=gamma
        )
        assert res.returns.shape == (20000,) and res.stderr > 0
        assert abs(res.mean - exact) < 4 * res.stderr


def test_same_seed_same_returns(rng):
    mdp, _, mask = random_mdp(rng)
    policy = random_policy(rng, mask, 10)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    a = simulate(mdp, policy, r, num_trials=500, generator=gen(7))
    b = simulate(mdp, policy, r, num_trials=500, generator=gen(7))
    c = simulate(mdp, policy, r, num_trials=500, generator=gen(8))
    assert torch.equal(a.returns, b.returns) and a.mean == b.mean
    assert not torch.equal(a.returns, c.returns)


def test_common_random_numbers(rng):
    mdp, _, mask = random_mdp(rng)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    p1, p2 = random_policy(rng, mask, 10), random_policy(rng, mask, 10)
    a = simulate(mdp, p1, r, num_trials=500, generator=gen(3))
    b = simulate(mdp, p2, r, num_trials=500, generator=gen(3))
    assert torch.equal(a.start_states, b.start_states)
    # the uniforms are laid out (N, H + 1) up front: trial i uses row i whatever N is
    small = simulate(mdp, p1, r, num_trials=1, generator=gen(3))
    assert small.start_states.item() == a.start_states[0].item()
    # a policy change at time t only affects trials from the step after it is played
    p3 = p1.copy()
    p3[9] = p2[9]
    c = simulate(mdp, p3, r, num_trials=500, generator=gen(3))
    rp1 = r[torch.as_tensor(mdp.policy_pairs(p1[9]))]
    rp3 = r[torch.as_tensor(mdp.policy_pairs(p3[9]))]
    # trajectories coincide up to s_9, so each return differs by r(s_9, p3) - r(s_9, p1)
    diff = (c.returns - a.returns).numpy()
    candidates = (rp3 - rp1).numpy()
    assert np.all(np.min(np.abs(diff[:, None] - candidates[None, :]), axis=1) < 1e-12)


def test_stationary_policy_is_repeated(rng):
    mdp, _, mask = random_mdp(rng)
    pol = random_policy(rng, mask, 1)[0]
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    a = simulate(mdp, pol, r, num_trials=300, generator=gen(1), horizon=7)
    b = simulate(mdp, np.tile(pol, (7, 1)), r, num_trials=300, generator=gen(1))
    assert torch.equal(a.returns, b.returns)
    assert exact_expected_return(mdp, pol, r, horizon=7) == pytest.approx(
        exact_expected_return(mdp, np.tile(pol, (7, 1)), r)
    )


def test_dense_and_searchsorted_samplers_agree(rng, monkeypatch):
    mdp, _, mask = random_mdp(rng, S=10, A=3, sparsity=0.8)
    policy = random_policy(rng, mask, 15)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    dense = simulate(mdp, policy, r, num_trials=2000, generator=gen(5))
    monkeypatch.setattr(rollout, "_DENSE_DEGREE", 0)
    sorted_ = simulate(mdp, policy, r, num_trials=2000, generator=gen(5))
    assert torch.equal(dense.returns, sorted_.returns)


def test_bad_inputs_rejected(rng):
    mdp, _, mask = random_mdp(rng, S=4, A=2)
    r = torch.zeros(mdp.num_pairs)
    pol = random_policy(rng, mask, 3)
    invalid = np.argwhere(~mask)
    if len(invalid):
        s, a = invalid[0]
        bad = pol.copy()
        bad[1, s] = a
        with pytest.raises(ValueError, match="not a valid action"):
            simulate(mdp, bad, r, num_trials=5, generator=gen(0))
    with pytest.raises(ValueError, match="policy: expected shape"):
        simulate(mdp, pol[:, :3], r, num_trials=5, generator=gen(0))
    with pytest.raises(ValueError, match="needs horizon"):
        simulate(mdp, pol[0], r, num_trials=5, generator=gen(0))
    with pytest.raises(ValueError, match="horizon=4"):
        simulate(mdp, pol, r, num_trials=5, generator=gen(0), horizon=4)
    with pytest.raises(ValueError, match="num_trials"):
        simulate(mdp, pol, r, num_trials=0, generator=gen(0))
    with pytest.raises(ValueError, match="start: expected a distribution"):
        simulate(mdp, pol, r, num_trials=5, generator=gen(0), start=torch.ones(4))
    with pytest.raises(ValueError, match="reward_true: expected one value per state-action pair"):
        exact_expected_return(mdp, pol, r[:-1])
    with pytest.raises(ValueError, match="discount"):
        exact_expected_return(mdp, pol, r, discount=1.5)
    with pytest.raises(TypeError, match="generator"):
        simulate(mdp, pol, r, num_trials=5, generator=np.random.default_rng(0))


@pytest.mark.parametrize("dense", [True, False])
def test_numpy_and_torch_samplers_map_uniforms_identically(rng, monkeypatch, dense):
    """The CPU (numpy) rollout and the device (torch) rollout share one inverse-CDF mapping."""
    if not dense:
        monkeypatch.setattr(rollout, "_DENSE_DEGREE", 0)
    mdp, T, _ = random_mdp(rng, S=9, A=3, sparsity=0.6)
    n = 5000
    pairs = torch.as_tensor(rng.integers(mdp.num_pairs, size=n))
    u = torch.as_tensor(rng.random(n))
    theirs = rollout._TransitionSampler(mdp, torch.device("cpu"))(pairs, u).numpy()
    sampler = rollout._NumpySampler(mdp)
    # one "time step" whose policy plays pair p at state p's slot: states index the pairs
    state_of = np.arange(mdp.num_pairs)
    ours = sampler.sample(sampler.step(state_of), pairs.numpy(), u.numpy())
    np.testing.assert_array_equal(ours, theirs)
    # and the mapping is the inverse CDF of T: empirical frequencies of one pair match
    p0 = 0
    s0, a0 = int(mdp.pair_state[p0]), int(mdp.pair_action[p0])
    draws = sampler.sample(
        sampler.step(state_of), np.zeros(40000, dtype=np.int64) + p0, rng.random(40000)
    )
    freq = np.bincount(draws, minlength=mdp.num_states) / 40000
    np.testing.assert_allclose(freq, T[s0, a0], atol=0.015)


def test_torch_rollout_path_within_four_standard_errors(rng):
    """The path used on non-CPU devices, run on the CPU, against the exact expectation."""
    mdp, _, mask = random_mdp(rng, S=8, A=3)
    policy = random_policy(rng, mask, 12)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    exact = exact_expected_return(mdp, policy, r)
    pairs = rollout._policy_pairs(mdp, policy, None, torch.device("cpu"))
    mu0 = mdp.initial / mdp.initial.sum()
    returns, starts = rollout._simulate_torch(
        mdp, pairs, r, torch.cumsum(mu0, 0), 20000, 1.0, gen(11)
    )
    se = float(returns.std()) / np.sqrt(20000)
    assert abs(float(returns.mean()) - exact) < 4 * se
    assert starts.shape == (20000,)


def test_trials_do_not_depend_on_the_chunking_or_on_n(rng, monkeypatch):
    mdp, _, mask = random_mdp(rng)
    policy = random_policy(rng, mask, 10)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    whole = simulate(mdp, policy, r, num_trials=1000, generator=gen(9))
    monkeypatch.setattr(rollout, "_CHUNK", 7)
    chunked = simulate(mdp, policy, r, num_trials=1000, generator=gen(9))
    fewer = simulate(mdp, policy, r, num_trials=300, generator=gen(9))
    assert torch.equal(whole.returns, chunked.returns)
    assert torch.equal(whole.returns[:300], fewer.returns)
    assert torch.equal(whole.start_states[:300], fewer.start_states)


def test_reward_tables_are_scored_like_per_pair_rewards(rng):
    mdp, _, mask = random_mdp(rng)
    S, A = mdp.num_states, mdp.num_actions
    policy = random_policy(rng, mask, 5)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    table = mdp.to_dense(r, fill=np.inf).numpy()  # invalid actions: ignored, whatever they hold
    assert table.shape == (S, A)
    assert exact_expected_return(mdp, policy, table) == exact_expected_return(mdp, policy, r)
    a = simulate(mdp, policy, table, num_trials=500, generator=gen(3))
    b = simulate(mdp, policy, r, num_trials=500, generator=gen(3))
    assert a.mean == b.mean and a.stderr == b.stderr


@pytest.mark.parametrize("seed", range(6))
def test_bucketed_sampler_equals_the_comparisons(seed):
    """The bucket table (`_NumpySampler.bucketed`) against the plain comparisons (`sample`),
    with thresholds and uniforms on bucket edges, inside buckets and equal to each other."""
    rng = np.random.default_rng(seed)
    mdp, _, _ = random_mdp(rng, S=7, A=3, sparsity=0.3)
    if seed % 2:  # probabilities on the bucket grid (multiples of 1/B and 1/(4B))
        step = 1.0 / (rollout._BUCKETS * (4 if seed % 3 else 1))
        tp = mdp.trans_pair.numpy()
        counts = np.bincount(tp, minlength=mdp.num_pairs)
        prob = np.zeros(len(tp))
        for p in range(mdp.num_pairs):
            m = round(1 / step)
            cuts = np.sort(rng.choice(np.arange(1, m), size=counts[p] - 1, replace=False))
            prob[tp == p] = np.diff(np.concatenate([[0], cuts, [m]])) * step
        mdp.trans_prob.copy_(torch.as_tensor(prob))
    sampler = rollout._NumpySampler(mdp)
    assert sampler.dense
    B = rollout._BUCKETS
    n = 20000
    pairs = rng.integers(mdp.num_pairs, size=n)
    u = rng.random(n)
    # uniforms exactly on bucket edges and exactly on thresholds
    u[: n // 4] = rng.integers(0, B, size=n // 4) / B
    th = sampler.thresholds[:, pairs[n // 4 : n // 2]]
    pick = rng.integers(th.shape[0], size=th.shape[1])
    cand = th[pick, np.arange(th.shape[1])]
    u[n // 4 : n // 2] = np.where(cand < 1, cand, 0.5)
    state_of = np.arange(mdp.num_pairs)
    want = sampler.sample(sampler.step(state_of), pairs, u)
    key = pairs * B + np.floor(u * B).astype(np.int64)
    got = np.empty(n, dtype=np.int64)
    sampler.bucketed(key, u * B, got, np.empty(n, dtype=bool))
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(4))
def test_bucketed_rollout_equals_the_comparison_rollout(seed, monkeypatch):
    """`simulate` with the bucket table and without it (`_BUCKET_ENTRIES = 0`): same returns."""
    rng = np.random.default_rng(100 + seed)
    mdp, _, mask = random_mdp(rng, S=6, A=3, sparsity=0.4)
    policy = random_policy(rng, mask, 9)
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    assert mdp.num_pairs * rollout._BUCKETS <= 3000 * 8  # the bucket table is used
    fast = simulate(mdp, policy, r, num_trials=3000, generator=gen(seed))
    monkeypatch.setattr(rollout, "_BUCKET_ENTRIES", 0)
    plain = simulate(mdp, policy, r, num_trials=3000, generator=gen(seed))
    assert torch.equal(fast.returns, plain.returns)
    assert torch.equal(fast.start_states, plain.start_states)
