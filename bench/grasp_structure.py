"""The grasp part of ``bench/structure_benefit.py --envs grasp`` (issue 9 item 6).

A **reduced** Fig. 4 protocol (:mod:`salnet.experiments.grasp`): the default training object
(mug, seed 0, 2000 points, 8 rolls, 6 demonstrated grasps), then test clouds drawn exactly as
:func:`~salnet.experiments.grasp.evaluate_grasp` draws them (``SeedSequence([seed, 7919])``, one
child per family, one per object, views from it) but only ``--grasp-objects`` objects per family
(default all 9) and ``--grasp-views`` views (default 1 of 3): 36 of the 108
clouds. Every row plans on the *same* clouds: paired per-cloud success differences.

Rows: SAL (one-state set) and SAL + planned neighbourhood (``policy_set="one_state+planned"``),
each planned with Algorithm 2 (``a2``, the paper's planner), Algorithm 2 on the per-step lambda
(``a2_rescaled``: the layered MDP's occupancies, :func:`~salnet.planning.per_step_edge_weights`),
the MAP planner (``map``, its finite-horizon form) and lambda = 0 (``greedy``); MaxEnt (no
structure term, planned greedily: every planner is the same with lambda = 0). MCE IRL does not
apply to the layered grasp MDP (:func:`~salnet.experiments.grasp.check_grasp_options`).
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import torch
from structure_benefit import ROWS  # bench/structure_benefit.py

from salnet.envs.grasp.objects import make_object
from salnet.envs.grasp.scene import make_scene
from salnet.experiments.grasp import (
    evaluate_scene,
    paired_comparisons,
    train_grasp,
    training_scene,
)
from salnet.experiments.stats import paired_difference
from salnet.planning import make_planner

# SAL and SAL + planned with every planner, MaxEnt; no noised copies (the grasp MDP has no
# test-noise model), no MCE IRL (layered MDP)
GRASP_ROWS = tuple(r for r in ROWS if r[1] in ("sal", "sal_planned", "maxent"))
FAMILIES = ("mug", "pitcher", "pot", "bucket")


def run_grasp(args) -> dict:
    """Trains the three models, plans every row on the same test clouds, returns the JSON part."""
    n_obj = getattr(args, "grasp_objects", 9)
    n_view = getattr(args, "grasp_views", 1)
    seed = args.seed
    scene, grasps = training_scene(
        train_family="mug", train_seed=0, n_points=2000, n_orient=8, n_demos=6
    )
    models, info = {}, {}
    for name, method, policy_set in (
        ("sal", "sal", "one_state"),
        ("sal_planned", "sal", "one_state+planned"),
        ("maxent", "maxent", "one_state"),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, metrics = train_grasp(method, scene, grasps, l2=args.l2, policy_set=policy_set)
        lam = gm.model.lam.cpu().numpy() if gm.model.edge is not None else np.zeros(0)
        planned = {k: v for k, v in getattr(gm.model, "planned", {}).items() if k != "policies"}
        # the kernel reward (R1, R2) has no primal theta: lambda itself is reported
        info[name] = {
            "learn_seconds": metrics["train_seconds"],
            "lambda": lam.tolist(),
            "planned": planned,
            "converged": metrics["converged"],
        }
        models[name] = gm
    planners = {p: make_planner(p) for p in {r[2] for r in GRASP_ROWS}}
    records, plan_secs = [], {r[0]: [] for r in GRASP_ROWS}
    root = np.random.SeedSequence([seed, 7919])  # as evaluate_grasp draws its test clouds
    for fam, fseq in zip(FAMILIES, root.spawn(len(FAMILIES))):
        for o, oseq in enumerate(fseq.spawn(9)[:n_obj]):
            rng = np.random.default_rng(oseq)
            obj = make_object(fam, rng)
            for v in range(n_view):
                test = make_scene(obj, rng, n_points=2000, n_orient=8)
                for label, mname, pname in GRASP_ROWS:
                    t = time.perf_counter()
                    with torch.no_grad():
                        ev = evaluate_scene(models[mname], test, planners[pname])
                    plan_secs[label].append(time.perf_counter() - t)
                    records.append(
                        {
                            "method": label,
                            "family": fam,
                            "object": o,
                            "view": v,
                            "success": ev["success"],
                            "point": ev["point"],
                            "roll": ev["roll"],
                            "on_handle": ev["on_handle"],
                        }
                    )
    by = {
        label: [float(bool(r["success"])) for r in records if r["method"] == label]
        for label, _, _ in GRASP_ROWS
    }
    rows = []
    for label, _, _ in GRASP_ROWS:
        me, gr = (
            paired_difference(by[label], by["MaxEnt"]),
            paired_difference(by[label], by["SAL greedy"]),
        )
        rows.append(
            {
                "row": label,
                "n": len(by[label]),
                "successes": int(sum(by[label])),
                "rate": float(np.mean(by[label])),
                "vs_maxent": me[0],
                "vs_maxent_se": me[1],
                "vs_greedy": gr[0],
                "vs_greedy_se": gr[1],
                "no_grasp": sum(r["roll"] is None for r in records if r["method"] == label),
                "plan_seconds": float(np.mean(plan_secs[label])),
            }
        )
    mcnemar = paired_comparisons(records, [r[0] for r in GRASP_ROWS], reference="MaxEnt")
    same_grasp = {
        label: float(
            np.mean(
                [
                    a["point"] == b["point"] and a["roll"] == b["roll"]
                    for a, b in zip(
                        [r for r in records if r["method"] == label],
                        [r for r in records if r["method"] == "SAL greedy"],
                    )
                ]
            )
        )
        for label, _, _ in GRASP_ROWS
    }
    for row in rows:  # share of clouds where the row executes SAL greedy's (point, roll)
        row["same_grasp_as_greedy"] = same_grasp[row["row"]]
    return {
        "kind": "grasp",
        "models": info,
        "grasp_rows": rows,
        "mcnemar_vs_maxent": mcnemar,
        "episodes": [
            {k: r[k] for k in ("method", "family", "object", "view", "point", "roll", "success")}
            for r in records
        ],
        "protocol": {
            "reduced": True,
            "families": list(FAMILIES),
            "objects_per_family": n_obj,
            "views_per_object": n_view,
            "clouds": len(by["MaxEnt"]),
            "full_protocol_clouds": 108,
            "seed": seed,
            "train": "mug, seed 0, 2000 points, 8 rolls, 6 demonstrated grasps",
        },
    }


def grasp_markdown(res: dict) -> list[str]:
    """Markdown lines of the grasp part."""
    pr = res["protocol"]
    L = [
        (
            f"**Reduced protocol** ({pr['clouds']} of the Fig. 4 protocol's "
            f"{pr['full_protocol_clouds']} test clouds: {pr['objects_per_family']} objects x "
            f"{pr['views_per_object']} views per family, seed {pr['seed']}; training: "
            f"{pr['train']}). Paired per-cloud success differences (± s.e. over the clouds); "
            f"McNemar exact p vs MaxEnt."
        ),
        "",
        "| model | learn s | lambda | planned rounds/added/stop |",
        "|---|---:|---:|---|",
    ]
    for m, inf in res["models"].items():
        pl = inf["planned"]
        pls = f"{pl['rounds']}/{pl['added']}/{pl['stop_reason']}" if pl else ""
        L.append(
            f"| {m} | {inf['learn_seconds']:.2f} | {np.round(inf['lambda'], 3).tolist()} | {pls} |"
        )
    p_of = {r["method"]: r["p_value"] for r in res["mcnemar_vs_maxent"]}
    L += [
        "",
        (
            "| row | success rate | vs MaxEnt | vs SAL greedy | McNemar p vs MaxEnt | no grasp "
            "| same grasp as SAL greedy | plan s |"
        ),
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in res["grasp_rows"]:
        L.append(
            f"| {r['row']} | {r['successes']}/{r['n']} = {r['rate']:.3f} | "
            f"{r['vs_maxent']:+.3f} ± {r['vs_maxent_se']:.3f} | "
            f"{r['vs_greedy']:+.3f} ± {r['vs_greedy_se']:.3f} | "
            f"{p_of.get(r['row'], float('nan')):.3g} | {r['no_grasp']} | "
            f"{r.get('same_grasp_as_greedy', float('nan')):.2f} | {r['plan_seconds']:.2f} |"
        )
    return L
