"""Grasp simulation geometry for section 4.2 of Boularias, Kroemer & Peters (2012).

Pipeline: procedural object with handles (:mod:`objects`) -> single-view noisy point
cloud by ray casting (:mod:`sensor`) -> per-point normals and scatter-matrix eigenvalues,
the R1 features (:mod:`features`) -> simplified Barrett hand collision bits, the R2
features (:mod:`hand`) -> ground-truth grasp success (:mod:`truth`), bundled by
:func:`make_scene` (:mod:`scene`); the three-step grasp MDP of Fig. 3 and the label MDP of the
classification baselines (:mod:`mdp`). Simulation only: nothing here learns or plans; training,
the Fig. 4 protocol and Table 2 live in :mod:`salnet.experiments.grasp`.

Units are metres and radians; all randomness comes from an explicit
``np.random.Generator``.
"""

from salnet.envs.grasp.features import eigen_features, estimate_normals, local_pca
from salnet.envs.grasp.hand import (
    HandGeometry,
    closing_direction,
    collision_bits,
    finger_trajectories,
    roll_angles,
)
from salnet.envs.grasp.heuristics import ROLL_RULES, roll_heuristic
from salnet.envs.grasp.mdp import (
    GraspMDP,
    LabelMDP,
    build_grasp_mdp,
    build_label_mdp,
    grasp_demonstrations,
    select_demo_grasps,
)
from salnet.envs.grasp.objects import FAMILIES, GraspObject, load_object, make_object
from salnet.envs.grasp.scene import GraspScene, make_scene
from salnet.envs.grasp.sensor import PointCloud, render_point_cloud, subsample
from salnet.envs.grasp.truth import grasp_success, nearest_handle

__all__ = [
    "FAMILIES",
    "ROLL_RULES",
    "GraspMDP",
    "GraspObject",
    "GraspScene",
    "HandGeometry",
    "LabelMDP",
    "PointCloud",
    "build_grasp_mdp",
    "build_label_mdp",
    "closing_direction",
    "collision_bits",
    "eigen_features",
    "estimate_normals",
    "finger_trajectories",
    "grasp_demonstrations",
    "grasp_success",
    "load_object",
    "local_pca",
    "make_object",
    "make_scene",
    "nearest_handle",
    "render_point_cloud",
    "roll_angles",
    "roll_heuristic",
    "select_demo_grasps",
    "subsample",
]
