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
  ``"init"`` (not a default start) is a warm start from a given policy (``init=`` of
  :meth:`MAPPlanner.plan_stationary`; the greedy start when none is given): the planned
  learning loop passes its previous round's plan (:class:`salnet.api.PlannerInTheLoop`).

* **fast exact evaluation** (discounted objective): one sparse LU of ``I - gamma P_pi`` per
  accepted policy, without pivoting (the matrix is strictly row diagonally dominant for
  ``gamma < 1``); a candidate changing the states ``C`` (k,) is scored exactly against it by the
  rank-k (Sherman-Morrison-Woodbury) update ``mu0 . (V' - V) = d_C^T K^-1 a_C``,
  ``K = I_k - gamma D M[:, C]`` (``D`` the changed transition rows, ``a_C`` the advantages
  ``A^pi(s, pi'(s))``; the performance-difference form ``sum_s d'(s) A^pi(s, pi'(s))`` with
  ``d'_C = K^-T d_C``). ``ascent="path"`` (default) uses it to reject small candidates without
  refactorising and otherwise re-solves, so its steps are those of re-solving every candidate;
  ``ascent="batched"`` grows each accepted move by further exact moves on one factorisation.
  A later start that reaches a policy on an earlier start's path reuses the rest of that path.

The results carry ``score`` (M1 of the returned policy), ``start_scores`` (M1 of each start) and
``replaced_score``: the score of the start the returned policy was improved from.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from salnet.model.mdp import StructuredMDP
from salnet.planning.mrf import PottsGraph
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
    "MAP_ASCENTS",
    "MAP_STARTS",
    "MAP_WARM_START",
    "MAPPlanner",
    "RescaledAlphaExpansionPlanner",
    "model_score",
    "per_step_edge_weights",
]

MAP_STARTS = ("greedy", "algorithm2", "reward")
#: The warm start: the policy given as ``init`` to :meth:`MAPPlanner.plan_stationary` /
#: :meth:`MAPPlanner.plan` (e.g. the planned loop's previous plan); ``"greedy"`` without one.
#: Not among the default starts.
MAP_WARM_START = "init"
MAP_ASCENTS = ("path", "batched")
# An accepted step must raise the exact score by more than this, relative to its magnitude.
_RISE_RTOL = 1e-12
# Largest change set scored by a rank-k update of the current factorisation (discounted
# objective). One column of M costs ~1/12 of a factorisation on 10^3-10^4-state grids, but the
# columns are shared by the nested prefixes (64, 32, ..., 1) and the single moves of a step, so
# the path ascent rejects candidates of up to 64 states this way (measured: 8 took 1.2-1.7x as
# many factorisations and more time at 10x25-50x50); the batched ascent grows sets of up to
# _WOODBURY_MAX states one column at a time.
_WOODBURY_MAX = 64
_PATH_WOODBURY_MAX = 64
# A rank-k score must fall below the acceptance threshold by more than this (relative to the
# magnitude of the terms) for the candidate to be rejected without re-solving.
_UPDATE_RTOL = 1e-12
# A batch stops growing after this many consecutive extensions that do not raise the score.
_EXTEND_PATIENCE = 8
_FRONT = True


@dataclass(frozen=True)
class _Eval:
    """Exact evaluation of one stationary policy (pairs ``pi``) under (M1)."""

    score: float
    gain: np.ndarray  # (P,) first-order gain g(s, a) of switching state(p) to pair p
    values: np.ndarray  # (S,) discounted V^pi, or (H + 1, S) V^t for a finite horizon
    q: np.ndarray  # (H, P) Q^t for a finite horizon, else (P,) discounted Q^pi
    occupancy: np.ndarray | None = None  # (S,) discounted d^pi = (I - gamma P_pi^T)^-1 mu0
    lu: Any = None  # SuperLU of I - gamma P_pi (discounted), reused by the rank-k updates
    ret: float = 0.0  # mu0 . V^pi, the return part of the score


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
        ne = int(keep.sum())
        self.adjacency = (
            sp.csr_matrix((self._w, (self._node, self._other)), shape=(self.S, self.S))
            if ne
            else sp.csr_matrix((self.S, self.S))
        )
        # I - gamma P_pi is strictly diagonally dominant by rows when gamma * (largest row sum
        # of T) < 1 (always for gamma < 1: the rows are distributions), so Gaussian elimination
        # needs no pivoting and the symmetric-pattern ordering applies (about 2x sparser
        # factors on grids than the default column ordering with partial pivoting).
        rowsum = float(np.asarray(prob.trans.sum(axis=1)).max(initial=0.0))
        self._lu_options: dict[str, Any] = (
            {
                "permc_spec": "MMD_AT_PLUS_A",
                "diag_pivot_thresh": 0.0,
                "options": {"SymmetricMode": True},
            }
            if horizon is None and gamma * rowsum < 1.0
            else {}
        )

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

    def value(self, pi: np.ndarray) -> tuple[float, Any, np.ndarray]:
        """Discounted objective: the exact score (M1) of ``pi``, its factorisation and ``V^pi``
        (the first half of :meth:`evaluate`; :meth:`complete` finishes it)."""
        prob = self.prob
        lu = spla.splu((self._eye - self.gamma * prob.trans[pi]).tocsc(), **self._lu_options)
        v = lu.solve(prob.reward[pi])
        return float(self.mu0 @ v) + self.structure(pi), lu, v

    def complete(self, pi: np.ndarray, score: float, lu: Any, v: np.ndarray) -> _Eval:
        """The :meth:`evaluate` of ``pi`` from :meth:`value`'s result (same arithmetic)."""
        prob = self.prob
        d = lu.solve(self.mu0, trans="T")
        q = prob.reward + self.gamma * (prob.trans @ v)
        gain = d[prob.pair_state] * (q - v[prob.pair_state])
        return _Eval(score, gain, v, q, d, lu, float(self.mu0 @ v))

    def evaluate(self, pi: np.ndarray) -> _Eval:
        prob, g = self.prob, self.gamma
        if self.horizon is None:
            return self.complete(pi, *self.value(pi))
        p_pi = prob.trans[pi]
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
        ret = float(self.mu0 @ vs[0])
        return _Eval(ret + self.structure(pi), gain, vs, qs, None, None, ret)

    @staticmethod
    def columns(cur: _Eval, states: list[int], cols: dict[int, np.ndarray]) -> None:
        """Adds the columns ``M[:, s]`` of ``M = (I - gamma P_pi)^-1`` for ``states`` to ``cols``
        (solves with the factorisation of ``cur``; one right-hand side per call: SuperLU's
        multi-right-hand-side solve measured 2-4x slower than the loop)."""
        e = np.zeros(len(cur.values))
        for st in states:
            if st not in cols:
                e[st] = 1.0
                cols[st] = cur.lu.solve(e)
                e[st] = 0.0

    def delta_rows(
        self, pi: np.ndarray, states: np.ndarray, pairs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows ``D[i] = T[pairs[i]] - T[pi[states[i]]]`` (k, S) in coordinates: column
        indices and values of all rows concatenated, and each row's first position."""
        t = self.prob.trans
        idx, val, start, n = [], [], [], 0
        for st, p in zip(states, pairs, strict=False):
            o = int(pi[st])
            lo, hi, olo, ohi = t.indptr[p], t.indptr[p + 1], t.indptr[o], t.indptr[o + 1]
            idx += [t.indices[lo:hi], t.indices[olo:ohi]]
            val += [t.data[lo:hi], -t.data[olo:ohi]]
            start.append(n)
            n += hi - lo + ohi - olo
        return np.concatenate(idx), np.concatenate(val), np.array(start, dtype=np.int64)

    def return_change(
        self, cur: _Eval, pi: np.ndarray, states: np.ndarray, pairs: np.ndarray, cols: np.ndarray
    ) -> tuple[float, float]:
        """Exact change of ``mu0 . V`` when ``states`` (k,) switch from ``pi`` to ``pairs`` (k,).

        Rank-k (Sherman-Morrison-Woodbury) update of the discounted evaluation: with
        ``M = (I - gamma P_pi)^-1``, ``Y = M[:, states]`` (``cols``, (S, k)), the row change
        ``D = T[pairs] - T[pi[states]]`` (k, S) and the advantages ``a = Q^pi[pairs] -
        V^pi[states]``, the new policy's ``I - gamma P' = (I - gamma P_pi) - gamma E D`` gives

            mu0 . (V' - V) = d_C^T K^-1 a,        K = I_k - gamma D Y,

        (``d_C`` the occupancy of ``pi`` at ``states``; ``d'_C = K^-T d_C`` is the new one), the
        performance-difference form ``sum_s d'(s) A^pi(s, pi'(s))`` of the exact change. One
        k x k solve; no refactorisation. Returns ``(change, magnitude)``, ``magnitude =
        sum |d_C| |K^-1 a|`` the scale of its round-off.
        """
        a = cur.q[pairs] - cur.values[states]
        idx, val, start = self.delta_rows(pi, states, pairs)
        K = np.eye(len(states)) - self.gamma * np.add.reduceat(
            cols[idx] * val[:, None], start, axis=0
        )
        try:
            z = np.linalg.solve(K, a)
        except np.linalg.LinAlgError:
            return float("nan"), float("inf")
        assert cur.occupancy is not None  # discounted evaluation (the one with an lu)
        dc = cur.occupancy[states]
        return float(dc @ z), float(np.abs(dc) @ np.abs(z))


#: :meth:`_Batch._trial`'s result: K, a, D (coordinates, values, row starts), the changed
#: states, the batch policy's actions, structure term, exact score and its round-off magnitude.
_Trial = tuple[
    np.ndarray,
    np.ndarray,
    tuple[np.ndarray, np.ndarray, np.ndarray],
    list[int],
    np.ndarray,
    float,
    float,
    float,
]


class _Batch:
    """A set of state changes against one factorised policy, scored exactly as it grows.

    For the changed states ``C`` (k,) with new pairs, :meth:`_Scorer.return_change`'s
    ``K = I_k - gamma D Y`` is kept and grown by the rows and columns of each added state (the
    columns ``Y = M[:, C]`` of ``M = (I - gamma P_pi)^-1`` come from the factorisation of
    ``pi``; ``D`` (k, S) holds the changed transition rows), so the exact score (M1) of ``pi``
    with the changes applied costs one k x k solve; the structure term is updated from the
    changed states' edges.
    """

    def __init__(self, scorer: _Scorer, cur: _Eval, pi: np.ndarray) -> None:
        self.scorer, self.cur, self.pi = scorer, cur, pi
        self.actions = scorer.prob.pair_action[pi].copy()  # actions of the batch's policy
        self.states: list[int] = []
        self.pairs: list[int] = []
        self.member: set[int] = set()
        self.Y = np.empty((len(pi), _WOODBURY_MAX))  # Y[:, i] = M[:, states[i]]
        self.d_idx = np.zeros(0, dtype=np.int64)  # D in coordinates, rows in order
        self.d_val = np.zeros(0)
        self.d_start = np.zeros(0, dtype=np.int64)  # first coordinate of each row
        self.K = np.zeros((0, 0))
        self.a = np.zeros(0)
        self.cols: dict[int, np.ndarray] = {}
        self.structure = cur.score - cur.ret
        self.score = cur.score
        self.scale = max(1.0, abs(cur.score), float(np.abs(scorer.mu0) @ np.abs(cur.values)))

    def policy(self) -> np.ndarray:
        out = self.pi.copy()
        out[self.states] = self.pairs
        return out

    def _trial(self, states: np.ndarray, pairs: np.ndarray) -> _Trial | None:
        """K, a, D, actions, structure, score and its magnitude with (states, pairs) added."""
        g, n0, m = self.scorer.gamma, len(self.states), len(states)
        n = n0 + m
        _Scorer.columns(self.cur, [int(x) for x in states], self.cols)
        Y = self.Y
        for i, st in enumerate(states):
            Y[:, n0 + i] = self.cols[int(st)]
        idx, val, start = self.scorer.delta_rows(self.pi, states, pairs)
        K = np.zeros((n, n))
        K[:n0, :n0] = self.K
        if n0:  # old rows, new columns: -gamma D_old Y_new
            K[:n0, n0:] = -g * np.add.reduceat(
                Y[self.d_idx, n0:n] * self.d_val[:, None], self.d_start, axis=0
            )
        K[n0:, :] = -g * np.add.reduceat(Y[idx, :n] * val[:, None], start, axis=0)
        K[np.arange(n0, n), np.arange(n0, n)] += 1.0
        q, v = self.cur.q, self.cur.values
        a = np.concatenate([self.a, q[pairs] - v[states]])
        acts = self.actions.copy()
        structure = self.structure
        prob, adj = self.scorer.prob, self.scorer.adjacency
        for st, p in zip(states, pairs, strict=False):
            nb = adj.indices[adj.indptr[st] : adj.indptr[st + 1]]
            w = adj.data[adj.indptr[st] : adj.indptr[st + 1]]
            new_a = prob.pair_action[p]
            structure += float(w @ (acts[nb] == new_a)) - float(w @ (acts[nb] == acts[st]))
            acts[st] = new_a
        try:
            z = np.linalg.solve(K, a)
        except np.linalg.LinAlgError:
            return None
        all_states = self.states + [int(x) for x in states]
        assert self.cur.occupancy is not None  # batches extend discounted evaluations only
        dc = self.cur.occupancy[all_states]
        change, mag = float(dc @ z), float(np.abs(dc) @ np.abs(z))
        d = (
            np.concatenate([self.d_idx, idx]),
            np.concatenate([self.d_val, val]),
            np.concatenate([self.d_start, start + len(self.d_idx)]),
        )
        return K, a, d, all_states, acts, structure, self.cur.ret + change + structure, mag

    def try_add(self, states: np.ndarray, pairs: np.ndarray, *, force: bool = False) -> bool | None:
        """Adds (states, pairs) if the exact score rises: True / False; None when the rank-k
        score is within round-off of the threshold (the caller re-solves). ``force``: add
        without the test (the caller has re-solved the batch with them and seen a rise)."""
        if any(int(x) in self.member for x in states):
            return False
        if len(self.states) + len(states) > _WOODBURY_MAX:
            return None
        trial = self._trial(states, pairs)
        if trial is None:
            return None
        K, a, d, all_states, acts, structure, value, mag = trial
        threshold = self.score + _RISE_RTOL * max(1.0, abs(self.score))
        margin = _UPDATE_RTOL * (self.scale + mag)
        if not np.isfinite(value):
            return None
        if not force and abs(value - threshold) <= margin:
            return None
        if not force and value <= threshold:
            return False
        self.K, self.a, self.actions = K, a, acts
        self.d_idx, self.d_val, self.d_start = d
        self.states = all_states
        self.member.update(int(x) for x in states)
        self.pairs = self.pairs + [int(p) for p in pairs]
        self.structure, self.score = structure, value
        return True

    def extend(self, segments: list[list[tuple[int, int]]], budget: int) -> None:
        """Grows the batch: the front (edge neighbours of changed states, switched to the changed
        neighbour's action) first, then each segment's (state, pair) moves in order; at most
        ``budget`` tries and ``_WOODBURY_MAX`` states; a segment is left after
        ``_EXTEND_PATIENCE`` consecutive tries that do not raise the score."""
        adj, keys = self.scorer.adjacency, self.scorer.keys
        A = self.scorer.A
        tried: set[tuple[int, int]] = set()
        queue: list[tuple[int, int]] = []

        def push_front(st: int) -> None:
            act = int(self.actions[st])
            for u in adj.indices[adj.indptr[st] : adj.indptr[st + 1]]:
                u = int(u)
                if self.actions[u] == act:
                    continue
                key = u * A + act
                i = int(np.searchsorted(keys, key))
                if i < len(keys) and keys[i] == key:
                    queue.append((u, i))

        for st in self.states:
            if _FRONT:
                push_front(st)
        todo = [iter(seg) for seg in segments]
        misses = 0
        while budget > 0 and len(self.states) < _WOODBURY_MAX and todo:
            if queue:
                st, p = queue.pop(0)
            else:
                nxt = next(todo[0], None)
                if nxt is None:
                    todo.pop(0)
                    misses = 0
                    continue
                st, p = nxt
            if (st, p) in tried or st in self.member or int(self.pi[st]) == p:
                continue
            tried.add((st, p))
            budget -= 1
            if self.try_add(np.array([st]), np.array([p])):  # a round-off tie: not added
                if _FRONT:
                    push_front(st)
                misses = 0
            else:
                misses += 1
                if misses >= _EXTEND_PATIENCE:
                    todo.pop(0)
                    misses = 0


class _Path:
    """One start's ascent: its start policy and the (states, pairs) changed by each step."""

    def __init__(self, start: np.ndarray) -> None:
        self.start = start.copy()
        self.last = start.copy()
        self.diffs: list[tuple[np.ndarray, np.ndarray]] = []
        self.fixed = False  # ended because no tried move raised the score
        self.final: _Eval | None = None

    def __len__(self) -> int:
        return len(self.diffs) + 1

    def add(self, states: np.ndarray, pairs: np.ndarray) -> None:
        self.diffs.append((states, pairs))
        self.last[states] = pairs

    def policy(self, j: int) -> np.ndarray:
        pi = self.start.copy()
        for states, pairs in self.diffs[:j]:
            pi[states] = pairs
        return pi


class _Memo:
    """The policies of finished ascents, by digest; a hit is confirmed by comparing policies."""

    def __init__(self) -> None:
        self._index: dict[bytes, tuple[_Path, int]] = {}

    @staticmethod
    def _key(pi: np.ndarray) -> bytes:
        return hashlib.blake2b(np.ascontiguousarray(pi).tobytes(), digest_size=16).digest()

    def add(self, path: _Path) -> None:
        pi = path.start.copy()
        self._index.setdefault(self._key(pi), (path, 0))
        for j, (states, pairs) in enumerate(path.diffs, start=1):
            pi[states] = pairs
            self._index.setdefault(self._key(pi), (path, j))

    def find(self, pi: np.ndarray) -> tuple[_Path, int] | None:
        hit = self._index.get(self._key(pi))
        if hit is None or not np.array_equal(hit[0].policy(hit[1]), pi):
            return None
        return hit


def _rises(new: float, old: float) -> bool:
    return new > old + _RISE_RTOL * max(1.0, abs(old))


class MAPPlanner(Planner):
    """Maximises SAL's own policy score (M1) over deterministic stationary policies.

    See the module docstring for the objective, the improvement step and its guarantee.

    Args:
        backend, max_cycles: alpha-expansion options (see
            :func:`~salnet.planning.mrf.alpha_expansion`).
        max_iters: maximum accepted improvement steps per start.
        starts: names from :data:`MAP_STARTS`, or :data:`MAP_WARM_START` (``"init"``: the
            ``init`` policy of the call, the greedy start without one), tried in order.
            ``starts=("init",), ascent="batched"`` is the fast setting of the planned
            learning loop (``bench/bench_map.py``).
        single_moves: one-state moves tried (best first-order gain first) when the MRF step and
            its prefixes do not raise the score.
        discount: planning ``gamma``; default the MDP's own (the discount the model was learned
            with, which makes (M1) the likelihood's score).
        ascent: ``"path"`` (default): each step accepts the first rising move of the list above
            and re-proposes, exactly the ascent of earlier versions (same plans); moves of at
            most ``_PATH_WOODBURY_MAX`` states are rejected by a rank-k update of the current
            factorisation instead of a refactorisation. ``"batched"`` (discounted objective,
            :meth:`plan_stationary`): after the first rising move a step keeps adding exact
            moves on the same factorisation (:meth:`_step_batched`), 3-40x fewer steps; same
            guarantees (exact score rises at every step, same stopping condition, never below a
            start) but a different path, hence other local optima (``bench/bench_map.py``).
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
        ascent: str = "path",
    ) -> None:
        super().__init__(discount=discount)
        starts = tuple(starts) if not isinstance(starts, str) else (starts,)
        allowed = (*MAP_STARTS, MAP_WARM_START)
        bad = [s for s in starts if s not in allowed]
        if not starts or bad:
            raise ValueError(f"starts: expected a non-empty subset of {allowed}, got {starts!r}")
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
                low = 0 if name == "single_moves" else 1
                raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
        self.backend, self.max_cycles = backend, int(max_cycles)
        self.max_iters, self.starts, self.single_moves = int(max_iters), starts, int(single_moves)
        if ascent not in MAP_ASCENTS:
            raise ValueError(f"ascent: expected one of {MAP_ASCENTS}, got {ascent!r}")
        self.ascent = ascent
        # the inner solver is used by the (A2.2) steps; validate the backend now
        AlphaExpansionPlanner(backend=backend, max_cycles=max_cycles)

    def __repr__(self) -> str:
        return (
            f"MAPPlanner(backend={self.backend!r}, max_cycles={self.max_cycles}, "
            f"max_iters={self.max_iters}, starts={self.starts}, ascent={self.ascent!r}, "
            f"discount={self.discount})"
        )

    def _solve(
        self, scores: np.ndarray, edges: np.ndarray, weights: np.ndarray, init: np.ndarray
    ) -> np.ndarray:
        # :func:`alpha_expansion` on a PottsGraph kept per component (the problem's own edge
        # and weight arrays, held here so that their ids stay theirs): the edges are validated
        # and indexed once for all the steps of a plan, not at every step; same checks of the
        # scores and init, same result
        graphs: dict[int, tuple[np.ndarray, np.ndarray, PottsGraph]]
        graphs = self.__dict__.setdefault("_potts_graphs", {})
        entry = graphs.get(id(edges))
        if entry is None or entry[0] is not edges or entry[1] is not weights:
            if len(graphs) >= 64:  # components of earlier plans
                graphs.clear()
            entry = (edges, weights, PottsGraph(len(scores), edges, weights))
            graphs[id(edges)] = entry
        return entry[2].alpha_expansion(
            scores, init=init, backend=self.backend, max_cycles=self.max_cycles
        )

    # ---------------------------------------------------------------- starts and ascent
    def _start_policies(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        prob: _Problem,
        gamma: float,
        horizon: int | None,
        init: np.ndarray | None = None,
    ) -> list[tuple[str, np.ndarray]]:
        out = []
        for name in self.starts:
            if name == MAP_WARM_START and init is not None:
                out.append((name, init))
                continue
            if name == MAP_WARM_START:  # no policy given: the greedy start under this name
                if "greedy" in self.starts:
                    continue
                name_of, name = name, "greedy"
            else:
                name_of = name
            if name == "reward":
                pi = self._label(prob, prob.reward, None)
            else:
                cls = GreedyPlanner if name == "greedy" else AlphaExpansionPlanner
                kw: dict[str, Any] = (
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
            out.append((name_of, pi))
        return out

    def _candidates(
        self, scorer: _Scorer, cur: _Eval, pi: np.ndarray
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The moves one step tries, in order, as ``(states (k,), new pairs (k,))``.

        The MRF proposal (A2.2 on the gains ``g``, alpha-expansion from ``pi``), its halving
        prefixes ordered by one-state surrogate gain, then the ``single_moves`` best one-state
        moves with a positive surrogate gain. Generated lazily: a step usually accepts an early
        one.
        """
        prob = scorer.prob
        local = scorer.local_structure(pi)
        proposal = self._label(prob, cur.gain, pi)
        changed = np.flatnonzero(proposal != pi)
        if len(changed):
            yield changed, proposal[changed]
            order = changed[np.argsort(-(cur.gain + local)[proposal[changed]], kind="stable")]
            k = len(order) // 2
            while k >= 1:
                yield order[:k], proposal[order[:k]]
                k //= 2
        if self.single_moves:
            one = cur.gain + local
            one[pi] = -np.inf
            top = np.argsort(-one, kind="stable")[: self.single_moves]
            for p in top[one[top] > 0]:
                yield prob.pair_state[p : p + 1], np.array([p])

    def _step(self, scorer: _Scorer, cur: _Eval, pi: np.ndarray) -> tuple[np.ndarray, _Eval] | None:
        """One improvement step: the first candidate whose exact score (M1) rises, or None.

        Each candidate's exact score decides. For the discounted objective a candidate that
        changes at most ``_PATH_WOODBURY_MAX`` states is scored by the rank-k update
        (:meth:`_Scorer.return_change`, columns of ``M`` from the current factorisation, shared
        by nested candidates); it is rejected without refactorising when that score is below
        the acceptance threshold by more than a round-off margin. Every other candidate, and
        every candidate that may rise, is re-evaluated from a fresh factorisation, and the
        fresh score decides, as when every candidate is re-solved.
        """
        threshold = cur.score + _RISE_RTOL * max(1.0, abs(cur.score))
        cols: dict[int, np.ndarray] = {}
        scale = max(1.0, abs(cur.score))
        if cur.lu is not None:
            scale = max(scale, float(np.abs(scorer.mu0) @ np.abs(cur.values)))
        singles = 0
        pending: list[tuple[np.ndarray, np.ndarray]] = []
        gen = self._candidates(scorer, cur, pi)
        while True:
            if pending:
                states, pairs = pending.pop(0)
            else:
                nxt = next(gen, None)
                if nxt is None:
                    return None
                states, pairs = nxt
            cand = pi.copy()
            cand[states] = pairs
            if cur.lu is not None and len(states) <= _PATH_WOODBURY_MAX:
                if len(states) == 1:
                    singles += 1
                    if singles == 2:  # a step that gets past its first single move tries
                        pending = list(gen)  # them all: their columns at once
                        need = [int(st[0]) for st, _ in pending if int(st[0]) not in cols]
                        _Scorer.columns(cur, need, cols)
                _Scorer.columns(cur, [int(x) for x in states if int(x) not in cols], cols)
                Y = np.stack([cols[int(x)] for x in states], axis=1)
                change, mag = scorer.return_change(cur, pi, states, pairs, Y)
                est = cur.ret + change + scorer.structure(cand)
                if np.isfinite(est) and est < threshold - _UPDATE_RTOL * (scale + mag):
                    continue  # certainly not a rise: no refactorisation
            if cur.lu is None:
                ev = scorer.evaluate(cand)
                if _rises(ev.score, cur.score):
                    return cand, ev
                continue
            score, lu, v = scorer.value(cand)
            if _rises(score, cur.score):
                return cand, scorer.complete(cand, score, lu, v)

    def _step_batched(
        self, scorer: _Scorer, cur: _Eval, pi: np.ndarray
    ) -> tuple[np.ndarray, _Eval] | None:
        """One improvement step of the discounted ascent, several exact moves per factorisation.

        Tries the same moves as :meth:`_step` (the MRF proposal, its halving prefixes, the
        ``single_moves`` best one-state moves, first rising one accepted) and so stops the
        ascent on the same condition: none of them raises the exact score (M1). After accepting
        a move of at most ``_WOODBURY_MAX`` states it keeps extending it on the same
        factorisation of ``pi``, one state at a time, each extension kept only if the exact
        score of the whole changed set rises (:class:`_Batch`, a rank-k update against ``pi``):
        first the structure-graph neighbours of the changed states, switched to the action of
        the changed neighbour (a front moving through a region, which :meth:`_step` takes one
        factorisation per cell), then the rest of the proposal, then the one-state moves. The
        step's policy is re-evaluated from a fresh factorisation; it is returned only if that
        score rises too (else :meth:`_step` decides).
        """
        prob = scorer.prob
        surrogate = cur.gain + scorer.local_structure(pi)
        proposal = self._label(prob, cur.gain, pi)
        changed = np.flatnonzero(proposal != pi)
        order = changed[np.argsort(-surrogate[proposal[changed]], kind="stable")]
        batch = _Batch(scorer, cur, pi)
        ladder = [len(order)] if len(order) else []
        k = len(order) // 2
        while k >= 1:
            ladder.append(k)
            k //= 2
        # rungs too large for the rank-k update (other than the whole proposal) are re-solved
        # only when nothing else rises, so the ascent stops on the same condition as _step
        deferred = [k for k in ladder[1:] if k > _WOODBURY_MAX]
        rungs = [k for k in ladder if k not in deferred]
        start, found = self._batched_prefix(scorer, cur, pi, batch, order, proposal, rungs)
        if found is not None:
            return found
        singles: list[tuple[int, int]] = []
        if self.single_moves:
            one = surrogate.copy()
            one[pi] = -np.inf
            top = np.argsort(-one, kind="stable")[: self.single_moves]
            singles = [(int(prob.pair_state[p]), int(p)) for p in top[one[top] > 0]]
        if start < 0:  # no prefix rises: the single moves, in _step's order, may start it
            started, found = self._batched_single(scorer, cur, pi, batch, singles)
            if found is not None:
                return found
            if not started:
                for k in deferred:
                    cand = pi.copy()
                    cand[order[:k]] = proposal[order[:k]]
                    score, lu, v = scorer.value(cand)
                    if _rises(score, cur.score):
                        return cand, scorer.complete(cand, score, lu, v)
                return None
        rest = [(int(x), int(proposal[x])) for x in order[max(start, 0) :]]
        batch.extend([rest, singles] if start >= 0 else [singles, rest], budget=2 * _WOODBURY_MAX)
        cand = batch.policy()
        ev = scorer.evaluate(cand)
        if _rises(ev.score, cur.score):
            return cand, ev
        return self._step(scorer, cur, pi)  # pragma: no cover - only on round-off disagreement

    @staticmethod
    def _batched_prefix(
        scorer: _Scorer,
        cur: _Eval,
        pi: np.ndarray,
        batch: _Batch,
        order: np.ndarray,
        proposal: np.ndarray,
        rungs: list[int],
    ) -> tuple[int, tuple[np.ndarray, _Eval] | None]:
        """:meth:`_step_batched`'s first move among the proposal's prefixes ``order[:k]``:
        ``(k, None)`` when the batch starts from the first rising prefix, ``(-1, step)`` when a
        re-solved prefix rises but the batch cannot take it, ``(-1, None)`` when none rises."""
        for k in rungs:
            states = order[:k]
            verdict = batch.try_add(states, proposal[states]) if k <= _WOODBURY_MAX else None
            if verdict:
                return k, None
            if verdict is None:  # too many states for the rank-k update, or a round-off tie
                cand = pi.copy()
                cand[states] = proposal[states]
                score, lu, v = scorer.value(cand)
                if _rises(score, cur.score):
                    if k > _WOODBURY_MAX or not batch.try_add(states, proposal[states], force=True):
                        return -1, (cand, scorer.complete(cand, score, lu, v))
                    return k, None
        return -1, None

    @staticmethod
    def _batched_single(
        scorer: _Scorer,
        cur: _Eval,
        pi: np.ndarray,
        batch: _Batch,
        singles: list[tuple[int, int]],
    ) -> tuple[bool, tuple[np.ndarray, _Eval] | None]:
        """:meth:`_step_batched`'s first move among the one-state moves, in :meth:`_step`'s
        order: ``(True, None)`` when the batch starts from one, ``(False, step)`` when a
        re-solved one rises but the batch cannot take it, ``(False, None)`` when none rises."""
        for st, p in singles:
            verdict = batch.try_add(np.array([st]), np.array([p]))
            if verdict:
                return True, None
            if verdict is None:  # a round-off tie: the fresh factorisation decides
                cand = pi.copy()
                cand[st] = p
                score, lu, v = scorer.value(cand)
                if _rises(score, cur.score):
                    if not batch.try_add(np.array([st]), np.array([p]), force=True):
                        return False, (cand, scorer.complete(cand, score, lu, v))
                    return True, None
        return False, None

    def _ascend(
        self,
        scorer: _Scorer,
        pi: np.ndarray,
        memo: _Memo | None = None,
        start: _Eval | None = None,
    ) -> tuple[np.ndarray, _Eval, int]:
        """Monotone ascent of (M1) from pairs ``pi``; returns (pairs, evaluation, steps).

        ``memo`` holds the ascents of earlier starts: the ascent is a deterministic function of
        the current policy, so once it reaches a policy an earlier start passed through, the
        rest is that start's path (cut at this start's step budget) and is not recomputed.
        """
        memo = _Memo() if memo is None else memo
        path = _Path(pi)
        cur = scorer.evaluate(pi) if start is None else start  # ``start``: pi's evaluation
        steps = 0
        jumped = False
        while steps < self.max_iters:
            hit = None if jumped else memo.find(pi)
            jumped = False
            if hit is not None:
                other, j = hit
                target = min(len(other) - 1, j + self.max_iters - steps)
                steps += target - j
                for states, pairs in other.diffs[j:target]:
                    path.add(states, pairs)
                pi = path.last.copy()
                if target == len(other) - 1:
                    assert other.final is not None  # memoised paths are finished ones
                    cur = other.final
                    if other.fixed or steps >= self.max_iters:
                        path.fixed = other.fixed
                        break
                else:
                    cur = scorer.evaluate(pi)
                    break  # the budget ends inside the other path
                jumped = True  # the other path was cut by its budget: go on from its end
                continue
            batched = self.ascent == "batched" and cur.lu is not None
            step = self._step_batched if batched else self._step
            nxt = step(scorer, cur, pi)
            if nxt is None:
                path.fixed = True
                break
            cand, cur = nxt
            path.add(np.flatnonzero(cand != pi), cand[cand != pi])
            pi = cand
            steps += 1
        path.final = cur
        memo.add(path)
        return pi, cur, steps

    def _run(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        horizon: int | None,
        init: Any = None,
    ) -> tuple[_Problem, float, tuple[np.ndarray, _Eval, int, float], dict[str, float]]:
        prob, gamma = self._setup(mdp, reward, edge_weights)
        if horizon is None and not gamma < 1.0:
            raise ValueError(f"discount: plan_stationary needs gamma < 1, got {gamma}")
        self._check_value_range(prob, gamma, horizon)
        init_pairs = None
        if init is not None and MAP_WARM_START in self.starts:
            init_pairs = mdp.policy_pairs(torch.as_tensor(np.asarray(init))).cpu().numpy()
        scorer = _Scorer(mdp, prob, gamma, horizon)
        best = None
        start_scores: dict[str, float] = {}
        memo = _Memo()
        starts = self._start_policies(mdp, reward, edge_weights, prob, gamma, horizon, init_pairs)
        for name, pi0 in starts:
            first = scorer.evaluate(pi0)
            start_scores[name] = first.score
            pi, ev, steps = self._ascend(scorer, pi0, memo, first)
            logger.debug(
                "map start %s: %.9g -> %.9g in %d steps", name, start_scores[name], ev.score, steps
            )
            if best is None or _rises(ev.score, best[1].score):
                best = (pi, ev, steps, start_scores[name])
        assert best is not None  # starts is non-empty (checked in __init__)
        return prob, gamma, best, start_scores

    # ---------------------------------------------------------------- public API
    def plan(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        horizon: int | None = None,
        *,
        init: Any = None,
    ) -> PlanResult:
        """The stationary policy maximising the finite-horizon score (M1), repeated H times.

        Args and Raises: as :meth:`Planner.plan`; ``init`` as in :meth:`plan_stationary`.

        Returns:
            :class:`~salnet.planning.planners.PlanResult` with ``policy`` (H, S) (every row the
            same stationary policy), ``values`` (H + 1, S) its ``V^t``, ``energies`` (H,) the
            (A2.2) objective of each row, and ``score``, ``replaced_score``, ``start_scores``.
        """
        begin = time.perf_counter()
        H = self._check_horizon(mdp, horizon)
        prob, _, (pi, ev, _, replaced), start_scores = self._run(mdp, reward, edge_weights, H, init)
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
        init: Any = None,
    ) -> StationaryPlanResult:
        """The stationary policy maximising the discounted score (M1).

        Args:
            mdp, reward, edge_weights: as in :meth:`Planner.plan`.
            max_iters: overrides the constructor's ``max_iters`` for this call.
            init: (S,) actions, the ``"init"`` start (:data:`MAP_WARM_START`); ignored unless
                ``"init"`` is among ``starts``; without it that start is the greedy one.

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
                mdp, reward, edge_weights, None, init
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
    prob, gamma = planner._setup(mdp, reward, edge_weights)  # noqa: SLF001 (same package)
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
    zero = torch.zeros(mdp.num_pairs, dtype=torch.float64)
    prob, gamma = planner._setup(mdp, zero, edge_weights)  # noqa: SLF001 (same package)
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

    def plan(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        horizon: int | None = None,
    ) -> PlanResult:
        return super().plan(mdp, reward, self.rescale(mdp, reward, edge_weights), horizon)

    def plan_stationary(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        *,
        max_iters: int = 100,
    ) -> StationaryPlanResult:
        return super().plan_stationary(
            mdp, reward, self.rescale(mdp, reward, edge_weights), max_iters=max_iters
        )


PLANNERS["map"] = MAPPlanner
PLANNERS["alpha_expansion_rescaled"] = RescaledAlphaExpansionPlanner
