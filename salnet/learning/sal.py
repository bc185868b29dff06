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

The objective minimised here is

    - sum_demos log P(pi^E)  +  (l2 / 2) (||R||_H^2 + ||w||_H^2)

(Eq. 5 with an isotropic Gaussian prior in the RKHS; for linear kernels ``||theta||^2 +
||lambda||^2``), by :func:`fit_table1` on a fixed policy neighbourhood; the planner-in-the-loop
neighbourhood is :mod:`salnet.learning.planned` and the public entry point, with the registry of
every learner, :func:`salnet.learning.learn`. The reward and edge models may be any
``torch.nn.Module`` (deep SAL): modules
declared affine in their parameters (:class:`~salnet.model.kernels.AffineModel`) are optimised on
a fixed deviation design, every other module through autograd over all its parameters with the
prior ``(l2 / 2) sum ||p||^2`` (or the module's own ``regularizer()``); see
:mod:`salnet.learning.modules`. A row-wise reward module with few distinct feature rows (and an
edge model absent, affine or row-wise) trains on a fixed design in its distinct values
(:mod:`salnet.learning.rowdesign`): the same objective, without a policy evaluation per step.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from salnet.checks import check_choice, check_fixed_reward
from salnet.learning.design import FixedDesign, check_separability, model_prior, prior_hessian
from salnet.learning.lbfgs import FitResult, fit, fit_arrays
from salnet.learning.metrics import Metrics
from salnet.learning.model import LearnedModel
from salnet.learning.modules import (
    check_module,
    feature_rows,
    module_output,
    regularizer,
    trainable,
)
from salnet.learning.options import LearnOptions, ModelOptions, NeighbourhoodOptions
from salnet.learning.rowdesign import RowDesign
from salnet.learning.selection import fit_and_select, l2_candidates
from salnet.learning.tasks import CheckedTask, LearningData
from salnet.model.kernels import (
    AffineModel,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
    is_affine,
    unique_rows,
)
from salnet.model.likelihood import POLICY_SETS, PolicyNeighbourhood, PolicySet
from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = ["METHODS", "LearnedModel", "MethodSpec", "fit_table1", "with_discount"]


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


def _make_reward(
    kernel: str,
    params: Mapping[str, float] | None,
    tasks: list[CheckedTask],
    fixed: dict[int, float] | None,
    representer: bool,
) -> nn.Module:
    mdp = tasks[0][0]
    if kernel == "linear" and not representer:
        return LinearReward(mdp.num_features, fixed=fixed)
    if fixed:
        raise ValueError(
            "fixed_reward: fixed coordinates need the primal linear reward "
            "(reward_kernel='linear', "
            "representer=False)"
        )
    rows = []
    for m, demos in tasks:
        pairs = torch.cat([m.pair_index(d.states, d.policy[d.states]) for d in demos])
        rows.append(m.features[pairs].to(tasks[0][0].device))
    return KernelReward(unique_rows(torch.cat(rows)), kernel, params)


def _make_edge(kernel: str, tasks: list[CheckedTask]) -> nn.Module:
    mdp = tasks[0][0]
    if kernel == "linear":
        return LinearEdgeWeights(mdp.num_edge_features)
    rows = []
    for m, demos in tasks:
        e = m.edges.cpu().numpy()
        for d in demos:
            demo = np.zeros(m.num_states, bool)
            demo[d.states] = True
            agree = demo[e[:, 0]] & demo[e[:, 1]] & (d.policy[e[:, 0]] == d.policy[e[:, 1]])
            idx = torch.as_tensor(np.nonzero(agree)[0], device=m.device)
            rows.append(m.edge_features[idx].to(mdp.device))
    support = unique_rows(torch.cat(rows))
    if len(support) == 0:
        raise ValueError("edge_kernel: the expert agrees on no demonstrated edge, so E^E is empty")
    return KernelEdgeWeights(support, kernel)


def _build_reward(
    options: ModelOptions, fixed: dict[int, float] | None, tasks: list[CheckedTask]
) -> nn.Module:
    if options.reward_model is not None:
        reward = check_module("reward_model", options.reward_model)
        if fixed:
            raise ValueError(
                "fixed_reward: applies to the primal linear reward learn builds, not to a "
                f"reward_model ({type(options.reward_model).__name__}); fix coordinates in the "
                "module"
            )
        return reward
    return _make_reward(
        options.reward_kernel, options.reward_kernel_params, tasks, fixed, options.representer
    )


def _build_edge(
    options: ModelOptions, spec: MethodSpec, method: str, tasks: list[CheckedTask]
) -> nn.Module | None:
    has_edges = spec.edges and any(m.num_edges for m, _ in tasks)
    if options.edge_model is None:
        return _make_edge(options.edge_kernel, tasks) if has_edges else None
    if not has_edges:
        raise ValueError(
            f"edge_model: method={method!r} has no structure term"
            + ("" if spec.edges else " (use 'sal' or 'amn')")
            + ("" if not spec.edges else " on an MDP without edges")
        )
    return check_module("edge_model", options.edge_model)


def _check_fixed_design(
    fixed_design: bool | None, affine: bool, reward: nn.Module, edge: nn.Module | None
) -> None:
    if not fixed_design or affine:
        return
    bad = [
        f"{n} ({type(m).__name__})"
        for n, m in (("reward_model", reward), ("edge_model", edge))
        if m is not None and not is_affine(m)
    ]
    raise ValueError(
        f"fixed_design=True: {bad} not declared affine in the parameters (subclass "
        "salnet.model.kernels.AffineModel); use fixed_design=None or False (autograd)"
    )


def _warn_myopic(method: str, spec: MethodSpec, tasks: list[CheckedTask]) -> None:
    if spec.myopic and any(m.horizon is not None and m.horizon > 1 for m, _ in tasks):
        logger.warning(
            "method=%r sets gamma = 0: on this finite-horizon MDP only the t = 0 reward is "
            "learned (a classifier of the first decision); see the grasp experiment for a label "
            "problem built for AMN / logistic regression instead",
            method,
        )


def _neighbourhoods(
    pairs: list[CheckedTask],
    spec: MethodSpec,
    options: NeighbourhoodOptions,
    generator: torch.Generator,
    ready: Sequence[Any] | None = None,
) -> tuple[list[Any], list[int]]:
    """One neighbourhood per demonstration (``ready`` ones for a single pair) and the index of
    the pair each belongs to."""
    out: list[Any] = []
    owner: list[int] = []
    dense: dict[str, Any] = (
        {} if options.dense_limit is None else {"dense_limit": options.dense_limit}
    )
    for k, (m, demos) in enumerate(pairs):
        train_mdp = with_discount(m, 0.0) if spec.myopic else m
        if ready is not None:
            out += list(ready)
            owner += [k] * len(ready)
            continue
        for d in demos:
            out.append(
                PolicyNeighbourhood(
                    train_mdp,
                    d.policy,
                    cast(PolicySet, options.policy_set),  # checked by NeighbourhoodOptions
                    states=d.states,
                    num_samples=options.num_samples,
                    deviations=options.deviations,
                    generator=generator,
                    **dense,
                )
            )
            owner.append(k)
    return out, owner


class _Likelihood:
    """Eq. 5 summed over the training pairs' neighbourhoods (and the held-out ones)."""

    def __init__(
        self,
        data: LearningData,
        spec: MethodSpec,
        options: LearnOptions,
        reward: nn.Module,
        edge: nn.Module | None,
        affine: bool,
    ) -> None:
        nb = options.neighbourhood
        gen = torch.Generator().manual_seed(options.seed)
        self.hoods, self.owner = _neighbourhoods(data.tasks, spec, nb, gen, nb.neighbourhoods)
        self.held_hoods, self.held_owner = (
            _neighbourhoods(data.validation, spec, nb, gen) if data.validation else ([], [])
        )
        self.parts = _Parts(reward, edge, affine, data.tasks + data.validation)
        self.reward, self.edge = reward, edge
        self.n_train = len(data.tasks)
        # a row-wise reward module with few distinct rows: Eq. 5 on a fixed design in its
        # distinct values (rowdesign), set by fit_table1; None keeps log_lik
        self.rows: RowDesign | None = None

    def log_lik(self, hoods: list[Any], owner: list[int], offset: int) -> torch.Tensor:
        parts: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        total: Any = 0.0
        for h, k in zip(hoods, owner, strict=False):
            if k not in parts:
                parts[k] = self.parts(k + offset)
            # a module not declared affine: Eq. 5 with its gradient in (R, w) from the
            # closed-form adjoint of the deviation scores, pushed into the module by its own
            # backward (a vector-Jacobian product); fixed_design=False with an affine model
            # keeps autograd through the whole objective
            fast = not self.parts.affine and isinstance(h, PolicyNeighbourhood)
            total = total + (h.log_prob(*parts[k]) if fast else h(*parts[k]))
        return total  # type: ignore[no-any-return]

    def objective(self, l2_value: float) -> torch.Tensor:
        if self.rows is not None:
            return self.rows.objective(l2_value)
        prior = regularizer(self.reward) + (
            regularizer(self.edge) if self.edge is not None else 0.0
        )
        return -self.log_lik(self.hoods, self.owner, 0) + 0.5 * l2_value * prior

    def heldout(self) -> float:
        with torch.no_grad():
            return float(self.log_lik(self.held_hoods, self.held_owner, self.n_train))

    def all_scores(self) -> torch.Tensor:
        return torch.cat(
            [
                h.deviation_scores(*self.parts(k))
                for h, k in zip(self.hoods, self.owner, strict=False)
            ]
        )

    def design(self, free: list[nn.Parameter]) -> FixedDesign:
        designs = [self.parts.designs[k] for k in self.owner]
        design = FixedDesign.build(
            free,
            self.hoods,
            self.parts.coefficients,
            designs,
            lambda: model_prior(self.reward, self.edge),
            lambda: prior_hessian([self.reward, self.edge], free),
        )
        if design is None:
            raise ValueError(
                "reward_model / edge_model: declared affine in the parameters (AffineModel) but "
                "coefficients() or regularizer() is not affine / quadratic in them; fix the "
                "module or do not subclass AffineModel (the autograd path trains any module)"
            )
        return design


def _build_model(data: LearningData, options: LearnOptions, spec: MethodSpec) -> LearnedModel:
    """The reward and edge models (given or built from the kernels) as a float64
    :class:`LearnedModel` on the MDPs' device, warm-started from ``init_model``."""
    fixed = check_fixed_reward(options.prior.fixed_reward, data.first.num_features)
    reward = _build_reward(options.model, fixed, data.tasks)
    edge = _build_edge(options.model, spec, options.method, data.tasks)
    model = LearnedModel(reward, edge, options.method).to(
        device=data.first.device, dtype=torch.float64
    )
    if data.single:
        model.learning_start = data.first.initial
    if options.model.init_model is not None:
        model.load_state_dict(options.model.init_model.state_dict())
    return model


def fit_table1(
    data: LearningData, options: LearnOptions, metrics: Metrics | None = None
) -> LearnedModel:
    """SAL or a Table 1 special case (``options.method``) on a fixed policy neighbourhood.

    Maximises Eq. 5 (the expert's log-likelihood over ``options.neighbourhood``'s policy set,
    summed over the training pairs) plus the Gaussian prior ``(l2 / 2) (reg(R) + reg(w))``
    with L-BFGS: on the fixed deviation design for models declared affine, through autograd
    otherwise; restarts and ``l2`` candidates are chosen by
    :func:`~salnet.learning.selection.fit_and_select`.

    Args:
        data: the training and held-out pairs under their learning start
            (:func:`salnet.learning.tasks.prepare`).
        options: every setting (:class:`~salnet.learning.options.LearnOptions`); a planned
            policy set is :func:`salnet.learning.planned.planned_loop`'s, not this function's.
        metrics: optional sink of the ``train/*`` scalars.

    Returns:
        The :class:`LearnedModel` with ``result``, ``separable``, ``learning_start`` (a single
        MDP) and ``selection`` (restarts, candidates or a held-out pair) filled in.

    Raises:
        ValueError: for a bad option (the message names it), a module whose output does not
            have one value per row, a module declared affine that is not, or
            ``fixed_design=True`` with a module not declared affine.
    """
    method = check_choice("method", options.method, METHODS)
    spec = METHODS[method]
    check_choice("policy_set", options.neighbourhood.policy_set, POLICY_SETS)
    l2s = l2_candidates(options.prior.l2, data.validation or None)
    if options.neighbourhood.neighbourhoods is not None and len(data.tasks) > 1:
        raise ValueError("neighbourhoods: ready-made neighbourhoods need a single MDP")
    _warn_myopic(method, spec, data.tasks)
    model = _build_model(data, options, spec)
    reward, edge = model.reward, model.edge
    affine = is_affine(reward) and (edge is None or is_affine(edge))
    _check_fixed_design(options.optimizer.fixed_design, affine, reward, edge)
    lik = _Likelihood(data, spec, options, reward, edge, affine)
    free = trainable([reward, edge])
    if not affine and options.optimizer.fixed_design is not False:
        lik.rows = RowDesign.build(
            reward, edge, [m for m, _ in data.tasks], lik.hoods, lik.owner, free
        )
    design = lik.design(free) if affine and options.optimizer.fixed_design is not False else None
    if options.optimizer.check_separable and affine:
        model.separable = check_separability(model, lik.hoods, lik.all_scores, min(l2s), design)
    elif options.optimizer.check_separable:
        logger.info("separability check: not applicable to a model not affine in its parameters")

    def optimise(l2_value: float, tag: str) -> FitResult:
        return _optimise(design, lik.objective, l2_value, free, model, metrics, tag, options)

    fit_and_select(
        model,
        free,
        [("reward_model", reward), ("edge_model", edge)],
        l2s,
        options.optimizer.restarts,
        options.seed,
        optimise,
        lik.heldout if data.validation else None,
    )
    return model


class _Parts:
    """``k -> (R_k (P_k,), w_k (E_k,))`` of pair ``k``: design @ coefficients for affine models
    (the design computed once), the modules' own ``forward`` otherwise."""

    def __init__(
        self, reward: nn.Module, edge: nn.Module | None, affine: bool, tasks: list[CheckedTask]
    ) -> None:
        self.reward, self.edge, self.affine, self.tasks = reward, edge, affine, tasks
        self.designs: list[tuple[torch.Tensor, torch.Tensor]] = []
        if affine:
            self._design_matrices(cast(AffineModel, reward), cast("AffineModel | None", edge))
        # the distinct feature rows of row-wise modules, once per learn (module_output)
        self.rows = [
            (feature_rows(reward, m.features), feature_rows(edge, m.edge_features))
            for m, _ in (tasks if not affine else [])
        ]

    def _design_matrices(self, reward: AffineModel, edge: AffineModel | None) -> None:
        """``(X_R (P, D_R), X_w (E, D_w))`` of every pair (``D_w = 0`` without an edge model)."""
        for m, _ in self.tasks:
            X_r = reward.design_matrix(m.features)
            X_w = (
                edge.design_matrix(m.edge_features)
                if edge is not None
                else torch.zeros(m.num_edges, 0, dtype=torch.float64, device=m.device)
            )
            for name, X in (("reward_model", X_r), ("edge_model", X_w)):
                if X.requires_grad:
                    raise ValueError(
                        f"{name}: declared affine (AffineModel) but its design_matrix "
                        "depends on the parameters; the fixed design would freeze them. Do "
                        "not subclass AffineModel (the autograd path trains any module)"
                    )
            self.designs.append((X_r.to(torch.float64), X_w.to(torch.float64)))

    def coefficients(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        reward, edge = cast(AffineModel, self.reward), cast("AffineModel | None", self.edge)
        return reward.coefficients(), (edge.coefficients() if edge is not None else None)

    def __call__(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.tasks[k][0]
        if self.affine:
            X_r, X_w = self.designs[k]
            a, b = self.coefficients()
            w = X_w @ b if b is not None else X_w.new_zeros(m.num_edges)
            return X_r @ a, w
        rows, edge_rows = self.rows[k]
        r = module_output("reward_model", self.reward, m.features, m.num_pairs, rows=rows)
        if self.edge is None:
            return r, torch.zeros(m.num_edges, dtype=torch.float64, device=m.device)
        return r, module_output(
            "edge_model", self.edge, m.edge_features, m.num_edges, rows=edge_rows
        )


def _optimise(
    design: FixedDesign | None,
    objective: Callable[[float], torch.Tensor],
    l2_value: float,
    free: list[nn.Parameter],
    model: LearnedModel,
    metrics: Metrics | None,
    tag: str,
    options: LearnOptions,
) -> FitResult:
    """One L-BFGS fit from the current parameters: the fixed design or autograd."""
    o = options.optimizer
    log = None if metrics is None else _WeightLog(metrics, model)
    if design is not None:
        x0 = torch.cat([p.detach().reshape(-1) for p in free]).cpu().numpy().astype(np.float64)

        def assign_and_log(it: int, x: np.ndarray) -> None:
            design.assign(x)
            if log is not None:
                log(it)

        x, result = fit_arrays(
            design.objective(l2_value),
            x0,
            max_iter=o.max_iter,
            tol_grad=o.tol_grad,
            tol_change=o.tol_change,
            metrics=metrics,
            tag=tag,
            progress=o.progress,
            on_iteration=assign_and_log if log is not None else None,
        )
        if result.converged:
            x = design.polish(x, l2_value, result)
        design.assign(x)
        return result
    return fit(
        lambda: objective(l2_value),
        free,
        max_iter=o.max_iter,
        tol_grad=o.tol_grad,
        tol_change=o.tol_change,
        metrics=metrics,
        tag=tag,
        progress=o.progress,
        on_iteration=log,
    )


class _WeightLog:
    """Records the primal weights ``train/theta_{k}`` and ``train/lambda_{k}`` (linear kernels)
    after each iteration."""

    def __init__(self, metrics: Metrics, model: LearnedModel) -> None:
        self.metrics, self.model = metrics, model

    def __call__(self, it: int) -> None:
        _log_weights(self.metrics, self.model, it)


def _log_weights(metrics: Metrics, model: LearnedModel, it: int) -> None:
    try:
        for k, v in enumerate(model.theta.detach().cpu().tolist()):
            metrics.record(f"train/theta_{k}", v, it)
    except (AttributeError, ValueError):
        pass
    if model.edge is not None:
        try:
            for k, v in enumerate(model.lam.detach().cpu().tolist()):
                metrics.record(f"train/lambda_{k}", v, it)
        except (AttributeError, ValueError):
            pass
