"""Learning reward and edge kernels from demonstrations: SAL and its Table 1 special cases.

Paper Table 1: one model covers four methods.

==========  ==================  ==========================
method      discount            structure graph
==========  ==================  ==========================
``sal``     the MDP's gamma     on  (Structured Apprenticeship Learning)
``maxent``  the MDP's gamma     off (lambda = 0: MaxEnt IRL, policy form)
``amn``     0                   on  (Associative Markov Network)
``logreg``  0                   off (logistic regression)
==========  ==================  ==========================

With ``gamma = 0`` the occupancy is ``mu0``, "a constant factor that can be included in the
features" (section 3.4), so AMN and logistic regression see ``mu0(s) R(s, a)``.

The objective minimised by :func:`learn` is

    - sum_demos log P(pi^E)  +  (l2 / 2) (||R||_H^2 + ||w||_H^2)

(Eq. 5 with an isotropic Gaussian prior in the RKHS; for linear kernels ``||theta||^2 +
||lambda||^2``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from salnet.learning.demonstrations import Demonstration
from salnet.learning.lbfgs import FitResult, fit, fit_arrays, separating_direction
from salnet.learning.options import (
    LEARNERS,
    OptimizerOptions,
    check_choice,
    check_demonstrations,
    check_fixed_reward,
    check_l2,
)
from salnet.model.kernels import (
    KERNELS,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
    unique_rows,
)
from salnet.model.likelihood import POLICY_SETS, PolicyNeighbourhood
from salnet.model.mdp import StructuredMDP
from salnet.model.start import learning_start as _learning_start

logger = logging.getLogger(__name__)

__all__ = ["METHODS", "LearnedModel", "MethodSpec", "learn", "with_discount"]


@dataclass(frozen=True)
class MethodSpec:
    """A row of Table 1: whether the structure graph is used and whether gamma is forced to 0."""

    edges: bool
    myopic: bool


METHODS: Mapping[str, MethodSpec] = {
    "sal": MethodSpec(edges=True, myopic=False),
    "maxent": MethodSpec(edges=False, myopic=False),
    "amn": MethodSpec(edges=True, myopic=True),
    "logreg": MethodSpec(edges=False, myopic=True),
}


def with_discount(mdp: StructuredMDP, discount: float) -> StructuredMDP:
    """A shallow copy of ``mdp`` with another discount (e.g. 0 for AMN / logistic regression)."""
    new = mdp.to(mdp.device)
    gamma = float(discount)
    hi_ok = gamma <= 1.0 if mdp.horizon is not None else gamma < 1.0
    if not (0.0 <= gamma and hi_ok):
        raise ValueError(f"discount: {gamma} is out of range for {mdp!r}")
    new.discount = gamma
    return new


class LearnedModel(nn.Module):
    """A reward model and an optional edge model, with what the learner reported.

    Attributes:
        reward: ``R(s, a)`` model (:class:`LinearReward` or :class:`KernelReward`).
        edge: edge-weight model or ``None`` (no structure term: MaxEnt, logistic regression).
        method: the Table 1 row it was learned as.
        result: the :class:`FitResult` of the L-BFGS run (``None`` if not trained).
        separable: whether the neighbourhood was separable (the plain MLE does not exist);
            ``None`` when not checked (skipped, too large, or the LP failed).
    """

    def __init__(self, reward: nn.Module, edge: nn.Module | None, method: str = "sal") -> None:
        super().__init__()
        self.reward, self.edge, self.method = reward, edge, method
        self.result: FitResult | None = None
        self.separable: bool | None = None
        #: (S,) the ``mu0`` the model was learned under (``None``: unknown, e.g. given weights).
        self.learning_start: torch.Tensor | None = None

    def reward_of(self, mdp: StructuredMDP) -> torch.Tensor:
        """Per-pair reward (P,) on any MDP with the same feature layout."""
        return self.reward(mdp.features)

    def edge_weights_of(self, mdp: StructuredMDP) -> torch.Tensor:
        """Per-edge structure weight (E,) (zeros when the method has no structure term)."""
        if self.edge is None:
            return torch.zeros(mdp.num_edges, dtype=torch.float64, device=mdp.device)
        return self.edge(mdp.edge_features)

    @property
    def theta(self) -> torch.Tensor:
        """Primal reward weights (linear kernels), detached."""
        return self.reward.theta.detach()

    @property
    def lam(self) -> torch.Tensor:
        """Primal edge weights (linear kernels); zeros of unknown length if there is no edge model."""
        if self.edge is None:
            return torch.zeros(0, dtype=torch.float64)
        return self.edge.theta.detach()

    def summary(self) -> dict:
        """JSON-friendly description: method, primal weights where they exist, fit statistics."""
        out: dict = {"method": self.method}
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
        return out


def _make_reward(
    kernel: str, params: Mapping | None, mdp: StructuredMDP, demos, fixed, representer: bool
) -> nn.Module:
    if kernel == "linear" and not representer:
        return LinearReward(mdp.num_features, fixed=fixed)
    if fixed:
        raise ValueError(
            "fixed_reward: fixed coordinates need the primal linear reward (reward_kernel='linear', "
            "representer=False)"
        )
    pairs = torch.cat([mdp.pair_index(d.states, d.policy[d.states]) for d in demos])
    return KernelReward(unique_rows(mdp.features[pairs]), kernel, params)


def _make_edge(kernel: str, mdp: StructuredMDP, demos) -> nn.Module:
    if kernel == "linear":
        return LinearEdgeWeights(mdp.num_edge_features)
    e = mdp.edges.cpu().numpy()
    rows = []
    for d in demos:
        demo = np.zeros(mdp.num_states, bool)
        demo[d.states] = True
        agree = demo[e[:, 0]] & demo[e[:, 1]] & (d.policy[e[:, 0]] == d.policy[e[:, 1]])
        rows.append(mdp.edge_features[torch.as_tensor(np.nonzero(agree)[0])])
    support = unique_rows(torch.cat(rows))
    if len(support) == 0:
        raise ValueError("edge_kernel: the expert agrees on no demonstrated edge, so E^E is empty")
    return KernelEdgeWeights(support, kernel)


#: largest feature magnitude :func:`learn` accepts (beyond it the objective's exponentials and
#: squared norms overflow, or the fit returns theta = 0 while reporting success).
MAX_FEATURE_SCALE = 1e12


def check_feature_scale(mdp: StructuredMDP) -> None:
    """Refuses reward / edge features that are not finite or whose magnitude exceeds
    :data:`MAX_FEATURE_SCALE`.

    Raises:
        ValueError: naming the features, their largest magnitude and the fix (rescale them).
    """
    for name, feats in (("features", mdp.features), ("edge_features", mdp.edge_features)):
        if feats is None or feats.numel() == 0:
            continue
        top = float(feats.abs().max())
        if not math.isfinite(top) or top > MAX_FEATURE_SCALE:
            raise ValueError(
                f"mdp.{name}: largest magnitude {top:.3g} is not finite or above "
                f"{MAX_FEATURE_SCALE:g}; rescale the features (e.g. to [0, 1]) before learning"
            )


def learn(
    mdp: StructuredMDP,
    demonstrations: Demonstration | Sequence[Demonstration],
    *,
    method: str = "sal",
    reward_kernel: str = "linear",
    reward_kernel_params: Mapping[str, float] | None = None,
    edge_kernel: str = "linear",
    policy_set: str = "one_state",
    learning_start: str | np.ndarray | torch.Tensor = "auto",
    l2: float = 1e-2,
    fixed_reward: Mapping[int, float] | None = None,
    representer: bool = False,
    reward_model: nn.Module | None = None,
    num_samples: int = 256,
    deviations: int = 1,
    seed: int = 0,
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    check_separable: bool = True,
    fixed_design: bool | None = None,
    dense_limit: int | None = None,
    writer=None,
    progress: bool = False,
    neighbourhoods: Sequence | None = None,
    init_model: LearnedModel | None = None,
) -> LearnedModel:
    """Maximises the expert's log-likelihood (Eq. 5) plus an L2 prior with L-BFGS.

    Args:
        mdp: the training MDP.
        demonstrations: one or more :class:`Demonstration` s; their log-likelihoods add.
        method: a row of Table 1: ``"sal"``, ``"maxent"``, ``"amn"`` or ``"logreg"``; or
            ``"mce_irl"`` (:func:`salnet.learning.learn_mce_irl`, linear reward only: the kernel,
            edge and policy-set options must keep their defaults).
        reward_kernel: kernel of R (``"linear"`` uses the primal weights theta directly unless
            ``representer``;
            ``"quadratic"``, ``"hamming"``, ``"rbf"`` use representer weights alpha over the
            expert's distinct state-action feature vectors).
        reward_kernel_params: e.g. ``{"c": 1.0}`` or ``{"sigma": 0.5}``.
        edge_kernel: kernel of the edge weights (``"linear"``: primal lambda).
        policy_set: ``"one_state"`` (the paper's), ``"all"`` or ``"sampled"``; or
            ``"planned"`` / ``"one_state+planned"``: the planner-in-the-loop neighbourhood of
            :func:`salnet.learning.planned.learn_planned` (default budget and planner).
        learning_start: the ``mu0`` the likelihood is computed under
            (:func:`salnet.model.start.learning_start`): ``"auto"`` (default): 1 on every
            demonstrated state with a real choice of action for discounted MDPs (the paper's
            gridworld mu0, section 4.1), the MDP's own ``initial`` for finite-horizon MDPs and
            for ``method="mce_irl"``; ``"demonstrated"``, ``"env"`` (``mdp.initial``) or an (S,)
            array. Kept as ``model.learning_start``, the ``mu0`` a model-consistent planner
            optimises (:func:`salnet.planning.plan_with_model`).
        l2: prior strength; must be >= 0. With 0 and a separable neighbourhood the weights grow
            until a tolerance stops them (a warning says so).
        fixed_reward: ``{index: value}`` coordinates of theta held fixed (normalisation, e.g.
            ``{0: 1.0}`` pins the goal weight).
        representer: use representer weights alpha for the linear kernel too (the same model as
            the primal theta when the expert's features span the feature space).
        reward_model: a ready-made reward module (e.g. a :class:`FeatureBlockReward` with one
            kernel per MDP stage) instead of one built from ``reward_kernel``; it must have
            ``design_matrix(x)``, ``weights`` and ``squared_norm()``.
        num_samples, deviations, seed: the ``"sampled"`` policy set.
        max_iter, tol_grad, tol_change: L-BFGS stopping rules.
        check_separable: run the exact separability LP and warn if the MLE does not exist.
        fixed_design: the fast path. Every deviation score is linear in ``(R, w)``, so when the
            reward and edge models are affine in their parameters ``x`` (every kernel of
            :mod:`salnet.model.kernels`) the scores are ``G x + c`` with a design ``G`` computed
            once (:meth:`PolicyNeighbourhood.deviation_design`), and L-BFGS runs on the
            closed-form objective ``sum_demos logsumexp(0, G x + c) + (l2 / 2) x^T H x`` and its
            gradient, without an autograd graph per evaluation (:func:`fit_arrays`). ``None``
            (default): used when the models are verified affine (a probe at a random point),
            otherwise autograd; ``True``: required (ValueError if not affine); ``False``: always
            the autograd path (:func:`fit`).
        dense_limit: largest S for the dense inverse of the discounted one-state set (``None``:
            :data:`salnet.model.likelihood.DENSE_LIMIT`); larger MDPs take the exact sparse path
            (see :class:`PolicyNeighbourhood`), never refused.
        writer: optional SummaryWriter (tags ``train/*``).
        progress: tqdm progress bar.
        neighbourhoods: one ready-made neighbourhood per demonstration (callable on
            ``(reward, edge_weights)``, with ``deviation_scores`` and ``num_deviations``, e.g.
            :class:`~salnet.learning.planned.PlannedNeighbourhood`) instead of ``policy_set``'s.
        init_model: a model of the same layout whose parameters start L-BFGS (warm start).

    Returns:
        The :class:`LearnedModel`, with ``result``, ``separable`` and ``learning_start`` filled
        in.
    """
    fixed_reward = check_fixed_reward(fixed_reward, mdp.num_features)
    check_feature_scale(mdp)
    start_spec = "env" if method == "mce_irl" and _is_auto(learning_start) else learning_start
    mu0 = _learning_start(mdp, check_demonstrations(demonstrations), start_spec)
    if mu0 is not mdp.initial:
        mdp = mdp.with_initial(mu0, name="learning_start")
    if isinstance(policy_set, str) and policy_set.endswith("planned"):
        options = {
            k: v
            for k, v in locals().items()
            if k not in ("mdp", "demonstrations", "start_spec", "mu0")
        }
        from salnet.learning.planned import learn_planned

        return learn_planned(mdp, demonstrations, **options)
    if method == "mce_irl":
        model = _learn_mce_irl(
            mdp,
            demonstrations,
            reward_kernel=reward_kernel,
            reward_model=reward_model,
            representer=representer,
            edge_kernel=edge_kernel,
            policy_set=policy_set,
            l2=l2,
            fixed_reward=fixed_reward,
            max_iter=max_iter,
            tol_grad=tol_grad,
            tol_change=tol_change,
            writer=writer,
            progress=progress,
        )
        model.learning_start = mdp.initial
        return model
    check_choice("method", method, LEARNERS)
    check_choice("reward_kernel", reward_kernel, KERNELS)
    check_choice("edge_kernel", edge_kernel, KERNELS)
    check_choice("policy_set", policy_set, POLICY_SETS)
    check_l2(l2)
    OptimizerOptions(max_iter=max_iter, tol_grad=tol_grad, tol_change=tol_change)
    demos = check_demonstrations(demonstrations)
    spec = METHODS[method]
    if spec.myopic and mdp.horizon is not None and mdp.horizon > 1:
        logger.warning(
            "method=%r sets gamma = 0: on this finite-horizon MDP only the t = 0 reward is "
            "learned (a classifier of the first decision); see the grasp experiment for a label "
            "problem built for AMN / logistic regression instead",
            method,
        )
    train_mdp = with_discount(mdp, 0.0) if spec.myopic else mdp
    if reward_model is not None:
        missing = [
            a for a in ("design_matrix", "weights", "squared_norm") if not hasattr(reward_model, a)
        ]
        if missing:
            raise ValueError(f"reward_model: missing {missing}; see salnet.model.kernels")
        reward = reward_model
    else:
        reward = _make_reward(
            reward_kernel, reward_kernel_params, mdp, demos, fixed_reward, representer
        )
    edge = _make_edge(edge_kernel, mdp, demos) if spec.edges and mdp.num_edges else None
    model = LearnedModel(reward, edge, method).to(mdp.device)
    model.learning_start = mdp.initial
    if init_model is not None:
        model.load_state_dict(init_model.state_dict())

    gen = torch.Generator().manual_seed(seed)
    hoods = (
        list(neighbourhoods)
        if neighbourhoods is not None
        else [
            PolicyNeighbourhood(
                train_mdp,
                d.policy,
                policy_set,
                states=d.states,
                num_samples=num_samples,
                deviations=deviations,
                generator=gen,
                **({} if dense_limit is None else {"dense_limit": dense_limit}),
            )
            for d in demos
        ]
    )
    reward_design = reward.design_matrix(mdp.features).detach()
    edge_design = edge.design_matrix(mdp.edge_features).detach() if edge is not None else None
    zeros_w = torch.zeros(mdp.num_edges, dtype=torch.float64, device=mdp.device)

    def coefficients() -> tuple[torch.Tensor, torch.Tensor | None]:
        a = reward.theta if isinstance(reward, LinearReward) else reward.weights
        return a, (edge.weights if edge is not None else None)

    def parts() -> tuple[torch.Tensor, torch.Tensor]:
        a, b = coefficients()
        return reward_design @ a, (edge_design @ b if edge is not None else zeros_w)

    def objective() -> torch.Tensor:
        r, w = parts()
        nll = -sum(h(r, w) for h in hoods)
        prior = reward.squared_norm() + (edge.squared_norm() if edge is not None else 0.0)
        return nll + 0.5 * l2 * prior

    free = [p for p in model.parameters() if p.requires_grad]
    design = None
    if fixed_design is not False:
        no_edges = torch.zeros(mdp.num_edges, 0, dtype=torch.float64, device=mdp.device)
        design = _FixedDesign.build(
            free,
            hoods,
            coefficients,
            (reward_design, edge_design if edge_design is not None else no_edges),
            lambda: _prior(reward, edge),
        )
        if design is None and fixed_design:
            raise ValueError(
                "fixed_design=True: the reward or edge model is not affine in its "
                "parameters; use fixed_design=None or False"
            )
    if check_separable:
        model.separable = _check_separable(model, hoods, parts, l2, design)
    if design is not None:
        x, model.result = fit_arrays(
            design.objective(l2),
            design.x0,
            max_iter=max_iter,
            tol_grad=tol_grad,
            tol_change=tol_change,
            writer=writer,
            progress=progress,
            on_iteration=(lambda it, x: (design.assign(x), _log_weights(writer, model, it)))
            if writer
            else None,
        )
        if model.result.converged:
            x = design.polish(x, l2, model.result)
        design.assign(x)
    else:
        model.result = fit(
            objective,
            free,
            max_iter=max_iter,
            tol_grad=tol_grad,
            tol_change=tol_change,
            writer=writer,
            progress=progress,
            on_iteration=(lambda it: _log_weights(writer, model, it)) if writer else None,
        )
    return model


def _is_auto(spec) -> bool:
    return isinstance(spec, str) and spec == "auto"


def _learn_mce_irl(
    mdp,
    demonstrations,
    *,
    reward_kernel,
    reward_model,
    representer,
    edge_kernel,
    policy_set,
    **options,
) -> LearnedModel:
    """``learn(method="mce_irl")``: the options MCE IRL has, the others refused by name."""
    from salnet.learning.mce_irl import learn_mce_irl

    given = {
        "reward_kernel": reward_kernel != "linear",
        "reward_model": reward_model is not None,
        "representer": bool(representer),
        "edge_kernel": edge_kernel != "linear",
        "policy_set": policy_set != "one_state",
    }
    bad = [k for k, v in given.items() if v]
    if bad:
        raise ValueError(
            f"method='mce_irl': {bad} do not apply (MCE IRL learns a primal linear "
            "reward over trajectories); leave them at their defaults"
        )
    return learn_mce_irl(mdp, demonstrations, **options)


def _prior(reward: nn.Module, edge: nn.Module | None) -> torch.Tensor:
    return reward.squared_norm() + (edge.squared_norm() if edge is not None else 0.0)


class _FixedDesign:
    """The learner's objective for models affine in their parameters ``x`` (D,), in closed form.

    ``R = R0 + J_R x`` and ``w = w0 + J_w x`` make each demonstration's deviation scores
    ``G_h x + c_h`` (``G_h`` from :meth:`PolicyNeighbourhood.deviation_design`), and the prior a
    quadratic ``q(x) = q0 + b . x + x^T H x``. The objective and its gradient are then

        f(x)  = sum_h logsumexp(0, G_h x + c_h) + (l2 / 2) q(x)
        df/dx = sum_h G_h^T softmax(G_h x + c_h) + (l2 / 2) (b + 2 H x),

    i.e. minus Eq. 5's log-likelihood plus the prior, with no autograd graph per evaluation.
    """

    def __init__(self, params, G, c, segments, b, H, x0) -> None:
        self.params, self.G, self.c, self.segments = params, G, c, segments
        self.b, self.H, self.x0 = b, H, x0

    @classmethod
    def build(cls, params, hoods, coefficients, designs, prior) -> _FixedDesign | None:
        """The design of ``R = X_R a(x)``, ``w = X_w b(x)``.

        ``coefficients()`` returns the current ``(a, b)`` (``b`` is ``None`` without an edge
        model), ``designs`` is ``(X_R (P, D_R), X_w (E, D_w))`` (``D_w = 0`` without an edge
        model) and ``prior()`` the
        squared norm. ``a``, ``b`` and ``prior`` are probed at ``0`` and the unit vectors of the
        flat parameters (exact for affine / quadratic maps; only the short coefficient vectors
        are evaluated, so this costs ``O(D (D_R + D_w))`` plus one backward pass of the prior
        per probe) and checked at a seeded random point; ``None`` if they are not affine /
        quadratic.
        """
        sizes = [p.numel() for p in params]
        D = sum(sizes)
        saved = torch.cat([p.detach().reshape(-1) for p in params]) if params else torch.zeros(0)
        X_r, X_w = designs

        def put(x: torch.Tensor) -> None:
            for p, chunk in zip(params, torch.split(x, sizes)):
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
                    for g, p in zip(grads, params)
                ]
            )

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
            q_x = prior_and_grad(xd)[0]
        finally:
            put(saved)
        scale = 1e-9 * (1.0 + (float(c_x.abs().max()) if c_x.numel() else 0.0))
        q_lin = q0 + float(b @ x) + float(x @ H @ x)
        if not torch.allclose(c0 + J @ xd, c_x, rtol=0, atol=scale) or abs(q_lin - q_x) > 1e-9 * (
            1.0 + abs(q_x)
        ):
            logger.info("fixed design: the models are not affine in their parameters; autograd")
            return None
        d_r = X_r.shape[1]
        r0, J_r = X_r @ c0[:d_r], X_r @ J[:d_r]
        w0, J_w = X_w @ c0[d_r:], X_w @ J[d_r:]  # X_w (E, 0) without an edge model: zeros
        Gs, cs, segments, start = [], [], [], 0
        for h in hoods:
            Gs.append(h.deviation_design(J_r, J_w).cpu().numpy())
            cs.append(h.deviation_scores(r0, w0).detach().cpu().numpy())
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
        return self.G @ x + self.c

    def objective(self, l2: float):
        """``x -> (f(x), df/dx)`` (see the class docstring)."""
        G, b, H = self.G, self.b, self.H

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
        return out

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
        for p, chunk in zip(self.params, torch.split(xt, [p.numel() for p in self.params])):
            p.data.copy_(chunk.reshape(p.shape).to(p.device, p.dtype))


def _check_separable(
    model: LearnedModel, hoods, parts, l2: float, design: _FixedDesign | None = None
) -> bool | None:
    """True / False from the exact LP; ``None`` when the check was skipped or the LP failed.

    With a fixed ``design`` the scores come from it (no re-evaluation of the neighbourhoods).
    """
    params = list(model.parameters()) if design is None else []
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
        for p, chunk in zip(params, torch.split(x, sizes)):
            p.data.copy_(chunk.reshape(p.shape))
        r, w = parts()
        return torch.cat([h.deviation_scores(r, w) for h in hoods])

    try:
        direction = separating_direction(scores, D)
    except RuntimeError as exc:
        logger.warning("separability LP failed (%s): unknown", exc)
        return None
    finally:
        for p, s in zip(params, saved):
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


def _log_weights(writer, model: LearnedModel, it: int) -> None:
    try:
        for k, v in enumerate(model.theta.detach().cpu().tolist()):
            writer.add_scalar(f"train/theta_{k}", v, it)
    except (AttributeError, ValueError):
        pass
    if model.edge is not None:
        try:
            for k, v in enumerate(model.lam.detach().cpu().tolist()):
                writer.add_scalar(f"train/lambda_{k}", v, it)
        except (AttributeError, ValueError):
            pass
