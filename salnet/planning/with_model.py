"""Planning with a learned model: the one place that turns a model into planner inputs.

Every env plug-in, study and API call plans a learned model through :func:`plan_with_model`
(Boularias, Kroemer & Peters 2012, section 3.6): the model's reward ``R(s, a)`` and edge weights
``w_e`` on the test MDP, with one rule for negative edge weights (clipped to 0: the Potts planners
of Algorithm 2 and the MAP planner need ``w >= 0``; a negative weight, a learned preference for
*disagreeing* neighbours, is outside that model), and the model's own learning start ``mu0``
(:mod:`salnet.model.start`) as the start distribution the planner's score uses, while the
evaluation of the plan keeps the environment's start distribution.

Which planner is the default (:data:`DEFAULT_PLANNER`) is decided by measurement
(``bench/user_defaults.py``, README "Your own environments"): on FrozenLake 4x4 / 8x8,
CliffWalking, Taxi and six random FrozenLake maps, with and without feature noise, every planner
that uses the learned edge weights (Algorithm 2, its rescaled variant, the model-consistent
``map``) falls below the same reward planned without structure in some cell, so the safe
default is ``greedy`` (lambda = 0 at plan time). Structure at plan time is opt-in
(``planner="map"``, ...), where it pays off on a user's own validation.
"""

from __future__ import annotations

import logging
import weakref
from typing import Any

import torch

from salnet.model.mdp import StructuredMDP
from salnet.planning.planners import Planner, PlanResult, StationaryPlanResult, make_planner

logger = logging.getLogger(__name__)

__all__ = ["DEFAULT_PLANNER", "PLAN_STARTS", "plan_with_model", "planner_inputs"]

#: the planner of user environments and of :func:`plan_with_model` when none is given: the
#: only one never below the learned reward planned without structure in bench/user_defaults.py.
DEFAULT_PLANNER = "greedy"
#: which ``mu0`` the planner's score uses.
PLAN_STARTS: tuple[str, ...] = ("model", "mdp")
_WARNED: weakref.WeakSet[Any] = weakref.WeakSet()  # models whose clipping was already reported


def planner_inputs(model: Any, mdp: StructuredMDP) -> tuple[torch.Tensor, torch.Tensor, int]:
    """``(reward (P,), edge_weights (E,), clipped)`` of ``model`` on ``mdp``, detached.

    Negative edge weights are clipped to 0 (a warning the first time per model, then debug
    logs); ``clipped`` counts them.

    Args:
        model: anything with ``reward_of(mdp)`` and ``edge_weights_of(mdp)`` (a
            :class:`~salnet.learning.LearnedModel`).
        mdp: the MDP to plan on (same feature layout as the training MDP).

    Raises:
        ValueError: if the model's outputs have the wrong shape or are not finite.
    """
    with torch.no_grad():
        reward = model.reward_of(mdp).detach()
        w = model.edge_weights_of(mdp).detach()
    if reward.shape != (mdp.num_pairs,):
        raise ValueError(
            f"model.reward_of(mdp): expected shape ({mdp.num_pairs},), got {tuple(reward.shape)}"
        )
    if w.shape != (mdp.num_edges,):
        raise ValueError(
            f"model.edge_weights_of(mdp): expected shape ({mdp.num_edges},), got {tuple(w.shape)}"
        )
    for name, x in (("reward_of", reward), ("edge_weights_of", w)):
        if not bool(torch.isfinite(x).all()):
            raise ValueError(f"model.{name}(mdp): non-finite values (NaN or inf)")
    negative = w < 0
    clipped = int(negative.sum())
    if clipped:
        try:
            first = model not in _WARNED
            _WARNED.add(model)
        except TypeError:  # not weak-referenceable
            first = True
        (logger.warning if first else logger.debug)(
            "%s: %d negative edge weights (min %.3g) clipped to 0 for planning: the Potts "
            "planners need w >= 0",
            getattr(model, "method", "model"),
            clipped,
            float(w.min()),
        )
        w = w.clamp(min=0.0)
    return reward, w, clipped


def plan_with_model(
    model: Any,
    mdp: StructuredMDP,
    planner: Planner | str | None = None,
    *,
    horizon: int | None = None,
    start: str = "model",
) -> PlanResult | StationaryPlanResult:
    """Plans ``model`` on ``mdp``: ``planner.plan`` over ``horizon`` steps, or
    ``planner.plan_stationary`` for a discounted MDP without a horizon.

    Args:
        model: a learned model (``reward_of``, ``edge_weights_of``, optional ``learning_start``).
        mdp: the test MDP.
        planner: a :class:`~salnet.planning.Planner`, a planner name, or ``None`` for
            :data:`DEFAULT_PLANNER` (discount: the MDP's own). A fitted
            :class:`~salnet.planning.robust.RobustPlanner` plans its base planner on the
            model tempered with its choice (``prepare_model``).
        horizon: planning steps; default ``mdp.horizon``; ``None`` for a discounted MDP plans
            the stationary policy.
        start: ``"model"``: the planner's score uses the model's learning ``mu0``
            (``model.learning_start``, where it has one of ``mdp``'s size), the distribution the
            model was fitted under; ``"mdp"``: ``mdp.initial``.

    Returns:
        The planner's result (``policy`` (H, S) or (S,)).

    Raises:
        ValueError: for an unknown ``start``, a bad planner name or the planner's own checks.
    """
    if start not in PLAN_STARTS:
        raise ValueError(f"start: expected one of {PLAN_STARTS}, got {start!r}")
    if planner is None or isinstance(planner, str):
        planner = make_planner(DEFAULT_PLANNER if planner is None else planner)
    prepare = getattr(planner, "prepare_model", None)
    if callable(prepare):  # planner=robust: its chosen (edge scale, temperature), its base
        prepared: tuple[Any, Planner] = prepare(model, mdp)
        model, planner = prepared
    reward, w, _ = planner_inputs(model, mdp)
    mu0 = getattr(model, "learning_start", None) if start == "model" else None
    if mu0 is not None and tuple(mu0.shape) == (mdp.num_states,):
        mdp = mdp.with_initial(mu0.to(mdp.device), name="model.learning_start")
    H = mdp.horizon if horizon is None else horizon
    if H is None:
        return planner.plan_stationary(mdp, reward, w)
    return planner.plan(mdp, reward, w, H)
