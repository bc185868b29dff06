"""Learning against what the model plans: the planner-in-the-loop policy neighbourhood.

The one-state neighbourhood of the paper (section 3.5) normalises Eq. 3 over the expert and its
one-state deviations. Nothing then stops the learned model from preferring a policy *far* from
the expert: the policy the model itself finds most likely (the MAP plan of
:mod:`salnet.planning.map_planner`, which maximises the same score (M1)) may score far above the
expert. The planned neighbourhood adds those policies to ``Z`` as cutting planes:

1. fit with ``Z`` = the one-state set (so the loop never starts from all-tied parameters, where
   every policy scores 0 and the planner returns "action 0 everywhere");
2. plan the model's MAP policy on the training MDP with the planner the caller gives (a
   :class:`LoopPlanner`; :func:`salnet.learn` supplies the default,
   :class:`salnet.api.PlannerInTheLoop` around :class:`~salnet.planning.MAPPlanner`), on the
   learning objective: the MDP's discount and horizon, clipped non-negative edge weights;
3. project it on the demonstrated states (``pi'(s)`` = the plan at ``s`` in ``S^E``, the expert's
   completed action elsewhere: deviations are only taken at ``S^E``, as in the one-state set);
4. stop if that is the expert or already in ``Z`` (for every demonstration), or after
   ``max_rounds`` rounds; otherwise add it to ``Z`` with its exact (re-solved) occupancy, refit
   from the current parameters, and go to 2.

``policy_set="one_state+planned"`` keeps the one-state set in ``Z``; ``policy_set="planned"``
uses ``Z`` = the expert plus the planned policies only (step 1 still fits the one-state set to
start the loop). :func:`training_consistency` measures how often a plan reproduces the expert.

Learning does not import planning: :func:`learn_planned` receives its planner.
"""

from __future__ import annotations

import inspect
import logging
import time
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from salnet.learning.metrics import Metrics, as_metrics
from salnet.learning.model import LearnedModel
from salnet.learning.options import LEARN_POLICY_SETS, PLANNED_POLICY_SETS, LearnOptions
from salnet.learning.sal import METHODS, fit_table1, with_discount
from salnet.learning.tasks import LearningData, prepare
from salnet.model.demonstrations import Demonstration
from salnet.model.likelihood import PolicyNeighbourhood, occupancy
from salnet.model.mdp import ArrayLike, StructuredMDP

logger = logging.getLogger(__name__)

__all__ = [
    "LEARN_POLICY_SETS",
    "PLANNED_POLICY_SETS",
    "LoopPlanner",
    "PlannedNeighbourhood",
    "learn_planned",
    "planned_loop",
    "training_consistency",
]


@runtime_checkable
class LoopPlanner(Protocol):
    """What the planned loop needs from a planner (:class:`salnet.api.PlannerInTheLoop` wraps
    any :class:`~salnet.planning.Planner`).

    ``reward`` is (P,) per pair and ``edge_weights`` (E,), already clipped non-negative.
    """

    def plan_policy(
        self, mdp: StructuredMDP, reward: torch.Tensor, edge_weights: torch.Tensor
    ) -> np.ndarray:
        """The model's MAP policy (S,) of actions (a finite-horizon plan's first decision row)."""

    def score(
        self,
        mdp: StructuredMDP,
        policy: np.ndarray,
        reward: torch.Tensor,
        edge_weights: torch.Tensor,
    ) -> float:
        """The exact score (M1) of a deterministic stationary policy (S,) under ``mdp.initial``."""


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
            for pairs, occ, agree in zip(
                self._added, self._added_occ, self._added_agree, strict=False
            ):
                parts.append((occ @ R[pairs] + agree @ W - own)[None])
        if not parts:
            return R.new_zeros(0, R.shape[1])
        return torch.cat(parts)

    def __call__(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """``log P(pi^E)`` (scalar) with ``Z`` over the expert, the base set and the added ones."""
        dev = self.deviation_scores(reward, edge_weights)
        return -torch.logsumexp(torch.cat([dev.new_zeros(1), dev]), 0)


def _check_planner(planner: Any, policy_set: str) -> LoopPlanner:
    if planner is None:
        raise ValueError(
            f"planner: policy_set={policy_set!r} plans the model in the loop and needs a planner; "
            "give planner=salnet.api.PlannerInTheLoop() (any salnet.planning planner inside) or "
            "call salnet.learn, which supplies the default MAP planner"
        )
    if not isinstance(planner, LoopPlanner):
        raise TypeError(
            f"planner: expected a LoopPlanner (plan_policy and score; wrap a planner in "
            f"salnet.api.PlannerInTheLoop), got {type(planner).__name__}"
        )
    return planner


def _projected(plan: np.ndarray, demo: Demonstration) -> np.ndarray:
    """``pi'(s)`` = the plan at the demonstrated states, the expert's action elsewhere."""
    proj = demo.policy.copy()
    proj[demo.states] = plan[demo.states]
    return proj


def _model_parts(model: LearnedModel, mdp: StructuredMDP) -> tuple[torch.Tensor, torch.Tensor]:
    """The model's reward (P,) and clipped non-negative edge weights (E,), as planned."""
    with torch.no_grad():
        reward = model.reward_of(mdp).detach()
        w = model.edge_weights_of(mdp).detach().clamp(min=0.0)
    return reward, w


def _plan(
    planner: LoopPlanner,
    mdp: StructuredMDP,
    reward: torch.Tensor,
    edge_weights: torch.Tensor,
    previous: np.ndarray | None,
) -> np.ndarray:
    """The planner's plan; the previous round's plan goes along as ``init`` to a planner whose
    ``plan_policy`` takes one (:class:`salnet.api.PlannerInTheLoop`: the warm start of a
    ``MAPPlanner(starts=("init", ...))``; the default planner does not use it)."""
    if previous is not None and "init" in inspect.signature(planner.plan_policy).parameters:
        return planner.plan_policy(mdp, reward, edge_weights, init=previous)  # type: ignore[call-arg]
    return planner.plan_policy(mdp, reward, edge_weights)


def planned_loop(
    data: LearningData,
    options: LearnOptions,
    *,
    planner: Any,
    metrics: Metrics | None = None,
) -> LearnedModel:
    """The planner-in-the-loop learner on prepared data (the module docstring's steps 1-4);
    :func:`learn_planned` documents the report in ``model.planned``.

    Args:
        data: one training pair, no held-out pairs (:func:`salnet.learning.tasks.prepare`).
        options: ``options.neighbourhood.policy_set`` is ``"planned"`` or
            ``"one_state+planned"``; ``max_rounds`` is the budget of planner calls.
        planner: a :class:`LoopPlanner`.
        metrics: optional sink of the ``train/*`` scalars (every refit writes them again).

    Raises:
        ValueError: for several MDPs, a validation pair, ready-made neighbourhoods or a warm
            start (the loop sets those itself), or no planner.
    """
    begin = time.perf_counter()
    nb = options.neighbourhood
    policy_set = nb.policy_set
    if policy_set not in PLANNED_POLICY_SETS:
        raise ValueError(f"policy_set: expected one of {PLANNED_POLICY_SETS}, got {policy_set!r}")
    if not data.single or data.validation:
        raise ValueError(
            f"policy_set={policy_set!r}: the planned loop learns from one MDP without "
            "validation; use policy_set='one_state' for several MDPs or model selection"
        )
    for key, value in (
        ("neighbourhoods", nb.neighbourhoods),
        ("init_model", options.model.init_model),
    ):
        if value is not None:
            raise ValueError(f"learn_planned: {key!r} is set by the planned loop itself")
    loop_planner = _check_planner(planner, policy_set)
    mdp, demos = data.tasks[0]
    base = options.replace(policy_set="one_state")
    model = fit_table1(data, base, metrics)
    train_mdp = with_discount(mdp, 0.0) if METHODS[options.method].myopic else mdp
    hoods = [
        PlannedNeighbourhood(
            train_mdp,
            d.policy,
            PolicyNeighbourhood(train_mdp, d.policy, "one_state", states=d.states)
            if policy_set == "one_state+planned"
            else None,
        )
        for d in demos
    ]
    rounds, added, stop = 0, 0, "budget"
    plan: np.ndarray | None = None
    while rounds < nb.max_rounds:
        rounds += 1
        plan = _plan(loop_planner, train_mdp, *_model_parts(model, train_mdp), plan)
        new, at_expert = 0, 0
        for d, h in zip(demos, hoods, strict=False):
            proj = _projected(plan, d)
            if np.array_equal(proj, d.policy):
                at_expert += 1
            elif h.add(proj):
                new += 1
        if new == 0:
            stop = "expert" if at_expert == len(demos) else "in_z"
            break
        added += new
        model = fit_table1(data, base.replace(neighbourhoods=hoods, init_model=model), metrics)
    # does the final model still prefer its own plan to the expert? (score (M1), exact)
    reward, w = _model_parts(model, train_mdp)
    # the planner is deterministic: unless the model was refitted after the last plan (the budget
    # ran out), the last plan is the final model's plan
    if stop == "budget":
        plan = _plan(loop_planner, train_mdp, reward, w, plan)
    assert plan is not None  # max_rounds >= 1
    gaps = [
        loop_planner.score(train_mdp, _projected(plan, d), reward, w)
        - loop_planner.score(train_mdp, d.policy, reward, w)
        for d in demos
    ]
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


def learn_planned(
    mdp: StructuredMDP,
    demonstrations: Demonstration | Sequence[Demonstration],
    *,
    planner: Any = None,
    policy_set: str = "one_state+planned",
    max_rounds: int = 10,
    metrics: Metrics | None = None,
    writer: Any = None,
    **learn_kwargs: Any,
) -> LearnedModel:
    """SAL (or a Table 1 special case) learned with the planner-in-the-loop neighbourhood.

    Args:
        mdp, demonstrations: as in :func:`salnet.learning.learn` (one MDP).
        planner: a :class:`LoopPlanner`, e.g. ``salnet.api.PlannerInTheLoop()`` (the default
            :class:`~salnet.planning.MAPPlanner`) or ``PlannerInTheLoop(MAPPlanner(**options))``;
            required (``None`` is refused with a ValueError saying so).
        policy_set: ``"one_state+planned"`` (one-state set plus planned policies) or
            ``"planned"`` (planned policies only; the loop is still started from a one-state fit).
        max_rounds: budget of planner calls after the initial fit.
        metrics, writer: optional metrics sink, or a SummaryWriter wrapped into one.
        **learn_kwargs: any other flat keyword of :func:`salnet.learning.learn` (``method``,
            ``l2``, ...); ``policy_set`` options of the base set do not apply.

    Returns:
        The :class:`~salnet.learning.LearnedModel` of the last fit, with ``model.planned`` a
        JSON-friendly report: ``rounds`` (planner calls), ``added`` (policies added to Z),
        ``stop_reason`` (``"expert"``: every plan is the expert, ``"in_z"``: a plan already in
        Z, ``"budget"``), ``plan_minus_expert`` (the largest exact score (M1) by which the final
        model's MAP plan, projected on each demonstration, beats the expert: > 0 means the model
        still prefers its own plan, which the one-state likelihood cannot see), ``seconds`` and
        ``policies`` (the added policies, actions per demo).

    Raises:
        ValueError: for an unknown ``policy_set``, a bad ``max_rounds``, no planner or any
            :func:`~salnet.learning.learn` error.
    """
    if policy_set not in PLANNED_POLICY_SETS:
        raise ValueError(f"policy_set: expected one of {PLANNED_POLICY_SETS}, got {policy_set!r}")
    method = learn_kwargs.pop("method", "sal")
    seed = learn_kwargs.pop("seed", 0)
    validation = learn_kwargs.pop("validation", None)
    options = LearnOptions.build(
        method=method,
        seed=seed,
        flat={**learn_kwargs, "policy_set": policy_set, "max_rounds": max_rounds},
        where="learn_planned()",
    )
    data = prepare(mdp, demonstrations, validation, options.neighbourhood.learning_start)
    return planned_loop(data, options, planner=planner, metrics=as_metrics(metrics, writer))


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
