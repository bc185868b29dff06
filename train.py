"""Train a reward (and edge) model on the gridworld of sec. 4.1 or, with ``env=grasp``, on the
training object of the grasping experiment of sec. 4.2 (Boularias et al. 2012).

Thin Hydra wrapper around :func:`train`: ``conf/train.yaml`` is validated against
:class:`salnet.experiments.schema.TrainConfig`, then :func:`train` builds the objects, calls the
library and writes, under Hydra's run directory,

* ``checkpoint.pt`` (:func:`salnet.experiments.save_checkpoint`), ``metrics.json``;
* ``tensorboard/`` (``train/objective``, ``train/grad_norm``, ``train/theta_k``,
  ``train/lambda_k``, ``train/seconds``, the config as text, hyperparameters and a policy-arrows
  figure over the training map);
* with ``evaluate_after=true`` the outputs of ``evaluate.py`` (``results.json``, ...).

With ``env=grasp`` (methods ``sal``, ``maxent``, ``amn``, ``logreg``): ``checkpoint.pt``
(:func:`salnet.experiments.grasp.save_grasp_checkpoint`), ``metrics.json``, the Table 2 picture
``q0_<method>_train_<family>.png`` (training points coloured by the learned t = 0 Q-value) and
TensorBoard ``train/objective``, ``train/grad_norm``, ``train/iterations``, ``train/seconds``,
``train/q0``; ``evaluate_after=true`` then runs Fig. 4 on this one model.

Examples:
    python train.py method=maxent trainer.max_iter=50
    python train.py env=grasp method=amn
    python train.py -m experiment=fig2 hydra/launcher=joblib
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from evaluate import make_writer, run_evaluation
from salnet.experiments.checkpoint import save_checkpoint
from salnet.experiments.grasp import (
    evaluate_grasp,
    log_image,
    save_grasp_checkpoint,
    table2_picture,
    train_grasp,
    training_scene,
)
from salnet.experiments.gridworld import train_gridworld, training_policy
from salnet.experiments.schema import TrainConfig, register_configs

logger = logging.getLogger(__name__)

register_configs()


def train(cfg: TrainConfig, output_dir: str | Path) -> dict[str, Any]:
    """Trains, logs and saves one model into ``output_dir``; returns the metrics."""
    if cfg.env.name not in ("gridworld", "grasp"):
        raise ValueError(f"env.name: expected 'gridworld' or 'grasp', got {cfg.env.name!r}")
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    writer = make_writer(cfg.logger, out)
    config = asdict(cfg)
    if writer is not None:
        writer.add_text("config", "```\n" + OmegaConf.to_yaml(config) + "\n```")
    env, m, t = cfg.env, cfg.method, cfg.trainer
    try:
        if env.name == "grasp":
            return train_grasp_run(cfg, out, writer=writer, config=config)
        model, metrics = train_gridworld(
            map_name=env.train_map, method=m.name, l2=m.l2,
            fixed_goal_weight=m.fixed_goal_weight, policy_set=m.policy_set,
            learning_discount=env.learning_discount, horizon=env.learning_horizon,
            mu0_scale=env.mu0_scale, start=env.learning_start, slip=env.slip,
            expert_discount=env.expert_discount, true_weights=env.true_weights,
            max_iter=t.max_iter, tol_grad=t.tol_grad, tol_change=t.tol_change,
            check_separable=t.check_separable, seed=cfg.seed, writer=writer,
            progress=t.progress,
        )
        p = cfg.planner
        layout, policy, expert, agreement = training_policy(
            model, map_name=env.train_map, planner=p.name, planner_options=p.options,
            plan_horizon=p.horizon, plan_discount=p.discount, slip=env.slip,
            expert_discount=env.expert_discount, true_weights=env.true_weights,
        )
        metrics["train_expert_agreement"] = agreement
        save_checkpoint(out / "checkpoint.pt", model, config=config)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        if writer is not None:
            from salnet.envs.gridworld import policy_arrows_figure

            fig = policy_arrows_figure(
                layout, policy, title=f"{m.name} on {env.train_map} (agreement {agreement:.2f})"
            )
            writer.add_figure("train/policy", fig)
            writer.add_figure("train/expert", policy_arrows_figure(layout, expert, title="expert"))
            hparams = {"method": m.name, "l2": m.l2, "policy_set": m.policy_set,
                       "fixed_goal_weight": str(m.fixed_goal_weight),
                       "learning_discount": env.learning_discount, "seed": cfg.seed}
            writer.add_hparams(
                hparams,
                {"hparam/objective": metrics["objective"] or 0.0,
                 "hparam/train_expert_agreement": agreement},
                run_name=".",
            )
        logger.info("metrics: %s", metrics)
        if cfg.evaluate_after:
            records = run_evaluation(
                model, method=m.name, env=cfg.env, planner=cfg.planner, eval_cfg=cfg.eval,
                seed=cfg.seed, output_dir=out, writer=writer, progress=t.progress,
            )
            metrics["eval_mean"] = {f"{r['map']}@{r['noise']:g}": r["mean"] for r in records}
            (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    finally:
        if writer is not None:
            writer.close()
    return metrics


def train_grasp_run(cfg: TrainConfig, out: Path, *, writer=None,
                    config: dict[str, Any] | None = None) -> dict[str, Any]:
    """``env=grasp``: trains ``cfg.method`` on the training object and writes its outputs.

    ``method.fixed_goal_weight`` / ``policy_set`` and ``planner`` do not apply (the grasp
    rewards are kernel models; planning is alpha-expansion over the horizon-3 MDP).
    """
    g, m, t = cfg.env.grasp, cfg.method, cfg.trainer
    if g is None:
        raise ValueError("env=grasp needs the env.grasp settings (conf/env/grasp.yaml)")
    scene, grasps = training_scene(train_family=g.train_family, train_seed=g.train_seed,
                                   n_points=g.n_points, n_orient=g.n_orient, n_demos=g.n_demos)
    gm, metrics = train_grasp(m.name, scene, grasps, l2=m.l2, k_points=g.k_points,
                              k_orient=g.k_orient, kernel_c=g.kernel_c,
                              roll_heuristic=g.roll_heuristic, max_iter=t.max_iter)
    metrics["demo_grasps"] = [list(x) for x in grasps]
    save_grasp_checkpoint(out / "checkpoint.pt", gm, config=config)
    picture = out / f"q0_{m.name}_train_{g.train_family}.png"
    ev = table2_picture(gm, scene, picture, f"{m.name} (training {g.train_family})")
    metrics["train_grasp"] = None if ev["roll"] is None else [ev["point"], ev["roll"]]
    metrics["train_grasp_success"] = ev["success"]
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if writer is not None:
        for key in ("objective", "grad_norm", "iterations"):
            if metrics[key] is not None:
                writer.add_scalar(f"train/{key}", metrics[key], 0)
        writer.add_scalar("train/seconds", metrics["train_seconds"], 0)
        log_image(writer, "train/q0", picture)
        writer.add_hparams(
            {"env": "grasp", "method": m.name, "l2": m.l2, "train_family": g.train_family,
             "train_seed": g.train_seed, "n_points": g.n_points},
            {"hparam/objective": metrics["objective"] or 0.0,
             "hparam/train_grasp_success": float(ev["success"])},
            run_name=".",
        )
    logger.info("metrics: %s", metrics)
    if cfg.evaluate_after:
        res = evaluate_grasp(
            {m.name: gm}, test_families=g.test_families, n_test_objects=g.n_test_objects,
            views_per_object=g.views_per_object, n_points=g.n_points, n_orient=g.n_orient,
            seed=cfg.seed, out_dir=out, writer=writer, progress=t.progress, plots=g.plots,
        )
        metrics["eval_success"] = {r["family"]: r["rate"] for r in res["summary"]}
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    typed: TrainConfig = OmegaConf.to_object(cfg)  # type: ignore[assignment]
    torch.set_num_threads(typed.threads)
    metrics = train(typed, HydraConfig.get().runtime.output_dir)
    return metrics.get("objective")


if __name__ == "__main__":
    main()
