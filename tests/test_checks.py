"""One rule per scalar setting (issue 8): the model, planning, evaluation and learning layers
refuse a bad count or discount through :mod:`salnet.checks`, with the same message."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from salnet.checks import check_positive_int
from salnet.envs import gridworld as gw
from salnet.evaluation import exact_expected_return, simulate
from salnet.learning import lbfgs, options
from salnet.model.likelihood import PolicyNeighbourhood
from salnet.planning.mrf import PottsGraph, icm


@pytest.mark.parametrize(
    "value, ok",
    [
        (1, True),
        (np.int64(4), True),
        (3.0, True),
        (0, False),
        (-2, False),
        (True, False),
        (2.5, False),
        (float("nan"), False),
        ("3", False),
    ],
)
def test_check_positive_int(value, ok):
    if ok:
        assert check_positive_int("n", value) == int(value)
    else:
        with pytest.raises(ValueError, match=r"^n: expected an integer >= 1, got "):
            check_positive_int("n", value)


def test_checks_live_in_one_module_and_options_re_export_none():
    import salnet.checks

    for name in ("check_choice", "check_fixed_reward", "check_flag", "check_l2"):
        assert callable(getattr(salnet.checks, name))
    assert not [n for n in options.__all__ if n.startswith("check_")]  # no re-exports
    defined_here = [
        n
        for n in dir(options)
        if getattr(getattr(options, n), "__module__", "") == options.__name__
    ]
    assert not [n for n in defined_here if n.startswith("check_")]


def _small():
    layout = gw.random_layout(4, 5, np.random.default_rng(0))
    mdp = gw.make_gridworld_mdp(layout)
    return mdp, gw.expert_policy(layout)


@pytest.mark.parametrize("bad", [0, True, 1.5])
def test_every_layer_refuses_a_bad_count_the_same_way(bad):
    mdp, expert = _small()
    msg = r": expected an integer >= 1, got "
    calls = {
        "num_trials": lambda: simulate(
            mdp,
            expert[None],
            mdp.features[:, 0],
            num_trials=bad,
            generator=torch.Generator().manual_seed(0),
        ),
        "max_cycles": lambda: PottsGraph(2, [(0, 1)], [1.0]).alpha_expansion(
            np.zeros((2, 2)), max_cycles=bad
        ),
        "max_iters": lambda: icm(np.zeros((2, 2)), [(0, 1)], [1.0], max_iters=bad),
        "num_samples": lambda: PolicyNeighbourhood(
            mdp, expert, policy_set="sampled", num_samples=bad
        ),
        "max_iter": lambda: lbfgs.fit_arrays(
            lambda x: (float(x @ x), 2 * x), np.ones(2), max_iter=bad
        ),
    }
    for name, call in calls.items():
        with pytest.raises(ValueError, match=name + msg):
            call()


@pytest.mark.parametrize("bad", [-0.1, 1.5, True, float("nan")])
def test_discount_refused_the_same_way(bad):
    mdp, expert = _small()
    with pytest.raises(ValueError, match=r"discount: expected a number in \[0, 1\], got "):
        exact_expected_return(mdp, expert[None], mdp.features[:, 0], discount=bad)
    with pytest.raises(ValueError, match=r"discount: expected a number in \[0, 1\), got "):
        gw.optimal_q(np.ones((2, 1, 2)) / 2, np.zeros((2, 1)), bad)
