"""The registry of experiment environments (plug-ins) behind ``train.py`` / ``evaluate.py``.

An environment plug-in is one class deriving from :class:`ExperimentEnv` plus its config
dataclass (``Config``, with the env's own evaluation settings under ``eval``), registered by
name with :func:`register_env`. The entry points compose ``env=<name>``, look the class up here
and call only the methods below, so they have no env-specific branch and a new environment
touches no core file:

* :meth:`ExperimentEnv.validate`: every setting checked at start-up (before any training);
* :meth:`ExperimentEnv.make_planner`: the planner of the ``planner`` group, built before training;
* :meth:`ExperimentEnv.train`: builds the training MDP and the demonstrations, learns;
* :meth:`ExperimentEnv.evaluate`: evaluates trained models with the planner, writes its files;
* :meth:`ExperimentEnv.save` / :meth:`ExperimentEnv.load`: the one checkpoint format
  (:mod:`salnet.experiments.checkpoint`).

Why a small registry and not Hydra ``_target_`` instantiation: the config schema of an env must
be in Hydra's ``ConfigStore`` *before* composition (so a typo in ``env.*`` fails at start-up),
which needs the plug-in's module imported anyway; a name -> class table is then the simplest
lookup, keeps library code free of Hydra, and lets a test register a toy env in two lines.

Where plug-ins come from (:func:`load_plugins`): the built-in modules in :data:`BUILTIN`, every
module named in the ``SALNET_PLUGINS`` environment variable (comma-separated) and every Python
entry point of the group ``salnet.envs``. Every entry script imports them all at start-up, so a
plug-in module must import its optional dependencies (gymnasium, seals, ...) inside its methods,
not at module level: registering then costs nothing and never fails where they are absent.
"""

from __future__ import annotations

import importlib
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, overload

from salnet.checks import check_choice
from salnet.learning import LEARNERS

if TYPE_CHECKING:
    from salnet.envs.noise import NoiseModel
    from salnet.experiments.schema import MethodConfig, PlannerConfig, TrainerConfig, WeightsConfig
    from salnet.planning.planners import Planner

__all__ = [
    "BUILTIN",
    "ENVS",
    "ExperimentEnv",
    "get_env",
    "load_plugins",
    "planner_protocol",
    "register_env",
]

#: modules of the environments shipped with salnet (imported by :func:`load_plugins`).
BUILTIN: tuple[str, ...] = (
    "salnet.experiments.gridworld",
    "salnet.experiments.grasp",
    "salnet.experiments.gym",
    "salnet.experiments.objectworld",
)

#: name -> plug-in class.
ENVS: dict[str, type[ExperimentEnv]] = {}


@dataclass
class EnvConfigBase:
    """Fields every env config has (its plug-in name)."""

    name: str = "???"


class ExperimentEnv(ABC):
    """Base class of an environment plug-in (see the module docstring).

    Class attributes:
        name: the ``env=<name>`` option.
        Config: the env's config dataclass (a ``name`` field and an ``eval`` sub-config).
        methods: the learners this env supports (default: every one of
            :data:`salnet.learning.LEARNERS`).
        trains_untrained_models: whether :meth:`untrained_models` trains (then it runs inside
            the run, after the start-up checks); otherwise it is called at start-up.
        default_planner: the planner of ``planner=default`` (the entry points' default): the
            paper's Algorithm 2 (``alpha_expansion``) here, so the reproduction protocols keep
            it; user environments (``env=gym``) default to the safe
            :data:`salnet.planning.DEFAULT_PLANNER` (``greedy``, by measurement).
        planning_discount: the planning ``gamma`` when ``planner.discount`` is ``null``
            (default 1.0: the paper's undiscounted plans); ``None``: the test MDP's own, as
            :func:`salnet.planning.make_planner` and :func:`salnet.planning.plan_with_model` do.
        task_keys: the ``Config`` fields that define the task a checkpoint's model is tied to
            (e.g. a Gymnasium id: the learned weights belong to its features).
            ``evaluate.py`` refuses a checkpoint trained with other values of these, naming
            each and the overrides that match it (``allow_env_mismatch=true`` evaluates it
            anyway); default none (models that transfer, e.g. the gridworld's to its test maps).
        method_hints: why a learner outside :attr:`methods` does not apply here, as
            ``{method: explanation}``; :meth:`check_method` adds it to its refusal.
        module_options: whether :meth:`train` takes ``method.reward_model`` /
            ``method.edge_model`` / ``method.restarts`` (:mod:`salnet.experiments.modules`);
            otherwise configuring them is refused at start-up.
        devices: the device types :meth:`train` can learn on (the run's ``device`` key; default
            ``("cpu",)``, another one is refused at start-up). The runner sets the instance's
            :attr:`device` (a plain string such as ``"cuda"``) before :meth:`train`.

    The constructor takes an instance of ``Config``; library code never sees a ``DictConfig``.
    :meth:`train` and :meth:`evaluate` are abstract (a plug-in without them cannot be built);
    every other hook has a default.
    """

    name: ClassVar[str] = ""
    Config: ClassVar[type] = EnvConfigBase
    methods: ClassVar[tuple[str, ...]] = tuple(LEARNERS)
    method_hints: ClassVar[dict[str, str]] = {}
    trains_untrained_models: ClassVar[bool] = False
    default_planner: ClassVar[str] = "alpha_expansion"
    planning_discount: ClassVar[float | None] = 1.0
    task_keys: ClassVar[tuple[str, ...]] = ()
    module_options: ClassVar[bool] = False
    devices: ClassVar[tuple[str, ...]] = ("cpu",)
    #: where :meth:`train` learns (the run's ``device``; set by the runner)
    device: str = "cpu"

    def __init__(self, config: Any) -> None:
        if not isinstance(config, self.Config):
            raise TypeError(
                f"{type(self).__name__}: expected a {self.Config.__name__}, got "
                f"{type(config).__name__}"
            )
        self.config = config

    # -- start-up ------------------------------------------------------------------------------
    def check_method(self, method: str) -> None:
        """Refuses a learner this env does not support (:attr:`methods`).

        Raises:
            ValueError: naming ``method.name``, the env and the supported methods.
        """
        if method in self.method_hints and method not in self.methods:
            raise ValueError(
                f"env={self.name}: method {method!r} is not supported; expected one of "
                f"{tuple(self.methods)}. {self.method_hints[method]}"
            )
        check_choice(f"method.name (env={self.name})", method, self.methods)

    def validate(self, *, method: str | None = None) -> None:
        """The start-up checks that need more than the config's values (which its dataclass
        checks itself, in ``__post_init__``): files exist, meshes load, ...; and ``method``
        (if given) through :meth:`check_method`. Runs before any learning starts.

        Raises:
            ValueError: naming the setting (``env.<key>`` / ``method.name``).
        """
        if method is not None:
            self.check_method(method)

    def planner_name(self, planner: PlannerConfig) -> str:
        """The planner ``planner.name`` stands for (``default``: :attr:`default_planner`)."""
        return self.default_planner if planner.name == "default" else planner.name

    def input_files(self) -> dict[str, Path]:
        """Files the run reads that no config value names (e.g. a mesh's sibling label file),
        as ``{description: path}``; their contents are part of the run's identity (a resumed
        run whose inputs changed is re-run). Config values naming files are found by the runner
        itself. Default: none."""
        return {}

    def make_planner(self, planner: PlannerConfig) -> Planner:
        """The planner of the ``planner`` group (:class:`~salnet.experiments.schema.PlannerConfig`),
        built with :func:`~salnet.planning.planners.make_planner` (bad options fail here);
        ``planner.name=default`` is :attr:`default_planner`, ``planner.discount=null`` is
        :attr:`planning_discount`."""
        from salnet.planning.planners import make_planner

        discount = self.planning_discount if planner.discount is None else planner.discount
        built = make_planner(self.planner_name(planner), discount=discount, **dict(planner.options))
        if getattr(built, "needs_noise_model", False) and self.noise_model() is None:
            raise ValueError(
                f"planner={built.name} chooses its plan-time settings on noised copies of the "
                f"training task and needs a noise model; env={self.name} declares none "
                "(ExperimentEnv.noise_model). Use its base planner "
                f"(planner={getattr(built, 'base', 'alpha_expansion')}) instead"
            )
        return built

    def noise_model(self) -> NoiseModel | None:
        """The test-time feature noise this env declares (a
        :class:`salnet.envs.noise.NoiseModel`), what ``planner=robust`` validates on; ``None``
        (default): none, and ``planner=robust`` is refused at start-up."""
        return None

    # -- work ----------------------------------------------------------------------------------
    @abstractmethod
    def train(
        self,
        *,
        method: MethodConfig,
        trainer: TrainerConfig,
        planner: Planner,
        seed: int,
        out_dir: Path,
        writer: Any = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Learns ``method`` (a :class:`~salnet.experiments.schema.MethodConfig`) with the
        ``trainer`` settings; returns ``(model, JSON-friendly metrics)``. May write extra files
        (figures) into ``out_dir``."""
        raise NotImplementedError

    def untrained_models(self, weights: WeightsConfig) -> dict[str, Any]:
        """Models for ``evaluate.py`` without a checkpoint (e.g. from ``weights.reward``).

        Raises:
            ValueError: if this env needs a checkpoint.
        """
        raise ValueError(f"env={self.name}: give checkpoint=PATH (a train.py checkpoint.pt)")

    @abstractmethod
    def evaluate(
        self,
        models: Mapping[str, Any],
        *,
        planner: Planner,
        seed: int,
        out_dir: Path,
        writer: Any = None,
        progress: bool = True,
    ) -> dict[str, Any]:
        """Evaluates every model with ``planner``, writes the result files into ``out_dir``
        (``results.json`` at least) and returns a JSON-friendly summary."""
        raise NotImplementedError

    # -- checkpoints ---------------------------------------------------------------------------
    def save(self, path: Path, model: Any, *, config: Mapping[str, Any] | None = None) -> Path:
        """Writes ``model`` in the one checkpoint format (default: a
        :class:`~salnet.learning.LearnedModel` without extras)."""
        from salnet.experiments.checkpoint import save_checkpoint

        return save_checkpoint(path, model, env=self.name, config=config)

    def load(self, path: str | Path) -> Any:
        """Reads a checkpoint written by :meth:`save` (ValueError naming the file otherwise)."""
        from salnet.experiments.checkpoint import load_checkpoint

        return load_checkpoint(path, env=self.name)

    @staticmethod
    def model_method(model: Any) -> str:
        """The method label of a model (its ``method`` attribute)."""
        return str(model.method)


EnvClass = type[ExperimentEnv]


@overload
def register_env(cls: EnvClass, *, store_config: bool = False) -> EnvClass: ...
@overload
def register_env(
    cls: None = None, *, store_config: bool = False
) -> Callable[[EnvClass], EnvClass]: ...
def register_env(
    cls: EnvClass | None = None, *, store_config: bool = False
) -> EnvClass | Callable[[EnvClass], EnvClass]:
    """Registers an :class:`ExperimentEnv` subclass under ``cls.name`` (usable as a decorator).

    Its ``Config`` is stored in Hydra's ``ConfigStore`` (when Hydra is installed) as
    ``env/<name>_schema``, the schema its ``conf/env/<name>.yaml`` extends
    (``defaults: [<name>_schema, _self_]``). With ``store_config=True`` it is also stored as the
    option ``env/<name>`` itself, for plug-ins without a yaml file (e.g. a test's toy env).

    Raises:
        TypeError / ValueError: for a non-plug-in class or a missing name.
    """

    def _register(c: type[ExperimentEnv]) -> type[ExperimentEnv]:
        if not (isinstance(c, type) and issubclass(c, ExperimentEnv)):
            raise TypeError(f"register_env: expected an ExperimentEnv subclass, got {c!r}")
        if not c.name:
            raise ValueError(f"register_env: {c.__name__}.name is empty")
        ENVS[c.name] = c
        try:
            from hydra.core.config_store import ConfigStore
        except ModuleNotFoundError:  # library use without Hydra
            return c
        cs = ConfigStore.instance()
        cs.store(group="env", name=f"{c.name}_schema", node=c.Config(name=c.name))
        if store_config:
            cs.store(group="env", name=c.name, node=c.Config(name=c.name))
        return c

    return _register if cls is None else _register(cls)


def load_plugins() -> None:
    """Imports :data:`BUILTIN`, the modules in ``$SALNET_PLUGINS`` and the ``salnet.envs`` entry
    points (each registers its env on import)."""
    names = [
        *BUILTIN,
        *(m.strip() for m in os.environ.get("SALNET_PLUGINS", "").split(",") if m.strip()),
    ]
    for name in names:
        importlib.import_module(name)
    from importlib.metadata import entry_points

    for ep in entry_points(group="salnet.envs"):
        ep.load()


def get_env(config: Any) -> ExperimentEnv:
    """The plug-in instance for an env config (looked up by ``config.name``).

    Raises:
        ValueError: for an unregistered name (listing the registered ones).
    """
    name = getattr(config, "name", None)
    if name not in ENVS:
        raise ValueError(
            f"env.name: expected one of {sorted(ENVS)} (registered env plug-ins), got {name!r}"
        )
    return ENVS[name](config)


def planner_protocol(planner: Any) -> dict[str, Any]:
    """``{"planner": name, "planner_options": {...}}`` of a planner object
    (:meth:`~salnet.planning.planners.Planner.settings`), a planner name, or ``None`` (the env's
    default), for the ``protocol`` of a results file: runs whose plans come from different
    planners are refused by ``compare`` unless it is told to compare planners."""
    if planner is None or isinstance(planner, str):
        return {"planner": planner or "default", "planner_options": {}}
    settings = getattr(planner, "settings", None)
    if callable(settings):
        s = settings()
        return {"planner": s.get("name"), "planner_options": dict(s.get("options") or {})}
    return {"planner": type(planner).__name__, "planner_options": {}}
