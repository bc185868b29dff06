"""Benchmark: the validation cost of ``planner=robust`` (issue 20) against one Algorithm 2 plan.

The Fig. 2 gridworld (:mod:`salnet.experiments.gridworld`): SAL and MaxEnt trained with the
library's defaults on the shipped training map, the robust planner fitted on noised copies of
the training task (:class:`salnet.envs.noise.GridworldNoise`, levels {0.4, 0.6, 0.8, 1.0}, 5
draws each, Algorithm 2 over 50 steps with gamma = 1, the default grid {0, 0.1, 0.3, 1} x {1,
0.5, 0.3, 0.15} searched by coordinate ascent), each configuration timed in turn with one
Algorithm 2 plan of SAL (its learned edge weights, a noised copy of the same task at p = 0.6)
in the same process: CPU-time medians and the ratio fit / plan.

* ``full``: every evaluated candidate on every copy (``race_z=None``, the default);
* ``race2`` / ``race3``: racing over the draws (``race_z=2`` / ``3``, (R5) of
  :mod:`salnet.planning.robust`): a line's candidates on draw 0 of every level, one more draw
  at a time for those within ``z`` paired standard errors of the line's leader.

At scale (``--scale 50,100``): random n x n layouts (:func:`salnet.envs.gridworld.random_layout`,
seed [30, n]) as the training task, the same SAL weights, one fit per configuration (``race2``;
``full`` only up to ``--full-up-to``) and the median of 3 Algorithm 2 plans.

    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_robust.py            # ~3-5 min
    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_robust.py --quick    # 10x25, 1 round

Writes bench/results/bench_robust{,_quick}.{json,md}.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import interleaved_times, machine_info, machine_line, write_results

from salnet.envs import gridworld as gw
from salnet.envs.noise import GridworldNoise
from salnet.experiments.gridworld import train_gridworld
from salnet.planning import RobustPlanner, TemperedModel, make_planner, plan_with_model

LEVELS = (0.4, 0.6, 0.8, 1.0)
H = 50
CONFIGS: dict[str, dict[str, Any]] = {
    "full": {},
    "race2": {"race_z": 2.0},
    "race3": {"race_z": 3.0},
}


def _fit(model: Any, mdp: Any, opts: dict[str, Any]) -> dict[str, Any]:
    rp = RobustPlanner(base="alpha_expansion", discount=1.0, **opts)
    rp.fit(model, mdp, GridworldNoise(levels=LEVELS), seed=0, horizon=H)
    rec = rp.record()
    return {
        "choice": [rp.choice[0], rp.choice[1]] if rp.choice else None,
        "plans": rec["plans"],
        "edge_plans": rec["edge_plans"],
        "evaluated": rec["evaluated"],
        "value": rec["value"],
    }


def _one_plan(model: Any, mdp: Any) -> Any:
    noised = GridworldNoise().apply(mdp, 0.6, np.random.default_rng(12345))
    tm = TemperedModel(model, edge_scale=1.0, temperature=1.0, group=())
    planner = make_planner("alpha_expansion", discount=1.0)
    return lambda: plan_with_model(tm, noised, planner, horizon=H)


def bench_10x25(models: dict[str, Any], repeats: int) -> dict[str, Any]:
    mdp = gw.make_gridworld_mdp(gw.load_shipped_map("train"))
    fns: dict[str, Any] = {"a2_plan": _one_plan(models["SAL"], mdp)}
    for learner, model in models.items():
        for name, opts in CONFIGS.items():
            fns[f"{learner} {name}"] = lambda m=model, o=opts: _fit(m, mdp, o)
    times, last = interleaved_times(fns, repeats)
    plan = float(np.median(times["a2_plan"]))
    rows = []
    for key, ts in times.items():
        if key == "a2_plan":
            continue
        learner, name = key.split(" ")
        med = float(np.median(ts))
        rows.append(
            {
                "learner": learner,
                "config": name,
                "cpu_seconds": med,
                "ratio_to_one_plan": med / plan,
                **last[key],
            }
        )
    return {"one_plan_cpu_seconds": plan, "rounds": repeats, "rows": rows}


def bench_scale(model: Any, sizes: list[int], full_up_to: int) -> list[dict[str, Any]]:
    out = []
    for n in sizes:
        layout = gw.random_layout(n, n, np.random.default_rng([30, n]), goal_size=2)
        mdp = gw.make_gridworld_mdp(layout)
        plan = _one_plan(model, mdp)
        plan()
        ts = []
        for _ in range(3):
            t = time.process_time()
            plan()
            ts.append(time.process_time() - t)
        one = float(np.median(ts))
        for name, opts in CONFIGS.items():
            if name == "race3" or (name == "full" and n > full_up_to):
                continue
            t = time.process_time()
            res = _fit(model, mdp, opts)
            sec = time.process_time() - t
            out.append(
                {
                    "size": f"{n}x{n}",
                    "states": mdp.num_states,
                    "config": name,
                    "one_plan_cpu_seconds": one,
                    "cpu_seconds": sec,
                    "ratio_to_one_plan": sec / one,
                    **res,
                }
            )
            print(f"  {n}x{n} {name}: {sec:.1f} s = {sec / one:.1f} plans", flush=True)
    return out


def markdown(data: dict[str, Any]) -> str:
    d = data["grid_10x25"]
    lines = [
        "# planner=robust: validation cost (issue 20)",
        "",
        (
            f"`{data['command']}`; {data['machine_line']}; load before / after "
            f"{data['load_before']} / {data['load_after']}."
        ),
        "",
        (
            f"One Algorithm 2 plan of SAL on 10x25 (H = 50): "
            f"{d['one_plan_cpu_seconds'] * 1e3:.1f} ms CPU (median of {d['rounds']} rounds, "
            "interleaved with the fits)."
        ),
        "",
        "| learner | config | fit CPU s | x one plan | plans (with an MRF) | candidates | choice |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for r in d["rows"]:
        lines.append(
            f"| {r['learner']} | {r['config']} | {r['cpu_seconds']:.2f} | "
            f"{r['ratio_to_one_plan']:.1f} | {r['plans']} ({r['edge_plans']}) | "
            f"{r['evaluated']} | ({r['choice'][0]:g}, {r['choice'][1]:g}) |"
        )
    if data.get("scale"):
        lines += [
            "",
            "At scale (random n x n training task, SAL's weights, one fit each):",
            "",
            "| size | config | one plan CPU s | fit CPU s | x one plan | plans (MRF) | choice |",
            "|---|---|---:|---:|---:|---:|---|",
        ]
        for r in data["scale"]:
            lines.append(
                f"| {r['size']} | {r['config']} | {r['one_plan_cpu_seconds']:.3f} | "
                f"{r['cpu_seconds']:.1f} | {r['ratio_to_one_plan']:.1f} | {r['plans']} "
                f"({r['edge_plans']}) | ({r['choice'][0]:g}, {r['choice'][1]:g}) |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="10x25 only, 1 round")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scale", default="50,100", help="comma-separated n of n x n ('' = none)")
    ap.add_argument("--full-up-to", type=int, default=50, help="largest n fitted with 'full'")
    a = ap.parse_args(argv)
    load_before = [round(x, 2) for x in os.getloadavg()]
    models = {}
    for name, method in (("SAL", "sal"), ("MaxEnt", "maxent")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            models[name], _ = train_gridworld(method=method, progress=False, check_separable=False)
    data: dict[str, Any] = {
        "command": "python bench/bench_robust.py" + (" --quick" if a.quick else ""),
        "machine": machine_info(),
        "machine_line": machine_line(machine_info()),
        "load_before": load_before,
        "grid_10x25": bench_10x25(models, 1 if a.quick else a.repeats),
    }
    sizes = [] if a.quick or not a.scale else [int(n) for n in a.scale.split(",")]
    if sizes:
        data["scale"] = bench_scale(models["SAL"], sizes, a.full_up_to)
    data["load_after"] = [round(x, 2) for x in os.getloadavg()]
    name = "bench_robust_quick" if a.quick else "bench_robust"
    js, md = write_results(name, data, markdown(data))
    print(markdown(data))
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
