"""Maximum causal entropy IRL (Ziebart et al.): a *trajectory*-distribution baseline.

References:
    B. D. Ziebart, A. Maas, J. A. Bagnell, A. K. Dey. Maximum Entropy Inverse Reinforcement
    Learning. AAAI 2008 (MaxEnt IRL; Algorithm 1: backward pass, forward visitation pass).
    B. D. Ziebart, J. A. Bagnell, A. K. Dey. Modeling Interaction via the Principle of Maximum
    Causal Entropy. ICML 2010; B. D. Ziebart, PhD thesis, CMU 2010 (maximum causal entropy,
    "softened" value iteration). Equation numbers are not reproduced here; every recursion is
    written out in full below.

Boularias, Kroemer & Peters (2012) put a distribution over deterministic *policies* (their Eq. 4,
``method="maxent"`` in :mod:`salnet.learning.sal`). Ziebart's method instead puts a distribution
over *trajectories* whose actions are drawn causally from the soft policy

    Q(s, a)  = R(s, a) + gamma sum_s' T(s, a, s') V(s')           (soft Bellman backup)
    V(s)     = log sum_{a in A_s} exp Q(s, a)                     (log-sum-exp over valid actions)
    pi(a | s) = exp(Q(s, a) - V(s))

with linear reward ``R(s, a) = theta . phi(s, a)``. The expert's causal log-likelihood, each
demonstrated state weighted by the expert's discounted occupancy ``w(s) = mu^E(s)``, is

    L(theta) = sum_{s in S^E} w(s) log pi(pi^E(s) | s)
             = theta . F^E - sum_s mu0(s) V(s)        (telescoping the soft Bellman equation)

when ``S^E = S``, so ``grad L = F^E - F^soft`` (moment matching): ``F^E = sum_s mu^E(s)
phi(s, pi^E(s))`` and ``F^soft = sum_p D(p) phi(p)`` with ``D`` the discounted state-action
visitation of the soft policy from ``mu0`` (:func:`mce_occupancy`).

The soft value iteration and the visitation (:func:`soft_value_iteration`,
:func:`mce_occupancy`; index conventions and solvers there) live in :mod:`salnet.model.soft`,
below the learners, so the environments use them without importing learning; they stay
importable from here.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from salnet.checks import check_fixed_reward
from salnet.learning.lbfgs import FitResult, fit
from salnet.learning.metrics import Metrics, as_metrics
from salnet.learning.model import LearnedModel
from salnet.learning.modules import (
    check_module,
    feature_rows,
    module_output,
    regularizer,
    trainable,
)
from salnet.learning.options import LearnOptions, ModelOptions, NeighbourhoodOptions
from salnet.learning.selection import fit_and_select, l2_candidates
from salnet.learning.tasks import CheckedTask, LearningData, Task, prepare
from salnet.model.demonstrations import Demonstration
from salnet.model.kernels import LinearReward
from salnet.model.likelihood import occupancy
from salnet.model.mdp import StructuredMDP
from salnet.model.soft import (
    mce_occupancy,
    resolve_objective,
    segment_logsumexp,
    soft_value_iteration,
)

logger = logging.getLogger(__name__)

__all__ = [
    "STATE_WEIGHTINGS",
    "expert_state_weights",
    "fit_mce_irl",
    "learn_mce_irl",
    "mce_irl_learner",
    "mce_occupancy",
    "segment_logsumexp",
    "soft_value_iteration",
]

#: how the demonstrated states are weighted in the causal log-likelihood.
STATE_WEIGHTINGS: tuple[str, ...] = ("occupancy", "empirical")

ExpertWeights = tuple[torch.Tensor, torch.Tensor]


def expert_state_weights(
    mdp: StructuredMDP, demo: Demonstration, gamma: float, H: int | None
) -> ExpertWeights:
    """The pairs the expert plays at its demonstrated states and their weights in the causal
    log-likelihood: the expert's exact discounted occupancy ``mu^E(s)`` from ``mu0``
    (:func:`salnet.model.likelihood.occupancy`), or with a finite horizon ``H`` the time-indexed
    ``w_t(s) = gamma^t d^E_t(s)``.

    Returns:
        ``(pairs (n,), weights)``: weights (n,) (discounted) or (H, n) (finite horizon).
    """
    pairs = mdp.policy_pairs(demo.policy)
    states = torch.as_tensor(demo.states, dtype=torch.long, device=mdp.device)
    if H is None:
        return pairs[states], occupancy(mdp, pairs)[states]
    PT = mdp.policy_sparse(pairs).T.tocsr()
    d, rows = mdp.initial.cpu().numpy(), []
    for t in range(H):
        rows.append(gamma**t * d)
        d = PT @ d
    w = torch.as_tensor(np.stack(rows), dtype=torch.float64, device=mdp.device)
    return pairs[states], w[:, states]


def _expert_of(m: StructuredMDP, demos: list[Demonstration], weighting: str) -> list[ExpertWeights]:
    gamma, H = resolve_objective(m, None, None)
    return [
        d.empirical_weights(m, gamma, H)
        if weighting == "empirical"
        else expert_state_weights(m, d, gamma, H)
        for d in demos
    ]


def _reward_model(
    options: ModelOptions, fixed: Mapping[int, float] | None, K: int
) -> torch.nn.Module:
    if options.reward_model is None:
        return LinearReward(K, fixed=fixed)
    reward = check_module("reward_model", options.reward_model)
    if fixed:
        raise ValueError(
            "fixed_reward: applies to the linear reward, not to a reward_model "
            f"({type(options.reward_model).__name__}); fix coordinates in the module"
        )
    return reward


def fit_mce_irl(
    data: LearningData,
    options: LearnOptions,
    metrics: Metrics | None = None,
    *,
    svi_tol: float = 1e-10,
    svi_max_iter: int = 200,
    state_weighting: str = "occupancy",
) -> LearnedModel:
    """Maximum causal entropy IRL on prepared data (:func:`learn_mce_irl` documents the
    objective); the prior, optimiser and reward-model options of ``options`` apply.

    Args:
        data: the training and held-out pairs (:func:`salnet.learning.tasks.prepare`).
        options: the settings (model kernels, edges and neighbourhoods do not apply: see
            :func:`mce_irl_learner`).
        metrics: optional sink of the ``train/*`` scalars.
        svi_tol, svi_max_iter, state_weighting: as in :func:`learn_mce_irl`.
    """
    l2s = l2_candidates(options.prior.l2, data.validation or None)
    if state_weighting not in STATE_WEIGHTINGS:
        raise ValueError(
            f"state_weighting: expected 'occupancy' or 'empirical', got {state_weighting!r}"
        )
    tasks, held = data.tasks, data.validation
    expert = [_expert_of(m, d, state_weighting) for m, d in tasks]
    held_expert = [_expert_of(m, d, state_weighting) for m, d in held]
    fixed = options.prior.fixed_reward  # indices checked by LinearReward
    reward = _reward_model(options.model, fixed, data.first.num_features)
    model = LearnedModel(reward, None, method="mce_irl").to(
        device=data.first.device, dtype=torch.float64
    )
    if data.single:
        model.learning_start = data.first.initial

    # the distinct feature rows of a row-wise reward module, once per learn (module_output)
    rows = {id(m): feature_rows(reward, m.features) for m, _ in [*tasks, *held]}

    def log_lik(pairs: list[CheckedTask], weights: list[list[ExpertWeights]]) -> torch.Tensor:
        total: Any = 0.0
        for (m, _), ex in zip(pairs, weights, strict=False):
            r = module_output("reward_model", reward, m.features, m.num_pairs, rows=rows[id(m)])
            _, _, log_pi = soft_value_iteration(m, r, tol=svi_tol, max_iter=svi_max_iter)
            total = total + sum((w * log_pi[..., p]).sum() for p, w in ex)
        return total  # type: ignore[no-any-return]  # a tensor: at least one pair

    free = trainable([reward])
    o = options.optimizer

    def optimise(l2_value: float, tag: str) -> FitResult:
        return fit(
            lambda: -log_lik(tasks, expert) + 0.5 * l2_value * regularizer(reward),
            free,
            max_iter=o.max_iter,
            tol_grad=o.tol_grad,
            tol_change=o.tol_change,
            metrics=metrics,
            tag=tag,
            progress=o.progress,
        )

    def heldout() -> float:
        with torch.no_grad():
            return float(log_lik(held, held_expert))

    try:
        fit_and_select(
            model,
            free,
            [("reward_model", reward)],
            l2s,
            o.restarts,
            options.seed,
            optimise,
            heldout if held else None,
        )
    except RuntimeError as exc:
        if max(l2s) > 0 or fixed or options.model.reward_model is not None:
            raise
        raise ValueError(
            f"mce_irl with l2=0 and every reward weight free: the fit drove the reward scale to "
            f"theta = {np.round(model.theta.detach().cpu().numpy(), 3).tolist()} where the soft "
            f"Bellman iteration no longer converges ({exc}); a (near-)deterministic expert makes "
            "MCE IRL's likelihood grow without bound in the scale: set l2 > 0 (e.g. "
            "method.l2=0.01) or pin a weight (fixed_reward={0: 1.0}, env.fixed_goal_weight=1.0)"
        ) from None
    if options.model.reward_model is None:
        logger.info("mce_irl: theta = %s", np.round(model.theta.cpu().numpy(), 4).tolist())
    return model


def _inapplicable(options: LearnOptions, planner: object) -> list[str]:
    """The settings given that MCE IRL does not have (left at their defaults they are fine;
    ``check_separable`` is accepted and not applicable, as for any nonlinear model)."""
    m, nb = options.model, options.neighbourhood
    m0, nb0 = ModelOptions(), NeighbourhoodOptions()
    given = {
        "reward_kernel": m.reward_kernel != m0.reward_kernel,
        "reward_kernel_params": m.reward_kernel_params is not None,
        "edge_model": m.edge_model is not None,
        "representer": m.representer,
        "edge_kernel": m.edge_kernel != m0.edge_kernel,
        "init_model": m.init_model is not None,
        "policy_set": nb.policy_set != nb0.policy_set,
        "num_samples": nb.num_samples != nb0.num_samples,
        "deviations": nb.deviations != nb0.deviations,
        "dense_limit": nb.dense_limit is not None,
        "max_rounds": nb.max_rounds != nb0.max_rounds,
        "neighbourhoods": nb.neighbourhoods is not None,
        "fixed_design": options.optimizer.fixed_design is not None,
        "planner": planner is not None,
    }
    return [k for k, v in given.items() if v]


def mce_irl_learner(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None,
    options: LearnOptions,
    *,
    validation: Any = None,
    metrics: Metrics | None = None,
    planner: object = None,
) -> LearnedModel:
    """``LEARNERS["mce_irl"]``: :func:`fit_mce_irl` with the options MCE IRL has, the others
    refused by name; ``learning_start="auto"`` is the MDP's own ``mu0`` (``"env"``).

    Raises:
        ValueError: naming every kernel, edge, neighbourhood or planner setting given that
            does not apply.
    """
    bad = _inapplicable(options, planner)
    if bad:
        raise ValueError(
            f"method='mce_irl': {bad} do not apply (MCE IRL learns a reward over trajectories, "
            "without a structure term; give a reward_model for a nonlinear reward); leave them "
            "at their defaults"
        )
    start = options.neighbourhood.learning_start
    if isinstance(start, str) and start == "auto":
        start = "env"
    data = prepare(mdp, demonstrations, validation, start)
    check_fixed_reward(options.prior.fixed_reward, data.first.num_features)
    return fit_mce_irl(data, options, metrics)


def learn_mce_irl(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None = None,
    *,
    l2: float | Sequence[float] = 1e-2,
    fixed_reward: Mapping[int, float] | None = None,
    reward_model: torch.nn.Module | None = None,
    restarts: int = 1,
    validation: Any = None,
    seed: int = 0,
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    svi_tol: float = 1e-10,
    svi_max_iter: int = 200,
    writer: Any = None,
    metrics: Metrics | None = None,
    progress: bool = False,
    state_weighting: str = "occupancy",
) -> LearnedModel:
    """Maximum causal entropy IRL (the ``mce_irl`` baseline; deep MaxEnt IRL with a module).

    Minimises with L-BFGS

        - sum_demos sum_{s in S^E} w(s) log pi_R(pi^E(s) | s)  +  (l2 / 2) reg(R)

    where ``pi_R`` is the soft policy of :func:`soft_value_iteration` under the reward ``R``
    (by default linear, ``R = theta . phi`` with ``reg = ||theta_free||^2``; with
    ``reward_model`` any ``nn.Module`` mapping the features (P, K) to (P,), e.g.
    :class:`salnet.model.nets.MLPReward`: deep MaxEnt IRL, Wulfmeier et al. 2015, trained
    exactly through the implicit gradient of the soft Bellman fixed point, ``reg`` its
    ``regularizer()`` or the squared norm of all its parameters) and ``w`` the expert's exact
    discounted state occupancy from ``mu0``
    (:func:`salnet.model.likelihood.occupancy`; finite horizon: ``w_t(s) = gamma^t d^E_t(s)``
    against the time-indexed ``log pi_t``). This is a distribution over *trajectories*, not over
    policies as in the paper's Eq. 4. For full demonstrations (``S^E = S``) the gradient of the
    log-likelihood in a linear reward is exactly ``F^E - F^soft`` (expert minus soft-policy
    discounted feature expectations, moment matching), minus ``l2 theta`` from the prior. For
    partial demonstrations only the demonstrated states count (the weights still come from the
    completed expert policy). The objective is concave in a linear theta; its gradient comes
    from implicit differentiation of the soft Bellman fixed point (exact to the solver's
    ``tol``).

    Args:
        mdp: the training MDP (its own discount and horizon are used), or a list of
            ``(MDP, demonstrations)`` pairs sharing the reward (log-likelihoods added).
        demonstrations: one or more :class:`Demonstration` s; their log-likelihoods add
            (``None`` with a list of pairs).
        l2: prior strength, >= 0 (0 is fine when the expert is not exactly soft-optimal), or
            candidates chosen by held-out likelihood (needs ``validation``).
        fixed_reward: ``{index: value}`` coordinates of theta held fixed (excluded from the
            prior; the linear reward only).
        reward_model: a reward module instead of the linear reward.
        restarts, validation, seed: seeded restarts and held-out model selection, as in
            :func:`salnet.learning.learn` (the held-out criterion is this causal
            log-likelihood on the validation pair).
        max_iter, tol_grad, tol_change: L-BFGS stopping rules (:func:`salnet.learning.lbfgs.fit`).
        svi_tol, svi_max_iter: relative tolerance and iteration limit of
            :func:`soft_value_iteration`.
        writer: optional SummaryWriter (tags ``train/*``), wrapped into
            :class:`~salnet.learning.metrics.TensorBoardMetrics`.
        metrics: optional metrics sink instead of ``writer``
            (:class:`~salnet.learning.metrics.Metrics`).
        progress: tqdm progress bar.
        state_weighting: ``"occupancy"`` (the weights above) or ``"empirical"``: every observed
            ``(s_t, a_t)`` weighted by ``gamma^t / N`` over the N trajectories
            (:meth:`Demonstration.empirical_weights`), so noisy or stochastic demonstrations
            enter with their own action counts.

    Returns:
        ``LearnedModel(reward, None, method="mce_irl")`` with ``result`` set (``separable``
        stays ``None``: not applicable; ``selection`` as in :func:`salnet.learning.learn`).

    Raises:
        ValueError: for ``l2 < 0``, no demonstrations, a demonstration without states or one that
            does not fit the MDP, ``fixed_reward`` with a ``reward_model``; with ``l2 = 0`` and
            no pinned weight, when the fit runs the reward scale away (a deterministic expert)
            and the soft Bellman iteration fails.
        TypeError: for something in ``demonstrations`` that is not a :class:`Demonstration`, or
            a ``reward_model`` that is not an ``nn.Module``.
    """
    options = LearnOptions.build(
        method="mce_irl",
        seed=seed,
        flat={
            "l2": l2,
            "fixed_reward": fixed_reward,
            "reward_model": reward_model,
            "restarts": restarts,
            "max_iter": max_iter,
            "tol_grad": tol_grad,
            "tol_change": tol_change,
            "progress": progress,
        },
        where="learn_mce_irl()",
    )
    data = prepare(mdp, demonstrations, validation, "env")
    return fit_mce_irl(
        data,
        options,
        as_metrics(metrics, writer),
        svi_tol=svi_tol,
        svi_max_iter=svi_max_iter,
        state_weighting=state_weighting,
    )
