"""Time one full grasp scene (object, cloud, features, collision bits x 8 rolls, truth).

Usage: ``python bench/bench_grasp_scene.py [--repeats 5] [--n-points 2000]``.
Prints the median and min wall time of ``make_scene`` per family and of each stage.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from salnet.envs.grasp import (
    FAMILIES,
    collision_bits,
    eigen_features,
    estimate_normals,
    make_object,
    make_scene,
    render_point_cloud,
    subsample,
)


def _stages(family: str, seed: int, n_points: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    out: dict[str, float] = {}
    t = time.perf_counter()
    obj = make_object(family, rng)
    out["object"] = time.perf_counter() - t
    t = time.perf_counter()
    cloud = render_point_cloud(obj, rng)
    out["sensor"] = time.perf_counter() - t
    t = time.perf_counter()
    cand = subsample(cloud, n_points, rng)
    out["subsample"] = time.perf_counter() - t
    t = time.perf_counter()
    tree = cKDTree(cloud.points)
    normals = estimate_normals(cand.points, cloud.camera_position, support=cloud.points, tree=tree)
    eigen_features(cand.points, support=cloud.points, tree=tree)
    out["features"] = time.perf_counter() - t
    t = time.perf_counter()
    collision_bits(cand.points, normals, cloud.points, n_orient=8)
    out["collision"] = time.perf_counter() - t
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--n-points", type=int, default=2000)
    args = parser.parse_args()
    make_scene("mug", np.random.default_rng(0), n_points=100)  # warm-up (imports, BLAS)
    for family in FAMILIES:
        times = []
        for seed in range(args.repeats):
            t = time.perf_counter()
            scene = make_scene(family, np.random.default_rng(seed), n_points=args.n_points)
            times.append(time.perf_counter() - t)
        stages = [_stages(family, seed, args.n_points) for seed in range(args.repeats)]
        parts = "  ".join(f"{k} {np.median([s[k] for s in stages]) * 1e3:.0f}ms" for k in stages[0])
        print(
            f"{family:8s} make_scene median {np.median(times):.3f}s min {np.min(times):.3f}s "
            f"(cloud {len(scene.cloud)}, candidates {scene.n_points}) | {parts}"
        )


if __name__ == "__main__":
    main()
