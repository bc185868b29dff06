"""Plans that survive feature noise: ``planner=robust`` against each learner's own greedy plan.

Issue 20. Every learner is trained once on the clean training task (the library's defaults),
then planned on test tasks with test-time feature noise and scored by the **exact** expected
true return of the plan (no Monte Carlo error; the only randomness is the noise draw, shared by
every row: paired differences over the same draws). Rows per learner ``L``:

* ``L greedy``: ``(c, k) = (0, 1)``, the learned reward planned without structure;
* ``L a2``: ``(1, 1)``, the learned edge weights at full strength (Algorithm 2; SAL only);
* ``L robust-edge``: :class:`salnet.planning.RobustPlanner` choosing ``c`` only (``k = 1``);
* ``L robust-temp``: choosing ``k`` only (``c = 0``);
* ``L robust``: choosing ``(c, k)`` over the default grid {0, 0.1, 0.3, 1} x {1, 0.5, 0.3, 0.15}
  (the default coordinate search, ``rule="mean"``), planned with ``adaptive=False`` (the choice
  on every test task; every row but ``robust-adaptive`` plans so);
* ``L robust-clean``: the same with ``clean_tolerance=CLEAN_TAU`` (no candidate losing more than
  0.01 per start state to (0, 1) on the clean training task);
* ``L robust-lcb``: the same with ``rule="lcb"`` (the best lower bound, gain - 2 s.e., of the
  paired gain over (0, 1) on the validation copies);
* ``L robust-adaptive``: the ``robust`` fit planned with ``adaptive=True`` (the planner's
  default): a test task whose noise level, estimated from its features under the declared noise
  model (``NoiseModel.estimate_level`` against the training task), is nearest to 0 among {0} +
  the validation levels is planned with (0, 1) (``adaptive_planned_greedy``: the fraction of
  draws per cell where that changed the plan);
* ``L robust-race``: the same search with racing over the validation draws (``race_z`` =
  :data:`salnet.planning.robust.RACE_Z`).

The robust rows are fitted on noised copies of the *training* task under the declared noise
model at levels {0.4, 0.6, 0.8, 1.0} (``--val-draws`` copies each), seeds from
``salnet.planning.robust.validation_key`` (never an evaluation seed), scored by the model's own
clean reward (no true reward is used). The split robust-edge / robust-temp / robust tells which
part of a gain is the edge term and which the temperature.

Environments:

* ``grid``: the Fig. 2 protocol (:mod:`salnet.experiments.gridworld`): training map ``train``,
  test maps ``test1`` / ``test2`` (and, as ``grid_random_maps``, ``--random-maps`` random 10x25
  layouts with two bad regions, :func:`salnet.envs.gridworld.random_layout`, seeds [20, i]; the
  same models and robust fits), noise :class:`salnet.envs.noise.GridworldNoise` (U[0, 0.2]
  on a fraction p of the free cells; the evaluation draws of ``noise_draw``), trials from free
  cells, Algorithm 2 over 50 steps with gamma = 1. Learners SAL, MaxEnt, MCE IRL, AMN and
  logistic regression (``--quick``: SAL, MaxEnt).
* toy_text through the Gymnasium bridge (:func:`salnet.envs.gym.from_gymnasium`, the API's
  defaults): FrozenLake 4x4 / 8x8 (slippery), CliffWalking, Taxi; the generic
  :class:`salnet.envs.noise.FeatureNoise`: U[0, 0.2] added to the "bad" outcome feature (lowest
  true weight, terminal first on ties) on a fraction p of the states where it is 0 on every
  action (Taxi: of the (state, action) pairs where it is 0, :data:`GYM_NOISE`); plans over the
  episode length with the MDP's gamma; robust temperature on the noised feature
  (``temperature_features="noise"``). Learners SAL, MaxEnt.
* grasp with cloud noise (:func:`run_grasp`): SAL's structure strength (k = 1) chosen on noised
  renderings of the training object, scored by grasp success on its ground truth, against
  c = 0 and c = 1 on test clouds with the sensor's depth noise x :data:`GRASP_LEVELS`.

    .venv/bin/python -m salnet.experiments.studies.robust_planning           # ~19 min shared
    .venv/bin/python -m salnet.experiments.studies.robust_planning --quick   # ~1 min
    .venv/bin/python -m salnet.experiments.studies.robust_planning --no-gym --no-grasp  # grid

Writes ``robust_planning{,_quick}.{json,md}`` into ``--out`` (default ``bench/results/``).
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import math
import platform
import sys
import time
import warnings
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import salnet
from salnet.envs import gridworld as gw
from salnet.envs.noise import FeatureNoise, GridworldNoise
from salnet.evaluation import exact_expected_return
from salnet.experiments.gridworld import noise_draw, train_gridworld
from salnet.experiments.runs import write_text
from salnet.experiments.stats import paired_difference
from salnet.experiments.studies.common import (
    bad_kind,
    check_nonnegative_int,
    command_line,
    default_results_dir,
)
from salnet.planning import RobustPlanner, TemperedModel, make_planner, plan_with_model
from salnet.planning.planners import AlphaExpansionPlanner
from salnet.planning.robust import RACE_Z

logger = logging.getLogger(__name__)
VAL_LEVELS = (0.4, 0.6, 0.8, 1.0)
VARIANTS = (
    "greedy",
    "a2",
    "robust-edge",
    "robust-temp",
    "robust",
    "robust-adaptive",
    "robust-race",
    "robust-clean",
    "robust-lcb",
)
HIGH = 0.6
#: ``clean_tolerance`` of the ``robust-clean`` rows: at most 0.01 per start state lost to (0, 1)
#: on the clean training task.
CLEAN_TAU = 0.01
# (test, p, row) -> exact return per noise draw
CellReturns = dict[tuple[str, float, str], list[float]]


def _fits(
    base: str, discount: float | None, draws: int, temperature_features: Any
) -> dict[str, RobustPlanner]:
    common: dict[str, Any] = {
        "base": base,
        "discount": discount,
        "draws": draws,
        "adaptive": False,  # robust-adaptive: the robust fit, planned adaptively
    }
    tf = {"temperature_features": temperature_features}
    return {
        "robust-edge": RobustPlanner(**common, temperatures=[1.0], **tf),
        "robust-temp": RobustPlanner(**common, edge_scales=[0.0], **tf),
        "robust": RobustPlanner(**common, **tf),
        "robust-clean": RobustPlanner(**common, **tf, clean_tolerance=CLEAN_TAU),
        "robust-lcb": RobustPlanner(**common, **tf, rule="lcb"),
        "robust-race": RobustPlanner(**common, **tf, race_z=RACE_Z),
    }


def _rows(
    models: dict[str, Any],
    base: str,
    discount: float | None,
    train_mdp: Any,
    noise: Any,
    *,
    horizon: int,
    val_draws: int,
    seed: int,
    tf: Any,
    variants: Sequence[str] = VARIANTS,
) -> tuple[dict[str, tuple[Any, Any]], dict[str, Any]]:
    """Row label -> (planner-ready model, planner), the robust rows fitted; and fit records
    (``variants``: the rows to build, of :data:`VARIANTS`)."""
    rows, records = {}, {}
    base_pl = make_planner(base, discount=discount)
    for name, model in models.items():
        has_edges = model.edge is not None
        rows[f"{name} greedy"] = (
            TemperedModel(model, edge_scale=0, temperature=1, group=()),
            base_pl,
        )
        if has_edges and "a2" in variants:
            rows[f"{name} a2"] = (
                TemperedModel(model, edge_scale=1, temperature=1, group=()),
                base_pl,
            )
        for label, rp in _fits(base, discount, val_draws, tf).items():
            if (label == "robust-edge" and not has_edges) or label not in variants:
                continue
            t = time.process_time()
            rp.fit(model, train_mdp, noise, seed=seed, horizon=horizon)
            rec = rp.record()
            rec["fit_cpu_seconds"] = time.process_time() - t
            records[f"{name} {label}"] = rec
            rows[f"{name} {label}"] = (model, rp)
            logger.info("%s %s: choice %s (%.1f s)", name, label, rec["choice"], rec["seconds"])
            if label == "robust" and "robust-adaptive" in variants:
                # the same fit (adaptive changes no validation plan), planned adaptively (R4)
                ad = copy.copy(rp)
                ad.adaptive = True
                records[f"{name} robust-adaptive"] = {
                    **rec,
                    "adaptive": True,
                    "fit_cpu_seconds": 0.0,
                    "same_fit_as": f"{name} robust",
                }
                rows[f"{name} robust-adaptive"] = (model, ad)
    return rows, records


def _summarise(returns: CellReturns, learners: Iterable[str]) -> list[dict[str, Any]]:
    """One dict per (test, p, row): mean, paired diff vs the same learner's greedy and vs SAL
    greedy."""
    out = []
    for (test, p, row), vals in returns.items():
        learner = row.split(" ")[0]
        own = paired_difference(vals, returns[(test, p, f"{learner} greedy")])
        sal = (
            paired_difference(vals, returns[(test, p, "SAL greedy")]) if "SAL" in learners else own
        )
        out.append(
            {
                "test": test,
                "noise": p,
                "row": row,
                "mean": float(np.mean(vals)),
                "vs_own_greedy": own[0],
                "vs_own_greedy_se": own[1],
                "vs_sal_greedy": sal[0],
                "vs_sal_greedy_se": sal[1],
                "returns": [float(x) for x in vals],  # per draw, paired across rows
            }
        )
    return out


def _contrasts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Paired differences between robust rows over the cells p >= HIGH (mean over cells,
    s.e. from the per-cell paired s.e.): which part of a gain is the edge term (robust vs
    robust-temp: the edge scale at the chosen temperature; robust-edge vs greedy: the edge
    scale alone) and SAL robust vs the other learners' robust."""
    by = {(r["test"], r["noise"], r["row"]): r["returns"] for r in rows}
    names = {r["row"] for r in rows}
    learners = list(dict.fromkeys(r["row"].split(" ")[0] for r in rows))
    pairs = []
    for L in learners:
        pairs += [
            (f"{L} robust", f"{L} robust-temp", "edge term at the chosen temperature"),
            (f"{L} robust-edge", f"{L} greedy", "edge term alone (k = 1)"),
            (f"{L} robust-temp", f"{L} greedy", "temperature alone (c = 0)"),
            (f"{L} robust-clean", f"{L} robust", "cost of the clean-task constraint"),
            (f"{L} robust-lcb", f"{L} robust", "cost of the lower-confidence-bound rule"),
            (f"{L} robust-adaptive", f"{L} robust", "adaptive: (0, 1) where no noise is seen"),
            (f"{L} robust-race", f"{L} robust", "cost of racing over the draws"),
        ]
    pairs += [
        ("SAL robust", f"{L} robust", "SAL vs another learner") for L in learners if L != "SAL"
    ]
    out = []
    cells = sorted({(r["test"], r["noise"]) for r in rows if r["noise"] >= HIGH - 1e-9})
    for a, b, what in pairs:
        if a not in names or b not in names:
            continue
        diffs = [paired_difference(by[(t, p, a)], by[(t, p, b)]) for t, p in cells]
        se = [x[1] if math.isfinite(x[1]) else 0.0 for x in diffs]
        out.append(
            {
                "a": a,
                "b": b,
                "what": what,
                "high_diff": float(np.mean([x[0] for x in diffs])),
                "high_se": float(math.sqrt(sum(v * v for v in se)) / len(se)),
            }
        )
    return out


def _goals(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per row: worst (diff + 2 se) vs own greedy over every cell; mean diff at p >= HIGH."""
    out = {}
    for label in dict.fromkeys(r["row"] for r in rows):
        mine = [r for r in rows if r["row"] == label]

        def fin(x: float) -> float:
            return x if math.isfinite(x) else 0.0

        worst = min(r["vs_own_greedy"] + 2 * fin(r["vs_own_greedy_se"]) for r in mine)
        hi = [r for r in mine if r["noise"] >= HIGH - 1e-9]
        out[label] = {
            "never_below_own_greedy_2se": bool(worst >= -1e-9),
            "worst_diff_plus_2se": worst,
            "high_vs_own_greedy": float(np.mean([r["vs_own_greedy"] for r in hi])),
            "high_vs_own_greedy_se": float(
                math.sqrt(sum(fin(r["vs_own_greedy_se"]) ** 2 for r in hi)) / len(hi)
            ),
            "high_vs_sal_greedy": float(np.mean([r["vs_sal_greedy"] for r in hi])),
            "high_vs_sal_greedy_se": float(
                math.sqrt(sum(fin(r["vs_sal_greedy_se"]) ** 2 for r in hi)) / len(hi)
            ),
            "high_mean": float(np.mean([r["mean"] for r in hi])),
        }
    return out


# ---------------------------------------------------------------------------- gridworld
def run_grid(args: RobustPlanningOptions) -> dict[str, Any]:
    """The gridworld rows: learners trained, robust planners fitted, test maps evaluated."""
    learners = {
        "SAL": "sal",
        "MaxEnt": "maxent",
        "MCE": "mce_irl",
        "AMN": "amn",
        "logreg": "logreg",
    }
    if args.quick:
        learners = {"SAL": "sal", "MaxEnt": "maxent"}
    models, learn_info = {}, {}
    for name, method in learners.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m, met = train_gridworld(method=method, progress=False, check_separable=False)
        models[name] = m
        learn_info[name] = {
            "theta": met["reward_weights"],
            "lambda": met["edge_weights"],
            "seconds": met["wall_seconds"],
        }
    train_mdp = gw.make_gridworld_mdp(gw.load_shipped_map("train"))
    noise = GridworldNoise(levels=VAL_LEVELS)
    H = 50
    rows, fits = _rows(
        models,
        "alpha_expansion",
        1.0,
        train_mdp,
        noise,
        horizon=H,
        val_draws=args.n_val_draws,
        seed=args.seed,
        tf=None,
    )
    shipped = [(t, gw.load_shipped_map(t)) for t in ("test1", "test2")]
    others = [
        (f"random{i}", gw.random_layout(10, 25, np.random.default_rng([20, i]), goal_size=2))
        for i in range(args.n_random_maps)
    ]
    out = _eval_grid(rows, shipped, args, H)
    out.update(learners=learn_info, fits=fits, noise_model=noise.settings())
    if others:
        other = _eval_grid(rows, others, args, H)
        other.update(fits=fits, noise_model=noise.settings())
        return {"grid": out, "grid_random_maps": other}
    return {"grid": out}


def _eval_grid(
    rows: dict[str, tuple[Any, Any]],
    tests: Sequence[tuple[str, Any]],
    args: RobustPlanningOptions,
    H: int,
) -> dict[str, Any]:
    returns: CellReturns = {}
    plan_secs: dict[str, list[float]] = {}
    fallback: dict[str, list[bool]] = {}
    for test, layout in tests:
        for p in args.levels:
            for d in range(args.n_draws):
                nd = noise_draw(layout, map_label=test, noise=p, draw=d, seed=args.seed)
                for label, (model, pl) in rows.items():
                    if isinstance(pl, RobustPlanner) and pl.adaptive:
                        greedy = pl.choice_for(nd.mdp) == (0.0, 1.0) != pl.choice
                        fallback.setdefault(f"{label} {test} {p:g}", []).append(greedy)
                    t = time.process_time()
                    pol = plan_with_model(model, nd.mdp, pl, horizon=H).policy
                    plan_secs.setdefault(label, []).append(time.process_time() - t)
                    ret = exact_expected_return(nd.mdp, pol[:50], nd.true_reward)
                    returns.setdefault((test, p, label), []).append(ret)
            logger.info("grid %s p=%.1f done", test, p)
    one_plan = float(np.median(plan_secs["SAL a2"])) if "SAL a2" in plan_secs else float("nan")
    learners = list(dict.fromkeys(r.split(" ")[0] for r in rows))
    return {
        "maps": [t for t, _ in tests],
        "rows": _summarise(returns, learners),
        "plan_cpu_seconds": {k: float(np.mean(v)) for k, v in plan_secs.items()},
        "one_a2_plan_cpu_seconds": one_plan,
        "adaptive_planned_greedy": {k: float(np.mean(v)) for k, v in fallback.items()},
    }


# ---------------------------------------------------------------------------- toy_text
GYM: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("frozenlake4", "FrozenLake-v1", {"is_slippery": True}),
    ("frozenlake8", "FrozenLake-v1", {"is_slippery": True, "map_name": "8x8"}),
    ("cliffwalking", "CliffWalking-v0", {}),
    ("taxi", "Taxi-v3", {}),
)
#: noise settings beyond the default per env: every Taxi state has an illegal pickup / drop-off
#: (the -10 outcome), so no state is "safe" on every action; its noise is per (state, action)
#: pair, on the pairs where the -10 outcome is impossible.
GYM_NOISE: dict[str, dict[str, Any]] = {"taxi": {"per": "pair"}}
#: rows per env where not all: on Taxi one Algorithm 2 plan of SAL (lambda = 6.9, 500 states,
#: 200 steps) takes 3.2 CPU s, so the rows that search c > 0 (~450 validation plans) would take
#: over an hour on one core; Taxi gets greedy and the temperature alone (c = 0, plus the
#: always-evaluated (1, 1)).
GYM_VARIANTS: dict[str, tuple[str, ...]] = {"taxi": ("greedy", "robust-temp")}


def run_gym(
    label: str, env_id: str, kwargs: dict[str, Any], args: RobustPlanningOptions
) -> dict[str, Any]:
    """One toy_text environment's rows (SAL, MaxEnt) under the generic feature noise."""
    import gymnasium as gym

    from salnet.envs.gym import from_gymnasium

    task = from_gymnasium(gym.make(env_id, **kwargs))
    expert: Any = salnet.solve(task.mdp, task.reward).policy
    demo = salnet.Demonstration.full(task.mdp, expert)
    H = int(task.episode_steps or 100)
    fixed = task.pinned_weights()
    models = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, method in (("SAL", "sal"), ("MaxEnt", "maxent")):
            models[name] = salnet.learn(
                task.mdp, demo, method=method, fixed_reward=fixed, check_separable=False
            )
    k = bad_kind(task)
    noise = FeatureNoise(
        features=(k,),
        mode="add_uniform",
        low=0.0,
        high=0.2,
        levels=VAL_LEVELS,
        **GYM_NOISE.get(label, {}),
    )
    rows, fits = _rows(
        models,
        "alpha_expansion",
        None,
        task.mdp,
        noise,
        horizon=H,
        val_draws=args.n_val_draws,
        seed=args.seed,
        tf="noise",
        variants=GYM_VARIANTS.get(label, VARIANTS),
    )
    returns: CellReturns = {}
    fallback: dict[str, list[bool]] = {}
    for p in args.levels:
        for d in range(args.n_draws if p > 0 else 1):
            rng = np.random.default_rng([args.seed, zlib.crc32(label.encode()), round(p * 1e6), d])
            mdp = noise.apply(task.mdp, p, rng)
            for row, (model, pl) in rows.items():
                if isinstance(pl, RobustPlanner) and pl.adaptive:
                    greedy = pl.choice_for(mdp) == (0.0, 1.0) != pl.choice
                    fallback.setdefault(f"{row} {p:g}", []).append(greedy)
                pol = plan_with_model(model, mdp, pl, horizon=H).policy
                ret = exact_expected_return(mdp, pol, task.reward)
                returns.setdefault((label, p, row), []).append(ret)
        logger.info("%s p=%.1f done", label, p)
    return {
        "env_id": env_id,
        "horizon": H,
        "bad_feature": task.feature_names[k],
        "expert_return": exact_expected_return(task.mdp, expert, task.reward, horizon=H),
        "fits": fits,
        "rows": _summarise(returns, models),
        "noise_model": noise.settings(),
        "adaptive_planned_greedy": {k: float(np.mean(v)) for k, v in fallback.items()},
    }


# ---------------------------------------------------------------------------- grasp
#: cloud-noise levels of the grasp rows: multiples of the sensor's depth noise
#: (:func:`salnet.envs.grasp.sensor.render_point_cloud`: ``noise_base`` 0.5 mm,
#: ``noise_quadratic`` 0.004 / m; 1 is the protocol's own noise).
GRASP_LEVELS = (1.0, 2.0, 3.0)
GRASP_EDGE_SCALES = (0.0, 0.1, 0.3, 1.0)


class _EdgeScaled(AlphaExpansionPlanner):
    """Algorithm 2 with the edge weights scaled by ``edge_scale`` (``w_c = c w``, (R1))."""

    def __init__(self, edge_scale: float) -> None:
        super().__init__()
        self.edge_scale = float(edge_scale)

    def plan(self, mdp: Any, reward: Any, edge_weights: Any, horizon: int | None = None) -> Any:
        w = self.edge_scale * np.asarray(edge_weights, dtype=np.float64)
        return super().plan(mdp, reward, w, horizon)


def _grasp_sensor(level: float) -> dict[str, float]:
    return {"noise_base": 0.0005 * level, "noise_quadratic": 0.004 * level}


def run_grasp(args: RobustPlanningOptions) -> dict[str, Any]:
    """Grasp with cloud noise (issue 20): SAL's structure strength ``c`` (``k = 1``) chosen on
    noised renderings of the training object, against ``c = 0`` and ``c = 1`` on test clouds
    with the same noise.

    Cloud noise rebuilds the grasp MDP (its states, graph and features come from the cloud),
    so :meth:`RobustPlanner.fit`'s copies (same MDP, noised features, scored by the model's
    clean return on that MDP) do not exist here. The grasp fit instead renders the training
    object again (:func:`~salnet.experiments.grasp.training_scene`'s object; ``val_draws``
    views per level of :data:`GRASP_LEVELS`, seeds ``[seed, VALIDATION_TAG, level, view]``,
    never a test seed) and scores each ``c`` by the **success** of the executed grasp on the
    training object's own ground truth (more than SAL's demonstrations: a validation set on
    the training object, no test object). Rows ``SAL greedy`` (c = 0), ``SAL a2`` (c = 1),
    ``SAL robust-edge`` (the chosen c), planned with Algorithm 2 on the same test clouds
    (``n_test_objects`` per family, one view, ``iter_test_scenes`` with the level's sensor
    noise): paired per-cloud success differences.
    """
    from salnet.envs.grasp.objects import make_object
    from salnet.envs.grasp.scene import make_scene
    from salnet.experiments.grasp import (
        evaluate_scene,
        resolve_test_objects,
        train_grasp,
        training_scene,
    )
    from salnet.planning.robust import VALIDATION_TAG

    n_points, n_orient, family = 2000, 8, "mug"
    scene, grasps = training_scene(
        train_family=family, train_seed=0, n_points=n_points, n_orient=n_orient, n_demos=6
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, met = train_grasp("sal", scene, grasps)
    planners = {c: _EdgeScaled(c) for c in GRASP_EDGE_SCALES}
    obj = make_object(family, np.random.default_rng(0))  # training_scene's object
    val_draws = 1 if args.quick else 3
    t = time.process_time()
    val: dict[float, list[float]] = {c: [] for c in GRASP_EDGE_SCALES}
    for level in GRASP_LEVELS:
        for v in range(val_draws):
            rng = np.random.default_rng([args.seed, VALIDATION_TAG, round(level * 1e6), v, 7])
            sc = make_scene(
                obj, rng, n_points=n_points, n_orient=n_orient, sensor_options=_grasp_sensor(level)
            )
            for c, pl in planners.items():
                val[c].append(float(evaluate_scene(gm, sc, pl)["success"]))
    fit_seconds = time.process_time() - t
    means = {c: float(np.mean(x)) for c, x in val.items()}
    choice = max(GRASP_EDGE_SCALES, key=lambda c: (means[c], -c))  # ties: smaller c
    rows = {"SAL greedy": 0.0, "SAL a2": 1.0, "SAL robust-edge": choice}
    objects = resolve_test_objects(["mug", "pitcher", "pot", "bucket"], {})
    n_obj = 1 if args.quick else 3
    out_rows = []
    for level in GRASP_LEVELS:
        succ: dict[str, list[float]] = {r: [] for r in rows}
        for draw in _noised_test_scenes(objects, n_obj, args.seed, level):
            for r, c in rows.items():
                succ[r].append(float(evaluate_scene(gm, draw.scene, planners[c])["success"]))
        for r, vals in succ.items():
            diff = paired_difference(vals, succ["SAL greedy"])
            out_rows.append(
                {
                    "level": level,
                    "row": r,
                    "edge_scale": rows[r],
                    "success": float(np.mean(vals)),
                    "vs_greedy": diff[0],
                    "vs_greedy_se": diff[1],
                    "clouds": len(vals),
                }
            )
        logger.info("grasp level %g done", level)
    return {
        "train": {"family": family, "seed": 0, "n_points": n_points, "n_demos": 6, **met},
        "levels": list(GRASP_LEVELS),
        "validation": {
            "draws_per_level": val_draws,
            "success": {f"{c:g}": m for c, m in means.items()},
            "choice": choice,
            "cpu_seconds": fit_seconds,
        },
        "test_objects_per_family": n_obj,
        "rows": out_rows,
    }


def _noised_test_scenes(objects: Any, n_obj: int, seed: int, level: float) -> Iterable[Any]:
    """``iter_test_scenes``' clouds (one view per object) rendered with ``level`` x the
    sensor's depth noise: at level 1 exactly ``iter_test_scenes``' draws."""
    from salnet.envs.grasp.objects import make_object
    from salnet.envs.grasp.scene import make_scene
    from salnet.experiments.grasp.protocol import TEST_SEED_SALT, SceneDraw

    root = np.random.SeedSequence([seed, TEST_SEED_SALT])
    for fam, fseq in zip(objects, root.spawn(len(objects)), strict=False):
        for o, oseq in enumerate(fseq.spawn(n_obj)):
            rng = np.random.default_rng(oseq)
            entry = objects[fam]
            obj = make_object(entry, rng) if isinstance(entry, str) else entry
            t = time.perf_counter()
            sc = make_scene(
                obj, rng, n_points=2000, n_orient=8, sensor_options=_grasp_sensor(level)
            )
            yield SceneDraw(fam, o, 0, sc, time.perf_counter() - t)


# ---------------------------------------------------------------------------- outputs
def _fmt(m: float, se: float) -> str:
    return f"{m:+.3f} ± {se:.3f}" if math.isfinite(se) else f"{m:+.3f}"


def _env_markdown(name: str, res: dict[str, Any]) -> list[str]:
    L = [f"## {name}", ""]
    if "noise_model" in res:
        L += [f"Noise model: `{json.dumps(res['noise_model'])}`.", ""]
    goals = _goals(res["rows"])
    L += [
        (
            f"Summary (p >= {HIGH}: mean over (test, p) cells of the paired difference; "
            "✓: never below the same learner's greedy by more than 2 paired s.e. in any cell, p = "
            "0 "
            "included)."
        ),
        "",
        (
            "| row | choice (c, k) | validation CPU s | mean return p >= 0.6 "
            "| vs own greedy p >= 0.6 | vs SAL greedy p >= 0.6 | never below own greedy |"
        ),
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for row, g in goals.items():
        fit = res["fits"].get(row)
        choice = (
            f"({fit['choice']['edge_scale']:g}, {fit['choice']['temperature']:g})" if fit else ""
        )
        secs = f"{fit['fit_cpu_seconds']:.1f}" if fit else ""
        L.append(
            f"| {row} | {choice} | {secs} | {g['high_mean']:.3f} | "
            f"{_fmt(g['high_vs_own_greedy'], g['high_vs_own_greedy_se'])} | "
            f"{_fmt(g['high_vs_sal_greedy'], g['high_vs_sal_greedy_se'])} | "
            f"{'✓' if g['never_below_own_greedy_2se'] else '✗'} "
            f"({g['worst_diff_plus_2se']:+.3f}) |"
        )
    L += [
        "",
        f"Decomposition (paired over the same draws, mean over cells p >= {HIGH}):",
        "",
        "| row | minus | what | difference |",
        "|---|---|---|---:|",
    ]
    for c in _contrasts(res["rows"]):
        L.append(f"| {c['a']} | {c['b']} | {c['what']} | {_fmt(c['high_diff'], c['high_se'])} |")
    tests = list(dict.fromkeys(r["test"] for r in res["rows"]))
    for test in tests:
        levels = sorted({r["noise"] for r in res["rows"] if r["test"] == test})
        L += [
            "",
            f"**{test}**: mean return / paired difference to the same learner's greedy",
            "",
            "| row | " + " | ".join(f"p = {p:g}" for p in levels) + " |",
            "|---|" + "---:|" * len(levels),
        ]
        for row in dict.fromkeys(r["row"] for r in res["rows"]):
            cells = []
            for p in levels:
                r = next(
                    x
                    for x in res["rows"]
                    if x["test"] == test and x["noise"] == p and x["row"] == row
                )
                cells.append(
                    f"{r['mean']:.3f}<br>{_fmt(r['vs_own_greedy'], r['vs_own_greedy_se'])}"
                )
            L.append(f"| {row} | " + " | ".join(cells) + " |")
    L.append("")
    return L


def _grasp_markdown(g: dict[str, Any]) -> list[str]:
    v = g["validation"]
    L = [
        "## grasp (cloud noise)",
        "",
        (
            f"SAL trained on the {g['train']['family']} (seed 0, {g['train']['n_points']} "
            f"points, {g['train']['n_demos']} demonstrations); cloud noise: the sensor's depth "
            f"noise times the level {g['levels']} (1: the protocol's own). Structure strength "
            f"only (k = 1): c in {list(GRASP_EDGE_SCALES)} chosen by the success on "
            f"{v['draws_per_level']} noised renderings of the training object per level "
            f"(its ground truth; no test object), {v['cpu_seconds']:.0f} CPU s: success "
            + ", ".join(f"c = {c}: {m:.2f}" for c, m in v["success"].items())
            + f"; chosen c = {v['choice']:g}. Test: {g['test_objects_per_family']} object(s) "
            "per family (mug, pitcher, pot, bucket), one view, the same clouds for every row."
        ),
        "",
        "| level | row | c | success | vs SAL greedy (paired) | clouds |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for r in g["rows"]:
        L.append(
            f"| {r['level']:g} | {r['row']} | {r['edge_scale']:g} | {r['success']:.3f} | "
            f"{_fmt(r['vs_greedy'], r['vs_greedy_se'])} | {r['clouds']} |"
        )
    L.append("")
    return L


def write_markdown(path: Path, results: dict[str, Any], command: str) -> None:
    L = [
        f"# Robust planning under feature noise (`{command}`)",
        "",
        (
            f"Machine: {results['machine']}, {results['seconds']:.0f} s. Exact expected true "
            "returns; "
            f"{results['args']['draws']} evaluation noise draws per (test, p) (paired ± s.e. over "
            f"the draws); robust rows fitted on {results['args']['val_draws']} noised copies of "
            "the "
            f"training task per level {list(VAL_LEVELS)} (validation seeds disjoint from the "
            "evaluation's), by the model's own clean return."
        ),
        "",
    ]
    for name, res in results["envs"].items():
        L += _env_markdown(name, res)
    if results.get("grasp"):
        L += _grasp_markdown(results["grasp"])
    grid = results["envs"].get("grid")
    if grid and math.isfinite(grid.get("one_a2_plan_cpu_seconds", float("nan"))):
        one = grid["one_a2_plan_cpu_seconds"]
        L += [
            (
                f"Validation cost on 10x25 (CPU seconds, one thread; one Algorithm 2 plan of "
                f"SAL on a test map: {one * 1e3:.0f} ms, the median over the evaluation):"
            ),
            "",
            "| fit | search | candidates | plans (with an MRF) | CPU s | x one plan |",
            "|---|---|---:|---:|---:|---:|",
        ]
        for row, fit in grid["fits"].items():
            L.append(
                f"| {row} | {fit['search']} | {fit['evaluated']} | {fit['plans']} "
                f"({fit['edge_plans']}) | {fit['fit_cpu_seconds']:.2f} | "
                f"{fit['fit_cpu_seconds'] / one:.0f} |"
            )
        L.append("")
    write_text(path, "\n".join(L))


@dataclass
class RobustPlanningOptions:
    """Settings of the robust-planning study (the command line's flags).

    Attributes:
        quick: 3 levels, 4 draws, 2 validation draws, SAL and MaxEnt, FrozenLake 4x4 only.
        no_gym: no toy_text environments.
        no_grasp: no grasp rows (:func:`run_grasp`).
        draws: evaluation noise draws per (test, p) (``None``: 4 quick, 10 otherwise).
        val_draws: noised training copies per validation level (``None``: 2 quick, 5 otherwise).
        seed: seed of the evaluation draws and the robust fits.
        random_maps: random 10x25 test maps (``None``: 0 quick, 3 otherwise).
        out: results folder.
        argv: the command-line words (recorded in the Markdown).
        levels: the evaluation noise levels (set from ``quick``).
    """

    quick: bool = False
    no_gym: bool = False
    no_grasp: bool = False
    draws: int | None = None
    val_draws: int | None = None
    seed: int = 0
    random_maps: int | None = None
    out: Path = field(default_factory=default_results_dir)
    argv: list[str] = field(default_factory=list)
    levels: list[float] = field(init=False)

    def __post_init__(self) -> None:
        self.levels = [0.0, 0.6, 1.0] if self.quick else [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
        check_nonnegative_int("draws", self.n_draws, minimum=1)
        check_nonnegative_int("val_draws", self.n_val_draws, minimum=1)
        check_nonnegative_int("random_maps", self.n_random_maps)
        check_nonnegative_int("seed", self.seed)
        self.out = Path(self.out)

    @property
    def n_draws(self) -> int:
        """Evaluation noise draws per (test, p)."""
        return self.draws if self.draws is not None else (4 if self.quick else 10)

    @property
    def n_val_draws(self) -> int:
        """Noised training copies per validation level."""
        return self.val_draws if self.val_draws is not None else (2 if self.quick else 5)

    @property
    def n_random_maps(self) -> int:
        """Random 10x25 test maps."""
        return self.random_maps if self.random_maps is not None else (0 if self.quick else 3)

    def record(self) -> dict[str, Any]:
        """The settings as written to the results (``args``, the defaults resolved)."""
        return {
            "quick": self.quick,
            "no_gym": self.no_gym,
            "no_grasp": self.no_grasp,
            "draws": self.n_draws,
            "val_draws": self.n_val_draws,
            "seed": self.seed,
            "random_maps": self.n_random_maps,
            "levels": self.levels,
        }

    @property
    def stem(self) -> str:
        """File stem of the results."""
        return "robust_planning_quick" if self.quick else "robust_planning"


def run(options: RobustPlanningOptions) -> dict[str, Any]:
    """Trains, fits and evaluates every environment.

    Returns:
        ``{"machine", "seconds", "args", "envs", "goals", "contrasts"}`` (JSON-serialisable).
    """
    t0 = time.perf_counter()
    envs = run_grid(options)
    if not options.no_gym:
        for label, env_id, kwargs in GYM[:1] if options.quick else GYM:
            envs[label] = run_gym(label, env_id, kwargs, options)
    grasp = None if options.no_grasp else run_grasp(options)
    return {
        "grasp": grasp,
        "machine": f"{platform.machine()}, Python {platform.python_version()}, "
        f"torch {torch.__version__}, 1 thread",
        "seconds": time.perf_counter() - t0,
        "args": options.record(),
        "envs": envs,
        "goals": {name: _goals(res["rows"]) for name, res in envs.items()},
        "contrasts": {name: _contrasts(res["rows"]) for name, res in envs.items()},
    }


def write(results: dict[str, Any], options: RobustPlanningOptions) -> Path:
    """``<stem>.{json,md}`` in ``options.out``; returns the Markdown's path."""
    options.out.mkdir(parents=True, exist_ok=True)
    write_text(options.out / f"{options.stem}.json", json.dumps(results, indent=1))
    md = options.out / f"{options.stem}.md"
    write_markdown(md, results, command_line("robust_planning", options.argv))
    return md


def parse_args(argv: Sequence[str] | None = None) -> RobustPlanningOptions:
    """The command line as :class:`RobustPlanningOptions`."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 levels, 4 draws, 2 validation draws")
    ap.add_argument("--no-gym", action="store_true", help="no toy_text envs")
    ap.add_argument("--no-grasp", action="store_true", help="no grasp rows")
    ap.add_argument("--draws", type=int, default=None)
    ap.add_argument("--val-draws", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--random-maps", type=int, default=None, help="random 10x25 test maps (default 3; quick 0)"
    )
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    words = list(argv) if argv is not None else sys.argv[1:]
    a = ap.parse_args(words)
    return RobustPlanningOptions(
        quick=a.quick,
        no_gym=a.no_gym,
        no_grasp=a.no_grasp,
        draws=a.draws,
        val_draws=a.val_draws,
        seed=a.seed,
        random_maps=a.random_maps,
        out=a.out if a.out is not None else default_results_dir(),
        argv=words,
    )


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.robust_planning [flags]``."""
    options = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("salnet").setLevel(logging.WARNING)
    logger.setLevel(logging.INFO)
    torch.set_num_threads(1)
    md = write(run(options), options)
    print(md.read_text())


if __name__ == "__main__":
    main()
