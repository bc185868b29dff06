"""Benchmark: Algorithm 2 planning and Monte Carlo evaluation against plain baselines.

Gridworld as in section 4.1 of Boularias, Kroemer & Peters (2012): 4 compass actions, the
intended move w.p. 0.95, else one of the 4 moves uniformly (clipped at the border); reward
``phi_1 - 20 phi_2`` with sparse goal states and a random bad region; structure graph the
4-neighbour grid with edge weight 0.28.

* Planning: salnet's Algorithm 2 (``AlphaExpansionPlanner``, H = 50, gamma = 1) against the same
  recursion written directly in numpy with PyMaxflow's ``fastmin.aexpansion_grid`` as the MRF
  step (one call per time step, from its own argmax init), on 10x25 and 100x100; greedy and
  ICM for reference.
* Evaluation: ``salnet.evaluation.simulate`` (1e5 trials x 50 steps) against a plain vectorised
  numpy inverse-CDF rollout of the same policy (numpy PCG64 uniforms, per-step per-state
  cumulative tables, K - 1 column comparisons per trial).

* Stability (issue 10): the Fig. 2 protocol with the weights ``python train.py`` learns, and the
  same weights moved by 2 ulps / 1e-12 relative; the change of each exact expected return.

All methods run in this process, timed in turn (interleaved) and reported as medians (CPU time)
and as ratios to the baseline. Writes bench/results/bench_planning.{json,md}.

    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_planning.py            # full
    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_planning.py --quick    # 10x25 only, fewer

* Scale (issue 18, ``--scale 300:2,1000:2,300:50``, written to bench_planning_scale.{json,md}):
  Algorithm 2 on random n x n Fig. 2 gridworlds (``gridworld.random_layout``, the weights
  ``python train.py`` learns, plateaus of exactly tied actions) against the numpy + PyMaxflow
  ``aexpansion_grid`` loop, each size ``--scale-repeats`` times in turn, with the load average.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import maxflow.fastmin
import numpy as np
import scipy.sparse as sp
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import interleaved_medians, machine_info, machine_line, write_results

from salnet.evaluation import exact_expected_return, simulate
from salnet.model.graphs import grid_edges
from salnet.model.mdp import StructuredMDP
from salnet.planning.planners import make_planner

MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])  # N, S, W, E
EDGE_WEIGHT = 0.28


def slip_gridworld(height: int, width: int, rng: np.random.Generator, slip: float = 0.05):
    """Returns (mdp, reward (P,), edge_weights (E,)) of a random slip gridworld."""
    S = height * width
    r, c = np.divmod(np.arange(S), width)
    dest = np.stack(
        [
            np.clip(r + dr, 0, height - 1) * width + np.clip(c + dc, 0, width - 1)
            for dr, dc in MOVES
        ],
        axis=1,
    )  # (S, 4) cell reached by each move
    pair_state = np.repeat(np.arange(S), 4)
    pair_action = np.tile(np.arange(4), S)
    rows = np.repeat(np.arange(4 * S), 4)  # pair (s, a) -> every move b
    cols = dest[pair_state].ravel()
    probs = np.where(np.tile(np.eye(4, dtype=bool), (S, 1)).ravel(), 1 - slip + slip / 4, slip / 4)
    trans = sp.csr_matrix((probs, (rows, cols)), shape=(4 * S, S))  # duplicates are summed
    goal = rng.random(S) < 0.01
    bad = np.zeros(S)
    for _ in range(2):  # two rectangular bad regions plus noise
        r0, c0 = rng.integers(height), rng.integers(width)
        bad[(abs(r - r0) <= height // 5) & (abs(c - c0) <= width // 5)] = 1.0
    noisy = rng.random(S) < 0.2
    bad[noisy] = rng.uniform(0, 0.2, size=noisy.sum())
    bad[goal] = 0.0
    feats = np.stack([goal[pair_state].astype(float), bad[pair_state]], 1)
    edges = grid_edges(height, width)
    mdp = StructuredMDP.from_pairs(
        pair_state,
        pair_action,
        trans,
        feats,
        edges,
        np.full(S, 1.0 / S),
        0.95,
        num_states=S,
        num_actions=4,
    )
    reward = mdp.features @ torch.tensor([1.0, -20.0], dtype=torch.float64)
    return mdp, reward, torch.full((mdp.num_edges,), EDGE_WEIGHT)


def _trans(mdp: StructuredMDP) -> sp.csr_matrix:
    return sp.csr_matrix(
        (mdp.trans_prob.numpy(), (mdp.trans_pair.numpy(), mdp.trans_next.numpy())),
        shape=(mdp.num_pairs, mdp.num_states),
    )


def fastmin_plan(
    trans: sp.csr_matrix, reward: np.ndarray, height: int, width: int, horizon: int
) -> np.ndarray:
    """Baseline Algorithm 2: numpy backups + PyMaxflow aexpansion_grid per step; (H, S) policy."""
    S = height * width
    pairwise = EDGE_WEIGHT * (1.0 - np.eye(4))
    v = np.zeros(S)
    policy = np.empty((horizon, S), dtype=np.int64)
    rows = np.arange(S)
    for t in range(horizon - 1, -1, -1):
        q = (reward + trans @ v).reshape(S, 4)
        labels = maxflow.fastmin.aexpansion_grid(-q.reshape(height, width, 4), pairwise)
        policy[t] = labels.ravel()
        v = q[rows, policy[t]]
    return policy


def bench_planning(height: int, width: int, horizon: int, repeats: int) -> dict[str, Any]:
    mdp, reward, w = slip_gridworld(height, width, np.random.default_rng(0))
    trans, r = _trans(mdp), reward.numpy()
    planners = {
        name: make_planner(name, discount=1.0) for name in ("alpha_expansion", "greedy", "icm")
    }
    fns = {"fastmin_loop": lambda: fastmin_plan(trans, r, height, width, horizon)}
    fns.update(
        {name: (lambda p=p: p.plan(mdp, reward, w, horizon)) for name, p in planners.items()}
    )
    med = interleaved_medians(fns, repeats)
    # quality: exact expected return over H steps from the uniform start, for both plans
    ours = planners["alpha_expansion"].plan(mdp, reward, w, horizon).policy
    theirs = torch.as_tensor(fastmin_plan(trans, r, height, width, horizon))
    return {
        "grid": f"{height}x{width}",
        "states": mdp.num_states,
        "horizon": horizon,
        "repeats": repeats,
        "seconds": med,
        "ratio_to_fastmin_loop": {k: v / med["fastmin_loop"] for k, v in med.items()},
        "exact_return": {
            "alpha_expansion": exact_expected_return(mdp, ours, reward),
            "fastmin_loop": exact_expected_return(mdp, theirs, reward),
        },
    }


def fig2_gridworld(n: int, seed: int = 0):
    """(mdp, reward (P,), edge_weights (E,)) of a random n x n Fig. 2 gridworld, learned weights."""
    from salnet.envs import gridworld as gw

    layout = gw.random_layout(n, n, np.random.default_rng(seed))
    mdp = gw.make_gridworld_mdp(layout, discount=0.95)
    reward = mdp.features @ torch.tensor([1.0, LEARNED_THETA2], dtype=torch.float64)
    return mdp, reward, torch.full((mdp.num_edges,), LEARNED_LAMBDA, dtype=torch.float64)


def fastmin_plan_lambda(
    trans: sp.csr_matrix, reward: np.ndarray, n: int, horizon: int, lam: float
) -> np.ndarray:
    """:func:`fastmin_plan` on an n x n grid with edge weight ``lam``; (H, S) policy."""
    S = n * n
    pairwise = lam * (1.0 - np.eye(4))
    v = np.zeros(S)
    policy = np.empty((horizon, S), dtype=np.int64)
    rows = np.arange(S)
    for t in range(horizon - 1, -1, -1):
        q = (reward + trans @ v).reshape(S, 4)
        policy[t] = maxflow.fastmin.aexpansion_grid(-q.reshape(n, n, 4), pairwise).ravel()
        v = q[rows, policy[t]]
    return policy


def bench_scale(n: int, horizon: int, repeats: int) -> dict[str, Any]:
    """Algorithm 2 vs the numpy + aexpansion_grid loop on an n x n Fig. 2 gridworld, in turn."""
    import os
    import time

    mdp, reward, w = fig2_gridworld(n)
    trans, r = _trans(mdp), reward.numpy()
    planner = make_planner("alpha_expansion", discount=1.0)
    times: dict[str, list[float]] = {"fastmin_loop": [], "alpha_expansion": []}
    loads = []
    ours = theirs = None
    for _ in range(repeats):
        loads.append(os.getloadavg()[0])
        t0 = time.process_time()
        theirs = fastmin_plan_lambda(trans, r, n, horizon, LEARNED_LAMBDA)
        times["fastmin_loop"].append(time.process_time() - t0)
        t0 = time.process_time()
        ours = planner.plan(mdp, reward, w, horizon)
        times["alpha_expansion"].append(time.process_time() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    return {
        "grid": f"{n}x{n}",
        "states": mdp.num_states,
        "horizon": horizon,
        "repeats": repeats,
        "seconds": med,
        "all_seconds": times,
        "ratio": med["alpha_expansion"] / med["fastmin_loop"],
        "load_1min": loads,
        "same_policy_fraction": float((ours.policy.numpy() == theirs).mean()),
        "exact_return": {
            "alpha_expansion": exact_expected_return(mdp, ours.policy, reward),
            "fastmin_loop": exact_expected_return(mdp, torch.as_tensor(theirs), reward),
        },
    }


def scale_markdown(rows: list[dict[str, Any]], machine: dict[str, Any], spec: str) -> str:
    lines = [
        "# Algorithm 2 at scale: salnet vs the numpy + PyMaxflow aexpansion_grid loop",
        "",
        f"Machine: {machine_line(machine)}",
        "",
        (
            "Written by `PYTHONPATH=. OMP_NUM_THREADS=1 nice -n 19 python bench/bench_planning.py "
            f"--scale {spec}`; random n x n Fig. 2 gridworlds (learned weights), CPU time of this "
            "process, medians of the repeats run in turn; load = 1-minute load average before each "
            "repeat (2 shared cores)."
        ),
        "",
        (
            "| grid | H | fastmin loop s | Algorithm 2 s | ratio | load | same actions | "
            "exact return (ours / loop) |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        sec, ret = row["seconds"], row["exact_return"]
        lines.append(
            f"| {row['grid']} | {row['horizon']} | {sec['fastmin_loop']:.2f} | "
            f"{sec['alpha_expansion']:.2f} | {row['ratio']:.2f} | "
            f"{', '.join(f'{x:.1f}' for x in row['load_1min'])} | "
            f"{row['same_policy_fraction']:.4f} | "
            f"{ret['alpha_expansion']:.4f} / {ret['fastmin_loop']:.4f} |"
        )
    return "\n".join(lines) + "\n"


def numpy_rollout(
    mdp: StructuredMDP, pairs: np.ndarray, reward: np.ndarray, num_trials: int, seed: int
) -> float:
    """Baseline: plain vectorised numpy inverse-CDF rollout; mean return of ``num_trials``."""
    H = pairs.shape[0]
    tp, nxt = mdp.trans_pair.numpy(), mdp.trans_next.numpy()
    prob = mdp.trans_prob.numpy()
    P = mdp.num_pairs
    counts = np.bincount(tp, minlength=P)
    K = int(counts.max())
    ptr = np.concatenate([[0], np.cumsum(counts)])
    rank = np.arange(len(tp)) - ptr[tp]
    cum = np.cumsum(prob) - np.concatenate([[0.0], np.cumsum(prob)])[ptr[:-1]][tp]
    cum[ptr[1:] - 1] = 1.0
    cdf = np.full((K, P), 2.0)
    cdf[rank, tp] = cum
    table = np.repeat(nxt[ptr[1:] - 1][:, None], K, axis=1)
    table[tp, rank] = nxt
    mu0 = mdp.initial.numpy() / float(mdp.initial.sum())
    start_cdf = np.cumsum(mu0)
    start_cdf[-1] = 1.0
    u = np.random.default_rng(seed).random((H + 1, num_trials))
    s = np.searchsorted(start_cdf, u[0], side="right")
    ret = np.zeros(num_trials)
    for t in range(H):
        pt = pairs[t]
        ret += reward[pt][s]
        if t + 1 < H:
            c = cdf[:, pt]
            k = s * K
            for col in range(K - 1):
                k += c[col][s] <= u[t + 1]
            s = table[pt].ravel()[k]
    return float(ret.mean())


def bench_rollout(horizon: int, trials: int, repeats: int) -> dict[str, Any]:
    mdp, reward, w = slip_gridworld(10, 25, np.random.default_rng(0))
    policy = make_planner("alpha_expansion", discount=1.0).plan(mdp, reward, w, horizon).policy
    S = mdp.num_states
    pairs = (
        mdp.pair_index(torch.arange(S).repeat(horizon), policy.reshape(-1))
        .reshape(horizon, S)
        .numpy()
    )
    r = reward.numpy()

    def ours():
        return simulate(
            mdp, policy, reward, num_trials=trials, generator=torch.Generator().manual_seed(0)
        )

    med = interleaved_medians(
        {
            "numpy_inverse_cdf": lambda: numpy_rollout(mdp, pairs, r, trials, 0),
            "salnet_simulate": ours,
        },
        repeats,
    )
    res = ours()
    exact = exact_expected_return(mdp, policy, reward)
    return {
        "grid": "10x25",
        "trials": trials,
        "horizon": horizon,
        "repeats": repeats,
        "seconds": med,
        "ratio_to_numpy_inverse_cdf": med["salnet_simulate"] / med["numpy_inverse_cdf"],
        "mean": res.mean,
        "stderr": res.stderr,
        "exact": exact,
        "baseline_mean": numpy_rollout(mdp, pairs, r, trials, 0),
    }


# the weights `python train.py` learns (method=sal, l2=1e-2, theta_1 = 1), see issue 10
LEARNED_THETA2 = -16.071301566141408
LEARNED_LAMBDA = 0.8994620854229426


def bench_stability(maps: tuple[str, ...], levels: tuple[float, ...]) -> dict[str, Any]:
    """Fig. 2 protocol (evaluate_gridworld, 10 noise draws per level): how far the exact expected
    return of each (map, level) moves when the learned weights move by 2 ulps / 1e-12."""
    from salnet.experiments.gridworld import evaluate_gridworld

    def exact(theta2: float, lam: float) -> list[float]:
        ev = evaluate_gridworld(
            ((1.0, theta2), (lam,)),
            maps=maps,
            noise_levels=levels,
            noise_draws=10,
            num_trials=10,
            progress=False,
        )
        return [rec["exact"] for rec in ev.records]

    ref = exact(LEARNED_THETA2, LEARNED_LAMBDA)
    variants = {
        "theta2 2 ulps (-16.0713015661412)": (-16.0713015661412, LEARNED_LAMBDA),
        "theta2 x (1 + 1e-12)": (LEARNED_THETA2 * (1 + 1e-12), LEARNED_LAMBDA),
        "theta2 x (1 - 1e-12)": (LEARNED_THETA2 * (1 - 1e-12), LEARNED_LAMBDA),
        "lambda x (1 + 1e-12)": (LEARNED_THETA2, LEARNED_LAMBDA * (1 + 1e-12)),
        "lambda x (1 - 1e-12)": (LEARNED_THETA2, LEARNED_LAMBDA * (1 - 1e-12)),
    }
    moved = {}
    for name, (theta2, lam) in variants.items():
        got = exact(theta2, lam)
        moved[name] = max(abs(a - b) for a, b in zip(got, ref, strict=False))
    return {
        "maps": list(maps),
        "levels": list(levels),
        "draws": 10,
        "records": len(ref),
        "plans_per_variant": len(ref) * 10,
        "max_abs_change_of_exact_return": moved,
    }


def markdown(out: dict[str, Any]) -> str:
    lines = [
        "# Algorithm 2 and Monte Carlo evaluation vs plain baselines",
        "",
        f"Machine: {machine_line(out['machine'])}",
        "",
        "Written by `PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_planning.py"
        + (" --quick" if out["quick"] else "")
        + "`; medians of interleaved repeats in "
        "one process, CPU time of this process (single-threaded).",
        "",
        "| grid | H | method | median ms | / fastmin loop | exact return |",
        "|---|---|---|---|---|---|",
    ]
    for row in out["planning"]:
        for name, sec in row["seconds"].items():
            ret = row["exact_return"].get(name)
            lines.append(
                f"| {row['grid']} | {row['horizon']} | {name} | {sec * 1e3:.1f} | "
                f"{row['ratio_to_fastmin_loop'][name]:.2f} | "
                f"{'' if ret is None else f'{ret:.4f}'} |"
            )
    ro = out["rollout"]
    lines += [
        "",
        f"Monte Carlo, {ro['trials']} trials x {ro['horizon']} steps on {ro['grid']}:",
        "",
        "| method | median ms | / numpy inverse-CDF |",
        "|---|---|---|",
    ]
    for name, sec in ro["seconds"].items():
        lines.append(
            f"| {name} | {sec * 1e3:.1f} | {sec / ro['seconds']['numpy_inverse_cdf']:.2f} |"
        )
    lines += [
        "",
        (
            f"salnet mean {ro['mean']:.4f} +- {ro['stderr']:.4f}, baseline mean "
            f"{ro['baseline_mean']:.4f}, exact {ro['exact']:.4f}."
        ),
        "",
    ]
    st = out["stability"]
    lines += [
        (
            f"Stability of Algorithm 2 (alpha-expansion) on the Fig. 2 protocol: maps "
            f"{', '.join(st['maps'])}, {len(st['levels'])} noise level(s) x {st['draws']} "
            f"draws ({st['plans_per_variant']} plans per variant); largest change of a "
            "(map, level) exact expected return:"
        ),
        "",
        "| weights perturbation | max abs change |",
        "|---|---|",
    ]
    for name, val in st["max_abs_change_of_exact_return"].items():
        lines.append(f"| {name} | {val:.3g} |")
    lines.append("")
    return "\n".join(lines)


def run(quick: bool = False, write: bool = True) -> dict[str, Any]:
    """Runs the benchmark; returns (and by default writes) the results dict."""
    horizon = 50
    grids = [(10, 25, 3 if quick else 9)] + ([] if quick else [(100, 100, 3)])
    out: dict[str, Any] = {"quick": quick, "machine": machine_info()}
    out["planning"] = [bench_planning(h, w, horizon, rep) for h, w, rep in grids]
    out["rollout"] = bench_rollout(horizon, 20_000 if quick else 100_000, 3 if quick else 7)
    out["stability"] = bench_stability(
        ("test1",) if quick else ("test1", "test2"),
        (0.2,) if quick else tuple(round(0.1 * k, 1) for k in range(11)),
    )
    if write:
        write_results("bench_planning", out, markdown(out))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10x25 only, fewer trials")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument(
        "--scale",
        default=None,
        help="only the scale rows: comma-separated n:H sizes, e.g. 300:2,1000:2,300:50",
    )
    parser.add_argument("--scale-repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.scale:
        sizes = [tuple(int(v) for v in item.split(":")) for item in args.scale.split(",")]
        rows = [bench_scale(n, h, args.scale_repeats) for n, h in sizes]
        machine = machine_info()
        text = scale_markdown(rows, machine, args.scale)
        write_results("bench_planning_scale", {"machine": machine, "rows": rows}, text)
        print(text)
        return
    print(markdown(run(quick=args.quick)))


if __name__ == "__main__":
    main()
