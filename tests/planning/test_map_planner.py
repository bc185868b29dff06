"""Tests of the model-consistent MAP planner against brute-force enumeration of policies.

Ground truth: :func:`tests.tabular.brute_score` re-solves the occupancy of every deterministic
policy of a tiny dense MDP from scratch (numpy), independent of the planner's pair layout.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tabular import all_policies, brute_score, random_tabular

from salnet.model.mdp import StructuredMDP
from salnet.planning import (
    PLANNERS,
    AlphaExpansionPlanner,
    MAPPlanner,
    RescaledAlphaExpansionPlanner,
    make_planner,
    model_score,
    per_step_edge_weights,
)


def _case(rng, S=5, A=3, horizon=None, lam_scale=2.0, gamma=0.9):
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma, horizon=horizon)
    theta = rng.normal(size=2)
    lam = abs(rng.normal()) * lam_scale
    reward = mdp.features @ torch.as_tensor(theta)
    w = torch.full((mdp.num_edges,), lam, dtype=torch.float64)
    brute = lambda pi: brute_score(T, phi, edges, mu0, gamma, theta, lam, pi, horizon=horizon)
    return mdp, reward, w, brute


def _plan(planner, mdp, reward, w, horizon):
    if horizon is None:
        res = planner.plan_stationary(mdp, reward, w)
        return res, res.policy.numpy()
    res = planner.plan(mdp, reward, w)
    return res, res.policy[0].numpy()


@pytest.mark.parametrize("horizon", [None, 4])
def test_map_equals_brute_force_maximum_in_most_cases(rng, horizon):
    n, hits = 25, 0
    for _ in range(n):
        mdp, reward, w, brute = _case(rng, horizon=horizon)
        res, pi = _plan(make_planner("map"), mdp, reward, w, horizon)
        scores = {tuple(p): brute(p) for p in all_policies(mdp.num_states, mdp.num_actions)}
        best = max(scores.values())
        assert res.score == pytest.approx(brute(pi), abs=1e-9)  # reported score is exact
        assert res.score <= best + 1e-9
        # never below the lambda = 0 optimum (the best policy for the return alone, the
        # "expert" of this reward) nor below the greedy start
        expert = max(scores, key=lambda p: scores[p] - _structure(mdp, w, p))
        assert res.score >= brute(np.array(expert)) - 1e-9
        assert res.score >= res.start_scores["greedy"] - 1e-12
        assert res.score >= res.replaced_score - 1e-12
        if horizon is not None:
            assert torch.equal(res.policy, res.policy[:1].expand_as(res.policy))
        hits += res.score >= best - 1e-9
    assert hits >= 0.8 * n, f"MAP reached the brute-force maximum in only {hits} of {n} cases"


def _structure(mdp, w, policy) -> float:
    e = mdp.edges.numpy()
    p = np.asarray(policy)
    return float(w.numpy()[p[e[:, 0]] == p[e[:, 1]]].sum())


def test_map_with_zero_edge_weights_is_the_optimal_policy(rng):
    for _ in range(5):
        mdp, reward, w, brute = _case(rng, lam_scale=0.0)
        res = make_planner("map").plan_stationary(mdp, reward, w)
        best = max(brute(p) for p in all_policies(mdp.num_states, mdp.num_actions))
        assert res.score == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize("start", ["greedy", "algorithm2", "reward"])
def test_score_is_monotone_in_the_number_of_steps(rng, start):
    mdp, reward, w, brute = _case(rng, S=6, lam_scale=4.0)
    previous = -np.inf
    for k in range(1, 8):
        res = MAPPlanner(starts=[start], max_iters=k).plan_stationary(mdp, reward, w)
        pi = res.policy.numpy()
        assert res.score == pytest.approx(brute(pi), abs=1e-9)
        assert res.score >= previous - 1e-12
        assert res.score >= res.start_scores[start] - 1e-12
        previous = res.score


def test_deterministic_and_model_score_matches_brute_force(rng):
    mdp, reward, w, brute = _case(rng, S=6, horizon=5, lam_scale=3.0)
    a = make_planner("map").plan(mdp, reward, w)
    b = make_planner("map").plan(mdp, reward, w)
    assert torch.equal(a.policy, b.policy) and a.score == b.score
    for p in all_policies(6, 3)[::37]:
        assert model_score(mdp, p, reward, w) == pytest.approx(brute(p), abs=1e-9)


def test_finite_horizon_values_and_energies(rng):
    mdp, reward, w, _ = _case(rng, horizon=3)
    res = make_planner("map").plan(mdp, reward, w)
    pi = res.policy[0]
    assert res.values.shape == (4, mdp.num_states) and res.energies.shape == (3,)
    assert float(mdp.initial @ res.values[0]) + _structure(mdp, w, pi.numpy()) == pytest.approx(
        res.score, abs=1e-9
    )


def test_registered_and_validates(rng):
    assert PLANNERS["map"] is MAPPlanner
    mdp, reward, w, _ = _case(rng)
    with pytest.raises(ValueError, match="starts"):
        MAPPlanner(starts=["expert"])
    with pytest.raises(ValueError, match="max_iters"):
        MAPPlanner(max_iters=0)
    with pytest.raises(ValueError, match="edge_weights"):
        make_planner("map").plan_stationary(mdp, reward, -w)
    with pytest.raises(ValueError, match="gamma < 1"):
        make_planner("map", discount=1.0).plan_stationary(mdp, reward, w)
    with pytest.raises(ValueError, match="horizon"):
        make_planner("map").plan(mdp, reward, w)


# --------------------------------------------------------------------------- per-step lambda
@pytest.mark.parametrize("horizon", [None, 4])
def test_per_step_edge_weights_divide_by_endpoint_occupancy(rng, horizon):
    T, phi, edges, mu0 = random_tabular(rng, 6, 3, 2)
    mdp = StructuredMDP(T, phi, edges, mu0 * 6, 0.9, horizon=horizon, initial_scale=6.0)
    w = torch.as_tensor(rng.uniform(0.1, 2.0, size=mdp.num_edges))
    pi = rng.integers(0, 3, size=6)
    P = T[np.arange(6), pi]
    if horizon is None:
        d = np.linalg.solve(np.eye(6) - 0.9 * P.T, mu0 * 6)
    else:
        d = sum(0.9**t * np.linalg.matrix_power(P.T, t) @ (mu0 * 6) for t in range(horizon))
    expected = w.numpy() / np.maximum(np.maximum(d[edges[:, 0]], d[edges[:, 1]]), 1e-3 * d.mean())
    got = per_step_edge_weights(mdp, w, pi, min_occupancy=1e-3)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-12)
    default = w.numpy() / np.maximum(np.maximum(d[edges[:, 0]], d[edges[:, 1]]), d.mean())
    np.testing.assert_allclose(per_step_edge_weights(mdp, w, pi).numpy(), default, rtol=1e-12)
    # a high floor binds everywhere
    floor = per_step_edge_weights(mdp, w, pi, min_occupancy=1e3)
    np.testing.assert_allclose(floor.numpy(), w.numpy() / (1e3 * d.mean()), rtol=1e-12)
    with pytest.raises(ValueError, match="min_occupancy"):
        per_step_edge_weights(mdp, w, pi, min_occupancy=0.0)


def test_rescaled_planner_is_algorithm2_on_the_rescaled_weights(rng):
    mdp, reward, w, _ = _case(rng, S=6, lam_scale=3.0)
    planner = make_planner("alpha_expansion_rescaled", discount=1.0)
    assert isinstance(planner, RescaledAlphaExpansionPlanner)
    greedy = make_planner("greedy").plan_stationary(mdp, reward, w).policy
    w_step = per_step_edge_weights(mdp, w, greedy)
    a = planner.plan(mdp, reward, w, 5)
    b = AlphaExpansionPlanner(discount=1.0).plan(mdp, reward, w_step, 5)
    assert torch.equal(a.policy, b.policy) and torch.allclose(a.values, b.values)


# --------------------------------------------------------------------------- fast ascent
def _grid_case(rng, n=5, scale=1.0):
    """A small random slip gridworld with a random reward and uniform structure weights."""
    from salnet.envs import gridworld as gw

    layout = gw.random_layout(n, n + 1, rng)
    mdp = gw.make_gridworld_mdp(layout)
    reward = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    w = torch.full((mdp.num_edges,), scale * float(rng.uniform(0.2, 2.0)), dtype=torch.float64)
    return mdp, reward, w


@pytest.mark.parametrize("seed", range(6))
def test_path_ascent_equals_the_resolving_ascent(monkeypatch, seed):
    """The default ascent is the earlier one: with the rank-k rejections switched off every
    candidate is re-solved from a fresh factorisation, and the plans and scores agree."""
    import salnet.planning.map_planner as mp

    rng = np.random.default_rng(seed)
    for scale in (0.3, 1.0, 3.0):
        mdp, reward, w = _grid_case(rng, scale=scale)
        fast = MAPPlanner().plan_stationary(mdp, reward, w)
        with monkeypatch.context() as m:
            m.setattr(mp, "_PATH_WOODBURY_MAX", 0)
            ref = MAPPlanner().plan_stationary(mdp, reward, w)
        assert torch.equal(fast.policy, ref.policy)
        assert fast.iterations == ref.iterations
        assert fast.score == pytest.approx(ref.score, rel=1e-12, abs=1e-9)


def test_rank_k_return_change_matches_resolving(rng):
    """_Scorer.return_change (Woodbury on k changed states) against a dense re-solve."""
    import salnet.planning.map_planner as mp

    mdp, reward, w = _grid_case(rng, n=6)
    planner = MAPPlanner()
    prob, gamma = planner._setup(mdp, reward, w)
    scorer = mp._Scorer(mdp, prob, gamma, None)
    S = mdp.num_states
    pi = mdp.policy_pairs(torch.as_tensor(rng.integers(0, 4, size=S))).numpy()
    cur = scorer.evaluate(pi)
    T = prob.trans.toarray()
    for k in (1, 2, 5, 17):
        states = rng.choice(S, size=k, replace=False)
        pairs = prob.state_ptr[states] + rng.integers(0, 4, size=k)
        cols: dict[int, np.ndarray] = {}
        mp._Scorer.columns(cur, [int(s) for s in states], cols)
        Y = np.stack([cols[int(s)] for s in states], axis=1)
        change, _ = scorer.return_change(cur, pi, states, pairs, Y)
        new = pi.copy()
        new[states] = pairs
        v = np.linalg.solve(np.eye(S) - gamma * T[new], prob.reward[new])
        assert change == pytest.approx(scorer.mu0 @ v - cur.ret, rel=1e-10, abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_batched_ascent_guarantees(seed):
    """ascent='batched': the reported score is exact, never below a start, and no move of the
    path ascent's list (proposal, prefixes, single moves) raises the score at its result."""
    import salnet.planning.map_planner as mp

    rng = np.random.default_rng(100 + seed)
    mdp, reward, w = _grid_case(rng, n=6, scale=2.0)
    res = MAPPlanner(ascent="batched").plan_stationary(mdp, reward, w)
    assert res.converged
    assert res.score == pytest.approx(model_score(mdp, res.policy, reward, w), rel=1e-12, abs=1e-9)
    assert res.score >= max(res.start_scores.values()) - 1e-9
    planner = MAPPlanner()
    prob, gamma = planner._setup(mdp, reward, w)
    scorer = mp._Scorer(mdp, prob, gamma, None)
    pi = mdp.policy_pairs(res.policy).numpy()
    assert planner._step(scorer, scorer.evaluate(pi), pi) is None


def test_batched_equals_brute_force_maximum_in_most_cases(rng):
    n, hits = 25, 0
    for _ in range(n):
        mdp, reward, w, brute = _case(rng)
        res = MAPPlanner(ascent="batched").plan_stationary(mdp, reward, w)
        best = max(brute(p) for p in all_policies(mdp.num_states, mdp.num_actions))
        assert res.score == pytest.approx(brute(res.policy.numpy()), abs=1e-9)
        assert res.score >= res.start_scores["greedy"] - 1e-12
        hits += res.score >= best - 1e-9
    assert hits >= 0.8 * n


def test_ascent_validated():
    with pytest.raises(ValueError, match="ascent"):
        MAPPlanner(ascent="fast")


@pytest.mark.parametrize("max_iters", [1, 2, 200])
def test_shared_paths_of_later_starts_change_nothing(monkeypatch, rng, max_iters):
    """Reusing an earlier start's path (the memo) gives the plans, scores and step counts of
    ascending every start to the end."""
    import salnet.planning.map_planner as mp

    for _ in range(8):
        mdp, reward, w, _ = _case(rng, S=6, lam_scale=3.0)
        for ascent in mp.MAP_ASCENTS:
            planner = MAPPlanner(max_iters=max_iters, ascent=ascent)
            a = planner.plan_stationary(mdp, reward, w)
            with monkeypatch.context() as m:
                m.setattr(mp._Memo, "find", lambda self, pi: None)
                b = planner.plan_stationary(mdp, reward, w)
            assert torch.equal(a.policy, b.policy) and a.score == b.score
            assert (a.iterations, a.converged) == (b.iterations, b.converged)


@pytest.mark.parametrize("horizon", [None, pytest.param(30, marks=pytest.mark.slow)])
def test_plans_equal_the_earlier_implementation(horizon):
    """Regression set: plans of the map planner before issue 18 (commit 5ad0e2c, which re-solved
    every candidate with a pivoting LU), on the shipped 10x25 maps with fixed weights,
    discounted and H = 30; tests/planning/data/map_regression.json."""
    import json
    from pathlib import Path

    from salnet.envs import gridworld as gw

    cases = json.loads((Path(__file__).parent / "data" / "map_regression.json").read_text())
    mdps = {}
    for case in [c for c in cases if c["horizon"] == horizon]:
        if case["map"] not in mdps:
            mdps[case["map"]] = gw.make_gridworld_mdp(gw.load_shipped_map(case["map"]))
        mdp = mdps[case["map"]]
        reward = mdp.features @ torch.tensor(case["theta"], dtype=torch.float64)
        w = torch.full((mdp.num_edges,), case["lam"], dtype=torch.float64)
        planner = make_planner("map")
        if case["horizon"] is None:
            res = planner.plan_stationary(mdp, reward, w)
            policy = res.policy
        else:
            res = planner.plan(mdp, reward, w, case["horizon"])
            policy = res.policy[0]
        assert "".join(str(int(a)) for a in policy) == case["policy"], case
        assert res.score == pytest.approx(case["score"], rel=1e-12, abs=1e-9)


# --------------------------------------------------------------------------- the "init" start
@pytest.mark.parametrize("ascent", ["path", "batched"])
@pytest.mark.parametrize("horizon", [None, 4])
def test_init_start_against_brute_force(rng, ascent, horizon):
    """starts=("init",): the given policy is the start (its exact score is the start score and
    the result is never below it); the brute-force optimum as init is returned unchanged in
    score (no move raises it); without init the start is the greedy one."""
    for _ in range(10):
        mdp, reward, w, brute = _case(rng, S=5, horizon=horizon, lam_scale=3.0)
        scores = {tuple(p): brute(p) for p in all_policies(mdp.num_states, mdp.num_actions)}
        best = max(scores, key=scores.get)
        planner = MAPPlanner(starts=("init",), ascent=ascent)
        for init in (rng.integers(0, mdp.num_actions, mdp.num_states), np.array(best)):
            res, pi = _plan_init(planner, mdp, reward, w, horizon, init)
            assert res.start_scores["init"] == pytest.approx(brute(init), abs=1e-9)
            assert res.score == pytest.approx(brute(pi), abs=1e-9)
            assert res.score >= brute(init) - 1e-9
        assert res.score == pytest.approx(scores[best], abs=1e-9)
        plain, pi = _plan_init(planner, mdp, reward, w, horizon, None)
        greedy_planner = MAPPlanner(starts=("greedy",), ascent=ascent)
        greedy, gpi = _plan_init(greedy_planner, mdp, reward, w, horizon, None)
        np.testing.assert_array_equal(pi, gpi)
        assert plain.score == greedy.score and list(plain.start_scores) == ["init"]


def _plan_init(planner, mdp, reward, w, horizon, init):
    if horizon is None:
        res = planner.plan_stationary(mdp, reward, w, init=init)
        return res, res.policy.numpy()
    res = planner.plan(mdp, reward, w, init=init)
    return res, res.policy[0].numpy()


def test_init_is_ignored_by_the_default_starts(rng):
    mdp, reward, w, _ = _case(rng, S=6, lam_scale=3.0)
    init = rng.integers(0, mdp.num_actions, mdp.num_states)
    a = MAPPlanner().plan_stationary(mdp, reward, w)
    b = MAPPlanner().plan_stationary(mdp, reward, w, init=init)
    assert torch.equal(a.policy, b.policy) and a.score == b.score
    assert a.start_scores == b.start_scores
    with pytest.raises(ValueError, match="policy"):
        MAPPlanner(starts=("init",)).plan_stationary(mdp, reward, w, init=init[:-1])


def test_value_then_complete_is_evaluate(rng):
    """The split evaluation (score first, the rest only for an accepted candidate) gives the
    same floats as the single evaluation, bit for bit."""
    import salnet.planning.map_planner as mp

    mdp, reward, w = _grid_case(rng, n=6)
    prob, gamma = MAPPlanner()._setup(mdp, reward, w)
    scorer = mp._Scorer(mdp, prob, gamma, None)
    for _ in range(5):
        pi = mdp.policy_pairs(torch.as_tensor(rng.integers(0, 4, mdp.num_states))).numpy()
        ev = scorer.evaluate(pi)
        score, lu, v = scorer.value(pi)
        done = scorer.complete(pi, score, lu, v)
        assert score == ev.score and done.score == ev.score and done.ret == ev.ret
        for name in ("gain", "values", "q", "occupancy"):
            np.testing.assert_array_equal(getattr(done, name), getattr(ev, name))


def _old_evaluate(self, pi):
    """The discounted evaluation as written before the split (one function, every quantity)."""
    import scipy.sparse.linalg as spla

    import salnet.planning.map_planner as mp

    prob, g = self.prob, self.gamma
    lu = spla.splu((self._eye - g * prob.trans[pi]).tocsc(), **self._lu_options)
    v = lu.solve(prob.reward[pi])
    d = lu.solve(self.mu0, trans="T")
    q = prob.reward + g * (prob.trans @ v)
    gain = d[prob.pair_state] * (q - v[prob.pair_state])
    ret = float(self.mu0 @ v)
    return mp._Eval(ret + self.structure(pi), gain, v, q, d, lu, ret)


def _old_value(self, pi):
    ev = _old_evaluate(self, pi)
    return ev.score, ev.lu, ev.values


def _old_complete(self, pi, score, lu, v):
    return _old_evaluate(self, pi)  # a fresh full evaluation, as every candidate had


@pytest.mark.parametrize("ascent", ["path", "batched"])
def test_split_evaluation_and_single_start_evaluation_change_nothing(monkeypatch, ascent):
    """Random small grids: the ascents with every candidate fully evaluated and every start
    evaluated twice (the code before this change) return the same policies, scores, step
    counts and start scores."""
    import salnet.planning.map_planner as mp

    ascend = MAPPlanner._ascend
    rng = np.random.default_rng(7)
    for scale in (0.3, 1.0, 2.0, 3.0, 3.0, 5.0):
        mdp, reward, w = _grid_case(rng, n=5, scale=scale)
        fast = MAPPlanner(ascent=ascent).plan_stationary(mdp, reward, w)
        with monkeypatch.context() as m:
            m.setattr(mp._Scorer, "evaluate", _old_evaluate)
            m.setattr(mp._Scorer, "value", _old_value)
            m.setattr(mp._Scorer, "complete", _old_complete)
            m.setattr(
                MAPPlanner,
                "_ascend",
                lambda self, sc, pi, memo=None, start=None: ascend(self, sc, pi, memo),
            )
            ref = MAPPlanner(ascent=ascent).plan_stationary(mdp, reward, w)
        assert torch.equal(fast.policy, ref.policy)
        assert (fast.score, fast.iterations, fast.start_scores) == (
            ref.score,
            ref.iterations,
            ref.start_scores,
        )
