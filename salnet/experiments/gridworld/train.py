"""Training of the gridworld experiment (paper sec. 4.1): the expert of the training map is
demonstrated on every state and a learner (SAL, MaxEnt, AMN, logistic regression: Table 1; or
MCE IRL) fits ``theta`` (and ``lambda``) by L-BFGS on the one-state-deviation neighbourhood.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salnet.api import learn
from salnet.checks import check_choice
from salnet.envs import gridworld as gw
from salnet.experiments.gridworld.task import GridworldTask
from salnet.learning import LEARNERS, Demonstration, LearnedModel
from salnet.learning.modules import learner_modules
from salnet.model.kernels import LinearEdgeWeights, LinearReward

logger = logging.getLogger(__name__)

__all__ = ["model_from_weights", "train_gridworld", "train_on_task"]


def model_from_weights(
    reward: Sequence[float], edge: Sequence[float] = (), *, method: str = "weights"
) -> LearnedModel:
    """A linear :class:`LearnedModel` with given ``theta`` (K,) and ``lambda`` (L,).

    An empty ``edge`` means no structure term (MaxEnt-like planning).

    Raises:
        ValueError: for an empty or non-finite ``reward`` or a non-finite ``edge``.
    """
    theta = torch.as_tensor(np.asarray(reward, dtype=np.float64))
    lam = torch.as_tensor(np.asarray(edge, dtype=np.float64))
    if theta.dim() != 1 or len(theta) == 0 or not bool(torch.isfinite(theta).all()):
        raise ValueError(f"reward weights: expected a non-empty finite vector, got {list(reward)}")
    if lam.dim() != 1 or not bool(torch.isfinite(lam).all()):
        raise ValueError(f"edge weights: expected a finite vector, got {list(edge)}")
    edge_model = LinearEdgeWeights(len(lam), init=lam) if len(lam) else None
    return LearnedModel(LinearReward(len(theta), init=theta), edge_model, method)


def train_gridworld(
    *,
    train_map: str | Path = "train",
    method: str = "sal",
    l2: float = 1e-2,
    fixed_goal_weight: float | None = 1.0,
    policy_set: str = "one_state",
    learning_discount: float = 0.95,
    learning_horizon: int | None = None,
    mu0_scale: str | float = "states",
    learning_start: str = "uniform",
    slip: float = 0.05,
    expert_discount: float = 0.95,
    true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    check_separable: bool = True,
    seed: int = 0,
    writer: Any = None,
    progress: bool = True,
    reward_model: Any = None,
    edge_model: Any = None,
    restarts: int = 1,
) -> tuple[LearnedModel, dict[str, Any]]:
    """Learns reward (and edge) weights from the expert of one gridworld map (paper sec. 4.1).

    Args:
        train_map: a shipped map name or an ASCII map path (paper: Fig. 2(a), ``"train"``).
        method: ``sal``, ``maxent``, ``amn``, ``logreg`` (Table 1) or ``mce_irl``.
        l2: prior strength.
        fixed_goal_weight: pins ``theta_1`` (goal) to this value; ``None`` learns it.
        policy_set: likelihood normaliser (``one_state``: the paper's); ``mce_irl`` has none and
            refuses any other value.
        learning_discount: ``gamma`` of the training MDP (paper: 0.95).
        learning_horizon: ``None`` (discounted) or a finite learning horizon.
        mu0_scale: ``"states"`` (``mu0 = 1`` per start state, the paper's) or a total mass.
        learning_start: training start states, ``"uniform"`` or ``"free"``.
        slip, expert_discount, true_weights: dynamics and expert (paper: 0.05, 0.95, (1, -20)).
        max_iter, tol_grad, tol_change: L-BFGS stopping rules.
        check_separable: run the separability LP (not for ``mce_irl``).
        seed: seeds the ``sampled`` policy set.
        writer: optional SummaryWriter, ``train/*`` tags are written by the learner.
        progress: tqdm progress bar.
        reward_model, edge_model: an ``nn.Module`` or a config entry ``{"_target_": path,
            **args}`` (built with ``in_features``, ``width`` = the map's width and
            ``num_actions`` = 4 offered to the constructor; :mod:`salnet.experiments.modules`);
            a reward module needs ``fixed_goal_weight=None``.
        restarts: seeded restarts of a module not affine in its parameters.

    Returns:
        ``(model, metrics)``; ``metrics`` is JSON-friendly: method, map, reward_weights,
        edge_weights, objective, iterations, grad_norm, train_seconds (the optimiser's),
        wall_seconds (the learner's call), converged, stop_reason, separable.

    Raises:
        ValueError: for an unknown method or invalid learner settings.
    """
    check_choice("method", method, LEARNERS)
    task = GridworldTask.build(
        train_map=train_map,
        slip=slip,
        expert_discount=expert_discount,
        true_weights=true_weights,
        learning_discount=learning_discount,
        learning_horizon=learning_horizon,
        mu0_scale=mu0_scale,
        learning_start=learning_start,
    )
    return train_on_task(
        task,
        method=method,
        l2=l2,
        fixed_goal_weight=fixed_goal_weight,
        policy_set=policy_set,
        max_iter=max_iter,
        tol_grad=tol_grad,
        tol_change=tol_change,
        check_separable=check_separable,
        seed=seed,
        writer=writer,
        progress=progress,
        reward_model=reward_model,
        edge_model=edge_model,
        restarts=restarts,
    )


def train_on_task(
    task: GridworldTask,
    *,
    method: str = "sal",
    l2: float = 1e-2,
    fixed_goal_weight: float | None = 1.0,
    policy_set: str = "one_state",
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    check_separable: bool = True,
    seed: int = 0,
    writer: Any = None,
    progress: bool = True,
    reward_model: Any = None,
    edge_model: Any = None,
    restarts: int = 1,
    device: str | torch.device = "cpu",
    loop_planner: Mapping[str, Any] | None = None,
) -> tuple[LearnedModel, dict[str, Any]]:
    """:func:`train_gridworld` on an already built :class:`GridworldTask` (the plug-in builds
    its task once per run); the other keywords are :func:`train_gridworld`'s (the learner
    checks ``method``; ``loop_planner``: MAPPlanner options of a planned policy set's loop
    planner, :func:`salnet.learn`). ``device``: where to learn (the training MDP and the
    demonstration are moved there, ``learn`` and the modules follow the MDP); the model is
    returned on the CPU."""
    device = torch.device(device)
    mdp = task.mdp if device.type == "cpu" else task.mdp.to(device)
    demo = task.demonstration() if device.type == "cpu" else Demonstration.full(mdp, task.expert)
    fixed = None if fixed_goal_weight is None else {0: float(fixed_goal_weight)}
    modules = learner_modules(
        reward_model,
        edge_model,
        restarts,
        reward_context={
            "in_features": mdp.num_features,
            "width": task.layout.width,
            "num_actions": mdp.num_actions,
        },
        edge_context={"in_features": mdp.num_edge_features},
    )
    if "reward_model" in modules and fixed is not None:
        raise ValueError(
            f"env.fixed_goal_weight={fixed_goal_weight!r} pins the goal weight of the linear "
            "reward; a reward module has none: set env.fixed_goal_weight=null"
        )
    start_time = time.perf_counter()
    model = learn(
        mdp,
        demo,
        method=method,
        l2=l2,
        fixed_reward=fixed,
        **modules,
        policy_set=policy_set,
        loop_planner=loop_planner,
        seed=seed,
        check_separable=check_separable,
        max_iter=max_iter,
        tol_grad=tol_grad,
        tol_change=tol_change,
        writer=writer,
        progress=progress,
    )
    wall = time.perf_counter() - start_time
    if device.type != "cpu":  # the checkpoint, the plans and the evaluation are on the CPU
        model = model.to("cpu")
        if isinstance(model.learning_start, torch.Tensor):
            model.learning_start = model.learning_start.cpu()
    metrics = training_metrics(model, method=method, train_map=task.train_map, wall=wall)
    logger.info("trained %s on %s: %s", method, task.layout.name, metrics)
    return model, metrics


def training_metrics(
    model: LearnedModel, *, method: str, train_map: str, wall: float
) -> dict[str, Any]:
    """The JSON-friendly metrics of one fit (see :func:`train_gridworld`)."""
    summary = model.summary()
    metrics: dict[str, Any] = {
        "method": method,
        "map": str(train_map),
        **{
            k: summary.get(k)
            for k in (
                "reward_weights",
                "edge_weights",
                "objective",
                "iterations",
                "grad_norm",
                "train_seconds",
            )
        },
        "wall_seconds": wall,
        "converged": summary.get("converged"),
        "stop_reason": summary.get("stop_reason"),
        "separable": summary.get("separable"),
    }
    if model.selection is not None:
        metrics["selection"] = {k: v for k, v in model.selection.items() if k != "candidates"}
    return metrics
