"""CUDA check of the module path (issue 16 item 5, issue 18 item 5): the same gridworld learn on
``cuda`` and on ``cpu``, compared and timed. Runs in well under 3 minutes on a GPU.

Cases (paper sec. 4.1, the expert of the map demonstrated on every state, one-state set, Eq. 5):

* ``10x25 linear``: the 10 x 25 training map, SAL with the linear reward and edge weight (the
  fixed-design path), 200 L-BFGS iterations;
* ``10x25 MLP``: the same map, :class:`~salnet.model.nets.MLPReward` 2 -> 32 tanh -> 1 reward
  and 1 -> 4 -> 1 edge model (the autograd / adjoint module path), 200 iterations;
* ``100x100 MLP``: a random 100 x 100 map (10^4 states), the same MLPs, 50 iterations.

For each case, on both devices (the MDP moved with ``StructuredMDP.to``, ``learn`` follows it):
one objective + gradient at the same starting parameters (:func:`first_evaluation`), then the
whole fit. Agreement (float64 on both; GPU reductions sum in another order): the first
objective and gradient to ``1e-9`` relative, and after the fit the learned reward
(``reward_of``) and edge weights to ``1e-6`` relative (L-BFGS can amplify rounding over its
iterations; the objectives are reported beside them). Wall seconds of each fit (CUDA
synchronised, the CUDA context created beforehand; the CPU on 1 thread). The card is named
with ``torch.cuda.get_device_name``.

Writes bench/results/cuda_check.{json,md}. Without CUDA it prints why, writes nothing and
exits 0::

    .venv/bin/python bench/cuda_check.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine_info, machine_line, write_results

#: relative tolerance of the first objective / gradient (the same parameters on both devices)
TOL_FIRST = 1e-9
#: relative tolerance of the learned reward / edge weights after the whole fit
TOL_FIT = 1e-6


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    """``max |a - b| / max |b|`` (0 when both are zero)."""
    a, b = a.detach().double().cpu(), b.detach().double().cpu()
    scale = float(b.abs().max()) if b.numel() else 0.0
    diff = float((a - b).abs().max()) if b.numel() else 0.0
    return diff / scale if scale > 0 else diff


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _cases() -> list[tuple[str, Any, bool, int]]:
    from salnet.envs import gridworld as gw

    return [
        ("10x25 linear", gw.load_shipped_map("train"), False, 200),
        ("10x25 MLP", gw.load_shipped_map("train"), True, 200),
        ("100x100 MLP", gw.random_layout(100, 100, np.random.default_rng(0)), True, 50),
    ]


def _models(mlp: bool) -> dict[str, Any]:
    from salnet.model.nets import MLPReward

    if not mlp:
        return {"fixed_reward": {0: 1.0}}
    return {
        "reward_model": MLPReward(2, hidden=32, seed=0),
        "edge_model": MLPReward(1, hidden=4, seed=1),
    }


def first_evaluation(mdp: Any, demo: Any, mlp: bool, device: str) -> tuple[float, torch.Tensor]:
    """Eq. 5's objective (one-state set, ``l2 = 1e-2`` prior) and its gradient in the
    parameters at the models' starting values, on ``device``."""
    from salnet.learning.modules import module_output, regularizer
    from salnet.model.kernels import LinearEdgeWeights, LinearReward
    from salnet.model.likelihood import PolicyNeighbourhood

    m = mdp.to(device)
    if mlp:
        nets = _models(True)
        reward, edge = nets["reward_model"].to(device), nets["edge_model"].to(device)
    else:
        reward = LinearReward(m.num_features, init=torch.tensor([1.0, -1.0])).to(device)
        edge = LinearEdgeWeights(m.num_edge_features, init=torch.tensor([0.5])).to(device)
    hood = PolicyNeighbourhood(m, torch.as_tensor(demo.policy).to(device))
    r = module_output("reward_model", reward, m.features, m.num_pairs)
    w = module_output("edge_model", edge, m.edge_features, m.num_edges)
    log_p = hood.log_prob(r, w) if mlp else hood(r, w)
    loss = -log_p + 0.5e-2 * (regularizer(reward) + regularizer(edge))
    params = [*reward.parameters(), *edge.parameters()]
    grads = torch.autograd.grad(loss, params)
    return float(loss.detach().cpu()), torch.cat([g.reshape(-1).cpu() for g in grads])


def run_case(layout: Any, mlp: bool, max_iter: int, device: str) -> dict[str, Any]:
    """The whole fit on ``device``: seconds, objective, reward and edge weights (on the CPU)."""
    import salnet
    from salnet.envs import gridworld as gw

    mdp = gw.make_gridworld_mdp(layout)
    expert = gw.expert_policy(layout)
    first = first_evaluation(mdp, salnet.Demonstration.full(mdp, expert), mlp, device)
    m = mdp.to(device)
    demo = salnet.Demonstration.full(m, expert)
    _sync(device)
    t = time.perf_counter()
    model = salnet.learn(
        m, demo, **_models(mlp), max_iter=max_iter, check_separable=False, progress=False
    )
    _sync(device)
    seconds = time.perf_counter() - t
    model = model.to("cpu")
    with torch.no_grad():
        reward, edge = model.reward_of(mdp), model.edge_weights_of(mdp)
    return {
        "first": first,
        "seconds": seconds,
        "objective": float(model.result.objective) if model.result is not None else None,
        "iterations": model.result.iterations if model.result is not None else None,
        "reward": reward,
        "edge": edge,
    }


def main(argv: list[str] | None = None) -> int:
    """Runs the check where CUDA is available; returns the exit status (0 without CUDA)."""
    del argv
    if not torch.cuda.is_available():
        print(
            "cuda_check: CUDA is not available (torch.cuda.is_available() is False): nothing "
            "was run and bench/results/cuda_check.{json,md} were not written"
        )
        return 0
    torch.set_num_threads(1)
    card = torch.cuda.get_device_name(0)
    torch.zeros(1, device="cuda").add_(1.0)  # CUDA context created outside the timings
    torch.cuda.synchronize()
    rows: dict[str, Any] = {}
    ok = True
    for name, layout, mlp, max_iter in _cases():
        try:
            gpu = run_case(layout, mlp, max_iter, "cuda")
            cpu = run_case(layout, mlp, max_iter, "cpu")
        except Exception as exc:  # noqa: BLE001 - a failing case is recorded, the rest still run
            rows[name] = {"error": f"{type(exc).__name__}: {exc}"}
            ok = False
            continue
        first_obj = abs(gpu["first"][0] - cpu["first"][0]) / max(abs(cpu["first"][0]), 1e-300)
        row = {
            "max_iter": max_iter,
            "cuda_seconds": gpu["seconds"],
            "cpu_seconds": cpu["seconds"],
            "cuda_objective": gpu["objective"],
            "cpu_objective": cpu["objective"],
            "cuda_iterations": gpu["iterations"],
            "cpu_iterations": cpu["iterations"],
            "first_objective_rel": first_obj,
            "first_gradient_rel": _rel(gpu["first"][1], cpu["first"][1]),
            "reward_rel": _rel(gpu["reward"], cpu["reward"]),
            "edge_rel": _rel(gpu["edge"], cpu["edge"]),
        }
        row["agree"] = bool(
            row["first_objective_rel"] <= TOL_FIRST
            and row["first_gradient_rel"] <= TOL_FIRST
            and row["reward_rel"] <= TOL_FIT
            and row["edge_rel"] <= TOL_FIT
        )
        ok = ok and row["agree"]
        rows[name] = row
    info = machine_info()
    info["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    info["cuda_device"] = card
    lines = [
        "# CUDA check: the gridworld learn on cuda against cpu",
        "",
        (
            f"`bench/cuda_check.py`; {card}; {machine_line(info)}. Wall seconds of the whole fit "
            "(the CPU on 1 thread); "
            f"agreement: first objective / gradient <= {TOL_FIRST:g} relative, learned reward / "
            f"edge weights <= {TOL_FIT:g} relative."
        ),
        "",
        (
            "| case | cuda s | cpu s | cpu / cuda | first objective rel | first gradient rel "
            "| reward rel | edge rel | objective cuda / cpu | agree |"
        ),
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for name, r in rows.items():
        if "error" in r:
            lines.append(f"| {name} | error: {r['error']} |||||||||")
            continue
        lines.append(
            f"| {name} | {r['cuda_seconds']:.2f} | {r['cpu_seconds']:.2f} | "
            f"{r['cpu_seconds'] / r['cuda_seconds']:.2f}x | {r['first_objective_rel']:.1e} | "
            f"{r['first_gradient_rel']:.1e} | {r['reward_rel']:.1e} | {r['edge_rel']:.1e} | "
            f"{r['cuda_objective']:.6g} / {r['cpu_objective']:.6g} | {r['agree']} |"
        )
    js, md = write_results(
        "cuda_check",
        {"machine": info, "tolerances": {"first": TOL_FIRST, "fit": TOL_FIT}, "rows": rows},
        "\n".join(lines) + "\n",
    )
    print("\n".join(lines))
    print(f"wrote {js} and {md}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
