"""Training of the four Fig. 4 methods on the grasp task (section 4.2, Table 1 rows).

* ``sal``: R1 (quadratic kernel on the eigenvalue columns, gated at t = 1) + R2 (Hamming kernel
  on the collision bits, gated at the close pairs) + a constant-feature edge weight, learned on
  the :class:`~salnet.envs.grasp.mdp.GraspMDP` from the demonstrated trajectories (one-state
  policy set).
* ``maxent``: the same without the structure term (lambda = 0).
* ``amn`` / ``logreg``: trained as the classifiers the paper describes ("For AMN and Logistic
  Regression, only the reward R1 at time-step 1 is learned") on the
  :class:`~salnet.envs.grasp.mdp.LabelMDP`, from the full labelling of the training cloud.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from salnet.api import learn
from salnet.envs.grasp.mdp import (
    BITS,
    EIG,
    GATE1,
    GATE2,
    build_grasp_mdp,
    build_label_mdp,
    grasp_demonstrations,
)
from salnet.envs.grasp.scene import GraspScene
from salnet.experiments.grasp.config import SEQUENTIAL_METHODS, check_grasp_options
from salnet.learning import Demonstration, LearnedModel
from salnet.learning.modules import learner_modules
from salnet.model.kernels import FeatureBlockReward, KernelReward, unique_rows
from salnet.model.mdp import StructuredMDP
from salnet.model.nets import BlockMLPReward

logger = logging.getLogger(__name__)

__all__ = [
    "GRASP_REWARDS",
    "GraspModel",
    "stage_blocks",
    "stage_mlp_reward",
    "stage_reward_model",
    "train_grasp",
    "train_grasp_method",
]

#: reward models of the grasp learners: the paper's stage kernels, or an MLP per stage on the
#: same feature columns and gates
GRASP_REWARDS = ("kernel", "mlp")


def stage_blocks(*, r2: bool = True) -> list[list[Any]]:
    """The ``(cols, gate)`` stage blocks of the grasp features as plain lists: the eig columns
    gated at t = 1 [+ the collision bits gated at t = 2] (``r2=False``: the label MDP of
    ``amn`` / ``logreg``, whose reward is R1 only)."""
    blocks: list[list[Any]] = [[list(EIG), GATE1], [list(BITS), GATE2]]
    return blocks[: 2 if r2 else 1]


def stage_mlp_reward(*, r2: bool = True, hidden: int = 16, seed: int = 0) -> BlockMLPReward:
    """The MLP counterpart of :func:`stage_reward_model`: an MLP on the eig columns gated at
    t = 1 [+ an MLP on the collision bits gated at t = 2], the same features and stage
    structure as the kernel rewards (:class:`~salnet.model.nets.BlockMLPReward`)."""
    return BlockMLPReward(
        [(cols, gate) for cols, gate in stage_blocks(r2=r2)], hidden=hidden, seed=seed
    )


def stage_reward_model(
    mdp: StructuredMDP, demos: Sequence[Demonstration], *, r2: bool = True, c: float = 1.0
) -> FeatureBlockReward:
    """R1 (quadratic kernel on the eig columns, gate1) [+ R2 (Hamming on the bits, gate2)].

    Kernel supports are the representer points of each stage: the distinct eig (bits) rows of
    the demonstrated pairs whose gate1 (gate2) is on.

    Raises:
        ValueError: if no demonstrated pair has a gate on (nothing to build a support from).
    """
    pairs = torch.cat([mdp.pair_index(d.states, d.policy[d.states]) for d in demos])
    x = mdp.features[pairs]
    parts: list[tuple[Any, list[int], int | None]] = []
    for cols, gate, kernel, params in (
        (EIG, GATE1, "quadratic", {"c": c}),
        (BITS, GATE2, "hamming", None),
    )[: 2 if r2 else 1]:
        rows = x[x[:, gate] > 0][:, cols]
        if len(rows) == 0:
            raise ValueError(f"stage_reward_model: no demonstrated pair has gate column {gate} on")
        parts.append((KernelReward(unique_rows(rows), kernel, params), cols, gate))
    return FeatureBlockReward(parts)


@dataclass
class GraspModel:
    """A learned grasp model: the method, the learned reward/edges and the feature transform."""

    method: str
    model: LearnedModel
    eig_transform: tuple[np.ndarray, np.ndarray]
    train_seconds: float
    k_points: int = 6
    roll_heuristic: str = "fewest_collisions"
    k_orient: int = 2


def train_grasp_method(
    method: str,
    scene: GraspScene,
    grasps: list[tuple[int, int]],
    *,
    l2: float | Sequence[float] = 1e-2,
    k_points: int = 6,
    kernel_c: float = 1.0,
    roll_heuristic: str = "fewest_collisions",
    max_iter: int = 200,
    k_orient: int = 2,
    policy_set: str = "one_state",
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    check_separable: bool = True,
    progress: bool = False,
    restarts: int = 1,
    writer: Any = None,
    reward: str = "kernel",
    mlp_hidden: int = 16,
    mlp_seed: int = 0,
    reward_model: nn.Module | Mapping[str, Any] | None = None,
    edge_model: nn.Module | Mapping[str, Any] | None = None,
    validation: Sequence[tuple[GraspScene, list[tuple[int, int]]]] | None = None,
) -> GraspModel:
    """Trains one method on the training scene (see the module docstring).

    Args:
        method: one of :data:`GRASP_METHODS`.
        scene: the training object's scene (needs ground truth for ``amn`` / ``logreg``).
        grasps: the demonstrated (point, roll) grasps (``sal`` / ``maxent``).
        l2: prior strength of :func:`salnet.learn`, or a list of candidates chosen by
            held-out likelihood (needs ``validation``).
        k_points: kNN of the structure graph.
        k_orient: angular kNN over rolls (paper: 2).
        kernel_c: offset of the quadratic kernel.
        roll_heuristic: roll choice of the classifiers at test time.
        max_iter: L-BFGS iterations.
        policy_set: policy set of ``sal`` / ``maxent`` (:func:`salnet.learn`; e.g.
            ``"one_state+planned"``, the planner-in-the-loop neighbourhood of issue 9).
        tol_grad, tol_change: L-BFGS stopping rules (:func:`salnet.learn`).
        check_separable: run the exact separability LP and warn when the expert is separable
            (the grasp kernels' experts usually are: the prior ``l2`` then sets the scale).
        progress: tqdm progress bar of the fit.
        restarts: fits from seeded re-initialisations (the grasp kernels are affine: one fit).
        writer: optional SummaryWriter: the per-iteration ``train/*`` curves and weights of
            :func:`salnet.learn`, as every env logs them.
        reward: ``"kernel"`` (the paper's R1 / R2 kernels, :func:`stage_reward_model`) or
            ``"mlp"`` (:func:`stage_mlp_reward`: one MLP per stage on the same columns, trained
            by autograd; non-concave, so ``restarts`` matter).
        mlp_hidden, mlp_seed: hidden width and initialisation seed of the ``"mlp"`` reward.
        reward_model, edge_model: an ``nn.Module`` or a config entry ``{"_target_": path,
            **args}`` (``method.reward_model`` / ``method.edge_model`` of ``train.py``), built
            once the MDP exists with ``in_features`` (K; K_e for the edge model) and ``blocks``
            (:func:`stage_blocks`) offered to the constructor
            (:func:`salnet.experiments.modules.learner_modules`). A reward module replaces
            ``reward``'s model.
        validation: held-out training objects, ``(scene, grasps)`` each (e.g. another mug of
            :func:`~salnet.experiments.grasp.training_scene` with its own demonstrated grasps;
            ``amn`` / ``logreg``: its full labelling, so the scene needs ground truth). Their
            MDPs are built like the training one, with the *training* feature transform; the
            ``l2`` candidates and ``restarts`` are chosen by their log-likelihood (Eq. 3 over
            the same policy set, :func:`salnet.learn`'s ``validation``), reported in
            ``model.selection``.

    Raises:
        ValueError: unknown method or heuristic, missing ground truth, bad grasps.
    """
    check_grasp_options(method=method, k_orient=k_orient, roll_heuristic=roll_heuristic)
    if reward not in GRASP_REWARDS:
        raise ValueError(f"reward: expected one of {GRASP_REWARDS}, got {reward!r}")
    eig = np.asarray(scene.eigenvalues, dtype=np.float64)
    transform = (eig.mean(0), np.maximum(eig.std(0), 1e-9))
    fit: dict[str, Any] = {
        "max_iter": max_iter,
        "tol_grad": tol_grad,
        "tol_change": tol_change,
        "check_separable": check_separable,
        "progress": progress,
        "writer": writer,
    }
    held = list(validation or [])
    start = time.perf_counter()
    if method in SEQUENTIAL_METHODS:
        g = build_grasp_mdp(scene, k_points=k_points, k_orient=k_orient, eig_transform=transform)
        demos = grasp_demonstrations(g, grasps)
        if held:
            fit["validation"] = []
            for v_scene, v_grasps in held:
                v = build_grasp_mdp(
                    v_scene, k_points=k_points, k_orient=k_orient, eig_transform=transform
                )
                fit["validation"].append((v.mdp, grasp_demonstrations(v, v_grasps)))
        modules = _modules(g.mdp, reward_model, edge_model, restarts, r2=True)
        if "reward_model" not in modules:
            modules["reward_model"] = (
                stage_reward_model(g.mdp, demos, c=kernel_c)
                if reward == "kernel"
                else stage_mlp_reward(hidden=mlp_hidden, seed=mlp_seed)
            )
        model = learn(
            g.mdp,
            demos,
            method=method,
            l2=l2,
            policy_set=policy_set,
            **modules,
            **fit,
        )
    else:
        if scene.success is None:
            raise ValueError(f"{method}: the training scene needs ground truth (success table)")
        lab = build_label_mdp(scene, k_points=k_points, eig_transform=transform)
        labels = np.asarray(scene.success).any(1).astype(np.int64)  # 1 = grasp
        demo = Demonstration.full(lab.mdp, np.asarray(labels))
        if held:
            fit["validation"] = [_label_pair(v_scene, k_points, transform) for v_scene, _ in held]
        modules = _modules(lab.mdp, reward_model, edge_model, restarts, r2=False)
        if "reward_model" not in modules:
            modules["reward_model"] = (
                stage_reward_model(lab.mdp, [demo], r2=False, c=kernel_c)
                if reward == "kernel"
                else stage_mlp_reward(r2=False, hidden=mlp_hidden, seed=mlp_seed)
            )
        model = learn(
            lab.mdp,
            demo,
            method=method,
            l2=l2,
            policy_set=policy_set,
            **modules,
            **fit,
        )
    seconds = time.perf_counter() - start
    logger.info("%s trained in %.2f s: %s", method, seconds, model.summary())
    return GraspModel(method, model, transform, seconds, k_points, roll_heuristic, k_orient)


def _label_pair(
    scene: GraspScene, k_points: int, transform: tuple[np.ndarray, np.ndarray]
) -> tuple[StructuredMDP, Demonstration]:
    """A held-out object's label MDP and its full labelling (``amn`` / ``logreg``)."""
    if scene.success is None:
        raise ValueError("validation: a held-out scene of amn / logreg needs ground truth")
    lab = build_label_mdp(scene, k_points=k_points, eig_transform=transform)
    labels = np.asarray(np.asarray(scene.success).any(1), dtype=np.int64)  # 1 = grasp
    return lab.mdp, Demonstration.full(lab.mdp, labels)


def _modules(
    mdp: StructuredMDP,
    reward_model: nn.Module | Mapping[str, Any] | None,
    edge_model: nn.Module | Mapping[str, Any] | None,
    restarts: int,
    *,
    r2: bool,
) -> dict[str, Any]:
    """``learn`` keywords (``restarts`` and the given modules) of :func:`train_grasp_method`."""
    return learner_modules(
        reward_model,
        edge_model,
        restarts,
        reward_context={"in_features": mdp.num_features, "blocks": stage_blocks(r2=r2)},
        edge_context={"in_features": mdp.num_edge_features},
    )


def train_grasp(
    method: str, scene: GraspScene, grasps: list[tuple[int, int]], **options: Any
) -> tuple[GraspModel, dict[str, Any]]:
    """:func:`train_grasp_method` (same arguments) plus JSON-friendly metrics: ``method``,
    ``iterations``, ``objective``, ``grad_norm``, ``train_seconds``, ``converged``,
    ``stop_reason``, ``n_points``, ``n_demos``."""
    gm = train_grasp_method(method, scene, grasps, **options)
    s = gm.model.summary()
    metrics = {
        "method": method,
        "iterations": s.get("iterations"),
        "objective": s.get("objective"),
        "grad_norm": s.get("grad_norm"),
        "train_seconds": gm.train_seconds,
        "converged": s.get("converged"),
        "stop_reason": s.get("stop_reason"),
        "n_points": scene.n_points,
        "n_demos": len(grasps),
    }
    if gm.model.selection is not None:
        metrics["selection"] = {k: v for k, v in gm.model.selection.items() if k != "candidates"}
    return gm, metrics
