"""The learner's golden outputs: every learner on tiny MDPs through the flat keywords of
``salnet.learn``, recorded exactly (parameters, fit report, TensorBoard scalars).

``tests/learning/data/learn_golden.json`` was written by this script from main at c9dd7d6
(before the learner was split into option objects and a registry of callables), with
``torch.set_num_threads(1)`` as the tests run. ``tests/learning/test_learn_api.py`` recomputes
every case and compares with ``==`` (bit-identical). ``sal_mlp`` and ``sal_edge_net`` were
re-recorded on branch deep16b, when the module path's gradient in ``(R, w)`` became the
closed-form adjoint (``PolicyNeighbourhood.log_prob``): the same objective and gradient to
rounding, so L-BFGS's path moved by rounding (at most 8e-8 relative, in gradient norms near
1e-7); every other case is unchanged. ``sal_mlp`` and ``mce_mlp`` were re-recorded again on
branch deep16c, when row-wise modules (``MLPReward``) started to be evaluated once per distinct
feature row: the same reward, the gradient summed over duplicate rows in another order, so the
fits moved by rounding (state dicts at most 2e-8 / 1.4e-7 relative, the same iteration counts);
``sal_edge_net`` (a module not declared row-wise) and every other case are unchanged.
``sal_mlp`` was re-recorded once more on branch rows16e, when a row-wise reward module with few
distinct rows started to train on the row design (salnet.learning.rowdesign: the likelihood
from a fixed design in the distinct row values): the same objective and gradient to 1e-12
relative, so the fit moved by rounding (state dict at most 1.2e-8 relative, 63 iterations as
before); every other case, ``mce_mlp`` included (MCE IRL has no row design), is unchanged.
Regenerate (only on purpose, when an algorithm changes) with::

    PYTHONPATH=$PWD .venv/bin/python tests/learning/learn_golden.py
    tests/learning/data/learn_golden.json
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

import salnet
from salnet.model.nets import MLPReward

torch.set_num_threads(1)


def random_tabular(seed: int, S: int = 5, A: int = 2, K: int = 2) -> salnet.StructuredMDP:
    rng = np.random.default_rng(seed)
    T = rng.random((S, A, S))
    T /= T.sum(-1, keepdims=True)
    phi = rng.normal(size=(S, A, K))
    edges = [(i, i + 1) for i in range(S - 1)] + [(0, S - 1)]
    mu0 = rng.random(S) + 0.1
    return salnet.StructuredMDP(T, phi, np.array(edges), mu0 / mu0.sum(), 0.9)


def demo_of(mdp: salnet.StructuredMDP, seed: int) -> salnet.Demonstration:
    rng = np.random.default_rng(seed + 100)
    return salnet.Demonstration.full(mdp, rng.integers(0, mdp.num_actions, mdp.num_states))


class EdgeNet(nn.Module):
    """A user's own (non-affine) edge module: softplus of a linear map."""

    def __init__(self) -> None:
        super().__init__()
        self.lin = nn.Linear(1, 1, dtype=torch.float64)
        with torch.no_grad():
            self.lin.weight.fill_(0.3)
            self.lin.bias.fill_(-0.1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.softplus(self.lin(x))[:, 0]


class Recorder:
    """A SummaryWriter stand-in keeping every scalar but wall times."""

    def __init__(self) -> None:
        self.calls: list[list[Any]] = []

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        if not tag.endswith("/seconds"):
            self.calls.append([tag, float(value), int(step)])


def cases() -> dict[str, Callable[[Recorder], Any]]:
    m, d = random_tabular(0), None
    d = demo_of(m, 0)
    m2 = random_tabular(1)
    d2 = demo_of(m2, 1)
    m3 = random_tabular(2)
    d3 = demo_of(m3, 2)
    partial = salnet.Demonstration(d.policy, np.array([0, 2, 3]))
    learn = salnet.learn
    out: dict[str, Callable[[Recorder], Any]] = {}
    for method in ("sal", "maxent", "amn", "logreg", "mce_irl"):
        out[method] = lambda w, method=method: learn(m, d, method=method, writer=w)
    out["sal_all"] = lambda w: learn(m, d, policy_set="all", l2=0.1, writer=w)
    out["sal_sampled"] = lambda w: learn(
        m, d, policy_set="sampled", num_samples=20, deviations=2, seed=3
    )
    out["sal_kernels"] = lambda w: learn(
        m, d, reward_kernel="quadratic", reward_kernel_params={"c": 0.5}, edge_kernel="rbf"
    )
    out["sal_representer"] = lambda w: learn(m, d, representer=True, l2=0.05)
    out["sal_fixed"] = lambda w: learn(m, d, fixed_reward={0: 1.0}, l2=0.0, max_iter=25)
    out["sal_partial"] = lambda w: learn(m, partial, learning_start="demonstrated")
    out["sal_env_start"] = lambda w: learn(m, [d, partial], learning_start="env")
    out["sal_array_start"] = lambda w: learn(m, d, learning_start=np.linspace(0.1, 0.5, 5))
    out["sal_autograd"] = lambda w: learn(m, d, fixed_design=False, tol_grad=1e-9, writer=w)
    out["sal_sparse"] = lambda w: learn(m, d, dense_limit=0, tol_change=1e-9)
    out["sal_no_lp"] = lambda w: learn(m, d, check_separable=False, max_iter=3)
    out["sal_two_mdps"] = lambda w: learn([(m, d), (m2, [d2])], method="amn")
    out["sal_validation"] = lambda w: learn(
        m, d, l2=[0.01, 0.1, 1.0], validation=(m3, d3), writer=w
    )
    out["sal_mlp"] = lambda w: learn(
        m, d, reward_model=MLPReward(2, hidden=3, seed=0), restarts=2, seed=5, writer=w
    )
    out["sal_edge_net"] = lambda w: learn(m, d, edge_model=EdgeNet(), max_iter=40)
    out["sal_warm"] = lambda w: learn(m, d, init_model=learn(m, d, l2=1.0), l2=0.1)
    out["sal_planned"] = lambda w: learn(m, d, policy_set="one_state+planned", l2=0.1, writer=w)
    out["sal_planned_only"] = lambda w: learn(m, d, policy_set="planned", method="amn")
    out["mce_mlp"] = lambda w: learn(
        m, d, method="mce_irl", reward_model=MLPReward(2, hidden=3, seed=1), restarts=2, writer=w
    )
    out["mce_validation"] = lambda w: learn(
        m, d, method="mce_irl", l2=[0.1, 1.0], validation=[(m3, d3)], fixed_reward={1: 0.5}
    )
    traj = salnet.Demonstration.from_trajectories(m, [[(0, 1), (2, 0), (3, 1)], [(1, 0), (2, 1)]])
    traj2 = salnet.Demonstration.from_trajectories(m2, [[(4, 1), (0, 0), (1, 1)]])
    out["mce_direct"] = lambda w: salnet.learn_mce_irl(
        [(m, traj), (m2, traj2)], l2=0.2, max_iter=50, state_weighting="empirical", writer=w
    )
    out["sal_trajectories"] = lambda w: learn(m, traj, method="sal", l2=0.3)
    return out


def plain(x: Any) -> Any:
    """JSON-exact plain data (floats as their repr round-trip through json)."""
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().reshape(-1).tolist()
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items() if k != "seconds"}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def record(model: Any, writer: Recorder) -> dict[str, Any]:
    r = model.result
    return {
        "state_dict": {k: plain(v) for k, v in model.state_dict().items()},
        "method": model.method,
        "result": [r.iterations, r.objective, r.grad_norm, r.converged, r.stop_reason],
        "history": [[h["iteration"], h["objective"], h["grad_norm"]] for h in r.history],
        "separable": model.separable,
        "learning_start": plain(model.learning_start),
        "selection": plain(model.selection),
        "planned": plain(getattr(model, "planned", None)),
        "scalars": writer.calls,
    }


def run_all() -> dict[str, Any]:
    out = {}
    for name, fn in cases().items():
        w = Recorder()
        out[name] = record(fn(w), w)
    return out


if __name__ == "__main__":
    with open(sys.argv[1], "w") as f:
        json.dump(run_all(), f, indent=0, sort_keys=True)
