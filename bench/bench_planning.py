"""Benchmark: Algorithm 2 planning time and Monte Carlo evaluation on slip gridworlds.

Gridworld as in section 4.1 of Boularias, Kroemer & Peters (2012): 4 compass actions, the
intended move w.p. 0.95, else one of the 4 moves uniformly (clipped at the border); reward
``phi_1 - 20 phi_2`` with sparse goal states and a random bad region; structure graph the
4-neighbour grid with edge weight 0.28. Prints medians over repeats and ratios to greedy.

    .venv/bin/python bench/bench_planning.py            # 10x25 and 100x100, 1e5 x 50 trials
    .venv/bin/python bench/bench_planning.py --threads 2 --repeats 5
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp
import torch
from _timing import median_time

from salnet.evaluation import simulate
from salnet.model.graphs import grid_edges
from salnet.model.mdp import StructuredMDP
from salnet.planning.planners import make_planner

MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])  # N, S, W, E


def slip_gridworld(height: int, width: int, rng: np.random.Generator, slip: float = 0.05):
    """Returns (mdp, reward (P,), edge_weights (E,)) of a random slip gridworld."""
    S = height * width
    r, c = np.divmod(np.arange(S), width)
    dest = np.stack(
        [np.clip(r + dr, 0, height - 1) * width + np.clip(c + dc, 0, width - 1)
         for dr, dc in MOVES],
        axis=1,
    )  # (S, 4) cell reached by each move
    pair_state = np.repeat(np.arange(S), 4)
    pair_action = np.tile(np.arange(4), S)
    rows = np.repeat(np.arange(4 * S), 4)  # pair (s, a) -> every move b
    cols = dest[pair_state].ravel()
    probs = np.where(
        np.tile(np.eye(4, dtype=bool), (S, 1)).ravel(), 1 - slip + slip / 4, slip / 4
    )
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
        pair_state, pair_action, trans, feats, edges, np.full(S, 1.0 / S), 0.95,
        num_states=S, num_actions=4,
    )
    reward = mdp.features @ torch.tensor([1.0, -20.0], dtype=torch.float64)
    return mdp, reward, torch.full((mdp.num_edges,), 0.28)


def bench_planning(height: int, width: int, horizon: int, repeats: int, planners: list[str]):
    mdp, reward, w = slip_gridworld(height, width, np.random.default_rng(0))
    print(f"\n{height}x{width} grid: {mdp}, H={horizon}")
    times = {}
    for name in planners:
        planner = make_planner(name, discount=1.0)
        planner.plan(mdp, reward, w, horizon)  # warm-up
        times[name] = median_time(lambda p=planner: p.plan(mdp, reward, w, horizon), repeats)[0]
        res = planner.plan(mdp, reward, w, horizon)
        print(f"  {name:16s} median {times[name] * 1e3:9.2f} ms   "
              f"x{times[name] / times['greedy']:7.1f} greedy   "
              f"V0 mean {res.values[0].mean().item():9.4f}")
    return mdp, reward, w


def bench_rollout(mdp, reward, horizon: int, trials: int, repeats: int) -> None:
    policy = make_planner("alpha_expansion", discount=1.0).plan(
        mdp, reward, torch.full((mdp.num_edges,), 0.28), horizon
    ).policy
    def fn():
        return simulate(mdp, policy, reward, num_trials=trials,
                        generator=torch.Generator().manual_seed(0))

    fn()
    t = median_time(fn, repeats)[0]
    res = fn()
    print(f"\nrollout: {trials} trials x {horizon} steps on S={mdp.num_states}: median "
          f"{t * 1e3:.1f} ms, mean return {res.mean:.4f} +- {res.stderr:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=50)
    parser.add_argument("--trials", type=int, default=100_000)
    parser.add_argument("--skip-large", action="store_true", help="skip the 100x100 grid")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s)")
    mdp, reward, _ = bench_planning(10, 25, args.horizon, args.repeats,
                                    ["greedy", "alpha_expansion", "icm"])
    bench_rollout(mdp, reward, args.horizon, args.trials, args.repeats)
    if not args.skip_large:
        bench_planning(100, 100, args.horizon, max(1, args.repeats // 2),
                       ["greedy", "alpha_expansion", "icm"])


if __name__ == "__main__":
    main()
