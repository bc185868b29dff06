"""The fixed deviation design: the learner's closed-form objective for affine models (Eq. 5).

Every deviation score ``score(pi') - score(pi^E)`` of Eq. 3 is linear in ``(R, w)``; for
reward and edge models declared affine in their parameters
(:class:`~salnet.model.kernels.AffineModel`) the scores are ``G x + c`` with a design ``G``
computed once, so L-BFGS runs on ``sum_demos logsumexp(0, G x + c) + (l2 / 2) q(x)`` and its
gradient without an autograd graph per evaluation (:class:`FixedDesign`). The same linearity
lets :func:`check_separability` decide exactly, by a linear programme, whether the
maximum-likelihood weights exist.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from salnet.learning.lbfgs import FitResult, separating_direction
from salnet.learning.model import LearnedModel
from salnet.learning.modules import regularizer
from salnet.model.kernels import AffineModel

logger = logging.getLogger(__name__)

__all__ = ["FixedDesign", "check_separability", "model_prior", "prior_hessian"]


def model_prior(reward: nn.Module, edge: nn.Module | None) -> torch.Tensor | float:
    """The prior term of the reward and edge models (scaled by ``l2 / 2`` in the objective):
    :func:`~salnet.learning.modules.regularizer` of each."""
    return regularizer(reward) + (regularizer(edge) if edge is not None else 0.0)


def prior_hessian(
    modules: Sequence[nn.Module | None], params: Sequence[torch.Tensor]
) -> torch.Tensor | None:
    """The closed-form ``H`` (D, D) of :func:`model_prior` ``q(x) = q(0) + x^T H x`` over the
    flat ``params`` when every module is a shipped kernel model (a linear or kernel reward / edge
    model, or a feature-block sum of them) and each parameter of ``params`` is the weight vector
    of exactly one of them; else ``None`` (then :meth:`FixedDesign.build` probes the prior).

    The learner's fixed design uses it instead of ``D + 1`` autograd probes; the result is the
    probe's bit for bit, and :meth:`FixedDesign.build` still checks the quadratic at a random
    point.
    """
    blocks: list[tuple[nn.Parameter, torch.Tensor]] = []
    for m in modules:
        if m is None:
            continue
        sub = m.prior_blocks() if isinstance(m, AffineModel) else None
        if sub is None:
            return None
        blocks += sub
    where = {id(p): i for i, p in enumerate(params)}
    sizes = [p.numel() for p in params]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    D = int(offsets[-1])
    H = torch.zeros(D, D, dtype=torch.float64)
    seen: set[int] = set()
    for p, h in blocks:
        if id(p) in seen:  # one parameter in two priors: leave it to the probe
            return None
        seen.add(id(p))
        i = where.get(id(p))
        if i is None:  # frozen: a constant of the prior, no block of H
            continue
        lo, hi = offsets[i], offsets[i + 1]
        if h.shape != (hi - lo, hi - lo):
            return None
        H[lo:hi, lo:hi] = h.detach().cpu()
    if len(seen & set(where)) != len(params):  # a parameter outside every known prior
        return None
    return H


class FixedDesign:
    """The learner's objective for models affine in their parameters ``x`` (D,), in closed form.

    ``R = R0 + J_R x`` and ``w = w0 + J_w x`` make each demonstration's deviation scores
    ``G_h x + c_h`` (``G_h`` from :meth:`PolicyNeighbourhood.deviation_design`), and the prior a
    quadratic ``q(x) = q0 + b . x + x^T H x``. The objective and its gradient are then

        f(x)  = sum_h logsumexp(0, G_h x + c_h) + (l2 / 2) q(x)
        df/dx = sum_h G_h^T softmax(G_h x + c_h) + (l2 / 2) (b + 2 H x),

    i.e. minus Eq. 5's log-likelihood plus the prior, with no autograd graph per evaluation.
    """

    def __init__(
        self,
        params: Sequence[torch.Tensor],
        G: np.ndarray,
        c: np.ndarray,
        segments: list[tuple[int, int]],
        b: np.ndarray,
        H: np.ndarray,
        x0: np.ndarray,
    ) -> None:
        self.params, self.G, self.c, self.segments = params, G, c, segments
        self.b, self.H, self.x0 = b, H, x0

    @classmethod
    def build(
        cls,
        params: Sequence[torch.Tensor],
        hoods: Sequence[Any],
        coefficients: Callable[[], tuple[torch.Tensor, torch.Tensor | None]],
        designs: Any,
        prior: Callable[[], torch.Tensor | float],
        hessian: Callable[[], torch.Tensor | None] | None = None,
    ) -> FixedDesign | None:
        """The design of ``R = X_R a(x)``, ``w = X_w b(x)``.

        ``coefficients()`` returns the current ``(a, b)`` (``b`` is ``None`` without an edge
        model), ``designs`` is ``(X_R (P, D_R), X_w (E, D_w))`` (``D_w = 0`` without an edge
        model), or one such pair per neighbourhood (several MDPs), and ``prior()`` the
        squared norm; ``hessian()``, if given, the prior's closed-form ``H`` (no linear term;
        see :func:`prior_hessian`) or ``None``. ``a``, ``b`` and ``prior`` are probed at ``0``
        and the unit vectors of the flat parameters (exact for affine / quadratic maps; only the
        short coefficient vectors are evaluated, so this costs ``O(D (D_R + D_w))`` plus one
        backward pass of the prior per probe) and checked at a seeded random point; ``None``
        if they are not affine / quadratic.
        """
        sizes = [p.numel() for p in params]
        D = sum(sizes)
        saved = torch.cat([p.detach().reshape(-1) for p in params]) if params else torch.zeros(0)
        per_hood = isinstance(designs, list)

        def put(x: torch.Tensor) -> None:
            for p, chunk in zip(params, torch.split(x, sizes), strict=False):
                p.data.copy_(chunk.reshape(p.shape))

        def coef() -> torch.Tensor:
            a, b = coefficients()
            return torch.cat(
                [a.detach().reshape(-1)] + ([] if b is None else [b.detach().reshape(-1)])
            )

        def prior_and_grad(x: torch.Tensor) -> tuple[float, torch.Tensor]:
            put(x)
            q = prior()
            if not isinstance(q, torch.Tensor) or not q.requires_grad:
                return float(q), torch.zeros(D, dtype=torch.float64)
            grads = torch.autograd.grad(q, params, allow_unused=True)
            return float(q.detach()), torch.cat(
                [
                    (g if g is not None else torch.zeros_like(p)).reshape(-1).detach().cpu()
                    for g, p in zip(grads, params, strict=False)
                ]
            )

        def prior_value(x: torch.Tensor) -> float:
            put(x)
            with torch.no_grad():
                q = prior()
            return float(q.detach()) if isinstance(q, torch.Tensor) else float(q)

        probes = torch.cat(
            [saved.new_zeros(1, D), torch.eye(D, dtype=saved.dtype, device=saved.device)]
        )
        try:
            with torch.no_grad():
                cols = []
                for x in probes:
                    put(x)
                    cols.append(coef())
            C = torch.stack(cols, 1)  # (D_R + D_w, D + 1)
            c0, J = C[:, 0], C[:, 1:] - C[:, :1]
            closed = hessian() if hessian is not None else None
            if closed is not None and closed.shape == (D, D):
                q0, b, H = prior_value(probes[0]), torch.zeros(D, dtype=torch.float64), closed
            else:
                q0, b = prior_and_grad(probes[0])
                H = (
                    torch.stack([prior_and_grad(x)[1] - b for x in probes[1:]], 1) / 2
                    if D
                    else torch.zeros(0, 0, dtype=torch.float64)
                )
                H = (H + H.T) / 2
            # affine / quadratic? one check at a seeded random point
            x = torch.randn(D, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
            xd = x.to(saved.device)
            with torch.no_grad():
                put(xd)
                c_x = coef()
            q_x = prior_value(xd)
        finally:
            put(saved)
        scale = 1e-9 * (1.0 + (float(c_x.abs().max()) if c_x.numel() else 0.0))
        q_lin = q0 + float(b @ x) + float(x @ H @ x)
        if not torch.allclose(c0 + J @ xd, c_x, rtol=0, atol=scale) or abs(q_lin - q_x) > 1e-9 * (
            1.0 + abs(q_x)
        ):
            logger.info("fixed design: the models are not affine in their parameters; autograd")
            return None
        Gs, cs, segments, start = [], [], [], 0
        for i, h in enumerate(hoods):
            X_r, X_w = designs[i] if per_hood else designs
            d_r = X_r.shape[1]
            r0, J_r = X_r @ c0[:d_r], X_r @ J[:d_r]
            w0, J_w = X_w @ c0[d_r:], X_w @ J[d_r:]  # X_w (E, 0) without an edge model: zeros
            Gs.append(h.deviation_design(J_r, J_w).cpu().numpy())
            if bool(r0.any()) or bool(w0.any()):
                cs.append(h.deviation_scores(r0, w0).detach().cpu().numpy())
            else:  # linear models: the scores of R = 0, w = 0 are exact zeros (no pass)
                cs.append(np.zeros(h.num_deviations))
            segments.append((start, start + len(cs[-1])))
            start += len(cs[-1])
        G = np.concatenate(Gs) if Gs else np.zeros((0, D))
        return cls(
            params,
            G,
            np.concatenate(cs),
            segments,
            b.numpy(),
            H.numpy(),
            saved.cpu().numpy().astype(np.float64),
        )

    def scores(self, x: np.ndarray) -> np.ndarray:
        """All deviation scores (N,) at ``x``."""
        return cast(np.ndarray, self.G @ x + self.c)

    def objective(self, l2: float) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
        """``x -> (f(x), df/dx)`` (see the class docstring)."""
        G, b, H, c = self.G, self.b, self.H, self.c
        if self.segments == [(0, len(c))]:  # one demonstration: the same operations, no slicing

            def fun_one(x: np.ndarray) -> tuple[float, np.ndarray]:
                z = G @ x + c
                m = max(0.0, float(z.max(initial=0.0)))
                e = np.exp(z - m)
                total = math.exp(-m) + float(e.sum())
                f = 0.0 + (m + math.log(total))
                Hx = H @ x
                f += 0.5 * l2 * (float(b @ x) + float(x @ Hx))
                return f, G.T @ (e / total) + 0.5 * l2 * (b + 2.0 * Hx)

            return fun_one

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            z = G @ x + self.c
            weights = np.empty_like(z)
            f = 0.0
            for lo, hi in self.segments:
                zs = z[lo:hi]
                m = max(0.0, float(zs.max(initial=0.0)))
                e = np.exp(zs - m)
                total = math.exp(-m) + float(e.sum())
                f += m + math.log(total)
                weights[lo:hi] = e / total
            Hx = H @ x
            f += 0.5 * l2 * (float(b @ x) + float(x @ Hx))
            return f, G.T @ weights + 0.5 * l2 * (b + 2.0 * Hx)

        return fun

    def hessian(self, x: np.ndarray, l2: float) -> np.ndarray:
        """``d^2 f / dx^2`` (D, D): ``sum_h G_h^T (diag(p_h) - p_h p_h^T) G_h + l2 H``."""
        z = self.G @ x + self.c
        out = l2 * self.H
        for lo, hi in self.segments:
            zs, Gs = z[lo:hi], self.G[lo:hi]
            m = max(0.0, float(zs.max(initial=0.0)))
            e = np.exp(zs - m)
            p = e / (math.exp(-m) + float(e.sum()))
            gp = Gs.T @ p
            out = out + (Gs * p[:, None]).T @ Gs - np.outer(gp, gp)
        return cast(np.ndarray, out)

    def polish(self, x: np.ndarray, l2: float, result: FitResult, steps: int = 8) -> np.ndarray:
        """Newton steps from L-BFGS's converged ``x`` to the optimum at float64 precision.

        The objective is smooth and concave-negated, its Hessian D x D and cheap, so a few
        (least-squares, for coordinates the objective does not see) Newton steps, each kept only
        if it lowers the objective or the gradient without raising the objective beyond
        rounding, make the learned weights the optimum itself rather than wherever a tolerance
        stopped L-BFGS (so they do not depend on its path, thread count or tolerances).
        ``result.objective`` / ``grad_norm`` are updated.
        """
        fun = self.objective(l2)
        f, g = fun(x)
        for _ in range(steps):
            step = np.linalg.lstsq(self.hessian(x, l2), g, rcond=1e-12)[0]
            x_new = x - step
            f_new, g_new = fun(x_new)
            gn, gn_new = float(np.abs(g).max(initial=0.0)), float(np.abs(g_new).max(initial=0.0))
            if not (
                np.isfinite(f_new)
                and f_new <= f + 4 * np.finfo(float).eps * max(1.0, abs(f))
                and gn_new < gn
            ):
                break
            x, f, g = x_new, f_new, g_new
        result.objective, result.grad_norm = float(f), float(np.abs(g).max(initial=0.0))
        return x

    def assign(self, x: np.ndarray) -> None:
        """Writes ``x`` into the model's parameters."""
        xt = torch.as_tensor(x, dtype=torch.float64)
        for p, chunk in zip(
            self.params, torch.split(xt, [p.numel() for p in self.params]), strict=False
        ):
            p.data.copy_(chunk.reshape(p.shape).to(p.device, p.dtype))


def check_separability(
    model: LearnedModel,
    hoods: Sequence[Any],
    all_scores: Callable[[], torch.Tensor],
    l2: float,
    design: FixedDesign | None = None,
) -> bool | None:
    """True / False from the exact LP; ``None`` when the check was skipped or the LP failed.

    ``all_scores()`` returns every deviation score (N,) at the current parameters; with a fixed
    ``design`` the scores come from it (no re-evaluation of the neighbourhoods).
    """
    params = [p for p in model.parameters() if p.requires_grad] if design is None else []
    sizes = [p.numel() for p in params]
    D = sum(sizes) if design is None else design.G.shape[1]
    N = sum(h.num_deviations for h in hoods)
    if D > 2000 or N > 200_000:
        logger.warning("separability check skipped (%d parameters, %d deviations): unknown", D, N)
        return None
    saved = [p.detach().clone() for p in params]

    def scores(x: torch.Tensor) -> torch.Tensor:
        if design is not None:
            return torch.from_numpy(design.scores(x.cpu().numpy()))
        for p, chunk in zip(params, torch.split(x, sizes), strict=False):
            p.data.copy_(chunk.reshape(p.shape).to(p.device))
        return all_scores()

    try:
        direction = separating_direction(scores, D)
    except RuntimeError as exc:
        logger.warning("separability LP failed (%s): unknown", exc)
        return None
    finally:
        for p, s in zip(params, saved, strict=False):
            p.data.copy_(s)
    if direction is None:
        return False
    msg = (
        "the expert is separable from its policy neighbourhood: the maximum-likelihood weights do "
        "not exist (the likelihood keeps increasing along parameter direction "
        f"{np.round(direction, 3).tolist()[:8]}); "
    )
    if l2 == 0:
        logger.warning(
            msg + "with l2 = 0 the weights grow until a tolerance stops L-BFGS; set l2 > 0"
        )
    else:
        logger.warning(msg + "the L2 prior (l2 = %g) sets the scale of the learned weights", l2)
    return True
