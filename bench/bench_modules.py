"""Cost of one likelihood evaluation (objective + gradient) with a torch module vs the fixed design.

The gridworld of the paper's section 4.1 (the 10 x 25 training map, and a random 100 x 100 map:
10^4 states, the sparse one-state path), the expert's one-state neighbourhood (Eq. 5), l2 prior;
and the grasp MDP of section 4.2 (layered, horizon 3, six demonstrations; :func:`grasp_case`):

* ``fixed design``: the closed-form objective and gradient of the affine path (``learn``'s
  default for the shipped linear / kernel models; numpy, no autograd);
* ``autograd linear``: the same linear (grasp: kernel) reward and edge weights through autograd
  (what ``fixed_design=False`` runs);
* ``autograd MLP``: :class:`~salnet.model.nets.MLPReward` 2 -> 32 tanh -> 1 reward and a
  1 -> 4 -> 1 edge MLP (grasp: the stage MLPs and the linear edge weight), autograd through the
  whole objective (``PolicyNeighbourhood.__call__``, the path before the adjoint);
* ``module path (every row)``: ``R`` and ``w`` from the modules evaluated on every pair / edge,
  the objective and its gradient in ``(R, w)`` by the closed-form adjoint of the deviation
  scores (``PolicyNeighbourhood.log_prob``), pushed into the modules by their backward (what
  ``learn`` ran before row-wise modules were deduplicated);
* ``module path``: the same as ``learn`` trains the MLPs where the row design does not apply:
  the row-wise modules (``rowwise = True``) evaluated once per distinct feature row and
  gathered (``module_output`` with the distinct rows computed once, as ``learn`` does), then
  the same adjoint;
* ``row design``: what ``learn`` runs now for a row-wise reward module with few distinct rows
  (:class:`~salnet.learning.rowdesign.RowDesign`): the module on the distinct rows, the
  likelihood and its gradient in those values (and the edge model's distinct values or affine
  parameters) from a fixed design built once, the l2 prior of the MLPs in closed form, then the
  modules' backward; ``n/a`` where it does
  not apply (grasp: 7846 distinct rows, over ``ROW_LIMIT``);
* ``MLPs alone (every row)`` / ``MLPs alone``: the two MLPs' forward and backward (a
  vector-Jacobian product with a fixed vector) and nothing else, on every row / through the
  distinct rows: the floor under any likelihood-side speed-up.

Median CPU time of interleaved repeats (``_report.interleaved_medians``). Writes
bench/results/bench_modules.{json,md}.

    .venv/bin/python bench/bench_modules.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import interleaved_medians, machine_info, machine_line, write_results

from salnet.envs import gridworld as gw
from salnet.learning import Demonstration, learn
from salnet.learning.design import FixedDesign, model_prior
from salnet.learning.modules import feature_rows, module_output
from salnet.learning.rowdesign import RowDesign
from salnet.model.likelihood import PolicyNeighbourhood
from salnet.model.nets import MLPReward


def gridworld_case(layout, repeats: int) -> dict:
    """The gridworld: the expert's whole policy, the linear (goal, bad) reward and constant edge
    feature; MLP 2 -> 32 -> 1 reward, MLP 1 -> 4 -> 1 edge model."""
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    lin = learn(mdp, demo, max_iter=1, check_separable=False)
    nets = (MLPReward(2, hidden=32, seed=0), MLPReward(1, hidden=4, seed=1))
    return case(mdp, [PolicyNeighbourhood(mdp, demo.policy)], lin, nets, repeats)


def grasp_case(repeats: int) -> dict:
    """The grasp MDP of section 4.2 (layered, horizon 3; the default training mug, six
    demonstrations, one neighbourhood each): the stage kernels R1 / R2 (affine: the fixed
    design) against :func:`~salnet.experiments.grasp.stage_mlp_reward` (an MLP 3 -> 16 -> 1
    on the eigenvalues at t = 1, 30 -> 16 -> 1 on the collision bits at t = 2), the same
    linear edge weight in both."""
    from salnet.envs.grasp.mdp import build_grasp_mdp, grasp_demonstrations
    from salnet.experiments.grasp import training_scene
    from salnet.experiments.grasp.train import stage_mlp_reward, stage_reward_model

    scene, grasps = training_scene(
        train_family="mug", train_seed=0, n_points=2000, n_orient=8, n_demos=6
    )
    eig = np.asarray(scene.eigenvalues)
    g = build_grasp_mdp(scene, eig_transform=(eig.mean(0), np.maximum(eig.std(0), 1e-9)))
    demos = grasp_demonstrations(g, grasps)
    mdp = g.mdp
    hoods = [PolicyNeighbourhood(mdp, d.policy, states=d.states) for d in demos]
    lin = learn(
        mdp,
        demos,
        reward_model=stage_reward_model(mdp, demos),
        max_iter=1,
        check_separable=False,
    )
    return case(mdp, hoods, lin, (stage_mlp_reward(hidden=16), None), repeats)


def case(mdp, hoods, lin, nets, repeats: int) -> dict:
    """Median CPU ms of each way to evaluate ``sum_h -log P_h + (l2 / 2) prior`` and its
    gradient (``nets``: the MLP reward and edge model; ``None`` edge: ``lin``'s linear one)."""
    params = [p for p in lin.parameters() if p.requires_grad]
    designs = (lin.reward.design_matrix(mdp.features), lin.edge.design_matrix(mdp.edge_features))
    design = FixedDesign.build(
        params,
        hoods,
        lambda: (lin.reward.coefficients(), lin.edge.coefficients()),
        designs,
        lambda: model_prior(lin.reward, lin.edge),
    )
    fun, x = design.objective(1e-2), design.x0.copy()
    net, enet = nets
    edge = enet if enet is not None else lin.edge
    mlp_params = [*net.parameters(), *edge.parameters()]
    # the distinct feature rows of the row-wise modules, once (as learn computes them)
    rows_r, rows_e = feature_rows(net, mdp.features), feature_rows(edge, mdp.edge_features)

    def outputs(distinct: bool) -> tuple[torch.Tensor, torch.Tensor]:
        if not distinct:
            return net(mdp.features), edge(mdp.edge_features)
        r = module_output("reward_model", net, mdp.features, mdp.num_pairs, rows=rows_r)
        w = module_output("edge_model", edge, mdp.edge_features, mdp.num_edges, rows=rows_e)
        return r, w

    def with_mlps(log_p, distinct: bool = False) -> None:
        for p in mlp_params:
            p.grad = None
        r, w = outputs(distinct)
        loss = -sum(log_p(h, r, w) for h in hoods)
        (loss + 0.005 * sum(p.pow(2).sum() for p in mlp_params)).backward()

    g_r = torch.ones(mdp.num_pairs, dtype=torch.float64)
    g_w = torch.ones(mdp.num_edges, dtype=torch.float64)

    def mlps_alone(distinct: bool) -> None:
        for p in mlp_params:
            p.grad = None
        torch.autograd.backward(outputs(distinct), (g_r, g_w))

    rd = RowDesign.build(net, edge, [mdp], hoods, [0] * len(hoods), mlp_params)

    def row_design() -> None:
        assert rd is not None
        for p in mlp_params:
            p.grad = None
        rd.objective(1e-2).backward()  # what learn's objective is: Eq. 5 and the l2 prior

    def autograd_linear() -> None:
        for p in params:
            p.grad = None
        r, w = lin.reward(mdp.features), lin.edge(mdp.edge_features)
        loss = -sum(h(r, w) for h in hoods)
        (loss + 0.005 * model_prior(lin.reward, lin.edge)).backward()

    timed = {
        "fixed design": lambda: fun(x),
        "autograd linear": autograd_linear,
        "autograd MLP": lambda: with_mlps(lambda h, r, w: h(r, w)),
        "module path (every row)": lambda: with_mlps(lambda h, r, w: h.log_prob(r, w)),
        "module path": lambda: with_mlps(lambda h, r, w: h.log_prob(r, w), distinct=True),
        "MLPs alone (every row)": lambda: mlps_alone(False),
        "MLPs alone": lambda: mlps_alone(True),
    }
    if rd is not None:
        timed["row design"] = row_design
    t = interleaved_medians(timed, repeats)
    return {
        "states": mdp.num_states,
        "pairs": mdp.num_pairs,
        "distinct reward rows": mdp.num_pairs if rows_r is None else len(rows_r[0]),
        "row design": None,
        **{k: v * 1e3 for k, v in t.items()},
    }


def main() -> None:
    torch.set_num_threads(1)
    rows = {
        "10x25 (train map)": gridworld_case(gw.load_shipped_map("train"), 100),
        "100x100 (random)": gridworld_case(
            gw.random_layout(100, 100, np.random.default_rng(0)), 10
        ),
        "grasp (layered, 6 demos)": grasp_case(10),
    }
    info = machine_info()
    info["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    lines = [
        "# One likelihood evaluation (objective + gradient): module vs fixed design",
        "",
        f"`bench/bench_modules.py`; median CPU ms; {machine_line(info)}.",
        "",
        (
            "| MDP | S | pairs | distinct rows | fixed design | autograd linear | autograd MLP "
            "| module path (every row) | module path | row design | MLPs alone (every row) "
            "| MLPs alone | row design / fixed | module path / fixed "
            "| module path (every row) / fixed | MLPs alone / fixed |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        f, a, m = r["fixed design"], r["autograd linear"], r["autograd MLP"]
        mp, mp_all = r["module path"], r["module path (every row)"]
        alone, alone_all = r["MLPs alone"], r["MLPs alone (every row)"]
        rd = r["row design"]
        rd_ms, rd_x = ("n/a", "n/a") if rd is None else (f"{rd:.2f}", f"{rd / f:.1f}x")
        lines.append(
            f"| {name} | {r['states']} | {r['pairs']} | {r['distinct reward rows']} | {f:.2f} "
            f"| {a:.2f} | {m:.2f} | {mp_all:.2f} | {mp:.2f} | {rd_ms} | {alone_all:.2f} "
            f"| {alone:.2f} | **{rd_x}** | {mp / f:.1f}x | {mp_all / f:.1f}x | {alone / f:.1f}x |"
        )
    lines += [
        "",
        (
            "The issue's target is the learner's module path within 3x the fixed design at "
            "10x25. `row design` is what `learn` runs now for a row-wise reward module with at "
            "most 256 distinct rows (salnet.learning.rowdesign: the MLPs on the distinct rows, "
            "the likelihood from a fixed design in those values); `module path` what it runs "
            "otherwise (row-wise MLPs evaluated once per distinct feature row, then the adjoint "
            "of the deviation scores); `(every row)` the same without the deduplication. `MLPs "
            "alone` is what the two MLPs' own forward and backward cost, with no likelihood at "
            "all."
        ),
    ]
    js, md = write_results(
        "bench_modules", {"machine": info, "rows": rows}, "\n".join(lines) + "\n"
    )
    print("\n".join(lines))
    print(f"wrote {js} and {md}")


if __name__ == "__main__":
    main()
