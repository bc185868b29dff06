"""The training task of the grasping experiment (section 4.2), built once: the training
object's scene (its cloud, features and ground truth) and the demonstrated grasps.

Boularias, Kroemer & Peters (2012), section 4.2: "We used one object for training and provided
six trajectories leading to a successful grasp from its handle." The MDPs each method learns on
(:func:`~salnet.envs.grasp.build_grasp_mdp`, :func:`~salnet.envs.grasp.build_label_mdp`) are
built from this scene by :mod:`salnet.experiments.grasp.train`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from salnet.envs.grasp.mdp import select_demo_grasps
from salnet.envs.grasp.scene import GraspScene, make_scene

__all__ = ["GraspTask", "build_task", "training_scene"]


def training_scene(
    *, train_family: str, train_seed: int, n_points: int, n_orient: int, n_demos: int
) -> tuple[GraspScene, list[tuple[int, int]]]:
    """The training object's scene and ``n_demos`` demonstrated (point, roll) grasps.

    One generator seeded with ``train_seed`` draws the object, its view and then the grasps, in
    the order of :func:`~salnet.experiments.grasp.run_grasp_experiment`.
    """
    rng = np.random.default_rng(train_seed)
    scene = make_scene(train_family, rng, n_points=n_points, n_orient=n_orient)
    return scene, select_demo_grasps(scene, n_demos, rng)


@dataclass(frozen=True)
class GraspTask:
    """The training scene and its demonstrated grasps (what every method trains on).

    Attributes:
        scene: the training object's scene (with ground truth).
        grasps: the demonstrated successful (point, roll) grasps.
        family: the training object's family (file names of the Table 2 pictures).
    """

    scene: GraspScene
    grasps: list[tuple[int, int]]
    family: str


def build_task(
    *, train_family: str, train_seed: int, n_points: int, n_orient: int, n_demos: int
) -> GraspTask:
    """:func:`training_scene` as a :class:`GraspTask` (the same draws)."""
    scene, grasps = training_scene(
        train_family=train_family,
        train_seed=train_seed,
        n_points=n_points,
        n_orient=n_orient,
        n_demos=n_demos,
    )
    return GraspTask(scene, grasps, train_family)
