"""The planner-in-the-loop neighbourhood and training consistency, against brute force.

Ground truth re-solves every policy's occupancy from scratch (tests/tabular.py::brute_score).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from scipy.special import logsumexp
from tabular import brute_score, random_tabular

import salnet
from salnet import StructuredMDP
from salnet.api import PlannerInTheLoop
from salnet.learning import Demonstration
from salnet.learning.planned import PlannedNeighbourhood, learn_planned, training_consistency
from salnet.model.likelihood import PolicyNeighbourhood


def _tiny(rng, S=5, A=3, horizon=None, gamma=0.9):
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma, horizon=horizon)
    return mdp, (T, phi, edges, mu0, gamma, horizon)


def _brute(dense, theta, lam, pi):
    T, phi, edges, mu0, gamma, horizon = dense
    return brute_score(T, phi, edges, mu0, gamma, theta, lam, np.asarray(pi), horizon=horizon)


@pytest.mark.parametrize("horizon", [None, 3])
@pytest.mark.parametrize("with_base", [True, False])
def test_added_policies_are_scored_exactly_and_the_likelihood_is_brute_force(
    rng, horizon, with_base
):
    mdp, dense = _tiny(rng, horizon=horizon)
    S, A = mdp.num_states, mdp.num_actions
    expert = rng.integers(0, A, size=S)
    base = PolicyNeighbourhood(mdp, expert, "one_state") if with_base else None
    hood = PlannedNeighbourhood(mdp, expert, base)
    extra = [rng.integers(0, A, size=S) for _ in range(4)]
    added = [p for p in extra if hood.add(p)]
    assert added and not hood.add(added[0]) and not hood.add(expert)
    theta, lam = rng.normal(size=2), 0.7
    reward = mdp.features @ torch.as_tensor(theta)
    w = torch.full((mdp.num_edges,), lam, dtype=torch.float64)
    dev = hood.deviation_scores(reward, w).numpy()
    e_score = _brute(dense, theta, lam, expert)
    k = len(added)
    np.testing.assert_allclose(
        dev[len(dev) - k :], [_brute(dense, theta, lam, p) - e_score for p in added], atol=1e-9
    )
    # Z = expert + one-state deviations (if any) + added, enumerated and re-solved
    Z = [expert]
    if with_base:
        for s in range(S):
            for a in range(A):
                if a != expert[s]:
                    p = expert.copy()
                    p[s] = a
                    Z.append(p)
    Z += added
    scores = np.array([_brute(dense, theta, lam, p) for p in Z])
    expected = e_score - logsumexp(scores)
    assert float(hood(reward, w)) == pytest.approx(expected, abs=1e-9)
    assert hood.num_deviations == len(Z) - 1


def test_one_state_policies_count_as_already_in_z(rng):
    mdp, _ = _tiny(rng)
    expert = np.zeros(mdp.num_states, dtype=np.int64)
    one = expert.copy()
    one[2] = 1
    with_base = PlannedNeighbourhood(mdp, expert, PolicyNeighbourhood(mdp, expert, "one_state"))
    assert with_base.contains(one) and not with_base.add(one)
    alone = PlannedNeighbourhood(mdp, expert)
    assert not alone.contains(one) and alone.add(one)


def test_gradcheck(rng):
    mdp, _ = _tiny(rng, S=4, A=2)
    expert = rng.integers(0, 2, size=4)
    hood = PlannedNeighbourhood(mdp, expert, PolicyNeighbourhood(mdp, expert, "one_state"))
    hood.add(1 - expert)
    hood.add(np.array([expert[0], 1 - expert[1], 1 - expert[2], expert[3]]))
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs), dtype=torch.float64).requires_grad_()
    w = torch.as_tensor(rng.uniform(0, 1, size=mdp.num_edges)).requires_grad_()
    assert torch.autograd.gradcheck(lambda r, w: hood(r, w), (r, w))


def _optimal(T, R, gamma):
    V = np.zeros(T.shape[0])
    for _ in range(2000):
        V = (R + gamma * T @ V).max(1)
    return (R + gamma * T @ V).argmax(1)


def _misspecified(rng, S=7, A=3):
    """An expert optimal for a reward with a third feature the model does not see, so the
    learned model's plan is not the expert."""
    T, phi, edges, mu0 = random_tabular(rng, S, A, 3)
    mdp = StructuredMDP(T, phi[..., :2], edges, mu0, 0.9)
    return mdp, _optimal(T, phi @ np.array([1.0, -0.5, 2.0]), 0.9)


@pytest.mark.parametrize("policy_set", ["one_state+planned", "planned"])
def test_learn_planned_loop(rng, policy_set):
    mdp, expert = _misspecified(rng)
    demo = Demonstration.full(mdp, expert)
    model = salnet.learn(mdp, demo, policy_set=policy_set, l2=0.1, check_separable=False)
    rep = model.planned
    assert rep["policy_set"] == policy_set and rep["stop_reason"] in ("expert", "in_z", "budget")
    assert 1 <= rep["added"] == len(rep["policies"][0]) <= rep["rounds"] <= 10
    for p in rep["policies"][0]:
        assert not np.array_equal(p, expert)
    # the reported gap is the exact score difference of the final model's plan and the expert
    from salnet.planning import make_planner, model_score

    r, w = model.reward_of(mdp).detach(), model.edge_weights_of(mdp).detach().clamp(min=0)
    own = mdp.with_initial(model.learning_start)  # the model's own mu0 (1 per choice state)
    assert torch.equal(model.learning_start, torch.ones(mdp.num_states, dtype=torch.float64))
    plan = make_planner("map").plan_stationary(own, r, w).policy
    gap = model_score(own, plan, r, w) - model_score(own, expert, r, w)
    assert rep["plan_minus_expert"] == pytest.approx(gap, abs=1e-9)
    planner = PlannerInTheLoop()
    direct = learn_planned(
        mdp, demo, planner=planner, policy_set=policy_set, l2=0.1, check_separable=False
    )
    assert torch.equal(direct.theta, model.theta)  # deterministic
    zero = learn_planned(
        mdp,
        demo,
        planner=planner,
        policy_set=policy_set,
        max_rounds=0,
        l2=0.1,
        check_separable=False,
    )
    one = salnet.learn(mdp, demo, policy_set="one_state", l2=0.1, check_separable=False)
    assert torch.equal(zero.theta, one.theta) and zero.planned["stop_reason"] == "budget"


def test_partial_demonstration_projects_plans_on_demonstrated_states(rng):
    mdp, expert = _misspecified(rng)
    demo = Demonstration.from_trajectories(mdp, [[(0, expert[0]), (2, expert[2]), (3, expert[3])]])
    model = salnet.learn(
        mdp,
        demo,
        policy_set="one_state+planned",
        l2=0.1,
        check_separable=False,
        learning_start="env",
    )
    off = np.setdiff1d(np.arange(mdp.num_states), demo.states)
    assert model.planned["added"] >= 1
    for p in model.planned["policies"][0]:
        np.testing.assert_array_equal(np.asarray(p)[off], demo.policy[off])


def test_learn_planned_validates(rng):
    mdp, _ = _tiny(rng)
    demo = Demonstration.full(mdp, np.zeros(mdp.num_states, dtype=np.int64))
    with pytest.raises(ValueError, match="policy_set"):
        learn_planned(mdp, demo, policy_set="sampled+planned")
    with pytest.raises(ValueError, match="max_rounds"):
        learn_planned(mdp, demo, max_rounds=-1)
    with pytest.raises(ValueError, match=r"planner: policy_set='one_state\+planned' plans"):
        learn_planned(mdp, demo)  # learning imports no planner: the caller gives one
    with pytest.raises(TypeError, match="planner: expected a LoopPlanner"):
        learn_planned(mdp, demo, planner=salnet.make_planner("map"))


def test_learning_takes_its_planner_from_the_caller(rng):
    """salnet.learning.learn plans with the planner it is given (refused when missing or unused);
    salnet.learn (salnet.api) supplies the default MAP planner: the same model."""
    mdp, expert = _misspecified(rng)
    demo = Demonstration.full(mdp, expert)
    with pytest.raises(ValueError, match="needs a planner"):
        salnet.learning.learn(mdp, demo, policy_set="planned")
    with pytest.raises(ValueError, match="planner: used by the planned policy sets only"):
        salnet.learning.learn(mdp, demo, planner=PlannerInTheLoop())
    given = salnet.learning.learn(
        mdp, demo, policy_set="planned", l2=0.1, planner=PlannerInTheLoop(max_iters=200)
    )
    default = salnet.learn(
        mdp, demo, neighbourhood=salnet.NeighbourhoodOptions(policy_set="planned"), l2=0.1
    )
    assert torch.equal(given.theta, default.theta) and torch.equal(given.lam, default.lam)
    assert given.planned["rounds"] == default.planned["rounds"]


def test_training_consistency_hand_checked(rng):
    mdp, _ = _tiny(rng, S=5)
    expert = np.array([0, 1, 2, 0, 1])
    demo = Demonstration.from_trajectories(mdp, [[(0, 0), (1, 1), (3, 0)]])
    plan = expert.copy()
    plan[1] = 2  # wrong on one of three demonstrated states
    plan[4] = 0  # undemonstrated: ignored
    assert training_consistency(plan, demo) == pytest.approx(2 / 3)
    assert training_consistency(torch.as_tensor(np.stack([plan, expert])), demo) == pytest.approx(
        2 / 3
    )
    assert training_consistency(expert, Demonstration.full(mdp, expert)) == 1.0
    with pytest.raises(ValueError, match="plan_policy"):
        training_consistency(np.zeros(4, dtype=int), demo)


def test_the_loop_passes_its_previous_plan_as_init(rng):
    """The planned loop gives a planner whose plan_policy takes ``init`` the previous round's
    plan (the warm start of MAPPlanner(starts=("init",))); planners without it are called as
    before; the warm-started loop's added policies are the plans it was given."""
    from salnet.planning import MAPPlanner

    mdp, expert = _misspecified(rng)
    demo = Demonstration.full(mdp, expert)
    calls = []

    class Recording(PlannerInTheLoop):
        def plan_policy(self, mdp, reward, edge_weights, init=None):
            plan = super().plan_policy(mdp, reward, edge_weights, init=init)
            calls.append((None if init is None else np.array(init), plan))
            return plan

    kw = {"policy_set": "one_state+planned", "l2": 0.1, "check_separable": False}
    model = learn_planned(mdp, demo, planner=Recording(MAPPlanner(starts=("init",))), **kw)
    assert len(calls) >= 2 and calls[0][0] is None
    for (_, before), (init, _) in itertools.pairwise(calls):
        np.testing.assert_array_equal(init, before)
    assert model.planned["rounds"] + (model.planned["stop_reason"] == "budget") == len(calls)
    assert [list(p) for p in model.planned["policies"][0]] == [
        list(plan) for _, plan in calls[: model.planned["added"]]
    ]


def test_loop_planner_options_build_the_default_loop_planner(rng, monkeypatch):
    """salnet.learn(loop_planner={...}) learns with PlannerInTheLoop(**options) (the same model
    as that planner given explicitly); refused with a planner or a fixed policy set."""
    mdp, expert = _misspecified(rng)
    demo = Demonstration.full(mdp, expert)
    options = {"ascent": "batched", "starts": ["init"], "max_iters": 50}
    given = salnet.learn(
        mdp, demo, policy_set="one_state+planned", l2=0.1, planner=PlannerInTheLoop(**options)
    )
    built = salnet.learn(mdp, demo, policy_set="one_state+planned", l2=0.1, loop_planner=options)
    assert torch.equal(given.theta, built.theta) and torch.equal(given.lam, built.lam)
    assert given.planned["rounds"] == built.planned["rounds"]
    seen: list[dict] = []
    real = salnet.api.default_loop_planner

    def spy(**kwargs):
        seen.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(salnet.api, "default_loop_planner", spy)
    salnet.learn(mdp, demo, policy_set="planned", l2=0.1, loop_planner=options, max_iter=5)
    salnet.learn(mdp, demo, policy_set="planned", l2=0.1, max_iter=5)
    assert seen == [options, {}]
    with pytest.raises(ValueError, match="loop_planner: .* give them to your planner"):
        salnet.learn(
            mdp, demo, policy_set="planned", planner=PlannerInTheLoop(), loop_planner=options
        )
    with pytest.raises(ValueError, match="loop_planner: .* planned policy sets only"):
        salnet.learn(mdp, demo, loop_planner=options)
