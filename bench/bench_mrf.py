"""Benchmark of salnet.planning.mrf: alpha-expansion vs ICM and PyMaxflow's fastmin.

Usage:
    python bench/bench_mrf.py [--repeats 7] [--seed 0] [--weight 0.8]

Times (median of ``--repeats`` runs, in one process) alpha_expansion with both
min-cut backends on 4-label Potts problems on 10x25 and 100x100 4-neighbour grids
with standard-normal scores and a uniform edge weight, next to icm and
``maxflow.fastmin.aexpansion_grid`` on the same problem, and prints the objective
(1) of each result and the time ratios.
"""

from __future__ import annotations

import argparse

import maxflow.fastmin
import numpy as np
from _timing import median_time

from salnet.model.graphs import grid_edges
from salnet.planning.mrf import alpha_expansion, icm, potts_energy


def bench_grid(height: int, width: int, n_labels: int, weight: float, repeats: int,
               rng: np.random.Generator) -> list[tuple[str, float, float]]:
    """Times every method on one random grid problem; returns (name, seconds, energy)."""
    scores = rng.normal(size=(height * width, n_labels))
    edges = grid_edges(height, width)
    weights = np.full(len(edges), weight)
    unary = -scores.reshape(height, width, n_labels)  # fastmin minimises cost
    pairwise = weight * (1.0 - np.eye(n_labels))
    methods = {
        "alpha_expansion[pymaxflow]": lambda: alpha_expansion(scores, edges, weights,
                                                              backend="pymaxflow"),
        "alpha_expansion[scipy]": lambda: alpha_expansion(scores, edges, weights,
                                                          backend="scipy"),
        "icm": lambda: icm(scores, edges, weights),
        "fastmin.aexpansion_grid": lambda: maxflow.fastmin.aexpansion_grid(
            unary, pairwise).ravel().astype(np.int64),
    }
    rows = []
    for name, fn in methods.items():
        seconds, labels = median_time(fn, repeats)
        rows.append((name, seconds, potts_energy(scores, edges, weights, labels)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--weight", type=float, default=0.8)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    header = f"{'grid':>9} {'method':<28} {'median s':>10} {'energy':>12} {'/icm':>8} {'/fastmin':>9}"
    print(header)
    print("-" * len(header))
    for height, width in [(10, 25), (100, 100)]:
        rows = bench_grid(height, width, 4, args.weight, args.repeats, rng)
        t_icm = next(t for name, t, _ in rows if name == "icm")
        t_fm = next(t for name, t, _ in rows if name.startswith("fastmin"))
        for name, seconds, energy in rows:
            print(f"{height:>4}x{width:<4} {name:<28} {seconds:>10.5f} {energy:>12.4f} "
                  f"{seconds / t_icm:>8.2f} {seconds / t_fm:>9.2f}")
        print()


if __name__ == "__main__":
    main()
