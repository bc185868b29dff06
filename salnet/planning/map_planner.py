"""The model-consistent (MAP) planner: the policy SAL's own model finds most likely.

SAL (Boularias, Kroemer & Peters 2012) scores a deterministic stationary policy by Eq. 4,

    F(pi) = sum_s mu0(s) V^pi(s) + sum_{e=(i,j)} w_e [pi(i) == pi(j)],                   (M1)

(``sum_s mu0(s) V^pi(s) = sum_s mu^pi(s) R(s, pi(s))``, the occupancy form of Eq. 4), while
Algorithm 2 trades ``w_e`` against *unweighted* per-step Q-values. A change of action at ``s``
moves the return part of (M1) by the occupancy-weighted advantage ``d^pi(s) A^pi(s, a)``
(performance-difference lemma), so Algorithm 2 effectively applies the learned edge weights
``1 / d(s)`` times too strongly. :class:`MAPPlanner` maximises (M1) itself:

* **objective**: (M1) for the discounted objective (:meth:`MAPPlanner.plan_stationary`,
  ``V^pi = (I - gamma P_pi)^-1 r_pi``), and its finite-horizon analogue over *stationary* policies
  for :meth:`MAPPlanner.plan` (``V^pi = V^0`` of ``V^H = 0, V^t = r_pi + gamma P_pi V^{t+1}``;
  the same score the finite-horizon likelihood uses; in a layered MDP such as the grasp MDP a
  stationary policy is as general as a non-stationary one). ``mu0`` is ``mdp.initial``.
* **improvement step** (policy iteration on (M1)): with the exact first-order gain
  ``g(s, a) = d^pi(s) A^pi(s, a)`` (discounted: ``d = (I - gamma P_pi^T)^-1 mu0``; finite horizon:
  ``g(s, a) = sum_t gamma^t mu_t^pi(s) A_t^pi(s, a)``), the surrogate
  ``sum_s g(s, pi'(s)) + sum_e w_e [pi'(i) == pi'(j)]`` is maximised by alpha-expansion
  (:func:`salnet.planning.mrf.alpha_expansion`, started from ``pi``), which is within the Potts
  factor 2 of the surrogate's optimum (BVZ 2001, Theorem 6.1; exact with two actions). The
  surrogate equals ``F(pi') - F(pi)`` up to the change of occupancy ``d^{pi'} - d^pi``, so the
  proposal is **accepted only if the exact score (M1) rises**. Otherwise the changes of the
  proposal are tried in halving prefixes (ordered by their one-state surrogate gain), then the
  ``single_moves`` best one-state moves; each is accepted only if the exact score rises.
* **monotone and finite**: every accepted step raises (M1) by more than a relative ``1e-12``, so
  no policy repeats and the loop ends. It stops when no tried move raises the score, or after
  ``max_iters`` steps.
* **several expert-free starts**: ``"greedy"`` (the ``lambda = 0`` optimum: policy iteration,
  or the first decision of the finite-horizon greedy plan), ``"algorithm2"`` (stationary
  Algorithm 2, or the first decision of Algorithm 2's plan) and ``"reward"`` ((A2.2) labelling of
  the immediate reward). The best final score wins (ties: the first start in ``starts``), so the
  result is never below the score of any start, e.g. the greedy policy's. Everything is
  deterministic (ties go to the lowest action, as in :mod:`salnet.planning.planners`).

The results carry ``score`` (M1 of the returned policy), ``start_scores`` (M1 of each start) and
``replaced_score``: the score of the start the returned policy was improved from.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from salnet.model.mdp import StructuredMDP
from salnet.planning.mrf import alpha_expansion
from salnet.planning.planners import (
    PLANNERS,
    AlphaExpansionPlanner,
    GreedyPlanner,
    Planner,
    PlanResult,
    StationaryPlanResult,
    _energy,
    _Problem,
)

logger = logging.getLogger(__name__)

__all__ = [
    "MAP_STARTS",
    "MAPPlanner",
    "RescaledAlphaExpansionPlanner",
    "model_score",
    "per_step_edge_weights",
]

MAP_STARTS = ("greedy", "algorithm2", "reward")
# An accepted step must raise the exact score by more than this, relative to its magnitude.
_RISE_RTOL = 1e-12


@dataclass(frozen=True)
class _Eval:
    """Exact evaluation of one stationary policy (pairs ``pi``) under (M1)."""

    score: float
    gain: np.ndarray  # (P,) first-order gain g(s, a) of switching state(p) to pair p
    values: np.ndarray  # (S,) discounted V^pi, or (H + 1, S) V^t for a finite horizon
    q: np.ndarray | None  # (H, P) Q^t for a finite horizon, else None


class _Scorer:
    """Evaluates (M1) and its first-order gains exactly for the MDP of a planning problem."""

    def __init__(
        self, mdp: StructuredMDP, prob: _Problem, gamma: float, horizon: int | None
    ) -> None:
        self.prob, self.gamma, self.horizon = prob, gamma, horizon
        self.mu0 = mdp.initial.detach().cpu().numpy().astype(np.float64)
        self.S, self.A = mdp.num_states, mdp.num_actions
        self.keys = mdp.pair_keys.cpu().numpy()
        e = prob.edges
        keep = prob.weights > 0
        self._node = np.concatenate([e[keep, 0], e[keep, 1]])
        self._other = np.concatenate([e[keep, 1], e[keep, 0]])
        self._w = np.concatenate([prob.weights[keep], prob.weights[keep]])
        self._eye = sp.identity(self.S, format="csc")

    def structure(self, pi: np.ndarray) -> float:
        a = self.prob.pair_action[pi]
        agree = a[self.prob.edge_i] == a[self.prob.edge_j]
        return float(self.prob.weights[agree].sum())

    def local_structure(self, pi: np.ndarray) -> np.ndarray:
        """(P,) change of the structure term when only state(p) switches to pair p."""
        prob = self.prob
        out = np.zeros(len(prob.reward))
        if len(self._node):
            key = self._node * self.A + prob.pair_action[pi[self._other]]
            idx = np.minimum(np.searchsorted(self.keys, key), len(self.keys) - 1)
            hit = self.keys[idx] == key
            np.add.at(out, idx[hit], self._w[hit])
        return out - out[pi][prob.pair_state]

    def evaluate(self, pi: np.ndarray) -> _Eval:
        prob, g = self.prob, self.gamma
        r_pi = prob.reward[pi]
        p_pi = prob.trans[pi]
        if self.horizon is None:
            lu = spla.splu((self._eye - g * p_pi).tocsc())
            v = lu.solve(r_pi)
            d = lu.solve(self.mu0, trans="T")
            q = prob.reward + g * (prob.trans @ v)
            gain = d[prob.pair_state] * (q - v[prob.pair_state])
            return _Eval(float(self.mu0 @ v) + self.structure(pi), gain, v, None)
        H = self.horizon
        vs = np.zeros((H + 1, self.S))
        qs = np.empty((H, len(prob.reward)))
        for t in range(H - 1, -1, -1):
            qs[t] = prob.reward + g * (prob.trans @ vs[t + 1])
            vs[t] = qs[t][pi]
        gain = np.zeros(len(prob.reward))
        mu, p_t = self.mu0.copy(), p_pi.T.tocsr()
        for t in range(H):
            gain += (g**t) * mu[prob.pair_state] * (qs[t] - vs[t][prob.pair_state])
            mu = p_t @ mu
        return _Eval(float(self.mu0 @ vs[0]) + self.structure(pi), gain, vs, qs)


def _rises(new: float, old: float) -> bool:
    return new > old + _RISE_RTOL * max(1.0, abs(old))


class MAPPlanner(Planner):
    """Maximises SAL's own policy score (M1) over deterministic stationary policies.

    See the module docstring for the objective, the improvement step and its guarantee.

    Args:
        backend, max_cycles: alpha-expansion options (see :func:`~salnet.planning.mrf.alpha_expansion`).
        max_iters: maximum accepted improvement steps per start.
        starts: names from :data:`MAP_STARTS`, tried in order.
        single_moves: one-state moves tried (best first-order gain first) when the MRF step and
            its prefixes do not raise the score.
        discount: planning ``gamma``; default the MDP's own (the discount the model was learned
            with, which makes (M1) the likelihood's score).
    """

    name = "map"

    def __init__(
        self,
        backend: str = "pymaxflow",
        max_cycles: int = 100,
        max_iters: int = 200,
        starts: Sequence[str] = MAP_STARTS,
        single_moves: int = 16,
        *,
        discount: float | None = None,
    ) -> None:
        super().__init__(discount=discount)
        starts = tuple(starts) if not isinstance(starts, str) else (starts,)
        bad = [s for s in starts if s not in MAP_STARTS]
        if not starts or bad:
            raise ValueError(f"starts: expected a non-empty subset of {MAP_STARTS}, got {starts!r}")
        for name, value in (
            ("max_iters", max_iters),
            ("max_cycles", max_cycles),
            ("single_moves", single_moves),
        ):
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, np.integer))
                or value < (0 if name == "single_moves" else 1)
            ):
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        self.backend, self.max_cycles = backend, int(max_cycles)
        self.max_iters, self.starts, self.single_moves = int(max_iters), starts, int(single_moves)
        # the inner solver is used by the (A2.2) steps; validate the backend now
        AlphaExpansionPlanner(backend=backend, max_cycles=max_cycles)

    def __repr__(self) -> str:
        return (
            f"MAPPlanner(backend={self.backend!r}, max_cycles={self.max_cycles}, "
            f"max_iters={self.max_iters}, starts={self.starts}, discount={self.discount})"
        )

    def _solve(self, scores, edges, weights, init):
        return alpha_expansion(
            scores, edges, weights, init=init, backend=self.backend, max_cycles=self.max_cycles
        )

    # ---------------------------------------------------------------- starts and ascent
    def _start_policies(
        self, mdp, reward, edge_weights, prob: _Problem, gamma: float, horizon: int | None
    ) -> list[tuple[str, np.ndarray]]:
        out = []
        for name in self.starts:
            if name == "reward":
                pi = self._label(prob, prob.reward, None)
            else:
                cls = GreedyPlanner if name == "greedy" else AlphaExpansionPlanner
                kw = (
                    {}
                    if name == "greedy"
                    else {"backend": self.backend, "max_cycles": self.max_cycles}
                )
                planner = cls(discount=gamma, **kw)
                if horizon is None:
                    actions = planner.plan_stationary(mdp, reward, edge_weights).policy
                else:
                    actions = planner.plan(mdp, reward, edge_weights, horizon).policy[0]
                pi = mdp.policy_pairs(actions.cpu()).cpu().numpy()
            out.append((name, pi))
        return out

    def _ascend(self, scorer: _Scorer, pi: np.ndarray) -> tuple[np.ndarray, _Eval, int]:
        """Monotone ascent of (M1) from pairs ``pi``; returns (pairs, evaluation, steps)."""
        prob = scorer.prob
        cur = scorer.evaluate(pi)
        steps = 0
        while steps < self.max_iters:
            local = scorer.local_structure(pi)
            proposal = self._label(prob, cur.gain, pi)
            candidates: list[np.ndarray] = []
            changed = np.flatnonzero(proposal != pi)
            if len(changed):
                candidates.append(proposal)
                order = changed[np.argsort(-(cur.gain + local)[proposal[changed]], kind="stable")]
                k = len(order) // 2
                while k >= 1:
                    cand = pi.copy()
                    cand[order[:k]] = proposal[order[:k]]
                    candidates.append(cand)
                    k //= 2
            if self.single_moves:
                one = cur.gain + local
                one[pi] = -np.inf
                top = np.argsort(-one, kind="stable")[: self.single_moves]
                for p in top[one[top] > 0]:
                    cand = pi.copy()
                    cand[prob.pair_state[p]] = p
                    candidates.append(cand)
            for cand in candidates:
                ev = scorer.evaluate(cand)
                if _rises(ev.score, cur.score):
                    pi, cur = cand, ev
                    steps += 1
                    break
            else:
                break
        return pi, cur, steps

    def _run(self, mdp, reward, edge_weights, horizon: int | None):
        prob, gamma = self._setup(mdp, reward, edge_weights)
        if horizon is None and not gamma < 1.0:
            raise ValueError(f"discount: plan_stationary needs gamma < 1, got {gamma}")
        self._check_value_range(prob, gamma, horizon)
        scorer = _Scorer(mdp, prob, gamma, horizon)
        best = None
        start_scores: dict[str, float] = {}
        for name, pi0 in self._start_policies(mdp, reward, edge_weights, prob, gamma, horizon):
            start_scores[name] = scorer.evaluate(pi0).score
            pi, ev, steps = self._ascend(scorer, pi0)
            logger.debug(
                "map start %s: %.9g -> %.9g in %d steps", name, start_scores[name], ev.score, steps
            )
            if best is None or _rises(ev.score, best[1].score):
                best = (pi, ev, steps, start_scores[name])
        return prob, gamma, best, start_scores

    # ---------------------------------------------------------------- public API
    def plan(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        horizon: int | None = None,
    ) -> PlanResult:
        """The stationary policy maximising the finite-horizon score (M1), repeated H times.

        Args and Raises: as :meth:`Planner.plan`.

        Returns:
            :class:`~salnet.planning.planners.PlanResult` with ``policy`` (H, S) (every row the
            same stationary policy), ``values`` (H + 1, S) its ``V^t``, ``energies`` (H,) the
            (A2.2) objective of each row, and ``score``, ``replaced_score``, ``start_scores``.
        """
        begin = time.perf_counter()
        H = self._check_horizon(mdp, horizon)
        prob, _, (pi, ev, _, replaced), start_scores = self._run(mdp, reward, edge_weights, H)
        energies = np.array([_energy(prob, ev.q[t], pi) for t in range(H)])
        device = mdp.device
        return PlanResult(
            policy=torch.as_tensor(np.tile(prob.pair_action[pi], (H, 1)), device=device),
            values=torch.as_tensor(ev.values, device=device),
            energies=torch.as_tensor(energies, device=device),
            seconds=time.perf_counter() - begin,
            score=ev.score,
            replaced_score=replaced,
            start_scores=start_scores,
        )

    def plan_stationary(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        *,
        max_iters: int | None = None,
    ) -> StationaryPlanResult:
        """The stationary policy maximising the discounted score (M1).

        Args:
            mdp, reward, edge_weights: as in :meth:`Planner.plan`.
            max_iters: overrides the constructor's ``max_iters`` for this call.

        Returns:
            :class:`~salnet.planning.planners.StationaryPlanResult`; ``converged`` is whether
            the ascent stopped because no tried move raised the score (not at ``max_iters``);
            ``energies`` holds the score (M1) of the returned policy.

        Raises:
            ValueError: as in :meth:`Planner.plan`, or if the planning discount is not below 1.
        """
        begin = time.perf_counter()
        saved = self.max_iters
        if max_iters is not None:
            if (
                isinstance(max_iters, bool)
                or not isinstance(max_iters, (int, np.integer))
                or (max_iters < 1)
            ):
                raise ValueError(f"max_iters: expected an integer >= 1, got {max_iters!r}")
            self.max_iters = int(max_iters)
        try:
            prob, _, (pi, ev, steps, replaced), start_scores = self._run(
                mdp, reward, edge_weights, None
            )
        finally:
            self.max_iters = saved
        device = mdp.device
        return StationaryPlanResult(
            policy=torch.as_tensor(prob.pair_action[pi], device=device),
            values=torch.as_tensor(ev.values, device=device),
            energies=torch.as_tensor(np.array([ev.score]), device=device),
            iterations=steps,
            converged=steps < (self.max_iters if max_iters is None else int(max_iters)),
            seconds=time.perf_counter() - begin,
            score=ev.score,
            replaced_score=replaced,
            start_scores=start_scores,
        )


def model_score(
    mdp: StructuredMDP,
    policy: Any,
    reward: Any,
    edge_weights: Any,
    *,
    horizon: int | None = None,
    discount: float | None = None,
) -> float:
    """The exact score (M1) of a deterministic stationary policy (S,) of actions.

    Args:
        mdp: the MDP (its ``initial`` is ``mu0``).
        policy: (S,) actions.
        reward: (P,) per-pair reward; edge_weights: (E,) structure weights.
        horizon: finite horizon H; default ``mdp.horizon`` (``None``: discounted).
        discount: default ``mdp.discount``.
    """
    planner = MAPPlanner(discount=discount)
    prob, gamma = planner._setup(mdp, reward, edge_weights)
    H = mdp.horizon if horizon is None else horizon
    if H is None and not gamma < 1.0:
        raise ValueError(f"discount: the discounted score needs gamma < 1, got {gamma}")
    pi = mdp.policy_pairs(policy).cpu().numpy()
    return _Scorer(mdp, prob, gamma, H).evaluate(pi).score


# --------------------------------------------------------------------------- lambda rescaling
def _stationary_occupancy(
    mdp: StructuredMDP, pi: np.ndarray, prob: _Problem, gamma: float, horizon: int | None
) -> np.ndarray:
    mu0 = mdp.initial.detach().cpu().numpy().astype(np.float64)
    p_pi = prob.trans[pi]
    if horizon is None:
        A = (sp.identity(mdp.num_states, format="csc") - gamma * p_pi).T.tocsc()
        return np.atleast_1d(spla.spsolve(A, mu0))
    d, mu, p_t = np.zeros_like(mu0), mu0.copy(), p_pi.T.tocsr()
    for t in range(horizon):
        d += gamma**t * mu
        mu = p_t @ mu
    return d


def per_step_edge_weights(
    mdp: StructuredMDP,
    edge_weights: Any,
    policy: Any,
    *,
    discount: float | None = None,
    horizon: int | None = None,
    min_occupancy: float = 1.0,
) -> torch.Tensor:
    """Learned edge weights converted to Algorithm 2's per-step scale.

    In the model (M1) a change of action at ``s`` moves the return by ``d(s) A(s, a)``
    (occupancy times advantage) and the structure term by the weights of the edges at ``s``;
    Algorithm 2 (A2.2) trades the same weights against per-step Q-values, i.e. against ``A``
    alone. Dividing each weight by the occupancy of its endpoints puts it on Algorithm 2's scale:

        w'_e = w_e / max(d(i), d(j), min_occupancy * mean_s d(s)),      e = (i, j),

    with ``d = sum_t gamma^t mu_t`` the occupancy of ``policy`` under ``mdp.initial`` (the
    discounted occupancy when ``horizon`` is ``None``). The larger endpoint occupancy is used
    because the endpoint whose return the edge can cost most is the more visited one (the other
    endpoint simply follows it in the model). The floor (default: the mean occupancy) keeps
    edges between rarely visited states from dominating: Algorithm 2 labels *every* state at
    every step, and dividing by near-zero occupancies chains whole regions into one action
    (measured once on slippery FrozenLake 4x4 with SAL's learned weights, horizon 100: a floor
    of 1e-3 or 0.1 x the mean gave an expected return of 0, the mean 0.652).

    Args:
        mdp: the MDP; edge_weights: (E,) non-negative learned weights.
        policy: (S,) actions whose occupancy is used (the expert's, or a planned policy's).
        discount, horizon: the objective of the occupancy (default the MDP's own).
        min_occupancy: floor, relative to the mean occupancy (> 0).

    Returns:
        (E,) float64 tensor of per-step weights.
    """
    if not (isinstance(min_occupancy, (int, float)) and min_occupancy > 0):
        raise ValueError(f"min_occupancy: expected a number > 0, got {min_occupancy!r}")
    planner = AlphaExpansionPlanner(discount=discount)
    prob, gamma = planner._setup(mdp, torch.zeros(mdp.num_pairs, dtype=torch.float64), edge_weights)
    H = mdp.horizon if horizon is None else horizon
    if H is None and not gamma < 1.0:
        raise ValueError(f"discount: a discounted occupancy needs gamma < 1, got {gamma}")
    pi = mdp.policy_pairs(policy).cpu().numpy()
    d = _stationary_occupancy(mdp, pi, prob, gamma, H)
    e = prob.edges
    floor = min_occupancy * max(float(d.mean()), 1e-300)
    d_e = np.maximum(np.maximum(d[e[:, 0]], d[e[:, 1]]), floor)
    return torch.as_tensor(prob.weights / d_e, device=mdp.device)


class RescaledAlphaExpansionPlanner(AlphaExpansionPlanner):
    """Algorithm 2 with the learned edge weights put on its per-step scale first.

    The weights are divided by the occupancy of their endpoints (:func:`per_step_edge_weights`)
    under the greedy (``lambda = 0``) policy of the MDP's own objective (``mdp.discount``,
    ``mdp.horizon``: for the gridworld test MDPs the discounted occupancy at 0.95), then
    Algorithm 2 plans as :class:`~salnet.planning.planners.AlphaExpansionPlanner`.

    Args:
        min_occupancy: see :func:`per_step_edge_weights`.
        backend, max_cycles, discount: see :class:`AlphaExpansionPlanner`.
    """

    name = "alpha_expansion_rescaled"

    def __init__(
        self,
        backend: str = "pymaxflow",
        max_cycles: int = 100,
        min_occupancy: float = 1.0,
        *,
        discount: float | None = None,
    ) -> None:
        super().__init__(backend=backend, max_cycles=max_cycles, discount=discount)
        if not (isinstance(min_occupancy, (int, float)) and min_occupancy > 0):
            raise ValueError(f"min_occupancy: expected a number > 0, got {min_occupancy!r}")
        self.min_occupancy = float(min_occupancy)

    def rescale(self, mdp: StructuredMDP, reward: Any, edge_weights: Any) -> torch.Tensor:
        """The per-step weights this planner plans with (E,)."""
        greedy = GreedyPlanner()  # the MDP's own objective
        if mdp.horizon is None:
            policy = greedy.plan_stationary(mdp, reward, edge_weights).policy
        else:
            policy = greedy.plan(mdp, reward, edge_weights).policy[0]
        return per_step_edge_weights(mdp, edge_weights, policy, min_occupancy=self.min_occupancy)

    def plan(self, mdp, reward, edge_weights, horizon=None) -> PlanResult:
        return super().plan(mdp, reward, self.rescale(mdp, reward, edge_weights), horizon)

    def plan_stationary(self, mdp, reward, edge_weights, *, max_iters: int = 100):
        return super().plan_stationary(
            mdp, reward, self.rescale(mdp, reward, edge_weights), max_iters=max_iters
        )


PLANNERS["map"] = MAPPlanner
PLANNERS["alpha_expansion_rescaled"] = RescaledAlphaExpansionPlanner
