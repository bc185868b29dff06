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
||lambda||^2``). The reward and edge models may be any ``torch.nn.Module`` (deep SAL): modules
declared affine in their parameters (:class:`~salnet.model.kernels.AffineModel`) are optimised on
a fixed deviation design, every other module through autograd over all its parameters with the
prior ``(l2 / 2) sum ||p||^2`` (or the module's own ``regularizer()``); see
:mod:`salnet.learning.modules`.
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
from salnet.learning.modules import (
    check_module,
    module_output,
    regularizer,
    reinitialize,
    trainable,
)
from salnet.learning.options import (
    LEARNERS,
    OptimizerOptions,
    check_choice,
    check_demonstrations,
    check_fixed_reward,
    check_l2,
    check_positive_int,
)
from salnet.model.kernels import (
    KERNELS,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
    is_affine,
    unique_rows,
)
from salnet.model.likelihood import POLICY_SETS, PolicyNeighbourhood
from salnet.model.mdp import StructuredMDP
from salnet.model.start import learning_start as _learning_start

logger = logging.getLogger(__name__)

__all__ = [
    "METHODS",
    "LearnedModel",
    "MethodSpec",
    "as_tasks",
    "fit_and_select",
    "l2_candidates",
    "learn",
    "with_discount",
]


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
    """

    def __init__(self, reward: nn.Module, edge: nn.Module | None, method: str = "sal") -> None:
        super().__init__()
        self.reward, self.edge, self.method = reward, edge, method
        self.result: FitResult | None = None
        self.separable: bool | None = None
        #: (S,) the ``mu0`` the model was learned under (``None``: unknown, e.g. given weights).
        self.learning_start: torch.Tensor | None = None
        self.selection: dict | None = None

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
        if self.selection is not None:
            out["selection"] = self.selection
        return out


Task = tuple  # (StructuredMDP, Demonstration | Sequence[Demonstration])


def as_tasks(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None,
    name: str = "mdp",
) -> list[tuple[StructuredMDP, list[Demonstration]]]:
    """``(mdp, demonstrations)`` or a sequence of ``(MDP, demonstrations)`` pairs, validated.

    Every MDP must have the features of the first (``K`` and ``K_e``): one reward and one edge
    model are shared by all of them.

    Raises:
        ValueError: naming ``name``, for no pairs, demonstrations given twice or another layout.
    """
    if isinstance(mdp, StructuredMDP):
        if demonstrations is None:
            raise ValueError(f"demonstrations: required with a single {name} (got None)")
        pairs = [(mdp, demonstrations)]
    else:
        if demonstrations is not None:
            raise ValueError(
                f"demonstrations: give either {name} and demonstrations or a list of "
                f"(MDP, demonstrations) pairs as {name}, not both"
            )
        try:
            pairs = [tuple(t) for t in mdp]
        except TypeError:
            raise TypeError(
                f"{name}: expected a StructuredMDP or a list of (StructuredMDP, demonstrations) "
                f"pairs, got {type(mdp).__name__}"
            ) from None
        if not pairs:
            raise ValueError(f"{name}: expected at least one (MDP, demonstrations) pair, got none")
    out = []
    for i, pair in enumerate(pairs):
        if len(pair) != 2 or not isinstance(pair[0], StructuredMDP):
            raise ValueError(
                f"{name}[{i}]: expected a (StructuredMDP, demonstrations) pair, got "
                f"{tuple(type(p).__name__ for p in pair)}"
            )
        m, d = pair
        first = pairs[0][0]
        if (m.num_features, m.num_edge_features) != (first.num_features, first.num_edge_features):
            raise ValueError(
                f"{name}[{i}]: features K={m.num_features}, K_e={m.num_edge_features} differ from "
                f"the first MDP's K={first.num_features}, K_e={first.num_edge_features} (one "
                "model is shared by all pairs)"
            )
        out.append((m, check_demonstrations(d)))
    return out


def validation_tasks(validation) -> list[tuple[StructuredMDP, list[Demonstration]]]:
    """The held-out pairs of ``validation``: ``None``, one ``(MDP, demonstrations)`` pair or a
    list of them."""
    if validation is None:
        return []
    if (
        isinstance(validation, tuple)
        and len(validation) == 2
        and isinstance(validation[0], StructuredMDP)
    ):
        return as_tasks(validation[0], validation[1], name="validation")
    return as_tasks(validation, None, name="validation")


def _make_reward(kernel: str, params: Mapping | None, tasks, fixed, representer: bool) -> nn.Module:
    mdp = tasks[0][0]
    if kernel == "linear" and not representer:
        return LinearReward(mdp.num_features, fixed=fixed)
    if fixed:
        raise ValueError(
            "fixed_reward: fixed coordinates need the primal linear reward (reward_kernel='linear', "
            "representer=False)"
        )
    rows = []
    for m, demos in tasks:
        pairs = torch.cat([m.pair_index(d.states, d.policy[d.states]) for d in demos])
        rows.append(m.features[pairs].to(tasks[0][0].device))
    return KernelReward(unique_rows(torch.cat(rows)), kernel, params)


def _make_edge(kernel: str, tasks) -> nn.Module:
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


def l2_candidates(l2: float | Sequence[float], validation) -> list[float]:
    """``l2`` as a list of candidate prior strengths (several need a ``validation`` pair)."""
    values = [l2] if not isinstance(l2, (Sequence, np.ndarray)) or isinstance(l2, str) else l2
    values = [check_l2(v) for v in values]
    if not values:
        raise ValueError("l2: expected a number or a non-empty list of candidates, got []")
    if len(values) > 1 and validation is None:
        raise ValueError(
            f"l2: {len(values)} candidates {values} need validation=(mdp, demonstrations) to "
            "choose between them by held-out likelihood"
        )
    return values


def restart_seeds(seed: int, restarts: int) -> list[int]:
    """Seeds of restarts ``1..k-1`` (restart 0 is the model as given), drawn from a generator
    seeded by ``seed``."""
    gen = torch.Generator().manual_seed(int(seed))
    return [int(s) for s in torch.randint(0, 2**62, (max(restarts - 1, 0),), generator=gen)]


def choose_fit(fits: list[dict], criterion: str) -> int:
    """Index of the chosen fit: the highest held-out log-likelihood (ties: the lower training
    objective) or, without a held-out pair, the lowest training objective."""
    if criterion == "held-out log-likelihood":
        return max(
            range(len(fits)), key=lambda i: (fits[i]["heldout_loglik"], -fits[i]["objective"])
        )
    return min(range(len(fits)), key=lambda i: fits[i]["objective"])


def selection_report(fits: list[dict], chosen: int, criterion: str, restarts: int, note: str):
    """The JSON-friendly ``LearnedModel.selection``: candidates, the chosen one and why."""
    c = fits[chosen]
    if criterion == "held-out log-likelihood":
        why = (
            f"highest held-out log-likelihood {c['heldout_loglik']:.6g} of {len(fits)} fits "
            f"(l2 = {c['l2']:g}, restart {c['restart']})"
        )
    else:
        why = (
            f"lowest training objective {c['objective']:.6g} of {len(fits)} fits "
            f"(restart {c['restart']})"
        )
    spread = [f["objective"] for f in fits]
    return {
        "criterion": criterion,
        "restarts": restarts,
        "candidates": fits,
        "chosen": {"l2": c["l2"], "restart": c["restart"]},
        "why": why + (f"; {note}" if note else ""),
        "objective_range": [min(spread), max(spread)],
    }


def fit_and_select(
    model: LearnedModel,
    free: Sequence[torch.Tensor],
    modules: Sequence[tuple[str, nn.Module | None]],
    l2s: Sequence[float],
    restarts: int,
    seed: int,
    optimise,
    heldout=None,
) -> None:
    """Fits every ``l2`` candidate from every restart and keeps the chosen fit in ``model``.

    Restart 0 starts from the parameters as they are; restart ``r > 0`` from a seeded
    :func:`~salnet.learning.modules.reinitialize` of each module not affine in its parameters
    (an all-affine model has a concave likelihood: one fit per ``l2``). ``optimise(l2, tag)``
    runs one L-BFGS fit from the current parameters and returns its :class:`FitResult`;
    ``heldout()`` (optional) the held-out log-likelihood at the current parameters. Sets
    ``model.result`` and, with several fits or a held-out pair, ``model.selection``
    (:func:`selection_report`).
    """
    affine = all(m is None or is_affine(m) for _, m in modules)
    fits_wanted, note = restarts, ""
    if restarts > 1 and affine:
        fits_wanted = 1
        note = "affine models have a concave log-likelihood: one fit per l2, restarts unused"
        logger.info("restarts=%d: %s", restarts, note)
    elif restarts > 1:
        note = f"the likelihood is not concave in the parameters: {restarts} seeded restarts"
    start = [p.detach().clone() for p in free]
    inits = [start]
    for s in restart_seeds(seed, fits_wanted):
        _put(free, start)
        for name, m in modules:
            if m is not None and not is_affine(m):
                reinitialize(name, m, s)
        inits.append([p.detach().clone() for p in free])
    fits, states, results = [], [], []
    criterion = "held-out log-likelihood" if heldout is not None else "training objective"
    for l2_value in l2s:
        for r, init in enumerate(inits):
            _put(free, init)
            i = len(fits)
            result = optimise(l2_value, "train" if i == 0 else f"train_fit{i}")
            record = {
                "l2": l2_value,
                "restart": r,
                "objective": result.objective,
                "iterations": result.iterations,
                "converged": result.converged,
                "stop_reason": result.stop_reason,
            }
            if heldout is not None:
                record["heldout_loglik"] = heldout()
            fits.append(record)
            states.append([p.detach().clone() for p in free])
            results.append(result)
    chosen = choose_fit(fits, criterion) if len(fits) > 1 else 0
    _put(free, states[chosen])
    model.result = results[chosen]
    if len(fits) > 1 or heldout is not None or restarts > 1:
        model.selection = selection_report(fits, chosen, criterion, restarts, note)
        logger.info("model selection: %s", model.selection["why"])


def learn(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None = None,
    *,
    method: str = "sal",
    reward_kernel: str = "linear",
    reward_kernel_params: Mapping[str, float] | None = None,
    edge_kernel: str = "linear",
    policy_set: str = "one_state",
    learning_start: str | np.ndarray | torch.Tensor = "auto",
    l2: float | Sequence[float] = 1e-2,
    fixed_reward: Mapping[int, float] | None = None,
    representer: bool = False,
    reward_model: nn.Module | None = None,
    edge_model: nn.Module | None = None,
    restarts: int = 1,
    validation: Task | None = None,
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
    """Maximises the expert's log-likelihood (Eq. 5) plus a Gaussian prior with L-BFGS.

    The objective is ``- sum_demos log P(pi^E) + (l2 / 2) (reg(R) + reg(w))`` (Eq. 5; for the
    kernels ``reg`` is the squared RKHS norm, ``||theta||^2 + ||lambda||^2`` when linear).

    Reward and edge models are any ``torch.nn.Module``: a reward model maps the state-action
    features ``(P, K)`` to rewards ``(P,)``, an edge model the edge features ``(E, K_e)`` to
    edge weights ``(E,)``. Models that declare themselves affine in their parameters (subclasses
    of :class:`~salnet.model.kernels.AffineModel`: the shipped linear and kernel models) take
    the fixed-design fast path; every other module takes the autograd path with L-BFGS over
    **all** its parameters, its prior being ``module.regularizer()`` if defined, else the squared
    norm of all its parameters (nothing is inferred from attribute names). The likelihood is then
    non-concave: ``restarts`` refits from seeded re-initialisations and keeps the best fit,
    reported in ``model.selection``. Modules are trained in place, in float64 on the MDP's
    device (``module.to(device, torch.float64)``).

    Args:
        mdp: the training MDP, or a list of ``(MDP, demonstrations)`` pairs sharing one reward
            and edge model (several training worlds; their log-likelihoods add). All MDPs need
            the same ``K`` and ``K_e``.
        demonstrations: one or more :class:`Demonstration` s of ``mdp`` (their log-likelihoods
            add); ``None`` when ``mdp`` is a list of pairs.
        method: a row of Table 1: ``"sal"``, ``"maxent"``, ``"amn"`` or ``"logreg"``; or
            ``"mce_irl"`` (:func:`salnet.learning.learn_mce_irl`; with an MLP ``reward_model``
            this is deep MaxEnt IRL; the kernel, edge and policy-set options do not apply).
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
        l2: prior strength, >= 0, or a list of candidates chosen by held-out likelihood (needs
            ``validation``). With 0 and a separable neighbourhood the weights grow until a
            tolerance stops them (a warning says so).
        fixed_reward: ``{index: value}`` coordinates of theta held fixed (normalisation, e.g.
            ``{0: 1.0}`` pins the goal weight); the primal linear reward only.
        representer: use representer weights alpha for the linear kernel too (the same model as
            the primal theta when the expert's features span the feature space).
        reward_model: a reward module (e.g. :class:`salnet.model.nets.MLPReward`, a
            :class:`FeatureBlockReward` or the user's own) instead of one built from
            ``reward_kernel``.
        edge_model: an edge module instead of one built from ``edge_kernel`` (methods with a
            structure term only: ``sal``, ``amn``).
        restarts: number of fits, >= 1: the model as given, then ``restarts - 1`` seeded
            re-initialisations (:func:`salnet.learning.modules.reinitialize`); the best is
            kept (lowest training objective, or highest held-out log-likelihood with
            ``validation``). Affine models have a concave likelihood and fit once.
        validation: a held-out ``(MDP, demonstrations)`` pair (or a list of them): restarts
            and ``l2`` candidates are chosen by its log-likelihood (Eq. 3 over the same policy set, no prior), and
            ``model.selection`` says which and why.
        num_samples, deviations, seed: the ``"sampled"`` policy set; ``seed`` also seeds the
            restarts.
        max_iter, tol_grad, tol_change: L-BFGS stopping rules.
        check_separable: run the exact separability LP and warn if the MLE does not exist
            (affine models only; not applicable to nonlinear ones).
        fixed_design: the fast path. Every deviation score is linear in ``(R, w)``, so when the
            reward and edge models are declared affine in their parameters ``x`` the scores are
            ``G x + c`` with a design ``G`` computed once
            (:meth:`PolicyNeighbourhood.deviation_design`), and L-BFGS runs on the closed-form
            objective ``sum_demos logsumexp(0, G x + c) + (l2 / 2) x^T H x`` and its gradient
            (:func:`fit_arrays`). ``None`` (default): used when both models are declared affine
            (the declaration is verified: a ValueError if it is false); ``True``: required
            (ValueError for a model not declared affine); ``False``: always the autograd path
            (:func:`fit`).
        dense_limit: largest S for the dense inverse of the discounted one-state set (``None``:
            :data:`salnet.model.likelihood.DENSE_LIMIT`); larger MDPs take the exact sparse path
            (see :class:`PolicyNeighbourhood`), never refused.
        writer: optional SummaryWriter (tags ``train/*``; fit ``i > 0`` of restarts /
            candidates under ``train_fit{i}/*``).
        progress: tqdm progress bar.
        neighbourhoods: one ready-made neighbourhood per demonstration (callable on
            ``(reward, edge_weights)``, with ``deviation_scores`` and ``num_deviations``, e.g.
            :class:`~salnet.learning.planned.PlannedNeighbourhood`) instead of ``policy_set``'s
            (a single MDP only).
        init_model: a model of the same layout whose parameters start L-BFGS (warm start).

    Returns:
        The :class:`LearnedModel`, with ``result`` (the chosen fit), ``separable``,
        ``learning_start`` (a single MDP) and, with ``restarts > 1`` or ``validation``,
        ``selection`` filled in.

    Raises:
        ValueError: for a bad option (the message names it), a module whose output does not
            have one value per row, a module declared affine that is not, or
            ``fixed_design=True`` with a module not declared affine.
        TypeError: for a reward or edge model that is not an ``nn.Module``.
    """
    start_spec = "env" if method == "mce_irl" and _is_auto(learning_start) else learning_start
    mdp, demonstrations, validation = _with_learning_start(
        mdp, demonstrations, start_spec, validation
    )
    first = mdp if isinstance(mdp, StructuredMDP) else mdp[0][0]
    fixed_reward = check_fixed_reward(fixed_reward, first.num_features)
    if isinstance(policy_set, str) and policy_set.endswith("planned"):
        options = {
            k: v
            for k, v in locals().items()
            if k not in ("mdp", "demonstrations", "start_spec", "first")
        }
        if not isinstance(mdp, StructuredMDP) or validation is not None:
            raise ValueError(
                f"policy_set={policy_set!r}: the planned loop learns from one MDP without "
                "validation; use policy_set='one_state' for several MDPs or model selection"
            )
        from salnet.learning.planned import learn_planned

        return learn_planned(mdp, demonstrations, **options)
    if method == "mce_irl":
        model = _learn_mce_irl(
            mdp,
            demonstrations,
            reward_kernel=reward_kernel,
            reward_model=reward_model,
            edge_model=edge_model,
            representer=representer,
            edge_kernel=edge_kernel,
            policy_set=policy_set,
            l2=l2,
            fixed_reward=fixed_reward,
            restarts=restarts,
            validation=validation,
            seed=seed,
            max_iter=max_iter,
            tol_grad=tol_grad,
            tol_change=tol_change,
            writer=writer,
            progress=progress,
        )
        if isinstance(mdp, StructuredMDP):
            model.learning_start = mdp.initial
        return model
    check_choice("method", method, LEARNERS)
    check_choice("reward_kernel", reward_kernel, KERNELS)
    check_choice("edge_kernel", edge_kernel, KERNELS)
    check_choice("policy_set", policy_set, POLICY_SETS)
    l2s = l2_candidates(l2, validation)
    restarts = check_positive_int("restarts", restarts)
    seed = check_positive_int("seed", seed, minimum=0)
    OptimizerOptions(max_iter=max_iter, tol_grad=tol_grad, tol_change=tol_change)
    tasks = as_tasks(mdp, demonstrations)
    held = validation_tasks(validation)
    if neighbourhoods is not None and len(tasks) > 1:
        raise ValueError("neighbourhoods: ready-made neighbourhoods need a single MDP")
    spec = METHODS[method]
    device = tasks[0][0].device
    if spec.myopic and any(m.horizon is not None and m.horizon > 1 for m, _ in tasks):
        logger.warning(
            "method=%r sets gamma = 0: on this finite-horizon MDP only the t = 0 reward is "
            "learned (a classifier of the first decision); see the grasp experiment for a label "
            "problem built for AMN / logistic regression instead",
            method,
        )
    if reward_model is not None:
        reward = check_module("reward_model", reward_model)
        if fixed_reward:
            raise ValueError(
                "fixed_reward: applies to the primal linear reward learn builds, not to a "
                f"reward_model ({type(reward_model).__name__}); fix coordinates in the module"
            )
    else:
        reward = _make_reward(reward_kernel, reward_kernel_params, tasks, fixed_reward, representer)
    has_edges = spec.edges and any(m.num_edges for m, _ in tasks)
    if edge_model is not None:
        if not has_edges:
            raise ValueError(
                f"edge_model: method={method!r} has no structure term"
                + ("" if spec.edges else " (use 'sal' or 'amn')")
                + ("" if not spec.edges else " on an MDP without edges")
            )
        edge = check_module("edge_model", edge_model)
    else:
        edge = _make_edge(edge_kernel, tasks) if has_edges else None
    model = LearnedModel(reward, edge, method).to(device=device, dtype=torch.float64)
    if isinstance(mdp, StructuredMDP):
        model.learning_start = mdp.initial
    if init_model is not None:
        model.load_state_dict(init_model.state_dict())
    affine = is_affine(reward) and (edge is None or is_affine(edge))
    if fixed_design and not affine:
        bad = [
            f"{n} ({type(m).__name__})"
            for n, m in (("reward_model", reward), ("edge_model", edge))
            if m is not None and not is_affine(m)
        ]
        raise ValueError(
            f"fixed_design=True: {bad} not declared affine in the parameters (subclass "
            "salnet.model.kernels.AffineModel); use fixed_design=None or False (autograd)"
        )

    gen = torch.Generator().manual_seed(seed)

    def hoods_of(pairs, ready=None):
        out, owner = [], []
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
                        policy_set,
                        states=d.states,
                        num_samples=num_samples,
                        deviations=deviations,
                        generator=gen,
                        **({} if dense_limit is None else {"dense_limit": dense_limit}),
                    )
                )
                owner.append(k)
        return out, owner

    hoods, owner = hoods_of(tasks, neighbourhoods)
    held_hoods, held_owner = hoods_of(held) if held else ([], [])
    parts_of = _parts(reward, edge, affine, tasks + held)
    n_train = len(tasks)

    def log_lik(hs, own, offset) -> torch.Tensor:
        parts = {}
        total = 0.0
        for h, k in zip(hs, own):
            if k not in parts:
                parts[k] = parts_of(k + offset)
            total = total + h(*parts[k])
        return total

    def objective(l2_value: float) -> torch.Tensor:
        prior = regularizer(reward) + (regularizer(edge) if edge is not None else 0.0)
        return -log_lik(hoods, owner, 0) + 0.5 * l2_value * prior

    free = trainable([reward, edge])
    design = None
    if affine and fixed_design is not False:
        designs = [parts_of.designs[k] for k in owner]
        design = _FixedDesign.build(
            free, hoods, parts_of.coefficients, designs, lambda: _prior(reward, edge)
        )
        if design is None:
            raise ValueError(
                "reward_model / edge_model: declared affine in the parameters (AffineModel) but "
                "coefficients() or regularizer() is not affine / quadratic in them; fix the "
                "module or do not subclass AffineModel (the autograd path trains any module)"
            )
    if check_separable and affine:

        def all_scores() -> torch.Tensor:
            return torch.cat([h.deviation_scores(*parts_of(k)) for h, k in zip(hoods, owner)])

        model.separable = _check_separable(model, hoods, all_scores, min(l2s), design)
    elif check_separable:
        logger.info("separability check: not applicable to a model not affine in its parameters")

    def heldout() -> float:
        with torch.no_grad():
            return float(log_lik(held_hoods, held_owner, n_train))

    def optimise(l2_value: float, tag: str) -> FitResult:
        return _optimise(
            design,
            objective,
            l2_value,
            free,
            model,
            writer,
            tag,
            max_iter=max_iter,
            tol_grad=tol_grad,
            tol_change=tol_change,
            progress=progress,
        )

    fit_and_select(
        model,
        free,
        [("reward_model", reward), ("edge_model", edge)],
        l2s,
        restarts,
        seed,
        optimise,
        heldout if held else None,
    )
    return model


def _put(params: Sequence[torch.Tensor], values: Sequence[torch.Tensor]) -> None:
    with torch.no_grad():
        for p, v in zip(params, values):
            p.copy_(v)


class _Parts:
    """``k -> (R_k (P_k,), w_k (E_k,))`` of pair ``k``: design @ coefficients for affine models
    (the design computed once), the modules' own ``forward`` otherwise."""

    def __init__(self, reward, edge, affine: bool, tasks) -> None:
        self.reward, self.edge, self.affine, self.tasks = reward, edge, affine, tasks
        self.designs = []
        if affine:
            for m, _ in tasks:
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
        return self.reward.coefficients(), (
            self.edge.coefficients() if self.edge is not None else None
        )

    def __call__(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.tasks[k][0]
        if self.affine:
            X_r, X_w = self.designs[k]
            a, b = self.coefficients()
            w = X_w @ b if b is not None else X_w.new_zeros(m.num_edges)
            return X_r @ a, w
        r = module_output("reward_model", self.reward, m.features, m.num_pairs)
        if self.edge is None:
            return r, torch.zeros(m.num_edges, dtype=torch.float64, device=m.device)
        return r, module_output("edge_model", self.edge, m.edge_features, m.num_edges)


def _parts(reward, edge, affine, tasks) -> _Parts:
    return _Parts(reward, edge, affine, tasks)


def _optimise(design, objective, l2_value, free, model, writer, tag, **options) -> FitResult:
    """One L-BFGS fit from the current parameters: the fixed design or autograd."""
    if design is not None:
        x0 = torch.cat([p.detach().reshape(-1) for p in free]).cpu().numpy().astype(np.float64)
        x, result = fit_arrays(
            design.objective(l2_value),
            x0,
            writer=writer,
            tag=tag,
            on_iteration=(lambda it, x: (design.assign(x), _log_weights(writer, model, it)))
            if writer
            else None,
            **options,
        )
        if result.converged:
            x = design.polish(x, l2_value, result)
        design.assign(x)
        return result
    return fit(
        lambda: objective(l2_value),
        free,
        writer=writer,
        tag=tag,
        on_iteration=(lambda it: _log_weights(writer, model, it)) if writer else None,
        **options,
    )


def _with_learning_start(mdp, demonstrations, spec, validation):
    """``(mdp, demonstrations, validation)`` with every MDP's ``mu0`` replaced by its learning
    start (:func:`salnet.model.start.learning_start`) and its features checked. Several
    training pairs and the validation pairs come back as lists of ``(MDP, demonstrations)``
    (:func:`as_tasks`, :func:`validation_tasks`); an ``(S,)`` array applies to the single
    training MDP only (validation MDPs then keep their own ``mu0``)."""

    def one(m: StructuredMDP, demos, rule) -> StructuredMDP:
        check_feature_scale(m)
        mu0 = _learning_start(m, demos, rule)
        return m if mu0 is m.initial else m.with_initial(mu0, name="learning_start")

    named = isinstance(spec, str)
    if isinstance(mdp, StructuredMDP) and demonstrations is not None:
        mdp = one(mdp, check_demonstrations(demonstrations), spec)
    else:
        if not named:
            raise ValueError(
                "learning_start: an (S,) array needs a single MDP; with several (MDP, "
                "demonstrations) pairs use 'auto', 'demonstrated' or 'env'"
            )
        mdp = [(one(m, d, spec), d) for m, d in as_tasks(mdp, demonstrations)]
        demonstrations = None
    if validation is not None:
        rule = spec if named else "env"
        validation = [(one(m, d, rule), d) for m, d in validation_tasks(validation)]
    return mdp, demonstrations, validation


def _is_auto(spec) -> bool:
    return isinstance(spec, str) and spec == "auto"


def _learn_mce_irl(
    mdp,
    demonstrations,
    *,
    reward_kernel,
    edge_model,
    representer,
    edge_kernel,
    policy_set,
    **options,
) -> LearnedModel:
    """``learn(method="mce_irl")``: the options MCE IRL has, the others refused by name."""
    from salnet.learning.mce_irl import learn_mce_irl

    given = {
        "reward_kernel": reward_kernel != "linear",
        "edge_model": edge_model is not None,
        "representer": bool(representer),
        "edge_kernel": edge_kernel != "linear",
        "policy_set": policy_set != "one_state",
    }
    bad = [k for k, v in given.items() if v]
    if bad:
        raise ValueError(
            f"method='mce_irl': {bad} do not apply (MCE IRL learns a reward over trajectories, "
            "without a structure term; give a reward_model for a nonlinear reward); leave them "
            "at their defaults"
        )
    return learn_mce_irl(mdp, demonstrations, **options)


def _prior(reward: nn.Module, edge: nn.Module | None) -> torch.Tensor:
    return regularizer(reward) + (regularizer(edge) if edge is not None else 0.0)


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
        model), or one such pair per neighbourhood (several MDPs), and ``prior()`` the
        squared norm. ``a``, ``b`` and ``prior`` are probed at ``0`` and the unit vectors of the
        flat parameters (exact for affine / quadratic maps; only the short coefficient vectors
        are evaluated, so this costs ``O(D (D_R + D_w))`` plus one backward pass of the prior
        per probe) and checked at a seeded random point; ``None`` if they are not affine /
        quadratic.
        """
        sizes = [p.numel() for p in params]
        D = sum(sizes)
        saved = torch.cat([p.detach().reshape(-1) for p in params]) if params else torch.zeros(0)
        per_hood = isinstance(designs, list)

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
        Gs, cs, segments, start = [], [], [], 0
        for i, h in enumerate(hoods):
            X_r, X_w = designs[i] if per_hood else designs
            d_r = X_r.shape[1]
            r0, J_r = X_r @ c0[:d_r], X_r @ J[:d_r]
            w0, J_w = X_w @ c0[d_r:], X_w @ J[d_r:]  # X_w (E, 0) without an edge model: zeros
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
    model: LearnedModel, hoods, all_scores, l2: float, design: _FixedDesign | None = None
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
        for p, chunk in zip(params, torch.split(x, sizes)):
            p.data.copy_(chunk.reshape(p.shape).to(p.device))
        return all_scores()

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
