"""Typed, self-validating options of the learners (SAL, its Table 1 rows and MCE IRL; paper
section 3.5).

:func:`salnet.learning.learn` takes four option groups and the method:

* :class:`ModelOptions`: what is learned (kernels, the user's own reward / edge
  ``nn.Module`` s, a warm start);
* :class:`PriorOptions`: the Gaussian prior of Eq. 5 (``l2``) and pinned reward coordinates;
* :class:`OptimizerOptions`: L-BFGS (stopping rules, restarts, the fixed-design fast path,
  the separability LP, the progress bar): the ``trainer`` config group, key for key;
* :class:`NeighbourhoodOptions`: the policy set ``Z`` of Eq. 3 and the start distribution the
  likelihood is computed under.

:class:`LearnOptions` bundles them with ``method`` and ``seed``; :meth:`LearnOptions.build`
maps :func:`~salnet.learning.learn`'s flat keywords onto the groups (:data:`FLAT_KEYWORDS` says
which keyword belongs to which group) and :meth:`LearnOptions.from_mapping` does the same for a
config's settings, refusing unknown keys so that no setting is dropped silently. Every option
class validates itself in ``__post_init__`` with the checks of :mod:`salnet.checks` (one rule
per setting for every learner: ``l2=True`` is refused everywhere), raising a ``ValueError``
(``TypeError`` for a wrong kind of object) that names the field, the value and what was
expected.

Example:
    >>> from salnet.learning.options import LearnOptions, OptimizerOptions
    >>> OptimizerOptions(max_iter=50).max_iter
    50
    >>> opts = LearnOptions.from_mapping({"method": "amn", "l2": 0.1, "max_iter": 30})
    >>> opts.method, opts.prior.l2, opts.optimizer.max_iter
    ('amn', 0.1, 30)
    >>> LearnOptions.from_mapping({"l2_strength": 0.1})
    Traceback (most recent call last):
    ...
    ValueError: settings.l2_strength: not a learn setting; expected one of ['check_separable', ...
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from torch import nn

from salnet.checks import (
    check_choice,
    check_finite,
    check_fixed_reward,
    check_flag,
    check_l2,
    check_positive_int,
)
from salnet.learning.modules import check_module
from salnet.model.kernels import KERNELS
from salnet.model.likelihood import POLICY_SETS
from salnet.model.start import LEARNING_STARTS

__all__ = [
    "FLAT_KEYWORDS",
    "LEARN_POLICY_SETS",
    "PLANNED_POLICY_SETS",
    "LearnOptions",
    "ModelOptions",
    "NeighbourhoodOptions",
    "OptimizerOptions",
    "PriorOptions",
]

#: the planner-in-the-loop policy sets (:mod:`salnet.learning.planned`).
PLANNED_POLICY_SETS: tuple[str, ...] = ("planned", "one_state+planned")
#: every ``policy_set`` :func:`salnet.learning.learn` accepts.
LEARN_POLICY_SETS: tuple[str, ...] = (*POLICY_SETS, *PLANNED_POLICY_SETS)


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class ModelOptions:
    """What is learned: the reward model ``R`` and the edge model ``w`` of Eq. 4.

    A user's own ``torch.nn.Module`` plugs in as ``reward_model`` (features ``(..., K)`` ->
    rewards ``(...)``) or ``edge_model`` (edge features ``(..., K_e)`` -> weights ``(...)``):
    subclasses of :class:`~salnet.model.kernels.AffineModel` take the fixed-design fast path,
    every other module the autograd path over all its parameters
    (:mod:`salnet.learning.modules`). Without a module, one is built from the kernel.

    Attributes:
        reward_kernel: kernel of ``R`` (:data:`~salnet.model.kernels.KERNELS`; ``"linear"``
            uses the primal theta unless ``representer``).
        reward_kernel_params: e.g. ``{"c": 1.0}`` or ``{"sigma": 0.5}`` (checked by the kernel).
        edge_kernel: kernel of the edge weights (``"linear"``: primal lambda).
        representer: representer weights alpha for the linear kernel too.
        reward_model: a reward ``nn.Module`` instead of one built from ``reward_kernel``.
        edge_model: an edge ``nn.Module`` instead of one built from ``edge_kernel`` (methods
            with a structure term only: ``sal``, ``amn``).
        init_model: a :class:`~salnet.learning.LearnedModel` of the same layout whose
            parameters start L-BFGS (warm start).
    """

    reward_kernel: str = "linear"
    reward_kernel_params: Mapping[str, float] | None = None
    edge_kernel: str = "linear"
    representer: bool = False
    reward_model: nn.Module | None = None
    edge_model: nn.Module | None = None
    init_model: nn.Module | None = None

    def __post_init__(self) -> None:
        check_choice("reward_kernel", self.reward_kernel, KERNELS)
        check_choice("edge_kernel", self.edge_kernel, KERNELS)
        params = self.reward_kernel_params
        if params is not None and not isinstance(params, Mapping):
            raise TypeError(
                "reward_kernel_params: expected a mapping such as {'c': 1.0} or None, got "
                f"{type(params).__name__}"
            )
        _set(self, "representer", check_flag("representer", self.representer))
        for name in ("reward_model", "edge_model"):
            module = getattr(self, name)
            if module is not None:
                check_module(name, module)
        if self.init_model is not None and not isinstance(self.init_model, nn.Module):
            raise TypeError(
                "init_model: expected a LearnedModel of the same layout (warm start), got "
                f"{type(self.init_model).__name__}"
            )


def _l2_value(l2: Any) -> float | tuple[float, ...]:
    """One prior strength, or a non-empty tuple of candidates."""
    if isinstance(l2, (Sequence, np.ndarray)) and not isinstance(l2, str):
        values = tuple(check_l2(v) for v in l2)
        if not values:
            raise ValueError("l2: expected a number or a non-empty list of candidates, got []")
        return values
    return check_l2(l2)


@dataclass(frozen=True)
class PriorOptions:
    """The Gaussian prior of Eq. 5 and the normalisation shared by every learner.

    Attributes:
        l2: prior strength, a finite number >= 0 (:func:`~salnet.checks.check_l2`), or a list
            of candidates chosen by held-out likelihood (``learn(validation=...)``; kept as a
            tuple). With 0 and a separable neighbourhood the weights grow until a tolerance
            stops them.
        fixed_reward: ``{index: value}`` coordinates of theta held fixed (e.g. ``{0: 1.0}`` pins
            the goal weight; :func:`~salnet.checks.check_fixed_reward`); the primal linear
            reward only.
    """

    l2: float | tuple[float, ...] = 1e-2
    fixed_reward: Mapping[int, float] | None = None

    def __post_init__(self) -> None:
        _set(self, "l2", _l2_value(self.l2))
        _set(self, "fixed_reward", check_fixed_reward(self.fixed_reward))


@dataclass(frozen=True)
class OptimizerOptions:
    """L-BFGS settings shared by every learner (:func:`salnet.learning.fit`,
    :func:`salnet.learning.lbfgs.fit_arrays`); the ``trainer`` config group, key for key.

    Attributes:
        max_iter: iteration limit, an integer >= 1.
        tol_grad: stop when ``max |grad| <= tol_grad`` (finite, >= 0).
        tol_change: stop on a relative objective change below this (finite, >= 0).
        restarts: number of fits, >= 1: the model as given, then ``restarts - 1`` seeded
            re-initialisations of every module not affine in its parameters; the best is kept
            (affine models have a concave likelihood and fit once).
        fixed_design: the closed-form fast path for models declared affine: ``None`` (use it
            when both models are declared affine; for a row-wise reward module with few
            distinct rows, the row design of :mod:`salnet.learning.rowdesign`), ``True``
            (required), ``False`` (autograd, and no row design).
        check_separable: run the exact separability LP (affine models only) and warn if the
            maximum-likelihood weights do not exist.
        progress: tqdm progress bar.
    """

    max_iter: int = 200
    tol_grad: float = 1e-7
    tol_change: float = 1e-12
    restarts: int = 1
    fixed_design: bool | None = None
    check_separable: bool = True
    progress: bool = False

    def __post_init__(self) -> None:
        _set(self, "max_iter", check_positive_int("max_iter", self.max_iter))
        for name in ("tol_grad", "tol_change"):
            value = check_finite(name, getattr(self, name))
            if value < 0:
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
            _set(self, name, value)
        _set(self, "restarts", check_positive_int("restarts", self.restarts))
        _set(self, "fixed_design", check_flag("fixed_design", self.fixed_design, allow_none=True))
        _set(self, "check_separable", check_flag("check_separable", self.check_separable))
        _set(self, "progress", check_flag("progress", self.progress))


def _check_learning_start(value: Any) -> Any:
    """A named learning start or an array of masses (its shape is checked against the MDP)."""
    named = ", ".join(map(repr, LEARNING_STARTS))
    if isinstance(value, str):
        if value not in LEARNING_STARTS:
            raise ValueError(
                f"learning_start: expected one of {named} or an (S,) array, got {value!r}"
            )
        return value
    if isinstance(value, bool) or not hasattr(value, "__len__"):
        raise ValueError(f"learning_start: expected one of {named} or an (S,) array, got {value!r}")
    return value


def _check_neighbourhoods(value: Any) -> tuple[Any, ...] | None:
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise TypeError(
            "neighbourhoods: expected a list of neighbourhoods (one per demonstration), got "
            f"{type(value).__name__}"
        )
    for i, h in enumerate(value):
        if not (callable(h) and hasattr(h, "deviation_scores") and hasattr(h, "num_deviations")):
            raise TypeError(
                f"neighbourhoods[{i}]: expected a neighbourhood (callable on (reward, "
                "edge_weights), with deviation_scores and num_deviations, e.g. "
                f"PlannedNeighbourhood), got {type(h).__name__}"
            )
    return tuple(value)


@dataclass(frozen=True)
class NeighbourhoodOptions:
    """The policy set ``Z`` that normalises Eq. 3, and the ``mu0`` it is computed under.

    Attributes:
        policy_set: ``"one_state"`` (the paper's), ``"all"`` or ``"sampled"``
            (:class:`~salnet.model.likelihood.PolicyNeighbourhood`); or ``"planned"`` /
            ``"one_state+planned"``: the planner-in-the-loop neighbourhood
            (:func:`salnet.learning.planned.learn_planned`; needs a planner).
        num_samples, deviations: the ``"sampled"`` set (seeded by ``LearnOptions.seed``).
        learning_start: the ``mu0`` the likelihood is computed under
            (:func:`salnet.model.start.learning_start`): ``"auto"``, ``"demonstrated"``,
            ``"env"`` or an (S,) array (a single MDP only).
        dense_limit: largest S for the dense inverse of the discounted one-state set (``None``:
            :data:`salnet.model.likelihood.DENSE_LIMIT`); larger MDPs take the exact sparse path.
        max_rounds: planner calls of the planned loop after its first fit (>= 0).
        neighbourhoods: ready-made neighbourhoods, one per demonstration (callable on
            ``(reward, edge_weights)``, with ``deviation_scores`` and ``num_deviations``, e.g.
            :class:`~salnet.learning.planned.PlannedNeighbourhood`), instead of
            ``policy_set``'s (a single MDP only); kept as a tuple.
    """

    policy_set: str = "one_state"
    num_samples: int = 256
    deviations: int = 1
    learning_start: Any = "auto"
    dense_limit: int | None = None
    max_rounds: int = 10
    neighbourhoods: Sequence[Any] | None = None

    def __post_init__(self) -> None:
        check_choice("policy_set", self.policy_set, LEARN_POLICY_SETS)
        _set(self, "num_samples", check_positive_int("num_samples", self.num_samples))
        _set(self, "deviations", check_positive_int("deviations", self.deviations))
        _set(self, "learning_start", _check_learning_start(self.learning_start))
        if self.dense_limit is not None:
            _set(
                self, "dense_limit", check_positive_int("dense_limit", self.dense_limit, minimum=0)
            )
        _set(self, "max_rounds", check_positive_int("max_rounds", self.max_rounds, minimum=0))
        _set(self, "neighbourhoods", _check_neighbourhoods(self.neighbourhoods))

    @property
    def planned(self) -> bool:
        """Whether the policy set is planner-in-the-loop (needs a planner)."""
        return self.policy_set in PLANNED_POLICY_SETS


_GROUPS: dict[str, type] = {
    "model": ModelOptions,
    "prior": PriorOptions,
    "optimizer": OptimizerOptions,
    "neighbourhood": NeighbourhoodOptions,
}

#: every flat keyword of :func:`salnet.learning.learn` -> the option group holding it.
FLAT_KEYWORDS: Mapping[str, str] = {
    f.name: group for group, cls in _GROUPS.items() for f in dataclasses.fields(cls)
}


def _registered_learners() -> Mapping[str, Any]:
    from salnet.learning.learners import LEARNERS  # the registry imports these options

    return LEARNERS


@dataclass(frozen=True)
class LearnOptions:
    """Everything :func:`salnet.learning.learn` is told, as one validated object.

    Attributes:
        method: a key of :data:`salnet.learning.LEARNERS` (``"sal"``, ``"maxent"``,
            ``"amn"``, ``"logreg"``, ``"mce_irl"``).
        model, prior, optimizer, neighbourhood: the option groups.
        seed: seeds the ``"sampled"`` policy set and the restarts (an integer >= 0).
    """

    method: str = "sal"
    model: ModelOptions = field(default_factory=ModelOptions)
    prior: PriorOptions = field(default_factory=PriorOptions)
    optimizer: OptimizerOptions = field(default_factory=OptimizerOptions)
    neighbourhood: NeighbourhoodOptions = field(default_factory=NeighbourhoodOptions)
    seed: int = 0

    GROUPS: ClassVar[Mapping[str, type]] = _GROUPS

    def __post_init__(self) -> None:
        check_choice("method", self.method, _registered_learners())
        for name, cls in _GROUPS.items():
            value = getattr(self, name)
            if not isinstance(value, cls):
                raise TypeError(f"{name}: expected a {cls.__name__}, got {type(value).__name__}")
        _set(self, "seed", check_positive_int("seed", self.seed, minimum=0))

    @classmethod
    def build(
        cls,
        *,
        method: str = "sal",
        seed: int = 0,
        groups: Mapping[str, Any] | None = None,
        flat: Mapping[str, Any] | None = None,
        error: type[Exception] = TypeError,
        where: str = "learn()",
    ) -> LearnOptions:
        """The options of ``method``, ``seed``, option objects and flat keywords.

        Args:
            groups: ``{"model": ModelOptions | mapping | None, "prior": ..., ...}``; a mapping
                is turned into the group's class (unknown keys refused).
            flat: flat keywords (:data:`FLAT_KEYWORDS`), each applied to its group.
            error: the exception class for an unknown key or a setting given twice.
            where: how messages name the caller (``"learn()"``, ``"method"``, ...).

        Raises:
            ``error``: for a keyword that is no setting, or a flat keyword whose group was
                also given as an option object (set it in one place).
        """
        groups = dict(groups or {})
        flat = dict(flat or {})
        unknown = sorted(set(groups) - set(_GROUPS)) + sorted(set(flat) - set(FLAT_KEYWORDS))
        if unknown:
            raise error(
                f"{where}: unknown setting {unknown[0]!r}; expected one of {sorted(FLAT_KEYWORDS)} "
                f"or an option group {sorted(_GROUPS)}"
            )
        built: dict[str, Any] = {}
        for name, group_cls in _GROUPS.items():
            given = groups.get(name)
            mine = {k: v for k, v in flat.items() if FLAT_KEYWORDS[k] == name}
            if given is not None and mine:
                key = min(mine)
                raise error(
                    f"{where}: {key!r} given both as a keyword and in {name}="
                    f"{type(given).__name__}(...); set the {name} settings in one place "
                    f"({group_cls.__name__}({key}=...) or keywords only)"
                )
            if given is None:
                built[name] = group_cls(**mine)
            elif isinstance(given, Mapping):
                built[name] = _from_group_mapping(group_cls, name, given, error)
            else:
                built[name] = given
        return cls(method=method, seed=seed, **built)

    @classmethod
    def from_mapping(cls, settings: Mapping[str, Any], *, name: str = "settings") -> LearnOptions:
        """Options from a mapping of flat keywords (e.g. a config's method and trainer
        settings merged), with ``method``, ``seed`` and the option groups (objects or nested
        mappings) allowed too.

        Raises:
            ValueError: naming ``name`` and the key, for a key that is no learn setting or a
                setting given twice (flat and in its group).
        """
        if not isinstance(settings, Mapping):
            raise TypeError(
                f"{name}: expected a mapping of learn settings, got {type(settings).__name__}"
            )
        rest = dict(settings)
        top = {k: rest.pop(k) for k in ("method", "seed") if k in rest}
        groups = {k: rest.pop(k) for k in list(rest) if k in _GROUPS}
        unknown = sorted(set(rest) - set(FLAT_KEYWORDS))
        if unknown:
            raise ValueError(
                f"{name}.{unknown[0]}: not a learn setting; expected one of "
                f"{sorted([*FLAT_KEYWORDS, 'method', 'seed', *_GROUPS])}"
            )
        return cls.build(**top, groups=groups, flat=rest, error=ValueError, where=name)

    def replace(self, **flat: Any) -> LearnOptions:
        """A copy with flat keywords (and ``method`` / ``seed``) changed, each in its group."""
        top: dict[str, Any] = {k: flat.pop(k) for k in ("method", "seed") if k in flat}
        unknown = sorted(set(flat) - set(FLAT_KEYWORDS))
        if unknown:
            raise TypeError(f"replace: unknown setting {unknown[0]!r}")
        changes: dict[str, Any] = dict(top)
        for name in _GROUPS:
            mine = {k: v for k, v in flat.items() if FLAT_KEYWORDS[k] == name}
            if mine:
                changes[name] = dataclasses.replace(getattr(self, name), **mine)
        return dataclasses.replace(self, **changes)

    def flat(self) -> dict[str, Any]:
        """Every setting as a flat keyword of :func:`salnet.learning.learn` (with ``method``
        and ``seed``): ``learn(mdp, demos, **options.flat())`` learns with these options."""
        out: dict[str, Any] = {"method": self.method, "seed": self.seed}
        for name in _GROUPS:
            group = getattr(self, name)
            for f in dataclasses.fields(group):
                out[f.name] = getattr(group, f.name)
        return out


def _from_group_mapping(
    group_cls: type, name: str, given: Mapping[str, Any], error: type[Exception]
) -> Any:
    keys = {f.name for f in dataclasses.fields(group_cls)}
    unknown = sorted(set(given) - keys)
    if unknown:
        raise error(
            f"{name}.{unknown[0]}: not a {group_cls.__name__} field; expected {sorted(keys)}"
        )
    return group_cls(**given)
