"""The Fig. 4 protocol of section 4.2: every trained model plans on the same novel test clouds
and its executed grasp is scored against the scene's ground truth.

Boularias, Kroemer & Peters (2012), section 4.2: "For testing, we compared SAL with MaxEnt IRL,
AMN and Logistic Regression". At test time every method plans with alpha-expansion over the
MDP's horizon (3); for ``amn`` / ``logreg`` the label MDP is planned, the grasp point is the
grasp-labelled point of largest R1 (none: "no grasp") and the roll is chosen by
:func:`~salnet.envs.grasp.roll_heuristic`.

Scoring: the executed grasp is the greedy trajectory from s0 under the planned non-stationary
policy (:meth:`GraspMDP.greedy_grasp`); a restart at t = 1 or t = 2 counts as a failure ("no
grasp"); otherwise success is read from the scene's ground-truth table. Rates come with Wilson
95 % intervals, paired comparisons on the common clouds with the exact McNemar test
(:mod:`salnet.experiments.stats`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from salnet.checks import check_positive_int
from salnet.envs.grasp.heuristics import roll_heuristic
from salnet.envs.grasp.mdp import LabelMDP, build_grasp_mdp, build_label_mdp
from salnet.envs.grasp.objects import GraspObject, make_object
from salnet.envs.grasp.scene import GraspScene, make_scene
from salnet.experiments.grasp.config import SEQUENTIAL_METHODS
from salnet.experiments.grasp.meshes import resolve_test_objects
from salnet.experiments.grasp.report import log_image, plot_fig4, plot_q0
from salnet.experiments.grasp.train import GraspModel
from salnet.experiments.registry import planner_protocol
from salnet.experiments.runs import safe_name, write_csv, write_json
from salnet.experiments.stats import mcnemar_exact, wilson_interval
from salnet.planning import Planner, make_planner, planner_inputs

logger = logging.getLogger(__name__)

__all__ = [
    "TEST_SEED_SALT",
    "SceneDraw",
    "evaluate_grasp",
    "evaluate_scene",
    "format_summary",
    "iter_test_scenes",
    "paired_comparisons",
    "summarise",
    "table2_picture",
]

#: the test clouds are drawn from ``SeedSequence([seed, TEST_SEED_SALT])``.
TEST_SEED_SALT = 7919


@dataclass(frozen=True)
class SceneDraw:
    """One test cloud of the Fig. 4 protocol.

    Attributes:
        family: the test object entry's label (a family name or a mesh label).
        object: the object's index within the entry.
        view: the view's index within the object.
        scene: the test scene.
        seconds: wall seconds spent building the scene.
    """

    family: str
    object: int
    view: int
    scene: GraspScene
    seconds: float


def iter_test_scenes(
    objects: Mapping[str, str | GraspObject],
    *,
    n_test_objects: int,
    views_per_object: int,
    n_points: int = 2000,
    n_orient: int = 8,
    seed: int = 0,
    progress: bool = False,
) -> Iterator[SceneDraw]:
    """The Fig. 4 test clouds, in protocol order.

    Per test object entry a :class:`numpy.random.SeedSequence` child of
    ``SeedSequence([seed, 7919])``, per object a child of that; one generator per object draws
    the object (a family: a new random instance; a mesh: the loaded mesh itself) and then its
    ``views_per_object`` scenes.

    Args:
        objects: label -> family name or loaded mesh (:func:`resolve_test_objects`).
        n_test_objects, views_per_object: objects per entry and clouds per object.
        n_points, n_orient: candidate points and rolls per cloud.
        seed: seed of the test set.
        progress: a tqdm bar over the test objects.

    Yields:
        One :class:`SceneDraw` per cloud, entry by entry, object by object, view by view.
    """
    jobs: list[tuple[str, int, np.random.SeedSequence]] = []
    root = np.random.SeedSequence([seed, TEST_SEED_SALT])
    for fam, fseq in zip(objects, root.spawn(len(objects)), strict=False):
        jobs.extend((fam, o, oseq) for o, oseq in enumerate(fseq.spawn(n_test_objects)))
    iterator: Any = jobs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(jobs, desc="grasp test objects")
    for fam, o, oseq in iterator:
        entry = objects[fam]
        if o == 0:
            kind = "family" if isinstance(entry, str) else "mesh"
            logger.info("evaluating test %s %r (%d objects)", kind, fam, n_test_objects)
        rng = np.random.default_rng(oseq)
        obj = make_object(entry, rng) if isinstance(entry, str) else entry
        for v in range(views_per_object):
            ts = time.perf_counter()
            scene = make_scene(obj, rng, n_points=n_points, n_orient=n_orient)
            yield SceneDraw(fam, o, v, scene, time.perf_counter() - ts)


def evaluate_scene(
    gm: GraspModel, scene: GraspScene, planner: Planner | None = None
) -> dict[str, Any]:
    """Plans on one test scene and scores the executed grasp.

    Returns:
        ``{"point", "roll" (None: no grasp), "success" (bool), "on_handle" (bool or None),
        "q0" (N,) t = 0 Q-values over points, "plan_seconds", "build_seconds"}``.
    """
    planner = planner or make_planner("alpha_expansion")
    t0 = time.perf_counter()
    if gm.method in SEQUENTIAL_METHODS:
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
    if gm.method in SEQUENTIAL_METHODS:
        q0 = g.q0(values)
        grasp = g.greedy_grasp(policy)
    else:
        q0 = values[0]
        chosen = policy[0] == LabelMDP.GRASP
        if chosen.any():
            r1 = reward.cpu().numpy()[
                mdp.pair_index(np.arange(lab.n_points), np.ones(lab.n_points, np.int64)).numpy()
            ]
            best = int(np.flatnonzero(chosen)[np.argmax(r1[chosen])])
            grasp = (best, roll_heuristic(scene, best, gm.roll_heuristic))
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
    records: Sequence[dict[str, Any]], methods: Sequence[str], reference: str = "sal"
) -> list[dict[str, Any]]:
    """``reference`` against every other method on the *same* test clouds (exact McNemar test).

    Every method is evaluated on identical clouds, so per-cloud pairs are far more informative
    than two overlapping Wilson intervals. With ``b`` the clouds only ``reference`` solves and
    ``c`` those only the other method solves, the two-sided exact McNemar p-value is the binomial
    test of ``b`` successes in ``b + c`` trials at 1/2. Clouds without ground truth are skipped.

    Returns:
        One row per other method: ``reference``, ``method``, ``n`` paired clouds, ``only_ref``
        (b), ``only_other`` (c), ``rate_difference`` ((b - c) / n) and ``p_value``.
    """

    def by_cloud(m: str) -> dict[tuple[Any, Any, Any], bool]:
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


def summarise(records: Sequence[dict[str, Any]], methods: Sequence[str]) -> list[dict[str, Any]]:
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


def table2_picture(
    gm: GraspModel, scene: GraspScene, path: Path, title: str, planner: Planner | None = None
) -> dict[str, Any]:
    """Plans on ``scene``, draws its points coloured by the t = 0 Q-value into ``path``."""
    ev = evaluate_scene(gm, scene, planner)
    grasp = None if ev["roll"] is None else (ev["point"], ev["roll"])
    plot_q0(scene, ev["q0"], grasp, path, title)
    return ev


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
    planner: Planner | None = None,
    mesh_options: Mapping[str, Any] | None = None,
    writer: Any = None,
    progress: bool = True,
    plots: bool = True,
) -> dict[str, Any]:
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
    planner = planner or make_planner("alpha_expansion")
    records: list[dict[str, Any]] = []
    scene_seconds = []
    for draw in iter_test_scenes(
        objects,
        n_test_objects=n_test_objects,
        views_per_object=views_per_object,
        n_points=n_points,
        n_orient=n_orient,
        seed=seed,
        progress=progress,
    ):
        scene_seconds.append(draw.seconds)
        for m, gm in models.items():
            ev = evaluate_scene(gm, draw.scene, planner)
            records.append(_episode_record(m, draw, ev))
            if plots and draw.object == 0 and draw.view == 0:
                path = out / f"q0_{safe_name(m)}_{safe_name(draw.family)}.png"
                grasp = None if ev["roll"] is None else (ev["point"], ev["roll"])
                plot_q0(draw.scene, ev["q0"], grasp, path, f"{m} ({draw.family}, test)")
                log_image(writer, f"eval/grasp/q0/{m}/{draw.family}", path)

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
    _write_results(out, result, methods, writer=writer, plots=plots)
    logger.info("Fig. 4 success rates (Wilson 95%% CI):\n%s", format_summary(summary))
    return result


_EPISODE_KEYS = ("point", "roll", "success", "on_handle", "build_seconds", "plan_seconds")


def _episode_record(method: str, draw: SceneDraw, ev: Mapping[str, Any]) -> dict[str, Any]:
    """One row of ``episodes``: the cloud, the executed grasp and Q^0 summaries."""
    q0, handle = ev["q0"], draw.scene.on_handle
    return {
        "method": method,
        "family": draw.family,
        "object": draw.object,
        "view": draw.view,
        **{k: ev[k] for k in _EPISODE_KEYS},
        "q0_max": float(np.max(q0)),
        "q0_handle_mean": _masked_mean(q0, handle),
        "q0_other_mean": _masked_mean(q0, None if handle is None else ~handle),
    }


def _write_results(
    out: Path, result: Mapping[str, Any], methods: Sequence[str], *, writer: Any, plots: bool
) -> None:
    """``results.json`` and the CSVs, Fig. 4 and the writer's scalars of :func:`evaluate_grasp`."""
    summary = result["summary"]
    write_json(out / "results.json", result, indent=1)
    write_csv(out / "results.csv", summary)
    write_csv(out / "paired.csv", result["paired"])
    write_csv(out / "episodes.csv", result["episodes"])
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
        writer.add_scalar("eval/grasp/seconds", result["timing"]["total_seconds"], 0)


def format_summary(summary: Sequence[dict[str, Any]]) -> str:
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
