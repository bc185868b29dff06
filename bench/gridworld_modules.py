"""Gridworld (paper section 4.1, linear true reward): MLP rewards vs linear SAL, planned.

The issue-16 protocol: learn on the training map from the full expert, plan with Algorithm 2
(alpha-expansion, the learned edge weights clipped at 0, planning discount 1, horizon 50) at
noise 0 on train / test1 / test2, and score the exact 50-step expected return under the true
reward from the free cells. Rows: linear SAL with the goal weight pinned to 1 (the gridworld
default) and unpinned; the issue's masquerading MLP (hidden layer as ``design_matrix``, output
layer as ``weights``, not an ``AffineModel``: now trained by autograd over all its parameters);
:class:`~salnet.model.nets.MLPReward` 2 -> 16 tanh -> 1 at several ``l2`` (the prior sets the
scale of the reward against the edge weights, as it does for an unpinned linear reward). Writes
bench/results/gridworld_modules.{json,md}.

    .venv/bin/python bench/gridworld_modules.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine_info, machine_line, write_results

import salnet
from salnet.envs import gridworld as gw
from salnet.evaluation import exact_expected_return
from salnet.experiments.gridworld import noise_draw, score_on_draw
from salnet.learning import Demonstration, learn
from salnet.model.nets import MLPReward

MAPS = ("train", "test1", "test2")


class Masquerade(nn.Module):
    """The issue's MLP made to look like a kernel model (random fixed-seed hidden layer)."""

    def __init__(self, k: int, h: int = 16) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(0)
        self.hidden = nn.Linear(k, h, dtype=torch.float64)
        with torch.no_grad():
            self.hidden.weight.copy_(torch.randn(h, k, generator=g, dtype=torch.float64))
            self.hidden.bias.copy_(torch.randn(h, generator=g, dtype=torch.float64))
        self.weights = nn.Parameter(torch.zeros(h, dtype=torch.float64))

    def design_matrix(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.hidden(x))

    def squared_norm(self) -> torch.Tensor:
        return self.weights.pow(2).sum()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.design_matrix(x) @ self.weights


def main() -> None:
    torch.set_num_threads(1)
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    kw = {"check_separable": False}
    fits = {
        "linear SAL, goal weight pinned (l2 1e-2)": lambda: learn(
            mdp, demo, l2=1e-2, fixed_reward={0: 1.0}, **kw
        ),
        "linear SAL, unpinned (l2 1e-2)": lambda: learn(mdp, demo, l2=1e-2, **kw),
        "masquerading MLP (l2 1e-2)": lambda: learn(
            mdp, demo, reward_model=Masquerade(2), l2=1e-2, **kw
        ),
    }
    for l2 in (1e-3, 1e-2, 1e-1):
        fits[f"MLPReward 2-16-1 (l2 {l2:g}, restarts 2)"] = lambda l2=l2: learn(
            mdp, demo, reward_model=MLPReward(2, hidden=16, seed=0), l2=l2, restarts=2, **kw
        )
    planner = salnet.make_planner("alpha_expansion", discount=1.0)
    draws = {
        name: noise_draw(gw.load_shipped_map(name), map_label=name, noise=0.0, draw=0, seed=0)
        for name in MAPS
    }
    rows = {}
    expert = {}
    for name, nd in draws.items():
        pi = salnet.solve(nd.mdp, nd.true_reward, discount=0.95).policy
        expert[name] = exact_expected_return(nd.mdp, pi[None].expand(50, -1), nd.true_reward)
    rows["expert (optimal for the true reward, gamma 0.95)"] = {"returns": expert, "seconds": 0.0}
    for label, make in fits.items():
        t = time.perf_counter()
        model = make()
        seconds = time.perf_counter() - t
        returns = {
            name: score_on_draw(model, nd, planner=planner, num_trials=100).exact
            for name, nd in draws.items()
        }
        rows[label] = {"returns": returns, "seconds": seconds}
        print(label, returns, flush=True)
    info = machine_info()
    info["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    lines = [
        "# Gridworld: MLP rewards vs linear SAL under Algorithm 2 (bench/gridworld_modules.py)",
        "",
        (
            "Exact 50-step return at noise 0 from the free cells, alpha-expansion plan (horizon 50, "
            f"planning discount 1). {machine_line(info)}."
        ),
        "",
        "| model | " + " | ".join(MAPS) + " | fit seconds |",
        "|---|" + "---|" * (len(MAPS) + 1),
    ]
    for label, r in rows.items():
        cells = " | ".join(f"{r['returns'][m]:.2f}" for m in MAPS)
        lines.append(f"| {label} | {cells} | {r['seconds']:.1f} |")
    js, md = write_results(
        "gridworld_modules", {"machine": info, "rows": rows}, "\n".join(lines) + "\n"
    )
    print("\n".join(lines))
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
