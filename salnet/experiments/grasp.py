"""The grasping experiment of section 4.2 (Table 2, Fig. 4): training, the Fig. 4 protocol, the
figures and the ``env=grasp`` plug-in of ``train.py`` / ``evaluate.py``.

The simulation (objects, sensor, features, hand, ground truth, the grasp and label MDPs) lives in
:mod:`salnet.envs.grasp` and imports nothing from learning or planning; everything that learns,
plans or scores is here, once.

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

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salnet.api import learn
from salnet.checks import check_choice, check_positive_int
from salnet.envs.grasp.features import local_pca
from salnet.envs.grasp.hand import closing_direction
from salnet.envs.grasp.mdp import (
    BITS,
    EIG,
    GATE1,
    GATE2,
    LabelMDP,
    build_grasp_mdp,
    build_label_mdp,
    grasp_demonstrations,
    select_demo_grasps,
)
from salnet.envs.grasp.objects import FAMILIES, GraspObject, load_object, make_object
from salnet.envs.grasp.scene import GraspScene, make_scene
from salnet.experiments.checkpoint import load_checkpoint, save_checkpoint
from salnet.experiments.registry import ExperimentEnv, planner_protocol, register_env
from salnet.experiments.runs import atomic_path, safe_name, write_csv, write_json
from salnet.experiments.stats import mcnemar_exact, wilson_interval
from salnet.learning import Demonstration, LearnedModel
from salnet.model.kernels import FeatureBlockReward, KernelReward, unique_rows
from salnet.planning import make_planner, planner_inputs

logger = logging.getLogger(__name__)

__all__ = [
    "GRASP_METHODS",
    "GraspConfig",
    "GraspEnv",
    "GraspEvalConfig",
    "GraspModel",
    "check_grasp_options",
    "evaluate_grasp",
    "evaluate_scene",
    "format_summary",
    "log_image",
    "paired_comparisons",
    "plot_fig4",
    "plot_q0",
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

GRASP_METHODS = ("sal", "maxent", "amn", "logreg")
_SEQUENTIAL = ("sal", "maxent")


# --------------------------------------------------------------------------- models
def stage_reward_model(
    mdp, demos: Sequence[Demonstration], *, r2: bool = True, c: float = 1.0
) -> FeatureBlockReward:
    """R1 (quadratic kernel on the eig columns, gate1) [+ R2 (Hamming on the bits, gate2)].

    Kernel supports are the representer points of each stage: the distinct eig (bits) rows of
    the demonstrated pairs whose gate1 (gate2) is on.

    Raises:
        ValueError: if no demonstrated pair has a gate on (nothing to build a support from).
    """
    pairs = torch.cat([mdp.pair_index(d.states, d.policy[d.states]) for d in demos])
    x = mdp.features[pairs]
    parts = []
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
    l2: float = 1e-2,
    k_points: int = 6,
    kernel_c: float = 1.0,
    roll_heuristic: str = "fewest_collisions",
    max_iter: int = 200,
    k_orient: int = 2,
    policy_set: str = "one_state",
    writer: Any = None,
) -> GraspModel:
    """Trains one method on the training scene (see the module docstring).

    Args:
        method: one of :data:`GRASP_METHODS`.
        scene: the training object's scene (needs ground truth for ``amn`` / ``logreg``).
        grasps: the demonstrated (point, roll) grasps (``sal`` / ``maxent``).
        l2: prior strength of :func:`salnet.learn`.
        k_points: kNN of the structure graph.
        k_orient: angular kNN over rolls (paper: 2).
        kernel_c: offset of the quadratic kernel.
        roll_heuristic: roll choice of the classifiers at test time.
        max_iter: L-BFGS iterations.
        policy_set: policy set of ``sal`` / ``maxent`` (:func:`salnet.learn`; e.g.
            ``"one_state+planned"``, the planner-in-the-loop neighbourhood of issue 9).
        writer: optional SummaryWriter: the per-iteration ``train/*`` curves and weights of
            :func:`salnet.learn`, as every env logs them.

    Raises:
        ValueError: unknown method or heuristic, missing ground truth, bad grasps.
    """
    check_grasp_options(method=method, k_orient=k_orient, roll_heuristic=roll_heuristic)
    eig = np.asarray(scene.eigenvalues, dtype=np.float64)
    transform = (eig.mean(0), np.maximum(eig.std(0), 1e-9))
    start = time.perf_counter()
    if method in _SEQUENTIAL:
        g = build_grasp_mdp(scene, k_points=k_points, k_orient=k_orient, eig_transform=transform)
        demos = grasp_demonstrations(g, grasps)
        reward = stage_reward_model(g.mdp, demos, c=kernel_c)
        model = learn(
            g.mdp,
            demos,
            method=method,
            reward_model=reward,
            l2=l2,
            max_iter=max_iter,
            check_separable=False,
            policy_set=policy_set,
            writer=writer,
        )
    else:
        if scene.success is None:
            raise ValueError(f"{method}: the training scene needs ground truth (success table)")
        lab = build_label_mdp(scene, k_points=k_points, eig_transform=transform)
        labels = np.asarray(scene.success).any(1).astype(np.int64)  # 1 = grasp
        demo = Demonstration.full(lab.mdp, labels)
        reward = stage_reward_model(lab.mdp, [demo], r2=False, c=kernel_c)
        model = learn(
            lab.mdp,
            demo,
            method=method,
            reward_model=reward,
            l2=l2,
            max_iter=max_iter,
            check_separable=False,
            writer=writer,
        )
    seconds = time.perf_counter() - start
    logger.info("%s trained in %.2f s: %s", method, seconds, model.summary())
    return GraspModel(method, model, transform, seconds, k_points, roll_heuristic, k_orient)


def roll_heuristic(
    scene: GraspScene, point: int, rule: str = "fewest_collisions", *, radius: float = 0.015
) -> int:
    """Roll chosen by the classification baselines at ``point``.

    ``"fewest_collisions"``: the roll with the fewest collision bits (ties: lowest roll).
    ``"pca"``: the roll whose closing axis is most orthogonal to the largest-variance direction
    of the cloud within ``radius`` of the point.
    """
    if rule not in ("fewest_collisions", "pca"):
        raise ValueError(
            f"roll_heuristic: unknown rule {rule!r}; expected 'fewest_collisions' or 'pca'"
        )
    n = len(scene.points)
    if isinstance(point, bool) or not 0 <= int(point) < n:
        raise ValueError(f"roll_heuristic: point {point!r} outside the scene's [0, {n})")
    if rule == "fewest_collisions":
        return int(np.argmin(np.asarray(scene.collision[point]).sum(1)))
    _, vecs, _ = local_pca(
        np.asarray(scene.points[point : point + 1]), radius, support=np.asarray(scene.cloud)
    )
    axis = vecs[0][:, 0]  # eigenvectors as columns, descending eigenvalues
    c = closing_direction(np.asarray(scene.normals[point])[None], np.asarray(scene.rolls))
    return int(np.argmin(np.abs(c @ axis)))


def evaluate_scene(gm: GraspModel, scene: GraspScene, planner=None) -> dict:
    """Plans on one test scene and scores the executed grasp.

    Returns:
        ``{"point", "roll" (None: no grasp), "success" (bool), "on_handle" (bool or None),
        "q0" (N,) t = 0 Q-values over points, "plan_seconds", "build_seconds"}``.
    """
    planner = planner or make_planner("alpha_expansion")
    t0 = time.perf_counter()
    if gm.method in _SEQUENTIAL:
        g = build_grasp_mdp(
            scene, k_points=gm.k_points, k_orient=gm.k_orient, eig_transform=gm.eig_transform
        )
        mdp = g.mdp
    else:
        lab = build_label_mdp(scene, k_points=gm.k_points, eig_transform=gm.eig_transform)
        mdp = lab.mdp
    t1 = time.perf_counter()
    reward, w, n_clipped = planner_inputs(gm.model, mdp)  # w >= 0; flagged in the record
    clipped = n_clipped > 0
    plan = planner.plan(mdp, reward, w, horizon=mdp.horizon)
    values, policy = plan.values.cpu().numpy(), plan.policy.cpu().numpy()
    if gm.method in _SEQUENTIAL:
        q0 = g.q0(values)
        grasp = g.greedy_grasp(policy)
    else:
        q0 = values[0]
        chosen = policy[0] == LabelMDP.GRASP
        if chosen.any():
            r1 = reward.cpu().numpy()[
                mdp.pair_index(np.arange(lab.n_points), np.ones(lab.n_points, np.int64)).numpy()
            ]
            point = int(np.flatnonzero(chosen)[np.argmax(r1[chosen])])
            grasp = (point, roll_heuristic(scene, point, gm.roll_heuristic))
        else:
            grasp = None
    t2 = time.perf_counter()
    point, roll = (None, None) if grasp is None else grasp
    # unknown ground truth (a user mesh without labels): None, excluded from success rates
    success = (
        None if scene.success is None else bool(grasp is not None and scene.success[point, roll])
    )
    handle = None
    if grasp is not None and scene.on_handle is not None:
        handle = bool(scene.on_handle[point])
    return {
        "point": point,
        "roll": roll,
        "success": success,
        "on_handle": handle,
        "q0": q0,
        "build_seconds": t1 - t0,
        "plan_seconds": t2 - t1,
        "edge_weights_clipped": clipped,
    }


def paired_comparisons(
    records: Sequence[dict], methods: Sequence[str], reference: str = "sal"
) -> list[dict]:
    """``reference`` against every other method on the *same* test clouds (exact McNemar test).

    Every method is evaluated on identical clouds, so per-cloud pairs are far more informative
    than two overlapping Wilson intervals. With ``b`` the clouds only ``reference`` solves and
    ``c`` those only the other method solves, the two-sided exact McNemar p-value is the binomial
    test of ``b`` successes in ``b + c`` trials at 1/2. Clouds without ground truth are skipped.

    Returns:
        One row per other method: ``reference``, ``method``, ``n`` paired clouds, ``only_ref``
        (b), ``only_other`` (c), ``rate_difference`` ((b - c) / n) and ``p_value``.
    """

    def by_cloud(m):
        return {
            (r["family"], r["object"], r["view"]): r["success"]
            for r in records
            if r["method"] == m and r["success"] is not None
        }

    if reference not in methods:
        return []
    ref = by_cloud(reference)
    rows = []
    for m in methods:
        if m == reference:
            continue
        other = by_cloud(m)
        keys = sorted(set(ref) & set(other))
        b = sum(ref[k] and not other[k] for k in keys)
        c = sum(other[k] and not ref[k] for k in keys)
        p = mcnemar_exact(b, c)
        rows.append(
            {
                "reference": reference,
                "method": m,
                "n": len(keys),
                "only_ref": b,
                "only_other": c,
                "rate_difference": (b - c) / len(keys) if keys else float("nan"),
                "p_value": float(p),
            }
        )
    return rows


def summarise(records: Sequence[dict], methods: Sequence[str]) -> list[dict]:
    """Success rate per method and family (plus ``"all"``) with Wilson 95 % intervals."""
    out = []
    families = sorted({r["family"] for r in records})
    for m in methods:
        for fam in [*families, "all"]:
            rs = [
                r
                for r in records
                if r["method"] == m
                and (fam == "all" or r["family"] == fam)
                and r["success"] is not None
            ]  # unlabelled objects carry no ground truth
            if not rs:
                continue
            k, n = sum(r["success"] for r in rs), len(rs)
            lo, hi = wilson_interval(k, n)
            on = [r["on_handle"] for r in rs if r["on_handle"] is not None]
            out.append(
                {
                    "method": m,
                    "family": fam,
                    "n": n,
                    "successes": k,
                    "rate": k / n,
                    "ci_low": lo,
                    "ci_high": hi,
                    "no_grasp": sum(r["roll"] is None for r in rs),
                    "on_handle_rate": (sum(on) / len(on)) if on else float("nan"),
                }
            )
    return out


# --------------------------------------------------------------------------- figures
def plot_q0(
    scene: GraspScene, q0: np.ndarray, grasp: tuple[int, int] | None, path: Path, title: str = ""
) -> None:
    """Table 2 picture: candidate points coloured by Q^0 (blue low, red high), approach arrow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = np.asarray(scene.points)
    fig = plt.figure(figsize=(4.5, 4.5))
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=q0, cmap="jet", s=4)
    if grasp is not None:
        p, n = pts[grasp[0]], np.asarray(scene.normals[grasp[0]])
        L = 0.05
        ax.quiver(*(p + L * n), *(-L * n), color="k", linewidth=2)  # approach = -normal
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()
    fig.colorbar(sc, ax=ax, shrink=0.6, label="Q at t = 0")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_fig4(summary: Sequence[dict], path: Path, methods: Sequence[str]) -> None:
    """Fig. 4: success percentage per method and family with Wilson 95 % error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = [f for f in dict.fromkeys(r["family"] for r in summary)]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(fams), 3.4))
    width = 0.8 / max(1, len(methods))
    for k, m in enumerate(methods):
        rows = {r["family"]: r for r in summary if r["method"] == m}
        x = np.array([i for i, f in enumerate(fams) if f in rows], dtype=float)
        r = [rows[f] for f in fams if f in rows]
        rate = np.array([v["rate"] for v in r]) * 100
        err = np.array([[v["rate"] - v["ci_low"], v["ci_high"] - v["rate"]] for v in r]).T * 100
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, rate, width, yerr=err, capsize=2, label=m)
    ax.set_xticks(range(len(fams)), fams)
    ax.set_ylabel("successful grasps (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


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
    check_choice("roll_heuristic", roll_heuristic, ("fewest_collisions", "pca"))


def training_scene(
    *, train_family: str, train_seed: int, n_points: int, n_orient: int, n_demos: int
) -> tuple[GraspScene, list[tuple[int, int]]]:
    """The training object's scene and ``n_demos`` demonstrated (point, roll) grasps.

    One generator seeded with ``train_seed`` draws the object, its view and then the grasps, in
    the order of :func:`run_grasp_experiment`.
    """
    rng = np.random.default_rng(train_seed)
    scene = make_scene(train_family, rng, n_points=n_points, n_orient=n_orient)
    return scene, select_demo_grasps(scene, n_demos, rng)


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
    return gm, metrics


# --------------------------------------------------------------------------- evaluation
def table2_picture(gm: GraspModel, scene: GraspScene, path: Path, title: str, planner=None) -> dict:
    """Plans on ``scene``, draws its points coloured by the t = 0 Q-value into ``path``."""
    ev = evaluate_scene(gm, scene, planner)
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
    test_objects: Sequence[str | Path] = ("mug", "pitcher", "pot", "bucket"),
    n_test_objects: int = 9,
    views_per_object: int = 3,
    n_points: int = 2000,
    n_orient: int = 8,
    seed: int = 0,
    out_dir: str | Path,
    train_scene: GraspScene | None = None,
    train_family: str = "train",
    planner=None,
    mesh_options: Mapping[str, Any] | None = None,
    writer=None,
    progress: bool = True,
    plots: bool = True,
) -> dict:
    """The Fig. 4 protocol: every model plans on the same novel test clouds.

    Test clouds: per test object entry a :class:`numpy.random.SeedSequence` child of
    ``SeedSequence([seed, 7919])``, per object a child of that, ``views_per_object`` scenes per
    object drawn from it. An entry is a family name (a new random instance per object) or a mesh
    file (the same mesh, new views; labelled meshes only are scored, see
    :func:`resolve_test_objects`).

    Args:
        models: method name -> trained model.
        test_objects: family names (:data:`~salnet.envs.grasp.FAMILIES`) or mesh paths.
        n_test_objects, views_per_object: objects per entry and clouds per object.
        n_points, n_orient: candidate points and rolls per test cloud.
        seed: seed of the test set.
        out_dir: where the files are written.
        train_scene, train_family: optional training scene for the Table 2 pictures
            ``q0_<method>_train_<family>.png``.
        planner: the planner (default: alpha-expansion, the paper's), horizon = the MDP's.
        mesh_options: keyword arguments of :func:`~salnet.envs.grasp.load_object` for mesh paths.
        writer: optional SummaryWriter: ``eval/grasp/success/<method>`` (all families),
            ``eval/grasp/<family>/success/<method>``, ``eval/grasp/fig4`` and
            ``eval/grasp/q0/<method>/<family>`` images.
        progress: tqdm bar over test objects.
        plots: write (and log) the PNGs.

    Returns:
        ``{"config", "train", "summary", "episodes", "timing"}``, also saved as ``results.json``.

    Raises:
        ValueError: no models, bad counts, an unknown family or a missing / unusable mesh.
    """
    if not models:
        raise ValueError("evaluate_grasp: expected at least one model")
    check_positive_int("n_test_objects", n_test_objects)
    check_positive_int("views_per_object", views_per_object)
    objects = resolve_test_objects(test_objects, mesh_options)
    methods = list(models)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    if plots and train_scene is not None:
        for m, gm in models.items():
            path = out / f"q0_{safe_name(m)}_train_{safe_name(train_family)}.png"
            table2_picture(gm, train_scene, path, f"{m} (training {train_family})", planner)
            log_image(writer, f"eval/grasp/q0/{m}/train", path)

    jobs = []
    root = np.random.SeedSequence([seed, 7919])
    for fam, fseq in zip(objects, root.spawn(len(objects))):
        jobs.extend((fam, o, oseq) for o, oseq in enumerate(fseq.spawn(n_test_objects)))
    iterator = jobs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(jobs, desc="grasp test objects")
    planner = planner or make_planner("alpha_expansion")
    records: list[dict] = []
    scene_seconds = []
    for fam, o, oseq in iterator:
        if o == 0:
            kind = "family" if isinstance(objects[fam], str) else "mesh"
            logger.info("evaluating test %s %r (%d objects)", kind, fam, n_test_objects)
        rng = np.random.default_rng(oseq)
        obj = make_object(fam, rng) if isinstance(objects[fam], str) else objects[fam]
        for v in range(views_per_object):
            ts = time.perf_counter()
            scene = make_scene(obj, rng, n_points=n_points, n_orient=n_orient)
            scene_seconds.append(time.perf_counter() - ts)
            handle = scene.on_handle
            for m, gm in models.items():
                ev = evaluate_scene(gm, scene, planner)
                q0 = ev["q0"]
                records.append(
                    {
                        "method": m,
                        "family": fam,
                        "object": o,
                        "view": v,
                        **{
                            k: ev[k]
                            for k in (
                                "point",
                                "roll",
                                "success",
                                "on_handle",
                                "build_seconds",
                                "plan_seconds",
                            )
                        },
                        "q0_max": float(np.max(q0)),
                        "q0_handle_mean": _masked_mean(q0, handle),
                        "q0_other_mean": _masked_mean(q0, None if handle is None else ~handle),
                    }
                )
                if plots and o == 0 and v == 0:
                    path = out / f"q0_{safe_name(m)}_{safe_name(fam)}.png"
                    grasp = None if ev["roll"] is None else (ev["point"], ev["roll"])
                    plot_q0(scene, q0, grasp, path, f"{m} ({fam}, test)")
                    log_image(writer, f"eval/grasp/q0/{m}/{fam}", path)

    summary = summarise(records, methods)
    timing = {
        "total_seconds": time.perf_counter() - t_start,
        "scene_seconds_mean": float(np.mean(scene_seconds)),
        **{
            f"{m}_plan_seconds_mean": float(
                np.mean(
                    [r["plan_seconds"] + r["build_seconds"] for r in records if r["method"] == m]
                )
            )
            for m in methods
        },
    }
    config = {
        "test_objects": [str(o) for o in test_objects],
        "n_test_objects": n_test_objects,
        "views_per_object": views_per_object,
        "n_points": n_points,
        "n_orient": n_orient,
        "methods": methods,
        "seed": seed,
        **planner_protocol(planner),
    }
    train_info = {
        m: {**gm.model.summary(), "seconds": gm.train_seconds} for m, gm in models.items()
    }
    paired = paired_comparisons(records, methods)
    result = {
        "config": config,
        "train": train_info,
        "summary": summary,
        "paired": paired,
        "episodes": records,
        "timing": timing,
    }
    write_json(out / "results.json", result, indent=1)
    write_csv(out / "results.csv", summary)
    write_csv(out / "paired.csv", paired)
    write_csv(out / "episodes.csv", records)
    if plots:
        ordered = [r for r in summary if r["family"] != "all"] + [
            r for r in summary if r["family"] == "all"
        ]
        plot_fig4(ordered, out / "fig4.png", methods)
        log_image(writer, "eval/grasp/fig4", out / "fig4.png")
    if writer is not None:
        for r in summary:
            tag = (
                "eval/grasp/success/"
                if r["family"] == "all"
                else f"eval/grasp/{r['family']}/success/"
            )
            writer.add_scalar(tag + r["method"], r["rate"], 0)
        writer.add_scalar("eval/grasp/seconds", timing["total_seconds"], 0)
    logger.info("Fig. 4 success rates (Wilson 95%% CI):\n%s", format_summary(summary))
    return result


def format_summary(summary: Sequence[dict]) -> str:
    """A plain-text table of :func:`summarise` rows."""
    lines = [f"{'method':<8}{'family':<9}{'n':>4}{'succ':>6}{'rate':>7}   95% CI"]
    for r in summary:
        lines.append(
            f"{r['method']:<8}{r['family']:<9}{r['n']:>4}{r['successes']:>6}"
            f"{r['rate']:>7.3f}   [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
        )
    return "\n".join(lines)


def _masked_mean(x: np.ndarray, mask: np.ndarray | None) -> float:
    return float(x[mask].mean()) if mask is not None and mask.any() else float("nan")


#: file suffixes of a mesh manifest (:func:`read_mesh_manifest`).
MANIFEST_SUFFIXES = (".json", ".yaml", ".yml")


def read_mesh_manifest(path: str | Path, name: str = "test_objects") -> list[dict[str, Any]]:
    """The entries of a mesh manifest: a folder of assorted meshes as one list.

    A JSON or YAML file ``{"meshes": [{"path": "cup.obj", "scale": 0.001, "up_axis": "y",
    "labels": "cup.labels.npy"}, ...]}`` (or the list itself); ``path`` is required, every
    other key is optional: ``labels`` (a face-label file, default the sibling
    ``<stem>.labels.npy``; ``null``: unlabelled), ``label`` (the name in the results, default
    the file stem) and any keyword option of :func:`~salnet.envs.grasp.load_object` (``scale``,
    ``up_axis``, ``check_units``), which override ``mesh_options`` for that mesh. Relative paths
    are read from the manifest's folder.

    Returns:
        One dict per mesh: ``path`` and ``labels`` as absolute :class:`Path` s (``labels`` may be
        ``None``), ``label`` and ``options``.

    Raises:
        ValueError: naming the manifest, the entry index and the key, for an unreadable file,
            a missing ``path``, a missing file, an unknown key or a bad option value type.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{name}: mesh manifest {str(path)!r} is not readable ({exc})") from None
    entries = data.get("meshes") if isinstance(data, dict) else data
    if not isinstance(entries, list) or not entries:
        raise ValueError(
            f"{name}: mesh manifest {str(path)!r}: expected a non-empty list under 'meshes' "
            '(e.g. {"meshes": [{"path": "cup.obj", "scale": 0.001}]}), got '
            f"{type(entries).__name__}"
        )
    options = _mesh_defaults()
    known = {"path", "labels", "label", *options}
    out = []
    for i, raw in enumerate(entries):
        where = f"{name}: mesh manifest {str(path)!r}, meshes[{i}]"
        entry = {"path": raw} if isinstance(raw, str) else raw
        if not isinstance(entry, dict) or "path" not in entry:
            raise ValueError(f"{where}: expected a mapping with a 'path' (the mesh file)")
        unknown = sorted(set(entry) - known)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; expected some of {sorted(known)}")
        mesh = (path.parent / str(entry["path"])).resolve()
        if not mesh.is_file():
            raise ValueError(f"{where}.path: {str(mesh)!r} is not a file")
        if "labels" in entry:
            labels = None if entry["labels"] is None else (path.parent / str(entry["labels"]))
            if labels is not None and not labels.is_file():
                raise ValueError(f"{where}.labels: {str(labels)!r} is not a file")
        else:
            labels = mesh_labels_path(mesh)
            labels = labels if labels.is_file() else None
        opts = {}
        for k, v in entry.items():
            if k in options:
                default = options[k]
                ok = isinstance(v, type(default)) or (
                    isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool)
                )
                if not ok:
                    raise ValueError(
                        f"{where}.{k}: expected a {type(default).__name__} like {default!r}, "
                        f"got {v!r}"
                    )
                opts[k] = v
        out.append(
            {
                "path": mesh,
                "labels": labels,
                "label": str(entry.get("label") or mesh.stem),
                "options": opts,
            }
        )
    return out


def _warn_if_lying(obj: GraspObject, text: str, options: Mapping[str, Any], name: str) -> None:
    """Warns when a placed mesh looks as if it lies on its side, naming the fixing option.

    Objects stand on a flat base: after placement the faces pointing down (-z, within 10
    degrees) should hold a good part of the flat area. If another axis direction holds more
    than twice the downward flat area (a y-up export read as z-up puts a mug's base
    sideways), the up axis is probably wrong and the warning names the one that would stand it
    on that base.
    """
    try:
        normals = np.asarray(obj.mesh.face_normals)
        area = np.asarray(obj.mesh.area_faces)
    except AttributeError:
        return
    dirs = {"-z": [0, 0, -1], "x": [-1, 0, 0], "-x": [1, 0, 0], "y": [0, -1, 0], "-y": [0, 1, 0]}
    # flat area whose normal points along -d: the base if "up" were the key's axis
    flat = {
        k: float(area[normals @ np.asarray(d) > np.cos(np.radians(10))].sum())
        for k, d in dirs.items()
    }
    best = max((k for k in dirs if k != "-z"), key=flat.get)
    if flat[best] > 2.0 * flat["-z"] and flat[best] > 0.05 * float(area.sum()):
        logger.warning(
            "%s: mesh %r may lie on its side with up_axis=%r: %.0f %% of its flat area faces "
            "sideways, %.0f %% down; if the file is %s-up (most OBJ / glTF exports are y-up), "
            "pass up_axis: %s in its manifest entry or env.eval.mesh_options.up_axis=%s",
            name,
            text,
            str(options.get("up_axis", "z")),
            100 * flat[best] / float(area.sum()),
            100 * flat["-z"] / float(area.sum()),
            best,
            best,
            best,
        )


def _load_test_mesh(
    mesh: Path, labels: Path | None, options: Mapping[str, Any], name: str, via: str
) -> GraspObject:
    text = str(mesh)
    face_part = _read_face_labels(labels, name) if labels is not None else None
    try:
        obj = load_object(mesh, face_part, **dict(options))
    except Exception as exc:  # trimesh raises anything (IndexError, ...) on garbage
        if isinstance(exc, MemoryError):
            raise
        source = f" with labels {str(labels)!r}" if face_part is not None else ""
        hint = ""
        if "scale=" in str(exc) or "up_axis" in str(exc):
            hint = f"; set it with {via}"
        raise ValueError(f"{name}: mesh {text!r}{source} could not be used ({exc}){hint}") from None
    if not obj.has_labels:
        logger.warning(
            "%s: mesh %r has no handle labels (no %s), so it is planned on but not scored",
            name,
            text,
            mesh_labels_path(mesh).name if labels is None else str(labels),
        )
    _warn_if_lying(obj, text, options, name)
    return obj


def resolve_test_objects(
    test_objects: Sequence[str | Path],
    mesh_options: Mapping[str, Any] | None = None,
    name: str = "test_objects",
) -> dict[str, str | GraspObject]:
    """Label -> family name or loaded mesh, for every test object entry (checked up front).

    An entry that is one of :data:`~salnet.envs.grasp.FAMILIES` stays a family (a new random
    instance per test object); a ``.json`` / ``.yaml`` file is a mesh manifest
    (:func:`read_mesh_manifest`: a folder of assorted meshes, each with its own scale, up axis
    and labels, as one entry); anything else must be an existing mesh file, loaded once with
    :func:`~salnet.envs.grasp.load_object` and ``mesh_options`` (its label: the file stem).

    Ground truth for a mesh file comes from a sibling **face-label file**
    ``<mesh stem>.labels.npy`` (see :func:`mesh_labels_path`; e.g. ``cup.labels.npy`` beside
    ``cup.obj``): an integer array with one entry per face of the file, 0 body and 1 handle,
    passed to ``load_object(face_part=...)``, which derives the handle axes locally from the
    labelled faces (no centrelines needed). Without it the mesh is planned on but not scored
    (a warning says so). A mesh that looks as if it lies on its side (much wider than tall with
    ``up_axis=z``) is warned about with the fixing option.

    Raises:
        ValueError: for an empty list, an unknown family / missing file (naming it and the
            known families), a bad manifest, a mesh that does not load (naming the option that
            fixes a unit or axis error), an unreadable or wrong-length label file (naming it),
            or two entries with the same label.
    """
    if not test_objects:
        raise ValueError(f"{name}: expected at least one family name or mesh path")
    out: dict[str, str | GraspObject] = {}
    base = dict(mesh_options or {})

    def add(label: str, obj) -> None:
        if label in out:
            raise ValueError(f"{name}: two entries named {label!r}")
        out[label] = obj

    for entry in test_objects:
        text = str(entry)
        if text in FAMILIES:
            add(text, text)
            continue
        path = Path(text)
        if not path.is_file():
            raise ValueError(
                f"{name}: {text!r} is neither a known family {sorted(FAMILIES)} "
                "nor an existing mesh file or mesh manifest (.json / .yaml)"
            )
        if path.suffix.lower() in MANIFEST_SUFFIXES:
            for i, m in enumerate(read_mesh_manifest(path, name)):
                obj = _load_test_mesh(
                    m["path"],
                    m["labels"],
                    {**base, **m["options"]},
                    name,
                    f"'scale' / 'up_axis' in meshes[{i}] of {str(path)!r}",
                )
                add(m["label"], obj)
            continue
        labels = mesh_labels_path(path)
        obj = _load_test_mesh(
            path,
            labels if labels.is_file() else None,
            base,
            name,
            "env.eval.mesh_options.scale / env.eval.mesh_options.up_axis (or a mesh manifest)",
        )
        add(path.stem, obj)
    return out


def mesh_labels_path(mesh_path: str | Path) -> Path:
    """The face-label file of a mesh file: ``<dir>/<stem>.labels.npy`` (``cup.obj`` ->
    ``cup.labels.npy``), read by :func:`resolve_test_objects`."""
    path = Path(mesh_path)
    return path.with_name(f"{path.stem}.labels.npy")


def _read_face_labels(path: Path, name: str) -> np.ndarray:
    """A face-label file as a 1-D integer array (values are checked by ``load_object``)."""
    try:
        labels = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(
            f"{name}: face-label file {str(path)!r} is not a readable .npy array ({exc})"
        ) from None
    if labels.ndim != 1 or not (
        np.issubdtype(labels.dtype, np.integer) or np.issubdtype(labels.dtype, np.bool_)
    ):
        raise ValueError(
            f"{name}: face-label file {str(path)!r}: expected a 1-D integer array "
            f"(0 body, 1 handle per face), got dtype {labels.dtype} shape "
            f"{labels.shape}"
        )
    return labels.astype(np.int64)


# --------------------------------------------------------------------------- plug-in
def _mesh_defaults() -> dict[str, Any]:
    """The scalar keyword-only options of :func:`~salnet.envs.grasp.load_object` with their
    defaults (their one home), so ``env.eval.mesh_options.scale=0.01`` is a plain override."""
    import inspect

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
    mesh_options: dict[str, Any] = field(default_factory=_mesh_defaults)
    n_test_objects: int = 9
    views_per_object: int = 3
    methods: list[str] = field(default_factory=lambda: list(GRASP_METHODS))
    l2: float = 1e-2
    max_iter: int = 200
    plots: bool = True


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


class GraspEnv(ExperimentEnv):
    """The grasp plug-in: trains on one object, evaluates Fig. 4 on novel clouds."""

    name = "grasp"
    Config = GraspConfig
    methods = GRASP_METHODS
    trains_untrained_models = True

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
        if method == "mce_irl":
            raise ValueError(
                "env=grasp: method 'mce_irl' is not supported; expected one of "
                f"{GRASP_METHODS}. MCE IRL needs trajectories through a stationary MDP; the grasp "
                "MDP is layered (horizon 3) and the paper compares SAL with MaxEnt, AMN and logreg"
            )
        super().validate(method=method)
        c, e = self.config, self.config.eval
        check_choice("env.train_family", c.train_family, FAMILIES)
        for key in ("n_points", "n_orient", "k_points", "n_demos"):
            check_positive_int(f"env.{key}", getattr(c, key))
        try:
            check_grasp_options(k_orient=c.k_orient, roll_heuristic=c.roll_heuristic)
        except ValueError as exc:
            raise ValueError(f"env.{exc}") from None
        for key in ("n_test_objects", "views_per_object", "max_iter"):
            check_positive_int(f"env.eval.{key}", getattr(e, key))
        if not e.methods:
            raise ValueError("env.eval.methods: expected at least one method")
        for m in e.methods:
            check_choice("env.eval.methods", m, GRASP_METHODS)
        resolve_test_objects(e.test_objects, e.mesh_options, name="env.eval.test_objects")

    def _scene(self):
        c = self.config
        return training_scene(
            train_family=c.train_family,
            train_seed=c.train_seed,
            n_points=c.n_points,
            n_orient=c.n_orient,
            n_demos=c.n_demos,
        )

    def _train(self, method: str, scene, grasps, *, l2: float, max_iter: int, writer=None):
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
        )

    def train(self, *, method, trainer, planner, seed, out_dir, writer=None):
        c = self.config
        scene, grasps = self._scene()
        gm, metrics = self._train(
            method.name, scene, grasps, l2=method.l2, max_iter=trainer.max_iter, writer=writer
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

    def untrained_models(self, weights) -> dict[str, Any]:
        if weights.reward is not None:
            raise ValueError(
                "env=grasp: weights.reward does not apply (kernel rewards); give "
                "checkpoints=[...] or nothing (retrain env.eval.methods)"
            )
        return self.retrain()

    def retrain(self) -> dict[str, GraspModel]:
        """``env.eval.methods`` trained deterministically on the training object (the same
        models as ``train.py env=grasp`` with ``method.l2 = env.eval.l2``)."""
        scene, grasps = self._scene()
        e = self.config.eval
        return {
            m: self._train(m, scene, grasps, l2=e.l2, max_iter=e.max_iter)[0]
            for m in dict.fromkeys(e.methods)
        }

    def evaluate(self, models, *, planner, seed, out_dir, writer=None, progress=True):
        c, e = self.config, self.config.eval
        scene = self._scene()[0] if e.plots else None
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

    def save(self, path, model, *, config=None):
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

    def load(self, path):
        model, payload = load_checkpoint(path, env=self.name, with_payload=True)
        x = payload["extras"]
        try:
            transform = tuple(np.asarray(v, dtype=np.float64) for v in x["eig_transform"])
            return GraspModel(
                model.method,
                model,
                transform,
                float(x["train_seconds"]),
                int(x["k_points"]),
                str(x["roll_heuristic"]),
                int(x["k_orient"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"checkpoint {str(path)!r}: grasp extras unusable ({type(exc).__name__}: {exc})"
            ) from None


register_env(GraspEnv)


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
    writer=None,
    progress: bool = True,
    n_points: int = 2000,
    n_demos: int = 6,
    roll_heuristic: str = "fewest_collisions",
    plots: bool = True,
    max_iter: int = 200,
) -> dict:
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
    scene = env._scene()[0] if plots else None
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
