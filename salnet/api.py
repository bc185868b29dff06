"""The convenient top level: learning with the default planner plugged in.

:mod:`salnet.learning` imports no planner, so the planner-in-the-loop policy sets
(``policy_set="planned"`` / ``"one_state+planned"``, :mod:`salnet.learning.planned`) need one
from the caller. This module may import both layers: :func:`learn` (``salnet.learn``) and
:func:`learn_noised` supply the default (:class:`PlannerInTheLoop` around
:class:`~salnet.planning.MAPPlanner`, which maximises the model's own score (M1), the score of
Eq. 4 the likelihood normalises) when the policy set plans and no planner is given; every other
call goes to :func:`salnet.learning.learn` unchanged.

Example:
    >>> import numpy as np, salnet
    >>> T = np.full((2, 2, 2), 0.5)
    >>> phi = np.eye(2)[None].repeat(2, 0)
    >>> mdp = salnet.StructuredMDP(T, phi, [[0, 1]], [0.5, 0.5], 0.9)
    >>> demo = salnet.Demonstration.full(mdp, [1, 1])
    >>> model = salnet.learn(mdp, demo, policy_set="one_state+planned", check_separable=False)
    >>> model.planned["stop_reason"]
    'expert'
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from salnet.learning.learners import learn as learn_without_planner
from salnet.learning.learners import learn_with as learn_with_without_planner
from salnet.learning.metrics import Metrics
from salnet.learning.model import LearnedModel
from salnet.learning.options import PLANNED_POLICY_SETS, LearnOptions, NeighbourhoodOptions
from salnet.learning.planned import LoopPlanner
from salnet.learning.planned_copies import learn_noised as learn_noised_without_planner
from salnet.learning.tasks import Task
from salnet.model.demonstrations import Demonstration
from salnet.model.mdp import StructuredMDP
from salnet.planning.map_planner import MAPPlanner, model_score
from salnet.planning.planners import Planner

__all__ = ["PlannerInTheLoop", "default_loop_planner", "learn", "learn_noised", "learn_with"]


class PlannerInTheLoop:
    """A :class:`~salnet.learning.planned.LoopPlanner` from any planner of
    :mod:`salnet.planning`: its stationary plan (discounted) or its first decision row (finite
    horizon), and the exact score (M1) of :func:`salnet.planning.model_score`.

    Args:
        planner: a :class:`~salnet.planning.Planner` (``plan`` and ``plan_stationary``);
            ``None``: ``MAPPlanner(**planner_options)``, the default.
        **planner_options: keyword arguments of :class:`~salnet.planning.MAPPlanner` (with
            ``planner=None`` only).

    Raises:
        ValueError: for ``planner_options`` with a ``planner``.
        TypeError: for a ``planner`` that is not a :class:`~salnet.planning.Planner`.
    """

    def __init__(self, planner: Planner | None = None, **planner_options: Any) -> None:
        if planner is not None and planner_options:
            raise ValueError(
                f"planner_options: {sorted(planner_options)} are MAPPlanner arguments; give them "
                "to your planner instead"
            )
        if planner is not None and not isinstance(planner, Planner):
            raise TypeError(
                f"planner: expected a salnet.planning Planner, got {type(planner).__name__}"
            )
        self.planner: Planner = MAPPlanner(**planner_options) if planner is None else planner

    def __repr__(self) -> str:
        return f"PlannerInTheLoop({self.planner!r})"

    def plan_policy(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor,
        edge_weights: torch.Tensor,
        init: np.ndarray | None = None,
    ) -> np.ndarray:
        """The plan (S,) of actions: stationary for a discounted MDP, row 0 of a finite-horizon
        plan. ``init`` (S,) actions (the loop's previous plan) is passed to a
        :class:`~salnet.planning.MAPPlanner`, whose ``"init"`` start uses it (not a default
        start); other planners ignore it."""
        planner = self.planner
        if init is not None and isinstance(planner, MAPPlanner):
            if mdp.horizon is None:
                warm = planner.plan_stationary(mdp, reward, edge_weights, init=init)
                return np.asarray(warm.policy.cpu().numpy())
            plan = planner.plan(mdp, reward, edge_weights, init=init)
            return np.asarray(plan.policy[0].cpu().numpy())
        if mdp.horizon is None:
            stationary = planner.plan_stationary(mdp, reward, edge_weights)
            return np.asarray(stationary.policy.cpu().numpy())
        return np.asarray(planner.plan(mdp, reward, edge_weights).policy[0].cpu().numpy())

    def score(
        self,
        mdp: StructuredMDP,
        policy: np.ndarray,
        reward: torch.Tensor,
        edge_weights: torch.Tensor,
    ) -> float:
        """The exact score (M1) of ``policy`` (:func:`salnet.planning.model_score`)."""
        return model_score(mdp, policy, reward, edge_weights)


def default_loop_planner(**planner_options: Any) -> LoopPlanner:
    """The planner of the planned loop when none is given: ``PlannerInTheLoop(MAPPlanner())``,
    or ``PlannerInTheLoop(MAPPlanner(**planner_options))`` (e.g. ``ascent="batched",
    starts=("init",)``: the warm-started fast loop of ``bench/bench_map.py``)."""
    return PlannerInTheLoop(**planner_options)


def _loop_planner(
    planner: LoopPlanner | None, loop_planner: Mapping[str, Any] | None, planned: bool
) -> LoopPlanner | None:
    """The planner :func:`learn` passes on: the caller's, or the default (with
    ``loop_planner``'s MAPPlanner options) for a planned policy set."""
    if loop_planner:
        if planner is not None:
            raise ValueError(
                f"loop_planner: {dict(loop_planner)} are options of the default loop planner; "
                "give them to your planner instead"
            )
        if not planned:
            raise ValueError(
                f"loop_planner: {dict(loop_planner)} is used by the planned policy sets only "
                f"({', '.join(PLANNED_POLICY_SETS)})"
            )
    if planner is None and planned:
        return default_loop_planner(**dict(loop_planner or {}))
    return planner


def _plans(policy_set: Any, neighbourhood: NeighbourhoodOptions | None) -> bool:
    if neighbourhood is not None:
        return neighbourhood.planned
    return isinstance(policy_set, str) and policy_set in PLANNED_POLICY_SETS


def learn(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None = None,
    *,
    planner: LoopPlanner | None = None,
    loop_planner: Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> LearnedModel:
    """:func:`salnet.learning.learn` with the default planner for the planned policy sets.

    Every argument is :func:`salnet.learning.learn`'s (flat keywords, option objects,
    ``metrics`` / ``writer``, ``validation``, ...). With ``policy_set="planned"`` or
    ``"one_state+planned"`` (flat or in ``neighbourhood=``) and no ``planner``, the planner is
    :func:`default_loop_planner`'s, built with the MAPPlanner options ``loop_planner``
    (``train.py method.loop_planner``; refused with a ``planner`` or another policy set).
    """
    planned = _plans(kwargs.get("policy_set"), kwargs.get("neighbourhood"))
    planner = _loop_planner(planner, loop_planner, planned)
    return learn_without_planner(mdp, demonstrations, planner=planner, **kwargs)


def learn_with(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None = None,
    options: LearnOptions | None = None,
    *,
    validation: Any = None,
    metrics: Metrics | None = None,
    planner: LoopPlanner | None = None,
) -> LearnedModel:
    """:func:`salnet.learning.learn_with` (one :class:`~salnet.learning.options.LearnOptions`,
    e.g. from ``LearnOptions.from_mapping(config)``) with the default planner for the planned
    policy sets (as :func:`learn`)."""
    if planner is None and options is not None and options.neighbourhood.planned:
        planner = default_loop_planner()
    return learn_with_without_planner(
        mdp, demonstrations, options, validation=validation, metrics=metrics, planner=planner
    )


def learn_noised(
    mdp: StructuredMDP,
    demonstration: Demonstration,
    make_copy: Callable[[np.random.Generator], StructuredMDP],
    *,
    planner: LoopPlanner | None = None,
    loop_planner: Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> LearnedModel:
    """:func:`salnet.learning.planned_copies.learn_noised` with the default planner for the
    planned policy sets (as :func:`learn`, ``loop_planner`` included)."""
    planned = _plans(kwargs.get("policy_set"), kwargs.get("neighbourhood"))
    planner = _loop_planner(planner, loop_planner, planned)
    return learn_noised_without_planner(mdp, demonstration, make_copy, planner=planner, **kwargs)
