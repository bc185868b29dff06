"""Grasping unknown objects: training, testing and the figures of section 4.2 (Table 2, Fig. 4).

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

import csv
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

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
from salnet.envs.grasp.objects import make_object
from salnet.envs.grasp.scene import GraspScene, make_scene
from salnet.learning import Demonstration, LearnedModel, learn
from salnet.model.kernels import FeatureBlockReward, KernelReward, unique_rows
from salnet.planning import make_planner

logger = logging.getLogger(__name__)

__all__ = [
    "GRASP_METHODS",
    "GraspModel",
    "evaluate_scene",
    "paired_comparisons",
    "plot_fig4",
    "plot_q0",
    "roll_heuristic",
    "run_grasp_experiment",
    "stage_reward_model",
    "summarise",
    "train_grasp_method",
    "wilson_interval",
]

GRASP_METHODS = ("sal", "maxent", "amn", "logreg")
_SEQUENTIAL = ("sal", "maxent")


# --------------------------------------------------------------------------- statistics
def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % for the default z).

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = successes / n``.

    Raises:
        ValueError: unless ``0 <= successes <= n`` and ``n >= 1``.
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: expected 0 <= successes <= n, n >= 1; got {successes}/{n}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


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
    for cols, gate, kernel, params in ((EIG, GATE1, "quadratic", {"c": c}),
                                       (BITS, GATE2, "hamming", None))[: 2 if r2 else 1]:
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

    Raises:
        ValueError: unknown method or heuristic, missing ground truth, bad grasps.
    """
    if method not in GRASP_METHODS:
        raise ValueError(f"method: expected one of {GRASP_METHODS}, got {method!r}")
    if roll_heuristic not in ("fewest_collisions", "pca"):
        raise ValueError(f"roll_heuristic: expected 'fewest_collisions' or 'pca', got {roll_heuristic!r}")
    eig = np.asarray(scene.eigenvalues, dtype=np.float64)
    transform = (eig.mean(0), np.maximum(eig.std(0), 1e-9))
    start = time.perf_counter()
    if method in _SEQUENTIAL:
        g = build_grasp_mdp(scene, k_points=k_points, k_orient=k_orient, eig_transform=transform)
        demos = grasp_demonstrations(g, grasps)
        reward = stage_reward_model(g.mdp, demos, c=kernel_c)
        model = learn(g.mdp, demos, method=method, reward_model=reward, l2=l2,
                      max_iter=max_iter, check_separable=False)
    else:
        if scene.success is None:
            raise ValueError(f"{method}: the training scene needs ground truth (success table)")
        lab = build_label_mdp(scene, k_points=k_points, eig_transform=transform)
        labels = np.asarray(scene.success).any(1).astype(np.int64)  # 1 = grasp
        demo = Demonstration.full(lab.mdp, labels)
        reward = stage_reward_model(lab.mdp, [demo], r2=False, c=kernel_c)
        model = learn(lab.mdp, demo, method=method, reward_model=reward, l2=l2,
                      max_iter=max_iter, check_separable=False)
    seconds = time.perf_counter() - start
    logger.info("%s trained in %.2f s: %s", method, seconds, model.summary())
    return GraspModel(method, model, transform, seconds, k_points, roll_heuristic, k_orient)


def roll_heuristic(scene: GraspScene, point: int, rule: str = "fewest_collisions",
                   *, radius: float = 0.015) -> int:
    """Roll chosen by the classification baselines at ``point``.

    ``"fewest_collisions"``: the roll with the fewest collision bits (ties: lowest roll).
    ``"pca"``: the roll whose closing axis is most orthogonal to the largest-variance direction
    of the cloud within ``radius`` of the point.
    """
    if rule not in ("fewest_collisions", "pca"):
        raise ValueError(f"roll_heuristic: unknown rule {rule!r}; expected 'fewest_collisions' or 'pca'")
    n = len(scene.points)
    if isinstance(point, bool) or not 0 <= int(point) < n:
        raise ValueError(f"roll_heuristic: point {point!r} outside the scene's [0, {n})")
    if rule == "fewest_collisions":
        return int(np.argmin(np.asarray(scene.collision[point]).sum(1)))
    _, vecs, _ = local_pca(np.asarray(scene.points[point : point + 1]), radius,
                           support=np.asarray(scene.cloud))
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
        g = build_grasp_mdp(scene, k_points=gm.k_points, k_orient=gm.k_orient,
                            eig_transform=gm.eig_transform)
        mdp = g.mdp
    else:
        lab = build_label_mdp(scene, k_points=gm.k_points, eig_transform=gm.eig_transform)
        mdp = lab.mdp
    t1 = time.perf_counter()
    with torch.no_grad():
        reward = gm.model.reward_of(mdp)
        w = gm.model.edge_weights_of(mdp)
        clipped = bool(mdp.num_edges and float(w.min()) < 0)
        w = w.clamp(min=0.0)  # the Potts planners need w >= 0; flagged in the record
    plan = planner.plan(mdp, reward, w, horizon=mdp.horizon)
    values, policy = plan.values.cpu().numpy(), plan.policy.cpu().numpy()
    if gm.method in _SEQUENTIAL:
        q0 = g.q0(values)
        grasp = g.greedy_grasp(policy)
    else:
        q0 = values[0]
        chosen = policy[0] == LabelMDP.GRASP
        if chosen.any():
            r1 = reward.cpu().numpy()[mdp.pair_index(np.arange(lab.n_points),
                                                     np.ones(lab.n_points, np.int64)).numpy()]
            point = int(np.flatnonzero(chosen)[np.argmax(r1[chosen])])
            grasp = (point, roll_heuristic(scene, point, gm.roll_heuristic))
        else:
            grasp = None
    t2 = time.perf_counter()
    point, roll = (None, None) if grasp is None else grasp
    # unknown ground truth (a user mesh without labels): None, excluded from success rates
    success = None if scene.success is None else bool(grasp is not None and scene.success[point, roll])
    handle = None
    if grasp is not None and scene.on_handle is not None:
        handle = bool(scene.on_handle[point])
    return {"point": point, "roll": roll, "success": success, "on_handle": handle, "q0": q0,
            "build_seconds": t1 - t0, "plan_seconds": t2 - t1, "edge_weights_clipped": clipped}


def paired_comparisons(records: Sequence[dict], methods: Sequence[str], reference: str = "sal"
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
    from scipy.stats import binomtest

    def by_cloud(m):
        return {(r["family"], r["object"], r["view"]): r["success"] for r in records
                if r["method"] == m and r["success"] is not None}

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
        p = binomtest(b, b + c, 0.5).pvalue if b + c else 1.0
        rows.append({"reference": reference, "method": m, "n": len(keys), "only_ref": b,
                     "only_other": c, "rate_difference": (b - c) / len(keys) if keys else float("nan"),
                     "p_value": float(p)})
    return rows


def summarise(records: Sequence[dict], methods: Sequence[str]) -> list[dict]:
    """Success rate per method and family (plus ``"all"``) with Wilson 95 % intervals."""
    out = []
    families = sorted({r["family"] for r in records})
    for m in methods:
        for fam in [*families, "all"]:
            rs = [r for r in records if r["method"] == m and (fam == "all" or r["family"] == fam)
                  and r["success"] is not None]  # unlabelled objects carry no ground truth
            if not rs:
                continue
            k, n = sum(r["success"] for r in rs), len(rs)
            lo, hi = wilson_interval(k, n)
            on = [r["on_handle"] for r in rs if r["on_handle"] is not None]
            out.append({"method": m, "family": fam, "n": n, "successes": k, "rate": k / n,
                        "ci_low": lo, "ci_high": hi,
                        "no_grasp": sum(r["roll"] is None for r in rs),
                        "on_handle_rate": (sum(on) / len(on)) if on else float("nan")})
    return out


# --------------------------------------------------------------------------- figures
def plot_q0(scene: GraspScene, q0: np.ndarray, grasp: tuple[int, int] | None, path: Path,
            title: str = "") -> None:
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
    fig.savefig(path, dpi=110, bbox_inches="tight")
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
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


# --------------------------------------------------------------------------- experiment
def run_grasp_experiment(
    *,
    train_family: str = "mug",
    train_seed: int = 0,
    test_families: Sequence[str] = ("mug", "pitcher", "pot", "bucket"),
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
    roll_heuristic_rule: str = "fewest_collisions",
    plots: bool = True,
    max_iter: int = 200,
) -> dict:
    """Trains every method on one object and tests on novel clouds (Table 2, Fig. 4).

    Args:
        train_family: family of the single training object (generated from ``train_seed``).
        train_seed: seed of the training object, its view and the demonstrations.
        test_families: families of the test objects (novel instances; the training family may
            appear, its instances are drawn from other seeds).
        n_test_objects: objects per test family.
        views_per_object: camera poses (clouds) per test object.
        methods: subset of :data:`GRASP_METHODS`.
        l2: prior strength.
        seed: seed of the test set.
        out_dir: where ``results.json``, ``results.csv`` (summary), ``episodes.csv``,
            ``fig4.png`` and ``q0_<method>_<object>.png`` are written.
        writer: optional SummaryWriter (tags ``grasp/success/<method>``, ``grasp/train_s``).
        progress: tqdm progress bar over test clouds.
        n_points: candidate points per cloud (2000, the scene default; an episode with all
            four methods takes about 0.8 s on 2 CPU cores, see bench/bench_grasp_episode.py).
        n_demos: demonstrated trajectories (paper: 6).
        roll_heuristic_rule: roll heuristic of ``amn`` / ``logreg``.
        plots: write the PNGs.
        max_iter: L-BFGS iterations per method.

    Returns:
        ``{"config", "train", "summary" (list of rows), "episodes" (list of records),
        "timing"}``, also saved as ``results.json``.

    Raises:
        ValueError: on unknown methods or families (from the scene layer), bad counts.
    """
    bad = [m for m in methods if m not in GRASP_METHODS]
    if bad or not methods:
        raise ValueError(f"methods: expected a non-empty subset of {GRASP_METHODS}, got {methods}")
    if n_test_objects < 1 or views_per_object < 1:
        raise ValueError(f"n_test_objects and views_per_object must be >= 1, got "
                         f"{n_test_objects}, {views_per_object}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = {"train_family": train_family, "train_seed": train_seed,
                  "test_families": list(test_families), "n_test_objects": n_test_objects,
                  "views_per_object": views_per_object, "methods": list(methods), "l2": l2, "seed": seed,
                  "n_points": n_points, "n_demos": n_demos, "roll_heuristic": roll_heuristic_rule}
    t_start = time.perf_counter()
    train_rng = np.random.default_rng(train_seed)
    train_scene = make_scene(train_family, train_rng, n_points=n_points)
    grasps = select_demo_grasps(train_scene, n_demos, train_rng)
    models = {m: train_grasp_method(m, train_scene, grasps, l2=l2, max_iter=max_iter,
                                    roll_heuristic=roll_heuristic_rule) for m in methods}
    train_info = {"grasps": grasps, **{m: {**gm.model.summary(), "seconds": gm.train_seconds}
                                       for m, gm in models.items()}}
    if plots:  # Table 2 picture of the training object
        for m, gm in models.items():
            ev = evaluate_scene(gm, train_scene)
            plot_q0(train_scene, ev["q0"], None if ev["roll"] is None else (ev["point"], ev["roll"]),
                    out / f"q0_{m}_train_{train_family}.png", f"{m} (training {train_family})")

    # test clouds: seeds independent of the training object (a different SeedSequence entropy)
    jobs = []
    root = np.random.SeedSequence([seed, 7919])
    fam_seqs = root.spawn(len(test_families))
    for fam, fseq in zip(test_families, fam_seqs):
        for o, oseq in enumerate(fseq.spawn(n_test_objects)):
            jobs.append((fam, o, oseq))
    planner = make_planner("alpha_expansion")
    records: list[dict] = []
    scene_seconds = []
    iterator = jobs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(jobs, desc="grasp test objects")
    for fam, o, oseq in iterator:
        obj_rng = np.random.default_rng(oseq)
        obj = make_object(fam, obj_rng)
        for v in range(views_per_object):
            ts = time.perf_counter()
            scene = make_scene(obj, obj_rng, n_points=n_points)
            scene_seconds.append(time.perf_counter() - ts)
            for m, gm in models.items():
                ev = evaluate_scene(gm, scene, planner)
                rec = {"method": m, "family": fam, "object": o, "view": v,
                       **{k: ev[k] for k in ("point", "roll", "success", "on_handle",
                                             "build_seconds", "plan_seconds")},
                       "q0_max": float(np.max(ev["q0"])),
                       "q0_handle_mean": (float(ev["q0"][scene.on_handle].mean())
                                          if scene.on_handle is not None and scene.on_handle.any()
                                          else float("nan")),
                       "q0_other_mean": (float(ev["q0"][~scene.on_handle].mean())
                                         if scene.on_handle is not None and (~scene.on_handle).any()
                                         else float("nan"))}
                records.append(rec)
                if plots and o == 0 and v == 0:
                    plot_q0(scene, ev["q0"], None if ev["roll"] is None else (ev["point"], ev["roll"]),
                            out / f"q0_{m}_{fam}.png", f"{m} ({fam}, test)")
    summary = summarise(records, methods)
    timing = {"total_seconds": time.perf_counter() - t_start,
              "scene_seconds_mean": float(np.mean(scene_seconds)),
              **{f"{m}_plan_seconds_mean": float(np.mean([r["plan_seconds"] + r["build_seconds"]
                                                          for r in records if r["method"] == m]))
                 for m in methods}}
    paired = paired_comparisons(records, methods)
    result = {"config": config, "train": train_info, "summary": summary, "paired": paired,
              "episodes": records, "timing": timing}
    (out / "results.json").write_text(json.dumps(result, indent=1, default=json_default))
    write_csv(out / "results.csv", summary)
    write_csv(out / "paired.csv", paired)
    write_csv(out / "episodes.csv", records)
    if plots:
        plot_fig4([r for r in summary if r["family"] != "all"] + [r for r in summary if r["family"] == "all"],
                  out / "fig4.png", list(methods))
    if writer is not None:
        for r in summary:
            if r["family"] == "all":
                writer.add_scalar(f"grasp/success/{r['method']}", r["rate"], 0)
        for m, gm in models.items():
            writer.add_scalar(f"grasp/train_s/{m}", gm.train_seconds, 0)
    for r in summary:
        if r["family"] == "all":
            logger.info("%-7s success %.3f [%.3f, %.3f] (n=%d)", r["method"], r["rate"],
                        r["ci_low"], r["ci_high"], r["n"])
    return result


def json_default(x):
    """``json.dumps(default=...)`` for numpy scalars and arrays."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_csv(path: Path, rows: Sequence[dict]) -> None:
    """Writes dict rows (keys of the first row as the header); an empty file for no rows."""
    if not rows:
        path.write_text("")
        return
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
