"""Hypothesis fuzzing of the planners' public surface (issue 10): every planner of
:data:`salnet.planning.PLANNERS`, built with arbitrary options and given arbitrary rewards, edge
weights, horizons and discounts, either plans or raises a ValueError / TypeError with a message,
never another exception from deep inside numpy, torch or the min-cut code."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from salnet.envs import gridworld as gw
from salnet.planning import PLANNERS, make_planner

MDP = gw.make_gridworld_mdp(gw.random_layout(4, 5, np.random.default_rng(0)))
REWARD, WEIGHTS = torch.zeros(MDP.num_pairs), torch.ones(MDP.num_edges)
OPTIONS = ["backend", "max_cycles", "max_iters", "max_labellings", "discount", "bogus"]

anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.floats(), max_size=3),
    st.builds(lambda n: np.full(n, np.nan), st.integers(0, 30)),
    st.builds(torch.ones, st.integers(0, 30)),
    st.just(np.zeros(MDP.num_pairs)),
    st.just(np.zeros(MDP.num_edges)),
    st.just(-np.ones(MDP.num_edges)),
    st.just(np.full(MDP.num_pairs, 1e300)),
)


def _call(name, key, option, where, value):
    if where == "options":
        make_planner(name, **{key: option}).plan(MDP, REWARD, WEIGHTS, 3)
    elif where == "reward":
        make_planner(name).plan(MDP, value, WEIGHTS, 3)
    elif where == "edge_weights":
        make_planner(name).plan(MDP, REWARD, value, 3)
    elif where == "horizon":
        make_planner(name).plan(MDP, REWARD, WEIGHTS, value)
    else:
        make_planner(name, discount=0.9).plan_stationary(MDP, REWARD, value)


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    name=st.sampled_from(sorted(PLANNERS)),
    key=st.sampled_from(OPTIONS),
    option=anything,
    where=st.sampled_from(["options", "reward", "edge_weights", "horizon", "stationary"]),
    value=anything,
)
def test_planners_raise_only_value_or_type_errors(name, key, option, where, value):
    try:
        _call(name, key, option, where, value)
    except (ValueError, TypeError) as exc:
        assert str(exc)


@pytest.mark.parametrize(
    "name", sorted(n for n in PLANNERS if not getattr(PLANNERS[n], "needs_noise_model", False))
)
def test_valid_inputs_plan(name):
    """The fuzzed problem itself is valid: every planner plans it (the exact planner, which
    refuses graphs this large, without edge weights)."""
    res = make_planner(name).plan(MDP, REWARD, WEIGHTS * (name != "exact"), 3)
    assert res.policy.shape == (3, MDP.num_states)
