"""Honest reproduction of Fig. 2(e, f): SAL vs MaxEnt IRL under several weight normalisations.

The expert of Fig. 2(a) is exactly optimal for the features, so the one-state neighbourhood is
separable and plain maximum-likelihood weights do not exist: the prior (``l2``) or the
normalisation (``theta_1 = 1``) decides the learned ratios ``theta_2 / theta_1`` and
``lambda / theta_1``, and with them which method wins. Since Algorithm 2 (argmax or Potts MAP)
is invariant to a common positive rescaling of ``(theta, lambda)``, those two ratios are all
that matters for planning. This script evaluates, with common random numbers (same noise maps,
start states and transition uniforms for every model at a given (map, level, draw)):

1. ``paper``: the weights reported in sec. 4.1, SAL (1.2, -18.0), lambda = 0.28 with
   alpha-expansion; MaxEnt (1.2, -20.7) greedy;
2. ``l2_free``: learned with a shared L2 prior and theta_1 free (``--l2-free``, default the
   method configs' 0.01 and the fig2_paper_protocol's 0.001);
3. ``fixed``: learned with theta_1 = 1 and l2 = 0.01 (the default ``conf/method/*.yaml``),
   with the discounted learning objective (gamma = 0.95) and, as ``..._H50``, with the planning
   objective itself (finite horizon 50, gamma = 1: the one-state set is then re-solved exactly,
   since the grid is not layered);
4. ablations for every variant: ``sal_greedy`` (SAL's weights, lambda ignored, greedy) and
   ``maxent_mrf`` (MaxEnt's weights with SAL's ``lambda / theta_1`` rescaled to MaxEnt's
   ``theta_1``, alpha-expansion);

plus a reference line, the true weights (1, -20) planned greedily.

Decomposition: ``SAL - MaxEnt = (SAL - SAL_greedy) + (SAL_greedy - MaxEnt)``, the MRF's own
effect on SAL's weights plus the weight-ratio effect (both planned greedily).

Statistics per (model, map, level): ``mean`` over all trials (= mean of the D per-draw means)
and ``se`` = SE over the D noise draws (the library's ``stderr_draws``). Paired differences:
``diff_d = mean_A,d - mean_B,d`` over the same draws, ``se = std(diff_d, ddof=1) / sqrt(D)``.
High-noise summaries average the paired differences over the levels >= 0.6 (levels are
independent draws, so their SEs add in quadrature).

The evaluation loop is built from the public pieces of
:func:`salnet.experiments.gridworld.evaluate_gridworld` (one noise draw:
:func:`~salnet.experiments.gridworld.noise_draw`; one model scored on it:
:func:`~salnet.experiments.gridworld.score_on_draw`), scoring every model on each draw so that
paired differences can be formed; a self-check at start-up asserts that it reproduces
``evaluate_gridworld`` on a small case.

Usage (from the repository root):

    .venv/bin/python -m salnet.experiments.studies.fig2_reproduction    # full eval/fig2 protocol
    .venv/bin/python -m salnet.experiments.studies.fig2_reproduction --num-trials 20000 \
        --noise-levels 0 0.2 0.4 0.6 0.8 1

Writes ``bench/results/fig2_reproduction.{json,md,csv,png}`` (``--out``: the path stem).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from salnet.envs import gridworld as gw
from salnet.experiments.gridworld import (
    evaluate_gridworld,
    model_from_weights,
    noise_draw,
    resolve_map,
    score_on_draw,
    train_gridworld,
)
from salnet.experiments.runs import pinned_threads, write_csv, write_text
from salnet.experiments.stats import standard_error
from salnet.experiments.studies.common import (
    check_nonnegative_int,
    command_line,
    default_results_dir,
)
from salnet.learning import LearnedModel

logger = logging.getLogger(__name__)

ROLES = ("sal", "maxent", "sal_greedy", "maxent_mrf")
ROLE_LABEL = {
    "sal": "SAL (alpha-exp)",
    "maxent": "MaxEnt (greedy)",
    "sal_greedy": "SAL weights, greedy",
    "maxent_mrf": "MaxEnt weights + SAL lambda/theta1, alpha-exp",
    "reference": "true weights (1, -20), greedy",
}
PAIRS = (  # (name, A, B): paired difference A - B
    ("SAL - MaxEnt", "sal", "maxent"),
    ("MRF effect: SAL - SAL_greedy", "sal", "sal_greedy"),
    ("ratio effect: SAL_greedy - MaxEnt", "sal_greedy", "maxent"),
    ("MRF on MaxEnt: MaxEnt_mrf - MaxEnt", "maxent_mrf", "maxent"),
)


@dataclass
class Spec:
    """One model evaluated: a variant, a role, weights and a planner."""

    variant: str
    role: str
    theta: tuple[float, ...]
    lam: tuple[float, ...]
    planner: str
    model: LearnedModel | None = None  # None: a record read back from the results

    @property
    def key(self) -> str:
        return f"{self.variant}/{self.role}"

    @property
    def ratio(self) -> float:
        return self.theta[1] / self.theta[0]

    @property
    def lam_ratio(self) -> float:
        return self.lam[0] / self.theta[0] if self.lam else 0.0


def _spec(
    variant: str, role: str, theta: Sequence[float], lam: Sequence[float], planner: str
) -> Spec:
    theta, lam = tuple(float(x) for x in theta), tuple(float(x) for x in lam)
    return Spec(
        variant,
        role,
        theta,
        lam,
        planner,
        model_from_weights(theta, lam if planner != "greedy" else (), method=role),
    )


def variant_specs(
    variant: str,
    sal_theta: Sequence[float],
    sal_lam: Sequence[float],
    me_theta: Sequence[float],
) -> list[Spec]:
    """The four roles of one variant from SAL's (theta, lambda) and MaxEnt's theta."""
    lam_for_me = (sal_lam[0] / sal_theta[0] * me_theta[0],)  # same lambda / theta_1 as SAL
    return [
        _spec(variant, "sal", sal_theta, sal_lam, "alpha_expansion"),
        _spec(variant, "maxent", me_theta, (), "greedy"),
        _spec(variant, "sal_greedy", sal_theta, (), "greedy"),
        _spec(variant, "maxent_mrf", me_theta, lam_for_me, "alpha_expansion"),
    ]


def build_specs(
    l2_free: list[float], l2_fixed: float, max_iter: int
) -> tuple[list[Spec], list[dict[str, Any]]]:
    specs = variant_specs("paper", (1.2, -18.0), (0.28,), (1.2, -20.7))
    trained: list[dict[str, Any]] = []
    # (variant, l2, fixed theta1, learning objective): the default learns with the discounted
    # likelihood (gamma = 0.95); "H50" learns with the planning objective (H = 50, gamma = 1).
    discounted: dict[str, Any] = {"learning_discount": 0.95, "learning_horizon": None}
    settings: list[tuple[str, float, float | None, dict[str, Any]]] = [
        (f"l2_free_{l2:g}", l2, None, discounted) for l2 in l2_free
    ]
    settings.append((f"fixed_theta1_l2_{l2_fixed:g}", l2_fixed, 1.0, discounted))
    settings.append(
        (
            f"fixed_theta1_l2_{l2_fixed:g}_H50",
            l2_fixed,
            1.0,
            {"learning_discount": 1.0, "learning_horizon": 50},
        )
    )
    for variant, l2, fixed, objective in settings:
        got = {}
        for method in ("sal", "maxent"):
            _model, met = train_gridworld(
                method=method,
                l2=l2,
                fixed_goal_weight=fixed,
                max_iter=max_iter,
                progress=False,
                **objective,
            )
            got[method] = (tuple(met["reward_weights"]), tuple(met["edge_weights"] or ()))
            trained.append(
                {
                    "variant": variant,
                    "method": method,
                    "l2": l2,
                    "fixed_goal_weight": fixed,
                    **objective,
                    **{
                        k: met[k]
                        for k in (
                            "reward_weights",
                            "edge_weights",
                            "objective",
                            "iterations",
                            "converged",
                            "stop_reason",
                            "separable",
                            "wall_seconds",
                        )
                    },
                }
            )
            logger.info(
                "%s %s: theta %s lambda %s (%s, separable=%s)",
                variant,
                method,
                met["reward_weights"],
                met["edge_weights"],
                met["stop_reason"],
                met["separable"],
            )
        specs += variant_specs(variant, got["sal"][0], got["sal"][1], got["maxent"][0])
    specs.append(_spec("reference", "reference", gw.TRUE_WEIGHTS, (), "greedy"))
    return specs, trained


def run_draws(
    specs: Sequence[Spec],
    *,
    maps: Sequence[str],
    levels: Sequence[float],
    draws: int,
    num_trials: int,
    seed: int,
    plan_horizon: int = 50,
    plan_discount: float = 1.0,
    trial_length: int = 50,
    amplitude: float = 0.2,
    mode: str = "uniform",
    pool: str = "free",
    start: str = "free",
    slip: float = 0.05,
    planner_options: dict[str, dict[str, Any]] | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Per-draw Monte Carlo means and exact expectations of every spec (common random numbers).

    Mirrors evaluate_gridworld's loop body for each (map, level, draw) and re-seeds the trial
    generator from the same key for every spec.
    """
    from salnet.planning import make_planner

    opts = planner_options or {
        "alpha_expansion": {"backend": "pymaxflow", "max_cycles": 100},
        "greedy": {},
    }
    planners = {name: make_planner(name, discount=plan_discount, **kw) for name, kw in opts.items()}
    per_draw = num_trials // draws
    rows = []
    total = len(maps) * len(levels) * draws
    done, t0 = 0, time.perf_counter()
    for map_ref in maps:
        layout = resolve_map(map_ref)
        name = str(map_ref)
        for p in levels:
            for d in range(draws):
                nd = noise_draw(
                    layout,
                    map_label=name,
                    noise=p,
                    draw=d,
                    seed=seed,
                    noise_amplitude=amplitude,
                    noise_mode=mode,
                    noise_pool=pool,
                    start=start,
                    slip=slip,
                    true_weights=gw.TRUE_WEIGHTS,
                )
                for s in specs:
                    assert s.model is not None, s.key  # specs built here carry their model
                    sc = score_on_draw(
                        s.model,
                        nd,
                        planner=planners[s.planner],
                        plan_horizon=plan_horizon,
                        trial_length=trial_length,
                        num_trials=per_draw,
                    )
                    rows.append(
                        {
                            "key": s.key,
                            "map": name,
                            "noise": p,
                            "draw": d,
                            "mean": sc.mean,
                            "sumsq": float(np.sum((sc.returns - sc.returns.mean()) ** 2)),
                            "n": len(sc.returns),
                            "exact": sc.exact,
                            "plan_seconds": sc.plan_seconds,
                        }
                    )
                done += 1
                if progress and (done % 10 == 0 or done == total):
                    el = time.perf_counter() - t0
                    print(
                        f"  {done}/{total} draws, {el:.0f}s elapsed, "
                        f"~{el / done * (total - done):.0f}s left",
                        file=sys.stderr,
                        flush=True,
                    )
    return rows


def self_check(seed: int) -> None:
    """The loop above reproduces evaluate_gridworld exactly (means, exact values)."""
    specs = variant_specs("check", (1.2, -18.0), (0.28,), (1.2, -20.7))[:2]
    rows = run_draws(
        specs, maps=["test1"], levels=[0.6], draws=2, num_trials=2000, seed=seed, progress=False
    )
    for s in specs:
        lib = evaluate_gridworld(
            (s.theta, s.lam if s.planner != "greedy" else ()),
            maps=["test1"],
            noise_levels=[0.6],
            noise_draws=2,
            num_trials=2000,
            planner=s.planner,
            planner_options={"backend": "pymaxflow", "max_cycles": 100}
            if s.planner == "alpha_expansion"
            else {},
            seed=seed,
            progress=False,
        ).records[0]
        mine = [r for r in rows if r["key"] == s.key]
        mean = float(np.mean([r["mean"] for r in mine]))
        exact = float(np.mean([r["exact"] for r in mine]))
        assert abs(mean - lib["mean"]) < 1e-9 and abs(exact - lib["exact"]) < 1e-9, (
            s.key,
            mean,
            lib["mean"],
            exact,
            lib["exact"],
        )
    logger.info("self-check: per-draw loop reproduces evaluate_gridworld")


def aggregate(
    rows: Sequence[dict[str, Any]],
    specs: Sequence[Spec],
    maps: Sequence[str],
    levels: Sequence[float],
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Per-(spec, map, level) records and per-(variant, pair, map, level) paired differences."""
    by: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault((r["key"], r["map"], r["noise"]), []).append(r)
    recs, diffs = [], []
    for s in specs:
        for m in maps:
            for p in levels:
                rs = sorted(by[(s.key, m, p)], key=lambda r: r["draw"])
                n = sum(r["n"] for r in rs)
                mean = sum(r["mean"] * r["n"] for r in rs) / n
                ss = sum(r["sumsq"] + r["n"] * (r["mean"] - mean) ** 2 for r in rs)
                recs.append(
                    {
                        "kind": "method",
                        "variant": s.variant,
                        "role": s.role,
                        "map": m,
                        "noise": p,
                        "mean": mean,
                        "se": standard_error([r["mean"] for r in rs]),
                        "se_pooled": math.sqrt(ss / (n - 1)) / math.sqrt(n),
                        "exact": float(np.mean([r["exact"] for r in rs])),
                        "exact_se": standard_error([r["exact"] for r in rs]),
                        "theta1": s.theta[0],
                        "theta2": s.theta[1],
                        "lambda": s.lam[0] if s.lam else 0.0,
                        "theta2_over_theta1": s.ratio,
                        "lambda_over_theta1": s.lam_ratio,
                        "planner": s.planner,
                        "plan_seconds": float(np.mean([r["plan_seconds"] for r in rs])),
                        "num_trials": n,
                        "noise_draws": len(rs),
                    }
                )
    variants = list(dict.fromkeys(s.variant for s in specs if s.role != "reference"))
    for v in variants:
        for pname, a, b in PAIRS:
            for m in maps:
                for p in levels:
                    ra = sorted(by[(f"{v}/{a}", m, p)], key=lambda r: r["draw"])
                    rb = sorted(by[(f"{v}/{b}", m, p)], key=lambda r: r["draw"])
                    dm = [x["mean"] - y["mean"] for x, y in zip(ra, rb, strict=False)]
                    de = [x["exact"] - y["exact"] for x, y in zip(ra, rb, strict=False)]
                    diffs.append(
                        {
                            "kind": "paired_diff",
                            "variant": v,
                            "role": pname,
                            "map": m,
                            "noise": p,
                            "mean": float(np.mean(dm)),
                            "se": standard_error(dm),
                            "exact": float(np.mean(de)),
                            "exact_se": standard_error(de),
                            "noise_draws": len(dm),
                        }
                    )
    return recs, diffs


def high_noise(
    diffs: Sequence[dict[str, Any]], variant: str, pair: str, m: str, threshold: float = 0.6
) -> tuple[float, float, int, int, int]:
    ds = [
        d
        for d in diffs
        if d["variant"] == variant
        and d["role"] == pair
        and d["map"] == m
        and d["noise"] >= threshold - 1e-9
    ]
    if not ds:
        return float("nan"), float("nan"), 0, 0, 0
    mean = float(np.mean([d["mean"] for d in ds]))
    se = math.sqrt(sum(d["se"] ** 2 for d in ds)) / len(ds)
    wins = sum(d["mean"] > 2 * d["se"] for d in ds)
    losses = sum(d["mean"] < -2 * d["se"] for d in ds)
    return mean, se, wins, losses, len(ds)


def verdict(mean: float, se: float) -> str:
    if mean > 2 * se:
        return "SAL better"
    if mean < -2 * se:
        return "MaxEnt better"
    return "no sig. difference"


CSV_FIELDS = (
    "kind",
    "variant",
    "role",
    "map",
    "noise",
    "mean",
    "se",
    "se_pooled",
    "exact",
    "exact_se",
    "theta1",
    "theta2",
    "lambda",
    "theta2_over_theta1",
    "lambda_over_theta1",
    "planner",
    "plan_seconds",
    "num_trials",
    "noise_draws",
)


def write_markdown(
    path: str | Path,
    recs: Sequence[dict[str, Any]],
    diffs: Sequence[dict[str, Any]],
    specs: Sequence[Spec],
    trained: Sequence[dict[str, Any]],
    maps: Sequence[str],
    levels: Sequence[float],
    args: Fig2Options,
    runtime: float,
    command: str,
) -> None:
    """The Markdown report (``args``: the run's options)."""
    variants = list(dict.fromkeys(s.variant for s in specs if s.role != "reference"))
    cell = {(r["variant"], r["role"], r["map"], r["noise"]): r for r in [*recs, *diffs]}
    L = []
    L.append("# Honest reproduction of Fig. 2(e, f): SAL vs MaxEnt IRL\n")
    L.append(
        f"Command: `{command}`  \nRuntime: {runtime:.0f} s wall clock "
        f"(1 thread, {platform.processor() or platform.machine()}, shared machine).\n"
    )
    L.append(
        "Protocol: test maps "
        + ", ".join(maps)
        + "; noise levels "
        + ", ".join(f"{p:g}" for p in levels)
        + f"; {args.noise_draws} noise draws per (map, level), {args.num_trials} trials per "
        "(map, level) split evenly over the draws; noise: free (non-bad) cells replaced by "
        "U[0, 0.2]; planning horizon 50, gamma = 1 (Algorithm 2; alpha-expansion with pymaxflow, "
        "100 cycles, for models with lambda > 0, per-state argmax otherwise); trials of length 50 "
        "from uniformly drawn free cells, scored with the noise-free true reward "
        f"phi1 - 20 phi2; seed {args.seed}, common random numbers: every model sees the same "
        "noise maps, start states and transition uniforms at a given (map, level, draw).\n"
    )
    L.append(
        "Cells: mean ± SE over the noise draws (`std(per-draw means)/sqrt(D)`). Paired "
        "differences: per-draw differences of the Monte Carlo means over the same draws, "
        "± their SE. High-noise summary: the paired differences averaged over the levels >= 0.6 "
        "(SE in quadrature over levels); 'SAL better' / 'MaxEnt better' when |diff| > 2 SE. "
        "Scale invariance: Algorithm 2 depends only on theta2/theta1 and lambda/theta1.\n"
    )
    # weights
    L.append("## Weights\n")
    L.append(
        "| variant | method | theta1 | theta2 | lambda | theta2/theta1 | lambda/theta1 | planner |"
    )
    L.append("|---|---|---:|---:|---:|---:|---:|---|")
    for s in specs:
        L.append(
            f"| {s.variant} | {ROLE_LABEL[s.role]} | {s.theta[0]:.4g} | {s.theta[1]:.4g} | "
            f"{(s.lam[0] if s.lam else 0):.4g} | {s.ratio:.3f} | {s.lam_ratio:.3f} | {s.planner} |"
        )
    L.append("")
    L.append("Training (train_gridworld, one-state neighbourhood, L-BFGS, learning gamma 0.95):\n")
    L.append("| variant | method | l2 | theta1 fixed | objective | iters | stop | separable |")
    L.append("|---|---|---:|---|---:|---:|---|---|")
    for t in trained:
        L.append(
            f"| {t['variant']} | {t['method']} | {t['l2']:g} | {t['fixed_goal_weight']} | "
            f"{t['objective']:.4f} | {t['iterations']} | {t['stop_reason']} | {t['separable']} |"
        )
    L.append("")
    # summary
    L.append("## Summary: paired SAL - MaxEnt at high noise (levels >= 0.6)\n")
    hdr = (
        "| variant | SAL th2/th1 | SAL lam/th1 | MaxEnt th2/th1 | "
        + " | ".join(f"{m}: SAL-MaxEnt (wins/losses of levels)" for m in maps)
        + " | "
        + " | ".join(f"{m}: MRF effect / ratio effect" for m in maps)
        + " | "
        + " | ".join(f"{m}: MRF on MaxEnt weights" for m in maps)
        + " | "
        + " | ".join(f"{m}: SAL-MaxEnt at 0 noise" for m in maps)
        + " |"
    )
    L.append(hdr)
    L.append("|---|---:|---:|---:|" + "---:|" * (4 * len(maps)))
    for v in variants:
        sal = next(s for s in specs if s.variant == v and s.role == "sal")
        me = next(s for s in specs if s.variant == v and s.role == "maxent")
        row = [v, f"{sal.ratio:.2f}", f"{sal.lam_ratio:.3f}", f"{me.ratio:.2f}"]
        for m in maps:
            mean, se, w, lo, k = high_noise(diffs, v, "SAL - MaxEnt", m)
            row.append(f"{mean:+.3f} ± {se:.3f} ({verdict(mean, se)}; {w}/{lo} of {k})")
        for m in maps:
            a, sa, *_ = high_noise(diffs, v, "MRF effect: SAL - SAL_greedy", m)
            b, sb, *_ = high_noise(diffs, v, "ratio effect: SAL_greedy - MaxEnt", m)
            row.append(f"{a:+.3f} ± {sa:.3f} / {b:+.3f} ± {sb:.3f}")
        for m in maps:
            c, sc, *_ = high_noise(diffs, v, "MRF on MaxEnt: MaxEnt_mrf - MaxEnt", m)
            row.append(f"{c:+.3f} ± {sc:.3f}")
        for m in maps:
            d = cell[(v, "SAL - MaxEnt", m, min(levels))]
            row.append(f"{d['mean']:+.3f} ± {d['se']:.3f}")
        L.append("| " + " | ".join(row) + " |")
    L.append("")
    L.append(
        "Wins/losses: the number of high-noise levels where the paired SAL - MaxEnt "
        "difference exceeds +2 SE / falls below -2 SE. MRF effect = SAL - (SAL weights "
        "planned greedily); ratio effect = (SAL weights greedy) - MaxEnt; they add up to "
        "SAL - MaxEnt. MRF on MaxEnt weights = (MaxEnt weights + SAL's lambda/theta1, "
        "alpha-expansion) - MaxEnt.\n"
    )
    # per variant tables
    for v in variants:
        sal = next(s for s in specs if s.variant == v and s.role == "sal")
        me = next(s for s in specs if s.variant == v and s.role == "maxent")
        L.append(f"## Variant `{v}`\n")
        L.append(
            f"SAL theta = ({sal.theta[0]:.4g}, {sal.theta[1]:.4g}), lambda = "
            f"{sal.lam[0]:.4g} (theta2/theta1 = {sal.ratio:.3f}, lambda/theta1 = "
            f"{sal.lam_ratio:.3f}); MaxEnt theta = ({me.theta[0]:.4g}, {me.theta[1]:.4g}) "
            f"(theta2/theta1 = {me.ratio:.3f}).\n"
        )
        for m in maps:
            L.append(f"**{m}**\n")
            L.append(
                "| noise | SAL | MaxEnt | SAL - MaxEnt (paired) | SAL greedy | "
                "MaxEnt + lambda | MRF effect | ratio effect | true w., greedy |"
            )
            L.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
            for p in levels:

                def f(role: str, vv: str = v, m: str = m, p: float = p) -> str:
                    r = cell[(vv, role, m, p)]
                    return f"{r['mean']:.3f} ± {r['se']:.3f}"

                def g(pair: str, v: str = v, m: str = m, p: float = p) -> str:
                    r = cell[(v, pair, m, p)]
                    return f"{r['mean']:+.3f} ± {r['se']:.3f}"

                L.append(
                    f"| {p:g} | {f('sal')} | {f('maxent')} | **{g('SAL - MaxEnt')}** | "
                    f"{f('sal_greedy')} | {f('maxent_mrf')} | "
                    f"{g('MRF effect: SAL - SAL_greedy')} | "
                    f"{g('ratio effect: SAL_greedy - MaxEnt')} | "
                    f"{f('reference', 'reference')} |"
                )
            L.append("")
    write_text(path, "\n".join(L) + "\n")


def write_figure(
    path: Path, recs: Sequence[dict[str, Any]], variants: Sequence[str], maps: Sequence[str]
) -> None:
    """Fig. 2(e, f) as measured: one panel per (variant, map)."""
    from matplotlib.figure import Figure

    from salnet.experiments.runs import save_figure

    styles = {
        "sal": ("C0", "-", "o"),
        "maxent": ("C3", "-", "s"),
        "sal_greedy": ("C0", "--", "^"),
        "maxent_mrf": ("C3", "--", "v"),
    }
    fig = Figure(figsize=(5.2 * len(maps), 3.3 * len(variants)), constrained_layout=True)
    axes = fig.subplots(len(variants), len(maps), squeeze=False, sharex=True)
    for i, v in enumerate(variants):
        for j, m in enumerate(maps):
            ax = axes[i][j]
            for role, (c, ls, mk) in styles.items():
                rs = sorted(
                    (r for r in recs if r["variant"] == v and r["role"] == role and r["map"] == m),
                    key=lambda r: r["noise"],
                )
                ax.errorbar(
                    [100 * r["noise"] for r in rs],
                    [r["mean"] for r in rs],
                    yerr=[r["se"] for r in rs],
                    color=c,
                    ls=ls,
                    marker=mk,
                    ms=4,
                    capsize=2,
                    lw=1.2,
                    label=ROLE_LABEL[role],
                )
            rs = sorted(
                (r for r in recs if r["role"] == "reference" and r["map"] == m),
                key=lambda r: r["noise"],
            )
            ax.plot(
                [100 * r["noise"] for r in rs],
                [r["mean"] for r in rs],
                color="0.6",
                ls=":",
                lw=1,
                label=ROLE_LABEL["reference"],
            )
            ax.set_title(f"{v}: {m}", fontsize=9)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel("avg true reward (50 steps)")
            if i == len(variants) - 1:
                ax.set_xlabel("noisy states (%)")
    axes[0][0].legend(fontsize=6, loc="lower left")
    save_figure(fig, path, dpi=110)


@dataclass
class Fig2Options:
    """Settings of the Fig. 2(e, f) reproduction (the command line's flags).

    Attributes:
        maps: test maps (shipped names or map files).
        noise_levels: fractions of noised free cells.
        noise_draws: noise draws per (map, level).
        num_trials: Monte Carlo trials per (map, level), split over the draws.
        seed: seed of the noise draws and trials.
        l2_free: prior strengths of the ``l2_free`` variants (theta_1 free).
        l2_fixed: prior strength of the ``fixed`` variants (theta_1 = 1).
        max_iter: L-BFGS iterations.
        out: path stem of the results (``.json``, ``.md``, ``.csv``, ``.png``).
        no_self_check: skip the start-up check against ``evaluate_gridworld``.
        argv: the command-line words (recorded in the Markdown).
    """

    maps: list[str] = field(default_factory=lambda: ["test1", "test2"])
    noise_levels: list[float] = field(
        default_factory=lambda: [round(0.1 * k, 1) for k in range(11)]
    )
    noise_draws: int = 10
    num_trials: int = 100_000
    seed: int = 0
    l2_free: list[float] = field(default_factory=lambda: [0.01, 0.001])
    l2_fixed: float = 0.01
    max_iter: int = 200
    out: Path = field(default_factory=lambda: default_results_dir() / "fig2_reproduction")
    no_self_check: bool = False
    argv: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.maps:
            raise ValueError("maps: expected at least one map")
        if not self.noise_levels or any(not 0.0 <= float(p) <= 1.0 for p in self.noise_levels):
            raise ValueError(f"noise_levels: expected fractions in [0, 1], got {self.noise_levels}")
        check_nonnegative_int("noise_draws", self.noise_draws, minimum=1)
        check_nonnegative_int("num_trials", self.num_trials, minimum=self.noise_draws)
        check_nonnegative_int("seed", self.seed)
        check_nonnegative_int("max_iter", self.max_iter, minimum=1)
        for name, value in [*(("l2_free", v) for v in self.l2_free), ("l2_fixed", self.l2_fixed)]:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise ValueError(f"{name}: expected numbers > 0, got {value!r}")
        self.out = Path(self.out)


def run(options: Fig2Options) -> dict[str, Any]:
    """The benchmark: trains the variants, scores every spec on the same draws.

    Returns:
        ``{"command", "runtime_seconds", "maps", "levels", "specs", "trained", "records",
        "diffs"}`` (JSON-serialisable; ``specs`` without their models).
    """
    command = command_line("fig2_reproduction", options.argv)
    t0 = time.perf_counter()
    if not options.no_self_check:
        self_check(options.seed)
    specs, trained = build_specs(list(options.l2_free), options.l2_fixed, options.max_iter)
    levels = [float(p) for p in options.noise_levels]
    rows = run_draws(
        specs,
        maps=options.maps,
        levels=levels,
        draws=options.noise_draws,
        num_trials=options.num_trials,
        seed=options.seed,
    )
    recs, diffs = aggregate(rows, specs, options.maps, levels)
    return {
        "command": command,
        "runtime_seconds": time.perf_counter() - t0,
        "maps": [str(m) for m in options.maps],
        "levels": levels,
        "specs": [{k: v for k, v in asdict(s).items() if k != "model"} for s in specs],
        "trained": trained,
        "records": recs,
        "diffs": diffs,
    }


def write(results: dict[str, Any], options: Fig2Options) -> Path:
    """``<out>.{json,csv,md,png}``; returns the Markdown's path."""
    from salnet.experiments.runs import json_default

    out = options.out
    out.parent.mkdir(parents=True, exist_ok=True)
    specs = [
        Spec(s["variant"], s["role"], tuple(s["theta"]), tuple(s["lam"]), s["planner"])
        for s in results["specs"]
    ]
    recs, diffs, maps = results["records"], results["diffs"], results["maps"]
    write_text(out.with_suffix(".json"), json.dumps(results, indent=1, default=json_default))
    write_csv(out.with_suffix(".csv"), recs + diffs, CSV_FIELDS)
    write_markdown(
        out.with_suffix(".md"),
        recs,
        diffs,
        specs,
        results["trained"],
        maps,
        results["levels"],
        options,
        results["runtime_seconds"],
        results["command"],
    )
    variants = list(dict.fromkeys(s.variant for s in specs if s.role != "reference"))
    write_figure(out.with_suffix(".png"), recs, variants, maps)
    return out.with_suffix(".md")


def parse_args(argv: Sequence[str] | None = None) -> Fig2Options:
    """The command line as :class:`Fig2Options`."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--maps", nargs="+", default=["test1", "test2"])
    ap.add_argument(
        "--noise-levels", nargs="+", type=float, default=[round(0.1 * k, 1) for k in range(11)]
    )
    ap.add_argument("--noise-draws", type=int, default=10)
    ap.add_argument("--num-trials", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--l2-free", nargs="+", type=float, default=[0.01, 0.001])
    ap.add_argument("--l2-fixed", type=float, default=0.01)
    ap.add_argument("--max-iter", type=int, default=200)
    ap.add_argument(
        "--out", type=Path, default=None, help="path stem (bench/results/fig2_reproduction)"
    )
    ap.add_argument("--no-self-check", action="store_true")
    words = list(argv) if argv is not None else sys.argv[1:]
    a = ap.parse_args(words)
    return Fig2Options(
        maps=a.maps,
        noise_levels=a.noise_levels,
        noise_draws=a.noise_draws,
        num_trials=a.num_trials,
        seed=a.seed,
        l2_free=a.l2_free,
        l2_fixed=a.l2_fixed,
        max_iter=a.max_iter,
        out=a.out if a.out is not None else default_results_dir() / "fig2_reproduction",
        no_self_check=a.no_self_check,
        argv=words,
    )


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.fig2_reproduction [flags]``."""
    options = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("salnet").setLevel(logging.ERROR)  # separability warnings: expected
    logger.setLevel(logging.INFO)
    with pinned_threads(1):  # torch and the numpy / scipy BLAS pools (issue 10)
        results = run(options)
    md = write(results, options)
    text = md.read_text()
    print(text[text.index("## Summary") : text.index("## Variant")])
    logger.info("wrote %s.{json,md,csv,png} in %.0f s", options.out, results["runtime_seconds"])


if __name__ == "__main__":
    main()
