"""Settings of the grasping experiment of section 4.2 (``env=grasp``): the method names, the
checks of the options the experiment supports and the two config dataclasses Hydra composes.

Boularias, Kroemer & Peters (2012), section 4.2: one training object with six demonstrated
grasps, SAL compared with MaxEnt IRL, AMN and logistic regression on novel objects (Fig. 4).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any

from salnet.checks import check_choice, check_finite, check_l2, check_positive_int
from salnet.envs.grasp.heuristics import ROLL_RULES
from salnet.envs.grasp.objects import FAMILIES, load_object

__all__ = [
    "GRASP_METHODS",
    "SEQUENTIAL_METHODS",
    "GraspConfig",
    "GraspEvalConfig",
    "check_grasp_options",
    "mesh_defaults",
]

#: the four rows of Fig. 4.
GRASP_METHODS = ("sal", "maxent", "amn", "logreg")
#: the methods learned on the three-step grasp MDP (the others on the label MDP).
SEQUENTIAL_METHODS = ("sal", "maxent")


def check_grasp_options(
    *, method: str | None = None, k_orient: int = 2, roll_heuristic: str = "fewest_collisions"
) -> None:
    """Validates the options the grasp experiment supports.

    Raises:
        ValueError: for ``mce_irl`` (or any method outside :data:`GRASP_METHODS`), a
            ``k_orient`` below 1, or an unknown roll heuristic.
    """
    if method is not None and method not in GRASP_METHODS:
        hint = (
            " MCE IRL needs trajectories through a stationary MDP; the grasp MDP is layered "
            "(horizon 3) and the paper compares SAL with MaxEnt, AMN and logreg only"
            if method == "mce_irl"
            else ""
        )
        raise ValueError(
            f"env=grasp: method {method!r} is not supported; expected one of {GRASP_METHODS}.{hint}"
        )
    check_positive_int("k_orient", k_orient)
    check_choice("roll_heuristic", roll_heuristic, ROLL_RULES)


def mesh_defaults() -> dict[str, Any]:
    """The scalar keyword-only options of :func:`~salnet.envs.grasp.load_object` with their
    defaults (their one home), so ``env.eval.mesh_options.scale=0.01`` is a plain override."""
    return {
        p.name: p.default
        for p in inspect.signature(load_object).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
        and isinstance(p.default, (bool, int, float, str))
    }


@dataclass
class GraspEvalConfig:
    """The Fig. 4 protocol (``env.eval`` of ``env=grasp``; keywords of :func:`evaluate_grasp`
    and, for the retrained models, of :func:`train_grasp`).

    Attributes:
        test_objects: family names (``mug``, ``pitcher``, ``pot``, ``bucket``) or mesh file
            paths (your own objects; see :func:`resolve_test_objects`).
        mesh_options: keyword arguments of :func:`~salnet.envs.grasp.load_object` for the mesh
            paths (``scale``, ``up_axis``, ``check_units``; defaults: the loader's).
        n_test_objects: objects per entry.
        views_per_object: clouds (camera poses) per test object.
        methods: methods ``evaluate.py`` retrains and compares when no checkpoints are given.
        l2: prior strength of that retraining (``train.py`` uses ``method.l2``).
        max_iter: L-BFGS iterations of that retraining (``train.py``: ``trainer.max_iter``).
        plots: write Fig. 4 and the Table 2 pictures.
    """

    test_objects: list[str] = field(default_factory=lambda: ["mug", "pitcher", "pot", "bucket"])
    mesh_options: dict[str, Any] = field(default_factory=mesh_defaults)
    n_test_objects: int = 9
    views_per_object: int = 3
    methods: list[str] = field(default_factory=lambda: list(GRASP_METHODS))
    l2: float = 1e-2
    max_iter: int = 200
    plots: bool = True

    def __post_init__(self) -> None:
        for key in ("n_test_objects", "views_per_object", "max_iter"):
            check_positive_int(f"env.eval.{key}", getattr(self, key))
        if not self.methods:
            raise ValueError("env.eval.methods: expected at least one method, got []")
        for m in self.methods:
            check_choice("env.eval.methods", m, GRASP_METHODS)
        check_l2(self.l2, name="env.eval.l2")


@dataclass
class GraspConfig:
    """The grasping experiment of sec. 4.2 (``env=grasp``).

    Attributes:
        name: ``grasp``.
        train_family: family of the single training object (``mug``, ``pitcher``, ``pot``,
            ``bucket``).
        train_seed: seed of the training object, its view and the demonstrated grasps.
        n_points: candidate points per cloud (training and test).
        n_orient: hand rolls per point (training and test).
        k_points: Euclidean kNN over points of the structure graph (paper: 6).
        k_orient: angular kNN over rolls (paper: 2; any integer >= 1).
        n_demos: demonstrated successful grasps (paper: 6).
        roll_heuristic: roll rule of ``amn`` / ``logreg``: ``fewest_collisions`` or ``pca``.
        kernel_c: offset of the quadratic kernel of R1.
        eval: the Fig. 4 protocol.
    """

    name: str = "grasp"
    train_family: str = "mug"
    train_seed: int = 0
    n_points: int = 2000
    n_orient: int = 8
    k_points: int = 6
    k_orient: int = 2
    n_demos: int = 6
    roll_heuristic: str = "fewest_collisions"
    kernel_c: float = 1.0
    eval: GraspEvalConfig = field(default_factory=GraspEvalConfig)

    def __post_init__(self) -> None:
        check_choice("env.train_family", self.train_family, FAMILIES)
        for key in ("n_points", "n_orient", "k_points", "n_demos"):
            check_positive_int(f"env.{key}", getattr(self, key))
        check_positive_int("env.train_seed", self.train_seed, minimum=0)
        try:
            check_grasp_options(k_orient=self.k_orient, roll_heuristic=self.roll_heuristic)
        except ValueError as exc:
            raise ValueError(f"env.{exc}") from None
        check_finite("env.kernel_c", self.kernel_c)
