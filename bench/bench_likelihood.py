"""Benchmark: the exact one-state SAL likelihood on the paper's 10x25 gridworld.

Compares, in one process (medians over repeats):

* likelihood + gradient by the fast path (Sherman-Morrison + performance difference, one dense
  inverse per expert policy, built once) against a naive re-solve of all 750 neighbours at every
  evaluation (batched ``torch.linalg.solve``; the paper re-ran value iteration per neighbour);
* L-BFGS learning time of SAL and MaxEnt (the paper: 173 s and 4 s).

Run: ``python bench/bench_likelihood.py [--repeats 7] [--threads 1]``
"""

from __future__ import annotations

import argparse
import logging

import torch
from _timing import median_time

from salnet.envs import gridworld as gw
from salnet.learning import Demonstration, learn
from salnet.model.likelihood import PolicyNeighbourhood, _batched_occupancy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1: small ops lose to OpenMP overhead on a busy 2-core box)",
    )
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    torch.set_num_threads(args.threads)
    layout = gw.load_shipped_map("train")
    expert = gw.expert_policy(layout)
    mdp = gw.make_gridworld_mdp(layout)
    theta = torch.tensor([1.2, -18.0], dtype=torch.float64, requires_grad=True)
    lam = torch.tensor([0.28], dtype=torch.float64, requires_grad=True)

    build = median_time(lambda: PolicyNeighbourhood(mdp, expert, "one_state"), args.repeats)[0]
    hood = PolicyNeighbourhood(mdp, expert, "one_state")

    def fast():
        lp = hood(mdp.features @ theta, mdp.edge_features @ lam)
        lp.backward()
        return lp

    nb = hood.nb_pair
    pairs = hood.pairs.expand(len(nb), -1).clone()
    pairs[torch.arange(len(nb)), hood.nb_state] = nb
    agree_nb = (
        mdp.pair_action[pairs][:, mdp.edges[:, 0]] == mdp.pair_action[pairs][:, mdp.edges[:, 1]]
    ).double()
    agree_pi = (hood.actions[mdp.edges[:, 0]] == hood.actions[mdp.edges[:, 1]]).double()

    def naive():
        r, w = mdp.features @ theta, mdp.edge_features @ lam
        occ = _batched_occupancy(mdp, pairs)  # re-solve every neighbour
        occ_pi = _batched_occupancy(mdp, hood.pairs[None])[0]
        dev = (occ * r[pairs]).sum(1) + agree_nb @ w - (occ_pi @ r[hood.pairs] + agree_pi @ w)
        lp = -torch.logsumexp(torch.cat([dev.new_zeros(1), dev]), 0)
        lp.backward()
        return lp

    assert abs(float(fast().detach()) - float(naive().detach())) < 1e-8, "fast and naive disagree"
    print("checked fast == naive", flush=True)
    t_fast = median_time(fast, args.repeats * 10)[0]
    t_naive = median_time(naive, max(3, args.repeats // 2))[0]
    demo = Demonstration.full(mdp, expert)
    learn_sal = median_time(
        lambda: learn(mdp, demo, method="sal", check_separable=False), args.repeats
    )[0]
    learn_me = median_time(
        lambda: learn(mdp, demo, method="maxent", check_separable=False), args.repeats
    )[0]
    learn_sal_lp = median_time(lambda: learn(mdp, demo, method="sal"), args.repeats)[0]
    print(
        f"10x25 gridworld: S={mdp.num_states}, neighbours={hood.num_deviations}, torch "
        f"threads={args.threads}"
    )
    print(f"{'what':48s} {'median s':>10s} {'ratio':>10s}")
    print(f"{'likelihood+grad, naive re-solve (baseline)':48s} {t_naive:10.5f} {1.0:10.1f}")
    print(f"{'likelihood+grad, fast path':48s} {t_fast:10.6f} {t_naive / t_fast:10.1f}x faster")
    print(f"{'neighbourhood precompute (once per expert)':48s} {build:10.5f}")
    print(
        f"{'learn SAL (L-BFGS, incl. precompute)':48s} {learn_sal:10.4f} {173 / learn_sal:10.0f}x "
        "vs paper 173 s"
    )
    print(f"{'learn SAL + separability LP':48s} {learn_sal_lp:10.4f}")
    print(
        f"{'learn MaxEnt (L-BFGS, incl. precompute)':48s} {learn_me:10.4f} {4 / learn_me:10.0f}x "
        "vs paper 4 s"
    )


if __name__ == "__main__":
    main()
