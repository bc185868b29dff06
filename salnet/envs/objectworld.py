"""Objectworld: the standard benchmark for nonlinear rewards (GPIRL, deep MaxEnt IRL).

References:
    S. Levine, Z. Popovic, V. Koltun. Nonlinear Inverse Reinforcement Learning with Gaussian
    Processes. NIPS 2011 (section 5, "Objectworld").
    M. Wulfmeier, P. Ondruska, I. Posner. Maximum Entropy Deep Inverse Reinforcement Learning.
    arXiv:1507.04888, 2015 (the same benchmark for deep rewards).

Implemented from the papers' description:

* an ``N x N`` grid, states ``s = row * N + col``; five actions (stay, north, south, east, west);
  with probability ``wind`` the move is replaced by one of the five drawn uniformly (moves off
  the grid stay put);
* ``num_objects`` objects on distinct random cells, each with an inner and an outer colour drawn
  uniformly from ``num_colours`` colours (:func:`make_world`, seeded);
* features of a cell: *continuous*, the Euclidean distance to the nearest object of each inner
  and each outer colour (``2 C``; ``2 N`` where a colour is absent); *discrete*, for each inner
  and outer colour ``c`` and each ``d = 1..N``, whether an object of colour ``c`` lies within
  distance ``d`` (``2 C N`` binary features; 64 for a 16 x 16 world with 2 colours). Every
  action of a cell has its cell's features;
* the true reward: ``+1`` within distance 3 of outer colour 1 *and* within distance 2 of outer
  colour 2, ``-1`` within distance 3 of outer colour 1 only, ``0`` elsewhere (colours 3.. are
  distractors): a logical function of the features that no linear reward expresses;
* expected value difference (EVD, :func:`expected_value_difference`): the true-reward value of
  the optimal policy minus that of the policy optimal under the learned reward, averaged over a
  uniform start state.

The structure graph of the SAL MRF is the 4-neighbour grid with one constant edge feature, as
in the gridworld of the paper's section 4.1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from salnet.model.graphs import grid_edges
from salnet.model.likelihood import policy_values
from salnet.model.mdp import StructuredMDP
from salnet.model.solve import solve

__all__ = [
    "ACTIONS",
    "ObjectWorld",
    "expected_value_difference",
    "expert_policy",
    "make_mdp",
    "make_world",
    "world_features",
    "world_reward",
]

#: stay, north, south, east, west as (d_row, d_col)
ACTIONS = np.array([[0, 0], [-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)


@dataclass(frozen=True)
class ObjectWorld:
    """One generated world.

    Attributes:
        size: N (the grid is N x N).
        num_colours: C.
        objects: (M, 4) int64 rows ``(row, col, inner colour, outer colour)``.
        wind: probability that a move is replaced by a uniformly random one.
    """

    size: int
    num_colours: int
    objects: np.ndarray
    wind: float

    @property
    def num_states(self) -> int:
        return self.size * self.size


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def make_world(
    size: int = 16,
    num_colours: int = 2,
    num_objects: int = 15,
    wind: float = 0.3,
    *,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
) -> ObjectWorld:
    """A random objectworld (objects on distinct cells, colours uniform).

    Args:
        size: N >= 2.
        num_colours: C >= 2 (the reward reads colours 1 and 2).
        num_objects: M, 1 <= M <= N^2.
        wind: in [0, 1].
        seed, rng: randomness (an explicit generator, or one seeded by ``seed``; one of them).

    Raises:
        ValueError: naming the argument, for a bad size, colour count, object count or wind.
    """
    size = _check_int("size", size, 2)
    num_colours = _check_int("num_colours", num_colours, 2)
    num_objects = _check_int("num_objects", num_objects, 1)
    if num_objects > size * size:
        raise ValueError(f"num_objects: {num_objects} exceeds the {size * size} cells")
    if not 0.0 <= float(wind) <= 1.0:
        raise ValueError(f"wind: expected a probability in [0, 1], got {wind!r}")
    if (seed is None) == (rng is None):
        raise ValueError("make_world: give exactly one of seed and rng")
    gen = rng if rng is not None else np.random.default_rng(seed)
    cells = gen.choice(size * size, size=num_objects, replace=False)
    colours = gen.integers(0, num_colours, size=(num_objects, 2))
    objects = np.column_stack([cells // size, cells % size, colours]).astype(np.int64)
    return ObjectWorld(size, num_colours, objects, float(wind))


def _distances(world: ObjectWorld) -> tuple[np.ndarray, np.ndarray]:
    """Euclidean distance of every cell to the nearest object of each inner / outer colour:
    two (C, S) arrays (``inf`` where a colour is absent)."""
    N, C = world.size, world.num_colours
    r, c = np.divmod(np.arange(N * N), N)
    obj = world.objects
    d = np.hypot(r[:, None] - obj[None, :, 0], c[:, None] - obj[None, :, 1])  # (S, M)
    out = []
    for col in (2, 3):
        rows = np.full((C, N * N), np.inf)
        for k in range(C):
            sel = obj[:, col] == k
            if sel.any():
                rows[k] = d[:, sel].min(1)
        out.append(rows)
    return out[0], out[1]


def world_features(
    world: ObjectWorld, kind: Literal["discrete", "continuous"] = "discrete"
) -> np.ndarray:
    """State features (S, K): ``2 C N`` binary ("discrete") or ``2 C`` distances ("continuous").

    Discrete column order: inner colour 0 at d = 1..N, ..., inner colour C-1, then the outer
    colours likewise.

    Raises:
        ValueError: for an unknown ``kind``.
    """
    inner, outer = _distances(world)
    N = world.size
    if kind == "continuous":
        return np.minimum(np.concatenate([inner, outer]), 2.0 * N).T
    if kind != "discrete":
        raise ValueError(f"kind: expected 'discrete' or 'continuous', got {kind!r}")
    d = np.arange(1, N + 1, dtype=np.float64)
    blocks = [(dist[:, None, :] <= d[None, :, None]) for dist in (inner, outer)]  # (C, N, S)
    return np.concatenate([b.reshape(-1, N * N) for b in blocks]).T.astype(np.float64)


def world_reward(world: ObjectWorld) -> np.ndarray:
    """The true state reward (S,): +1 near outer colours 1 (d <= 3) and 2 (d <= 2), -1 near
    outer colour 1 only, 0 elsewhere."""
    _, outer = _distances(world)
    near1, near2 = outer[0] <= 3.0, outer[1] <= 2.0
    return np.where(near1 & near2, 1.0, np.where(near1, -1.0, 0.0))


def _transitions(world: ObjectWorld) -> np.ndarray:
    N, A = world.size, len(ACTIONS)
    r, c = np.divmod(np.arange(N * N), N)
    nxt = np.clip(r[:, None] + ACTIONS[:, 0], 0, N - 1) * N + np.clip(
        c[:, None] + ACTIONS[:, 1], 0, N - 1
    )
    S = N * N
    T = np.zeros((S, A, S))
    s_idx = np.arange(S)
    for a in range(A):
        # numpy's stubs do not take a tuple index in ufunc.at (numpy does)
        np.add.at(T, (s_idx, a, nxt[:, a]), 1.0 - world.wind)  # type: ignore[arg-type]
        for b in range(A):
            np.add.at(T, (s_idx, a, nxt[:, b]), world.wind / A)  # type: ignore[arg-type]
    return T


def make_mdp(
    world: ObjectWorld,
    *,
    features: Literal["discrete", "continuous"] = "discrete",
    discount: float = 0.9,
) -> StructuredMDP:
    """The structured MDP of ``world``: 5 actions with wind, the cell features for every action,
    the 4-neighbour grid with one constant edge feature, ``mu0 = 1`` per state (the paper's
    convention, as in the gridworld)."""
    T = _transitions(world)
    phi = np.repeat(world_features(world, features)[:, None, :], len(ACTIONS), axis=1)
    S = world.num_states
    edges = grid_edges(world.size, world.size)
    return StructuredMDP(T, phi, edges, np.ones(S), discount, initial_scale=float(S))


def expert_policy(world: ObjectWorld, mdp: StructuredMDP) -> np.ndarray:
    """The optimal deterministic policy (S,) under the true reward."""
    r = torch.as_tensor(world_reward(world), dtype=torch.float64, device=mdp.device)
    return solve(mdp, r[mdp.pair_state]).policy.cpu().numpy()


def expected_value_difference(
    world: ObjectWorld, mdp: StructuredMDP, learned_reward: torch.Tensor
) -> float:
    """EVD: ``mean_s V*(s) - V^{pi_R}(s)`` under the true reward, with ``pi_R`` optimal for
    ``learned_reward`` (P,) and a uniform start state (>= 0; 0 when the learned reward's policy is
    optimal; a rounding-level negative mean is returned as 0).

    Raises:
        ValueError: for a learned reward that is not a finite (P,) vector.
    """
    truth = torch.as_tensor(world_reward(world), dtype=torch.float64, device=mdp.device)
    truth = truth[mdp.pair_state]
    learned = mdp.pair_vector(torch.as_tensor(learned_reward).detach(), name="learned_reward")
    best = solve(mdp, truth)
    pi = solve(mdp, learned).policy
    v = policy_values(mdp, mdp.policy_pairs(pi), truth)
    return max(float((best.values - v).mean()), 0.0)
