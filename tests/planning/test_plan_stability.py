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
