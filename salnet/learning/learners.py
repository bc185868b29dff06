"""One learner interface: the :data:`LEARNERS` registry and :func:`learn` (paper section 3.5).

Every learner is a callable ``learner(mdp, demonstrations, options, *, validation, metrics,
planner) -> LearnedModel`` (:class:`Learner`) registered under its method name: the four rows of
Table 1 (``sal``, ``maxent``, ``amn``, ``logreg``: :func:`learn_table1`) and maximum causal
entropy IRL (``mce_irl``: :func:`~salnet.learning.mce_irl.mce_irl_learner`). :func:`learn`
turns its keywords into one validated :class:`~salnet.learning.options.LearnOptions` and
dispatches through the registry; :func:`learn_with` takes the options object itself (e.g. from
:meth:`LearnOptions.from_mapping <salnet.learning.options.LearnOptions.from_mapping>` of a
config).

Learning imports no planner: the planner-in-the-loop policy sets need ``planner=`` (a
:class:`~salnet.learning.planned.LoopPlanner`); :func:`salnet.learn` (:mod:`salnet.api`) gives
the default one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from salnet.checks import check_choice
from salnet.learning.mce_irl import mce_irl_learner
from salnet.learning.metrics import Metrics, as_metrics
from salnet.learning.model import LearnedModel
from salnet.learning.options import (
    LearnOptions,
    ModelOptions,
    NeighbourhoodOptions,
    OptimizerOptions,
    PriorOptions,
)
from salnet.learning.planned import planned_loop
from salnet.learning.sal import fit_table1
from salnet.learning.tasks import Task, prepare
from salnet.model.demonstrations import Demonstration
from salnet.model.mdp import StructuredMDP

__all__ = ["LEARNERS", "Learner", "learn", "learn_table1", "learn_with"]


class Learner(Protocol):
    """A learner of :data:`LEARNERS`: one or several ``(MDP, demonstrations)`` pairs and the
    options in, a :class:`~salnet.learning.LearnedModel` out."""

    def __call__(
        self,
        mdp: StructuredMDP | Sequence[Task],
        demonstrations: Demonstration | Sequence[Demonstration] | None,
        options: LearnOptions,
        *,
        validation: Any = None,
        metrics: Metrics | None = None,
        planner: Any = None,
    ) -> LearnedModel:
        """Learns with ``options`` (``options.method`` names this learner)."""


def learn_table1(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None,
    options: LearnOptions,
    *,
    validation: Any = None,
    metrics: Metrics | None = None,
    planner: Any = None,
) -> LearnedModel:
    """``LEARNERS["sal" | "maxent" | "amn" | "logreg"]``: the Table 1 row ``options.method``
    on a fixed policy set (:func:`salnet.learning.sal.fit_table1`) or, for a planned one, the
    planner-in-the-loop (:func:`salnet.learning.planned.planned_loop`, with ``planner``).

    Raises:
        ValueError: for a ``planner`` given with a policy set that plans nothing, or any error
            of the two learners.
    """
    nb = options.neighbourhood
    data = prepare(mdp, demonstrations, validation, nb.learning_start)
    if nb.planned:
        return planned_loop(data, options, planner=planner, metrics=metrics)
    if planner is not None:
        raise ValueError(
            f"planner: used by the planned policy sets only ('planned', 'one_state+planned'), "
            f"not by policy_set={nb.policy_set!r}; leave planner=None"
        )
    return fit_table1(data, options, metrics)


#: every learner by method name (:class:`Learner`); ``salnet.learn(method=name)`` dispatches here.
LEARNERS: dict[str, Learner] = {
    "sal": learn_table1,
    "maxent": learn_table1,
    "amn": learn_table1,
    "logreg": learn_table1,
    "mce_irl": mce_irl_learner,
}


def learn_with(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None = None,
    options: LearnOptions | None = None,
    *,
    validation: Any = None,
    metrics: Metrics | None = None,
    planner: Any = None,
) -> LearnedModel:
    """:func:`learn` with every setting in one :class:`~salnet.learning.options.LearnOptions`
    (``None``: the defaults), dispatched through :data:`LEARNERS`.

    Raises:
        TypeError: for ``options`` that are not a ``LearnOptions``.
    """
    options = LearnOptions() if options is None else options
    if not isinstance(options, LearnOptions):
        raise TypeError(f"options: expected a LearnOptions, got {type(options).__name__}")
    learner = LEARNERS[check_choice("method", options.method, LEARNERS)]
    return learner(
        mdp,
        demonstrations,
        options,
        validation=validation,
        metrics=as_metrics(metrics),
        planner=planner,
    )


def learn(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None = None,
    *,
    method: str = "sal",
    model: ModelOptions | None = None,
    prior: PriorOptions | None = None,
    optimizer: OptimizerOptions | None = None,
    neighbourhood: NeighbourhoodOptions | None = None,
    validation: Any = None,
    seed: int = 0,
    metrics: Metrics | None = None,
    planner: Any = None,
    writer: Any = None,
    **flat: Any,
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

    Settings come as option objects, as flat keywords, or both for different groups (a group
    given as an object takes none of its flat keywords). The flat keywords and where each lives
    (:data:`~salnet.learning.options.FLAT_KEYWORDS`; the attribute docs of each class say what
    the setting does):

    =========================  ===================================================
    flat keyword               option
    =========================  ===================================================
    ``reward_kernel``          ``ModelOptions.reward_kernel`` (``"linear"``)
    ``reward_kernel_params``   ``ModelOptions.reward_kernel_params`` (``None``)
    ``edge_kernel``            ``ModelOptions.edge_kernel`` (``"linear"``)
    ``representer``            ``ModelOptions.representer`` (``False``)
    ``reward_model``           ``ModelOptions.reward_model`` (``None``)
    ``edge_model``             ``ModelOptions.edge_model`` (``None``)
    ``init_model``             ``ModelOptions.init_model`` (``None``: warm start)
    ``l2``                     ``PriorOptions.l2`` (``1e-2``, or candidates)
    ``fixed_reward``           ``PriorOptions.fixed_reward`` (``None``)
    ``max_iter``               ``OptimizerOptions.max_iter`` (``200``)
    ``tol_grad``               ``OptimizerOptions.tol_grad`` (``1e-7``)
    ``tol_change``             ``OptimizerOptions.tol_change`` (``1e-12``)
    ``restarts``               ``OptimizerOptions.restarts`` (``1``)
    ``fixed_design``           ``OptimizerOptions.fixed_design`` (``None``)
    ``check_separable``        ``OptimizerOptions.check_separable`` (``True``)
    ``progress``               ``OptimizerOptions.progress`` (``False``)
    ``policy_set``             ``NeighbourhoodOptions.policy_set`` (``"one_state"``)
    ``num_samples``            ``NeighbourhoodOptions.num_samples`` (``256``)
    ``deviations``             ``NeighbourhoodOptions.deviations`` (``1``)
    ``learning_start``         ``NeighbourhoodOptions.learning_start`` (``"auto"``)
    ``dense_limit``            ``NeighbourhoodOptions.dense_limit`` (``None``)
    ``max_rounds``             ``NeighbourhoodOptions.max_rounds`` (``10``)
    ``neighbourhoods``         ``NeighbourhoodOptions.neighbourhoods`` (``None``)
    ``writer``                 ``metrics=TensorBoardMetrics(writer)``
    =========================  ===================================================

    Args:
        mdp: the training MDP, or a list of ``(MDP, demonstrations)`` pairs sharing one reward
            and edge model (several training worlds; their log-likelihoods add). All MDPs need
            the same ``K`` and ``K_e``.
        demonstrations: one or more :class:`Demonstration` s of ``mdp`` (their log-likelihoods
            add); ``None`` when ``mdp`` is a list of pairs.
        method: a key of :data:`LEARNERS`: a row of Table 1 (``"sal"``, ``"maxent"``,
            ``"amn"``, ``"logreg"``) or ``"mce_irl"`` (:func:`salnet.learning.learn_mce_irl`;
            with an MLP ``reward_model`` this is deep MaxEnt IRL; the kernel, edge, policy-set
            and planner settings do not apply and are refused if given).
        model: :class:`~salnet.learning.options.ModelOptions` (kernels, the user's modules,
            warm start).
        prior: :class:`~salnet.learning.options.PriorOptions` (``l2``, ``fixed_reward``).
        optimizer: :class:`~salnet.learning.options.OptimizerOptions` (L-BFGS, restarts, fast
            path, separability LP, progress bar).
        neighbourhood: :class:`~salnet.learning.options.NeighbourhoodOptions` (policy set and
            learning start).
        validation: a held-out ``(MDP, demonstrations)`` pair (or a list of them): restarts
            and ``l2`` candidates are chosen by its log-likelihood (Eq. 3 over the same policy
            set, no prior), and ``model.selection`` says which and why.
        seed: seeds the ``"sampled"`` policy set and the restarts.
        metrics: a sink for the ``train/*`` scalars (:class:`~salnet.learning.metrics.Metrics`:
            ``record(tag, value, step)``); fit ``i > 0`` of restarts / candidates writes
            ``train_fit{i}/*``.
        planner: a :class:`~salnet.learning.planned.LoopPlanner` for
            ``policy_set="planned"`` / ``"one_state+planned"`` (required there, refused
            elsewhere); :func:`salnet.learn` supplies the default.
        writer: a ``SummaryWriter``, the same as ``metrics=TensorBoardMetrics(writer)``.
        **flat: the flat keywords of the table above.

    Returns:
        The :class:`LearnedModel`, with ``result`` (the chosen fit), ``separable``,
        ``learning_start`` (a single MDP) and, with ``restarts > 1`` or ``validation``,
        ``selection`` filled in (``planned`` for the planned policy sets).

    Raises:
        TypeError: for an unknown keyword, a flat keyword whose group was also given as an
            option object, both ``metrics`` and ``writer``, or a reward or edge model that is
            not an ``nn.Module``.
        ValueError: for a bad setting (the message names it), a module whose output does not
            have one value per row, a module declared affine that is not,
            ``fixed_design=True`` with a module not declared affine, or a planned policy set
            without a planner.
    """
    options = LearnOptions.build(
        method=method,
        seed=seed,
        groups={
            "model": model,
            "prior": prior,
            "optimizer": optimizer,
            "neighbourhood": neighbourhood,
        },
        flat=flat,
    )
    return learn_with(
        mdp,
        demonstrations,
        options,
        validation=validation,
        metrics=as_metrics(metrics, writer),
        planner=planner,
    )
