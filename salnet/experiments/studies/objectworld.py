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
initialisation alone causes). Writes ``<--out>.{json,md}`` (default ``objectworld``) into
``--results-dir`` (default ``bench/results/``).

    .venv/bin/python -m salnet.experiments.studies.objectworld      # the default table (minutes)
    .venv/bin/python -m salnet.experiments.studies.objectworld --seeds 1 \
        --rows mlp:sal,linear:maxent                                   # quick
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import salnet
from salnet.envs import objectworld as ow
from salnet.experiments.studies.common import (
    check_nonnegative_int,
    default_results_dir,
    machine_info,
    machine_line,
    write_results,
)
from salnet.model.kernels import KernelReward, unique_rows
from salnet.model.nets import MLPReward

logger = logging.getLogger(__name__)

ROWS = [f"{m}:{k}" for k in ("sal", "maxent", "mce_irl") for m in ("linear", "rbf", "mlp")]


def _task(seed: int, demos: str, size: int, objects: int) -> tuple[Any, Any, salnet.Demonstration]:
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


def _model_kwargs(
    model: str, method: str, tasks: Sequence[tuple[Any, Any, Any]], sigma: float, seed: int
) -> dict[str, Any]:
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


def run_row(
    row: str,
    train: Sequence[tuple[Any, Any, Any]],
    held: tuple[Any, Any, Any],
    transfer: Sequence[tuple[Any, Any, Any]],
    args: ObjectworldOptions,
    seed: int,
) -> dict[str, Any]:
    """Learns one ``model:method`` row on the training world(s); its EVDs and time."""
    model_name, method = row.split(":")
    kwargs = _model_kwargs(model_name, method, train, args.sigma, seed)
    pairs = [(m, d) for _, m, d in train]
    extra: dict[str, Any] = {} if method == "mce_irl" else {"check_separable": False}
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


def _summary(
    records: list[dict[str, Any]], rows: list[str], condition: str
) -> list[dict[str, Any]]:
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


@dataclass
class ObjectworldOptions:
    """Settings of the objectworld study (the command line's flags).

    Attributes:
        seeds: seeds (training worlds per condition).
        transfer: unseen transfer worlds per seed.
        size: world side.
        objects: objects per world.
        conditions: ``demos:worlds`` pairs, comma-separated (``demos``: ``full`` or a number of
            expert trajectories).
        rows: ``model:method`` rows, comma-separated (of :data:`ROWS`).
        l2: prior strengths selected over.
        restarts: MLP restarts.
        sigma: RBF kernel width.
        max_iter: L-BFGS iterations.
        init_seeds: initialisations of the last block (0: none).
        out: name of the results (``<out>.json`` / ``.md``).
        results_dir: results folder.
    """

    seeds: int = 3
    transfer: int = 3
    size: int = 16
    objects: int = 15
    conditions: str = "full:1,full:2,32:1"
    rows: str = ",".join(ROWS)
    l2: list[float] = field(default_factory=lambda: [1e-2, 1e-1])
    restarts: int = 2
    sigma: float = 2.0
    max_iter: int = 200
    init_seeds: int = 4
    out: str = "objectworld"
    results_dir: Path = field(default_factory=default_results_dir)

    def __post_init__(self) -> None:
        for key in ("seeds", "transfer", "size", "objects", "restarts", "max_iter"):
            check_nonnegative_int(key, getattr(self, key), minimum=1)
        check_nonnegative_int("init_seeds", self.init_seeds)
        unknown = sorted(set(self.rows.split(",")) - set(ROWS))
        if unknown:
            raise ValueError(f"rows: unknown row(s) {unknown}; expected some of {ROWS}")
        for c in self.conditions.split(","):
            demos, _, worlds = c.partition(":")
            if not (demos == "full" or demos.isdigit()) or not worlds.isdigit():
                raise ValueError(
                    f"conditions: expected demos:worlds pairs like 'full:1' or '32:1', got {c!r}"
                )
        if not self.l2 or any(v <= 0 for v in self.l2):
            raise ValueError(f"l2: expected numbers > 0, got {self.l2!r}")
        if not self.sigma > 0:
            raise ValueError(f"sigma: expected a number > 0, got {self.sigma!r}")
        self.results_dir = Path(self.results_dir)

    def record(self) -> dict[str, Any]:
        """The settings as written to the results (``args``)."""
        return {k: v for k, v in vars(self).items() if k != "results_dir"}


def run_records(args: ObjectworldOptions) -> list[dict[str, Any]]:
    """One record per (seed, condition, row)."""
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
                logger.info("%s", json.dumps(rec))
    return records


def run_init(args: ObjectworldOptions) -> list[dict[str, Any]]:
    """MLP SAL from ``init_seeds`` initialisations without selection on seed 0's world."""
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
                    "objective": model.result.objective if model.result else float("nan"),
                }
            )
            logger.info("%s", json.dumps(init[-1]))
    return init


def run(options: ObjectworldOptions) -> dict[str, Any]:
    """The study: ``{"args", "machine", "records", "summary", "init"}`` (JSON-serialisable)."""
    torch.set_num_threads(1)
    records = run_records(options)
    init = run_init(options)
    info = machine_info()
    info["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    rows = options.rows.split(",")
    summary = [
        s
        for c in dict.fromkeys(r["condition"] for r in records)
        for s in _summary(records, rows, c)
    ]
    return {
        "args": options.record(),
        "machine": info,
        "records": records,
        "summary": summary,
        "init": init,
    }


def markdown(data: dict[str, Any], args: ObjectworldOptions) -> str:
    """The Markdown table of :func:`run`'s results."""
    info, summary, init = data["machine"], data["summary"], data["init"]
    lines = [
        "# Objectworld: EVD of linear / RBF / MLP rewards (salnet.experiments.studies.objectworld)",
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
    return "\n".join(lines) + "\n"


def write(data: dict[str, Any], options: ObjectworldOptions) -> tuple[Path, Path]:
    """``<out>.{json,md}`` in ``options.results_dir``."""
    return write_results(options.results_dir, options.out, data, markdown(data, options))


def parse_args(argv: Sequence[str] | None = None) -> ObjectworldOptions:
    """The command line as :class:`ObjectworldOptions`."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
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
    p.add_argument("--results-dir", type=Path, default=None, help="folder (bench/results/)")
    a = vars(p.parse_args(argv))
    if a["results_dir"] is None:
        a["results_dir"] = default_results_dir()
    return ObjectworldOptions(**a)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.objectworld [flags]``."""
    options = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    data = run(options)
    js, md = write(data, options)
    print(markdown(data, options), end="")
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
