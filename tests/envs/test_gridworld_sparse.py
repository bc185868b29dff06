"""The sparse gridworld builders against the dense S x 4 x S construction (issue 11 item 3)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from salnet import StructuredMDP
from salnet.envs import gridworld as gw
from salnet.model.graphs import grid_edges


def dense_mdp(layout: gw.GridLayout, slip: float, discount: float, horizon=None) -> StructuredMDP:
    """The construction the builder used before: dense T through the constructor."""
    T = gw.transition_matrix(layout.height, layout.width, slip=slip)
    phi = np.repeat(gw.state_features(layout)[:, None, :], 4, axis=1)
    S = layout.num_states
    return StructuredMDP(
        T,
        phi,
        grid_edges(layout.height, layout.width),
        np.ones(S),
        discount,
        horizon=horizon,
        initial_scale=float(S),
    )


def pair_matrix(mdp: StructuredMDP) -> np.ndarray:
    out = np.zeros((mdp.num_pairs, mdp.num_states))
    np.add.at(out, (mdp.trans_pair.numpy(), mdp.trans_next.numpy()), mdp.trans_prob.numpy())
    return out


def layouts():
    rng = np.random.default_rng(7)
    yield gw.load_shipped_map("train")
    yield gw.load_shipped_map("test1")
    for H, W in [(1, 1), (1, 5), (6, 9), (9, 4)]:
        yield (
            gw.random_layout(H, W, rng, n_regions=1, goal_margin=0)
            if H * W > 4
            else gw.parse_map("G" + "." * (H * W - 1) if H == 1 else "G")
        )


@pytest.mark.parametrize("slip", [0.0, 0.05, 0.3, 1.0])
def test_transition_pairs_equal_the_dense_tensor(slip):
    for layout in layouts():
        H, W = layout.shape
        T = gw.transition_matrix(H, W, slip=slip)
        Tp = gw.transition_pairs(H, W, slip=slip)
        assert sp.issparse(Tp) and Tp.shape == (H * W * 4, H * W)
        np.testing.assert_allclose(Tp.toarray().reshape(T.shape), T, rtol=0, atol=1e-15)
        assert Tp.nnz == np.count_nonzero(T)


@pytest.mark.parametrize(
    "slip,discount,horizon", [(0.05, 0.95, None), (0.3, 0.8, None), (0.05, 1.0, 4)]
)
def test_gridworld_mdp_and_expert_equal_the_dense_construction(slip, discount, horizon):
    for layout in layouts():
        got = gw.make_gridworld_mdp(layout, slip=slip, discount=discount, horizon=horizon)
        ref = dense_mdp(layout, slip, discount, horizon)
        for name in (
            "pair_state",
            "pair_action",
            "features",
            "edges",
            "edge_features",
            "initial",
            "state_ptr",
        ):
            np.testing.assert_array_equal(
                getattr(got, name).numpy(), getattr(ref, name).numpy(), err_msg=name
            )
        assert (got.discount, got.horizon, got.num_actions) == (ref.discount, ref.horizon, 4)
        np.testing.assert_allclose(pair_matrix(got), pair_matrix(ref), rtol=0, atol=1e-15)
        if horizon is None:
            T = gw.transition_matrix(*layout.shape, slip=slip)
            q = gw.optimal_q(T, gw.state_reward(layout), discount)
            np.testing.assert_array_equal(
                gw.expert_policy(layout, slip=slip, discount=discount), gw.greedy_actions(q)
            )


def test_optimal_q_takes_sparse_pair_transitions_and_checks_their_shape():
    layout = gw.load_shipped_map("train")
    T = gw.transition_matrix(*layout.shape)
    R = gw.state_reward(layout)
    dense = gw.optimal_q(T, R, 0.95)
    np.testing.assert_allclose(
        gw.optimal_q(gw.transition_pairs(*layout.shape), R, 0.95), dense, rtol=1e-12, atol=1e-12
    )
    with pytest.raises(ValueError, match=r"sparse transitions must have shape \(S \* A, S\)"):
        gw.optimal_q(sp.csr_matrix((12, 4)), np.zeros(4), 0.9)
    with pytest.raises(ValueError, match="transition_pairs: slip must lie in"):
        gw.transition_pairs(2, 2, slip=-0.1)
    with pytest.raises(ValueError, match="positive size"):
        gw.transition_pairs(0, 3)
