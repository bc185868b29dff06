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
and by 2000 seeded ``env.step`` episodes of 100 steps. Writes bench/results/gym_bridge.{json,md}.

    .venv/bin/python bench/gym_bridge.py
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import gymnasium as gym

import salnet
from salnet.envs.gym import from_gymnasium, rollout

ENVS = [("FrozenLake-v1", {"is_slippery": True}), ("CliffWalking-v0", {}), ("Taxi-v3", {})]
H, EPISODES = 100, 2000


def main() -> None:
    rows = []
    for env_id, kwargs in ENVS:
        env = gym.make(env_id, **kwargs)
        task = from_gymnasium(env, discount=0.95)
        expert = salnet.solve(task.mdp, task.reward).policy
        demo = salnet.Demonstration.full(task.mdp, expert)
        policies = {("expert", "solve"): expert}
        true_step = {0: float(task.true_weights[0])}  # the env=gym plug-in's default pin
        for method, pin in [("sal", true_step), ("maxent", true_step), ("sal", None)]:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the separability warning (full optimal expert)
                model = salnet.learn(task.mdp, demo, method=method, fixed_reward=pin)
            r = model.reward_of(task.mdp).detach()
            plan = salnet.make_planner("alpha_expansion").plan(
                task.mdp, r, model.edge_weights_of(task.mdp).detach(), horizon=H
            )
            label = method if pin else f"{method} (no pin)"
            policies[(label, "alpha_expansion")] = plan.policy
            if method == "sal":  # the same reward planned without the structure term
                policies[(label, "greedy")] = (
                    salnet.make_planner("greedy")
                    .plan(task.mdp, r, model.edge_weights_of(task.mdp).detach(), horizon=H)
                    .policy
                )
            policies[(label, "solve")] = salnet.solve(task.mdp, r).policy
        for (method, how), pol in policies.items():
            stats = rollout(env, task.policy(pol), episodes=EPISODES, seed=0, max_steps=H)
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
            print(
                f"{env_id:16s} {method:15s} {how:16s} exact {exact:9.4f}  env.step "
                f"{stats.mean:9.4f} +- {stats.stderr:.4f}"
            )
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "gym_bridge.json").write_text(json.dumps(rows, indent=1))
    header = (
        "| env | method | policy | exact return (100 steps) | env.step mean +- s.e. "
        f"({EPISODES} episodes) |"
    )
    lines = [header, "|---|---|---|---:|---:|"]
    lines += [
        f"| {r['env']} | {r['method']} | {r['policy']} | {r['exact']:.3f} | "
        f"{r['rollout_mean']:.3f} +- {r['rollout_stderr']:.3f} |"
        for r in rows
    ]
    (out / "gym_bridge.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
