"""Issue 11's measurements in one table: learning speed and scale, builders, planning, Monte Carlo.

Every timing is a median over repeats in this process, next to a baseline run in the same process
(or, for the scale rows, in a fresh subprocess that also reports its own peak RSS), with the same
thread count. Rows:

* **SAL / MaxEnt learning on the paper's 10x25 gridworld** against an independent plain-numpy
  implementation of the same exact one-state likelihood (dense inverse, deviation design matrix)
  optimised by scipy's L-BFGS-B (the target: salnet <= 1.5x it), with the relative difference
  of the learned weights (the baseline stops at its L-BFGS tolerance, salnet polishes to the
  optimum: differences of ~1e-8 are the baseline's tolerance);
* **one exact one-state likelihood + gradient** against re-solving all 750 neighbours;
* **dense vs sparse one-state neighbourhood** build times (the crossover behind
  ``salnet.model.likelihood.DENSE_LIMIT``) and the sparse path's exactness against the dense one;
* **discounted SAL learning at scale**: 100x100 (10^4 states) and 316x316 (10^5, not with
  ``--quick``) grids, learning time and peak RSS (targets: 10 s; 5 min and 8 GB);
* **building the 300x300 gridworld MDP and its expert** (targets: 30 s, 2 GB);
* the planning and Monte Carlo benchmarks of ``bench/bench_planning.py`` and
  ``bench/bench_mrf.py`` when they expose ``run(quick=False) -> dict``.

Writes ``bench/results/speed.json`` and ``bench/results/speed.md``.

    .venv/bin/python bench/speed.py            # everything (~2 min on a 2-core machine)
    .venv/bin/python bench/speed.py --quick    # no 10^5-state row, fewer repeats
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import logging
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy
import torch
from scipy.optimize import minimize
from scipy.special import logsumexp
from threadpoolctl import threadpool_info, threadpool_limits

from salnet.envs import gridworld as gw
from salnet.learning import Demonstration, learn
from salnet.model.likelihood import DENSE_LIMIT, PolicyNeighbourhood, _batched_occupancy

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


# ---------------------------------------------------------------------------- numpy baseline
def numpy_sal(T, phi, edges, mu0, gamma, pi, l2, *, structure=True):
    """Independent SAL / MaxEnt learner: one-state design in numpy + scipy L-BFGS-B.

    ``T`` (S, A, S) dense, ``phi`` (S, A, K), the expert ``pi`` (S,). The deviation ``(s, a)``
    scores ``d(s) / (1 - gamma (T[s,a] - T[s,pi(s)]) . M[:, s]) (Q(s,a) - V(s))`` plus the change
    of agreeing edges at ``s``, each linear in (theta, lambda); returns the learned weights.
    """
    S, A, _ = phi.shape
    ar = np.arange(S)
    M = np.linalg.inv(np.eye(S) - gamma * T[ar, pi])
    d = M.T @ mu0
    Vd = M @ phi[ar, pi]  # (S, K): V = Vd theta
    Qd = phi + gamma * np.einsum("sat,tk->sak", T, Vd)
    tm = np.einsum("sat,ts->sa", T, M)  # T(s, a, :) . M[:, s]
    occ = d[:, None] / (1.0 - gamma * (tm - tm[ar, pi][:, None]))
    dev = np.ones((S, A), bool)
    dev[ar, pi] = False
    cols = [(occ[..., None] * (Qd - Vd[:, None, :]))[dev]]
    if structure:
        agree = np.zeros((S, A))  # number of neighbours o of s with pi(o) == a
        for i, j in ((0, 1), (1, 0)):
            np.add.at(agree, (edges[:, i], pi[edges[:, j]]), 1.0)
        cols.append((agree - agree[ar, pi][:, None])[dev][:, None])
    G = np.hstack(cols)

    def fun(x):
        z = np.concatenate([[0.0], G @ x])
        lse = logsumexp(z)
        p = np.exp(z[1:] - lse)
        return lse + 0.5 * l2 * x @ x, G.T @ p + l2 * x

    res = minimize(
        fun,
        np.zeros(G.shape[1]),
        jac=True,
        method="L-BFGS-B",
        options={"gtol": 1e-7, "ftol": 1e-12, "maxcor": 20, "maxiter": 200},
    )
    return res.x


def interleaved(fns, repeats: int) -> list[tuple[float, object]]:
    """``(median seconds, last result)`` of each function, the calls interleaved round by round
    (after one warm-up round) so that a change in the machine's load hits all of them alike."""
    results = [fn() for fn in fns]
    times = [[] for _ in fns]
    for _ in range(max(1, repeats)):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            results[i] = fn()
            times[i].append(time.perf_counter() - t)
    return [(statistics.median(t), r) for t, r in zip(times, results, strict=False)]


def rel_diff(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(1e-300, np.abs(b).max()))


# ---------------------------------------------------------------------------- measurements
def learning_10x25(repeats: int) -> list[dict]:
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    expert = gw.expert_policy(layout)
    demo = Demonstration.full(mdp, expert)
    T = gw.transition_matrix(layout.height, layout.width)
    phi = np.repeat(gw.state_features(layout)[:, None, :], 4, axis=1)
    mu0 = mdp.initial.numpy()
    edges = mdp.edges.numpy()
    rows = []
    for method, structure in (("sal", True), ("maxent", False)):
        (t_base, x), (t_ours, model), (t_auto, _) = interleaved(
            [
                lambda s=structure: numpy_sal(T, phi, edges, mu0, 0.95, expert, 1e-2, structure=s),
                lambda m=method: learn(mdp, demo, method=m, l2=1e-2, check_separable=False),
                lambda m=method: learn(
                    mdp, demo, method=m, l2=1e-2, check_separable=False, fixed_design=False
                ),
            ],
            repeats,
        )
        ours = np.concatenate([model.theta.numpy(), model.lam.numpy()])
        rows.append(
            {
                "what": f"{method} learning, 10x25 grid (l2 1e-2)",
                "seconds": t_ours,
                "baseline": "numpy design + scipy L-BFGS-B",
                "baseline_seconds": t_base,
                "ratio": t_ours / t_base,
                "target": "<= 1.5",
                "weights_rel_diff": rel_diff(ours, x),
                "grad_norm": model.result.grad_norm,
            }
        )
        rows.append(
            {
                "what": f"{method} learning, 10x25, autograd path (fixed_design=False)",
                "seconds": t_auto,
                "baseline": f"salnet {method} fast path",
                "baseline_seconds": t_ours,
                "ratio": t_auto / t_ours,
            }
        )
    (t_lp, _), (t_base, _) = interleaved(
        [
            lambda: learn(mdp, demo, method="sal", l2=1e-2),
            lambda: numpy_sal(T, phi, edges, mu0, 0.95, expert, 1e-2),
        ],
        repeats,
    )
    rows.append(
        {
            "what": "sal learning, 10x25, with the separability LP",
            "seconds": t_lp,
            "baseline": "numpy design + scipy L-BFGS-B (no LP)",
            "baseline_seconds": t_base,
            "ratio": t_lp / t_base,
        }
    )
    return rows


def likelihood_eval(repeats: int) -> list[dict]:
    """One exact one-state log-likelihood + gradient on the 10x25 grid: the fast path against
    re-solving the occupancy of all 750 neighbours (batched dense solves) at every evaluation."""
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    hood = PolicyNeighbourhood(mdp, gw.expert_policy(layout))
    theta = torch.tensor([1.2, -18.0], dtype=torch.float64, requires_grad=True)
    lam = torch.tensor([0.28], dtype=torch.float64, requires_grad=True)
    nb = hood.nb_pair
    pairs = hood.pairs.expand(len(nb), -1).clone()
    pairs[torch.arange(len(nb)), hood.nb_state] = nb
    e = mdp.edges
    acts = mdp.pair_action[pairs]
    agree_nb = (acts[:, e[:, 0]] == acts[:, e[:, 1]]).double()
    agree_pi = (hood.actions[e[:, 0]] == hood.actions[e[:, 1]]).double()

    def fast():
        lp = hood(mdp.features @ theta, mdp.edge_features @ lam)
        return float(lp.detach()), torch.autograd.grad(lp, (theta, lam))

    def naive():
        r, w = mdp.features @ theta, mdp.edge_features @ lam
        occ = _batched_occupancy(mdp, pairs)
        occ_pi = _batched_occupancy(mdp, hood.pairs[None])[0]
        dev = (occ * r[pairs]).sum(1) + agree_nb @ w - (occ_pi @ r[hood.pairs] + agree_pi @ w)
        lp = -torch.logsumexp(torch.cat([dev.new_zeros(1), dev]), 0)
        return float(lp.detach()), torch.autograd.grad(lp, (theta, lam))

    # 1000x apart: interleaving would only put every fast call behind a cache-flushing slow one
    t_fast, (lf, gf) = interleaved([fast], 20 * repeats)[0]
    t_naive, (ln, gn) = interleaved([naive], 3)[0]
    return [
        {
            "what": "one-state log-likelihood + gradient, 10x25 (750 neighbours)",
            "seconds": t_fast,
            "baseline": "re-solve every neighbour",
            "baseline_seconds": t_naive,
            "ratio": t_fast / t_naive,
            "loglik_abs_diff": abs(lf - ln),
            "grad_max_abs_diff": max(
                float((a - b).abs().max()) for a, b in zip(gf, gn, strict=False)
            ),
        }
    ]


def dense_vs_sparse(repeats: int, sizes) -> list[dict]:
    rows = []
    for H, W in sizes:
        layout = (
            gw.load_shipped_map("train")
            if (H, W) == (10, 25)
            else gw.random_layout(H, W, np.random.default_rng(0))
        )
        mdp = gw.make_gridworld_mdp(layout)
        pi = gw.expert_policy(layout)
        reps = repeats if H * W <= 1000 else max(1, repeats // 3)
        (t_dense, hd), (t_sparse, hs) = interleaved(
            [
                lambda m=mdp, p=pi: PolicyNeighbourhood(m, p, dense_limit=10**9),
                lambda m=mdp, p=pi: PolicyNeighbourhood(m, p, dense_limit=0),
            ],
            reps,
        )
        theta, lam = (
            torch.tensor([1.2, -18.0], dtype=torch.float64),
            torch.tensor([0.28], dtype=torch.float64),
        )
        r, w = mdp.features @ theta, mdp.edge_features @ lam
        lp_d, lp_s = float(hd(r, w)), float(hs(r, w))
        dev_d, dev_s = hd.deviation_scores(r, w).numpy(), hs.deviation_scores(r, w).numpy()
        rows.append(
            {
                "what": f"one-state neighbourhood build, {H}x{W} ({H * W} states), sparse",
                "seconds": t_sparse,
                "baseline": "dense inverse",
                "baseline_seconds": t_dense,
                "ratio": t_sparse / t_dense,
                "loglik_abs_diff": abs(lp_d - lp_s),
                "deviation_scores_max_abs_diff": float(np.abs(dev_d - dev_s).max()),
            }
        )
    return rows


def _child(kind: str, n: int) -> dict:
    """Runs in a fresh subprocess: one scale measurement and its own peak RSS."""
    logging.disable(logging.WARNING)
    layout = gw.random_layout(n, n, np.random.default_rng(0))
    t0 = time.perf_counter()
    mdp = gw.make_gridworld_mdp(layout)
    t1 = time.perf_counter()
    pi = gw.expert_policy(layout)
    t2 = time.perf_counter()
    out = {"states": n * n, "build_mdp_seconds": t1 - t0, "expert_seconds": t2 - t1}
    if kind == "learn":
        model = learn(mdp, Demonstration.full(mdp, pi), l2=1e-2, check_separable=False)
        out.update(
            learn_seconds=time.perf_counter() - t2,
            iterations=model.result.iterations,
            stop_reason=model.result.stop_reason,
            theta=model.theta.tolist(),
            lam=model.lam.tolist(),
        )
    out["peak_rss_gb"] = peak_rss_gb()
    return out


def peak_rss_gb() -> float:
    """This process's peak resident memory: ``VmHWM`` of ``/proc/self/status`` (the high-water
    mark of its own address space; ``ru_maxrss`` would include the parent's memory at fork on
    Linux), else ``ru_maxrss``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1e6  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def subprocess_row(kind: str, n: int, threads: int) -> dict:
    env = dict(
        os.environ,
        OMP_NUM_THREADS=str(threads),
        OPENBLAS_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
    )
    proc = subprocess.run(
        [sys.executable, __file__, "--child", kind, str(n), "--threads", str(threads)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        cwd=str(HERE.parent),
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def scale_rows(quick: bool, threads: int) -> list[dict]:
    rows = []
    for n, target in ((100, "<= 10 s"), (316, "<= 300 s, < 8 GB")):
        if quick and n > 100:
            continue
        r = subprocess_row("learn", n, threads)
        rows.append(
            {
                "what": f"discounted SAL learning, {n}x{n} grid ({r['states']} states)",
                "seconds": r["learn_seconds"],
                "target": target,
                "peak_rss_gb": r["peak_rss_gb"],
                "iterations": r["iterations"],
                "stop_reason": r["stop_reason"],
            }
        )
    r = subprocess_row("build", 300, threads)
    rows.append(
        {
            "what": "build 300x300 gridworld MDP + expert (90000 states)",
            "seconds": r["build_mdp_seconds"] + r["expert_seconds"],
            "mdp_seconds": r["build_mdp_seconds"],
            "expert_seconds": r["expert_seconds"],
            "peak_rss_gb": r["peak_rss_gb"],
            "target": "< 30 s, < 2 GB",
        }
    )
    return rows


def other_benchmarks(quick: bool) -> dict:
    """``run(quick)`` of the speed-plan engineer's benchmarks, where they exist."""
    sys.path.insert(0, str(HERE))
    out = {}
    for name in ("bench_planning", "bench_mrf"):
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:  # pragma: no cover - depends on the checkout
            out[name] = {"skipped": f"import failed: {exc}"}
            continue
        run = getattr(mod, "run", None)
        if not callable(run):
            out[name] = {"skipped": "no run(quick) function"}
            continue
        kwargs = {"quick": quick}
        if "write" in inspect.signature(run).parameters:
            kwargs["write"] = False  # their own results files stay theirs
        out[name] = run(**kwargs)
    return out


def planning_rows(other: dict) -> list[dict]:
    """Rows of the one table from the planning / Monte Carlo / MRF benchmarks' results."""
    rows = []
    plan = other.get("bench_planning", {})
    for p in plan.get("planning", []):
        sec = p["seconds"]
        rows.append(
            {
                "what": f"Algorithm 2 (AlphaExpansionPlanner), {p['grid']}, H = {p['horizon']}",
                "seconds": sec["alpha_expansion"],
                "baseline": "numpy backups + PyMaxflow aexpansion_grid per step",
                "baseline_seconds": sec["fastmin_loop"],
                "ratio": sec["alpha_expansion"] / sec["fastmin_loop"],
                "target": "<= 1.2",
                **{f"exact_return_{k}": v for k, v in p.get("exact_return", {}).items()},
            }
        )
    ro = plan.get("rollout")
    if ro:
        sec = ro["seconds"]
        rows.append(
            {
                "what": f"Monte Carlo, {ro['trials']} trials x {ro['horizon']} steps, {ro['grid']}",
                "seconds": sec["salnet_simulate"],
                "baseline": "numpy inverse-CDF rollout",
                "baseline_seconds": sec["numpy_inverse_cdf"],
                "ratio": sec["salnet_simulate"] / sec["numpy_inverse_cdf"],
                "target": "<= 1.2",
                "mean": ro["mean"],
                "stderr": ro["stderr"],
                "exact": ro["exact"],
            }
        )
    for g in other.get("bench_mrf", {}).get("grids", []):
        sec = g["seconds"]
        rows.append(
            {
                "what": f"one alpha-expansion (PottsGraph), {g['grid']}, {g['labels']} labels",
                "seconds": sec["PottsGraph.alpha_expansion[pymaxflow]"],
                "baseline": "PyMaxflow fastmin.aexpansion_grid",
                "baseline_seconds": sec["fastmin.aexpansion_grid"],
                "ratio": (
                    sec["PottsGraph.alpha_expansion[pymaxflow]"] / sec["fastmin.aexpansion_grid"]
                ),
                "scipy_backend_seconds": sec["alpha_expansion[scipy]"],
            }
        )
    return rows


def machine(threads: int) -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "blas_threads": threads,
        "blas": sorted({f"{i.get('internal_api')} {i.get('version')}" for i in threadpool_info()}),
        "load_average": os.getloadavg(),
    }


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def markdown(report: dict) -> str:
    m = report["machine"]
    lines = [
        "# salnet speed (issue 11)",
        "",
        (
            f"`.venv/bin/python bench/speed.py{' --quick' if report['quick'] else ''}` on "
            f"{m['processor']}, "
            f"{m['cpu_count']} cores, torch threads {m['torch_threads']}, BLAS threads "
            f"{m['blas_threads']}, load average {', '.join(f'{x:.1f}' for x in m['load_average'])} "
            f"at the start; medians, baselines in the same process."
        ),
        "",
        "| what | seconds | baseline | baseline s | ratio | target | notes |",
        "|---|---:|---|---:|---:|---|---|",
    ]
    skip = {"what", "seconds", "baseline", "baseline_seconds", "ratio", "target"}
    for r in report["rows"]:
        notes = ", ".join(f"{k} {_fmt(v)}" for k, v in r.items() if k not in skip)
        lines.append(
            f"| {r['what']} | {_fmt(r['seconds'])} | {r.get('baseline', '')} | "
            f"{_fmt(r.get('baseline_seconds', ''))} | "
            f"{_fmt(r['ratio']) + 'x' if 'ratio' in r else ''} | {r.get('target', '')} | "
            f"{notes} |"
        )
    for name, res in report["other"].items():
        lines += ["", f"## {name}", "", "```json", json.dumps(res, indent=1, default=str), "```"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="no 10^5-state row, fewer repeats")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1, help="torch and BLAS threads (default 1)")
    ap.add_argument("--child", nargs=2, metavar=("KIND", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    with threadpool_limits(args.threads):
        if args.child:
            print(json.dumps(_child(args.child[0], int(args.child[1]))))
            return
        logging.disable(logging.WARNING)
        repeats = args.repeats or (5 if args.quick else 11)
        report = {
            "quick": args.quick,
            "machine": machine(args.threads),
            "dense_limit": DENSE_LIMIT,
            "rows": [],
        }
        report["rows"] += learning_10x25(repeats)
        report["rows"] += likelihood_eval(repeats)
        report["rows"] += dense_vs_sparse(
            repeats, [(10, 25), (20, 20), (30, 30)] + ([] if args.quick else [(40, 40)])
        )
        report["rows"] += scale_rows(args.quick, args.threads)
        report["other"] = other_benchmarks(args.quick)
        report["rows"] += planning_rows(report["other"])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "speed.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    (args.out / "speed.md").write_text(markdown(report))
    print(markdown(report))


if __name__ == "__main__":
    main()
