"""Soft (maximum causal entropy) value iteration and visitation over state-action pairs.

The maths of Ziebart's maximum causal entropy model, below the learners: the soft Bellman
backup and the soft policy's discounted visitation. :mod:`salnet.learning.mce_irl` (the MCE IRL
learner) and the environments (e.g. the soft expert of :mod:`salnet.envs.gym`) use it; it
imports only :mod:`salnet.model.mdp` and :mod:`salnet.checks`.

References:
    B. D. Ziebart, A. Maas, J. A. Bagnell, A. K. Dey. Maximum Entropy Inverse Reinforcement
    Learning. AAAI 2008 (Algorithm 1: backward pass, forward visitation pass).
    B. D. Ziebart, J. A. Bagnell, A. K. Dey. Modeling Interaction via the Principle of Maximum
    Causal Entropy. ICML 2010; B. D. Ziebart, PhD thesis, CMU 2010 ("softened" value
    iteration). Equation numbers are not reproduced here; every recursion is written out below.

The soft policy of a reward ``R``:

    Q(s, a)  = R(s, a) + gamma sum_s' T(s, a, s') V(s')           (soft Bellman backup)
    V(s)     = log sum_{a in A_s} exp Q(s, a)                     (log-sum-exp over valid actions)
    pi(a | s) = exp(Q(s, a) - V(s))

Index conventions: everything is stored over the state-action *pairs* of
:class:`~salnet.model.mdp.StructuredMDP` (``Q[p]``, ``log_policy[p]``, ``V[s]``); with a finite
horizon H the arrays gain a leading time index, ``Q[t, p]``, ``V[t, s]``, ``log_policy[t, p]``,
``t = 0..H-1``. No dense ``S x A x S`` tensor is formed.

Solvers. Discounted (``horizon=None``): soft *policy* iteration, i.e. Newton's method on the soft
Bellman equation: given the current soft policy, solve ``(I - gamma P_pi) V = sum_a pi (R -
log pi)`` exactly (sparse LU), re-derive the policy, and stop when the Bellman residual
``max_s |(B V)(s) - V(s)| <= tol * max(1, max_s |(B V)(s)|)`` (relative to the values' scale:
float64 cannot resolve an absolute residual below ``~eps |V| / (1 - gamma)``). Gradients through
the fixed point are exact by implicit differentiation: ``dQ/dR = (I - gamma T Pi)^-1``, whose
vector-Jacobian product is one more sparse solve with the same matrix (see :class:`_SoftQ`).
Finite horizon: the backward recursion ``V[H] = 0``, ``Q[t] = R + gamma T V[t+1]``,
``V[t] = logsumexp Q[t]`` with plain autograd.
"""

from __future__ import annotations

import logging
from typing import Any, cast

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from salnet.checks import check_discount, check_positive_int
from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = ["mce_occupancy", "resolve_objective", "segment_logsumexp", "soft_value_iteration"]


# ---------------------------------------------------------------------------- helpers
def segment_logsumexp(mdp: StructuredMDP, values: torch.Tensor) -> torch.Tensor:
    """``V[s] = log sum_{p in pairs(s)} exp values[p]`` for (P,) ``values``; returns (S,).

    A scatter ``amax`` per state keeps it stable; differentiable in ``values``.
    """
    ps = mdp.pair_state
    m = values.new_full((mdp.num_states,), -torch.inf)
    m = m.scatter_reduce(0, ps, values.detach(), "amax", include_self=True)
    s = values.new_zeros(mdp.num_states).index_add(0, ps, torch.exp(values - m[ps]))
    return m + torch.log(s)


def resolve_objective(
    mdp: StructuredMDP, discount: float | None, horizon: int | None
) -> tuple[float, int | None]:
    """``(gamma, H)`` of ``mdp`` (``discount`` / ``horizon`` override its own), validated:
    ``H = None`` (discounted) needs ``gamma`` in ``[0, 1)``, a finite horizon ``[0, 1]``."""
    gamma = mdp.discount if discount is None else discount
    H = mdp.horizon if horizon is None else horizon
    if H is None:
        return check_discount("discount (without a horizon)", gamma), None
    return (
        check_discount("discount (with a horizon)", gamma, allow_one=True),
        check_positive_int("horizon", H),
    )


def _soft_transition(mdp: StructuredMDP, policy: np.ndarray) -> sp.csc_matrix:
    """``P_pi[s, s'] = sum_{p in pairs(s)} pi(p) T(p, s')`` (S x S, sparse)."""
    tp = mdp.trans_pair.cpu().numpy()
    rows = mdp.pair_state.cpu().numpy()[tp]
    vals = policy[tp] * mdp.trans_prob.cpu().numpy()
    S = mdp.num_states
    return sp.csc_matrix((vals, (rows, mdp.trans_next.cpu().numpy())), shape=(S, S))


def _solve(A: sp.csc_matrix, b: np.ndarray) -> np.ndarray:
    return np.atleast_1d(spla.spsolve(A, b))


def _check_reward(mdp: StructuredMDP, reward: torch.Tensor) -> torch.Tensor:
    if isinstance(reward, torch.Tensor):
        r = reward.to(device=mdp.device, dtype=torch.float64)  # keeps the autograd graph
    else:
        r = torch.as_tensor(np.asarray(reward, dtype=np.float64), device=mdp.device)
    if r.shape != (mdp.num_pairs,):
        raise ValueError(
            f"reward: expected shape ({mdp.num_pairs},) (one value per state-action pair), got "
            f"{tuple(r.shape)}"
        )
    if not bool(torch.isfinite(r).all()):
        raise ValueError("reward: contains NaN or inf")
    return r


def _newton_soft_q(
    mdp: StructuredMDP, reward: np.ndarray, gamma: float, tol: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray]:
    """Discounted soft Bellman fixed point by soft policy iteration (numpy). Returns (Q, pi)."""
    S = mdp.num_states
    ps = mdp.pair_state.cpu().numpy()
    tp, tn = mdp.trans_pair.cpu().numpy(), mdp.trans_next.cpu().numpy()
    tv = mdp.trans_prob.cpu().numpy()
    eye = sp.identity(S, format="csc")

    def backup(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Q = reward + gamma * np.bincount(tp, weights=tv * V[tn], minlength=len(reward))
        m = np.full(S, -np.inf)
        np.maximum.at(m, ps, Q)
        return Q, m + np.log(np.bincount(ps, weights=np.exp(Q - m[ps]), minlength=S))

    V = np.zeros(S)
    resid, bound = np.inf, tol
    for it in range(1, max_iter + 1):
        Q, BV = backup(V)
        resid = float(np.abs(BV - V).max())
        # relative (scale-aware) tolerance: float64 cannot resolve a residual much below
        # eps * |V| / (1 - gamma), so an absolute 1e-10 fails once values reach ~1e3
        bound = tol * max(1.0, float(np.abs(BV).max()))
        if resid <= bound:
            logger.debug("soft policy iteration: residual %.2e after %d iterations", resid, it)
            return Q, np.exp(Q - BV[ps])
        log_pi = Q - BV[ps]
        pi = np.exp(log_pi)
        b = np.bincount(ps, weights=pi * (reward - log_pi), minlength=S)
        V_new = _solve(eye - gamma * _soft_transition(mdp, pi), b)
        if not np.all(np.isfinite(V_new)):  # numerically singular: fall back to a plain backup
            V_new = BV
        V = V_new
    raise RuntimeError(
        f"soft_value_iteration: Bellman residual {resid:.3g} > tol * max(1, max|V|) = {bound:.3g} "
        f"after {max_iter} soft policy iterations"
    )


class _SoftQ(torch.autograd.Function):
    """Discounted soft Q (P,) as a function of the reward (P,), differentiated implicitly.

    At the fixed point ``dQ = dR + gamma T Pi dQ`` (``Pi[s, p] = pi(p) [state(p) = s]``), so the
    vector-Jacobian product ``y = (I - gamma T Pi)^-T g`` is ``y = g + gamma pi * z[state]`` with
    ``(I - gamma P_pi^T) z = T^T g``: one sparse solve.
    """

    @staticmethod
    def forward(
        ctx: Any,
        reward: torch.Tensor,
        mdp: StructuredMDP,
        gamma: float,
        tol: float,
        max_iter: int,
    ) -> torch.Tensor:
        Q, pi = _newton_soft_q(mdp, reward.detach().cpu().numpy(), gamma, tol, max_iter)
        ctx.mdp, ctx.gamma, ctx.pi = mdp, gamma, pi
        return torch.as_tensor(Q, dtype=reward.dtype, device=reward.device)

    @staticmethod
    def backward(ctx: Any, grad_q: torch.Tensor) -> tuple[torch.Tensor, None, None, None, None]:
        mdp, gamma, pi = ctx.mdp, ctx.gamma, ctx.pi
        g = grad_q.detach().cpu().numpy().astype(np.float64)
        if gamma == 0.0:
            return grad_q, None, None, None, None
        tp, tn = mdp.trans_pair.cpu().numpy(), mdp.trans_next.cpu().numpy()
        rhs = np.bincount(
            tn, weights=mdp.trans_prob.cpu().numpy() * g[tp], minlength=mdp.num_states
        )
        A = sp.identity(mdp.num_states, format="csc") - gamma * _soft_transition(mdp, pi).T.tocsc()
        z = _solve(A, rhs)
        y = g + gamma * pi * z[mdp.pair_state.cpu().numpy()]
        return torch.as_tensor(y, dtype=grad_q.dtype, device=grad_q.device), None, None, None, None


# ---------------------------------------------------------------------------- public maths
def soft_value_iteration(
    mdp: StructuredMDP,
    reward: torch.Tensor,
    *,
    discount: float | None = None,
    horizon: int | None = None,
    tol: float = 1e-10,
    max_iter: int = 200,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Soft (log-sum-exp) value iteration of maximum causal entropy (Ziebart et al. 2008, 2010).

    Discounted, stationary (``horizon`` resolves to ``None``; the gridworld's case, matching how
    SAL's expert is defined): the fixed point of

        Q[p] = R[p] + gamma sum_s' T(p, s') V[s'],     V[s] = log sum_{p in pairs(s)} exp Q[p],

    found by soft policy iteration (Newton's method; see the module docstring) until the Bellman
    residual ``max_s |logsumexp(Q)[s] - V[s]| <= tol * max(1, max_s |logsumexp(Q)[s]|)``
    (relative to the values' scale), so ``|V - V*| <= tol max(1, |V|_inf) / (1 - gamma)``.

    Finite horizon H: time-indexed ``V[H] = 0``, ``Q[t] = R + gamma T V[t+1]``,
    ``V[t] = logsumexp Q[t]`` for ``t = H-1, ..., 0`` (exact; ``tol`` and ``max_iter`` unused).

    Only valid actions enter the log-sum-exp (pairs of each state, ``mdp.state_ptr``).

    Args:
        mdp: the MDP (its transitions; ``initial`` is not used).
        reward: per-pair reward ``R[p]``, shape (P,).
        discount: ``gamma``; ``None`` for ``mdp.discount``.
        horizon: ``None`` for ``mdp.horizon`` (``None`` there means discounted).
        tol: relative Bellman-residual tolerance of the discounted solver (scaled by
            ``max(1, max |V|)``).
        max_iter: soft policy iterations allowed (Newton converges in a handful).

    Returns:
        ``(Q, V, log_policy)``: discounted (P,), (S,), (P,); finite horizon (H, P), (H, S),
        (H, P) indexed ``[t, ...]``. ``log_policy[p] = Q[p] - V[state(p)]``. Differentiable in
        ``reward`` (implicit differentiation at the discounted fixed point).

    Raises:
        ValueError: for a reward of the wrong shape, a bad discount/horizon or ``tol <= 0``.
        RuntimeError: if the discounted solver does not reach ``tol`` within ``max_iter``.
    """
    r = _check_reward(mdp, reward)
    gamma, H = resolve_objective(mdp, discount, horizon)
    if not (tol > 0 and np.isfinite(tol)):
        raise ValueError(f"tol: expected a positive number, got {tol}")
    max_iter = check_positive_int("max_iter", max_iter)
    ps = mdp.pair_state
    if H is None:
        Q = cast(  # torch stubs: Function.apply is untyped
            torch.Tensor,
            _SoftQ.apply(r, mdp, gamma, float(tol), int(max_iter)),  # type: ignore[no-untyped-call]
        )
        V = segment_logsumexp(mdp, Q)
        return Q, V, Q - V[ps]
    V_next = r.new_zeros(mdp.num_states)
    Qs, Vs = [], []
    for _ in range(H):
        Q = r + gamma * mdp.expected_next(V_next)
        V_next = segment_logsumexp(mdp, Q)
        Qs.append(Q)
        Vs.append(V_next)
    Q, V = torch.stack(Qs[::-1]), torch.stack(Vs[::-1])
    return Q, V, Q - V[:, ps]


def mce_occupancy(
    mdp: StructuredMDP, log_policy: torch.Tensor, *, discount: float | None = None
) -> torch.Tensor:
    """Discounted state-action visitation ``D[p]`` of a stochastic policy from ``mu0``.

    Stationary ``log_policy`` (P,): ``d = mu0 + gamma P_pi^T d`` solved exactly (sparse LU), with
    ``P_pi[s, s'] = sum_{p in pairs(s)} pi(p) T(p, s')``, then ``D[p] = pi(p) d[state(p)]``.
    Time-indexed ``log_policy`` (H, P) (finite horizon): ``d_0 = mu0``,
    ``d_{t+1} = P_{pi_t}^T d_t``, ``D = sum_{t<H} gamma^t pi_t d_t[state]``. This is the forward
    pass of Ziebart et al. (2008), Algorithm 1, over pairs. ``sum_p D[p] = |mu0| / (1 - gamma)``
    (discounted) or ``|mu0| sum_{t<H} gamma^t``.

    Args:
        mdp: the MDP (transitions and ``initial``).
        log_policy: (P,) or (H, P) log action probabilities, normalised over each state's pairs.
        discount: ``gamma``; ``None`` for ``mdp.discount``.

    Returns:
        (P,) float64 visitation (a constant: not differentiable).

    Raises:
        ValueError: for a wrong shape, a policy not normalised per state, or a bad discount.
    """
    lp = torch.as_tensor(log_policy, dtype=torch.float64).detach()
    if lp.dim() not in (1, 2) or lp.shape[-1] != mdp.num_pairs:
        raise ValueError(
            f"log_policy: expected shape ({mdp.num_pairs},) or (H, {mdp.num_pairs}), got "
            f"{tuple(lp.shape)}"
        )
    H = None if lp.dim() == 1 else lp.shape[0]
    gamma = (
        resolve_objective(mdp, discount, H)[0]
        if H is not None
        else _resolve_discounted(mdp, discount)
    )
    pi = torch.exp(lp).cpu().numpy().reshape(-1, mdp.num_pairs)
    ps = mdp.pair_state.cpu().numpy()
    sums = np.stack([np.bincount(ps, weights=row, minlength=mdp.num_states) for row in pi])
    if np.abs(sums - 1).max() > 1e-6:
        bad_t, bad_s = np.unravel_index(np.argmax(np.abs(sums - 1)), sums.shape)
        raise ValueError(
            f"log_policy: action probabilities of state {bad_s}"
            f"{f' at t = {bad_t}' if H is not None else ''} sum to {sums[bad_t, bad_s]:.6g}, "
            "expected 1"
        )
    mu0 = mdp.initial.cpu().numpy()
    if H is None:
        A = (
            sp.identity(mdp.num_states, format="csc")
            - gamma * _soft_transition(mdp, pi[0]).T.tocsc()
        )
        D = pi[0] * _solve(A, mu0)[ps]
    else:
        D, d = np.zeros(mdp.num_pairs), mu0.copy()
        for t in range(H):
            D += gamma**t * pi[t] * d[ps]
            d = _soft_transition(mdp, pi[t]).T @ d
    return torch.as_tensor(D, dtype=torch.float64, device=mdp.device)


def _resolve_discounted(mdp: StructuredMDP, discount: float | None) -> float:
    gamma = mdp.discount if discount is None else float(discount)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"discount: expected gamma in [0, 1) for a stationary policy, got {gamma}")
    return gamma
