"""The learner's shortcuts around the fixed design: the closed-form prior Hessian of the shipped
kernel models (against the autograd probe it replaces, bit for bit) and the per-MDP cache of
``equivalent_action_states`` (against a fresh computation after edits)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch
from tabular import random_tabular

from salnet import StructuredMDP
from salnet.learning.design import FixedDesign, model_prior, prior_hessian
from salnet.learning.modules import trainable
from salnet.model.kernels import (
    FeatureBlockReward,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
)
from salnet.model.likelihood import PolicyNeighbourhood


def _models(name: str, rng: np.random.Generator):
    sup = torch.tensor(rng.normal(size=(5, 3)))
    sup[:, 0] = torch.tensor([0.0, 1.0, 1.0, 0.0, 1.0])  # the block model's gate column
    esup = torch.tensor(rng.normal(size=(4, 2)))
    if name == "linear_fixed":
        return LinearReward(3, fixed={0: 1.0}), LinearEdgeWeights(2)
    if name == "rbf":
        return KernelReward(sup, "rbf", {"sigma": 0.7}), KernelEdgeWeights(esup, "rbf")
    if name == "quadratic_no_edge":
        return KernelReward(sup, "quadratic", {"c": 0.5}), None
    if name == "blocks":
        block = FeatureBlockReward(
            [(LinearReward(2), [0, 1], None), (KernelReward(sup[:, :2], "rbf"), [1, 2], 0)]
        )
        return block, KernelEdgeWeights(esup, "linear")
    raise AssertionError(name)


def _probe_and_closed(reward, edge):
    rng = np.random.default_rng(5)
    T, phi, edges, mu0 = random_tabular(rng, 6, 3, 3)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9, rng.normal(size=(len(edges), 2)))
    hood = PolicyNeighbourhood(mdp, rng.integers(0, 3, size=6))
    params = trainable([reward, edge])
    for p in params:  # start from a non-zero point: build restores it
        p.data.normal_(generator=torch.Generator().manual_seed(1))
    saved = [p.detach().clone() for p in params]
    with torch.no_grad():
        designs = (
            reward.design_matrix(mdp.features),
            torch.zeros(mdp.num_edges, 0, dtype=torch.float64)
            if edge is None
            else edge.design_matrix(mdp.edge_features),
        )

    def coefficients():
        return reward.coefficients(), None if edge is None else edge.coefficients()

    args = (params, [hood], coefficients, designs, lambda: model_prior(reward, edge))
    probe = FixedDesign.build(*args)
    closed = FixedDesign.build(*args, hessian=lambda: prior_hessian([reward, edge], params))
    for p, s in zip(params, saved, strict=True):
        assert torch.equal(p.detach(), s)
    return params, probe, closed


@pytest.mark.parametrize("name", ["linear_fixed", "rbf", "quadratic_no_edge", "blocks"])
def test_closed_form_prior_hessian_is_the_probe_bit_for_bit(name):
    rng = np.random.default_rng(0)
    reward, edge = _models(name, rng)
    params, probe, closed = _probe_and_closed(reward, edge)
    assert probe is not None and closed is not None
    H = prior_hessian([reward, edge], params)
    assert H is not None
    assert np.array_equal(closed.H, probe.H) and np.array_equal(H.numpy(), probe.H)
    assert np.array_equal(closed.b, probe.b) and not closed.b.any()
    assert np.array_equal(closed.G, probe.G) and np.array_equal(closed.c, probe.c)
    # independent check: the prior itself at random points is x^T H x
    sizes = [p.numel() for p in params]
    for _ in range(3):
        x = rng.normal(size=sum(sizes))
        for p, chunk in zip(params, np.split(x, np.cumsum(sizes)[:-1]), strict=True):
            p.data.copy_(torch.tensor(chunk).reshape(p.shape))
        with torch.no_grad():
            q = float(model_prior(reward, edge))
        assert x @ H.numpy() @ x == pytest.approx(q, rel=1e-12, abs=1e-12)


class _DoubledPrior(LinearReward):
    """A user subclass with its own prior: the closed form must not claim it."""

    def squared_norm(self) -> torch.Tensor:
        return 2.0 * super().squared_norm()


class _LyingPrior(LinearReward):
    """Declared affine, but its prior is quartic: the fixed design must refuse it."""

    def squared_norm(self) -> torch.Tensor:
        return self.weights.pow(4).sum()


def test_overridden_or_shared_priors_are_probed_not_assumed():
    doubled = _DoubledPrior(3)
    params = trainable([doubled, None])
    assert prior_hessian([doubled, None], params) is None
    _, probe, closed = _probe_and_closed(doubled, None)
    assert probe is not None and closed is not None
    np.testing.assert_array_equal(closed.H, 2.0 * np.eye(3))
    lying = _LyingPrior(3)
    assert prior_hessian([lying], trainable([lying])) is None
    _, probe, closed = _probe_and_closed(lying, None)
    assert probe is None and closed is None
    # one module as both reward and edge model: its prior counts twice, leave it to the probe
    shared = LinearReward(2)
    assert prior_hessian([shared, shared], trainable([shared, shared])) is None
    # a plain module (not an AffineModel) has no closed form
    plain = torch.nn.Linear(2, 1)
    assert prior_hessian([LinearReward(2), plain], trainable([plain])) is None


def _two_state_mdp() -> StructuredMDP:
    """State 0: two actions to state 1 with the same features (equivalent); state 1: two
    actions, to 0 and to 1."""
    T = np.zeros((2, 2, 2))
    T[0, :, 1] = 1.0
    T[1, 0, 0] = T[1, 1, 1] = 1.0
    phi = np.ones((2, 2, 1))
    return StructuredMDP(T, phi, [[0, 1]], np.ones(2) / 2, 0.9)


def test_equivalent_action_states_cache_follows_edits():
    mdp = _two_state_mdp()
    first = mdp.equivalent_action_states()
    np.testing.assert_array_equal(first, [True, False])
    first[:] = False  # the caller's copy: the cache is not aliased
    np.testing.assert_array_equal(mdp.equivalent_action_states(), [True, False])
    with torch.no_grad():  # an in-place edit: state 0's actions now differ in features
        mdp.features[mdp.state_ptr[0]] += 1.0
    np.testing.assert_array_equal(mdp.equivalent_action_states(), [False, False])
    # a copy with a replaced tensor recomputes, the original keeps its own answer
    other = mdp.with_features(torch.ones(mdp.num_pairs, 1, dtype=torch.float64))
    np.testing.assert_array_equal(other.equivalent_action_states(), [True, False])
    np.testing.assert_array_equal(mdp.equivalent_action_states(), [False, False])
    fresh = _two_state_mdp()
    with torch.no_grad():  # an in-place edit of the transitions: state 1's actions agree
        fresh.trans_next[fresh.trans_pair == fresh.state_ptr[1]] = 1
    np.testing.assert_array_equal(fresh.equivalent_action_states(), [True, True])


def test_equivalent_action_states_cache_is_not_copied():
    """A deep copy or pickle restarts the tensors' version counters: an entry cached after one
    in-place edit must not answer for the copy of a later edit."""
    mdp = _two_state_mdp()
    with torch.no_grad():  # every tensor it reads at version 1 (a copy's), the same answer
        for t in (mdp.features, mdp.state_ptr, mdp.trans_prob, mdp.trans_pair, mdp.trans_next):
            t.mul_(1)
    np.testing.assert_array_equal(mdp.equivalent_action_states(), [True, False])
    with torch.no_grad():
        mdp.features[mdp.state_ptr[0]] += 1.0  # version 2: state 0's actions differ
    for twin in (copy.deepcopy(mdp), pickle.loads(pickle.dumps(mdp))):
        np.testing.assert_array_equal(twin.equivalent_action_states(), [False, False])
    np.testing.assert_array_equal(mdp.equivalent_action_states(), [False, False])
