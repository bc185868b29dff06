"""Brute-force helpers shared by the tests: random tabular MDPs and re-solved policy scores."""

from __future__ import annotations

import itertools

import numpy as np


def random_tabular(rng: np.random.Generator, S: int, A: int, K: int, *, sparse: bool = False):
    """Random T (S, A, S), phi (S, A, K), a path-plus-chords edge list and mu0."""
    T = rng.random((S, A, S))
    if sparse:
        T *= rng.random((S, A, S)) < 0.5
        T[np.arange(S), :, rng.integers(0, S, size=S)] += 0.1
    T /= T.sum(-1, keepdims=True)
    phi = rng.normal(size=(S, A, K))
    edges = [(i, i + 1) for i in range(S - 1)]
    if S > 3:
        edges.append((0, S - 1))
    mu0 = rng.random(S) + 0.1
    return T, phi, np.array(edges), mu0 / mu0.sum()


def brute_score(T, phi, edges, mu0, gamma, theta, lam, pi, horizon=None, psi=None):
    """Eq. 4 score of one policy by re-solving its occupancy from scratch (numpy)."""
    S = T.shape[0]
    P = T[np.arange(S), pi]
    if horizon is None:
        d = np.linalg.solve(np.eye(S) - gamma * P.T, mu0)
    else:
        d, mu = np.zeros(S), mu0.copy()
        for t in range(horizon):
            d += gamma**t * mu
            mu = P.T @ mu
    r = phi[np.arange(S), pi] @ theta
    psi = np.ones((len(edges), 1)) if psi is None else psi
    w = psi @ np.atleast_1d(lam)
    structure = sum(w[e] for e, (i, j) in enumerate(edges) if pi[i] == pi[j])
    return d @ r + structure


def all_policies(S: int, A: int):
    return [np.array(p) for p in itertools.product(range(A), repeat=S)]


def layered_tabular(rng: np.random.Generator):
    """Layered episodic MDP, horizon 3: start 0 -> layer 1 (1..3) -> layer 2 (4..6) -> end 7.

    Returns T (8, 3, 8), phi (8, 3, 2), edges, mu0 and the valid-action mask (layer 2 has two
    actions, the end state one).
    """
    S, A = 8, 3
    T = np.zeros((S, A, S))
    for a in range(A):
        T[0, a, 1 + a] = 1.0
        for s in range(1, 4):
            T[s, a] = rng.dirichlet(np.ones(3)) @ np.eye(S)[4:7]
        T[4:8, a, 7] = 1.0
    mask = np.ones((S, A), bool)
    mask[7, 1:] = False
    mask[4:7, 2] = False
    phi = rng.normal(size=(S, A, 2))
    edges = np.array([[1, 2], [2, 3], [4, 5], [5, 6]])
    return T, phi, edges, np.eye(S)[0], mask
