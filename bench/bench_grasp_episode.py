"""Time one grasp test episode: scene + MDP build + alpha-expansion planning, per method.

Usage: ``python bench/bench_grasp_episode.py [--n-points 1000 2000] [--repeats 3]``.
Trains each method once on a mug (seed 0), then for each test cloud prints the median wall time
of ``make_scene``, and of MDP build + planning for each method (Algorithm 2, horizon 3).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from salnet.envs.grasp.mdp import select_demo_grasps
from salnet.envs.grasp.scene import make_scene
from salnet.experiments.grasp import GRASP_METHODS, evaluate_scene, train_grasp_method
from salnet.planning import make_planner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n-points", type=int, nargs="+", default=[1000, 2000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=200)
    args = ap.parse_args()
    planner = make_planner("alpha_expansion")
    for n in args.n_points:
        rng = np.random.default_rng(0)
        train = make_scene("mug", rng, n_points=n)
        grasps = select_demo_grasps(train, 6, rng)
        models = {}
        for m in GRASP_METHODS:
            t = time.perf_counter()
            models[m] = train_grasp_method(m, train, grasps, max_iter=args.max_iter)
            print(
                f"N={n} train {m:7s} {time.perf_counter() - t:7.2f} s "
                f"({models[m].model.result.iterations} L-BFGS iterations)"
            )
        scene_t, plan_t = [], {m: [] for m in GRASP_METHODS}
        for r in range(args.repeats):
            fam = ("pitcher", "pot", "bucket", "mug")[r % 4]
            t = time.perf_counter()
            scene = make_scene(fam, np.random.default_rng(100 + r), n_points=n)
            scene_t.append(time.perf_counter() - t)
            for m, gm in models.items():
                ev = evaluate_scene(gm, scene, planner)
                plan_t[m].append(ev["build_seconds"] + ev["plan_seconds"])
        line = f"N={n} scene {np.median(scene_t):.3f} s"
        for m in GRASP_METHODS:
            line += f" | {m} build+plan {np.median(plan_t[m]):.3f} s"
        total = np.median(scene_t) + sum(np.median(v) for v in plan_t.values())
        print(line + f" | episode (all methods) {total:.3f} s")


if __name__ == "__main__":
    main()
