"""Tests of salnet.planning.planners against independent dense ground truth.

Ground truth here never goes through the planners' pair layout: transitions are kept as the dense
``T[s, a, s']`` the tiny MDPs are built from, and the MRF optimum of every step is found by
enumerating all labellings with itertools.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from salnet.evaluation.rollout import exact_expected_return
from salnet.model.graphs import grid_edges
from salnet.model.mdp import StructuredMDP
from salnet.planning.planners import (
    PLANNERS,
    AlphaExpansionPlanner,
    ExactPlanner,
    GreedyPlanner,
    ICMPlanner,
    Planner,
    make_planner,
)

# planners that plan a bare reward vector (planner=robust must be fitted to a model first:
# tests/planning/test_robust.py)
BARE = sorted(n for n in PLANNERS if not getattr(PLANNERS[n], "needs_noise_model", False))


class Tiny:
    """A small MDP together with its dense description."""

    def __init__(self, rng, S=5, A=3, K=3, *, mask=None, n_edges=None, gamma=0.9, horizon=None):
        T = rng.dirichlet(np.full(S, 0.5), size=(S, A))
        phi = rng.normal(size=(S, A, K))
        pairs = list(itertools.combinations(range(S), 2))
        n_edges = len(pairs) // 2 if n_edges is None else n_edges
        idx = rng.choice(len(pairs), size=n_edges, replace=False)
        edges = np.array([pairs[i] for i in sorted(idx)], dtype=np.int64).reshape(-1, 2)
        self.mask = np.ones((S, A), bool) if mask is None else mask
        self.mdp = StructuredMDP(
            T, phi, edges, np.full(S, 1.0 / S), gamma, action_mask=self.mask, horizon=horizon
        )
        self.T, self.S, self.A = T, S, A
        self.theta = torch.as_tensor(rng.normal(size=K))
        self.reward = self.mdp.features @ self.theta
        # dense reward R[s, a], -inf where invalid
        self.R = np.full((S, A), -np.inf)
        ps, pa = self.mdp.pair_state.numpy(), self.mdp.pair_action.numpy()
        self.R[ps, pa] = self.reward.numpy()
        self.edges = self.mdp.edges.numpy()


def random_mask(rng, S, A, single=1):
    """A mask with ``single`` single-action states and random subsets elsewhere."""
    mask = rng.random((S, A)) < 0.6
    for s in range(S):
        if not mask[s].any():
            mask[s, rng.integers(A)] = True
    for s in rng.choice(S, size=single, replace=False):
        mask[s] = False
        mask[s, rng.integers(A)] = True
    return mask


def dense_step_q(tiny: Tiny, v_next: np.ndarray, gamma: float) -> np.ndarray:
    """Q^t[s, a] = R[s, a] + gamma sum_s' T[s, a, s'] V^{t+1}[s'] (-inf where invalid)."""
    return tiny.R + gamma * np.einsum("sat,t->sa", tiny.T, v_next)


def energy(q: np.ndarray, edges: np.ndarray, w: np.ndarray, y) -> float:
    y = np.asarray(y)
    return float(q[np.arange(len(y)), y].sum() + w[y[edges[:, 0]] == y[edges[:, 1]]].sum())


def brute_force_optimum(q: np.ndarray, edges: np.ndarray, w: np.ndarray) -> float:
    allowed = [np.flatnonzero(np.isfinite(row)) for row in q]
    return max(energy(q, edges, w, y) for y in itertools.product(*allowed))


def reevaluate(tiny: Tiny, policy: np.ndarray, gamma: float) -> np.ndarray:
    """(H + 1, S) values of a non-stationary policy by the dense backward recursion."""
    H, S = policy.shape
    V = np.zeros((H + 1, S))
    for t in range(H - 1, -1, -1):
        q = dense_step_q(tiny, V[t + 1], gamma)
        V[t] = q[np.arange(S), policy[t]]
    return V


# --------------------------------------------------------------------------- Algorithm 2
@pytest.mark.parametrize("seed", range(4))
def test_zero_edge_weights_alpha_expansion_equals_greedy(seed):
    rng = np.random.default_rng(seed)
    tiny = Tiny(rng, S=8, A=4, mask=random_mask(rng, 8, 4, single=2), n_edges=12)
    w = torch.zeros(tiny.mdp.num_edges)
    a = AlphaExpansionPlanner().plan(tiny.mdp, tiny.reward, w, 6)
    g = GreedyPlanner().plan(tiny.mdp, tiny.reward, w, 6)
    assert torch.equal(a.policy, g.policy)
    assert torch.equal(a.values, g.values)


@pytest.mark.parametrize("seed", range(3))
def test_every_step_against_brute_force(seed):
    """Per step, with pi_{t+1..} fixed to the planner's output: the ExactPlanner attains the
    exhaustive optimum of (A2.2); alpha-expansion stays within the Potts factor-2 bound; the
    reported values and energies match a dense re-evaluation."""
    rng = np.random.default_rng(100 + seed)
    S, A, H, gamma = 6, 3, 4, 0.9
    tiny = Tiny(rng, S=S, A=A, mask=random_mask(rng, S, A, single=1), n_edges=9, gamma=gamma)
    w = rng.uniform(0.0, 2.0, size=tiny.mdp.num_edges)
    for planner in (ExactPlanner(), AlphaExpansionPlanner()):
        res = planner.plan(tiny.mdp, tiny.reward, torch.as_tensor(w), H)
        policy = res.policy.numpy()
        V = reevaluate(tiny, policy, gamma)
        np.testing.assert_allclose(res.values.numpy(), V, rtol=1e-12, atol=1e-12)
        for t in range(H):
            q = dense_step_q(tiny, V[t + 1], gamma)
            got = energy(q, tiny.edges, w, policy[t])
            assert res.energies[t].item() == pytest.approx(got, abs=1e-10)
            best = brute_force_optimum(q, tiny.edges, w)
            assert got <= best + 1e-10
            if isinstance(planner, ExactPlanner):
                assert got == pytest.approx(best, abs=1e-10)
            else:
                # BVZ Thm 6.1 with D_s(l) = max_l' q - q, V(y) = sum w [y_i != y_j]:
                # D(y) + V(y) <= D(y*) + 2 V(y*) <= 2 * (D(y*) + V(y*)) = 2 * (U - best)
                upper = float(np.max(q, axis=1).sum() + w.sum())
                assert upper - got <= 2.0 * (upper - best) + 1e-9


def test_values_agree_with_exact_expected_return(rng):
    tiny = Tiny(rng, S=7, A=3, mask=random_mask(rng, 7, 3), n_edges=10, gamma=0.8)
    w = torch.full((tiny.mdp.num_edges,), 0.7)
    for name in BARE:
        res = make_planner(name).plan(tiny.mdp, tiny.reward, w, 5)
        j = exact_expected_return(tiny.mdp, res.policy, tiny.reward, discount=0.8)
        assert j == pytest.approx(float(tiny.mdp.initial @ res.values[0]), abs=1e-12)


def test_discount_override(rng):
    tiny = Tiny(rng, S=5, A=2, gamma=0.5)
    w = torch.full((tiny.mdp.num_edges,), 0.3)
    res = AlphaExpansionPlanner(discount=1.0).plan(tiny.mdp, tiny.reward, w, 4)
    np.testing.assert_allclose(res.values.numpy(), reevaluate(tiny, res.policy.numpy(), 1.0))
    default = AlphaExpansionPlanner().plan(tiny.mdp, tiny.reward, w, 4)
    np.testing.assert_allclose(
        default.values.numpy(), reevaluate(tiny, default.policy.numpy(), 0.5)
    )


def test_action_sets_respected(rng):
    S, A = 9, 5
    mask = random_mask(rng, S, A, single=3)
    tiny = Tiny(rng, S=S, A=A, mask=mask, n_edges=14)
    w = torch.full((tiny.mdp.num_edges,), 5.0)  # strong pull towards shared actions
    for name in BARE:
        res = make_planner(name).plan(tiny.mdp, tiny.reward, w, 3)
        pol = res.policy.numpy()
        assert pol.shape == (3, S) and res.policy.dtype == torch.long
        assert mask[np.arange(S)[None, :], pol].all(), name


def test_negative_edge_weights_rejected(rng):
    tiny = Tiny(rng, S=4, A=2, n_edges=3)
    w = torch.tensor([0.5, -0.1, 0.2])
    for name in BARE:
        with pytest.raises(ValueError, match="non-negative"):
            make_planner(name).plan(tiny.mdp, tiny.reward, w, 2)
        with pytest.raises(ValueError, match="non-negative"):
            make_planner(name).plan_stationary(tiny.mdp, tiny.reward, w)


def test_bad_inputs_rejected(rng):
    tiny = Tiny(rng, S=4, A=2, n_edges=3)
    w = torch.ones(3)
    p = AlphaExpansionPlanner()
    with pytest.raises(ValueError, match=r"reward: expected one value per state-action pair"):
        p.plan(tiny.mdp, tiny.reward[:-1], w, 2)
    with pytest.raises(ValueError, match="edge_weights: expected shape"):
        p.plan(tiny.mdp, tiny.reward, torch.ones(4), 2)
    with pytest.raises(ValueError, match="finite"):
        p.plan(tiny.mdp, tiny.reward, torch.tensor([1.0, float("nan"), 1.0]), 2)
    with pytest.raises(ValueError, match="horizon"):
        p.plan(tiny.mdp, tiny.reward, w)  # discounted MDP, no horizon
    with pytest.raises(ValueError, match="horizon"):
        p.plan(tiny.mdp, tiny.reward, w, 0)
    with pytest.raises(ValueError, match="discount"):
        AlphaExpansionPlanner(discount=1.5)


def test_horizon_defaults_to_mdp_horizon(rng):
    tiny = Tiny(rng, S=4, A=2, gamma=1.0, horizon=3)
    res = GreedyPlanner().plan(tiny.mdp, tiny.reward, torch.zeros(tiny.mdp.num_edges))
    assert res.policy.shape == (3, 4) and res.values.shape == (4, 4)
    assert torch.all(res.values[3] == 0)


def chain_mdp(n: int, edge_weight: float = 0.0) -> tuple[StructuredMDP, torch.Tensor, torch.Tensor]:
    """Deterministic 1-D chain: action 0 = left, 1 = right (clipped); reward 1 in state n-1."""
    T = np.zeros((n, 2, n))
    for s in range(n):
        T[s, 0, max(s - 1, 0)] = 1.0
        T[s, 1, min(s + 1, n - 1)] = 1.0
    phi = np.zeros((n, 2, 1))
    phi[n - 1, :, 0] = 1.0
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    mdp = StructuredMDP(T, phi, edges, np.full(n, 1.0 / n), 1.0, horizon=6)
    return mdp, mdp.features[:, 0].clone(), torch.full((n - 1,), edge_weight)


# Algorithm 2's planners (the MAP planner is stationary; tests/planning/test_map_planner.py)
ALGORITHM2 = sorted(n for n in BARE if n != "map")


@pytest.mark.parametrize("name", ALGORITHM2)
def test_hand_solved_chain(name):
    """From s < 4 with k = H - t steps left, right is strictly better iff k > 4 - s; at the goal
    staying (right) is strictly better iff k >= 2; ties go to the first action (left)."""
    n, H = 5, 6
    mdp, reward, w = chain_mdp(n)
    res = make_planner(name).plan(mdp, reward, w, H)
    expected = np.zeros((H, n), dtype=np.int64)
    for t in range(H):
        k = H - t
        for s in range(n):
            expected[t, s] = int(k >= 2) if s == n - 1 else int(k > n - 1 - s)
    np.testing.assert_array_equal(res.policy.numpy(), expected)
    value = np.array([[max(0, H - t - (n - 1 - s)) for s in range(n)] for t in range(H + 1)])
    np.testing.assert_array_equal(res.values.numpy(), value)


def test_hand_solved_structure_changes_the_decision():
    """Two absorbing states joined by an edge of weight 1, H = 1: R(0, .) = (1, 0),
    R(1, .) = (0, 0.5). Greedy plays (0, 1) with objective 1.5; agreeing on action 0 scores
    1 + 0 + 1 = 2, on action 1 scores 0 + 0.5 + 1 = 1.5, so SAL plays (0, 0)."""
    T = np.zeros((2, 2, 2))
    T[0, :, 0] = T[1, :, 1] = 1.0
    phi = np.array([[[1.0], [0.0]], [[0.0], [0.5]]])
    mdp = StructuredMDP(T, phi, [[0, 1]], [0.5, 0.5], 0.9)
    reward, w = mdp.features[:, 0], torch.tensor([1.0])
    greedy = GreedyPlanner().plan(mdp, reward, w, 1)
    assert greedy.policy.tolist() == [[0, 1]] and greedy.energies.item() == pytest.approx(1.5)
    for name in ("alpha_expansion", "icm", "exact"):
        res = make_planner(name).plan(mdp, reward, w, 1)
        assert res.policy.tolist() == [[0, 0]], name
        assert res.energies.item() == pytest.approx(2.0)


def test_deterministic(rng):
    tiny = Tiny(rng, S=8, A=4, n_edges=12)
    w = torch.full((tiny.mdp.num_edges,), 0.4)
    a = AlphaExpansionPlanner().plan(tiny.mdp, tiny.reward, w, 5)
    b = AlphaExpansionPlanner().plan(tiny.mdp, tiny.reward, w, 5)
    assert torch.equal(a.policy, b.policy) and torch.equal(a.values, b.values)


def test_scipy_backend_matches_pymaxflow(rng):
    tiny = Tiny(rng, S=10, A=3, n_edges=15)
    w = torch.full((tiny.mdp.num_edges,), 0.8)
    a = AlphaExpansionPlanner(backend="pymaxflow").plan(tiny.mdp, tiny.reward, w, 4)
    b = AlphaExpansionPlanner(backend="scipy").plan(tiny.mdp, tiny.reward, w, 4)
    np.testing.assert_allclose(a.energies.numpy(), b.energies.numpy(), rtol=1e-6)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.0, 3.0))
def test_one_step_ordering_property(seed, scale):
    """H = 1 (same Q for all planners): greedy <= icm, alpha <= exact = brute force, and
    alpha-expansion within the factor-2 bound."""
    rng = np.random.default_rng(seed)
    tiny = Tiny(rng, S=5, A=3, mask=random_mask(rng, 5, 3, single=1), n_edges=6)
    w = rng.uniform(0, scale, size=tiny.mdp.num_edges)
    e = {n: make_planner(n).plan(tiny.mdp, tiny.reward, w, 1).energies.item() for n in BARE}
    best = brute_force_optimum(tiny.R, tiny.edges, w)
    assert e["exact"] == pytest.approx(best, abs=1e-10)
    assert e["greedy"] <= e["icm"] + 1e-10
    assert e["greedy"] <= e["alpha_expansion"] + 1e-10 <= best + 2e-10
    upper = float(np.max(tiny.R, axis=1).sum() + w.sum())
    assert upper - e["alpha_expansion"] <= 2.0 * (upper - best) + 1e-9


def test_exact_planner_refuses_large_graphs():
    h, w_ = 6, 6
    S = h * w_
    T = np.full((S, 4, S), 1.0 / S)
    mdp = StructuredMDP(T, np.zeros((S, 4, 1)), grid_edges(h, w_), np.full(S, 1.0 / S), 0.9)
    w = torch.ones(mdp.num_edges)
    with pytest.raises(ValueError, match="max_labellings"):
        ExactPlanner().plan(mdp, torch.zeros(mdp.num_pairs), w, 2)
    # zero weights leave no MRF component: nothing to enumerate
    ExactPlanner().plan(mdp, torch.zeros(mdp.num_pairs), torch.zeros(mdp.num_edges), 2)


# --------------------------------------------------------------------------- stationary variant
def value_iteration(tiny: Tiny, gamma: float, iters: int = 2000) -> np.ndarray:
    V = np.zeros(tiny.S)
    for _ in range(iters):
        V = np.max(dense_step_q(tiny, V, gamma), axis=1)
    return V


@pytest.mark.parametrize("name", ["greedy", "alpha_expansion", "icm"])
def test_stationary_zero_weights_is_value_iteration(rng, name):
    tiny = Tiny(rng, S=8, A=3, mask=random_mask(rng, 8, 3), n_edges=10, gamma=0.9)
    res = make_planner(name).plan_stationary(tiny.mdp, tiny.reward, torch.zeros(10))
    assert res.converged
    V = value_iteration(tiny, 0.9)
    np.testing.assert_allclose(res.values.numpy(), V, atol=1e-9)
    q = dense_step_q(tiny, V, 0.9)
    np.testing.assert_allclose(q[np.arange(tiny.S), res.policy.numpy()], V, atol=1e-9)


def test_stationary_reaches_a_fixed_point(rng):
    tiny = Tiny(rng, S=8, A=3, n_edges=12, gamma=0.9)
    w = np.full(12, 1.5)
    planner = AlphaExpansionPlanner()
    res = planner.plan_stationary(tiny.mdp, tiny.reward, w, max_iters=50)
    assert res.converged and res.iterations <= 50
    pol = res.policy.numpy()
    # values are those of the returned policy: V = r_pi + gamma T_pi V
    V = res.values.numpy()
    q = dense_step_q(tiny, V, 0.9)
    np.testing.assert_allclose(q[np.arange(tiny.S), pol], V, atol=1e-10)
    # fixed point: the labelling of Q^pi started from pi is no better than pi itself
    # (alpha-expansion optimum on 3 labels is within factor 2; exact check by enumeration)
    assert (
        energy(q, tiny.edges, w, pol)
        >= max(
            energy(q, tiny.edges, w, np.where(np.arange(tiny.S) == s, a, pol))
            for s in range(tiny.S)
            for a in range(tiny.A)
        )
        - 1e-10
    )


def test_stationary_needs_discount_below_one(rng):
    tiny = Tiny(rng, S=4, A=2, gamma=0.9)
    with pytest.raises(ValueError, match="gamma < 1"):
        GreedyPlanner(discount=1.0).plan_stationary(tiny.mdp, tiny.reward, torch.zeros(3))


# --------------------------------------------------------------------------- registry
def test_registry():
    assert set(PLANNERS) == {
        "alpha_expansion",
        "alpha_expansion_rescaled",
        "greedy",
        "icm",
        "exact",
        "map",
        "robust",
    }
    for name, cls in PLANNERS.items():
        p = make_planner(name, discount=0.5)
        assert isinstance(p, cls) and isinstance(p, Planner) and p.name == name
    assert isinstance(make_planner("icm", max_iters=3), ICMPlanner)
    with pytest.raises(ValueError, match="unknown planner 'dijkstra'"):
        make_planner("dijkstra")
    with pytest.raises(ValueError, match="bad arguments"):
        make_planner("greedy", max_cycles=3)


# --------------------------------------------------------------------------- stationary cycles
def slippery_grid(rng, n=3, gamma=0.95):
    """A FrozenLake-like n x n grid: the intended move or either perpendicular one, 1/3 each."""
    S, moves = n * n, [(0, -1), (1, 0), (0, 1), (-1, 0)]  # left, down, right, up
    T = np.zeros((S, 4, S))
    for s in range(S):
        r, c = divmod(s, n)
        for a in range(4):
            for b in (a - 1, a, a + 1):
                dr, dc = moves[b % 4]
                rr, cc = min(max(r + dr, 0), n - 1), min(max(c + dc, 0), n - 1)
                T[s, a, rr * n + cc] += 1.0 / 3.0
    phi = rng.normal(size=(S, 4, 2))
    return StructuredMDP(T, phi, grid_edges(n, n), np.full(S, 1.0 / S), gamma), T, phi


def dense_score(T, reward, w, edges, pi, gamma=0.95) -> float:
    """(M1) with uniform mu0 by a dense re-solve, independent of the planner's layout."""
    S = T.shape[0]
    v = np.linalg.solve(
        np.eye(S) - gamma * T[np.arange(S), pi], reward.numpy().reshape(S, -1)[np.arange(S), pi]
    )
    return float(np.full(S, 1.0 / S) @ v + w.numpy()[pi[edges[:, 0]] == pi[edges[:, 1]]].sum())


def test_plan_stationary_returns_the_best_policy_of_a_cycle(rng):
    cycles = 0
    for _ in range(40):
        mdp, T, _ = slippery_grid(rng)
        theta = torch.as_tensor(rng.normal(size=2))
        reward = mdp.features @ theta
        w = torch.full((mdp.num_edges,), float(abs(rng.normal()) * 2), dtype=torch.float64)
        planner = AlphaExpansionPlanner()
        res = planner.plan_stationary(mdp, reward, w)
        if not res.cycle_length:
            continue
        cycles += 1
        assert not res.converged
        # recover the iterates independently: pi_0 labels Q = R (one step of Algorithm 2),
        # and max_iters=k stops at the k-th iterate
        iterates = [planner.plan(mdp, reward, w, 1).policy[0].numpy()]
        iterates += [
            planner.plan_stationary(mdp, reward, w, max_iters=k).policy.numpy()
            for k in range(1, res.iterations)
        ]
        cycle = iterates[-res.cycle_length :]
        assert not any(np.array_equal(cycle[0], c) for c in cycle[1:])
        scores = [dense_score(T, reward, w, mdp.edges.numpy(), c) for c in cycle]
        assert res.score == pytest.approx(max(scores), abs=1e-9)
        got = dense_score(T, reward, w, mdp.edges.numpy(), res.policy.numpy())
        assert got == pytest.approx(max(scores), abs=1e-9)
        again = planner.plan_stationary(mdp, reward, w)
        assert torch.equal(again.policy, res.policy)
    assert cycles >= 1, "no instance cycled: the test lost its premise"


@pytest.mark.parametrize(
    "name, options, match",
    [
        ("alpha_expansion", {"backend": "bogus"}, "backend"),
        ("alpha_expansion", {"max_cycles": 0}, "max_cycles"),
        ("alpha_expansion", {"max_cycles": 1.5}, "max_cycles"),
        ("icm", {"max_iters": 0}, "max_iters"),
        ("exact", {"max_labellings": -1}, "max_labellings"),
        ("greedy", {"discount": 1.5}, "discount"),
        ("map", {"backend": "bogus"}, "backend"),
        ("map", {"max_iters": 0}, r"max_iters: expected an integer >= 1"),
        ("map", {"single_moves": -1}, r"single_moves: expected an integer >= 0"),
        ("map", {"ascent": "sideways"}, "ascent"),
        ("robust", {"base": "robust"}, "base"),
        ("robust", {"base_options": {"backend": "bogus"}}, "backend"),
        ("robust", {"draws": 0}, "draws"),
        ("robust", {"edge_scales": []}, "edge_scales"),
        ("robust", {"search": "everywhere"}, "search"),
    ],
)
def test_planner_options_are_refused_at_construction(name, options, match):
    """Every option is checked by the constructor (what the entry points rely on: the planner
    is built at start-up and never tried on a probe problem)."""
    with pytest.raises(ValueError, match=match):
        make_planner(name, **options)


@pytest.mark.parametrize("name", ["greedy", "alpha_expansion"])
def test_a_horizon_beyond_memory_is_a_value_error(name):
    mdp = StructuredMDP(
        np.full((2, 2, 2), 0.5), np.eye(2)[None].repeat(2, 0), [[0, 1]], [0.5, 0.5], 1.0, horizon=3
    )
    with pytest.raises(ValueError, match="GiB"):
        make_planner(name).plan(mdp, torch.zeros(4), torch.ones(1), 10**12)


@pytest.mark.parametrize("name", ["greedy", "alpha_expansion", "icm", "map"])
def test_rewards_whose_values_overflow_are_a_value_error(name):
    """Values past the float64 range used to crash inside the labelling step (an empty argmax:
    IndexError / broadcast error); now the bound |Q| <= steps * max |R| is checked first."""
    mdp = StructuredMDP(
        np.full((2, 2, 2), 0.5), np.eye(2)[None].repeat(2, 0), [[0, 1]], [0.5, 0.5], 0.99
    )
    huge = torch.tensor([1e307, 2e307, 1e307, 2e307], dtype=torch.float64)
    planner = make_planner(name, discount=1.0)
    with pytest.raises(ValueError, match=r"reward: .*rescale the reward"):
        planner.plan(mdp, huge, torch.ones(1), 5)  # 5 steps x 2e307 > 1.1e307
    with pytest.raises(ValueError, match=r"reward: .*rescale the reward"):
        make_planner(name, discount=0.99).plan_stationary(mdp, huge / 10, torch.ones(1))
    # the bound counts the unary bonus of edges to single-action states, and says so
    single = StructuredMDP(
        np.full((2, 2, 2), 0.5),
        np.eye(2)[None].repeat(2, 0),
        [[0, 1]],
        [0.5, 0.5],
        0.99,
        action_mask=[[True, True], [True, False]],
    )
    if name != "greedy":  # (greedy ignores the edges)
        with pytest.raises(ValueError, match=r"edge_weights \(to single-action states\): "):
            planner.plan(single, torch.zeros(3), torch.tensor([1e307], dtype=torch.float64), 5)
    # inside the bound the plan is the plan of the rescaled problem (all terms scale exactly)
    big = huge / 16
    got = planner.plan(mdp, big, torch.zeros(1), 3).policy
    want = planner.plan(mdp, big / 2.0**1000, torch.zeros(1), 3).policy
    assert torch.equal(got, want)


def test_planners_take_dense_and_state_rewards(rng):
    """An (S, A) table (invalid actions' entries ignored, here -inf) or an (S,) state reward
    plans exactly like the same reward per pair."""
    tiny = Tiny(rng, S=6, A=3, mask=random_mask(rng, 6, 3), horizon=4)
    w = torch.as_tensor(rng.random(len(tiny.edges)))
    state_r = rng.normal(size=6)
    per_pair_state_r = torch.as_tensor(state_r[tiny.mdp.pair_state.numpy()])
    for name in ("alpha_expansion", "greedy", "icm", "exact"):
        p = make_planner(name)
        want = p.plan(tiny.mdp, tiny.reward, w)
        got = p.plan(tiny.mdp, tiny.R, w)
        assert torch.equal(got.policy, want.policy) and torch.equal(got.values, want.values)
        want = p.plan(tiny.mdp, per_pair_state_r, w)
        assert torch.equal(p.plan(tiny.mdp, state_r, w).policy, want.policy)
