"""Algorithm 2 is stable to round-off in the learned weights (issue 10, point 3).

Fig. 2 protocol (``salnet.experiments.gridworld.evaluate_gridworld``: noisy test maps, Algorithm 2
with alpha-expansion, H = 50, gamma = 1) with the weights ``python train.py`` learns
(theta = (1, -16.071301566141408), lambda = 0.8994620854229426). Before the fix, the 2-ulp change
theta2 = -16.0713015661412 moved the exact expected return of draw 8 of test1 at 20 % noise from
10.96 to 0.24 (ulp-level ties between actions broken by round-off, then a different local optimum
of alpha-expansion, propagated backwards through the horizon). The expected returns are the exact
ones (``exact_expected_return``), so no Monte Carlo noise enters the comparison.
"""

from __future__ import annotations

import pytest

from salnet.experiments.gridworld import evaluate_gridworld

THETA2 = -16.071301566141408  # learned by `python train.py` (method=sal, l2=1e-2, theta1 = 1)
LAMBDA = 0.8994620854229426
VARIANTS = [
    -16.0713015661412,  # the 2-ulp neighbour of issue 10
    THETA2 * (1 + 1e-12),
    THETA2 * (1 - 1e-12),
]


def exact_returns(theta2: float, lam: float, maps, levels) -> list[float]:
    out = evaluate_gridworld(
        ((1.0, theta2), (lam,)),
        maps=maps,
        noise_levels=levels,
        noise_draws=10,
        num_trials=10,
        progress=False,
    )
    return [r["exact"] for r in out.records]


def assert_stable(maps, levels, *, perturb_lambda: bool) -> None:
    ref = exact_returns(THETA2, LAMBDA, maps, levels)
    for theta2 in VARIANTS:
        got = exact_returns(theta2, LAMBDA, maps, levels)
        assert got == pytest.approx(ref, abs=1e-6, rel=0), theta2
    for lam in (LAMBDA * (1 + 1e-12), LAMBDA * (1 - 1e-12)) if perturb_lambda else ():
        got = exact_returns(THETA2, lam, maps, levels)
        assert got == pytest.approx(ref, abs=1e-6, rel=0), lam


def test_fig2_plan_is_stable_to_weight_round_off_at_the_reported_case():
    """test1 at 20 % noise: the level where issue 10 measured 27.47 vs 28.55."""
    assert_stable(("test1",), (0.2,), perturb_lambda=False)


@pytest.mark.slow
def test_fig2_plan_is_stable_to_weight_round_off_on_the_whole_protocol():
    assert_stable(
        ("test1", "test2"), tuple(round(0.1 * k, 1) for k in range(11)), perturb_lambda=True
    )


def _gridworld_mrf_steps(n: int, seed: int, horizon: int):
    """The (A2.2) problems Algorithm 2 solves on a random n x n Fig. 2 gridworld with the
    learned weights: (scores, edges, weights, init) of every alpha-expansion call."""
    import numpy as np
    import torch

    from salnet.envs import gridworld as gw
    from salnet.planning import planners

    layout = gw.random_layout(n, n, np.random.default_rng(seed))
    mdp = gw.make_gridworld_mdp(layout, discount=0.95)
    reward = mdp.features @ torch.tensor([1.0, THETA2], dtype=torch.float64)
    weights = torch.full((mdp.num_edges,), LAMBDA, dtype=torch.float64)
    calls = []
    planner = planners.AlphaExpansionPlanner(discount=1.0)
    solve = planner._solve

    def record(scores, edges, w, init):
        calls.append((scores.copy(), edges.copy(), w.copy(), init.copy()))
        return solve(scores, edges, w, init)

    planner._solve = record
    plan = planner.plan(mdp, reward, weights, horizon)
    return calls, plan


def test_exact_tie_plateaus_converge_without_cycling(caplog):
    """Issue 18: on this 12x12 gridworld (plateaus of exactly tied actions) the expansion
    without the old per-cut charge (tie_rtol = 0) cycled between two labellings with 1.6e-15
    flow-value gains until max_cycles. Moves are now accepted for an exactly positive gain
    only: with and without the tie tolerance the run converges, to the labelling energy the
    charged run reached."""
    import logging

    from salnet.planning.mrf import alpha_expansion, potts_energy

    calls, _ = _gridworld_mrf_steps(12, 1, 2)
    assert calls
    for scores, edges, w, init in calls:
        energies = []
        for tie_rtol in (0.0, 1e-11):
            with caplog.at_level(logging.INFO, logger="salnet.planning.mrf"):
                caplog.clear()
                y = alpha_expansion(scores, edges, w, init=init, tie_rtol=tie_rtol, max_cycles=20)
            assert "max_cycles" not in caplog.text
            energies.append(potts_energy(scores, edges, w, y))
        assert energies[0] == pytest.approx(energies[1], rel=1e-12)


def test_tie_heavy_plan_is_deterministic_under_ulp_noise_of_the_weights():
    """A 30x30 Fig. 2-type gridworld, H = 5: the plan is the same when lambda moves by 1e-12
    relative or theta2 by 2 ulps (the tie rule decides, not round-off)."""
    import numpy as np
    import torch

    from salnet.envs import gridworld as gw
    from salnet.planning.planners import AlphaExpansionPlanner

    layout = gw.random_layout(30, 30, np.random.default_rng(0))
    mdp = gw.make_gridworld_mdp(layout, discount=0.95)

    def plan(theta2, lam):
        reward = mdp.features @ torch.tensor([1.0, theta2], dtype=torch.float64)
        weights = torch.full((mdp.num_edges,), lam, dtype=torch.float64)
        return AlphaExpansionPlanner(discount=1.0).plan(mdp, reward, weights, 5).policy

    ref = plan(THETA2, LAMBDA)
    for theta2, lam in [
        (-16.0713015661412, LAMBDA),
        (THETA2, LAMBDA * (1 + 1e-12)),
        (THETA2, LAMBDA * (1 - 1e-12)),
    ]:
        assert torch.equal(plan(theta2, lam), ref)
