"""Typed configuration of the experiments: one dataclass per Hydra config group.

The dataclasses are plain (no Hydra import), so library code and tests can build them directly;
:func:`register_configs` stores them in Hydra's ``ConfigStore`` as the schema of ``train.yaml``
and ``evaluate.yaml``. Only the entry scripts (and tests) call it, so an unknown key or a value of
the wrong type fails at start-up with Hydra's own message.

Groups (``conf/<group>/<option>.yaml``) and the field they fill:

==========  =====================  ======================================================
group       dataclass              what it holds
==========  =====================  ======================================================
env         :class:`EnvConfig`     training map, dynamics, expert, learning MDP; with
                                   ``env=grasp`` the :class:`GraspEnvConfig` in ``env.grasp``
method      :class:`MethodConfig`  Table 1 row (or MCE IRL), prior, normalisation
planner     :class:`PlannerConfig` Algorithm 2 inference, planning horizon and discount
trainer     :class:`TrainerConfig` L-BFGS stopping rules, separability check
logger      :class:`LoggerConfig`  TensorBoard on / off
eval        :class:`EvalConfig`    test maps, noise protocol, rollouts, figures
weights     :class:`WeightsConfig` weights given directly to ``evaluate.py``
==========  =====================  ======================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "EnvConfig",
    "EvalConfig",
    "EvaluateConfig",
    "GraspEnvConfig",
    "LoggerConfig",
    "MethodConfig",
    "NoiseConfig",
    "PlannerConfig",
    "TrainConfig",
    "TrainerConfig",
    "WeightsConfig",
    "register_configs",
]


@dataclass
class GraspEnvConfig:
    """The grasping experiment of sec. 4.2 (``env=grasp`` fills ``env.grasp``).

    ``train.py env=grasp`` trains ``method`` on the training object; ``evaluate.py env=grasp``
    runs the Fig. 4 protocol (retraining ``eval_methods`` unless ``checkpoints`` are given).

    Attributes:
        train_family: family of the single training object (``mug``, ``pitcher``, ``pot``,
            ``bucket``).
        train_seed: seed of the training object, its view and the demonstrated grasps.
        n_points: candidate points per cloud (training and test).
        n_orient: hand rolls per point (training and test).
        k_points: Euclidean kNN over points of the structure graph (paper: 6).
        k_orient: angular kNN over rolls (paper: 2).
        n_demos: demonstrated successful grasps (paper: 6).
        roll_heuristic: roll rule of ``amn`` / ``logreg``: ``fewest_collisions`` or ``pca``.
        kernel_c: offset of the quadratic kernel of R1.
        test_families: families of the novel test objects (Fig. 4).
        n_test_objects: objects per test family.
        views_per_object: clouds (camera poses) per test object.
        eval_methods: methods ``evaluate.py`` retrains and compares when no ``checkpoints``
            are given.
        eval_l2: prior strength of that retraining (``train.py`` uses ``method.l2``).
        eval_max_iter: L-BFGS iterations of that retraining (``train.py``: ``trainer.max_iter``).
        plots: write Fig. 4 and the Table 2 pictures.
    """

    train_family: str = "mug"
    train_seed: int = 0
    n_points: int = 2000
    n_orient: int = 8
    k_points: int = 6
    k_orient: int = 2
    n_demos: int = 6
    roll_heuristic: str = "fewest_collisions"
    kernel_c: float = 1.0
    test_families: list[str] = field(
        default_factory=lambda: ["mug", "pitcher", "pot", "bucket"]
    )
    n_test_objects: int = 9
    views_per_object: int = 3
    eval_methods: list[str] = field(
        default_factory=lambda: ["sal", "maxent", "amn", "logreg"]
    )
    eval_l2: float = 1e-2
    eval_max_iter: int = 200
    plots: bool = True


@dataclass
class EnvConfig:
    """The training environment (``env`` group; paper sec. 4.1).

    The gridworld fields below are used by ``env=gridworld`` only; ``env=grasp`` sets
    ``name: grasp`` and fills :attr:`grasp` (the gridworld fields then keep their defaults and
    are ignored).

    Attributes:
        name: environment family, ``"gridworld"`` (sec. 4.1) or ``"grasp"`` (sec. 4.2).
        train_map: a shipped map name (``train``, ``test1``, ``test2``) or a path to an ASCII map.
        slip: probability of a uniformly random move (paper: 5%).
        expert_discount: discount of the value-iteration expert.
        true_weights: ``(goal, bad)`` weights of the true reward (paper: 1, -20).
        learning_discount: ``gamma`` of the training MDP (AMN / logreg force 0).
        learning_horizon: ``None`` (discounted) or a finite horizon for learning.
        mu0_scale: ``"states"`` (``mu0 = 1`` on each start state, the paper's) or a number, the
            total initial mass.
        learning_start: training start states, ``"uniform"`` (every state) or ``"free"``.
        grasp: the grasp experiment's settings (``None`` for the gridworld).
    """

    name: str = "gridworld"
    train_map: str = "train"
    slip: float = 0.05
    expert_discount: float = 0.95
    true_weights: list[float] = field(default_factory=lambda: [1.0, -20.0])
    learning_discount: float = 0.95
    learning_horizon: int | None = None
    mu0_scale: str = "states"
    learning_start: str = "uniform"
    grasp: GraspEnvConfig | None = None


@dataclass
class MethodConfig:
    """The learner (``method`` group).

    Attributes:
        name: ``sal``, ``maxent``, ``amn``, ``logreg`` (paper Table 1) or ``mce_irl``.
        l2: strength of the isotropic Gaussian prior.
        fixed_goal_weight: pin ``theta_1`` (goal) to this value, a normalisation; ``None`` learns
            it (the scale is then set by ``l2`` when the expert is separable).
        policy_set: likelihood normaliser, ``one_state`` (the paper's), ``all`` or ``sampled``.
    """

    name: str = "sal"
    l2: float = 1e-2
    fixed_goal_weight: float | None = 1.0
    policy_set: str = "one_state"


@dataclass
class PlannerConfig:
    """Test-time planner (``planner`` group; paper Algorithm 2).

    Attributes:
        name: ``alpha_expansion`` (the paper's), ``greedy``, ``icm`` or ``exact``.
        horizon: planning horizon H of Algorithm 2.
        discount: planning ``gamma`` (paper: 1); ``None`` uses the test MDP's.
        options: keyword arguments of the planner class (e.g. ``backend``, ``max_cycles``).
    """

    name: str = "alpha_expansion"
    horizon: int = 50
    discount: float | None = 1.0
    options: dict[str, Any] = field(default_factory=dict)


@dataclass
class TrainerConfig:
    """L-BFGS settings (``trainer`` group).

    Attributes:
        name: ``lbfgs``.
        max_iter, tol_grad, tol_change: stopping rules of :func:`salnet.learning.fit`.
        check_separable: run the separability LP before fitting (seconds for SAL).
        progress: tqdm progress bars.
    """

    name: str = "lbfgs"
    max_iter: int = 200
    tol_grad: float = 1e-7
    tol_change: float = 1e-12
    check_separable: bool = True
    progress: bool = True


@dataclass
class LoggerConfig:
    """Logging (``logger`` group).

    Attributes:
        name: ``tensorboard`` or ``none``.
        subdir: TensorBoard folder inside the run directory.
    """

    name: str = "tensorboard"
    subdir: str = "tensorboard"


@dataclass
class NoiseConfig:
    """Test-time noise on ``phi2`` (:func:`salnet.envs.gridworld.add_noise`).

    Attributes:
        amplitude: noisy values ``U[0, amplitude]`` (paper: 0.2).
        mode: ``uniform`` (replace) or ``additive``.
        pool: cells that may be noised, ``free`` (non-bad) or ``all``.
    """

    amplitude: float = 0.2
    mode: str = "uniform"
    pool: str = "free"


@dataclass
class EvalConfig:
    """Evaluation protocol of Fig. 2(e, f) (``eval`` group).

    Attributes:
        maps: test maps, shipped names or paths.
        noise_levels: fractions of noised cells in [0, 1].
        noise_draws: independent noise maps per (map, level).
        noise: how cells are noised.
        num_trials: Monte Carlo trials per (map, level), split evenly over the draws
            (paper: 10^5).
        trial_length: steps per trial (paper: 50); at most ``planner.horizon``.
        start: trial start states, ``free`` (non-bad cells) or ``uniform`` (every cell).
        figure_noise_levels: levels at which policy-arrow figures are drawn (first draw).
    """

    maps: list[str] = field(default_factory=lambda: ["test1", "test2"])
    noise_levels: list[float] = field(
        default_factory=lambda: [round(0.1 * k, 1) for k in range(11)]
    )
    noise_draws: int = 10
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    num_trials: int = 100_000
    trial_length: int = 50
    start: str = "free"
    figure_noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0])


@dataclass
class WeightsConfig:
    """Weights given directly to ``evaluate.py`` instead of a checkpoint (``weights`` group).

    Attributes:
        method: label of the curve (and whether the model has a structure term).
        reward: ``theta`` (goal, bad), e.g. the paper's SAL ``[1.2, -18.0]``; ``None``: unused.
        edge: ``lambda``, e.g. ``[0.28]``; empty for methods without the structure graph.
    """

    method: str = "weights"
    reward: list[float] | None = None
    edge: list[float] = field(default_factory=list)


@dataclass
class TrainConfig:
    """Schema of ``conf/train.yaml``.

    Attributes:
        seed: seeds the sampled policy set and, with ``evaluate_after``, the evaluation.
        evaluate_after: run the evaluation in the training run directory (used by sweeps).
        threads: torch intra-op threads. The tabular problems here are small (a 250 x 250
            matrix-vector product per likelihood evaluation), and OpenMP threads that fight for
            two busy cores cost far more than they give: 1 is fastest on a loaded machine.
    """

    env: EnvConfig = field(default_factory=EnvConfig)
    method: MethodConfig = field(default_factory=MethodConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    threads: int = 1
    evaluate_after: bool = False
    tags: list[str] = field(default_factory=list)


@dataclass
class EvaluateConfig:
    """Schema of ``conf/evaluate.yaml``.

    Attributes:
        checkpoint: a ``checkpoint.pt`` of ``train.py``; required unless ``weights.reward`` is set
            or ``env=grasp``.
        checkpoints: ``env=grasp`` only: ``checkpoint.pt`` files of ``train.py env=grasp`` (one
            per method) to compare; empty retrains ``env.grasp.eval_methods`` deterministically.
        seed: noise draws and trial randomness (common random numbers across methods).
        threads: torch intra-op threads (see :class:`TrainConfig`).
    """

    checkpoint: str | None = "???"  # OmegaConf's "missing" marker
    checkpoints: list[str] = field(default_factory=list)
    weights: WeightsConfig = field(default_factory=WeightsConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    threads: int = 1
    progress: bool = True
    tags: list[str] = field(default_factory=list)


def register_configs() -> None:
    """Stores :class:`TrainConfig` and :class:`EvaluateConfig` as ``train_schema`` /
    ``evaluate_schema`` in Hydra's ``ConfigStore`` (the first entry of each defaults list).

    Imports Hydra lazily: only the entry scripts and tests call this.
    """
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="evaluate_schema", node=EvaluateConfig)
