"""What the learners learn from: ``(MDP, demonstrations)`` pairs, validated once.

Every learner of :data:`salnet.learning.LEARNERS` takes one MDP and its demonstrations, or a
list of ``(MDP, demonstrations)`` pairs that share one reward and edge model (their
log-likelihoods add, Eq. 5 summed over training worlds), plus optional held-out pairs for model
selection. :func:`prepare` checks them and replaces every MDP's ``mu0`` by the start
distribution the likelihood is computed under (:func:`salnet.model.start.learning_start`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from salnet.model.demonstrations import Demonstration
from salnet.model.mdp import StructuredMDP
from salnet.model.start import learning_start

__all__ = [
    "MAX_FEATURE_SCALE",
    "LearningData",
    "Task",
    "as_tasks",
    "check_demonstrations",
    "check_feature_scale",
    "prepare",
    "validation_tasks",
]

#: one training world: an MDP and one demonstration or several.
Task = tuple[StructuredMDP, Demonstration | Sequence[Demonstration]]
#: a validated training world: the MDP and its demonstrations as a non-empty list.
CheckedTask = tuple[StructuredMDP, list[Demonstration]]

#: largest feature magnitude the learners accept (beyond it the objective's exponentials and
#: squared norms overflow, or the fit returns theta = 0 while reporting success).
MAX_FEATURE_SCALE = 1e12


def check_demonstrations(demonstrations: Any) -> list[Demonstration]:
    """One :class:`~salnet.model.demonstrations.Demonstration` or a non-empty sequence of them,
    as a list; each must demonstrate at least one state.

    Raises:
        ValueError: for no demonstrations, or one without demonstrated states.
        TypeError: for something that is not a Demonstration.
    """
    demos = [demonstrations] if isinstance(demonstrations, Demonstration) else list(demonstrations)
    if not demos:
        raise ValueError("demonstrations: expected at least one Demonstration, got none")
    for i, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise TypeError(
                f"demonstrations[{i}]: expected a Demonstration (salnet.Demonstration.full or "
                f".from_trajectories), got {type(d).__name__}"
            )
        if len(d.states) == 0:
            raise ValueError(f"demonstrations[{i}]: no demonstrated states")
    return demos


def _pairs_of(mdp: Any, demonstrations: Any, name: str) -> list[tuple[Any, ...]]:
    if isinstance(mdp, StructuredMDP):
        if demonstrations is None:
            raise ValueError(f"demonstrations: required with a single {name} (got None)")
        return [(mdp, demonstrations)]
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
    return pairs


def as_tasks(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None,
    name: str = "mdp",
) -> list[CheckedTask]:
    """``(mdp, demonstrations)`` or a sequence of ``(MDP, demonstrations)`` pairs, validated.

    Every MDP must have the features of the first (``K`` and ``K_e``): one reward and one edge
    model are shared by all of them.

    Raises:
        ValueError: naming ``name``, for no pairs, demonstrations given twice or another layout.
    """
    pairs = _pairs_of(mdp, demonstrations, name)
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


def validation_tasks(validation: Any) -> list[CheckedTask]:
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


@dataclass(frozen=True)
class LearningData:
    """The validated training and held-out pairs, each MDP under its learning start.

    Attributes:
        tasks: the training pairs (at least one).
        validation: the held-out pairs (possibly none).
        single: whether one MDP was given (not a list of pairs): the model then keeps that
            MDP's learning start as ``LearnedModel.learning_start``.
    """

    tasks: list[CheckedTask]
    validation: list[CheckedTask]
    single: bool

    @property
    def first(self) -> StructuredMDP:
        """The first training MDP (its features define the model's layout)."""
        return self.tasks[0][0]


def _with_start(m: StructuredMDP, demos: list[Demonstration], rule: Any) -> StructuredMDP:
    check_feature_scale(m)
    mu0 = learning_start(m, demos, rule)
    return m if mu0 is m.initial else m.with_initial(mu0, name="learning_start")


def prepare(
    mdp: StructuredMDP | Sequence[Task],
    demonstrations: Demonstration | Sequence[Demonstration] | None,
    validation: Any,
    start: Any,
) -> LearningData:
    """The learners' data: pairs validated, every MDP's ``mu0`` replaced by its learning start
    ``start`` (:func:`salnet.model.start.learning_start`) and its features checked.

    An ``(S,)`` array ``start`` applies to a single training MDP only (validation MDPs then keep
    their own ``mu0``).

    Raises:
        ValueError: for an array ``start`` with several pairs, or any error of
            :func:`as_tasks`, :func:`check_feature_scale` or ``learning_start``.
    """
    named = isinstance(start, str)
    single = False
    if isinstance(mdp, StructuredMDP) and demonstrations is not None:
        single = True
        demos = check_demonstrations(demonstrations)
        tasks = [(_with_start(mdp, demos, start), demos)]
    else:
        if not named:
            raise ValueError(
                "learning_start: an (S,) array needs a single MDP; with several (MDP, "
                "demonstrations) pairs use 'auto', 'demonstrated' or 'env'"
            )
        tasks = [(_with_start(m, d, start), d) for m, d in as_tasks(mdp, demonstrations)]
    rule = start if named else "env"
    held = [(_with_start(m, d, rule), d) for m, d in validation_tasks(validation)]
    return LearningData(tasks, held, single)
