"""salnet.experiments.stats against hand-solved values and brute-force enumeration."""

from itertools import product
from math import comb

import numpy as np
import pytest

from salnet.experiments.stats import (
    mcnemar_exact,
    paired_difference,
    significantly_below,
    standard_error,
    wilson_interval,
)


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.23659, 0.76341), abs=1e-4)
    lo, hi = wilson_interval(100, 100)
    assert hi == 1.0 and lo == pytest.approx(0.96301, abs=1e-4)
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(3, 2)


@pytest.mark.parametrize("b,c", [(0, 0), (3, 0), (2, 5), (7, 7), (1, 12)])
def test_mcnemar_exact_matches_enumerated_binomial(b, c):
    # two-sided exact test: the probability, under Binomial(n, 1/2), of every outcome no more
    # likely than the one observed (enumerated over all 2^n discordant-pair sign patterns).
    n = b + c
    if n == 0:
        assert mcnemar_exact(b, c) == 1.0
        return
    prob = {k: comb(n, k) / 2**n for k in range(n + 1)}
    counts = [sum(bits) for bits in product((0, 1), repeat=n)]
    p = sum(1 for k in counts if prob[k] <= prob[b] * (1 + 1e-9)) / 2**n
    assert mcnemar_exact(b, c) == pytest.approx(p, rel=1e-9)
    with pytest.raises(ValueError, match="counts >= 0"):
        mcnemar_exact(-1, c)


def test_paired_difference_and_standard_error_by_hand():
    mean, se = paired_difference([3.0, 5.0, 4.0], [1.0, 4.0, 2.0])  # d = 2, 1, 2
    assert mean == pytest.approx(5 / 3)
    assert se == pytest.approx(np.sqrt(((1 / 3) ** 2 * 2 + (2 / 3) ** 2) / 2 / 3))
    assert np.isnan(standard_error([1.0]))
    assert paired_difference([1.0], [0.5]) == (0.5, pytest.approx(float("nan"), nan_ok=True))
    with pytest.raises(ValueError, match="equal, non-empty"):
        paired_difference([1.0, 2.0], [1.0])


def test_significantly_below_by_hand_and_on_a_single_draw():
    # d = -1, -3, -2: mean -2, s.e. sqrt(1/3) = 0.577; 2 s.e. = 1.155 < 2: below
    assert significantly_below(*paired_difference([0.0, 0.0, 0.0], [1.0, 3.0, 2.0]))
    # d = -1, 1, -3: mean -1, s.e. 1.155; 2 s.e. = 2.31 > 1: not below
    assert not significantly_below(*paired_difference([0.0, 0.0, 0.0], [1.0, -1.0, 3.0]))
    # one draw (the deterministic clean task): nan s.e. counts as 0, never a silent pass
    assert significantly_below(*paired_difference([0.9], [1.0]))
    assert not significantly_below(*paired_difference([1.0], [1.0]))
    assert not significantly_below(-1e-12, float("nan"))  # within atol
    assert not significantly_below(-1.0, 0.6) and significantly_below(-1.0, 0.6, sigmas=1.0)
    with pytest.raises(ValueError, match="diff is nan"):
        significantly_below(float("nan"), 0.1)
    with pytest.raises(ValueError, match="sigmas >= 0"):
        significantly_below(-1.0, 0.1, sigmas=-1.0)


def test_user_defaults_counts_a_losing_single_draw_cell():
    from salnet.experiments.studies.user_defaults import REFERENCE, ROWS, summarise

    rows = {r: [1.0] for r in ROWS}
    other = next(r for r in ROWS if r not in (REFERENCE, "MaxEnt"))
    rows[other] = [0.5]  # p = 0: one clean draw, below the reference by 0.5
    summ = summarise({"toy": {"returns": {"0.0": rows}}})
    assert summ["failing"][other] == ["toy p=0.0"]
    assert all(not summ["failing"][r] for r in ROWS if r != other)
