"""The learned model: a reward module, an optional edge module and what the learner reported.

Eq. 4 of the paper scores a policy by its return under ``R`` plus the structure term
``sum_e w_e [pi(i) = pi(j)]``; a :class:`LearnedModel` holds the two modules that give ``R``
(per state-action pair) and ``w`` (per edge) on any MDP with the training features, and the
report of the fit that chose their parameters. Planning with it is
:func:`salnet.planning.plan_with_model`.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import nn

from salnet.learning.lbfgs import FitResult
from salnet.learning.modules import module_output
from salnet.model.mdp import StructuredMDP

__all__ = ["LearnedModel"]


class LearnedModel(nn.Module):
    """A reward model and an optional edge model, with what the learner reported.

    Attributes:
        reward: ``R(s, a)`` model: any ``nn.Module`` mapping features (P, K) to (P,)
            (:class:`LinearReward`, :class:`KernelReward`, :class:`salnet.model.nets.MLPReward`,
            ...).
        edge: edge-weight model (E, K_e) -> (E,) or ``None`` (no structure term: MaxEnt,
            logistic regression).
        method: the Table 1 row it was learned as.
        result: the :class:`FitResult` of the chosen L-BFGS run (``None`` if not trained).
        separable: whether the neighbourhood was separable (the plain MLE does not exist);
            ``None`` when not checked (skipped, too large, the LP failed, or a model not affine
            in its parameters).
        selection: with restarts or a held-out pair, the fits tried and the one chosen
            (``criterion``, ``candidates``, ``chosen``, ``why``); ``None`` for a single fit.
        planned: the planner-in-the-loop report (set only by
            :func:`salnet.learning.planned.learn_planned`).
        noised: the noised-copies report (set only by
            :func:`salnet.learning.planned_copies.learn_noised`).
    """

    planned: dict[str, Any]
    noised: dict[str, Any]

    def __init__(self, reward: nn.Module, edge: nn.Module | None, method: str = "sal") -> None:
        super().__init__()
        self.reward, self.edge, self.method = reward, edge, method
        self.result: FitResult | None = None
        self.separable: bool | None = None
        #: (S,) the ``mu0`` the model was learned under (``None``: unknown, e.g. given weights).
        self.learning_start: torch.Tensor | None = None
        self.selection: dict[str, Any] | None = None

    def reward_of(self, mdp: StructuredMDP) -> torch.Tensor:
        """Per-pair reward (P,) on any MDP with the same feature layout: exactly the reward the
        learner optimised (the same function of the same parameters)."""
        return module_output("reward_model", self.reward, mdp.features, mdp.num_pairs)

    def edge_weights_of(self, mdp: StructuredMDP) -> torch.Tensor:
        """Per-edge structure weight (E,) (zeros when the method has no structure term)."""
        if self.edge is None:
            return torch.zeros(mdp.num_edges, dtype=torch.float64, device=mdp.device)
        return module_output("edge_model", self.edge, mdp.edge_features, mdp.num_edges)

    @property
    def theta(self) -> torch.Tensor:
        """Primal reward weights (linear kernels), detached."""
        return cast(torch.Tensor, self.reward.theta).detach()

    @property
    def lam(self) -> torch.Tensor:
        """Primal edge weights (linear kernels); zeros of unknown length if there is no edge
        model."""
        if self.edge is None:
            return torch.zeros(0, dtype=torch.float64)
        return cast(torch.Tensor, self.edge.theta).detach()

    def summary(self) -> dict[str, Any]:
        """JSON-friendly description: method, primal weights where they exist, fit statistics."""
        out: dict[str, Any] = {"method": self.method}
        try:
            out["reward_weights"] = self.theta.detach().cpu().tolist()
        except (AttributeError, ValueError):
            out["reward_weights"] = None
        try:
            out["edge_weights"] = self.lam.detach().cpu().tolist() if self.edge is not None else []
        except (AttributeError, ValueError):
            out["edge_weights"] = None
        if self.result is not None:
            r = self.result
            out.update(
                objective=r.objective,
                iterations=r.iterations,
                grad_norm=r.grad_norm,
                train_seconds=r.seconds,
                converged=r.converged,
                stop_reason=r.stop_reason,
            )
        out["separable"] = self.separable
        if self.selection is not None:
            out["selection"] = self.selection
        return out
