"""Issue 11's measurements in one table, issue 18's fair baselines, and (``--scale``) scale.

Every timing is CPU time in this process, next to a baseline run in the same process (or, for
the scale rows, in a fresh subprocess that also reports its own peak RSS), with the same thread
count. Rows:

* **salnet against the reviewed ("fair") baselines** (issue 18 item 4): SAL / MaxEnt learning on
  the paper's 10x25 gridworld against an independent numpy implementation of the same exact
  one-state likelihood (dense inverse, deviation design matrix, scipy L-BFGS-B; targets <= 1.2x),
  Algorithm 2 on 10x25 and 100x100 (H = 50) against numpy backups + PyMaxflow's alpha-expansion
  (<= 1.2x on 10x25), Monte Carlo (10^5 trials x 50 steps) against a numpy inverse-CDF rollout
  (<= 1.1x). Each baseline as written before the review (``numpy_sal``,
  ``bench_planning.fastmin_plan`` / ``numpy_rollout``) and as rewritten by the reviewer
  (``numpy_sal_fair``, ``fastmin_plan_fair``, ``rollout_fair``) run in the same interleaved
  rounds; the ratios are medians of the per-round (paired) ratios with their IQR, and the
  results are checked equal (weights to round-off, plans action for action, Monte Carlo means
  bit for bit). The review itself is a section of the Markdown output;
* the autograd path and the separability LP against the fast path;
* **one exact one-state likelihood + gradient** against re-solving all 750 neighbours;
* **dense vs sparse one-state neighbourhood** build times (the crossover behind
  ``salnet.model.likelihood.DENSE_LIMIT``) and the sparse path's exactness against the dense one;
* **discounted SAL learning at scale**: 100x100 (10^4 states) and 316x316 (10^5, not with
  ``--quick``) grids, learning time and peak RSS (targets: 10 s; 5 min and 8 GB);
* **building the 300x300 gridworld MDP and its expert** (targets: 30 s, 2 GB);
* the planning and Monte Carlo benchmarks of ``bench/bench_planning.py`` and
  ``bench/bench_mrf.py`` (with their own, pre-review baselines) when they expose
  ``run(quick=False) -> dict``.

Writes ``bench/results/speed.json`` and ``bench/results/speed.md``.

``--scale`` (issue 18 item 6) writes only ``bench/results/speed_scale.{json,md}``: discounted
SAL learning, Algorithm 2 (discounted and H = 2), the ``map`` planner, ``one_state+planned``
learning and the MDP builder on random n x n gridworlds of 1,024, 10^4, 99,856 and 10^6 states,
one fresh subprocess per row (CPU time of the call, peak RSS, the sparse LU floor measured in
the same subprocess), the fitted growth exponent per family, and the discounted learner's
memory estimate and choice (item 3). A row whose time, extrapolated from the family's measured
rows, exceeds ``--cap`` (default 600 s) is skipped with the estimate and the reason; a child
running past cap + 600 s wall is killed and reported. ``--max-states`` bounds the sizes. Expected
time: ~35 min on an idle 2-core machine (most of it the 10^6-state builds and the 10^4-state
``map`` / planned-learning rows), ~1 h with the cores shared; bounded by rows x (cap + 10 min).

    .venv/bin/python bench/speed.py            # everything but --scale (~3 min on 2 cores)
    .venv/bin/python bench/speed.py --quick    # no 10^5-state row, fewer repeats
    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/speed.py --scale [--max-states 100000]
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
from typing import Any

import numpy as np
import scipy
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch
from scipy.optimize import minimize
from scipy.special import logsumexp
from threadpoolctl import threadpool_info, threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import interleaved_times, machine_info, machine_line, paired_ratio, write_results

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


# ---------------------------------------------------------------------------- fair baselines
# Issue 18 item 4: the baselines above (numpy_sal) and in bench_planning.py (fastmin_plan,
# numpy_rollout) reviewed and rewritten the way a numpy expert would write them. The originals
# stay, to measure what the review changed; the rows of the table use the rewritten ones.


def numpy_sal_fair(T, phi, edges, mu0, gamma, pi, l2, *, structure=True):
    """:func:`numpy_sal` (the same maths, the same L-BFGS-B settings) written for speed.

    The design: ``T (S*A, S) @ Vd`` as one BLAS matmul instead of an unoptimised ``einsum``,
    ``einsum(optimize=True)`` for the diagonal contraction ``T(s, a, :) . M[:, s]``,
    ``bincount`` instead of ``np.add.at``, one preallocated design matrix. The objective: a
    hand-written stable log-sum-exp over the one fixed axis (shift by ``max(0, max z)``,
    preallocated buffers) instead of ``scipy.special.logsumexp``'s per-call array-API dispatch,
    and ``G^T`` stored contiguous for the gradient.
    """
    S, A, K = phi.shape
    ar = np.arange(S)
    Apol = np.eye(S)
    Apol -= gamma * T[ar, pi]
    M = np.linalg.inv(Apol)
    d = mu0 @ M
    Vd = M @ phi[ar, pi]  # (S, K): V = Vd theta
    Qd = phi + gamma * (T.reshape(S * A, S) @ Vd).reshape(S, A, K)
    tm = np.einsum("sat,ts->sa", T, M, optimize=True)  # T(s, a, :) . M[:, s]
    occ = d[:, None] / (1.0 - gamma * (tm - tm[ar, pi][:, None]))
    dev = np.ones((S, A), bool)
    dev[ar, pi] = False
    G = np.empty((S * (A - 1), K + int(structure)))
    G[:, :K] = (occ[..., None] * (Qd - Vd[:, None, :]))[dev]
    if structure:  # agree[s, a]: neighbours o of s with pi(o) == a
        src = np.concatenate([edges[:, 0], edges[:, 1]])
        nbr = np.concatenate([edges[:, 1], edges[:, 0]])
        agree = np.bincount(src * A + pi[nbr], minlength=S * A).reshape(S, A).astype(float)
        G[:, K] = (agree - agree[ar, pi][:, None])[dev]
    GT = np.ascontiguousarray(G.T)
    z = np.empty(G.shape[0])

    def fun(x):
        np.dot(G, x, out=z)
        m = max(float(z.max()), 0.0)  # the fixed 0 entry (the expert) is part of the sum
        np.subtract(z, m, out=z)
        np.exp(z, out=z)
        total = float(z.sum()) + np.exp(-m)
        g = GT @ z
        g /= total
        g += l2 * x
        return m + np.log(total) + 0.5 * l2 * float(x @ x), g

    res = minimize(
        fun,
        np.zeros(G.shape[1]),
        jac=True,
        method="L-BFGS-B",
        options={"gtol": 1e-7, "ftol": 1e-12, "maxcor": 20, "maxiter": 200},
    )
    return res.x


def fastmin_plan_fair(trans, reward, height: int, width: int, horizon: int, weight: float):
    """Algorithm 2's finite-horizon recursion with PyMaxflow, written for speed: the same
    backups and the same alpha-expansion as ``bench_planning.fastmin_plan`` (``aexpansion_grid``:
    cycles over the labels from the argmin start until a cycle improves no energy), but calling
    its C step ``aexpansion_grid_step`` directly (``aexpansion_grid`` formats two log strings per
    move even with logging off), into preallocated unary / label / policy arrays; the same
    labels move for move. Returns the (H, S) policy."""
    from maxflow.fastmin import aexpansion_grid_step

    S, L = height * width, 4
    pairwise = weight * (1.0 - np.eye(L))
    policy = np.empty((horizon, S), dtype=np.int64)
    unary = np.empty((height, width, L))
    flat_unary = unary.reshape(S * L)
    base = np.arange(S) * L
    v = np.zeros(S)
    for t in range(horizon - 1, -1, -1):
        q = trans @ v
        q += reward
        np.negative(q, out=flat_unary)
        labels = unary.argmin(axis=-1).astype(np.int8)
        best = np.inf
        while True:
            improved = False
            for alpha in range(L):
                energy, _ = aexpansion_grid_step(alpha, unary, pairwise, labels)
                if energy < best:
                    best, improved = energy, True
            if not improved:
                break
        policy[t] = labels.ravel()
        v = q[base + policy[t]]
    return policy


def rollout_fair(mdp, pairs: np.ndarray, reward: np.ndarray, num_trials: int, seed: int):
    """``bench_planning.numpy_rollout`` (the same inverse-CDF sampling and the same uniforms,
    so the same returns draw for draw) written for speed: each step's tables gathered per state
    once, every per-trial operation into a preallocated buffer (``np.take(..., out=,
    mode="clip")``: ``mode="raise"`` would copy), the (H + 1, N) uniforms read a row per step.
    Returns (mean, standard error) of the returns."""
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
    steps = [
        (reward[pt], np.ascontiguousarray(cdf[: K - 1, pt]), table[pt].ravel()) for pt in pairs
    ]
    mu0 = mdp.initial.numpy() / float(mdp.initial.sum())
    start_cdf = np.cumsum(mu0)
    start_cdf[-1] = 1.0
    u = np.random.default_rng(seed).random((H + 1, num_trials))
    s = np.searchsorted(start_cdf, u[0], side="right")
    ret = np.zeros(num_trials)
    tmp = np.empty(num_trials)
    hit = np.empty(num_trials, dtype=bool)
    k = np.empty(num_trials, dtype=np.int64)
    for t, (r_t, c_t, tab_t) in enumerate(steps):
        np.take(r_t, s, out=tmp, mode="clip")
        ret += tmp
        if t + 1 < H:
            np.multiply(s, K, out=k)
            for col in c_t:
                np.take(col, s, out=tmp, mode="clip")
                np.less_equal(tmp, u[t + 1], out=hit)
                k += hit
            np.take(tab_t, k, out=s, mode="clip")
    return float(ret.mean()), float(ret.std(ddof=1) / np.sqrt(num_trials))


def _paired_row(what, times, ours, fair, old, target, **extra) -> dict:
    pr = paired_ratio(times[ours], times[fair])
    return {
        "what": what,
        "seconds": statistics.median(times[ours]),
        "baseline": "fair baseline (reviewed)",
        "baseline_seconds": statistics.median(times[fair]),
        "ratio": pr["median"],
        "ratio_iqr": [pr["q25"], pr["q75"]],
        "target": target,
        "old_baseline_seconds": statistics.median(times[old]),
        "old_ratio": paired_ratio(times[ours], times[old])["median"],
        "fair_over_old": paired_ratio(times[fair], times[old])["median"],
        "rounds": pr["rounds"],
        **extra,
    }


def fair_baselines(repeats: int) -> list[dict]:
    """salnet against the reviewed baselines: SAL / MaxEnt learning, Algorithm 2 (10x25 and
    100x100, H = 50) and Monte Carlo (10^5 x 50) on 10x25, each with the old baseline in the
    same rounds; the per-round (paired) ratios' median and IQR, and the equality checks."""
    sys.path.insert(0, str(HERE))
    import bench_planning as bp

    from salnet.evaluation import exact_expected_return, simulate
    from salnet.planning.planners import make_planner

    rows = []
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    expert = gw.expert_policy(layout)
    demo = Demonstration.full(mdp, expert)
    T = gw.transition_matrix(layout.height, layout.width)
    phi = np.repeat(gw.state_features(layout)[:, None, :], 4, axis=1)
    mu0, edges = mdp.initial.numpy(), mdp.edges.numpy()
    for method, structure in (("sal", True), ("maxent", False)):
        args = (T, phi, edges, mu0, 0.95, expert, 1e-2)
        times, last = interleaved_times(
            {
                "old": lambda s=structure, a=args: numpy_sal(*a, structure=s),
                "fair": lambda s=structure, a=args: numpy_sal_fair(*a, structure=s),
                "salnet": lambda m=method: learn(
                    mdp, demo, method=m, l2=1e-2, check_separable=False
                ),
            },
            repeats,
        )
        model = last["salnet"]
        ours = np.concatenate([model.theta.numpy(), model.lam.numpy()])
        rows.append(
            _paired_row(
                f"{method} learning, 10x25 grid (l2 1e-2)",
                times,
                "salnet",
                "fair",
                "old",
                "<= 1.2",
                fair_vs_old_weights_rel_diff=rel_diff(last["fair"], last["old"]),
                salnet_vs_fair_weights_rel_diff=rel_diff(ours, last["fair"]),
            )
        )
    for (h, w_), reps in (((10, 25), repeats), ((100, 100), max(3, repeats // 4))):
        smdp, reward, w = bp.slip_gridworld(h, w_, np.random.default_rng(0))
        trans, r = bp._trans(smdp), reward.numpy()
        planner = make_planner("alpha_expansion", discount=1.0)
        times, last = interleaved_times(
            {
                "old": lambda t=trans, r=r, h=h, w_=w_: bp.fastmin_plan(t, r, h, w_, 50),
                "fair": lambda t=trans, r=r, h=h, w_=w_: fastmin_plan_fair(
                    t, r, h, w_, 50, bp.EDGE_WEIGHT
                ),
                "salnet": lambda m=smdp, r=reward, w=w, p=planner: p.plan(m, r, w, 50),
            },
            reps,
        )
        rows.append(
            _paired_row(
                f"Algorithm 2 (AlphaExpansionPlanner), {h}x{w_}, H = 50",
                times,
                "salnet",
                "fair",
                "old",
                "<= 1.2" if h == 10 else "",
                fair_plan_equals_old=bool((last["fair"] == last["old"]).all()),
                exact_return_salnet=exact_expected_return(smdp, last["salnet"].policy, reward),
                exact_return_fair=exact_expected_return(
                    smdp, torch.as_tensor(last["fair"]), reward
                ),
            )
        )
    smdp, reward, w = bp.slip_gridworld(10, 25, np.random.default_rng(0))
    policy = make_planner("alpha_expansion", discount=1.0).plan(smdp, reward, w, 50).policy
    S = smdp.num_states
    pairs = smdp.pair_index(torch.arange(S).repeat(50), policy.reshape(-1)).reshape(50, S).numpy()
    r, N = reward.numpy(), 100_000
    times, last = interleaved_times(
        {
            "old": lambda: bp.numpy_rollout(smdp, pairs, r, N, 0),
            "fair": lambda: rollout_fair(smdp, pairs, r, N, 0),
            "salnet": lambda: simulate(
                smdp, policy, reward, num_trials=N, generator=torch.Generator().manual_seed(0)
            ),
        },
        max(3, (2 * repeats) // 3),
    )
    exact = exact_expected_return(smdp, policy, reward)
    rows.append(
        _paired_row(
            f"Monte Carlo, {N} trials x 50 steps, 10x25",
            times,
            "salnet",
            "fair",
            "old",
            "<= 1.1",
            fair_mean_equals_old=last["fair"][0] == last["old"],
            mean_salnet=last["salnet"].mean,
            stderr_salnet=last["salnet"].stderr,
            mean_fair=last["fair"][0],
            stderr_fair=last["fair"][1],
            exact=exact,
        )
    )
    return rows


def review_micro(repeats: int = 200) -> dict:
    """CPU microseconds of the pieces the review replaced, on the 10x25 problem's shapes (the
    review section quotes them): ``scipy.special.logsumexp`` against the hand-written one on the
    751 scores, the two einsums against matmul / ``optimize=True``, and the dense inverse."""
    layout = gw.load_shipped_map("train")
    T = gw.transition_matrix(layout.height, layout.width)
    S, A = T.shape[:2]
    rng = np.random.default_rng(0)
    M, Vd, z = rng.random((S, S)), rng.random((S, 2)), rng.random(S * (A - 1) + 1)

    def hand_lse():
        m = max(float(z.max()), 0.0)
        return m + np.log(np.exp(z - m).sum())

    fns = {
        "scipy_logsumexp": lambda: logsumexp(z),
        "hand_logsumexp": hand_lse,
        "einsum_sat_tk": lambda: np.einsum("sat,tk->sak", T, Vd),
        "matmul_sat_tk": lambda: (T.reshape(S * A, S) @ Vd).reshape(S, A, 2),
        "einsum_sat_ts": lambda: np.einsum("sat,ts->sa", T, M),
        "einsum_sat_ts_optimize": lambda: np.einsum("sat,ts->sa", T, M, optimize=True),
        "dense_inverse": lambda: np.linalg.inv(np.eye(S) - 0.95 * T[np.arange(S), 0]),
    }
    out = {}
    for name, fn in fns.items():
        n = repeats if name != "dense_inverse" else max(1, repeats // 5)
        fn()
        t = time.process_time()
        for _ in range(n):
            fn()
        out[name] = (time.process_time() - t) / n * 1e6
    return out


REVIEW = """\
## Review of the baselines (issue 18 item 4)

Reviewed by a helper who did not write them; each is kept next to its rewrite (`numpy_sal` /
`numpy_sal_fair` here, `bench_planning.fastmin_plan` / `fastmin_plan_fair`,
`bench_planning.numpy_rollout` / `rollout_fair`), and the ratios of this section's table (and of
the rows above marked "fair baseline") are against the rewrites. Pieces timed on the 10x25
shapes (`review_micro`, CPU microseconds per call):

* **Learning (`numpy_sal`).** What it did: the dense inverse of `I - gamma P_pi`
  ({dense_inverse:.0f} us, the floor both keep), the deviation design from
  `einsum("sat,tk->sak")` ({einsum_sat_tk:.0f} us: numpy's generic loop; as one matmul
  {matmul_sat_tk:.0f} us) and `einsum("sat,ts->sa")` ({einsum_sat_ts:.0f} us; with
  `optimize=True` {einsum_sat_ts_optimize:.0f} us), agreement counts by `np.add.at`, then scipy
  L-BFGS-B on an objective calling `scipy.special.logsumexp` once per evaluation
  ({scipy_logsumexp:.0f} us a call on the 751 scores, ~28 calls per fit; a hand-written stable
  log-sum-exp over the one fixed axis: {hand_logsumexp:.0f} us) with fresh temporaries. What
  changed: the matmul, `einsum(optimize=True)`, `bincount`, one preallocated design matrix, the
  hand-written log-sum-exp (shift by `max(0, max z)`, the expert's 0 entry included) into a
  preallocated buffer and the gradient from a contiguous `G^T`; the same L-BFGS-B settings. Same
  maths: the learned weights agree with the old baseline's to the relative difference printed
  (`fair_vs_old_weights_rel_diff`, round-off).
* **Algorithm 2 (`fastmin_plan`).** What it did: numpy backups `R + T v` (one CSR mat-vec) and
  PyMaxflow's `fastmin.aexpansion_grid` per step; ~92 % of its time (cProfile) is inside
  PyMaxflow's C max-flow, so it was already close to what an expert writes. What changed: the
  cycle loop of `aexpansion_grid` (labels in turn from the argmin start until a cycle improves
  no energy) written out around its C step `aexpansion_grid_step`, which skips the two log
  strings `aexpansion_grid` formats per move even with logging off, and preallocated unary /
  policy arrays. Same plans: equal action for action (`fair_plan_equals_old`).
* **Monte Carlo (`numpy_rollout`).** What it did: a vectorised inverse-CDF rollout, per step
  the policy's tables gathered per state, then K - 1 gathers and comparisons per trial: already
  the expert's algorithm (a row gather of the (K - 1)-threshold block, a `searchsorted` over
  flattened keys and cache-sized trial chunks each measured slower during the review). What
  changed: every per-trial operation into a preallocated buffer (`np.take(out=, mode="clip")`;
  with the default `mode="raise"` numpy copies through a buffer). Same draws: the mean equals
  the old baseline's bit for bit (`fair_mean_equals_old`).
"""


def interleaved(fns, repeats: int) -> list[tuple[float, object]]:
    """``(median CPU seconds, last result)`` of each function, the calls interleaved round by round
    (after one warm-up round) so that a change in the machine's load hits all of them alike."""
    results = [fn() for fn in fns]
    times = [[] for _ in fns]
    for _ in range(max(1, repeats)):
        for i, fn in enumerate(fns):
            t = time.process_time()
            results[i] = fn()
            times[i].append(time.process_time() - t)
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
    for method in ("sal", "maxent"):
        (t_ours, model), (t_auto, _) = interleaved(
            [
                lambda m=method: learn(mdp, demo, method=m, l2=1e-2, check_separable=False),
                lambda m=method: learn(
                    mdp, demo, method=m, l2=1e-2, check_separable=False, fixed_design=False
                ),
            ],
            repeats,
        )
        rows.append(
            {
                "what": f"{method} learning, 10x25, autograd path (fixed_design=False)",
                "seconds": t_auto,
                "baseline": f"salnet {method} fast path",
                "baseline_seconds": t_ours,
                "ratio": t_auto / t_ours,
                "fast_path_grad_norm": model.result.grad_norm,
            }
        )
    (t_lp, _), (t_base, _) = interleaved(
        [
            lambda: learn(mdp, demo, method="sal", l2=1e-2),
            lambda: numpy_sal_fair(T, phi, edges, mu0, 0.95, expert, 1e-2),
        ],
        repeats,
    )
    rows.append(
        {
            "what": "sal learning, 10x25, with the separability LP",
            "seconds": t_lp,
            "baseline": "fair numpy design + scipy L-BFGS-B (no LP)",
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
    t0 = time.process_time()
    mdp = gw.make_gridworld_mdp(layout)
    t1 = time.process_time()
    pi = gw.expert_policy(layout)
    t2 = time.process_time()
    out = {"states": n * n, "build_mdp_seconds": t1 - t0, "expert_seconds": t2 - t1}
    if kind == "learn":
        model = learn(mdp, Demonstration.full(mdp, pi), l2=1e-2, check_separable=False)
        out.update(
            learn_seconds=time.process_time() - t2,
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
                "baseline": "bench_planning's old baseline: numpy backups + aexpansion_grid",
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
                "baseline": "bench_planning's old baseline: numpy inverse-CDF rollout",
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


# ---------------------------------------------------------------------------- --scale (item 6)
SCALE_SIDES = (32, 100, 316, 1000)  # 1,024 / 10^4 / 99,856 / 10^6 states
SCALE_FAMILIES = ("learn", "alg2_stationary", "alg2_h2", "map", "planned", "build")
SCALE_TITLES = {
    "learn": "discounted SAL learning, one-state (`learn`)",
    "alg2_stationary": "Algorithm 2, discounted (`plan_stationary`, MRF policy iteration)",
    "alg2_h2": "Algorithm 2, finite horizon H = 2 (`plan`)",
    "map": '`map` planner (`plan_stationary`, default `ascent="path"`)',
    "planned": "`one_state+planned` learning (`learn_planned`, default `map` planner)",
    "build": "build the gridworld MDP + expert (`make_gridworld_mdp`, `expert_policy`)",
}
PRIOR_EXPONENT = 2.0  # growth assumed for the second size of a family (one point: no fit yet)
LEARN_MEMORY_LIMIT = 2e9  # inverse_entries' default memory_limit, the one `learn` uses
MEMORY_TARGET_GB = 16.0  # issue 18 item 3


def _cpu() -> float:
    return time.process_time()


def _lu_floor(mdp, pairs) -> tuple[float, Any]:
    """CPU seconds of one ``splu`` of ``A = I - gamma P_pi`` (the expert's policy: the
    factorisation the discounted learner starts with, scipy's default ordering as there) and the
    SuperLU object."""
    A = sp.identity(mdp.num_states, format="csr") - mdp.discount * mdp.policy_sparse(pairs)
    A = A.tocsc()
    t = _cpu()
    lu = spla.splu(A)
    return _cpu() - t, lu


def learning_memory_estimate(mdp, pairs) -> dict:
    """What the discounted one-state learner's ``inverse_entries(method="auto")`` decides on this
    MDP, without running it: the level structure it builds for the one-state set's entries (every
    non-expert pair deviates, so ``M[s'', s]`` for every successor ``s''`` of every pair of
    ``s``), ``levels_memory`` of it and the choice against its ``memory_limit``."""
    from salnet.model.selected_inverse import bfs_levels, levels_memory

    n = mdp.num_states
    A = (sp.identity(n, format="csr") - mdp.discount * mdp.policy_sparse(pairs)).tocsr()
    tp = mdp.trans_pair.numpy()
    rows = mdp.trans_next.numpy()
    cols = mdp.pair_state.numpy()[tp]
    t = _cpu()
    pattern = (abs(A) + abs(A.T)).tocsr()
    pattern = pattern + sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    pattern = (pattern + pattern.T).tocsr()
    width = np.bincount(bfs_levels(pattern))
    need = levels_memory(width, pattern.nnz, len(rows))
    return {
        "levels": len(width),
        "widest_level": int(width.max()),
        "levels_memory_gb": need / 1e9,
        "memory_limit_gb": LEARN_MEMORY_LIMIT / 1e9,
        "choice": "levels" if need <= LEARN_MEMORY_LIMIT else "columns",
        "column_solves": len(np.unique(cols)),
        "estimate_seconds": _cpu() - t,
    }


def _column_seconds(lu, n: int, k: int = 16) -> float:
    """CPU seconds of one sparse column solve with ``lu`` (mean of ``k``)."""
    rhs = np.zeros(n)
    t = _cpu()
    for j in range(k):
        rhs[:] = 0.0
        rhs[(j * n) // k] = 1.0
        lu.solve(rhs)
    return (_cpu() - t) / k


def _scale_call(kind: str, mdp, demo, reward, w, extra: dict):
    """The measured call of a scale row (a closure; facts about the result go into ``extra``)."""
    from salnet.api import PlannerInTheLoop
    from salnet.learning.planned import learn_planned
    from salnet.planning import make_planner

    if kind == "learn":

        def fn():
            m = learn(mdp, demo, l2=1e-2, check_separable=False)
            extra.update(iterations=m.result.iterations, stop_reason=m.result.stop_reason)

    elif kind in ("alg2_stationary", "map"):
        planner = make_planner("alpha_expansion" if kind == "alg2_stationary" else "map")

        def fn():
            extra.update(converged=bool(planner.plan_stationary(mdp, reward, w).converged))

    elif kind == "alg2_h2":
        planner = make_planner("alpha_expansion", discount=1.0)

        def fn():
            planner.plan(mdp, reward, w, 2)

    elif kind == "planned":

        def fn():
            m = learn_planned(mdp, demo, planner=PlannerInTheLoop())
            extra.update(
                rounds=m.planned["rounds"],
                added=m.planned["added"],
                stop_reason=m.planned["stop_reason"],
            )

    else:
        raise ValueError(f"kind: expected one of {SCALE_FAMILIES}, got {kind!r}")
    return fn


def _scale_child(kind: str, n: int, cap: float) -> dict:
    """One scale row, run in a fresh subprocess: build the problem, time the call (CPU seconds;
    the median of 3 when one call takes under 1 s), read this process's peak RSS, then time the
    LU floor (after the peak reading, so that the factor's memory is not counted)."""
    logging.disable(logging.WARNING)
    sys.path.insert(0, str(HERE))
    from bench_planning import LEARNED_LAMBDA, LEARNED_THETA2

    layout = gw.random_layout(n, n, np.random.default_rng(0))
    t = _cpu()
    mdp = gw.make_gridworld_mdp(layout, discount=0.95)
    t_mdp = _cpu() - t
    t = _cpu()
    expert = gw.expert_policy(layout)
    t_expert = _cpu() - t
    pairs = mdp.pair_index(torch.arange(mdp.num_states), torch.as_tensor(expert))
    out: dict = {
        "family": kind,
        "side": n,
        "states": mdp.num_states,
        "build_mdp_seconds": t_mdp,
        "expert_seconds": t_expert,
        "rss_after_build_gb": peak_rss_gb(),
    }
    reward = mdp.features @ torch.tensor([1.0, LEARNED_THETA2], dtype=torch.float64)
    w = torch.full((mdp.num_edges,), LEARNED_LAMBDA, dtype=torch.float64)
    demo = Demonstration.full(mdp, expert)
    extra: dict = {}
    fn = None
    if kind == "build":
        out["seconds"] = t_mdp + t_expert
    elif kind == "learn":
        est = learning_memory_estimate(mdp, pairs)
        out["estimate"] = est
        if est["choice"] == "columns":
            out["skipped"] = (
                f"levels_memory {est['levels_memory_gb']:.3g} GB > memory_limit "
                f"{est['memory_limit_gb']:.3g} GB: learn() would take the column fallback "
                f"({est['column_solves']} sparse solves, logged warning, no refusal); "
                f"method='levels' would exceed the {MEMORY_TARGET_GB:.0f} GB target"
                if est["levels_memory_gb"] > MEMORY_TARGET_GB
                else f"levels_memory {est['levels_memory_gb']:.3g} GB > memory_limit"
            )
        else:
            fn = _scale_call(kind, mdp, demo, reward, w, extra)
    else:
        fn = _scale_call(kind, mdp, demo, reward, w, extra)
    if fn is not None:
        times: list[float] = []
        while True:
            t = _cpu()
            fn()
            times.append(_cpu() - t)
            if times[0] >= 1.0 or len(times) == 3:
                break
        out.update(seconds=statistics.median(times), repeats=len(times), **extra)
    out["peak_rss_gb"] = peak_rss_gb()
    lu_s, lu = _lu_floor(mdp, pairs)
    out["lu_floor_seconds"] = lu_s
    out["lu_nnz"] = int(lu.L.nnz + lu.U.nnz)
    if kind == "learn" and "skipped" in out:
        per_col = _column_seconds(lu, mdp.num_states)
        out["estimate"]["seconds_per_column_solve"] = per_col
        out["estimate"]["columns_extrapolated_seconds"] = per_col * out["estimate"]["column_solves"]
        out["estimated_seconds"] = out["estimate"]["columns_extrapolated_seconds"]
    if "seconds" in out:
        out["lu_multiple"] = out["seconds"] / lu_s
    return out


def growth_exponent(rows: list[dict]) -> float | None:
    """Least-squares slope of log(seconds) on log(states) over the measured rows (>= 2)."""
    pts = [(r["states"], r["seconds"]) for r in rows if r.get("seconds", 0) > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def extrapolate(rows: list[dict], states: int) -> tuple[float, float] | None:
    """(seconds, exponent) predicted at ``states`` from the measured rows: the fitted growth
    exponent (``PRIOR_EXPONENT`` when only one row is measured) through the largest row."""
    done = [r for r in rows if r.get("seconds", 0) > 0]
    if not done:
        return None
    k = growth_exponent(done)
    k = PRIOR_EXPONENT if k is None else max(k, 1.0)
    last = max(done, key=lambda r: r["states"])
    return last["seconds"] * (states / last["states"]) ** k, k


def scale_subprocess(kind: str, n: int, cap: float, threads: int) -> dict:
    """Runs :func:`_scale_child` in a fresh interpreter; a child past its wall-clock limit
    (``cap`` for the call plus 10 minutes for building) is killed and reported as such."""
    env = dict(os.environ, **{v: str(threads) for v in _THREAD_VARS})
    limit = cap + 600.0
    t = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, __file__, "--scale-child", kind, str(n), str(cap)],
            capture_output=True,
            text=True,
            env=env,
            cwd=str(HERE.parent),
            timeout=limit,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {
            "family": kind,
            "side": n,
            "states": n * n,
            "skipped": f"killed after {limit:.0f} s wall (cap {cap:.0f} s for the call + 600 s)",
        }
    if proc.returncode != 0:
        return {
            "family": kind,
            "side": n,
            "states": n * n,
            "skipped": f"child failed (exit {proc.returncode}): {proc.stderr.strip()[-300:]}",
        }
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["wall_seconds_child"] = time.perf_counter() - t
    return row


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def scale_run(families, sides, max_states: int, cap: float, threads: int) -> dict:
    """All scale rows, family by family, smallest size first; a size whose extrapolated time
    exceeds ``cap`` (or above ``max_states``) is skipped with the reason, never dropped."""
    out: dict = {"cap_seconds": cap, "max_states": max_states, "families": {}}
    for fam in families:
        rows: list[dict] = []
        for n in sides:
            states = n * n
            if states > max_states:
                rows.append(
                    {"family": fam, "side": n, "states": states, "skipped": "above --max-states"}
                )
                continue
            # the learner's child checks its memory estimate first and skips itself
            pred = None if fam == "learn" else extrapolate(rows, states)
            if pred is not None and pred[0] > cap:
                rows.append(
                    {
                        "family": fam,
                        "side": n,
                        "states": states,
                        "estimated_seconds": pred[0],
                        "skipped": (
                            f"extrapolated {pred[0]:.3g} s (exponent {pred[1]:.2f} from the "
                            f"measured rows) > cap {cap:.0f} s"
                        ),
                    }
                )
                continue
            t0 = time.perf_counter()
            load = os.getloadavg()[0]
            row = scale_subprocess(fam, n, cap, threads)
            row["load_1min"] = load
            rows.append(row)
            print(
                f"[scale] {fam} {n}x{n}: "
                + (f"{row['seconds']:.3g} s" if "seconds" in row else row.get("skipped", "?"))
                + f" ({time.perf_counter() - t0:.0f} s wall, load {load:.1f})",
                file=sys.stderr,
                flush=True,
            )
        out["families"][fam] = {"rows": rows, "exponent": growth_exponent(rows)}
    return out


def _gb(v) -> str:
    return "" if v is None else f"{v:.2f}"


def _sec(v) -> str:
    if v is None:
        return ""
    if v >= 3600:
        return f"{v / 3600:.1f} h"
    return f"{v:.3g} s" if v >= 0.1 else f"{v * 1e3:.3g} ms"


def scale_pivot(sc: dict) -> list[str]:
    """The compact table (the README's): one line per family, one column per size, each cell
    ``seconds (x LU floor, peak RSS GB)`` or why the size was not run; the growth exponent."""
    sizes = sorted({r["states"] for res in sc["families"].values() for r in res["rows"]})
    lines = [
        "| what | " + " | ".join(f"{n:,} states" for n in sizes) + " | growth |",
        "|---|" + "---:|" * len(sizes) + "---:|",
    ]
    for fam, res in sc["families"].items():
        cells = {}
        for r in res["rows"]:
            if "seconds" in r:
                cells[r["states"]] = (
                    f"{_sec(r['seconds'])} ({r['lu_multiple']:.3g}x LU, {r['peak_rss_gb']:.2f} GB)"
                )
            elif "estimated_seconds" in r:
                cells[r["states"]] = f"not run: est. {_sec(r['estimated_seconds'])}"
            elif "killed" in r.get("skipped", ""):
                cells[r["states"]] = "killed at the cap"
            else:
                cells[r["states"]] = "not run"
        k = res["exponent"]
        lines.append(
            f"| {SCALE_TITLES[fam]} | "
            + " | ".join(cells.get(n, "") for n in sizes)
            + f" | {'' if k is None else f'S^{k:.2f}'} |"
        )
    floors = {}
    for res in sc["families"].values():
        for r in res["rows"]:
            if "lu_floor_seconds" in r:
                floors.setdefault(r["states"], []).append(r["lu_floor_seconds"])
    lines.append(
        "| LU floor (one `splu` of `I - gamma P_pi`; median over the rows' subprocesses) | "
        + " | ".join(_sec(statistics.median(floors[n])) if n in floors else "" for n in sizes)
        + " | |"
    )
    return lines


def scale_markdown(report: dict) -> str:
    sc = report["scale"]
    lines = [
        "# salnet at scale (issue 18 item 6; item 3's measured part)",
        "",
        (
            f"Machine: {machine_line(report['machine'])}; load average "
            f"{', '.join(f'{x:.1f}' for x in report['load_average'])} at the start."
        ),
        "",
        (
            f"Written by `{report['command']}` ({report['wall_seconds'] / 60:.0f} min). Random n x "
            "n Fig. 2 gridworlds (`gridworld.random_layout`, seed 0, gamma 0.95, the expert of "
            "`expert_policy`; planners on the weights `python train.py` learns). Every row is a "
            "fresh subprocess: CPU seconds of the call (median of 3 when under 1 s), its peak "
            "RSS (`VmHWM`, building the problem included, read before the LU floor), and the "
            "LU floor: one scipy `splu` of `I - gamma P_pi` (the expert's policy) in the same "
            "subprocess. Rows whose extrapolated time (log-log fit of the family's measured "
            f"rows) exceeds the per-row cap of {sc['cap_seconds']:.0f} s are skipped with the "
            "estimate; exponent = least-squares slope of log time on log states over the "
            "measured rows."
        ),
        "",
        *scale_pivot(sc),
        "",
        "Every row:",
        "",
        "| what | states | seconds | x LU floor | LU floor | peak RSS GB | load | notes |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for fam, res in sc["families"].items():
        for r in res["rows"]:
            if "seconds" in r:
                notes = ", ".join(
                    f"{k} {r[k]}"
                    for k in ("iterations", "stop_reason", "converged", "rounds", "added")
                    if k in r
                )
                if fam == "build":
                    notes = (
                        f"MDP {_sec(r['build_mdp_seconds'])}, expert {_sec(r['expert_seconds'])}"
                    )
                lines.append(
                    f"| {SCALE_TITLES[fam]} | {r['states']:,} | {_sec(r['seconds'])} | "
                    f"{r['lu_multiple']:.3g} | {_sec(r['lu_floor_seconds'])} | "
                    f"{_gb(r['peak_rss_gb'])} | {r.get('load_1min', 0):.1f} | {notes} |"
                )
            else:
                est = r.get("estimated_seconds")
                lines.append(
                    f"| {SCALE_TITLES[fam]} | {r['states']:,} | not run"
                    + (f" (est. {_sec(est)})" if est else "")
                    + f" | | {_sec(r.get('lu_floor_seconds'))} | {_gb(r.get('peak_rss_gb'))} | "
                    + (f"{r['load_1min']:.1f}" if "load_1min" in r else "")
                    + f" | skipped: {r['skipped']} |"
                )
        k = res["exponent"]
        lines.append(
            f"| {SCALE_TITLES[fam]}: growth exponent | | "
            + ("n/a" if k is None else f"S^{k:.2f}")
            + " | | | | | |"
        )
    lines += ["", "## The discounted learner's memory estimate (issue 18 item 3)", ""]
    for r in sc["families"].get("learn", {}).get("rows", []):
        est = r.get("estimate")
        if not est:
            continue
        line = (
            f"* {r['states']:,} states: {est['levels']} BFS levels, widest {est['widest_level']}; "
            f"`levels_memory` {est['levels_memory_gb']:.3g} GB against `memory_limit` "
            f"{est['memory_limit_gb']:.3g} GB: chooses **{est['choice']}**"
        )
        if est["choice"] == "columns":
            line += (
                f" (a logged warning naming the estimate, the limit and the "
                f"{est['column_solves']:,} columns; it does not refuse); the column solves "
                f"extrapolate to {_sec(est.get('columns_extrapolated_seconds'))} "
                f"({_sec(est.get('seconds_per_column_solve'))} per solve with the LU floor's "
                f"factor)"
            )
        line += f"; LU floor {_sec(r.get('lu_floor_seconds'))}."
        lines.append(line)
    return "\n".join(lines) + "\n"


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


def fair_table(rows: list[dict]) -> str:
    """The reviewed baselines' table: salnet, the old and the rewritten baseline, and the paired
    ratios (median and IQR of the per-round ratios)."""
    out = [
        (
            "| what | salnet | old baseline | fair baseline | fair / old | salnet / fair: median "
            "[IQR] | salnet / old | target | met | checks |"
        ),
        "|---|---:|---:|---:|---:|---:|---:|---|---|---|",
    ]
    for r in rows:
        target = r.get("target", "")
        met = ""
        if target.startswith("<="):
            met = "yes" if r["ratio"] <= float(target[2:]) else "no"
        checks = ", ".join(
            f"{k} {_fmt(v)}"
            for k, v in r.items()
            if k.startswith(("fair_", "salnet_vs", "exact", "mean_", "stderr_"))
            and k != "fair_over_old"
        )
        out.append(
            f"| {r['what']} | {_sec(r['seconds'])} | {_sec(r['old_baseline_seconds'])} | "
            f"{_sec(r['baseline_seconds'])} | {r['fair_over_old']:.2f}x | {r['ratio']:.2f}x "
            f"[{r['ratio_iqr'][0]:.2f}, {r['ratio_iqr'][1]:.2f}] | {r['old_ratio']:.2f}x | "
            f"{target} | {met} | {checks} |"
        )
    return "\n".join(out) + "\n"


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
            "at the start, "
            f"{', '.join(f'{x:.1f}' for x in report.get('load_average_end', ()))} at the end; "
            "CPU-time medians (the scale rows: CPU time of their subprocess), baselines in the "
            "same process."
        ),
        "",
        "| what | seconds | baseline | baseline s | ratio | target | notes |",
        "|---|---:|---|---:|---:|---|---|",
    ]
    skip = {"what", "seconds", "baseline", "baseline_seconds", "ratio", "target", "ratio_iqr"}
    for r in report["rows"]:
        notes = ", ".join(f"{k} {_fmt(v)}" for k, v in r.items() if k not in skip)
        lines.append(
            f"| {r['what']} | {_fmt(r['seconds'])} | {r.get('baseline', '')} | "
            f"{_fmt(r.get('baseline_seconds', ''))} | "
            f"{_fmt(r['ratio']) + 'x' if 'ratio' in r else ''} | {r.get('target', '')} | "
            f"{notes} |"
        )
    if "fair" in report:
        lines += ["", REVIEW.format(**report["review_micro"]), fair_table(report["fair"])]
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
    ap.add_argument(
        "--scale",
        action="store_true",
        help="only the scale table (issue 18 item 6): speed_scale.{json,md}; ~35-60 min",
    )
    ap.add_argument(
        "--max-states", type=int, default=10**6, help="--scale: largest grid (default 10^6)"
    )
    ap.add_argument(
        "--cap",
        type=float,
        default=600.0,
        help="--scale: per-row cap on the call's CPU seconds (default 600); a row whose "
        "extrapolated time exceeds it is skipped with the estimate, a child running past "
        "cap + 600 s wall is killed",
    )
    ap.add_argument(
        "--families",
        default=",".join(SCALE_FAMILIES),
        help=f"--scale: comma-separated subset of {','.join(SCALE_FAMILIES)}",
    )
    ap.add_argument("--scale-child", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument(
        "--scale-rerender",
        action="store_true",
        help="rewrite speed_scale.md from speed_scale.json (no measurement)",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    with threadpool_limits(args.threads):
        if args.scale_child:
            kind, n, cap = args.scale_child
            print(json.dumps(_scale_child(kind, int(n), float(cap))))
            return
        if args.scale_rerender:
            report = json.loads((RESULTS / "speed_scale.json").read_text())
            write_results("speed_scale", report, scale_markdown(report))
            return
        if args.scale:
            families = [f for f in args.families.split(",") if f]
            bad = [f for f in families if f not in SCALE_FAMILIES]
            if bad:
                ap.error(f"--families: unknown {bad}; expected a subset of {SCALE_FAMILIES}")
            t0 = time.perf_counter()
            report = {
                "command": "OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/speed.py --scale"
                + (f" --max-states {args.max_states}" if args.max_states != 10**6 else "")
                + (f" --cap {args.cap:g}" if args.cap != 600.0 else "")
                + (f" --families {args.families}" if families != list(SCALE_FAMILIES) else ""),
                "machine": machine_info(),
                "load_average": os.getloadavg(),
            }
            report["scale"] = scale_run(
                families, SCALE_SIDES, args.max_states, args.cap, args.threads
            )
            report["wall_seconds"] = time.perf_counter() - t0
            report["load_average_end"] = os.getloadavg()
            write_results("speed_scale", report, scale_markdown(report))
            print(scale_markdown(report))
            return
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
        report["review_micro"] = review_micro()
        report["fair"] = fair_baselines(repeats)
        report["rows"] += report["fair"]
        report["rows"] += learning_10x25(repeats)
        report["rows"] += likelihood_eval(repeats)
        report["rows"] += dense_vs_sparse(
            repeats, [(10, 25), (20, 20), (30, 30)] + ([] if args.quick else [(40, 40)])
        )
        report["rows"] += scale_rows(args.quick, args.threads)
        report["other"] = other_benchmarks(args.quick)
        report["rows"] += planning_rows(report["other"])
    report["load_average_end"] = os.getloadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "speed.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    (args.out / "speed.md").write_text(markdown(report))
    print(markdown(report))


if __name__ == "__main__":
    main()
