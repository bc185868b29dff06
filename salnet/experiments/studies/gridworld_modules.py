"""Gridworld (paper section 4.1, linear true reward): MLP rewards vs linear SAL, planned.

The issue-16 protocol: learn on the training map from the full expert, plan with Algorithm 2
(alpha-expansion, the learned edge weights clipped at 0, planning discount 1, horizon 50) at
noise 0 on train / test1 / test2, and score the exact 50-step expected return under the true
reward from the free cells. Rows: linear SAL with the goal weight pinned to 1 (the gridworld
default) and unpinned; the issue's masquerading MLP (hidden layer as ``design_matrix``, output
layer as ``weights``, not an ``AffineModel``: now trained by autograd over all its parameters);
:class:`~salnet.model.nets.MLPReward` 2 -> 16 tanh -> 1 at several ``l2`` (the prior sets the
scale of the reward against the edge weights, as it does for an unpinned linear reward). Writes
``gridworld_modules.{json,md}`` into ``--out`` (default ``bench/results/``).

    .venv/bin/python -m salnet.experiments.studies.gridworld_modules
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

import salnet
from salnet.envs import gridworld as gw
from salnet.evaluation import exact_expected_return
from salnet.experiments.gridworld import noise_draw, score_on_draw
from salnet.experiments.studies.common import (
    default_results_dir,
    machine_info,
    machine_line,
    write_results,
)
from salnet.learning import Demonstration, LearnedModel, learn
from salnet.model.nets import MLPReward

MAPS = ("train", "test1", "test2")
logger = logging.getLogger(__name__)

__all__ = ["MAPS", "GridworldModulesOptions", "Masquerade", "main", "markdown", "run", "write"]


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


@dataclass
class GridworldModulesOptions:
    """Settings of the gridworld-modules study (fixed protocol; only where results go).

    Attributes:
        out: results folder.
    """

    out: Path = field(default_factory=default_results_dir)

    def __post_init__(self) -> None:
        self.out = Path(self.out)


def _fits(mdp: salnet.StructuredMDP, demo: Demonstration) -> dict[str, Callable[[], LearnedModel]]:
    """Row label -> the fit of that row."""
    kw: dict[str, Any] = {"check_separable": False}
    fits: dict[str, Callable[[], LearnedModel]] = {
        "linear SAL, goal weight pinned (l2 1e-2)": lambda: learn(
            mdp, demo, l2=1e-2, fixed_reward={0: 1.0}, **kw
        ),
        "linear SAL, unpinned (l2 1e-2)": lambda: learn(mdp, demo, l2=1e-2, **kw),
        "masquerading MLP (l2 1e-2)": lambda: learn(
            mdp, demo, reward_model=Masquerade(2), l2=1e-2, **kw
        ),
    }

    def mlp(l2: float) -> Callable[[], LearnedModel]:
        return lambda: learn(
            mdp, demo, reward_model=MLPReward(2, hidden=16, seed=0), l2=l2, restarts=2, **kw
        )

    for l2 in (1e-3, 1e-2, 1e-1):
        fits[f"MLPReward 2-16-1 (l2 {l2:g}, restarts 2)"] = mlp(l2)
    return fits


def run(options: GridworldModulesOptions) -> dict[str, Any]:
    """Fits every row and scores its Algorithm 2 plan on the three maps at noise 0.

    Returns:
        ``{"machine", "rows": {label: {"returns": {map: return}, "seconds"}}}``.
    """
    torch.set_num_threads(1)
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    fits = _fits(mdp, demo)
    planner = salnet.make_planner("alpha_expansion", discount=1.0)
    draws = {
        name: noise_draw(gw.load_shipped_map(name), map_label=name, noise=0.0, draw=0, seed=0)
        for name in MAPS
    }
    rows: dict[str, Any] = {}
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
        logger.info("%s %s", label, returns)
    info = machine_info()
    info["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return {"machine": info, "rows": rows}


def markdown(data: dict[str, Any]) -> str:
    """The Markdown table of :func:`run`'s results."""
    info, rows = data["machine"], data["rows"]
    lines = [
        (
            "# Gridworld: MLP rewards vs linear SAL under Algorithm 2 "
            "(salnet.experiments.studies.gridworld_modules)"
        ),
        "",
        (
            "Exact 50-step return at noise 0 from the free cells, alpha-expansion plan (horizon "
            "50, "
            f"planning discount 1). {machine_line(info)}."
        ),
        "",
        "| model | " + " | ".join(MAPS) + " | fit seconds |",
        "|---|" + "---|" * (len(MAPS) + 1),
    ]
    for label, r in rows.items():
        cells = " | ".join(f"{r['returns'][m]:.2f}" for m in MAPS)
        lines.append(f"| {label} | {cells} | {r['seconds']:.1f} |")
    return "\n".join(lines) + "\n"


def write(data: dict[str, Any], options: GridworldModulesOptions) -> tuple[Path, Path]:
    """``gridworld_modules.{json,md}`` in ``options.out``."""
    return write_results(options.out, "gridworld_modules", data, markdown(data))


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.gridworld_modules [--out DIR]``."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logger.setLevel(logging.INFO)
    options = GridworldModulesOptions(out=a.out if a.out is not None else default_results_dir())
    data = run(options)
    js, md = write(data, options)
    print(markdown(data), end="")
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
