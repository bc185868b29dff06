"""Planners for structured MDPs (Boularias, Kroemer & Peters 2012, section 3.6, Algorithm 2).

Algorithm 2 turns finite-horizon planning into one Potts MRF inference problem per time step.
With ``V^H = 0`` and, for ``t = H-1, ..., 0``,

    Q^t(s, a) = R(s, a) + gamma sum_s' T(s, a, s') V^{t+1}(s'),                        (A2.1)
    pi_t = argmax_y  sum_s Q^t(s, y_s) + sum_{e=(i,j)} w_e [y_i == y_j],                 (A2.2)
    V^t(s) = Q^t(s, pi_t(s)),

so ``V^{t+1}(s') = Q^{t+1}(s', pi_{t+1}(s'))`` as in the paper. ``policy[t, s]`` is the action at
time ``t``; labels at each state are restricted to its valid actions. (A2.2) is solved by the
planner's inference method:

* :class:`AlphaExpansionPlanner`: alpha-expansion from the per-state argmax (the paper's choice);
* :class:`ICMPlanner`: iterated conditional modes from the argmax;
* :class:`ExactPlanner`: enumeration (tiny graphs only, refused beyond ``max_labellings``);
* :class:`GreedyPlanner`: the per-state argmax of ``Q^t``, ignoring the edges (the MaxEnt IRL /
  ``lambda = 0`` planner).

Every planner works on the pair layout of :class:`~salnet.model.mdp.StructuredMDP` and never builds
a dense ``S x A`` array for the whole MDP. (A2.2) is decomposed exactly before inference:
zero-weight edges are dropped; an edge to a single-action ("fixed") state becomes a unary bonus
on the other end; the remaining edges split the multi-action states into connected components,
each an independent MRF over its own label set (the union of its states' valid actions; a dense
``(n_c, L_c)`` score matrix with ``-inf`` for invalid labels). Components whose argmax labelling
already agrees on all their edges are optimal and skip inference. Ties go to the first valid
action (the lowest action index), deterministically.

:meth:`Planner.plan_stationary` is the infinite-horizon discounted variant: MRF policy iteration,
alternating exact evaluation ``V = (I - gamma P_pi)^-1 r_pi`` (sparse LU) with (A2.2) on
``Q = R + gamma T V`` started from the current policy, until the policy is a fixed point.
"""

from __future__ import annotations

import logging
import math
import os
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch
from scipy.sparse.csgraph import connected_components

from salnet.checks import check_discount, check_positive_int
from salnet.model.mdp import StructuredMDP
from salnet.planning.mrf import (
    BACKENDS,
    DEFAULT_TIE_RTOL,
    PottsGraph,
    check_alpha_expansion_options,
    exact_map,
    icm,
)

logger = logging.getLogger(__name__)

__all__ = [
    "PLANNERS",
    "AlphaExpansionPlanner",
    "ExactPlanner",
    "GreedyPlanner",
    "ICMPlanner",
    "PlanResult",
    "Planner",
    "StationaryPlanResult",
    "make_planner",
]

# Largest dense (states x labels) score matrix built for one MRF component.
_MAX_COMPONENT_ENTRIES = 2**26
# Relative tolerance under which a stationary greedy step keeps the current action.
_KEEP_RTOL = 1e-12
# Algorithm 2: two actions of one state whose Q^t differ by less than this fraction of the
# magnitude of the terms they are computed from tie in the argmax start of (A2.2). Q^t is
# computed in floating point, so actions that tie in exact arithmetic (common on grids: equal
# values of the cells they lead to) differ by a few ulps, and which one won -- and, through the
# start labelling, which local optimum alpha-expansion reached -- depended on round-off, e.g. on
# the last bits of the learned weights (issue 10). Inside the moves, the tie charge of
# salnet.planning.mrf.alpha_expansion resolves the remaining near-ties the same way.
_TIE_RTOL = 1e-11


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class PlanResult:
    """A non-stationary policy from Algorithm 2 with per-step diagnostics.

    Attributes:
        policy: (H, S) int64 actions, ``policy[t, s]`` the action at time ``t`` in state ``s``.
        values: (H + 1, S) float64 ``V^t(s) = Q^t(s, policy[t, s])``, ``values[H] = 0``.
        energies: (H,) float64 objective (A2.2) of ``policy[t]`` under ``Q^t``.
        seconds: wall-clock planning time.
        score: the model score (M1) of the returned policy, for planners that maximise it
            (:class:`~salnet.planning.map_planner.MAPPlanner`); ``None`` otherwise.
        replaced_score: (M1) of the start policy the returned one was improved from.
        start_scores: (M1) of every start policy by start name.
    """

    policy: torch.Tensor
    values: torch.Tensor
    energies: torch.Tensor
    seconds: float
    score: float | None = None
    replaced_score: float | None = None
    start_scores: dict[str, float] = field(default_factory=dict)

    @property
    def horizon(self) -> int:
        return self.policy.shape[0]


@dataclass(frozen=True)
class StationaryPlanResult:
    """A stationary policy from MRF policy iteration (:meth:`Planner.plan_stationary`).

    Attributes:
        policy: (S,) int64 actions.
        values: (S,) float64 ``V^pi = (I - gamma P_pi)^-1 r_pi``.
        energies: (iterations,) objective (A2.2) of each iterate under the ``Q`` it was chosen
            for.
        iterations: number of improvement steps taken.
        converged: whether the last step returned its input policy (a fixed point).
        seconds: wall-clock planning time.
        cycle_length: 0, or the length of the cycle the iteration entered; the policy returned
            is then the best of the cycle by the exact score (M1) (``score``).
        score, replaced_score, start_scores: as in :class:`PlanResult`.
    """

    policy: torch.Tensor
    values: torch.Tensor
    energies: torch.Tensor
    iterations: int
    converged: bool
    seconds: float
    cycle_length: int = 0
    score: float | None = None
    replaced_score: float | None = None
    start_scores: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------- problem layout
@dataclass(frozen=True)
class _Component:
    """One connected MRF component: local states, labels and edges."""

    states: np.ndarray  # (n,) global state indices
    pairs: np.ndarray  # (m,) pairs of those states
    rows: np.ndarray  # (m,) local state of each pair
    cols: np.ndarray  # (m,) local label of each pair (index into its sorted actions)
    pair_of: np.ndarray  # (n, L) pair index of (local state, local label), -1 if invalid
    edges: np.ndarray  # (k, 2) local edges
    weights: np.ndarray  # (k,) positive weights
    row_base: np.ndarray  # (n,) arange(n) * L: rows of pair_of in its flattened form
    all_valid: bool  # every state of the component has every label
    edge_i: np.ndarray  # (k,) edges[:, 0], contiguous
    edge_j: np.ndarray  # (k,) edges[:, 1]


@dataclass(frozen=True)
class _Problem:
    """Everything about (A2.1)-(A2.2) that does not change with t."""

    trans: sp.csr_matrix  # (P, S) T[p, s']
    reward: np.ndarray  # (P,)
    pair_state: np.ndarray  # (P,)
    pair_action: np.ndarray  # (P,)
    state_ptr: np.ndarray  # (S + 1,)
    edges: np.ndarray  # (E, 2) all edges, for the energy
    weights: np.ndarray  # (E,)
    bonus: np.ndarray  # (P,) unary gain from positive edges to single-action states
    components: list[_Component]
    pair_label: np.ndarray  # (P,) local label of each pair in its component (0 outside)
    edge_i: np.ndarray  # (E,) edges[:, 0], contiguous
    edge_j: np.ndarray  # (E,) edges[:, 1]
    has_bonus: bool  # bonus.any()


def _to_numpy(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: could not convert to a float array ({exc})") from None
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if len(bad):
        raise ValueError(f"{name}: entry {bad[0]} is {arr[bad[0]]}; all entries must be finite")
    return arr


def _check_edge_weights(mdp: StructuredMDP, edge_weights: Any) -> np.ndarray:
    w = _to_numpy("edge_weights", edge_weights, (mdp.num_edges,))
    neg = np.flatnonzero(w < 0)
    if len(neg):
        e = mdp.edges[neg[0]].tolist()
        raise ValueError(
            f"edge_weights: must be non-negative (a Potts model with negative weights is not "
            f"submodular and graph cuts would return a wrong labelling), got "
            f"edge_weights[{neg[0]}] = {w[neg[0]]} on edge {tuple(e)}"
        )
    return w


def _segment_argmax(
    values: np.ndarray, state_ptr: np.ndarray, pair_state: np.ndarray, tol: Any = 0.0
) -> np.ndarray:
    """(S,) pair of each state's first (lowest-action) maximum of the per-pair ``values`` (P,);
    values within ``tol`` (scalar or (P,)) of the maximum count as ties."""
    best = np.maximum.reduceat(values, state_ptr[:-1])
    hit = np.flatnonzero(values >= best[pair_state] - tol)
    hs = pair_state[hit]
    first = np.ones(len(hit), dtype=bool)
    first[1:] = hs[1:] != hs[:-1]
    return hit[first]


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(starts[i], starts[i] + counts[i])`` over i, vectorised."""
    offsets = np.cumsum(counts) - counts
    return np.repeat(starts - offsets, counts) + np.arange(int(counts.sum()))


def _build_problem(
    mdp: StructuredMDP, reward: np.ndarray, w: np.ndarray, *, use_edges: bool
) -> _Problem:
    S, A, P = mdp.num_states, mdp.num_actions, mdp.num_pairs
    pair_state = mdp.pair_state.cpu().numpy()
    pair_action = mdp.pair_action.cpu().numpy()
    state_ptr = mdp.state_ptr.cpu().numpy()
    trans = sp.csr_matrix(
        (
            mdp.trans_prob.cpu().numpy(),
            (mdp.trans_pair.cpu().numpy(), mdp.trans_next.cpu().numpy()),
        ),
        shape=(P, S),
    )
    edges = mdp.edges.cpu().numpy().reshape(-1, 2)
    bonus = np.zeros(P)
    components: list[_Component] = []
    pair_label = np.zeros(P, dtype=np.int64)  # local label of each pair in its component
    if use_edges and len(edges):
        keep = w > 0
        e, ew = edges[keep], w[keep]
        multi = (state_ptr[1:] - state_ptr[:-1]) > 1
        only_action = pair_action[state_ptr[:-1]]  # the action of single-action states
        keys = mdp.pair_keys.cpu().numpy()
        for own, other in ((0, 1), (1, 0)):
            sel = multi[e[:, own]] & ~multi[e[:, other]]
            key = e[sel, own] * A + only_action[e[sel, other]]
            idx = np.minimum(np.searchsorted(keys, key), P - 1)
            hit = keys[idx] == key
            np.add.at(bonus, idx[hit], ew[sel][hit])
        both = multi[e[:, 0]] & multi[e[:, 1]]
        me, mw = e[both], ew[both]
        if len(me):
            graph = sp.csr_matrix((np.ones(len(me)), (me[:, 0], me[:, 1])), shape=(S, S))
            _, comp = connected_components(graph, directed=False)
            sizes = np.bincount(comp)
            comp_of_edge = comp[me[:, 0]]
            edge_order = np.argsort(comp_of_edge, kind="stable")
            edge_ptr = np.searchsorted(comp_of_edge[edge_order], np.arange(len(sizes) + 1))
            state_order = np.argsort(comp, kind="stable")
            state_ptr_c = np.concatenate([[0], np.cumsum(sizes)])
            local = np.full(S, -1, dtype=np.int64)
            for c in np.flatnonzero(sizes >= 2):
                states = state_order[state_ptr_c[c] : state_ptr_c[c + 1]]
                local[states] = np.arange(len(states))
                pairs = _ranges(state_ptr[states], state_ptr[states + 1] - state_ptr[states])
                labels, cols = np.unique(pair_action[pairs], return_inverse=True)
                n, L = len(states), len(labels)
                if n * L > _MAX_COMPONENT_ENTRIES:
                    raise ValueError(
                        f"planner: an MRF component of {n} states with {L} distinct actions needs "
                        f"a {n} x {L} score matrix (> {_MAX_COMPONENT_ENTRIES} entries); "
                        f"sparsify the structure graph or the action sets"
                    )
                rows = local[pair_state[pairs]]
                pair_of = np.full((n, L), -1, dtype=np.int64)
                pair_of[rows, cols] = pairs
                ce = edge_order[edge_ptr[c] : edge_ptr[c + 1]]
                local_edges = local[me[ce]]
                components.append(
                    _Component(
                        states,
                        pairs,
                        rows,
                        cols,
                        pair_of,
                        local_edges,
                        mw[ce],
                        np.arange(n) * L,
                        bool((pair_of >= 0).all()),
                        np.ascontiguousarray(local_edges[:, 0]),
                        np.ascontiguousarray(local_edges[:, 1]),
                    )
                )
                pair_label[pairs] = cols
    return _Problem(
        trans,
        reward,
        pair_state,
        pair_action,
        state_ptr,
        edges,
        w,
        bonus,
        components,
        pair_label,
        np.ascontiguousarray(edges[:, 0]),
        np.ascontiguousarray(edges[:, 1]),
        bool(bonus.any()),
    )


def _energy(prob: _Problem, q: np.ndarray, pi: np.ndarray) -> float:
    """Objective (A2.2) of the policy playing pair ``pi[s]`` under per-pair scores ``q``."""
    a = prob.pair_action[pi]
    agree = a[prob.edge_i] == a[prob.edge_j]
    return float(q[pi].sum() + prob.weights[agree].sum())


# --------------------------------------------------------------------------- planners


# Largest bound on |Q| the planners accept, so that the backups and tie magnitudes stay finite
# with room to spare. (The alpha-expansion separately bounds the sum over nodes of each node's
# largest |score| by the same number, mrf._MAX_MAGNITUDE, and raises its own ValueError.)
_VALUE_LIMIT = np.finfo(np.float64).max / 16


def _memory_bytes() -> int:
    """Physical memory of this machine in bytes (1 TiB where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - non-POSIX
        return 2**40


class Planner(ABC):
    """Interface of every planner: Algorithm 2 with a pluggable MRF inference step.

    Args:
        discount: the ``gamma`` of (A2.1); default the MDP's own ``mdp.discount``. (The gridworld
            experiment plans with ``gamma = 1`` on an MDP learned with 0.95.)
    """

    name: ClassVar[str]
    uses_edges: ClassVar[bool] = True

    def __init__(self, *, discount: float | None = None) -> None:
        self.discount = (
            None if discount is None else check_discount("discount", discount, allow_one=True)
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(discount={self.discount})"

    def settings(self) -> dict[str, Any]:
        """What identifies this planner's plans: ``{"name": ..., "options": {...}, "discount":
        ...}``, the options being the public scalar attributes set by the constructor (e.g.
        ``backend``, ``max_cycles``); results record it so that runs planned differently are
        not compared silently."""
        options = {
            k: v
            for k, v in sorted(vars(self).items())
            if not k.startswith("_")
            and k != "discount"
            and isinstance(v, (bool, int, float, str, type(None)))
        }
        return {"name": self.name, "options": options, "discount": self.discount}

    # ---------------------------------------------------------------- inference hook
    @abstractmethod
    def _solve(
        self, scores: np.ndarray, edges: np.ndarray, weights: np.ndarray, init: np.ndarray
    ) -> np.ndarray:
        """Maximises (A2.2) on one component: scores (n, L), local edges (k, 2) -> labels (n,)."""

    def _check_problem(self, prob: _Problem) -> None:
        """Hook to refuse problems the inference method cannot handle (before any work)."""
        del prob  # every problem is accepted by default

    # ---------------------------------------------------------------- one step of (A2.2)
    def _label(
        self,
        prob: _Problem,
        q: np.ndarray,
        current: np.ndarray | None,
        tie_tol: np.ndarray | None = None,
    ) -> np.ndarray:
        """(S,) pair per state maximising (A2.2) for per-pair scores ``q`` (P,).

        ``current`` (S,) pairs: start inference there and keep it on ties (stationary
        iteration); ``None``: start from the argmax (Algorithm 2). ``tie_tol`` (P,): a pair
        within this of its state's best score ties with it in the argmax (lowest action wins).
        """
        qb = q + prob.bonus if prob.has_bonus else q
        pi = _segment_argmax(
            qb, prob.state_ptr, prob.pair_state, 0.0 if tie_tol is None else tie_tol
        )
        if tie_tol is not None:
            # the exact tie rule in the labels: a pair within tie_tol of its state's best
            # takes the best's value, so the inference step sees an exact tie there
            best = qb[pi][prob.pair_state]
            qb = np.where(qb >= best - tie_tol, best, qb)
        if current is not None:
            tol = _KEEP_RTOL * max(1.0, float(np.abs(qb).max()))
            keep = qb[current] >= qb[pi] - tol
            pi[keep] = current[keep]
        start = pi if current is None else current
        for c in prob.components:
            if c.all_valid:
                scores = qb[c.pair_of]
            else:
                scores = np.full(c.pair_of.shape, -np.inf)
                scores[c.rows, c.cols] = qb[c.pairs]
            y0 = prob.pair_label[start[c.states]]
            if np.all(y0[c.edge_i] == y0[c.edge_j]):
                rowmax = scores.max(axis=1)
                if np.all(scores.ravel()[c.row_base + y0] >= rowmax):
                    continue  # the upper bound sum_s max + sum_e w_e is attained: optimal
            y = self._solve(scores, c.edges, c.weights, y0)
            pi[c.states] = c.pair_of.ravel()[c.row_base + y]
        return pi

    # ---------------------------------------------------------------- public API
    def _setup(self, mdp: StructuredMDP, reward: Any, edge_weights: Any) -> tuple[_Problem, float]:
        if not isinstance(mdp, StructuredMDP):
            raise TypeError(f"mdp: expected a StructuredMDP, got {type(mdp).__name__}")
        # (P,) per pair, (S, A) table or (S,) state reward, as StructuredMDP.pair_vector takes
        r = mdp.pair_vector(reward, name="reward").cpu().numpy()  # validated (P,) float64
        w = _check_edge_weights(mdp, edge_weights)
        gamma = mdp.discount if self.discount is None else self.discount
        prob = _build_problem(mdp, r, w, use_edges=self.uses_edges)
        self._check_problem(prob)
        return prob, gamma

    @staticmethod
    def _check_value_range(prob: _Problem, gamma: float, horizon: int | None) -> None:
        """Refuses rewards whose values can leave the float64 range, before any work.

        ``|Q^t| <= (1 + gamma + ... + gamma^(H-1)) max_p |R(p) + bonus(p)|`` (``1 / (1 - gamma)``
        for the discounted objective); past ``_VALUE_LIMIT`` the backups would overflow to inf
        and the labelling step could not pick an action.
        """
        top_r = float(np.abs(prob.reward).max(initial=0.0))
        top_b = float(np.abs(prob.bonus).max(initial=0.0))  # edges to single-action states
        top = top_r + top_b
        if horizon is None:
            steps = 1.0 / (1.0 - gamma)
        elif gamma == 1.0:
            steps = float(horizon)
        else:
            steps = -math.expm1(horizon * math.log(gamma)) / (1.0 - gamma) if gamma > 0 else 1.0
        if not steps * top <= _VALUE_LIMIT:
            what = "reward" if top_b <= top_r else "edge_weights (to single-action states)"
            raise ValueError(
                f"{what}: with max |reward| = {top_r:.3g} and edge bonus {top_b:.3g} the values "
                f"can reach {steps:.4g} times their sum, beyond the float64 range the planner "
                f"works in ({_VALUE_LIMIT:.3g}); rescale the reward and edge weights (dividing "
                f"both by {steps * (top / _VALUE_LIMIT) * 16:.3g} leaves room)"
            )

    @staticmethod
    def _check_horizon(mdp: StructuredMDP, horizon: Any) -> int:
        if horizon is None:
            horizon = mdp.horizon
        if horizon is None:
            raise ValueError(
                "horizon: the MDP has no horizon (discounted objective); pass horizon=H or use "
                "plan_stationary"
            )
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon: expected an integer >= 1, got {horizon!r}")
        need = (int(horizon) + 1) * mdp.num_states * 16  # float64 values + int64 policy
        if need > _memory_bytes():
            raise ValueError(
                f"horizon: {horizon} steps x {mdp.num_states} states need {need / 2**30:.3g} GiB "
                f"for the plan's value and policy arrays alone, more than this machine's memory"
            )
        return int(horizon)

    def plan(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        horizon: int | None = None,
    ) -> PlanResult:
        """Runs Algorithm 2 (equations A2.1-A2.2) for ``horizon`` steps.

        Args:
            mdp: the structured MDP (its transitions, valid actions and edges).
            reward: (P,) per-pair reward ``R(s, a)``, e.g. ``mdp.features @ theta``; an (S, A)
                table (a Gymnasium ``R[s, a]``) or an (S,) state reward is converted by
                :meth:`StructuredMDP.pair_vector`.
            edge_weights: (E,) non-negative structure weights ``R_beta`` of ``mdp.edges``.
            horizon: H >= 1; default ``mdp.horizon``.

        Returns:
            :class:`PlanResult` with ``policy`` (H, S), ``values`` (H + 1, S), ``energies`` (H,).

        Raises:
            ValueError: on shape mismatches, non-finite inputs, negative edge weights, a missing
                horizon, or a problem the inference method refuses (:class:`ExactPlanner`).
        """
        start = time.perf_counter()
        H = self._check_horizon(mdp, horizon)
        prob, gamma = self._setup(mdp, reward, edge_weights)
        self._check_value_range(prob, gamma, H)
        S = mdp.num_states
        pairs = np.empty((H, S), dtype=np.int64)
        values = np.zeros((H + 1, S))
        energies = np.empty(H)
        # magnitude of the terms V^t is summed from, the scale of its round-off (_merge_ties)
        v_mag = np.zeros(S)
        r_mag = np.abs(prob.reward) + np.abs(prob.bonus)
        for t in range(H - 1, -1, -1):
            # (A2.1); with gamma = 1 the product is skipped (it is exact)
            q = prob.trans @ values[t + 1]
            q_mag = prob.trans @ v_mag
            if gamma != 1.0:
                q *= gamma
                q_mag *= gamma
            q += prob.reward
            q_mag += r_mag
            pi = self._label(prob, q, None, _TIE_RTOL * q_mag)  # (A2.2)
            pairs[t], values[t], energies[t] = pi, q[pi], _energy(prob, q, pi)
            v_mag = q_mag[pi]
            logger.debug("%s t=%d energy %.9g", self.name, t, energies[t])
        seconds = time.perf_counter() - start
        logger.debug("%s planned H=%d, S=%d in %.3f s", self.name, H, S, seconds)
        device = mdp.device
        return PlanResult(
            policy=torch.as_tensor(prob.pair_action[pairs], device=device),
            values=torch.as_tensor(values, device=device),
            energies=torch.as_tensor(energies, device=device),
            seconds=seconds,
        )

    def plan_stationary(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        *,
        max_iters: int = 100,
    ) -> StationaryPlanResult:
        """MRF policy iteration for the infinite-horizon discounted objective.

        ``pi_0`` labels ``Q = R``; then ``V = (I - gamma P_pi)^-1 r_pi``, ``Q = R + gamma T V`` and
        ``pi <- (A2.2)`` started from (and kept on ties at) the current ``pi``, until ``pi`` is
        unchanged (``converged``), a policy repeats (a cycle; not converged) or ``max_iters``
        steps. With zero edge weights this is policy iteration. With edge weights the labelling
        step is not an ascent step of any fixed objective and can cycle (issue 10: slippery
        FrozenLake-like MDPs); a cycle is detected exactly (a repeated policy), and the policy of
        the cycle with the highest exact score (M1) ``sum_s mu0(s) V^pi(s) + sum_e w_e [pi(i) ==
        pi(j)]`` is returned (the first in iteration order on ties), with ``cycle_length`` set and
        ``converged=False``. ``score`` is (M1) of the returned policy.

        Args:
            mdp, reward, edge_weights: as in :meth:`plan`.
            max_iters: maximum number of improvement steps.

        Returns:
            :class:`StationaryPlanResult`.

        Raises:
            ValueError: as in :meth:`plan`, or if the planning discount is not below 1.
        """
        start = time.perf_counter()
        if (
            isinstance(max_iters, bool)
            or not isinstance(max_iters, (int, np.integer))
            or max_iters < 1
        ):
            raise ValueError(f"max_iters: expected an integer >= 1, got {max_iters!r}")
        prob, gamma = self._setup(mdp, reward, edge_weights)
        if not gamma < 1.0:
            raise ValueError(f"discount: plan_stationary needs gamma < 1, got {gamma}")
        self._check_value_range(prob, gamma, None)
        S = mdp.num_states
        eye = sp.identity(S, format="csc")
        mu0 = mdp.initial.detach().cpu().numpy().astype(np.float64)

        def evaluate(pairs: np.ndarray) -> np.ndarray:
            p_pi = prob.trans[pairs]  # (S, S) rows of the chosen pairs
            return np.atleast_1d(spla.spsolve((eye - gamma * p_pi).tocsc(), prob.reward[pairs]))

        def score(pairs: np.ndarray, v: np.ndarray) -> float:  # (M1): mu0 . V + structure
            return float(mu0 @ v) + _energy(prob, np.zeros(len(prob.reward)), pairs)

        pi = self._label(prob, prob.reward, None)
        history = [pi]
        seen = {pi.tobytes(): 0}
        energies: list[float] = []
        converged = False
        cycle_length = 0
        it = 0
        for it in range(1, max_iters + 1):
            v = evaluate(pi)
            q = prob.reward + gamma * (prob.trans @ v)
            new = self._label(prob, q, pi)
            energies.append(_energy(prob, q, new))
            if np.array_equal(new, pi):
                converged = True
                break
            if new.tobytes() in seen:
                cycle = history[seen[new.tobytes()] :]
                scores = [score(c, evaluate(c)) for c in cycle]
                pi = cycle[int(np.argmax(scores))]  # first best: deterministic
                cycle_length = len(cycle)
                logger.info(
                    "%s: stationary iteration entered a cycle of %d policies at step %d; "
                    "returning the cycle's best policy by the exact score (M1)",
                    self.name,
                    cycle_length,
                    it,
                )
                break
            seen[new.tobytes()] = len(history)
            history.append(new)
            pi = new
        v = evaluate(pi)
        seconds = time.perf_counter() - start
        device = mdp.device
        return StationaryPlanResult(
            policy=torch.as_tensor(prob.pair_action[pi], device=device),
            values=torch.as_tensor(v, device=device),
            energies=torch.as_tensor(np.asarray(energies), device=device),
            iterations=it,
            converged=converged,
            seconds=seconds,
            cycle_length=cycle_length,
            score=score(pi, v),
        )


class GreedyPlanner(Planner):
    """Per-state argmax of ``Q^t``, ignoring the structure graph (MaxEnt / ``lambda = 0``).

    ``energies`` still report (A2.2) with the given edge weights, for comparison.
    """

    name = "greedy"
    uses_edges = False

    def _solve(self, scores, edges, weights, init):  # pragma: no cover - never called
        raise AssertionError("GreedyPlanner has no MRF components")


class AlphaExpansionPlanner(Planner):
    """Algorithm 2 with alpha-expansion (BVZ 2001) from the argmax labelling, the paper's choice.

    Each step is within the Potts factor 2 of the optimum of (A2.2) (exact with two actions).

    Args:
        backend: min-cut backend of :func:`salnet.planning.mrf.alpha_expansion`
            (``"pymaxflow"`` or ``"scipy"``).
        max_cycles: maximum passes over the labels per step.
        discount: see :class:`Planner`.
    """

    name = "alpha_expansion"

    def __init__(
        self, backend: str = "pymaxflow", max_cycles: int = 100, *, discount: float | None = None
    ) -> None:
        super().__init__(discount=discount)
        self.backend, self.max_cycles, _ = check_alpha_expansion_options(backend, max_cycles)
        self._solver = BACKENDS[self.backend]
        self._graphs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, PottsGraph]] = {}

    def __repr__(self) -> str:
        return (
            f"AlphaExpansionPlanner(backend={self.backend!r}, max_cycles={self.max_cycles}, "
            f"discount={self.discount})"
        )

    def plan(self, *args: Any, **kwargs: Any) -> PlanResult:
        try:
            return super().plan(*args, **kwargs)
        finally:
            self._graphs.clear()  # the PottsGraphs of this plan's components

    def plan_stationary(self, *args: Any, **kwargs: Any) -> StationaryPlanResult:
        try:
            return super().plan_stationary(*args, **kwargs)
        finally:
            self._graphs.clear()

    plan.__doc__ = Planner.plan.__doc__
    plan_stationary.__doc__ = Planner.plan_stationary.__doc__

    def _solve(self, scores, edges, weights, init):
        # one validated PottsGraph per component, reused over the steps of one plan
        key = (id(edges), id(weights))
        entry = self._graphs.get(key)
        if entry is None or entry[0] is not edges or entry[1] is not weights:
            entry = (edges, weights, PottsGraph(len(scores), edges, weights))
            self._graphs[key] = entry
        # scores and init are built by _label (an allowed label per row, init allowed):
        # skip re-validating them at every step
        return entry[2]._alpha_expansion_trusted(  # noqa: SLF001 (same package)
            scores, init, self._solver, self.max_cycles, DEFAULT_TIE_RTOL
        )


class ICMPlanner(Planner):
    """Algorithm 2 with iterated conditional modes (Besag 1986) from the argmax labelling.

    Args:
        max_iters: maximum ICM sweeps per step.
        discount: see :class:`Planner`.
    """

    name = "icm"

    def __init__(self, max_iters: int = 100, *, discount: float | None = None) -> None:
        super().__init__(discount=discount)
        self.max_iters = check_positive_int("max_iters", max_iters)

    def _solve(self, scores, edges, weights, init):
        return icm(scores, edges, weights, init=init, max_iters=self.max_iters)


class ExactPlanner(Planner):
    """Algorithm 2 with exact MAP by enumeration: ground truth for tiny graphs only.

    Args:
        max_labellings: largest number of labellings of one MRF component to enumerate; larger
            problems are refused with a ``ValueError`` before planning starts.
        discount: see :class:`Planner`.
    """

    name = "exact"

    def __init__(self, max_labellings: int = 2**16, *, discount: float | None = None) -> None:
        super().__init__(discount=discount)
        self.max_labellings = check_positive_int("max_labellings", max_labellings)

    def _check_problem(self, prob: _Problem) -> None:
        counts = prob.state_ptr[1:] - prob.state_ptr[:-1]
        for c in prob.components:
            log_count = float(np.log(counts[c.states]).sum())
            if log_count > math.log(self.max_labellings) + 1e-9:
                raise ValueError(
                    f"ExactPlanner: an MRF component of {len(c.states)} states has "
                    f"~10^{log_count / math.log(10):.1f} labellings, more than max_labellings="
                    f"{self.max_labellings}; use the 'alpha_expansion' or 'icm' planner"
                )

    def _solve(self, scores, edges, weights, init):
        return exact_map(scores, edges, weights, max_labellings=self.max_labellings)


PLANNERS: dict[str, type[Planner]] = {
    "alpha_expansion": AlphaExpansionPlanner,
    "greedy": GreedyPlanner,
    "icm": ICMPlanner,
    "exact": ExactPlanner,
}
"""Planner classes by name (the ``planner`` config group)."""


def make_planner(name: str, **kwargs: Any) -> Planner:
    """Builds the planner registered as ``name`` in :data:`PLANNERS` with ``kwargs``.

    Raises:
        ValueError: for an unknown name (listing the known ones) or bad keyword arguments.
    """
    try:
        cls = PLANNERS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"make_planner: unknown planner {name!r}; expected one of {sorted(PLANNERS)}"
        ) from None
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"make_planner: bad arguments for {name!r}: {exc}") from None
