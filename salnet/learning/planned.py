"""Learning against what the model plans: the planner-in-the-loop policy neighbourhood.

The one-state neighbourhood of the paper (section 3.5) normalises Eq. 3 over the expert and its
one-state deviations. Nothing then stops the learned model from preferring a policy *far* from
the expert: the policy the model itself finds most likely (the MAP plan of
:mod:`salnet.planning.map_planner`, which maximises the same score (M1)) may score far above the
expert. The planned neighbourhood adds those policies to ``Z`` as cutting planes:

1. fit with ``Z`` = the one-state set (so the loop never starts from all-tied parameters, where
   every policy scores 0 and the planner returns "action 0 everywhere");
2. plan the model's MAP policy on the training MDP (:class:`~salnet.planning.MAPPlanner`, on the
   learning objective: the MDP's discount and horizon, clipped non-negative edge weights);
3. project it on the demonstrated states (``pi'(s)`` = the plan at ``s`` in ``S^E``, the expert's
   completed action elsewhere: deviations are only taken at ``S^E``, as in the one-state set);
4. stop if that is the expert or already in ``Z`` (for every demonstration), or after
   ``max_rounds`` rounds; otherwise add it to ``Z`` with its exact (re-solved) occupancy, refit
   from the current parameters, and go to 2.

``policy_set="one_state+planned"`` keeps the one-state set in ``Z``; ``policy_set="planned"``
uses ``Z`` = the expert plus the planned policies only (step 1 still fits the one-state set to
start the loop). :func:`training_consistency` measures how often a plan reproduces the expert.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from salnet.checks import check_positive_int
from salnet.learning.demonstrations import Demonstration
from salnet.model.likelihood import POLICY_SETS, PolicyNeighbourhood, occupancy
from salnet.model.mdp import ArrayLike, StructuredMDP

logger = logging.getLogger(__name__)

__all__ = [
    "LEARN_POLICY_SETS",
    "PLANNED_POLICY_SETS",
    "PlannedNeighbourhood",
    "learn_planned",
    "training_consistency",
]

PLANNED_POLICY_SETS = ("planned", "one_state+planned")
LEARN_POLICY_SETS = (*POLICY_SETS, *PLANNED_POLICY_SETS)
"""Every ``policy_set`` :func:`salnet.learning.learn` accepts."""


class PlannedNeighbourhood:
    """``log P(pi^E)`` with ``Z`` = an optional base set plus explicitly added policies.

    Args:
        mdp: the (training) MDP.
        policy: (S,) the demonstrated (completed) policy.
        base: a :class:`~salnet.model.likelihood.PolicyNeighbourhood` of the same policy whose
            deviations stay in ``Z`` (the one-state set), or ``None``.

    Policies added with :meth:`add` are scored exactly: ``score(pi') = sum_s mu^{pi'}(s)
    R(s, pi'(s)) + sum_e w_e [pi'(i) == pi'(j)]`` with ``mu^{pi'}`` re-solved once when added.
    """

    def __init__(
        self, mdp: StructuredMDP, policy: ArrayLike, base: PolicyNeighbourhood | None = None
    ) -> None:
        self.mdp, self.base = mdp, base
        self.pairs = mdp.policy_pairs(policy)
        self.actions = mdp.pair_action[self.pairs]
        self._occ = occupancy(mdp, self.pairs)
        self._agree = self._agreement(self.actions)
        self._added: list[torch.Tensor] = []  # (S,) pairs
        self._added_occ: list[torch.Tensor] = []
        self._added_agree: list[torch.Tensor] = []

    def _agreement(self, actions: torch.Tensor) -> torch.Tensor:
        e = self.mdp.edges
        return (actions[e[:, 0]] == actions[e[:, 1]]).to(torch.float64)

    @property
    def added(self) -> list[torch.Tensor]:
        """The added policies as (S,) action tensors, in the order they were added."""
        return [self.mdp.pair_action[p] for p in self._added]

    @property
    def num_deviations(self) -> int:
        return (self.base.num_deviations if self.base is not None else 0) + len(self._added)

    def contains(self, policy: ArrayLike) -> bool:
        """Whether ``policy`` (S,) actions is the expert or already in ``Z``."""
        pairs = self.mdp.policy_pairs(policy)
        diff = int((pairs != self.pairs).sum())
        if diff == 0:
            return True
        if self.base is not None and diff == 1:
            s = int((pairs != self.pairs).nonzero()[0, 0])
            if s in set(np.asarray(self.base.states).tolist()):
                return True
        return any(bool(torch.equal(pairs, p)) for p in self._added)

    def add(self, policy: ArrayLike) -> bool:
        """Adds ``policy`` (S,) to ``Z``; returns False (and adds nothing) if it is already in."""
        if self.contains(policy):
            return False
        pairs = self.mdp.policy_pairs(policy)
        self._added.append(pairs)
        self._added_occ.append(occupancy(self.mdp, pairs))
        self._added_agree.append(self._agreement(self.mdp.pair_action[pairs]))
        return True

    def deviation_scores(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """``score(pi') - score(pi^E)`` (N,): the base set's deviations, then the added ones."""
        parts = []
        if self.base is not None:
            parts.append(self.base.deviation_scores(reward, edge_weights))
        if self._added:
            pairs, occ = torch.stack(self._added), torch.stack(self._added_occ)
            agree = torch.stack(self._added_agree)
            scores = (occ * reward[pairs]).sum(-1) + agree @ edge_weights
            own = (self._occ * reward[self.pairs]).sum() + self._agree @ edge_weights
            parts.append(scores - own)
        if not parts:
            return reward.new_zeros(0)
        return torch.cat(parts)

    def deviation_design(
        self, reward_design: torch.Tensor, edge_design: torch.Tensor
    ) -> torch.Tensor:
        """The deviation scores as a linear map (N, D), as
        :meth:`PolicyNeighbourhood.deviation_design`: every score is linear in ``(R, w)``, so
        ``deviation_scores(R0 + J_R x, w0 + J_w x) = deviation_scores(R0, w0) + G x``."""
        R = torch.as_tensor(reward_design, dtype=torch.float64, device=self.mdp.device).detach()
        W = torch.as_tensor(edge_design, dtype=torch.float64, device=self.mdp.device).detach()
        parts = []
        if self.base is not None:
            parts.append(self.base.deviation_design(R, W))
        if self._added:
            own = self._occ @ R[self.pairs] + self._agree @ W  # (D,)
            for pairs, occ, agree in zip(self._added, self._added_occ, self._added_agree):
                parts.append((occ @ R[pairs] + agree @ W - own)[None])
        if not parts:
            return R.new_zeros(0, R.shape[1])
        return torch.cat(parts)

    def __call__(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """``log P(pi^E)`` (scalar) with ``Z`` over the expert, the base set and the added ones."""
        dev = self.deviation_scores(reward, edge_weights)
        return -torch.logsumexp(torch.cat([dev.new_zeros(1), dev]), 0)


def _plan_policy(planner, mdp: StructuredMDP, reward: torch.Tensor, w: torch.Tensor) -> np.ndarray:
    w = w.clamp(min=0.0)
    if mdp.horizon is None:
        return planner.plan_stationary(mdp, reward, w).policy.cpu().numpy()
    return planner.plan(mdp, reward, w).policy[0].cpu().numpy()


def learn_planned(
    mdp: StructuredMDP,
    demonstrations: Demonstration | Sequence[Demonstration],
    *,
    policy_set: str = "one_state+planned",
    max_rounds: int = 10,
    planner_options: dict[str, Any] | None = None,
    **learn_kwargs: Any,
):
    """SAL (or a Table 1 special case) learned with the planner-in-the-loop neighbourhood.

    Args:
        mdp, demonstrations: as in :func:`salnet.learning.learn`.
        policy_set: ``"one_state+planned"`` (one-state set plus planned policies) or
            ``"planned"`` (planned policies only; the loop is still started from a one-state fit).
        max_rounds: budget of planner calls after the initial fit.
        planner_options: keyword arguments of :class:`~salnet.planning.MAPPlanner`.
        **learn_kwargs: any other :func:`salnet.learning.learn` option (``method``, ``l2``, ...);
            ``policy_set`` options of the base set do not apply.

    Returns:
        The :class:`~salnet.learning.LearnedModel` of the last fit, with ``model.planned`` a
        JSON-friendly report: ``rounds`` (planner calls), ``added`` (policies added to Z),
        ``stop_reason`` (``"expert"``: every plan is the expert, ``"in_z"``: a plan already in
        Z, ``"budget"``), ``plan_minus_expert`` (the largest exact score (M1) by which the final
        model's MAP plan, projected on each demonstration, beats the expert: > 0 means the model
        still prefers its own plan, which the one-state likelihood cannot see), ``seconds`` and
        ``policies`` (the added policies, actions per demo).

    Raises:
        ValueError: for an unknown ``policy_set``, a bad ``max_rounds`` or any
            :func:`~salnet.learning.learn` error.
    """
    from salnet.learning.sal import METHODS, learn, with_discount
    from salnet.model.start import learning_start
    from salnet.planning.map_planner import MAPPlanner, model_score

    if policy_set not in PLANNED_POLICY_SETS:
        raise ValueError(f"policy_set: expected one of {PLANNED_POLICY_SETS}, got {policy_set!r}")
    max_rounds = check_positive_int("max_rounds", max_rounds, minimum=0)
    for key in ("neighbourhoods", "init_model"):
        if learn_kwargs.pop(key, None) is not None:
            raise ValueError(f"learn_planned: {key!r} is set by the planned loop itself")
    begin = time.perf_counter()
    demos = [demonstrations] if isinstance(demonstrations, Demonstration) else list(demonstrations)
    # the planned policies are scored under the model's own learning mu0, as the likelihood is
    mu0 = learning_start(mdp, demos, learn_kwargs.get("learning_start", "auto"))
    if mu0 is not mdp.initial:
        mdp = mdp.with_initial(mu0, name="learning_start")
    model = learn(mdp, demos, policy_set="one_state", **learn_kwargs)
    method = learn_kwargs.get("method", "sal")
    train_mdp = with_discount(mdp, 0.0) if METHODS[method].myopic else mdp
    hoods = []
    for d in demos:
        base = (
            PolicyNeighbourhood(train_mdp, d.policy, "one_state", states=d.states)
            if policy_set == "one_state+planned"
            else None
        )
        hoods.append(PlannedNeighbourhood(train_mdp, d.policy, base))
    planner = MAPPlanner(**dict(planner_options or {}))
    rounds, added, stop = 0, 0, "budget"
    while rounds < max_rounds:
        rounds += 1
        with torch.no_grad():
            reward = model.reward_of(train_mdp).detach()
            w = model.edge_weights_of(train_mdp).detach()
        plan = _plan_policy(planner, train_mdp, reward, w)
        new, at_expert = 0, 0
        for d, h in zip(demos, hoods):
            proj = d.policy.copy()
            proj[d.states] = plan[d.states]
            if np.array_equal(proj, d.policy):
                at_expert += 1
            elif h.add(proj):
                new += 1
        if new == 0:
            stop = "expert" if at_expert == len(demos) else "in_z"
            break
        added += new
        model = learn(
            mdp,
            demos,
            policy_set="one_state",
            neighbourhoods=hoods,
            init_model=model,
            **learn_kwargs,
        )
    # does the final model still prefer its own plan to the expert? (score (M1), exact)
    with torch.no_grad():
        reward = model.reward_of(train_mdp).detach()
        w = model.edge_weights_of(train_mdp).detach().clamp(min=0.0)  # as planned
    # the planner is deterministic: unless the model was refitted after the last plan (the budget
    # ran out), the last plan is the final model's plan
    if stop == "budget":
        plan = _plan_policy(planner, train_mdp, reward, w)
    gaps = []
    for d in demos:
        proj = d.policy.copy()
        proj[d.states] = plan[d.states]
        gaps.append(
            model_score(train_mdp, proj, reward, w) - model_score(train_mdp, d.policy, reward, w)
        )
    model.planned = {
        "policy_set": policy_set,
        "rounds": rounds,
        "added": added,
        "stop_reason": stop,
        "plan_minus_expert": max(gaps),
        "seconds": time.perf_counter() - begin,
        "policies": [[p.cpu().tolist() for p in h.added] for h in hoods],
    }
    logger.info(
        "planned neighbourhood: %d rounds, %d policies added, stopped: %s", rounds, added, stop
    )
    return model


def training_consistency(
    plan_policy: ArrayLike, demonstration: Demonstration, mdp: StructuredMDP | None = None
) -> float:
    """Share of demonstrated states where a plan on the training MDP plays the expert's action.

    Args:
        plan_policy: (S,) stationary actions, or (H, S) a non-stationary plan; for (H, S) the
            decision at each state's own time step is used when ``mdp`` is a layered
            finite-horizon MDP (:meth:`~salnet.model.mdp.StructuredMDP.layers`), else row 0.
        demonstration: the expert's :class:`~salnet.learning.Demonstration` (``S^E`` and actions).
        mdp: the training MDP (only needed for layered plans).

    Returns:
        ``mean_{s in S^E} [plan(s) == pi^E(s)]`` in [0, 1].

    Raises:
        ValueError: if the plan's state dimension does not match the demonstration.
    """
    plan = np.asarray(
        plan_policy.detach().cpu() if isinstance(plan_policy, torch.Tensor) else plan_policy
    )
    S = len(demonstration.policy)
    if plan.ndim not in (1, 2) or plan.shape[-1] != S:
        raise ValueError(
            f"plan_policy: expected shape ({S},) or (H, {S}) for a demonstration over {S} states, "
            f"got {plan.shape}"
        )
    if plan.ndim == 2:
        row = np.zeros(S, dtype=np.int64)
        if mdp is not None and mdp.horizon is not None:
            try:
                row = np.clip(mdp.layers(), 0, plan.shape[0] - 1)
            except ValueError:
                pass
        plan = plan[row, np.arange(S)]
    states = demonstration.states
    if len(states) == 0:
        raise ValueError("demonstration: no demonstrated states")
    return float(np.mean(plan[states] == demonstration.policy[states]))
