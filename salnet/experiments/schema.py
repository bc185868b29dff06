"""Typed configuration of the entry points: one dataclass per Hydra config group.

The dataclasses are plain (no Hydra import), so library code and tests can build them directly;
:func:`register_configs` stores them in Hydra's ``ConfigStore`` as the schema of ``train.yaml``
and ``evaluate.yaml`` (and imports the env plug-ins, which store their own schemas), so an
unknown key or a value of the wrong type fails at start-up with Hydra's own message. Defaults
live here (and in the plug-ins' config dataclasses) only; the yaml files of ``conf/`` select
options and document them.

Groups (``conf/<group>/<option>.yaml``) and the field they fill:

==========  ======================  =====================================================
group       dataclass               what it holds
==========  ======================  =====================================================
env         the plug-in's Config    training MDP, expert, demonstrations; the env's own
                                    evaluation protocol under ``env.eval``
                                    (:mod:`salnet.experiments.registry`)
method      :class:`MethodConfig`   Table 1 row or MCE IRL, prior, policy set
planner     :class:`PlannerConfig`  Algorithm 2 inference (:func:`salnet.make_planner`)
trainer     :class:`TrainerConfig`  L-BFGS stopping rules, separability check
logger      :class:`LoggerConfig`   TensorBoard on / off
weights     :class:`WeightsConfig`  weights given directly to ``evaluate.py``
==========  ======================  =====================================================

Every dataclass checks its own values in ``__post_init__`` (so ``OmegaConf.to_object`` fails at
start-up with a ``ValueError`` naming the key, e.g. ``trainer.max_iter`` or ``env.slip``); what
needs the env plug-in or a file (the method supported by the env, module targets importable,
maps and meshes loading) is checked by :func:`salnet.experiments.runner.check_config`.
Names are checked against the library at start-up (methods against
:data:`salnet.learning.LEARNERS` and the env's ``methods``, planners against
:data:`salnet.planning.PLANNERS`, policy sets against
:data:`salnet.model.likelihood.POLICY_SETS`), so a new planner or policy set needs no schema edit.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from salnet.checks import check_choice, check_l2, check_positive_int

__all__ = [
    "EvaluateConfig",
    "LoggerConfig",
    "MethodConfig",
    "PlannerConfig",
    "RunConfig",
    "TrainConfig",
    "TrainerConfig",
    "WeightsConfig",
    "check_device_name",
    "check_finite_fields",
    "check_subdir",
    "learn_settings",
    "planner_options",
    "register_configs",
    "walk_values",
]


#: fields of the ``method`` / ``trainer`` groups that are not learner keywords: the trainer's
#: name, the module specs a plug-in instantiates itself (:mod:`salnet.experiments.modules`) and
#: the loop planner's options (a :func:`salnet.learn` keyword, passed by each plug-in).
NOT_LEARN_SETTINGS: dict[str, tuple[str, ...]] = {
    "method": ("name", "reward_model", "edge_model", "loop_planner"),
    "trainer": ("name",),
}


def learn_settings(method: MethodConfig, trainer: TrainerConfig) -> dict[str, Any]:
    """The ``method`` and ``trainer`` groups as :func:`salnet.learn` keywords: ``method.name``
    as ``method``, then every other field under its own name except :data:`NOT_LEARN_SETTINGS`.

    One mapping for every plug-in, so no setting is dropped on the way to the learner;
    :meth:`salnet.learning.options.LearnOptions.from_mapping` accepts exactly these keys (a
    config field the learner does not know fails there, tested).
    """
    out: dict[str, Any] = {"method": method.name}
    for group, obj in (("method", method), ("trainer", trainer)):
        for f in dataclasses.fields(obj):
            if f.name not in NOT_LEARN_SETTINGS[group]:
                out[f.name] = getattr(obj, f.name)
    return out


def walk_values(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(dotted key, value)`` of every leaf of a config (dataclasses, mappings, lists;
    ``key[i]`` for list items)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from walk_values(getattr(obj, f.name), f"{prefix}{f.name}.")
    elif isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from walk_values(v, f"{prefix}{k}.")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from walk_values(v, f"{prefix[:-1]}[{i}].")
    else:
        yield prefix[:-1], obj


def check_finite_fields(obj: Any, prefix: str = "") -> None:
    """Every float in a config (nested ones included) must be finite.

    Raises:
        ValueError: ``<prefix><key>: expected a finite number, got nan``.
    """
    for key, value in walk_values(obj, prefix):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{key}: expected a finite number, got {value!r}")


def check_subdir(key: str, value: str) -> str:
    """A folder name inside the run folder: relative, without ``..``, NUL or empty parts.

    Raises:
        ValueError: naming ``key`` and the value.
    """
    parts = str(value).replace("\\", "/").split("/")
    if (
        not value
        or "\0" in str(value)
        or str(value).startswith(("/", "~"))
        or any(p in ("", ".", "..") for p in parts)
    ):
        raise ValueError(
            f"{key}: expected a folder name inside the run folder (e.g. 'tensorboard'), "
            f"got {value!r}"
        )
    return str(value)


@dataclass
class MethodConfig:
    """The learner (``method`` group; keys are keywords of :func:`salnet.learning.learn`).

    Attributes:
        name: ``sal``, ``maxent``, ``amn``, ``logreg`` (paper Table 1) or ``mce_irl``
            (``method=`` of :func:`salnet.learn`).
        l2: strength of the isotropic Gaussian prior.
        policy_set: likelihood normaliser (:data:`salnet.model.likelihood.POLICY_SETS`;
            ``one_state`` is the paper's); unused by ``mce_irl``.
        reward_model: a reward ``nn.Module`` by Hydra-style ``_target_`` (an import path) and
            its constructor arguments, e.g. ``method.reward_model._target_=
            salnet.model.nets.MLPReward +method.reward_model.hidden=[32]``; ``_target_: null``
            keeps the learner's linear model (:mod:`salnet.experiments.modules`).
        edge_model: the same for the edge model (``sal`` / ``amn``).
        restarts: seeded restarts of a module not affine in its parameters (the best fit is
            kept; :func:`salnet.learning.learn`).
        loop_planner: :class:`~salnet.planning.MAPPlanner` options of the planned policy sets'
            loop planner (``policy_set=one_state+planned`` / ``planned`` only), e.g.
            ``+method.loop_planner.ascent=batched '+method.loop_planner.starts=[init]'`` (the
            warm-started fast loop; ``loop_planner`` of :func:`salnet.learn`). Empty: the
            default ``MAPPlanner()``.
    """

    name: str = "sal"
    l2: float = 1e-2
    policy_set: str = "one_state"
    reward_model: dict[str, Any] = field(default_factory=lambda: {"_target_": None})
    edge_model: dict[str, Any] = field(default_factory=lambda: {"_target_": None})
    restarts: int = 1
    loop_planner: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from salnet.learning import LEARNERS
        from salnet.learning.options import LEARN_POLICY_SETS, PLANNED_POLICY_SETS

        check_finite_fields(self, "method.")
        check_choice("method.name", self.name, LEARNERS)
        check_l2(self.l2, "method.l2")
        check_choice("method.policy_set", self.policy_set, LEARN_POLICY_SETS)
        check_positive_int("method.restarts", self.restarts)
        if self.loop_planner:
            if self.policy_set not in PLANNED_POLICY_SETS:
                raise ValueError(
                    f"method.loop_planner: {dict(self.loop_planner)} is used by "
                    f"method.policy_set={' / '.join(PLANNED_POLICY_SETS)} only, got "
                    f"method.policy_set={self.policy_set}"
                )
            from salnet.planning import MAPPlanner

            try:
                MAPPlanner(**self.loop_planner)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"method.loop_planner: {exc}") from None


@dataclass
class PlannerConfig:
    """Test-time planner (``planner`` group): ``make_planner(name, discount=discount, **options)``.

    Attributes:
        name: a key of :data:`salnet.planning.PLANNERS` (``alpha_expansion``: the paper's), or
            ``default``: the env's own (:attr:`ExperimentEnv.default_planner`: Algorithm 2 for
            the gridworld and grasp experiments, :data:`salnet.planning.DEFAULT_PLANNER` for
            ``env=gym``).
        discount: planning ``gamma``; ``None`` (default): the env's
            (:attr:`ExperimentEnv.planning_discount`: 1 for the paper's experiments, the test
            MDP's own for ``env=gym``, as in the API).
        options: further keyword arguments of the planner class (e.g. ``backend``,
            ``max_cycles``); their defaults are the class's.
    """

    name: str = "default"
    discount: float | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # the name and options are the planner constructor's to check (make_planner), at start-up
        check_finite_fields(self, "planner.")


@dataclass
class TrainerConfig:
    """L-BFGS settings (``trainer`` group; keywords of :func:`salnet.learning.learn`).

    Attributes:
        name: ``lbfgs``.
        max_iter, tol_grad, tol_change: stopping rules of :func:`salnet.learning.fit`.
        check_separable: run the separability LP before fitting (seconds for SAL).
        progress: tqdm progress bars.
    """

    name: str = "lbfgs"
    max_iter: int = 200
    tol_grad: float = 1e-7
    tol_change: float = 1e-12
    check_separable: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        from salnet.learning.options import OptimizerOptions

        check_finite_fields(self, "trainer.")
        check_choice("trainer.name", self.name, ("lbfgs",))
        try:
            OptimizerOptions(
                max_iter=self.max_iter, tol_grad=self.tol_grad, tol_change=self.tol_change
            )
        except ValueError as exc:
            raise ValueError(f"trainer.{exc}") from None


@dataclass
class LoggerConfig:
    """Logging (``logger`` group).

    Attributes:
        name: ``tensorboard`` or ``none``.
        subdir: TensorBoard folder inside the run directory.
    """

    name: str = "tensorboard"
    subdir: str = "tensorboard"

    def __post_init__(self) -> None:
        check_choice("logger.name", self.name, ("tensorboard", "none"))
        check_subdir("logger.subdir", self.subdir)


@dataclass
class WeightsConfig:
    """Weights given directly to ``evaluate.py`` instead of a checkpoint (``weights`` group).

    Attributes:
        method: label of the curve only (``edge`` decides whether there is a structure term).
        reward: ``theta``, one entry per reward feature (gridworld: goal, bad), e.g. the paper's
            SAL ``[1.2, -18.0]``; ``None``: unused.
        edge: ``lambda``, e.g. ``[0.28]``; empty: no structure term.
    """

    method: str = "weights"
    reward: list[float] | None = None
    edge: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_finite_fields(self, "weights.")


@dataclass
class RunConfig:
    """Fields shared by both entry points.

    Attributes:
        env: the env plug-in's config (``env=<name>``), typed by the plug-in's dataclass.
        seed: seeds the sampled policy set and the evaluation (common random numbers).
        threads: BLAS / OpenMP threads of torch, numpy and scipy (threadpoolctl). The tabular
            problems here are small and threads fighting for busy cores cost far more than they
            give; a fixed count also keeps the numbers identical across launchers.
        overwrite: reuse a run directory that already holds outputs (they are removed first);
            otherwise such a directory is refused.
        resume: in a re-run sweep, skip a job whose directory holds a finished manifest with
            the same config hash (other jobs run again).
        tags: free labels, stored in the manifest.
        device: where ``train.py`` learns: ``cpu`` (default) or ``cuda`` / ``cuda:N`` (the
            MDP, its features, the reward / edge modules and the likelihood move there through
            the library's device support, :meth:`salnet.model.StructuredMDP.to`; the learned
            model comes back to the CPU for the checkpoint and the evaluation, whose planners
            are CPU code). Checked at start-up: CUDA must be available and the env must learn
            on it (:attr:`salnet.experiments.registry.ExperimentEnv.devices`). Recorded in the
            run's config and ``metrics.json``.
    """

    env: Any = None
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0
    threads: int = 1
    overwrite: bool = False
    resume: bool = False
    tags: list[str] = field(default_factory=list)
    device: str = "cpu"

    def __post_init__(self) -> None:
        # (the env's fields: its config's own __post_init__, or check_config for a plug-in
        # config without one)
        check_finite_fields({k: v for k, v in vars(self).items() if k != "env"})
        check_positive_int("threads", self.threads)
        check_positive_int("seed", self.seed, minimum=0)
        check_device_name("device", self.device)


def check_device_name(name: str, value: Any) -> str:
    """``value`` if it names a device the runs know: ``cpu``, ``cuda`` or ``cuda:N``.

    Raises:
        ValueError: naming ``name`` and the value, otherwise.
    """
    if not isinstance(value, str) or not re.fullmatch(r"cpu|cuda(:[0-9]+)?", value):
        raise ValueError(f"{name}: expected 'cpu', 'cuda' or 'cuda:N', got {value!r}")
    return value


@dataclass
class TrainConfig(RunConfig):
    """Schema of ``conf/train.yaml``.

    Attributes:
        evaluate_after: run the env's evaluation in the training run directory (sweeps).
        label: the model's name in that evaluation's records (default: ``method.name``); tells
            runs of one method with different planners / policy sets apart in
            ``salnet.experiments.compare`` (``experiment=fig2_structure``).
    """

    method: MethodConfig = field(default_factory=MethodConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    evaluate_after: bool = False
    label: str | None = None


@dataclass
class EvaluateConfig(RunConfig):
    """Schema of ``conf/evaluate.yaml``.

    Attributes:
        checkpoint: one ``checkpoint.pt`` of ``train.py``.
        checkpoints: several (one per method) evaluated on the same draws.
        weights: weights instead of a checkpoint (envs with linear features).
        progress: progress bars.
        allow_env_mismatch: evaluate a checkpoint on a task other than its own (the env's
            ``task_keys``, e.g. another Gymnasium map) instead of refusing; the differences are
            logged and listed in ``evaluation.json``.

    Without checkpoint and weights the env decides (the grasp env retrains its
    ``env.eval.methods``; the gridworld refuses).
    """

    checkpoint: str | None = None
    checkpoints: list[str] = field(default_factory=list)
    weights: WeightsConfig = field(default_factory=WeightsConfig)
    progress: bool = True
    allow_env_mismatch: bool = False


def planner_options() -> dict[str, dict[str, Any]]:
    """Planner name -> its keyword options with their defaults (``discount`` aside), read from
    the classes of :data:`salnet.planning.PLANNERS`: the schema of each ``planner`` option
    (scalars, and tuples of scalars as lists, e.g. ``robust``'s candidate grids)."""
    import inspect

    from salnet.planning import PLANNERS

    out = {}
    for name, cls in PLANNERS.items():
        params = inspect.signature(cls).parameters.values()
        out[name] = {
            p.name: list(p.default) if isinstance(p.default, tuple) else p.default
            for p in params
            if p.name != "discount"
            and p.default is not inspect.Parameter.empty
            and (
                isinstance(p.default, (bool, int, float, str, type(None)))
                or (
                    isinstance(p.default, tuple)
                    and all(isinstance(x, (bool, int, float, str)) for x in p.default)
                )
            )
        }
    return out


def register_configs() -> None:
    """Imports the env plug-ins (:func:`~salnet.experiments.registry.load_plugins`) and stores
    :class:`TrainConfig` / :class:`EvaluateConfig` as ``train_schema`` / ``evaluate_schema`` in
    Hydra's ``ConfigStore`` (the first entry of each defaults list).

    Imports Hydra lazily: only the entry scripts and tests call this.
    """
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from salnet.experiments.registry import load_plugins
    from salnet.experiments.runs import run_id

    load_plugins()
    if not OmegaConf.has_resolver("salnet_id"):  # ${salnet_id:} in the run directories
        OmegaConf.register_new_resolver("salnet_id", run_id, use_cache=True)
    cs = ConfigStore.instance()
    cs.store(group="planner", name="default_schema", node=PlannerConfig(name="default"))
    for name, options in planner_options().items():  # planner/<name>_schema, from the library
        cs.store(
            group="planner", name=f"{name}_schema", node=PlannerConfig(name=name, options=options)
        )
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="evaluate_schema", node=EvaluateConfig)
