"""What a user gets on their own MDP with the default settings (issue 15).

Every task is built the way ``train.py env=gym env.id=...`` and the README's API snippet build
it (one code path: :func:`salnet.envs.gym.from_gymnasium` with its defaults, the full optimal
expert of the true reward, ``fixed_reward=task.pinned_weights()``), learned once on the clean
MDP and planned on test MDPs whose features carry the toy_text noise of
the structure-benefit study (:mod:`salnet.experiments.studies.common`: a spurious "bad" feature
U[0, 0.2] on a fraction p of the safe
states; p = 0 is the clean task). Plans over the environment's episode length (100 steps where
it has none), planning discount the MDP's own (0.95); scored by the **exact** undiscounted
episode return from the environment's start distribution (what ``evaluate.py`` reports).

Rows:

* ``SAL <planner>``: SAL with the default learning start (``learning_start="auto"``: 1 on every
  demonstrated state with a real choice of action) planned through
  :func:`salnet.planning.plan_with_model` (the planner's score uses the model's own ``mu0``) with
  each planner: ``greedy`` (SAL's reward with lambda = 0: "SAL greedy", the reference),
  ``alpha_expansion`` (Algorithm 2), ``alpha_expansion_rescaled`` and ``map``;
* ``SAL env-start a2``: the pipeline before issue 15 (learned under the environment's start
  distribution, Algorithm 2);
* ``MaxEnt``: MaxEnt with the same defaults, planned greedily.

Environments: FrozenLake 4x4 and 8x8 (slippery), CliffWalking, Taxi, and ``--random N`` random
slippery FrozenLake maps (``generate_random_map``, sizes 5..10, seeds 0..N-1) that the project
never tuned on. Per (env, p, row): mean return over the noise draws, paired difference to SAL
greedy and to MaxEnt with its s.e. over the draws; the goal check: a row fails where it is
below SAL greedy by more than 2 paired s.e. in any (env, p) cell (with zero s.e.: by more than
1e-9).

    .venv/bin/python -m salnet.experiments.studies.user_defaults          # ~10-25 min, 1 core
    .venv/bin/python -m salnet.experiments.studies.user_defaults --quick  # 4x4 + 2 random maps

Writes ``user_defaults{,_quick}.{json,md}`` into ``--out`` (default ``bench/results/``).
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import salnet
from salnet.evaluation import exact_expected_return
from salnet.experiments.stats import paired_difference, significantly_below
from salnet.experiments.studies.common import (
    check_nonnegative_int,
    command_line,
    default_results_dir,
    noised_features,
    safe_states,
    with_features,
)
from salnet.planning import make_planner, plan_with_model

logger = logging.getLogger(__name__)

PLANNERS = ("greedy", "alpha_expansion", "alpha_expansion_rescaled", "map")
ROWS = tuple(f"SAL {p}" for p in PLANNERS) + ("SAL env-start a2", "MaxEnt")
REFERENCE = "SAL greedy"
NAMED: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("frozenlake4", "FrozenLake-v1", {"is_slippery": True}),
    ("frozenlake8", "FrozenLake-v1", {"is_slippery": True, "map_name": "8x8"}),
    ("cliffwalking", "CliffWalking-v0", {}),
    ("taxi", "Taxi-v3", {}),
)


def random_maps(n: int) -> list[tuple[str, str, dict[str, Any]]]:
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    sizes = [5, 6, 7, 8, 9, 10]
    out = []
    for i in range(n):
        size = sizes[i % len(sizes)]
        desc = generate_random_map(size=size, p=0.8, seed=i)
        out.append((f"random{size}x{size}_s{i}", "FrozenLake-v1", {"desc": desc}))
    return out


def run_env(
    label: str,
    env_id: str,
    kwargs: dict[str, Any],
    levels: Sequence[float],
    draws: int,
    seed: int,
) -> dict[str, Any]:
    """One environment: SAL, SAL env-start and MaxEnt learned once, every row planned."""
    import gymnasium as gym

    from salnet.envs.gym import from_gymnasium

    env = gym.make(env_id, **kwargs)
    task = from_gymnasium(env)  # the API's defaults (= env=gym's)
    expert: Any = salnet.solve(task.mdp, task.reward).policy
    demo = salnet.Demonstration.full(task.mdp, expert)
    H = int(task.episode_steps or 100)
    fixed = task.pinned_weights()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sal = salnet.learn(task.mdp, demo, method="sal", fixed_reward=fixed, check_separable=False)
        t_sal = time.perf_counter() - t0
        old = salnet.learn(
            task.mdp,
            demo,
            method="sal",
            fixed_reward=fixed,
            learning_start="env",
            check_separable=False,
        )
        maxent = salnet.learn(
            task.mdp, demo, method="maxent", fixed_reward=fixed, check_separable=False
        )
    planners = {p: make_planner(p) for p in PLANNERS}
    jobs = {f"SAL {p}": (sal, planners[p], "model") for p in PLANNERS}
    jobs["SAL env-start a2"] = (old, planners["alpha_expansion"], "mdp")
    jobs["MaxEnt"] = (maxent, planners["greedy"], "model")
    safe, rule = safe_states(task, expert.cpu().numpy())
    expert_return = exact_expected_return(task.mdp, expert, task.reward, horizon=H)
    returns: dict[str, dict[str, list[float]]] = {}
    secs: dict[str, list[float]] = {}
    for p in levels:
        for d in range(draws if p > 0 else 1):
            rng = np.random.default_rng([seed, round(p * 1e6), d])
            mdp = (
                task.mdp if p == 0 else with_features(task.mdp, noised_features(task, p, rng, safe))
            )
            for row, (model, planner, start) in jobs.items():
                t = time.perf_counter()
                plan = plan_with_model(model, mdp, planner, horizon=H, start=start)
                secs.setdefault(row, []).append(time.perf_counter() - t)
                ret = exact_expected_return(mdp, plan.policy, task.reward)
                returns.setdefault(str(p), {}).setdefault(row, []).append(ret)
        logger.info("%s p=%.2f done", label, p)
    return {
        "env_id": env_id,
        "kwargs": {k: v for k, v in kwargs.items()},
        "states": int(task.mdp.num_states),
        "horizon": H,
        "expert_return": expert_return,
        "safe_rule": rule,
        "learn_seconds_sal": t_sal,
        "sal_theta": sal.theta.tolist(),
        "sal_lambda": sal.lam.tolist(),
        "env_start_lambda": old.lam.tolist(),
        "plan_seconds": {k: float(np.median(v)) for k, v in secs.items()},
        "returns": returns,
    }


def summarise(results: dict[str, Any]) -> dict[str, Any]:
    cells: list[dict[str, Any]] = []
    failing: dict[str, list[str]] = {r: [] for r in ROWS}
    for env, res in results.items():
        for p, rows in res["returns"].items():
            ref, mx = rows[REFERENCE], rows["MaxEnt"]
            for row in ROWS:
                dg, sg = paired_difference(rows[row], ref)
                dm, sm = paired_difference(rows[row], mx)
                cells.append(
                    {
                        "env": env,
                        "noise": float(p),
                        "row": row,
                        "mean": float(np.mean(rows[row])),
                        "vs_greedy": dg,
                        "vs_greedy_se": sg,
                        "vs_maxent": dm,
                        "vs_maxent_se": sm,
                    }
                )
                if significantly_below(dg, sg):
                    failing[row].append(f"{env} p={p}")
    worst = {}
    for row in ROWS:
        mine = [c for c in cells if c["row"] == row]
        w = min(mine, key=lambda c: c["vs_greedy"])
        worst[row] = {k: w[k] for k in ("env", "noise", "vs_greedy", "vs_greedy_se")}
    return {"cells": cells, "failing": failing, "worst_vs_greedy": worst}


def _se(se: float) -> str:
    """A standard error for the tables: ``0 (1 draw)`` where there is a single, deterministic
    draw (``nan``)."""
    return "0 (1 draw)" if np.isnan(se) else f"{se:.3f}"


def write_markdown(path: Path, payload: dict[str, Any]) -> None:
    res, summ = payload["results"], payload["summary"]
    envs = list(res)
    levels = sorted({c["noise"] for c in summ["cells"]})
    lines = [
        "# What a user gets with the defaults (salnet.experiments.studies.user_defaults)",
        "",
        f"Command: `{payload['command']}`; {payload['machine']}; {payload['seconds']:.0f} s.",
        "",
        "Mean exact return (undiscounted, from the environment's start) per env and noise level;",
        "`SAL greedy` is what the defaults plan (salnet.planning.DEFAULT_PLANNER = greedy),",
        "the expert's return on the clean task in the first column. ✗: the row is below SAL",
        "greedy by more than 2 paired s.e. in at least one (env, p) cell.",
        "",
    ]
    for p in levels:
        lines += [f"## noise p = {p:g}", ""]
        lines.append("| row | " + " | ".join(envs) + " |")
        lines.append("|---|" + "---:|" * len(envs))
        lines.append(
            "| expert (clean) | "
            + " | ".join(f"{res[e]['expert_return']:.3f}" for e in envs)
            + " |"
        )
        for row in ROWS:
            vals = []
            for e in envs:
                c = next(
                    c
                    for c in summ["cells"]
                    if c["env"] == e and c["noise"] == p and c["row"] == row
                )
                vals.append(f"{c['mean']:.3f}")
            lines.append(
                f"| {row}{' ✗' if summ['failing'][row] else ''} | " + " | ".join(vals) + " |"
            )
        lines.append("")
    lines += [
        "## Summary per row",
        "",
        (
            "| row | worst cell vs SAL greedy (paired diff ± s.e.) "
            "| cells below SAL greedy (> 2 s.e.) |"
        ),
        "|---|---|---|",
    ]
    for row in ROWS:
        fails, w = summ["failing"][row], summ["worst_vs_greedy"][row]
        lines.append(
            f"| {row} | {w['vs_greedy']:+.3f} ± {_se(w['vs_greedy_se'])} ({w['env']} "
            f"p={w['noise']:g}) | "
            f"{len(fails)}{': ' + ', '.join(fails[:6]) if fails else ''}"
            f"{' ...' if len(fails) > 6 else ''} |"
        )
    lines += [
        "",
        "Median planning seconds per plan: "
        + "; ".join(
            f"{e}: "
            + ", ".join(
                f"{r.removeprefix('SAL ')} {s:.3f}" for r, s in res[e]["plan_seconds"].items()
            )
            for e in envs[:4]
        ),
        "",
    ]
    from salnet.experiments.runs import write_text

    write_text(path, "\n".join(lines))


@dataclass
class UserDefaultsOptions:
    """Settings of the user-defaults study (the command line's flags).

    Attributes:
        quick: FrozenLake 4x4 and 2 random maps, 3 draws, levels 0 and 1.
        random: random FrozenLake maps (full run).
        draws: noise draws per (env, p > 0) (full run).
        seed: seed of the noise draws.
        report_only: rewrite the Markdown from the existing JSON (no rerun).
        out: results folder.
        argv: the command-line words.
    """

    quick: bool = False
    random: int = 6
    draws: int = 10
    seed: int = 0
    report_only: bool = False
    out: Path = field(default_factory=default_results_dir)
    argv: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_nonnegative_int("random", self.random)
        check_nonnegative_int("draws", self.draws, minimum=1)
        check_nonnegative_int("seed", self.seed)
        self.out = Path(self.out)

    @property
    def stem(self) -> str:
        """File stem of the results."""
        return "user_defaults_quick" if self.quick else "user_defaults"


def run(options: UserDefaultsOptions) -> dict[str, Any]:
    """Learns and plans every environment with the defaults.

    Returns:
        ``{"command", "machine", "seconds", "levels", "draws", "results", "summary"}``
        (JSON-serialisable with :func:`~salnet.experiments.runs.json_default`).
    """
    t0 = time.perf_counter()
    if options.quick:
        envs, draws = NAMED[:1] + tuple(random_maps(2)), 3
        levels: tuple[float, ...] = (0.0, 1.0)
    else:
        envs = NAMED + tuple(random_maps(options.random))
        draws, levels = options.draws, (0.0, 0.5, 1.0)
    results = {}
    for label, env_id, kwargs in envs:
        results[label] = run_env(label, env_id, kwargs, levels, draws, options.seed)
    payload: dict[str, Any] = {
        "command": command_line("user_defaults", options.argv),
        "machine": f"{platform.machine()} {platform.python_version()}, torch 1 thread",
        "seconds": time.perf_counter() - t0,
        "levels": list(levels),
        "draws": draws,
        "results": results,
    }
    payload["summary"] = summarise(results)
    return payload


def write(payload: dict[str, Any], options: UserDefaultsOptions) -> Path:
    """``<stem>.{json,md}`` in ``options.out``; returns the Markdown's path."""
    from salnet.experiments.runs import json_default, write_text

    options.out.mkdir(parents=True, exist_ok=True)
    write_text(
        options.out / f"{options.stem}.json", json.dumps(payload, indent=1, default=json_default)
    )
    md = options.out / f"{options.stem}.md"
    write_markdown(md, payload)
    return md


def parse_args(argv: Sequence[str] | None = None) -> UserDefaultsOptions:
    """The command line as :class:`UserDefaultsOptions`."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--random", type=int, default=6, help="random FrozenLake maps")
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--report-only",
        action="store_true",
        help="rewrite the Markdown from the existing JSON (no rerun)",
    )
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    words = list(argv) if argv is not None else sys.argv[1:]
    a = ap.parse_args(words)
    return UserDefaultsOptions(
        quick=a.quick,
        random=a.random,
        draws=a.draws,
        seed=a.seed,
        report_only=a.report_only,
        out=a.out if a.out is not None else default_results_dir(),
        argv=words,
    )


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.user_defaults [flags]``."""
    options = parse_args(argv)
    if options.report_only:
        path = options.out / f"{options.stem}.json"
        payload = json.loads(path.read_text())
        payload["summary"] = summarise(payload["results"])
        md = options.out / f"{options.stem}.md"
        write_markdown(md, payload)
        print(md.read_text())
        return
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    logger.setLevel(logging.INFO)
    import torch

    torch.set_num_threads(1)
    md = write(run(options), options)
    print(md.read_text())


if __name__ == "__main__":
    main()
