"""The Objectworld plug-in (``env=objectworld``): nonlinear rewards, EVD on unseen worlds.

Levine, Popovic & Koltun (2011) section 5 (see :mod:`salnet.envs.objectworld`). Training learns
from the optimal expert on every state of one or more seeded worlds (``env.train_seeds``; their
log-likelihoods add), optionally choosing restarts by the held-out likelihood of another world
(``env.validation_seed``); evaluation reports the expected value difference (EVD, under the true
reward, of the policy optimal for the learned reward) on the training worlds and on the unseen
``env.eval.transfer_seeds`` worlds. Reward modules come from the config::

    python train.py env=objectworld method.reward_model._target_=salnet.model.nets.MLPReward \\
        +method.reward_model.hidden=[32] method.restarts=4 evaluate_after=true
"""

from __future__ import annotations

import logging
import statistics
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast

from salnet.api import learn
from salnet.checks import check_choice, check_discount, check_positive_int
from salnet.envs import objectworld as ow
from salnet.experiments.modules import method_modules
from salnet.experiments.registry import ExperimentEnv, register_env
from salnet.experiments.runs import write_json
from salnet.experiments.schema import check_finite_fields
from salnet.learning import Demonstration
from salnet.model.mdp import StructuredMDP

if TYPE_CHECKING:
    from salnet.experiments.schema import MethodConfig, TrainerConfig
    from salnet.learning import LearnedModel
    from salnet.planning.planners import Planner

logger = logging.getLogger(__name__)

__all__ = ["ObjectworldConfig", "ObjectworldEnv", "ObjectworldEvalConfig"]


@dataclass
class ObjectworldEvalConfig:
    """Evaluation (``env.eval``).

    Attributes:
        transfer_seeds: seeds of the unseen worlds the learned reward is transferred to.
    """

    transfer_seeds: list[int] = field(default_factory=lambda: [900, 901, 902])

    def __post_init__(self) -> None:
        for s in self.transfer_seeds:
            check_positive_int("env seed", s, minimum=0)


@dataclass
class ObjectworldConfig:
    """The worlds (``env``; :func:`salnet.envs.objectworld.make_world`).

    Attributes:
        size, num_colours, num_objects, wind: the generator's settings (N x N grid).
        discount: gamma of the MDP (Levine et al.: 0.9).
        features: ``discrete`` (2 C N binary) or ``continuous`` (2 C distances).
        train_seeds: one world per seed, learned from jointly.
        validation_seed: a held-out world whose likelihood chooses the restarts (``None``: the
            lowest training objective).
    """

    name: str = "objectworld"
    size: int = 16
    num_colours: int = 2
    num_objects: int = 15
    wind: float = 0.3
    discount: float = 0.9
    features: str = "discrete"
    train_seeds: list[int] = field(default_factory=lambda: [0])
    validation_seed: int | None = 500
    eval: ObjectworldEvalConfig = field(default_factory=ObjectworldEvalConfig)

    def __post_init__(self) -> None:
        """Checks every value.

        Raises:
            ValueError: naming the first bad setting (``env.<key>``).
        """
        check_finite_fields(self, "env.")
        check_positive_int("env.size", self.size, minimum=2)
        check_positive_int("env.num_colours", self.num_colours, minimum=2)
        check_positive_int("env.num_objects", self.num_objects)
        if self.num_objects > self.size * self.size:
            raise ValueError(
                f"env.num_objects: {self.num_objects} exceeds the {self.size**2} cells"
            )
        if not 0.0 <= self.wind <= 1.0:
            raise ValueError(f"env.wind: expected a probability in [0, 1], got {self.wind!r}")
        check_discount("env.discount", self.discount)
        check_choice("env.features", self.features, ("discrete", "continuous"))
        if not self.train_seeds:
            raise ValueError("env.train_seeds: expected at least one seed, got []")
        for s in self.train_seeds:
            check_positive_int("env seed", s, minimum=0)


@register_env
class ObjectworldEnv(ExperimentEnv):
    """Objectworld: learn on seeded worlds, EVD on them and on unseen ones."""

    name = "objectworld"
    Config = ObjectworldConfig
    module_options = True
    config: ObjectworldConfig

    def world(self, seed: int) -> tuple[ow.ObjectWorld, StructuredMDP, Demonstration]:
        """``(world, mdp, expert demonstration)`` of one seed."""
        c = self.config
        w = ow.make_world(c.size, c.num_colours, c.num_objects, c.wind, seed=int(seed))
        features = cast(Literal["discrete", "continuous"], c.features)  # checked by the config
        mdp = ow.make_mdp(w, features=features, discount=c.discount)
        return w, mdp, Demonstration.full(mdp, ow.expert_policy(w, mdp))

    def train(
        self,
        *,
        method: MethodConfig,
        trainer: TrainerConfig,
        planner: Planner,
        seed: int,
        out_dir: Path,
        writer: Any = None,
    ) -> tuple[LearnedModel, dict[str, Any]]:
        c = self.config
        tasks = [self.world(s) for s in c.train_seeds]
        held = self.world(c.validation_seed) if c.validation_seed is not None else None
        mdp = tasks[0][1]
        modules = method_modules(
            method,
            reward_context={"in_features": mdp.num_features},
            edge_context={"in_features": mdp.num_edge_features},
        )
        extra: dict[str, Any] = (
            {}
            if method.name == "mce_irl"
            else {
                "policy_set": method.policy_set,
                "check_separable": trainer.check_separable,
                "loop_planner": method.loop_planner or None,
            }
        )
        model = learn(
            [(m, d) for _, m, d in tasks],
            method=method.name,
            l2=method.l2,
            validation=None if held is None else (held[1], held[2]),
            seed=seed,
            max_iter=trainer.max_iter,
            tol_grad=trainer.tol_grad,
            tol_change=trainer.tol_change,
            writer=writer,
            progress=trainer.progress,
            **modules,
            **extra,
        )
        summary = model.summary()
        metrics = {
            "method": method.name,
            "objective": summary.get("objective"),
            "iterations": summary.get("iterations"),
            "reward_weights": summary.get("reward_weights"),
            "train_evd": statistics.fmean(
                ow.expected_value_difference(w, m, model.reward_of(m).detach()) for w, m, _ in tasks
            ),
        }
        if model.selection is not None:
            metrics["selection"] = {k: v for k, v in model.selection.items() if k != "candidates"}
        return model, metrics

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
        c = self.config
        train = [self.world(s) for s in c.train_seeds]
        transfer = [self.world(s) for s in c.eval.transfer_seeds]
        records = {}
        for label, model in models.items():
            rec: dict[str, Any] = {
                "train_evd": [
                    ow.expected_value_difference(w, m, model.reward_of(m).detach())
                    for w, m, _ in train
                ],
                "transfer_evd": [
                    ow.expected_value_difference(w, m, model.reward_of(m).detach())
                    for w, m, _ in transfer
                ],
            }
            rec["transfer_evd_mean"] = (
                statistics.fmean(rec["transfer_evd"]) if rec["transfer_evd"] else None
            )
            records[label] = rec
            logger.info("objectworld %s: %s", label, rec)
        write_json(Path(out_dir) / "results.json", {"records": records})
        return {f"{label}/transfer_evd": r["transfer_evd_mean"] for label, r in records.items()} | {
            f"{label}/train_evd": statistics.fmean(r["train_evd"]) for label, r in records.items()
        }

    def untrained_models(self, weights: Any) -> dict[str, Any]:
        raise ValueError("env=objectworld: give checkpoint=PATH (a train.py checkpoint.pt)")
