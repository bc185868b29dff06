"""Gymnasium bridge: exact expected returns vs real env.step rollouts, and what IRL recovers.

For FrozenLake 4x4 (slippery), CliffWalking 4x12 and Taxi built by
:func:`salnet.envs.gym.from_gymnasium` (outcome features, gamma = 0.95), the optimal expert of
``salnet.solve`` is demonstrated in full; each method learns a linear reward on the outcome
features (the weight of the first outcome kind, the plain step, pinned at its true reward as
the env=gym plug-in does by default, see the README; SAL also without the pin). Each learned
reward is executed as the Algorithm 2 plan (alpha-expansion, horizon 100, the learned edge
weights, planning discount the MDP's 0.95), SAL's also by the greedy planner (the same reward
without the structure term), and as the optimal policy of the learned reward (``solve``).
Every policy is scored by its exact expected return over 100 steps
and by 2000 seeded ``env.step`` episodes of 100 steps. Writes ``gym_bridge.{json,md}`` into
``--out`` (default ``bench/results/``). Needs the ``gym`` extra (gymnasium), imported when the
study runs.

    .venv/bin/python -m salnet.experiments.studies.gym_bridge
"""

from __future__ import annotations

import argparse
import json
import logging
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import salnet
from salnet.experiments.runs import write_text
from salnet.experiments.studies.common import check_nonnegative_int, default_results_dir
from salnet.planning import planner_inputs

__all__ = ["ENVS", "EPISODES", "GymBridgeOptions", "H", "main", "markdown", "run", "write"]

ENVS = [("FrozenLake-v1", {"is_slippery": True}), ("CliffWalking-v0", {}), ("Taxi-v3", {})]
H, EPISODES = 100, 2000
logger = logging.getLogger(__name__)


@dataclass
class GymBridgeOptions:
    """Settings of the Gymnasium bridge study.

    Attributes:
        episodes: seeded ``env.step`` episodes per policy (the README's: 2000).
        out: results folder.
    """

    episodes: int = EPISODES
    out: Path = field(default_factory=default_results_dir)

    def __post_init__(self) -> None:
        check_nonnegative_int("episodes", self.episodes, minimum=2)
        self.out = Path(self.out)


def run(options: GymBridgeOptions) -> list[dict[str, Any]]:
    """One row per (env, method, policy): exact return and ``env.step`` mean +- s.e.

    Raises:
        ImportError: without gymnasium (the ``gym`` extra).
    """
    import gymnasium as gym

    from salnet.envs.gym import from_gymnasium, rollout

    rows = []
    for env_id, kwargs in ENVS:
        env = gym.make(env_id, **kwargs)
        task = from_gymnasium(env, discount=0.95)
        expert: Any = salnet.solve(task.mdp, task.reward).policy
        demo = salnet.Demonstration.full(task.mdp, expert)
        policies = {("expert", "solve"): expert}
        true_step = {
            0: float(np.asarray(task.true_weights)[0])
        }  # the env=gym plug-in's default pin
        for method, pin in [("sal", true_step), ("maxent", true_step), ("sal", None)]:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the separability warning (full optimal expert)
                model = salnet.learn(task.mdp, demo, method=method, fixed_reward=pin)
            r, w, _ = planner_inputs(model, task.mdp)
            plan = salnet.make_planner("alpha_expansion").plan(task.mdp, r, w, horizon=H)
            label = method if pin else f"{method} (no pin)"
            policies[(label, "alpha_expansion")] = plan.policy
            if method == "sal":  # the same reward planned without the structure term
                policies[(label, "greedy")] = (
                    salnet.make_planner("greedy").plan(task.mdp, r, w, horizon=H).policy
                )
            policies[(label, "solve")] = salnet.solve(task.mdp, r).policy
        for (method, how), pol in policies.items():
            stats = rollout(env, task.policy(pol), episodes=options.episodes, seed=0, max_steps=H)
            exact = task.expected_return(pol, horizon=H)
            rows.append(
                {
                    "env": env_id,
                    "method": method,
                    "policy": how,
                    "exact": exact,
                    "rollout_mean": stats.mean,
                    "rollout_stderr": stats.stderr,
                    "z": (stats.mean - exact) / stats.stderr if stats.stderr else 0.0,
                }
            )
            logger.info(
                "%-16s %-15s %-16s exact %9.4f  env.step %9.4f +- %.4f",
                env_id,
                method,
                how,
                exact,
                stats.mean,
                stats.stderr,
            )
    return rows


def markdown(rows: list[dict[str, Any]], episodes: int = EPISODES) -> str:
    """The Markdown table of :func:`run`'s rows."""
    header = (
        "| env | method | policy | exact return (100 steps) | env.step mean +- s.e. "
        f"({episodes} episodes) |"
    )
    lines = [header, "|---|---|---|---:|---:|"]
    lines += [
        f"| {r['env']} | {r['method']} | {r['policy']} | {r['exact']:.3f} | "
        f"{r['rollout_mean']:.3f} +- {r['rollout_stderr']:.3f} |"
        for r in rows
    ]
    return "\n".join(lines) + "\n"


def write(rows: list[dict[str, Any]], options: GymBridgeOptions) -> tuple[Path, Path]:
    """``gym_bridge.{json,md}`` in ``options.out``."""
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "gym_bridge.json", json.dumps(rows, indent=1))
    write_text(out / "gym_bridge.md", markdown(rows, options.episodes))
    return out / "gym_bridge.json", out / "gym_bridge.md"


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.gym_bridge [--episodes N] [--out DIR]``."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--episodes", type=int, default=EPISODES)
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logger.setLevel(logging.INFO)
    options = GymBridgeOptions(
        episodes=a.episodes, out=a.out if a.out is not None else default_results_dir()
    )
    write(run(options), options)


if __name__ == "__main__":
    main()
