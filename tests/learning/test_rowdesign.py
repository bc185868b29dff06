"""The row design (salnet.learning.rowdesign): a row-wise reward module with few distinct
feature rows trained on a fixed deviation design in its distinct values. Ground truth: the
module path it replaces (the modules on every pair through ``PolicyNeighbourhood.log_prob``,
itself checked against autograd and finite differences in test_modules.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from torch import nn

from salnet.envs import gridworld as gw
from salnet.learning import Demonstration, learn
from salnet.learning.modules import regularizer
from salnet.learning.rowdesign import RowDesign
from salnet.model.kernels import LinearEdgeWeights
from salnet.model.likelihood import PolicyNeighbourhood
from salnet.model.nets import MLPReward


def _edge(kind, mdp):
    if kind == "mlp":
        return MLPReward(1, hidden=3, seed=6)
    if kind == "linear":
        edge = LinearEdgeWeights(mdp.num_edge_features).double()
        with torch.no_grad():
            for p in edge.parameters():
                p.fill_(0.3)
        return edge
    return None


def _module_path(hoods, owner, mdps, reward, edge, params, l2=0.0):
    """``sum_h -log P_h + (l2 / 2) (reg(R) + reg(w))`` and its parameter gradient by the module
    path (every row)."""
    for p in params:
        p.grad = None
    total = 0.0
    for h, k in zip(hoods, owner, strict=True):
        m = mdps[k]
        r = reward(m.features)  # every row: no distinct-row path at all
        w = torch.zeros(m.num_edges, dtype=torch.float64) if edge is None else edge(m.edge_features)
        assert r.shape == (m.num_pairs,) and w.shape == (m.num_edges,)
        total = total - h.log_prob(r, w)
    if l2:
        total = total + 0.5 * l2 * (
            regularizer(reward) + (regularizer(edge) if edge is not None else 0.0)
        )
    total.backward()
    return float(total.detach()), torch.cat([p.grad.reshape(-1) for p in params])


def _row_path(design, params, l2=0.0):
    for p in params:
        p.grad = None
    f = design.objective(l2) if l2 else design.value()
    f.backward()
    return float(f.detach()), torch.cat([p.grad.reshape(-1) for p in params])


@pytest.mark.parametrize("edge_kind", ["mlp", "linear", None])
@pytest.mark.parametrize("sparse", [False, True])
def test_the_row_design_equals_the_module_path(edge_kind, sparse):
    """On the 10x25 gridworld (3 distinct feature rows of 1000 pairs; dense and sparse
    one-state sets), with a row-wise MLP edge model, the affine linear edge model or none, and
    with a second MDP (its own distinct rows: several MDPs share the modules): the objective
    and the parameter gradient equal the module path's (1e-12 / 1e-11 relative), the likelihood
    alone and with the l2 prior (the MLPs' default sum of squares in closed form, the linear edge
    model's own ``regularizer()``)."""
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    small = gw.random_layout(5, 6, np.random.default_rng(1))
    mdp2 = gw.make_gridworld_mdp(small)
    kw = {"dense_limit": 0} if sparse else {}
    hoods = [
        PolicyNeighbourhood(mdp, gw.expert_policy(layout), **kw),
        PolicyNeighbourhood(mdp2, gw.expert_policy(small), **kw),
        PolicyNeighbourhood(mdp, np.roll(gw.expert_policy(layout), 3), **kw),
    ]
    owner = [0, 1, 0]
    reward, edge = MLPReward(2, hidden=8, seed=5), _edge(edge_kind, mdp)
    params = [*reward.parameters(), *([] if edge is None else edge.parameters())]
    design = RowDesign.build(reward, edge, [mdp, mdp2], hoods, owner, params)
    assert design is not None
    assert (
        design.design.G.shape[1]
        == sum(len(u) for u, _ in design.rows)
        + ({"mlp": 2, "linear": mdp.num_edge_features, None: 0}[edge_kind])
    )
    for _step, l2 in itertools.product(range(2), (0.0, 0.3)):  # at four sets of weights
        f_ref, g_ref = _module_path(hoods, owner, [mdp, mdp2], reward, edge, params, l2)
        f, g = _row_path(design, params, l2)
        assert abs(f - f_ref) <= 1e-12 * abs(f_ref)
        # the two paths sum in different orders: 6.6e-13 relative seen (MLP edge, dense);
        # 1e-11 leaves room for another BLAS's order without hiding a real error
        assert float((g - g_ref).abs().max()) <= 1e-11 * float(g_ref.abs().max())
        with torch.no_grad():
            for i, p in enumerate(params):
                p.add_(0.2 * torch.sin(torch.arange(p.numel(), dtype=p.dtype) + i).reshape(p.shape))


class _Plain(nn.Module):
    """A module not declared row-wise (nor affine)."""

    def __init__(self):
        super().__init__()
        self.a = nn.Parameter(torch.tensor(0.5, dtype=torch.float64))

    def forward(self, x):
        return torch.tanh(self.a * x.sum(-1))


def test_the_row_design_applies_only_where_it_is_exact():
    """Not for a reward module that is not row-wise, an edge module neither affine nor
    row-wise, more distinct rows than the limit, or a neighbourhood that is not a
    PolicyNeighbourhood."""
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    hood = PolicyNeighbourhood(mdp, gw.expert_policy(layout))
    net = MLPReward(2, hidden=4, seed=0)
    free = list(net.parameters())
    assert RowDesign.build(net, None, [mdp], [hood], [0], free) is not None
    assert RowDesign.build(_Plain(), None, [mdp], [hood], [0], free) is None
    assert RowDesign.build(net, _Plain(), [mdp], [hood], [0], free) is None
    assert RowDesign.build(net, None, [mdp], [hood], [0], free, limit=2) is None
    assert RowDesign.build(net, None, [mdp], [lambda r, w: 0.0], [0], free) is None


def test_learn_trains_on_the_row_design_and_reward_of_is_the_reward_it_saw(monkeypatch):
    """``learn`` with a row-wise MLP reward and MLP edge model on the 10x25 gridworld runs the
    row design (never the module path's ``log_prob``); afterwards ``reward_of`` /
    ``edge_weights_of`` are bit-equal to the last values the optimiser evaluated (the modules
    on the distinct rows, gathered), the reported objective is Eq. 5 plus the prior at them
    (1e-12), and the fit matches the module path's (``fixed_design=False``)."""
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    reward, edge = MLPReward(2, hidden=4, seed=3), MLPReward(1, hidden=2, seed=4)
    seen = {"reward": [], "edge": []}
    reward.register_forward_hook(lambda _m, _a, out: seen["reward"].append(out.detach().clone()))
    edge.register_forward_hook(lambda _m, _a, out: seen["edge"].append(out.detach().clone()))
    calls = []
    objective = RowDesign.objective
    monkeypatch.setattr(
        RowDesign, "objective", lambda self, l2: calls.append(l2) or objective(self, l2)
    )

    def refuse(*_a, **_k):
        raise AssertionError("the module path ran")

    monkeypatch.setattr(PolicyNeighbourhood, "log_prob", refuse)
    kw = {"l2": 0.1, "max_iter": 30, "check_separable": False}
    model = learn(mdp, demo, reward_model=reward, edge_model=edge, **kw)
    assert calls and set(calls) == {0.1} and all(len(r) == 3 for r in seen["reward"])
    r_last, w_last = seen["reward"][-1], seen["edge"][-1]
    _, inv = torch.unique(mdp.features, dim=0, return_inverse=True)
    _, inv_e = torch.unique(mdp.edge_features, dim=0, return_inverse=True)
    r_model, w_model = model.reward_of(mdp).detach(), model.edge_weights_of(mdp).detach()
    assert torch.equal(r_model, r_last[inv].double())  # bit for bit
    assert torch.equal(w_model, w_last[inv_e].double())
    hood = PolicyNeighbourhood(mdp, demo.policy)
    with torch.no_grad():
        f = -hood(r_model, w_model) + 0.05 * (regularizer(model.reward) + regularizer(model.edge))
    assert abs(float(f) - model.result.objective) <= 1e-12 * abs(float(f))
    monkeypatch.undo()
    slow = learn(
        mdp,
        demo,
        reward_model=MLPReward(2, hidden=4, seed=3),
        edge_model=MLPReward(1, hidden=2, seed=4),
        fixed_design=False,
        **kw,
    )
    assert abs(slow.result.objective - model.result.objective) <= 1e-9 * model.result.objective
    assert float((slow.reward_of(mdp).detach() - r_model).abs().max()) <= 1e-6
