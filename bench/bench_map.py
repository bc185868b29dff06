"""Benchmark (issue 18, part 1): the model-consistent ``map`` planner against Algorithm 2.

Discounted planning (``plan_stationary``, the objective ``one_state+planned`` learning plans
with) on gridworlds of ``salnet.envs.gridworld`` (the shipped 10x25 training map and seeded
``random_layout`` grids), with the weights SAL learns from the expert on that grid. Per size:

* Algorithm 2 (``alpha_expansion``, MRF policy iteration), the ``map`` planner's default
  ``ascent="path"`` (the earlier ascent, same plans), ``ascent="batched"``, the fast setting
  ``ascent="batched", starts=("init",)`` (standalone: the greedy start only) and (up to 50x50)
  the path ascent with every candidate re-solved from a fresh factorisation
  (``_PATH_WOODBURY_MAX = 0``: the earlier code's work), timed in turn in this process (CPU
  time, medians), with their exact scores (M1) and the ratios to Algorithm 2;
* ``one_state+planned`` learning time with the default planner, the batched ascent and the warm
  start (``starts=("init",)``: each round starts from the previous round's plan) with either
  ascent, 30x30 and 100x100 (the default and the 3-start batched ascent only at 30x30: minutes
  at 10^4 states, see bench/results/speed_scale.md).

A regression table compares the batched and the fast setting's scores with the default's on the
learned weights times 0.3, 1 and 3 (10x25 ... 50x50). 300x300 is not run: Algorithm 2 alone takes
~150 s there and the default ascent an estimated hour (bench/results/speed_scale.md).

    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_map.py             # ~10 min on 2 cores
    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_map.py --quick     # <= 50x50

Writes bench/results/bench_map.{json,md}.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import interleaved_medians, machine_info, machine_line, write_results

from salnet.api import PlannerInTheLoop
from salnet.envs import gridworld as gw
from salnet.learning import Demonstration, learn
from salnet.learning.planned import learn_planned
from salnet.planning import make_planner
from salnet.planning import map_planner as mp

#: the fast setting: the batched ascent from the warm start (standalone: the greedy start)
FAST = {"ascent": "batched", "starts": ("init",)}


def grid_problem(height: int, width: int):
    """(mdp, demonstration, reward (P,), edge weights (E,)) with SAL's learned weights."""
    layout = (
        gw.load_shipped_map("train")
        if (height, width) == (10, 25)
        else gw.random_layout(height, width, np.random.default_rng(0))
    )
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    model = learn(mdp, demo)
    with torch.no_grad():
        reward = model.reward_of(mdp).detach()
        w = model.edge_weights_of(mdp).detach().clamp(min=0.0)
    return mdp, demo, reward, w


def bench_planning(size: tuple[int, int], repeats: int, path: bool) -> dict[str, Any]:
    mdp, _, reward, w = grid_problem(*size)
    planners = {
        "algorithm2": make_planner("alpha_expansion"),
        "map_batched": make_planner("map", ascent="batched"),
        "map_fast": make_planner("map", **FAST),
        "map_path": make_planner("map"),
    }
    if path:
        planners["map_resolving"] = make_planner("map")  # every candidate re-solved
    results: dict[str, Any] = {}

    def call(name):
        def run():
            saved = mp._PATH_WOODBURY_MAX
            if name == "map_resolving":
                mp._PATH_WOODBURY_MAX = 0
            try:
                results[name] = planners[name].plan_stationary(mdp, reward, w)
            finally:
                mp._PATH_WOODBURY_MAX = saved

        return run

    times = interleaved_medians({n: call(n) for n in planners}, repeats)
    row: dict[str, Any] = {"size": f"{size[0]}x{size[1]}", "states": mdp.num_states}
    for name in planners:
        row[f"{name}_s"] = times[name]
        row[f"{name}_score"] = float(results[name].score)
        row[f"{name}_steps"] = int(results[name].iterations)
        if name != "algorithm2":
            row[f"{name}_ratio"] = times[name] / times["algorithm2"]
    return row


#: planned-learning settings of the loop's MAPPlanner
LOOP_SETTINGS: dict[str, dict[str, Any]] = {
    "default (path, 3 starts)": {},
    "batched, 3 starts": {"ascent": "batched"},
    "warm start, path": {"starts": ("init",)},
    "warm start, batched": FAST,
}


def bench_planned(size: tuple[int, int], settings: list[str]) -> list[dict[str, Any]]:
    mdp, demo, _, _ = grid_problem(*size)
    rows = []
    for setting in settings:
        t0, c0 = time.perf_counter(), time.process_time()
        model = learn_planned(mdp, demo, planner=PlannerInTheLoop(**LOOP_SETTINGS[setting]))
        rows.append(
            {
                "size": f"{size[0]}x{size[1]}",
                "states": mdp.num_states,
                "setting": setting,
                "seconds": time.process_time() - c0,
                "wall_seconds": time.perf_counter() - t0,
                "rounds": model.planned["rounds"],
                "added": model.planned["added"],
                "stop_reason": model.planned["stop_reason"],
                "plan_minus_expert": model.planned["plan_minus_expert"],
            }
        )
    return rows


def regression(sizes) -> list[dict[str, Any]]:
    rows = []
    for size in sizes:
        mdp, _, reward, w = grid_problem(*size)
        for scale in (0.3, 1.0, 3.0):
            a = make_planner("map").plan_stationary(mdp, reward, w * scale)
            b = make_planner("map", ascent="batched").plan_stationary(mdp, reward, w * scale)
            c = make_planner("map", **FAST).plan_stationary(mdp, reward, w * scale)
            rows.append(
                {
                    "case": f"{size[0]}x{size[1]} w x{scale}",
                    "path_score": float(a.score),
                    "batched_score": float(b.score),
                    "difference": float(b.score - a.score),
                    "same_plan": bool(torch.equal(a.policy, b.policy)),
                    "fast_score": float(c.score),
                    "fast_difference": float(c.score - a.score),
                    "fast_same_plan": bool(torch.equal(a.policy, c.policy)),
                }
            )
    return rows


def _cell(r: dict[str, Any], name: str) -> str:
    if f"{name}_s" not in r:
        return "- | -"
    return f"{r[f'{name}_s']:.3f} s | {r[f'{name}_ratio']:.2f}x"


def _count(rows: list[dict[str, Any]], key: str) -> str:
    worse = sum(r[key] < -1e-9 for r in rows)
    better = sum(r[key] > 1e-9 for r in rows)
    return f"{better} better, {worse} worse, {len(rows) - better - worse} equal of {len(rows)}"


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "# map planner vs Algorithm 2 (discounted, `plan_stationary`)",
        "",
        (
            f"{machine_line(data['machine'])}; load average {data['load_before']} before, "
            f"{data['load_after']} after. CPU-time medians, interleaved in one process "
            f"(`{data['command']}`, {data['minutes']:.1f} min). Ratios: to Algorithm 2 in the "
            'same process. Fast = `ascent="batched", starts=("init",)` (standalone: the '
            "greedy start only)."
        ),
        "",
        (
            "| grid | states | Algorithm 2 | map re-solving | ratio | map path (default) | ratio | "
            "map batched | ratio | map fast | ratio | scores A2 / path / batched / fast | "
            "steps path / batched / fast |"
        ),
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in data["planning"]:
        lines.append(
            f"| {r['size']} | {r['states']} | {r['algorithm2_s']:.3f} s | "
            f"{_cell(r, 'map_resolving')} | {_cell(r, 'map_path')} | {_cell(r, 'map_batched')} | "
            f"{_cell(r, 'map_fast')} | {r['algorithm2_score']:.2f} / {r['map_path_score']:.2f} / "
            f"{r['map_batched_score']:.2f} / {r['map_fast_score']:.2f} | {r['map_path_steps']} / "
            f"{r['map_batched_steps']} / {r['map_fast_steps']} |"
        )
    if data["planned"]:
        lines += [
            "",
            "`one_state+planned` learning (`learn_planned`, CPU seconds; the loop's MAPPlanner):",
            "",
            "| grid | states | planner | seconds | rounds | added | stop | plan - expert |",
            "|---|---:|---|---:|---:|---:|---|---:|",
        ]
        for r in data["planned"]:
            lines.append(
                f"| {r['size']} | {r['states']} | {r['setting']} | {r['seconds']:.2f} | "
                f"{r['rounds']} | {r['added']} | {r['stop_reason']} | "
                f"{r['plan_minus_expert']:.3f} |"
            )
    if data["regression"]:
        reg = data["regression"]
        lines += [
            "",
            (
                f"Regression against the default path ascent (exact score M1): batched "
                f"{_count(reg, 'difference')}; fast {_count(reg, 'fast_difference')}."
            ),
            "",
            "| case | path | batched | difference | same plan | fast | difference | same plan |",
            "|---|---:|---:|---:|---|---:|---:|---|",
        ]
        for r in reg:
            lines.append(
                f"| {r['case']} | {r['path_score']:.4f} | {r['batched_score']:.4f} | "
                f"{r['difference']:+.4f} | {r['same_plan']} | {r['fast_score']:.4f} | "
                f"{r['fast_difference']:+.4f} | {r['fast_same_plan']} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="sizes up to 50x50, fewer repeats")
    args = parser.parse_args()
    torch.set_num_threads(1)
    begin = time.perf_counter()
    load_before = [round(x, 2) for x in os.getloadavg()]
    sizes = [(10, 25), (30, 30), (50, 50)] + ([] if args.quick else [(100, 100)])
    planning = []
    for size in sizes:
        states = size[0] * size[1]
        repeats = 5 if states <= 1000 else (2 if states <= 2500 else 1)
        path = states <= 2500  # the re-solving reference (the earlier code's work) up to 50x50
        planning.append(bench_planning(size, repeats, path))
        print(planning[-1], flush=True)
    planned = bench_planned((30, 30), list(LOOP_SETTINGS))
    if not args.quick:
        planned += bench_planned((100, 100), ["warm start, path", "warm start, batched"])
    for r in planned:
        print(r, flush=True)
    reg = regression([(10, 25), (30, 30)] + ([] if args.quick else [(50, 50)]))
    data = {
        "machine": machine_info(),
        "command": "OMP_NUM_THREADS=1 python bench/bench_map.py" + (" --quick" * args.quick),
        "minutes": (time.perf_counter() - begin) / 60,
        "load_before": load_before,
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "planning": planning,
        "planned": planned,
        "regression": reg,
    }
    js, md = write_results("bench_map", data, markdown(data))
    print(markdown(data))
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
