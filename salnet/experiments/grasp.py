"""The grasping experiment of section 4.2 (Table 2, Fig. 4) as driven by ``train.py`` /
``evaluate.py`` with ``env=grasp`` (Boularias, Kroemer & Peters 2012).

Library side of the entry points: plain typed functions, no Hydra, no ``DictConfig``. The
building blocks (:func:`~salnet.envs.grasp.experiment.train_grasp_method`,
:func:`~salnet.envs.grasp.experiment.evaluate_scene`, :func:`~salnet.envs.grasp.experiment.summarise`,
the figures) come from :mod:`salnet.envs.grasp.experiment`; this module adds

* :func:`training_scene`: the training object and its demonstrated grasps, drawn from
  ``train_seed`` exactly as :func:`~salnet.envs.grasp.run_grasp_experiment` draws them;
* :func:`save_grasp_checkpoint` / :func:`load_grasp_checkpoint`: a learned
  :class:`~salnet.envs.grasp.experiment.GraspModel` as a ``torch.save`` of plain data (state dict
  plus the kernel supports' shapes, kernel names and the eigenvalue transform), loadable with
  ``weights_only=True``;
* :func:`evaluate_grasp`: the Fig. 4 protocol on already trained models (the same test clouds as
  ``run_grasp_experiment`` for the same ``seed``), writing ``results.json``, ``results.csv``
  (success rate per method and family, Wilson 95 % interval), ``episodes.csv``, ``fig4.png`` and
  the Table 2 pictures ``q0_<method>_<family>.png``, and logging ``eval/grasp/*`` to an optional
  SummaryWriter.
"""

from __future__ import annotations

import json
import logging
import pickle
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salnet.envs.grasp.experiment import (
    GRASP_METHODS,
    GraspModel,
    evaluate_scene,
    json_default,
    paired_comparisons,
    plot_fig4,
    plot_q0,
    summarise,
    train_grasp_method,
    write_csv,
)
from salnet.envs.grasp.mdp import select_demo_grasps
from salnet.envs.grasp.objects import make_object
from salnet.envs.grasp.scene import GraspScene, make_scene
from salnet.learning import LearnedModel
from salnet.model.kernels import FeatureBlockReward, KernelReward, LinearEdgeWeights
from salnet.planning import make_planner

logger = logging.getLogger(__name__)

__all__ = [
    "GRASP_CHECKPOINT_FORMAT",
    "check_grasp_options",
    "evaluate_grasp",
    "format_summary",
    "load_grasp_checkpoint",
    "log_image",
    "save_grasp_checkpoint",
    "table2_picture",
    "train_grasp",
    "training_scene",
]

GRASP_CHECKPOINT_FORMAT = "salnet.grasp_checkpoint/1"
_KERNEL_PARAMS = {"quadratic": ("c",), "hamming": ()}


def check_grasp_options(*, method: str | None = None, k_orient: int = 2,
                        roll_heuristic: str = "fewest_collisions") -> None:
    """Validates the options the grasp experiment supports.

    Raises:
        ValueError: for ``mce_irl`` (or any method outside :data:`GRASP_METHODS`), a
            ``k_orient`` below 1, or an unknown roll heuristic.
    """
    if method is not None and method not in GRASP_METHODS:
        hint = (" MCE IRL needs trajectories through a stationary MDP; the grasp MDP is layered "
                "(horizon 3) and the paper compares SAL with MaxEnt, AMN and logreg only"
                if method == "mce_irl" else "")
        raise ValueError(f"env=grasp: method {method!r} is not supported; expected one of "
                         f"{GRASP_METHODS}.{hint}")
    if isinstance(k_orient, bool) or int(k_orient) != k_orient or k_orient < 1:
        raise ValueError(f"env.grasp.k_orient: expected an integer >= 1, got {k_orient!r}")
    if roll_heuristic not in ("fewest_collisions", "pca"):
        raise ValueError(f"env.grasp.roll_heuristic: expected 'fewest_collisions' or 'pca', got "
                         f"{roll_heuristic!r}")


def training_scene(
    *, train_family: str, train_seed: int, n_points: int, n_orient: int, n_demos: int
) -> tuple[GraspScene, list[tuple[int, int]]]:
    """The training object's scene and ``n_demos`` demonstrated (point, roll) grasps.

    One generator seeded with ``train_seed`` draws the object, its view and then the grasps, in
    the order of :func:`~salnet.envs.grasp.run_grasp_experiment`.
    """
    rng = np.random.default_rng(train_seed)
    scene = make_scene(train_family, rng, n_points=n_points, n_orient=n_orient)
    return scene, select_demo_grasps(scene, n_demos, rng)


def train_grasp(
    method: str,
    scene: GraspScene,
    grasps: list[tuple[int, int]],
    *,
    l2: float = 1e-2,
    k_points: int = 6,
    k_orient: int = 2,
    kernel_c: float = 1.0,
    roll_heuristic: str = "fewest_collisions",
    max_iter: int = 200,
) -> tuple[GraspModel, dict[str, Any]]:
    """Trains one method on the training scene; returns the model and its metrics.

    Metrics: ``method``, ``iterations``, ``objective``, ``grad_norm``, ``train_seconds``,
    ``converged``, ``stop_reason``, ``n_points``, ``n_demos``.

    Raises:
        ValueError: see :func:`check_grasp_options` and
            :func:`~salnet.envs.grasp.experiment.train_grasp_method`.
    """
    check_grasp_options(method=method, k_orient=k_orient, roll_heuristic=roll_heuristic)
    gm = train_grasp_method(method, scene, grasps, l2=l2, k_points=k_points, k_orient=k_orient,
                            kernel_c=kernel_c,
                            roll_heuristic=roll_heuristic, max_iter=max_iter)
    s = gm.model.summary()
    metrics = {"method": method, "iterations": s.get("iterations"), "objective": s.get("objective"),
               "grad_norm": s.get("grad_norm"), "train_seconds": gm.train_seconds,
               "converged": s.get("converged"), "stop_reason": s.get("stop_reason"),
               "n_points": scene.n_points, "n_demos": len(grasps)}
    return gm, metrics


# --------------------------------------------------------------------------- checkpoints
def save_grasp_checkpoint(
    path: str | Path, gm: GraspModel, *, config: Mapping[str, Any] | None = None,
) -> Path:
    """Writes ``gm`` to ``path`` as plain data (see the module docstring); returns the path.

    Raises:
        ValueError: if the reward is not the :class:`FeatureBlockReward` of kernel rewards that
            :func:`~salnet.envs.grasp.experiment.stage_reward_model` builds.
    """
    reward, edge = gm.model.reward, gm.model.edge
    if not isinstance(reward, FeatureBlockReward) or not all(
        type(p) is KernelReward and p.kernel_name in _KERNEL_PARAMS for p in reward.parts
    ):
        raise ValueError(f"save_grasp_checkpoint: expected a FeatureBlockReward of quadratic / "
                         f"hamming KernelRewards, got {type(reward).__name__}")
    if edge is not None and type(edge) is not LinearEdgeWeights:
        raise ValueError(f"save_grasp_checkpoint: expected LinearEdgeWeights or no edge model, "
                         f"got {type(edge).__name__}")
    payload = {
        "format": GRASP_CHECKPOINT_FORMAT,
        "method": gm.method,
        "parts": [{"kernel": p.kernel_name, "support_shape": list(p.support.shape), "cols": c,
                   "gate": g} for p, c, g in zip(reward.parts, reward.cols, reward.gates)],
        # the quadratic kernel's c as the model was trained with (not a caller's guess)
        "kernel_c": float(next((p.kernel_params.get("c", 1.0) for p in reward.parts
                                if p.kernel_name == "quadratic"), 1.0)),
        "num_edge_features": None if edge is None else int(edge.weights.numel()),
        "state_dict": {k: v.detach().cpu() for k, v in gm.model.state_dict().items()},
        "eig_transform": [np.asarray(v, dtype=np.float64).tolist() for v in gm.eig_transform],
        "k_points": int(gm.k_points),
        "k_orient": int(gm.k_orient),
        "roll_heuristic": gm.roll_heuristic,
        "train_seconds": float(gm.train_seconds),
        "summary": gm.model.summary(),
        "config": dict(config or {}),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
    return path


def load_grasp_checkpoint(path: str | Path) -> GraspModel:
    """Rebuilds the :class:`GraspModel` written by :func:`save_grasp_checkpoint`.

    Raises:
        FileNotFoundError: for a missing file.
        ValueError: for an unreadable file, another format or parameters that do not fit.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"grasp checkpoint not found: {str(path)!r}")
    try:
        p = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError, TypeError) as exc:
        raise ValueError(f"grasp checkpoint {str(path)!r} could not be read "
                         f"({type(exc).__name__}: {exc})") from None
    if not isinstance(p, dict) or p.get("format") != GRASP_CHECKPOINT_FORMAT:
        found = p.get("format") if isinstance(p, dict) else type(p).__name__
        raise ValueError(f"{str(path)!r} is not a {GRASP_CHECKPOINT_FORMAT} file (format "
                         f"{found!r}); is it a checkpoint.pt of 'train.py env=grasp'?")
    parts = []
    for part in p["parts"]:
        names = _KERNEL_PARAMS.get(part["kernel"])
        if names is None:
            raise ValueError(f"grasp checkpoint {str(path)!r}: unsupported kernel {part['kernel']!r}")
        params = {"c": p["kernel_c"]} if "c" in names else None
        support = torch.zeros(*part["support_shape"], dtype=torch.float64)
        parts.append((KernelReward(support, part["kernel"], params), part["cols"], part["gate"]))
    n_edge = p["num_edge_features"]
    edge = None if n_edge is None else LinearEdgeWeights(int(n_edge))
    model = LearnedModel(FeatureBlockReward(parts), edge, p["method"])
    try:
        model.load_state_dict(p["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"grasp checkpoint {str(path)!r}: parameters do not fit ({exc})") from None
    transform = tuple(np.asarray(v, dtype=np.float64) for v in p["eig_transform"])
    return GraspModel(p["method"], model, transform, p["train_seconds"], p["k_points"],
                      p["roll_heuristic"], p.get("k_orient", 2))


# --------------------------------------------------------------------------- evaluation
def table2_picture(gm: GraspModel, scene: GraspScene, path: Path, title: str) -> dict:
    """Plans on ``scene``, draws its points coloured by the t = 0 Q-value into ``path``."""
    ev = evaluate_scene(gm, scene)
    grasp = None if ev["roll"] is None else (ev["point"], ev["roll"])
    plot_q0(scene, ev["q0"], grasp, path, title)
    return ev


def log_image(writer, tag: str, path: Path, step: int = 0) -> None:
    """Adds the PNG at ``path`` to ``writer`` (``None``: nothing)."""
    if writer is None:
        return
    import matplotlib.image

    img = matplotlib.image.imread(str(path))
    writer.add_image(tag, img[..., :3], step, dataformats="HWC")


def evaluate_grasp(
    models: Mapping[str, GraspModel],
    *,
    test_families: Sequence[str] = ("mug", "pitcher", "pot", "bucket"),
    n_test_objects: int = 9,
    views_per_object: int = 3,
    n_points: int = 2000,
    n_orient: int = 8,
    seed: int = 0,
    out_dir: str | Path,
    train_scene: GraspScene | None = None,
    train_family: str = "train",
    writer=None,
    progress: bool = True,
    plots: bool = True,
) -> dict:
    """The Fig. 4 protocol: every model plans on the same novel test clouds.

    Test clouds: per family a :class:`numpy.random.SeedSequence` child of
    ``SeedSequence([seed, 7919])``, per object a child of that, ``views_per_object`` scenes per
    object drawn from it (the seeding of :func:`~salnet.envs.grasp.run_grasp_experiment`, so the
    same ``seed`` gives the same clouds and, with the default ``n_orient`` / ``k_points``, the
    same records).

    Args:
        models: method name -> trained model.
        test_families, n_test_objects, views_per_object: the test set.
        n_points, n_orient: candidate points and rolls per test cloud.
        seed: seed of the test set.
        out_dir: where the files are written.
        train_scene, train_family: optional training scene for the Table 2 pictures
            ``q0_<method>_train_<family>.png``.
        writer: optional SummaryWriter: ``eval/grasp/success/<method>`` (all families),
            ``eval/grasp/<family>/success/<method>``, ``eval/grasp/fig4`` and
            ``eval/grasp/q0/<method>/<family>`` images.
        progress: tqdm bar over test objects.
        plots: write (and log) the PNGs.

    Returns:
        ``{"config", "train", "summary", "episodes", "timing"}``, also saved as ``results.json``.

    Raises:
        ValueError: no models, bad counts, unknown families (from the scene layer).
    """
    if not models:
        raise ValueError("evaluate_grasp: expected at least one model")
    if n_test_objects < 1 or views_per_object < 1 or not test_families:
        raise ValueError(f"evaluate_grasp: need test families, n_test_objects >= 1 and "
                         f"views_per_object >= 1; got {list(test_families)}, {n_test_objects}, "
                         f"{views_per_object}")
    methods = list(models)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    if plots and train_scene is not None:
        for m, gm in models.items():
            path = out / f"q0_{m}_train_{train_family}.png"
            table2_picture(gm, train_scene, path, f"{m} (training {train_family})")
            log_image(writer, f"eval/grasp/q0/{m}/train", path)

    jobs = []
    root = np.random.SeedSequence([seed, 7919])
    for fam, fseq in zip(test_families, root.spawn(len(test_families))):
        jobs.extend((fam, o, oseq) for o, oseq in enumerate(fseq.spawn(n_test_objects)))
    iterator = jobs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(jobs, desc="grasp test objects")
    planner = make_planner("alpha_expansion")
    records: list[dict] = []
    scene_seconds = []
    for fam, o, oseq in iterator:
        rng = np.random.default_rng(oseq)
        obj = make_object(fam, rng)
        for v in range(views_per_object):
            ts = time.perf_counter()
            scene = make_scene(obj, rng, n_points=n_points, n_orient=n_orient)
            scene_seconds.append(time.perf_counter() - ts)
            handle = scene.on_handle
            for m, gm in models.items():
                ev = evaluate_scene(gm, scene, planner)
                q0 = ev["q0"]
                records.append({
                    "method": m, "family": fam, "object": o, "view": v,
                    **{k: ev[k] for k in ("point", "roll", "success", "on_handle",
                                          "build_seconds", "plan_seconds")},
                    "q0_max": float(np.max(q0)),
                    "q0_handle_mean": _masked_mean(q0, handle),
                    "q0_other_mean": _masked_mean(q0, None if handle is None else ~handle),
                })
                if plots and o == 0 and v == 0:
                    path = out / f"q0_{m}_{fam}.png"
                    grasp = None if ev["roll"] is None else (ev["point"], ev["roll"])
                    plot_q0(scene, q0, grasp, path, f"{m} ({fam}, test)")
                    log_image(writer, f"eval/grasp/q0/{m}/{fam}", path)

    summary = summarise(records, methods)
    timing = {"total_seconds": time.perf_counter() - t_start,
              "scene_seconds_mean": float(np.mean(scene_seconds)),
              **{f"{m}_plan_seconds_mean": float(np.mean(
                  [r["plan_seconds"] + r["build_seconds"] for r in records if r["method"] == m]))
                 for m in methods}}
    config = {"test_families": list(test_families), "n_test_objects": n_test_objects,
              "views_per_object": views_per_object, "n_points": n_points, "n_orient": n_orient,
              "methods": methods, "seed": seed}
    train_info = {m: {**gm.model.summary(), "seconds": gm.train_seconds} for m, gm in models.items()}
    paired = paired_comparisons(records, methods)
    result = {"config": config, "train": train_info, "summary": summary, "paired": paired,
              "episodes": records, "timing": timing}
    (out / "results.json").write_text(json.dumps(result, indent=1, default=json_default))
    write_csv(out / "results.csv", summary)
    write_csv(out / "paired.csv", paired)
    write_csv(out / "episodes.csv", records)
    if plots:
        ordered = [r for r in summary if r["family"] != "all"] + [r for r in summary
                                                                  if r["family"] == "all"]
        plot_fig4(ordered, out / "fig4.png", methods)
        log_image(writer, "eval/grasp/fig4", out / "fig4.png")
    if writer is not None:
        for r in summary:
            tag = ("eval/grasp/success/" if r["family"] == "all"
                   else f"eval/grasp/{r['family']}/success/")
            writer.add_scalar(tag + r["method"], r["rate"], 0)
        writer.add_scalar("eval/grasp/seconds", timing["total_seconds"], 0)
    logger.info("Fig. 4 success rates (Wilson 95%% CI):\n%s", format_summary(summary))
    return result


def format_summary(summary: Sequence[dict]) -> str:
    """A plain-text table of :func:`~salnet.envs.grasp.experiment.summarise` rows."""
    lines = [f"{'method':<8}{'family':<9}{'n':>4}{'succ':>6}{'rate':>7}   95% CI"]
    for r in summary:
        lines.append(f"{r['method']:<8}{r['family']:<9}{r['n']:>4}{r['successes']:>6}"
                     f"{r['rate']:>7.3f}   [{r['ci_low']:.3f}, {r['ci_high']:.3f}]")
    return "\n".join(lines)


def _masked_mean(x: np.ndarray, mask: np.ndarray | None) -> float:
    return float(x[mask].mean()) if mask is not None and mask.any() else float("nan")
