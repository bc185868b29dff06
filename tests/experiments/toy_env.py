"""A toy environment plug-in defined outside salnet (used by test_registry.py): a 4-state chain
whose expert walks right to a rewarding end. Registering it is all it takes to run it through
``train.py`` / ``evaluate.py`` (``SALNET_PLUGINS=toy_env``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import salnet
from salnet.evaluation import exact_expected_return
from salnet.experiments.registry import ExperimentEnv, register_env
from salnet.experiments.runs import write_json


@dataclass
class ToyEvalConfig:
    horizon: int = 6


@dataclass
class ToyConfig:
    name: str = "toy"
    num_states: int = 4
    discount: float = 0.9
    eval: ToyEvalConfig = field(default_factory=ToyEvalConfig)


def chain(n: int, discount: float) -> salnet.StructuredMDP:
    """Actions left (0) / right (1); features: [at the right end, moved right]."""
    T = np.zeros((n, 2, n))
    for s in range(n):
        T[s, 0, max(s - 1, 0)] = 1.0
        T[s, 1, min(s + 1, n - 1)] = 1.0
    phi = np.zeros((n, 2, 2))
    phi[n - 1, :, 0] = 1.0
    phi[:, 1, 1] = 0.1
    edges = [(s, s + 1) for s in range(n - 1)]
    return salnet.StructuredMDP(T, phi, edges, np.full(n, 1.0 / n), discount)


@register_env(store_config=True)
class ToyEnv(ExperimentEnv):
    name = "toy"
    Config = ToyConfig

    def validate(self, *, method=None):
        super().validate(method=method)
        if self.config.num_states < 2:
            raise ValueError(f"env.num_states: expected >= 2, got {self.config.num_states}")

    def train(self, *, method, trainer, planner, seed, out_dir, writer=None):
        mdp = chain(self.config.num_states, self.config.discount)
        expert = np.ones(self.config.num_states, dtype=np.int64)  # always right
        model = salnet.learn(
            mdp,
            salnet.Demonstration.full(mdp, expert),
            method=method.name,
            l2=method.l2,
            max_iter=trainer.max_iter,
            progress=False,
        )
        return model, {
            "method": method.name,
            "objective": model.result.objective,
            "reward_weights": model.theta.tolist(),
        }

    def evaluate(self, models, *, planner, seed, out_dir, writer=None, progress=True):
        mdp = chain(self.config.num_states, self.config.discount)
        true_r = mdp.features[:, 0]  # 1 at the right end
        out = {}
        for label, model in models.items():
            plan = planner.plan(
                mdp,
                model.reward_of(mdp).detach(),
                model.edge_weights_of(mdp).detach().clamp(min=0),
                self.config.eval.horizon,
            )
            out[label] = float(exact_expected_return(mdp, plan.policy, true_r))
        write_json(Path(out_dir) / "results.json", {"returns": out})
        return {"returns": out}
