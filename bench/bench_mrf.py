"""Benchmark of salnet.planning.mrf: alpha-expansion vs ICM and PyMaxflow's fastmin.

Times (medians of interleaved repeats in one process) ``alpha_expansion`` with both min-cut
backends on 4-label Potts problems on 10x25 and 100x100 4-neighbour grids with standard-normal
scores and a uniform edge weight, next to ``icm`` and ``maxflow.fastmin.aexpansion_grid`` on the
same problem; reports the objective (1) of each result and the time ratios to fastmin. Writes
bench/results/bench_mrf.{json,md}.

    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_mrf.py [--quick] [--seed 0] [--weight 0.8]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import maxflow.fastmin
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import interleaved_medians, machine_info, machine_line, write_results

from salnet.model.graphs import grid_edges
from salnet.planning.mrf import PottsGraph, alpha_expansion, icm, potts_energy


def bench_grid(
    height: int, width: int, n_labels: int, weight: float, repeats: int, rng: np.random.Generator
) -> dict[str, Any]:
    """Times every method on one random grid problem."""
    scores = rng.normal(size=(height * width, n_labels))
    edges = grid_edges(height, width)
    weights = np.full(len(edges), weight)
    unary = -scores.reshape(height, width, n_labels)  # fastmin minimises cost
    pairwise = weight * (1.0 - np.eye(n_labels))
    graph = PottsGraph(len(scores), edges, weights)
    methods = {
        "fastmin.aexpansion_grid": lambda: (
            maxflow.fastmin.aexpansion_grid(unary, pairwise).ravel().astype(np.int64)
        ),
        "alpha_expansion[pymaxflow]": lambda: alpha_expansion(
            scores, edges, weights, backend="pymaxflow"
        ),
        "PottsGraph.alpha_expansion[pymaxflow]": lambda: graph.alpha_expansion(scores),
        "alpha_expansion[scipy]": lambda: alpha_expansion(scores, edges, weights, backend="scipy"),
        "icm": lambda: icm(scores, edges, weights),
    }
    med = interleaved_medians(methods, repeats)
    base = med["fastmin.aexpansion_grid"]
    return {
        "grid": f"{height}x{width}",
        "labels": n_labels,
        "weight": weight,
        "repeats": repeats,
        "seconds": med,
        "ratio_to_fastmin": {k: v / base for k, v in med.items()},
        "energy": {k: potts_energy(scores, edges, weights, fn()) for k, fn in methods.items()},
    }


def markdown(out: dict[str, Any]) -> str:
    lines = [
        "# Potts MAP inference: salnet.planning.mrf vs PyMaxflow fastmin",
        "",
        f"Machine: {machine_line(out['machine'])}",
        "",
        "Written by `PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_mrf.py"
        + (" --quick" if out["quick"] else "")
        + "`; 4 labels, N(0, 1) scores, uniform "
        f"weight {out['weight']}, medians of interleaved repeats in one process, CPU time.",
        "",
        "| grid | method | median ms | / fastmin | objective (1) |",
        "|---|---|---|---|---|",
    ]
    for row in out["grids"]:
        for name, sec in row["seconds"].items():
            lines.append(
                f"| {row['grid']} | {name} | {sec * 1e3:.2f} | "
                f"{row['ratio_to_fastmin'][name]:.2f} | {row['energy'][name]:.4f} |"
            )
    return "\n".join(lines) + "\n"


def run(
    quick: bool = False, write: bool = True, seed: int = 0, weight: float = 0.8
) -> dict[str, Any]:
    """Runs the benchmark; returns (and by default writes) the results dict."""
    rng = np.random.default_rng(seed)
    sizes = [(10, 25, 5 if quick else 15)] + ([] if quick else [(100, 100, 5)])
    out: dict[str, Any] = {
        "quick": quick,
        "seed": seed,
        "weight": weight,
        "machine": machine_info(),
    }
    out["grids"] = [bench_grid(h, w, 4, weight, rep, rng) for h, w, rep in sizes]
    if write:
        write_results("bench_mrf", out, markdown(out))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10x25 only, fewer repeats")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--weight", type=float, default=0.8)
    args = parser.parse_args()
    print(markdown(run(quick=args.quick, seed=args.seed, weight=args.weight)))


if __name__ == "__main__":
    main()
