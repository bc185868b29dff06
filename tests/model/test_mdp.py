"""StructuredMDP construction: equivalent layouts and every validation error."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
import torch
from tabular import random_tabular

from salnet import StructuredMDP


@pytest.fixture
def tiny(rng):
    return random_tabular(rng, 4, 3, 2)


def _same(a: StructuredMDP, b: StructuredMDP) -> None:
    for name in ["pair_state", "pair_action", "trans_pair", "trans_next", "edges"]:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    for name in ["trans_prob", "features", "edge_features", "initial"]:
        assert torch.allclose(getattr(a, name), getattr(b, name)), name


def test_dense_sparse_pairs_and_graph_constructors_agree(tiny):
    T, phi, edges, mu0 = tiny
    dense = StructuredMDP(T, phi, edges, mu0, 0.9)
    _same(dense, StructuredMDP(torch.tensor(T).to_sparse(), phi, edges, mu0, 0.9))
    S, A, _ = phi.shape
    ps, pa = np.repeat(np.arange(S), A), np.tile(np.arange(A), S)
    perm = np.random.default_rng(0).permutation(S * A)  # any order is re-sorted
    pairs = StructuredMDP.from_pairs(
        ps[perm],
        pa[perm],
        sp.csr_matrix(T.reshape(S * A, S)[perm]),
        phi.reshape(S * A, -1)[perm],
        edges,
        mu0,
        0.9,
    )
    _same(dense, pairs)
    g = nx.Graph()
    g.add_nodes_from(range(S))
    g.add_edges_from(map(tuple, edges[::-1]))
    from_graph = StructuredMDP.from_graph(T, phi, g, mu0, 0.9)
    as_set = lambda m: sorted(map(tuple, m.edges.tolist()))
    assert as_set(from_graph) == as_set(dense)


def test_deterministic_next_states_and_action_mask(rng):
    S, A = 3, 2
    nxt = np.array([[1, 2], [2, 0], [0, 0]])
    mask = np.array([[True, True], [False, True], [True, False]])
    phi = rng.normal(size=(S, A, 1))
    mdp = StructuredMDP(nxt, phi, [[0, 1]], np.ones(S) / S, 0.5, action_mask=mask)
    assert mdp.num_pairs == 4
    np.testing.assert_array_equal(mdp.pair_action.numpy(), [0, 1, 1, 0])
    np.testing.assert_array_equal(mdp.trans_next.numpy(), [1, 2, 0, 0])
    assert mdp.action_mask().numpy().tolist() == mask.tolist()
    with pytest.raises(ValueError, match="not a valid action of state 1"):
        mdp.policy_pairs([0, 0, 0])


def test_to_device_copies_tensors(tiny):
    mdp = StructuredMDP(*tiny, 0.9)
    moved = mdp.to("cpu")
    assert moved is not mdp and moved.device.type == "cpu" and moved.num_pairs == mdp.num_pairs


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda T, phi, e, mu: (T * 1.1, phi, e, mu, 0.9), r"sums to 1\.1, expected 1"),
        (
            lambda T, phi, e, mu: (
                np.where(np.arange(4)[None, None] == 0, -T, T) / 1,
                phi,
                e,
                mu,
                0.9,
            ),
            "negative probability",
        ),
        (
            lambda T, phi, e, mu: (T, np.where(phi > 0, np.nan, phi), e, mu, 0.9),
            "features: contains NaN",
        ),
        (
            lambda T, phi, e, mu: (np.where(T > 0.5, np.inf, T), phi, e, mu, 0.9),
            "transitions: contains NaN or inf",
        ),
        (lambda T, phi, e, mu: (T, phi, np.array([[0, 4]]), mu, 0.9), r"edge 0 = \(0, 4\)"),
        (lambda T, phi, e, mu: (T, phi, np.array([[1, 1]]), mu, 0.9), "self-loop"),
        (lambda T, phi, e, mu: (T, phi, np.array([[0, 1], [1, 0]]), mu, 0.9), "duplicate edge"),
        (
            lambda T, phi, e, mu: (T, phi, np.array([0, 1, 2]), mu, 0.9),
            r"edges: expected shape \(E, 2\)",
        ),
        (lambda T, phi, e, mu: (T, phi, e, mu * 2, 0.9), "initial: sums to 2"),
        (lambda T, phi, e, mu: (T, phi, e, mu - 0.5, 0.9), "initial: negative mass"),
        (lambda T, phi, e, mu: (T, phi, e, mu[:3], 0.9), r"initial: expected shape \(4,\)"),
        (lambda T, phi, e, mu: (T, phi, e, mu, 1.0), r"discount: expected gamma in \[0, 1\)"),
        (lambda T, phi, e, mu: (T, phi, e, mu, -0.1), "discount"),
        (
            lambda T, phi, e, mu: (T[:, :, :3], phi, e, mu, 0.9),
            r"transitions: expected shape \(S, A, S\)",
        ),
        (
            lambda T, phi, e, mu: (T, phi[..., 0], e, mu, 0.9),
            r"features: expected shape \(S, A, K\)",
        ),
    ],
)
def test_validation_errors_name_the_field(tiny, change, match):
    with pytest.raises(ValueError, match=match):
        StructuredMDP(*change(*tiny))


def test_more_validation_errors(tiny):
    T, phi, e, mu = tiny
    with pytest.raises(ValueError, match="edge_features"):
        StructuredMDP(T, phi, e, mu, 0.9, np.ones((len(e) + 1, 1)))
    with pytest.raises(ValueError, match="edge_features: contains NaN"):
        StructuredMDP(T, phi, e, mu, 0.9, np.full((len(e), 1), np.nan))
    with pytest.raises(ValueError, match="state 2 has no valid action"):
        mask = np.ones((4, 3), bool)
        mask[2] = False
        StructuredMDP(T, phi, e, mu, 0.9, action_mask=mask)
    with pytest.raises(ValueError, match="action_mask: expected a bool array"):
        StructuredMDP(T, phi, e, mu, 0.9, action_mask=np.ones((4, 2), bool))
    with pytest.raises(ValueError, match="horizon"):
        StructuredMDP(T, phi, e, mu, 1.0, horizon=0)
    with pytest.raises(ValueError, match=r"discount: expected gamma in \[0, 1\] with a horizon"):
        StructuredMDP(T, phi, e, mu, 1.5, horizon=3)
    with pytest.raises(ValueError, match="next-state index 9 out of range"):
        StructuredMDP(np.full((4, 3), 9), phi, e, mu, 0.9)
    with pytest.raises(ValueError, match="initial_scale"):
        StructuredMDP(T, phi, e, mu, 0.9, initial_scale=0)
    with pytest.raises(ValueError, match="initial_scale"):
        StructuredMDP(T, phi, e, mu, 0.9, initial_scale="a")
    with pytest.raises(ValueError, match="horizon"):
        StructuredMDP(T, phi, e, mu, 1.0, horizon=float("inf"))
    with pytest.raises(ValueError, match="edges: expected a rectangular"):
        StructuredMDP(T, phi, [[0, 1], [2]], mu, 0.9)
    with pytest.raises(ValueError, match="at least one state-action pair"):
        StructuredMDP.from_pairs([], [], np.zeros(0, int), np.zeros((0, 1)), [], [1.0], 0.5)
    assert StructuredMDP(T, phi, e, mu * 4, 0.9, initial_scale=4).initial.sum() == pytest.approx(4)
    mdp = StructuredMDP(T, phi, e, mu, 0.9)
    with pytest.raises(ValueError, match="outside"):
        mdp.policy_pairs([0, 0, 3, 0])
    with pytest.raises(ValueError, match=r"policy: expected shape \(4,\)"):
        mdp.policy_pairs([0, 0, 0])
    with pytest.raises(ValueError, match="integer"):
        mdp.policy_pairs(np.zeros(4))
    with pytest.raises(ValueError, match="directed"):
        StructuredMDP.from_graph(T, phi, nx.DiGraph([(0, 1)]), mu, 0.9)
    with pytest.raises(ValueError, match="duplicate state-action pair"):
        StructuredMDP.from_pairs([0, 0], [1, 1], np.array([0, 0]), np.zeros((2, 1)), [], [1.0], 0.5)


def test_dense_and_per_pair_layouts_round_trip(rng):
    S, A = 4, 3
    T, phi, e, mu = random_tabular(rng, S, A, 2)
    mask = np.ones((S, A), bool)
    mask[1, 0] = mask[3, 2] = False
    mdp = StructuredMDP(T, phi, e, mu, 0.9, action_mask=mask)
    R = rng.normal(size=(S, A))
    r = mdp.pair_vector(R)
    ps, pa = mdp.pair_state.numpy(), mdp.pair_action.numpy()
    np.testing.assert_array_equal(r.numpy(), [R[s, a] for s, a in zip(ps, pa, strict=False)])
    assert torch.equal(mdp.pair_vector(r), r)  # (P,) passes through
    np.testing.assert_array_equal(mdp.pair_vector(R[:, 0]).numpy(), R[ps, 0])  # state reward
    dense = mdp.to_dense(r, fill=np.nan).numpy()
    np.testing.assert_array_equal(dense[mask], R[mask])
    assert np.isnan(dense[~mask]).all()
    np.testing.assert_allclose(mdp.dense_transitions().numpy()[mask], T[mask])
    assert (mdp.dense_transitions().numpy()[~mask] == 0).all()
    with pytest.raises(
        ValueError, match=r"reward: expected one value per state-action pair \(10,\)"
    ):
        mdp.pair_vector(np.zeros((S, A + 1)))
    with pytest.raises(
        ValueError, match=r"reward: the value of pair 0 \(state 0, action 0\) is nan"
    ):
        mdp.pair_vector(np.full((S, A), np.nan))
    # entries of invalid actions are ignored, whatever they hold (the docstring's promise)
    holes = R.copy()
    holes[~mask] = -np.inf
    assert torch.equal(mdp.pair_vector(holes), r)
    with pytest.raises(ValueError, match=r"values: expected shape \(10, ...\)"):
        mdp.to_dense(np.zeros(3))
