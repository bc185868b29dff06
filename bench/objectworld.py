"""Objectworld (Levine et al. 2011): linear / RBF-kernel / MLP rewards x SAL / MaxEnt / MCE IRL.

For each seed: a 16 x 16 training world with 2 colours and 15 objects (wind 0.3, gamma 0.9,
discrete features: 64), a held-out validation world and ``--transfer`` unseen worlds, each with
its optimal expert. Demonstrations: the expert on every state (``full``) or ``--trajectories``
seeded expert trajectories of 16 steps from uniform starts. Every row learns with the default
settings of :func:`salnet.learn`'s model selection: ``l2`` in ``--l2`` and (for the MLP)
``--restarts`` seeded restarts, chosen by the validation world's held-out log-likelihood.
Rows:

* ``linear``: primal linear reward; ``rbf``: RBF kernel (sigma ``--sigma``) over the expert's
  features (for MCE IRL the same :class:`~salnet.model.kernels.KernelReward` as a module);
  ``mlp``: :class:`~salnet.model.nets.MLPReward` 64 -> 32 tanh -> 1;
* ``sal`` (structure on the 4-neighbour grid), ``maxent`` (no structure), ``mce_irl``.

EVD (expected value difference under the true reward, uniform start) on the training world(s)
and the mean over the transfer worlds; learning time; the spread over seeds. A last block fits
MLP SAL from ``--init-seeds`` initialisations *without* selection on seed 0 (the spread the
initialisation alone causes). Writes bench/results/objectworld.{json,md}.

    .venv/bin/python bench/objectworld.py                 # the default table (minutes)
    .venv/bin/python bench/objectworld.py --seeds 1 --rows mlp:sal,linear:maxent   # quick
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine_info, machine_line, write_results

import salnet
from salnet.envs import objectworld as ow
from salnet.model.kernels import KernelReward, unique_rows
from salnet.model.nets import MLPReward

ROWS = [f"{m}:{k}" for k in ("sal", "maxent", "mce_irl") for m in ("linear", "rbf", "mlp")]


def _task(seed: int, demos: str, size: int, objects: int):
    world = ow.make_world(size, 2, objects, seed=seed)
    mdp = ow.make_mdp(world)
    expert = ow.expert_policy(world, mdp)
    if demos == "full":
        return world, mdp, salnet.Demonstration.full(mdp, expert)
    n = int(demos)
    rng = np.random.default_rng(10_000 + seed)
    T = mdp.policy_matrix(mdp.policy_pairs(expert)).numpy()
    trajs = []
    for _ in range(n):
        s, rows = int(rng.integers(mdp.num_states)), []
        for _ in range(size):
            rows.append((s, int(expert[s])))
            s = int(rng.choice(mdp.num_states, p=T[s]))
        trajs.append(np.array(rows))
    return world, mdp, salnet.Demonstration.from_trajectories(mdp, trajs)


def _model_kwargs(model: str, method: str, tasks, sigma: float, seed: int) -> dict:
    K = tasks[0][1].num_features
    if model == "linear":
        return {}
    if model == "mlp":
        return {"reward_model": MLPReward(K, hidden=32, activation="tanh", seed=seed)}
    if method != "mce_irl":
        return {"reward_kernel": "rbf", "reward_kernel_params": {"sigma": sigma}}
    rows = []
    for _, mdp, d in tasks:
        rows.append(mdp.features[mdp.pair_index(d.states, d.policy[d.states])])
    return {"reward_model": KernelReward(unique_rows(torch.cat(rows)), "rbf", {"sigma": sigma})}


def run_row(row: str, train, held, transfer, args, seed: int) -> dict:
    model_name, method = row.split(":")
    kwargs = _model_kwargs(model_name, method, train, args.sigma, seed)
    pairs = [(m, d) for _, m, d in train]
    extra = {} if method == "mce_irl" else {"check_separable": False}
    t = time.perf_counter()
    model = salnet.learn(
        pairs,
        method=method,
        l2=list(args.l2),
        restarts=args.restarts if model_name == "mlp" else 1,
        validation=(held[1], held[2]),
        seed=seed,
        max_iter=args.max_iter,
        **kwargs,
        **extra,
    )
    seconds = time.perf_counter() - t
    train_evd = statistics.fmean(
        ow.expected_value_difference(w, m, model.reward_of(m)) for w, m, _ in train
    )
    transfer_evd = [ow.expected_value_difference(w, m, model.reward_of(m)) for w, m, _ in transfer]
    sel = model.selection or {}
    return {
        "row": row,
        "seed": seed,
        "train_evd": max(train_evd, 0.0),
        "transfer_evd": statistics.fmean(max(e, 0.0) for e in transfer_evd),
        "seconds": seconds,
        "chosen": sel.get("chosen"),
        "why": sel.get("why"),
    }


def _summary(records: list[dict], rows: list[str], condition: str) -> list[dict]:
    out = []
    for row in rows:
        rs = [r for r in records if r["row"] == row and r["condition"] == condition]
        if not rs:
            continue
        tr, te = [r["train_evd"] for r in rs], [r["transfer_evd"] for r in rs]
        out.append(
            {
                "condition": condition,
                "row": row,
                "n": len(rs),
                "train_evd": statistics.fmean(tr),
                "transfer_evd": statistics.fmean(te),
                "transfer_min": min(te),
                "transfer_max": max(te),
                "seconds": statistics.fmean(r["seconds"] for r in rs),
            }
        )
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--transfer", type=int, default=3)
    p.add_argument("--size", type=int, default=16)
    p.add_argument("--objects", type=int, default=15)
    p.add_argument("--conditions", default="full:1,full:2,32:1", help="demos:worlds,...")
    p.add_argument("--rows", default=",".join(ROWS))
    p.add_argument("--l2", type=float, nargs="+", default=[1e-2, 1e-1])
    p.add_argument("--restarts", type=int, default=2)
    p.add_argument("--sigma", type=float, default=2.0)
    p.add_argument("--max-iter", type=int, default=200)
    p.add_argument("--init-seeds", type=int, default=4)
    p.add_argument("--out", default="objectworld")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = args.rows.split(",")
    conditions = [c.split(":") for c in args.conditions.split(",")]
    records = []
    for seed in range(args.seeds):
        for demos, worlds in conditions:
            train = [
                _task(1000 * seed + i, demos, args.size, args.objects) for i in range(int(worlds))
            ]
            held = _task(1000 * seed + 500, demos, args.size, args.objects)
            transfer = [
                _task(1000 * seed + 900 + i, "full", args.size, args.objects)
                for i in range(args.transfer)
            ]
            for row in rows:
                rec = run_row(row, train, held, transfer, args, seed)
                rec["condition"] = f"{demos} demos, {worlds} world(s)"
                records.append(rec)
                print(json.dumps(rec), flush=True)
    # the spread the initialisation alone causes: MLP SAL, one l2, no restarts / selection
    init = []
    if args.init_seeds:
        (w, m, d) = _task(0, "full", args.size, args.objects)
        transfer = [_task(900 + i, "full", args.size, args.objects) for i in range(args.transfer)]
        for s in range(args.init_seeds):
            net = MLPReward(m.num_features, hidden=32, seed=s)
            model = salnet.learn(m, d, reward_model=net, l2=args.l2[0], check_separable=False)
            te = [
                ow.expected_value_difference(tw, tm, model.reward_of(tm)) for tw, tm, _ in transfer
            ]
            init.append(
                {
                    "init_seed": s,
                    "train_evd": max(ow.expected_value_difference(w, m, model.reward_of(m)), 0.0),
                    "transfer_evd": statistics.fmean(max(e, 0.0) for e in te),
                    "objective": model.result.objective,
                }
            )
            print(json.dumps(init[-1]), flush=True)
    info = machine_info()
    info["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    summary = [
        s
        for c in dict.fromkeys(r["condition"] for r in records)
        for s in _summary(records, rows, c)
    ]
    lines = [
        "# Objectworld: EVD of linear / RBF / MLP rewards (bench/objectworld.py)",
        "",
        (
            f"{args.size}x{args.size}, 2 colours, {args.objects} objects, wind 0.3, gamma 0.9, "
            f"discrete features; {args.seeds} seed(s), {args.transfer} transfer worlds each; "
            f"l2 in {args.l2} and MLP restarts {args.restarts} chosen by a held-out world's "
            f"likelihood. Machine: {machine_line(info)}."
        ),
        "",
        (
            "| demonstrations | row | train EVD | transfer EVD (mean) | transfer min-max over "
            "seeds | seconds / row |"
        ),
        "|---|---|---|---|---|---|",
    ]
    for s in summary:
        lines.append(
            f"| {s['condition']} | {s['row']} | {s['train_evd']:.3f} | {s['transfer_evd']:.3f} "
            f"| {s['transfer_min']:.2f}-{s['transfer_max']:.2f} | {s['seconds']:.1f} |"
        )
    if init:
        lines += [
            "",
            (
                f"MLP SAL on seed 0's world, l2 = {args.l2[0]}, no restarts or selection, "
                f"{len(init)} initialisation seeds:"
            ),
            "",
            "| init seed | objective | train EVD | transfer EVD |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['init_seed']} | {r['objective']:.4f} | {r['train_evd']:.3f} "
            f"| {r['transfer_evd']:.3f} |"
            for r in init
        ]
    data = {
        "args": vars(args),
        "machine": info,
        "records": records,
        "summary": summary,
        "init": init,
    }
    js, md = write_results(args.out, data, "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
