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
  fraction p of the safe states (:func:`~salnet.experiments.studies.common.safe_states`: those
  whose actions never lead to the bad outcome; where there are none -- Taxi, every state has an
  illegal pickup/dropoff -- those whose expert action does not), on every action of the state;
  plans over the environment's episode length (100 steps where the environment has no limit)
  with the MDP's gamma = 0.95 (with gamma = 1 and the step weight
  pinned to 0, every policy that reaches the goal within the horizon ties, and the tie-breaking
  reaches it at the last step: CliffWalking -100 for every method).

Rows (model x planner): SAL learned with the one-state set (``sal``), with the planned
neighbourhood (``sal_planned``: ``policy_set="one_state+planned"``), on noised copies
(``sal_noised``: 4 seeded copies of the training MDP under the test noise model at p = 0.25,
0.5, 0.75, 1.0, plus the clean MDP) and both; planned with Algorithm 2 (``a2``), Algorithm 2
with the per-step lambda (``a2_rescaled``), the MAP planner (``map``) and lambda = 0
(``greedy``); MaxEnt and MCE IRL planned greedily; and ``SAL robust``, ``MaxEnt robust``,
``MCE IRL robust``: :class:`salnet.planning.RobustPlanner` (issue 20, its defaults: Algorithm 2
as the base, coordinate search over {0, 0.1, 0.3, 1} x {1, 0.5, 0.3, 0.15}) fitted on noised
copies of the training MDP drawn with the env's own test noise (:class:`StudyNoise`, levels
{0.4, 0.6, 0.8, 1.0}, 5 copies each, 2 with ``--quick``), the temperature on the noised
feature, each paired against the same learner's greedy row (``vs own greedy``).

* ``grasp`` (``--envs grasp`` only, :mod:`~salnet.experiments.studies.grasp_structure`): a
  reduced Fig. 4 protocol (36 of the 108 test clouds by default), success rates with per-cloud
  paired differences.

Reported per (env, p, row): mean exact return over the draws, the paired difference to MaxEnt
and to SAL-greedy with its s.e. over the draws; per (env, model): lambda / ||theta||, training
consistency (share of demonstrated states where the model's plan on the training MDP plays the
expert's action, per planner), the model's own score (M1, under the learning objective) of
that training plan minus the expert's (> 0: the model prefers the plan), learning seconds; per
row: mean planning seconds.

    .venv/bin/python -m salnet.experiments.studies.structure_benefit            # ~13 min, 1 core
    .venv/bin/python -m salnet.experiments.studies.structure_benefit --quick    # ~0.5-1 min
    .venv/bin/python -m salnet.experiments.studies.structure_benefit --no-gym   # gridworld only
    .venv/bin/python -m salnet.experiments.studies.structure_benefit --timing-only  # 10x25 medians
    .venv/bin/python -m salnet.experiments.studies.structure_benefit --envs taxi   # one env, merged
    .venv/bin/python -m salnet.experiments.studies.structure_benefit --envs grasp  # grasp, merged

``--envs a,b`` reruns only those environments and replaces their entries in the existing JSON
(re-read just before writing), then rewrites the Markdown and PNG from the merged JSON.

Writes ``structure_benefit{,_quick}.{json,md,png}`` into ``--out`` (default ``bench/results/``).
Paper: Boularias, Kroemer & Peters (2012), sections 3.4 (Algorithm 2) and 4.1 (Fig. 2 protocol).
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import math
import platform
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import salnet
from salnet.api import learn_noised
from salnet.envs import gridworld as gw
from salnet.envs.noise import GridworldNoise
from salnet.evaluation import exact_expected_return
from salnet.experiments.stats import paired_difference
from salnet.experiments.studies.common import (
    STRUCTURE_ROWS,
    bad_kind,
    check_nonnegative_int,
    command_line,
    default_results_dir,
    noised_features,
    safe_states,
    with_features,
)
from salnet.learning.planned import training_consistency
from salnet.planning import (
    RobustPlanner,
    make_planner,
    model_score,
    plan_with_model,
    planner_inputs,
)

logger = logging.getLogger(__name__)

__all__ = [
    "COPY_LEVELS",
    "GYM",
    "MODELS",
    "ROWS",
    "Env",
    "StructureBenefitOptions",
    "evaluate",
    "goal_check",
    "grid_env",
    "gym_env",
    "learn_models",
    "main",
    "plan",
    "run",
    "summarise",
    "timing",
    "write",
    "write_markdown",
    "write_timing",
]

MODELS = ("sal", "sal_planned", "sal_noised", "sal_planned_noised", "maxent", "mce_irl")
#: planner=robust rows: (label, model, the same learner's greedy row)
ROBUST_ROWS: tuple[tuple[str, str, str], ...] = (
    ("SAL robust", "sal", "SAL greedy"),
    ("MaxEnt robust", "maxent", "MaxEnt"),
    ("MCE IRL robust", "mce_irl", "MCE IRL"),
)
ROWS = STRUCTURE_ROWS + tuple(
    (lab, m, "robust") for lab, m, _ in ROBUST_ROWS
)  # (label, model, planner)
#: the noise levels planner=robust validates on
ROBUST_LEVELS = (0.4, 0.6, 0.8, 1.0)
COPY_LEVELS = (0.25, 0.5, 0.75, 1.0)
# a test MDP and its true reward (P,) at noise level p
TestMaker = Callable[[float, np.random.Generator], tuple[salnet.StructuredMDP, torch.Tensor]]
# (test, p, row) -> exact return per noise draw
CellReturns = dict[tuple[str, float, str], list[float]]


@dataclass
class Env:
    """One benchmark environment: training MDP + demo, a noised test MDP factory, evaluation."""

    name: str
    train: salnet.StructuredMDP
    demo: salnet.Demonstration
    fixed: dict[int, float]
    horizon: int
    copy: Callable[[float, np.random.Generator], salnet.StructuredMDP]
    tests: list[tuple[str, TestMaker]]
    # each test: name, f(p, rng) -> (test MDP, true reward (P,))
    train_plan_mdp: salnet.StructuredMDP  # where training consistency is planned
    plan_discount: float | None = 1.0  # None: the MDP's own discount
    noise_feature: int = 1  # the reward feature the test noise changes
    # written to the JSON (e.g. the safe-state rule)
    notes: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------- environments
def grid_env() -> Env:
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    expert = gw.expert_policy(layout)

    def test(name: str) -> tuple[str, TestMaker]:
        lay = gw.load_shipped_map(name)

        def make(p: float, rng: np.random.Generator) -> tuple[salnet.StructuredMDP, torch.Tensor]:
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


def gym_env(env_id: str, label: str, **kwargs: Any) -> Env:
    """A toy_text environment through the Gymnasium bridge, with the safe-state test noise."""
    import gymnasium as gym

    from salnet.envs.gym import from_gymnasium

    env = gym.make(env_id, **kwargs)
    # the bridge as these tables were measured (before issue 15: holes keep their 4 actions and
    # edges); salnet.experiments.studies.user_defaults measures the current defaults
    task = from_gymnasium(env, discount=0.95, reduce_equivalent=False)
    expert: Any = salnet.solve(task.mdp, task.reward).policy
    H = int(task.episode_steps or 100)
    safe, rule = safe_states(task, expert.cpu().numpy())
    logger.info("%s: %d of %d states safe (%s)", label, len(safe), task.num_env_states, rule)

    def make(p: float, rng: np.random.Generator) -> tuple[salnet.StructuredMDP, torch.Tensor]:
        return with_features(task.mdp, noised_features(task, p, rng, safe)), task.reward

    return Env(
        name=label,
        train=task.mdp,
        demo=salnet.Demonstration.full(task.mdp, expert),
        fixed={0: 0.0},
        horizon=H,
        copy=lambda p, rng: with_features(task.mdp, noised_features(task, p, rng, safe)),
        tests=[(label, make)],
        train_plan_mdp=task.mdp,
        plan_discount=None,
        noise_feature=bad_kind(task),
        notes={"safe_rule": rule, "safe_states": len(safe), "env_states": int(task.num_env_states)},
    )


GYM: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("FrozenLake-v1", "frozenlake4", {"is_slippery": True}),
    ("FrozenLake-v1", "frozenlake8", {"is_slippery": True, "map_name": "8x8"}),
    ("CliffWalking-v0", "cliffwalking", {}),
    ("Taxi-v3", "taxi", {}),
)


@dataclass
class StudyNoise:
    """The env's own test noise (``env.copy``) as a noise model of :mod:`salnet.envs.noise`:
    what ``planner=robust`` validates on (``apply`` draws a noised copy of the training MDP)."""

    env: Env
    levels: tuple[float, ...] = ROBUST_LEVELS
    kind = "structure_benefit"

    @property
    def features(self) -> tuple[int, ...]:
        return (self.env.noise_feature,)

    def apply(
        self, mdp: salnet.StructuredMDP, level: float, rng: np.random.Generator
    ) -> salnet.StructuredMDP:
        del mdp  # env.copy noises the training MDP
        return self.env.copy(level, rng)

    def estimate_level(
        self, mdp: salnet.StructuredMDP, reference: salnet.StructuredMDP
    ) -> float | None:
        """The noised fraction of the env's noise pool (``planner=robust``'s ``adaptive``): the
        gridworld's :class:`~salnet.envs.noise.GridworldNoise` estimate, or for toy_text the
        states whose noised feature takes a value the training task never takes, over the safe
        states the noise is drawn from
        (:func:`~salnet.experiments.studies.common.noised_features`)."""
        if self.env.name == "grid":
            return GridworldNoise(levels=self.levels).estimate_level(mdp, reference)
        k = self.env.noise_feature
        ref = np.unique(reference.features[:, k].cpu().numpy())
        off_pair = ~np.isin(mdp.features[:, k].cpu().numpy(), ref)
        off = np.zeros(mdp.num_states, dtype=bool)
        np.logical_or.at(off, mdp.pair_state.cpu().numpy(), off_pair)
        pool = int(self.env.notes.get("safe_states", 0))
        return float(off.sum() / pool) if pool else 0.0

    def settings(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "env": self.env.name,
            "feature": self.env.noise_feature,
            "levels": list(self.levels),
        }


def fit_robust(
    env: Env, models: dict[str, salnet.LearnedModel], *, seed: int, draws: int
) -> dict[str, RobustPlanner]:
    """``planner=robust`` fitted per model of :data:`ROBUST_ROWS` on the env's noise."""
    out = {}
    for label, mname, _ in ROBUST_ROWS:
        rp = RobustPlanner(draws=draws, temperature_features="noise", discount=env.plan_discount)
        t = time.process_time()
        out[mname] = rp.fit(
            models[mname], env.train, StudyNoise(env), seed=seed, horizon=env.horizon
        )
        logger.info(
            "%s %s: choice %s (%.1f CPU s)",
            env.name,
            label,
            out[mname].record()["choice"],
            time.process_time() - t,
        )
    return out


# ---------------------------------------------------------------------------- learning
def learn_models(
    env: Env, l2: float
) -> tuple[dict[str, salnet.LearnedModel], dict[str, dict[str, Any]]]:
    models: dict[str, salnet.LearnedModel] = {}
    info: dict[str, dict[str, Any]] = {}
    # learned under the MDP's own mu0 (the environment's start on toy_text; 1 per state on the
    # grid), the protocol these tables were measured with before issue 15 changed learn()'s
    # default; what the new defaults give is studies.user_defaults
    common: dict[str, Any] = {
        "l2": l2,
        "fixed_reward": env.fixed,
        "check_separable": False,
        "learning_start": "env",
    }

    def copy(rng: np.random.Generator) -> salnet.StructuredMDP:
        k = int(rng.integers(len(COPY_LEVELS)))
        return env.copy(COPY_LEVELS[k], rng)

    jobs: dict[str, Callable[[], salnet.LearnedModel]] = {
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


def plan(
    model: Any,
    mdp: salnet.StructuredMDP,
    planner: str,
    horizon: int,
    discount: float | None,
    robust: RobustPlanner | None = None,
) -> Any:
    """``planner`` on ``mdp`` with the model's reward and edge weights (clipped at 0: the one
    rule of :func:`salnet.planning.planner_inputs`); ``robust``: the fitted planner of the
    ``robust`` rows."""
    if planner == "robust":
        assert robust is not None
        return plan_with_model(model, mdp, robust, horizon=horizon)
    r, w, _ = planner_inputs(model, mdp)
    pl = make_planner(planner, discount=discount)
    return pl.plan(mdp, r, w, horizon)


# ---------------------------------------------------------------------------- evaluation
def evaluate(
    env: Env,
    models: dict[str, salnet.LearnedModel],
    levels: Sequence[float],
    draws: int,
    seed: int,
    robust_draws: int = 5,
) -> tuple[CellReturns, dict[str, Any]]:
    """Every row on the same noise draws; training consistency and score gaps."""
    fits = fit_robust(env, models, seed=seed, draws=robust_draws)
    returns: CellReturns = {}
    plan_secs: dict[str, list[float]] = {}
    for ti, (tname, make) in enumerate(env.tests):
        for p in levels:
            for d in range(draws):
                rng = np.random.default_rng([seed, ti, round(p * 1e6), d])
                mdp, r_true = make(p, rng)
                for label, mname, planner in ROWS:
                    t = time.perf_counter()
                    res = plan(
                        models[mname], mdp, planner, env.horizon, env.plan_discount, fits.get(mname)
                    )
                    plan_secs.setdefault(label, []).append(time.perf_counter() - t)
                    ret = exact_expected_return(mdp, res.policy, r_true)
                    returns.setdefault((tname, p, label), []).append(ret)
            logger.info("%s %s p=%.2f done", env.name, tname, p)
    consistency, gap = {}, {}
    tm = env.train_plan_mdp
    for label, mname, planner in ROWS:
        res = plan(models[mname], tm, planner, env.horizon, env.plan_discount, fits.get(mname))
        consistency[label] = training_consistency(res.policy, env.demo)
        # the model's own score (M1) under the learning objective (the training MDP, its mu0 and
        # discount: the likelihood's score) of the plan's first decision minus the expert's
        # (> 0: the model prefers the plan)
        r, w, _ = planner_inputs(models[mname], env.train)
        gap[label] = model_score(env.train, res.policy[0], r, w) - model_score(
            env.train, env.demo.policy, r, w
        )
    return returns, {
        "robust": {m: rp.record() for m, rp in fits.items()},
        "plan_seconds": {k: float(np.mean(v)) for k, v in plan_secs.items()},
        "consistency": consistency,
        "score_gap": gap,
    }


def summarise(returns: CellReturns, levels: Sequence[float]) -> list[dict[str, Any]]:
    """Per (test, p, row): mean and paired differences to MaxEnt and to SAL greedy."""
    rows = []
    for (test, p, label), vals in returns.items():
        me = paired_difference(vals, returns[(test, p, "MaxEnt")])
        gr = paired_difference(vals, returns[(test, p, "SAL greedy")])
        own = next((g for lab, _, g in ROBUST_ROWS if lab == label), None)
        ow = paired_difference(vals, returns[(test, p, own)]) if own else (math.nan, math.nan)
        rows.append(
            {
                "vs_own_greedy": ow[0],
                "vs_own_greedy_se": ow[1],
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


def goal_check(rows: list[dict[str, Any]], high: float) -> dict[str, dict[str, Any]]:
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
def _fmt(m: float, se: float) -> str:
    return f"{m:+.3f} ± {se:.3f}" if math.isfinite(se) else f"{m:+.3f}"


def _robust_markdown(res: dict[str, Any]) -> list[str]:
    """The planner=robust rows against the same learner's greedy row (absent in results
    written before they existed)."""
    fits = res["extra"].get("robust")
    if not fits:
        return []
    L = [
        "",
        (
            "planner=robust (issue 20), paired against the same learner's greedy row: choice "
            f"(c, k), mean difference at p >= {res['high']}, worst cell (difference + 2 s.e.)"
        ),
        "",
        "| row | vs | choice (c, k) | validation plans | vs own greedy, high p | worst cell |",
        "|---|---|---|---:|---:|---:|",
    ]
    for label, mname, own in ROBUST_ROWS:
        mine = [r for r in res["rows"] if r["row"] == label]
        if not mine or mname not in fits:
            continue
        hi = [r for r in mine if r["noise"] >= res["high"]]

        def fin(x: float) -> float:
            return x if math.isfinite(x) else 0.0

        d = float(np.mean([r["vs_own_greedy"] for r in hi]))
        se = math.sqrt(sum(fin(r["vs_own_greedy_se"]) ** 2 for r in hi)) / len(hi)
        worst = min(r["vs_own_greedy"] + 2 * fin(r["vs_own_greedy_se"]) for r in mine)
        ch = fits[mname]["choice"]
        L.append(
            f"| {label} | {own} | ({ch['edge_scale']:g}, {ch['temperature']:g}) | "
            f"{fits[mname]['plans']} | {_fmt(d, se)} | {worst:+.3f} |"
        )
    return L


def write_markdown(
    path: Path, results: dict[str, Any], args: StructureBenefitOptions, command: str
) -> None:
    """The Markdown tables of ``results`` (``args``: the run's options)."""
    L = [
        f"# Does the learned structure help? (`{command}`)",
        "",
        (
            f"Machine: {platform.machine()}, Python {platform.python_version()}, torch "
            f"{torch.__version__}, {results['seconds']:.0f} s. Exact expected returns; paired "
            f"differences over {args.n_draws} noise draws per (test, p) (± s.e. over the draws)."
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
            from salnet.experiments.studies.grasp_structure import grasp_markdown

            L += [*grasp_markdown(res), ""]
            continue
        L += [
            (
                "| model | learn s | lambda/‖theta‖ | theta | planned rounds/added/stop, MAP plan "
                "- expert score | "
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
        for label in [r for r, _, _ in ROWS if r in res["goal"]]:  # older results: fewer
            g = res["goal"][label]
            L.append(
                f"| {label} | {res['extra']['plan_seconds'][label]:.3f} | "
                f"{res['extra']['consistency'][label]:.3f} | "
                f"{res['extra']['score_gap'][label]:+.4g} | {g['never_below_2se']} | "
                f"{_fmt(g['high_noise_vs_greedy'], g['high_noise_vs_greedy_se'])} |"
            )
        L += _robust_markdown(res)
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
            for label in [r for r, _, _ in ROWS if r in res["goal"]]:  # older results: fewer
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


def write_figure(path: Path, results: dict[str, Any]) -> bool:
    """Mean exact return against the noise level, one panel per (env, test) (grasp has none).

    Returns:
        Whether a figure was written (``False``: no panel, e.g. a grasp-only results file).
    """
    from matplotlib.figure import Figure

    from salnet.experiments.runs import save_figure

    panels = [
        (e, t)
        for e, res in results["envs"].items()
        if res.get("kind") != "grasp"
        for t in sorted({r["test"] for r in res["rows"]})
    ]
    if not panels:
        return False
    show = ("SAL a2", "SAL map", "SAL greedy", "SAL+planned map", "MaxEnt", "MCE IRL")
    fig = Figure(figsize=(3.6 * len(panels), 3.2))
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, (e, t) in zip(axes[0], panels, strict=False):
        rows = [r for r in results["envs"][e]["rows"] if r["test"] == t]
        for label in show:
            pts = sorted((r["noise"], r["mean"]) for r in rows if r["row"] == label)
            ax.plot([x for x, _ in pts], [y for _, y in pts], marker="o", ms=3, label=label)
        ax.set_title(f"{e}: {t}" if e != t else e, fontsize=9)
        ax.set_xlabel("noise p")
    axes[0][0].set_ylabel("exact expected return")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return True


def timing(repeats: int = 7) -> dict[str, Any]:
    """Medians on the 10x25 grid, each against its baseline in the same process."""
    env = grid_env()
    common: dict[str, Any] = {"l2": 1e-2, "fixed_reward": env.fixed, "check_separable": False}
    mdp, r_true = env.tests[0][1](0.5, np.random.default_rng(0))
    del r_true
    sal = salnet.learn(env.train, env.demo, method="sal", **common)

    def med(f: Callable[[], Any]) -> float:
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


# ---------------------------------------------------------------------------- the study
#: every environment ``--envs`` accepts.
ENV_NAMES = ("grid", *(g[1] for g in GYM), "grasp")


@dataclass
class StructureBenefitOptions:
    """Settings of the structure-benefit study (the command line's flags).

    Attributes:
        quick: 3 noise levels, 4 draws, 4x4 FrozenLake and CliffWalking only.
        no_gym: gridworld only.
        envs: environments to (re)run (subset of :data:`ENV_NAMES`); their entries replace those
            of the existing JSON, every other environment's are kept. ``None``: the default set.
        grasp_objects: grasp: test objects per family (1..9; the Fig. 4 protocol: 9).
        grasp_views: grasp: views per test object (the Fig. 4 protocol: 3).
        draws: noise draws per (test, p) (``None``: 4 quick, 10 otherwise).
        l2: prior strength of every learner.
        seed: seed of the noise draws (and the grasp test clouds).
        timing_only: only the 10x25 timing medians.
        out: results folder.
        argv: the command-line words (recorded in the results' command).
    """

    quick: bool = False
    no_gym: bool = False
    envs: list[str] | None = None
    grasp_objects: int = 9
    grasp_views: int = 1
    draws: int | None = None
    l2: float = 1e-2
    seed: int = 0
    timing_only: bool = False
    out: Path = field(default_factory=default_results_dir)
    argv: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.envs is not None:
            unknown = sorted(set(self.envs) - set(ENV_NAMES))
            if unknown or not self.envs:
                raise ValueError(
                    f"envs: unknown environment(s) {unknown}; expected a comma-separated "
                    f"subset of {sorted(ENV_NAMES)}, got {self.envs!r}"
                )
        check_nonnegative_int("grasp_objects", self.grasp_objects, minimum=1)
        if self.grasp_objects > 9:
            raise ValueError(f"grasp_objects: expected at most 9, got {self.grasp_objects}")
        check_nonnegative_int("grasp_views", self.grasp_views, minimum=1)
        if self.draws is not None:
            check_nonnegative_int("draws", self.draws, minimum=1)
        if not (isinstance(self.l2, (int, float)) and math.isfinite(self.l2) and self.l2 > 0):
            raise ValueError(f"l2: expected a finite number > 0, got {self.l2!r}")
        check_nonnegative_int("seed", self.seed)
        self.out = Path(self.out)

    @property
    def n_draws(self) -> int:
        """The noise draws per (test, p)."""
        return self.draws or (4 if self.quick else 10)

    @property
    def stem(self) -> str:
        """File stem of the results."""
        return "structure_benefit_quick" if self.quick else "structure_benefit"


def _factories(quick: bool) -> dict[str, tuple[Callable[[], Env], list[float], float]]:
    grid_levels = [0.0, 0.5, 1.0] if quick else [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    gym_levels = [0.0, 0.5, 1.0]
    factories: dict[str, tuple[Callable[[], Env], list[float], float]] = {
        "grid": (grid_env, grid_levels, 0.6)
    }
    for env_id, label, kw in GYM:
        factories[label] = (
            functools.partial(gym_env, env_id, label, **kw),
            gym_levels,
            1.0,
        )
    return factories


def chosen_envs(options: StructureBenefitOptions) -> list[str]:
    """The environments a run measures (toy_text ones dropped, with a warning, without
    gymnasium)."""
    if options.envs:
        chosen = list(options.envs)
    else:
        chosen = ["grid"]
        if not options.no_gym:
            chosen += ["frozenlake4", "cliffwalking"] if options.quick else [g[1] for g in GYM]
    if any(c not in ("grid", "grasp") for c in chosen):
        try:
            import gymnasium  # noqa: F401
        except ImportError:
            logger.warning("gymnasium not installed: toy_text environments skipped")
            chosen = [c for c in chosen if c in ("grid", "grasp")]
    return chosen


def run_env(name: str, options: StructureBenefitOptions) -> dict[str, Any]:
    """The results of one environment (learned models, rows, goal check)."""
    if name == "grasp":
        from salnet.experiments.studies.grasp_structure import GraspStructureOptions
        from salnet.experiments.studies.grasp_structure import run as run_grasp

        return run_grasp(
            GraspStructureOptions(
                seed=options.seed,
                l2=options.l2,
                grasp_objects=options.grasp_objects,
                grasp_views=options.grasp_views,
            )
        )
    factory, levels, high = _factories(options.quick)[name]
    env = factory()
    models, info = learn_models(env, options.l2)
    returns, extra = evaluate(
        env, models, levels, options.n_draws, options.seed, robust_draws=2 if options.quick else 5
    )
    rows = summarise(returns, levels)
    return {
        "models": info,
        "rows": rows,
        "extra": extra,
        "high": high,
        "goal": goal_check(rows, high),
        "notes": env.notes,
    }


def run(options: StructureBenefitOptions) -> dict[str, Any]:
    """Measures the chosen environments.

    Returns:
        ``{"command", "envs": {name: results}, "seconds"}`` (with ``"commands"``: name ->
        command when ``options.envs`` names them), JSON-serialisable.
    """
    begin = time.perf_counter()
    command = command_line("structure_benefit", options.argv)
    results: dict[str, Any] = {"command": command, "envs": {}}
    for name in chosen_envs(options):
        t0 = time.perf_counter()
        results["envs"][name] = run_env(name, options)
        results["envs"][name]["seconds"] = time.perf_counter() - t0
        if options.envs:
            results.setdefault("commands", {})[name] = command
    results["seconds"] = time.perf_counter() - begin
    return results


def write(results: dict[str, Any], options: StructureBenefitOptions) -> Path:
    """Writes ``<stem>.{json,md,png}``; with ``options.envs`` the run's environments replace
    theirs in the JSON on disk (re-read now) and every other entry is kept. Returns the JSON."""
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{options.stem}.json"
    if options.envs and path.exists():  # merge into what is on disk now
        merged = json.loads(path.read_text())
        merged["envs"].update(results["envs"])
        merged.setdefault("commands", {}).update(results.get("commands", {}))
        results = merged
    path.write_text(json.dumps(results, indent=1, default=float))
    write_markdown(out / f"{options.stem}.md", results, options, results["command"])
    write_figure(out / f"{options.stem}.png", results)
    return path


def write_timing(t: dict[str, Any], out: Path) -> None:
    """``structure_benefit_timing.{json,md}`` of :func:`timing`."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "structure_benefit_timing.json").write_text(json.dumps(t, indent=1))
    (out / "structure_benefit_timing.md").write_text(
        f"10x25 gridworld, medians of {t['repeats']} (`python -m "
        "salnet.experiments.studies.structure_benefit --timing-only`, one thread)\n\n"
        "| what | median s | ratio |\n|---|---:|---:|\n"
        f"| learn SAL, one-state set (baseline) | {t['learn_one_state_s']:.3f} | 1 |\n"
        f"| learn SAL, one-state + planned | {t['learn_planned_s']:.3f} | "
        f"{t['learn_ratio']:.1f} |\n"
        f"| plan H = 50, Algorithm 2 (baseline) | {t['plan_alpha_expansion_s']:.3f} | 1 |\n"
        f"| plan H = 50, MAP (3 starts) | {t['plan_map_s']:.3f} | {t['plan_ratio']:.1f} |\n"
    )


def parse_args(argv: Sequence[str] | None = None) -> StructureBenefitOptions:
    """The command line as :class:`StructureBenefitOptions`."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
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
        help="only the 10x25 timing medians (structure_benefit_timing.{json,md})",
    )
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    words = list(argv) if argv is not None else None
    a = ap.parse_args(words)
    envs = [e.strip() for e in a.envs.split(",") if e.strip()] if a.envs else None
    return StructureBenefitOptions(
        quick=a.quick,
        no_gym=a.no_gym,
        envs=envs,
        grasp_objects=a.grasp_objects,
        grasp_views=a.grasp_views,
        draws=a.draws,
        l2=a.l2,
        seed=a.seed,
        timing_only=a.timing_only,
        out=a.out if a.out is not None else default_results_dir(),
        argv=_argv_words(words),
    )


def _argv_words(words: list[str] | None) -> list[str]:
    return list(words) if words is not None else sys.argv[1:]


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.structure_benefit [flags]``."""
    options = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("salnet").setLevel(logging.ERROR)
    logger.setLevel(logging.INFO)
    torch.set_num_threads(1)
    if options.timing_only:
        t = timing()
        write_timing(t, options.out)
        logger.info("timing: %s", t)
        return
    begin = time.perf_counter()
    results = run(options)
    path = write(results, options)
    logger.info(
        "wrote %s.{json,md,png} in %.0f s", path.with_suffix(""), time.perf_counter() - begin
    )


if __name__ == "__main__":
    main()
