"""The ``env=grasp`` plug-in of ``train.py`` / ``evaluate.py`` (section 4.2, Table 2, Fig. 4)
and :func:`run_grasp_experiment`, the same in one call without Hydra.

Boularias, Kroemer & Peters (2012), section 4.2: one training object, six demonstrated grasps,
SAL against MaxEnt IRL, AMN and logistic regression on novel objects.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from salnet.checks import check_positive_int
from salnet.envs.grasp.objects import FAMILIES
from salnet.envs.grasp.scene import GraspScene
from salnet.experiments.checkpoint import load_checkpoint, save_checkpoint
from salnet.experiments.grasp.config import (
    GRASP_METHODS,
    GraspConfig,
    GraspEvalConfig,
)
from salnet.experiments.grasp.meshes import (
    MANIFEST_SUFFIXES,
    mesh_labels_path,
    read_mesh_manifest,
    resolve_test_objects,
)
from salnet.experiments.grasp.protocol import evaluate_grasp, table2_picture
from salnet.experiments.grasp.report import log_image
from salnet.experiments.grasp.task import GraspTask, build_task
from salnet.experiments.grasp.train import GraspModel, train_grasp
from salnet.experiments.registry import ExperimentEnv
from salnet.experiments.runs import safe_name
from salnet.experiments.schema import learn_settings

logger = logging.getLogger(__name__)

__all__ = ["GraspEnv", "run_grasp_experiment"]


class GraspEnv(ExperimentEnv):
    """The grasp plug-in: trains on one object, evaluates Fig. 4 on novel clouds."""

    name = "grasp"
    config: GraspConfig
    Config = GraspConfig
    methods = GRASP_METHODS
    method_hints: ClassVar[dict[str, str]] = {
        "mce_irl": "MCE IRL needs trajectories through a stationary MDP; the grasp MDP is layered "
        "(horizon 3) and the paper compares SAL with MaxEnt, AMN and logreg"
    }
    trains_untrained_models = True
    module_options = True

    def input_files(self) -> dict[str, Path]:
        """The face-label files beside the mesh files of ``env.eval.test_objects``."""
        found = {}
        for k, entry in enumerate(self.config.eval.test_objects):
            if str(entry) in FAMILIES:
                continue
            if Path(entry).suffix.lower() in MANIFEST_SUFFIXES and Path(entry).is_file():
                try:
                    meshes = read_mesh_manifest(entry, f"env.eval.test_objects[{k}]")
                except ValueError:
                    continue  # validate() reports it
                for i, m in enumerate(meshes):
                    found[f"env.eval.test_objects[{k}] meshes[{i}]"] = m["path"]
                    if m["labels"] is not None:
                        found[f"env.eval.test_objects[{k}] meshes[{i}] labels"] = m["labels"]
                continue
            labels = mesh_labels_path(entry)
            if labels.is_file():
                found[f"env.eval.test_objects[{k}] labels"] = labels
        return found

    def validate(self, *, method: str | None = None) -> None:
        """The test objects resolve (families, mesh files and manifests load); ``method``
        through :meth:`check_method`."""
        if method is not None:
            self.check_method(method)
        e = self.config.eval
        resolve_test_objects(e.test_objects, e.mesh_options, name="env.eval.test_objects")

    @cached_property
    def task(self) -> GraspTask:
        """The training scene and demonstrated grasps, built once per plug-in instance (train,
        retrain and the Table 2 pictures share it)."""
        c = self.config
        return build_task(
            train_family=c.train_family,
            train_seed=c.train_seed,
            n_points=c.n_points,
            n_orient=c.n_orient,
            n_demos=c.n_demos,
        )

    def _train(
        self,
        method: str,
        scene: GraspScene,
        grasps: list[tuple[int, int]],
        *,
        l2: float,
        max_iter: int,
        writer: Any = None,
        **fit: Any,
    ) -> tuple[GraspModel, dict[str, Any]]:
        c = self.config
        return train_grasp(
            method,
            scene,
            grasps,
            writer=writer,
            l2=l2,
            k_points=c.k_points,
            k_orient=c.k_orient,
            kernel_c=c.kernel_c,
            roll_heuristic=c.roll_heuristic,
            max_iter=max_iter,
            **fit,
        )

    def train(
        self,
        *,
        method: Any,
        trainer: Any,
        planner: Any,
        seed: int,
        out_dir: Path,
        writer: Any = None,
    ) -> tuple[GraspModel, dict[str, Any]]:
        c = self.config
        if method.loop_planner:
            raise ValueError(
                f"method.loop_planner: {dict(method.loop_planner)} is not used by env=grasp "
                "(its trainer takes no loop planner); leave method.loop_planner empty"
            )
        scene, grasps = self.task.scene, self.task.grasps
        settings = learn_settings(method, trainer)
        gm, metrics = self._train(
            settings.pop("method"),
            scene,
            grasps,
            writer=writer,
            reward_model=dict(method.reward_model),
            edge_model=dict(method.edge_model),
            **settings,
        )
        metrics["demo_grasps"] = [list(x) for x in grasps]
        picture = (
            Path(out_dir) / f"q0_{safe_name(method.name)}_train_{safe_name(c.train_family)}.png"
        )
        ev = table2_picture(
            gm, scene, picture, f"{method.name} (training {c.train_family})", planner
        )
        metrics["train_grasp"] = None if ev["roll"] is None else [ev["point"], ev["roll"]]
        metrics["train_grasp_success"] = ev["success"]
        if writer is not None:
            for key in ("objective", "grad_norm", "iterations"):
                if metrics[key] is not None:
                    writer.add_scalar(f"train/{key}", metrics[key], 0)
            writer.add_scalar("train/seconds", metrics["train_seconds"], 0)
            log_image(writer, "train/q0", picture)
            writer.add_hparams(
                {
                    "env": "grasp",
                    "method": method.name,
                    "l2": method.l2,
                    "train_family": c.train_family,
                    "train_seed": c.train_seed,
                    "n_points": c.n_points,
                },
                {
                    "hparam/objective": metrics["objective"] or 0.0,
                    "hparam/train_grasp_success": float(ev["success"]),
                },
                run_name=".",
            )
        return gm, metrics

    def untrained_models(self, weights: Any) -> dict[str, Any]:
        if weights.reward is not None:
            raise ValueError(
                "env=grasp: weights.reward does not apply (kernel rewards); give "
                "checkpoints=[...] or nothing (retrain env.eval.methods)"
            )
        return self.retrain()

    def retrain(self) -> dict[str, GraspModel]:
        """``env.eval.methods`` trained deterministically on the training object (the same
        models as ``train.py env=grasp`` with ``method.l2 = env.eval.l2``)."""
        scene, grasps = self.task.scene, self.task.grasps
        e = self.config.eval
        return {
            m: self._train(m, scene, grasps, l2=e.l2, max_iter=e.max_iter)[0]
            for m in dict.fromkeys(e.methods)
        }

    def evaluate(
        self,
        models: Mapping[str, Any],
        *,
        planner: Any,
        seed: int,
        out_dir: Path,
        writer: Any = None,
        progress: bool = True,
    ) -> dict[str, Any]:
        c, e = self.config, self.config.eval
        scene = self.task.scene if e.plots else None
        res = evaluate_grasp(
            models,
            test_objects=e.test_objects,
            mesh_options=e.mesh_options,
            n_test_objects=e.n_test_objects,
            views_per_object=e.views_per_object,
            n_points=c.n_points,
            n_orient=c.n_orient,
            seed=seed,
            out_dir=out_dir,
            train_scene=scene,
            train_family=c.train_family,
            planner=planner,
            writer=writer,
            progress=progress,
            plots=e.plots,
        )
        return {"eval_success": {f"{r['method']}/{r['family']}": r["rate"] for r in res["summary"]}}

    def save(self, path: Path, model: Any, *, config: Mapping[str, Any] | None = None) -> Path:
        extras = {
            "eig_transform": [
                np.asarray(v, dtype=np.float64).tolist() for v in model.eig_transform
            ],
            "k_points": int(model.k_points),
            "k_orient": int(model.k_orient),
            "roll_heuristic": model.roll_heuristic,
            "train_seconds": float(model.train_seconds),
        }
        return save_checkpoint(path, model.model, env=self.name, extras=extras, config=config)

    def load(self, path: str | Path) -> GraspModel:
        model, payload = load_checkpoint(path, env=self.name, with_payload=True)
        x = payload["extras"]
        try:
            mean, std = (np.asarray(v, dtype=np.float64) for v in x["eig_transform"])
            return GraspModel(
                model.method,
                model,
                (mean, std),
                float(x["train_seconds"]),
                int(x["k_points"]),
                str(x["roll_heuristic"]),
                int(x["k_orient"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"checkpoint {str(path)!r}: grasp extras unusable ({type(exc).__name__}: {exc})"
            ) from None


def run_grasp_experiment(
    *,
    train_family: str = "mug",
    train_seed: int = 0,
    test_objects: Sequence[str | Path] = ("mug", "pitcher", "pot", "bucket"),
    n_test_objects: int = 9,
    views_per_object: int = 3,
    methods: Sequence[str] = GRASP_METHODS,
    l2: float = 1e-2,
    seed: int = 0,
    out_dir: str | Path = "grasp_results",
    writer: Any = None,
    progress: bool = True,
    n_points: int = 2000,
    n_demos: int = 6,
    roll_heuristic: str = "fewest_collisions",
    plots: bool = True,
    max_iter: int = 200,
) -> dict[str, Any]:
    """Trains every method on one object and runs :func:`evaluate_grasp` (Table 2, Fig. 4) in
    one call: what ``evaluate.py env=grasp`` does, without Hydra.

    Returns:
        The :func:`evaluate_grasp` result (``config``, ``train``, ``summary``, ``paired``,
        ``episodes``, ``timing``; also saved as ``results.json`` in ``out_dir``).

    Raises:
        ValueError: on unknown methods, objects or bad counts (before any training).
    """
    bad = [m for m in methods if m not in GRASP_METHODS]
    if bad or not methods:
        raise ValueError(
            f"methods: expected a non-empty subset of {GRASP_METHODS}, got {list(methods)}"
        )
    check_positive_int("n_test_objects", n_test_objects)
    check_positive_int("views_per_object", views_per_object)
    resolve_test_objects(test_objects)
    env = GraspEnv(
        GraspConfig(
            train_family=train_family,
            train_seed=train_seed,
            n_points=n_points,
            n_demos=n_demos,
            roll_heuristic=roll_heuristic,
            eval=GraspEvalConfig(
                test_objects=[str(o) for o in test_objects],
                n_test_objects=n_test_objects,
                views_per_object=views_per_object,
                methods=list(methods),
                l2=l2,
                max_iter=max_iter,
                plots=plots,
            ),
        )
    )
    env.validate()
    models = env.retrain()
    scene = env.task.scene if plots else None
    return evaluate_grasp(
        models,
        test_objects=test_objects,
        n_test_objects=n_test_objects,
        views_per_object=views_per_object,
        n_points=n_points,
        seed=seed,
        out_dir=out_dir,
        train_scene=scene,
        train_family=train_family,
        writer=writer,
        progress=progress,
        plots=plots,
    )
