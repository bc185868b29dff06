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

With ``--mlp`` (issue 16) the rows are repeated with an MLP reward on the same features and
stage structure (:func:`~salnet.experiments.grasp.stage_mlp_reward`: one MLP on the eigenvalue
columns gated at t = 1, one on the collision bits gated at t = 2, trained by autograd, same
``l2``, the same constant-feature edge weight): ``SAL-MLP a2``, ``SAL-MLP greedy`` and
``MaxEnt-MLP``, planned on the same clouds beside the kernel rows, written to
``grasp_mlp.{json,md}``. ``--quick`` plans one object per family (4 clouds)::

    .venv/bin/python -m salnet.experiments.studies.grasp_structure --mlp

``--mlp-select`` (with ``--mlp``) adds model selection to the MLP fits: a held-out training
object, another mug (``train_seed`` 1, 2000 points, 8 rolls, its own six demonstrated grasps;
never a test cloud, which come from ``SeedSequence([seed, 7919])``), and the ``--mlp-l2``
candidates x ``--mlp-restarts`` seeded starts chosen by its log-likelihood
(:func:`~salnet.experiments.grasp.train_grasp`'s ``validation``); written to
``grasp_mlp_select.{json,md}`` with the chosen fit and every candidate's held-out
log-likelihood::

    .venv/bin/python -m salnet.experiments.studies.grasp_structure --mlp --mlp-select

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
    "MLP_ROWS",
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
#: the MLP-reward rows of ``--mlp``: the same learners with :func:`stage_mlp_reward`
MLP_ROWS: tuple[tuple[str, str, str], ...] = (
    ("SAL-MLP a2", "sal_mlp", "alpha_expansion"),
    ("SAL-MLP greedy", "sal_mlp", "greedy"),
    ("MaxEnt-MLP", "maxent_mlp", "greedy"),
)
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
        mlp: add the :data:`MLP_ROWS` (an MLP reward per stage on the same features).
        mlp_hidden: hidden width of each stage's MLP.
        mlp_max_iter: L-BFGS iterations of the MLP fits (the kernel fits keep 200).
        mlp_seed: initialisation seed of the MLPs.
        mlp_select: choose the MLP fits' ``l2`` (:attr:`mlp_l2`) and restart
            (:attr:`mlp_restarts`) by the log-likelihood of a held-out mug (``train_seed``
            :attr:`validation_seed`, six demonstrated grasps).
        mlp_l2: the ``l2`` candidates of ``mlp_select``.
        mlp_restarts: seeded starts per candidate of ``mlp_select``.
        validation_seed: ``train_seed`` of the held-out mug (not the training mug's 0).
    """

    seed: int = 0
    l2: float = 1e-2
    grasp_objects: int = 9
    grasp_views: int = 1
    out: Path = field(default_factory=default_results_dir)
    argv: list[str] = field(default_factory=list)
    mlp: bool = False
    mlp_hidden: int = 16
    mlp_max_iter: int = 500
    mlp_seed: int = 0
    mlp_select: bool = False
    mlp_l2: tuple[float, ...] = (1e-2, 1e-1, 1.0, 3.0, 10.0)
    mlp_restarts: int = 2
    validation_seed: int = 1

    def __post_init__(self) -> None:
        check_nonnegative_int("seed", self.seed)
        if isinstance(self.l2, bool) or not isinstance(self.l2, (int, float)) or self.l2 <= 0:
            raise ValueError(f"l2: expected a number > 0, got {self.l2!r}")
        check_nonnegative_int("grasp_objects", self.grasp_objects, minimum=1)
        if self.grasp_objects > 9:  # the protocol's 9 objects per family, a prefix of them
            raise ValueError(f"grasp_objects: expected at most 9, got {self.grasp_objects}")
        check_nonnegative_int("grasp_views", self.grasp_views, minimum=1)
        if not isinstance(self.mlp, bool):
            raise ValueError(f"mlp: expected True or False, got {self.mlp!r}")  # noqa: TRY004
        check_nonnegative_int("mlp_hidden", self.mlp_hidden, minimum=1)
        check_nonnegative_int("mlp_max_iter", self.mlp_max_iter, minimum=1)
        check_nonnegative_int("mlp_seed", self.mlp_seed)
        if not isinstance(self.mlp_select, bool):
            raise ValueError(f"mlp_select: expected True or False, got {self.mlp_select!r}")  # noqa: TRY004
        if self.mlp_select and not self.mlp:
            raise ValueError("mlp_select: selects among the MLP fits; give mlp=True (--mlp)")
        self.mlp_l2 = tuple(self.mlp_l2)
        if not self.mlp_l2 or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 for v in self.mlp_l2
        ):
            raise ValueError(f"mlp_l2: expected numbers > 0, got {list(self.mlp_l2)!r}")
        check_nonnegative_int("mlp_restarts", self.mlp_restarts, minimum=1)
        check_nonnegative_int("validation_seed", self.validation_seed, minimum=1)
        self.out = Path(self.out)

    @property
    def rows(self) -> tuple[tuple[str, str, str], ...]:
        """The (label, model, planner) rows planned: :data:`GRASP_ROWS` [+ :data:`MLP_ROWS`]."""
        return GRASP_ROWS + (MLP_ROWS if self.mlp else ())


def train_models(
    l2: float, options: GraspStructureOptions | None = None
) -> tuple[dict[str, GraspModel], dict[str, Any]]:
    """SAL (one-state set), SAL + planned neighbourhood and MaxEnt on the default training
    object (mug, seed 0, 2000 points, 8 rolls, 6 demonstrated grasps); with ``options.mlp``
    also SAL and MaxEnt with the MLP reward (:func:`stage_mlp_reward`)."""
    scene, grasps = training_scene(
        train_family="mug", train_seed=0, n_points=2000, n_orient=8, n_demos=6
    )
    models, info = {}, {}
    fits: list[tuple[str, str, str, dict[str, Any]]] = [
        ("sal", "sal", "one_state", {}),
        ("sal_planned", "sal", "one_state+planned", {}),
        ("maxent", "maxent", "one_state", {}),
    ]
    if options is not None and options.mlp:
        mlp: dict[str, Any] = {
            "reward": "mlp",
            "mlp_hidden": options.mlp_hidden,
            "mlp_seed": options.mlp_seed,
            "max_iter": options.mlp_max_iter,
        }
        if options.mlp_select:
            held = training_scene(
                train_family="mug",
                train_seed=options.validation_seed,
                n_points=2000,
                n_orient=8,
                n_demos=6,
            )
            mlp |= {
                "l2": list(options.mlp_l2),
                "restarts": options.mlp_restarts,
                "validation": [held],
            }
        fits += [("sal_mlp", "sal", "one_state", mlp), ("maxent_mlp", "maxent", "one_state", mlp)]
    for name, method, policy_set, extra in fits:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, metrics = train_grasp(
                method, scene, grasps, **{"l2": l2, "policy_set": policy_set, **extra}
            )
        lam = gm.model.lam.cpu().numpy() if gm.model.edge is not None else np.zeros(0)
        planned = {k: v for k, v in getattr(gm.model, "planned", {}).items() if k != "policies"}
        # the kernel reward (R1, R2) has no primal theta: lambda itself is reported
        info[name] = {
            "learn_seconds": metrics["train_seconds"],
            "lambda": lam.tolist(),
            "planned": planned,
            "converged": metrics["converged"],
            "iterations": metrics["iterations"],
            "objective": metrics["objective"],
            "reward": extra.get("reward", "kernel"),
        }
        if gm.model.selection is not None:
            sel = gm.model.selection
            info[name]["selection"] = {
                "criterion": sel["criterion"],
                "chosen": sel["chosen"],
                "why": sel["why"],
                "candidates": [
                    {
                        k: c.get(k)
                        for k in (
                            "l2",
                            "restart",
                            "objective",
                            "heldout_loglik",
                            "iterations",
                            "converged",
                        )
                    }
                    for c in sel["candidates"]
                ],
            }
        models[name] = gm
    return models, info


def _plan_rows(
    models: dict[str, GraspModel], options: GraspStructureOptions
) -> tuple[list[dict[str, Any]], dict[str, list[float]]]:
    """Every row planned on the same test clouds: per-cloud records and planning seconds."""
    planners = {p: make_planner(p) for p in {r[2] for r in options.rows}}
    records: list[dict[str, Any]] = []
    plan_secs: dict[str, list[float]] = {r[0]: [] for r in options.rows}
    draws = iter_test_scenes(
        resolve_test_objects(FAMILIES),
        n_test_objects=options.grasp_objects,
        views_per_object=options.grasp_views,
        n_points=2000,
        n_orient=8,
        seed=options.seed,
    )
    for draw in draws:
        for label, mname, pname in options.rows:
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
    models, info = train_models(options.l2, options)
    records, plan_secs = _plan_rows(models, options)
    by = {
        label: [float(bool(r["success"])) for r in records if r["method"] == label]
        for label, _, _ in options.rows
    }
    rows: list[dict[str, Any]] = []
    for label, _, _ in options.rows:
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
    mcnemar = paired_comparisons(records, [r[0] for r in options.rows], reference="MaxEnt")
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
        for label, _, _ in options.rows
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
            "l2": options.l2,
            "mlp": (
                {
                    "hidden": options.mlp_hidden,
                    "max_iter": options.mlp_max_iter,
                    "seed": options.mlp_seed,
                    "select": (
                        {
                            "l2": list(options.mlp_l2),
                            "restarts": options.mlp_restarts,
                            "validation": (
                                f"mug, seed {options.validation_seed}, 2000 points, 8 rolls, "
                                "6 demonstrated grasps"
                            ),
                        }
                        if options.mlp_select
                        else None
                    ),
                }
                if options.mlp
                else None
            ),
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
        (
            "| model | reward | learn s | L-BFGS iterations (converged) | lambda "
            "| planned rounds/added/stop |"
        ),
        "|---|---|---:|---|---:|---|",
    ]
    for m, inf in res["models"].items():
        pl = inf["planned"]
        pls = f"{pl['rounds']}/{pl['added']}/{pl['stop_reason']}" if pl else ""
        # (records merged from before the MLP rows carry no iterations / converged)
        its = "" if inf.get("iterations") is None else f"{inf['iterations']} ({inf['converged']})"
        L.append(
            f"| {m} | {inf.get('reward', 'kernel')} | {inf['learn_seconds']:.2f} | {its} | "
            f"{np.round(inf['lambda'], 3).tolist()} | {pls} |"
        )
    selected = {m: inf["selection"] for m, inf in res["models"].items() if inf.get("selection")}
    if selected:
        sel_cfg = (pr.get("mlp") or {}).get("select") or {}
        L += [
            "",
            (
                f"Model selection of the MLP fits (held-out object: "
                f"{sel_cfg.get('validation', '?')}); every candidate:"
            ),
            "",
            (
                "| model | l2 | restart | training objective | held-out log-lik "
                "| iterations | chosen |"
            ),
            "|---|---:|---:|---:|---:|---:|---|",
        ]
        for m, sel in selected.items():
            for c in sel["candidates"]:
                chosen = (c["l2"], c["restart"]) == (sel["chosen"]["l2"], sel["chosen"]["restart"])
                held = c.get("heldout_loglik")
                L.append(
                    f"| {m} | {c['l2']:g} | {c['restart']} | {c['objective']:.4g} | "
                    f"{'' if held is None else f'{held:.4g}'} | {c['iterations']} "
                    f"({c['converged']}) | {'yes' if chosen else ''} |"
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
    """``grasp_structure.{json,md}`` in ``options.out`` (``grasp_mlp.{json,md}`` with
    ``options.mlp``, ``grasp_mlp_select`` with ``options.mlp_select``)."""
    command = command_line("grasp_structure", options.argv)
    title = (
        "Grasp: MLP reward beside the kernel rows"
        + (", l2 and restarts chosen on a held-out mug" if options.mlp_select else "")
        if options.mlp
        else "Grasp: does the learned structure help?"
    )
    text = "\n".join([f"# {title} (`{command}`)", "", *grasp_markdown(res)])
    name = (
        ("grasp_mlp_select" if options.mlp_select else "grasp_mlp")
        if options.mlp
        else "grasp_structure"
    )
    return write_results(options.out, name, res, text + "\n", indent=1)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.grasp_structure [flags]``."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--l2", type=float, default=1e-2)
    ap.add_argument("--grasp-objects", type=int, default=9)
    ap.add_argument("--grasp-views", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    ap.add_argument("--mlp", action="store_true", help="add the MLP-reward rows (issue 16)")
    ap.add_argument("--mlp-hidden", type=int, default=16)
    ap.add_argument("--mlp-max-iter", type=int, default=500)
    ap.add_argument("--mlp-seed", type=int, default=0)
    ap.add_argument(
        "--mlp-select",
        action="store_true",
        help="choose the MLP fits' l2 and restart on a held-out mug (grasp_mlp_select)",
    )
    ap.add_argument("--mlp-l2", type=float, nargs="+", default=[1e-2, 1e-1, 1.0, 3.0, 10.0])
    ap.add_argument("--mlp-restarts", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="one object per family (4 clouds)")
    words = list(argv) if argv is not None else sys.argv[1:]
    a = ap.parse_args(words)
    options = GraspStructureOptions(
        seed=a.seed,
        l2=a.l2,
        grasp_objects=1 if a.quick else a.grasp_objects,
        grasp_views=a.grasp_views,
        mlp=a.mlp,
        mlp_hidden=a.mlp_hidden,
        mlp_max_iter=a.mlp_max_iter,
        mlp_seed=a.mlp_seed,
        mlp_select=a.mlp_select,
        mlp_l2=tuple(a.mlp_l2),
        mlp_restarts=a.mlp_restarts,
        out=a.out if a.out is not None else default_results_dir(),
        argv=words,
    )
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    torch.set_num_threads(1)
    js, md = write(run(options), options)
    logger.info("wrote %s and %s", js, md)


if __name__ == "__main__":
    main()
