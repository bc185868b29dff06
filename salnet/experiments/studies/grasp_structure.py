"""The grasp part of the structure-benefit study (``structure_benefit --envs grasp``, issue 9 item
6).

A **reduced** Fig. 4 protocol (:mod:`salnet.experiments.grasp`): the default training object
(mug, seed 0, 2000 points, 8 rolls, 6 demonstrated grasps), then test clouds drawn by
:func:`~salnet.experiments.grasp.iter_test_scenes`, as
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

    .venv/bin/python -m salnet.experiments.studies.grasp_structure --grasp-objects 1   # ~1 min

Alone it writes ``grasp_structure.{json,md}`` into ``--out``; the README's numbers come from
``structure_benefit --envs grasp``, which merges the same records into ``structure_benefit``.
Paper: Boularias, Kroemer & Peters (2012), section 4.2 (Fig. 4).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salnet.experiments.grasp import (
    GraspModel,
    evaluate_scene,
    iter_test_scenes,
    paired_comparisons,
    resolve_test_objects,
    train_grasp,
    training_scene,
)
from salnet.experiments.stats import paired_difference
from salnet.experiments.studies.common import (
    STRUCTURE_ROWS,
    check_nonnegative_int,
    command_line,
    default_results_dir,
    write_results,
)
from salnet.planning import make_planner

logger = logging.getLogger(__name__)

__all__ = [
    "FAMILIES",
    "GRASP_ROWS",
    "GraspStructureOptions",
    "grasp_markdown",
    "main",
    "run",
    "train_models",
    "write",
]

# SAL and SAL + planned with every planner, MaxEnt; no noised copies (the grasp MDP has no
# test-noise model), no MCE IRL (layered MDP)
GRASP_ROWS = tuple(r for r in STRUCTURE_ROWS if r[1] in ("sal", "sal_planned", "maxent"))
FAMILIES = ("mug", "pitcher", "pot", "bucket")


@dataclass
class GraspStructureOptions:
    """Settings of the reduced Fig. 4 protocol.

    Attributes:
        seed: seed of the test clouds.
        l2: prior strength of the three learners.
        grasp_objects: test objects per family (1..9; the Fig. 4 protocol: 9).
        grasp_views: views per test object (the Fig. 4 protocol: 3).
        out: results folder of :func:`write`.
        argv: the command-line words (recorded in the Markdown).
    """

    seed: int = 0
    l2: float = 1e-2
    grasp_objects: int = 9
    grasp_views: int = 1
    out: Path = field(default_factory=default_results_dir)
    argv: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_nonnegative_int("seed", self.seed)
        if isinstance(self.l2, bool) or not isinstance(self.l2, (int, float)) or self.l2 <= 0:
            raise ValueError(f"l2: expected a number > 0, got {self.l2!r}")
        check_nonnegative_int("grasp_objects", self.grasp_objects, minimum=1)
        if self.grasp_objects > 9:  # the protocol's 9 objects per family, a prefix of them
            raise ValueError(f"grasp_objects: expected at most 9, got {self.grasp_objects}")
        check_nonnegative_int("grasp_views", self.grasp_views, minimum=1)
        self.out = Path(self.out)


def train_models(l2: float) -> tuple[dict[str, GraspModel], dict[str, Any]]:
    """SAL (one-state set), SAL + planned neighbourhood and MaxEnt on the default training
    object (mug, seed 0, 2000 points, 8 rolls, 6 demonstrated grasps)."""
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
            gm, metrics = train_grasp(method, scene, grasps, l2=l2, policy_set=policy_set)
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
    return models, info


def _plan_rows(
    models: dict[str, GraspModel], options: GraspStructureOptions
) -> tuple[list[dict[str, Any]], dict[str, list[float]]]:
    """Every row planned on the same test clouds: per-cloud records and planning seconds."""
    planners = {p: make_planner(p) for p in {r[2] for r in GRASP_ROWS}}
    records: list[dict[str, Any]] = []
    plan_secs: dict[str, list[float]] = {r[0]: [] for r in GRASP_ROWS}
    draws = iter_test_scenes(
        resolve_test_objects(FAMILIES),
        n_test_objects=options.grasp_objects,
        views_per_object=options.grasp_views,
        n_points=2000,
        n_orient=8,
        seed=options.seed,
    )
    for draw in draws:
        for label, mname, pname in GRASP_ROWS:
            t = time.perf_counter()
            with torch.no_grad():
                ev = evaluate_scene(models[mname], draw.scene, planners[pname])
            plan_secs[label].append(time.perf_counter() - t)
            records.append(
                {
                    "method": label,
                    "family": draw.family,
                    "object": draw.object,
                    "view": draw.view,
                    "success": ev["success"],
                    "point": ev["point"],
                    "roll": ev["roll"],
                    "on_handle": ev["on_handle"],
                }
            )
    return records, plan_secs


def run(options: GraspStructureOptions) -> dict[str, Any]:
    """Trains the three models, plans every row on the same test clouds.

    Returns:
        ``{"kind": "grasp", "models", "grasp_rows", "mcnemar_vs_maxent", "episodes",
        "protocol"}`` (JSON-serialisable).
    """
    n_obj, n_view, seed = options.grasp_objects, options.grasp_views, options.seed
    models, info = train_models(options.l2)
    records, plan_secs = _plan_rows(models, options)
    by = {
        label: [float(bool(r["success"])) for r in records if r["method"] == label]
        for label, _, _ in GRASP_ROWS
    }
    rows: list[dict[str, Any]] = []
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
                        strict=False,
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


def grasp_markdown(res: dict[str, Any]) -> list[str]:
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


def write(res: dict[str, Any], options: GraspStructureOptions) -> tuple[Path, Path]:
    """``grasp_structure.{json,md}`` in ``options.out``."""
    command = command_line("grasp_structure", options.argv)
    text = "\n".join(
        [f"# Grasp: does the learned structure help? (`{command}`)", "", *grasp_markdown(res)]
    )
    return write_results(options.out, "grasp_structure", res, text + "\n", indent=1)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.grasp_structure [flags]``."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--l2", type=float, default=1e-2)
    ap.add_argument("--grasp-objects", type=int, default=9)
    ap.add_argument("--grasp-views", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    words = list(argv) if argv is not None else sys.argv[1:]
    a = ap.parse_args(words)
    options = GraspStructureOptions(
        seed=a.seed,
        l2=a.l2,
        grasp_objects=a.grasp_objects,
        grasp_views=a.grasp_views,
        out=a.out if a.out is not None else default_results_dir(),
        argv=words,
    )
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    torch.set_num_threads(1)
    js, md = write(run(options), options)
    logger.info("wrote %s and %s", js, md)


if __name__ == "__main__":
    main()
