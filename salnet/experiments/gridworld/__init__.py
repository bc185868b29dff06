"""The gridworld experiment of Boularias, Kroemer & Peters (2012), section 4.1 and Fig. 2, and
its ``env=gridworld`` plug-in (:class:`GridworldEnv`, config :class:`GridworldConfig` with the
Fig. 2 protocol :class:`GridworldEvalConfig` under ``env.eval``).

Package plan (the same in every env plug-in package):

* :mod:`~salnet.experiments.gridworld.config`: the config dataclasses, which check themselves;
* :mod:`~salnet.experiments.gridworld.task`: the task of a run, built once (map, training MDP,
  expert: :class:`GridworldTask`);
* :mod:`~salnet.experiments.gridworld.train`: learning on the task (:func:`train_gridworld`);
* :mod:`~salnet.experiments.gridworld.protocol`: noise draws, scoring and the Fig. 2 evaluation
  (:func:`evaluate_gridworld`);
* :mod:`~salnet.experiments.gridworld.report`: figures (pyplot-free) and result files;
* this module: the plug-in (:class:`GridworldEnv`) and the public names of all of them.

Protocol (every choice the paper leaves open is a keyword argument):

1. **Train** (:func:`train_gridworld`): the expert is the value-iteration optimal policy of the
   training map (Fig. 2(a)) under ``R = phi1 - 20 phi2``; the whole policy is demonstrated and a
   learner (SAL, MaxEnt, AMN, logistic regression: Table 1; or MCE IRL) fits ``theta`` (and
   ``lambda``) by L-BFGS on the one-state-deviation neighbourhood.
2. **Evaluate** (:func:`evaluate_gridworld`): on each test map, for each noise level ``p``, draw
   ``noise_draws`` noisy ``phi2`` maps (:func:`~salnet.envs.gridworld.add_noise`), plan with
   Algorithm 2 (alpha-expansion for SAL) on the learned reward over the *noisy* features, and
   score the plan with the *noise-free* true reward: Monte Carlo trials of length 50 with
   ``gamma = 1`` (:func:`~salnet.evaluation.rollout.simulate`) and the exact expectation
   (:func:`~salnet.evaluation.rollout.exact_expected_return`). One draw is public:
   :func:`noise_draw` builds it, :func:`score_on_draw` scores a model on it (what the
   benchmarks reuse to score several models on the same draws).

Statistics of one (map, level) record, with ``D`` draws of ``n = num_trials // D`` trials:

* ``mean``: the mean over all ``D n`` trials (= the mean of the per-draw means);
* ``stderr``: the standard error of that pooled mean, ``std(all returns) / sqrt(D n)``. It
  includes the between-draw spread in the pooled variance, but treats trials as independent;
* ``stderr_draws``: ``std(per-draw means) / sqrt(D)``, the standard error over noise draws, the
  honest one for "expected return under the noise distribution" (``nan`` for ``D = 1``);
* ``exact`` / ``exact_stderr_draws``: the same for the exact expectations (no Monte Carlo error,
  so ``exact_stderr_draws`` is the pure between-draw standard error).

Common random numbers: the noise map of draw ``d`` at level ``p`` of map ``m`` comes from
``np.random.default_rng([seed, crc32(m), round(1e6 p), d])`` and the trials from a
``torch.Generator`` seeded from the same key, so two methods evaluated with the same seed see
identical noise maps, start states and transition uniforms.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from salnet.envs.noise import GridworldNoise
from salnet.experiments.curves import error_bar, noise_curve_figure
from salnet.experiments.gridworld.config import (
    MAX_MU0_SCALE,
    GridworldConfig,
    GridworldEvalConfig,
)
from salnet.experiments.gridworld.protocol import (
    DrawScore,
    GridworldEvaluation,
    NoiseDraw,
    PolicySnapshot,
    check_gridworld_eval,
    draw_record,
    evaluate_gridworld,
    noise_draw,
    plan_with_model,
    score_on_draw,
    task_policy,
    training_policy,
)
from salnet.experiments.gridworld.report import (
    snapshot_figure,
    write_evaluation,
    write_snapshots,
    write_training_figures,
)
from salnet.experiments.gridworld.task import GridworldTask, check_map, resolve_map
from salnet.experiments.gridworld.train import model_from_weights, train_gridworld, train_on_task
from salnet.experiments.registry import ExperimentEnv, planner_protocol, register_env
from salnet.experiments.schema import learn_settings
from salnet.learning import LearnedModel
from salnet.model.mdp import StructuredMDP

if TYPE_CHECKING:
    from salnet.experiments.schema import MethodConfig, TrainerConfig, WeightsConfig
    from salnet.planning.planners import Planner

__all__ = [
    "MAX_MU0_SCALE",
    "DrawScore",
    "GridworldConfig",
    "GridworldEnv",
    "GridworldEvalConfig",
    "GridworldEvaluation",
    "GridworldTask",
    "NoiseDraw",
    "PolicySnapshot",
    "check_gridworld_eval",
    "check_map",
    "draw_record",
    "error_bar",
    "evaluate_gridworld",
    "model_from_weights",
    "noise_curve_figure",
    "noise_draw",
    "plan_with_model",
    "resolve_map",
    "score_on_draw",
    "snapshot_figure",
    "task_policy",
    "train_gridworld",
    "train_on_task",
    "training_policy",
]


class GridworldEnv(ExperimentEnv):
    """The gridworld plug-in: learns from the expert of ``train_map``, evaluates Fig. 2.

    The task (map, training MDP, expert) is built once per plug-in instance (:attr:`task`) and
    shared by training, the training-map policy and ``planner=robust``'s fit.
    """

    name = "gridworld"
    Config = GridworldConfig
    num_features = GridworldConfig.num_features
    module_options = True
    devices = ("cpu", "cuda")
    config: GridworldConfig

    @cached_property
    def task(self) -> GridworldTask:
        """The run's task, built on first use (:meth:`GridworldTask.from_config`)."""
        return GridworldTask.from_config(self.config)

    def noise_model(self) -> GridworldNoise:
        """The Fig. 2 noise of ``env.eval`` (amplitude, mode, pool) at ``env.eval.robust_levels``:
        what ``planner=robust`` validates on."""
        return self.config.eval.noise_model()

    def train_mdp(self) -> StructuredMDP:
        """The clean training MDP as :func:`train_gridworld` builds it (:attr:`task`)."""
        return self.task.mdp

    def fitted_planner(
        self, planner: Planner, model: LearnedModel, *, seed: int, writer: Any = None
    ) -> Planner:
        """``planner`` itself, or for ``planner=robust`` a copy for ``model``: the choice stored
        with it (``model.robust_record``, from ``checkpoint.pt``) when it was fitted with these
        settings, else fitted on noised copies of the training map (a differing stored choice
        is re-fitted with a warning; :meth:`RobustPlanner.for_model`). Cached per model: train
        and evaluate fit once."""
        if not getattr(planner, "needs_noise_model", False):
            return planner
        key = (id(model), id(planner), int(seed))
        fitted_planners: dict[tuple[int, int, int], tuple[LearnedModel, Planner]]
        fitted_planners = self.__dict__.setdefault("_fitted", {})
        if key not in fitted_planners:
            fitted = planner.for_model(  # type: ignore[attr-defined]
                model,
                self.train_mdp(),
                self.noise_model(),
                seed=seed,
                horizon=self.config.eval.plan_horizon,
                stored=getattr(model, "robust_record", None),
            )
            # the model is kept so that its id stays unique
            fitted_planners[key] = (model, fitted)
            if writer is not None:
                _write_robust(writer, fitted.record())
        return fitted_planners[key][1]

    def validate(self, *, method: str | None = None) -> None:
        """The checks that need files: the training and test maps load (every other setting
        is checked by :class:`GridworldConfig` itself; ``method`` by the runner, with
        :meth:`check_method`)."""
        del method
        check_map("env.train_map", self.config.train_map)
        for m in self.config.eval.maps:
            check_map("env.eval.maps", m)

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
        model, metrics = train_on_task(
            self.task,
            **learn_settings(method, trainer),
            fixed_goal_weight=c.fixed_goal_weight,
            seed=seed,
            writer=writer,
            reward_model=dict(method.reward_model),
            edge_model=dict(method.edge_model),
            loop_planner=dict(method.loop_planner) or None,
            device=self.device,
        )
        planner = self.fitted_planner(planner, model, seed=seed, writer=writer)
        if getattr(planner, "needs_noise_model", False):  # stored in checkpoint.pt
            metrics["robust"] = model.robust_record = planner.record()  # type: ignore[attr-defined]
        policy, agreement = task_policy(model, self.task, planner, c.eval.plan_horizon)
        metrics["train_expert_agreement"] = agreement
        if writer is not None:
            write_training_figures(
                writer,
                self.task.layout,
                policy,
                self.task.expert,
                title=f"{method.name} on {c.train_map} (agreement {agreement:.2f})",
            )
            writer.add_hparams(
                {
                    "method": method.name,
                    "l2": method.l2,
                    "policy_set": method.policy_set,
                    "fixed_goal_weight": str(c.fixed_goal_weight),
                    "learning_discount": c.learning_discount,
                    "seed": seed,
                },
                {
                    "hparam/objective": metrics["objective"] or 0.0,
                    "hparam/train_expert_agreement": agreement,
                },
                run_name=".",
            )
        return model, metrics

    def untrained_models(self, weights: WeightsConfig) -> dict[str, Any]:
        if weights.reward is None:
            raise ValueError(
                "env=gridworld: give checkpoint=PATH (a train.py checkpoint.pt) or "
                "weights (weights=sal_paper, or weights.reward=[1.2,-18.0] "
                "weights.edge=[0.28])"
            )
        if len(weights.reward) != self.num_features:
            raise ValueError(
                f"weights.reward: needs {self.num_features} entries (goal, bad), "
                f"got {len(weights.reward)}: {list(weights.reward)}"
            )
        if len(weights.edge) > 1:
            raise ValueError(
                f"weights.edge: needs 0 or 1 entries (one constant edge feature), "
                f"got {len(weights.edge)}: {list(weights.edge)}"
            )
        return {
            weights.method: model_from_weights(weights.reward, weights.edge, method=weights.method)
        }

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
        out = Path(out_dir)
        settings = asdict(self.config.eval)
        robust_levels = settings.pop("robust_levels")
        records: list[dict[str, Any]] = []
        summaries: dict[str, Any] = {}
        robust: dict[str, Any] = {}
        for label, model in models.items():
            model_planner = self.fitted_planner(planner, model, seed=seed, writer=writer)
            if model_planner is not planner:
                robust[label] = model_planner.record()  # type: ignore[attr-defined]
            res = evaluate_gridworld(
                model,
                **settings,
                planner=model_planner,
                slip=self.config.slip,
                true_weights=self.config.true_weights,
                method=label,
                seed=seed,
                writer=writer,
                progress=progress,
            )
            records += res.records
            summaries[label] = model.summary()
            write_snapshots(out, res.snapshots, label=label, several=len(models) > 1, writer=writer)
        only = next(iter(models)) if len(models) == 1 else None
        payload: dict[str, Any] = {
            "method": only if only is not None else sorted(models),
            "weights": summaries[only] if only is not None else summaries,
            "stderr_note": "stderr: pooled SE over all trials; stderr_draws: SE over noise draws",
            # what compare checks before it puts runs side by side (same draws, same rules)
            "protocol": {
                **settings,
                "slip": self.config.slip,
                "true_weights": list(self.config.true_weights),
                "seed": seed,
                "planner_discount": getattr(planner, "discount", None),
                **_protocol_of(planner, robust_levels if robust else None),
            },
            "records": records,
        }
        if robust:  # planner=robust: its choice and validation table per model
            payload["robust"] = robust if only is None else robust[only]
        write_evaluation(out, payload, title=only, writer=writer)
        summary: dict[str, Any] = {
            "eval_mean": {f"{r['method']}/{r['map']}@{r['noise']:g}": r["mean"] for r in records}
        }
        if robust:
            summary["robust_choice"] = {k: v["choice"] for k, v in robust.items()}
        return summary


def _write_robust(writer: Any, record: Mapping[str, Any]) -> None:
    """``planner=robust``'s validation figure and choice into a SummaryWriter."""
    from salnet.planning.robust import validation_figure

    writer.add_figure("plan/robust_validation", validation_figure(record))
    writer.add_scalar("plan/robust_edge_scale", record["choice"]["edge_scale"])
    writer.add_scalar("plan/robust_temperature", record["choice"]["temperature"])


def _protocol_of(planner: Any, robust_levels: Sequence[float] | None) -> dict[str, Any]:
    """:func:`planner_protocol`, with ``planner=robust``'s validation levels among its options
    (a planner key: ``compare --compare-planners`` puts such rows beside the others)."""
    out = planner_protocol(planner)
    if robust_levels is not None:
        out["planner_options"] = {**out["planner_options"], "robust_levels": list(robust_levels)}
    return out


register_env(GridworldEnv)
