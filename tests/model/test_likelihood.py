"""The fast SAL likelihood against brute-force enumeration and re-solving (paper Eq. 3-6)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp
from tabular import all_policies, brute_score, layered_tabular, random_tabular

import salnet.model.likelihood as lik
from salnet import PolicyNeighbourhood, StructuredMDP, log_partition_all, policy_log_prob
from salnet.model.likelihood import occupancy, policy_values


def _one_state_set(pi, A):
    out = [pi]
    for s in range(len(pi)):
        for a in range(A):
            if a != pi[s]:
                q = pi.copy()
                q[s] = a
                out.append(q)
    return out


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    S=st.integers(2, 4),
    A=st.integers(2, 3),
    gamma=st.sampled_from([0.0, 0.5, 0.9, 0.99]),
    sparse=st.booleans(),
)
def test_policy_log_prob_matches_brute_force(seed, S, A, gamma, sparse):
    rng = np.random.default_rng(seed)
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2, sparse=sparse)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    theta, lam = rng.normal(size=2) * 2, rng.normal(size=1)
    pi = rng.integers(0, A, size=S)
    score = brute_score(T, phi, edges, mu0, gamma, theta, lam, pi)
    every = [brute_score(T, phi, edges, mu0, gamma, theta, lam, p) for p in all_policies(S, A)]
    nbrs = [brute_score(T, phi, edges, mu0, gamma, theta, lam, p) for p in _one_state_set(pi, A)]
    assert policy_log_prob(mdp, pi, theta, lam, "all") == pytest.approx(
        score - logsumexp(every), abs=1e-9
    )
    assert policy_log_prob(mdp, pi, theta, lam, "one_state") == pytest.approx(
        score - logsumexp(nbrs), abs=1e-9
    )


def test_one_state_deviation_returns_match_resolving(rng):
    """Sherman-Morrison + performance difference vs. solving each neighbour from scratch."""
    S, A, gamma = 7, 3, 0.95
    T, phi, edges, mu0 = random_tabular(rng, S, A, 3, sparse=True)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    theta, lam = rng.normal(size=3), rng.normal(size=1)
    pi = rng.integers(0, A, size=S)
    hood = PolicyNeighbourhood(mdp, pi, "one_state")
    reward = mdp.features @ torch.tensor(theta)
    w = mdp.edge_features @ torch.tensor(lam)
    fast = hood.deviation_scores(reward, w).numpy()
    base = brute_score(T, phi, edges, mu0, gamma, theta, lam, pi)
    states = mdp.pair_state[hood.nb_pair].numpy()
    actions = mdp.pair_action[hood.nb_pair].numpy()
    for n, (s, a) in enumerate(zip(states, actions, strict=False)):
        q = pi.copy()
        q[s] = a
        assert fast[n] == pytest.approx(
            brute_score(T, phi, edges, mu0, gamma, theta, lam, q) - base, abs=1e-9
        )
    assert len(fast) == S * (A - 1)


def test_layered_finite_horizon_one_state_is_exact(rng):
    """Layered episodic MDP (s0 -> layer 1 -> layer 2 -> absorbing): d'(s) = d(s)."""
    # states: 0 = start; 1..3 = layer 1; 4..6 = layer 2 (two actions); 7 = absorbing end
    S = 8
    T, phi, edges, mu0, mask = layered_tabular(rng)
    mdp = StructuredMDP(T, phi, edges, mu0, 1.0, action_mask=mask, horizon=3)
    np.testing.assert_array_equal(mdp.layers(), [0, 1, 1, 1, 2, 2, 2, -1])
    theta, lam = rng.normal(size=2), rng.normal(size=1)
    pi = np.array([1, 0, 2, 1, 0, 1, 1, 0])
    base = brute_score(T, phi, edges, mu0, 1.0, theta, lam, pi, horizon=3)
    nbrs = [base]
    for s in range(S):
        for a in np.nonzero(mask[s])[0]:
            if a != pi[s]:
                q = pi.copy()
                q[s] = a
                nbrs.append(brute_score(T, phi, edges, mu0, 1.0, theta, lam, q, horizon=3))
    expected = base - logsumexp(nbrs)
    assert policy_log_prob(mdp, pi, theta, lam, "one_state") == pytest.approx(expected, abs=1e-10)


def test_non_layered_finite_horizon_falls_back_to_resolving(rng):
    S, A, H = 4, 2, 5
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9, horizon=H)
    with pytest.raises(ValueError, match="layered"):
        mdp.layers()
    theta, lam = rng.normal(size=2), rng.normal(size=1)
    pi = rng.integers(0, A, size=S)
    nbrs = [
        brute_score(T, phi, edges, mu0, 0.9, theta, lam, p, horizon=H)
        for p in _one_state_set(pi, A)
    ]
    assert policy_log_prob(mdp, pi, theta, lam, "one_state") == pytest.approx(
        nbrs[0] - logsumexp(nbrs), abs=1e-10
    )


def test_sampled_set_matches_brute_force_over_its_members(rng):
    S, A = 5, 3
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.8)
    theta, lam = rng.normal(size=2), rng.normal(size=1)
    pi = rng.integers(0, A, size=S)
    hood = PolicyNeighbourhood(
        mdp, pi, "sampled", num_samples=30, deviations=2, generator=torch.Generator().manual_seed(3)
    )
    members = mdp.pair_action[hood._explicit.pairs].numpy()
    assert all((m != pi).sum() == 2 for m in members)
    scores = [brute_score(T, phi, edges, mu0, 0.8, theta, lam, p) for p in [pi, *members]]
    got = hood(mdp.features @ torch.tensor(theta), mdp.edge_features @ torch.tensor(lam))
    assert float(got) == pytest.approx(scores[0] - logsumexp(scores), abs=1e-10)
    again = PolicyNeighbourhood(
        mdp, pi, "sampled", num_samples=30, deviations=2, generator=torch.Generator().manual_seed(3)
    )
    assert torch.equal(again._explicit.pairs, hood._explicit.pairs)


def test_component_factorisation_agrees_with_joint(rng):
    """Algorithm 1: two disconnected blocks; log Z factorises over components."""
    S1, A = 3, 2
    T1, phi1, e1, _ = random_tabular(rng, S1, A, 2)
    T = np.zeros((2 * S1, A, 2 * S1))
    T[:S1, :, :S1] = T1
    T[S1:, :, S1:] = random_tabular(rng, S1, A, 2)[0]
    phi = np.concatenate([phi1, rng.normal(size=(S1, A, 2))])
    edges = np.concatenate([e1, e1 + S1])
    mdp = StructuredMDP(T, phi, edges, np.ones(2 * S1) / (2 * S1), 0.9)
    from salnet import weakly_connected_components

    n, labels = weakly_connected_components(mdp)
    assert n == 2 and len(set(labels[:S1])) == 1 and labels[0] != labels[S1]
    reward = mdp.features @ torch.tensor([0.5, -1.0], dtype=torch.float64)
    w = torch.full((mdp.num_edges,), 0.3, dtype=torch.float64)
    joint = log_partition_all(mdp, reward, w, factorise=False)
    fact = log_partition_all(mdp, reward, w, factorise=True)
    assert float(fact) == pytest.approx(float(joint), abs=1e-10)
    # a transition across the blocks merges them
    T[0, 0] = 0.5 * T[0, 0] + 0.5 * np.eye(2 * S1)[S1]
    merged = StructuredMDP(T, phi, edges, np.ones(2 * S1) / (2 * S1), 0.9)
    assert weakly_connected_components(merged)[0] == 1
    np.testing.assert_allclose(
        float(log_partition_all(merged, reward, w, factorise=True)),
        float(log_partition_all(merged, reward, w, factorise=False)),
        atol=1e-10,
    )


def test_all_policy_limit_is_enforced(rng):
    T, phi, edges, mu0 = random_tabular(rng, 6, 3, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.5)
    with pytest.raises(ValueError, match="max_policies"):
        policy_log_prob(mdp, np.zeros(6, int), [0, 0], [0], "all", max_policies=100)


def test_gradcheck_of_the_likelihood(rng):
    S, A = 5, 3
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    for horizon, gamma in [(None, 0.9), (4, 1.0)]:
        mdp = StructuredMDP(T, phi, edges, mu0, gamma, horizon=horizon)
        pi = rng.integers(0, A, size=S)
        for policy_set in ["one_state", "all", "sampled"]:
            hood = PolicyNeighbourhood(mdp, pi, policy_set, num_samples=10)
            reward = torch.tensor(rng.normal(size=mdp.num_pairs), requires_grad=True)
            w = torch.tensor(rng.normal(size=mdp.num_edges), requires_grad=True)
            assert torch.autograd.gradcheck(hood, (reward, w))


def test_occupancy_and_values_are_consistent(rng):
    """J(pi) = mu0 . V = d . r_pi (two independent computations)."""
    T, phi, edges, mu0 = random_tabular(rng, 6, 3, 2)
    for horizon in [None, 7]:
        mdp = StructuredMDP(T, phi, edges, mu0, 0.9, horizon=horizon)
        pairs = mdp.policy_pairs(rng.integers(0, 3, size=6))
        reward = torch.tensor(rng.normal(size=mdp.num_pairs))
        d = occupancy(mdp, pairs)
        V = policy_values(mdp, pairs, reward)
        assert float(d @ reward[pairs]) == pytest.approx(float(mdp.initial @ V), abs=1e-10)


def test_policy_log_prob_rejects_bad_weights_and_policies(rng):
    T, phi, edges, mu0 = random_tabular(rng, 3, 2, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.5)
    with pytest.raises(ValueError, match="reward_weights"):
        policy_log_prob(mdp, [0, 0, 0], [1.0], [0.0])
    with pytest.raises(ValueError, match="edge_weights"):
        policy_log_prob(mdp, [0, 0, 0], [1.0, 0.0], [np.nan])
    with pytest.raises(ValueError, match="action 2"):
        policy_log_prob(mdp, [0, 2, 0], [1.0, 0.0], [0.0])
    with pytest.raises(ValueError, match="shape"):
        policy_log_prob(mdp, [0, 0], [1.0, 0.0], [0.0])
    with pytest.raises(ValueError, match="policy_set"):
        policy_log_prob(mdp, [0, 0, 0], [1.0, 0.0], [0.0], "every")


def test_neighbourhood_inputs_are_validated(rng):
    T, phi, edges, mu0 = random_tabular(rng, 4, 2, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    hood = PolicyNeighbourhood(mdp, [0, 1, 0, 1])
    w = torch.zeros(mdp.num_edges, dtype=torch.float64)
    r = torch.zeros(mdp.num_pairs, dtype=torch.float64)
    # float32 and numpy inputs are converted, not crashed on
    assert float(hood(r.float(), w)) == pytest.approx(float(hood(r.numpy(), w.numpy())))
    with pytest.raises(ValueError, match="reward: entry 3 is nan"):
        hood(torch.where(torch.arange(mdp.num_pairs) == 3, torch.nan, r), w)
    with pytest.raises(
        ValueError, match=r"reward: expected one value per state-action pair, shape \(8,\)"
    ):
        hood(r[:5], w)
    with pytest.raises(ValueError, match="edge_weights"):
        hood(r, w[:1])
    with pytest.raises(ValueError, match="reward"):
        policy_values(mdp, mdp.policy_pairs([0, 1, 0, 1]), r[:5])
    with pytest.raises(ValueError, match="pairs"):
        occupancy(mdp, torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="pairs\\[s\\] must be a pair of state s"):
        occupancy(mdp, torch.tensor([0, 0, 4, 6]))
    with pytest.raises(ValueError, match="num_samples"):
        PolicyNeighbourhood(mdp, [0, 1, 0, 1], "sampled", num_samples=0)
    with pytest.raises(ValueError, match="deviations"):
        PolicyNeighbourhood(mdp, [0, 1, 0, 1], "sampled", deviations=0)
    with pytest.raises(ValueError, match="states: expected a 1-D array of integer"):
        PolicyNeighbourhood(mdp, [0, 1, 0, 1], states=[0.7, 1.2])
    with pytest.raises(ValueError, match="unknown options"):
        policy_log_prob(mdp, [0, 1, 0, 1], [1, 1], [1], "all", bogus_typo=3)
    with pytest.raises(ValueError, match="overflowed"):
        policy_log_prob(mdp, [0, 1, 0, 1], [1e308, 1e308], [0.0], "all")
    assert policy_log_prob(mdp, [0, 1, 0, 1], [1, 1], [1], "all", factorise=False) == pytest.approx(
        policy_log_prob(mdp, [0, 1, 0, 1], [1, 1], [1], "all")
    )


@pytest.mark.parametrize("policy_set", ["one_state", "all", "sampled"])
def test_deviation_design_is_the_linear_map_of_the_deviation_scores(rng, policy_set):
    """Column j of the design are the scores of (R[:, j], w[:, j]); G x = scores(R x, w x)."""
    S, A, D = 5, 3, 4
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    hood = PolicyNeighbourhood(mdp, rng.integers(0, A, size=S), policy_set, num_samples=20)
    R = torch.tensor(rng.normal(size=(mdp.num_pairs, D)))
    W = torch.tensor(rng.normal(size=(mdp.num_edges, D)))
    G = hood.deviation_design(R, W)
    assert G.shape == (hood.num_deviations, D)
    x = torch.tensor(rng.normal(size=D))
    np.testing.assert_allclose(G @ x, hood.deviation_scores(R @ x, W @ x).detach(), atol=1e-12)
    for j in range(D):
        np.testing.assert_allclose(G[:, j], hood.deviation_scores(R[:, j], W[:, j]), atol=1e-12)
    with pytest.raises(ValueError, match="deviation_design: expected reward_design"):
        hood.deviation_design(R[:-1], W)
    with pytest.raises(ValueError, match="must be finite"):
        hood.deviation_design(R * float("nan"), W)


# --------------------------------------------------------------------------- sparse discounted path
@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    S=st.integers(2, 9),
    A=st.integers(2, 3),
    gamma=st.sampled_from([0.5, 0.9, 0.99]),
    sparse=st.booleans(),
    method=st.sampled_from(["levels", "columns"]),
    partial=st.booleans(),
)
def test_sparse_one_state_path_equals_the_dense_inverse(seed, S, A, gamma, sparse, method, partial):
    """No dense M: sparse LU + selected entries of M give the dense path's scores to 1e-9."""
    rng = np.random.default_rng(seed)
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2, sparse=sparse)
    mask = np.ones((S, A), bool)
    mask[rng.integers(0, S), 1:] = False  # a state with a single action
    mdp = StructuredMDP(T, phi, edges, mu0, gamma, action_mask=mask)
    pi = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
    states = np.sort(rng.choice(S, size=max(1, S // 2), replace=False)) if partial else None
    dense = PolicyNeighbourhood(mdp, pi, states=states, dense_limit=10**6)
    with pytest.MonkeyPatch.context() as mp:  # these tiny random MDPs are dense: force sparse
        mp.setattr(lik, "DENSE_DENSITY", 2.0)
        sparse_hood = PolicyNeighbourhood(
            mdp, pi, states=states, dense_limit=0, sparse_inverse=method
        )
    assert sparse_hood._lu is not None and dense._lu is None
    if not sparse:  # dense transitions take the dense inverse at any size by default
        assert PolicyNeighbourhood(mdp, pi, states=states, dense_limit=0)._lu is None
    theta = torch.tensor(rng.normal(size=2) * 3, requires_grad=True)
    lam = torch.tensor(rng.normal(size=1), requires_grad=True)
    outs = []
    for hood in (dense, sparse_hood):
        r, w = mdp.features @ theta, mdp.edge_features @ lam
        lp = hood(r, w)
        g = torch.autograd.grad(lp, (theta, lam))
        outs.append(
            (
                float(lp.detach()),
                hood.deviation_scores(r, w).detach().numpy(),
                torch.cat(g).numpy(),
                hood.occupancy.numpy(),
            )
        )
    for a, b in zip(*outs, strict=False):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    # and both equal re-solving every neighbour (brute force)
    if states is None:
        nbrs = [
            brute_score(T, phi, edges, mu0, gamma, theta.detach().numpy(), lam.detach().numpy(), p)
            for p in _one_state_set(pi, A)
            if all(mask[s, p[s]] for s in range(S))
        ]
        assert outs[1][0] == pytest.approx(nbrs[0] - logsumexp(nbrs), abs=1e-9)


def test_inverse_entries_equal_the_dense_inverse(rng):
    from salnet.model.selected_inverse import bfs_levels, inverse_entries

    # three components of different shapes, one isolated node; diagonally dominant
    blocks = [
        sp.random(n, n, density=d, random_state=int(rng.integers(1000)))
        for n, d in [(40, 0.08), (1, 1.0), (25, 0.3)]
    ]
    A = (sp.block_diag(blocks) + 4 * sp.identity(66)).tocsr()
    rows, cols = rng.integers(0, 66, 300), rng.integers(0, 66, 300)
    ref = np.linalg.inv(A.toarray())[rows, cols]
    for method in ("levels", "columns", "dense", "auto"):
        np.testing.assert_allclose(
            inverse_entries(A, rows, cols, method=method), ref, rtol=1e-12, atol=1e-14
        )
    level = bfs_levels(abs(A) + abs(A.T))
    coo = A.tocoo()
    assert np.abs(level[coo.row] - level[coo.col]).max() <= 1
    assert inverse_entries(A, [], [], method="levels").shape == (0,)
    with pytest.raises(ValueError, match="method: expected one of"):
        inverse_entries(A, rows, cols, method="magic")
    with pytest.raises(ValueError, match="square"):
        inverse_entries(A[:5], rows, cols)
    with pytest.raises(ValueError, match=r"indices must lie in \[0, 66\)"):
        inverse_entries(A, [66], [0])


def test_policy_values_sparse_solve_is_differentiable(rng):
    S, A = 6, 3
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2, sparse=True)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    pi = rng.integers(0, A, size=S)
    theta = torch.tensor(rng.normal(size=2), requires_grad=True)
    V = policy_values(mdp, mdp.policy_pairs(pi), mdp.features @ theta)
    P = T[np.arange(S), pi]
    r = phi[np.arange(S), pi]
    M = np.linalg.inv(np.eye(S) - 0.9 * P)
    np.testing.assert_allclose(V.detach().numpy(), M @ r @ theta.detach().numpy(), atol=1e-12)
    (g,) = torch.autograd.grad(V.sum(), theta)
    np.testing.assert_allclose(g.numpy(), (M @ r).sum(0), atol=1e-12)


def test_sampled_set_above_the_dense_limit_solves_sparsely(rng, monkeypatch):
    """Explicit policy sets above DENSE_LIMIT re-solve each policy sparsely: same scores."""
    T, phi, edges, mu0 = random_tabular(rng, 7, 3, 2, sparse=True)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    pi = rng.integers(0, 3, size=7)
    r, w = (
        mdp.features @ torch.tensor(rng.normal(size=2)),
        mdp.edge_features @ torch.ones(1, dtype=torch.float64),
    )
    dense = PolicyNeighbourhood(mdp, pi, "sampled", num_samples=30, deviations=2)
    monkeypatch.setattr(lik, "DENSE_LIMIT", 3)
    sparse_hood = PolicyNeighbourhood(mdp, pi, "sampled", num_samples=30, deviations=2)
    assert torch.equal(dense._explicit.pairs, sparse_hood._explicit.pairs)
    np.testing.assert_allclose(
        sparse_hood.deviation_scores(r, w), dense.deviation_scores(r, w), atol=1e-12
    )


def test_selected_inversion_on_a_gridworld_policy_matrix():
    """The Sherman-Morrison entries of a 30x40 gridworld expert's M by the three methods."""
    from salnet.envs import gridworld as gw
    from salnet.model.selected_inverse import inverse_entries

    layout = gw.random_layout(30, 40, np.random.default_rng(1))
    S = layout.num_states
    pi = gw.expert_policy(layout)
    Tp = gw.transition_pairs(30, 40).tocoo()
    A = (
        sp.identity(S, format="csr")
        - 0.95 * gw.transition_pairs(30, 40).tocsr()[4 * np.arange(S) + pi]
    )
    rows, cols = Tp.col, Tp.row // 4  # M[s'', s] for every successor s'' of every pair of s
    dense = inverse_entries(A, rows, cols, method="dense")
    np.testing.assert_allclose(
        inverse_entries(A, rows, cols, method="levels"), dense, rtol=1e-11, atol=1e-13
    )
    np.testing.assert_allclose(
        inverse_entries(A, rows, cols, method="columns", memory_limit=4e6),
        dense,
        rtol=1e-11,
        atol=1e-13,
    )


def _torch_one_state(mdp: StructuredMDP, hood: PolicyNeighbourhood):
    """The dense one-state set-up as torch formulated it (before the numpy CPU branch)."""
    S = mdp.num_states
    A = torch.eye(S, dtype=torch.float64) - mdp.discount * mdp.policy_matrix(hood.pairs)
    M = torch.from_numpy(np.linalg.solve(A.numpy(), np.eye(S)))
    d = M.T @ mdp.initial
    tm = torch.zeros(mdp.num_pairs, dtype=torch.float64).index_add(
        0, mdp.trans_pair, mdp.trans_prob * M[mdp.trans_next, mdp.pair_state[mdp.trans_pair]]
    )
    nb, nb_state = hood.nb_pair, hood.nb_state
    denom = 1.0 - mdp.discount * (tm[nb] - tm[hood.pairs[nb_state]])
    return M, d, d[nb_state] / denom


@pytest.mark.parametrize("layout", ["sorted", "repeated", "permuted"])
@pytest.mark.parametrize("seed", range(4))
def test_dense_cpu_one_state_is_the_torch_formulation_bit_for_bit(seed, layout):
    rng = np.random.default_rng(seed)
    S, A = int(rng.integers(3, 12)), int(rng.integers(2, 4))
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2, sparse=bool(seed % 2))
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    if layout != "sorted":  # the same distributions, stored differently
        tp, nxt, prob = mdp.trans_pair.clone(), mdp.trans_next.clone(), mdp.trans_prob.clone()
        if layout == "repeated":  # transition 1 split into two halves: a repeated (p, s')
            k = 1
            tp = torch.cat([tp[: k + 1], tp[k:]])
            nxt = torch.cat([nxt[: k + 1], nxt[k:]])
            prob = torch.cat([prob[:k], prob[k : k + 1] / 2, prob[k : k + 1] / 2, prob[k + 1 :]])
        else:
            order = torch.from_numpy(rng.permutation(len(tp)))
            tp, nxt, prob = tp[order], nxt[order], prob[order]
        mdp.trans_pair, mdp.trans_next, mdp.trans_prob = tp, nxt, prob
    pi = rng.integers(0, A, size=S)
    states = None if seed < 2 else rng.choice(S, size=S // 2 + 1, replace=False)
    hood = PolicyNeighbourhood(mdp, pi, states=states)
    M, d, nb_occ = _torch_one_state(mdp, hood)
    assert torch.equal(hood._M, M) and torch.equal(hood.occupancy, d)
    assert torch.equal(hood.nb_occ, nb_occ)
    # and against re-solving each deviation (independent ground truth)
    for n in range(0, hood.num_deviations, 3):
        pairs = hood.pairs.clone()
        pairs[hood.nb_state[n]] = hood.nb_pair[n]
        exact = occupancy(mdp, pairs)[hood.nb_state[n]]
        assert float(exact) == pytest.approx(float(hood.nb_occ[n]), rel=1e-10)


@pytest.mark.parametrize("columns", [None, 0, 1, 3])
@pytest.mark.parametrize("dense_limit", [300, 0])
def test_constant_cpu_scores_equal_the_torch_path_bit_for_bit(rng, columns, dense_limit):
    T, phi, edges, mu0 = random_tabular(rng, 9, 3, 2, sparse=True)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    hood = PolicyNeighbourhood(mdp, rng.integers(0, 3, size=9), dense_limit=dense_limit)
    shape = () if columns is None else (columns,)
    R = torch.from_numpy(rng.normal(size=(mdp.num_pairs, *shape)))
    W = torch.from_numpy(rng.normal(size=(mdp.num_edges, *shape)))
    fast = hood._linear_scores(R, W)  # constant inputs: the numpy sums
    slow = hood._linear_scores(R.clone().requires_grad_(), W.clone().requires_grad_())  # torch
    assert fast.shape == slow.shape == (hood.num_deviations, *shape)
    assert torch.equal(fast, slow.detach())
    if columns is None:  # and the scores are the re-solved ones (independent ground truth)
        for n in range(hood.num_deviations):
            pairs = hood.pairs.clone()
            pairs[hood.nb_state[n]] = hood.nb_pair[n]
            agree = lik._agreement(mdp, mdp.pair_action[pairs])
            score = occupancy(mdp, pairs) @ R[pairs] + agree @ W
            base = occupancy(mdp, hood.pairs) @ R[hood.pairs] + hood.agree @ W
            assert float(fast[n]) == pytest.approx(float(score - base), abs=1e-10)
