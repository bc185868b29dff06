"""Does the learned structure help? SAL with each planner and neighbourhood vs MaxEnt / MCE IRL.

Issue 9. For every environment a model is learned once on the noise-free training MDP, then
planned on test MDPs with test-time feature noise and scored by the **exact** expected return of
the plan (no Monte Carlo error; the only randomness is the noise draw, shared by every row:
paired differences over the same draws).

Environments:

* ``grid``: the paper's gridworld (Fig. 2 protocol of :mod:`salnet.experiments.gridworld`):
  training map ``train`` (gamma 0.95, mu0 = 1 per state, theta1 pinned to 1, l2 = 0.01), test
  maps ``test1`` / ``test2``, noise ``add_noise(p)`` (U[0, 0.2] on a fraction p of the free
  cells), start on free cells, plans of 50 steps with gamma = 1.
* toy_text through the Gymnasium bridge (:func:`salnet.envs.gym.from_gymnasium`, outcome
  features, gamma 0.95, the optimal expert demonstrated in full, the step weight pinned to 0):
  FrozenLake 4x4 and 8x8 (slippery), CliffWalking, Taxi; test-time noise: a spurious "bad"
  feature (the outcome kind with the lowest reward, terminal first on ties) of U[0, 0.2] on a
  fraction p of the safe states (:func:`safe_states`: those whose actions never lead to the bad
  outcome; where there are none -- Taxi, every state has an illegal pickup/dropoff -- those
  whose expert action does not), on every action of the state; plans over the environment's episode length (100 steps where the
  environment has no limit) with the MDP's gamma = 0.95 (with gamma = 1 and the step weight
  pinned to 0, every policy that reaches the goal within the horizon ties, and the tie-breaking
  reaches it at the last step: CliffWalking -100 for every method).

Rows (model x planner): SAL learned with the one-state set (``sal``), with the planned
neighbourhood (``sal_planned``: ``policy_set="one_state+planned"``), on noised copies
(``sal_noised``: 4 seeded copies of the training MDP under the test noise model at p = 0.25,
0.5, 0.75, 1.0, plus the clean MDP) and both; planned with Algorithm 2 (``a2``), Algorithm 2
with the per-step lambda (``a2_rescaled``), the MAP planner (``map``) and lambda = 0
(``greedy``); MaxEnt and MCE IRL planned greedily.

* ``grasp`` (``--envs grasp`` only, :mod:`grasp_structure`): a reduced Fig. 4 protocol (36 of
  the 108 test clouds by default), success rates with per-cloud paired differences.

Reported per (env, p, row): mean exact return over the draws, the paired difference to MaxEnt
and to SAL-greedy with its s.e. over the draws; per (env, model): lambda / ||theta||, training
consistency (share of demonstrated states where the model's plan on the training MDP plays the
expert's action, per planner), the model's own score (M1, under the learning objective) of
that training plan minus the expert's (> 0: the model prefers the plan), learning seconds; per
row: mean planning seconds.

    .venv/bin/python bench/structure_benefit.py            # ~13 min on one core
    .venv/bin/python bench/structure_benefit.py --quick    # ~0.5-1 min
    .venv/bin/python bench/structure_benefit.py --no-gym   # gridworld only
    .venv/bin/python bench/structure_benefit.py --timing-only   # 10x25 timing medians
    .venv/bin/python bench/structure_benefit.py --envs taxi     # rerun one env (~10 min), merged
    .venv/bin/python bench/structure_benefit.py --envs grasp    # the grasp part (~4 min), merged

``--envs a,b`` reruns only those environments and replaces their entries in the existing JSON
(re-read just before writing), then rewrites the Markdown and PNG from the merged JSON.

Writes bench/results/structure_benefit{,_quick}.{json,md,png}.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

import salnet
from salnet.api import learn_noised
from salnet.envs import gridworld as gw
from salnet.evaluation import exact_expected_return
from salnet.experiments.stats import paired_difference
from salnet.learning.planned import training_consistency
from salnet.planning import make_planner, model_score

logger = logging.getLogger("structure_benefit")

MODELS = ("sal", "sal_planned", "sal_noised", "sal_planned_noised", "maxent", "mce_irl")
ROWS = (  # (label, model, planner)
    ("SAL a2", "sal", "alpha_expansion"),
    ("SAL a2_rescaled", "sal", "alpha_expansion_rescaled"),
    ("SAL map", "sal", "map"),
    ("SAL greedy", "sal", "greedy"),
    ("SAL+planned a2", "sal_planned", "alpha_expansion"),
    ("SAL+planned map", "sal_planned", "map"),
    ("SAL+planned greedy", "sal_planned", "greedy"),
    ("SAL+noised a2", "sal_noised", "alpha_expansion"),
    ("SAL+noised map", "sal_noised", "map"),
    ("SAL+planned+noised map", "sal_planned_noised", "map"),
    ("MaxEnt", "maxent", "greedy"),
    ("MCE IRL", "mce_irl", "greedy"),
)
COPY_LEVELS = (0.25, 0.5, 0.75, 1.0)


@dataclass
class Env:
    """One benchmark environment: training MDP + demo, a noised test MDP factory, evaluation."""

    name: str
    train: salnet.StructuredMDP
    demo: salnet.Demonstration
    fixed: dict[int, float]
    horizon: int
    copy: Callable[[float, np.random.Generator], salnet.StructuredMDP]
    tests: list[tuple[str, Callable[[float, np.random.Generator], tuple]]]
    # each test: name, f(p, rng) -> (test MDP, true reward (P,))
    train_plan_mdp: salnet.StructuredMDP  # where training consistency is planned
    plan_discount: float | None = 1.0  # None: the MDP's own discount
    notes: dict = field(default_factory=dict)  # written to the JSON (e.g. the safe-state rule)


# ---------------------------------------------------------------------------- environments
def grid_env() -> Env:
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    expert = gw.expert_policy(layout)

    def test(name):
        lay = gw.load_shipped_map(name)

        def make(p, rng):
            tm = gw.make_gridworld_mdp(lay, phi2=gw.add_noise(lay, p, rng), start="free")
            return tm, gw.true_reward(lay, tm)

        return name, make

    return Env(
        name="grid",
        train=mdp,
        demo=salnet.Demonstration.full(mdp, expert),
        fixed={0: 1.0},
        horizon=50,
        copy=lambda p, rng: gw.make_gridworld_mdp(layout, phi2=gw.add_noise(layout, p, rng)),
        tests=[test("test1"), test("test2")],
        train_plan_mdp=gw.make_gridworld_mdp(layout, start="free"),
    )


def _bad_kind(task) -> int:
    w = np.asarray(task.true_weights)
    terminal = np.array(["terminal" in n for n in task.feature_names])
    return int(np.lexsort((~terminal, w))[0])


def safe_states(task, expert: np.ndarray) -> tuple[np.ndarray, str]:
    """Environment states eligible for the spurious bad feature, and the rule that chose them.

    ``"all_actions"``: states none of whose actions can lead to the bad outcome kind (FrozenLake,
    CliffWalking). Where that set is empty -- in Taxi every state has an illegal pickup/dropoff,
    the bad kind -- ``"expert_action"``: states whose optimal (expert) action's outcome is not
    bad, so the noise lands on states the expert crosses safely, as on the gridworld's free cells.
    """
    mdp, k = task.mdp, _bad_kind(task)
    feats = mdp.features.cpu().numpy()
    ps = mdp.pair_state.cpu().numpy()
    pa = mdp.pair_action.cpu().numpy()
    S = task.num_env_states
    risky = np.zeros(mdp.num_states, bool)
    np.logical_or.at(risky, ps, feats[:, k] > 0)
    safe = np.flatnonzero(~risky[:S])
    if len(safe):
        return safe, "all_actions"
    on_expert = pa == np.asarray(expert)[ps]
    bad_expert = np.zeros(mdp.num_states, bool)
    np.logical_or.at(bad_expert, ps[on_expert], feats[on_expert, k] > 0)
    return np.flatnonzero(~bad_expert[:S]), "expert_action"


def _noised_features(task, p: float, rng: np.random.Generator, safe: np.ndarray) -> np.ndarray:
    """(P, K) features with U[0, 0.2] added to the bad kind on a fraction p of ``safe``."""
    mdp, k = task.mdp, _bad_kind(task)
    feats = mdp.features.cpu().numpy().copy()
    ps = mdp.pair_state.cpu().numpy()
    n = round(p * len(safe))
    cells = rng.choice(safe, size=n, replace=False)
    noise = np.zeros(mdp.num_states)
    noise[cells] = rng.uniform(0.0, 0.2, size=n)
    feats[:, k] += noise[ps]
    return feats


def _with_features(mdp, feats):
    return salnet.StructuredMDP.from_pairs(
        mdp.pair_state,
        mdp.pair_action,
        _trans(mdp),
        feats,
        mdp.edges,
        mdp.initial,
        mdp.discount,
        mdp.edge_features,
        num_states=mdp.num_states,
        num_actions=mdp.num_actions,
        horizon=mdp.horizon,
        initial_scale=float(mdp.initial.sum()),
    )


def _trans(mdp):
    import scipy.sparse as sp

    return sp.csr_matrix(
        (mdp.trans_prob.numpy(), (mdp.trans_pair.numpy(), mdp.trans_next.numpy())),
        shape=(mdp.num_pairs, mdp.num_states),
    )


def gym_env(env_id: str, label: str, **kwargs) -> Env:
    import gymnasium as gym

    from salnet.envs.gym import from_gymnasium

    env = gym.make(env_id, **kwargs)
    # the bridge as these tables were measured (before issue 15: holes keep their 4 actions and
    # edges); bench/user_defaults.py measures the current defaults
    task = from_gymnasium(env, discount=0.95, reduce_equivalent=False)
    expert = salnet.solve(task.mdp, task.reward).policy
    H = int(task.episode_steps or 100)
    safe, rule = safe_states(task, expert.cpu().numpy())
    logger.info("%s: %d of %d states safe (%s)", label, len(safe), task.num_env_states, rule)

    def make(p, rng):
        return _with_features(task.mdp, _noised_features(task, p, rng, safe)), task.reward

    return Env(
        name=label,
        train=task.mdp,
        demo=salnet.Demonstration.full(task.mdp, expert),
        fixed={0: 0.0},
        horizon=H,
        copy=lambda p, rng: _with_features(task.mdp, _noised_features(task, p, rng, safe)),
        tests=[(label, make)],
        train_plan_mdp=task.mdp,
        plan_discount=None,
        notes={"safe_rule": rule, "safe_states": len(safe), "env_states": int(task.num_env_states)},
    )


GYM = (
    ("FrozenLake-v1", "frozenlake4", {"is_slippery": True}),
    ("FrozenLake-v1", "frozenlake8", {"is_slippery": True, "map_name": "8x8"}),
    ("CliffWalking-v0", "cliffwalking", {}),
    ("Taxi-v3", "taxi", {}),
)


# ---------------------------------------------------------------------------- learning
def learn_models(env: Env, l2: float) -> tuple[dict, dict]:
    models, info = {}, {}
    # learned under the MDP's own mu0 (the environment's start on toy_text; 1 per state on the
    # grid), the protocol these tables were measured with before issue 15 changed learn()'s
    # default; what the new defaults give is bench/user_defaults.py
    common = {
        "l2": l2,
        "fixed_reward": env.fixed,
        "check_separable": False,
        "learning_start": "env",
    }

    def copy(rng):
        k = int(rng.integers(len(COPY_LEVELS)))
        return env.copy(COPY_LEVELS[k], rng)

    jobs = {
        "sal": lambda: salnet.learn(env.train, env.demo, method="sal", **common),
        "sal_planned": lambda: salnet.learn(
            env.train, env.demo, method="sal", policy_set="one_state+planned", **common
        ),
        "sal_noised": lambda: learn_noised(
            env.train, env.demo, copy, copies=4, method="sal", **common
        ),
        "sal_planned_noised": lambda: learn_noised(
            env.train,
            env.demo,
            copy,
            copies=4,
            method="sal",
            policy_set="one_state+planned",
            **common,
        ),
        "maxent": lambda: salnet.learn(env.train, env.demo, method="maxent", **common),
        "mce_irl": lambda: salnet.learn(
            env.train, env.demo, method="mce_irl", l2=l2, fixed_reward=env.fixed
        ),
    }
    for name, job in jobs.items():
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = job()
        secs = time.perf_counter() - t
        theta = m.theta.cpu().numpy()
        lam = m.lam.cpu().numpy() if m.edge is not None else np.zeros(0)
        info[name] = {
            "learn_seconds": secs,
            "theta": theta.tolist(),
            "lambda": lam.tolist(),
            "lambda_over_theta": float(lam[0] / np.linalg.norm(theta)) if len(lam) else 0.0,
            "planned": {k: v for k, v in getattr(m, "planned", {}).items() if k != "policies"},
            "noised": getattr(m, "noised", None),
        }
        models[name] = m
        logger.info(
            "%s %s: %.2f s, theta %s lambda %s",
            env.name,
            name,
            secs,
            np.round(theta, 3),
            np.round(lam, 3),
        )
    return models, info


def plan(model, mdp, planner: str, horizon: int, discount: float | None):
    with torch.no_grad():
        r = model.reward_of(mdp).detach()
        w = model.edge_weights_of(mdp).detach().clamp(min=0.0)
    pl = make_planner(planner, discount=discount)
    return pl.plan(mdp, r, w, horizon)


# ---------------------------------------------------------------------------- evaluation
def evaluate(env: Env, models: dict, levels, draws: int, seed: int) -> tuple[dict, dict]:
    returns: dict = {}  # (test, p, row) -> list over draws
    plan_secs: dict = {}
    for ti, (tname, make) in enumerate(env.tests):
        for p in levels:
            for d in range(draws):
                rng = np.random.default_rng([seed, ti, round(p * 1e6), d])
                mdp, r_true = make(p, rng)
                for label, mname, planner in ROWS:
                    t = time.perf_counter()
                    res = plan(models[mname], mdp, planner, env.horizon, env.plan_discount)
                    plan_secs.setdefault(label, []).append(time.perf_counter() - t)
                    ret = exact_expected_return(mdp, res.policy, r_true)
                    returns.setdefault((tname, p, label), []).append(ret)
            logger.info("%s %s p=%.2f done", env.name, tname, p)
    consistency, gap = {}, {}
    tm = env.train_plan_mdp
    for label, mname, planner in ROWS:
        res = plan(models[mname], tm, planner, env.horizon, env.plan_discount)
        consistency[label] = training_consistency(res.policy, env.demo)
        # the model's own score (M1) under the learning objective (the training MDP, its mu0 and
        # discount: the likelihood's score) of the plan's first decision minus the expert's
        # (> 0: the model prefers the plan)
        with torch.no_grad():
            r = models[mname].reward_of(env.train).detach()
            w = models[mname].edge_weights_of(env.train).detach().clamp(min=0.0)
        gap[label] = model_score(env.train, res.policy[0], r, w) - model_score(
            env.train, env.demo.policy, r, w
        )
    return returns, {
        "plan_seconds": {k: float(np.mean(v)) for k, v in plan_secs.items()},
        "consistency": consistency,
        "score_gap": gap,
    }


def summarise(returns: dict, levels) -> list[dict]:
    rows = []
    for (test, p, label), vals in returns.items():
        me = paired_difference(vals, returns[(test, p, "MaxEnt")])
        gr = paired_difference(vals, returns[(test, p, "SAL greedy")])
        rows.append(
            {
                "test": test,
                "noise": p,
                "row": label,
                "mean": float(np.mean(vals)),
                "vs_maxent": me[0],
                "vs_maxent_se": me[1],
                "vs_greedy": gr[0],
                "vs_greedy_se": gr[1],
            }
        )
    return rows


def goal_check(rows: list[dict], high: float) -> dict:
    """Per row: worst (diff + 2 se) vs SAL greedy over all cells, and the mean high-noise diff."""
    out = {}
    for label, _, _ in ROWS:
        mine = [r for r in rows if r["row"] == label]
        worst = min(
            r["vs_greedy"] + 2 * (r["vs_greedy_se"] if math.isfinite(r["vs_greedy_se"]) else 0.0)
            for r in mine
        )
        hi = [r for r in mine if r["noise"] >= high]
        hd = float(np.mean([r["vs_greedy"] for r in hi])) if hi else float("nan")
        hse = (
            float(math.sqrt(sum(r["vs_greedy_se"] ** 2 for r in hi)) / len(hi))
            if hi and all(math.isfinite(r["vs_greedy_se"]) for r in hi)
            else float("nan")
        )
        out[label] = {
            "never_below_2se": bool(worst >= -1e-12),
            "worst_diff_plus_2se": worst,
            "high_noise_vs_greedy": hd,
            "high_noise_vs_greedy_se": hse,
        }
    return out


# ---------------------------------------------------------------------------- outputs
def _fmt(m, se) -> str:
    return f"{m:+.3f} ± {se:.3f}" if math.isfinite(se) else f"{m:+.3f}"


def write_markdown(path: Path, results: dict, args, command: str) -> None:
    L = [
        f"# Does the learned structure help? (`{command}`)",
        "",
        (
            f"Machine: {platform.machine()}, Python {platform.python_version()}, torch "
            f"{torch.__version__}, {results['seconds']:.0f} s. Exact expected returns; paired "
            f"differences over {args.draws} noise draws per (test, p) (± s.e. over the draws)."
        ),
        "",
    ]
    for env_name, res in results["envs"].items():
        L += [f"## {env_name}", ""]
        rerun = results.get("commands", {}).get(env_name)
        if rerun:
            L += [f"Rerun alone: `{rerun}` ({res.get('seconds', float('nan')):.0f} s).", ""]
        notes = res.get("notes") or {}
        if notes.get("safe_rule"):
            rule = (
                "no action can reach the bad outcome"
                if notes["safe_rule"] == "all_actions"
                else "the expert's action does not reach the bad outcome"
            )
            L += [
                (
                    f"Test noise on {notes['safe_states']} of {notes['env_states']} states "
                    f"(safe: {rule})."
                ),
                "",
            ]
        if res.get("kind") == "grasp":
            from grasp_structure import grasp_markdown

            L += [*grasp_markdown(res), ""]
            continue
        L += [
            (
                "| model | learn s | lambda/‖theta‖ | theta | planned rounds/added/stop, MAP plan - expert score | "
                "noised collapsed (range ratio) |"
            ),
            "|---|---:|---:|---|---|---|",
        ]
        for m, inf in res["models"].items():
            pl = inf["planned"]
            pls = (
                f"{pl['rounds']}/{pl['added']}/{pl['stop_reason']}, {pl['plan_minus_expert']:+.3g}"
                if pl
                else ""
            )
            nz = inf["noised"]
            nzs = f"{nz['collapsed']} ({nz['range_ratio']:.3f})" if nz else ""
            L.append(
                f"| {m} | {inf['learn_seconds']:.2f} | {inf['lambda_over_theta']:.4f} | "
                f"{np.round(inf['theta'], 3).tolist()} | {pls} | {nzs} |"
            )
        L += [
            "",
            (
                "| row | plan s | training consistency | F(plan) - F(expert), learning objective | "
                "never below SAL greedy by > 2 s.e. | "
                f"vs SAL greedy, p >= {res['high']} |"
            ),
            "|---|---:|---:|---:|---|---:|",
        ]
        for label, _, _ in ROWS:
            g = res["goal"][label]
            L.append(
                f"| {label} | {res['extra']['plan_seconds'][label]:.3f} | "
                f"{res['extra']['consistency'][label]:.3f} | "
                f"{res['extra']['score_gap'][label]:+.4g} | {g['never_below_2se']} | "
                f"{_fmt(g['high_noise_vs_greedy'], g['high_noise_vs_greedy_se'])} |"
            )
        tests = sorted({r["test"] for r in res["rows"]})
        levels = sorted({r["noise"] for r in res["rows"]})
        for test in tests:
            L += [
                "",
                f"**{test}**: mean return; paired difference to MaxEnt / to SAL greedy",
                "",
                "| row | " + " | ".join(f"p = {p:g}" for p in levels) + " |",
                "|---|" + "---:|" * len(levels),
            ]
            for label, _, _ in ROWS:
                cells = []
                for p in levels:
                    r = next(
                        x
                        for x in res["rows"]
                        if x["test"] == test and x["noise"] == p and x["row"] == label
                    )
                    cells.append(
                        f"{r['mean']:.3f}<br>{_fmt(r['vs_maxent'], r['vs_maxent_se'])}"
                        f"<br>{_fmt(r['vs_greedy'], r['vs_greedy_se'])}"
                    )
                L.append(f"| {label} | " + " | ".join(cells) + " |")
        L.append("")
    path.write_text("\n".join(L) + "\n")


def write_figure(path: Path, results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        (e, t)
        for e, res in results["envs"].items()
        if res.get("kind") != "grasp"
        for t in sorted({r["test"] for r in res["rows"]})
    ]
    show = ("SAL a2", "SAL map", "SAL greedy", "SAL+planned map", "MaxEnt", "MCE IRL")
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.2), squeeze=False)
    for ax, (e, t) in zip(axes[0], panels):
        rows = [r for r in results["envs"][e]["rows"] if r["test"] == t]
        for label in show:
            pts = sorted((r["noise"], r["mean"]) for r in rows if r["row"] == label)
            ax.plot([x for x, _ in pts], [y for _, y in pts], marker="o", ms=3, label=label)
        ax.set_title(f"{e}: {t}" if e != t else e, fontsize=9)
        ax.set_xlabel("noise p")
    axes[0][0].set_ylabel("exact expected return")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def timing(repeats: int = 7) -> dict:
    """Medians on the 10x25 grid, each against its baseline in the same process."""
    env = grid_env()
    common = {"l2": 1e-2, "fixed_reward": env.fixed, "check_separable": False}
    mdp, r_true = env.tests[0][1](0.5, np.random.default_rng(0))
    del r_true
    sal = salnet.learn(env.train, env.demo, method="sal", **common)

    def med(f) -> float:
        out = []
        for _ in range(repeats):
            t = time.perf_counter()
            f()
            out.append(time.perf_counter() - t)
        return float(np.median(out))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        learn_one = med(lambda: salnet.learn(env.train, env.demo, method="sal", **common))
        learn_planned = med(
            lambda: salnet.learn(
                env.train, env.demo, method="sal", policy_set="one_state+planned", **common
            )
        )
    plan_a2 = med(lambda: plan(sal, mdp, "alpha_expansion", 50, 1.0))
    plan_map = med(lambda: plan(sal, mdp, "map", 50, 1.0))
    return {
        "repeats": repeats,
        "learn_one_state_s": learn_one,
        "learn_planned_s": learn_planned,
        "learn_ratio": learn_planned / learn_one,
        "plan_alpha_expansion_s": plan_a2,
        "plan_map_s": plan_map,
        "plan_ratio": plan_map / plan_a2,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="3 noise levels, 4 draws, 4x4 FrozenLake and CliffWalking only",
    )
    ap.add_argument("--no-gym", action="store_true", help="gridworld only")
    ap.add_argument(
        "--envs",
        default=None,
        help="comma-separated environments to (re)run, e.g. "
        "taxi or grasp; their rows replace those in the existing JSON, every other "
        "environment's rows are kept",
    )
    ap.add_argument(
        "--grasp-objects",
        type=int,
        default=9,
        help="grasp: test objects per family (the Fig. 4 protocol: 9)",
    )
    ap.add_argument(
        "--grasp-views",
        type=int,
        default=1,
        help="grasp: views per test object (the Fig. 4 protocol: 3)",
    )
    ap.add_argument("--draws", type=int, default=None)
    ap.add_argument("--l2", type=float, default=1e-2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--timing-only",
        action="store_true",
        help="only the 10x25 timing medians (bench/results/structure_benefit_timing.{json,md})",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("salnet").setLevel(logging.ERROR)
    torch.set_num_threads(1)
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    if args.timing_only:
        t = timing()
        (out / "structure_benefit_timing.json").write_text(json.dumps(t, indent=1))
        (out / "structure_benefit_timing.md").write_text(
            f"10x25 gridworld, medians of {t['repeats']} (`python bench/structure_benefit.py "
            "--timing-only`, one thread)\n\n| what | median s | ratio |\n|---|---:|---:|\n"
            f"| learn SAL, one-state set (baseline) | {t['learn_one_state_s']:.3f} | 1 |\n"
            f"| learn SAL, one-state + planned | {t['learn_planned_s']:.3f} | "
            f"{t['learn_ratio']:.1f} |\n"
            f"| plan H = 50, Algorithm 2 (baseline) | {t['plan_alpha_expansion_s']:.3f} | 1 |\n"
            f"| plan H = 50, MAP (3 starts) | {t['plan_map_s']:.3f} | {t['plan_ratio']:.1f} |\n"
        )
        logger.info("timing: %s", t)
        return
    args.draws = args.draws or (4 if args.quick else 10)
    grid_levels = [0.0, 0.5, 1.0] if args.quick else [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    gym_levels = [0.0, 0.5, 1.0]
    begin = time.perf_counter()
    factories: dict[str, tuple[Callable[[], Env], list[float], float]] = {
        "grid": (grid_env, grid_levels, 0.6)
    }
    for env_id, label, kw in GYM:
        factories[label] = (
            (lambda e=env_id, lab=label, k=kw: gym_env(e, lab, **k)),
            gym_levels,
            1.0,
        )
    if args.envs:
        chosen = [e.strip() for e in args.envs.split(",") if e.strip()]
        unknown = sorted(set(chosen) - set(factories) - {"grasp"})
        if unknown:
            raise ValueError(
                f"--envs: unknown environment(s) {unknown}; expected a comma-separated "
                f"subset of {sorted([*factories, 'grasp'])}"
            )
    else:
        chosen = ["grid"]
        if not args.no_gym:
            chosen += ["frozenlake4", "cliffwalking"] if args.quick else [g[1] for g in GYM]
    if any(c != "grid" and c != "grasp" for c in chosen):
        try:
            import gymnasium  # noqa: F401
        except ImportError:
            logger.warning("gymnasium not installed: toy_text environments skipped")
            chosen = [c for c in chosen if c in ("grid", "grasp")]
    stem = "structure_benefit_quick" if args.quick else "structure_benefit"
    command = " ".join(["python", "bench/structure_benefit.py", *(argv or sys.argv[1:])])
    results = {"command": command, "envs": {}}
    if args.envs and (out / f"{stem}.json").exists():
        # rerun only the chosen environments; every other environment's rows are kept as written
        results = json.loads((out / f"{stem}.json").read_text())
        results.setdefault("commands", {})
    for name in chosen:
        t0 = time.perf_counter()
        if name == "grasp":
            from grasp_structure import run_grasp  # bench/grasp_structure.py

            results["envs"]["grasp"] = run_grasp(args)
        else:
            factory, levels, high = factories[name]
            env = factory()
            models, info = learn_models(env, args.l2)
            returns, extra = evaluate(env, models, levels, args.draws, args.seed)
            rows = summarise(returns, levels)
            results["envs"][name] = {
                "models": info,
                "rows": rows,
                "extra": extra,
                "high": high,
                "goal": goal_check(rows, high),
                "notes": env.notes,
            }
        results["envs"][name]["seconds"] = time.perf_counter() - t0
        if args.envs:
            results.setdefault("commands", {})[name] = command
    if not args.envs:
        results["seconds"] = time.perf_counter() - begin
    elif (out / f"{stem}.json").exists():  # merge into what is on disk now (another run may have
        merged = json.loads((out / f"{stem}.json").read_text())  # written since this one began)
        merged["envs"].update({n: results["envs"][n] for n in chosen})
        merged.setdefault("commands", {}).update({n: command for n in chosen})
        results = merged
    (out / f"{stem}.json").write_text(json.dumps(results, indent=1, default=float))
    write_markdown(out / f"{stem}.md", results, args, results["command"])
    write_figure(out / f"{stem}.png", results)
    logger.info("wrote %s.{json,md,png} in %.0f s", out / stem, time.perf_counter() - begin)


if __name__ == "__main__":
    main()
