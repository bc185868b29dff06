"""Table 1 of the paper: logistic regression, AMN and MaxEnt IRL as special cases of SAL."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from scipy.special import logsumexp
from tabular import all_policies, random_tabular

from salnet import PolicyNeighbourhood, StructuredMDP, policy_log_prob


def test_gamma0_without_edges_is_multinomial_logistic_regression(rng):
    S, A, K = 4, 3, 2
    T, phi, _, mu0 = random_tabular(rng, S, A, K)
    mdp = StructuredMDP(T, phi, np.zeros((0, 2)), mu0, 0.0)
    theta, pi = rng.normal(size=K), rng.integers(0, A, size=S)
    logits = mu0[:, None] * (phi @ theta)  # mu^pi = mu0 when gamma = 0
    expected = sum(logits[s, pi[s]] - logsumexp(logits[s]) for s in range(S))
    assert policy_log_prob(mdp, pi, theta, [0.0], "all") == pytest.approx(expected, abs=1e-10)


def test_gamma0_with_edges_is_an_associative_markov_network(rng):
    S, A, K = 4, 3, 2
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.0)
    theta, lam, y = rng.normal(size=K), np.array([0.7]), rng.integers(0, A, size=S)

    def potts(labels):  # AMN log-potential, section 2.3
        node = sum(mu0[s] * phi[s, labels[s]] @ theta for s in range(S))
        return node + sum(lam[0] for i, j in edges if labels[i] == labels[j])

    log_z = logsumexp([potts(lab) for lab in itertools.product(range(A), repeat=S)])
    assert policy_log_prob(mdp, y, theta, lam, "all") == pytest.approx(potts(y) - log_z, abs=1e-10)


def test_lambda0_is_maxent_moment_matching(rng):
    """With lambda = 0, d log P / d theta = phi_hat - E_P[phi^pi] (constraint (1), Eq. 2)."""
    S, A, K, gamma = 4, 2, 3, 0.9
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    theta, piE = rng.normal(size=K), rng.integers(0, A, size=S)

    def feature_expectation(pi):
        d = np.linalg.solve(np.eye(S) - gamma * T[np.arange(S), pi].T, mu0)
        return d @ phi[np.arange(S), pi]

    pols = all_policies(S, A)
    F = np.array([feature_expectation(p) for p in pols])
    p = np.exp(F @ theta - logsumexp(F @ theta))
    expected_grad = feature_expectation(piE) - p @ F

    hood = PolicyNeighbourhood(mdp, piE, "all")
    th = torch.tensor(theta, requires_grad=True)
    hood(mdp.features @ th, torch.zeros(mdp.num_edges, dtype=torch.float64)).backward()
    np.testing.assert_allclose(th.grad.numpy(), expected_grad, atol=1e-9)
    # and lambda = 0 gives the same likelihood as deleting the graph
    no_graph = StructuredMDP(T, phi, np.zeros((0, 2)), mu0, gamma)
    assert policy_log_prob(mdp, piE, theta, [0.0], "all") == pytest.approx(
        policy_log_prob(no_graph, piE, theta, [0.0], "all"), abs=1e-12
    )
