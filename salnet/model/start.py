"""The start distribution a model is learned with, separate from the evaluation start.

SAL's score of a policy is ``F(pi) = sum_s mu0(s) V^pi(s) + sum_e w_e [pi(i) = pi(j)]``
(Boularias, Kroemer & Peters 2012, Eq. 4; the likelihood of Eq. 5 is its softmax over a policy
neighbourhood). In the one-state neighbourhood a deviation ``a'`` at ``s`` moves the return part
by the occupancy-weighted advantage ``d(s) A^pi(s, a')`` with ``d = mu0 (I - gamma P_pi)^-1``.
So ``mu0`` decides where the demonstration is evidence about the reward:

* a demonstrated state that no start state reaches has ``d(s) = 0``: its deviations change only
  the structure term, and the edge weight is fitted to explain the expert's actions there (on
  FrozenLake / CliffWalking / Taxi with the environment's single start state this makes every
  structured planner worse than the same reward planned without structure);
* the *mass* of ``mu0`` sets the scale of the return part against the structure term, which
  sums over every edge of the graph whatever ``mu0`` is.

The paper's gridworld (section 4.1) learns with ``mu0 = 1`` on every state. :func:`learning_start`
makes that the rule for any MDP: ``"demonstrated"`` puts mass 1 on every demonstrated state where
the choice of action matters (more than one valid action, not all equivalent: a FrozenLake hole
or goal whose every action ends the episode is no evidence), so the total mass is the number of
such states. Evaluation keeps the environment's own start distribution; a model-consistent
planner (``map``, ``alpha_expansion_rescaled``) optimises the model's own ``mu0``
(:func:`salnet.planning.plan_with_model`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = ["LEARNING_STARTS", "learning_start"]

#: the named learning start distributions (an (S,) array is accepted too).
LEARNING_STARTS: tuple[str, ...] = ("auto", "demonstrated", "env")


def learning_start(mdp: StructuredMDP, demonstrations: Sequence[Any], spec: Any) -> torch.Tensor:
    """The ``mu0`` a model is learned with (see the module docstring).

    Args:
        mdp: the training MDP (its ``initial`` is the environment's start distribution).
        demonstrations: the :class:`~salnet.model.demonstrations.Demonstration` s (their
            ``states`` are the demonstrated states ``S^E``).
        spec: ``"demonstrated"``: 1 on every demonstrated state with a real choice (more than
            one valid action, not all equivalent; :meth:`StructuredMDP.equivalent_action_states`);
            ``"env"``: ``mdp.initial`` unchanged; ``"auto"``: ``"demonstrated"`` for discounted
            MDPs, ``"env"`` for finite-horizon ones (a layered episode, such as the grasp
            MDP's reach -> preshape -> grasp, starts where its first layer is); or an (S,)
            array of non-negative masses.

    Returns:
        (S,) float64 masses on ``mdp.device``.

    Raises:
        ValueError: naming ``learning_start``, for an unknown name or a bad array.
    """
    if isinstance(spec, str):
        if spec not in LEARNING_STARTS:
            raise ValueError(
                f"learning_start: expected one of {', '.join(map(repr, LEARNING_STARTS))} or an "
                f"({mdp.num_states},) array, got {spec!r}"
            )
        if spec == "auto":
            spec = "demonstrated" if mdp.horizon is None else "env"
        if spec == "env":
            return mdp.initial
        S = mdp.num_states
        demo = np.zeros(S, dtype=bool)
        for d in demonstrations:
            demo[np.asarray(d.states, dtype=np.int64)] = True
        choice = (mdp.num_valid_actions.cpu().numpy() > 1) & ~mdp.equivalent_action_states()
        mask = demo & choice
        if not mask.any():
            logger.info(
                "learning_start='demonstrated': no demonstrated state has a choice of action; "
                "using the MDP's own initial distribution"
            )
            return mdp.initial
        return torch.as_tensor(mask.astype(np.float64), device=mdp.device)
    if isinstance(spec, bool) or not hasattr(spec, "__len__"):
        raise ValueError(
            f"learning_start: expected one of {', '.join(map(repr, LEARNING_STARTS))} or an "
            f"({mdp.num_states},) array, got {spec!r}"
        )
    return mdp.with_initial(spec, name="learning_start").initial
