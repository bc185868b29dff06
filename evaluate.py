"""Evaluate learned gridworld weights versus feature noise (Fig. 2(e, f) of Boularias et al.)
or, with ``env=grasp``, the grasping methods on novel objects (Fig. 4, Table 2).

Thin Hydra wrapper around :func:`evaluate`: ``conf/evaluate.yaml`` is validated against
:class:`salnet.experiments.schema.EvaluateConfig`; the model comes from ``checkpoint=PATH`` or
from ``weights.reward=[...] weights.edge=[...]`` (or ``weights=sal_paper``). Writes under Hydra's
run directory ``results.json``, ``results.csv``, ``noise_curve.png``, ``policy_<map>_<p>.png``
and TensorBoard scalars ``eval/<map>/mean``, ``eval/<map>/exact``, ``plan/seconds``.

With ``env=grasp`` no checkpoint is needed: the methods of ``env.grasp.eval_methods`` are
retrained on the training object (deterministic: same ``env.grasp`` settings, same models as
``train.py env=grasp``), or ``checkpoints=[a/checkpoint.pt,b/checkpoint.pt]`` of
``train.py env=grasp`` are loaded; then every model plans on the same test clouds (``seed``).
Writes ``results.json``, ``results.csv`` (success rate per method and family, Wilson 95 % CI),
``episodes.csv``, ``fig4.png``, ``q0_<method>_<family>.png`` and TensorBoard
``eval/grasp/success/<method>``, ``eval/grasp/<family>/success/<method>`` and the figures.

Examples:
    python evaluate.py checkpoint=outputs/train/<run>/checkpoint.pt eval.noise_levels=[0,0.5,1]
    python evaluate.py weights.reward=[1.2,-18.0] weights.edge=[0.28] weights.method=sal
    python evaluate.py -m experiment=fig2_paper_weights
    python evaluate.py env=grasp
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

from salnet.experiments.checkpoint import load_checkpoint
from salnet.experiments.compare import write_csv
from salnet.experiments.grasp import (
    check_grasp_options,
    evaluate_grasp,
    load_grasp_checkpoint,
    train_grasp,
    training_scene,
)
from salnet.experiments.gridworld import (
    evaluate_gridworld,
    model_from_weights,
    noise_curve_figure,
    snapshot_figure,
)
from salnet.experiments.schema import (
    EnvConfig,
    EvalConfig,
    EvaluateConfig,
    LoggerConfig,
    PlannerConfig,
    register_configs,
)
from salnet.learning import LearnedModel

logger = logging.getLogger(__name__)

register_configs()


def make_writer(cfg: LoggerConfig, output_dir: Path):
    """A SummaryWriter in ``output_dir / cfg.subdir`` (``None`` for ``logger=none``)."""
    if cfg.name == "none":
        return None
    if cfg.name != "tensorboard":
        raise ValueError(f"logger.name: expected 'tensorboard' or 'none', got {cfg.name!r}")
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(Path(output_dir) / cfg.subdir))


def run_evaluation(
    model: LearnedModel,
    *,
    method: str,
    env: EnvConfig,
    planner: PlannerConfig,
    eval_cfg: EvalConfig,
    seed: int,
    output_dir: Path,
    writer=None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Evaluates ``model`` and writes results.json / results.csv / PNGs into ``output_dir``."""
    e = eval_cfg
    res = evaluate_gridworld(
        model, maps=e.maps, noise_levels=e.noise_levels, noise_draws=e.noise_draws,
        amplitude=e.noise.amplitude, mode=e.noise.mode, pool=e.noise.pool,
        planner=planner.name, planner_options=planner.options, plan_horizon=planner.horizon,
        plan_discount=planner.discount, num_trials=e.num_trials, trial_length=e.trial_length,
        start=e.start, slip=env.slip, true_weights=env.true_weights,
        figure_noise_levels=e.figure_noise_levels, method=method, seed=seed, writer=writer,
        progress=progress,
    )
    out = Path(output_dir)
    payload = {
        "method": method,
        "weights": model.summary(),
        "stderr_note": "stderr: pooled SE over all trials; stderr_draws: SE over noise draws",
        "records": res.records,
    }
    (out / "results.json").write_text(json.dumps(payload, indent=2))
    write_csv(out / "results.csv", res.records)
    curve = noise_curve_figure(res.records, title=method)
    curve.savefig(out / "noise_curve.png", dpi=120)
    if writer is not None:
        writer.add_figure("eval/noise_curve", curve)
    for snap in res.snapshots:
        fig = snapshot_figure(snap, method=method)
        fig.savefig(out / f"policy_{snap.map}_{round(100 * snap.noise)}.png", dpi=100)
        if writer is not None:
            writer.add_figure(f"eval/{snap.map}/policy", fig, round(100 * snap.noise))
    return res.records


def run_grasp_evaluation(cfg: EvaluateConfig, output_dir: Path, writer=None) -> dict[str, Any]:
    """``env=grasp``: loads ``cfg.checkpoints`` or retrains ``env.grasp.eval_methods``, then
    runs the Fig. 4 protocol into ``output_dir``; returns the results dict."""
    g = cfg.env.grasp
    if g is None:
        raise ValueError("env=grasp needs the env.grasp settings (conf/env/grasp.yaml)")
    if cfg.weights.reward is not None:
        raise ValueError("env=grasp: weights.reward is a gridworld option; give checkpoints=[...] "
                         "or nothing (retrain env.grasp.eval_methods)")
    paths = [*cfg.checkpoints, *([cfg.checkpoint] if cfg.checkpoint else [])]
    scene, grasps = training_scene(train_family=g.train_family, train_seed=g.train_seed,
                                   n_points=g.n_points, n_orient=g.n_orient, n_demos=g.n_demos)
    models = {}
    if paths:
        for path in paths:
            gm = load_grasp_checkpoint(path)
            if gm.method in models:
                raise ValueError(f"checkpoints: two checkpoints of method {gm.method!r}")
            models[gm.method] = gm
    else:
        if not g.eval_methods:
            raise ValueError("env.grasp.eval_methods: expected at least one method")
        for name in g.eval_methods:
            check_grasp_options(method=name, k_orient=g.k_orient, roll_heuristic=g.roll_heuristic)
        for name in dict.fromkeys(g.eval_methods):
            models[name], _ = train_grasp(
                name, scene, grasps, l2=g.eval_l2, k_points=g.k_points, k_orient=g.k_orient,
                kernel_c=g.kernel_c, roll_heuristic=g.roll_heuristic, max_iter=g.eval_max_iter)
            if writer is not None:
                writer.add_scalar(f"eval/grasp/train_seconds/{name}", models[name].train_seconds, 0)
    return evaluate_grasp(
        models, test_families=g.test_families, n_test_objects=g.n_test_objects,
        views_per_object=g.views_per_object, n_points=g.n_points, n_orient=g.n_orient,
        seed=cfg.seed, out_dir=output_dir, train_scene=scene if g.plots else None,
        train_family=g.train_family, writer=writer, progress=cfg.progress, plots=g.plots,
    )


def evaluate(cfg: EvaluateConfig, output_dir: str | Path) -> list[dict[str, Any]]:
    """Loads the model (checkpoint or weights), evaluates it, writes the results.

    Returns the gridworld records, or for ``env=grasp`` the Fig. 4 summary rows.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.env.name == "grasp":
        writer = make_writer(cfg.logger, out)
        try:
            if writer is not None:
                writer.add_text("config", "```\n" + OmegaConf.to_yaml(asdict(cfg)) + "\n```")
            return run_grasp_evaluation(cfg, out, writer)["summary"]
        finally:
            if writer is not None:
                writer.close()
    if cfg.env.name != "gridworld":
        raise ValueError(f"env.name: expected 'gridworld' or 'grasp', got {cfg.env.name!r}")
    if cfg.checkpoints:
        raise ValueError("checkpoints=[...] is an env=grasp option; the gridworld takes "
                         "checkpoint=PATH")
    w = cfg.weights
    if w.reward is not None:
        if cfg.checkpoint is not None:
            raise ValueError("give either checkpoint=... or weights.reward=[...], not both")
        model, method = model_from_weights(w.reward, w.edge, method=w.method), w.method
    elif cfg.checkpoint is not None:
        model = load_checkpoint(cfg.checkpoint)
        method = model.method
    else:
        raise ValueError("give checkpoint=PATH or weights.reward=[...] (e.g. weights=sal_paper)")
    writer = make_writer(cfg.logger, out)
    try:
        if writer is not None:
            writer.add_text("config", "```\n" + OmegaConf.to_yaml(asdict(cfg)) + "\n```")
        return run_evaluation(
            model, method=method, env=cfg.env, planner=cfg.planner, eval_cfg=cfg.eval,
            seed=cfg.seed, output_dir=out, writer=writer, progress=cfg.progress,
        )
    finally:
        if writer is not None:
            writer.close()


def to_evaluate_config(cfg: DictConfig) -> EvaluateConfig:
    """Converts the composed config; ``checkpoint`` may stay ``???`` when weights are given
    or for ``env=grasp``."""
    if OmegaConf.is_missing(cfg, "checkpoint"):
        if cfg.weights.reward is None and cfg.env.name != "grasp":
            raise ValueError(
                "evaluate.py needs checkpoint=PATH (a train.py checkpoint.pt) or weights "
                "(weights=sal_paper, or weights.reward=[1.2,-18.0] weights.edge=[0.28])"
            )
        cfg.checkpoint = None
    return OmegaConf.to_object(cfg)  # type: ignore[return-value]


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    typed = to_evaluate_config(cfg)
    torch.set_num_threads(typed.threads)
    evaluate(typed, HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    main()
