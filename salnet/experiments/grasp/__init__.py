"""The grasping experiment of section 4.2 (Table 2, Fig. 4): training, the Fig. 4 protocol, the
figures and the ``env=grasp`` plug-in of ``train.py`` / ``evaluate.py``.

The simulation (objects, sensor, features, hand, ground truth, the grasp and label MDPs, the
classifiers' roll rule) lives in :mod:`salnet.envs.grasp` and imports nothing from learning or
planning; everything that learns, plans or scores is here, once, in one module per step:

* :mod:`~salnet.experiments.grasp.config`: method names, option checks, the config dataclasses;
* :mod:`~salnet.experiments.grasp.task`: the training scene and demonstrated grasps (built once);
* :mod:`~salnet.experiments.grasp.train`: the reward models and the four methods' training;
* :mod:`~salnet.experiments.grasp.protocol`: one test scene scored, the test clouds
  (:func:`iter_test_scenes`), the Fig. 4 protocol, rates and paired tests;
* :mod:`~salnet.experiments.grasp.meshes`: your own test meshes, face labels and manifests;
* :mod:`~salnet.experiments.grasp.report`: the figures (pyplot-free);
* :mod:`~salnet.experiments.grasp.plugin`: the ``env=grasp`` plug-in, registered on import.

Boularias, Kroemer & Peters (2012), section 4.2: "We used one object for training and provided
six trajectories leading to a successful grasp from its handle. For testing, we compared SAL
with MaxEnt IRL, AMN and Logistic Regression ... For AMN and Logistic Regression, only the reward
R1 at time-step 1 is learned".

Methods (Table 1 rows, one reward model family, one planner: alpha-expansion, horizon 3):

* ``sal``: R1 (quadratic kernel on the eigenvalue columns, gated at t = 1) + R2 (Hamming kernel
  on the collision bits, gated at the close pairs) + a constant-feature edge weight, learned on
  the :class:`~salnet.envs.grasp.mdp.GraspMDP` from the six trajectories (one-state policy set).
* ``maxent``: the same without the structure term (lambda = 0).
* ``amn`` / ``logreg``: gamma = 0 on the grasp MDP would leave only t = 0, whose reward is 0, so
  they are trained as the classifiers the paper describes, on the
  :class:`~salnet.envs.grasp.mdp.LabelMDP` (each point: grasp, reward R1, or restart, reward 0;
  ``mu0 = 1`` everywhere), with (AMN) or without (logreg) the kNN graph. A classifier needs
  negative labels, which six trajectories do not give: the demonstration is the full labelling of
  the training cloud, grasp iff the point has a successful roll (i.e. lies on the handle). This
  is *more* supervision than SAL and MaxEnt get. At test time the label MDP is planned with
  alpha-expansion; the grasp point is the grasp-labelled point of largest R1 (none: "no grasp"),
  and the roll is chosen by a heuristic: ``"fewest_collisions"`` (default; fewest collision
  bits, ties to the lowest roll) or ``"pca"`` (closing axis most orthogonal to the principal
  direction of the point's neighbourhood, the handle axis on a handle).

Scoring: the executed grasp is the greedy trajectory from s0 under the planned non-stationary
policy (:meth:`GraspMDP.greedy_grasp`); a restart at t = 1 or t = 2 counts as a failure ("no
grasp"); otherwise success is read from the scene's ground-truth table. Rates come with Wilson
95 % intervals.
"""

from salnet.envs.grasp.heuristics import roll_heuristic
from salnet.experiments.grasp.config import (
    GRASP_METHODS,
    SEQUENTIAL_METHODS,
    GraspConfig,
    GraspEvalConfig,
    check_grasp_options,
    mesh_defaults,
)
from salnet.experiments.grasp.meshes import (
    MANIFEST_SUFFIXES,
    mesh_labels_path,
    read_mesh_manifest,
    resolve_test_objects,
)
from salnet.experiments.grasp.plugin import GraspEnv, run_grasp_experiment
from salnet.experiments.grasp.protocol import (
    TEST_SEED_SALT,
    SceneDraw,
    evaluate_grasp,
    evaluate_scene,
    format_summary,
    iter_test_scenes,
    paired_comparisons,
    summarise,
    table2_picture,
)
from salnet.experiments.grasp.report import fig4_figure, log_image, plot_fig4, plot_q0, q0_figure
from salnet.experiments.grasp.task import GraspTask, build_task, training_scene
from salnet.experiments.grasp.train import (
    GraspModel,
    stage_reward_model,
    train_grasp,
    train_grasp_method,
)
from salnet.experiments.registry import register_env
from salnet.experiments.runs import write_csv

register_env(GraspEnv)

__all__ = [
    "GRASP_METHODS",
    "MANIFEST_SUFFIXES",
    "SEQUENTIAL_METHODS",
    "TEST_SEED_SALT",
    "GraspConfig",
    "GraspEnv",
    "GraspEvalConfig",
    "GraspModel",
    "GraspTask",
    "SceneDraw",
    "build_task",
    "check_grasp_options",
    "evaluate_grasp",
    "evaluate_scene",
    "fig4_figure",
    "format_summary",
    "iter_test_scenes",
    "log_image",
    "mesh_defaults",
    "mesh_labels_path",
    "paired_comparisons",
    "plot_fig4",
    "plot_q0",
    "q0_figure",
    "read_mesh_manifest",
    "resolve_test_objects",
    "roll_heuristic",
    "run_grasp_experiment",
    "stage_reward_model",
    "summarise",
    "table2_picture",
    "train_grasp",
    "train_grasp_method",
    "training_scene",
    "write_csv",
]
