"""Row-wise reward modules on a fixed deviation design: Eq. 5 in the distinct row values.

A row-wise reward module (:func:`~salnet.learning.modules.is_rowwise`, e.g.
:class:`~salnet.model.nets.MLPReward`) evaluated once per distinct feature row gives ``R = G u``
with ``u = net(distinct rows)`` (U,) and ``G`` the fixed (P, U) gather (one-hot rows). The
deviation scores of Eq. 3 are linear in ``(R, w)``, hence in ``u`` (and in the parameters of an
affine edge model, or the distinct values of a row-wise edge module): as a function of those
they are a fixed design with a handful of columns, built once per ``learn`` by the affine
path's :class:`~salnet.learning.design.FixedDesign`. Each evaluation is then ``u =
net(distinct rows)`` through autograd (U rows only), the likelihood and its gradient in ``u``
from the design (no policy evaluation, no sparse solve), and the net's backward from that
gradient (a vector-Jacobian product). The prior stays the modules' own, through autograd.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from salnet.learning.design import FixedDesign
from salnet.learning.modules import (
    FeatureRows,
    feature_rows,
    is_rowwise,
    regularizer,
    row_values,
)
from salnet.model.kernels import AffineModel, is_affine
from salnet.model.likelihood import PolicyNeighbourhood
from salnet.model.mdp import StructuredMDP

__all__ = ["ROW_LIMIT", "RowDesign"]

ROW_LIMIT = 256
"""The most distinct feature rows (per MDP) a row-wise module may have for :class:`RowDesign`:
the design has one column per distinct row."""


def _one_hot(inverse: torch.Tensor, offset: int, width: int) -> torch.Tensor:
    """The (N, width) float64 gather ``X[i, offset + inverse[i]] = 1``."""
    X = torch.zeros(len(inverse), width, dtype=torch.float64)
    X[torch.arange(len(inverse)), offset + inverse.cpu()] = 1.0
    return X


def _few_rows(
    module: nn.Module, xs: Sequence[torch.Tensor], limit: int
) -> list[FeatureRows] | None:
    """:func:`feature_rows` of each feature tensor, or ``None`` if the module is not row-wise or
    some tensor has more than ``limit`` distinct rows."""
    out = []
    for x in xs:
        rows = feature_rows(module, x)
        if rows is None or len(rows[0]) > limit:
            return None
        out.append(rows)
    return out


def _edge_part(
    reward: nn.Module,
    edge: nn.Module | None,
    mdps: Sequence[StructuredMDP],
    free: Sequence[nn.Parameter],
    limit: int,
) -> tuple[list[FeatureRows] | None, list[nn.Parameter]] | None:
    """``(edge rows, edge parameters)`` of the design's edge columns: ``(None, [])`` without an
    edge model, ``(None, its trainable parameters)`` for an affine one, ``(distinct rows, [])``
    for a row-wise one; ``None`` for any other (or a parameter shared with the reward)."""
    if edge is None:
        return None, []
    if isinstance(edge, AffineModel) and is_affine(edge):
        own = {id(p) for p in edge.parameters()}
        if any(id(p) in own for p in reward.parameters()):
            return None
        return None, [p for p in free if id(p) in own]
    rows = _few_rows(edge, [m.edge_features for m in mdps], limit)
    return None if rows is None else (rows, [])


class _DesignObjective(torch.autograd.Function):
    """``f(z) + (l2 / 2) sum ||p||^2`` of a fixed design and the plain prior of parameters
    ``p``, with the closed-form gradients (``df/dz`` from the design, ``l2 p``) as the backward:
    one node instead of an autograd graph per parameter for the prior."""

    @staticmethod
    def forward(
        ctx: Any,
        z: torch.Tensor,
        fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
        l2: float,
        *params: torch.Tensor,
    ) -> torch.Tensor:
        f, g = fun(z.detach().cpu().numpy())
        ctx.save_for_backward(torch.from_numpy(g).to(z.device, z.dtype), *params)
        ctx.l2 = l2
        out = z.new_tensor(f)
        if params:
            flat = torch.cat([p.reshape(-1) for p in params])
            out = out + 0.5 * l2 * flat.dot(flat)
        return out

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        g, *params = ctx.saved_tensors
        return (grad * g, None, None, *((grad * ctx.l2) * p for p in params))


class RowDesign:
    """Minus Eq. 5's log-likelihood, ``sum_h -log P_h``, of a row-wise reward module (and an
    edge model that is absent, affine in its parameters or row-wise) on a fixed design over
    ``z = (u_1, ..., u_K, e)``: ``u_k`` the reward module's values on pair ``k``'s distinct
    feature rows, ``e`` the edge model's trainable parameters (affine) or its distinct row
    values (row-wise). Build with :meth:`build`; :meth:`value` is differentiable in the modules'
    parameters."""

    def __init__(
        self,
        design: FixedDesign,
        reward: nn.Module,
        edge: nn.Module | None,
        rows: list[FeatureRows],
        edge_rows: list[FeatureRows] | None,
        edge_params: list[nn.Parameter],
    ) -> None:
        self.design, self.reward, self.edge = design, reward, edge
        self.rows, self.edge_rows, self.edge_params = rows, edge_rows, edge_params
        self.fun = design.objective(0.0)  # the likelihood part alone: the prior is added apart
        modules = [m for m in (reward, edge) if m is not None]
        # the prior: a module's own regularizer() through autograd; the default sum ||p||^2 of
        # the others' trainable parameters (regularizer) in closed form, inside the one node
        self.own_prior = [m for m in modules if callable(getattr(m, "regularizer", None))]
        self.plain_params = [
            p for m in modules if m not in self.own_prior for p in m.parameters() if p.requires_grad
        ]

    @classmethod
    def build(
        cls,
        reward: nn.Module,
        edge: nn.Module | None,
        mdps: Sequence[StructuredMDP],
        hoods: Sequence[Any],
        owner: Sequence[int],
        free: Sequence[nn.Parameter],
        limit: int = ROW_LIMIT,
    ) -> RowDesign | None:
        """The design for neighbourhoods ``hoods`` (``owner[i]``: the index in ``mdps`` of
        ``hoods[i]``'s MDP), or ``None`` where it does not apply: a reward module not row-wise
        or with more than ``limit`` distinct rows on some MDP, an edge model neither affine nor
        row-wise (with at most ``limit`` distinct rows), a neighbourhood that is not a
        :class:`PolicyNeighbourhood`, or an MDP off the CPU."""
        if not is_rowwise(reward) or not hoods:
            return None
        if any(type(h) is not PolicyNeighbourhood for h in hoods):
            return None
        if any(m.device.type != "cpu" for m in mdps):
            return None
        reward_rows = _few_rows(reward, [m.features for m in mdps], limit)
        edge_part = _edge_part(reward, edge, mdps, free, limit)
        if reward_rows is None or edge_part is None:
            return None
        edge_rows, edge_params = edge_part
        offsets = np.concatenate([[0], np.cumsum([len(u) for u, _ in reward_rows])]).astype(int)
        d_r = int(offsets[-1])
        e_offsets = np.concatenate([[0], np.cumsum([len(u) for u, _ in edge_rows or []])]).astype(
            int
        )
        d_e = int(e_offsets[-1])
        u = torch.zeros(d_r + d_e, dtype=torch.float64)

        def coefficients() -> tuple[torch.Tensor, torch.Tensor | None]:
            if edge_rows is not None:
                return u[:d_r], u[d_r:]
            if isinstance(edge, AffineModel):
                return u, edge.coefficients()
            return u, None

        designs = []
        for k, m in enumerate(mdps):
            X_r = _one_hot(reward_rows[k][1], int(offsets[k]), d_r)
            if edge_rows is not None:
                X_w = _one_hot(edge_rows[k][1], int(e_offsets[k]), d_e)
            elif isinstance(edge, AffineModel):
                X_w = edge.design_matrix(m.edge_features)
                if X_w.requires_grad:  # not affine after all: the module path refuses nothing
                    return None
                X_w = X_w.to(torch.float64)
            else:
                X_w = torch.zeros(m.num_edges, 0, dtype=torch.float64)
            designs.append((X_r, X_w))
        params: list[torch.Tensor] = [u, *edge_params]
        D = sum(p.numel() for p in params)
        design = FixedDesign.build(
            params,
            hoods,
            coefficients,
            [designs[k] for k in owner],
            lambda: 0.0,
            lambda: torch.zeros(D, D, dtype=torch.float64),
        )
        if design is None:
            return None
        return cls(design, reward, edge, reward_rows, edge_rows, edge_params)

    def variables(self) -> torch.Tensor:
        """``z`` (D,) at the modules' current parameters, differentiable in them: the reward
        module on each MDP's distinct rows, then the edge part."""
        parts = [row_values("reward_model", self.reward, r) for r in self.rows]
        if self.edge_rows is not None:
            assert self.edge is not None
            parts += [row_values("edge_model", self.edge, r) for r in self.edge_rows]
        parts += [p.reshape(-1).to(torch.float64) for p in self.edge_params]
        return torch.cat(parts)

    def value(self) -> torch.Tensor:
        """``sum_h -log P_h`` (scalar tensor) with its gradient from the design."""
        out: torch.Tensor = _DesignObjective.apply(self.variables(), self.fun, 0.0)  # type: ignore[no-untyped-call]
        return out

    def objective(self, l2: float) -> torch.Tensor:
        """The learner's objective ``sum_h -log P_h + (l2 / 2) (reg(R) + reg(w))`` (Eq. 5 and
        the prior of :func:`~salnet.learning.modules.regularizer`), differentiable in the
        modules' parameters."""
        out: torch.Tensor = _DesignObjective.apply(  # type: ignore[no-untyped-call]
            self.variables(), self.fun, l2, *self.plain_params
        )
        for m in self.own_prior:
            out = out + 0.5 * l2 * regularizer(m)
        return out
