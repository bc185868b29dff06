"""Hypothesis fuzzing: bad input to StructuredMDP / Demonstration raises ValueError or TypeError
with a message, never a crash inside numpy / torch / scipy (issue 10)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from salnet import Demonstration, StructuredMDP

FUZZ = settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow], deadline=None)

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3),
    st.complex_numbers(max_magnitude=2),
)
arrays = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.int64, np.bool_, np.complex128, np.float32, np.uint8]),
    shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=4),
)
anything = st.one_of(
    scalars,
    arrays,
    st.lists(st.one_of(st.integers(-3, 5), st.lists(st.integers(-3, 5), max_size=3)), max_size=4),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    arrays.map(lambda a: torch.as_tensor(a) if a.dtype != np.uint8 else a),
)


def _expect_clean(fn) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. a complex array silently cast to real
        try:
            fn()
        except (ValueError, TypeError) as exc:
            assert str(exc).strip(), f"{type(exc).__name__} without a message"


def _valid(S=3, A=2):
    rng = np.random.default_rng(0)
    T = rng.random((S, A, S))
    T /= T.sum(-1, keepdims=True)
    return {
        "transitions": T,
        "features": rng.normal(size=(S, A, 2)),
        "edges": [[0, 1], [1, 2]],
        "initial": np.ones(S) / S,
        "discount": 0.9,
    }


FIELDS = [
    "transitions",
    "features",
    "edges",
    "initial",
    "discount",
    "edge_features",
    "action_mask",
    "horizon",
    "initial_scale",
]


@FUZZ
@given(field=st.sampled_from(FIELDS), value=anything)
def test_structured_mdp_one_bad_field(field, value):
    kwargs = _valid()
    kwargs[field] = value
    _expect_clean(lambda: StructuredMDP(**kwargs))


@FUZZ
@given(values=st.fixed_dictionaries({f: anything for f in FIELDS[:5]}))
def test_structured_mdp_all_fields_arbitrary(values):
    _expect_clean(lambda: StructuredMDP(**values))


@FUZZ
@given(
    field=st.sampled_from(
        [
            "pair_state",
            "pair_action",
            "transitions",
            "features",
            "edges",
            "initial",
            "discount",
            "num_states",
            "num_actions",
        ]
    ),
    value=anything,
)
def test_from_pairs_one_bad_field(field, value):
    kwargs = {
        "pair_state": [0, 0, 1],
        "pair_action": [0, 1, 0],
        "transitions": np.array([1, 0, 1]),
        "features": np.zeros((3, 1)),
        "edges": [[0, 1]],
        "initial": [0.5, 0.5],
        "discount": 0.5,
    }
    kwargs[field] = value
    _expect_clean(lambda: StructuredMDP.from_pairs(**kwargs))


@pytest.fixture(scope="module")
def mdp():
    return StructuredMDP(**_valid())


@FUZZ
@given(policy=anything)
def test_demonstration_full_fuzz(mdp, policy):
    _expect_clean(lambda: Demonstration.full(mdp, policy))


@FUZZ
@given(
    trajs=st.one_of(anything, st.lists(anything, max_size=3)),
    completion=st.one_of(st.sampled_from(["nearest", "first"]), scalars),
    reduce=st.one_of(st.sampled_from(["majority", "unanimous"]), scalars),
)
def test_demonstration_from_trajectories_fuzz(mdp, trajs, completion, reduce):
    _expect_clean(lambda: Demonstration.from_trajectories(mdp, trajs, completion, reduce=reduce))


@FUZZ
@given(
    episodes=st.lists(
        st.one_of(
            st.tuples(anything, anything),
            anything,
            st.fixed_dictionaries({"obs": anything, "acts": anything}),
        ),
        max_size=3,
    )
)
def test_demonstration_from_episodes_fuzz(mdp, episodes):
    _expect_clean(lambda: Demonstration.from_episodes(mdp, episodes))


def test_what_the_fuzzing_found(mdp):
    """Regressions: each of these once crashed inside numpy/torch or was silently cast."""
    kw = _valid()
    for field, value, match in [
        ("discount", torch.tensor(1j), "discount: expected a real number"),
        ("discount", np.array([0.5]), "discount: expected a real number"),
        ("features", np.ones((3, 2, 2)) * (1 + 1j), "features: expected real numbers"),
        ("edges", np.array([], dtype=complex), "edges: expected integer indices"),
        ("edges", 9.3e18, "edges: expected integer indices"),
    ]:
        with pytest.raises(ValueError, match=match):
            StructuredMDP(**{**kw, field: value})
    base = {
        "pair_state": [0, 0, 1],
        "pair_action": [0, 1, 0],
        "transitions": np.array([1, 0, 1]),
        "features": np.zeros((3, 1)),
        "edges": [],
        "initial": [0.5, 0.5],
        "discount": 0.5,
    }
    for field, value, match in [
        ("num_states", float("inf"), "num_states: expected an integer"),
        ("num_states", 9.2e18, "cannot all have a valid action"),
        ("num_actions", 2**62, "overflows the int64 pair keys"),
    ]:
        with pytest.raises(ValueError, match=match):
            StructuredMDP.from_pairs(**{**base, field: value})
    with pytest.raises(ValueError, match="expected integer indices"):
        Demonstration.from_episodes(mdp, [(np.array([], dtype=complex), [])])
    with pytest.raises(ValueError, match="expected integer"):
        mdp.policy_pairs(torch.zeros(3, dtype=torch.complex64))
