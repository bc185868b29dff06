"""Optimal planning for any :class:`~salnet.model.mdp.StructuredMDP`: the reference expert.

The paper (Boularias, Kroemer & Peters 2012, section 4.1) demonstrates with "the optimal policy
... found by value iteration" for the true reward. :func:`solve` computes it for any structured
MDP on its sparse per-pair transitions (never an ``S x A x S`` tensor):

* **Discounted** (``horizon=None``, ``0 <= gamma < 1``): Howard's policy iteration. Policy
  evaluation solves ``(I - gamma P_pi) V = r_pi`` exactly (sparse LU); improvement takes
  ``Q(s, a) = R(s, a) + gamma sum_s' T(s, a, s') V(s')`` and switches a state's action only
  when another action is better by more than ``tie_rtol * max(1, |Q|)``, so it terminates in
  finitely many steps with the Bellman optimality equation satisfied to rounding.
* **Finite horizon** ``H``: backward induction ``V^H = 0``,
  ``Q^t = R + gamma T V^{t+1}``, ``V^t(s) = max_a Q^t(s, a)``, a (H, S) policy.

Ties break to the lowest valid action index (pairs are sorted by action within a state).
Terminal states are modelled as absorbing states with one action and zero reward (see
:mod:`salnet.envs.gym`); nothing here needs to know about them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from salnet.checks import check_discount, check_positive_int, is_real
from salnet.model.mdp import ArrayLike, StructuredMDP

logger = logging.getLogger(__name__)

__all__ = ["Solution", "greedy_actions", "solve"]


@dataclass(frozen=True)
class Solution:
    """An optimal policy and its values.

    Attributes:
        policy: int64 actions, (S,) for the discounted objective or (H, S) with a horizon.
        q: optimal ``Q`` per pair, (P,) discounted or (H, P) (``q[t]`` at time t).
        values: optimal ``V``, (S,) discounted or (H + 1, S) (``values[H] = 0``).
        iterations: policy-iteration sweeps (discounted) or ``H`` (finite horizon).
    """

    policy: torch.Tensor
    q: torch.Tensor
    values: torch.Tensor
    iterations: int


def _tensor(x: np.ndarray, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(x), dtype=dtype)


def _segments(mdp: StructuredMDP) -> tuple[np.ndarray, np.ndarray]:
    return mdp.state_ptr[:-1].cpu().numpy(), mdp.pair_state.cpu().numpy()


def greedy_actions(mdp: StructuredMDP, q: ArrayLike, *, tie_rtol: float = 1e-9) -> torch.Tensor:
    """``argmax_a Q(s, a)`` per state over valid actions, ties to the lowest action index.

    Args:
        q: (P,) per-pair or dense (S, A) action values.
        tie_rtol: an action ties with the best if ``Q >= max Q - tie_rtol * max(1, |max Q|)``.

    Returns:
        (S,) int64 actions.
    """
    qv = mdp.pair_vector(q, name="q").cpu().numpy()
    return mdp.pair_action.cpu()[torch.as_tensor(_greedy_pairs(mdp, qv, tie_rtol))]


def _greedy_pairs(mdp: StructuredMDP, q: np.ndarray, tie_rtol: float) -> np.ndarray:
    start, pair_state = _segments(mdp)
    best = np.maximum.reduceat(q, start)
    tied = q >= (best - tie_rtol * np.maximum(1.0, np.abs(best)))[pair_state]
    P = len(q)
    return np.minimum.reduceat(np.where(tied, np.arange(P), P), start)


def _check_options(
    mdp: StructuredMDP, discount: float | None, horizon: int | None, tie_rtol: float
) -> tuple[float, int | None]:
    gamma = check_discount(
        "discount", mdp.discount if discount is None else discount, allow_one=True
    )
    H = mdp.horizon if horizon is None else horizon
    if H is not None:
        H = check_positive_int("horizon", H)
    if H is None and float(gamma) >= 1.0:
        raise ValueError(
            f"discount: gamma = {gamma} needs a finite horizon (pass horizon=H), "
            "or use gamma < 1 for the discounted objective"
        )
    if not is_real(tie_rtol) or not 0.0 <= tie_rtol < 1.0:
        raise ValueError(f"tie_rtol: expected a number in [0, 1), got {tie_rtol!r}")
    return float(gamma), None if H is None else int(H)


def solve(
    mdp: StructuredMDP,
    reward: ArrayLike,
    *,
    discount: float | None = None,
    horizon: int | None = None,
    tie_rtol: float = 1e-9,
    max_iter: int = 10_000,
) -> Solution:
    """The optimal policy of ``mdp`` under ``reward`` (the expert of the paper's section 4.1).

    Args:
        mdp: any structured MDP (valid-action sets, sparse transitions).
        reward: the reward ``R(s, a)``: per pair (P,), dense (S, A) or per state (S,)
            (see :meth:`StructuredMDP.pair_vector`).
        discount: ``gamma``; default ``mdp.discount``.
        horizon: ``H`` for the finite-horizon return ``sum_{t<H} gamma^t R``; default
            ``mdp.horizon`` (None: the discounted objective).
        tie_rtol: relative tolerance under which two actions' values count as equal (ties to
            the lowest action index; policy iteration keeps the current action on ties).
        max_iter: policy-iteration sweeps before giving up.

    Returns:
        :class:`Solution` (policy, Q, V, iterations).

    Raises:
        ValueError: for a reward of the wrong shape or non-finite entries, gamma outside
            [0, 1] (or gamma = 1 without a horizon), a bad horizon or tolerance.
        RuntimeError: if policy iteration does not stabilise within ``max_iter`` sweeps.

    Example:
        >>> import numpy as np, salnet
        >>> T = np.zeros((2, 2, 2)); T[:, 0, 0] = 1; T[:, 1, 1] = 1  # action a moves to state a
        >>> mdp = salnet.StructuredMDP(T, np.zeros((2, 2, 1)), [], [1.0, 0.0], 0.9)
        >>> sol = salnet.solve(mdp, [0.0, 1.0])  # a state reward: being in state 1 pays 1
        >>> sol.policy.tolist(), [round(v, 6) for v in sol.values.tolist()]
        ([1, 1], [9.0, 10.0])
        >>> salnet.solve(mdp, [0.0, 1.0], horizon=2, discount=1.0).values.tolist()
        [[1.0, 2.0], [0.0, 1.0], [0.0, 0.0]]
    """
    gamma, H = _check_options(mdp, discount, horizon, tie_rtol)
    r = mdp.pair_vector(reward, name="reward").cpu().numpy()
    P, S = mdp.num_pairs, mdp.num_states
    T = sp.csr_matrix(
        (
            mdp.trans_prob.cpu().numpy(),
            (mdp.trans_pair.cpu().numpy(), mdp.trans_next.cpu().numpy()),
        ),
        shape=(P, S),
    )
    start, _ = _segments(mdp)
    actions = mdp.pair_action.cpu().numpy()
    if H is not None:
        V = np.zeros((H + 1, S))
        Q = np.zeros((H, P))
        pol = np.zeros((H, S), dtype=np.int64)
        for t in range(H - 1, -1, -1):
            Q[t] = r + gamma * (T @ V[t + 1])
            best = _greedy_pairs(mdp, Q[t], tie_rtol)
            pol[t], V[t] = actions[best], Q[t][best]
        return Solution(_tensor(pol, torch.long), _tensor(Q), _tensor(V), H)

    pairs = _greedy_pairs(mdp, r, tie_rtol)
    eye = sp.identity(S, format="csc")
    for it in range(1, max_iter + 1):
        V = np.atleast_1d(spla.spsolve((eye - gamma * T[pairs]).tocsc(), r[pairs]))
        Q = r + gamma * (T @ V)
        best = np.maximum.reduceat(Q, start)
        improve = Q[pairs] < best - tie_rtol * np.maximum(1.0, np.abs(best))
        if not improve.any():
            final = _greedy_pairs(mdp, Q, tie_rtol)
            logger.debug("solve: policy iteration converged in %d sweeps", it)
            return Solution(_tensor(actions[final], torch.long), _tensor(Q), _tensor(best), it)
        pairs = np.where(improve, _greedy_pairs(mdp, Q, 0.0), pairs)
    raise RuntimeError(f"solve: policy iteration did not stabilise in {max_iter} sweeps")
